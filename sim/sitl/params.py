"""The SIL vehicle's parameters with PX4's metadata: type, default, bounds (or allowed values), unit.

Sources (PX4-Autopilot, the release/1.14–1.15 parameter definitions the project's PX4 v1.15.4 SITL was built from):

- ``src/modules/commander/commander_params.c``: COM_OF_LOSS_T (FLOAT, default 1.0, ``@min 0 @max 60``, s),
  COM_OBL_RC_ACT (INT32, default 0, ``@value`` 0 Position … 7 Disarm), COM_RC_IN_MODE (INT32, default 3, ``@min 0 @max 4``; 4: no RC).
- ``src/modules/ekf2/params_external_vision.yaml`` (``module.yaml`` before the split): EKF2_EV_CTRL (bitmask,
  default 0, min 0, max 15), EKF2_EV_DELAY (float, default 0, min 0, max 300, ms).
- ``src/modules/ekf2/module.yaml``: EKF2_HGT_REF (enum 0 barometric, 1 GPS, 2 range sensor, 3 vision; default 1).
- ``src/modules/ekf2/params_gnss.yaml``: EKF2_GPS_CTRL (bitmask, default 7: lon/lat, altitude, 3D velocity; max 15).
- ``src/modules/commander/commander_params.c``: COM_RCL_EXCEPT (bitmask, default 0, max 31: 1 mission, 2 hold,
  4 offboard, 8 external mode, 16 altitude cruise).
- ``src/modules/navigator/navigator_params.c``: NAV_DLL_ACT (INT32, default 0; 0 disabled, 1 hold, 2 return, 3 land,
  5 terminate, 6 disarm).
- ``src/modules/mc_pos_control/multicopter_position_control_limits_params.c`` / ``…_params.c``: MPC_XY_VEL_MAX
  (FLOAT, default 12, 0–20 m/s), MPC_THR_HOVER (FLOAT, default 0.5, 0.1–0.8, normalised thrust).

On the wire (MAVLink parameter protocol, PX4's MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE): an INT32 travels as
its four bytes in PARAM_VALUE / PARAM_SET's float field, a REAL32 as the float (:mod:`flightsamp.bridge.params`).

A value is refused when it is not finite, outside [min, max], not one of an enum's values, or (INT32) not an
integer. PX4's own ``param set`` stores out-of-range values and leaves the bounds to the ground station; the SIL
vehicle enforces them, so that no write — from the command line or over MAVLink — can switch a failsafe off
(COM_OF_LOSS_T = 1e30: the offboard-loss failsafe never fires; −5: it fires while setpoints stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: MAV_PARAM_TYPE values used here.
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


class ParamError(ValueError):
    """A parameter name or value the vehicle refuses (one line)."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's metadata: MAV_PARAM_TYPE (6 INT32, 9 REAL32), default, bounds or enum values, unit."""

    name: str
    type: int
    default: float
    min: float | None = None
    max: float | None = None
    values: tuple | None = None      # enum: the allowed values (min/max then unused)
    unit: str = ""

    def check(self, value) -> float:
        """``value`` as stored (float); ParamError if PX4's metadata does not allow it."""
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{self.name}: not a number: {value!r}") from None
        unit = f" {self.unit}" if self.unit else ""
        if not math.isfinite(v):
            raise ParamError(f"{self.name}: not a finite number: {value!r}")
        if self.type == MAV_PARAM_TYPE_INT32 and v != int(v):
            raise ParamError(f"{self.name}: an integer parameter, got {value!r}")
        if self.values is not None:
            if v not in self.values:
                raise ParamError(f"{self.name}: {value!r} is not one of {', '.join(str(x) for x in self.values)}")
            return v
        if self.min is not None and v < self.min:
            raise ParamError(f"{self.name}: {value!r} is below its minimum {self.min:g}{unit}")
        if self.max is not None and v > self.max:
            raise ParamError(f"{self.name}: {value!r} is above its maximum {self.max:g}{unit}")
        return v


_SPECS = (
    ParamSpec("COM_OF_LOSS_T", MAV_PARAM_TYPE_REAL32, 1.0, 0.0, 60.0, unit="s"),
    ParamSpec("COM_OBL_RC_ACT", MAV_PARAM_TYPE_INT32, 0, values=(0, 1, 2, 3, 4, 5, 6, 7)),
    ParamSpec("EKF2_EV_CTRL", MAV_PARAM_TYPE_INT32, 0, 0, 15),
    ParamSpec("EKF2_HGT_REF", MAV_PARAM_TYPE_INT32, 1, values=(0, 1, 2, 3)),
    ParamSpec("COM_RC_IN_MODE", MAV_PARAM_TYPE_INT32, 3, 0, 4),
    ParamSpec("EKF2_EV_DELAY", MAV_PARAM_TYPE_REAL32, 0.0, 0.0, 300.0, unit="ms"),
    ParamSpec("EKF2_GPS_CTRL", MAV_PARAM_TYPE_INT32, 7, 0, 15),
    ParamSpec("COM_RCL_EXCEPT", MAV_PARAM_TYPE_INT32, 0, 0, 31),
    ParamSpec("NAV_DLL_ACT", MAV_PARAM_TYPE_INT32, 0, values=(0, 1, 2, 3, 5, 6)),
    ParamSpec("MPC_XY_VEL_MAX", MAV_PARAM_TYPE_REAL32, 12.0, 0.0, 20.0, unit="m/s"),
    ParamSpec("MPC_THR_HOVER", MAV_PARAM_TYPE_REAL32, 0.5, 0.1, 0.8),
)
#: name -> ParamSpec, with PX4's (v1.15) defaults.
PX4_PARAMS: dict[str, ParamSpec] = {s.name: s for s in _SPECS}

#: The SIL vehicle is configured as the mocap lab's PX4 that docs/flying.md describes (no RC, no GPS, vision fused,
#: vision height): these values replace PX4's defaults in :func:`defaults`. MPC_THR_HOVER is set by the vehicle
#: from its model (the value PX4's hover-thrust estimator learns), unless configured.
LAB_VALUES = {"COM_RC_IN_MODE": 4, "EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0}


def spec(name: str) -> ParamSpec:
    try:
        return PX4_PARAMS[name]
    except KeyError:
        raise ParamError(f"unknown parameter {name!r} (the SIL vehicle has {', '.join(PX4_PARAMS)})") from None


def check(name: str, value) -> float:
    """``value`` for parameter ``name`` as stored; ParamError (one line) if PX4's metadata does not allow it."""
    return spec(name).check(value)


def defaults(lab: bool = True) -> dict[str, tuple[float, int]]:
    """name -> (value, MAV_PARAM_TYPE), the form of ``VehicleConfig.params``: PX4's defaults, with
    :data:`LAB_VALUES` over them when ``lab``."""
    over = LAB_VALUES if lab else {}
    return {s.name: (float(over.get(s.name, s.default)), s.type) for s in _SPECS}


__all__ = ["LAB_VALUES", "PX4_PARAMS", "ParamError", "ParamSpec", "check", "defaults", "spec"]
