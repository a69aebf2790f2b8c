"""Named layouts of the state, input and desired-state vectors.

Each layout is declared once here and used everywhere instead of raw slices
such as ``q[6:10]``. Frames inside flightsamp: world ENU (x east, y north,
z up), body FLU (x forward, y left, z up). NED/FRD appear only at the PX4
boundary.

>>> QUADROTOR_STATE["quat"]
slice(6, 10, None)
>>> QUADROTOR_STATE.size
13
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Field:
    """One named block of a vector.

    Attributes
    ----------
    name : str
        Short name used as the key (``"pos"``).
    size : int
        Number of scalar components.
    unit : str
        SI unit of every component.
    frame : str
        Frame the components are expressed in (``"world ENU"``, ``"body FLU"``, ``"-"``).
    doc : str
        What it is, with the thesis symbol.
    components : tuple of str
        Names of the scalar components.
    """

    name: str
    size: int
    unit: str
    frame: str
    doc: str
    components: tuple[str, ...]


_REGISTRY: dict[str, Layout] = {}


def layout_by_name(name: str) -> Layout:
    """The declared layout called ``name``."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"no layout named {name!r}; known: {sorted(_REGISTRY)}") from None


class Layout:
    """An ordered set of :class:`Field` with slice look-up by name.

    Layouts are declared once (module constants below) and compared by identity; pickling returns the
    declared instance, so objects sent to worker processes (Dask, process pools) keep comparing equal.
    """

    def __init__(self, name: str, fields: tuple[Field, ...]):
        if name in _REGISTRY:
            raise ValueError(f"layout {name!r} is already declared")
        _REGISTRY[name] = self
        self.name = name
        self.fields = fields
        self._slices: dict[str, slice] = {}
        start = 0
        for f in fields:
            if len(f.components) != f.size:
                raise ValueError(f"layout {name}: field {f.name} has {len(f.components)} component names for size {f.size}")
            self._slices[f.name] = slice(start, start + f.size)
            start += f.size
        self.size = start
        self.components: tuple[str, ...] = tuple(c for f in fields for c in f.components)

    def __getitem__(self, name: str) -> slice:
        try:
            return self._slices[name]
        except KeyError:
            raise KeyError(f"layout {self.name} has no field {name!r}; fields: {list(self._slices)}") from None

    def index(self, component: str) -> int:
        """Index of a scalar component by name (``"z"``, ``"qw"``)."""
        try:
            return self.components.index(component)
        except ValueError:
            raise KeyError(f"layout {self.name} has no component {component!r}; components: {self.components}") from None

    def indices(self, names: tuple[str, ...] | list[str]) -> list[int]:
        """Indices of fields or components given by name (fields expand to all their components)."""
        out: list[int] = []
        for n in names:
            if n in self._slices:
                s = self._slices[n]
                out.extend(range(s.start, s.stop))
            else:
                out.append(self.index(n))
        return out

    def __reduce__(self):
        return layout_by_name, (self.name,)

    def __repr__(self) -> str:
        return f"Layout({self.name}: " + ", ".join(f"{f.name}[{f.size}]" for f in self.fields) + ")"


#: Quadrotor state q ∈ R¹³ (thesis §3.2.2.1). The quaternion is scalar-first
#: [qw, qx, qy, qz] (as the thesis's code), rotating body FLU vectors into world ENU.
QUADROTOR_STATE = Layout(
    "quadrotor_state",
    (
        Field("pos", 3, "m", "world ENU", "position x of O_B (geometric centre)", ("x", "y", "z")),
        Field("vel", 3, "m/s", "world ENU", "velocity v of O_B", ("vx", "vy", "vz")),
        Field("quat", 4, "-", "body FLU -> world ENU", "unit quaternion rho, scalar first", ("qw", "qx", "qy", "qz")),
        Field("omega", 3, "rad/s", "body FLU", "angular velocity omega", ("wx", "wy", "wz")),
    ),
)

#: Quadrotor input u ∈ R⁴: squared rotor speeds (eq. 3.15).
QUADROTOR_INPUT = Layout(
    "quadrotor_input",
    (Field("rotor_speed_sq", 4, "(rad/s)^2", "-", "squared rotor speeds w_i^2", ("u1", "u2", "u3", "u4")),),
)

#: Quadrotor desired state q_d ∈ R¹¹ tracked by the Lee controller (§3.2.2.1).
QUADROTOR_DESIRED = Layout(
    "quadrotor_desired",
    (
        Field("pos", 3, "m", "world ENU", "desired position x_d", ("x_d", "y_d", "z_d")),
        Field("vel", 3, "m/s", "world ENU", "desired velocity v_d", ("vx_d", "vy_d", "vz_d")),
        Field("acc", 3, "m/s^2", "world ENU", "desired acceleration a_d", ("ax_d", "ay_d", "az_d")),
        Field("yaw", 1, "rad", "world ENU", "desired yaw psi_d (about z up, from x east)", ("yaw_d",)),
        Field("yaw_rate", 1, "rad/s", "world ENU", "desired yaw rate", ("yaw_rate_d",)),
    ),
)

#: Differential-drive state q ∈ R³ (eq. 3.11).
DIFF_DRIVE_STATE = Layout(
    "diff_drive_state",
    (
        Field("pos", 2, "m", "world ENU (plane)", "position of O_B", ("x", "y")),
        Field("heading", 1, "rad", "world ENU (plane)", "heading theta from x east", ("theta",)),
    ),
)

#: DFL controller internal state xi ∈ R³ (eq. 3.12-3.13).
DIFF_DRIVE_CONTROLLER_STATE = Layout(
    "dfl_controller_state",
    (
        Field("xi_v", 1, "m/s", "-", "dynamic extension of the linear speed", ("xi_v",)),
        Field("xi_xy", 2, "m s", "world ENU (plane)", "integral of the position error", ("xi_x", "xi_y")),
    ),
)

#: Differential-drive input u = [w_r, w_l] (eq. 3.10).
DIFF_DRIVE_INPUT = Layout(
    "diff_drive_input",
    (Field("wheel_speed", 2, "rad/s", "-", "right and left wheel angular speeds", ("w_r", "w_l")),),
)

#: Differential-drive desired state q_d ∈ R⁶ (§3.2.1.1).
DIFF_DRIVE_DESIRED = Layout(
    "diff_drive_desired",
    (
        Field("pos", 2, "m", "world ENU (plane)", "desired position x_d", ("x_d", "y_d")),
        Field("vel", 2, "m/s", "world ENU (plane)", "desired velocity", ("vx_d", "vy_d")),
        Field("acc", 2, "m/s^2", "world ENU (plane)", "desired acceleration", ("ax_d", "ay_d")),
    ),
)
