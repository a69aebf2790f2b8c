"""The PX4 parameters flightsamp names, each once: its MAVLink type, PX4's default, bounds or allowed values, unit,
the PX4-Autopilot file that defines it, and what the project relies on.

Sources: PX4-Autopilot, the release/1.14–1.15 parameter definitions (the project's PX4 v1.15.4 SITL was built from
them), file by file in :attr:`Px4Param.source`. The bridge's rules (:data:`flightsamp.bridge.params.RULES`) read names
from here, the SIL vehicle (:mod:`flightsamp.sim.sitl.params`) takes its metadata from here, and the docs check
(``tools/docs/px4_names.py``, ``tests/cli/test_readme_px4_names.py``) accepts these names. Parameters the SIL vehicle
does not have carry no type (``type`` None): the docs name them, nothing reads them over MAVLink.

On the wire (MAVLink parameter protocol, PX4's MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): an INT32 travels as
its four bytes in PARAM_VALUE / PARAM_SET's float field, a REAL32 as the float (:mod:`flightsamp.bridge.params`).
"""

from __future__ import annotations

from dataclasses import dataclass

#: MAV_PARAM_TYPE values of PX4's parameters (MAVLink's MAV_PARAM_TYPE enum).
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

_COMMANDER = "src/modules/commander/commander_params.c"
_EV = "src/modules/ekf2/params_external_vision.yaml"
_MPC = "src/modules/mc_pos_control/multicopter_position_control_params.c"


@dataclass(frozen=True)
class Px4Param:
    """One PX4 parameter: ``type`` MAV_PARAM_TYPE (6 INT32, 9 REAL32; None: not on the SIL vehicle), ``default``
    PX4's, ``min``/``max`` or ``values`` (an enum's allowed values), ``unit``, ``source`` (the PX4-Autopilot file that
    defines it), ``meaning`` (what the docs and rules rely on)."""

    name: str
    source: str
    meaning: str
    type: int | None = None
    default: float | None = None
    min: float | None = None
    max: float | None = None
    values: tuple | None = None
    unit: str = ""


_ALL = (
    # the SIL vehicle's parameters (order: its PARAM_REQUEST_LIST indices)
    Px4Param("COM_OF_LOSS_T", _COMMANDER, "FLOAT s, default 1.0, 0-60", MAV_PARAM_TYPE_REAL32, 1.0, 0.0, 60.0, unit="s"),
    Px4Param("COM_OBL_RC_ACT", _COMMANDER,
             "0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm",
             MAV_PARAM_TYPE_INT32, 0, values=(0, 1, 2, 3, 4, 5, 6, 7)),
    Px4Param("EKF2_EV_CTRL", _EV + " (module.yaml before the split)",
             "bitmask 0-15: horizontal, vertical position, velocity, yaw; default 0", MAV_PARAM_TYPE_INT32, 0, 0, 15),
    Px4Param("EKF2_HGT_REF", "src/modules/ekf2/module.yaml", "enum 0 baro, 1 GPS, 2 range, 3 vision; default 1",
             MAV_PARAM_TYPE_INT32, 1, values=(0, 1, 2, 3)),
    Px4Param("COM_RC_IN_MODE", _COMMANDER, "INT32 0-4, default 3; 4: no RC (manual control disabled)",
             MAV_PARAM_TYPE_INT32, 3, 0, 4),
    Px4Param("EKF2_EV_DELAY", _EV, "FLOAT ms, 0-300", MAV_PARAM_TYPE_REAL32, 0.0, 0.0, 300.0, unit="ms"),
    Px4Param("EKF2_GPS_CTRL", "src/modules/ekf2/params_gnss.yaml",
             "bitmask, default 7: lon/lat, altitude, 3D velocity; max 15", MAV_PARAM_TYPE_INT32, 7, 0, 15),
    Px4Param("COM_RCL_EXCEPT", _COMMANDER,
             "bitmask, default 0, max 31: bit 0 Mission, bit 1 Hold/Auto, bit 2 Offboard (value 4), bit 3 external mode, "
             "bit 4 altitude cruise", MAV_PARAM_TYPE_INT32, 0, 0, 31),
    Px4Param("NAV_DLL_ACT", "src/modules/navigator/navigator_params.c",
             "INT32, default 0; 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm",
             MAV_PARAM_TYPE_INT32, 0, values=(0, 1, 2, 3, 5, 6)),
    Px4Param("MPC_XY_VEL_MAX", "src/modules/mc_pos_control/multicopter_position_control_limits_params.c",
             "FLOAT, default 12, 0-20 m/s", MAV_PARAM_TYPE_REAL32, 12.0, 0.0, 20.0, unit="m/s"),
    Px4Param("MPC_THR_HOVER", _MPC, "hover thrust, normalised; FLOAT, default 0.5, 0.1-0.8",
             MAV_PARAM_TYPE_REAL32, 0.5, 0.1, 0.8),
    # named by the docs only
    Px4Param("MPC_TILTMAX_AIR", _MPC, "maximum tilt in air, deg, default 45"),
    Px4Param("COM_DL_LOSS_T", _COMMANDER, "data link loss timeout, s (NAV_DLL_ACT then acts)"),
    Px4Param("MPC_USE_HTE", _MPC, "use the hover thrust estimator's estimate for MPC_THR_HOVER"),
    Px4Param("MAV_x_RATE", "src/modules/mavlink/module.yaml (MAV_0_RATE, MAV_1_RATE, ...)",
             "maximum data rate of MAVLink instance x, B/s"),
    Px4Param("MAV_SIGN_CFG", "src/modules/mavlink/mavlink_params.c (PX4 v1.13-v1.17; removed in v1.18)",
             "MAVLink 2 signing configuration (the key itself: SETUP_SIGNING message over USB)"),
)

#: name -> Px4Param: every PX4 parameter flightsamp names.
PX4_PARAMETERS: dict[str, Px4Param] = {p.name: p for p in _ALL}

#: The parameters the SIL vehicle has (with a MAVLink type), in its PARAM_REQUEST_LIST order.
SIL_PARAMETERS: tuple[Px4Param, ...] = tuple(p for p in _ALL if p.type is not None)


def px4_name(name: str) -> str:
    """``name`` when it is a parameter of :data:`PX4_PARAMETERS`; KeyError (naming the table) otherwise."""
    if name not in PX4_PARAMETERS:
        raise KeyError(f"{name!r} is not in flightsamp.bridge.px4_parameters.PX4_PARAMETERS (add it there, with its source)")
    return name
