"""Benchmark of the MCAP layer and the review (issue 10), JSON out.

    python tools/bench/logging.py --json OUT.json [--quick]

Keys (every number measured in this run):
- ``mcap_msgs_per_s``: sustained rate of the live path, ``LogWriter.write(topic, dict, t)`` (JSON encoding
  included) with the crash-safe flusher on (chunks closed every ≤ 0.25 s), over ``mcap_live_messages``
  messages of a 200 Hz telemetry mix (/state, /controller, /motors, /imu) in ≥ 2 s.
- ``mcap_proto_msgs_per_s``: the same with ``foxglove.PoseInFrame`` messages built and serialised per call.
- ``mcap_raw_msgs_per_s``: ``LogWriter.write_bytes`` of pre-encoded messages (the writer alone, flusher on).
- ``mcap_bulk_msgs_per_s``: ``write_flight`` of a flight's arrays (column encoding, time merge), per message.
- ``review_10min_flight_s``: ``flightsamp review LOG.mcap -o OUT.rrd`` in-process on a synthetic 10-minute
  flight log (200 Hz reference, state, controller, motors; 120 Hz mocap; 1 kHz IMU): read the MCAP, recompute
  the tubes of the 120 000-sample reference, conformance, rerun recording. ``review_read_s``,
  ``review_tubes_s``, ``review_rrd_s`` split it; ``ten_min_log_messages``, ``ten_min_log_bytes``, ``rrd_bytes``.
"""

import sys
from pathlib import Path

# this file is named logging.py: keep its folder off the path so that ``import logging`` finds the stdlib
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
ROOT = _HERE.parents[1]
sys.path.insert(0, str(ROOT))

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def _raw_rate(path: Path, n: int) -> float:
    from flightsamp.logs.mcap_log import LogWriter, encode_json

    data = encode_json({"pos": [1.0, 2.0, 1.5], "vel": [0.1, 0.2, 0.0], "quat": [0.99, 0.01, 0.02, 0.1], "omega": [0.01, 0.02, 0.03]})
    t0 = 1_700_000_000_000_000_000
    with LogWriter(path, source="bench") as w:
        w.channel("/state")
        start = time.perf_counter()
        for k in range(n):
            w.write_bytes("/state", data, t0 + k * 1_000_000)
        wall = time.perf_counter() - start
    return n / wall


def _live_rate(path: Path, n: int, proto: bool) -> float:
    from flightsamp.logs.mcap_log import LogWriter, pose_message

    state = {"pos": [1.0, 2.0, 1.5], "vel": [0.1, 0.2, 0.0], "quat": [0.99, 0.01, 0.02, 0.1], "omega": [0.01, 0.02, 0.03]}
    ctrl = {"e_pos": [0.01, 0.02, 0.0], "e_vel": [0.0, 0.1, 0.0], "e_rot": [0.0, 0.0, 0.01], "e_omega": [0.0, 0.0, 0.0],
            "force_body": [0.0, 0.0, 11.4], "torque_body": [0.01, 0.0, 0.0]}
    motors = {"u": [4600.0, 4700.0, 4650.0, 4500.0], "cmd_hz": [67.8, 68.5, 68.2, 67.1], "meas_hz": [None] * 4, "battery_v": 15.5}
    imu = {"gyro": [0.01, 0.02, 0.03], "accel": [0.1, 0.0, 9.81]}
    mix = [("/state", state), ("/controller", ctrl), ("/motors", motors), ("/imu", imu)]
    t0 = 1_700_000_000_000_000_000
    with LogWriter(path, source="bench") as w:
        start = time.perf_counter()
        if proto:
            for k in range(n):
                t = t0 + k * 1_000_000
                w.write("/mocap/pose", pose_message(t, (1.0, 2.0, k * 1e-6), (1.0, 0.0, 0.0, 0.0)), t)
        else:
            for k in range(n):
                topic, msg = mix[k & 3]
                w.write(topic, msg, t0 + k * 1_000_000)
        wall = time.perf_counter() - start
    return n / wall


def synthetic_flight(duration_s: float):
    """A figure-eight flight with realistic rates, noise and tracking error (for timing only)."""
    from flightsamp.layout import QUADROTOR_DESIRED
    from flightsamp.logs.flight import Flight, Series
    from flightsamp.trajectory import DesiredTrajectory

    rng = np.random.default_rng(0)
    dt = 0.005
    t = np.arange(int(duration_s / dt)) * dt
    w = 2 * np.pi / 20.0
    pos = np.column_stack([1.5 * np.sin(w * t), 0.75 * np.sin(2 * w * t), 1.2 + 0.2 * np.sin(0.5 * w * t)])
    vel = np.gradient(pos, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    desired = DesiredTrajectory.from_fields(dt, QUADROTOR_DESIRED, pos=pos, vel=vel, acc=acc, yaw=np.zeros(len(t)), yaw_rate=np.zeros(len(t)))

    def series(rate_hz, fields):
        ts = np.arange(int(duration_s * rate_hz)) / rate_hz
        return Series(ts, {k: f(ts) for k, f in fields.items()})

    def p_at(ts):
        return np.column_stack([np.interp(ts, t, pos[:, i]) for i in range(3)]) + 0.02 * rng.standard_normal((len(ts), 3))

    quat = lambda ts: np.tile([1.0, 0.0, 0.0, 0.0], (len(ts), 1))  # noqa: E731
    v3 = lambda ts: 0.01 * rng.standard_normal((len(ts), 3))  # noqa: E731
    state = series(200, {"pos": p_at, "vel": v3, "quat": quat, "omega": v3})
    mocap = series(120, {"pos": p_at, "quat": quat})
    controller = series(200, {k: v3 for k in ("e_pos", "e_vel", "e_rot", "e_omega", "force_body", "torque_body")})
    motors = series(200, {"u": lambda ts: 4600 + 50 * rng.standard_normal((len(ts), 4)), "cmd_hz": lambda ts: np.full((len(ts), 4), 68.0)})
    imu = series(1000, {"gyro": v3, "accel": v3})
    return Flight(name="synthetic-10min", epoch_ns=1_700_000_000_000_000_000, desired=desired, mocap=mocap, state=state,
                  controller=controller, motors=motors, imu=imu)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, metavar="OUT.json")
    ap.add_argument("--quick", action="store_true", help="fewer live messages, 2-minute flight")
    args = ap.parse_args()

    from flightsamp.cli import main as cli_main
    from flightsamp.logs.flight import write_flight
    from flightsamp.logs.mcap_log import log_info

    out: dict = {}
    n_live = 200_000 if args.quick else 600_000
    duration = 120.0 if args.quick else 600.0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        out["mcap_live_messages"] = n_live
        out["mcap_msgs_per_s"] = round(_live_rate(tmp / "live.mcap", n_live, proto=False))
        out["mcap_proto_msgs_per_s"] = round(_live_rate(tmp / "proto.mcap", n_live // 4, proto=True))
        out["mcap_raw_msgs_per_s"] = round(_raw_rate(tmp / "raw.mcap", n_live))

        flight = synthetic_flight(duration)
        log_path = tmp / "ten_min.mcap"
        start = time.perf_counter()
        counts = write_flight(flight, log_path, source="bench")
        wall = time.perf_counter() - start
        n = sum(counts.values())
        out["mcap_bulk_msgs_per_s"] = round(n / wall)
        out["ten_min_log_messages"] = n
        out["ten_min_log_bytes"] = log_path.stat().st_size
        out["flight_duration_s"] = duration
        assert log_info(log_path)["messages"] == n

        # the tubes' kernels are compiled (or loaded from the cache) before timing
        from flightsamp.logs.conformance import flight_tubes
        from flightsamp.logs.flight import read_flight
        from flightsamp.logs.review import ReviewInput, tubes_dict, write_review

        flight_tubes(synthetic_flight(2.0))
        rrd = tmp / "review.rrd"
        start = time.perf_counter()
        rc = cli_main(["review", str(log_path), "-o", str(rrd)])
        key = "review_10min_flight_s" if not args.quick else "review_2min_flight_s"
        out[key] = round(time.perf_counter() - start, 3)
        assert rc == 0
        out["rrd_bytes"] = rrd.stat().st_size
        # the split (same work, again, stage by stage)
        t0 = time.perf_counter()
        f = read_flight(log_path)
        t1 = time.perf_counter()
        res = flight_tubes(f)
        t2 = time.perf_counter()
        write_review(ReviewInput(flight=f, tubes=tubes_dict(res), name=f.name), tmp / "split.rrd")
        t3 = time.perf_counter()
        out.update(review_read_s=round(t1 - t0, 3), review_tubes_s=round(t2 - t1, 3), review_rrd_s=round(t3 - t2, 3))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
