"""Robots as objects: :class:`System` (layouts, parameter types, kernel spec, limits, steering, simulator) and the
registry :data:`SYSTEMS` / :func:`get_system`.

- :mod:`~flightsamp.systems.base`: the :class:`System` dataclass.
- :mod:`~flightsamp.systems.quadrotor`: quadrotor + Lee controller, kinospline steering (thesis §4.1.5.2, Chapter 6).
- :mod:`~flightsamp.systems.diff_drive`: differential drive + DFL controller, Dubins steering (§4.1.5.1).
- :mod:`~flightsamp.systems.registry`: :data:`SYSTEMS`, :func:`get_system`.
"""

from flightsamp.systems.base import System
from flightsamp.systems.registry import SYSTEM_NAMES, SYSTEMS, get_system

__all__ = ["SYSTEMS", "SYSTEM_NAMES", "System", "get_system"]
