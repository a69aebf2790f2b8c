"""SIL simulator and Monte Carlo validation of plans (thesis §4.1.5, §6.2.3, §6.3).

- :mod:`sim.rigid_body`: the planning quadrotor model with a full inertia (a caught ring joins the body).
- :mod:`sim.kernels`: the readable plant and controller traced into numba, and the rollout driver.
- :mod:`sim.simulator`: :class:`~sim.simulator.Simulator` (RK4 at 500 Hz, controller with zero-order hold,
  clipped inputs, motor lag, mocap noise/latency, ring catching) → :class:`~sim.simulator.RolloutBatch`.
- :mod:`sim.diff_drive`: :class:`~sim.diff_drive.DiffDriveSimulator`, the differential drive under DFL with the
  same settings (clipped wheel speeds, no rings, no hold) → the same RolloutBatch.
- :mod:`sim.draws`: parameter and ring-mass draws from an explicit ``np.random.Generator``.
- :mod:`sim.success`: collisions (pybullet) and the per-rollout success of §4.1.5.
- :mod:`sim.monte_carlo`: batched Monte Carlo on a process pool or Dask → :class:`~sim.report.ValidationReport`.
- :mod:`sim.report`, :mod:`sim.plot` (the only matplotlib importer), :mod:`flightsamp.cli.validate` (``flightsamp validate``).

Nothing heavy is imported here.
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
