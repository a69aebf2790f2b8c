"""Steering methods (local planners): kinosplines for the quadrotor, Dubins curves for the differential drive.

See :mod:`flightsamp.steering.base` for the interface, :mod:`flightsamp.steering.kinospline` and
:mod:`flightsamp.steering.dubins` for the methods (thesis §3.2.1.2, §3.2.2.2).
"""

import logging

logging.getLogger(__name__).addHandler(logging.NullHandler())
