"""``flightsamp import-genom DIR -o FLIGHT.mcap``: a Genom3 flight folder (the thesis's real flights) as an MCAP log.
"""

from __future__ import annotations

from flightsamp.cli import args as A
from flightsamp.cli._logs_common import err, interrupt_is_no_result
from flightsamp.cli.exit_codes import EXIT_OK


def add_parser(sub) -> None:
    p = sub.add_parser("import-genom", help="convert a Genom3 flight folder (the thesis's real flights) into an MCAP log")
    p.add_argument("folder", metavar="DIR", type=A.input_dir)
    p.add_argument("-o", "--output", required=True, metavar="FLIGHT.mcap", type=A.output_file)
    p.add_argument("--mission", type=A.input_file, help="mission file for the scene (default: guessed from the folder name)")
    p.set_defaults(func=interrupt_is_no_result(_cmd_import))


def _cmd_import(args) -> int:
    from flightsamp.logs.genom import GenomError, import_genom
    from flightsamp.worlds import MissionError

    try:
        res = import_genom(args.folder, args.output, mission=args.mission)
    except (GenomError, MissionError) as e:
        return err("import-genom", str(e).splitlines()[0])
    except OSError as e:
        return err("import-genom", f"{e.filename or args.output}: {e.strerror or e}")
    n = sum(res["messages"].values())
    print(f"{res['flight']}: {n} messages, reference {res['desired_duration_s']:.3f} s from {res['desired_source']}, "
          f"span {res['time_span_s'][0]:.3f} .. {res['time_span_s'][1]:.3f} s -> {res['output']}")
    for topic, k in res["messages"].items():
        print(f"  {topic:<14} {k:>7}")
    bad = {k: v for k, v in res.get("invalid_samples", {}).items() if v}
    if bad:
        print("  invalid samples dropped (drop-outs, non-finite): " + ", ".join(f"{k} {v}" for k, v in bad.items()))
    return EXIT_OK
