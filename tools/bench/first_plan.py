"""Benchmark of the first-run compilation before the first plan, in a fresh copy of the source tree.

    python tools/bench/first_plan.py [--json OUT.json] [--max-iterations 400] [--top 12]

The tracked files of this checkout (and the untracked ones git does not ignore) are copied into a temporary folder:
no numba ``__pycache__`` (``*.nbi``/``*.nbc``) next to the package, a fresh ``FLIGHTSAMP_CACHE_DIR`` for the
generated kernels, ``NUMBA_CACHE_DIR`` unset (numba's default layout, ``__pycache__`` next to each module, as a
fresh install has it). In subprocesses started in that tree it then times:

* ``reference_compile_s`` — numba compiling a fixed reference function (:data:`REFERENCE`, no cache), the
  machine's speed baseline measured in the same run: the median of three runs (before, between and after the
  plans; a shared machine's load changes during the bench);
* ``cold_s`` — the first ``flightsamp plan missions/window.toml`` with the demo's planner and integrator (sarrt,
  RK4 tubes) on an iteration budget, every kernel compiled;
* ``warm_s`` — the same command again (numba's and the kernel cache's files from the first run on disk);
* ``compile_s`` = ``cold_s`` − ``warm_s``, and ``compile_over_reference`` = ``compile_s`` / ``reference_compile_s``
  (machine-independent);
* ``announced`` — the "compiling … (first run only, ≈ N s)" lines of the cold run (the plans run with ``-v``);
* ``items`` — what compiled in the cold run, the ``top`` longest first: numba's own compile events
  (``numba.core.event``, ``numba:compile``, self time: a callee compiled inside its caller is charged to the
  callee), the C compiler's runs (``gcc``) and the cache loads of the warm run are not counted;
* ``cold_numba_compile_s`` / ``cold_c_compile_s`` — the totals of those events.

The issue's target (issue 20) is ``compile_s`` ≤ 30 s on the 2-core machine class.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "cli"))

from source_tree import copy_tracked_files  # noqa: E402

#: The reference function whose cold numba compile time is the machine's speed unit.
REFERENCE = '''
import time
t0 = time.perf_counter()
import numba
import numpy as np
t_import = time.perf_counter() - t0


@numba.njit(fastmath={"contract"}, error_model="numpy")
def reference(x, y, n):
    acc = 0.0
    for k in range(n):
        for i in range(x.shape[0]):
            acc += np.sin(x[i]) * np.sqrt(abs(y[i])) + x[i] * y[i] / (1.0 + k)
    out = np.empty(3)
    out[0] = acc
    out[1] = x.sum()
    out[2] = np.linalg.norm(y)
    return out


t0 = time.perf_counter()
reference(np.ones(4), np.ones(4), 2)
print(time.perf_counter() - t0)
'''

#: Runs the CLI with numba's compile events and the C compiler's runs recorded; writes them to argv[1] as JSON.
PROBE = '''
import json
import subprocess
import sys
import time

from numba.core import event

events = []  # (kind, name, self seconds)
_stack = []  # [name, start, child seconds]


class _Listener(event.Listener):
    def on_start(self, ev):
        _stack.append([ev.data["dispatcher"].py_func.__qualname__, ev.data["dispatcher"].py_func.__module__,
                       time.perf_counter(), 0.0])

    def on_end(self, ev):
        name, module, t0, child = _stack.pop()
        dt = time.perf_counter() - t0
        if _stack:
            _stack[-1][3] += dt
        events.append(("numba", module.split(".")[-1] + "." + name, dt - child))


event.register("numba:compile", _Listener())
_run = subprocess.run


def _timed_run(cmd, *a, **kw):
    t0 = time.perf_counter()
    r = _run(cmd, *a, **kw)
    if isinstance(cmd, (list, tuple)) and cmd and str(cmd[0]).endswith(("gcc", "cc", "clang")):
        src = next((str(c) for c in cmd if str(c).endswith(".c")), "?")
        events.append(("c", "gcc " + src.rsplit("/", 1)[-1][:40], time.perf_counter() - t0))
    return r


subprocess.run = _timed_run
out = sys.argv[1]
sys.argv = ["flightsamp"] + sys.argv[2:]
from flightsamp.cli import main

try:
    rc = main(sys.argv[1:])
finally:
    with open(out, "w") as f:
        json.dump(events, f)
raise SystemExit(rc)
'''


def _fresh_env(tree: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "FLIGHTSAMP_"))}
    env["FLIGHTSAMP_CACHE_DIR"] = str(tree / ".kernel-cache")
    env["PYTHONDONTWRITEBYTECODE"] = "1"  # the CPython bytecode cache is not what this measures; keep runs alike
    env["PYTHONPATH"] = str(tree)
    return env


def _timed(cmd: list[str], cwd: Path, env: dict) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    return time.perf_counter() - t0, r


def _reference(tree: Path, env: dict) -> float:
    """Seconds numba takes to compile :data:`REFERENCE` in a new process."""
    _, r = _timed([sys.executable, "-c", REFERENCE], tree, env)
    return float(r.stdout.strip().splitlines()[-1])


def _plan(tree: Path, env: dict, plan_args: list[str], out_name: str) -> tuple[float, list, str]:
    events = tree / f"{out_name}.events.json"
    dt, r = _timed([sys.executable, "-c", PROBE, str(events), "-v", "plan", *plan_args, "-o", str(tree / f"{out_name}.json")],
                   tree, env)
    if r.returncode != 0:
        raise SystemExit(f"first_plan: `flightsamp plan` exited {r.returncode}: {r.stderr.strip()[-400:]}")
    return dt, json.loads(events.read_text()), r.stderr


def _aggregate(events: list) -> list[dict]:
    by: dict[tuple[str, str], list[float]] = {}
    for kind, name, dt in events:
        by.setdefault((kind, name), []).append(dt)
    rows = [{"kind": k, "name": n, "count": len(v), "seconds": sum(v)} for (k, n), v in by.items()]
    return sorted(rows, key=lambda r: -r["seconds"])


def measure(max_iterations: int, top: int, plan_args: list[str] | None = None) -> dict:
    """Run the cold and warm plans in a fresh copy of the tree; the result record (see the module docstring)."""
    plan_args = plan_args or ["missions/window.toml", "--planner", "sarrt", "--integrator", "rk4", "--seed", "0",
                              "--max-iterations", str(max_iterations)]
    with tempfile.TemporaryDirectory(prefix="first_plan_") as tmp:
        tree = Path(tmp) / "tree"
        copy_tracked_files(ROOT, tree)
        env = _fresh_env(tree)
        refs = [_reference(tree, env)]
        cold_s, cold_events, cold_err = _plan(tree, env, plan_args, "cold")
        refs.append(_reference(tree, env))
        warm_s, warm_events, _ = _plan(tree, env, plan_args, "warm")
        refs.append(_reference(tree, env))
        reference_compile_s = sorted(refs)[1]
        same = (tree / "cold.json").read_bytes() == (tree / "warm.json").read_bytes()
    items = _aggregate(cold_events)
    compile_s = cold_s - warm_s
    announced = [line for line in cold_err.splitlines() if "compiling" in line]
    return {
        "machine": platform.node(), "cpus": os.cpu_count(), "python": platform.python_version(),
        "plan_args": plan_args,
        "reference_compile_s": reference_compile_s, "reference_compile_runs_s": refs,
        "cold_s": cold_s, "warm_s": warm_s, "compile_s": compile_s,
        "compile_over_reference": compile_s / reference_compile_s,
        "cold_numba_compile_s": sum(dt for k, _, dt in cold_events if k == "numba"),
        "cold_c_compile_s": sum(dt for k, _, dt in cold_events if k == "c"),
        "cold_numba_functions": sum(1 for k, _, _ in cold_events if k == "numba"),
        "warm_numba_compile_s": sum(dt for k, _, dt in warm_events if k == "numba"),
        "warm_numba_functions": sum(1 for k, _, _ in warm_events if k == "numba"),
        "plans_identical": same,
        "announced": announced,
        "items": items[:top],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the record here")
    ap.add_argument("--max-iterations", type=int, default=400, help="planner iteration budget of the timed plans")
    ap.add_argument("--top", type=int, default=12, help="compile items listed")
    args = ap.parse_args(argv)
    res = measure(args.max_iterations, args.top)
    print(f"{'quantity':34s} {'value':>10s}")
    for key in ("reference_compile_s", "cold_s", "warm_s", "compile_s", "compile_over_reference", "cold_numba_compile_s",
                "cold_c_compile_s", "cold_numba_functions", "warm_numba_compile_s", "warm_numba_functions"):
        v = res[key]
        print(f"{key:34s} {v:10.2f}" if isinstance(v, float) else f"{key:34s} {v:10d}")
    print(f"{'plans_identical':34s} {str(res['plans_identical']):>10s}")
    for line in res["announced"]:
        print(f"announced: {line}")
    print(f"\n{'kind':6s} {'compiled':58s} {'n':>3s} {'self s':>8s}")
    for it in res["items"]:
        print(f"{it['kind']:6s} {it['name'][:58]:58s} {it['count']:3d} {it['seconds']:8.2f}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
