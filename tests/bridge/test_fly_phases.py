"""The bridge reports a flight's phases as they start (:meth:`flightsamp.bridge.fly.Bridge._phase`): INFO records of
``flightsamp.bridge.fly``, in flight order, one ``plan t/T`` record per second of plan time; they are console messages,
not events of the flight (the log's ``/events`` and ``FlightResult.events`` stay those of the flight). Lockstep: the
SIL vehicle of this process on the bridge's clock."""

import logging

from flightsamp.sim.sitl.lockstep import fly_embedded

from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.fly import PHASE_PLAN_PERIOD_S

ORDER = ("connect:", "offboard:", "arm", "take-off:", "plan t 0.0/", "landing")


def test_the_phases_are_logged_in_flight_order_and_are_not_events(short_plan, caplog):
    with caplog.at_level(logging.INFO, logger="flightsamp.bridge.fly"):
        res = fly_embedded(short_plan, FlyConfig(hold_after_s=0.5))
    assert res.status == FlightStatus.COMPLETED, res.message
    phases = [r.getMessage().removeprefix("fly: ") for r in caplog.records
              if r.name == "flightsamp.bridge.fly" and r.getMessage().startswith("fly: ")]
    at = [next(i for i, m in enumerate(phases) if m.startswith(p)) for p in ORDER]
    assert at == sorted(at), phases
    T = short_plan.duration_s
    ticks = [float(m.split()[2].split("/")[0]) for m in phases if m.startswith("plan t ")]
    n = int(T / PHASE_PLAN_PERIOD_S + 1e-9) + 1        # t = 0, 1, 2, … ≤ T
    assert len(ticks) == n and all(f"/{T:.1f} s" in m for m in phases if m.startswith("plan t "))
    assert all(PHASE_PLAN_PERIOD_S - 0.05 <= b - a <= PHASE_PLAN_PERIOD_S + 0.05 for a, b in zip(ticks, ticks[1:]))
    assert ticks[0] < 0.05 and ticks[-1] <= T
    assert not any(text.startswith(ORDER) for _, text in res.events)   # the flight's events: unchanged
