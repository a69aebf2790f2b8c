"""Helpers shared by the learned-tube commands (``dataset``, ``train``, ``eval-model``).

Only ``train`` (and reading a ``.pt`` checkpoint) needs torch, the ``flightsamp[learn]`` extra; without it they exit
2 with a one-line error naming the extra. Exit codes: 0 ok, 1 no result, 2 bad input or missing extra.
"""

from __future__ import annotations

import functools
import sys

from flightsamp.cli.exit_codes import EXIT_BAD_INPUT


def bad_input_is_one_line(func):
    """``func(args)`` with a ValueError, a missing or unreadable file or a missing torch printed as one line
    (``flightsamp COMMAND: message``) on stderr and returned as EXIT_BAD_INPUT."""

    @functools.wraps(func)
    def run(args) -> int:
        from flightsamp.learning.weights import TorchMissingError

        try:
            return func(args)
        except (ValueError, FileNotFoundError, OSError, TorchMissingError) as e:
            print(f"flightsamp {args.command}: {e}", file=sys.stderr)
            return EXIT_BAD_INPUT

    return run
