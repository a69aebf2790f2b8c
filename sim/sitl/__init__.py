"""The SIL vehicle: the simulator's quadrotor behind a MAVLink 2 endpoint that behaves like PX4 for what the
bridge uses (:mod:`flightsamp.sim.sitl.vehicle`; physics and onboard controllers in :mod:`flightsamp.sim.sitl.plant`).
Run alone with ``flightsamp sitl`` (MAVSDK, QGroundControl) or embedded by ``flightsamp fly``."""
