"""Planning problem, planner interface and result objects (thesis §4.1, §4.2).

The split follows OMPL: a :class:`Problem` binds a mission to everything a planner needs — a state space
(:mod:`flightsamp.planning.spaces`), its steering (:class:`~flightsamp.steering.base.Steering`), both given by the
mission's System; the closed loop and its tubes; the feasibility checker; start/goal and the cost. A :class:`Planner`
is built on a problem and :meth:`Planner.solve` returns a :class:`PlanResult` (status, segments, desired trajectory,
nominal states and inputs, tubes, cost, stats). The planners use only the problem's interface, so every planner runs on
every System.

Conventions
-----------
* Tree states are the state space's: kinospline states (4, 3) for the quadrotor, rows x, y, z, ψ and columns (value,
  rate, acceleration), world ENU, SI units (m, m/s, m/s²; rad, rad/s, rad/s²); poses (x, y, θ) for the
  differential drive (Dubins steering, durations are lengths / v_magn).
* Time grid. An edge of duration T is sampled at local times k·dt, k = 0 … N−1 with N = ⌈T/dt⌉: N samples
  covering N controller steps, so the sensitivity conditions S_F of the edge (§4.1) are those at N·dt, which is
  where the child's outgoing edges start. Concatenating edges therefore concatenates sample arrays exactly;
  the end state of an edge is reached N·dt − T ∈ [0, dt) later than the kinospline says (a time stretch of at
  most one step per edge). An edge into the goal also carries the goal state as a last sample, so a plan ends
  on the goal.
* Robust planners store S_F in every node and chain the next edge from it; the tubes of a stored plan are
  therefore exactly the tubes of its whole desired trajectory from the root conditions.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from flightsamp.planning.spaces import StateSpace, desired_to_state, flat_states, state_to_desired
from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR, ClosedLoop, SensitivityConditions, TubeResult
from flightsamp.steering.base import LocalTrajectory, Steering, SteerResult
from flightsamp.trajectory import DesiredTrajectory, hold_last

log = logging.getLogger(__name__)

# desired_to_state, state_to_desired and flat_states (the quadrotor's states) are re-exported from planning.spaces
__all__ = ["AXES", "PHASES", "PhaseTimer", "PlanResult", "PlanStats", "PlanStatus", "Planner", "Problem", "Segment",
           "StopCondition", "concatenate", "desired_to_state", "finish_result",
           "flat_states", "n_steps", "state_to_desired"]
AXES = ("x", "y", "z", "yaw")
#: Phases timed by every planner (the categories of the thesis's Fig. 4.7 and 4.10).
PHASES = ("sampling", "steer", "nn", "tubes", "collision", "cost", "tree")


class PlanStatus(enum.Enum):
    """Outcome of a planner run; the value is a readable message."""

    SOLVED = "solved"
    NO_SOLUTION = "no solution found"


# --------------------------------------------------------------------------------------------- segments
@dataclass(frozen=True, eq=False)
class Segment:
    """One local trajectory of a plan: the problem's steering from ``start`` to ``goal``, cut by ``cuts`` in order.

    Attributes
    ----------
    start, goal : ndarray          tree states given to the steering (kinospline (4, 3), pose (3,); goal as steered
                                   to, the end state differs when the segment is truncated).
    limits : ndarray               the steering's segment limits (kinospline: (4, 4) (v, a, j, s) bounds per axis).
    duration : float               length of the segment, s.
    spline : LocalTrajectory       the local trajectory (a Kinospline or a DubinsPath).
    desired : DesiredTrajectory    its N = ⌈duration/dt⌉ samples (plus the goal sample for an edge into the goal).
    terminal : bool                whether the goal sample was appended.
    cuts : tuple of (float, bool)  the truncations applied to the steered trajectory, in order, in the steering's
                                   terms (:meth:`Steering.cut`; kinospline: (duration s, zero_jerk) for
                                   ``Kinospline.truncated(duration, zero_jerk=…)``; Dubins: (arc length m, False));
                                   empty when it is not truncated. Kinospline tree extensions cut once with
                                   ``zero_jerk=True`` (the node's state then has zero jerk, so the path is continuous up
                                   to the jerk); a shortcut may cut a cut segment again (:meth:`Problem.cut_segment`).
    """

    start: np.ndarray
    goal: np.ndarray
    limits: np.ndarray
    duration: float
    spline: LocalTrajectory
    desired: DesiredTrajectory
    terminal: bool = False
    cuts: tuple = ()

    @property
    def end_state(self) -> np.ndarray:
        return self.spline.end_state

    @property
    def n_samples(self) -> int:
        return len(self.desired)


def n_steps(duration: float, dt: float) -> int:
    """Samples of an edge of ``duration`` at ``dt``: ⌈duration/dt⌉, at least 1."""
    return max(1, int(math.ceil(duration / dt - 1e-9)))


def concatenate(segments) -> DesiredTrajectory:
    """The desired trajectory of a chain of segments (samples joined, t0 = 0)."""
    dt = segments[0].desired.dt_s
    return DesiredTrajectory(np.vstack([s.desired.samples for s in segments]), dt, segments[0].desired.layout)


# ------------------------------------------------------------------------------------------------ stats
class PhaseTimer:
    """Accumulates wall time per phase: ``with timer("steer"): ...``."""

    def __init__(self):
        self.times = dict.fromkeys(PHASES, 0.0)
        self._phase = None
        self._t0 = 0.0

    def __call__(self, phase: str):
        self._phase = phase
        return self

    def __enter__(self):
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.times[self._phase] += time.perf_counter() - self._t0


@dataclass
class PlanStats:
    """What a run did. Counts are deterministic for a seed; times are not (they stay out of plan files).

    Attributes
    ----------
    iterations : int             planner iterations (samples drawn).
    nodes : int                  nodes in the tree at the end (alive).
    tube_calls : int             closed-loop ODE solves (SolveODEs), edges or whole paths.
    checks : int                 feasibility checks (plain or robust).
    rewires : int                accepted rewires.
    reconnects : int             RobustReconnect calls (lazy planners).
    solutions : int              improving solutions found.
    first_solution_iteration : int or None
    wall_time_s : float          total (after the warm-up).
    warm_up_s : float            :meth:`Problem.warm_up` before a time-limited run's clock started (compilation), s.
    first_solution_time_s : float or None
    phase_times_s : dict         time per phase (PHASES), s.
    cost_history : list          (iteration, wall time s, cost) of each improving solution.
    extra : dict                 planner-specific counters.
    """

    iterations: int = 0
    nodes: int = 0
    tube_calls: int = 0
    checks: int = 0
    rewires: int = 0
    reconnects: int = 0
    solutions: int = 0
    first_solution_iteration: int | None = None
    wall_time_s: float = 0.0
    warm_up_s: float = 0.0
    first_solution_time_s: float | None = None
    phase_times_s: dict = field(default_factory=lambda: dict.fromkeys(PHASES, 0.0))
    cost_history: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)

    def counts(self) -> dict:
        """The deterministic part (what a plan file stores)."""
        d = {k: getattr(self, k) for k in ("iterations", "nodes", "tube_calls", "checks", "rewires", "reconnects", "solutions",
                                           "first_solution_iteration")}
        d["cost_history"] = [[int(i), float(c)] for i, _, c in self.cost_history]
        d.update({k: v for k, v in sorted(self.extra.items())})
        return d

    def as_dict(self) -> dict:
        """Everything, times included (``flightsamp plan --stats``)."""
        d = self.counts()
        d["wall_time_s"] = self.wall_time_s
        d["warm_up_s"] = self.warm_up_s
        d["first_solution_time_s"] = self.first_solution_time_s
        d["phase_times_s"] = dict(self.phase_times_s)
        d["cost_history"] = [[int(i), float(t), float(c)] for i, t, c in self.cost_history]
        return d


@dataclass(frozen=True)
class StopCondition:
    """When a planner stops (whichever comes first).

    Attributes
    ----------
    max_iterations : int or None
    time_limit_s : float or None     wall-clock limit (runs stopped by it are not reproducible).
    cost_convergence : float or None relative improvement between two consecutive solutions below which an
                                     optimising planner stops (0.05: 5 %, §4.1.5); None: never.
    first_solution : bool            stop at the first solution (non-optimal planners always do).
    convergence_patience : int or None  with ``cost_convergence`` set, an optimising planner also stops after this many
                                     iterations without an improving solution since the last one (None: as many as the
                                     first solution took, at least 500). Two consecutive solutions are the thesis's test
                                     (§4.1.5); without the patience a run whose first solution is already near-optimal
                                     never sees a second one and always runs to its time limit.
    """

    max_iterations: int | None = 10000
    time_limit_s: float | None = 120.0
    cost_convergence: float | None = 0.05
    first_solution: bool = False
    convergence_patience: int | None = None

    def __post_init__(self):
        if self.max_iterations is None and self.time_limit_s is None:
            raise ValueError("a stop condition needs max_iterations or time_limit_s")


# ---------------------------------------------------------------------------------------------- problem
@dataclass(eq=False)
class Problem:
    """A planning problem: mission, closed loop, state space and steering, feasibility checker, start/goal, sampler.

    Build with :meth:`from_mission`; close with :meth:`close` (or ``with``), which frees the pybullet world. The
    state space and the steering come from the mission's System (``state_space_factory``, ``steering_factory``); the
    problem's methods delegate the per-robot parts to them.

    Attributes
    ----------
    mission : Mission
    closed_loop : ClosedLoop        tubes and rollouts (controller on p_n).
    checker : FeasibilityChecker    robust and plain feasibility (appendix A).
    limits : ndarray                the steering's segment limits: kinospline (v, a, j, s) of x, y, z, ψ (4, 4), or
                                    Dubins [ρ m, v_magn m/s].
    dt_s : float                    planning and checking time step, s.
    start, goal : ndarray           tree states of the state space (kinospline (4, 3) or pose (3,)).
    bounds_min, bounds_max : ndarray  sampled positions, m (the world bounds in the robot's dimensions).
    max_local_duration_s : float    maximum duration of an extension edge, s (§4.1.5.1; Dubins: max_local_length / v_magn).
    max_connection_duration_s : float  maximum duration of an exact connection or rewiring edge, s (as OMPL's RRT*, which
                                    limits only the extension: between snap-limited states 1 s is almost never enough).
    planar_altitude_m : float or None  2-D quadrotor problems: every state keeps this altitude (zero vertical rates).
    sample_speed_m_s : float        sampled velocities are uniform in ±this per axis (accelerations 0; kinosplines).
    nn_velocity_weight_s : float    nearest neighbours use the embedding [x, τ v] with τ = this (kinosplines).
    goal_bias : float               probability of sampling the goal.
    steering : Steering             the local planner (the System's ``steering_factory``).
    space : StateSpace              the tree states (the System's ``state_space_factory``).
    """

    mission: object
    closed_loop: ClosedLoop
    checker: object
    limits: np.ndarray
    dt_s: float
    start: np.ndarray
    goal: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    steering: Steering
    space: StateSpace
    max_local_duration_s: float = 1.0
    max_connection_duration_s: float = 3.0
    planar_altitude_m: float | None = None
    sample_speed_m_s: float = 1.0
    nn_velocity_weight_s: float = 0.3
    goal_bias: float = 0.05
    mission_path: str = ""

    @classmethod
    def from_mission(cls, mission, *, integrator: str = DEFAULT_INTEGRATOR, substeps: int = 1, mission_path: str = "", **overrides) -> Problem:
        """The problem of a mission: the state space and the steering of its System (quadrotor: kinosplines;
        differential drive: Dubins paths).

        ``overrides`` set any other attribute (``sample_speed_m_s``, ``goal_bias``, …).
        """
        from flightsamp.worlds.feasibility import FeasibilityChecker

        system = mission.system_info
        if mission.steering.kind != system.steering_kind:
            raise ValueError(f"mission {mission.name}: the planners support quadrotor missions with kinospline steering and "
                             f"differential-drive missions with dubins steering, got "
                             f"{mission.system} with {mission.steering.kind}")
        if len(mission.list_d) != 2:
            raise ValueError(f"mission {mission.name}: the planners connect a start and a goal, got {len(mission.list_d)} states")
        cl = system.closed_loop(uncertainty=mission.uncertainty, nominal=mission.params,
                                gains=mission.controller_gains(), integrator=integrator, substeps=substeps)
        cl.prefetch_kernels()  # the C compiler runs while the steering kernels compile before the first tube
        steering = system.steering_factory(mission)
        space = system.state_space_factory()
        kw = dict(
            max_local_duration_s=steering.max_local_duration_s,
            planar_altitude_m=space.planar_altitude(mission),
            goal_bias=mission.planner.goal_bias,
        )
        kw.update(overrides)
        checker = FeasibilityChecker.from_mission(mission)
        lo, hi = space.bounds(mission)
        return cls(mission, cl, checker, steering.segment_limits, float(mission.dt_s), space.state_of_waypoint(mission.start),
                   space.state_of_waypoint(mission.goal), lo, hi, steering, space, mission_path=mission_path, **kw)

    def close(self) -> None:
        self.checker.close()

    def __enter__(self) -> Problem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ derived
    @property
    def goal_sample(self) -> np.ndarray:
        """The desired sample of the goal (the last sample of an edge into the goal)."""
        return self.space.desired_of_state(self, self.goal)

    @property
    def root_conditions(self) -> SensitivityConditions:
        """S₀ of the root: the robot on the start state's desired sample, zero sensitivity (a differential drive
        drives on its start pose at v_magn: the DFL controller is singular at rest)."""
        q0 = self.space.desired_of_state(self, self.start)
        return self.closed_loop.initial_conditions(DesiredTrajectory(q0[None, :], self.dt_s, self.space.desired_layout))

    @property
    def n_embedding(self) -> int:
        return self.space.n_embedding

    def embed(self, s: np.ndarray) -> np.ndarray:
        """Nearest-neighbour coordinates of a state (kinospline: [x, y, z, τ v_x, τ v_y, τ v_z]; pose: [x, y, ρ cos θ,
        ρ sin θ])."""
        return self.space.embed(self, s)

    @property
    def state_dimension(self) -> int:
        """Dimension d of the sampled space (kinospline: positions and velocities, 4 when planar; pose: 3)."""
        return self.space.state_dimension(self)

    def is_goal(self, s: np.ndarray, tol: float = 1e-6) -> bool:
        return self.space.is_goal(self, s, tol)

    def sample_state(self, rng: np.random.Generator) -> np.ndarray:
        """A random state (kinospline: position uniform in the bounds, velocity uniform in ±sample_speed, zero
        acceleration, the start's yaw; pose: position uniform in the bounds, heading uniform in [−π, π))."""
        return self.space.sample_state(self, rng)

    def sample_near(self, rng: np.random.Generator, center: np.ndarray, radius_m: float) -> np.ndarray:
        """A random state whose position is uniform in the ball of ``radius_m`` around ``center``'s, clipped to the
        bounds (SST's Sample(q, d_max))."""
        return self.space.sample_near(self, rng, center, radius_m)

    def project(self, s: np.ndarray) -> np.ndarray:
        return self.space.project(self, s)

    def moved_state(self, s: np.ndarray, d_m: np.ndarray) -> np.ndarray:
        """A new state: ``s`` with its position moved by ``d_m`` (``space.n_position``,) m, the rest kept
        (:meth:`StateSpace.moved <flightsamp.planning.spaces.StateSpace.moved>`)."""
        return self.space.moved(self, s, d_m)

    # ------------------------------------------------------------------ steering
    def steer_goal(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The goal handed to the steering (kinospline: yaw moved by 2π k next to the start's, planar altitude kept)."""
        return self.space.steer_goal(self, start, goal)

    def steer(self, start: np.ndarray, goal: np.ndarray, *, truncate: bool = True, exact: bool = False,
              max_duration: float | None = None, terminal: bool = False) -> Segment | None:
        """The local trajectory from ``start`` towards ``goal``, sampled; None if the steering fails.

        truncate : cut at ``max_local_duration_s`` (tree extension); exact : return None unless the goal is reached
        within ``max_connection_duration_s`` (connection and rewiring); terminal : append the goal sample (edge into the
        goal; dropped when the edge is cut).
        """
        g = self.steer_goal(start, goal)
        lim = self.max_local_duration_s if max_duration is None else max_duration
        if exact:
            lim = self.max_connection_duration_s if max_duration is None else max_duration
        res = self.steering.connect(start, g, max_duration=lim, truncate=truncate, exact=exact)
        if res is None:
            return None
        return self.segment_of(start, res, self.goal_sample if terminal and not res.truncated else None)

    def segment_of(self, start: np.ndarray, res: SteerResult, terminal_sample: np.ndarray | None = None) -> Segment:
        """The segment of an edge of :meth:`Steering.connect` from ``start``: N = ⌈duration/dt⌉ samples of the
        steering's sampling (plus ``terminal_sample``, the goal sample)."""
        n = n_steps(res.duration, self.dt_s)
        tr = self.steering.sample_edge(res.trajectory, self.dt_s)
        smp = hold_last(tr.samples, n)  # the grid point at T itself is the next segment's first sample
        terminal = terminal_sample is not None
        if terminal:
            smp = np.vstack([smp, np.asarray(terminal_sample, dtype=float)[None, :]])
        cuts = tuple((float(t), bool(z)) for t, z in res.cuts)
        return Segment(np.array(start, dtype=float), np.array(res.goal, dtype=float), self.limits, float(res.duration),
                       res.trajectory, DesiredTrajectory(np.ascontiguousarray(smp), self.dt_s, tr.layout), terminal, cuts)

    def cut_segment(self, seg: Segment, t_local: float, zero_jerk: bool = True) -> Segment:
        """``seg`` cut at local time ``t_local`` s (not terminal) by the steering (:meth:`Steering.cut`), the cut
        appended to ``seg.cuts``.

        Kinosplines: with ``zero_jerk`` (default) the cut ends at zero jerk, so a kinospline steered from its
        ``end_state`` (which differs slightly from ``seg``'s state at ``t_local``) continues the path continuously up
        to the jerk."""
        traj, dur, cuts = self.steering.cut(seg.spline, float(t_local), zero_jerk=zero_jerk)
        return self.segment_of(seg.start, SteerResult(traj, seg.goal, dur, (*seg.cuts, *cuts), True), None)

    def state_at(self, seg: Segment, t_local: float) -> np.ndarray:
        """The tree state on ``seg`` at local time ``t_local`` s (:meth:`Steering.state_at`)."""
        return self.steering.state_at(seg.spline, t_local)

    def without_goal_sample(self, seg: Segment) -> Segment:
        """``seg`` without the goal sample of an edge into the goal (``seg`` itself when it has none)."""
        if not seg.terminal:
            return seg
        d = seg.desired
        return dataclasses.replace(seg, desired=DesiredTrajectory(np.ascontiguousarray(d.samples[:-1]), d.dt_s, d.layout),
                                   terminal=False)

    def duration_lower_bounds(self, starts: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """:meth:`duration_lower_bound` from each of ``starts`` (K, …) to ``goal``, s (K,)."""
        return self.steering.duration_lower_bounds(starts, goal)

    def duration_lower_bounds_from(self, start: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """:meth:`duration_lower_bound` from ``start`` to each of ``goals`` (K, …), s (K,)."""
        return self.steering.duration_lower_bounds_from(start, goals)

    def duration_lower_bound(self, start: np.ndarray, goal: np.ndarray) -> float:
        """A lower bound of the steering's duration from ``start`` to ``goal``, s (kinospline: on every axis
        |Δv| ≤ a_max T, |Δx| ≤ v_max T and |Δx| ≤ |v₀| T + a_max T²/2; Dubins: the Euclidean distance / v_magn). Lets the
        optimal planners skip steers that cannot be exact within the maximum local duration or cannot lower a duration
        cost."""
        return self.steering.duration_lower_bound(start, goal)

    # ------------------------------------------------------------------ checks
    def warm_up(self) -> float:
        """Run each part of a planning iteration once — steering (truncated and exact), the tubes, the robust and
        plain checks — on an edge from the start towards the goal; returns its wall time, s. The first call of a
        numba-compiled function compiles it (on a fresh tree; later processes load it from the on-disk cache), and a
        wall-clock planning budget must not be spent compiling: :meth:`Planner.solve`
        calls this before its clock starts. Idempotent: later calls cost one edge."""
        t0 = time.perf_counter()
        seg = self.steer(self.start, self.goal)
        self.steer(self.start, self.goal, exact=True, terminal=True)
        self.duration_lower_bounds(self.start[None], self.goal)
        if seg is not None:
            self.plain_check(seg.desired)
            self.robust_check(self.tubes(seg.desired, self.root_conditions))
        return time.perf_counter() - t0

    def tubes(self, desired: DesiredTrajectory, S0: SensitivityConditions, store_sensitivity: bool = False) -> TubeResult:
        return self.closed_loop.tubes(desired, S0, store_sensitivity=store_sensitivity)

    def robust_check(self, res: TubeResult):
        """IsRobust: inputs u_n ± r_u within limits, position tube inside bounds and free of obstacles."""
        return self.checker.check(res.q_n, res.r_pos, res.u_n, res.r_u)

    def plain_check(self, desired: DesiredTrajectory):
        """Vanilla collision/bounds check of the desired trajectory (no tubes, no inputs): the state space's checked
        states (quadrotor: flat states; differential drive: the desired poses)."""
        return self.checker.check_states(self.space.checked_states(self, desired.samples))


# ----------------------------------------------------------------------------------------------- result
@dataclass(frozen=True)
class PlanResult:
    """What a planner returns.

    Attributes
    ----------
    status : PlanStatus
    planner : str                   registry name (``"sarrt_star"``).
    message : str                   one line (why there is no solution, or a summary).
    segments : tuple of Segment     root to goal (empty without a solution).
    desired : DesiredTrajectory or None   the concatenated samples (t0 = 0).
    tubes : TubeResult or None      nominal q_n, u_n and tubes r_q, r_u of ``desired`` from the root conditions.
    cost : dict                     ``duration_s`` (Σ segment durations), ``sensitivity_m2s`` (eq. 4.2 on the position
                                    block of Π W Πᵀ, p = 8), ``objective`` (the planner's own cost) and its name.
    robust : bool or None           whether the whole plan passes the robust check.
    stats : PlanStats
    options : dict                  planner options used.
    """

    status: PlanStatus
    planner: str
    message: str
    segments: tuple = ()
    desired: DesiredTrajectory | None = None
    tubes: TubeResult | None = None
    cost: dict = field(default_factory=dict)
    robust: bool | None = None
    stats: PlanStats = field(default_factory=PlanStats)
    options: dict = field(default_factory=dict)

    @property
    def solved(self) -> bool:
        return self.status is PlanStatus.SOLVED


class Planner(ABC):
    """A planner on a :class:`Problem`. Subclasses set ``name`` and implement :meth:`_solve`.

    Parameters
    ----------
    problem : Problem
    cost : Cost             objective (default: duration).
    options : planner options (documented per planner).
    """

    name = "planner"
    robust = False
    optimal = False

    def __init__(self, problem: Problem, cost=None, **options):
        from flightsamp.planning.costs import DurationCost

        self.problem = problem
        self.cost = cost if cost is not None else DurationCost()
        unknown = set(options) - set(self.default_options())
        if unknown:
            raise ValueError(f"{self.name}: unknown options {sorted(unknown)}; known: {sorted(self.default_options())}")
        self.options = {**self.default_options(), **options}
        if self.cost.needs_tubes and not getattr(self, "tube_costs", self.robust):
            raise ValueError(f"{self.name} builds its tree without tubes: it cannot optimise the {self.cost.name} cost")

    @classmethod
    def default_options(cls) -> dict:
        return {}

    def solve(self, rng: np.random.Generator, stop: StopCondition | None = None) -> PlanResult:
        """Plan from the problem's start to its goal; deterministic for a given ``rng`` state when the run is not
        stopped by its time limit."""
        stop = stop or StopCondition()
        if not self.optimal:
            stop = StopCondition(stop.max_iterations, stop.time_limit_s, None, True, stop.convergence_patience)
        self.stats = PlanStats()
        self.timer = PhaseTimer()
        if stop.time_limit_s is not None:   # compile before the clock starts (an iteration budget needs no warm-up)
            self.stats.warm_up_s = self.problem.warm_up()
        self._t_start = time.perf_counter()
        self._deadline = None if stop.time_limit_s is None else self._t_start + stop.time_limit_s
        from flightsamp.progress import bar

        # iterations counted by out_of_budget, solutions by record_solution (flightsamp.progress: stderr, ≤ 10 Hz)
        limit = f", limit {stop.time_limit_s:g} s" if stop.time_limit_s is not None else ""
        self._progress = bar(stop.max_iterations, f"{self.name}{limit}", unit="it")
        try:
            segments, message = self._solve(rng, stop)
        finally:
            self._progress.close()
        self.stats.wall_time_s = time.perf_counter() - self._t_start
        self.stats.phase_times_s = dict(self.timer.times)
        return finish_result(self.problem, self.name, segments, message, self.stats, self.cost, self.options)

    @abstractmethod
    def _solve(self, rng: np.random.Generator, stop: StopCondition) -> tuple[list | None, str]:
        """Returns (segments or None, one-line message)."""

    # ------------------------------------------------------------------ helpers for subclasses
    def elapsed(self) -> float:
        return time.perf_counter() - self._t_start

    def timed_out(self) -> bool:
        """Whether the wall-clock limit of the running :meth:`solve` has passed. Long inner loops (rewiring a subtree,
        RobustReconnect, lazy verification) check it so that every planner returns within its time limit."""
        return self._deadline is not None and time.perf_counter() >= self._deadline

    def out_of_budget(self, stop: StopCondition) -> bool:
        """Whether the iteration budget or the time limit is spent (checked once per iteration: it also moves the
        progress bar)."""
        progress = getattr(self, "_progress", None)
        if progress is not None:
            progress.update_to(self.stats.iterations)
        if stop.max_iterations is not None and self.stats.iterations >= stop.max_iterations:
            return True
        return self.timed_out()

    def stalled(self, stop: StopCondition) -> bool:
        """Cost convergence by patience (see :class:`StopCondition`): a solution exists and none improved it for the
        patience window of iterations."""
        st = self.stats
        if stop.cost_convergence is None or stop.first_solution or not st.cost_history:
            return False
        w = stop.convergence_patience
        if w is None:
            w = max(500, int(st.first_solution_iteration or 0))
        if st.iterations - st.cost_history[-1][0] >= w:
            st.extra["stopped_by_patience"] = 1
            return True
        return False

    def record_solution(self, cost: float, stop: StopCondition, previous: float) -> bool:
        """Book an improving solution; True when the run should stop (first solution wanted, or converged)."""
        st = self.stats
        st.solutions += 1
        if st.first_solution_iteration is None:
            st.first_solution_iteration = st.iterations
            st.first_solution_time_s = self.elapsed()
        st.cost_history.append((st.iterations, self.elapsed(), cost))
        progress = getattr(self, "_progress", None)
        if progress is not None:
            progress.set_postfix_str(f"solutions {st.solutions}, cost {cost:.4g}")
        if stop.first_solution:
            return True
        if stop.cost_convergence is not None and math.isfinite(previous):
            return (previous - cost) < stop.cost_convergence * abs(previous)
        return False


def finish_result(problem: Problem, name: str, segments, message: str, stats: PlanStats, cost, options) -> PlanResult:
    """Assemble a :class:`PlanResult`: tubes of the whole path from the root, costs, robust flag."""
    if not segments:
        return PlanResult(PlanStatus.NO_SOLUTION, name, message, stats=stats, options=dict(options))
    from flightsamp.planning.costs import path_costs

    desired = concatenate(segments)
    res = problem.tubes(desired, problem.root_conditions, store_sensitivity=True)
    robust = problem.robust_check(res).feasible
    costs = path_costs(problem, segments, res, cost)
    costs["objective_name"] = cost.name
    costs["objective"] = costs[cost.key]
    return PlanResult(PlanStatus.SOLVED, name, message, tuple(segments), desired, res, costs, robust, stats, dict(options))
