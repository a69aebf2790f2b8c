"""Benchmark of the flight bridge's timing on loopback (issue 9), JSON out.

    python tools/bench/bridge.py --json OUT.json [--quick]

The window-short plan (as tests/bridge: through the window opening at 0.8 m/s, 2.6 s, with its take-off leg) is
flown at 1× real time against the SIL vehicle with the SIL mocap stream forwarded as ODOMETRY and MCAP logging on
(/setpoint, /state, /desired, /vision, /events, /plan), then held (no landing). Keys (every number measured in this
run; the bridge's clock is ``time.perf_counter``):

- ``position_100hz_p99_period_error_ms``: p99 of |Δt − 10 ms| between consecutive SET_POSITION_TARGET_LOCAL_NED sends
  (position mode, 100 Hz), the vehicle as its own process (``SitlProcess``, as PX4 SITL is).
- ``attitude_250hz_p99_period_error_ms``: the same for SET_ATTITUDE_TARGET at 250 Hz (attitude mode: the Lee outer
  loop runs in the bridge on each tick).
- ``mocap_to_vision_p99_latency_ms``: p99 of (ODOMETRY sent − mocap capture), the capture being the vehicle's
  CLOCK_MONOTONIC stamp in the mocap datagram: UDP, the forwarding thread's wake-up, conversion, send and logging;
  from each flight's :meth:`~flightsamp.bridge.mocap.VisionForwarder.latency_stats` (its p50/p99 over the
  forwarder's window of the last 10 000 frames), the worst flight's.
- ``*_p50_*`` and ``*_max_*`` of the same, ``flights`` per mode, ``samples``; for the forwarding latency p50 is the
  worst flight's, and ``max``, ``mean`` and ``samples`` run over every frame forwarded.
- ``*_rt_p99_*``: the same three p99 with the flight under SCHED_FIFO priority 10 (``FlyConfig.rt_priority``; the vehicle
  process keeps normal scheduling): what a companion computer shared with other work needs.
- ``*_inprocess_p99_*``: the same three p99 with the vehicle as a thread of the bridge's process (one GIL for both).
- ``state_delay_max_ms``: the latest a state sample arrived during a plan (beyond the fastest, ``FlightResult``), max
  over the flights per mode; ``ticks_skipped``: streaming deadlines missed, summed.
- ``position_tick_cpu_us``, ``attitude_tick_cpu_us``: CPU time of one streaming tick's own work, no I/O (the reference,
  the setpoint — attitude mode: the Lee outer loop on the state — its validation and the packed MAVLink message),
  mean over 3000 ticks along the plan; ``odometry_message_cpu_us``: one ODOMETRY parsed (pymavlink) and converted;
  ``attitude_tick_budget_fraction``: (tick + one ODOMETRY) / the 4 ms period.
- ``cpu_count``, ``load_avg_1min``: the machine as it was (the bridge shares it with the vehicle and anything else).
- ``flood``: the plan flown (position mode, 1×, vehicle in this process so both ends' counters can be read, the
  demo's 250 ms monitor thresholds) while another process floods the bridge's and the vehicle's UDP ports with
  ``rate_hz`` datagrams per second *each* from ``senders`` sockets, started once the vehicle has latched the bridge:
  a lone 0xFD start byte, random bytes (1–300, seeded), a header claiming a 212-byte ODOMETRY, and valid-CRC frames
  under the other end's own ids (HEARTBEAT as the autopilot to the bridge, SET_POSITION_TARGET_LOCAL_NED as the
  bridge to the vehicle). Reported: the flight's status, the flood datagrams sent, each end's ``LinkStats``
  (garbage datagrams and bytes, foreign frames, foreign peers) and the genuine messages lost each way — sent by one
  end (``LinkStats.sent``) and not received by the other (``LinkStats.received``), counted after both stopped and
  drained. The flight must complete with 0 lost each way, else the bench fails.

``--quick``: one flight per mode and configuration instead of three, no in-process run. About 40 s (quick) and
150 s (full) of wall time. ``--flood-only``: only the flood section (about 15 s).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT)]
from tools.bench._report import write_json  # noqa: E402

RT_PRIORITY = 10
LIMITS = np.array([[5.0, 1.5, 15.0, 30.0]] * 3 + [[0.5, 0.25, 8.0, 16.0]])


def _plan():
    from flightsamp.bridge.reference import FlightPlan
    from flightsamp.steering.kinospline import steer

    def axes(pos):
        return np.array([[p, 0.0, 0.0] for p in pos] + [[0.0, 0.0, 0.0]])

    mid = axes((0.05, 0.6, 1.0))
    mid[0, 1] = 0.8
    s1 = steer(axes((-0.6, 0.0, 1.0)), mid, LIMITS)
    s2 = steer(mid, axes((0.8, 1.0, 1.0)), LIMITS)
    return FlightPlan.from_splines([s1, s2], 0.05, bounds_min_m=np.array([-2.5, -2.0, 0.0]), bounds_max_m=np.array([2.5, 2.0, 2.5]),
                                   name="window-short")


def _fly_once(plan, mode: str, in_process: bool, rt_priority: int, tmp: Path) -> dict:
    from flightsamp.sim.sitl.process import SitlProcess
    from flightsamp.sim.sitl.vehicle import SitlVehicle
    from flightsamp.sim.sitl.vehicle_config import VehicleConfig

    from flightsamp.bridge.clock import WallClock
    from flightsamp.bridge.flight_config import FlyConfig
    from flightsamp.bridge.fly import Bridge
    from flightsamp.bridge.link import Link
    from flightsamp.bridge.mocap import SilMocapSource
    from flightsamp.bridge.monitors import MonitorConfig
    from flightsamp.logs.mcap_writer import LogWriter

    d0 = plan.desired.samples[0]
    mocap = SilMocapSource()
    if in_process:
        vehicle = SitlVehicle(config=VehicleConfig(start_pos_enu=(d0[0], d0[1], 0.0), mocap_target=("127.0.0.1", mocap.port))).start()
    else:
        vehicle = SitlProcess(f"--start={d0[0]},{d0[1]},0", "--mocap-to", f"127.0.0.1:{mocap.port}")
    try:
        link = Link.open(f"udpout://127.0.0.1:{vehicle.port}")
        with LogWriter(tmp / f"{mode}-{in_process}.mcap", source="sitl") as log:
            # late states at the demo's 250 ms: the vehicle shares the cores (the delay is reported either way)
            cfg = FlyConfig(mode=mode, end_action="hold", hold_after_s=0.5, rt_priority=rt_priority,
                            monitors=MonitorConfig(state_delay_s=0.25))
            b = Bridge(plan, link, cfg, clock=WallClock(), log=log, mocap=mocap)
            res = b.run()
        link.close()
    finally:
        vehicle.stop()
        mocap.close()
    if rt_priority and not any("SCHED_FIFO priority" in e and "refused" not in e for _, e in res.events):
        raise RuntimeError(f"SCHED_FIFO was refused: {[e for _, e in res.events if 'SCHED_FIFO' in e]}")
    if not res.ok:
        raise RuntimeError(f"{mode} flight ({'in-process' if in_process else 'own process'}): {res.status.name}: {res.message} {res.events[-3:]}")
    T = b.cfg.period_s
    err = np.abs(np.diff(np.asarray(res.send_times_s)) - T)
    lat = b.forwarder.latency_stats()
    if lat.count == 0:
        raise RuntimeError(f"{mode} flight ({'in-process' if in_process else 'own process'}): no mocap frame forwarded")
    return {"period_error_ms": err * 1e3, "latency": lat, "state_delay_max_ms": res.state_delay_max_s * 1e3,
            "ticks_skipped": res.ticks_skipped}


def _flooder(bridge_port: int, vehicle_port: int, bridge_ids, rate_hz: float, senders: int, seed: int, go, stop, sent) -> None:
    """Child process: flood both ports at ``rate_hz`` datagrams/s each once ``go`` is set, until ``stop`` (see ``flood``)."""
    import socket

    from flightsamp.bridge import px4
    from flightsamp.bridge.link import mavlink

    rng = np.random.default_rng(seed)
    socks = []
    for _ in range(senders):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    as_autopilot, as_bridge = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, *bridge_ids)
    bogus = bytes([0xFD, 200, 0, 0, 0, 1, 1]) + mavlink.MAVLINK_MSG_ID_ODOMETRY.to_bytes(3, "little")

    def payload(k: int, to_bridge: bool) -> bytes:
        kind = k % 4
        if kind == 0:
            return b"\xfd"
        if kind == 1:
            return rng.integers(0, 256, int(rng.integers(1, 301)), dtype=np.uint8).tobytes()
        if kind == 2:
            return bogus + rng.integers(0, 256, 40, dtype=np.uint8).tobytes()
        if to_bridge:
            return bytes(mavlink.MAVLink_heartbeat_message(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, 0, px4.HOLD,
                                                           px4.MAV_STATE_ACTIVE, 3).pack(as_autopilot))
        return bytes(mavlink.MAVLink_set_position_target_local_ned_message(k, 1, 1, 1, 0, 5.0, 5.0, -3.0, *[0.0] * 8).pack(as_bridge))

    go.wait(30.0)
    period = 1.0 / rate_hz
    t_next = time.perf_counter()
    k = 0
    while not stop.is_set():
        for port, to_bridge in ((bridge_port, True), (vehicle_port, False)):
            try:
                socks[k % senders].sendto(payload(k, to_bridge), ("127.0.0.1", port))
                sent.value += 1
            except OSError:
                pass
        k += 1
        t_next += period
        dt = t_next - time.perf_counter()
        if dt > 0:
            time.sleep(dt)
    for s in socks:
        s.close()


def _flood_flight(plan, rate_hz: float = 1000.0, senders: int = 16, seed: int = 19) -> dict:
    import multiprocessing as mp
    import threading

    from flightsamp.sim.sitl.vehicle import SitlVehicle
    from flightsamp.sim.sitl.vehicle_config import VehicleConfig

    from flightsamp.bridge.clock import WallClock
    from flightsamp.bridge.flight_config import FlyConfig
    from flightsamp.bridge.fly import Bridge
    from flightsamp.bridge.link import Link
    from flightsamp.bridge.monitors import MonitorConfig

    d0 = plan.desired.samples[0]
    vehicle = SitlVehicle(config=VehicleConfig(start_pos_enu=(d0[0], d0[1], 0.0))).start()
    link = Link.open(f"udpout://127.0.0.1:{vehicle.port}", sysid=255, compid=191)
    ctx = mp.get_context("spawn")
    go, stop, sent = ctx.Event(), ctx.Event(), ctx.Value("q", 0)
    child = ctx.Process(target=_flooder, args=(link.local_address[1], vehicle.port, (255, 191), rate_hz, senders, seed, go, stop, sent),
                        daemon=True)
    child.start()

    def release():   # the flood starts once the vehicle has latched the bridge (as an attacker joining a flight)
        deadline = time.monotonic() + 30.0
        while not vehicle.transport.partners and time.monotonic() < deadline:
            time.sleep(0.005)
        go.set()

    threading.Thread(target=release, daemon=True).start()
    try:
        cfg = FlyConfig(mode="position", end_action="hold", hold_after_s=0.5, handshake_timeout_s=10.0,
                        monitors=MonitorConfig(link_stale_s=0.25, mocap_stale_s=0.25, state_delay_s=0.25))
        res = Bridge(plan, link, cfg, clock=WallClock()).run()
    finally:
        stop.set()
        child.join(5.0)
        time.sleep(0.1)
        vehicle._stop.set()                     # stop its thread, keep its socket: drain both ends, then count
        vehicle._thread.join(2.0)
        while vehicle.poll(0.05):
            pass
        while link.recv(0.05):
            pass
    vst, bst = vehicle.link.stats, link.stats
    out = {"rate_hz_per_port": rate_hz, "senders": senders, "status": res.status.name, "message": res.message,
           "flood_datagrams_sent": int(sent.value),
           "bridge": {k: getattr(bst, k) for k in ("received", "datagrams", "garbage_datagrams", "garbage_bytes", "bad_data",
                                                    "foreign", "foreign_peers")},
           "vehicle": {k: getattr(vst, k) for k in ("received", "datagrams", "garbage_datagrams", "garbage_bytes", "bad_data",
                                                     "foreign", "foreign_peers")},
           "genuine_lost_vehicle_to_bridge": vst.sent - bst.received,
           "genuine_lost_bridge_to_vehicle": bst.sent - vst.received,
           "setpoints_sent": res.setpoints_sent}
    vehicle.stop()
    link.close()
    if not res.ok or out["genuine_lost_vehicle_to_bridge"] or out["genuine_lost_bridge_to_vehicle"]:
        raise RuntimeError(f"flood flight: {json.dumps(out)}")
    return out


def _tick_costs(plan, n: int = 3000) -> dict:
    from flightsamp.bridge import telemetry
    from flightsamp.bridge.flight_config import FlyConfig
    from flightsamp.bridge.fly import Bridge
    from flightsamp.bridge.link import mavlink

    class Sink:
        mav = mavlink.MAVLink(None, 255, 190)

        def send(self, msg):
            msg.pack(self.mav)

    out = {}
    ts = np.linspace(0.0, plan.duration_s, n)
    idx = np.minimum(np.round(ts / plan.desired.dt_s).astype(int), len(plan.q_n) - 1)
    for mode in ("position", "attitude"):
        b = Bridge(plan, Sink(), FlyConfig(mode=mode))
        t0 = time.process_time()
        for t, k in zip(ts, idx):
            q = plan.q_n[k]
            b.pos_enu, b.vel_enu, b.quat_enu, b.omega_flu = q[0:3], q[3:6], q[6:10], q[10:13]
            qd = plan.reference(t)
            b._send_setpoint(b._setpoint(qd), qd)
        out[f"{mode}_tick_cpu_us"] = round((time.process_time() - t0) / n * 1e6, 1)
        if b.result.setpoints_invalid:
            raise RuntimeError(f"{mode}: {b.result.setpoints_invalid} setpoints refused on the nominal states")
    tx, rx = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 255, 190)
    nan21 = [float("nan")] * 21
    buf = mavlink.MAVLink_odometry_message(1000, 1, 12, 1.0, 2.0, -1.0, [0.99, 0.01, 0.1, 0.02], 0.1, 0.2, 0.3, 0.01, 0.02,
                                           0.03, nan21, nan21, 0, 1, 100).pack(tx)
    t0 = time.process_time()
    for _ in range(n):
        telemetry.odometry(rx.parse_buffer(buf)[0])
    out["odometry_message_cpu_us"] = round((time.process_time() - t0) / n * 1e6, 1)
    out["attitude_tick_budget_fraction"] = round((out["attitude_tick_cpu_us"] + out["odometry_message_cpu_us"]) / 4000.0, 4)
    return out


def _latency_stats(prefix: str, flights: list, out: dict, key_p99: str) -> None:
    """Forwarding latency over flights (:class:`~flightsamp.bridge.mocap.LatencyStats` each, µs): p50/p99 the worst
    flight's (each over its forwarder's window), mean, max and samples over every forwarded frame, in ms."""
    n = sum(s.count for s in flights)
    out[key_p99] = _latency_p99_ms(flights)
    out[prefix + "_p50_ms"] = round(max(s.p50_us for s in flights) * 1e-3, 3)
    out[prefix + "_mean_ms"] = round(sum(s.mean_us * s.count for s in flights) / n * 1e-3, 3)
    out[prefix + "_max_ms"] = round(max(s.max_us for s in flights) * 1e-3, 3)
    out[prefix + "_samples"] = int(n)


def _latency_p99_ms(flights: list) -> float:
    """The worst flight's p99 forwarding latency, ms."""
    return round(max(s.p99_us for s in flights) * 1e-3, 3)


def _p99_ms(x: np.ndarray) -> float:
    return round(float(np.percentile(x, 99)), 3)


def _stats(prefix: str, x: np.ndarray, out: dict, key_p99: str) -> None:
    out[key_p99] = _p99_ms(x)
    out[prefix + "_p50_ms"] = round(float(np.percentile(x, 50)), 3)
    out[prefix + "_max_ms"] = round(float(np.max(x)), 3)
    out[prefix + "_samples"] = int(len(x))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", required=True)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--flood-only", action="store_true", help="only the garbage-flood flight")
    args = ap.parse_args(argv)
    plan = _plan()
    if args.flood_only:
        out = {"cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2), "flood": _flood_flight(plan)}
        _write(args.json, out)
        return 0
    flights = 1 if args.quick else 3
    out: dict = {"flights": flights, "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2)}
    t0 = time.perf_counter()
    configs = [(False, 0, ""), (False, RT_PRIORITY, "_rt")] + ([] if args.quick else [(True, 0, "_inprocess")])
    with tempfile.TemporaryDirectory() as tmp:
        for in_process, rt, suffix in configs:
            runs = {m: [_fly_once(plan, m, in_process, rt, Path(tmp)) for _ in range(flights)] for m in ("position", "attitude")}
            pos = np.concatenate([r["period_error_ms"] for r in runs["position"]])
            att = np.concatenate([r["period_error_ms"] for r in runs["attitude"]])
            lat = [r["latency"] for m in runs for r in runs[m]]
            if suffix:
                out[f"position_100hz{suffix}_p99_period_error_ms"] = _p99_ms(pos)
                out[f"attitude_250hz{suffix}_p99_period_error_ms"] = _p99_ms(att)
                out[f"mocap_to_vision{suffix}_p99_latency_ms"] = _latency_p99_ms(lat)
            else:
                for m in ("position", "attitude"):
                    out[f"{m}_state_delay_max_ms"] = round(max(r["state_delay_max_ms"] for r in runs[m]), 2)
                    out[f"{m}_ticks_skipped"] = int(sum(r["ticks_skipped"] for r in runs[m]))
                _stats("position_100hz_period_error", pos, out, "position_100hz_p99_period_error_ms")
                _stats("attitude_250hz_period_error", att, out, "attitude_250hz_p99_period_error_ms")
                _latency_stats("mocap_to_vision_latency", lat, out, "mocap_to_vision_p99_latency_ms")
    out.update(_tick_costs(plan))
    out["flood"] = _flood_flight(plan)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    _write(args.json, out)
    return 0


def _write(path, out: dict) -> None:
    write_json(path, out, echo=True)
    f = out.get("flood")
    if f:
        print(f"\n| garbage flood, {f['rate_hz_per_port']:.0f} datagrams/s per port, {f['senders']} sockets | bridge | vehicle |\n"
              f"|---|---|---|")
        for k in ("garbage_datagrams", "garbage_bytes", "foreign", "foreign_peers", "received"):
            print(f"| {k} | {f['bridge'][k]} | {f['vehicle'][k]} |")
        print(f"| genuine messages lost (to it) | {f['genuine_lost_vehicle_to_bridge']} | {f['genuine_lost_bridge_to_vehicle']} |")
        print(f"flight: {f['status']}")


if __name__ == "__main__":
    raise SystemExit(main())
