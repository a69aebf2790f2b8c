"""Progress bars of the long steps (Monte Carlo rollouts, planning iterations, calibration, dataset generation, bench).

One helper for every command: :func:`bar` returns a tqdm bar on ``sys.stderr`` (never stdout, which carries JSON and
summaries) or a :class:`NullBar` that does nothing. Whether bars show:

- ``-q/--quiet`` (:func:`configure` with ``quiet=True``): never;
- the environment variable ``FLIGHTSAMP_PROGRESS=1``: always (also to a pipe or a file, as the tests use it);
  ``FLIGHTSAMP_PROGRESS=0``: never;
- otherwise: only when stderr is a terminal (tqdm's ``disable=None``).

Library code that was not configured by the CLI shows bars only with ``FLIGHTSAMP_PROGRESS=1``. Bars redraw at most
every 0.1 s (tqdm's ``mininterval``) and read no random numbers, so results do not depend on them.
"""

from __future__ import annotations

import os
import sys

ENV = "FLIGHTSAMP_PROGRESS"
MININTERVAL_S = 0.1

_configured: dict = {"quiet": None}
_open: list = []   # the bars drawn now (log lines go above them: :func:`write`)


def configure(quiet: bool) -> None:
    """Called by the CLI after parsing: ``quiet`` (-q) turns every bar off."""
    _configured["quiet"] = bool(quiet)


def reset() -> None:
    """Back to the library default (bars only with ``FLIGHTSAMP_PROGRESS=1``)."""
    _configured["quiet"] = None


def mode() -> bool | None:
    """True: bars forced on; False: off; None: on when stderr is a terminal."""
    if _configured["quiet"]:
        return False
    env = os.environ.get(ENV, "").strip()
    if env == "1":
        return True
    if env == "0" or _configured["quiet"] is None:
        return False
    return None


class NullBar:
    """A bar that shows nothing (same methods as the tqdm bars used here)."""

    n = 0

    def update(self, n: int = 1) -> None:
        pass

    def update_to(self, n: int) -> None:
        pass

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Bar:
    """A tqdm bar with :meth:`update_to` (absolute counts, e.g. a planner's iteration number)."""

    def __init__(self, tq):
        self._tq = tq
        _open.append(self)

    @property
    def n(self) -> int:
        return self._tq.n

    def update(self, n: int = 1) -> None:
        self._tq.update(n)

    def update_to(self, n: int) -> None:
        d = n - self._tq.n
        if d > 0:
            self._tq.update(d)

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self._tq.set_postfix_str(s, refresh=refresh)

    def close(self) -> None:
        if not self._tq.disable:
            self._tq.refresh()   # the final count once (between redraws it may not have been drawn), then cleared
        self._tq.close()
        if self in _open:
            _open.remove(self)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write(line: str) -> None:
    """One line on stderr; above the bars while some are drawn (tqdm.write), so that log lines do not break them."""
    if _open:
        from tqdm import tqdm

        tqdm.write(line, file=sys.stderr)
    else:
        sys.stderr.write(line + "\n")
        sys.stderr.flush()


def enabled() -> bool:
    """Whether :func:`bar` would show a bar now."""
    m = mode()
    if m is None:
        return hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    return m


def bar(total: int | float | None, desc: str, unit: str = "it"):
    """A progress bar on stderr of ``total`` steps (None: a counter), or a :class:`NullBar` when bars are off."""
    if not enabled():
        return NullBar()
    from tqdm import tqdm

    return _Bar(tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, mininterval=MININTERVAL_S, leave=False,
                     dynamic_ncols=True, disable=False))
