"""Planners by name (the CLI edge's registry; library code passes classes explicitly)."""

from __future__ import annotations

import importlib

from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR

#: name → (module, class) of every planner ``flightsamp plan --planner`` knows.
PLANNERS = {
    "rrt": ("flightsamp.planning.rrt", "RRT"),
    "rrt_star": ("flightsamp.planning.rrt_star", "RRTStar"),
    "sarrt": ("flightsamp.planning.sarrt", "SARRT"),
    "sarrt_star": ("flightsamp.planning.sarrt", "SARRTStar"),
    "lazy_sarrt": ("flightsamp.planning.lazy", "LazySARRT"),
    "lazy_sarrt_star": ("flightsamp.planning.lazy", "LazySARRTStar"),
    "decoupled": ("flightsamp.planning.decoupled", "Decoupled"),
    "sst_star": ("flightsamp.planning.sst", "SSTStar"),
    "sasst_star": ("flightsamp.planning.sasst", "SASSTStar"),
    "randup_rrt": ("flightsamp.planning.randup", "RandUPRRT"),
    "deep_sarrt": ("flightsamp.planning.deep", "DeepSARRT"),
    "deep_sarrt_star": ("flightsamp.planning.deep", "DeepSARRTStar"),
}

#: The DeepSARRT planners use the integrator their shipped GRU was trained on (its card's
#: ``valid_for.closed_loop.integrator``: Euler); every other planner uses
#: :data:`flightsamp.sensitivity.closed_loop.DEFAULT_INTEGRATOR` when ``--integrator`` is not given.
PLANNER_INTEGRATOR = {"deep_sarrt": "euler", "deep_sarrt_star": "euler"}


def default_integrator(name: str) -> str:
    """The tube integrator ``flightsamp plan --planner name`` uses by default."""
    return PLANNER_INTEGRATOR.get(name, DEFAULT_INTEGRATOR)


def planner_class(name: str):
    """The planner class registered as ``name``; ValueError listing the known names otherwise."""
    try:
        mod, cls = PLANNERS[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; known: {', '.join(sorted(PLANNERS))}") from None
    return getattr(importlib.import_module(mod), cls)
