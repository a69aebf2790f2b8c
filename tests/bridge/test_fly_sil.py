"""The bridge flies a plan end to end against the SIL vehicle over UDP on loopback, in lockstep
(:mod:`flightsamp.sim.sitl.lockstep`: the vehicle of this process on the bridge's ManualClock), in position mode (PX4's position
controller: here the onboard Lee) and attitude mode (our Lee outer loop at 250 Hz), with the SIL mocap forwarded.

The same flight code runs as over a real link; time passes only when the bridge waits, so the flights are the same on
any machine under any load and use the default monitor thresholds. Real-time flights (wall clock, the vehicle its own
process): ``tests/bridge/test_realtime.py``.
"""

import json
import math

import numpy as np
import pytest
from flightsamp.sim.sitl.lockstep import LockstepWorld, fly_embedded, plan_vehicle

from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.monitors import MonitorConfig
from flightsamp.logs.mcap_reader import iter_messages, log_info
from flightsamp.logs.mcap_writer import LogWriter


def _inside_tubes(plan, res, tol_m):
    P, T = np.array(res.flown_pos), np.array(res.flown_t)
    ts = plan.desired.time_s
    qn = np.stack([np.interp(T, ts, plan.q_n[:, i]) for i in range(3)], 1)
    rq = np.stack([np.interp(T, ts, plan.r_q[:, i]) for i in range(3)], 1)
    return len(T), np.abs(P - qn) - rq - tol_m


@pytest.mark.parametrize("mode", ["position", "attitude"])
def test_plan_flown_end_to_end_within_tubes_and_logged(short_plan, tmp_path, mode):
    path = tmp_path / "flight.mcap"
    with LogWriter(path, source="sitl") as log:
        res = fly_embedded(short_plan, FlyConfig(mode=mode, hold_after_s=0.5), mocap=True, log=log)
    assert res.status is FlightStatus.COMPLETED, res.events
    assert any("landed and disarmed" in e for _, e in res.events)
    assert res.setpoints_invalid == 0 and res.ticks_skipped == 0 and res.telemetry_rejected == 0
    # the flown path against the nominal states and tubes: the ZOH of 100/250 Hz setpoints, the state's one-period
    # age in attitude mode
    n, over = _inside_tubes(short_plan, res, 0.03 if mode == "position" else 0.06)
    assert n > 50 and np.all(over <= 0.0), over.max(0)
    # the schedule on the clock: a setpoint at every deadline of the rate, none skipped, none late
    period = FlyConfig(mode=mode).period_s
    np.testing.assert_allclose(np.diff(res.send_times_s), period, atol=1e-9)
    # 100 Hz mocap forwarded while streaming; the telemetry arrives within one physics period of its stamp
    assert res.vision_sent >= 100 * (res.send_times_s[-1] - res.send_times_s[0]) - 2
    assert 0.0 <= res.state_delay_max_s <= 0.002 + 1e-9
    info = log_info(path)
    counts = {c["topic"]: c["messages"] for c in info["channels"]}
    assert counts["/setpoint"] == res.setpoints_sent and counts["/vision"] == res.vision_sent and counts["/plan"] == 1
    assert counts["/state"] > 50 and counts["/mocap/pose"] == res.vision_sent
    # log times are the flight's clock from the log's origin: the setpoints logged exactly one period apart
    t0 = int(info["metadata"]["flightsamp"]["t0_ns"])
    sp_t = np.array([t for _, t, _ in iter_messages(path, topics=["/setpoint"])], dtype=np.int64)
    np.testing.assert_allclose((sp_t - t0) * 1e-9, res.send_times_s, atol=1e-6)


def test_lockstep_flight_is_deterministic(short_plan):
    """Two flights of the same plan are the same flight: every setpoint time, telemetry sample and event."""
    cfg = FlyConfig(hold_after_s=0.2, end_action="hold")
    a, b = (fly_embedded(short_plan, cfg, mocap=True) for _ in range(2))
    assert a.status is b.status is FlightStatus.COMPLETED, (a.events, b.events)
    assert a.send_times_s == b.send_times_s and a.flown_t == b.flown_t
    assert np.array_equal(np.array(a.flown_pos), np.array(b.flown_pos))
    assert a.events == b.events and a.vision_sent == b.vision_sent and a.worst_tube_ratio == b.worst_tube_ratio


def test_offboard_refused_is_retried_while_streaming(short_plan):
    """PX4 refuses OFFBOARD with position setpoints while EKF2's local position is not valid (offboardCheck.cpp; a
    recent setpoint alone is enough otherwise, so a stream of some duration is not what is retried for): with the
    estimate not ready a bridge with one attempt gives up; with three it streams on, asks again once the estimate is
    valid (here: right after the first refusal) and flies the plan."""
    model, vcfg = plan_vehicle(short_plan)
    vcfg.local_position_valid_after_s = math.inf
    with LockstepWorld(model, vcfg, mocap=True) as world:
        base = dict(stream_before_offboard_s=1.0, hold_after_s=0.2, monitors=MonitorConfig(tracking_margin_m=0.5))
        once = world.fly(short_plan, FlyConfig(offboard_attempts=1, **base))
        assert once.status is FlightStatus.HANDSHAKE_FAILED
        assert "OFFBOARD refused" in once.message and "1 of 1 attempts" in once.message, once.message
        v = world.vehicle
        denied = sum(e.startswith("OFFBOARD denied") for _, e in v.events)

        def estimate_ready_after_a_refusal(t):
            if sum(e.startswith("OFFBOARD denied") for _, e in v.events) > denied and v.local_position_valid_t > t:
                v.local_position_valid_t = t

        world.hooks.append(estimate_ready_after_a_refusal)
        again = world.fly(short_plan, FlyConfig(offboard_attempts=3, **base))
    assert again.status is FlightStatus.COMPLETED, again.events
    retried = [e for _, e in again.events if e.startswith("OFFBOARD refused")]
    assert retried and "attempt 2 of 3" in retried[0], again.events


def test_fly_command_flies_a_plan_file_in_attitude_mode(tmp_path, capsys):
    """``flightsamp plan`` then ``flightsamp fly --mode attitude`` on the embedded SIL vehicle (lockstep, the default
    without --connect) with the SIL mocap and the default monitor thresholds: exit 0, the summary JSON (a flight's
    record for scripts) and the log agree with what was flown."""
    from flightsamp.cli import main

    plan = tmp_path / "plan.json"
    assert main(["plan", "missions/free_space.toml", "--planner", "sarrt", "--seed", "0", "--max-iterations", "400",
                 "-o", str(plan)]) == 0
    out, log = tmp_path / "fly.json", tmp_path / "fly.mcap"
    rc = main(["fly", str(plan), "--mode", "attitude", "--mocap", "sil", "--log", str(log), "--json", str(out)])
    s = json.loads(out.read_text())
    assert rc == 0 and s["status"] == "COMPLETED", s
    assert s["vehicle"] == "embedded SIL (lockstep)"
    assert s["setpoints_invalid"] == 0 and s["vision_sent"] > 100 and s["telemetry_rejected"] == 0
    assert s["period_mean_ms"] == pytest.approx(4.0, abs=1e-6) and s["ticks_skipped"] == 0   # 250 Hz on the clock
    assert s["state_delay_max_ms"] >= 0.0 and s["worst_tracking_over_allowed"] > 0.0   # measured, not defaults
    counts = {c["topic"]: c["messages"] for c in log_info(log)["channels"]}
    assert counts["/setpoint"] == s["setpoints_sent"] and counts["/vision"] == s["vision_sent"]
    assert "flightsamp fly: COMPLETED" in capsys.readouterr().out


def test_fly_command_refuses_what_lockstep_cannot_fly(tmp_path, capsys):
    """Lockstep forwards the SIL mocap only, and --realtime is the embedded vehicle's: exit 2, one line naming the flag,
    before the plan is read or anything flown (the plan file exists but is not read)."""
    from flightsamp.cli import main

    plan = tmp_path / "plan.json"
    plan.write_text("{}")
    for argv, flag in ((["--mocap", "mock"], "--mocap mock"), (["--realtime", "--connect", "udp://:14540"], "--realtime")):
        assert main(["fly", str(plan), *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("flightsamp fly: " + flag), err


def test_a_manual_clock_needs_its_lockstep(short_plan):
    from flightsamp.bridge.clock import ManualClock
    from flightsamp.bridge.fly import Bridge
    from flightsamp.bridge.link import Link

    link = Link.open("udpout://127.0.0.1:9")
    try:
        with pytest.raises(ValueError, match="lockstep"):
            Bridge(short_plan, link, clock=ManualClock())        # no step: its waits would never end
    finally:
        link.close()


def test_lockstep_paced_by_speed_is_never_faster_than_its_pace(short_plan):
    import time

    model, vcfg = plan_vehicle(short_plan)
    with LockstepWorld(model, vcfg, speed=4.0) as world:
        t0 = time.perf_counter()
        world.run(0.6)
        wall = time.perf_counter() - t0
    assert world.t == pytest.approx(0.6) and wall >= 0.6 / 4.0 - 0.002     # one physics period of rounding
