"""The missions shipped with flightsamp (``missions/*.toml``), wherever flightsamp is installed.

The top-level ``missions/`` folder of the source tree is the source of truth. A wheel (``pip install .``) installs
a copy of it as package data, ``flightsamp/missions/`` (``setup.py`` maps that package folder to ``missions/``);
a source checkout or an editable install reads ``missions/`` beside the ``flightsamp`` package. :func:`missions_dir`
finds them through :mod:`importlib.resources` in the first case and falls back to the checkout in the second.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def source_root() -> Path:
    """The folder that holds the ``flightsamp`` package (found through :mod:`importlib.resources`): the root of a
    source checkout or an editable install (beside ``pyproject.toml``, ``missions/``, ``tools/``), else the
    ``site-packages`` folder of an installed wheel."""
    return Path(str(resources.files("flightsamp"))).resolve().parent


def missions_dir() -> Path:
    """The folder of the bundled missions (package data of an installed wheel, else the checkout's ``missions/``)."""
    packaged = resources.files("flightsamp") / "missions"
    if packaged.is_dir():  # a regular (not zipped) installation: a real folder
        return Path(str(packaged))
    return source_root() / "missions"


def bundled_mission(name: str) -> Path:
    """The bundled mission file ``NAME.toml`` (e.g. ``"window"``); FileNotFoundError naming the available ones."""
    path = missions_dir() / f"{name}.toml"
    if not path.is_file():
        names = sorted(p.stem for p in missions_dir().glob("*.toml"))
        raise FileNotFoundError(f"no bundled mission {name!r} in {missions_dir()}; available: {', '.join(names) or 'none'}")
    return path


__all__ = ["bundled_mission", "missions_dir", "source_root"]
