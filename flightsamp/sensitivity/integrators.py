"""The tube integrators of the sensitivity engine and the one default (a leaf module: the closed loop and the
System objects both read it)."""

INTEGRATORS = ("euler", "rk2", "rk3", "rk4")
#: The tube integrator of every caller that names none: the library (:class:`ClosedLoop`,
#: :func:`~flightsamp.systems.quadrotor.quadrotor_lee`, :func:`~flightsamp.systems.diff_drive.diff_drive_dfl`,
#: ``System.closed_loop``, ``Problem.from_mission``, ``optimize.aoptim``, ``logs.conformance``) and the CLI
#: (``flightsamp plan``, ``flightsamp logs conformance``). RK4, one step per sample: the SIL rollouts stay inside RK4
#: tubes far more often than inside Euler tubes (the comparison is in docs/plans.md). ``"euler"`` (one explicit Euler
#: step per desired sample, the thesis's discretisation) stays available by name; the shipped learned tube models
#: were trained on it (:func:`flightsamp.learning.dataset.closed_loop_for`).
DEFAULT_INTEGRATOR = "rk4"
