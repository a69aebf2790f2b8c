"""The ``flightsamp`` command line (edge module: argument parsing and printing only).

One module per command in this package; each adds its parser and sets ``func``,
the function that runs it; :func:`commands` lists them. Helpers shared by a family of commands live in the private
``_logs_common`` and ``_learning_common``.
Exit codes (:mod:`flightsamp.cli.exit_codes`): 0 ok, 1 no result, 2 bad input (one line on stderr, no traceback).
Every option is typed by a validator of :mod:`flightsamp.cli.args` and checked when the command line is parsed,
before any work. An interrupt (Ctrl-C) is exit 1 with one line; so is an exception no command handles (a bug),
unless ``FLIGHTSAMP_TRACEBACK`` is set. This package is the only part of ``flightsamp`` that imports the simulator
(``sim``).
"""

from __future__ import annotations

import argparse
import functools
import logging
import os
import sys

import flightsamp
from flightsamp.cli import args as A
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NO_RESULT


def _add_verbosity(p, dest_prefix: str = "") -> None:
    """``-q/--quiet`` (warnings and errors only) and ``-v/--verbose`` (debug) logging levels; commands that have their
    own ``-q`` (print nothing but errors) keep it, and it also lowers the logging level."""
    if "-q" not in p._option_string_actions:
        p.add_argument("-q", "--quiet", dest=dest_prefix + "quiet", action="store_true",
                       help="log warnings and errors only (no progress or compile messages)")
    p.add_argument("-v", "--verbose", dest=dest_prefix + "verbose", action="count", default=0, help="log debug messages too")


def _leaf_parsers(p):
    subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield p
    for a in subs:
        for child in dict.fromkeys(a.choices.values()):   # aliases map to the same parser
            yield from _leaf_parsers(child)


class _StderrHandler(logging.StreamHandler):
    """Writes to the current ``sys.stderr`` (replaced by test capture), one ``flightsamp: …`` line per record."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass

    def format(self, record) -> str:
        level = "" if record.levelno == logging.INFO else record.levelname.lower() + ": "
        return f"flightsamp: {level}{record.getMessage()}"

    def emit(self, record) -> None:
        from flightsamp import progress

        try:
            progress.write(self.format(record))   # above a progress bar while one is drawn
        except Exception:
            self.handleError(record)


_HANDLER = _StderrHandler()


def configure_logging(args: argparse.Namespace) -> int:
    """Sets the level of the ``flightsamp`` and ``sim`` loggers from ``-q``/``-v`` (before or after the command):
    INFO (compile messages, a flight's phases, progress) when stderr is a terminal or progress is forced on
    (``FLIGHTSAMP_PROGRESS=1``, :mod:`flightsamp.progress`), else WARNING, so that scripts and pipes read only warnings
    and errors; WARNING with -q, DEBUG with -v. Returns the level."""
    from flightsamp import progress

    quiet = bool(getattr(args, "quiet", False) or getattr(args, "top_quiet", False))
    verbose = int(getattr(args, "verbose", 0) or 0) + int(getattr(args, "top_verbose", 0) or 0)
    progress.configure(quiet)   # progress bars on stderr: off with -q, else when stderr is a terminal (flightsamp.progress)
    interactive = (hasattr(sys.stderr, "isatty") and sys.stderr.isatty()) or progress.mode() is True
    level = logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO if interactive else logging.WARNING
    for name in ("flightsamp",):
        logger = logging.getLogger(name)
        logger.setLevel(level)
        if _HANDLER not in logger.handlers:
            logger.addHandler(_HANDLER)
    return level


def commands() -> tuple:
    """Every command's parser adder (called with the subparsers: adds the command's parser and sets ``func``), in the
    order ``flightsamp --help`` lists them."""
    from flightsamp.cli import (
        bench,
        calibrate,
        conformance,
        dataset,
        demo,
        eval_model,
        fly,
        import_genom,
        import_ulog,
        log,
        mission,
        plan,
        replay,
        review,
        sitl,
        train,
        tubes,
        validate,
    )

    return (functools.partial(demo.add_demo_parser, run_command=_run_command), tubes.add_tubes_parser,
            mission.add_mission_parser, plan.add_plan_parser, log.add_parser, import_genom.add_parser, import_ulog.add_parser,
            review.add_parser, conformance.add_parser, replay.add_parser, validate.add_validate_parser,
            calibrate.add_calibrate_parser, fly.add_parser, sitl.add_parser, dataset.add_parser, train.add_parser,
            eval_model.add_parser, bench.add_bench_parser)


def build_parser() -> argparse.ArgumentParser:
    parser = A.OneLineParser(prog="flightsamp", description="Robust motion planning from closed-loop sensitivity.")
    parser.add_argument("--version", action="version", version=f"flightsamp {flightsamp.__version__}")
    _add_verbosity(parser, "top_")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in commands():
        add(sub)
    for leaf in _leaf_parsers(parser):
        if leaf is not parser:
            _add_verbosity(leaf)
    return parser


def main(argv=None) -> int:
    from flightsamp.learning import TorchMissingError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:   # a usage error (one line, exit 2), --help or --version: the code, also in-process
        return e.code if isinstance(e.code, int) else EXIT_BAD_INPUT
    configure_logging(args)
    clash = A.overwritten_input(args)
    if clash:
        print(f"flightsamp {args.command}: {clash}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        A.make_output_folders(args)
    except OSError as e:
        print(f"flightsamp {args.command}: {e.filename}: cannot create the folder ({e.strerror or e})", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return _dispatch(parser, args)
    except TorchMissingError as e:  # a command (or a .pt model) that needs the flightsamp[learn] extra
        print(f"flightsamp {args.command}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"flightsamp {args.command}: interrupted", file=sys.stderr)
        return EXIT_NO_RESULT
    except Exception as e:   # a bug of ours: one line and exit 1 too (FLIGHTSAMP_TRACEBACK=1: the traceback)
        if os.environ.get("FLIGHTSAMP_TRACEBACK"):
            raise
        text = " ".join(str(e).split())
        print(f"flightsamp {args.command}: internal error: {type(e).__name__}{': ' + text[:300] if text else ''} "
              "(a bug; FLIGHTSAMP_TRACEBACK=1 shows where)", file=sys.stderr)
        return EXIT_NO_RESULT


def _run_command(argv: list[str]) -> int:
    """One command line run in-process (the demo's steps): :func:`main` as this module has it when called."""
    return main(argv)


def _dispatch(parser, args) -> int:
    func = getattr(args, "func", None)
    if func is None:
        print("flightsamp: choose a command (see flightsamp --help)", file=sys.stderr)
        return EXIT_BAD_INPUT
    return func(args)
if __name__ == "__main__":
    raise SystemExit(main())
