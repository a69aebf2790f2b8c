"""The README's demo numbers and picture, from a run of the demo (``make docs``).

    python tools/docs/readme_numbers.py [--out out/docs/demo] [--reuse] [--check-only DIR]

Runs ``flightsamp demo --seed 0`` and the integrator study (the window mission planned with Euler and with RK4
tubes, each plan validated by Monte Carlo; or, with ``--reuse``, reads the outputs already there), measures the
plan, the Monte Carlo reports, the SIL flight log and the step times, then:

- writes ``docs/readme_numbers.json``: every number with its value, the text the README shows and, for the numbers
  that do not depend on the machine, the band a later run must fall in (:data:`BANDS`);
- rewrites every ``<!--n:KEY-->TEXT<!--/n-->`` span of README.md with the number's text;
- copies the validation plot to ``docs/img/window_validation.png``.

``--check-only DIR`` compares the outputs of a demo run in DIR with the bands of ``docs/readme_numbers.json`` and
exits 1 listing what falls outside (the quick-start test runs it on a fresh ``make demo``). Timings are reported
as measured on the machine that ran the script (its CPU count is recorded), never checked.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
NUMBERS = ROOT / "docs" / "readme_numbers.json"
PICTURE = ROOT / "docs" / "img" / "window_validation.png"
SPAN = re.compile(r"<!--n:([a-z0-9_]+)-->(.*?)<!--/n-->", flags=re.S)
SEED = 0

#: Bands a later run of the same code must fall in, as (kind, parameter): ("rel", f) value within ±f of the recorded
#: one (the plan is deterministic on its iteration budget; the optimiser's wall-clock limit and the flight's take-off
#: leg leave a little room), ("min", lo) / ("max", hi) one-sided, ("eq", None) exactly. Timings have none.
BANDS = {
    "plan_duration_s": ("rel", 0.15),
    "plan_max_x_m": ("rel", 0.20),
    "plan_max_radius_cm": ("rel", 0.20),
    "rollouts": ("eq", None),
    "success_pct": ("min", 95.0),
    "inside_pct": ("min", 95.0),
    # first-order tubes at 100 draws: a rollout may graze its tube; validate warns beyond 1.10 (sim/report.py), so does this
    "worst_ratio": ("max", 1.10),
    "flight_s": ("rel", 0.15),
    "fly_worst_tracking": ("max", 1.0),
    # the integrator study: the thesis's Euler tubes are too narrow for the continuous-time closed loop, RK4's are not
    "euler_inside_pct": ("max", 60.0),
    "euler_worst_ratio": ("min", 1.2),
    "rk4_inside_pct": ("min", 95.0),
    "rk4_worst_ratio": ("max", 1.0),
}
#: The demo's console output, saved with its files; numbers read from it are checked only where it was saved.
CONSOLE = "console.txt"
FROM_CONSOLE = {"fly_worst_tracking"}
#: The integrator study (README "Tubes: Euler or Runge-Kutta"): the window plan with seed STUDY_SEED planned with each
#: integrator's tubes, then validated with STUDY_ROLLOUTS rollouts (seed STUDY_VALIDATE_SEED). Not part of the demo.
STUDY_SEED, STUDY_VALIDATE_SEED, STUDY_ROLLOUTS = 1, 2, 100
STUDY = ("euler", "rk4")
NOT_IN_DEMO = FROM_CONSOLE | {f"{i}_{k}" for i in STUDY for k in ("inside_pct", "worst_ratio")}


def _fmt(v: float, digits: int) -> str:
    return f"{v:.{digits}f}"


def measure(out: Path) -> dict:
    """The numbers of a demo run whose outputs are in ``out`` (plan, validation report, flight log, and the demo's
    console output ``console.txt`` where it was saved: step times, the flight's worst tracking)."""
    import numpy as np

    from flightsamp.logs.flight import read_flight

    plan = json.loads((out / "window_plan.json").read_text())
    report = json.loads((out / "validation.json").read_text())
    pos = np.asarray(plan["samples"]["pos_m"], dtype=float)
    n: dict[str, dict] = {}

    def put(key, value, text, unit=""):
        n[key] = {"value": float(value), "text": text, "unit": unit}

    d = float(plan["cost"]["duration_s"])
    put("plan_duration_s", d, _fmt(d, 1), "s")
    put("plan_max_x_m", pos[:, 0].max(), _fmt(pos[:, 0].max(), 2), "m")
    r = 100 * max(plan["cost"]["max_position_radius_m"])
    put("plan_max_radius_cm", r, _fmt(r, 1), "cm")
    put("rollouts", report["rollouts"], str(report["rollouts"]))
    put("success_pct", 100 * report["success_rate"], _fmt(100 * report["success_rate"], 0), "%")
    put("inside_pct", 100 * report["tube_coverage"], _fmt(100 * report["tube_coverage"], 0), "%")
    put("worst_ratio", report["worst_tube_ratio"], _fmt(report["worst_tube_ratio"], 2))
    log = out / "flight.mcap"
    if log.exists():
        t0, t1 = read_flight(log).time_span_s
        put("flight_s", t1 - t0, _fmt(t1 - t0, 0), "s")
    console = out / CONSOLE
    if console.exists():
        text = console.read_text()
        for m in re.finditer(r"^  (plan|validate|fly|review)\b.*?exit \d+\s+([0-9.]+) s", text, flags=re.M):
            put(f"{m.group(1)}_step_s", float(m.group(2)), _fmt(float(m.group(2)), 0), "s")
        if m := re.search(r"flightsamp demo finished in ([0-9.]+) s", text):
            put("demo_s", float(m.group(1)), _fmt(float(m.group(1)), 0), "s")
        if m := re.search(r"worst tracking ([0-9.]+) of allowed", text):
            put("fly_worst_tracking", float(m.group(1)), m.group(1))
    return n


def _cli(*argv: str) -> None:
    cmd = [sys.executable, "-m", "flightsamp.cli", *argv]
    print("$ " + " ".join(cmd), flush=True)
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stdout[-2000:] + p.stderr[-2000:])
        raise SystemExit(f"readme_numbers: {' '.join(argv[:2])} failed (exit {p.returncode})")


def run_integrator_study(out: Path) -> None:
    """Plans the window mission with Euler and with RK4 tubes and validates both plans (files under ``out``)."""
    mission = str(ROOT / "missions" / "window.toml")
    for integrator in STUDY:
        plan = out / f"plan_{integrator}.json"
        _cli("plan", mission, "--planner", "sarrt", "--seed", str(STUDY_SEED), "--max-iterations", "20000", "--time-limit", "60",
             "--integrator", integrator, "-q", "-o", str(plan))
        _cli("validate", str(plan), "--rollouts", str(STUDY_ROLLOUTS), "--seed", str(STUDY_VALIDATE_SEED), "--executor", "process",
             "-q", "--json", str(out / f"validation_{integrator}.json"))


def measure_integrator_study(out: Path) -> dict:
    n = {}
    for integrator in STUDY:
        path = out / f"validation_{integrator}.json"
        if path.exists():
            r = json.loads(path.read_text())
            n[f"{integrator}_inside_pct"] = {"value": 100 * r["tube_coverage"], "text": _fmt(100 * r["tube_coverage"], 0), "unit": "%"}
            n[f"{integrator}_worst_ratio"] = {"value": r["worst_tube_ratio"], "text": _fmt(r["worst_tube_ratio"], 2), "unit": ""}
    return n


def run_demo(out: Path) -> None:
    """Runs ``flightsamp demo`` into ``out`` and saves its console output there (``console.txt``)."""
    cmd = [sys.executable, "-m", "flightsamp.cli", "demo", "--seed", str(SEED), "--out", str(out)]
    print("$ " + " ".join(cmd), flush=True)
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    sys.stdout.write(p.stdout[-4000:])
    if p.returncode != 0:
        sys.stderr.write(p.stderr[-4000:])
        raise SystemExit(f"readme_numbers: the demo failed (exit {p.returncode})")
    (out / CONSOLE).write_text(p.stdout)


def in_band(kind: str, par, ref: float, v: float) -> bool:
    """Whether ``v`` lies in the band (kind, par) around the recorded ``ref`` (see :data:`BANDS`)."""
    if kind == "rel":
        return abs(v - ref) <= par * abs(ref)
    if kind == "min":
        return v >= par
    if kind == "max":
        return v <= par
    if kind == "eq":
        return v == ref
    raise ValueError(f"unknown band kind {kind!r}")


def check(numbers: dict, measured: dict) -> list[str]:
    """What in ``measured`` falls outside the bands recorded with ``numbers`` (empty: all inside)."""
    problems = []
    for key, rec in numbers.items():
        band = rec.get("band")
        if band is None:
            continue
        if key not in measured:
            if key not in NOT_IN_DEMO:
                problems.append(f"{key}: not measured")
            continue
        kind, par = band
        ref, v = rec["value"], measured[key]["value"]
        if not in_band(kind, par, ref, v):
            problems.append(f"{key}: {v:g} outside its band ({kind} {par if par is not None else ''}, recorded {ref:g})")
    return problems


def rewrite_readme(text: str, numbers: dict) -> str:
    """README text with every ``<!--n:KEY-->…<!--/n-->`` span showing the number's text (KeyError: unknown key)."""
    return SPAN.sub(lambda m: f"<!--n:{m.group(1)}-->{numbers[m.group(1)]['text']}<!--/n-->", text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "docs" / "demo", help="demo output folder")
    ap.add_argument("--reuse", action="store_true", help="measure the outputs already in --out instead of running the demo")
    ap.add_argument("--study-out", type=Path, default=ROOT / "out" / "docs" / "integrators", help="integrator study output folder")
    ap.add_argument("--check-only", type=Path, metavar="DIR", help="check a demo's outputs in DIR against the recorded bands")
    args = ap.parse_args(argv)
    if args.check_only:
        recorded = json.loads(NUMBERS.read_text())["numbers"]
        measured = measure(args.check_only)
        problems = check(recorded, measured)
        for p in problems:
            print(f"readme_numbers: {p}", file=sys.stderr)
        return 1 if problems else 0
    if not args.reuse:
        run_demo(args.out)
        args.study_out.mkdir(parents=True, exist_ok=True)
        run_integrator_study(args.study_out)
    numbers = measure(args.out)
    numbers.update(measure_integrator_study(args.study_out))
    for key, band in BANDS.items():
        if key in numbers:
            numbers[key]["band"] = list(band)
    NUMBERS.write_text(json.dumps({
        "generated_by": "python tools/docs/readme_numbers.py (make docs)",
        "demo": f"flightsamp demo --seed {SEED}",
        "cpus": os.cpu_count(),
        "numbers": numbers,
    }, indent=2, sort_keys=True) + "\n")
    README.write_text(rewrite_readme(README.read_text(), numbers))
    PICTURE.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(args.out / "validation.png", PICTURE)
    print(f"wrote {NUMBERS.relative_to(ROOT)}, README.md spans, {PICTURE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
