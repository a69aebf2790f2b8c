"""``flightsamp log fetch``: MAVLink's log protocol (LOG_REQUEST_LIST → LOG_ENTRY, LOG_REQUEST_DATA → LOG_DATA 90-byte
packets, missing ranges asked again, LOG_REQUEST_END) against the SIL vehicle's log server, in lockstep: the vehicle's
clock moves only while the client waits, so the exchange and the packets lost on purpose are the same every run."""

from __future__ import annotations

import lzma
from pathlib import Path

import numpy as np
import pytest
from flightsamp.sim.sitl.vehicle_config import VehicleConfig
from sitl_harness import Lockstep

from flightsamp.bridge.logfetch import LOG_DATA_BYTES, LogFetchError, fetch_log, find_autopilot, list_logs

EXCERPT = Path(__file__).parents[1] / "logs" / "data" / "px4_sih_offboard_hover_excerpt.ulg.xz"


@pytest.fixture
def log_dir(tmp_path):
    """Three logs, by name as PX4 names them: an excerpt of a real PX4 ULog (885 kB, 9 800+ packets), a short file whose
    size is not a multiple of 90 bytes, and 60 kB of random bytes (the transport does not read what it carries)."""
    d = tmp_path / "log"
    d.mkdir()
    rng = np.random.default_rng(7)
    (d / "2026-12-21_08_25_17.ulg").write_bytes(lzma.decompress(EXCERPT.read_bytes()))
    (d / "2026-12-21_09_00_00.ulg").write_bytes(rng.integers(0, 256, size=1001, dtype=np.uint8).tobytes())
    (d / "2026-12-21_09_10_00.ulg").write_bytes(rng.integers(0, 256, size=60_000, dtype=np.uint8).tobytes())
    (d / "notes.txt").write_text("not a log")
    return d


def test_list_then_fetch_every_log_byte_for_byte(log_dir, tmp_path):
    with Lockstep(VehicleConfig(log_dir=str(log_dir))) as ls:
        recv, clock = ls.pump()
        target = find_autopilot(ls.client, recv=recv, clock=clock)
        assert target == (ls.vehicle.cfg.sysid, 1)
        entries = list_logs(ls.client, target, recv=recv, clock=clock)
        files = sorted(log_dir.glob("*.ulg"))
        assert [e.id for e in entries] == [0, 1, 2] and [e.size for e in entries] == [f.stat().st_size for f in files]
        for e, f in zip(entries, files):
            res = fetch_log(ls.client, e, tmp_path / f"got{e.id}.ulg", target, recv=recv, clock=clock)
            assert (tmp_path / f"got{e.id}.ulg").read_bytes() == f.read_bytes()
            assert res.packets == -(-e.size // LOG_DATA_BYTES) and res.rerequests == 0 and res.duplicates == 0
            assert res.requests == [(0, 0xFFFFFFFF)]
    import pyulog

    u = pyulog.ULog(str(tmp_path / "got0.ulg"))
    assert len(u.get_dataset("trajectory_setpoint").data["timestamp"]) == 119


def test_lost_log_data_packets_are_asked_again_until_the_file_is_whole(log_dir, tmp_path):
    """12 % of LOG_DATA lost at random (seeded), and the last packet of the file lost the first time: the client finds
    the holes when the stream goes quiet, asks for the missing ranges (near holes merged), and writes the same bytes as
    the vehicle's."""
    rng = np.random.default_rng(42)
    lost_last = []

    def drop(m):
        if m.get_type() != "LOG_DATA":
            return False
        if m.ofs + m.count == size and not lost_last:
            lost_last.append(m.ofs)
            return True
        return bool(rng.random() < 0.12)

    src = sorted(log_dir.glob("*.ulg"))[2]
    size = src.stat().st_size
    with Lockstep(VehicleConfig(log_dir=str(log_dir))) as ls:
        recv, clock = ls.pump(drop)
        entries = list_logs(ls.client, (ls.vehicle.cfg.sysid, 1), recv=recv, clock=clock)
        res = fetch_log(ls.client, entries[2], tmp_path / "got.ulg", (ls.vehicle.cfg.sysid, 1), recv=recv, clock=clock)
        server_requests = list(ls.vehicle.log_server.requests)
    assert (tmp_path / "got.ulg").read_bytes() == src.read_bytes()
    assert lost_last and res.rerequests >= 2 and res.rounds >= 2 and res.duplicates > 0   # merged holes bring held packets again
    assert sum(c for _, c in res.requests[1:]) < 2 * size                                  # but not the file over and over
    # every re-request asks for a missing range only: aligned on packets, inside the file, never the whole file again
    again = res.requests[1:]
    assert all(ofs % LOG_DATA_BYTES == 0 and 0 < count and ofs + count <= size for ofs, count in again)
    assert (lost_last[0], size - lost_last[0]) in again or any(o <= lost_last[0] < o + c for o, c in again)
    assert [(o, c) for _, o, c in server_requests] == res.requests   # the vehicle got every request


def test_a_vehicle_that_never_completes_is_a_clear_error_and_nothing_is_written(log_dir, tmp_path):
    with Lockstep(VehicleConfig(log_dir=str(log_dir))) as ls:
        recv, clock = ls.pump(drop=lambda m: m.get_type() == "LOG_DATA" and m.ofs >= 900)   # the last packet never comes
        entries = list_logs(ls.client, (ls.vehicle.cfg.sysid, 1), recv=recv, clock=clock)
        with pytest.raises(LogFetchError, match=r"1 ranges \(101 bytes\) still missing after 3 rounds"):
            fetch_log(ls.client, entries[1], tmp_path / "got.ulg", (ls.vehicle.cfg.sysid, 1), recv=recv, clock=clock, max_rounds=3,
                      idle_s=0.1)
    assert not (tmp_path / "got.ulg").exists()


def test_no_logs_and_no_log_server():
    with Lockstep(VehicleConfig(log_dir="/nonexistent-folder")) as ls:
        recv, clock = ls.pump()
        assert list_logs(ls.client, (ls.vehicle.cfg.sysid, 1), recv=recv, clock=clock) == []
    with Lockstep(VehicleConfig()) as ls:   # no log_dir: the vehicle does not answer LOG_* (as a vehicle without logs)
        recv, clock = ls.pump()
        with pytest.raises(LogFetchError, match="no LOG_ENTRY"):
            list_logs(ls.client, (ls.vehicle.cfg.sysid, 1), recv=recv, clock=clock, timeout_s=0.2, attempts=2)


def test_the_cli_lists_and_fetches_from_a_vehicle_over_udp(log_dir, tmp_path, capsys):
    """``flightsamp log fetch`` against the SIL vehicle running on its own thread (real time, loopback UDP); each command is
    a new client (a new port), so the vehicle takes several partners (PX4's onboard link latches onto the first one)."""
    from flightsamp.sim.sitl.vehicle import SitlVehicle

    from flightsamp.cli import main

    with SitlVehicle(config=VehicleConfig(log_dir=str(log_dir), max_partners=8)) as v:
        url = f"udpout://127.0.0.1:{v.port}"
        capsys.readouterr()
        assert main(["log", "fetch", "--connect", url, "--list"]) == 0
        out = capsys.readouterr().out
        assert out.startswith("3 logs on system 1") and " 1001 bytes" in out
        assert main(["log", "fetch", "--connect", url, "-o", str(tmp_path / "last.ulg")]) == 0   # default: the last log
        assert main(["log", "fetch", "--connect", url, "--id", "1", "-o", str(tmp_path / "one.ulg")]) == 0
        assert main(["log", "fetch", "--connect", url, "--id", "7", "-o", str(tmp_path / "no.ulg")]) == 2
        assert "no log 7" in capsys.readouterr().err
    files = sorted(log_dir.glob("*.ulg"))
    assert (tmp_path / "last.ulg").read_bytes() == files[2].read_bytes() and (tmp_path / "one.ulg").read_bytes() == files[1].read_bytes()
    assert not (tmp_path / "no.ulg").exists()
    assert main(["log", "fetch", "--connect", url]) == 2 and "--list" in capsys.readouterr().err
