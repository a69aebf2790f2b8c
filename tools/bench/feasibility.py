"""Benchmark of the robust and plain feasibility checks (thesis appendix A) in the window world.

    python tools/bench/feasibility.py --json OUT.json [--segments 1000] [--seed 0]

Workload: ``--segments`` random 1 s local trajectories of 20 samples (dt = 0.05 s, the thesis's planning
step) as a planner extending a tree would produce them: the segment starts at a collision-free hover-able
state sampled uniformly in the planner bounds, moves with a random constant acceleration (≤ 1.5 m/s², the
kinospline limit) from a random velocity (≤ 1.5 m/s), yaw uniform, attitude the one that produces the
acceleration (R_d of the Lee controller). Tubes grow linearly from 1 cm to a per-segment maximum drawn in
[3, 10] cm, the size of the real window flights' tracking errors (camp-flights README §7.2: 3.7-5.6 cm
maximum). Nominal inputs are hover ± noise, well inside [0, u_max].

Reported (JSON, times in ms, the mean per segment of ``FeasibilityChecker.check``):
``robust_check_20_samples_ms`` (inputs + bounds + tube collision), ``plain_check_20_samples_ms`` (no tubes),
plus the fraction of infeasible segments and narrow-phase counts.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from flightsamp.control.lee import desired_rotation  # noqa: E402
from flightsamp.layout import QUADROTOR_STATE  # noqa: E402
from flightsamp.worlds import load_mission  # noqa: E402
from flightsamp.worlds.feasibility import FeasibilityChecker  # noqa: E402
from flightsamp.worlds.geometry import matrix_to_quat  # noqa: E402

N_SAMPLES = 20
DT_S = 0.05


def random_segment(rng: np.random.Generator, mission, checker: FeasibilityChecker):
    """One segment: states (20, 13), tubes (20, 3), inputs (20, 4), input tubes (20, 4)."""
    lo, hi = mission.world.bounds_min_m, mission.world.bounds_max_m
    while True:  # a free start state, as a tree node is
        p0 = rng.uniform(lo + [0.0, 0.0, 0.3], hi - [0.0, 0.0, 0.3])
        yaw = rng.uniform(-math.pi, math.pi)
        q0 = np.zeros((1, QUADROTOR_STATE.size))
        q0[0, :3] = p0
        q0[0, 6:10] = matrix_to_quat(desired_rotation(np.zeros(3), yaw))
        if checker.check_states(q0).feasible:
            break
    v0 = rng.normal(size=3)
    v0 *= rng.uniform(0.0, 1.5) / max(np.linalg.norm(v0), 1e-9)
    a = rng.normal(size=3)
    a *= rng.uniform(0.0, 1.5) / max(np.linalg.norm(a), 1e-9)
    t = DT_S * np.arange(1, N_SAMPLES + 1)
    q = np.zeros((N_SAMPLES, QUADROTOR_STATE.size))
    q[:, QUADROTOR_STATE["pos"]] = p0 + np.outer(t, v0) + 0.5 * np.outer(t**2, a)
    q[:, QUADROTOR_STATE["vel"]] = v0 + np.outer(t, a)
    q[:, QUADROTOR_STATE["quat"]] = matrix_to_quat(desired_rotation(a, yaw, mission.params.g))
    r_max = rng.uniform(0.03, 0.10)
    r_q = np.repeat(np.linspace(0.01, r_max, N_SAMPLES)[:, None], 3, axis=1)
    u_hover = mission.params.m * mission.params.g / (4 * mission.params.k_f)
    u = u_hover + rng.normal(scale=300.0, size=(N_SAMPLES, 4))
    r_u = np.repeat(np.linspace(20.0, 400.0, N_SAMPLES)[:, None], 4, axis=1)
    return q, r_q, u, r_u


def run(n_segments: int, seed: int) -> dict:
    mission = load_mission(ROOT / "missions" / "window.toml")
    rng = np.random.default_rng(seed)
    with FeasibilityChecker.from_mission(mission) as fc:
        segments = [random_segment(rng, mission, fc) for _ in range(n_segments)]
        for q, r_q, u, r_u in segments[:50]:  # warm-up
            fc.check(q, r_q, u, r_u)
            fc.check_plain(q, u)
        robust_s, plain_s = [], []
        infeasible_robust = infeasible_plain = narrow = 0
        reasons: dict[str, int] = {}
        for q, r_q, u, r_u in segments:
            t0 = time.perf_counter()
            res = fc.check(q, r_q, u, r_u)
            t1 = time.perf_counter()
            plain = fc.check_plain(q, u)
            t2 = time.perf_counter()
            robust_s.append(t1 - t0)
            plain_s.append(t2 - t1)
            infeasible_robust += not res.feasible
            reasons[res.status.name] = reasons.get(res.status.name, 0) + 1
            infeasible_plain += not plain.feasible
            narrow += res.n_narrow
    robust_ms, plain_ms = 1e3 * np.array(robust_s), 1e3 * np.array(plain_s)
    return {
        "robust_check_20_samples_ms": float(robust_ms.mean()),
        "plain_check_20_samples_ms": float(plain_ms.mean()),
        "robust_check_20_samples_ms_p50": float(np.median(robust_ms)),
        "robust_check_20_samples_ms_p99": float(np.percentile(robust_ms, 99)),
        "plain_check_20_samples_ms_p50": float(np.median(plain_ms)),
        "robust_infeasible_fraction": infeasible_robust / n_segments,
        "plain_infeasible_fraction": infeasible_plain / n_segments,
        "robust_outcomes": dict(sorted(reasons.items())),
        "robust_narrow_phase_triples_per_segment": narrow / n_segments,
        "segments": n_segments,
        "samples_per_segment": N_SAMPLES,
        "seed": seed,
        "world": "missions/window.toml",
        "python": platform.python_version(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--segments", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    out = run(args.segments, args.seed)
    text = json.dumps(out, indent=2)
    if args.json:
        args.json.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
