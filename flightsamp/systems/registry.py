"""The registry of every :class:`~flightsamp.systems.base.System`: add a robot with one module and one line here."""

from __future__ import annotations

from flightsamp.systems.base import System
from flightsamp.systems.diff_drive import DIFF_DRIVE
from flightsamp.systems.quadrotor import QUADROTOR

#: Every registered system by name, in the order the mission schema lists them.
SYSTEMS: dict[str, System] = {s.name: s for s in (QUADROTOR, DIFF_DRIVE)}
SYSTEM_NAMES: tuple[str, ...] = tuple(SYSTEMS)


def get_system(name: str) -> System:
    """The registered system called ``name``; ValueError (one line, naming the known systems) otherwise."""
    try:
        return SYSTEMS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown system {name!r}; known systems: {', '.join(SYSTEM_NAMES)}") from None
