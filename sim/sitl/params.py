"""The SIL vehicle's parameters with PX4's metadata: type, default, bounds (or allowed values), unit.

Sources (PX4-Autopilot, the release/1.14–1.15 parameter definitions the project's PX4 v1.15.4 SITL was built from):

- ``src/modules/commander/commander_params.c``: COM_OF_LOSS_T (FLOAT, default 1.0, ``@min 0 @max 60``, s),
  COM_OBL_RC_ACT (INT32, default 0, ``@value`` 0 Position … 7 Disarm), COM_RC_IN_MODE (INT32, ``@min 0 @max 4``).
- ``src/modules/ekf2/params_external_vision.yaml`` (``module.yaml`` before the split): EKF2_EV_CTRL (bitmask,
  default 0, min 0, max 15), EKF2_EV_DELAY (float, default 0, min 0, max 300, ms).
- ``src/modules/ekf2/module.yaml``: EKF2_HGT_REF (enum 0 barometric, 1 GPS, 2 range sensor, 3 vision; default 1).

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
    ParamSpec("COM_RC_IN_MODE", MAV_PARAM_TYPE_INT32, 0, 0, 4),
    ParamSpec("EKF2_EV_DELAY", MAV_PARAM_TYPE_REAL32, 0.0, 0.0, 300.0, unit="ms"),
)
#: name -> ParamSpec. COM_RC_IN_MODE's default is the SIL vehicle's 0 (PX4 1.14+: 3); the others are PX4's.
PX4_PARAMS: dict[str, ParamSpec] = {s.name: s for s in _SPECS}


def spec(name: str) -> ParamSpec:
    try:
        return PX4_PARAMS[name]
    except KeyError:
        raise ParamError(f"unknown parameter {name!r} (the SIL vehicle has {', '.join(PX4_PARAMS)})") from None


def check(name: str, value) -> float:
    """``value`` for parameter ``name`` as stored; ParamError (one line) if PX4's metadata does not allow it."""
    return spec(name).check(value)


def defaults() -> dict[str, tuple[float, int]]:
    """name -> (default value, MAV_PARAM_TYPE), the form of ``VehicleConfig.params``."""
    return {s.name: (s.default, s.type) for s in _SPECS}


__all__ = ["PX4_PARAMS", "ParamError", "ParamSpec", "check", "defaults", "spec"]
