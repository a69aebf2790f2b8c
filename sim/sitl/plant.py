"""The SIL vehicle's physics and onboard controllers, one step at a time.

Physics: the simulator's rigid body (:func:`flightsamp.sim.rigid_body.dynamics`, true parameters, full inertia; evaluated by its
compiled trace in :mod:`flightsamp.sim.kernels`, bit-identical to it and cheap enough that a 2× clock leaves the cores to the
bridge; ``tools/bench/sim.py`` prints the step time)
integrated with RK4 at ``rate_hz`` (500 Hz), inputs clipped to [u_min, u_max], optional first-order motor lag, a flat ground at
z = 0 (the vehicle rests on it until the thrust lifts it). The onboard controllers know only the nominal parameters:

- position (offboard position setpoints, hold, land): the full Lee controller
  (:func:`flightsamp.control.lee.lee_control`) with the vehicle's gains — not PX4's cascaded PID, so position-mode
  flights in SIL fly the controller the tubes were computed for; or, with ``position_controller = "px4"``, a
  PX4-like cascade (:mod:`flightsamp.sim.sitl.px4_control`: PX4 v1.15's default gains) to see PX4's own lag;
- attitude (offboard attitude/thrust setpoints): the Lee inner loop (:func:`flightsamp.control.lee.lee_inner`),
  thrust f = thrust_norm · f_max, f_max = k_f,n Σ u_max.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from flightsamp.sim import kernels
from flightsamp.sim.rigid_body import body_vector

from flightsamp.bridge.attitude import max_thrust_n
from flightsamp.control.lee import LeeGains, lee_control, lee_inner
from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.dynamics.quadrotor import hover_state


@dataclass(frozen=True)
class VehicleModel:
    """What the SIL vehicle is.

    Attributes
    ----------
    nominal : QuadrotorParams   what the onboard controllers know (p_n).
    true : QuadrotorParams      the simulated body (default: p_n).
    gains : LeeGains            onboard Lee gains.
    u_min, u_max : input limits, (rad/s)².
    motor_tau_s : first-order motor lag, s (0: none).
    rate_hz : physics and controller rate, Hz.
    position_controller : "lee" (the plan's controller) or "px4" (:class:`flightsamp.sim.sitl.px4_control.Px4Cascade`).
    """

    nominal: QuadrotorParams = field(default_factory=QuadrotorParams)
    true: QuadrotorParams | None = None
    gains: LeeGains = field(default_factory=LeeGains)
    u_min: float = 0.0
    u_max: float = 10000.0
    motor_tau_s: float = 0.0
    rate_hz: float = 500.0
    position_controller: str = "lee"

    def __post_init__(self):
        if self.position_controller not in ("lee", "px4"):
            raise ValueError(f"position_controller must be 'lee' or 'px4', got {self.position_controller!r}")

    @property
    def body(self) -> QuadrotorParams:
        return self.true or self.nominal

    @property
    def f_max_n(self) -> float:
        return max_thrust_n(self.nominal, self.u_max)

    @classmethod
    def randomised(cls, uncertainty, rng: np.random.Generator, **kw) -> VehicleModel:
        """A vehicle whose true parameters are drawn inside the δp ellipsoid (as the Monte Carlo simulator does)."""
        nominal = kw.pop("nominal", None) or QuadrotorParams()
        p = uncertainty.sample_ellipsoid(rng, 1)[0]
        return cls(nominal=nominal, true=nominal.with_values(uncertainty.names, p), **kw)


class Plant:
    """State, motors and one RK4 step of the SIL vehicle (world ENU, body FLU, QUADROTOR_STATE)."""

    def __init__(self, model: VehicleModel, position_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0):
        self.model = model
        self.b = tuple(body_vector(model.body).tolist())
        self._b_arr = np.array(self.b)
        self._plant = kernels.build().plant   # compiled (cached on disk); called once below, before the first step
        self.pn = model.nominal
        self.k = tuple(model.gains.vector().tolist())
        self.h = 1.0 / model.rate_hz
        self.x = hover_state(position_m, yaw_rad)
        self.w = np.zeros(4)          # motor state (squared speeds)
        self.u_cmd = np.zeros(4)
        self.t = 0.0
        self.on_ground = position_m[2] <= 0.0
        self._px4 = None
        if model.position_controller == "px4":
            from flightsamp.sim.sitl.px4_control import Px4Cascade

            self._px4 = Px4Cascade(self.pn, self.h)
        self._f(self.x, self.w)

    # -------------------------------------------------------------- controllers
    def position_command(self, qd) -> np.ndarray:
        if self._px4 is not None:
            return np.asarray(self._px4.command(self.x, qd), dtype=float)
        return np.asarray(lee_control(tuple(self.x), tuple(qd), self.pn, self.k), dtype=float)

    def attitude_command(self, quat_d, thrust_norm: float, rates_d=None) -> np.ndarray:
        from flightsamp.dynamics.quadrotor import rotation_matrix

        Rd = rotation_matrix(tuple(quat_d))
        om = self.x[10:13] if rates_d is None else self.x[10:13] - np.asarray(rates_d)
        g = self.model.gains
        return np.asarray(lee_inner(self.x[6:10], om, Rd, thrust_norm * self.model.f_max_n, self.pn, g.k_R, g.k_omega), dtype=float)

    # -------------------------------------------------------------- physics
    def _f(self, x, w):
        xdot = np.empty(13)
        self._plant(self._b_arr, np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(w, dtype=float), xdot)
        return xdot

    def step(self, u_cmd) -> None:
        """Advance one period h with the command u_cmd (clipped)."""
        m = self.model
        u = np.clip(np.asarray(u_cmd, dtype=float), m.u_min, m.u_max)
        u = np.where(np.isfinite(u), u, 0.0)
        self.u_cmd = u
        h = self.h
        x, w = self.x, self.w
        if m.motor_tau_s > 0:
            tau = m.motor_tau_s
            k1 = self._f(x, w)
            l1 = (u - w) / tau
            k2 = self._f(x + 0.5 * h * k1, w + 0.5 * h * l1)
            l2 = (u - (w + 0.5 * h * l1)) / tau
            k3 = self._f(x + 0.5 * h * k2, w + 0.5 * h * l2)
            l3 = (u - (w + 0.5 * h * l2)) / tau
            k4 = self._f(x + h * k3, w + h * l3)
            l4 = (u - (w + h * l3)) / tau
            self.w = w + h / 6.0 * (l1 + 2 * l2 + 2 * l3 + l4)
        else:
            self.w = u
            k1 = self._f(x, u)
            k2 = self._f(x + 0.5 * h * k1, u)
            k3 = self._f(x + 0.5 * h * k2, u)
            k4 = self._f(x + h * k3, u)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[6:10] /= np.linalg.norm(x[6:10])
        thrust = self.b[10] * float(np.sum(self.w))
        weight = self.b[0] * self.b[13]
        if x[2] <= 0.0 and (x[5] <= 0.0 or thrust < weight):
            # on the ground: at rest, level, heading kept
            yaw = math.atan2(2 * (x[6] * x[9] + x[7] * x[8]), 1 - 2 * (x[8] ** 2 + x[9] ** 2))
            x = hover_state((x[0], x[1], 0.0), yaw)
            self.on_ground = True
        else:
            self.on_ground = False
        if not np.all(np.isfinite(x)):
            raise FloatingPointError("SIL vehicle state diverged")
        self.x = x
        self.t += h

    def rest(self) -> None:
        """Disarmed: motors off; on the ground at rest (falls if in the air)."""
        if self._px4 is not None:
            self._px4.reset()
        self.step(np.zeros(4))

    @property
    def yaw_rad(self) -> float:
        x = self.x
        return math.atan2(2 * (x[6] * x[9] + x[7] * x[8]), 1 - 2 * (x[8] ** 2 + x[9] ** 2))
