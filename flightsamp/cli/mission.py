"""``flightsamp mission check FILE``: validate mission files.

Exit codes: 0 every file is valid, 2 a file is invalid (one line on stderr: *file: key: problem*).
Never a traceback.
"""

from __future__ import annotations

import argparse
import sys

from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_OK


def add_mission_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``mission`` command (with its ``check`` sub-command) to an argparse subparsers object."""
    p = subparsers.add_parser("mission", help="mission files", description="Work with mission files (missions/*.toml).")
    sub = p.add_subparsers(dest="mission_command", metavar="{check}")
    sub.required = True
    c = sub.add_parser("check", help="validate mission files", description="Validate mission files; exit 2 on the first bad one.")
    c.add_argument("files", nargs="+", metavar="FILE", help="mission file(s) (.toml)")
    c.add_argument("--no-collisions", action="store_true", help="skip the pybullet collision checks of start/goal/rings")
    c.add_argument("-q", "--quiet", action="store_true", help="print nothing for valid files")
    p.set_defaults(func=run_mission)
    return p


def run_mission(args, *, out=None, err=None) -> int:
    """Run the ``mission`` command parsed by :func:`add_mission_parser`; returns the exit code."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    if getattr(args, "mission_command", None) != "check":
        print(f"flightsamp mission: unknown sub-command {getattr(args, 'mission_command', None)!r}", file=err)
        return EXIT_BAD_INPUT
    from flightsamp.worlds.mission import MissionError, load_mission

    status = EXIT_OK
    for f in args.files:
        try:
            m = load_mission(f, check_collisions=not args.no_collisions)
        except MissionError as e:
            print(str(e), file=err)
            status = EXIT_BAD_INPUT
            continue
        except Exception as e:  # a bug of ours must still not print a traceback
            print(f"{f}: (internal): {type(e).__name__}: {' '.join(str(e).split())}", file=err)
            status = EXIT_BAD_INPUT
            continue
        if not args.quiet:
            n_obs = len(m.obstacles_with_rings())
            summary = f"{m.name}, {m.system}, {n_obs} obstacles, {len(m.rings)} rings, {len(m.list_d)} desired states"
            print(f"{f}: ok ({summary})", file=out)
    return status
