"""Random bytes into both endpoints never crash them: garbage datagrams, bit-flipped frames and — the hard case —
MAVLink 2 frames of every known message id with a valid CRC around a random payload (parseable, absurd values),
sent from the peer's own socket and sysid/compid so that neither partner latching nor pinning filters them. Seeded,
so the same inputs every run."""

import struct

import numpy as np
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import VehicleConfig
from sitl_harness import Lockstep, hover_setpoint

from flightsamp.bridge import px4
from flightsamp.bridge.fly import Bridge
from flightsamp.bridge.link import Link, mavlink

MSG_IDS = sorted(mavlink.mavlink_map)


def _frame(rng, sysid: int, compid: int) -> bytes:
    """A MAVLink 2 frame with a valid CRC (so it parses) around a random payload."""
    msg_id = int(rng.choice(MSG_IDS))
    cls = mavlink.mavlink_map[msg_id]
    payload = rng.integers(0, 256, int(rng.integers(1, cls.unpacker.size + 1)), dtype=np.uint8).tobytes()
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, int(rng.integers(0, 256)), sysid, compid, msg_id & 0xFFFF, msg_id >> 16)
    crc = mavlink.x25crc(hdr[1:] + payload)
    crc.accumulate(struct.pack("B", cls.crc_extra))
    return hdr + payload + struct.pack("<H", crc.crc)


def _garbage(rng, sysid: int, compid: int, valid: list[bytes]) -> bytes:
    kind = rng.integers(0, 3)
    if kind == 0:
        return rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
    if kind == 1 and valid:
        b = bytearray(valid[int(rng.integers(0, len(valid)))])
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
        return bytes(b)
    return _frame(rng, sysid, compid)


def test_random_bytes_never_crash_the_vehicle():
    rng = np.random.default_rng(11)
    with Lockstep(VehicleConfig(start_pos_enu=(0.0, 0.0, 0.0))) as ls:
        ls.run(0.6, hover_setpoint())
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED
        ls.run(0.5, hover_setpoint())
        valid = [ls.setpoint_message(hover_setpoint()).pack(ls.client.mav) for _ in range(3)]
        for _ in range(40):
            for _ in range(100):
                ls.client.transport.send(_garbage(rng, 255, 190, valid))
            ls.vehicle.poll(1.0)
            ls.run(0.02)
        st = ls.vehicle.link.stats
        assert st.bad_data > 100 and st.received > 1000                 # garbage counted, absurd frames parsed and handled
        assert np.all(np.isfinite(ls.vehicle.plant.x))
        assert not any("crashed" in e for _, e in ls.vehicle.events)
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == px4.MAV_RESULT_ACCEPTED and not ls.vehicle.armed   # still answering


def test_random_bytes_never_crash_the_bridge(short_plan):
    rng = np.random.default_rng(12)
    d0 = short_plan.desired.samples[0]
    with SitlVehicle(config=VehicleConfig(start_pos_enu=(d0[0], d0[1], 0.0))) as v:
        link = Link.open(f"udpout://127.0.0.1:{v.port}")
        b = Bridge(short_plan, link)
        assert b.handshake()
        bridge_addr = ("127.0.0.1", link.local_address[1])
        for _ in range(30):
            for _ in range(100):                                             # from the vehicle's own socket: the partner
                v.transport.sock.sendto(_garbage(rng, b.target[0], b.target[1], []), bridge_addr)
            b._pump(0.02)
        for _ in range(20):                                                  # the genuine stream takes over again
            b._pump(0.01)
        assert link.stats.bad_data > 100 and b.result.telemetry_rejected > 0
        assert link.stats.foreign == 0          # garbage that parses as an unknown message id is bad data, not a foreign system
        assert all(np.all(np.isfinite(a)) for a in (b.pos_enu, b.vel_enu, b.quat_enu))
        assert np.linalg.norm(b.pos_enu[0:2] - d0[0:2]) < 1e-6                # the vehicle's pose, not a fuzzed one
        for mode in ("position", "attitude"):                                # whatever arrived, no invalid setpoint goes out
            b.cfg = type(b.cfg)(mode=mode)
            sp = b._setpoint(short_plan.reference(0.0))
            assert sp is not None
        link.close()
