"""SIL simulator and Monte Carlo validation of plans (thesis §4.1.5, §6.2.3, §6.3).

- :mod:`flightsamp.sim.rigid_body`: the planning quadrotor model with a full inertia (a caught ring joins the body).
- :mod:`flightsamp.sim.kernels`: the readable plant and controller traced into numba, and the rollout driver.
- :mod:`flightsamp.sim.simulator`: :class:`~flightsamp.sim.simulator.Simulator` (RK4 at 500 Hz, controller with zero-order hold,
  clipped inputs, motor lag, mocap noise/latency, ring catching) → :class:`~flightsamp.sim.simulator.RolloutBatch`.
- :mod:`flightsamp.sim.diff_drive`: :class:`~flightsamp.sim.diff_drive.DiffDriveSimulator`, the differential drive under DFL with the
  same settings (clipped wheel speeds, no rings, no hold) → the same RolloutBatch.
- :mod:`flightsamp.sim.draws`: parameter and ring-mass draws from an explicit ``np.random.Generator``.
- :mod:`flightsamp.sim.success`: collisions (pybullet) and the per-rollout success of §4.1.5.
- :mod:`flightsamp.sim.monte_carlo`: batched Monte Carlo on a process pool or Dask → :class:`~flightsamp.sim.report.ValidationReport`.
- :mod:`flightsamp.sim.report`, :mod:`flightsamp.sim.plot` (the only matplotlib importer), :mod:`flightsamp.cli.validate` (``flightsamp validate``).

Nothing heavy is imported here.
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
