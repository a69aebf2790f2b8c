"""Physical parameters, uncertain-parameter sets and their presets.

Sources
-------
- Quadrotor nominal values: thesis §5.2.3 / §6.2.1 (m = 1.113 kg, J = (0.015, 0.015, 0.007) kg m²);
  arm length l = 0.23 m, k_f = 5.9e-4 N/(rad/s)², yaw drag k_f·k_τ = 1e-5 N m/(rad/s)²,
  g = 9.81 m/s² from the thesis's code (swasiela/CAMP_code, ``quadrotor_model_CoM.py``, ``p_aux``).
- Units of u and k_f: the thesis labels u = ω² in (rad/s)² (§3.2.2.1, Table 5.1) and we keep that label
  in names and docs. Numerically, hover needs u = m g / (4 k_f) ≈ 4 630, i.e. ω ≈ 68 per second: a
  plausible rotor speed for this 1.1 kg frame only in rev/s. The LAAS Genom3 logs of the thesis's flights
  (``data/camp-flights``, ``rotorcraft`` motor commands) hover at 69.3 Hz, u = 4 807 Hz² (window/RRTstar
  Traj_0, median), matching our u; so k_f = 5.9e-4 is N/Hz² and u_max = 10 000 is (100 Hz)². Everything in flightsamp is consistent
  with that reading (calibration compares logged Hz² with u directly); only the label follows the thesis.
- Differential drive: thesis §4.1.5.1 (r = 0.1 m, d = 0.4 m, δp = 3 %).
- δp presets: Chapter 6 (§6.2.1) and Chapter 4 (§4.1.5.2, §4.2.3).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

#: Gravitational acceleration g, m/s², along −z of the world ENU frame: the value of the thesis's code
#: (swasiela/CAMP_code, ``quadrotor_model_CoM.py``, ``p_aux``). Every default ``g`` in flightsamp is this one.
GRAVITY_M_S2 = 9.81

#: The quadrotor's model parameters that may be declared uncertain, in the thesis's order (§3.2.2.1).
QUADROTOR_UNCERTAIN_NAMES = ("m", "x_cx", "x_cy", "x_cz", "J_x", "J_y", "J_z", "k_f", "k_tau")
#: Constant external disturbances (beyond the thesis, its future work §7.2): force on the CoM (N, world
#: ENU), torque (N m, body FLU) and a linear drag coefficient (N s/m, force −c_drag v on the CoM).
QUADROTOR_DISTURBANCE_NAMES = ("f_ext_x", "f_ext_y", "f_ext_z", "tau_ext_x", "tau_ext_y", "tau_ext_z", "c_drag")
#: Initial-state offsets of the quadrotor: position (m, world), velocity (m/s, world), attitude (rad, small
#: rotations about the body FLU axes) and angular rate (rad/s, body). Their nominal value is 0.
QUADROTOR_INITIAL_OFFSET_NAMES = ("x0", "y0", "z0", "vx0", "vy0", "vz0", "roll0", "pitch0", "yaw0", "wx0", "wy0", "wz0")
#: Products of inertia of a rigid body about O_B, kg m², body FLU: the off-diagonal **tensor entries**
#: J_xy = −∫ x y dm, J_xz = −∫ x z dm, J_yz = −∫ y z dm (so a point mass m_r at r adds −m_r r_x r_y to J_xy).
#: The planning parameters (:class:`QuadrotorParams`, the thesis's model) have a diagonal J: zero products.
#: The simulated body (:mod:`flightsamp.sim.rigid_body`: a ring caught at the perch tip) carries them; the
#: dynamics (:func:`flightsamp.dynamics.quadrotor.dynamics`) reads them from any params-like object that has them.
INERTIA_PRODUCT_NAMES = ("J_xy", "J_xz", "J_yz")
#: The quadrotor's parameters that are positive physical quantities (:class:`QuadrotorParams` rejects ≤ 0).
QUADROTOR_POSITIVE_NAMES = ("m", "J_x", "J_y", "J_z", "k_f", "k_tau", "l", "g")
#: Its non-negative ones (a drag coefficient: 0 allowed, < 0 rejected).
QUADROTOR_NONNEGATIVE_NAMES = ("c_drag",)
#: Every uncertainty source of the quadrotor.
QUADROTOR_UNCERTAIN_SOURCES = QUADROTOR_UNCERTAIN_NAMES + QUADROTOR_DISTURBANCE_NAMES + QUADROTOR_INITIAL_OFFSET_NAMES
#: Every differential-drive parameter that may be declared uncertain (§3.2.1.1).
DIFF_DRIVE_UNCERTAIN_NAMES = ("r", "d")
#: Initial-state offsets of the differential drive: position (m) and heading (rad).
DIFF_DRIVE_INITIAL_OFFSET_NAMES = ("x0", "y0", "theta0")
DIFF_DRIVE_UNCERTAIN_SOURCES = DIFF_DRIVE_UNCERTAIN_NAMES + DIFF_DRIVE_INITIAL_OFFSET_NAMES
#: Names that are initial-state offsets (not model parameters), for either system.
INITIAL_OFFSET_NAMES = frozenset(QUADROTOR_INITIAL_OFFSET_NAMES + DIFF_DRIVE_INITIAL_OFFSET_NAMES)
#: The uncertainty sets of :class:`UncertainParameters` (``docs/missions.md``, ``[uncertainty] set``).
UNCERTAINTY_SETS = ("ellipsoid", "box")


def check_inertia(J_x: float, J_y: float, J_z: float, J_xy: float = 0.0, J_xz: float = 0.0, J_yz: float = 0.0) -> None:
    """Raise a one-line ValueError unless the inertia tensor about O_B (kg m², body FLU; products as tensor
    entries, :data:`INERTIA_PRODUCT_NAMES`) is finite and positive definite (Sylvester: its leading principal
    minors are positive)."""
    v = (J_x, J_y, J_z, J_xy, J_xz, J_yz)
    if not all(np.isfinite(x) for x in v):
        raise ValueError(f"inertia tensor must be finite, got J_x, J_y, J_z, J_xy, J_xz, J_yz = {v}")
    m2 = J_x * J_y - J_xy * J_xy
    det = J_x * (J_y * J_z - J_yz * J_yz) - J_xy * (J_xy * J_z - J_yz * J_xz) + J_xz * (J_xy * J_yz - J_y * J_xz)
    if not (J_x > 0 and m2 > 0 and det > 0):
        raise ValueError(f"inertia tensor about O_B must be positive definite, got J_x, J_y, J_z, J_xy, J_xz, J_yz = {v} kg m2")


class _Vectorisable:
    """Mix-in: read and replace named scalar fields as a vector."""

    def vector(self, names) -> np.ndarray:
        """The values of ``names`` as a float array."""
        own = {f.name for f in fields(self)}
        for n in names:
            if n not in own:
                raise KeyError(f"{type(self).__name__} has no parameter {n!r}; known: {sorted(own)}")
        return np.array([getattr(self, n) for n in names], dtype=float)

    def with_values(self, names, values):
        """A copy with ``names`` set to ``values``."""
        values = np.asarray(values, dtype=float).ravel()
        if len(values) != len(names):
            raise ValueError(f"{len(names)} names but {len(values)} values")
        return replace(self, **{n: float(v) for n, v in zip(names, values)})


@dataclass(frozen=True)
class QuadrotorParams(_Vectorisable):
    """Rigid-body and rotor parameters of the quadrotor (thesis §3.2.2.1).

    Attributes
    ----------
    m : float
        Total mass, kg.
    x_cx, x_cy, x_cz : float
        Centre-of-mass offset from the geometric centre O_B, m, body FLU.
    J_x, J_y, J_z : float
        Principal moments of inertia **about O_B** (body FLU axes), kg m².
    k_f : float
        Rotor thrust coefficient, N/(rad/s)²: thrust of rotor i is k_f u_i.
    k_tau : float
        Drag-to-thrust ratio, m: the yaw reaction torque of rotor i is ±k_f k_tau u_i.
    l : float
        Arm length (O_B to each rotor axis), m.
    g : float
        Gravity, m/s² (acts along −z of world ENU).
    f_ext_x, f_ext_y, f_ext_z : float
        Constant external force on the CoM, N, world ENU (0: the thesis's model).
    tau_ext_x, tau_ext_y, tau_ext_z : float
        Constant external torque, N m, body FLU.
    c_drag : float
        Linear drag coefficient, N s/m: force −c_drag v (v of O_B, world) on the CoM.
    """

    m: float = 1.113
    x_cx: float = 0.0
    x_cy: float = 0.0
    x_cz: float = 0.0
    J_x: float = 0.015
    J_y: float = 0.015
    J_z: float = 0.007
    k_f: float = 5.9e-4
    k_tau: float = 1e-5 / 5.9e-4
    l: float = 0.23
    g: float = GRAVITY_M_S2
    f_ext_x: float = 0.0
    f_ext_y: float = 0.0
    f_ext_z: float = 0.0
    tau_ext_x: float = 0.0
    tau_ext_y: float = 0.0
    tau_ext_z: float = 0.0
    c_drag: float = 0.0

    def __post_init__(self) -> None:
        for name in QUADROTOR_POSITIVE_NAMES:
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"quadrotor parameter {name} must be positive and finite, got {v}")
        for name in ("x_cx", "x_cy", "x_cz", *QUADROTOR_DISTURBANCE_NAMES):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"quadrotor parameter {name} must be finite")
        for name in QUADROTOR_NONNEGATIVE_NAMES:
            if getattr(self, name) < 0:
                raise ValueError(f"quadrotor parameter {name} must be non-negative, got {getattr(self, name)}")

    @property
    def has_disturbances(self) -> bool:
        """True when any external force, torque or drag is non-zero."""
        return any(getattr(self, n) != 0.0 for n in QUADROTOR_DISTURBANCE_NAMES)


@dataclass(frozen=True)
class DiffDriveParams(_Vectorisable):
    """Differential-drive parameters (thesis §3.2.1.1, §4.1.5.1).

    Attributes
    ----------
    r : float
        Wheel radius, m.
    d : float
        Distance between the wheels, m (eq. 3.10 uses ω = r (ω_r − ω_l) / (2 d)).
    """

    r: float = 0.1
    d: float = 0.4

    def __post_init__(self) -> None:
        for name in ("r", "d"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"diff-drive parameter {name} must be positive and finite, got {v}")


@dataclass(frozen=True)
class UncertainParameters:
    """The uncertain parameters p, their nominal values p_n and ranges δp (eq. 3.5).

    Attributes
    ----------
    names : tuple of str
        Parameter names, a subset of the model's uncertain names, in the order of Π's columns.
    nominal : ndarray, shape (n_p,)
        p_n, SI units.
    delta : ndarray, shape (n_p,)
        δp (absolute, SI units): p_i ∈ [p_n,i − δp_i, p_n,i + δp_i].
    set : "ellipsoid" or "box"
        The set the true parameters are taken to lie in, and that the tubes bound to first order:
        ``"ellipsoid"`` Δpᵀ W⁻¹ Δp ≤ 1 (eq. 3.5; tube radii r_i = √(Σ_j Π_ij² δp_j²), eq. 3.8), or ``"box"``
        |Δp_j| ≤ δp_j for every j at once (each parameter anywhere in its own range; r_i = Σ_j |Π_ij| δp_j,
        the first-order worst case over the box, reached at one of its corners).
    """

    names: tuple[str, ...]
    nominal: np.ndarray
    delta: np.ndarray
    set: str = "ellipsoid"

    def __post_init__(self) -> None:
        names = tuple(self.names)
        nominal = np.asarray(self.nominal, dtype=float).ravel()
        delta = np.asarray(self.delta, dtype=float).ravel()
        if len(set(names)) != len(names):
            raise ValueError(f"uncertain parameter names repeat: {names}")
        if not (len(names) == len(nominal) == len(delta)):
            raise ValueError(f"{len(names)} names, {len(nominal)} nominal values, {len(delta)} ranges")
        if not (np.all(np.isfinite(delta)) and np.all(delta >= 0)):
            raise ValueError(f"delta p must be finite and non-negative, got {delta}")
        if self.set not in UNCERTAINTY_SETS:
            raise ValueError(f"uncertainty set must be one of {UNCERTAINTY_SETS}, got {self.set!r}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "nominal", nominal)
        object.__setattr__(self, "delta", delta)

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def W(self) -> np.ndarray:
        """Weight matrix W = diag(δp²) of eq. 3.5."""
        return np.diag(self.delta**2)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The model parameters among the sources (in order)."""
        return tuple(n for n in self.names if n not in INITIAL_OFFSET_NAMES)

    @property
    def initial_offset_names(self) -> tuple[str, ...]:
        """The initial-state offsets among the sources (in order)."""
        return tuple(n for n in self.names if n in INITIAL_OFFSET_NAMES)

    @classmethod
    def relative(cls, base, names, spec) -> UncertainParameters:
        """Ranges from ``base`` (a params dataclass): a float in ``spec`` is a fraction of the nominal
        value; a ``("abs", value)`` pair is absolute (for parameters whose nominal value is 0, and for
        initial-state offsets, whose nominal value is 0)."""
        nominal = np.array([0.0 if n in INITIAL_OFFSET_NAMES else base.vector([n])[0] for n in names])
        delta = []
        for n, s, v in zip(names, spec, nominal):
            if isinstance(s, tuple):
                delta.append(float(s[1]))
            else:
                if v == 0:
                    raise ValueError(f"relative range for {n} whose nominal value is 0; give an absolute one")
                delta.append(abs(v) * float(s))
        return cls(tuple(names), nominal, np.array(delta))

    def sample_ellipsoid(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` parameter vectors drawn uniformly inside the ellipsoid Δpᵀ W⁻¹ Δp ≤ 1 (§4.1.5.1).

        Returns
        -------
        ndarray, shape (n, n_p)
        """
        d = self.n
        z = rng.standard_normal((n, d))
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        radius = rng.random(n) ** (1.0 / d)
        return self.nominal + z * radius[:, None] * self.delta

    def sample_box(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` parameter vectors drawn uniformly in the box p_n ± δp, shape (n, n_p)."""
        return self.nominal + rng.uniform(-1.0, 1.0, (n, self.n)) * self.delta

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` parameter vectors drawn uniformly in this uncertainty's own :attr:`set`, shape (n, n_p)."""
        return self.sample_box(rng, n) if self.set == "box" else self.sample_ellipsoid(rng, n)

    def with_set(self, kind: str) -> UncertainParameters:
        """The same parameters and ranges in the uncertainty set ``kind`` ("ellipsoid" or "box")."""
        return replace(self, set=kind)


def chapter6_uncertainty(base: QuadrotorParams | None = None) -> UncertainParameters:
    """p = [m, x_cx, x_cy, J_x, J_y, J_z], δp = [7 %, 3 cm, 3 cm, 10 %, 10 %, 10 %] (thesis §6.2.1)."""
    base = base or QuadrotorParams()
    return UncertainParameters.relative(
        base, ("m", "x_cx", "x_cy", "J_x", "J_y", "J_z"), (0.07, ("abs", 0.03), ("abs", 0.03), 0.10, 0.10, 0.10)
    )


def chapter4_uncertainty(level: str = "high", base: QuadrotorParams | None = None) -> UncertainParameters:
    """p = [k_f, k_τ, x_cx, x_cy] with δp_low = [10 %, 10 %, 5 cm, 5 cm] or δp_high = [25 %, 25 %, 10 cm, 10 cm]
    (thesis §4.1.5.2, §4.2.3)."""
    base = base or QuadrotorParams()
    specs = {"low": (0.10, 0.10, ("abs", 0.05), ("abs", 0.05)), "high": (0.25, 0.25, ("abs", 0.10), ("abs", 0.10))}
    if level not in specs:
        raise ValueError(f"chapter-4 uncertainty level must be 'low' or 'high', got {level!r}")
    return UncertainParameters.relative(base, ("k_f", "k_tau", "x_cx", "x_cy"), specs[level])


def diff_drive_uncertainty(base: DiffDriveParams | None = None) -> UncertainParameters:
    """p = [r, d], δp = [3 %, 3 %] (thesis §4.1.5.1)."""
    base = base or DiffDriveParams()
    return UncertainParameters.relative(base, ("r", "d"), (0.03, 0.03))
