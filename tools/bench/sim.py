"""Benchmark of the SIL simulator and its Monte Carlo (issue 8), JSON out.

    python tools/bench/sim.py --json OUT.json [--quick] [--dask]

Keys (every number measured in this run):
- ``rollouts_1000x15s_wall_s``: run_monte_carlo of 1000 rollouts (chapter-6 draws) of a 15 s plan (the
  built-in figure of eight, 300 samples, in missions/free_space.toml) at 500 Hz RK4 with the controller at
  500 Hz: simulation, success, tube coverage, report; in-process executor (numba threads on every core).
  ``--quick``: 100 rollouts, key ``rollouts_100x15s_wall_s``. No hold at the end (``hold_s`` 0): the figure of
  eight ends moving, so ``figure_eight_success_rate`` counts goal misses (≈ 10 cm); it is not a validation.
- ``rollouts_sim_only_wall_s``: the simulator kernel alone for the same rollouts.
- ``*_cpu_s``: the process CPU time of the same runs (every numba thread; in-process executor), which the
  machine's other load does not inflate: on 2 cores the wall time is at best about half of it.
- ``window_rollouts_wall_s``: the window plan (4 s + 1 s hold) with pybullet collision checks.
- ``single_rollout_realtime_factor``: simulated seconds per wall second, one rollout (median of 5).
- ``rotorpy_realtime_factor``: rotorpy 3.0 ``Multirotor`` + ``SE3Control`` flying a 15 s circle at the
  same 500 Hz step (and ``rotorpy_100hz_realtime_factor`` at its usual 100 Hz), in this run.
- ``diff_drive_rollouts_1000_wall_s``: run_monte_carlo of 1000 rollouts (r, d ± 3 %, ellipsoid) of the robust
  21.8 s Dubins plan through missions/diff_drive_corridor.toml (tests/sim/sim_plans.py) at 500 Hz RK4, DFL at
  500 Hz, with pybullet collision checks, in-process; ``--quick``: 100 rollouts, ``diff_drive_rollouts_100_wall_s``.
  With ``diff_drive_plan_duration_s``, ``diff_drive_success_rate``, ``diff_drive_tube_coverage``,
  ``diff_drive_rollouts_sim_only_wall_s`` (the kernel alone) and ``diff_drive_single_rollout_realtime_factor``.
- ``--dask``: also ``rollouts_dask_wall_s`` on a LocalCluster of one worker per core (its start included).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
# this file is named sim.py: keep its folder off the path so that ``import sim`` finds the package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "sim")]
from tools.bench._report import write_json  # noqa: E402


def _figure_eight_problem():
    from sim_plans import MISSIONS, problem_for

    from flightsamp.examples import quadrotor_figure_eight
    from flightsamp.worlds import load_mission

    m = load_mission(MISSIONS / "free_space.toml", check_collisions=False)
    return problem_for(m, quadrotor_figure_eight(300))


def _rotorpy_factor(rate_hz: float, duration_s: float = 15.0) -> float:
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.hummingbird_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    traj = ThreeDCircularTraj(center=np.array([0.0, 0.0, 1.5]), radius=np.array([1.0, 1.0, 0.0]), freq=np.array([0.2, 0.2, 0.0]))
    flat0 = traj.update(0.0)
    state = {"x": np.array(flat0["x"], dtype=float), "v": np.array(flat0["x_dot"], dtype=float), "q": np.array([0.0, 0.0, 0.0, 1.0]),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, 1788.53)}
    vehicle = Multirotor(quad_params, initial_state=state)
    ctrl = SE3Control(quad_params)
    h = 1.0 / rate_hz
    n = int(round(duration_s * rate_hz))
    t0 = time.perf_counter()
    for i in range(n):
        t = i * h
        cmd = ctrl.update(t, state, traj.update(t))
        state = vehicle.step(state, cmd, h)
    wall = time.perf_counter() - t0
    assert np.all(np.isfinite(state["x"])) and np.linalg.norm(state["x"] - traj.update(n * h)["x"]) < 0.5, "rotorpy run diverged"
    return duration_s / wall


def _diff_drive(n: int) -> dict:
    from flightsamp.sim.draws import draw_parameters
    from flightsamp.sim.monte_carlo import default_sim_config, run_monte_carlo
    from sim_plans import diff_drive_problem

    out: dict = {}
    pb = diff_drive_problem()
    out["diff_drive_plan_duration_s"] = len(pb.desired) * pb.desired.dt_s
    run_monte_carlo(pb, 8, seed=0)  # compile / load the kernels, build the pybullet world
    c0 = time.process_time()
    rep = run_monte_carlo(pb, n, seed=0)
    out[f"diff_drive_rollouts_{n}_cpu_s"] = time.process_time() - c0
    out[f"diff_drive_rollouts_{n}_wall_s"] = rep["wall_s"]
    out["diff_drive_success_rate"] = rep["success_rate"]
    out["diff_drive_tube_coverage"] = rep["tube_coverage"]
    out["diff_drive_worst_tube_ratio"] = rep["worst_tube_ratio"]
    sim = pb.simulator(default_sim_config("diff_drive"))
    bodies = sim.bodies_from_draws(pb.uncertainty.names, draw_parameters(pb.uncertainty, np.random.default_rng(0), n))
    sim.run(pb.desired, bodies[:2])
    t0 = time.perf_counter()
    sim.run(pb.desired, bodies)
    out["diff_drive_rollouts_sim_only_wall_s"] = time.perf_counter() - t0
    walls = []
    for _ in range(5):
        t0 = time.perf_counter()
        sim.run(pb.desired, bodies[:1])
        walls.append(time.perf_counter() - t0)
    out["diff_drive_single_rollout_realtime_factor"] = out["diff_drive_plan_duration_s"] / statistics.median(walls)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", required=True)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--dask", action="store_true")
    args = ap.parse_args(argv)

    from flightsamp.sim.monte_carlo import MonteCarloConfig, run_monte_carlo
    from flightsamp.sim.simulator import SimConfig
    from sim_plans import window_problem

    n = 100 if args.quick else 1000
    out: dict = {"cpu_count": os.cpu_count(), "rollouts": n, "rate_hz": 500.0, "controller_rate_hz": 500.0}
    pb = _figure_eight_problem()
    cfg = MonteCarloConfig(sim=SimConfig(hold_s=0.0))
    out["plan_duration_s"] = len(pb.desired) * pb.desired.dt_s
    run_monte_carlo(pb, 8, seed=0, config=cfg)  # compile / load the kernels
    c0 = time.process_time()
    rep = run_monte_carlo(pb, n, seed=0, config=cfg)
    out[f"rollouts_{n}x15s_cpu_s"] = time.process_time() - c0
    out[f"rollouts_{n}x15s_wall_s"] = rep["wall_s"]
    out["figure_eight_success_rate"] = rep["success_rate"]
    out["figure_eight_tube_coverage"] = rep["tube_coverage"]

    sim = pb.simulator(cfg.sim)
    from flightsamp.sim.draws import draw_parameters

    bodies = sim.bodies_from_draws(pb.uncertainty.names, draw_parameters(pb.uncertainty, np.random.default_rng(0), n))
    sim.run(pb.desired, bodies[:2])
    sim.run(pb.desired, bodies[:1])
    t0 = time.perf_counter()
    sim.run(pb.desired, bodies)
    out["rollouts_sim_only_wall_s"] = time.perf_counter() - t0
    walls = []
    for _ in range(5):
        t0 = time.perf_counter()
        sim.run(pb.desired, bodies[:1])
        walls.append(time.perf_counter() - t0)
    out["single_rollout_realtime_factor"] = out["plan_duration_s"] / statistics.median(walls)

    win = window_problem()
    run_monte_carlo(win, 4, seed=0)
    rep = run_monte_carlo(win, n, seed=0)
    out["window_rollouts"] = n
    out["window_rollouts_wall_s"] = rep["wall_s"]
    out["window_success_rate"] = rep["success_rate"]

    out.update(_diff_drive(n))

    if args.dask:
        rep = run_monte_carlo(pb, n, seed=0, config=cfg, executor="dask")
        out["rollouts_dask_wall_s"] = rep["wall_s"]

    out["rotorpy_realtime_factor"] = _rotorpy_factor(500.0, 3.0 if args.quick else 15.0)
    out["rotorpy_100hz_realtime_factor"] = _rotorpy_factor(100.0, 3.0 if args.quick else 15.0)
    out["speedup_vs_rotorpy_single"] = out["single_rollout_realtime_factor"] / out["rotorpy_realtime_factor"]
    write_json(args.json, out, echo=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
