"""Mission files: loading and validation (format ``flightsamp-mission``, version 1; the schema's dataclasses are in
:mod:`flightsamp.worlds.schema`).

A mission describes a world (bounds, named obstacles, windows, rings with their stands), the robot
(system, collision shape, optional perch), the uncertain model (p_n, δp), controller gains, input and
steering limits, the time step, planner defaults, and the states to connect (``start``/``goal`` or a
list of desired states ``list_d``, thesis §6.1). The format is documented in ``README_mission.md``.

:func:`load_mission` returns a frozen :class:`Mission` or raises :class:`MissionError`, whose message is
one line: *file: key: problem*. No other exception escapes it for any file content.
"""

from __future__ import annotations

import logging
import math
import tomllib
from pathlib import Path

import numpy as np

from flightsamp.dynamics.params import INITIAL_OFFSET_NAMES, UNCERTAINTY_SETS, UncertainParameters
from flightsamp.systems import SYSTEM_NAMES, get_system
from flightsamp.worlds._reader import INT_MAX, INT_MIN, MAX_MAGNITUDE, MissionError, Table, _describe
from flightsamp.worlds.geometry import (
    Box,
    Cylinder,
    ForkSupport,
    Mesh,
    Shape,
    Sphere,
    aabb,
    fork_support_boxes,
    obj_vertex_bounds,
    window_wall,
)
from flightsamp.worlds.schema import (
    InputLimits,
    Mission,
    Perch,
    PlannerDefaults,
    Ring,
    Robot,
    SteeringSpec,
    Waypoint,
    World,
    waypoint_pose,
)

log = logging.getLogger(__name__)

FORMAT = "flightsamp-mission"
#: Format versions this loader reads. Bump on incompatible schema changes and keep reading old ones.
SUPPORTED_VERSIONS = (1,)
SYSTEMS = SYSTEM_NAMES
#: Bounds of ``dt_s`` (s) and of the steering limits (SI: kinospline v, a, j, s; Dubins speed and turning radius): the
#: plan files' bounds (``flightsamp.planning.plan_file``), so that a mission gives a plan that can be written.
MIN_DT_S, MAX_DT_S = 1e-4, 10.0
MIN_STEERING_LIMIT, MAX_STEERING_LIMIT = 1e-6, 1e6

#: Kinospline limits per axis [v, a, j, s] (m/s, m/s², m/s³, m/s⁴; rad/s… for yaw), thesis §4.1.5.2 and
#: the arena's planner yaml (camp-flights README §6.4).
DEFAULT_KINOSPLINE_LIMITS = {
    "x": (5.0, 1.5, 15.0, 30.0),
    "y": (5.0, 1.5, 15.0, 30.0),
    "z": (5.0, 1.5, 15.0, 30.0),
    "yaw": (0.5, 0.25, 8.0, 16.0),
}
#: Every system's uncertainty presets (a preset must fit the mission's system).
UNCERTAINTY_PRESETS = tuple(p for n in SYSTEM_NAMES for p in get_system(n).uncertainty_presets)


# ----------------------------------------------------------------------------------------------- loading
def load_mission(path, *, check_collisions: bool = True) -> Mission:
    """Read, validate and return the mission in ``path``.

    Parameters
    ----------
    path : str or Path
        A ``.toml`` mission file.
    check_collisions : bool
        Also build the collision world (pybullet) and reject start, goal or ring states whose robot pose
        collides with an obstacle.

    Raises
    ------
    MissionError
        On any problem, with a one-line message naming the file, the key and the problem.
    """
    path = Path(path)
    return loadb_mission(read_mission_bytes(path), source=str(path), base_dir=path.parent, check_collisions=check_collisions)


def read_mission_bytes(path) -> bytes:
    """The bytes of the mission file ``path`` (what :func:`loadb_mission` parses and a log's ``mission_sha256``
    hashes); raises :class:`MissionError` when it cannot be read."""
    file = str(path)
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise MissionError(file, "(file)", "no such file") from None
    except IsADirectoryError:
        raise MissionError(file, "(file)", "is a directory, not a mission file") from None
    except OSError as e:
        raise MissionError(file, "(file)", f"cannot read: {e.strerror or e}") from None


def loadb_mission(data: bytes, *, source: str = "<bytes>", base_dir=".", check_collisions: bool = True) -> Mission:
    """Like :func:`load_mission` for a mission file's bytes (UTF-8 TOML); relative mesh paths resolve against
    ``base_dir``."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MissionError(source, "(file)", f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    return loads_mission(text, source=source, base_dir=base_dir, check_collisions=check_collisions)


def loads_mission(text: str, *, source: str = "<string>", base_dir=".", check_collisions: bool = True) -> Mission:
    """Like :func:`load_mission` for TOML text; relative mesh paths resolve against ``base_dir``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise MissionError(source, "(syntax)", f"malformed TOML: {e}") from None
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise MissionError(source, "(syntax)", "malformed TOML: nested too deeply") from None
    except (ValueError, TypeError) as e:  # an integer of more than 4300 digits (int()'s limit)
        raise MissionError(source, "(syntax)", f"malformed TOML: {e}") from None
    try:
        mission = _build(Table(data, "", source), source, Path(base_dir))
    except MissionError:
        raise
    except RecursionError:
        raise MissionError(source, "(top level)", "document nested too deeply") from None
    if check_collisions:
        _check_collisions(mission)
    return mission


def _build(top: Table, source: str, base_dir: Path) -> Mission:
    fmt = top.string("format")
    if fmt != FORMAT:
        raise top.error("format", f"must be {FORMAT!r}, got {fmt!r}")
    version = top.integer("version")
    if version not in SUPPORTED_VERSIONS:
        raise top.error("version", f"unsupported version {version} (this flightsamp reads {list(SUPPORTED_VERSIONS)})")
    name = top.string("name")
    description = top.string("description", default="")
    system = top.string("system", choices=SYSTEMS)
    dt_s = top.number("dt_s", default=0.05, positive=True, lo=MIN_DT_S, hi=MAX_DT_S, unit="s")
    dim = get_system(system).dim

    world = _read_world(top.table("world"), dim, base_dir)
    robot = _read_robot(top.table("robot"), system, base_dir)
    rings = tuple(_read_ring(t, system, robot) for t in top.tables("rings"))
    _unique([o.name for o in world.obstacles] + [b.name for r in rings for b in r.support], top, "world.obstacles")
    _unique([r.name for r in rings], top, "rings")

    params = _read_params(top.table("parameters", required=False), system)
    uncertainty = _read_uncertainty(top.table("uncertainty", required=False), system, params)
    gains = _read_gains(top.table("gains", required=False), system)
    limits = _read_inputs(top.table("inputs", required=False), system)
    steering = _read_steering(top.table("steering", required=False), system)
    planner = _read_planner(top.table("planner", required=False))

    list_d = _read_states(top, system, rings, robot, params)
    mission = Mission(
        name=name,
        description=description,
        version=version,
        system=system,
        source=source,
        dt_s=dt_s,
        world=world,
        robot=robot,
        rings=rings,
        params=params,
        uncertainty=uncertainty,
        gains=gains,
        input_limits=limits,
        steering=steering,
        planner=planner,
        list_d=list_d,
    )
    top.done()
    _check_bounds(mission, top)
    return mission


def _unique(names, t: Table, key: str) -> None:
    seen = set()
    for n in names:
        if n in seen:
            raise t.error(key, f"name {n!r} is used twice")
        seen.add(n)


# ---------------------------------------------------------------------------------------------- world
def _read_world(t: Table, dim: int, base_dir: Path) -> World:
    lo = t.vector("bounds_min_m", dim, unit="m")
    hi = t.vector("bounds_max_m", dim, unit="m")
    for i in range(dim):
        if not hi[i] > lo[i]:
            raise t.error(f"bounds_max_m[{i}]", f"must be greater than bounds_min_m[{i}] ({hi[i]:g} <= {lo[i]:g})")
    obstacles: list[Shape] = []
    for ot in t.tables("obstacles"):
        obstacles.extend(_read_shape(ot, base_dir, allow_window=True))
    t.done()
    return World(lo, hi, tuple(obstacles))


def _rotation(t: Table) -> tuple[float, float, float]:
    if t.has("rpy_rad") and t.has("yaw_rad"):
        raise t.error("yaw_rad", "give either rpy_rad or yaw_rad, not both")
    if t.has("rpy_rad"):
        return tuple(t.vector("rpy_rad", 3, unit="rad").tolist())
    return (0.0, 0.0, t.number("yaw_rad", default=0.0, unit="rad"))


def _read_shape(t: Table, base_dir: Path, *, allow_window: bool) -> list[Shape]:
    kinds = ("box", "cylinder", "sphere", "mesh") + (("window",) if allow_window else ())
    kind = t.string("kind", choices=kinds)
    name = t.string("name")
    if not name or "/" in name:
        raise t.error("name", "must be a non-empty name without '/'")
    out: list[Shape]
    if kind == "window":
        wall_c = t.vector("wall_center_m", 3, unit="m")
        wall_s = t.vector("wall_size_m", 3, unit="m", positive=True)
        open_c = t.vector("opening_center_m", 2, unit="m")
        open_s = t.vector("opening_size_m", 2, unit="m", positive=True)
        yaw = t.number("yaw_rad", default=0.0, unit="rad")
        half_w = wall_s[1] / 2
        z0, z1 = wall_c[2] - wall_s[2] / 2, wall_c[2] + wall_s[2] / 2
        if open_c[0] - open_s[0] / 2 < -half_w - 1e-9 or open_c[0] + open_s[0] / 2 > half_w + 1e-9:
            raise t.error("opening_size_m", "the opening sticks out of the wall's width")
        if open_c[1] - open_s[1] / 2 < z0 - 1e-9 or open_c[1] + open_s[1] / 2 > z1 + 1e-9:
            raise t.error("opening_size_m", "the opening sticks out of the wall's height")
        out = list(window_wall(name, wall_c, wall_s, open_c, open_s, yaw))
    else:
        center = tuple(t.vector("center_m", 3, unit="m", default=[0.0, 0.0, 0.0]).tolist())
        if kind == "box":
            out = [Box(name, center, tuple(t.vector("size_m", 3, unit="m", positive=True).tolist()), _rotation(t))]
        elif kind == "cylinder":
            r = t.number("radius_m", positive=True, unit="m")
            h = t.number("height_m", positive=True, unit="m")
            out = [Cylinder(name, center, r, h, _rotation(t))]
        elif kind == "sphere":
            out = [Sphere(name, center, t.number("radius_m", positive=True, unit="m"))]
        else:
            rel = t.string("file")
            file = (base_dir / rel).resolve()
            if not file.is_file():
                raise t.error("file", f"mesh file {rel!r} not found (relative to {base_dir})")
            if file.suffix.lower() != ".obj":
                raise t.error("file", "only Wavefront .obj meshes are supported")
            scale = t.vector("scale", 3, default=[1.0, 1.0, 1.0], positive=True, broadcast=True)
            try:
                vlo, vhi = obj_vertex_bounds(file)
            except (OSError, ValueError) as e:
                raise t.error("file", f"cannot read mesh: {e}") from None
            vlo, vhi = np.minimum(vlo * scale, vhi * scale), np.maximum(vlo * scale, vhi * scale)
            out = [Mesh(name, str(file), center, tuple(scale.tolist()), _rotation(t), tuple(vlo.tolist()), tuple(vhi.tolist()))]
    t.done()
    return out


# ---------------------------------------------------------------------------------------------- robot
def _read_robot(t: Table, system: str, base_dir: Path) -> Robot:
    parts: list[Shape] = []
    for ct in t.tables("collision", required=True):
        parts.extend(_read_shape(ct, base_dir, allow_window=False))
    if not parts:
        raise t.error("collision", "the robot needs at least one collision shape")
    perch = None
    pt = t.table("perch", required=False)
    if pt is not None:
        if not get_system(system).supports_perch:
            raise pt.error("length_m", "a perch is only supported on the quadrotor")
        perch = Perch(
            length_m=pt.number("length_m", positive=True, unit="m"),
            angle_rad=pt.number("angle_rad", unit="rad"),
            tip_z_m=pt.number("tip_z_m", unit="m"),
            collides=pt.boolean("collides", default=True),
            rod_width_m=pt.number("rod_width_m", default=0.01, positive=True, unit="m"),
        )
        pt.done()
    t.done()
    return Robot(tuple(parts), perch)


def _read_ring(t: Table, system: str, robot: Robot) -> Ring:
    name = t.string("name")
    if not name or "/" in name:
        raise t.error("name", "must be a non-empty name without '/'")
    if not get_system(system).supports_perch:
        raise t.error("name", "rings need a quadrotor with a perch")
    if robot.perch is None:
        raise t.error("name", "ring unreachable: the robot has no [robot.perch]")
    center = t.vector("center_m", 3, unit="m")
    if t.has("normal") and t.has("yaw_rad"):
        raise t.error("normal", "give either normal or yaw_rad, not both")
    if t.has("normal"):
        n = t.vector("normal", 3)
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            raise t.error("normal", "must be a non-zero vector")
        n = n / norm
        if abs(n[2]) > 1e-6:
            raise t.error(
                "normal",
                f"ring unreachable by the perch: its axis must be horizontal (the perch is level when the "
                f"acceleration is zero), got a vertical component {n[2]:.3g}",
            )
        n[2] = 0.0
        n /= np.linalg.norm(n)
    else:
        yaw = t.number("yaw_rad", unit="rad")
        n = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    r_in = t.number("inner_radius_m", default=0.020, positive=True, unit="m")
    r_out = t.number("outer_radius_m", default=0.034, positive=True, unit="m")
    if r_out <= r_in:
        raise t.error("outer_radius_m", f"must be greater than inner_radius_m ({r_out:g} <= {r_in:g})")
    thick = t.number("thickness_m", default=0.010, positive=True, unit="m")
    mass = t.vector("mass_kg", 2, default=[0.010, 0.050], nonneg=True, unit="kg")
    if mass[1] < mass[0]:
        raise t.error("mass_kg", f"must be [min, max] with min <= max, got {mass.tolist()}")
    speed = t.number("approach_speed_m_s", default=0.5, nonneg=True, unit="m/s")
    collides = t.boolean("collides", default=False)
    support: tuple[Box, ...] = ()
    st = t.table("support", required=False)
    if st is not None:
        kind = st.string("kind", choices=("fork", "none"))
        if kind == "fork":
            d = ForkSupport()
            fs = ForkSupport(
                drop_m=st.number("drop_m", default=d.drop_m, positive=True, unit="m"),
                pole_width_m=st.number("pole_width_m", default=d.pole_width_m, positive=True, unit="m"),
                fork_half_width_m=st.number("fork_half_width_m", default=d.fork_half_width_m, positive=True, unit="m"),
                tine_width_m=st.number("tine_width_m", default=d.tine_width_m, positive=True, unit="m"),
                tine_top_m=st.number("tine_top_m", default=d.tine_top_m, unit="m"),
                floor_z_m=st.number("floor_z_m", default=d.floor_z_m, unit="m"),
            )
            if fs.fork_half_width_m <= r_out:
                problem = f"the tines ({fs.fork_half_width_m:g} m) must stand outside the ring ({r_out:g} m)"
                raise st.error("fork_half_width_m", problem)
            support = fork_support_boxes(name, center, math.atan2(n[1], n[0]), fs)
        st.done()
    t.done()
    return Ring(name, center, n, r_in, r_out, thick, (float(mass[0]), float(mass[1])), speed, collides, support)


# ------------------------------------------------------------------------------------ model and limits
def _read_params(t: Table | None, system: str):
    cls = get_system(system).params_type
    if t is None:
        return cls()
    from dataclasses import fields

    values = {}
    for f in fields(cls):
        v = t.number(f.name, required=False)
        if v is not None:
            values[f.name] = v
    t.done()
    try:
        return cls(**values)
    except ValueError as e:
        raise t.error(next(iter(values), "(table)"), str(e)) from None


def _read_uncertainty(t: Table | None, system: str, params) -> UncertainParameters:
    """The ``[uncertainty]`` table: the ranges (a preset or ``[uncertainty.delta]``) and the set they span,
    ``set = "ellipsoid"`` (default, eq. 3.5) or ``"box"`` (every parameter anywhere in its own range)."""
    if t is None:
        return get_system(system).default_uncertainty(params)
    kind = t.string("set", default="ellipsoid", choices=UNCERTAINTY_SETS)
    return _read_ranges(t, system, params).with_set(kind)


def _read_ranges(t: Table, system: str, params) -> UncertainParameters:
    allowed = get_system(system).uncertain_sources
    preset = t.string("preset", required=False, choices=UNCERTAINTY_PRESETS)
    dt = t.table("delta", required=False)
    if preset is None and dt is None and t.has("set"):  # only the set: the default ranges
        t.done()
        return get_system(system).default_uncertainty(params)
    if (preset is None) == (dt is None):
        raise t.error("preset", "give exactly one of preset = '…' or an [uncertainty.delta] table")
    t.done()
    if preset is not None:
        presets = get_system(system).uncertainty_presets
        if preset not in presets:
            raise t.error("preset", f"preset {preset!r} does not fit system {system!r}")
        return presets[preset](params)
    names, spec = [], []
    for k in dt.data:
        if k not in allowed:
            raise dt.error(k, f"not an uncertain parameter of the {system} (known: {', '.join(allowed)})")
        item = dt.table(k)
        has_rel, has_abs = item.has("rel"), item.has("abs")
        if has_rel == has_abs:
            raise item.error("rel", "give exactly one of rel = fraction of the nominal value, or abs = value in SI units")
        if has_rel:
            rel = item.number("rel", nonneg=True)
            if k in INITIAL_OFFSET_NAMES or params.vector([k])[0] == 0:
                raise item.error("rel", f"{k} has nominal value 0: give abs = … instead")
            spec.append(rel)
        else:
            spec.append(("abs", item.number("abs", nonneg=True)))
        item.done()
        names.append(k)
    if not names:
        raise dt.error("(table)", "no uncertain parameter given")
    return UncertainParameters.relative(params, tuple(names), tuple(spec))


def _read_gains(t: Table | None, system: str) -> dict[str, np.ndarray]:
    """Gains by name: per-axis gains (a tuple default) as arrays of that length, scalar gains as arrays (1,)."""
    defaults = get_system(system).default_gains
    out = {}
    for k, d in defaults.items():
        per_axis = isinstance(d, tuple)
        out[k] = np.array(d if per_axis else [d], dtype=float)
        if t is not None:
            v = t.vector(k, len(d), required=False, positive=True) if per_axis else t.number(k, required=False, positive=True)
            if v is not None:
                out[k] = v if per_axis else np.array([v])
    if t is not None:
        t.done()
    return out


def _read_inputs(t: Table | None, system: str) -> InputLimits:
    sysinfo = get_system(system)
    names, unit = sysinfo.input_names, sysinfo.input_unit
    n = len(names)
    lo, hi = sysinfo.default_input_limits
    u_min, u_max = np.full(n, lo), np.full(n, hi)
    if t is not None:
        v = t.vector("u_min", n, required=False, unit=unit, broadcast=True)
        u_min = u_min if v is None else v
        v = t.vector("u_max", n, required=False, unit=unit, broadcast=True)
        u_max = u_max if v is None else v
        for i in range(n):
            if not u_max[i] > u_min[i]:
                raise t.error(f"u_max[{i}]", f"must be greater than u_min[{i}] ({u_max[i]:g} <= {u_min[i]:g})")
        if sysinfo.nonnegative_inputs and np.any(u_min < 0):
            raise t.error("u_min", "squared rotor speeds cannot be negative")
        t.done()
    return InputLimits(u_min, u_max, names)


def _read_steering(t: Table | None, system: str) -> SteeringSpec:
    return _STEERING_READERS[get_system(system).steering_kind](t)


def _read_kinospline_steering(t: Table | None) -> SteeringSpec:
    limits = dict(DEFAULT_KINOSPLINE_LIMITS)
    if t is not None:
        t.string("kind", default="kinospline", choices=("kinospline",))
        lt = t.table("limits", required=False)
        if lt is not None:
            for axis in DEFAULT_KINOSPLINE_LIMITS:
                v = lt.vector(axis, 4, required=False, positive=True)
                if v is not None and not np.all((v >= MIN_STEERING_LIMIT) & (v <= MAX_STEERING_LIMIT)):
                    raise lt.error(axis, f"limits must be within [{MIN_STEERING_LIMIT:g}, {MAX_STEERING_LIMIT:g}], got {v.tolist()}")
                if v is not None:
                    limits[axis] = tuple(v.tolist())
            lt.done()
        t.done()
    return SteeringSpec("kinospline", limits)


def _read_dubins_steering(t: Table | None) -> SteeringSpec:
    speed, radius = 1.0, 0.5
    if t is not None:
        t.string("kind", default="dubins", choices=("dubins",))
        speed = t.number("speed_m_s", default=speed, lo=MIN_STEERING_LIMIT, hi=MAX_STEERING_LIMIT, positive=True, unit="m/s")
        radius = t.number("turning_radius_m", default=radius, lo=MIN_STEERING_LIMIT, positive=True, unit="m")
        t.done()
    return SteeringSpec("dubins", {}, speed, radius)


#: Mission-file readers of each steering kind's ``[steering]`` table.
_STEERING_READERS = {"kinospline": _read_kinospline_steering, "dubins": _read_dubins_steering}


def _read_planner(t: Table | None) -> PlannerDefaults:
    if t is None:
        return PlannerDefaults()
    d = PlannerDefaults()
    opts = t.table("options", required=False)
    options = {}
    if opts is not None:
        for k, v in opts.data.items():
            scalar = (bool, int, float, str)
            if isinstance(v, list) and all(isinstance(x, scalar) for x in v):
                v = tuple(v)
            elif not isinstance(v, scalar):
                raise opts.error(k, "planner options must be numbers, strings, booleans or arrays of them")
            for x in v if isinstance(v, tuple) else (v,):
                if isinstance(x, float) and not (math.isfinite(x) and abs(x) <= MAX_MAGNITUDE):
                    raise opts.error(k, f"must be finite and within ±{MAX_MAGNITUDE:g}, got {x}")
                if isinstance(x, int) and not isinstance(x, bool) and not INT_MIN <= x <= INT_MAX:
                    raise opts.error(k, f"must be a 64-bit integer, got {_describe(x)}")
            options[k] = v
            opts.raw(k)
        opts.done()
    out = PlannerDefaults(
        algorithm=t.string("algorithm", default=d.algorithm),
        time_limit_s=t.number("time_limit_s", default=d.time_limit_s, positive=True, unit="s"),
        max_local_length=t.number("max_local_length", default=d.max_local_length, positive=True),
        goal_bias=t.number("goal_bias", default=d.goal_bias, lo=0.0, hi=1.0),
        cost_convergence=t.number("cost_convergence", default=d.cost_convergence, lo=0.0, hi=1.0),
        fixed_altitude_m=t.number("fixed_altitude_m", required=False, unit="m"),
        seed=t.integer("seed", default=d.seed, nonneg=True),
        options=options,
    )
    t.done()
    return out


# --------------------------------------------------------------------------------------------- states
def _read_state(t: Table, label: str, system: str) -> Waypoint:
    q, heading = get_system(system).desired_state_reader(t)
    t.done()
    return Waypoint(label, q, heading)


def _read_states(top: Table, system: str, rings, robot: Robot, params) -> tuple[Waypoint, ...]:
    from flightsamp.worlds.rings import ring_waypoint

    has_list = top.has("list_d")
    has_sg = top.has("start") or top.has("goal")
    if has_list and has_sg:
        raise top.error("list_d", "give either [start] and [goal] or [[list_d]], not both")
    if not has_list and not has_sg:
        raise top.error("start", "missing required key (or give [[list_d]])")
    if has_sg:
        return (_read_state(top.table("start"), "start", system), _read_state(top.table("goal"), "goal", system))
    entries = top.tables("list_d")
    if len(entries) < 2:
        raise top.error("list_d", f"needs at least 2 desired states, got {len(entries)}")
    by_name = {r.name: r for r in rings}
    out = []
    used = set()
    for i, et in enumerate(entries):
        if et.has("ring"):
            rname = et.string("ring")
            if rname not in by_name:
                raise et.error("ring", f"no ring named {rname!r} (rings: {', '.join(by_name) or 'none'})")
            if rname in used:
                raise et.error("ring", f"ring {rname!r} appears twice in list_d")
            used.add(rname)
            et.done()
            out.append(ring_waypoint(by_name[rname], robot.perch, g=params.g))
        else:
            out.append(_read_state(et, f"list_d[{i}]", system))
    for label, w in ((out[0], "first"), (out[-1], "last")):
        if label.ring is not None:
            raise top.error("list_d", f"the {w} desired state cannot be a ring (start and end at a free state)")
    return tuple(out)


def _check_bounds(m: Mission, top: Table) -> None:
    dim = len(m.world.bounds_min_m)
    for w in m.list_d:
        p = w.q_d[:dim]
        if not m.world.inside(p):
            what = f"ring {w.ring!r} is unreachable by the perch: the quadrotor would be at" if w.ring else f"{w.label} at"
            raise MissionError(
                m.source, _state_key(w), f"{what} {np.round(p, 4).tolist()} m, outside the world bounds "
                f"{m.world.bounds_min_m.tolist()} .. {m.world.bounds_max_m.tolist()}"
            )
    if m.planner.fixed_altitude_m is not None and dim == 3:
        z = m.planner.fixed_altitude_m
        if not m.world.bounds_min_m[2] <= z <= m.world.bounds_max_m[2]:
            raise MissionError(m.source, "planner.fixed_altitude_m", f"{z:g} m is outside the world's z bounds")
        for w in m.list_d:
            if abs(w.q_d[2] - z) > 1e-9:
                raise MissionError(m.source, _state_key(w), f"z = {w.q_d[2]:g} m differs from planner.fixed_altitude_m = {z:g} m")
    # obstacles entirely outside the bounds are harmless; an obstacle with a NaN-free AABB is all we need
    for o in m.obstacles_with_rings():
        lo, hi = aabb(o)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):  # pragma: no cover - inputs are finite
            raise MissionError(m.source, "world.obstacles", f"obstacle {o.name!r} has a non-finite extent")


def _state_key(w: Waypoint) -> str:
    if w.ring is not None:
        return f"rings[{w.ring}]"
    return {"start": "start.pos_m", "goal": "goal.pos_m"}.get(w.label, f"{w.label}.pos_m")


def _check_collisions(m: Mission) -> None:
    from flightsamp.worlds.feasibility import CollisionWorld

    with CollisionWorld.from_mission(m) as cw:
        for w in m.list_d:
            pos, quat = waypoint_pose(m, w)
            hit = cw.pose_collision(pos, quat)
            if hit is not None:
                if w.ring is not None:
                    problem = f"ring {w.ring!r} is unreachable by the perch: the robot threading it collides with {hit!r}"
                else:
                    problem = f"{w.label} state collides with obstacle {hit!r}"
                raise MissionError(m.source, _state_key(w), problem)
