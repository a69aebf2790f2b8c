"""``flightsamp replay LOG``: a log's setpoints and mocap poses sent again on their recorded schedule, to the embedded SIL
vehicle in lockstep or to a vehicle over MAVLink.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli._logs_common import err, interrupt_is_no_result, partial_refusal
from flightsamp.cli.exit_codes import EXIT_NO_RESULT, EXIT_OK


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="feed a log's setpoints and mocap poses back to the SIL vehicle (or a vehicle over MAVLink)",
                       description="Send a log's setpoints and mocap poses again on their recorded schedule: to the embedded SIL "
                                   "vehicle in lockstep (deterministic) or, with --connect, to PX4 over MAVLink. The session is "
                                   "logged on the recording's time base.")
    p.add_argument("log", metavar="LOG.mcap", type=A.input_file)
    p.add_argument("-o", "--output", metavar="OUT.mcap", type=A.output_file,
                   help="log of the replayed session (default: LOG-replay.mcap beside the input)")
    p.add_argument("--connect", metavar="URL", type=A.link_url,
                   help="udp://:14540, udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyACM0:921600 "
                   "(default: the embedded SIL vehicle, in lockstep)")
    p.add_argument("--speed", type=A.speed_or_max, default="1",
                   help="replay speed (1: as recorded); max: as fast as possible (embedded vehicle only)")
    p.add_argument("--start-offset", type=A.nonnegative_float, default=0.0, metavar="S", help="skip the first S seconds of the log")
    p.add_argument("--duration", type=A.positive_float, default=None, metavar="S", help="replay S seconds (default: to the end)")
    p.add_argument("--setpoints", choices=("auto", "setpoint", "desired", "none"), default="auto",
                   help="what to send as setpoints: /setpoint, /desired (imported real flights), none (auto: /setpoint, else /desired)")
    p.add_argument("--mocap", choices=("auto", "pose", "vision", "none"), default="auto",
                   help="mocap poses: /mocap/pose, /vision (what the bridge forwarded), none (auto: /mocap/pose, else /vision)")
    p.add_argument("--vision-message", choices=("odometry", "vision"), default="odometry")
    p.add_argument("--end", choices=("land", "hold", "none"), default="land", help="after the last setpoint")
    p.add_argument("--plan", metavar="PLAN.json", type=A.input_file,
                   help="embedded vehicle: nominal parameters, gains and input limits from a plan file "
                   "(default: the log's gains)")
    p.add_argument("--signing-key", metavar="FILE", type=A.input_file, help="MAVLink 2 signing key (with --connect)")
    p.add_argument("--sysid", type=A.sysid, default=255, help="our system id (with --connect)")
    p.add_argument("--json", metavar="OUT.json", type=A.output_file, help="write the replay summary as JSON")
    p.add_argument("--allow-partial", action="store_true", help="replay a partial log anyway (its damaged regions leave gaps in "
                   "the setpoint and mocap streams; default: refuse it, exit 1, saying what is missing)")
    p.set_defaults(func=interrupt_is_no_result(_cmd_replay))


def _cmd_replay(args) -> int:
    from flightsamp.bridge.replay import ReplayConfig, ReplayError, load_replay, replay_link, replay_log_metadata
    from flightsamp.logs.mcap_writer import LogWriter

    speed = args.speed   # None: max (A.speed_or_max)
    if speed is None and args.connect:
        return err("replay", "--speed max needs the embedded vehicle: a vehicle over --connect runs in real time")
    out = Path(args.output) if args.output else Path(args.log).with_name(Path(args.log).stem + "-replay.mcap")
    if not args.output:
        try:
            A.output_file(str(out))
        except argparse.ArgumentTypeError as e:
            return err("replay", str(e))
    try:
        if out.resolve() == Path(args.log).resolve():
            return err("replay", f"{out}: the output must differ from the input")
        cfg = ReplayConfig(speed=speed, vision_message=args.vision_message, end_action=args.end)
        streams = load_replay(args.log, setpoints=args.setpoints, mocap=args.mocap, start_s=args.start_offset,
                              end_s=None if args.duration is None else args.start_offset + args.duration)
        if (refused := partial_refusal("replay", args.log, streams.flight, getattr(args, "allow_partial", False))) is not None:
            return refused
        model = None
        if args.plan:
            from flightsamp.bridge.reference import load_flight_plan
            from flightsamp.sim.sitl.plant import VehicleModel

            plan = load_flight_plan(args.plan)
            model = VehicleModel(nominal=plan.params, gains=plan.gains, u_max=float(max(plan.u_max)))
        link = None
        if args.connect:
            from flightsamp.bridge.link import Link, load_signing_key

            key = load_signing_key(args.signing_key) if args.signing_key else None
            link = Link.open(args.connect, sysid=args.sysid, compid=191, signing_key=key)
        vehicle = args.connect or "embedded SIL vehicle (lockstep)"
        out.parent.mkdir(parents=True, exist_ok=True)
        writer = LogWriter(out, source="replay", metadata=replay_log_metadata(streams, cfg, vehicle), t0_ns=streams.flight.epoch_ns,
                           clock=streams.flight.metadata.get("clock", "unix"))
    except (ReplayError, ValueError, OSError) as e:   # LinkError, PlanFileError are ValueErrors
        msg = f"{e.filename}: {e.strerror}" if isinstance(e, OSError) and e.filename else str(e).splitlines()[0]
        return err("replay", msg)
    try:
        if link is not None:
            res = replay_link(streams, link, cfg, log=writer, vehicle=vehicle)
        else:
            from flightsamp.sim.sitl.replay import replay_embedded

            res = replay_embedded(streams, cfg, log=writer, model=model)
    finally:
        writer.close()
        if link is not None:
            link.close()
    summary = res.summary() | {"input": args.log, "output": str(out), "mocap_invalid_in_log": streams.mocap_invalid}
    bad = streams.mocap_invalid + res.mocap_invalid
    print(f"flightsamp replay: {res.message}: {res.setpoints_sent} setpoints ({streams.setpoint_topic or 'none'}), "
          f"{res.mocap_sent} mocap poses ({streams.mocap_topic or 'none'}"
          + (f"; {bad} invalid left out" if bad else "") + f") over {res.duration_s:.2f} s of log to {vehicle}"
          + ("" if res.landed is None else ("; landed" if res.landed else "; landing not confirmed"))
          + (f"; mocap monitor: {res.mocap_fault}" if res.mocap_fault else "") + f"; log {out}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return EXIT_OK if res.ok else EXIT_NO_RESULT
