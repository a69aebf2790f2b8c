"""``flightsamp fly`` (edge module: argument parsing and printing).

``flightsamp fly PLAN.json [--connect URL] [--mode position|attitude] [--mocap SOURCE] [--log LOG.mcap]``: without
``--connect`` it flies the SIL vehicle of this process in lockstep (:func:`flightsamp.sim.sitl.lockstep.fly_embedded`:
deterministic, as fast as the CPU allows, ``--speed`` paces it), or with ``--realtime`` the SIL vehicle as its own
process on the wall clock × ``--speed`` (as PX4 SITL runs).
Exit codes: 0 flown, 1 not flown or stopped by a fault, 2 bad input (every option checked by :mod:`flightsamp.cli.args`
when the command line is parsed, before the vehicle is started).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys

from flightsamp.cli import args as A
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NO_RESULT, EXIT_OK

#: setpoint rate: PX4 wants the offboard stream above 2 Hz (shared/FIELD_NOTES.md); 1 kHz is our cap (4 x attitude mode's 250 Hz)
RATE_HZ = A.float_range(2.0, 1000.0, lo_open=True, unit="Hz")
#: tracking fault at k x tube radius: k beyond 100 is no tracking monitor at all
TUBE_K = A.float_range(0.0, 100.0, lo_open=True)
#: staleness / lateness thresholds: 10 s is far beyond any link the monitors are meant to catch
DELAY_MS = A.float_range(0.0, 10000.0, lo_open=True, unit="ms")
#: SIL clock speed factor
SPEED = A.float_range(0.0, 100.0, lo_open=True)

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
#: what argparse must take for a value, not an option, though it starts with "-": "-2,-1,0", "-2, -1, 0", "-1.5e-1,2"
_NUMBER_LIST = re.compile(rf"^\s*{_NUM}(?:\s*,\s*{_NUM})*\s*$")


def vehicle_at(text) -> tuple:
    """``--vehicle-at X,Y,Z[,YAW]``: where the vehicle stands in the arena (ENU, m, each within ±10 km) and the arena's
    rotation about z against the vehicle's local ENU axes (rad, within ±2π; default 0); spaces around the commas
    allowed. Returns (x, y, z, yaw)."""
    what = "X,Y,Z[,YAW]: 3 or 4 comma-separated finite numbers (ENU m within ±10 km, yaw rad within ±2π)"
    try:
        v = tuple(float(p) for p in str(text).split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {str(text)!r}") from None
    if len(v) not in (3, 4) or not all(math.isfinite(c) for c in v) or any(abs(c) > 1e4 for c in v[:3]) \
            or (len(v) == 4 and abs(v[3]) > 2 * math.pi):
        raise argparse.ArgumentTypeError(f"expected {what}, got {str(text)!r}")
    return v if len(v) == 4 else (*v, 0.0)


def _numbers_are_values(parser) -> None:
    """Let ``parser`` take "-2,-1,0" as the value of an option (argparse takes a word starting with "-" for an option
    unless it looks like one negative number)."""
    if hasattr(parser, "_negative_number_matcher"):
        parser._negative_number_matcher = _NUMBER_LIST


def px4_param(text: str) -> tuple[str, float]:
    """``--px4-param NAME=VALUE`` (argparse type): (NAME, value)."""
    import argparse

    from flightsamp.bridge.params import parse_assignment

    try:
        return parse_assignment(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix(f"--px4-param {text!r}: ")) from None


def add_parser(subparsers) -> None:
    f = subparsers.add_parser("fly", help="fly a plan on PX4 (or the embedded SIL vehicle) over MAVLink")
    f.add_argument("plan", type=A.input_file, help="plan file (JSON, flightsamp plan -o)")
    f.add_argument("--connect", metavar="URL", type=A.link_url,
                   help="udp://:14540, udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyACM0:921600 "
                   "(default: the embedded SIL vehicle, in lockstep)")
    f.add_argument("--mode", choices=("position", "attitude"), default="position")
    f.add_argument("--vehicle-at", type=vehicle_at, default=None, metavar="X,Y,Z[,YAW]",
                   help="where the vehicle stands in the arena (ENU, m) and the arena's rotation about z against the "
                   "vehicle's local frame (rad, default 0): the arena is aligned so that the vehicle's position estimate is "
                   "this point (PX4's local origin is not where it stands); without it the local frame is the arena (the "
                   "lab case: EKF2 fuses the mocap). Embedded SIL: the vehicle is put there")
    _numbers_are_values(f)
    f.add_argument("--rate", type=RATE_HZ, default=None,
                   help="setpoint rate, Hz, > 2 (PX4's offboard minimum) and <= 1000 (default 100 position, 250 attitude)")
    f.add_argument("--mocap", type=A.mocap_spec, default=None, help="sil (embedded vehicle's stream), mock, vicon:HOST[/BODY], optitrack:HOST, "
                   "qualisys:HOST, vrpn:HOST, replay:LOG.mcap, none")
    f.add_argument("--mocap-timeout", type=A.float_range(0.0, 600.0, lo_open=True), default=5.0, metavar="S",
                   help="libmotioncapture sources (vicon, optitrack, …): the first pose must arrive within S s, else exit 1 "
                        "(default 5, 0 < S <= 600)")
    f.add_argument("--vision-message", choices=("odometry", "vision"), default="odometry")
    f.add_argument("--log", metavar="LOG.mcap", type=A.output_file, help="MCAP flight log")
    f.add_argument("--end", choices=("land", "hold"), default="land", help="after the plan")
    f.add_argument("--safe-action", choices=("hold", "land"), default="hold", help="on a monitor fault")
    f.add_argument("--tube-k", type=TUBE_K, default=3.0, help="tracking fault beyond k x tube radius + 5 cm (position mode: 20 cm more, "
                   "PX4's position controller lag); 0 < k <= 100")
    f.add_argument("--stale-ms", type=DELAY_MS, default=60.0, metavar="MS",
                   help="link and mocap staleness fault thresholds, ms, 0 < MS <= 10000 (default 60, for a real vehicle; the demo's "
                        "embedded SIL flight on a shared machine uses 250)")
    f.add_argument("--late-ms", type=DELAY_MS, default=100.0, metavar="MS",
                   help="attitude mode (the bridge closes the loop on the state): fault when a state sample arrives this "
                        "much later than the fastest one did (its vehicle stamp against our clock), ms, 0 < MS <= 10000 (default 100; the "
                        "demo's embedded SIL flight uses 250)")
    f.add_argument("--signing-key", metavar="FILE", type=A.input_file, help="MAVLink 2 signing key (64 hex digits or 32 bytes)")
    f.add_argument("--sysid", type=A.sysid, default=255, help="our MAVLink system id, 1-255")
    f.add_argument("--speed", type=SPEED, default=None, help="embedded SIL only: clock speed against the wall clock, 0 < X <= 100 "
                   "(lockstep default: as fast as the CPU allows; --realtime default 1)")
    f.add_argument("--realtime", action="store_true", help="embedded SIL only: the vehicle as its own process on the wall clock "
                   "(x --speed), not in lockstep")
    f.add_argument("--json", metavar="OUT", type=A.output_file, help="write the flight summary as JSON")
    f.add_argument("--rt-priority", type=A.rt_priority, default=0, metavar="PRIO",
                   help="stream under SCHED_FIFO at this priority, 0-99 (needs CAP_SYS_NICE; 0: normal scheduling)")
    f.add_argument("--px4-param", type=px4_param, action="append", default=[], metavar="NAME=VALUE",
                   help="set a PX4 parameter over MAVLink before arming, checked to have taken (repeatable), e.g. "
                        "COM_OBL_RC_ACT=4; the flight then checks the parameters it relies on (docs/flying.md)")
    f.set_defaults(func=_fly)


def _mission_metadata(plan) -> dict:
    """The log's mission fields: ``mission`` (the file's path, so review finds the arena; the name when the file is
    unknown), ``mission_name`` and ``mission_sha256`` (of the file's bytes as :func:`~flightsamp.bridge.reference.load_flight_plan`
    read them, so a review can tell an edited arena)."""
    out = {"mission": plan.mission_path or plan.name, "mission_name": plan.name}
    if plan.mission_sha256:
        out["mission_sha256"] = plan.mission_sha256
    return out


def _fly_inputs(args):
    """(plan, signing key or None, FlyConfig) of ``flightsamp fly``'s arguments; raises ``ValueError`` (or the plan's
    and the key's loading errors) for options that exclude each other. Every option is range-checked by
    :mod:`flightsamp.cli.args` when parsed."""
    from flightsamp.bridge.flight_config import FlyConfig
    from flightsamp.bridge.link import load_signing_key
    from flightsamp.bridge.monitors import MonitorConfig
    from flightsamp.bridge.reference import load_flight_plan

    if args.realtime and args.connect is not None:
        raise ValueError("--realtime is for the embedded SIL vehicle (no --connect)")
    if args.connect is None and not args.realtime and args.mocap not in (None, "none", "sil"):
        raise ValueError(f"--mocap {args.mocap}: the lockstep SIL flight forwards the SIL mocap only (--mocap sil; "
                         "another source needs --realtime or --connect)")
    if args.mocap == "sil" and args.connect is not None:
        raise ValueError("--mocap sil needs the embedded SIL vehicle (no --connect)")
    if args.speed is not None and args.connect is not None:
        raise ValueError("--speed paces the embedded SIL vehicle (no --connect); a vehicle over MAVLink flies on the wall clock")
    if args.vehicle_at is not None and args.mocap not in (None, "none"):
        raise ValueError("--vehicle-at and --mocap exclude each other: with the mocap fused by EKF2 the vehicle's "
                         "local frame is the mocap frame (the arena)")
    plan = load_flight_plan(args.plan)
    key = load_signing_key(args.signing_key) if args.signing_key else None
    stale_s = args.stale_ms / 1000.0
    cfg = FlyConfig(mode=args.mode, rate_hz=args.rate, end_action=args.end, rt_priority=args.rt_priority,
                    vehicle_at=args.vehicle_at,
                    px4_params=tuple(args.px4_param),
                    monitors=MonitorConfig(safe_action=args.safe_action, tracking_k=args.tube_k,
                                           link_stale_s=stale_s, mocap_stale_s=stale_s,
                                           state_delay_s=args.late_ms / 1000.0))
    return plan, key, cfg


def _start_sil_process(args, plan, cfg, speed: float, mocap):
    """Start the SIL vehicle as a real-time process (``--realtime``; ``mocap``: the SIL mocap source it sends to, or
    None): (the process, the link URL, the config with ``vehicle_at`` set where the vehicle was put). Without
    ``--vehicle-at`` and the SIL mocap the vehicle stands below the plan's start (ENU x, y of its first desired
    sample, z = 0)."""
    from flightsamp.sim.sitl.process import SitlProcess

    d0 = plan.desired.samples[0]
    at = args.vehicle_at or (d0[0], d0[1], 0.0)
    if args.vehicle_at is None and args.mocap != "sil":   # the vehicle is put below the start: the bridge knows where
        cfg = dataclasses.replace(cfg, vehicle_at=(float(d0[0]), float(d0[1]), 0.0, 0.0))
    extra = ["--speed", str(speed), f"--start={at[0]},{at[1]},{at[2]}", "--plan", args.plan]
    if args.mocap == "sil":
        extra += ["--mocap-to", f"127.0.0.1:{mocap.port}"]
    if args.signing_key:
        extra += ["--signing-key", args.signing_key]
    vehicle = SitlProcess(*extra)
    return vehicle, f"udpout://127.0.0.1:{vehicle.port}", cfg


def _fly_summary(res, vehicle_name: str) -> dict:
    """The ``--json`` summary of a flight result (times in ms, distances in m)."""
    import numpy as np

    periods = np.diff(res.send_times_s) if len(res.send_times_s) > 2 else np.zeros(1)
    return {"status": res.status.name, "message": res.message or res.status.value, "fault": res.fault, "vehicle": vehicle_name,
            "setpoints_sent": res.setpoints_sent, "setpoints_invalid": res.setpoints_invalid, "vision_sent": res.vision_sent,
            "worst_tracking_over_allowed": res.worst_tube_ratio, "period_mean_ms": 1e3 * float(periods.mean()),
            "ticks_skipped": res.ticks_skipped, "tilt_limited": res.tilt_limited,
            "state_delay_max_ms": 1e3 * res.state_delay_max_s, "telemetry_rejected": res.telemetry_rejected,
            "fault_monitor": res.fault_monitor, "vehicle_answer_max_ms": 1e3 * res.vehicle_answer_max_s,
            "takeoff_worst_m": res.takeoff_worst_m, "link": res.link_stats}


def _fly(args) -> int:
    from flightsamp.bridge.clock import WallClock
    from flightsamp.bridge.fly import fly
    from flightsamp.bridge.link import Link, LinkError
    from flightsamp.planning.plan_file import PlanFileError

    try:
        plan, key, cfg = _fly_inputs(args)
    except (PlanFileError, LinkError, ValueError, OSError) as e:
        print(f"flightsamp fly: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    lockstep = args.connect is None and not args.realtime
    speed = args.speed if args.speed is not None else (None if lockstep else 1.0)
    vehicle_name = ("embedded SIL (lockstep)" if lockstep else "embedded SIL (real time)") if args.connect is None else args.connect
    vehicle = mocap = writer = None
    try:
        if args.mocap and args.mocap != "sil":
            from flightsamp.bridge.mocap import MocapError, open_source
            from flightsamp.logs.flight import read_flight

            try:
                mocap = open_source(args.mocap, connect_timeout_s=args.mocap_timeout, read_log=read_flight)
            except MocapError as e:   # not flown: the mocap server gave no pose (like an autopilot that does not answer)
                print(f"flightsamp fly: {e}", file=sys.stderr)
                return EXIT_NO_RESULT
        if lockstep:
            url = "embedded (lockstep)"
        elif args.connect is None:
            if args.mocap == "sil":
                from flightsamp.bridge.mocap import SilMocapSource

                mocap = SilMocapSource()
            vehicle, url, cfg = _start_sil_process(args, plan, cfg, speed, mocap)
        else:
            if args.mocap == "sil":
                raise ValueError("--mocap sil needs the embedded SIL vehicle (no --connect)")
            url = args.connect
        if args.log:
            from flightsamp.logs.mcap_writer import LogWriter

            writer = LogWriter(args.log, source="fly" if args.connect else "sitl", metadata={"plan_hash": plan.hash(), **_mission_metadata(plan),
                                                                                               "connect": url, "mode": args.mode,
                                                                                               "vehicle": vehicle_name})
        if lockstep:
            from flightsamp.sim.sitl.lockstep import fly_embedded

            res = fly_embedded(plan, cfg, mocap=args.mocap == "sil", log=writer, speed=speed, signing_key=key, sysid=args.sysid,
                               vision_message=args.vision_message)
        else:
            link = Link.open(url, sysid=args.sysid, compid=191, signing_key=key)
            res = fly(plan, link, cfg, clock=WallClock(speed if args.connect is None else 1.0), log=writer, mocap=mocap,
                      vision_message=args.vision_message)
    except (LinkError, ValueError, OSError) as e:
        print(f"flightsamp fly: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if writer is not None:
            writer.close()
        if vehicle is not None:
            vehicle.stop()
        if mocap is not None:
            mocap.close()
    summary = _fly_summary(res, vehicle_name)
    print(f"flightsamp fly: {summary['status']}: {summary['message']}; {res.setpoints_sent} setpoints "
          f"({res.setpoints_invalid} invalid not sent), {res.vision_sent} vision messages, worst tracking {res.worst_tube_ratio:.2f} of allowed"
          + (f"; log {args.log}" if args.log else ""))
    if args.json:
        from pathlib import Path

        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return EXIT_OK if res.ok else EXIT_NO_RESULT
