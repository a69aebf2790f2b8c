"""The tracking monitor's position-mode allowance against PX4's own position controller (the PX4-like cascade of
:mod:`flightsamp.sim.sitl.px4_control`, PX4 v1.15's default gains) flying a plan in lockstep: a healthy flight is not faulted at
the defaults, and the same flight is faulted without the allowance (PX4 lags where the plan's acceleration changes)."""

import dataclasses

import numpy as np
import pytest
from flightsamp.sim.sitl.lockstep import fly_embedded, plan_vehicle

from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.monitors import MonitorConfig


@pytest.fixture(scope="module")
def window_like_plan():
    """The window plan's dynamics (start (−2, −1, 1.5), through the opening near (0, 0.6, 1.2) at 1.5 m/s, to
    (1, 1, 1); up to ≈ 1.9 m/s and 1.5 m/s²) with its tubes."""
    from flightsamp.bridge.reference import FlightPlan
    from flightsamp.steering.kinospline import steer
    from tests.bridge.conftest import LIMITS, axes

    mid = axes((0.0, 0.6, 1.2))
    mid[0, 1] = 1.5
    s1 = steer(axes((-2.0, -1.0, 1.5)), mid, LIMITS)
    s2 = steer(mid, axes((1.0, 1.0, 1.0)), LIMITS)
    return FlightPlan.from_splines([s1, s2], 0.05, bounds_min_m=np.array([-2.5, -2.0, 0.0]), bounds_max_m=np.array([2.5, 2.0, 2.5]),
                                   name="window-like")


def _px4_model(plan):
    model, _ = plan_vehicle(plan)
    return dataclasses.replace(model, position_controller="px4")


def test_px4_like_position_controller_is_not_faulted_at_the_defaults(window_like_plan):
    short_plan = window_like_plan
    res = fly_embedded(short_plan, FlyConfig(mode="position", hold_after_s=0.2), model=_px4_model(short_plan))
    assert res.status is FlightStatus.COMPLETED, res.message
    print(f"\nPX4-like cascade on the window-like plan: worst tracking {res.worst_tube_ratio:.2f} of allowed")
    assert 0.3 < res.worst_tube_ratio < 0.8, res.worst_tube_ratio   # it lags (a measured ratio), with room to spare
    # the lag is real: the flown path is behind the nominal one by more than the Lee controller's
    T, P = np.array(res.flown_t), np.array(res.flown_pos)
    qn = np.stack([np.interp(T, short_plan.desired.time_s, short_plan.q_n[:, i]) for i in range(3)], 1)
    assert np.max(np.abs(P - qn)) > 0.08


def test_without_the_allowance_the_px4_lag_is_a_fault(window_like_plan):
    res = fly_embedded(window_like_plan, FlyConfig(mode="position", monitors=MonitorConfig(position_lag_m=0.0)),
                       model=_px4_model(window_like_plan))
    assert res.status is FlightStatus.FAULT and res.fault_monitor == "tracking", (res.status, res.fault)


def test_attitude_mode_keeps_the_tube_allowance():
    from flightsamp.bridge.monitors import TrackingMonitor

    cfg = MonitorConfig()
    assert TrackingMonitor(cfg, None, "position").margin_m == cfg.tracking_margin_m + cfg.position_lag_m
    assert TrackingMonitor(cfg, None, "attitude").margin_m == cfg.tracking_margin_m
