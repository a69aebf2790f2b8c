"""The SIL vehicle's parameters with PX4's metadata: type, default, bounds (or allowed values), unit.

The names, metadata and their PX4 sources are :data:`flightsamp.bridge.px4_parameters.SIL_PARAMETERS` (one table for
the bridge's rules, this vehicle and the docs check); this module adds the vehicle's side: validation of a write and
the lab configuration. The metadata are the table's :class:`~flightsamp.bridge.px4_parameters.Px4Param` entries.

A value is refused when it is not finite, outside [min, max], not one of an enum's values, or (INT32) not an
integer. PX4's own ``param set`` stores out-of-range values and leaves the bounds to the ground station; the SIL
vehicle enforces them, so that no write — from the command line or over MAVLink — can switch a failsafe off
(COM_OF_LOSS_T = 1e30: the offboard-loss failsafe never fires; −5: it fires while setpoints stream).
"""

from __future__ import annotations

import math

from flightsamp.bridge.px4_parameters import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, SIL_PARAMETERS, Px4Param


class ParamError(ValueError):
    """A parameter name or value the vehicle refuses (one line)."""


def check_value(param: Px4Param, value) -> float:
    """``value`` for ``param`` (one of :data:`SIL_PARAMETERS`) as stored (float); ParamError if PX4's metadata does
    not allow it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParamError(f"{param.name}: not a number: {value!r}") from None
    unit = f" {param.unit}" if param.unit else ""
    if not math.isfinite(v):
        raise ParamError(f"{param.name}: not a finite number: {value!r}")
    if param.type == MAV_PARAM_TYPE_INT32 and v != int(v):
        raise ParamError(f"{param.name}: an integer parameter, got {value!r}")
    if param.values is not None:
        if v not in param.values:
            raise ParamError(f"{param.name}: {value!r} is not one of {', '.join(str(x) for x in param.values)}")
        return v
    if param.min is not None and v < param.min:
        raise ParamError(f"{param.name}: {value!r} is below its minimum {param.min:g}{unit}")
    if param.max is not None and v > param.max:
        raise ParamError(f"{param.name}: {value!r} is above its maximum {param.max:g}{unit}")
    return v


#: name -> the table's entry (:data:`SIL_PARAMETERS`: MAVLink type, PX4's (v1.15) default, bounds or enum values,
#: unit), in the vehicle's PARAM_REQUEST_LIST order.
PX4_PARAMS: dict[str, Px4Param] = {p.name: p for p in SIL_PARAMETERS}

#: The SIL vehicle is configured as the mocap lab's PX4 that docs/flying.md describes (no RC, no GPS, vision fused,
#: vision height): these values replace PX4's defaults in :func:`defaults`. MPC_THR_HOVER is set by the vehicle
#: from its model (the value PX4's hover-thrust estimator learns), unless configured.
LAB_VALUES = {"COM_RC_IN_MODE": 4, "EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0}


def spec(name: str) -> Px4Param:
    """The metadata of SIL parameter ``name``; ParamError (one line) if the vehicle has no such parameter."""
    try:
        return PX4_PARAMS[name]
    except KeyError:
        raise ParamError(f"unknown parameter {name!r} (the SIL vehicle has {', '.join(PX4_PARAMS)})") from None


def check(name: str, value) -> float:
    """``value`` for parameter ``name`` as stored; ParamError (one line) if PX4's metadata does not allow it."""
    return check_value(spec(name), value)


def defaults(lab: bool = True) -> dict[str, tuple[float, int]]:
    """name -> (value, MAV_PARAM_TYPE), the form of ``VehicleConfig.params``: PX4's defaults, with
    :data:`LAB_VALUES` over them when ``lab``."""
    over = LAB_VALUES if lab else {}
    return {s.name: (float(over.get(s.name, s.default)), s.type) for s in SIL_PARAMETERS}


__all__ = ["LAB_VALUES", "MAV_PARAM_TYPE_INT32", "MAV_PARAM_TYPE_REAL32", "PX4_PARAMS", "ParamError", "check", "check_value", "defaults", "spec"]
