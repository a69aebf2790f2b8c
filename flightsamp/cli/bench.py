"""``flightsamp bench [all|NAME…] [--quick] [-o REPORT.md]``: run the benchmarks, one markdown report.

Each benchmark is a script ``tools/bench/NAME.py`` that prints a table and writes JSON (``--json``). This
command runs the chosen ones in subprocesses (``--quick`` where the script has it), collects their JSON and
writes one markdown report: every metric with its target, and the thesis's value beside ours where the
thesis measured the same thing.

The scripts are part of the source tree, not of the installed package: ``flightsamp bench`` runs from a source
checkout (a clone, installed with ``pip install -e .`` or ``make``); from a wheel install it exits 2 and says so.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flightsamp.bundled import source_root
from flightsamp.cli import args as A

SOURCE_ROOT = source_root()
BENCH_DIR = SOURCE_ROOT / "tools" / "bench"


def in_source_checkout() -> bool:
    """Whether this flightsamp runs from a source tree that has the benchmark scripts (not from a wheel install,
    whose parent folder is site-packages)."""
    return (SOURCE_ROOT / "pyproject.toml").is_file() and BENCH_DIR.is_dir()

#: metric → (target as text, thesis value as text, source in the thesis)
REFERENCE = {
    "quadrotor_100_single_ms": ("≤ 0.03", "26.2 (JiTCODE Euler)", "Table 5.2"),
    "quadrotor_100_batched_ms_per_traj": ("≤ 0.015", "", ""),
    "solve_ivp_100_ms": ("", "123.7 (dopri5)", "Table 5.2"),
    "speedup_vs_solve_ivp": ("≥ 1000", "", ""),
    "quadrotor_100_accurate_single_ms": ("≤ 0.15", "", ""),
    "kinospline_4axis_us": ("≤ 30", "", ""),
    "kinospline_over_ruckig": ("≤ 10", "", ""),
    "dubins_us": ("≤ 10", "", ""),
    "robust_check_20_samples_ms": ("≤ 0.2", "", ""),
    "rollouts_1000x15s_wall_s": ("≤ 15", "", ""),
    "window_robust_over_vanilla": ("≤ 1.5", "11 (SARRT), 3.1 (DeepSARRT)", "Table 6.2"),
    "window_robust_star_over_vanilla": ("≤ 1.3", "1.9", "Table 6.1"),
    "decoupled_suboptimality": ("≤ 0.03", "", ""),
    "mcap_msgs_per_s": ("≥ 200 000", "", ""),
    "loo_coverage_min": ("≥ 0.95", "", ""),
    "mean_radius_over_rms_dev": ("≤ 1.5", "", ""),
    "gru_test_mae_rq_m": ("≤ 1.1e-3", "1.1e-3", "Table 5.2"),
    "gru_100_cpu_ms": ("≤ 0.5", "2.1", "Table 5.3"),
    "position_100hz_p99_period_error_ms": ("≤ 1", "", ""),
    "attitude_250hz_p99_period_error_ms": ("≤ 1", "", ""),
    "mocap_to_vision_p99_latency_ms": ("≤ 1", "", ""),
    "ring_radius_reduction": ("≥ 0.30", "", ""),
    "ring_success_optimized": ("≥ 0.9", "0.9 (9/10 real flights)", "§6.3.2"),
    "ring_success_unoptimized": ("≤ 0.4", "0.3 (3/10 real flights)", "§6.3.2"),
    "gru_100_batched_ms_per_traj": ("≤ 0.05", "", ""),
    "dataset_8000_s": ("≤ 60", "", ""),
    "compile_s": ("≤ 30", "", ""),
}


def available() -> list[str]:
    if not in_source_checkout():
        return []
    return sorted(p.stem for p in BENCH_DIR.glob("*.py") if not p.stem.startswith("_"))


def add_bench_parser(subparsers):
    p = subparsers.add_parser("bench", help="run the benchmarks and write one markdown report",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("names", nargs="*", default=["all"], metavar="NAME", help=f"all, or some of: {', '.join(available())}")
    p.add_argument("--quick", action="store_true", help="the scripts' quick modes")
    p.add_argument("-o", "--output", type=A.output_file, default="out/bench/REPORT.md", help="markdown report")
    p.add_argument("--timeout", type=A.positive_float, default=900.0, help="per benchmark, s")
    p.set_defaults(func=run_bench)
    return p


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (dict, list)):
        text = json.dumps(v)
        return text if len(text) <= 60 else text[:57] + "…"
    return str(v)


def run_bench(args) -> int:
    if not in_source_checkout():
        print(f"flightsamp bench: the benchmarks are scripts of a source checkout (tools/bench/), which the installed package "
              f"{SOURCE_ROOT / 'flightsamp'} does not have; run it from a clone installed with pip install -e .", file=sys.stderr)
        return 2
    names = available() if args.names == ["all"] else args.names
    unknown = [n for n in names if n not in available()]
    if unknown:
        print(f"flightsamp bench: unknown benchmark(s) {unknown}; available: {available()}", file=sys.stderr)
        return 2
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    sections, failed = [], []
    from flightsamp.progress import bar

    with bar(len(names), "bench", unit="benchmark") as pb:
        for name in names:
            pb.set_postfix_str(name)
            script = BENCH_DIR / f"{name}.py"
            with tempfile.TemporaryDirectory() as tmp:
                js = Path(tmp) / f"{name}.json"
                cmd = [sys.executable, str(script), "--json", str(js)]
                if args.quick and "--quick" in script.read_text():
                    cmd.append("--quick")
                print(f"== {name}: {' '.join(cmd[1:])}", flush=True)
                t0 = time.perf_counter()
                try:
                    r = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
                    rc, err = r.returncode, r.stderr.strip().splitlines()[-1:] if r.returncode else []
                except subprocess.TimeoutExpired:
                    rc, err = -1, [f"timed out after {args.timeout:.0f} s"]
                wall = time.perf_counter() - t0
                data = json.loads(js.read_text()) if js.exists() else {}
            pb.update(1)
            if rc != 0 or not data:
                failed.append(name)
                sections.append(f"## {name}\n\nfailed (exit {rc}, {wall:.0f} s): {' '.join(err)}\n")
                continue
            rows = ["| metric | ours | target | thesis |", "|---|---|---|---|"]
            for k, v in data.items():
                tgt, thesis, src = REFERENCE.get(k, ("", "", ""))
                rows.append(f"| `{k}` | {_fmt(v)} | {tgt} | {thesis}{f' ({src})' if src else ''} |")
            sections.append(f"## {name}\n\n`python tools/bench/{name}.py{' --quick' if '--quick' in cmd else ''}` — {wall:.0f} s\n\n"
                            + "\n".join(rows) + "\n")
    header = (f"# flightsamp benchmarks\n\n{time.strftime('%Y-%m-%d %H:%M')} · Python {sys.version.split()[0]} · "
              f"{'quick modes' if args.quick else 'full runs'}\n\n")
    out.write_text(header + "\n".join(sections))
    print(f"report written to {out}" + (f"; failed: {failed}" if failed else ""))
    return 1 if failed else 0
