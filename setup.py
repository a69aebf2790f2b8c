"""Package layout that pyproject.toml cannot express (the project's metadata is in pyproject.toml).

The top-level ``missions/`` folder, the missions' source of truth, is installed as the package-data folder
``flightsamp/missions/`` (``package_dir``), so a wheel install finds them with importlib.resources
(:mod:`flightsamp.bundled`); a checkout or an editable install reads ``missions/`` itself. The top-level ``sim``
package is still installed as ``sim``.
"""

from setuptools import find_packages, setup

setup(
    # the data folders (no __init__.py) are listed as packages so that their package data is installed
    packages=[*find_packages(include=["flightsamp", "flightsamp.*", "sim", "sim.*"]), "flightsamp.learning.models", "flightsamp.missions"],
    package_dir={"flightsamp.missions": "missions"},
)
