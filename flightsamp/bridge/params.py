"""PX4 parameters over MAVLink: the parameter protocol's client, and the rules a flight checks them against.

The protocol (https://mavlink.io/en/services/parameter.html): PARAM_REQUEST_READ (name, index −1) is answered with
PARAM_VALUE; PARAM_SET is acknowledged by the vehicle broadcasting the parameter's PARAM_VALUE (its value after the
write: unchanged when refused). Nothing else acknowledges, so a lost request or answer is a timeout, and the request
is sent again (``retries``). Timeouts run on the bridge clock (the ``wait`` given).

Typed values: PARAM_VALUE / PARAM_SET carry a float ``param_value`` and a MAV_PARAM_TYPE. PX4 announces
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE (``src/modules/mavlink/mavlink_main.cpp``, AUTOPILOT_VERSION) and puts an
INT32 parameter's four bytes in the float field (``src/modules/mavlink/mavlink_parameters.cpp``: ``memcpy`` of the
value), reading a PARAM_SET's float field as bytes of the parameter's own type: an INT32 sent as the float 4.0 would
be stored as 1082130432. :func:`encode` / :func:`decode` do the bytewise encoding (ArduPilot's C cast is not used).

:data:`RULES` is the table of what a flight relies on, each rule with the PX4 source of its meaning; :func:`check`
gives the one-line refusals (each names the fix) for the values read from the vehicle.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

from flightsamp.bridge.link import mavlink
from flightsamp.bridge.px4_parameters import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, px4_name

# MAV_PARAM_TYPE
MAV_PARAM_TYPE_UINT8, MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_UINT16, MAV_PARAM_TYPE_INT16 = 1, 2, 3, 4
MAV_PARAM_TYPE_UINT32 = 5
_INT_FORMATS = {MAV_PARAM_TYPE_UINT8: "<B", MAV_PARAM_TYPE_INT8: "<b", MAV_PARAM_TYPE_UINT16: "<H",
                MAV_PARAM_TYPE_INT16: "<h", MAV_PARAM_TYPE_UINT32: "<I", MAV_PARAM_TYPE_INT32: "<i"}


class ParamError(ValueError):
    """A parameter that could not be read or set (one line, naming the fix)."""


def encode(value, param_type: int) -> float:
    """The float to put in ``param_value`` for ``value`` of MAV_PARAM_TYPE ``param_type`` (bytewise encoding).

    Integers are packed into the low bytes of the 4-byte field (zero-padded) and the field's bytes are read as a
    little-endian float32: small INT32 values are float denormals, which a float64 holds exactly, so they survive
    pymavlink's packing unchanged. ParamError for a non-integer or out-of-range integer value."""
    if param_type == MAV_PARAM_TYPE_REAL32:
        v = float(value)
        return struct.unpack("<f", struct.pack("<f", v))[0] if math.isfinite(v) else v
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        raise ParamError(f"MAV_PARAM_TYPE {param_type} is not supported (REAL32 and the 8/16/32-bit integers are)")
    v = float(value)
    if not math.isfinite(v) or v != int(v):
        raise ParamError(f"{value!r} is not an integer (MAV_PARAM_TYPE {param_type})")
    try:
        raw = struct.pack(fmt, int(v)).ljust(4, b"\x00")
    except struct.error:
        raise ParamError(f"{int(v)} does not fit MAV_PARAM_TYPE {param_type}") from None
    return struct.unpack("<f", raw)[0]


def decode(param_value: float, param_type: int) -> float | int:
    """The value a PARAM_VALUE's float field carries for MAV_PARAM_TYPE ``param_type`` (bytewise encoding): an int
    for the integer types, a float for REAL32."""
    raw = struct.pack("<f", float(param_value))
    if param_type == MAV_PARAM_TYPE_REAL32:
        return struct.unpack("<f", raw)[0]
    fmt = _INT_FORMATS.get(int(param_type))
    if fmt is None:
        raise ParamError(f"MAV_PARAM_TYPE {param_type} is not supported")
    return struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0]


def param_name(raw) -> str:
    """A PARAM_* ``param_id`` (char[16], NUL-padded, not terminated at 16) as a str."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


@dataclass(frozen=True)
class ParamValue:
    """A parameter as the vehicle reported it: ``value`` (int for integer types), MAV_PARAM_TYPE, index and count."""

    name: str
    value: float | int
    type: int
    index: int = -1
    count: int = 0


class ParamClient:
    """The parameter protocol against one vehicle component.

    ``send(msg)``: send a pymavlink message; ``wait(dt_s)``: let up to ``dt_s`` of the bridge clock pass while what
    arrives is handled (and fed to :meth:`handle`); ``now()``: the bridge clock, s; ``target``: (sysid, compid).
    ``timeout_s`` per attempt (bridge clock), ``retries`` attempts.
    """

    def __init__(self, send, wait, now, target: tuple[int, int], timeout_s: float = 0.5, retries: int = 3):
        self.send, self.wait, self.now, self.target = send, wait, now, target
        self.timeout_s, self.retries = float(timeout_s), int(retries)
        self.values: dict[str, ParamValue] = {}
        self.requests = 0
        self._fresh: dict[str, ParamValue] = {}

    def handle(self, m) -> None:
        """A PARAM_VALUE from the vehicle (others are ignored)."""
        if m.get_type() != "PARAM_VALUE" or (m.get_srcSystem(), m.get_srcComponent()) != tuple(self.target):
            return
        name = param_name(m.param_id)
        try:
            value = decode(m.param_value, m.param_type)
        except ParamError:
            return
        pv = ParamValue(name, value, int(m.param_type), int(m.param_index), int(m.param_count))
        self.values[name] = pv
        self._fresh[name] = pv

    def _exchange(self, name: str, make) -> ParamValue | None:
        for _ in range(self.retries):
            self._fresh.pop(name, None)
            self.send(make())
            self.requests += 1
            deadline = self.now() + self.timeout_s
            while self.now() < deadline:
                self.wait(0.01)
                if name in self._fresh:
                    return self._fresh.pop(name)
        return None

    def read(self, name: str) -> ParamValue:
        """PARAM_REQUEST_READ ``name``; its PARAM_VALUE. ParamError when no answer came within the retries."""
        key = name.encode("ascii")[:16]
        pv = self._exchange(name, lambda: mavlink.MAVLink_param_request_read_message(*self.target, key, -1))
        if pv is None:
            raise ParamError(f"{name}: no PARAM_VALUE in {self.retries} requests of {self.timeout_s:g} s "
                             "(a parameter this PX4 does not have, or a link that loses messages)")
        return pv

    def set(self, name: str, value) -> ParamValue:
        """PARAM_SET ``name`` = ``value`` in the parameter's own type (read first when not known); checks the echoed
        PARAM_VALUE holds the new value. ParamError (naming why) when the vehicle does not answer or keeps another value."""
        known = self.values.get(name) or self.read(name)
        ptype = known.type
        raw = encode(value, ptype)
        want = decode(raw, ptype)
        key = name.encode("ascii")[:16]
        pv = self._exchange(name, lambda: mavlink.MAVLink_param_set_message(*self.target, key, raw, ptype))
        if pv is None:
            raise ParamError(f"{name}: PARAM_SET not acknowledged in {self.retries} attempts (no PARAM_VALUE came back)")
        if pv.value != want:
            raise ParamError(f"{name}: the vehicle kept {pv.value:g} after PARAM_SET {want:g} (outside PX4's range for it? "
                             "see its parameter reference)")
        return pv


# ------------------------------------------------------------------------------------------------ rules
@dataclass(frozen=True)
class FlightContext:
    """What the checked flight is: ``mode`` ("position" | "attitude"); ``vision``: our mocap is forwarded as vision
    (the lab case: indoors, no GPS); ``plan_speed_xy_m_s``: the plan's (and take-off's) largest horizontal speed;
    ``rc_present``: whether the vehicle reports an RC receiver (SYS_STATUS; None: unknown)."""

    mode: str = "position"
    vision: bool = False
    plan_speed_xy_m_s: float = 0.0
    rc_present: bool | None = None


@dataclass(frozen=True)
class ParamRule:
    """One row of :data:`RULES`: ``names`` read (each a parameter of
    :data:`~flightsamp.bridge.px4_parameters.PX4_PARAMETERS`, the one table of PX4 names, checked here); ``judge(values,
    ctx)`` → a refusal (one line, the fix in it) or None; ``source``: where PX4 defines what the values mean."""

    names: tuple
    judge: object
    source: str
    summary: str = ""

    def __post_init__(self):
        for n in self.names:
            px4_name(n)


def _fix(name, value) -> str:
    return f"set it with --px4-param {name}={value}"


def _loss_t(v, ctx):
    t = float(v["COM_OF_LOSS_T"])
    if t <= 0.0:
        return (f"COM_OF_LOSS_T = {t:g} s: PX4 takes a setpoint as recent only within COM_OF_LOSS_T, so OFFBOARD can never "
                f"start; {_fix('COM_OF_LOSS_T', 1.0)}")
    if t < 0.1:
        return (f"COM_OF_LOSS_T = {t:g} s is shorter than one scheduling hiccup of the companion (0.1 s): a healthy "
                f"stream would trip the offboard-loss failsafe; {_fix('COM_OF_LOSS_T', 1.0)}")
    if t > 3.0:
        return (f"COM_OF_LOSS_T = {t:g} s: a dead companion would leave the vehicle flying its last setpoint that long "
                f"(limit 3 s); {_fix('COM_OF_LOSS_T', 1.0)}")
    return None


_LOSS_NAMES = {0: "position", 1: "altitude", 2: "stabilized", 3: "return", 4: "land", 5: "hold", 6: "terminate", 7: "disarm"}


def _loss_action(v, ctx):
    a = int(v["COM_OBL_RC_ACT"])
    name = _LOSS_NAMES.get(a, str(a))
    if a in (6, 7):
        why = "stops the motors in the air"
    elif a == 3 and ctx.vision:
        why = "climbs to the return altitude (RTL_RETURN_ALT) indoors"
    elif a in (1, 2) and int(v["COM_RC_IN_MODE"]) == 4:
        why = "is a mode flown on sticks, and COM_RC_IN_MODE = 4 (no RC)"
    else:
        return None
    return f"COM_OBL_RC_ACT = {a} ({name}) {why} when the setpoints stop; {_fix('COM_OBL_RC_ACT', 4)} (land) or 5 (hold)"


def _rc_except(v, ctx):
    if int(v["COM_RC_IN_MODE"]) != 4 and int(v["COM_RCL_EXCEPT"]) & 4:
        return ("COM_RCL_EXCEPT has its Offboard bit (bit 2, value 4) while RC is in use (COM_RC_IN_MODE != 4): losing the safety pilot's RC "
                "would not stop an offboard flight; clear bit 4 "
                f"({_fix('COM_RCL_EXCEPT', int(v['COM_RCL_EXCEPT']) & ~4)}) or fly without RC (COM_RC_IN_MODE=4)")
    return None


def _rc_mode(v, ctx):
    m = int(v["COM_RC_IN_MODE"])
    if m != 4 and ctx.rc_present is False:
        return (f"COM_RC_IN_MODE = {m} but the vehicle reports no RC receiver: PX4 refuses to arm without manual control "
                f"input; {_fix('COM_RC_IN_MODE', 4)} (RC disabled) or connect the RC")
    return None


def _dll(v, ctx):
    a = int(v["NAV_DLL_ACT"])
    if a in (5, 6):
        return (f"NAV_DLL_ACT = {a} ({'terminate' if a == 5 else 'disarm'}) stops the motors in the air when the ground "
                f"station link drops; {_fix('NAV_DLL_ACT', 0)} (or 1 hold, 3 land)")
    if a == 2 and ctx.vision:
        return f"NAV_DLL_ACT = 2 (return) climbs to the return altitude indoors; {_fix('NAV_DLL_ACT', 0)} (or 1 hold, 3 land)"
    return None


def _ev_ctrl(v, ctx):
    if not ctx.vision:
        return None
    bits = int(v["EKF2_EV_CTRL"])
    missing = [n for b, n in ((1, "horizontal position"), (2, "vertical position"), (8, "yaw")) if not bits & b]
    if missing:
        return (f"EKF2_EV_CTRL = {bits} does not fuse the vision {', '.join(missing)}: EKF2 would ignore the mocap we send "
                f"(and its local frame would not be the mocap frame); {_fix('EKF2_EV_CTRL', 15)}")
    return None


def _hgt_ref(v, ctx):
    if ctx.vision and int(v["EKF2_HGT_REF"]) != 3:
        return (f"EKF2_HGT_REF = {int(v['EKF2_HGT_REF'])}: with mocap the height reference must be vision (3), or the height "
                f"follows the barometer/GPS instead of the mocap frame; {_fix('EKF2_HGT_REF', 3)}")
    return None


def _gps_ctrl(v, ctx):
    if ctx.vision and int(v["EKF2_GPS_CTRL"]) & 1:
        return (f"EKF2_GPS_CTRL = {int(v['EKF2_GPS_CTRL'])} fuses GPS position with the mocap: the local frame is then the GPS "
                f"one, not the mocap frame; {_fix('EKF2_GPS_CTRL', 0)}")
    return None


def _vel_max(v, ctx):
    vmax = float(v["MPC_XY_VEL_MAX"])
    if ctx.mode == "position" and ctx.plan_speed_xy_m_s > vmax:
        return (f"the plan flies {ctx.plan_speed_xy_m_s:.2f} m/s horizontally, above MPC_XY_VEL_MAX = {vmax:g} m/s (PX4's "
                f"position controller clips it and lags the plan); {_fix('MPC_XY_VEL_MAX', math.ceil(ctx.plan_speed_xy_m_s * 1.2 * 10) / 10)}")
    return None


def _thr_hover(v, ctx):
    h = float(v["MPC_THR_HOVER"])
    if ctx.mode == "attitude" and not (0.1 <= h <= 0.8):
        return (f"MPC_THR_HOVER = {h:g} is outside PX4's 0.1–0.8: attitude mode scales its thrust by it; "
                "fly a hover in Position mode so PX4 learns it, or set it")
    return None


#: The parameters a flight relies on, checked before arming (docs/flying.md shows the table).
RULES: tuple[ParamRule, ...] = (
    ParamRule(("COM_OF_LOSS_T",), _loss_t, "commander_params.c COM_OF_LOSS_T; HealthAndArmingChecks/checks/offboardCheck.cpp",
              "0.1 s ≤ COM_OF_LOSS_T ≤ 3 s"),
    ParamRule(("COM_OBL_RC_ACT", "COM_RC_IN_MODE"), _loss_action, "commander_params.c COM_OBL_RC_ACT",
              "not terminate/disarm; not return indoors; not a stick mode without RC"),
    ParamRule(("COM_RCL_EXCEPT", "COM_RC_IN_MODE"), _rc_except, "commander_params.c COM_RCL_EXCEPT",
              "RC loss not ignored in offboard while RC is in use"),
    ParamRule(("COM_RC_IN_MODE",), _rc_mode, "commander_params.c COM_RC_IN_MODE; checks/rcAndDataLinkCheck.cpp, modeCheck.cpp",
              "4 when the vehicle has no RC"),
    ParamRule(("NAV_DLL_ACT",), _dll, "navigator_params.c NAV_DLL_ACT", "not terminate/disarm; not return indoors"),
    ParamRule(("EKF2_EV_CTRL",), _ev_ctrl, "ekf2 params_external_vision.yaml EKF2_EV_CTRL",
              "with mocap: horizontal + vertical position and yaw bits (1, 2, 8)"),
    ParamRule(("EKF2_HGT_REF",), _hgt_ref, "ekf2 module.yaml EKF2_HGT_REF", "with mocap: 3 (vision)"),
    ParamRule(("EKF2_GPS_CTRL",), _gps_ctrl, "ekf2 params_gnss.yaml EKF2_GPS_CTRL", "with mocap: no GPS position (bit 1)"),
    ParamRule(("MPC_XY_VEL_MAX",), _vel_max, "mc_pos_control multicopter_position_control_limits_params.c MPC_XY_VEL_MAX",
              "position mode: plan speed ≤ MPC_XY_VEL_MAX"),
    ParamRule(("MPC_THR_HOVER",), _thr_hover, "mc_pos_control multicopter_position_control_params.c MPC_THR_HOVER",
              "attitude mode: 0.1–0.8 (the thrust scale)"),
)

#: Every parameter :data:`RULES` reads.
CHECKED = tuple(dict.fromkeys(n for r in RULES for n in r.names))


@dataclass
class ParamCheck:
    """The values read (name → value) and the refusals (one line each); ``ok`` when there is none."""

    values: dict = field(default_factory=dict)
    refusals: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.refusals


def check(values: dict, ctx: FlightContext) -> ParamCheck:
    """Judge ``values`` (name → value, every name of :data:`CHECKED`) for the flight ``ctx``; a missing value is a
    refusal of its own."""
    out = ParamCheck(dict(values))
    for rule in RULES:
        missing = [n for n in rule.names if n not in values]
        if missing:
            out.refusals.append(f"{', '.join(missing)}: not read from the vehicle (a PX4 older than v1.14, or the link lost "
                                "the answers); check the parameter exists and the link")
            continue
        why = rule.judge(values, ctx)
        if why:
            out.refusals.append(why)
    return out


def parse_assignment(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` (``--px4-param``) as (name, value); ValueError (one line) otherwise."""
    name, sep, value = str(text).partition("=")
    name = name.strip()
    if not sep or not name or len(name) > 16 or not all(c.isalnum() or c == "_" for c in name):
        raise ValueError(f"--px4-param {text!r}: expected NAME=VALUE with a PX4 parameter name (letters, digits, _; at most 16)")
    try:
        v = float(value)
    except ValueError:
        raise ValueError(f"--px4-param {text!r}: {value!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"--px4-param {text!r}: the value must be finite")
    return name.upper(), v


__all__ = ["CHECKED", "FlightContext", "ParamCheck", "ParamClient", "ParamError", "ParamRule", "ParamValue", "RULES",
           "check", "decode", "encode", "param_name", "parse_assignment"]
