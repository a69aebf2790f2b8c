"""Planners: SAMP (SARRT, SARRT*, SASST*), LazySAMP (LazySARRT, LazySARRT*), the decoupled approach (LazySARRT* then
:class:`~flightsamp.optimize.shortcut.SAShortcut`) and the vanilla baselines (RRT, RRT*, SST*, RandUP-RRT), thesis chapter 4
and §6.2.3.

- :mod:`~flightsamp.planning.base`: :class:`Problem`, :class:`Planner`, :class:`PlanResult`, :class:`PlanStatus`,
  :class:`StopCondition`, :class:`PlanStats`.
- :mod:`~flightsamp.planning.registry`: planners by name (the CLI's ``--planner``).
- :mod:`~flightsamp.planning.plan_file`: the versioned plan JSON (``write_plan`` / ``load_plan``).
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
