"""Identification of the onboard Lee-type controller's gains from its own logs (issue: honest tubes).

The LAAS ``nhfc`` controller of the thesis's flights logs, at 200 Hz, its errors (e_x, e_v world; e_R, e_ω
body) and the wrench it commanded (body). With eq. 3.23,

    f_z = (−K_x e_x − K_v e_v + m_c (g e₃ + a_d)) · (R e₃)        (thrust along the body z axis)
    τ   = −K_R e_R − K_ω e_ω (+ a constant bias per axis)

is linear in the unknowns (k_x, k_v, m_c) and, per axis, (k_R, k_ω, bias): least squares (bounded to
positive gains, scipy ``lsq_linear``) gives them, with the residuals as a measure of how well the Lee
structure explains the onboard controller.
The attitude R comes from the state estimate the controller used (interpolated at its time stamps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear
from scipy.spatial.transform import Rotation

from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import GRAVITY_M_S2


@dataclass(frozen=True)
class IdentifiedGains:
    """Least-squares gains of one or more flights.

    Attributes
    ----------
    gains : LeeGains  k_x, k_v (N/m, N s/m), k_R, k_ω (N m/rad, N m s/rad).
    mass_feedforward_kg : float  m_c, the mass the controller's feed-forward uses.
    torque_bias_Nm : (3,) constant torque offsets (body).
    force_rms_residual_N, torque_rms_residual_Nm : fit residuals (RMS).
    force_r2, torque_r2 : coefficient of determination of the thrust and each torque axis.
    n_samples : int
    """

    gains: LeeGains
    mass_feedforward_kg: float
    torque_bias_Nm: np.ndarray
    force_rms_residual_N: float
    torque_rms_residual_Nm: np.ndarray
    force_r2: float
    torque_r2: np.ndarray
    n_samples: int

    def as_dict(self) -> dict:
        g = self.gains
        return {
            "k_x": list(g.k_x), "k_v": list(g.k_v), "k_R": list(g.k_R), "k_omega": list(g.k_omega),
            "mass_feedforward_kg": self.mass_feedforward_kg, "torque_bias_Nm": self.torque_bias_Nm.tolist(),
            "force_rms_residual_N": self.force_rms_residual_N, "torque_rms_residual_Nm": self.torque_rms_residual_Nm.tolist(),
            "force_r2": self.force_r2, "torque_r2": self.torque_r2.tolist(), "n_samples": self.n_samples,
        }


def _controller_rows(flight, g: float):
    c = flight.controller
    st = flight.state
    if c is None or st is None:
        raise ValueError(f"flight {flight.name!r} has no controller or state log: gains cannot be identified")
    t = c.time_s
    ok = (t >= st.time_s[0]) & (t <= st.time_s[-1])
    cols = [c[k][ok] for k in ("e_pos", "e_vel", "e_rot", "e_omega", "force_body", "torque_body", "acc_d")]
    finite = np.all(np.isfinite(np.hstack(cols)), axis=1)
    t = t[ok][finite]
    e_x, e_v, e_r, e_w, f, tau, a_d = (x[finite] for x in cols)
    # attitude at the controller's time stamps: slerp of the state estimate
    from scipy.spatial.transform import Slerp

    q = st["quat"]
    rot = Slerp(st.time_s, Rotation.from_quat(np.c_[q[:, 1:], q[:, :1]]))(t)
    b3 = rot.as_matrix()[:, :, 2]  # R e₃ in world
    return e_x, e_v, e_r, e_w, f, tau, a_d, b3


def identify_gains(flights, g: float = GRAVITY_M_S2) -> IdentifiedGains:
    """Least-squares Lee gains and feed-forward mass over ``flights`` (objects with ``controller`` and
    ``state`` series, e.g. :func:`flightsamp.logs.genom.read_genom_flight`)."""
    rows = [_controller_rows(f, g) for f in flights]
    e_x, e_v, e_r, e_w, f, tau, a_d, b3 = (np.concatenate(x) for x in zip(*rows))
    n = len(f)
    if n < 50:
        raise ValueError(f"only {n} usable controller samples: too few to identify gains")
    # thrust: f_z = Σ_i b3_i (−k_x,i e_x,i − k_v,i e_v,i) + m_c b3 · (g e₃ + a_d)
    ff = b3[:, 2] * g + np.einsum("ni,ni->n", b3, a_d)
    A = np.column_stack([-b3 * e_x, -b3 * e_v, ff])
    # bounded least squares: gains and mass stay positive where the tilt excites x/y poorly (short flights)
    sol = lsq_linear(A, f[:, 2], bounds=(np.full(7, 1e-3), np.full(7, np.inf))).x
    res_f = f[:, 2] - A @ sol
    k_R, k_w, bias, res_t, r2_t = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    for i in range(3):
        At = np.column_stack([-e_r[:, i], -e_w[:, i], np.ones(n)])
        s = lsq_linear(At, tau[:, i], bounds=([1e-4, 1e-5, -np.inf], [np.inf, np.inf, np.inf])).x
        k_R[i], k_w[i], bias[i] = s
        r = tau[:, i] - At @ s
        res_t[i] = np.sqrt(np.mean(r**2))
        r2_t[i] = 1 - np.var(r) / max(np.var(tau[:, i]), 1e-30)
    gains = LeeGains(tuple(sol[0:3]), tuple(sol[3:6]), tuple(k_R), tuple(k_w))
    return IdentifiedGains(
        gains=gains, mass_feedforward_kg=float(sol[6]), torque_bias_Nm=bias,
        force_rms_residual_N=float(np.sqrt(np.mean(res_f**2))), torque_rms_residual_Nm=res_t,
        force_r2=float(1 - np.var(res_f) / max(np.var(f[:, 2]), 1e-30)), torque_r2=r2_t, n_samples=n,
    )
