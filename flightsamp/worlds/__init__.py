"""Worlds and missions: mission files, the thesis's environments, robust feasibility (appendix A).

- :mod:`~flightsamp.worlds.schema`: the mission's frozen dataclasses (:class:`Mission`, :class:`Ring`, …).
- :mod:`~flightsamp.worlds.mission`: reading and validating mission files, :func:`load_mission`, :class:`MissionError`.
- :mod:`~flightsamp.worlds.geometry`: obstacle and robot shapes, rotations, AABBs, windows and ring stands.
- :mod:`~flightsamp.worlds.rings`: ring → desired state that threads it with the perch (§6.3.2).
- :mod:`~flightsamp.worlds.feasibility`: pybullet world, robust input/collision checks, result object.

pybullet is imported only when a collision world is built.
"""

from flightsamp.worlds._reader import MissionError
from flightsamp.worlds.mission import load_mission, loads_mission
from flightsamp.worlds.schema import Mission

__all__ = ["Mission", "MissionError", "load_mission", "loads_mission"]
