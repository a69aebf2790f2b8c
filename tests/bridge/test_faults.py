"""Fault injection in lockstep (:mod:`flightsamp.sim.sitl.lockstep`, the default monitor thresholds): a fault proxy between the
bridge and the SIL vehicle, and one in the vehicle's mocap stream, both pumped on the flight's clock. Each fault is
injected 0.8 s (clock) into the streaming loop (the vehicle climbing); the test asserts the bridge detects it within
100 ms of clock time (from the switch of the proxy or the reboot command to the monitor's verdict) and that the vehicle
ends in the configured safe action. Deterministic: the same flight, fault and verdict on every run, whatever the load.
"""

import numpy as np
import pytest
from flightsamp.sim.sitl.faults import Faults, UdpFaultProxy
from flightsamp.sim.sitl.lockstep import LockstepWorld, plan_vehicle

from flightsamp.bridge import px4
from flightsamp.bridge.clock import ManualClock
from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.link import mavlink
from flightsamp.bridge.monitors import MonitorConfig

DETECT_WITHIN_S = 0.1
INJECT_AFTER_S = 0.8


@pytest.fixture
def fly_with_fault(short_plan):
    """``fly(inject, safe_action, seed)``: fly ``short_plan`` through both proxies; ``inject(world)`` runs INJECT_AFTER_S
    (clock) after the first streamed setpoint. Returns (world, FlightResult, clock time of the injection)."""
    worlds = []

    def fly(inject, safe_action="hold", seed=1):
        model, vcfg = plan_vehicle(short_plan)
        world = LockstepWorld(model, vcfg, mocap=True, link_faults=True, mocap_faults=True, rng=np.random.default_rng(seed),
                              partners=2)   # the bridge (through the proxy) and send_to_vehicle's ground station
        worlds.append(world)
        injected = {}

        def hook(t):
            b = world.bridge
            if "t" not in injected and b is not None and b.result.send_times_s and t >= b.result.send_times_s[0] + INJECT_AFTER_S:
                injected["t"] = t
                inject(world)

        world.hooks.append(hook)
        cfg = FlyConfig(monitors=MonitorConfig(safe_action=safe_action), end_action="hold", hold_after_s=0.2)
        return world, world.fly(short_plan, cfg), injected.get("t")

    yield fly
    for w in worlds:
        w.close()


def _check_detected(name, res, t_inject, expect):
    assert t_inject is not None, f"the flight ended before the fault was injected: {res.status} {res.events}"
    assert res.status is FlightStatus.FAULT and expect in res.fault, (res.fault, res.events)
    latency = res.fault_t - t_inject
    print(f"\n{name}: detected after {1000 * latency:.1f} ms (clock): {res.fault}; safe action ack {res.safe_action_ack}")
    assert 0.0 <= latency <= DETECT_WITHIN_S, res.fault


def test_link_loss_detected_and_the_vehicle_holds(fly_with_fault):
    w, res, t = fly_with_fault(lambda w: w.link_proxy.set(up=Faults(blackhole=True), down=Faults(blackhole=True)))
    _check_detected("link loss", res, t, "link stale")
    assert res.safe_action_ack is None           # nothing reaches the vehicle: its COM_OF_LOSS_T (1 s) failsafe holds it
    w.run(1.2)
    assert w.vehicle.mode == px4.HOLD and w.vehicle.armed
    lost = [(te, e) for te, e in w.vehicle.events if e.startswith("offboard lost")]
    assert [e for _, e in lost] == [f"offboard lost: {px4.OFFBOARD_LOSS_ACTIONS[0]}"]     # COM_OBL_RC_ACT 0: hold position
    # the vehicle's last setpoint came before the blackhole; its failsafe fired COM_OF_LOSS_T (1 s) after it
    h = w.vehicle.plant.h
    assert w.vehicle.sp_last_t <= t and 1.0 < lost[0][0] - w.vehicle.sp_last_t <= 1.0 + 2 * h + 1e-9


def test_200ms_delay_detected_and_the_vehicle_holds(fly_with_fault):
    w, res, t = fly_with_fault(lambda w: w.link_proxy.set(up=Faults(delay_s=0.2), down=Faults(delay_s=0.2)))
    _check_detected("200 ms delay", res, t, "link stale")
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED
    assert w.vehicle.mode == px4.HOLD


def test_20_percent_loss_detected_and_the_vehicle_lands(fly_with_fault):
    # 20 % loss each way: at ~235 telemetry messages/s two losses come after ~10 messages on average (random loss is
    # detected statistically, not at once); the seed fixes which datagrams are lost
    w, res, t = fly_with_fault(lambda w: w.link_proxy.set(up=Faults(loss=0.2), down=Faults(loss=0.2)), safe_action="land", seed=7)
    _check_detected("20 % loss", res, t, "packet loss")
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED     # retried through the loss
    assert w.vehicle.mode == px4.LAND
    assert w.link_proxy.stats("down").dropped > 0


def test_duplicates_and_reordering_detected(fly_with_fault):
    w, res, t = fly_with_fault(lambda w: w.link_proxy.set(down=Faults(duplicate=0.2, reorder=0.2)), seed=3)
    _check_detected("duplicates/reordering", res, t, "duplicates or reorders")
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED
    assert w.vehicle.mode == px4.HOLD


def test_vehicle_restart_detected(fly_with_fault):
    w, res, t = fly_with_fault(lambda w: w.send_to_vehicle(
        mavlink.MAVLink_command_long_message(1, 1, px4.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)))
    # the restart is named from the boot time of the first state message after it, or the vehicle monitor sees the
    # HEARTBEAT of the rebooted vehicle first (disarmed in its boot mode), as in test_vehicle_monitors; never packet loss
    # (its sequence numbers start again from 0)
    expect = "vehicle restarted" if "vehicle restarted" in (res.fault or "") else "vehicle disarmed (it reports POSCTL"
    _check_detected("vehicle restart", res, t, expect)
    assert any(e == "rebooted" for _, e in w.vehicle.events)
    assert w.vehicle.mode == px4.HOLD and not w.vehicle.armed and w.vehicle.plant.on_ground   # rebooted: on the ground


def test_frozen_mocap_detected_and_the_vehicle_lands(fly_with_fault):
    w, res, t = fly_with_fault(lambda w: w.mocap_proxy.set(up=Faults(freeze=True)), safe_action="land")
    _check_detected("frozen mocap", res, t, "mocap frozen")
    assert w.vehicle.mode == px4.LAND
    assert w.mocap_proxy.stats("up").frozen >= 5


def test_mocap_loss_detected(fly_with_fault):
    w, res, t = fly_with_fault(lambda w: w.mocap_proxy.set(up=Faults(blackhole=True)))
    _check_detected("mocap loss", res, t, "mocap stale")
    assert w.vehicle.mode == px4.HOLD


def test_no_fault_through_the_proxies(fly_with_fault):
    """The control: the same flight through both proxies, nothing injected, is flown to the end with no fault."""
    w, res, t = fly_with_fault(lambda w: None)
    assert res.status is FlightStatus.COMPLETED and res.fault is None, (res.fault, res.events)
    assert res.link_stats["foreign"] == 0 and res.link_stats["bad_data"] == 0
    assert w.link_proxy.stats("down").dropped == 0 and w.link_proxy.stats("up").forwarded == res.link_stats["sent"]


# ------------------------------------------------------------------ the proxy itself (no vehicle), pumped on a ManualClock
def _echo_pair():
    import socket

    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    server.bind(("127.0.0.1", 0))
    server.setblocking(False)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.setblocking(False)
    return server, client


def _waiting(sock) -> list[bytes]:
    """Every datagram in ``sock``'s queue (loopback: a datagram is there when sendto returns)."""
    out = []
    while True:
        try:
            out.append(sock.recv(64))
        except BlockingIOError:
            return out


def _pump_through(proxy, client, server, n):
    for k in range(n):
        client.sendto(k.to_bytes(4, "little"), ("127.0.0.1", proxy.port))
        if k % 50 == 49:
            proxy.pump()
    proxy.pump()
    return [int.from_bytes(d, "little") for d in _waiting(server)]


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
    proxy = UdpFaultProxy(server.getsockname(), rng=np.random.default_rng(3), now=ManualClock().now)
    try:
        client.sendto((-1).to_bytes(4, "little", signed=True), ("127.0.0.1", proxy.port))   # the last datagram before the switch
        proxy.pump()
        first = [int.from_bytes(d, "little", signed=True) for d in _waiting(server)]
        proxy.set(up=faults)
        n = 400
        got = [x if x < 2 ** 31 else x - 2 ** 32 for x in _pump_through(proxy, client, server, n)]
        assert first == [-1] and check(got, n), (faults, len(got), got[:20])
    finally:
        proxy.stop()
        server.close()
        client.close()


def test_proxy_delay_and_the_way_back():
    """Delays are due on the proxy's clock: nothing before, everything at the due time (both directions)."""
    server, client = _echo_pair()
    clock = ManualClock()
    proxy = UdpFaultProxy(server.getsockname(), now=clock.now)
    try:
        proxy.set(up=Faults(delay_s=0.2), down=Faults(delay_s=0.05))
        client.sendto(b"ping", ("127.0.0.1", proxy.port))
        proxy.pump()
        clock.sleep_until(0.1999)
        proxy.pump()
        assert _waiting(server) == []
        clock.sleep_until(0.2)
        proxy.pump()
        data, addr = server.recvfrom(64)
        assert data == b"ping" and proxy.stats("up").forwarded == 1
        server.sendto(b"pong", addr)
        proxy.pump()
        clock.sleep_until(0.2499)
        proxy.pump()
        assert _waiting(client) == []
        clock.sleep_until(0.25)
        proxy.pump()
        assert _waiting(client) == [b"pong"]
    finally:
        proxy.stop()
        server.close()
        client.close()


def test_a_sequence_restart_is_not_packet_loss():
    """A rebooted vehicle's sequence numbers start again from 0: the jump seen on a HEARTBEAT is not called packet loss
    before the next state message says whether it was a restart (its boot time back) or a lost burst."""
    from flightsamp.bridge.monitors import LinkMonitor

    def msg(cls_args, seq, cls):
        m = cls(*cls_args)
        m.get_seq = lambda s=seq: s
        return m

    hb = (px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, 0, 0, 3, 3)
    for restart in (True, False):
        mon = LinkMonitor(MonitorConfig())
        for k in range(200):
            mon.update(k * 0.01, msg((k * 10, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), k, mavlink.MAVLink_local_position_ned_message))
            assert mon.check(k * 0.01) is None
        mon.update(2.0, msg(hb, 3, mavlink.MAVLink_heartbeat_message))   # 199 → 3: 59 missing
        assert mon.check(2.0) is None
        boot = 5 if restart else 2010
        mon.update(2.01, msg((boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 4, mavlink.MAVLink_local_position_ned_message))
        assert mon.check(2.01).startswith("vehicle restarted" if restart else "packet loss"), mon.fault
