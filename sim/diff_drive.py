"""The SIL differential-drive simulator: batched closed-loop rollouts with the true (drawn) wheel radius and axle.

>>> from flightsamp.examples import diff_drive_slalom
>>> from flightsamp.dynamics.params import DiffDriveParams
>>> sim = DiffDriveSimulator(DiffDriveParams())
>>> res = sim.run(diff_drive_slalom(20), sim.bodies_from_params([DiffDriveParams()]))
>>> res.q.shape[0], res.q.shape[2], bool(res.saturated[0])
(1, 3, False)

What is simulated: the unicycle kinematics of :mod:`flightsamp.dynamics.diff_drive` (eq. 3.10–3.11) with the
*true* parameters p = [r, d] of each rollout (wheel radius r, m; d, m, with ω = r (ω_r − ω_l) / (2 d), i.e.
half the wheel track; nominal 0.1 m and 0.4 m, δp 3 %, thesis §4.1.5.1), driven by the DFL controller of
:mod:`flightsamp.control.dfl` (eq. 3.12–3.14) on the *nominal* parameters p_n and the gains [k_p, k_v, k_i].
Both are traced from those readable modules into numba code, as :mod:`flightsamp.sim.kernels` does for the quadrotor, so
the simulator and the core engine share one model.

Numerics (per rollout, the same settings and the same driver as the quadrotor, :mod:`flightsamp.sim.rollout_driver`,
:class:`~flightsamp.sim.simulator.SimConfig`):

- RK4 (or explicit Euler) at ``rate_hz`` (500 Hz), the desired state linearly interpolated between samples;
- the controller at ``controller_rate_hz`` with zero-order hold of the wheel commands; its internal state
  ξ = [ξ_v, ξ_x, ξ_y] is advanced by one explicit Euler step of its own period at every tick (a digital
  controller's integrators). ``controller_rate_hz=None`` evaluates the controller at every stage and
  integrates [q, ξ] together: the core engine's continuous-time closed loop;
- wheel commands clipped to [u_min, u_max] (rad/s, the mission's ``[inputs]``, ±60 rad/s by default); every
  command outside counts as saturation, which fails the rollout;
- optional first-order wheel lag u̇ = (u_cmd − u)/τ;
- optional mocap latency (whole steps) and white noise on x, y (``pos_sigma_m``) and θ (``att_sigma_rad``);
  the DFL reads no measured velocity, so velocity and angular-rate noise are rejected.

There is no hold at the goal (``hold_s`` must be 0): the DFL law divides by ξ_v and is singular at rest, and
Dubins plans end moving (§3.2.1.2). A run covers the N desired samples, t0 … t0 + N dt, as the core engine.
"""

from __future__ import annotations

import logging
from dataclasses import fields
from types import ModuleType

import numpy as np
from flightsamp.sim import kernels as _quad_kernels
from flightsamp.sim import rollout_driver
from flightsamp.sim.simulator import RolloutBatch, SimConfig, initial_states_with_offsets, run_grid

from flightsamp.control import dfl
from flightsamp.control.dfl import DFLGains
from flightsamp.dynamics import diff_drive
from flightsamp.dynamics.params import INITIAL_OFFSET_NAMES, DiffDriveParams
from flightsamp.layout import DIFF_DRIVE_DESIRED
from flightsamp.sensitivity.autodiff import TRACE_MATH, Tape, emit
from flightsamp.sensitivity.codegen import ModuleCache, cache_dir, digest, load_generated, read_sources
from flightsamp.systems.diff_drive import DIFF_DRIVE, diff_drive_dfl, diff_drive_state_from_desired
from flightsamp.trajectory import DesiredTrajectory

log = logging.getLogger(__name__)

GENERATOR_VERSION = "1"
FASTMATH = _quad_kernels.FASTMATH  # strict IEEE: the same seed gives the same report on every executor
#: Fields of the body (true parameters) and of the nominal vector the controller reads.
BODY_FIELDS = tuple(f.name for f in fields(DiffDriveParams))
#: Columns of the per-rollout info array (:data:`flightsamp.sim.rollout_driver.INFO_FIELDS`).
INFO_FIELDS = rollout_driver.INFO_FIELDS
#: Mocap noise channels, in order: x, y (m), θ (rad).
NOISE_CHANNELS = ("x", "y", "theta")

_MODEL = '''

@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def desired_at(qd, i, c, S, qi):
    # q_d at time (i + c) h, h = dt / S: linear interpolation of the samples (the last one held past the end).
    n = qd.shape[0]
    k = i // S
    if k >= n:
        for j in range(ND):
            qi[j] = qd[n - 1, j]
        return
    kb = k + 1 if k + 1 < n else k
    fr = ((i % S) + c) / S
    for j in range(ND):
        qi[j] = qd[k, j] + fr * (qd[kb, j] - qd[k, j])


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def controller(pn, k, y, xi, qi, xid, u):
    control(pn, k, y, xi, qi, xid, u)


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def measure(y, nz):
    # Mocap noise on x, y, theta.
    for j in range(NX):
        y[j] += nz[j]


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def start(x, b, ext, aux):
    pass


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def post_step(x, xi, b, i, ext, aux):
    finite = True
    for j in range(NX):
        if not (x[j] == x[j]) or abs(x[j]) > 1e12:
            finite = False
    for j in range(NXI):
        if not (xi[j] == xi[j]) or abs(xi[j]) > 1e12:
            finite = False
    return finite


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def finish(b, ext):
    pass


@numba.njit(cache=True, nogil=True, error_model="numpy", fastmath=FASTMATH)
def ext_at(ext, bi):
    return (ext[0][bi],)
'''


def generate_source() -> str:
    """Python source of the diff-drive simulator kernels (traced plant and DFL controller, then the driver)."""
    tape = Tape()
    b = _quad_kernels._Rec(tape, "b", BODY_FIELDS)
    x = [tape.input(f"x[{i}]", True) for i in range(3)]
    u = [tape.input(f"u[{i}]", True) for i in range(2)]
    xdot = diff_drive.dynamics(x, u, b, TRACE_MATH)
    plant = _quad_kernels._function("plant", "b, x, u, xdot", emit(tape, [(f"xdot[{i}]", v, ()) for i, v in enumerate(xdot)], 0))
    tape = Tape()
    pn = _quad_kernels._Rec(tape, "pn", BODY_FIELDS)
    k = [tape.input(f"k[{i}]", True) for i in range(3)]
    y = [tape.input(f"y[{i}]", True) for i in range(3)]
    xi = [tape.input(f"xi[{i}]", True) for i in range(3)]
    qi = [tape.input(f"qi[{i}]", True) for i in range(DIFF_DRIVE_DESIRED.size)]
    xi_dot, uc = dfl.dfl_control(y, xi, qi, pn, k, TRACE_MATH)
    outs = [(f"xid[{i}]", v, ()) for i, v in enumerate(xi_dot)] + [(f"u[{i}]", v, ()) for i, v in enumerate(uc)]
    control = _quad_kernels._function("control", "pn, k, y, xi, qi, xid, u", emit(tape, outs, 0))
    header = (
        f'"""Generated by flightsamp.sim.diff_drive (v{GENERATOR_VERSION}) from flightsamp/dynamics/diff_drive.py and '
        'flightsamp/control/dfl.py. Do not edit."""\nimport math\n\nimport numba\nimport numpy as np\n\n'
        f"NX = 3\nNXI = 3\nNU = 2\nND = {DIFF_DRIVE_DESIRED.size}\nNAUX = 0\nFASTMATH = {FASTMATH!r}\n\n\n"
    )
    return header + plant + "\n\n" + control + _MODEL + rollout_driver.DRIVER


_modules = ModuleCache()


def build() -> ModuleType:
    """The compiled diff-drive simulator module (generated once per model version, cached on disk)."""
    return _modules.get("dd", _build)


def _build() -> ModuleType:
    from flightsamp.sensitivity import autodiff

    sources = (diff_drive.__file__, dfl.__file__, autodiff.__file__, rollout_driver.__file__, __file__)
    path = cache_dir() / f"sim_diff_drive_{digest(GENERATOR_VERSION + repr(FASTMATH) + read_sources(sources))}.py"
    return load_generated(path, generate_source, "flightsamp_sim")


class DiffDriveSimulator:
    """Closed loop of one differential-drive robot: nominal parameters, DFL gains, wheel-speed limits, settings.

    Parameters
    ----------
    nominal : DiffDriveParams   p_n, what the controller knows.
    gains : DFLGains
    config : SimConfig   (``hold_s`` must be 0; mocap: ``pos_sigma_m``, ``att_sigma_rad``, ``latency_s`` only).
    u_min, u_max : float or (2,)   wheel-speed limits [ω_r, ω_l], rad/s (default ±60 rad/s, §4.1.5.1).
    """

    n_state = 3

    def __init__(self, nominal: DiffDriveParams, gains: DFLGains | None = None, config: SimConfig | None = None, *,
                 u_min=-60.0, u_max=60.0):
        self.nominal = nominal
        self.gains = gains or DFLGains()
        self.config = config or SimConfig()
        c = self.config
        if c.hold_s > 0:
            raise ValueError("the diff-drive simulator has no hold at the goal (hold_s must be 0): "
                             "the DFL controller is singular at rest")
        if c.mocap.vel_sigma_m_s > 0 or c.mocap.omega_sigma_rad_s > 0:
            raise ValueError("the DFL controller reads no measured velocity: vel_sigma_m_s and omega_sigma_rad_s must be 0")
        self.u_min = np.broadcast_to(np.asarray(u_min, dtype=float), (2,)).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=float), (2,)).copy()
        if not np.all(self.u_min < self.u_max):
            raise ValueError(f"wheel-speed limits need u_min < u_max, got {self.u_min}, {self.u_max}")
        self.rings = ()
        self._k = build()

    @classmethod
    def from_mission(cls, mission, gains: DFLGains | None = None, config: SimConfig | None = None, nominal=None) -> DiffDriveSimulator:
        """Simulator of a diff-drive :class:`~flightsamp.worlds.schema.Mission` (its p_n, gains, wheel limits)."""
        if mission.system != DIFF_DRIVE.name:
            raise ValueError(f"mission {mission.name} is {mission.system}, not diff_drive")
        unc = mission.uncertainty
        names = unc.parameter_names
        nominal = nominal or mission.params.with_values(names, [unc.nominal[unc.names.index(n)] for n in names])
        return cls(nominal, gains or mission.controller_gains(), config, u_min=mission.input_limits.u_min,
                   u_max=mission.input_limits.u_max)

    # ------------------------------------------------------------------ helpers
    def bodies_from_params(self, params) -> np.ndarray:
        """Body vectors (B, 2) [r, d] of a list of DiffDriveParams."""
        return np.stack([p.vector(BODY_FIELDS) for p in params])

    def bodies_from_draws(self, names, P) -> np.ndarray:
        """Bodies (B, 2) with the uncertain parameters ``names`` set to the rows of ``P`` (B, n_p); initial-state
        offsets among ``names`` are left to :meth:`initial_states`."""
        P = np.atleast_2d(np.asarray(P, dtype=float))
        cols = [i for i, n in enumerate(names) if n not in INITIAL_OFFSET_NAMES]
        names = [names[i] for i in cols]
        return np.stack([self.nominal.with_values(names, p[cols]).vector(BODY_FIELDS) for p in P])

    def initial_state(self, desired: DesiredTrajectory) -> np.ndarray:
        """[x, y, θ, ξ_v, ξ_x, ξ_y] on the first desired sample, as the core engine's S₀: heading along and ξ_v equal
        to the desired velocity (the DFL law needs ξ_v ≠ 0)."""
        q0, xi0 = diff_drive_state_from_desired(desired.samples[0])
        return np.concatenate([q0, xi0])

    def initial_states(self, desired: DesiredTrajectory, names, P) -> np.ndarray:
        """Initial states (B, 6): :meth:`initial_state` with q moved by the offsets ``x0``, ``y0``, ``theta0`` among ``names``."""
        s0 = self.initial_state(desired)
        q = initial_states_with_offsets(diff_drive_dfl(), s0[:3], names, P)
        return np.concatenate([q, np.broadcast_to(s0[3:], (len(q), 3))], axis=1)

    def grid(self, desired: DesiredTrajectory) -> dict:
        """Step counts of a run (:func:`flightsamp.sim.simulator.run_grid`)."""
        return run_grid(self.config, desired)

    def noise_sigmas(self) -> np.ndarray:
        """Standard deviations of the mocap noise channels :data:`NOISE_CHANNELS` (x, y m; θ rad)."""
        m = self.config.mocap
        return np.array([m.pos_sigma_m, m.pos_sigma_m, m.att_sigma_rad])

    # ------------------------------------------------------------------ run
    def run(self, desired: DesiredTrajectory, bodies: np.ndarray, *, x0=None, rng: np.random.Generator | None = None,
            noise=None, ring_mass_kg=None) -> RolloutBatch:
        """Simulate B rollouts along ``desired``.

        Parameters
        ----------
        desired : DesiredTrajectory (DIFF_DRIVE_DESIRED).
        bodies : (B, 2) true [r, d], m (:meth:`bodies_from_draws`).
        x0 : (6,) or (B, 6) initial [x, y, θ, ξ_v, ξ_x, ξ_y] (default :meth:`initial_state`).
        rng : Generator for the mocap noise (required when the mocap model is noisy), or
        noise : (B, ticks, 3) pre-drawn noise on [x, y, θ] (overrides ``rng``).
        ring_mass_kg : accepted for a uniform interface with the quadrotor; must be empty.

        Returns
        -------
        RolloutBatch with q (B, T, 3) DIFF_DRIVE_STATE, xi (B, T, 3), u (B, T, 2) wheel speeds (rad/s), no rings.
        """
        if desired.layout.name != DIFF_DRIVE_DESIRED.name:
            raise ValueError(f"the diff-drive simulator tracks {DIFF_DRIVE_DESIRED.name}, got {desired.layout.name}")
        if ring_mass_kg is not None and np.size(ring_mass_kg):
            raise ValueError("the differential drive catches no rings")
        bodies = np.ascontiguousarray(np.atleast_2d(bodies), dtype=float)
        if bodies.shape[1] != len(BODY_FIELDS) or not np.all(np.isfinite(bodies)) or np.any(bodies <= 0):
            raise ValueError(f"bodies must be a positive finite (B, {len(BODY_FIELDS)}) array [r, d], got {bodies.shape}")
        B = len(bodies)
        g = self.grid(desired)
        s0 = self.initial_state(desired) if x0 is None else np.asarray(x0, dtype=float)
        S0 = np.ascontiguousarray(np.broadcast_to(s0, (B, 6)), dtype=float)
        if np.min(np.abs(S0[:, 3])) < 1e-9:
            raise ValueError("the DFL controller needs a non-zero initial speed state xi_v (singular at 0)")
        c = self.config
        n_ticks = 0 if g["ctrl_every"] == 0 else g["n_steps"] // g["ctrl_every"] + 1
        if noise is None and c.mocap.noisy:
            if rng is None:
                raise ValueError("a noisy mocap model needs an np.random.Generator (rng)")
            noise = rng.standard_normal((B, n_ticks, 3)) * self.noise_sigmas()
        noise = np.zeros((B, 0, 3)) if noise is None else np.ascontiguousarray(noise, dtype=float)
        if noise.shape[0] != B or noise.shape[2] != 3:
            raise ValueError(f"noise must have shape ({B}, ticks, 3), got {noise.shape}")
        n_rec = g["n_steps"] // g["rec_every"] + 1
        out_x = np.full((B, n_rec, 3), np.nan)
        out_xi = np.full((B, n_rec, 3), np.nan)
        out_u = np.full((B, n_rec, 2), np.nan)
        info = np.zeros((B, len(INFO_FIELDS)))
        pn = self.nominal.vector(BODY_FIELDS)
        k = np.asarray(self.gains.vector(), dtype=float)
        args = (g["S"], g["n_steps"], g["h"], c.integrator == "rk4", g["ctrl_every"], c.clip_inputs)
        tail = (pn, k, self.u_min, self.u_max, float(c.motor_tau_s))
        no_ext = np.empty((B, 0))
        if B == 1:
            self._k.rollout(S0[0], desired.samples, *args, bodies[0], *tail, noise[0], g["latency"], g["rec_every"],
                            out_x[0], out_xi[0], out_u[0], info[0], (no_ext[0],))
        else:
            self._k.rollouts(S0, desired.samples, *args, bodies, *tail, noise, g["latency"], g["rec_every"],
                             out_x, out_xi, out_u, info, (no_ext,))
        h = g["h"]
        t = desired.t0_s + h * g["rec_every"] * np.arange(n_rec)
        first = info[:, 1]
        return RolloutBatch(
            time_s=t, q=out_x, u=out_u,
            sample_index=np.arange(len(desired)) * (g["S"] // g["rec_every"]),
            n_saturated=info[:, 0].astype(np.int64), first_saturation_s=np.where(first >= 0, desired.t0_s + h * first, np.nan),
            u_min_commanded=info[:, 2], u_max_commanded=info[:, 3], diverged=info[:, 4] >= 0,
            ring_caught_s=np.zeros((B, 0)), ring_miss_m=np.zeros((B, 0)), bodies_final=bodies.copy(), xi=out_xi,
        )


__all__ = ["DiffDriveSimulator", "BODY_FIELDS", "NOISE_CHANNELS"]
