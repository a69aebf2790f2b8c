"""``flightsamp review INPUT -o OUT.rrd``: a rerun recording of a log, a Genom3 folder, a plan file or a Monte Carlo
report.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli._logs_common import (
    PARTIAL_HELP,
    choose_flight_tubes,
    err,
    flight_mission,
    interrupt_is_no_result,
    load_flight,
    load_plan,
    load_ranges_arg,
    one_line,
    partial_refusal,
    plan_tubes,
)
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_OK

#: one INFO line per input step (read, tubes, conformance): shown on a terminal or with FLIGHTSAMP_PROGRESS=1, not with
#: -q (flightsamp.cli.configure_logging); the recording's sections draw a progress bar (flightsamp.progress)
log = logging.getLogger(__name__)


def add_parser(sub) -> None:
    p = sub.add_parser("review", help="rerun recording (.rrd) of a log, a Genom3 folder, a plan file or a Monte Carlo report")
    p.add_argument("input", metavar="INPUT", type=A.input_path, help="LOG.mcap, a Genom3 flight folder, PLAN.json or a Monte Carlo report .json")
    p.add_argument("-o", "--output", required=True, metavar="OUT.rrd", type=A.output_file)
    p.add_argument("--spawn", action="store_true", help="also open the rerun viewer")
    p.add_argument("--mission", type=A.input_file, help="mission file (default: the log's or plan's)")
    p.add_argument("--delta-p", type=A.delta_p, default=None, help="δp for tubes recomputed when the input has none (default chapter6)")
    p.add_argument("--ranges", metavar="RANGES.json", type=A.input_file,
                   help="show the tubes of the calibrated model that flightsamp calibrate --json wrote, recomputed on the "
                        "log's or plan's desired trajectory (excludes --delta-p, --no-tubes)")
    p.add_argument("--no-tubes", action="store_true", help="do not recompute tubes")
    p.add_argument("--allow-partial", action="store_true", help=PARTIAL_HELP)
    p.set_defaults(func=interrupt_is_no_result(_cmd_review))


def _cmd_review(args) -> int:
    from flightsamp.logs.genom import GenomError
    from flightsamp.logs.mcap_reader import LogError
    from flightsamp.logs.review import ReviewInput, conformance_markdown, write_review

    p = Path(args.input)
    plan_hash = ""  # the plan's content hash (docs/plans.md): of the plan file, or as the flight's log recorded it
    calibrated = None
    if getattr(args, "ranges", None):
        if clash := [o for o, v in (("--delta-p", args.delta_p), ("--no-tubes", args.no_tubes)) if v]:
            return err("review", f"--ranges shows the calibrated model's tubes; drop {', '.join(clash)}")
        if (calibrated := load_ranges_arg("review", args.ranges)) is None:
            return EXIT_BAD_INPUT
    try:
        if p.suffix == ".json" and p.is_file():
            inp, plan_hash = _review_json(p, args, calibrated)
        elif p.is_dir() or p.suffix == ".mcap" or p.is_file():
            log.info("review: reading %s", args.input)
            flight = load_flight(args.input)
            if (refused := partial_refusal("review", args.input, flight, args.allow_partial)) is not None:
                return refused
            mission = flight_mission(args.mission, flight)
            text = f"# {flight.name}"
            if calibrated is not None:
                if flight.desired is None:
                    return err("review", f"{args.input}: --ranges needs a desired trajectory (/plan) in the log")
                log.info("review: tubes of the calibrated model %s on %d desired samples", args.ranges, len(flight.desired))

            def recompute():
                from flightsamp.logs.conformance import flight_tubes, parse_delta_p

                log.info("review: recomputing the tubes on %d desired samples", len(flight.desired))
                return flight_tubes(flight, uncertainty=parse_delta_p(args.delta_p or "chapter6"))

            chosen = choose_flight_tubes(flight, calibrated=calibrated, ranges_path=getattr(args, "ranges", None), log_plan_source="plan",
                                         recompute=recompute if flight.desired is not None and not args.no_tubes else None)
            tubes, source = chosen.tubes, chosen.source
            if tubes is not None and (flight.mocap is not None or flight.state is not None):
                from flightsamp.logs.conformance import tube_conformance

                meas = "mocap" if flight.mocap is not None and len(flight.mocap) else "state"
                log.info("review: %s samples against %s tubes", meas, source)
                text = conformance_markdown(tube_conformance(flight, tubes["q_n"], tubes["r_q"], tubes["time_s"], measured=meas,
                                                             tube_source=source))
            plan_hash = str(flight.metadata.get("plan_hash", ""))
            if plan_hash:
                text += f"\n\nplan hash `{plan_hash}`"
            if flight.integrity is not None and flight.integrity.partial:
                text += f"\n\n**Partial log** (judged with --allow-partial): {flight.integrity.summary()}\n"
            lim = mission.input_limits if mission is not None else None
            inp = ReviewInput(flight=flight, tubes=tubes, mission=mission, u_min=None if lim is None else lim.u_min,
                              u_max=None if lim is None else lim.u_max, text=text, name=flight.name)
        else:
            return err("review", f"{args.input}: no such file or folder")
        from flightsamp import progress

        bars: list = []   # the bar over the recording's sections, drawn once write_review says how many

        def section(done: int, total: int, name: str) -> None:
            if not bars:
                bars.append(progress.bar(total, "review: recording", unit="section"))
            bars[0].set_postfix_str(name, refresh=False)
            bars[0].update_to(done)

        try:
            counts = write_review(inp, args.output, spawn=args.spawn, on_section=section)
        finally:
            for b in bars:
                b.close()
    except (LogError, GenomError, ValueError, KeyError, TypeError) as e:
        return err("review", one_line(e))
    except OSError as e:
        return err("review", f"{e.filename or args.input}: {e.strerror or e}")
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
        mission = flight_mission(args.mission) if args.mission else None
        import flightsamp.sim.report

        return monte_carlo_input(p, d, mission, rollouts=flightsamp.sim.report), str(d.get("plan_hash", ""))
    plan = load_plan(str(p))
    mission = flight_mission(args.mission or getattr(plan, "mission_path", None))
    lim = mission.input_limits if mission is not None else None
    tubes, text = plan_tubes(plan), f"# plan {p.name}\n\nplan hash `{plan.content_hash}`"
    if calibrated is not None:
        tubes = tubes_dict(calibrated.plan_tubes(plan)[0])
        text += f"\n\ntubes: calibrated ranges `{args.ranges}` (the plan's own tubes are not shown)"
    return ReviewInput(desired=plan.desired, tubes=tubes, mission=mission, u_min=None if lim is None else lim.u_min,
                       u_max=None if lim is None else lim.u_max, text=text, name=p.stem), plan.content_hash
