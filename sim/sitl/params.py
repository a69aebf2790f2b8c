"""The SIL vehicle's parameters with PX4's metadata: type, default, bounds (or allowed values), unit.

The names, metadata and their PX4 sources are :data:`flightsamp.bridge.px4_parameters.SIL_PARAMETERS` (one table for
the bridge's rules, this vehicle and the docs check); this module adds the vehicle's side: validation of a write and
the lab configuration.

A value is refused when it is not finite, outside [min, max], not one of an enum's values, or (INT32) not an
integer. PX4's own ``param set`` stores out-of-range values and leaves the bounds to the ground station; the SIL
vehicle enforces them, so that no write — from the command line or over MAVLink — can switch a failsafe off
(COM_OF_LOSS_T = 1e30: the offboard-loss failsafe never fires; −5: it fires while setpoints stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightsamp.bridge.px4_parameters import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, SIL_PARAMETERS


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


_SPECS = tuple(ParamSpec(p.name, p.type, p.default, p.min, p.max, p.values, p.unit) for p in SIL_PARAMETERS)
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


__all__ = ["LAB_VALUES", "MAV_PARAM_TYPE_INT32", "MAV_PARAM_TYPE_REAL32", "PX4_PARAMS", "ParamError", "ParamSpec", "check", "defaults", "spec"]
