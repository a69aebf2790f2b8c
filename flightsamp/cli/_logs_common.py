"""Helpers shared by the log commands (``log``, ``import-genom``, ``import-ulog``, ``review``, ``conformance``,
``replay``), ``calibrate`` and ``validate``: one-line errors, the partial-log refusal, reading ``--ranges``, a flight, its
mission, a plan's tubes and the choice of the tubes a flight is judged against.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NO_RESULT

#: ``--allow-partial`` of the commands that judge or replay a log (conformance, review, replay, calibrate).
PARTIAL_HELP = ("judge a partial log anyway (damaged chunks skipped, unfinished, or recovered from such a log; default: "
                "refuse it, exit 1, saying what is missing)")


def interrupt_is_no_result(func):
    """``func(args)`` with an interrupt (Ctrl-C) returned as EXIT_NO_RESULT, without a message."""

    @functools.wraps(func)
    def run(args) -> int:
        try:
            return func(args)
        except KeyboardInterrupt:
            return EXIT_NO_RESULT

    return run


def err(cmd: str, msg: str) -> int:
    """Prints ``flightsamp CMD: MSG`` on stderr; returns EXIT_BAD_INPUT."""
    print(f"flightsamp {cmd}: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def one_line(e: Exception) -> str:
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


def load_ranges_arg(cmd: str, path):
    """The calibrated model of ``--ranges PATH`` (:func:`flightsamp.calibration.model.load_ranges`, a
    ``calibrate --json`` result); None after one line ``flightsamp CMD: PATH: why`` on stderr when the file cannot be
    read, is not JSON, or is not a calibrate result of a supported format and version (the caller then returns
    EXIT_BAD_INPUT before writing anything)."""
    from flightsamp.calibration.model import RangesFileError, load_ranges

    try:
        return load_ranges(path)
    except RangesFileError as e:
        err(cmd, str(e))
        return None


def load_flight(path: str):
    """A Flight from an MCAP log or a Genom3 folder."""
    p = Path(path)
    if p.is_dir():
        from flightsamp.logs.genom import read_genom_flight

        return read_genom_flight(p)
    from flightsamp.logs.flight import read_flight

    return read_flight(p)


def flight_mission(path: str | None, flight=None):
    """The mission at ``path``, else the one ``flight``'s log names, else (a Genom3 flight) the one its name suggests;
    None when there is no such file."""
    from flightsamp.worlds import load_mission

    path = path or (flight.metadata.get("mission") if flight is not None else None)
    if flight is not None and not path:
        from flightsamp.logs.genom import guess_mission

        path = guess_mission(flight.name)
    if not path or not Path(path).is_file():
        return None
    return load_mission(path, check_collisions=False)


def plan_tubes(plan) -> dict:
    """A plan's tubes: ``time_s``, ``q_n``, ``r_q``, ``u_n``, ``r_u``."""
    return {"time_s": plan.desired.time_s, "q_n": plan.q_n, "r_q": plan.r_q, "u_n": plan.u_n, "r_u": plan.r_u}


def load_plan(path: str):
    """A plan file (:func:`flightsamp.planning.plan_file.load_plan`)."""
    try:
        from flightsamp.planning.plan_file import load_plan as _load
    except ImportError:
        raise ValueError("plan files need flightsamp.planning.plan_file, which this checkout does not have") from None
    return _load(path)


def flight_plan_tubes(flight) -> dict | None:
    """The tubes of the plan a flight's log carries (``time_s`` of its desired trajectory), None when it has none."""
    pl = flight.plan or {}
    if flight.desired is not None and pl.get("q_n") is not None and pl.get("r_q") is not None:
        out = {"time_s": flight.desired.time_s, "q_n": pl["q_n"], "r_q": pl["r_q"]}
        if pl.get("u_n") is not None:
            out["u_n"], out["r_u"] = pl["u_n"], pl.get("r_u")
        return out
    return None


@dataclass(frozen=True)
class FlightTubes:
    """The tubes a log command judges a flight against (:func:`choose_flight_tubes`).

    ``tubes``: ``time_s``, ``q_n``, ``r_q`` (and ``u_n``, ``r_u`` where known), None when none was chosen; ``kind``:
    ``"calibrated"``, ``"plan file"``, ``"log plan"``, ``"recomputed"`` or ``"none"``; ``source``: the label the
    conformance result records as ``tube_source``; ``result``: the TubeResult of calibrated or recomputed tubes.
    """

    tubes: dict | None
    kind: str
    source: str
    result: object | None = None


def choose_flight_tubes(flight, *, calibrated=None, ranges_path=None, plan_path=None, log_plan: bool = True,
                        recompute: Callable[[], object] | None = None,
                        log_plan_source: str = "the log's plan") -> FlightTubes:
    """The tubes of ``flight``, the first of: the calibrated model's on the flight's desired trajectory (``calibrated``,
    a CalibratedModel read from ``ranges_path``); the plan file's (``plan_path``); the plan the flight's log recorded
    (when ``log_plan``); ``recompute()`` (a TubeResult; when given). ``kind == "none"`` when none applies.

    The calibrated model needs ``flight.desired``; the callers check it, each with its own message.
    """
    from flightsamp.logs.review import tubes_dict

    if calibrated is not None:
        res, _ = calibrated.tubes(flight.desired)
        return FlightTubes(tubes_dict(res), "calibrated", f"calibrated ({ranges_path})", res)
    if plan_path:
        return FlightTubes(plan_tubes(load_plan(plan_path)), "plan file", f"plan {plan_path}")
    if log_plan and (tubes := flight_plan_tubes(flight)) is not None:
        return FlightTubes(tubes, "log plan", log_plan_source)
    if recompute is not None:
        res = recompute()
        return FlightTubes(tubes_dict(res), "recomputed", "recomputed", res)
    return FlightTubes(None, "none", "")
