"""Constants shared by the worlds tests: the shipped missions and a minimal valid mission text."""

from __future__ import annotations

from pathlib import Path

MISSIONS_DIR = Path(__file__).resolve().parents[2] / "missions"
SHIPPED = sorted(MISSIONS_DIR.glob("*.toml"))

#: The smallest valid quadrotor mission: one box, a box robot, start and goal.
MINIMAL = """
format = "flightsamp-mission"
version = 1
name = "minimal"
system = "quadrotor"

[world]
bounds_min_m = [-2.0, -2.0, 0.0]
bounds_max_m = [2.0, 2.0, 2.0]

[[world.obstacles]]
name = "block"
kind = "box"
center_m = [0.0, 0.0, 1.0]
size_m = [0.4, 0.4, 2.0]

[robot]
[[robot.collision]]
name = "frame"
kind = "box"
center_m = [0.0, 0.0, 0.0]
size_m = [0.5, 0.5, 0.2]

[start]
pos_m = [-1.5, 0.0, 1.0]

[goal]
pos_m = [1.5, 0.0, 1.0]
"""

#: The obstacle block of MINIMAL, for tests that replace or remove it.
MINIMAL_BLOCK = 'kind = "box"\ncenter_m = [0.0, 0.0, 1.0]\nsize_m = [0.4, 0.4, 2.0]\n'
