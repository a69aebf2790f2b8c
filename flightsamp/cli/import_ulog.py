"""``flightsamp import-ulog FLIGHT.ulg -o FLIGHT.mcap``: a PX4 flight log (ULog) as an MCAP log of the layout (ENU/FLU).
"""

from __future__ import annotations

from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli._logs_common import err, interrupt_is_no_result, one_line
from flightsamp.cli.exit_codes import EXIT_OK


def add_parser(sub) -> None:
    p = sub.add_parser("import-ulog", help="convert a PX4 flight log (ULog .ulg) into an MCAP log of the layout (ENU/FLU)")
    p.add_argument("file", metavar="FLIGHT.ulg", type=A.input_file)
    p.add_argument("-o", "--output", required=True, metavar="FLIGHT.mcap", type=A.output_file)
    p.add_argument("--plan", metavar="PLAN.json", type=A.input_file,
                   help="the plan flown: written as /plan, its start (found in the logged setpoints) the log's time origin")
    p.add_argument("--plan-start", metavar="S", type=A.nonnegative_float,
                   help="with --plan: the autopilot's boot time of the plan's first sample, s (default: where the logged "
                        "trajectory_setpoint follows the plan best)")
    p.add_argument("--json", metavar="OUT.json", type=A.output_file, help="write the import summary as JSON")

    p.set_defaults(func=interrupt_is_no_result(_cmd_import_ulog))


def _cmd_import_ulog(args) -> int:
    from flightsamp.logs.ulog import UlogError, import_ulog, summary_json

    if args.plan_start is not None and not args.plan:
        return err("import-ulog", "--plan-start places a plan: give --plan PLAN.json with it")
    try:
        res = import_ulog(args.file, args.output, plan_path=args.plan, plan_start_s=args.plan_start)
    except UlogError as e:
        return err("import-ulog", one_line(e))
    except OSError as e:
        return err("import-ulog", f"{e.filename or args.output}: {e.strerror or e}")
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
