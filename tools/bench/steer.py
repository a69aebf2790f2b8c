"""Benchmark of the steering methods: kinosplines (4 axes) against ruckig, and Dubins curves.

    python tools/bench/steer.py --json OUT.json [--cases 300] [--repeat 5]

Numbers (µs of process CPU time per call, median over the cases of the best of ``repeat`` runs of
10 calls):

* ``kinospline_4axis_us`` — ``steer`` + truncation to 1 s + sampling at 0.05 s (21 desired states);
* ``ruckig_4axis_us`` — ruckig's jerk-limited ``calculate`` on the same boundary states (same v/a/j
  bounds) + 21 ``at_time`` samples of its first second, in the same run;
* ``kinospline_over_ruckig`` — the ratio of the two;
* ``kinospline_4axis_solve_us`` / ``ruckig_4axis_solve_us`` — the same without sampling;
* ``kinospline_4axis_zero_jerk_us`` — as ``kinospline_4axis_us`` with the tree-extension cut
  ``truncated(1.0, zero_jerk=True)`` (zero jerk at the new end; absent on older versions);
* ``kinospline_sample_us`` — ``Kinospline.sample`` alone on the 1 s zero-jerk cut of each case's kinospline (those
  lasting 1 s or more) at dt = 1/65 s (66 desired states, as an edge sampled at the integrator's step); beside it, in the same run,
  ``ruckig_sample_us`` — 66 ``at_time`` samples of ruckig's trajectory of the same case over its first second, and
  ``numpy_cumsum_us`` — ``np.cumsum`` of a (66, 19) float64 array (the size of the sampled output: a plain numpy
  operation as the machine's speed unit; timed once per 20 of those cases); ``kinospline_sample_over_numpy`` — the ratio of the first and the last;
* ``dubins_us`` — shortest of the six words + truncation to 1 m + sampling at 0.05 s;
* ``sync_over_bruteforce_max`` — the synchronised duration of ``steer`` over the smallest common
  duration found by a brute-force scan (``tests/steering/kino_reference.py``: every axis tested on
  a grid of relative step 2.5e-4 from the largest optimal axis duration T_lo, with a dense scan of the
  nested family's cruise velocity and of the reduced snap bound), maximum over the bench's cases and
  ``--sync-cases`` extra seeded cases whose axes move at both ends (goal = start state, or the
  velocity reversed, over a short displacement: where durations are blocked). A case whose
  duration is T_lo is at the lower bound, ratio 1, and is not scanned;
* ``sync_blocked_cases`` — the number of cases above T_lo (both sets), ``kinospline_blocked_solve_us``
  — the median ``steer`` time over them.

Boundary states: positions uniform in a 4 m box, velocities and accelerations uniform within half
their bounds (yaw within half of its own), a mix of local-planner queries; seeded (``--seed``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np  # noqa: E402

_NUMPY_REF_EVERY = 20  # numpy_cumsum_us: timed before every this many sampled cases

def _time(fn, repeat: int, inner: int = 10) -> float:
    """Best over ``repeat`` runs of the process CPU time of ``inner`` calls, µs per call.

    CPU time (``time.process_time``), not wall time: the machine is shared, and a descheduled
    process would otherwise be charged for other processes' work.
    """
    best = np.inf
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(inner):
            fn()
        best = min(best, (time.process_time() - t0) / inner)
    return best * 1e6


def _cases(rng, n, lims):
    from flightsamp.steering import _kinospline as kk

    out = []
    while len(out) < n:
        s = np.zeros((4, 3))
        g = np.zeros((4, 3))
        for i in range(4):
            v, a = lims[i, 0], lims[i, 1]
            s[i] = [rng.uniform(-2, 2), rng.uniform(-v, v) / 2, rng.uniform(-a, a) / 2]
            g[i] = [rng.uniform(-2, 2), rng.uniform(-v, v) / 2, rng.uniform(-a, a) / 2]
        if all(kk.check_boundary(s[i, 1], s[i, 2], g[i, 1], g[i, 2], lims[i]) == kk.OK for i in range(4)):
            out.append((s, g))
    return out


def _moving_cases(rng, n, lims):
    """Cases whose axes often move at both ends: per axis, the goal is the start state moved by a short
    displacement (0.04·v_max·N(0, 1)), or that with the velocity reversed, or an independent state."""
    from flightsamp.steering import _kinospline as kk

    out = []
    while len(out) < n:
        s = np.zeros((4, 3))
        g = np.zeros((4, 3))
        for i in range(4):
            v, a = lims[i, 0], lims[i, 1]
            s[i] = [rng.uniform(-2, 2), rng.uniform(-v, v) / 2, rng.uniform(-a, a) / 2]
            kind = rng.integers(4)
            if kind == 0:
                g[i] = [s[i, 0] + 0.04 * v * rng.standard_normal(), s[i, 1], s[i, 2]]
            elif kind == 1:
                g[i] = [s[i, 0] + 0.04 * v * rng.standard_normal(), -s[i, 1], s[i, 2]]
            else:
                g[i] = [rng.uniform(-2, 2), rng.uniform(-v, v) / 2, rng.uniform(-a, a) / 2]
        if all(kk.check_boundary(s[i, 1], s[i, 2], g[i, 1], g[i, 2], lims[i]) == kk.OK for i in range(4)):
            out.append((s, g))
    return out


def _sync_check(cases, lims, repeat):
    """(ratios of the synchronised duration to the brute-force one, steer times in µs) of the blocked cases."""
    ref = str(Path(__file__).resolve().parents[2] / "tests" / "steering")
    if ref not in sys.path:
        sys.path.append(ref)
    from kino_reference import brute_force_common_duration

    from flightsamp.steering import kinospline

    ratios, times = [], []
    for s, g in cases:
        k = kinospline.steer(s, g, lims)
        t_lo = float(k.optimal_durations.max())
        if k.duration <= t_lo * (1.0 + 1e-12):
            continue
        t_bf = brute_force_common_duration(s, g, lims, 1.02 * k.duration)
        ratios.append(k.duration / t_bf if t_bf is not None else 1.0)
        times.append(_time(lambda s=s, g=g: kinospline.steer(s, g, lims), repeat, inner=3))
    return ratios, times


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--cases", type=int, default=300)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sync-cases", type=int, default=100, help="extra seeded cases moving at both ends")
    args = ap.parse_args(argv)

    import ruckig

    from flightsamp.steering import dubins, kinospline

    lims = kinospline.DEFAULT_LIMITS
    rng = np.random.default_rng(args.seed)
    cases = _cases(rng, args.cases, lims)
    t_grid = 0.05 * np.arange(21)

    # warm-up (numba compilation or cache load)
    t0 = time.perf_counter()
    kinospline.steer(*cases[0], lims).truncated(1.0).sample(0.05)
    dubins.shortest_path([0, 0, 0], [1, 1, 1], 0.5).truncated(1.0).sample(0.05)
    warmup_s = time.perf_counter() - t0

    otg = ruckig.Ruckig(4)
    inp = ruckig.InputParameter(4)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = list(lims[:, 0]), list(lims[:, 1]), list(lims[:, 2])
    traj = ruckig.Trajectory(4)

    def ruckig_solve(s, g):
        inp.current_position, inp.current_velocity, inp.current_acceleration = list(s[:, 0]), list(s[:, 1]), list(s[:, 2])
        inp.target_position, inp.target_velocity, inp.target_acceleration = list(g[:, 0]), list(g[:, 1]), list(g[:, 2])
        otg.calculate(inp, traj)

    def ruckig_full(s, g):
        ruckig_solve(s, g)
        end = traj.duration
        np.array([traj.at_time(min(t, end)) for t in t_grid])

    import inspect

    zero_jerk = "zero_jerk" in inspect.signature(kinospline.Kinospline.truncated).parameters
    ks, ks_solve, ks_zj, rk, rk_solve, ratio_t = [], [], [], [], [], []
    for s, g in cases:
        ks.append(_time(lambda s=s, g=g: kinospline.steer(s, g, lims).truncated(1.0).sample(0.05), args.repeat))
        if zero_jerk:
            ks_zj.append(_time(lambda s=s, g=g: kinospline.steer(s, g, lims).truncated(1.0, zero_jerk=True).sample(0.05), args.repeat))
        ks_solve.append(_time(lambda s=s, g=g: kinospline.steer(s, g, lims), args.repeat))
        rk.append(_time(lambda s=s, g=g: ruckig_full(s, g), args.repeat))
        rk_solve.append(_time(lambda s=s, g=g: ruckig_solve(s, g), args.repeat))
        ruckig_solve(s, g)
        ratio_t.append(kinospline.steer(s, g, lims).duration / traj.duration)

    n_sample = 66
    dt_sample = 1.0 / (n_sample - 1)
    t_sample = dt_sample * np.arange(n_sample)
    out_like = np.ones((n_sample, 19))
    ks_sample, rk_sample, np_ref = [], [], []
    for s, g in cases:
        edge = kinospline.steer(s, g, lims).truncated(1.0, zero_jerk=True)
        if edge.duration < 1.0:  # a kinospline shorter than 1 s (fewer than 66 samples)
            continue
        if len(ks_sample) % _NUMPY_REF_EVERY == 0:  # the same array each time: a few timings spread over the run
            np_ref.append(_time(lambda: np.cumsum(out_like, axis=0), args.repeat))
        ks_sample.append(_time(lambda edge=edge: edge.sample(dt_sample), args.repeat))
        ruckig_solve(s, g)
        end = traj.duration
        rk_sample.append(_time(lambda end=end: [traj.at_time(min(t, end)) for t in t_sample], args.repeat))

    dub = []
    for _ in range(args.cases):
        a = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi)])
        b = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-np.pi, np.pi)])
        dub.append(_time(lambda a=a, b=b: dubins.shortest_path(a, b, 0.5).truncated(1.0).sample(0.05), args.repeat))

    sync_ratios, sync_times = _sync_check(cases + _moving_cases(np.random.default_rng(args.seed + 1), args.sync_cases, lims), lims, args.repeat)

    res = {
        "kinospline_4axis_us": float(np.median(ks)),
        "ruckig_4axis_us": float(np.median(rk)),
        "kinospline_over_ruckig": float(np.median(ks) / np.median(rk)),
        "kinospline_4axis_solve_us": float(np.median(ks_solve)),
        **({"kinospline_4axis_zero_jerk_us": float(np.median(ks_zj))} if zero_jerk else {}),
        "ruckig_4axis_solve_us": float(np.median(rk_solve)),
        "kinospline_sample_us": float(np.median(ks_sample)),
        "ruckig_sample_us": float(np.median(rk_sample)),
        "numpy_cumsum_us": float(np.median(np_ref)),
        "kinospline_sample_over_numpy": float(np.median(ks_sample) / np.median(np_ref)),
        "dubins_us": float(np.median(dub)),
        "kinospline_4axis_p90_us": float(np.percentile(ks, 90)),
        "duration_over_ruckig_median": float(np.median(ratio_t)),
        "sync_over_bruteforce_max": float(max(sync_ratios, default=1.0)),
        "sync_blocked_cases": len(sync_ratios),
        "kinospline_blocked_solve_us": float(np.median(sync_times)) if sync_times else float("nan"),
        "warmup_s": warmup_s,
        "cases": len(cases),
        "python": platform.python_version(),
        "machine": platform.processor() or platform.machine(),
    }
    targets = {"kinospline_4axis_us": "<= 30", "kinospline_over_ruckig": "<= 2", "dubins_us": "<= 10", "sync_over_bruteforce_max": "<= 1.001"}
    print(f"{'metric':32s} {'value':>12s}  target")
    for k, v in res.items():
        val = f"{v:12.3f}" if isinstance(v, float) else f"{v!s:>12s}"
        print(f"{k:32s} {val}  {targets.get(k, '')}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
