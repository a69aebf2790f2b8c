"""``python -m flightsamp.sim.sitl`` = ``flightsamp sitl`` (the SIL vehicle as its own process); the same options, validators and
exit codes (a bad option: one line on stderr, exit 2; an unexpected exception: one line, exit 1, unless
``FLIGHTSAMP_TRACEBACK`` is set)."""

import os
import sys

from flightsamp.cli import sitl
from flightsamp.cli.args import OneLineParser

p = OneLineParser(prog="python -m flightsamp.sim.sitl")
sub = p.add_subparsers(dest="command")
sitl.add_parser(sub)
sub.choices["sitl"].prog = "python -m flightsamp.sim.sitl"   # its errors read "python -m flightsamp.sim.sitl: argument --port: …"
args = p.parse_args(["sitl", *sys.argv[1:]])
try:
    rc = args.func(args)
except Exception as e:   # a bug of ours: one line (the bridge reads this process's output), exit 1
    if os.environ.get("FLIGHTSAMP_TRACEBACK"):
        raise
    print(f"python -m flightsamp.sim.sitl: internal error: {type(e).__name__}: {' '.join(str(e).split())[:300]}", file=sys.stderr)
    rc = 1
raise SystemExit(rc)
