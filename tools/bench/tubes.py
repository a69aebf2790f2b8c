"""Benchmark of the exact sensitivity engine (issue: core engine).

Prints a table and writes JSON with, measured in the same run:

- ``quadrotor_{100,200,300}_single_ms``: ``ClosedLoop.tubes`` on 100/200/300 desired samples (Chapter 6:
  6 parameters, Euler, dt = 0.05 s), from given S₀ as a planner calls it, Python API included;
  ``quadrotor_100_kernel_ms``: the compiled kernel alone on the same input.
- ``quadrotor_100_batched_ms_per_traj``: ``tubes_batch_arrays`` on B = 512 stacked trajectories of 100 samples,
  per trajectory, reusing its output arrays (``out=``) as a planner's loop does; ``..._list_ms_per_traj``: the
  list API ``tubes_batch`` (stacking and fresh output memory included).
- ``quadrotor_100_box_single_ms``, ``quadrotor_100_box_batched_ms_per_traj``: the same two over the δp box
  (``[uncertainty] set = "box"``: r_i = Σ_j |Π_ij| δp_j instead of eq. 3.8).
- ``solve_ivp_100_ms``: scipy ``solve_ivp`` RK45 (rtol 1e-6) on the same augmented ODE (state + Π, the
  compiled right-hand side), and ``speedup_vs_solve_ivp`` = solve_ivp / single.
- ``quadrotor_100_accurate_single_ms``: the cheapest Runge–Kutta scheme and sub-step count whose position
  tubes are within 1 % of the converged continuous-time tubes (RK4, 64 sub-steps), ``accurate_scheme``, and
  ``euler_vs_converged_tube_error``: relative max difference of the thesis's one-Euler-step tubes.
- ``diffdrive_100_single_ms``.

Timings are the median of repeated runs (these machines are noisy); compile time is excluded (kernels are
warmed first and cached on disk).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from flightsamp.examples import diff_drive_slalom, quadrotor_figure_eight  # noqa: E402
from flightsamp.systems.diff_drive import diff_drive_dfl  # noqa: E402
from flightsamp.systems.quadrotor import quadrotor_lee  # noqa: E402
from tools.bench._report import write_json  # noqa: E402

TARGETS = {
    "quadrotor_100_single_ms": ("<=", 0.03),
    "quadrotor_100_batched_ms_per_traj": ("<=", 0.015),
    "quadrotor_100_accurate_single_ms": ("<=", 0.15),
    "speedup_vs_solve_ivp": (">=", 1000.0),
}


CLOCK = time.perf_counter


def median_time_ms(fn, repeat: int, number: int) -> float:
    """Median over ``repeat`` runs of the mean time of ``number`` calls, ms (``--clock``: wall or process CPU)."""
    fn()
    samples = []
    for _ in range(repeat):
        t0 = CLOCK()
        for _ in range(number):
            fn()
        samples.append((CLOCK() - t0) / number * 1e3)
    return statistics.median(samples)


def solve_ivp_ms(cl, traj, repeat: int) -> float:
    from scipy.integrate import solve_ivp

    f, y0 = cl.augmented_ode(traj)
    run = lambda: solve_ivp(f, (0, traj.duration_s + traj.dt_s), y0, method="RK45", rtol=1e-6, t_eval=traj.time_s)
    return median_time_ms(run, repeat, 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall: elapsed time (default); cpu: this process's CPU time (summed over threads), for a loaded machine")
    args = ap.parse_args(argv)
    global CLOCK
    CLOCK = time.perf_counter if args.clock == "wall" else time.process_time
    rep, num = (3, 50) if args.quick else (9, 400)
    out: dict[str, float] = {}
    from flightsamp.sensitivity.kernels import backend

    out["backend"] = backend()
    out["clock"] = args.clock

    cl = quadrotor_lee(integrator="euler")  # the thesis's scheme; the accurate ones below
    for n in (100, 200, 300):
        traj = quadrotor_figure_eight(n)
        ic = cl.initial_conditions(traj)
        out[f"quadrotor_{n}_single_ms"] = median_time_ms(lambda t=traj, i=ic: cl.tubes(t, i), rep, num)
    traj = quadrotor_figure_eight(100)
    ic = cl.initial_conditions(traj)
    k = cl.kernels()
    pv, (w, box) = cl.parameter_vector(), cl.radius_weights()
    s0, S0 = ic.stacked()
    bufs = [np.empty((100, 13)), np.empty((100, 4)), np.empty((100, 13)), np.empty((100, 4)), np.empty((1, 13, 6)), np.empty((1, 4, 6))]
    sf, Sf = np.empty(13), np.empty((13, 6))
    out["quadrotor_100_kernel_ms"] = median_time_ms(lambda: k.euler(pv, traj.samples, 0.05, s0, S0, w, box, *bufs, False, sf, Sf), rep, num)

    B = 512
    trajs = [quadrotor_figure_eight(100, t0_s=0.01 * b) for b in range(B)]
    ics = [cl.initial_conditions(t) for t in trajs]
    out["quadrotor_100_batched_list_ms_per_traj"] = median_time_ms(lambda: cl.tubes_batch(trajs, ics), rep, 2 if args.quick else 5) / B
    qd_b = np.stack([t.samples for t in trajs])
    s0_b = np.stack([ic.state for ic in ics])
    S0_b = np.stack([ic.Pi for ic in ics])
    work = cl.tubes_batch_arrays(qd_b, s0_b, S0_b, 0.05)
    out["quadrotor_100_batched_ms_per_traj"] = median_time_ms(
        lambda: cl.tubes_batch_arrays(qd_b, s0_b, S0_b, 0.05, out=work), rep, 2 if args.quick else 5
    ) / B
    # the same over the δp box (r_i = Σ_j |Π_ij| δp_j): the same kernels, another radius
    cl_box = quadrotor_lee(uncertainty=cl.uncertainty.with_set("box"), integrator="euler")
    out["quadrotor_100_box_single_ms"] = median_time_ms(lambda: cl_box.tubes(traj, ic), rep, num)
    work_box = cl_box.tubes_batch_arrays(qd_b, s0_b, S0_b, 0.05)
    out["quadrotor_100_box_batched_ms_per_traj"] = median_time_ms(
        lambda: cl_box.tubes_batch_arrays(qd_b, s0_b, S0_b, 0.05, out=work_box), rep, 2 if args.quick else 5
    ) / B

    out["solve_ivp_100_ms"] = solve_ivp_ms(cl, traj, 2 if args.quick else 5)
    out["speedup_vs_solve_ivp"] = out["solve_ivp_100_ms"] / out["quadrotor_100_single_ms"]

    converged = quadrotor_lee(integrator="rk4", substeps=64).tubes(traj).r_q[:, :3]
    rel = lambda r: float(np.max(np.abs(r[:, :3] - converged)) / np.max(converged))
    out["euler_vs_converged_tube_error"] = rel(cl.tubes(traj).r_q)
    # the cheapest scheme (fewest right-hand-side evaluations per sample) within 1 % of the converged tubes
    candidates = [("rk2", 1), ("rk3", 1), ("rk4", 1), ("rk2", 2), ("rk3", 2), ("rk4", 2), ("rk4", 4)]
    for scheme, n_sub in candidates:
        acc = quadrotor_lee(integrator=scheme, substeps=n_sub)
        err = rel(acc.tubes(traj).r_q)
        if err <= 0.01:
            break
    out["accurate_scheme"] = f"{scheme} x{n_sub}"
    out["accurate_vs_converged_tube_error"] = err
    out["quadrotor_100_accurate_single_ms"] = median_time_ms(lambda: acc.tubes(traj, ic), rep, num)
    rk4 = quadrotor_lee(integrator="rk4", substeps=1)
    out["quadrotor_100_rk4_single_ms"] = median_time_ms(lambda: rk4.tubes(traj, ic), rep, num)

    dd = diff_drive_dfl(integrator="euler")
    dtraj = diff_drive_slalom(100)
    dic = dd.initial_conditions(dtraj)
    out["diffdrive_100_single_ms"] = median_time_ms(lambda: dd.tubes(dtraj, dic), rep, num)

    print(f"{'metric':40s} {'value':>12s}  target")
    for key, val in out.items():
        if isinstance(val, str):
            print(f"{key:40s} {val:>12s}")
            continue
        tgt = TARGETS.get(key)
        mark = ""
        if tgt:
            ok = val <= tgt[1] if tgt[0] == "<=" else val >= tgt[1]
            mark = f"{tgt[0]} {tgt[1]:g} {'ok' if ok else 'MISSED'}"
        print(f"{key:40s} {val:12.5g}  {mark}")
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
