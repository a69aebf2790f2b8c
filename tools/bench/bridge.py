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
  CLOCK_MONOTONIC stamp in the mocap datagram: UDP, the forwarding thread's wake-up, conversion, send and logging.
- ``*_p50_*`` and ``*_max_*`` of the same, ``flights`` per mode, ``samples``.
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

``--quick``: one flight per mode and configuration instead of three, no in-process run. About 40 s (quick) and
150 s (full) of wall time.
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
# tools/bench/logging.py would shadow the standard library's logging: keep this folder off the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path[:0] = [str(ROOT)]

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
    from flightsamp.bridge.clock import WallClock
    from flightsamp.bridge.fly import Bridge, FlyConfig
    from flightsamp.bridge.link import Link
    from flightsamp.bridge.mocap import SilMocapSource
    from flightsamp.bridge.monitors import MonitorConfig
    from flightsamp.logs.mcap_log import LogWriter
    from sim.sitl.process import SitlProcess
    from sim.sitl.vehicle import SitlVehicle, VehicleConfig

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
    lat = np.asarray(b.forwarder.latencies_us, dtype=float) * 1e-3
    return {"period_error_ms": err * 1e3, "latency_ms": lat, "state_delay_max_ms": res.state_delay_max_s * 1e3,
            "ticks_skipped": res.ticks_skipped}


def _tick_costs(plan, n: int = 3000) -> dict:
    from flightsamp.bridge import telemetry
    from flightsamp.bridge.fly import Bridge, FlyConfig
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


def _stats(prefix: str, x: np.ndarray, out: dict, key_p99: str) -> None:
    out[key_p99] = round(float(np.percentile(x, 99)), 3)
    out[prefix + "_p50_ms"] = round(float(np.percentile(x, 50)), 3)
    out[prefix + "_max_ms"] = round(float(np.max(x)), 3)
    out[prefix + "_samples"] = int(len(x))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", required=True)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    plan = _plan()
    flights = 1 if args.quick else 3
    out: dict = {"flights": flights, "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2)}
    t0 = time.perf_counter()
    configs = [(False, 0, ""), (False, RT_PRIORITY, "_rt")] + ([] if args.quick else [(True, 0, "_inprocess")])
    with tempfile.TemporaryDirectory() as tmp:
        for in_process, rt, suffix in configs:
            runs = {m: [_fly_once(plan, m, in_process, rt, Path(tmp)) for _ in range(flights)] for m in ("position", "attitude")}
            pos = np.concatenate([r["period_error_ms"] for r in runs["position"]])
            att = np.concatenate([r["period_error_ms"] for r in runs["attitude"]])
            lat = np.concatenate([r["latency_ms"] for m in runs for r in runs[m]])
            if suffix:
                out[f"position_100hz{suffix}_p99_period_error_ms"] = round(float(np.percentile(pos, 99)), 3)
                out[f"attitude_250hz{suffix}_p99_period_error_ms"] = round(float(np.percentile(att, 99)), 3)
                out[f"mocap_to_vision{suffix}_p99_latency_ms"] = round(float(np.percentile(lat, 99)), 3)
            else:
                for m in ("position", "attitude"):
                    out[f"{m}_state_delay_max_ms"] = round(max(r["state_delay_max_ms"] for r in runs[m]), 2)
                    out[f"{m}_ticks_skipped"] = int(sum(r["ticks_skipped"] for r in runs[m]))
                _stats("position_100hz_period_error", pos, out, "position_100hz_p99_period_error_ms")
                _stats("attitude_250hz_period_error", att, out, "attitude_250hz_p99_period_error_ms")
                _stats("mocap_to_vision_latency", lat, out, "mocap_to_vision_p99_latency_ms")
    out.update(_tick_costs(plan))
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
