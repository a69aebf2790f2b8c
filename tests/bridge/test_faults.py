"""Fault injection in real time (1×, the default monitor thresholds): a UDP proxy between the bridge and the SIL vehicle
(its own process), and one in the vehicle's mocap stream. Each fault is injected 0.8 s into the streaming loop (the
vehicle climbing); the test asserts the bridge detects it within 100 ms (bridge clock, from the switch of the proxy
or the reboot command to the monitor's verdict) and that the vehicle ends in the configured safe action."""

import threading
import time

import numpy as np
import pytest

from flightsamp.bridge import px4
from flightsamp.bridge.clock import WallClock
from flightsamp.bridge.fly import Bridge, FlightStatus, FlyConfig
from flightsamp.bridge.link import Link, mavlink
from flightsamp.bridge.mocap import SilMocapSource
from flightsamp.bridge.monitors import MonitorConfig
from sim.sitl.faults import Faults, UdpFaultProxy
from sim.sitl.process import SitlProcess

DETECT_WITHIN_S = 0.1
#: Bridge and vehicle under SCHED_FIFO (where permitted; else normal scheduling, with a warning event), as a companion
#: computer runs them: on the shared, loaded cores here a normal-priority vehicle process was once silent for 60 ms
#: in a nominal flight (a false "link stale").
RT_PRIORITY = 10
INJECT_AFTER_S = 0.8
LATENCIES: dict[str, float] = {}


class Env:
    """One SIL vehicle process for the module; each test starts from a reboot (on the ground, disarmed)."""

    def __init__(self, plan):
        d0 = plan.desired.samples[0]
        self.mocap = SilMocapSource()
        self.mocap_proxy = UdpFaultProxy(("127.0.0.1", self.mocap.port), rt_priority=RT_PRIORITY).start()
        self.vehicle = SitlProcess(f"--start={d0[0]},{d0[1]},0", "--mocap-to", f"127.0.0.1:{self.mocap_proxy.port}",
                                   "--rt-priority", str(RT_PRIORITY), "--partners", "2")   # ctrl and the bridge (via a proxy)
        self.ctrl = Link.open(f"udpout://127.0.0.1:{self.vehicle.port}", sysid=250, compid=190)

    def close(self):
        self.ctrl.close()
        self.vehicle.stop()
        self.mocap_proxy.stop()
        self.mocap.close()

    def command(self, cmd, *params, timeout_s=2.0):
        p = list(params) + [0.0] * (7 - len(params))
        self.ctrl.send(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.ctrl.recv(0.05):
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    return m.result
        return None

    def reboot(self):
        assert self.command(px4.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == px4.MAV_RESULT_ACCEPTED
        self.mocap_proxy.clear()

    def heartbeat(self, timeout_s=1.0):
        self.ctrl.send(mavlink.MAVLink_command_long_message(1, 1, px4.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.ctrl.recv(0.05):
                if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                    return m
        return None

    def wait_mode(self, cm, timeout_s):
        deadline = time.monotonic() + timeout_s
        hb = None
        while time.monotonic() < deadline:
            hb = self.heartbeat()
            if hb is not None and hb.custom_mode == cm:
                return hb
            time.sleep(0.05)
        return hb


@pytest.fixture(scope="module")
def env(short_plan):
    e = Env(short_plan)
    yield e
    e.close()


def _fly_with_fault(env, plan, inject, safe_action="hold", seed=1):
    """Fly through a fresh link proxy; ``inject(proxy)`` runs INJECT_AFTER_S into the streaming loop.
    Returns (FlightResult, bridge-clock time of the injection)."""
    env.reboot()
    with UdpFaultProxy(("127.0.0.1", env.vehicle.port), rng=np.random.default_rng(seed), rt_priority=RT_PRIORITY) as proxy:
        link = Link.open(f"udpout://127.0.0.1:{proxy.port}")
        cfg = FlyConfig(monitors=MonitorConfig(safe_action=safe_action), end_action="hold", hold_after_s=0.2, rt_priority=RT_PRIORITY)
        b = Bridge(plan, link, cfg, clock=WallClock(), mocap=env.mocap)
        injected = {}
        done = threading.Event()

        def injector():
            deadline = time.monotonic() + 20.0
            while b.result.setpoints_sent == 0 and time.monotonic() < deadline and not done.is_set():
                time.sleep(0.002)
            if done.wait(INJECT_AFTER_S):
                return
            injected["t"] = b.clock.now()
            inject(proxy)

        th = threading.Thread(target=injector, daemon=True)
        th.start()
        try:
            res = b.run()
        finally:
            done.set()
            th.join(5.0)
            link.close()
    return res, injected.get("t")


def _check_detected(name, res, t_inject, expect):
    assert t_inject is not None, f"the flight ended before the fault was injected: {res.status} {res.events}"
    assert res.status is FlightStatus.FAULT and expect in res.fault, (res.fault, res.events)
    latency = res.fault_t - t_inject
    LATENCIES[name] = latency
    print(f"\n{name}: detected after {1000 * latency:.1f} ms: {res.fault}; safe action ack {res.safe_action_ack}")
    assert 0.0 <= latency <= DETECT_WITHIN_S, res.fault


def test_link_loss_detected_and_the_vehicle_holds(env, short_plan):
    res, t = _fly_with_fault(env, short_plan, lambda p: p.set(up=Faults(blackhole=True), down=Faults(blackhole=True)))
    _check_detected("link loss", res, t, "link stale")
    assert res.safe_action_ack is None           # nothing reaches the vehicle: its COM_OF_LOSS_T (1 s) failsafe holds it
    hb = env.wait_mode(px4.HOLD, 3.0)
    assert hb.custom_mode == px4.HOLD and hb.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED


def test_200ms_delay_detected_and_the_vehicle_holds(env, short_plan):
    res, t = _fly_with_fault(env, short_plan, lambda p: p.set(up=Faults(delay_s=0.2), down=Faults(delay_s=0.2)))
    _check_detected("200 ms delay", res, t, "link stale")
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED
    assert env.wait_mode(px4.HOLD, 2.0).custom_mode == px4.HOLD


def test_20_percent_loss_detected_and_the_vehicle_lands(env, short_plan):
    # 20 % loss each way; seed 7 loses the 2nd and 4th datagram towards the bridge after the switch (at ~235 telemetry
    # messages/s, two losses come after ~10 messages on average: random loss is detected statistically, not at once)
    res, t = _fly_with_fault(env, short_plan, lambda p: p.set(up=Faults(loss=0.2), down=Faults(loss=0.2)), safe_action="land", seed=7)
    _check_detected("20 % loss", res, t, "packet loss")
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED     # retried through the loss
    assert env.wait_mode(px4.LAND, 2.0).custom_mode == px4.LAND


def test_duplicates_and_reordering_detected(env, short_plan):
    # seed 3: the 1st and 4th datagrams towards the bridge are duplicated, the 5th is held back behind the 6th
    res, t = _fly_with_fault(env, short_plan, lambda p: p.set(down=Faults(duplicate=0.2, reorder=0.2)), seed=3)
    _check_detected("duplicates/reordering", res, t, "duplicates or reorders")
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED
    assert env.wait_mode(px4.HOLD, 2.0).custom_mode == px4.HOLD


def test_vehicle_restart_detected(env, short_plan):
    res, t = _fly_with_fault(env, short_plan, lambda p: env.ctrl.send(
        mavlink.MAVLink_command_long_message(1, 1, px4.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)))
    _check_detected("vehicle restart", res, t, "vehicle restarted")
    hb = env.wait_mode(px4.HOLD, 2.0)
    assert hb.custom_mode == px4.HOLD and not hb.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED   # rebooted: on the ground


def test_frozen_mocap_detected_and_the_vehicle_lands(env, short_plan):
    res, t = _fly_with_fault(env, short_plan, lambda p: env.mocap_proxy.set(up=Faults(freeze=True)), safe_action="land")
    _check_detected("frozen mocap", res, t, "mocap frozen")
    assert env.wait_mode(px4.LAND, 2.0).custom_mode == px4.LAND
    assert env.mocap_proxy.stats("up").frozen >= 5


def test_mocap_loss_detected(env, short_plan):
    res, t = _fly_with_fault(env, short_plan, lambda p: env.mocap_proxy.set(up=Faults(blackhole=True)))
    _check_detected("mocap loss", res, t, "mocap stale")
    assert env.wait_mode(px4.HOLD, 2.0).custom_mode == px4.HOLD


def test_no_fault_through_the_proxies(env, short_plan):
    """The control: the same flight through both proxies, nothing injected, is flown to the end with no fault."""
    res, t = _fly_with_fault(env, short_plan, lambda p: None)
    assert res.status is FlightStatus.COMPLETED and res.fault is None, (res.fault, res.events)
    assert res.link_stats["foreign"] == 0 and res.link_stats["bad_data"] == 0


# ------------------------------------------------------------------ the proxy itself (no vehicle)
def _echo_pair():
    import socket

    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    server.bind(("127.0.0.1", 0))
    server.settimeout(0.5)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(0.5)
    return server, client


def _pump_through(proxy, client, server, n, gap_s=0.0005):
    got = []
    for k in range(n):
        client.sendto(k.to_bytes(4, "little"), ("127.0.0.1", proxy.port))
        if gap_s:
            time.sleep(gap_s)
    server.settimeout(0.3)
    while True:
        try:
            got.append(int.from_bytes(server.recv(64), "little"))
        except TimeoutError:
            return got


@pytest.mark.parametrize("faults, check", [
    (Faults(), lambda got, n: got == list(range(n))),
    (Faults(blackhole=True), lambda got, n: got == []),
    (Faults(loss=0.2), lambda got, n: 0.15 * n < n - len(got) < 0.25 * n and got == sorted(got)),
    (Faults(duplicate=0.2), lambda got, n: 0.15 * n < len(got) - n < 0.25 * n and sorted(set(got)) == list(range(n))),
    (Faults(reorder=0.2), lambda got, n: sorted(got) == list(range(n)) and 0.1 * n < sum(a > b for a, b in zip(got, got[1:])) < 0.25 * n),
    (Faults(freeze=True), lambda got, n: len(got) == n and set(got) == {-1}),
])
def test_proxy_faults(faults, check):
    server, client = _echo_pair()
    with UdpFaultProxy(server.getsockname(), rng=np.random.default_rng(3)) as proxy:
        client.sendto((-1).to_bytes(4, "little", signed=True), ("127.0.0.1", proxy.port))   # the last datagram before the switch
        first = int.from_bytes(server.recv(64), "little", signed=True)
        proxy.set(up=faults)
        n = 400
        got = [x if x < 2 ** 31 else x - 2 ** 32 for x in _pump_through(proxy, client, server, n)]
        assert first == -1 and check(got, n), (faults, len(got), got[:20])
    server.close()
    client.close()


def test_proxy_delay_and_the_way_back():
    server, client = _echo_pair()
    with UdpFaultProxy(server.getsockname()) as proxy:
        proxy.set(up=Faults(delay_s=0.2), down=Faults(delay_s=0.05))
        t0 = time.perf_counter()
        client.sendto(b"ping", ("127.0.0.1", proxy.port))
        data, addr = server.recvfrom(64)
        t1 = time.perf_counter()
        server.sendto(b"pong", addr)
        assert client.recv(64) == b"pong"
        t2 = time.perf_counter()
        assert data == b"ping" and 0.2 <= t1 - t0 < 0.25 and 0.05 <= t2 - t1 < 0.1
    server.close()
    client.close()
