"""``flightsamp conformance LOG``: the share of a flight's measured samples inside the tubes of its desired trajectory.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli._logs_common import (
    PARTIAL_HELP,
    choose_flight_tubes,
    err,
    interrupt_is_no_result,
    load_flight,
    load_ranges_arg,
    one_line,
    partial_refusal,
)
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NO_RESULT, EXIT_OK

#: one INFO line per step (read the log, tubes, conformance, plot): shown on a terminal or with FLIGHTSAMP_PROGRESS=1,
#: not with -q (flightsamp.cli.configure_logging)
log = logging.getLogger(__name__)


def add_parser(sub) -> None:
    p = sub.add_parser("conformance", help="share of a flight's measured samples inside the tubes of its desired trajectory")
    p.add_argument("log", metavar="LOG.mcap", type=A.input_path, help="MCAP log (or a Genom3 flight folder)")
    p.add_argument("--plan", metavar="PLAN.json", type=A.input_file, help="take the tubes from a plan file")
    p.add_argument("--delta-p", type=A.delta_p,
                   help="recompute the tubes with this δp: chapter6 | chapter4-low | chapter4-high | m=7%%,x_cx=0.03,...")
    p.add_argument("--gains", type=A.lee_gains_json,
                   help="recompute the tubes with these Lee gains, JSON {\"k_x\": [..], \"k_v\": [..], \"k_R\": [..], \"k_omega\": [..]} "
                        "(default: thesis)")
    p.add_argument("--ranges", metavar="RANGES.json", type=A.input_file,
                   help="recompute the tubes with the calibrated model that flightsamp calibrate --json wrote (its ranges, "
                        "settled start, reference delay, gains, integrator and step; excludes --plan, --delta-p, --gains)")
    p.add_argument("--integrator", choices=("euler", "rk2", "rk3", "rk4"), default=None,
                   help="tube integrator, one step per sample (default: rk4; euler: the thesis's)")
    p.add_argument("--start", choices=("desired", "measured"), default=None,
                   help="tubes start on the desired first sample (thesis, default) or on the measured state")
    p.add_argument("--measured", choices=("mocap", "state"), default="mocap")
    p.add_argument("--radius-floor", type=A.nonnegative_float, default=1e-3, help="m; smaller radii are left out of the worst ratio")
    p.add_argument("--json", metavar="OUT.json", type=A.output_file, help="write the result as JSON")
    p.add_argument("--plot", metavar="OUT.png", type=A.plot_file, help="plot deviation against tube radius per axis")
    p.add_argument("--allow-partial", action="store_true", help=PARTIAL_HELP)
    p.set_defaults(func=interrupt_is_no_result(_cmd_conformance))


def _cmd_conformance(args) -> int:
    from flightsamp.logs.conformance import flight_tubes, parse_delta_p, tube_conformance
    from flightsamp.logs.genom import GenomError
    from flightsamp.logs.mcap_reader import LogError

    if args.plan and (args.delta_p or args.gains):
        return err("conformance", "--plan takes the plan's tubes; --delta-p and --gains recompute them: give one or the other")
    if args.ranges and (clash := [o for o, v in (("--plan", args.plan), ("--delta-p", args.delta_p), ("--gains", args.gains),
                                                  ("--integrator", args.integrator), ("--start", args.start)) if v]):
        return err("conformance", f"--ranges takes the calibrated model's tubes (its ranges, gains, integrator and settled "
                                   f"start); drop {', '.join(clash)}")
    from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR

    integrator, start = args.integrator or DEFAULT_INTEGRATOR, args.start or "desired"
    calibrated = None
    if args.ranges and (calibrated := load_ranges_arg("conformance", args.ranges)) is None:
        return EXIT_BAD_INPUT
    try:
        log.info("conformance: reading %s", args.log)
        flight = load_flight(args.log)
        if (refused := partial_refusal("conformance", args.log, flight, args.allow_partial)) is not None:
            return refused
        if flight.desired is None:
            print(f"flightsamp conformance: {args.log}: the log has no desired trajectory (/plan)", file=sys.stderr)
            return EXIT_NO_RESULT
        settings = {"measured": args.measured, "radius_floor_m": args.radius_floor}
        if calibrated is not None:
            log.info("conformance: tubes of the calibrated model %s on %d desired samples", args.ranges, len(flight.desired))
        unc = parse_delta_p(args.delta_p or "chapter6")
        gains = args.gains   # LeeGains or None (A.lee_gains_json)

        def recompute():
            log.info("conformance: recomputing the tubes (%s, start %s) on %d desired samples", integrator, start, len(flight.desired))
            return flight_tubes(flight, uncertainty=unc, gains=gains, integrator=integrator, start=start)

        chosen = choose_flight_tubes(flight, calibrated=calibrated, ranges_path=args.ranges, plan_path=args.plan,
                                     log_plan=not args.delta_p and args.gains is None, recompute=recompute)
        tubes, source = chosen.tubes, chosen.source
        if chosen.kind == "calibrated":
            settings["calibrated"] = calibrated.describe()
            if flight.mocap is not None and len(flight.mocap):
                from flightsamp.calibration.flights import tube_sample_coverage

                # calibrate's own measure (mocap interpolated at the tube samples), beside the per-mocap-sample one below
                settings["calibrated"]["share_inside_all_at_tube_samples"] = tube_sample_coverage(flight, chosen.result)
        elif chosen.kind == "recomputed":
            settings.update({"delta_p": dict(zip(unc.names, unc.delta.tolist())), "integrator": integrator, "start": start,
                             "gains": None if gains is None else {k: list(getattr(gains, k)) for k in gains.NAMES}})
        log.info("conformance: %s samples against %s tubes", args.measured, source)
        c = tube_conformance(flight, tubes["q_n"], tubes["r_q"], tubes["time_s"], measured=args.measured, radius_floor_m=args.radius_floor,
                             tube_source=source, settings=settings)
    except (LogError, GenomError, ValueError, KeyError, TypeError) as e:
        return err("conformance", one_line(e))
    except OSError as e:
        return err("conformance", f"{e.filename or args.log}: {e.strerror or e}")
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
        log.info("conformance: plotting %s", args.plot)
        conformance_plot(c, args.plot)
    return EXIT_OK
