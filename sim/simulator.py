"""The SIL quadrotor simulator: batched closed-loop rollouts with the true (drawn) parameters.

>>> from flightsamp.examples import quadrotor_figure_eight
>>> from flightsamp.dynamics.params import INITIAL_OFFSET_NAMES, QuadrotorParams
>>> sim = Simulator(QuadrotorParams())
>>> res = sim.run(quadrotor_figure_eight(20), sim.bodies_from_params([QuadrotorParams()]))
>>> res.q.shape[0], bool(res.saturated[0])
(1, False)

What is simulated (see :mod:`flightsamp.sim.kernels` for the numerics): the plant with the *true* parameters
(a body per rollout, :mod:`flightsamp.sim.rigid_body`), the Lee controller with the *nominal* parameters p_n and the
gains, at its own rate with zero-order hold, commands clipped to the input limits, optional motor lag and
mocap noise/latency, ring catching. Collision and success are decided afterwards (:mod:`flightsamp.sim.success`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np
from flightsamp.sim import kernels
from flightsamp.sim.rigid_body import BODY_SIZE, body_vector

from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import INITIAL_OFFSET_NAMES, QuadrotorParams
from flightsamp.layout import QUADROTOR_DESIRED, QUADROTOR_STATE
from flightsamp.systems.quadrotor import QUADROTOR, quadrotor_lee, quadrotor_state_from_desired
from flightsamp.trajectory import DesiredTrajectory

log = logging.getLogger(__name__)

INTEGRATORS = ("rk4", "euler")
#: Largest step / motor time constant h/τ each explicit integrator takes on the lag u̇ = (u_cmd − u)/τ (RK4's real
#: stability bound is 2.785, Euler's 2; kept below them so that the lag is not only stable but also damped).
MOTOR_LAG_STABILITY = {"rk4": 2.5, "euler": 1.0}


@dataclass(frozen=True)
class MocapModel:
    """Motion-capture errors seen by the controller (off by default).

    Attributes
    ----------
    latency_s : float   delay of the measured state, s (rounded to whole integration steps).
    pos_sigma_m, vel_sigma_m_s : float   white noise on position (m) and velocity (m/s), world ENU.
    att_sigma_rad : float   small-rotation noise on the attitude, rad (body FLU).
    omega_sigma_rad_s : float   noise on the angular velocity, rad/s (body FLU).
    """

    latency_s: float = 0.0
    pos_sigma_m: float = 0.0
    vel_sigma_m_s: float = 0.0
    att_sigma_rad: float = 0.0
    omega_sigma_rad_s: float = 0.0

    @property
    def noisy(self) -> bool:
        return any(s > 0 for s in (self.pos_sigma_m, self.vel_sigma_m_s, self.att_sigma_rad, self.omega_sigma_rad_s))

    def sigmas(self) -> np.ndarray:
        """Standard deviations of the 12 noise channels [pos, vel, att, ω]."""
        return np.repeat([self.pos_sigma_m, self.vel_sigma_m_s, self.att_sigma_rad, self.omega_sigma_rad_s], 3)


@dataclass(frozen=True)
class SimConfig:
    """How a rollout is integrated.

    Attributes
    ----------
    rate_hz : float   integration rate (default 500 Hz); rate_hz · dt of the desired trajectory must be an integer.
    integrator : "rk4" (default) or "euler".
    controller_rate_hz : float or None   controller rate with zero-order hold (default: every step);
        must divide ``rate_hz``. None evaluates the controller at every integration stage (the
        continuous-time closed loop of the core engine, for comparisons; no mocap model then).
    clip_inputs : bool   clip commands to [u_min, u_max] (default True). Out-of-limit commands are
        counted as saturation either way.
    motor_tau_s : float   first-order motor time constant, s (0: none).
    mocap : MocapModel   measurement errors (default none).
    record_rate_hz : float or None   rate of the recorded states (default 100 Hz, or the sample rate if higher);
        a multiple of the desired sample rate that divides ``rate_hz``.
    hold_s : float   time simulated after the trajectory's end (last position held at rest), s.
    """

    rate_hz: float = 500.0
    integrator: str = "rk4"
    controller_rate_hz: float | None = 500.0
    clip_inputs: bool = True
    motor_tau_s: float = 0.0
    mocap: MocapModel = field(default_factory=MocapModel)
    record_rate_hz: float | None = 100.0
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")
        if self.motor_tau_s < 0 or self.hold_s < 0:
            raise ValueError("motor_tau_s and hold_s must be non-negative")
        if self.controller_rate_hz is None and (self.mocap.noisy or self.mocap.latency_s > 0):
            raise ValueError("a mocap model needs a controller at its own rate (controller_rate_hz)")


def initial_states_with_offsets(closed_loop, q0: np.ndarray, names, P) -> np.ndarray:
    """(B, n_q) copies of q0 (n_q,), or the rows of q0 (B, n_q), each moved by the initial-state offsets among
    ``names`` (values: rows of P)."""
    P = np.atleast_2d(np.asarray(P, dtype=float))
    q0 = np.asarray(q0, dtype=float)
    cols = [i for i, n in enumerate(names) if n in INITIAL_OFFSET_NAMES]
    X0 = np.broadcast_to(q0, (len(P), q0.shape[-1])).copy()
    if cols:
        off = [names[i] for i in cols]
        for b in range(len(P)):
            X0[b] = closed_loop.apply_offsets(X0[b], off, P[b, cols])
    return X0


def run_grid(config: SimConfig, desired: DesiredTrajectory) -> dict:
    """Step counts of a run of ``desired`` under ``config``: steps per desired sample ``S``, step ``h`` (s),
    ``n_steps`` (the samples, then ``hold_s``), controller period ``ctrl_every`` (steps; 0: every stage),
    record period ``rec_every`` (steps) and mocap ``latency`` (steps)."""
    c = config
    S = _ratio(c.rate_hz * desired.dt_s, 1.0, "rate_hz * dt_s (steps per desired sample)")
    h = desired.dt_s / S
    n_steps = len(desired) * S + int(round(c.hold_s / h))
    ctrl = 0 if c.controller_rate_hz is None else _ratio(c.rate_hz, c.controller_rate_hz, "rate_hz / controller_rate_hz")
    rec_rate = max(c.record_rate_hz or 0.0, 1.0 / desired.dt_s)
    rec = _ratio(c.rate_hz, rec_rate, "rate_hz / record_rate_hz")
    if S % rec:
        raise ValueError(f"the record period ({rec} steps) must divide the steps per desired sample ({S})")
    limit = MOTOR_LAG_STABILITY[c.integrator]
    if c.motor_tau_s > 0 and h > limit * c.motor_tau_s:
        raise ValueError(f"motor_tau_s = {c.motor_tau_s:g} s is too short for {c.integrator} at {c.rate_hz:g} Hz "
                         f"(explicit stability needs tau >= {h / limit:.3g} s; raise rate_hz)")
    return dict(S=S, h=h, n_steps=n_steps, ctrl_every=ctrl, rec_every=rec, latency=int(round(c.mocap.latency_s / h)))


def _ratio(a: float, b: float, what: str) -> int:
    r = a / b
    n = int(round(r))
    if n < 1 or abs(r - n) > 1e-6 * max(1.0, r):
        raise ValueError(f"{what}: {a:g} / {b:g} = {r:g} must be a positive integer")
    return n


@dataclass(frozen=True)
class RolloutBatch:
    """B simulated rollouts.

    Attributes
    ----------
    time_s : (T,)            record times, s (t0 of the trajectory first).
    q : (B, T, 13)           states at the record times (NaN after a divergence), QUADROTOR_STATE
                             (the differential drive: (B, T, 3), DIFF_DRIVE_STATE).
    u : (B, T, 4)            inputs applied at the record times (clipped; the motor state with lag), (rad/s)²
                             (the differential drive: (B, T, 2) wheel speeds, rad/s).
    sample_index : (N,)      record index of each desired sample time (for tubes).
    n_saturated : (B,)       controller commands outside [u_min, u_max].
    first_saturation_s : (B,)  time of the first one, s (NaN: none).
    u_min_commanded, u_max_commanded : (B,)  extreme raw commands, (rad/s)².
    diverged : (B,) bool     the state left the finite range.
    ring_caught_s : (B, R)   time each ring was caught, s (NaN: not caught).
    ring_miss_m : (B, R)     smallest distance of the perch tip to a ring's centre when crossing its plane, m (inf: never).
    bodies_final : (B, BODY_SIZE)   the bodies at the end (caught rings included), :data:`~flightsamp.sim.rigid_body.BODY_FIELDS`
        (the differential drive: (B, 2) [r, d]).
    xi : (B, T, 3) or None   controller states at the record times (the differential drive's DFL ξ; None for Lee).
    """

    time_s: np.ndarray
    q: np.ndarray
    u: np.ndarray
    sample_index: np.ndarray
    n_saturated: np.ndarray
    first_saturation_s: np.ndarray
    u_min_commanded: np.ndarray
    u_max_commanded: np.ndarray
    diverged: np.ndarray
    ring_caught_s: np.ndarray
    ring_miss_m: np.ndarray
    bodies_final: np.ndarray
    xi: np.ndarray | None = None

    @property
    def saturated(self) -> np.ndarray:
        return self.n_saturated > 0

    @property
    def q_samples(self) -> np.ndarray:
        """States at the desired sample times, (B, N, n_q)."""
        return self.q[:, self.sample_index]


class Simulator:
    """Closed loop of one vehicle: nominal parameters, gains, input limits, rings, integration settings.

    Parameters
    ----------
    nominal : QuadrotorParams   p_n, what the controller knows.
    gains : LeeGains
    config : SimConfig
    u_min, u_max : float or (4,)   input limits, (rad/s)² (default 0, 10 000 as §6.2.1).
    rings : sequence of Ring (mission rings) and ``perch`` (Perch) for ring catching.
    """

    def __init__(self, nominal: QuadrotorParams, gains: LeeGains | None = None, config: SimConfig | None = None, *,
                 u_min=0.0, u_max=10000.0, rings=(), perch=None):
        self.nominal = nominal
        self.gains = gains or LeeGains()
        self.config = config or SimConfig()
        self.u_min = np.broadcast_to(np.asarray(u_min, dtype=float), (4,)).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=float), (4,)).copy()
        if rings and perch is None:
            raise ValueError("ring catching needs the perch")
        self.rings = tuple(rings)
        self.perch = perch
        self._k = kernels.build()

    @classmethod
    def from_mission(cls, mission, gains: LeeGains | None = None, config: SimConfig | None = None, nominal=None) -> Simulator:
        """Simulator of a :class:`~flightsamp.worlds.schema.Mission` (its p_n, gains, limits, rings, perch)."""
        if mission.system != QUADROTOR.name:
            raise ValueError(f"the SIL simulator flies quadrotors; mission {mission.name} is {mission.system}")
        unc = mission.uncertainty
        names = unc.parameter_names
        nominal = nominal or mission.params.with_values(names, [unc.nominal[unc.names.index(n)] for n in names])
        return cls(nominal, gains or mission.controller_gains(), config, u_min=mission.input_limits.u_min,
                   u_max=mission.input_limits.u_max, rings=mission.rings, perch=mission.robot.perch)

    # ------------------------------------------------------------------ helpers
    def bodies_from_params(self, params) -> np.ndarray:
        """Body vectors (B, BODY_SIZE) of a list of QuadrotorParams."""
        return np.stack([body_vector(p) for p in params])

    def bodies_from_draws(self, names, P) -> np.ndarray:
        """Body vectors (B, BODY_SIZE) with the uncertain parameters ``names`` set to the rows of ``P`` (B, n_p);
        initial-state offsets among ``names`` are left to :meth:`initial_states`."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        cols = [i for i, n in enumerate(names) if n not in INITIAL_OFFSET_NAMES]
        names = [names[i] for i in cols]
        return np.stack([body_vector(self.nominal.with_values(names, p[cols])) for p in P])

    def initial_states(self, desired: DesiredTrajectory, names, P) -> np.ndarray:
        """Initial states (B, 13): :meth:`initial_state` moved by the initial-state offsets among ``names``
        (``x0 … wz0``, as :meth:`ClosedLoop.apply_offsets <flightsamp.sensitivity.closed_loop.ClosedLoop.apply_offsets>`)."""
        return initial_states_with_offsets(quadrotor_lee(), self.initial_state(desired), names, P)

    def initial_state(self, desired: DesiredTrajectory) -> np.ndarray:
        """The state on the first desired sample (as the core engine's S₀): hover-consistent attitude, ω = 0."""
        return quadrotor_state_from_desired(desired.samples[0], self.nominal)

    def hover_states(self, desired: DesiredTrajectory, bodies: np.ndarray, duration_s: float = 10.0) -> np.ndarray:
        """States (B, 13) after ``duration_s`` (s) of hover on the first desired sample (its velocity, acceleration
        and yaw rate set to 0) from :meth:`initial_state`, each body flying its own closed loop (this simulator's
        integration and controller settings, no hold, no mocap errors, no rings): the hover equilibrium a constant
        disturbance or parameter error of the body holds at the start, as the settled sources of the calibrated tubes
        assume (:func:`~flightsamp.calibration.sources.settled_conditions`, 10 s there too: the thesis's gains settle
        in about 3 s). A body whose hover does not settle ends where it is after ``duration_s`` (NaN if it diverged)."""
        lay = desired.layout
        q0 = desired.samples[0].copy()
        for k in ("vel", "acc", "yaw_rate"):
            q0[lay[k]] = 0.0
        dt = float(desired.dt_s)
        n = max(2, int(round(duration_s / dt)))
        hover = DesiredTrajectory(np.repeat(q0[None], n, axis=0), dt, lay, desired.t0_s - n * dt)
        sim = Simulator(self.nominal, self.gains, replace(self.config, hold_s=0.0, mocap=MocapModel()),
                        u_min=self.u_min, u_max=self.u_max)
        return sim.run(hover, bodies).q[:, -1].copy()

    def settled_initial_states(self, desired: DesiredTrajectory, names, P, settled, duration_s: float = 10.0) -> np.ndarray:
        """Initial states (B, 13) of draws ``P`` (B, n_p) of the sources ``names``: the hover equilibrium
        (:meth:`hover_states`) of the body with only the ``settled`` sources at their drawn values (the others at the
        nominal), then moved by the initial-state offsets among ``names`` (:meth:`initial_states`): the start of the
        calibrated tubes, whose settled sensitivities start at ∂q*/∂d and the others at the root conditions."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        names = list(names)
        held = P.copy()
        for i, n in enumerate(names):
            if n not in settled and n not in INITIAL_OFFSET_NAMES:
                held[:, i] = getattr(self.nominal, n)
        X0 = self.hover_states(desired, self.bodies_from_draws(names, held), duration_s)
        return initial_states_with_offsets(quadrotor_lee(), X0, names, P)

    def grid(self, desired: DesiredTrajectory) -> dict:
        """Step counts of a run: steps per sample S, steps, controller and record periods (in steps)."""
        return run_grid(self.config, desired)

    def noise_sigmas(self) -> np.ndarray:
        """Standard deviations of the mocap noise channels (12: position, velocity, attitude, ω)."""
        return self.config.mocap.sigmas()

    # ------------------------------------------------------------------ run
    def run(self, desired: DesiredTrajectory, bodies: np.ndarray, *, ring_mass_kg=None, x0=None,
            rng: np.random.Generator | None = None, noise=None) -> RolloutBatch:
        """Simulate B rollouts along ``desired``.

        Parameters
        ----------
        desired : DesiredTrajectory (QUADROTOR_DESIRED).
        bodies : (B, BODY_SIZE) true bodies (disturbances included) (:meth:`bodies_from_draws`).
        ring_mass_kg : (B, R) mass of each ring per rollout, kg (default: the middle of each ring's range).
        x0 : (13,) or (B, 13) initial states (default :meth:`initial_state`).
        rng : Generator for the mocap noise (required when the mocap model is noisy), or
        noise : (B, ticks, 12) pre-drawn noise (overrides ``rng``).
        """
        if desired.layout.name != QUADROTOR_DESIRED.name:
            raise ValueError(f"the quadrotor simulator tracks {QUADROTOR_DESIRED.name}, got {desired.layout.name}")
        bodies = np.ascontiguousarray(np.atleast_2d(bodies), dtype=float)
        if bodies.shape[1] != BODY_SIZE or not np.all(np.isfinite(bodies)):
            raise ValueError(f"bodies must be a finite (B, {BODY_SIZE}) array, got {bodies.shape}")
        B = len(bodies)
        g = self.grid(desired)
        x0 = self.initial_state(desired) if x0 is None else np.asarray(x0, dtype=float)
        X0 = np.ascontiguousarray(np.broadcast_to(x0, (B, 13)), dtype=float)
        R = len(self.rings)
        rings = np.array([[*r.center_m, *r.normal, r.inner_radius_m] for r in self.rings], dtype=float).reshape(R, 7)
        if ring_mass_kg is None:
            ring_mass_kg = np.broadcast_to([0.5 * (r.mass_kg[0] + r.mass_kg[1]) for r in self.rings], (B, R))
        ring_mass = np.ascontiguousarray(np.broadcast_to(np.asarray(ring_mass_kg, dtype=float), (B, R)))
        tip = self.perch.tip_body_m if self.perch is not None else np.zeros(3)
        c = self.config
        n_ticks = 0 if g["ctrl_every"] == 0 else g["n_steps"] // g["ctrl_every"] + 1
        if noise is None and c.mocap.noisy:
            if rng is None:
                raise ValueError("a noisy mocap model needs an np.random.Generator (rng)")
            noise = rng.standard_normal((B, n_ticks, 12)) * c.mocap.sigmas()
        noise = np.zeros((B, 0, 12)) if noise is None else np.ascontiguousarray(noise, dtype=float)
        n_rec = g["n_steps"] // g["rec_every"] + 1
        out_x = np.full((B, n_rec, 13), np.nan)
        out_u = np.full((B, n_rec, 4), np.nan)
        info = np.zeros((B, len(kernels.INFO_FIELDS)))
        ring_step = np.full((B, R), -1, dtype=np.int64)
        ring_miss = np.full((B, R), np.inf)
        body_out = np.empty_like(bodies)
        pn = self.nominal.vector(kernels.PN_FIELDS)
        k = np.asarray(self.gains.vector(), dtype=float)
        args = (g["S"], g["n_steps"], g["h"], c.integrator == "rk4", g["ctrl_every"], c.clip_inputs)
        tail = (pn, k, self.u_min, self.u_max, float(c.motor_tau_s))
        out_xi = np.empty((B, n_rec, 0))   # the Lee controller has no state
        if B == 1:
            self._k.rollout(X0[0], desired.samples, *args, bodies[0], *tail, noise[0], g["latency"], g["rec_every"], out_x[0],
                            out_xi[0], out_u[0], info[0], (rings, ring_mass[0], tip, ring_step[0], ring_miss[0], body_out[0]))
        else:
            self._k.rollouts(X0, desired.samples, *args, bodies, *tail, noise, g["latency"], g["rec_every"], out_x, out_xi,
                             out_u, info, (rings, ring_mass, tip, ring_step, ring_miss, body_out))
        h = g["h"]
        t = desired.t0_s + h * g["rec_every"] * np.arange(n_rec)
        step_s = lambda s: np.where(s >= 0, desired.t0_s + h * s, np.nan)  # noqa: E731
        return RolloutBatch(
            time_s=t, q=out_x, u=out_u,
            sample_index=np.arange(len(desired)) * (g["S"] // g["rec_every"]),
            n_saturated=info[:, 0].astype(np.int64), first_saturation_s=step_s(info[:, 1]),
            u_min_commanded=info[:, 2], u_max_commanded=info[:, 3], diverged=info[:, 4] >= 0,
            ring_caught_s=step_s(ring_step.astype(float)), ring_miss_m=ring_miss, bodies_final=body_out,
        )


__all__ = ["MocapModel", "RolloutBatch", "SimConfig", "Simulator", "QUADROTOR_STATE"]
