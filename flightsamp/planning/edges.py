"""Edge validators: how a tree planner checks one edge from its parent (thesis §4.1, §6.1.1, §6.2.3).

An :class:`EdgeValidator` is the planner's validity checker for edges (OMPL's ``MotionValidator``): given a
segment and the parent's conditions and payload, :meth:`EdgeValidator.check` returns one :class:`EdgeCheck` (feasible,
edge cost, the conditions at the edge's end, the payload of the new node, the exact tubes of the edge). It times its
phases on the planner's :class:`~flightsamp.planning.base.PhaseTimer` and counts on its
:class:`~flightsamp.planning.base.PlanStats` (``tube_calls``, ``checks``).

- :class:`PlainEdges` — the vanilla check: the desired trajectory's flat states against obstacles and bounds.
- :class:`RobustEdges` — IsRobust (§4.1.2): the exact closed-loop tubes from the parent's S₀ (SolveODEs), inputs
  u_n ± r_u within limits, position tube inside the bounds and clear of obstacles; the end conditions are S_F.
- :class:`ParticleEdges` — RandUP (Wu et al. 2022, §6.2.3): M parameter vectors drawn once per run uniformly in the
  box p_n ± δp; every particle is propagated along the edge from its own state at the parent (the payload).
- :class:`LearnedTubeEdges` — Algorithm 6.2's decoupled check on a
  :class:`~flightsamp.sensitivity.tube_backends.TubeBackend` (learned or exact): predict → IsControlRobust(u ± r_u)
  → SimulateExecution → IsStateRobust(q_n, r_q); the end conditions are the backend's.

``chains_conditions`` says whether an edge's check depends on the parent's conditions (robust and learned tubes):
a rewire then re-checks every descendant edge from its new conditions.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from flightsamp.sensitivity.tube_backends import TubeBackend, make_backend


@dataclass(frozen=True)
class EdgeCheck:
    """Outcome of one edge check.

    Attributes
    ----------
    feasible : bool             the edge passes the validator's check.
    cost : float                edge cost of the planner's objective (inf when not feasible).
    final : object or None      conditions at the edge's end for its child node (S_F, DeepConditions; None for the
                                validators that do not chain conditions).
    payload : object or None    data of the child node (RandUP: particle end states (M, n_q)).
    tubes : TubeResult or None  the exact tubes of the edge (robust check), kept in the child node.
    """

    feasible: bool
    cost: float = math.inf
    final: object = None
    payload: object = None
    tubes: object = None


#: The outcome of every refused edge.
REJECTED = EdgeCheck(False)


class EdgeValidator(ABC):
    """Checks the edges of a tree planner (see the module docstring)."""

    name = "validator"
    chains_conditions = False

    @classmethod
    def for_planner(cls, planner) -> EdgeValidator:
        """The validator a planner gets by default (its class attribute ``edge_validator``), from its options."""
        return cls()

    def start(self, planner) -> None:
        """Called when ``planner`` starts a tree (stats counters); nothing by default."""
        return None

    def root_conditions(self, problem):
        """Conditions of the tree root."""
        return problem.root_conditions

    def root_payload(self, problem):
        """Payload of the tree root."""
        return None

    @abstractmethod
    def check(self, planner, seg, cond, payload) -> EdgeCheck:
        """Check edge ``seg`` from a parent with conditions ``cond`` and payload ``payload`` for ``planner``."""

    @staticmethod
    def _accept(planner, seg, tubes=None, final=None, payload=None) -> EdgeCheck:
        with planner.timer("cost"):
            c = planner.cost.edge(seg, tubes)
        return EdgeCheck(True, c, final, payload, tubes)


class PlainEdges(EdgeValidator):
    """Vanilla check of the desired trajectory (flat states, no tubes, no inputs)."""

    name = "plain"

    def check(self, planner, seg, cond, payload) -> EdgeCheck:
        with planner.timer("collision"):
            ok = planner.problem.plain_check(seg.desired).feasible
        planner.stats.checks += 1
        if not ok:
            return REJECTED
        return self._accept(planner, seg)


class RobustEdges(EdgeValidator):
    """IsRobust on the exact tubes from the parent's S₀ (stored with Π when the objective needs tubes)."""

    name = "robust"
    chains_conditions = True

    def check(self, planner, seg, cond, payload) -> EdgeCheck:
        p = planner.problem
        with planner.timer("tubes"):
            res = p.tubes(seg.desired, cond, store_sensitivity=planner.cost.needs_tubes)
        planner.stats.tube_calls += 1
        with planner.timer("collision"):
            ok = p.robust_check(res).feasible
        planner.stats.checks += 1
        if not ok:
            return REJECTED
        with planner.timer("cost"):
            c = planner.cost.edge(seg, res)
        return EdgeCheck(True, c, res.final, None, res)


class ParticleEdges(EdgeValidator):
    """RandUP particles: every particle collision-free, inside the bounds and unsaturated (no ε-padding).

    :meth:`draw` must run before the tree starts: it draws the particles of the run from ``rng``."""

    name = "particles"

    def __init__(self):
        self.particles = None
        self._pv = None

    def draw(self, closed_loop, rng: np.random.Generator, m: int) -> None:
        """Draw ``m`` parameter vectors uniformly in the box p_n ± δp of ``closed_loop``'s uncertainty."""
        cl = closed_loop
        self.particles = cl.uncertainty.sample_box(rng, m)
        self._pv = np.stack([cl.parameter_vector(cl.nominal.with_values(cl.uncertainty.names, p)) for p in self.particles])

    def root_payload(self, problem):
        if self.particles is None:
            raise RuntimeError("ParticleEdges.draw must run before the tree starts")
        s0 = problem.root_conditions.state
        return np.repeat(s0[None, :], len(self.particles), axis=0)

    def check(self, planner, seg, cond, payload) -> EdgeCheck:
        p = planner.problem
        cl = p.closed_loop
        m = len(self.particles)
        qd = seg.desired.samples[None]
        n = np.array([len(seg.desired)], dtype=np.int64)
        S0 = np.zeros((1, payload.shape[1], 0))
        outs = []
        with planner.timer("tubes"):
            # one rollout per particle from its own state (the single-trajectory kernel: no thread-pool launch per edge)
            for k in range(m):
                outs.append(cl._run(qd, n, seg.desired.dt_s, payload[k : k + 1], S0, self._pv[k : k + 1], False, with_tangents=False))
        out = {key: np.concatenate([o[key] for o in outs]) for key in ("s_n", "u_n", "s_final")}
        planner.stats.tube_calls += 1
        nq = cl.n_q
        q = out["s_n"][..., :nq].reshape(-1, nq)
        u = out["u_n"].reshape(-1, out["u_n"].shape[-1])
        with planner.timer("collision"):
            ok = p.checker.check_inputs(u).feasible and p.checker.check_states(q).feasible
        planner.stats.checks += 1
        if not ok:
            return REJECTED
        return self._accept(planner, seg, payload=out["s_final"][:, :nq].copy())


#: Stats counters of :class:`LearnedTubeEdges` (and of the exact path verification of the DeepSARRT planners).
LEARNED_COUNTERS = ("predictions", "input_rejections", "state_rejections", "nominal_sims", "exact_path_checks",
                    "exact_path_rejections", "pruned_nodes")


class LearnedTubeEdges(EdgeValidator):
    """Algorithm 6.2's decoupled robust check on a tube backend (learned GRU tubes, or the exact engine).

    The edge cost is the objective's without tubes (the learned model gives no Π). The exact tubes of an edge are not
    kept in the node (``EdgeCheck.tubes`` is None)."""

    name = "learned_tubes"
    chains_conditions = True

    def __init__(self, backend: TubeBackend):
        self.backend = backend

    @classmethod
    def for_planner(cls, planner) -> LearnedTubeEdges:
        """From the planner's options ``backend`` (``"learned"`` or ``"exact"``), ``model`` and ``inflate``."""
        p, o = planner.problem, planner.options
        return cls(make_backend(o["backend"], p.closed_loop, p.dt_s, o["model"], bool(o["inflate"])))

    def start(self, planner) -> None:
        for k in LEARNED_COUNTERS:
            planner.stats.extra.setdefault(k, 0)

    def root_conditions(self, problem):
        # the exact conditions do not depend on how the root was reached; a learned hidden state does (§5.4.3)
        warm = None if self.backend.exact else _warm_up(problem)
        return self.backend.root(problem.root_conditions, warm)

    def check(self, planner, seg, cond, payload) -> EdgeCheck:
        p, st, ex = planner.problem, planner.stats, planner.stats.extra
        desired = seg.desired
        with planner.timer("tubes"):
            tubes = self.backend.predict(desired, cond)  # line 7
        ex["predictions"] += 1
        st.tube_calls += 1
        with planner.timer("collision"):
            ok = p.checker.check_inputs(tubes.u, tubes.r_u).feasible  # line 8: IsControlRobust
        st.checks += 1
        if not ok:
            ex["input_rejections"] += 1
            return REJECTED
        with planner.timer("tubes"):
            q_n, final = self.backend.nominal(desired, cond, tubes)  # line 9: SimulateExecution
        ex["nominal_sims"] += 1
        with planner.timer("collision"):
            ok = p.checker.check_states(q_n, tubes.r_pos).feasible  # line 10: IsStateRobust
        if not ok:
            ex["state_rejections"] += 1
            return REJECTED
        return self._accept(planner, seg, final=final)


def _warm_up(problem):
    """The desired trajectory of the steering's edge from the state space's rest state to the problem's start (None
    when the start is at rest, or when the space has no rest state)."""
    s = np.ascontiguousarray(problem.start)
    rest = problem.space.rest_state(s)
    if rest is None:
        return None
    res = problem.steering.connect(rest, s, max_duration=np.inf, truncate=False)
    return None if res is None else problem.segment_of(rest, res).desired


#: Validators by name.
VALIDATORS = {"plain": PlainEdges, "robust": RobustEdges, "particles": ParticleEdges, "learned_tubes": LearnedTubeEdges}

__all__ = ["EdgeCheck", "EdgeValidator", "LEARNED_COUNTERS", "LearnedTubeEdges", "ParticleEdges", "PlainEdges", "REJECTED",
           "RobustEdges", "VALIDATORS"]
