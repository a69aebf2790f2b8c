"""CLI edge of the logs package: ``log info|recover|fetch``, ``import-genom``, ``import-ulog``, ``review``, ``conformance``,
``replay``.

``add_log_parsers(subparsers)`` adds the commands; ``run_log_command(args)`` runs one and returns its exit
code (0 ok, 1 no result, 2 bad input with a one-line error), or ``None`` for another package's command.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NO_RESULT, EXIT_OK

#: ``--allow-partial`` of the commands that judge or replay a log (conformance, review, replay, calibrate).
PARTIAL_HELP = ("judge a partial log anyway (damaged chunks skipped, unfinished, or recovered from such a log; default: "
                "refuse it, exit 1, saying what is missing)")
COMMANDS = ("log", "import-genom", "import-ulog", "review", "conformance", "replay")
#: ``log fetch``'s default link: PX4's ground-station link sends to UDP 14550 (QGroundControl's port).
FETCH_DEFAULT_URL = "udp://:14550"


def add_log_parsers(sub) -> None:
    lg = sub.add_parser("log", help="MCAP flight logs: info, recover; fetch a PX4 log (ULog) over MAVLink")
    lsub = lg.add_subparsers(dest="log_command", metavar="ACTION")
    i = lsub.add_parser("info", help="channels, message counts, time span and metadata of a log")
    i.add_argument("file", type=A.input_file)
    i.add_argument("--json", action="store_true", help="print JSON instead of the table")
    r = lsub.add_parser("recover", help="rewrite an unfinished log (writer killed) as a complete MCAP file")
    r.add_argument("file", type=A.input_file)
    r.add_argument("-o", "--output", required=True, metavar="FIXED.mcap", type=A.output_file)
    f = lsub.add_parser("fetch", help="list the vehicle's flight logs, or download one (ULog) over MAVLink's log protocol",
                        description="LOG_REQUEST_LIST / LOG_REQUEST_DATA: list the logs on the vehicle (--list) or download "
                                    "one (default: the last) to OUT.ulg, asking again for every range lost on the way.")
    f.add_argument("--connect", metavar="URL", type=A.link_url, default=FETCH_DEFAULT_URL,
                   help=f"the vehicle's MAVLink link (default {FETCH_DEFAULT_URL}: PX4's ground-station link; udpin://, "
                        "udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyACM0:921600)")
    f.add_argument("-o", "--output", metavar="OUT.ulg", type=A.output_file, help="where to write the log")
    f.add_argument("--list", action="store_true", help="list the logs (id, size, date) and download nothing")
    f.add_argument("--id", type=A.int_range(0, 65535), help="the log to download (default: the last one listed)")
    f.add_argument("--timeout", type=A.float_range(0.1, 86400.0), default=600.0, metavar="S",
                   help="give up when the download takes longer, s (default 600)")
    f.add_argument("--sysid", type=A.sysid, default=255, help="our system id")

    g = sub.add_parser("import-genom", help="convert a Genom3 flight folder (the thesis's real flights) into an MCAP log")
    g.add_argument("folder", metavar="DIR", type=A.input_dir)
    g.add_argument("-o", "--output", required=True, metavar="FLIGHT.mcap", type=A.output_file)
    g.add_argument("--mission", type=A.input_file, help="mission file for the scene (default: guessed from the folder name)")

    u = sub.add_parser("import-ulog", help="convert a PX4 flight log (ULog .ulg) into an MCAP log of the layout (ENU/FLU)")
    u.add_argument("file", metavar="FLIGHT.ulg", type=A.input_file)
    u.add_argument("-o", "--output", required=True, metavar="FLIGHT.mcap", type=A.output_file)
    u.add_argument("--plan", metavar="PLAN.json", type=A.input_file,
                   help="the plan flown: written as /plan, its start (found in the logged setpoints) the log's time origin")
    u.add_argument("--plan-start", metavar="S", type=A.nonnegative_float,
                   help="with --plan: the autopilot's boot time of the plan's first sample, s (default: where the logged "
                        "trajectory_setpoint follows the plan best)")
    u.add_argument("--json", metavar="OUT.json", type=A.output_file, help="write the import summary as JSON")

    v = sub.add_parser("review", help="rerun recording (.rrd) of a log, a Genom3 folder, a plan file or a Monte Carlo report")
    v.add_argument("input", metavar="INPUT", type=A.input_path, help="LOG.mcap, a Genom3 flight folder, PLAN.json or a Monte Carlo report .json")
    v.add_argument("-o", "--output", required=True, metavar="OUT.rrd", type=A.output_file)
    v.add_argument("--spawn", action="store_true", help="also open the rerun viewer")
    v.add_argument("--mission", type=A.input_file, help="mission file (default: the log's or plan's)")
    v.add_argument("--delta-p", type=A.delta_p, default=None, help="δp for tubes recomputed when the input has none (default chapter6)")
    v.add_argument("--ranges", metavar="RANGES.json", type=A.input_file,
                   help="show the tubes of the calibrated model that flightsamp calibrate --json wrote, recomputed on the "
                        "log's or plan's desired trajectory (excludes --delta-p, --no-tubes)")
    v.add_argument("--no-tubes", action="store_true", help="do not recompute tubes")
    v.add_argument("--allow-partial", action="store_true", help=PARTIAL_HELP)

    c = sub.add_parser("conformance", help="share of a flight's measured samples inside the tubes of its desired trajectory")
    c.add_argument("log", metavar="LOG.mcap", type=A.input_path, help="MCAP log (or a Genom3 flight folder)")
    c.add_argument("--plan", metavar="PLAN.json", type=A.input_file, help="take the tubes from a plan file")
    c.add_argument("--delta-p", type=A.delta_p,
                   help="recompute the tubes with this δp: chapter6 | chapter4-low | chapter4-high | m=7%%,x_cx=0.03,...")
    c.add_argument("--gains", type=A.lee_gains_json,
                   help="recompute the tubes with these Lee gains, JSON {\"k_x\": [..], \"k_v\": [..], \"k_R\": [..], \"k_omega\": [..]} "
                        "(default: thesis)")
    c.add_argument("--ranges", metavar="RANGES.json", type=A.input_file,
                   help="recompute the tubes with the calibrated model that flightsamp calibrate --json wrote (its ranges, "
                        "settled start, reference delay, gains, integrator and step; excludes --plan, --delta-p, --gains)")
    c.add_argument("--integrator", choices=("euler", "rk2", "rk3", "rk4"), default=None,
                   help="tube integrator, one step per sample (default: rk4; euler: the thesis's)")
    c.add_argument("--start", choices=("desired", "measured"), default=None,
                   help="tubes start on the desired first sample (thesis, default) or on the measured state")
    c.add_argument("--measured", choices=("mocap", "state"), default="mocap")
    c.add_argument("--radius-floor", type=A.nonnegative_float, default=1e-3, help="m; smaller radii are left out of the worst ratio")
    c.add_argument("--json", metavar="OUT.json", type=A.output_file, help="write the result as JSON")
    c.add_argument("--plot", metavar="OUT.png", type=A.plot_file, help="plot deviation against tube radius per axis")
    c.add_argument("--allow-partial", action="store_true", help=PARTIAL_HELP)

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
    for name in COMMANDS:
        sub.choices[name].set_defaults(func=run_log_command)


def _err(cmd: str, msg: str) -> int:
    print(f"flightsamp {cmd}: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _one_line(e: Exception) -> str:
    """An exception as one line for the CLI (a KeyError's message alone is only the missing key)."""
    if isinstance(e, KeyError):
        return f"missing {e.args[0]!r}" if e.args else "KeyError"
    text = str(e)
    return text.splitlines()[0] if text else type(e).__name__


def partial_refusal(cmd: str, path, flight, allow: bool) -> int | None:
    """None when ``flight`` may be judged; else EXIT_NO_RESULT after one line on stderr saying what is missing.

    A flight read from an MCAP log carries ``integrity`` (:class:`~flightsamp.logs.mcap_reader.LogIntegrity`); a partial
    one (damaged chunks skipped, unfinished, or recovered from such a log) is refused unless ``allow``
    (``--allow-partial``), which prints the same line as a warning and goes on.
    """
    integ = getattr(flight, "integrity", None)
    if integ is None or not integ.partial:
        return None
    if allow:
        print(f"flightsamp {cmd}: warning: {path}: partial log, judged as it is: {integ.summary()}", file=sys.stderr)
        return None
    print(f"flightsamp {cmd}: {path}: partial log: {integ.summary()}; rerun with --allow-partial to judge what is left",
          file=sys.stderr)
    return EXIT_NO_RESULT


def run_log_command(args) -> int | None:
    if getattr(args, "command", None) not in COMMANDS:
        return None
    try:
        return {"log": _cmd_log, "import-genom": _cmd_import, "import-ulog": _cmd_import_ulog, "review": _cmd_review, "conformance": _cmd_conformance,
                "replay": _cmd_replay}[args.command](args)
    except KeyboardInterrupt:
        return EXIT_NO_RESULT


# ------------------------------------------------------------------------------------------- log
def _cmd_log(args) -> int:
    from flightsamp.logs.mcap_reader import LogError, format_info, log_info
    from flightsamp.logs.mcap_recover import recover_log

    if args.log_command is None:
        return _err("log", "choose an action: info, recover or fetch")
    if args.log_command == "fetch":
        return _cmd_log_fetch(args)
    try:
        if args.log_command == "info":
            info = log_info(args.file)
            print(json.dumps(info, indent=2) if args.json else format_info(info))
            return EXIT_OK
        res = recover_log(args.file, args.output)
    except LogError as e:
        return _err(f"log {args.log_command}", str(e))
    except OSError as e:
        return _err(f"log {args.log_command}", f"{e.filename or args.file}: {e.strerror or e}")
    if res["messages"] == 0:
        print(f"flightsamp log recover: {args.file}: no complete message to recover", file=sys.stderr)
        return EXIT_NO_RESULT
    state = "complete" if res["input_complete"] else f"unfinished, read {res['bytes_readable']} of {res['bytes']} bytes"
    print(f"recovered {res['messages']} messages ({state}) into {res['output']}")
    if res["integrity"]["partial"]:
        print(f"flightsamp log recover: {args.file}: partial log: {res['integrity']['summary']}; damaged chunks dropped, "
              f"{res['output']} is marked partial (metadata flightsamp_recover)", file=sys.stderr)
    return EXIT_OK


# ------------------------------------------------------------------------------------------- import
def _cmd_import(args) -> int:
    from flightsamp.logs.genom import GenomError, import_genom
    from flightsamp.worlds import MissionError

    try:
        res = import_genom(args.folder, args.output, mission=args.mission)
    except (GenomError, MissionError) as e:
        return _err("import-genom", str(e).splitlines()[0])
    except OSError as e:
        return _err("import-genom", f"{e.filename or args.output}: {e.strerror or e}")
    n = sum(res["messages"].values())
    print(f"{res['flight']}: {n} messages, reference {res['desired_duration_s']:.3f} s from {res['desired_source']}, "
          f"span {res['time_span_s'][0]:.3f} .. {res['time_span_s'][1]:.3f} s -> {res['output']}")
    for topic, k in res["messages"].items():
        print(f"  {topic:<14} {k:>7}")
    bad = {k: v for k, v in res.get("invalid_samples", {}).items() if v}
    if bad:
        print("  invalid samples dropped (drop-outs, non-finite): " + ", ".join(f"{k} {v}" for k, v in bad.items()))
    return EXIT_OK


def _cmd_import_ulog(args) -> int:
    from flightsamp.logs.ulog import UlogError, import_ulog, summary_json

    if args.plan_start is not None and not args.plan:
        return _err("import-ulog", "--plan-start places a plan: give --plan PLAN.json with it")
    try:
        res = import_ulog(args.file, args.output, plan_path=args.plan, plan_start_s=args.plan_start)
    except UlogError as e:
        return _err("import-ulog", _one_line(e))
    except OSError as e:
        return _err("import-ulog", f"{e.filename or args.output}: {e.strerror or e}")
    n = sum(res.messages.values())
    print(f"{res.flight}: {n} messages from {len(res.ulog_topics)} ULog topics over {res.duration_s:.2f} s (clock {res.clock})"
          + (f"; measured pose from {res.measured_source}" if res.measured_source else "; no measured pose (no vision, no ground truth)")
          + (f"; plan starts at {res.plan_start_s:.2f} s of boot time (setpoints {res.plan_alignment_rms_m:.3f} m RMS from it)"
             if res.plan_start_s is not None else "") + f" -> {res.output}")
    for topic, k in res.messages.items():
        print(f"  {topic:<24} {k:>7}")
    if res.missing:
        print("  not in the log: " + ", ".join(res.missing))
    if args.json:
        Path(args.json).write_text(summary_json(res) + "\n")
    return EXIT_OK


def _cmd_log_fetch(args) -> int:
    from flightsamp.bridge.link import Link, LinkError
    from flightsamp.bridge.logfetch import LogFetchError, fetch_log, find_autopilot, list_logs

    if not args.list and not args.output:
        return _err("log fetch", "give -o OUT.ulg to download a log, or --list to list them")
    try:
        link = Link.open(args.connect, sysid=args.sysid, compid=190)
    except (LinkError, ValueError, OSError) as e:
        return _err("log fetch", f"{args.connect}: {_one_line(e)}")
    try:
        target = find_autopilot(link)
        entries = list_logs(link, target)
        if args.list:
            import time as _time

            print(f"{len(entries)} logs on system {target[0]}")
            for e in entries:
                when = _time.strftime("%Y-%m-%d %H:%M:%S UTC", _time.gmtime(e.time_utc)) if e.time_utc else "time unknown"
                print(f"  {e.id:>5}  {e.size:>12} bytes  {when}")
            return EXIT_OK
        if not entries:
            print(f"flightsamp log fetch: system {target[0]} has no log", file=sys.stderr)
            return EXIT_NO_RESULT
        entry = entries[-1] if args.id is None else next((e for e in entries if e.id == args.id), None)
        if entry is None:
            return _err("log fetch", f"no log {args.id} on system {target[0]} (ids {entries[0].id}..{entries[-1].id})")
        res = fetch_log(link, entry, args.output, target, timeout_s=args.timeout)
    except LogFetchError as e:
        print(f"flightsamp log fetch: {_one_line(e)}", file=sys.stderr)
        return EXIT_NO_RESULT
    except OSError as e:
        return _err("log fetch", f"{e.filename or args.output}: {e.strerror or e}")
    finally:
        link.close()
    print(f"log {entry.id}: {entry.size} bytes in {res.duration_s:.1f} s ({res.packets} packets, {res.rerequests} ranges asked again) "
          f"-> {res.path}")
    return EXIT_OK


# ------------------------------------------------------------------------------------------- shared
def _load_flight(path: str):
    """A Flight from an MCAP log or a Genom3 folder."""
    p = Path(path)
    if p.is_dir():
        from flightsamp.logs.genom import read_genom_flight

        return read_genom_flight(p)
    from flightsamp.logs.flight import read_flight

    return read_flight(p)


def _mission(path: str | None, flight=None):
    from flightsamp.worlds import load_mission

    path = path or (flight.metadata.get("mission") if flight is not None else None)
    if flight is not None and not path:
        from flightsamp.logs.genom import guess_mission

        path = guess_mission(flight.name)
    if not path or not Path(path).is_file():
        return None
    return load_mission(path, check_collisions=False)


def _plan_tubes(plan):
    return {"time_s": plan.desired.time_s, "q_n": plan.q_n, "r_q": plan.r_q, "u_n": plan.u_n, "r_u": plan.r_u}


def _load_plan(path: str):
    try:
        from flightsamp.planning.plan_file import load_plan
    except ImportError:
        raise ValueError("plan files need flightsamp.planning.plan_file, which this checkout does not have") from None
    return load_plan(path)


def _flight_plan_tubes(flight):
    pl = flight.plan or {}
    if flight.desired is not None and pl.get("q_n") is not None and pl.get("r_q") is not None:
        out = {"time_s": flight.desired.time_s, "q_n": pl["q_n"], "r_q": pl["r_q"]}
        if pl.get("u_n") is not None:
            out["u_n"], out["r_u"] = pl["u_n"], pl.get("r_u")
        return out
    return None


# ------------------------------------------------------------------------------------------- conformance
def _cmd_conformance(args) -> int:
    from flightsamp.logs.conformance import flight_tubes, parse_delta_p, tube_conformance
    from flightsamp.logs.genom import GenomError
    from flightsamp.logs.mcap_reader import LogError
    from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR

    if args.plan and (args.delta_p or args.gains):
        return _err("conformance", "--plan takes the plan's tubes; --delta-p and --gains recompute them: give one or the other")
    if args.ranges and (clash := [o for o, v in (("--plan", args.plan), ("--delta-p", args.delta_p), ("--gains", args.gains),
                                                  ("--integrator", args.integrator), ("--start", args.start)) if v]):
        return _err("conformance", f"--ranges takes the calibrated model's tubes (its ranges, gains, integrator and settled "
                                   f"start); drop {', '.join(clash)}")
    integrator, start = args.integrator or DEFAULT_INTEGRATOR, args.start or "desired"
    calibrated = None
    if args.ranges:
        from flightsamp.calibration.ranges import RangesFileError, load_ranges

        try:
            calibrated = load_ranges(args.ranges)
        except RangesFileError as e:
            return _err("conformance", str(e))
    try:
        flight = _load_flight(args.log)
        if (refused := partial_refusal("conformance", args.log, flight, getattr(args, "allow_partial", False))) is not None:
            return refused
        if flight.desired is None:
            print(f"flightsamp conformance: {args.log}: the log has no desired trajectory (/plan)", file=sys.stderr)
            return EXIT_NO_RESULT
        settings = {"measured": args.measured, "radius_floor_m": args.radius_floor}
        tubes = None
        if calibrated is not None:
            res, _ = calibrated.tubes(flight.desired)
            tubes, source = {"time_s": res.time_s, "q_n": res.q_n, "r_q": res.r_q}, f"calibrated ({args.ranges})"
            settings["calibrated"] = calibrated.describe()
            if flight.mocap is not None and len(flight.mocap):
                from flightsamp.calibration.ranges import tube_sample_coverage

                # calibrate's own measure (mocap interpolated at the tube samples), beside the per-mocap-sample one below
                settings["calibrated"]["share_inside_all_at_tube_samples"] = tube_sample_coverage(flight, res)
        elif args.plan:
            plan = _load_plan(args.plan)
            tubes, source = _plan_tubes(plan), f"plan {args.plan}"
        elif not args.delta_p and args.gains is None and (tubes := _flight_plan_tubes(flight)) is not None:
            source = "the log's plan"
        if tubes is None:
            unc = parse_delta_p(args.delta_p or "chapter6")
            gains = args.gains   # LeeGains or None (A.lee_gains_json)
            res = flight_tubes(flight, uncertainty=unc, gains=gains, integrator=integrator, start=start)
            tubes = {"time_s": res.time_s, "q_n": res.q_n, "r_q": res.r_q}
            source = "recomputed"
            settings.update({"delta_p": dict(zip(unc.names, unc.delta.tolist())), "integrator": integrator, "start": start,
                             "gains": None if gains is None else {k: list(getattr(gains, k)) for k in gains.NAMES}})
        c = tube_conformance(flight, tubes["q_n"], tubes["r_q"], tubes["time_s"], measured=args.measured, radius_floor_m=args.radius_floor,
                             tube_source=source, settings=settings)
    except (LogError, GenomError, ValueError, KeyError, TypeError) as e:
        return _err("conformance", _one_line(e))
    except OSError as e:
        return _err("conformance", f"{e.filename or args.log}: {e.strerror or e}")
    d = c.to_dict()
    integ = getattr(flight, "integrity", None)
    if integ is not None:
        d["log_integrity"] = integ.to_dict()
    print(f"{d['flight']}: {d['n_samples']} {d['measured']} samples against {source} tubes"
          + (f" (PARTIAL LOG: {integ.summary()})" if integ is not None and integ.partial else ""))
    print("inside per axis: " + ", ".join(f"{ax} {100 * v:.1f} %" for ax, v in d["share_inside"].items())
          + f"; all axes {100 * d['share_inside_all']:.1f} %")
    print(f"worst |Δ|/r {d['worst_ratio']:.2f} ({d['worst_ratio_axis']} at t = {d['worst_ratio_time_s']:.3f} s); first exit "
          + ("never" if d["first_exit_time_s"] is None else f"at t = {d['first_exit_time_s']:.3f} s"))
    if (cal := d.get("settings", {}).get("calibrated", {})).get("share_inside_all_at_tube_samples") is not None:
        print(f"at the {cal['dt_s']:g} s tube samples (calibrate's measure): all axes "
              f"{100 * cal['share_inside_all_at_tube_samples']:.1f} %")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(d, indent=2) + "\n")
    if args.plot:
        from flightsamp.logs.conformance_plot import conformance_plot
        conformance_plot(c, args.plot)
    return EXIT_OK


# ------------------------------------------------------------------------------------------- review
def _cmd_review(args) -> int:
    from flightsamp.logs.genom import GenomError
    from flightsamp.logs.mcap_reader import LogError
    from flightsamp.logs.review import ReviewInput, conformance_markdown, write_review

    p = Path(args.input)
    plan_hash = ""  # the plan's content hash (docs/plans.md): of the plan file, or as the flight's log recorded it
    calibrated = None
    if getattr(args, "ranges", None):
        if clash := [o for o, v in (("--delta-p", args.delta_p), ("--no-tubes", args.no_tubes)) if v]:
            return _err("review", f"--ranges shows the calibrated model's tubes; drop {', '.join(clash)}")
        from flightsamp.calibration.ranges import RangesFileError, load_ranges

        try:
            calibrated = load_ranges(args.ranges)
        except RangesFileError as e:
            return _err("review", str(e))
    try:
        if p.suffix == ".json" and p.is_file():
            inp, plan_hash = _review_json(p, args, calibrated)
        elif p.is_dir() or p.suffix == ".mcap" or p.is_file():
            flight = _load_flight(args.input)
            if (refused := partial_refusal("review", args.input, flight, getattr(args, "allow_partial", False))) is not None:
                return refused
            mission = _mission(args.mission, flight)
            tubes, source = _flight_plan_tubes(flight), "plan" if flight.plan else "recomputed"
            text = f"# {flight.name}"
            if calibrated is not None:
                if flight.desired is None:
                    return _err("review", f"{args.input}: --ranges needs a desired trajectory (/plan) in the log")
                from flightsamp.logs.review import tubes_dict

                tubes, source = tubes_dict(calibrated.tubes(flight.desired)[0]), f"calibrated ({args.ranges})"
            elif tubes is None and flight.desired is not None and not args.no_tubes:
                from flightsamp.logs.conformance import flight_tubes, parse_delta_p
                from flightsamp.logs.review import tubes_dict

                res = flight_tubes(flight, uncertainty=parse_delta_p(args.delta_p or "chapter6"))
                tubes, source = tubes_dict(res), "recomputed"
            if tubes is not None and (flight.mocap is not None or flight.state is not None):
                from flightsamp.logs.conformance import tube_conformance

                meas = "mocap" if flight.mocap is not None and len(flight.mocap) else "state"
                text = conformance_markdown(tube_conformance(flight, tubes["q_n"], tubes["r_q"], tubes["time_s"], measured=meas,
                                                             tube_source=source))
            plan_hash = str(flight.metadata.get("plan_hash", ""))
            if plan_hash:
                text += f"\n\nplan hash `{plan_hash}`"
                text += f"\n\n**Partial log** (judged with --allow-partial): {flight.integrity.summary()}\n"
            lim = mission.input_limits if mission is not None else None
            inp = ReviewInput(flight=flight, tubes=tubes, mission=mission, u_min=None if lim is None else lim.u_min,
                              u_max=None if lim is None else lim.u_max, text=text, name=flight.name)
        else:
            return _err("review", f"{args.input}: no such file or folder")
        counts = write_review(inp, args.output, spawn=args.spawn)
    except (LogError, GenomError, ValueError, KeyError, TypeError) as e:
        return _err("review", _one_line(e))
    except OSError as e:
        return _err("review", f"{e.filename or args.input}: {e.strerror or e}")
    print(f"wrote {args.output} ({counts['bytes']} bytes, {counts['columns']} column sends)" + (f"; plan hash {plan_hash}" if plan_hash else ""))
    return EXIT_OK


def _review_json(p: Path, args, calibrated=None):
    """(ReviewInput, plan hash) of a plan file or a Monte Carlo report (told apart by their keys; a report's plan hash
    is the one ``validate`` recorded, "" when none). ``calibrated``: a CalibratedModel whose tubes replace the plan's."""
    from flightsamp.logs.review import ReviewInput, monte_carlo_input, tubes_dict

    d = json.loads(p.read_text())
    if isinstance(d, dict) and "success_rate" in d and "rollouts" in d:
        if calibrated is not None:
            raise ValueError(f"{p}: --ranges recomputes the tubes of a log or a plan, not of a Monte Carlo report "
                             "(validate it with --ranges instead)")
        mission = _mission(args.mission) if args.mission else None
        import sim.report

        return monte_carlo_input(p, d, mission, rollouts=sim.report), str(d.get("plan_hash", ""))
    plan = _load_plan(str(p))
    mission = _mission(args.mission or getattr(plan, "mission_path", None))
    lim = mission.input_limits if mission is not None else None
    tubes, text = _plan_tubes(plan), f"# plan {p.name}\n\nplan hash `{plan.content_hash}`"
    if calibrated is not None:
        tubes = tubes_dict(calibrated.plan_tubes(plan)[0])
        text += f"\n\ntubes: calibrated ranges `{args.ranges}` (the plan's own tubes are not shown)"
    return ReviewInput(desired=plan.desired, tubes=tubes, mission=mission, u_min=None if lim is None else lim.u_min,
                       u_max=None if lim is None else lim.u_max, text=text, name=p.stem), plan.content_hash


# ------------------------------------------------------------------------------------------- replay
def _cmd_replay(args) -> int:
    from flightsamp.bridge.replay import ReplayConfig, ReplayError, load_replay, replay_link, replay_log_metadata
    from flightsamp.logs.mcap_writer import LogWriter

    speed = args.speed   # None: max (A.speed_or_max)
    if speed is None and args.connect:
        return _err("replay", "--speed max needs the embedded vehicle: a vehicle over --connect runs in real time")
    out = Path(args.output) if args.output else Path(args.log).with_name(Path(args.log).stem + "-replay.mcap")
    if not args.output:
        try:
            A.output_file(str(out))
        except argparse.ArgumentTypeError as e:
            return _err("replay", str(e))
    try:
        if out.resolve() == Path(args.log).resolve():
            return _err("replay", f"{out}: the output must differ from the input")
        cfg = ReplayConfig(speed=speed, vision_message=args.vision_message, end_action=args.end)
        streams = load_replay(args.log, setpoints=args.setpoints, mocap=args.mocap, start_s=args.start_offset,
                              end_s=None if args.duration is None else args.start_offset + args.duration)
        if (refused := partial_refusal("replay", args.log, streams.flight, getattr(args, "allow_partial", False))) is not None:
            return refused
        model = None
        if args.plan:
            from flightsamp.bridge.reference import load_flight_plan
            from sim.sitl.plant import VehicleModel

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
        return _err("replay", msg)
    try:
        if link is not None:
            res = replay_link(streams, link, cfg, log=writer, vehicle=vehicle)
        else:
            from sim.sitl.replay import replay_embedded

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
