"""Robust local accuracy optimisation: problem, candidates, accuracy cost and the optimiser interface (thesis §6.1.2).

A :class:`AccuracyProblem` binds a planning :class:`~flightsamp.planning.base.Problem` (closed loop, steering,
feasibility checker) to the ``list_d`` states whose accuracy matters. A :class:`Candidate` is a chain of kinospline
segments cut into *pieces* (piece k joins ``list_d[k]`` to ``list_d[k+1]``) plus the controller gains k_c, constant
along the trajectory (§6.1). Its cost is eq. 6.1 on the radii of interest at the target states (position,
orientation and angular velocity by default, §6.2.4): c = w₁ E[L] + w₂ V[L], L = [λ_k], λ_k the p-norm of the
radii of interest at the k-th target.

Every optimiser (:class:`LocalOptimizer`) starts from a robust candidate and accepts a new best only when it has a
lower cost **and** passes the robust feasibility check (inputs u_n ± r_u within limits, position tube inside the
bounds and clear of obstacles, appendix A): the output is robust whenever the input is. Results follow scipy's
``OptimizeResult`` conventions (``x``, ``fun``, ``nit``, ``nfev``, ``status``, ``success``, ``message``).

Stop (whichever first): ``max_iterations``, ``time_limit_s``, or convergence: ``patience`` consecutive iterations
without a new best that improves the reference cost by at least ``convergence`` (1 %, §6.2.4); the reference is
the best cost at the last such improvement. (The thesis stops when "the improvement in cost between consecutive
best solutions is less than 1 %"; read literally, the first small improvement would stop a random search, so the
patience window makes it a statement about the best cost over ``patience`` iterations.)
"""

from __future__ import annotations

import enum
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import OptimizeResult

from flightsamp.control.lee import LeeGains
from flightsamp.layout import QUADROTOR_STATE
from flightsamp.planning.base import concatenate
from flightsamp.sensitivity.tubes import accuracy_cost
from flightsamp.sensitivity.tubes import radii as tube_radii

_SL = QUADROTOR_STATE
#: Radii of interest a cost can use: position (m, world), attitude (rad, small rotation about the body axes),
#: angular velocity (rad/s, body), and the position of a point fixed to the body (m, world: the perch tip, the
#: end effector whose uncertainty the ring-catching task minimises, Fig. 6.9b).
INTERESTS = ("pos", "att", "omega", "tip")
#: The thesis's radii of interest for the optimiser comparison (§6.2.4).
DEFAULT_INTERESTS = ("pos", "att", "omega")


class OptimizeStatus(enum.Enum):
    """Why an optimiser stopped; the value is a readable message."""

    CONVERGED = "cost converged"
    TIME_LIMIT = "time limit reached"
    MAX_ITERATIONS = "iteration limit reached"


@dataclass(frozen=True)
class OptimizeStop:
    """Stop condition of a local optimiser.

    Attributes
    ----------
    max_iterations : int or None
    time_limit_s : float or None      wall clock, s (a run cut by it is not reproducible).
    convergence : float               relative improvement of the best cost that resets the patience (0.01 = 1 %).
    patience : int                    iterations without such an improvement before stopping.
    """

    max_iterations: int | None = 500
    time_limit_s: float | None = 60.0
    convergence: float = 0.01
    patience: int = 50

    def __post_init__(self):
        if self.max_iterations is None and self.time_limit_s is None:
            raise ValueError("a stop condition needs max_iterations or time_limit_s")
        if not (0.0 <= self.convergence < 1.0) or self.patience < 1:
            raise ValueError("convergence must be in [0, 1) and patience >= 1")


# ----------------------------------------------------------------------------------------- candidates
@dataclass(frozen=True, eq=False)
class Candidate:
    """A trajectory (segments cut into pieces between ``list_d`` states) and the controller gains.

    Attributes
    ----------
    segments : tuple of Segment      root to goal.
    pieces : tuple of int            segments per piece (sum = len(segments)); piece k ends at ``list_d[k+1]``.
    gains : LeeGains
    """

    segments: tuple
    pieces: tuple
    gains: LeeGains

    def __post_init__(self):
        if sum(self.pieces) != len(self.segments) or min(self.pieces) < 1:
            raise ValueError(f"pieces {self.pieces} do not cut {len(self.segments)} segments")

    @property
    def desired(self):
        return concatenate(self.segments)

    def piece_bounds(self) -> list[tuple[int, int]]:
        """(first, last + 1) segment index of each piece."""
        out, a = [], 0
        for n in self.pieces:
            out.append((a, a + n))
            a += n
        return out

    def piece_start_samples(self) -> list[int]:
        """Sample index where each piece starts (the sample of ``list_d[k]``)."""
        out, k = [], 0
        for a, b in self.piece_bounds():
            out.append(k)
            k += sum(s.n_samples for s in self.segments[a:b])
        return out

    def target_samples(self) -> list[int]:
        """Sample index of every ``list_d`` state: piece starts, then the last sample (the goal)."""
        return [*self.piece_start_samples(), sum(s.n_samples for s in self.segments) - 1]

    def replace_piece(self, k: int, new_segments) -> Candidate:
        a, b = self.piece_bounds()[k]
        segs = (*self.segments[:a], *new_segments, *self.segments[b:])
        pieces = (*self.pieces[:k], len(new_segments), *self.pieces[k + 1 :])
        return Candidate(segs, pieces, self.gains)

    def with_gains(self, gains: LeeGains) -> Candidate:
        return Candidate(self.segments, self.pieces, gains)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Tubes and cost of a candidate (``tubes``: TubeResult from the root conditions with the candidate's gains)."""

    candidate: Candidate
    tubes: object
    radii: np.ndarray      # (n_targets, n_interest) radii of interest at the targets
    cost: float
    penalty: float = 0.0   # SASTOMP's feasibility penalty (0 unless computed)
    payload: PayloadRollouts | None = None  # the nominal flight with caught payloads attached (AccuracyCost.payloads)


@dataclass(frozen=True, eq=False)
class PayloadRollouts:
    """The nominal closed loop of a candidate with its payloads attached (:attr:`AccuracyCost.payloads`).

    Attributes
    ----------
    start : int             sample where the first payload joins (rows below start there).
    q : (2, N − start, n_q) plant states: every payload at its lightest, and at its heaviest.
    u : (2, N − start, n_u) their inputs (unclipped).
    """

    start: int
    q: np.ndarray
    u: np.ndarray


def attitude_radii(q_n: np.ndarray, Pi_quat: np.ndarray, delta: np.ndarray, set: str = "ellipsoid") -> np.ndarray:
    """Radii of the small body-frame rotation δθ = 2 [q̄ ⊗ δq]_vec (rad) of the attitude tube.

    Parameters
    ----------
    q_n : (..., 4) nominal quaternions [w, x, y, z].  Pi_quat : (..., 4, n_p) their sensitivity.  delta : (n_p,).
    set : the uncertainty set, "ellipsoid" or "box" (:func:`flightsamp.sensitivity.tubes.radii`).

    Returns
    -------
    (..., 3) radii about the body x, y, z axes, rad (eq. 3.8, or the box's Σ_j |·| δp_j, applied to ∂δθ/∂p).
    """
    return tube_radii(_attitude_sensitivity(q_n, Pi_quat), delta, set)


def _attitude_sensitivity(q_n: np.ndarray, Pi_quat: np.ndarray) -> np.ndarray:
    """∂δθ/∂p (..., 3, n_p) of the small body rotation δθ = 2 [q̄ ⊗ δq]_vec."""
    w, v = q_n[..., 0], q_n[..., 1:]
    G = np.zeros((*q_n.shape[:-1], 3, 4))
    G[..., :, 0] = -v
    G[..., :, 1:] = w[..., None, None] * np.eye(3) - _skew(v)
    return 2.0 * (G @ Pi_quat)


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]× (..., 3, 3)."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def body_point_radii(q_n: np.ndarray, Pi_pos: np.ndarray, Pi_quat: np.ndarray, delta: np.ndarray, point_body_m,
                     set: str = "ellipsoid") -> np.ndarray:
    """Radii (..., 3), m, world axes, of a point fixed to the body at ``point_body_m`` (FLU, m), e.g. the perch tip.

    The point is x + R(q) t_B; with the true attitude R (I + [δθ]×), its deviation is δx − R [t_B]× δθ, so its
    sensitivity is Π_x − R [t_B]× ∂δθ/∂p and eq. 3.8 (or the box's Σ_j |·| δp_j) gives the radii.

    Parameters
    ----------
    q_n : (..., 13) nominal states.  Pi_pos : (..., 3, n_p), Pi_quat : (..., 4, n_p) rows of Π.  delta : (n_p,).
    set : the uncertainty set, "ellipsoid" or "box".
    """
    return tube_radii(body_point_sensitivity(q_n, Pi_pos, Pi_quat, point_body_m), delta, set)


def body_point(q: np.ndarray, point_body_m) -> np.ndarray:
    """World position (..., 3), m, of a point fixed to the body at ``point_body_m`` (FLU, m): x + R(q) t_B."""
    from flightsamp.worlds.geometry import quat_to_matrix

    return q[..., _SL["pos"]] + quat_to_matrix(q[..., _SL["quat"]]) @ np.asarray(point_body_m, dtype=float)


def ring_plane_basis(axis) -> np.ndarray:
    """(2, 3) unit lateral (horizontal) and vertical directions of the plane of a ring with horizontal ``axis``."""
    axis = np.asarray(axis, dtype=float)
    lateral = np.cross([0.0, 0.0, 1.0], axis)
    lateral /= np.linalg.norm(lateral)
    return np.stack([lateral, np.cross(axis, lateral)])


def plane_crossing(points: np.ndarray, near: int, centre, normal):
    """Where the polyline ``points`` (M, 3) crosses the plane (``centre``, unit ``normal``) in the +normal direction,
    nearest to index ``near``: (i, λ) with the crossing at (1 − λ) points[i] + λ points[i + 1], or None."""
    s = (np.asarray(points) - centre) @ np.asarray(normal)
    with np.errstate(invalid="ignore"):
        idx = np.flatnonzero((s[:-1] <= 0.0) & (s[1:] > 0.0))
    if idx.size == 0:
        return None
    lam = -s[idx] / (s[idx + 1] - s[idx])
    best = int(np.argmin(np.abs(idx + lam - near)))
    return int(idx[best]), float(lam[best])


def attach_payload(params, mass_kg: float, point_body_m):
    """Parameters after rigidly attaching a point mass at ``point_body_m`` (body FLU, from O_B): m' = m + m_r,
    c' = (m c + m_r r) / m', J'_O = J_O + m_r (‖r‖² − r_i²) on the diagonal (about O_B, as the model's J). The
    products of inertia, which the planning model does not have, are left out (:func:`flightsamp.sim.rigid_body.attach_point_mass`
    keeps them)."""
    r = np.asarray(point_body_m, dtype=float)
    m0, m1 = params.m, params.m + mass_kg
    c = (m0 * np.array([params.x_cx, params.x_cy, params.x_cz]) + mass_kg * r) / m1
    return params.with_values(
        ("m", "x_cx", "x_cy", "x_cz", "J_x", "J_y", "J_z"),
        (m1, *c, params.J_x + mass_kg * (r[1] ** 2 + r[2] ** 2), params.J_y + mass_kg * (r[0] ** 2 + r[2] ** 2),
         params.J_z + mass_kg * (r[0] ** 2 + r[1] ** 2)),
    )


def body_point_sensitivity(q_n: np.ndarray, Pi_pos: np.ndarray, Pi_quat: np.ndarray, point_body_m) -> np.ndarray:
    """∂(x + R t_B)/∂p (..., 3, n_p) of a point fixed to the body (see :func:`body_point_radii`)."""
    from flightsamp.worlds.geometry import quat_to_matrix

    quat = q_n[..., _SL["quat"]]
    t = np.asarray(point_body_m, dtype=float)
    return Pi_pos - quat_to_matrix(quat) @ _skew(t) @ _attitude_sensitivity(quat, Pi_quat)


@dataclass(frozen=True)
class AccuracyCost:
    """Eq. 6.1 on the radii of interest at the target ``list_d`` states.

    Attributes
    ----------
    interest : subset of INTERESTS (default position, attitude and angular velocity, §6.2.4).
    w1, w2 : weights of the mean and the variance of L.
    p : p-norm exponent of λ_k (8 as eq. 4.1).
    tip_body_m : 3 floats or None   the body point (FLU, m) of the ``"tip"`` radii (the perch tip).
    tip_targets : tuple or None      per target, (centre (3,), axis (3,)) of a ring, world ENU: the ``"tip"`` values
        at that target become the tip's worst-case error in the ring plane, |u·(tip_n − c)| + r_u along the lateral
        and the vertical in-plane directions u (bias of the nominal tip plus its radius); the component along the
        axis, which does not decide whether the perch threads the ring, is left out. None: the radii along x, y, z.
    payloads : tuple or None         per target, (m_lo, m_hi) kg of a mass that joins the body at ``tip_body_m`` when the
        target is reached (a caught ring, §6.3.2), or None. A catch changes mass, CoM and inertia in mid-flight, a step
        the tubes (parameters constant from the start) do not describe, and its transient decides the next ring (the
        SIL simulator attaches the ring there). At every later ``tip_targets`` target the bias term then uses the nominal
        closed loop with the payloads attached at their catch samples (all at m_lo, and all at m_hi; the effect is
        close to linear in the mass): the larger |u·(tip − c)| of the two. The planning model has a diagonal inertia,
        so the payload's products of inertia (−m_r r_x r_y …) are left out there.
    """

    interest: tuple = DEFAULT_INTERESTS
    w1: float = 1.0
    w2: float = 1.0
    p: float = 8.0
    tip_body_m: tuple | None = None
    tip_targets: tuple | None = None
    payloads: tuple | None = None

    def __post_init__(self):
        bad = set(self.interest) - set(INTERESTS)
        if bad or not self.interest:
            raise ValueError(f"radii of interest must be a non-empty subset of {INTERESTS}, got {self.interest}")
        if "tip" in self.interest and (self.tip_body_m is None or len(self.tip_body_m) != 3):
            raise ValueError("the 'tip' radii need tip_body_m, the point in the body frame (3 floats, m)")
        if self.payloads is not None:
            if self.tip_body_m is None or self.tip_targets is None or len(self.payloads) != len(self.tip_targets):
                raise ValueError("payloads need tip_body_m and one entry (or None) per tip target")
            for pl in self.payloads:
                if pl is not None and not (len(pl) == 2 and 0.0 <= pl[0] <= pl[1] and math.isfinite(pl[1])):
                    raise ValueError(f"a payload is a mass range (m_lo, m_hi) with 0 <= m_lo <= m_hi, kg; got {pl}")

    @property
    def has_payload_steps(self) -> bool:
        """Whether some payload joins before a later target (only then do the payload rollouts matter)."""
        return self.payloads is not None and any(p is not None for p in self.payloads[:-1])

    def radii(self, tubes, index: int, target: int | None = None, payload=None) -> np.ndarray:
        """Radii of interest (n_interest,) at sample ``index``, the ``target``-th target (tubes with Π stored);
        ``payload``: the candidate's :class:`PayloadRollouts` (:attr:`payloads`), or None."""
        out = []
        for name in self.interest:
            if name == "att":
                out.append(attitude_radii(tubes.q_n[index, _SL["quat"]], tubes.Pi[index, _SL["quat"]], tubes.uncertainty.delta,
                                          tubes.uncertainty.set))
            elif name == "tip":
                out.append(self._tip(tubes, index, target, payload))
            else:
                out.append(tubes.r_q[index, _SL[name]])
        return np.concatenate(out)

    #: how far (samples) from a ring's list_d sample the crossing of its plane by the nominal tip is searched
    CROSSING_WINDOW = 10

    def _tip(self, tubes, index: int, target: int | None, payload=None) -> np.ndarray:
        q, Pi, delta, kind = tubes.q_n[index], tubes.Pi[index], tubes.uncertainty.delta, tubes.uncertainty.set
        if self.tip_targets is None or target is None:
            return body_point_radii(q, Pi[_SL["pos"]], Pi[_SL["quat"]], delta, self.tip_body_m, kind)
        # A ring is threaded where the tip crosses its plane, not at the list_d sample: a tip that lags along the axis
        # and moves across it at 0.3 m/s passes 2 cm off the centre while the sample shows 3 mm (seen on the ring
        # mission). So the bias and the radius are taken at the crossing of the nominal tip, between the two samples
        # around it: bias linearly interpolated; radius from the interpolated tip sensitivity projected along the tip
        # velocity onto the plane, (I − v nᵀ / n·v) S, since an along-axis deviation moves the crossing in time.
        centre, axis = (np.asarray(v, dtype=float) for v in self.tip_targets[target])
        U = ring_plane_basis(axis)
        c = self._crossing(tubes.q_n, index, centre, axis)
        if c is None:
            return np.full(2, np.inf)
        k, lam, tips = c
        S = [body_point_sensitivity(tubes.q_n[j], tubes.Pi[j][_SL["pos"]], tubes.Pi[j][_SL["quat"]], self.tip_body_m) for j in (k, k + 1)]
        P = np.eye(3) - np.outer(tips[1] - tips[0], axis) / (axis @ (tips[1] - tips[0]))  # along the tip velocity
        r = tube_radii(U @ P @ ((1.0 - lam) * S[0] + lam * S[1]), delta, kind)
        if payload is None or index <= payload.start:
            points = [(1.0 - lam) * tips[0] + lam * tips[1]]
        else:  # after a catch the flight follows the nominal with the earlier rings on the perch (lightest, heaviest)
            points = []
            for qs in payload.q:
                cs = self._crossing(qs, index - payload.start, centre, axis)
                if cs is None:
                    return np.full(2, np.inf)
                points.append((1.0 - cs[1]) * cs[2][0] + cs[1] * cs[2][1])
        return np.abs((np.stack(points) - centre) @ U.T).max(axis=0) + r

    def _crossing(self, q: np.ndarray, index: int, centre, axis):
        """(k, λ, tips (2, 3)): the tip crosses the ring plane between samples k and k + 1 of the states ``q``, at
        (1 − λ) tips[0] + λ tips[1], the forward crossing nearest ``index`` within :attr:`CROSSING_WINDOW`; or None."""
        lo, hi = max(index - self.CROSSING_WINDOW, 0), min(index + self.CROSSING_WINDOW + 1, len(q))
        with np.errstate(invalid="ignore"):  # a diverged rollout has NaN states: no crossing
            tips = body_point(q[lo:hi], self.tip_body_m)
        c = plane_crossing(tips, index - lo, centre, axis)
        return None if c is None else (lo + c[0], c[1], tips[c[0] : c[0] + 2])

    def __call__(self, r_at_targets: np.ndarray) -> float:
        return accuracy_cost(r_at_targets, self.w1, self.w2, self.p)


# ------------------------------------------------------------------------------------------- problem
@dataclass(eq=False)
class AccuracyProblem:
    """What a local optimiser needs: the planning problem, the root conditions, the targets and the cost.

    Attributes
    ----------
    problem : Problem               closed loop (nominal gains), steering, checker, dt (shared, not owned).
    root : SensitivityConditions    S₀ of the whole trajectory (the quadrotor on list_d[0], zero sensitivity).
    targets : tuple of int          which ``list_d`` states count in L (indices into ``Candidate.target_samples()``).
    cost : AccuracyCost
    nominal_gains : LeeGains        k_c^init; gain sampling is relative to it.
    """

    problem: object
    root: object
    targets: tuple
    cost: AccuracyCost = field(default_factory=AccuracyCost)
    nominal_gains: LeeGains | None = None

    def __post_init__(self):
        if self.nominal_gains is None:
            self.nominal_gains = self.problem.closed_loop.gains
        self.targets = tuple(int(t) for t in self.targets)
        if not self.targets:
            raise ValueError("the accuracy cost needs at least one target state")

    @property
    def dt_s(self) -> float:
        return self.problem.dt_s

    def evaluate(self, candidates) -> list[Evaluation]:
        """Tubes (one parallel batch over trajectories and gains) and cost of every candidate (SolveODEs)."""
        cands = list(candidates)
        if not cands:
            return []
        cl = self.problem.closed_loop
        batch = cl.tubes_batch([c.desired for c in cands], [self.root] * len(cands), store_sensitivity=True,
                               gains=[c.gains for c in cands])
        items = [batch.item(b) for b in range(len(cands))]
        idx = np.array([[c.target_samples()[t] for t in self.targets] for c in cands])  # (B, n_targets) samples
        loads = self._payload_rollouts(cands, items, idx) if self.cost.has_payload_steps else [None] * len(cands)
        out = []
        for b, c in enumerate(cands):
            res = items[b]
            r = np.stack([self.cost.radii(res, idx[b, j], j, loads[b]) for j in range(len(self.targets))])
            with np.errstate(invalid="ignore"):  # an infinite radius (a ring plane not crossed) gives an infinite cost
                cost = self.cost(r)
            if not math.isfinite(cost):
                cost = math.inf
            out.append(Evaluation(c, res, r, cost, payload=loads[b]))
        return out

    def _payload_rollouts(self, cands, items, idx) -> list[PayloadRollouts]:
        """Per candidate, the nominal closed loop with the payloads of :attr:`AccuracyCost.payloads` attached at their
        targets' samples (all at their lightest, and all at their heaviest), from the first such sample to the end.

        One batched rollout of the planning model (no tangents) per scenario and leg between successive payloads,
        from the nominal state where the first payload joins."""
        cl = self.problem.closed_loop
        pl, tip_b = self.cost.payloads, self.cost.tip_body_m
        B, nt = len(cands), len(self.targets)
        if np.any(np.diff(idx, axis=1) <= 0):
            raise ValueError("payload targets must come in time order")
        samples = [c.desired.samples for c in cands]
        n_samples = np.array([len(x) for x in samples])
        joins = [j for j in range(nt) if pl[j] is not None]
        k0 = idx[:, joins[0]]
        q = [np.empty((2, n - k, cl.n_q)) for n, k in zip(n_samples, k0)]
        u = [np.empty((2, n - k, cl.system.input_layout.size)) for n, k in zip(n_samples, k0)]
        for scn in (0, 1):
            params = [cl.nominal] * B
            state = np.stack([np.concatenate([it.q_n[k], it.xi_n[k]]) for it, k in zip(items, k0)])
            for n, j in enumerate(joins):  # one leg per payload, from its catch to the next one's (or the end)
                params = [attach_payload(p, pl[j][scn], tip_b) for p in params]
                start = idx[:, j]
                stop = idx[:, joins[n + 1]] if n + 1 < len(joins) else n_samples - 1
                lengths = stop - start + 1
                qd = np.zeros((B, int(lengths.max()), samples[0].shape[1]))
                for b in range(B):
                    qd[b, : lengths[b]] = samples[b][start[b] : stop[b] + 1]
                s_n, u_n = cl.simulate_arrays(qd, state, self.problem.dt_s, params, [c.gains for c in cands], lengths)
                for b in range(B):  # rows start … stop; the next leg rewrites its first row (the same state)
                    q[b][scn, start[b] - k0[b] : stop[b] - k0[b] + 1] = s_n[b, : lengths[b], : cl.n_q]
                    u[b][scn, start[b] - k0[b] : stop[b] - k0[b] + 1] = u_n[b, : lengths[b]]
                state = s_n[np.arange(B), lengths - 1]
        return [PayloadRollouts(int(k0[b]), q[b], u[b]) for b in range(B)]

    def is_robust(self, ev: Evaluation) -> bool:
        """IsRobust on the whole trajectory (inputs, bounds, obstacles with tubes)."""
        t = ev.tubes
        if not (np.all(np.isfinite(t.q_n)) and np.all(np.isfinite(t.r_q)) and np.all(np.isfinite(t.u_n))):
            return False
        if not self.problem.checker.check(t.q_n, t.r_pos, t.u_n, t.r_u).feasible:
            return False
        pr = ev.payload
        if pr is None:
            return True
        # after a catch the flight follows the payload rollouts, not q_n: the same tubes around them must be clear too
        k = pr.start
        return all(np.all(np.isfinite(q)) and np.all(np.isfinite(u))
                   and self.problem.checker.check(q, t.r_pos[k:], u, t.r_u[k:]).feasible for q, u in zip(pr.q, pr.u))

    def collision_free(self, segment) -> bool:
        """CollisionFree: plain check of a new segment's desired trajectory (no tubes)."""
        return self.problem.plain_check(segment.desired).feasible

    def sample_gains(self, rng: np.random.Generator, gain_range=(0.5, 1.5)) -> LeeGains:
        """Gains uniform in [lo, hi] × k_c^init, each of the 12 independently (§6.2.4)."""
        k = self.nominal_gains.vector()
        return LeeGains.from_vector(k * rng.uniform(gain_range[0], gain_range[1], k.shape))


# ------------------------------------------------------------------------------------------- results
class LocalResult(OptimizeResult):
    """scipy-style result of a local optimiser.

    Keys: ``x`` (best gains vector, 12), ``fun`` (best cost), ``candidate`` (best :class:`Candidate`), ``evaluation``
    (its :class:`Evaluation`), ``initial_cost``, ``nit`` (iterations), ``nfev`` (trajectories whose ODEs were solved),
    ``nrobust`` (robust checks), ``naccepted``, ``status`` (:class:`OptimizeStatus`), ``success`` (whether the output
    passes ``is_robust``: the start did, or a candidate was accepted — a start can fail the extended check of a ring
    mission, :attr:`AccuracyCost.payloads`), ``message``, ``history`` ([iteration, time s, cost] of each new
    best, the initial one first), ``time_s``.
    """


class LocalOptimizer(ABC):
    """A robust local optimiser of the accuracy cost. Subclasses set ``name`` and implement :meth:`_iterate`.

    Parameters
    ----------
    optimize_trajectory : change the trajectory (default True).
    optimize_gains : sample controller gains too (§6.2.4).
    gain_range : gains are drawn in [lo, hi] × nominal (50–150 %).
    callback : called as ``callback(evaluation)`` on every accepted candidate (tests use it).
    """

    name = "local"

    def __init__(self, optimize_trajectory: bool = True, optimize_gains: bool = False, gain_range=(0.5, 1.5), callback=None):
        if not (optimize_trajectory or optimize_gains):
            raise ValueError(f"{self.name}: optimise the trajectory, the gains or both")
        lo, hi = (float(v) for v in gain_range)
        if not 0 < lo <= hi:
            raise ValueError(f"gain_range must satisfy 0 < lo <= hi, got {gain_range}")
        self.optimize_trajectory = bool(optimize_trajectory)
        self.optimize_gains = bool(optimize_gains)
        self.gain_range = (lo, hi)
        self.callback = callback

    def minimize(self, problem: AccuracyProblem, start: Candidate, rng: np.random.Generator,
                 stop: OptimizeStop | None = None) -> LocalResult:
        """Optimise from the robust candidate ``start``; deterministic for an ``rng`` state unless cut by the time limit."""
        stop = stop or OptimizeStop()
        self.problem, self.rng, self.stop = problem, rng, stop
        self._t0 = time.perf_counter()
        self.nfev, self.nrobust, self.naccepted, self.it = 0, 0, 0, 0
        (ev,) = self.evaluate([start])
        start_robust = self.problem.is_robust(ev)
        self.nrobust += 1
        self.best = ev
        self.initial_cost = ev.cost
        self.history = [[0, 0.0, ev.cost]]
        self._ref, self._since = ev.cost, 0
        self._setup()
        from flightsamp.progress import bar

        # iterations, best cost (flightsamp.progress: stderr, ≤ 10 Hz); reads no random numbers
        pb = bar(stop.max_iterations, f"optimize {self.name}{' + gains' if self.optimize_gains else ''}", unit="it")
        status = None
        while status is None:
            if stop.max_iterations is not None and self.it >= stop.max_iterations:
                status = OptimizeStatus.MAX_ITERATIONS
            elif stop.time_limit_s is not None and self.elapsed() >= stop.time_limit_s:
                status = OptimizeStatus.TIME_LIMIT
            elif self._since >= stop.patience or self._finished():
                status = OptimizeStatus.CONVERGED
            else:
                self.it += 1
                self._since += 1
                self._iterate()
                pb.update(1)
                pb.set_postfix_str(f"cost {self.best.cost:.4g}", refresh=False)
        pb.close()
        b = self.best
        robust = start_robust or self.naccepted > 0  # every accepted candidate passed is_robust
        msg = f"{self.name}: {status.value} after {self.it} iterations, cost {self.initial_cost:.6g} -> {b.cost:.6g}"
        if not robust:
            msg += "; no robust candidate found (the start fails the robust check)"
        return LocalResult(x=b.candidate.gains.vector(), fun=b.cost, candidate=b.candidate, evaluation=b,
                           initial_cost=self.initial_cost, nit=self.it, nfev=self.nfev, nrobust=self.nrobust,
                           naccepted=self.naccepted, status=status, success=robust, message=msg,
                           history=self.history, time_s=self.elapsed())

    # ------------------------------------------------------------------ helpers for subclasses
    def elapsed(self) -> float:
        return time.perf_counter() - self._t0

    def evaluate(self, candidates) -> list[Evaluation]:
        evs = self.problem.evaluate(candidates)
        self.nfev += len(evs)
        return evs

    def offer(self, evaluations) -> bool:
        """Lines 16–18 of Algorithm 6.4: the lowest-cost candidates below the best are robust-checked in cost order;
        the first robust one becomes the best. Returns whether one was accepted."""
        for ev in sorted((e for e in evaluations if e.cost < self.best.cost), key=lambda e: e.cost):
            if self.robust_check(ev):
                self.accept(ev)
                return True
        return False

    def robust_check(self, ev: Evaluation) -> bool:
        """IsRobust of a candidate offered for acceptance (counted in ``nrobust``)."""
        self.nrobust += 1
        return self.problem.is_robust(ev)

    def accept(self, ev: Evaluation) -> None:
        """Make the (robust, cheaper) ``ev`` the best."""
        self.best = ev
        self.naccepted += 1
        self.history.append([self.it, self.elapsed(), ev.cost])
        if self.callback is not None:
            self.callback(ev)
        if self._ref - ev.cost >= self.stop.convergence * abs(self._ref):
            self._ref, self._since = ev.cost, 0

    def draw_gains(self) -> LeeGains:
        return self.problem.sample_gains(self.rng, self.gain_range) if self.optimize_gains else self.best.candidate.gains

    def step_gains(self, sigma: float = 0.1, share: float = 0.3) -> LeeGains:
        """The best gains with a local step: each of the 12 with probability ``share`` (at least one) multiplied by
        exp(σ ξ), ξ ~ N(0, 1), then clipped to the gain range (a (1+1)-evolution-strategy move)."""
        k0 = self.problem.nominal_gains.vector()
        k = self.best.candidate.gains.vector()
        mask = self.rng.random(k.shape) < share
        if not mask.any():
            mask[self.rng.integers(len(k))] = True
        k = np.where(mask, k * np.exp(sigma * self.rng.standard_normal(k.shape)), k)
        return LeeGains.from_vector(np.clip(k, self.gain_range[0] * k0, self.gain_range[1] * k0))

    def _setup(self) -> None:
        """Called once after the initial evaluation (default: nothing to prepare)."""
        return None

    def _finished(self) -> bool:
        """Optimiser-specific convergence (COBYLA's own end)."""
        return False

    @abstractmethod
    def _iterate(self) -> None:
        """One iteration: build candidates, evaluate them, :meth:`offer` them."""
