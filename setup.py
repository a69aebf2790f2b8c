"""Package layout that pyproject.toml cannot express (the project's metadata is in pyproject.toml).

The top-level ``missions/`` folder, the missions' source of truth, is installed as the package-data folder
``flightsamp/missions/`` (``package_dir``), so a wheel install finds them with importlib.resources
(:mod:`flightsamp.bundled`); a checkout or an editable install reads ``missions/`` itself. The top-level ``sim/``
folder (the SIL simulator and the Monte Carlo harness) is installed as the subpackage ``flightsamp.sim``
(``package_dir``): no top-level ``sim`` module is installed, and the code imports it as ``flightsamp.sim`` in a
checkout too (the editable install maps that name onto the folder).
"""

from setuptools import find_packages, setup

setup(
    # the data folders (no __init__.py) are listed as packages so that their package data is installed
    packages=[*find_packages(include=["flightsamp", "flightsamp.*"]),
              *(f"flightsamp.{p}" for p in find_packages(include=["sim", "sim.*"])),
              "flightsamp.learning.models", "flightsamp.missions"],
    package_dir={"flightsamp.missions": "missions", "flightsamp.sim": "sim"},
)
