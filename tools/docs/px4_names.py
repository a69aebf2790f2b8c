"""PX4 parameters the docs name, with where PX4 defines them: the one table
:data:`flightsamp.bridge.px4_parameters.PX4_PARAMETERS` (PX4-Autopilot sources, release/1.14–1.15, the project's SITL
being v1.15.4), in the form the docs check reads.

``tests/cli/test_readme_px4_names.py`` checks every PX4 name in README.md and docs/*.md against this table and
pymavlink's MAVLink enums and messages, so a name PX4 does not have cannot enter the docs.
"""

from __future__ import annotations

from flightsamp.bridge.px4_parameters import PX4_PARAMETERS

#: name -> (PX4-Autopilot file that defines it, what the docs rely on)
DOCUMENTED_PX4_PARAMS: dict[str, tuple[str, str]] = {n: (p.source, p.meaning) for n, p in PX4_PARAMETERS.items()}
