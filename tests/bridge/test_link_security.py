"""MAVLink 2 signing and sysid/compid pinning over real sockets: foreign, unsigned, wrong-key, replayed and reordered
packets are rejected and counted; a forged packet cannot lock a genuine sender out; the bridge stays pinned to the
autopilot it shook hands with; the SIL vehicle with a key obeys only signed commands."""

import socket
import time

import pytest
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import VehicleConfig
from sitl_harness import Lockstep, hover_setpoint

from flightsamp.bridge import px4
from flightsamp.bridge.fly import Bridge
from flightsamp.bridge.link import SIGNING_EPOCH_S, Link, LinkError, load_signing_key, mavlink

KEY = bytes(range(32))
OTHER_KEY = bytes(range(100, 132))


def _heartbeat():
    return mavlink.MAVLink_heartbeat_message(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, 0, 0, px4.MAV_STATE_STANDBY, 3)


@pytest.fixture
def rx():
    link = Link.open("udpin://127.0.0.1:0", signing_key=KEY)
    yield link
    link.close()


def _sender(rx, **kw) -> Link:
    return Link.open(f"udpout://127.0.0.1:{rx.local_address[1]}", **kw)


def test_unsigned_and_wrong_key_packets_rejected_and_counted(rx):
    good, unsigned, wrong = _sender(rx, sysid=1, compid=1, signing_key=KEY), _sender(rx, sysid=1, compid=1), \
        _sender(rx, sysid=1, compid=1, signing_key=OTHER_KEY)
    for _ in range(5):
        for s in (good, unsigned, wrong):
            s.send(_heartbeat())
    got = rx.recv(1.0)
    assert [m.get_type() for m in got] == ["HEARTBEAT"] * 5
    st = rx.stats
    assert (st.received, st.bad_signature, st.unsigned_rejected, st.bad_data) == (5, 5, 5, 0)
    for s in (good, unsigned, wrong):
        s.close()


def _captured(n: int) -> list[bytes]:
    """n datagrams as a signed sender puts them on the wire."""
    cap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    cap.bind(("127.0.0.1", 0))
    cap.settimeout(1.0)
    s = Link.open(f"udpout://127.0.0.1:{cap.getsockname()[1]}", sysid=1, compid=1, signing_key=KEY)
    for _ in range(n):
        s.send(_heartbeat())
    out = [cap.recv(512) for _ in range(n)]
    s.close()
    cap.close()
    return out


def test_replayed_and_reordered_packets_rejected(rx):
    d = _captured(4)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    to = ("127.0.0.1", rx.local_address[1])
    for k in (0, 2, 1, 3, 0, 3):           # 1 after 2: reordered; the last two: replays
        raw.sendto(d[k], to)
    assert len(rx.recv(1.0)) == 3           # 0, 2, 3
    assert rx.stats.bad_signature == 3 and rx.stats.received == 3
    raw.close()


def test_a_forged_future_timestamp_does_not_lock_out_the_genuine_sender(rx):
    good = _sender(rx, sysid=1, compid=1, signing_key=KEY)
    forger = _sender(rx, sysid=1, compid=1, signing_key=OTHER_KEY)
    forger.mav.signing.timestamp = int((time.time() + 365 * 86400 - SIGNING_EPOCH_S) * 100_000)   # a year ahead
    forger.send(_heartbeat())
    for _ in range(3):
        good.send(_heartbeat())
    assert len(rx.recv(1.0)) == 3 and rx.stats.bad_signature == 1
    good.close()
    forger.close()


def test_pinned_link_drops_and_counts_other_systems_and_components():
    rx = Link.open("udpin://127.0.0.1:0", pin=(1, 1))
    senders = [_sender(rx, sysid=s, compid=c) for s, c in ((1, 1), (1, 2), (2, 1))]
    for _ in range(4):
        for s in senders:
            s.send(_heartbeat())
    got = rx.recv(1.0)
    assert len(got) == 4 and {(m.get_srcSystem(), m.get_srcComponent()) for m in got} == {(1, 1)}
    assert rx.stats.foreign == 8 and rx.stats.received == 4
    for s in senders:
        s.close()
    rx.close()


def test_bridge_stays_pinned_to_the_autopilot_of_its_handshake(short_plan):
    d0 = short_plan.desired.samples[0]
    with SitlVehicle(config=VehicleConfig(sysid=1, start_pos_enu=(d0[0], d0[1], 0.0))) as v:
        link = Link.open(f"udpout://127.0.0.1:{v.port}")
        b = Bridge(short_plan, link)
        assert b.handshake() and b.target == (1, 1) and link.pinned == (1, 1)
        impostor = Link.open(f"udpout://127.0.0.1:{link.local_address[1]}", sysid=9, compid=1)
        for _ in range(10):
            impostor.send(_heartbeat())
        before = link.stats.foreign
        b._pump(0.2)
        assert link.stats.foreign - before >= 10 and b.target == (1, 1) and b.heartbeat.get_srcSystem() == 1
        impostor.close()
        link.close()


def test_signed_vehicle_obeys_only_signed_commands():
    with Lockstep(VehicleConfig(signing_key=KEY), signing_key=KEY) as ls:
        intruders = [Link.open(f"udpout://127.0.0.1:{ls.vehicle.port}"), Link.open(f"udpout://127.0.0.1:{ls.vehicle.port}", signing_key=OTHER_KEY)]
        for link in intruders:
            link.send(mavlink.MAVLink_command_long_message(1, 1, px4.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        ls.vehicle.poll(1.0)
        st = ls.vehicle.link.stats
        assert not ls.vehicle.armed and ls.vehicle.command_log == []
        assert st.unsigned_rejected == 1 and st.bad_signature == 1
        ls.run(0.6, hover_setpoint())
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED and ls.vehicle.armed
        assert ls.client.stats.bad_signature == 0 and ls.client.stats.unsigned_rejected == 0   # the vehicle signs too
        for link in intruders:
            link.close()


def test_signing_key_files(tmp_path):
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    (tmp_path / "raw").write_bytes(KEY)
    (tmp_path / "short").write_text("abcd")
    assert load_signing_key(tmp_path / "hex") == KEY and load_signing_key(tmp_path / "raw") == KEY
    with pytest.raises(LinkError, match="64 hex digits or 32 bytes"):
        load_signing_key(tmp_path / "short")
