"""The flight bridge: plans flown on PX4 (or the SIL vehicle of :mod:`flightsamp.sim.sitl`) over MAVLink 2.

Edge package: pymavlink, motioncapture and sockets are imported only here, never by the numerical core.

- :mod:`~flightsamp.bridge.frames`: ENU/FLU ↔ NED/FRD (positions, vectors, quaternions, yaw).
- :mod:`~flightsamp.bridge.px4`: PX4 custom modes, type masks, parameters we use.
- :mod:`~flightsamp.bridge.link`: a MAVLink 2 connection by URL (udp/tcp/serial), signing, sysid/compid pinning,
  partner latching and foreign-traffic counters.
- :mod:`~flightsamp.bridge.transport`: the UDP/TCP/serial transports and the frame parser (one datagram at a time)
  that the bridge and the SIL vehicle share.
- :mod:`~flightsamp.bridge.reference`: the plan as a time function (exact kinospline evaluation).
- :mod:`~flightsamp.bridge.setpoints`: validated position and attitude setpoints (never NaN, never out of limits).
- :mod:`~flightsamp.bridge.attitude`: the Lee controller's outer loop → attitude/thrust targets.
- :mod:`~flightsamp.bridge.mocap`: mocap sources and VISION_POSITION_ESTIMATE/ODOMETRY forwarding with TIMESYNC.
- :mod:`~flightsamp.bridge.monitors`: heartbeat loss, mocap staleness, tracking error beyond k × tube.
- :mod:`~flightsamp.bridge.fly`: the handshake and the streaming loop.
- :mod:`~flightsamp.bridge.flight_config`: a flight's options (``FlyConfig``), status and result.
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
