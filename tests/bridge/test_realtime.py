"""The real-time set (``@pytest.mark.realtime``, run by default): what lockstep cannot show. The bridge keeps its
setpoint schedule on the wall clock against a vehicle that runs by itself (its own process, as PX4 SITL), and the
threaded fault proxy delays on the wall clock.

Every bound comes from the scheduling jitter measured in the same run (:mod:`jitter`: the lateness of wake-ups on
absolute deadlines, before the test and in a probe thread during it), not from numbers fixed for one machine: on a
loaded machine the bounds widen with the lateness the machine shows, and a bridge that drifts, bursts or skips
more than the machine explains still fails. Where the measured median wake-up is later than half the probe's
period, the machine cannot hold a real-time schedule at all (it is saturated: other work has the cores); a flight
then measures the load, not the bridge, and is skipped with the measured jitter as the reason: when the machine is
saturated before the flight, or during it and the bridge refused (preflight) or aborted (fault) the flight.
"""

import socket
import time

import numpy as np
import pytest
from flightsamp.sim.sitl.faults import Faults, UdpFaultProxy
from flightsamp.sim.sitl.process import SitlProcess
from jitter import JitterProbe, measure

from flightsamp.bridge.clock import WallClock
from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.fly import PRE_OFFBOARD_PERIOD_S, fly
from flightsamp.bridge.link import Link
from flightsamp.bridge.mocap import SilMocapSource
from flightsamp.bridge.monitors import MonitorConfig

pytestmark = pytest.mark.realtime

PERIOD_S = 0.01          # position mode, 100 Hz


@pytest.fixture(scope="module")
def jitter():
    j = measure(PERIOD_S / 2, 200)
    print(f"\nscheduling jitter before the real-time tests: {j}")
    return j


def _saturated(j) -> bool:
    return j.p50 > j.period_s / 2


def test_setpoint_schedule_on_the_wall_clock_within_the_measured_jitter(short_plan, jitter):
    if _saturated(jitter):
        pytest.skip(f"no real time on this machine now: {jitter}")
    d0 = short_plan.desired.samples[0]
    mocap = SilMocapSource()
    # the demo's monitor thresholds (250 ms), widened by the worst stall measured: a stall of the machine is not a fault
    # of the link; the fault detection itself is tested in lockstep (test_faults.py)
    stale = 0.25 + 4 * jitter.max
    mon = MonitorConfig(link_stale_s=stale, mocap_stale_s=stale, state_delay_s=stale, heartbeat_s=MonitorConfig().heartbeat_s + 4 * jitter.max)
    with SitlProcess(f"--start={d0[0]},{d0[1]},0", "--mocap-to", f"127.0.0.1:{mocap.port}") as v:
        link = Link.open(f"udpout://127.0.0.1:{v.port}")
        with JitterProbe(PERIOD_S / 2) as probe:
            res = fly(short_plan, link, FlyConfig(hold_after_s=0.3, end_action="hold", monitors=mon), clock=WallClock(), mocap=mocap)
        during = probe.stop()
        link.close()
    mocap.close()
    j = jitter.combined(during)
    print(f"during the flight: {during}")
    if res.status in (FlightStatus.FAULT, FlightStatus.PREFLIGHT_FAILED) and _saturated(during):
        # saturated during the flight, the machine starves the vehicle's process too: its TIMESYNC answers and streams
        # come late or not at all, and the bridge's refusal (preflight) or abort (fault) is the right answer
        why = res.fault if res.status is FlightStatus.FAULT else res.message
        pytest.skip(f"the machine lost real time during the flight ({during}): {why}")
    gap_s = 1.0 / FlyConfig().gate.setpoint_rate_hz   # the gate's largest gap in the pre-OFFBOARD stream (0.5 s)
    if (res.status is FlightStatus.PREFLIGHT_FAILED and "setpoint stream" in res.message
            and during.max + PRE_OFFBOARD_PERIOD_S > gap_s):
        # the gate wants 1 s of setpoints without a gap over 1 / setpoint_rate_hz before OFFBOARD (PX4's advice); a
        # stall that, with the stream's own period, reaches that gap, measured here, makes that refusal the right
        # answer, not a fault of the schedule under test (a shorter stall cannot break the stream: the bridge's fault)
        pytest.skip(f"a stall of {1e3 * during.max:.0f} ms (+ the {1e3 * PRE_OFFBOARD_PERIOD_S:.0f} ms stream period "
                    f"> the gate's {1e3 * gap_s:.0f} ms gap) broke the pre-OFFBOARD stream: {res.message}")
    assert res.status is FlightStatus.COMPLETED, res.events
    t = np.asarray(res.send_times_s)
    d = np.diff(t)
    n = np.maximum(1, np.round(d / PERIOD_S))
    err = np.abs(d - n * PERIOD_S)
    print(f"setpoint period error: p50 {1e6 * np.quantile(err, 0.5):.0f} us, p99 {1e6 * np.quantile(err, 0.99):.0f} us, "
          f"max {1e6 * err.max():.0f} us; {res.ticks_skipped} deadlines skipped")
    # absolute deadlines: the whole stream spans its deadlines (skipped ones included) up to two wake-ups' lateness,
    # so nothing drifts; a tick never comes in a burst (half a period early) nor skips what the machine did not steal
    span_err = abs((t[-1] - t[0]) - PERIOD_S * (len(t) - 1 + res.ticks_skipped))
    assert span_err <= 2 * j.max + PERIOD_S * (res.ticks_skipped > 0), (span_err, str(j))
    assert d.min() >= PERIOD_S / 2 - j.max, (d.min(), str(j))
    # a deadline is skipped only when a tick ran late (late by half a period, its own work then takes it past the next
    # deadline): at most three times as often as the probe's wake-ups were, scaled to the ticks streamed
    late = float(np.mean(j.late_s > PERIOD_S / 2))
    assert res.ticks_skipped <= 3 * late * (len(t) + res.ticks_skipped) + 2, (res.ticks_skipped, str(j))
    # 99 % of the periods within twice the lateness that 99.5 % of the wake-ups keep: a period is the difference of two
    # wake-ups, so one late wake-up spoils two periods (the one it ends, long, and the one it starts, short), and the
    # 1 % of periods beyond the bound are explained by the 0.5 % latest wake-ups
    assert np.quantile(err, 0.99) <= 2 * j.quantile(0.995) + j.p50, (np.quantile(err, 0.99), j.quantile(0.995), str(j))
    # the flight itself: within the tubes, up to the distance flown (≤ 1.5 m/s) during the worst lateness
    P, T = np.array(res.flown_pos), np.array(res.flown_t)
    ts = short_plan.desired.time_s
    qn = np.stack([np.interp(T, ts, short_plan.q_n[:, i]) for i in range(3)], 1)
    rq = np.stack([np.interp(T, ts, short_plan.r_q[:, i]) for i in range(3)], 1)
    excess = (np.abs(P - qn) - rq).max(0)
    inside = bool(np.all(np.abs(P - qn) <= rq + 0.03 + 1.5 * j.max))
    if not inside and j.p99 > PERIOD_S:
        # over 1 % of wake-ups later than a setpoint period: the vehicle's own control loop (its own process, not
        # probed) was starved as often, which the tubes (a controller at its rate) do not cover
        pytest.skip(f"the flight left its tubes by {excess} m on a machine late by over one {1e3 * PERIOD_S:.0f} ms period "
                    f"on more than 1 % of wake-ups ({j})")
    assert len(T) > 50 and inside, excess


def test_threaded_proxy_delays_on_the_wall_clock(jitter):
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.settimeout(5.0)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(5.0)
    try:
        with JitterProbe(jitter.period_s) as probe, UdpFaultProxy(server.getsockname()) as proxy:
            proxy.set(up=Faults(delay_s=0.2), down=Faults(delay_s=0.05))
            t0 = time.perf_counter()
            client.sendto(b"ping", ("127.0.0.1", proxy.port))
            data, addr = server.recvfrom(64)
            t1 = time.perf_counter()
            server.sendto(b"pong", addr)
            back = client.recv(64)
            t2 = time.perf_counter()
        j = jitter.combined(probe.stop())
        # never early; late by at most a few wake-ups (the proxy's select, the receiver's) of the measured worst
        slack = 4 * max(j.max, j.period_s)
        assert data == b"ping" and back == b"pong"
        assert 0.2 <= t1 - t0 <= 0.2 + slack and 0.05 <= t2 - t1 <= 0.05 + slack, (t1 - t0, t2 - t1, str(j))
    finally:
        server.close()
        client.close()
