"""The bridge flies a plan end to end against the SIL vehicle (its own process) over UDP on loopback, in real time as a
flight is flown, in position mode (PX4's position controller: here the onboard Lee) and attitude mode (our Lee outer
loop at 250 Hz).

Real time, not faster: at 2× the bridge's 250 Hz loop is 500 ticks per wall second, and the 2-core development machine
with one CPU burner beside the test delivered state samples 100-210 ms (clock) late — a loop closed on that state flies
off (the late-state monitor now faults on it, ``tests/bridge/test_telemetry.py``); at 1× the same machine and burner
passed the three flight tests."""

import numpy as np
import pytest

from flightsamp.bridge.clock import WallClock
from flightsamp.bridge.fly import FlightStatus, FlyConfig, fly
from flightsamp.bridge.link import Link
from flightsamp.bridge.mocap import SilMocapSource
from flightsamp.bridge.monitors import MonitorConfig
from flightsamp.logs.mcap_log import LogWriter, log_info
from sim.sitl.process import SitlProcess

SPEED = 1.0
#: The demo's thresholds (250 ms): the vehicle, the bridge and pytest share two cores here; the fault tests
#: (tests/bridge/test_faults.py) check the defaults detect each fault.
RELAXED = MonitorConfig(link_stale_s=0.25, mocap_stale_s=0.25, state_delay_s=0.25)


@pytest.mark.parametrize("mode", ["position", "attitude"])
def test_plan_flown_end_to_end_within_tubes_and_logged(short_plan, tmp_path, mode):
    d0 = short_plan.desired.samples[0]
    mocap = SilMocapSource()
    with SitlProcess("--speed", str(SPEED), f"--start={d0[0]},{d0[1]},0", "--mocap-to", f"127.0.0.1:{mocap.port}") as v:
        link = Link.open(f"udpout://127.0.0.1:{v.port}")
        path = tmp_path / "flight.mcap"
        with LogWriter(path, source="sitl") as log:
            cfg = FlyConfig(mode=mode, hold_after_s=0.5, handshake_timeout_s=10.0, monitors=RELAXED)
            res = fly(short_plan, link, cfg, clock=WallClock(SPEED), log=log,
                      mocap=mocap)
        link.close()
    mocap.close()
    assert res.status is FlightStatus.COMPLETED, res.events
    assert any("landed and disarmed" in e for _, e in res.events)
    assert res.setpoints_invalid == 0 and res.vision_sent > 100
    # the flown path against the nominal states and tubes
    P, T = np.array(res.flown_pos), np.array(res.flown_t)
    assert len(T) > 50
    ts = short_plan.desired.time_s
    qn = np.stack([np.interp(T, ts, short_plan.q_n[:, i]) for i in range(3)], 1)
    rq = np.stack([np.interp(T, ts, short_plan.r_q[:, i]) for i in range(3)], 1)
    err = np.abs(P - qn)
    tol = 0.03 if mode == "position" else 0.06   # ZOH of 100/250 Hz setpoints, the state's delay in attitude mode
    assert np.all(err <= rq + tol), (err - rq).max(0)
    info = log_info(path)
    counts = {c["topic"]: c["messages"] for c in info["channels"]}
    assert counts["/setpoint"] == res.setpoints_sent and counts["/state"] > 50 and counts["/vision"] > 100 and counts["/plan"] == 1


def test_offboard_refused_is_retried_while_streaming(short_plan):
    """The SIL vehicle (as PX4) refuses OFFBOARD until it has seen 0.5 s of setpoints: a bridge that streamed only
    0.3 s gives up with one attempt and, with three, streams on, asks again and flies the plan."""
    d0 = short_plan.desired.samples[0]
    mocap = SilMocapSource()
    with SitlProcess("--speed", str(SPEED), f"--start={d0[0]},{d0[1]},0", "--mocap-to", f"127.0.0.1:{mocap.port}") as v:
        link = Link.open(f"udpout://127.0.0.1:{v.port}")
        loose = MonitorConfig(link_stale_s=0.25, mocap_stale_s=0.25, state_delay_s=0.25, tracking_margin_m=0.5)  # the handshake is tested here
        base = dict(stream_before_offboard_s=0.3, hold_after_s=0.2, handshake_timeout_s=10.0, monitors=loose)
        once = fly(short_plan, link, FlyConfig(offboard_attempts=1, **base), clock=WallClock(SPEED), mocap=mocap)
        assert once.status is FlightStatus.HANDSHAKE_FAILED
        assert "OFFBOARD refused" in once.message and "1 of 1 attempts" in once.message, once.message
        again = fly(short_plan, link, FlyConfig(offboard_attempts=3, **base), clock=WallClock(SPEED), mocap=mocap)
        link.close()
    mocap.close()
    assert again.status is FlightStatus.COMPLETED, again.events
    retried = [e for _, e in again.events if e.startswith("OFFBOARD refused")]
    assert retried and "attempt 2 of 3" in retried[0], again.events


def test_fly_command_flies_a_plan_file_in_attitude_mode(tmp_path, capsys):
    """``flightsamp plan`` then ``flightsamp fly --mode attitude`` on the embedded SIL vehicle (its own process) with the SIL
    mocap: exit 0, the summary JSON (a flight's record for scripts) and the log agree with what was flown."""
    import json

    from flightsamp.cli import main

    plan = tmp_path / "plan.json"
    assert main(["plan", "missions/free_space.toml", "--planner", "sarrt", "--seed", "0", "--max-iterations", "400",
                 "-o", str(plan)]) == 0
    out, log = tmp_path / "fly.json", tmp_path / "fly.mcap"
    rc = main(["fly", str(plan), "--mode", "attitude", "--mocap", "sil", "--stale-ms", "250", "--late-ms", "250",
               "--log", str(log), "--json", str(out)])
    s = json.loads(out.read_text())
    assert rc == 0 and s["status"] == "COMPLETED", s
    assert s["setpoints_invalid"] == 0 and s["vision_sent"] > 100 and s["telemetry_rejected"] == 0
    assert 3.6 < s["period_mean_ms"] < 4.4                        # 250 Hz
    assert s["state_delay_max_ms"] > 0.0 and s["worst_tracking_over_allowed"] > 0.0   # measured, not defaults
    counts = {c["topic"]: c["messages"] for c in log_info(log)["channels"]}
    assert counts["/setpoint"] == s["setpoints_sent"] and counts["/vision"] == s["vision_sent"]
    assert "flightsamp fly: COMPLETED" in capsys.readouterr().out
