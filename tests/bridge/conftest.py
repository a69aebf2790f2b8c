import numpy as np
import pytest

from flightsamp.bridge.reference import FlightPlan
from flightsamp.steering.kinospline import steer

LIMITS = np.array([[5.0, 1.5, 15.0, 30.0]] * 3 + [[0.5, 0.25, 8.0, 16.0]])


def axes(pos, yaw=0.0):
    return np.array([[p, 0.0, 0.0] for p in pos] + [[yaw, 0.0, 0.0]])


@pytest.fixture(scope="session")
def short_plan() -> FlightPlan:
    """(0, 0, 1) → through (0.05, 0.6, 1.0) at 0.8 m/s (the window opening of window.toml) → (1, 1, 1), with tubes."""
    mid = axes((0.05, 0.6, 1.0))
    mid[0, 1] = 0.8
    s1 = steer(axes((-0.6, 0.0, 1.0)), mid, LIMITS)
    s2 = steer(mid, axes((0.8, 1.0, 1.0)), LIMITS)
    return FlightPlan.from_splines([s1, s2], 0.05, bounds_min_m=np.array([-2.5, -2.0, 0.0]), bounds_max_m=np.array([2.5, 2.0, 2.5]),
                                   name="window-short")
