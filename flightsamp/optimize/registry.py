"""Local optimisers by name: the one registry of ``flightsamp plan --optimize`` and of every other lookup by name.

Each entry names the objective its optimiser works on:

* ``"accuracy"``: A-Optim (Algorithm 6.1 line 4), eq. 6.1 at the ``list_d`` states on an
  :class:`~flightsamp.optimize.base.AccuracyProblem`, pieces kept (the CLI's ``--optimize`` choices);
* ``"sensitivity"``: a path cost of the whole trajectory (eq. 4.2 by default) on a
  :class:`~flightsamp.optimize.shortcut.SensitivityProblem` (the decoupled planner's second stage, §4.2).

Every registered class is a :class:`~flightsamp.optimize.base.LocalOptimizer`.
"""

from __future__ import annotations

import importlib

#: name → (module, class, objective) of every local optimiser.
OPTIMIZERS = {
    "shortcut": ("flightsamp.optimize.shortcut_gains", "SAShortcutGains", "accuracy"),
    "stomp": ("flightsamp.optimize.stomp", "SASTOMP", "accuracy"),
    "extended_shortcut": ("flightsamp.optimize.extended_shortcut", "SAExtendedShortcut", "accuracy"),
    "cobyla": ("flightsamp.optimize.cobyla", "RobustCOBYLA", "accuracy"),
    "sashortcut": ("flightsamp.optimize.shortcut", "SAShortcut", "sensitivity"),
}

OBJECTIVES = ("accuracy", "sensitivity")


def optimizer_names(objective: str | None = None) -> tuple:
    """Registered names (registry order), all or those of one ``objective`` (OBJECTIVES)."""
    if objective is not None and objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; known: {', '.join(OBJECTIVES)}")
    return tuple(n for n, (_, _, o) in OPTIMIZERS.items() if objective is None or o == objective)


def optimizer_class(name: str, objective: str | None = None):
    """The optimiser class registered as ``name`` (of ``objective`` if given); ValueError listing the known names."""
    mod, cls, obj = _entry(name, objective)
    return getattr(importlib.import_module(mod), cls)


def _entry(name: str, objective: str | None = None):
    e = OPTIMIZERS.get(name)
    if e is None or (objective is not None and e[2] != objective):
        known = optimizer_names(objective)
        none = "none, " if objective == "accuracy" else ""
        raise ValueError(f"unknown optimizer {name!r}; known: {none}{', '.join(sorted(known))}")
    return e
