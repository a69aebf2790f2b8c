"""The one UDP/MAVLink endpoint of the bridge and the SIL vehicle (flightsamp/bridge/transport.py) under a hostile or
noisy loopback: every datagram parsed on its own (a stray start byte costs no genuine message), garbage counted,
partners latched from valid frames only (PX4: the first valid sender; the bridge's listen mode: the first valid
autopilot HEARTBEAT), foreign traffic counted and never a destination. Real sockets on 127.0.0.1; the vehicle in
lockstep (no timing)."""

import socket

import numpy as np
import pytest
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import VehicleConfig
from sitl_harness import Lockstep, hover_setpoint

from flightsamp.bridge import px4
from flightsamp.bridge.link import Link, mavlink
from flightsamp.bridge.transport import FrameParser, UdpTransport

KEY = bytes(range(32))


def _heartbeat(autopilot=px4.MAV_AUTOPILOT_PX4):
    return mavlink.MAVLink_heartbeat_message(px4.MAV_TYPE_QUADROTOR, autopilot, 0, 0, px4.MAV_STATE_STANDBY, 3)


def _raw() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _drain(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            return out


def _bogus_header() -> bytes:
    """A MAVLink 2 header that claims a 200-byte ODOMETRY payload (a known id, a plausible length): a parser that
    trusts it swallows the next 212 bytes."""
    return bytes([0xFD, 200, 0, 0, 0, 1, 1]) + mavlink.MAVLINK_MSG_ID_ODOMETRY.to_bytes(3, "little")


def _frames(n: int, sysid: int = 1, compid: int = 1, seed: int = 0) -> list[bytes]:
    """n packed MAVLink 2 frames of several types (different lengths), as a sender puts them on the wire."""
    mav = mavlink.MAVLink(None, sysid, compid)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        x = rng.normal(size=6)
        msg = [_heartbeat(), mavlink.MAVLink_local_position_ned_message(k, *map(float, x)),
               mavlink.MAVLink_attitude_quaternion_message(k, 1.0, 0.0, 0.0, 0.0, *map(float, x[:3]))][k % 3]
        out.append(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return out


# ------------------------------------------------------------------ framing
@pytest.mark.parametrize("endpoint", ["bridge-listen", "bridge-udpout", "vehicle"])
def test_a_stray_start_byte_costs_no_genuine_message(endpoint):
    """b"\\xfd" alone in a datagram, before each of 20 genuine messages: all 20 arrive, 20 garbage datagrams counted."""
    raw = _raw()
    if endpoint == "vehicle":
        ls = Lockstep()
        rx, sender = ls.vehicle.link, ls.client
        port = ls.vehicle.port
    else:
        ls = None
        if endpoint == "bridge-listen":
            rx = Link.open("udpin://127.0.0.1:0")
        else:
            peer = _raw()
            rx = Link.open(f"udpout://127.0.0.1:{peer.getsockname()[1]}")
        port = rx.local_address[1]
        sender = Link.open(f"udpout://127.0.0.1:{port}", sysid=1, compid=1)
    try:
        for _ in range(20):
            raw.sendto(b"\xfd", ("127.0.0.1", port))
            sender.send(_heartbeat())
        got = rx.recv(1.0)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] * 20
        st = rx.stats
        assert (st.received, st.datagrams, st.garbage_datagrams, st.garbage_bytes) == (20, 40, 20, 20)
        assert st.foreign == 0 and st.foreign_peers == 1
    finally:
        raw.close()
        sender.close() if ls is None else ls.close()
        if ls is None:
            rx.close()


def test_garbage_around_frames_in_one_datagram_is_counted_and_every_frame_found():
    a, b, c = _frames(3)
    bogus = _bogus_header()
    dgram = b"\xfd\xff\x00" + a + bogus + b + c[:-4]        # start bytes, a header claiming 212 bytes, a cut frame
    p = FrameParser(mavlink.MAVLink(None, 255, 190)).feed(dgram, datagram=True)
    assert [m.get_type() for m in p.messages] == ["HEARTBEAT", "LOCAL_POSITION_NED"]
    assert p.garbage_bytes == 3 + len(bogus) + len(c) - 4 and p.garbage_runs == 3
    # the cut frame's head is not kept for the next datagram: c whole arrives whole
    parser = FrameParser(mavlink.MAVLink(None, 255, 190))
    parser.feed(c[:-4], datagram=True)
    assert [m.get_type() for m in parser.feed(c, datagram=True).messages] == ["ATTITUDE_QUATERNION"]


def test_seeded_garbage_between_genuine_frames_never_hides_one():
    """200 datagrams, each random bytes (start bytes frequent) + 1–3 genuine frames + random bytes: none is lost."""
    rng = np.random.default_rng(19)
    frames = _frames(600, seed=1)
    parser = FrameParser(mavlink.MAVLink(None, 255, 190))
    sent, got, garbage = 0, 0, 0
    for _ in range(200):
        k = int(rng.integers(1, 4))
        junk = [bytes(rng.choice([0xFD, 0xFE, *range(256)], int(rng.integers(0, 40))).astype(np.uint8)) for _ in range(k + 1)]
        assert len(frames[sent:sent + k]) == k
        body = b"".join(j + f for j, f in zip(junk, frames[sent:sent + k])) + junk[k]
        p = parser.feed(body, datagram=True)
        assert [bytes(m.get_msgbuf()) for m in p.messages] == frames[sent:sent + k]
        sent += k
        got += len(p.messages)
        garbage += p.garbage_bytes
        assert p.garbage_bytes == sum(map(len, junk))
    assert got == sent and garbage > 1000


def test_a_byte_stream_resynchronises_without_losing_a_frame():
    """TCP/serial: frames split at random points, with a stray start byte and a bogus length in front: all found."""
    rng = np.random.default_rng(3)
    frames = _frames(60, seed=2)
    stream = b"\xfd" + _bogus_header() + b"".join(frames)
    parser = FrameParser(mavlink.MAVLink(None, 255, 190))
    cuts = np.sort(rng.choice(np.arange(1, len(stream)), 40, replace=False))
    got = []
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(stream)]):
        got += parser.feed(stream[lo:hi], datagram=False).messages
    assert [bytes(m.get_msgbuf()) for m in got] == frames


def test_the_bridge_and_the_vehicle_share_one_endpoint():
    v = SitlVehicle(config=VehicleConfig())
    try:
        assert type(v.transport) is UdpTransport and isinstance(v.link, Link) and v.link.latch == "first"
        assert type(Link.open("udpin://127.0.0.1:0").transport) is UdpTransport
    finally:
        v.stop()


# ------------------------------------------------------------------ the bridge listening (udp://, PX4's API link)
def test_listening_bridge_latches_the_vehicle_and_never_replies_to_a_third_socket():
    bridge = Link.open("udpin://127.0.0.1:0")
    to = f"udpout://127.0.0.1:{bridge.local_address[1]}"
    gcs = Link.open(to, sysid=255, compid=190)                 # speaks first: a GCS heartbeat latches nothing
    vehicle = Link.open(to, sysid=1, compid=1)
    third = Link.open(to, sysid=1, compid=1)                    # the vehicle's own ids, from another socket
    try:
        gcs.send(_heartbeat(autopilot=mavlink.MAV_AUTOPILOT_INVALID))
        bridge.recv(1.0)
        vehicle.send(_heartbeat())
        assert [m.get_type() for m in bridge.recv(1.0)] == ["HEARTBEAT"]
        raw = _raw()
        for k in range(300):
            third.send(_heartbeat())
            raw.sendto(b"\xfd", ("127.0.0.1", bridge.local_address[1]))
            bridge.recv(0.0)
            bridge.send(mavlink.MAVLink_set_position_target_local_ned_message(k, 1, 1, 1, 0, *[0.0] * 11))
        bridge.recv(0.5)
        to_vehicle = [m for m in vehicle.recv(1.0) if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
        assert len(to_vehicle) == 300 and third.recv(0.2) == [] and _drain(raw) == [] and gcs.recv(0.0) == []
        assert bridge.partner == ("127.0.0.1", vehicle.local_address[1])
        st = bridge.stats
        assert st.foreign == 300 and st.garbage_datagrams == 300 and st.foreign_peers == 3   # gcs, third, raw
        raw.close()
    finally:
        for link in (bridge, gcs, vehicle, third):
            link.close()


def test_listening_signed_bridge_latches_only_a_signed_heartbeat():
    bridge = Link.open("udpin://127.0.0.1:0", signing_key=KEY)
    to = f"udpout://127.0.0.1:{bridge.local_address[1]}"
    forger, vehicle = Link.open(to, sysid=1, compid=1), Link.open(to, sysid=1, compid=1, signing_key=KEY)
    try:
        forger.send(_heartbeat())
        assert bridge.recv(1.0) == [] and bridge.stats.unsigned_rejected == 1
        vehicle.send(_heartbeat())
        assert len(bridge.recv(1.0)) == 1
        forger.send(_heartbeat())                                   # unsigned, after the vehicle: still nobody
        bridge.recv(1.0)
        bridge.send(_heartbeat(autopilot=mavlink.MAV_AUTOPILOT_INVALID))
        assert len(vehicle.recv(1.0)) == 1 and forger.recv(0.2) == []
        assert bridge.partner == ("127.0.0.1", vehicle.local_address[1]) and bridge.stats.unsigned_rejected == 2
    finally:
        for link in (bridge, forger, vehicle):
            link.close()


# ------------------------------------------------------------------ the SIL vehicle (PX4: the first valid sender)
def _telemetry_count(msgs) -> int:
    return sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs)


def test_sixteen_spraying_ports_neither_become_peers_nor_evict_the_partner():
    with Lockstep() as ls:
        ls.run(0.2, hover_setpoint())                               # the client spoke first: the partner
        sprayers = [_raw() for _ in range(16)]
        before = len(ls.received)
        h = ls.vehicle.plant.h
        for k in range(int(1.0 / h)):
            for s in sprayers:
                s.sendto(b"\xfd" if k % 2 else b"\x00", ("127.0.0.1", ls.vehicle.port))
            ls.vehicle.poll(0.0)
            ls.clock.advance(h)
            ls.vehicle.advance_to(ls.clock.now())
            if k % 50 == 0:
                ls.drain()
        ls.drain()
        assert 28 <= _telemetry_count(ls.received[before:]) <= 32              # 1 s of LOCAL_POSITION_NED at 30 Hz
        assert all(_drain(s) == [] for s in sprayers)
        st = ls.vehicle.link.stats
        assert st.foreign_peers == 16 and st.garbage_datagrams == 16 * int(1.0 / h)
        assert ls.vehicle.transport.partners == [("127.0.0.1", ls.client.local_address[1])]
        for s in sprayers:
            s.close()


def test_valid_frames_from_another_socket_or_system_are_foreign_and_obey_nothing():
    with Lockstep() as ls:
        ls.run(0.6, hover_setpoint())
        intruder = Link.open(f"udpout://127.0.0.1:{ls.vehicle.port}")     # the client's own ids, another socket
        arm = mavlink.MAVLink_command_long_message(1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        intruder.send(arm)
        other_sys = mavlink.MAVLink(None, 7, 190)                          # the partner's socket, another system id
        ls.client.transport.send(bytes(arm.pack(other_sys)))
        ls.vehicle.poll(1.0)
        ls.run(0.5)
        assert not ls.vehicle.armed and ls.vehicle.command_log == [] and ls.vehicle.link.stats.foreign == 2
        assert intruder.recv(0.2) == []                                    # and it gets no telemetry
        intruder.close()
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED and ls.vehicle.armed


def test_signed_vehicle_latches_the_first_signed_sender_not_an_earlier_unsigned_one():
    with Lockstep(VehicleConfig(signing_key=KEY), signing_key=KEY) as ls:
        early = Link.open(f"udpout://127.0.0.1:{ls.vehicle.port}")
        early.send(_heartbeat())
        ls.vehicle.poll(1.0)
        assert ls.vehicle.link.stats.unsigned_rejected == 1
        assert ls.next_heartbeat() is None and early.recv(0.0) == []       # nobody latched: no telemetry to anyone
        ls.run(0.2, hover_setpoint())
        assert ls.next_heartbeat() is not None and early.recv(0.2) == []
        assert ls.vehicle.transport.partners == [("127.0.0.1", ls.client.local_address[1])]
        early.close()


def test_a_reboot_forgets_the_partner_and_latches_the_next_valid_sender():
    with Lockstep() as ls:
        ls.run(0.1, hover_setpoint())
        ls.vehicle.reboot()
        n_sp = ls.vehicle.sp_count
        newcomer = Link.open(f"udpout://127.0.0.1:{ls.vehicle.port}", sysid=200, compid=190)
        newcomer.send(_heartbeat(autopilot=mavlink.MAV_AUTOPILOT_INVALID))
        ls.vehicle.poll(1.0)
        ls.run(0.2, hover_setpoint())                                      # the old partner is foreign now
        assert ls.vehicle.sp_count == n_sp and len(newcomer.recv(0.2)) > 5
        assert ls.vehicle.transport.partners == [("127.0.0.1", newcomer.local_address[1])]
        assert ls.vehicle.link.stats.foreign >= 10
        newcomer.close()


def test_remotes_get_telemetry_only_until_a_partner_is_latched():
    remote = _raw()
    with Lockstep(VehicleConfig(remotes=(remote.getsockname(),))) as ls:
        ls.run(1.1)
        assert len(_drain(remote)) > 30                                    # PX4 SITL: sends to 14540 first
        ls.run(0.2, hover_setpoint())
        _drain(remote)
        ls.run(1.1)
        assert _drain(remote) == [] and ls.heartbeat is not None
    remote.close()


def test_the_bridge_ignores_telemetry_forged_from_another_socket(short_plan):
    """udpout (the SIL flight's link): after the handshake a third socket sending valid LOCAL_POSITION_NED under
    the autopilot's own ids is foreign: the bridge's state stays the vehicle's."""
    from flightsamp.bridge.fly import Bridge

    d0 = short_plan.desired.samples[0]
    with SitlVehicle(config=VehicleConfig(start_pos_enu=(d0[0], d0[1], 0.0))) as v:
        link = Link.open(f"udpout://127.0.0.1:{v.port}")
        b = Bridge(short_plan, link)
        assert b.handshake()
        forger = Link.open(f"udpout://127.0.0.1:{link.local_address[1]}", sysid=b.target[0], compid=b.target[1])
        for k in range(50):
            forger.send(mavlink.MAVLink_local_position_ned_message(k, 10.0, 10.0, -5.0, 0.0, 0.0, 0.0))
            b._pump(0.005)
        assert link.stats.foreign >= 50 and link.partner == ("127.0.0.1", v.port)
        assert np.linalg.norm(b.pos_enu[0:2] - d0[0:2]) < 1e-6 and abs(b.pos_enu[2]) < 1e-6
        forger.close()
        link.close()
