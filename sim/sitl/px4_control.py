"""A PX4-like cascaded multicopter controller for the SIL vehicle's position mode (``VehicleModel.position_controller
= "px4"``): what PX4's own controllers do with an offboard SET_POSITION_TARGET_LOCAL_NED, so the bridge's tracking
monitor can be judged against PX4's lag rather than against the Lee controller the tubes were computed for.

Structure and default gains from PX4 v1.15 (``src/modules/mc_pos_control/PositionControl/PositionControl.cpp`` and
``mc_pos_control_params.c``; ``mc_att_control``; ``mc_rate_control``), world ENU here:

- position P: v_sp = v_ff + K_p (p_sp − p), K_p = (MPC_XY_P 0.95, 0.95, MPC_Z_P 1.0); |v_sp,xy| ≤ MPC_XY_VEL_MAX
  12 m/s, v_sp,z in [−MPC_Z_VEL_MAX_DN 1.5, MPC_Z_VEL_MAX_UP 3] m/s;
- velocity PID: a_sp = a_ff + K_v e_v + K_i ∫e_v − K_d v̇, K_v = (MPC_XY_VEL_P_ACC 1.8, 1.8, MPC_Z_VEL_P_ACC 4),
  K_i = (0.4, 0.4, 2), K_d = (0.2, 0.2, 0) (the D term on the measured acceleration, as PX4);
- thrust: direction a_sp + g e_z tilt-limited to MPC_TILTMAX_AIR 45°, collective thrust keeping the vertical
  component (PX4's priority), attitude from it and the yaw setpoint;
- attitude P on the quaternion error (MC_ROLL_P, MC_PITCH_P 6.5, MC_YAW_P 2.8), rates limited to MC_ROLLRATE_MAX,
  MC_PITCHRATE_MAX 220°/s and MC_YAWRATE_MAX 200°/s, plus the yaw-rate feedforward;
- rate loop: PX4's MC_*RATE_* gains act on normalised torque and their bandwidth depends on the airframe; here the
  rate loop is a first-order loop of ``rate_bandwidth`` (25, 25, 15) rad/s on the nominal inertia (an assumption,
  typical of a tuned small quadrotor), τ = J α_d + ω × Jω.

All loops run at the physics rate (PX4 runs rates at the IMU rate, attitude ≈ 250 Hz, position at the estimator's
50–100 Hz: the position loop here is a little faster than PX4's, so the lag it shows is a lower bound). The
controller knows the nominal parameters only (mass, inertia, allocation), as the SIL vehicle's Lee controller does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightsamp.control.rotations import quaternion_of_axes
from flightsamp.dynamics.quadrotor import allocation_inverse, rotation_matrix


@dataclass(frozen=True)
class Px4Gains:
    """PX4 v1.15's multicopter defaults (names in the module docstring); SI units, world ENU axes (x, y, z)."""

    pos_p: tuple = (0.95, 0.95, 1.0)
    vel_p: tuple = (1.8, 1.8, 4.0)
    vel_i: tuple = (0.4, 0.4, 2.0)
    vel_d: tuple = (0.2, 0.2, 0.0)
    xy_vel_max_m_s: float = 12.0
    z_vel_max_up_m_s: float = 3.0
    z_vel_max_dn_m_s: float = 1.5
    tilt_max_rad: float = math.radians(45.0)
    att_p: tuple = (6.5, 6.5, 2.8)
    rate_max_rad_s: tuple = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    rate_bandwidth: tuple = (25.0, 25.0, 15.0)
    int_limit_m_s2: float = 5.0   # the velocity integral's bound (acceleration, m/s²)


class Px4Cascade:
    """The cascade of the module docstring on a QUADROTOR_STATE ``x`` (13) and a QUADROTOR_DESIRED ``qd`` (11), world
    ENU, body FLU; :meth:`command` returns the four squared rotor speeds ((rad/s)², unclipped) for one period ``h_s``."""

    def __init__(self, nominal, h_s: float, gains: Px4Gains | None = None):
        self.pn, self.h, self.g = nominal, float(h_s), gains or Px4Gains()
        self.reset()

    def reset(self) -> None:
        """On the ground, disarmed: the integrator and the derivative's memory cleared."""
        self.integral = np.zeros(3)
        self._prev_vel = None

    def command(self, x, qd) -> tuple:
        g, pn = self.g, self.pn
        pos, vel = np.asarray(x[0:3], float), np.asarray(x[3:6], float)
        qd = np.asarray(qd, float)
        v_sp = qd[3:6] + np.asarray(g.pos_p) * (qd[0:3] - pos)
        n_xy = math.hypot(v_sp[0], v_sp[1])
        if n_xy > g.xy_vel_max_m_s:
            v_sp[0:2] *= g.xy_vel_max_m_s / n_xy
        v_sp[2] = min(max(v_sp[2], -g.z_vel_max_dn_m_s), g.z_vel_max_up_m_s)
        e_v = v_sp - vel
        vel_dot = np.zeros(3) if self._prev_vel is None else (vel - self._prev_vel) / self.h
        self._prev_vel = vel.copy()
        a_sp = qd[6:9] + np.asarray(g.vel_p) * e_v + self.integral - np.asarray(g.vel_d) * vel_dot
        self.integral = np.clip(self.integral + np.asarray(g.vel_i) * e_v * self.h, -g.int_limit_m_s2, g.int_limit_m_s2)
        # thrust direction, tilt-limited; collective thrust from the vertical component
        t = a_sp + np.array((0.0, 0.0, pn.g))
        if t[2] <= 1e-3:
            t[2] = 1e-3
        b3 = t / np.linalg.norm(t)
        tilt = math.acos(min(1.0, b3[2]))
        if tilt > g.tilt_max_rad:
            h = math.hypot(b3[0], b3[1])
            s = math.sin(g.tilt_max_rad) / h
            b3 = np.array((b3[0] * s, b3[1] * s, math.cos(g.tilt_max_rad)))
        f = max(pn.m * t[2] / b3[2], 0.0)
        heading = np.array((math.cos(qd[9]), math.sin(qd[9]), 0.0))
        b2 = np.cross(b3, heading)
        b2 /= np.linalg.norm(b2)
        b1 = np.cross(b2, b3)
        q_d = quaternion_of_axes(tuple(b1), tuple(b2), tuple(b3))
        # attitude P on q_e = q⁻¹ ⊗ q_d (body frame), rates limited, yaw-rate feedforward
        w, a, b, c = (float(v) for v in x[6:10])
        dw, dx, dy, dz = q_d
        ew = w * dw + a * dx + b * dy + c * dz
        ex = w * dx - a * dw - b * dz + c * dy
        ey = w * dy + a * dz - b * dw - c * dx
        ez = w * dz - a * dy + b * dx - c * dw
        sgn = 1.0 if ew >= 0.0 else -1.0
        R = rotation_matrix((w, a, b, c))
        ff = qd[10] * np.array((R[2][0], R[2][1], R[2][2]))   # world yaw rate in body axes (Rᵀ e_z)
        rate_sp = 2.0 * sgn * np.asarray(g.att_p) * np.array((ex, ey, ez)) + ff
        rate_sp = np.clip(rate_sp, -np.asarray(g.rate_max_rad_s), np.asarray(g.rate_max_rad_s))
        om = np.asarray(x[10:13], float)
        J = np.array((pn.J_x, pn.J_y, pn.J_z))
        alpha = np.asarray(g.rate_bandwidth) * (rate_sp - om)
        tau = J * alpha + np.cross(om, J * om)
        return allocation_inverse(f, tuple(tau), pn.l, pn.k_f, pn.k_tau)
