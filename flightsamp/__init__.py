"""flightsamp: robust motion planning from closed-loop sensitivity, and the bridge that flies it."""

import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
