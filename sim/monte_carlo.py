"""Monte Carlo validation of a plan in the SIL simulator (thesis §4.1.5, §6.2.3, §6.3).

>>> report = run_monte_carlo(problem, rollouts=1000, seed=0, executor="dask")   # doctest: +SKIP
>>> report.success_rate, report["tube_coverage"]                                 # doctest: +SKIP

Inputs are plain objects, no plan file: a :class:`ValidationProblem` holds the mission (world, rings,
limits), the desired trajectory, the gains, the uncertainty to draw from, and optionally the plan's
nominal states and tubes. Both systems of the missions are simulated: the quadrotor (:class:`~flightsamp.sim.simulator.Simulator`,
Lee controller) and the differential drive (:class:`~flightsamp.sim.diff_drive.DiffDriveSimulator`, DFL controller).

Determinism: the parent process draws rollout i's parameters and ring masses from the generator of its block of
:data:`DRAW_BLOCK` rollouts (:func:`draw_rollouts`, ``SeedSequence(seed, spawn_key=(DRAW_KEY, i // DRAW_BLOCK))``)
and gives rollout i its own noise generator (``SeedSequence(seed, spawn_key=(i,))``); each rollout is integrated
alone (no reduction across rollouts inside the kernels), and the report is assembled in rollout order. Rollout i
therefore depends only on the seed and i: the same seed gives the same report on ``serial`` (in-process, numba
threads), ``process`` (a local process pool) or ``dask`` (a LocalCluster, or an existing cluster at
``scheduler``), with any number of workers, and a sequential run (:class:`SequentialRule`) that stops at n
rollouts reports what a fixed run of n reports, whatever its batch size.

Intervals: every success rate comes with its two-sided Clopper–Pearson interval (:func:`flightsamp.sim.success.success_interval`).

Tube coverage: the deviation of each rollout from the simulated nominal rollout (p = p_n, rings of zero
mass, no noise) at the desired sample times, against the plan's r_q, on the components
``tube_components`` (position by default); on a ring mission only up to the rollout's first catch (``tube_window``):
a caught ring's mass is outside the parametric model the tubes bound. Samples whose radius is below ``tube_floor`` are skipped (the
start, where both are 0). ``tube_reference="plan"`` measures against the plan's own q_n instead, which
adds the difference between the plan's integrator and the simulator's.
"""

from __future__ import annotations

import importlib
import logging
import math
import time
from dataclasses import dataclass, replace

import numpy as np
from flightsamp.sim.draws import draw_parameters, draw_ring_masses
from flightsamp.sim.report import ValidationReport, tube_warnings
from flightsamp.sim.simulator import SimConfig
from flightsamp.sim.success import OUTCOME_CODES, Outcome, collision_world, evaluate

from flightsamp.control.dfl import DFLGains
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import DiffDriveParams, QuadrotorParams, UncertainParameters
from flightsamp.systems import get_system
from flightsamp.trajectory import DesiredTrajectory

log = logging.getLogger(__name__)

EXECUTORS = ("serial", "process", "dask")


@dataclass(frozen=True)
class ValidationProblem:
    """What to validate.

    Attributes
    ----------
    mission : Mission   world, robot shape (with perch), rings, input limits; quadrotor or diff_drive.
    desired : DesiredTrajectory   the plan's desired trajectory (the mission's desired layout).
    gains : LeeGains or DFLGains   the controller gains of the plan.
    uncertainty : UncertainParameters   p_n and δp the true parameters (and initial-state offsets) are drawn from.
    nominal : QuadrotorParams, DiffDriveParams or None   all nominal parameters (default: the mission's, with p_n).
    q_n, r_q : (N, n_q) or None   the plan's nominal states and state tubes at the desired samples (n_q = 13 or 3).
    settled : tuple of str   sources among ``uncertainty.names`` that already act while the vehicle hovers before the
        start (quadrotor): every rollout, and the nominal one, starts at the hover equilibrium its drawn values of these
        hold (:meth:`~flightsamp.sim.simulator.Simulator.settled_initial_states`), as the calibrated tubes' settled
        start; () (default): the first desired sample, moved by the drawn initial-state offsets.
    mirrored : tuple of str   sources among ``uncertainty.names`` drawn on the physical half of the set: p_n + |Δp|
        (a drag coefficient of nominal 0: a point of the ellipsoid or box mirrored to Δp ≥ 0 stays in it).
    goal_tolerance_m : float or None   success radius at the goal, m (default: the system's
        :attr:`~flightsamp.systems.base.System.goal_tolerance_m`: 0.10 m for the quadrotor after its hold; 0.25 m,
        about half the robot's length, for the differential drive, whose DFL controller with the §4.1.5.1 gains lags
        its Dubins reference by up to 0.2 m).
    """

    mission: object
    desired: DesiredTrajectory
    gains: LeeGains | DFLGains
    uncertainty: UncertainParameters
    nominal: QuadrotorParams | DiffDriveParams | None = None
    q_n: np.ndarray | None = None
    r_q: np.ndarray | None = None
    goal_tolerance_m: float | None = None
    settled: tuple[str, ...] = ()
    mirrored: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("settled", "mirrored"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
            if bad := [n for n in getattr(self, name) if n not in self.uncertainty.names]:
                raise ValueError(f"{name} sources {bad} are not drawn sources of the uncertainty {list(self.uncertainty.names)}")
        if self.goal_tolerance_m is None:
            object.__setattr__(self, "goal_tolerance_m", get_system(self.mission.system).goal_tolerance_m)
        nominal = self.nominal or self.mission.params
        unc = self.uncertainty
        names = unc.parameter_names
        object.__setattr__(self, "nominal", nominal.with_values(names, [unc.nominal[unc.names.index(k)] for k in names]))
        if self.desired.layout.name != self.mission.desired_layout.name:
            raise ValueError(f"a {self.mission.system} plan tracks {self.mission.desired_layout.name}, got {self.desired.layout.name}")
        n, n_q = len(self.desired), self.state_layout.size
        for name in ("q_n", "r_q"):
            v = getattr(self, name)
            if v is not None:
                v = np.asarray(v, dtype=float)
                if v.shape != (n, n_q):
                    raise ValueError(f"{name} must have shape ({n}, {n_q}) like the desired trajectory, got {v.shape}")
                object.__setattr__(self, name, v)

    @property
    def system(self) -> str:
        return self.mission.system

    @property
    def state_layout(self):
        return self.mission.state_layout

    @property
    def goal_record(self) -> int | None:
        """Where the goal is judged: the end of the run (quadrotor, after the hold), or the last desired sample
        (the differential drive, which cannot stop)."""
        return None if get_system(self.system).has_hold else -1

    def simulator(self, config: SimConfig):
        """The system's simulator (:class:`~flightsamp.sim.simulator.Simulator` or :class:`~flightsamp.sim.diff_drive.DiffDriveSimulator`)."""
        return simulator_class(self.system).from_mission(self.mission, self.gains, config, nominal=self.nominal)


def simulator_class(system: str) -> type:
    """The simulator class of a registered system (its ``System.simulator_ref``, ``"module:Class"`` in ``sim``)."""
    module, _, name = get_system(system).simulator_ref.partition(":")
    return getattr(importlib.import_module(module), name)


def default_sim_config(system: str) -> SimConfig:
    """The simulator settings of a Monte Carlo run: RK4 at 500 Hz, controller at 500 Hz, and a 1 s hold at the
    goal for the quadrotor (none for the differential drive, whose DFL controller cannot stop)."""
    return SimConfig(hold_s=1.0 if get_system(system).has_hold else 0.0)


@dataclass(frozen=True)
class MonteCarloConfig:
    """Settings of a Monte Carlo run (see the module docstring).

    Attributes
    ----------
    sim : SimConfig or None   simulator settings (default :func:`default_sim_config`: RK4 500 Hz, controller
        500 Hz, a 1 s hold at the goal for the quadrotor, none for the differential drive).
    draws : "ellipsoid" (default, §4.1.5.1) or "box".
    chunk_size : int   rollouts per task.
    keep_paths : int   rollouts whose paths are kept for the plot.
    tube_components : tuple of field or component names of the state layout (``pos``: x, y, z or x, y).
    tube_reference : "simulated" or "plan".
    tube_floor : float   radii below it are not checked.
    check_collisions : bool
    """

    sim: SimConfig | None = None
    draws: str = "ellipsoid"
    chunk_size: int = 50
    keep_paths: int = 100
    tube_components: tuple[str, ...] = ("pos",)
    tube_reference: str = "simulated"
    tube_floor: float = 1e-6
    check_collisions: bool = True

    def __post_init__(self) -> None:
        if self.chunk_size < 1:
            raise ValueError("chunk_size must be >= 1")
        if self.tube_reference not in ("simulated", "plan"):
            raise ValueError(f"tube_reference must be 'simulated' or 'plan', got {self.tube_reference!r}")


# ---------------------------------------------------------------------------------------------- a chunk
def _noise(config: SimConfig, sim, desired, seed: int, indices) -> np.ndarray | None:
    if not config.mocap.noisy:
        return None
    g = sim.grid(desired)
    ticks = g["n_steps"] // g["ctrl_every"] + 1
    sig = sim.noise_sigmas()
    return np.stack([np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(i),))).standard_normal((ticks, len(sig))) * sig
                     for i in indices])


def run_chunk(problem: ValidationProblem, config: MonteCarloConfig, seed: int, start: int, P: np.ndarray,
              ring_mass: np.ndarray, reference: np.ndarray | None, threads: int | None = None) -> dict:
    """Simulate and judge rollouts ``start … start + len(P) − 1`` (a task of every executor)."""
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    sim = problem.simulator(config.sim)
    desired = problem.desired
    noise = _noise(config.sim, sim, desired, seed, range(start, start + len(P)))
    names = problem.uncertainty.names
    x0 = (sim.settled_initial_states(desired, names, P, problem.settled) if problem.settled
          else sim.initial_states(desired, names, P))
    batch = sim.run(desired, sim.bodies_from_draws(names, P), ring_mass_kg=ring_mass, noise=noise, x0=x0)
    world = collision_world(problem.mission) if config.check_collisions else None
    pos = problem.state_layout["pos"]
    goal_record = -1 if problem.goal_record is None else int(batch.sample_index[problem.goal_record])
    out = evaluate(batch, world, desired.samples[-1, desired.layout["pos"]], problem.goal_tolerance_m, goal_record)
    res = dict(
        outcome=out.outcome, collided=out.collided, obstacle=out.obstacle, saturated=out.saturated,
        n_saturated=batch.n_saturated, rings_caught=out.rings_caught, ring_miss_m=batch.ring_miss_m,
        goal_error_m=out.goal_error_m, diverged=out.diverged, u_max_commanded=batch.u_max_commanded,
        u_min_commanded=batch.u_min_commanded,
    )
    if reference is not None and problem.r_q is not None:
        comps = problem.state_layout.indices(config.tube_components)
        dev = np.abs(batch.q_samples[..., comps] - reference[None, :, comps])  # (B, N, n_c)
        dev = np.where(np.isfinite(dev), dev, np.inf)
        if batch.ring_caught_s.size:  # the tubes bound the vehicle without payload: samples before the first catch
            first = np.where(np.isfinite(batch.ring_caught_s), batch.ring_caught_s, np.inf).min(axis=1)
            dev = np.where((desired.time_s[None, :] < first[:, None])[..., None], dev, 0.0)
        r = problem.r_q[:, comps]
        mask = r > config.tube_floor
        ratio = np.where(mask[None], dev / np.where(mask, r, 1.0)[None], 0.0)
        res["worst_tube_ratio"] = ratio.max(axis=(1, 2))
        res["deviation_max"] = dev.max(axis=0)
        res["ratio_max"] = ratio.max(axis=0)  # (N, n_c) max over the chunk's rollouts of |Δq_i| / r_q,i
    keep = max(0, min(len(P), config.keep_paths - start))
    res["paths"] = batch.q[:keep, :, pos].copy()
    res["path_time_s"] = batch.time_s
    return res


# ---------------------------------------------------------------------------------------------- draws
#: Rollouts drawn together from one generator (see :func:`draw_rollouts`).
DRAW_BLOCK = 64
#: First word of the spawn key of the draw blocks' generators (the mocap noise of rollout i uses ``(i,)``).
DRAW_KEY = 0xD4A5


def draw_rollouts(problem: ValidationProblem, seed: int, start: int, stop: int, kind: str = "ellipsoid"):
    """(P (n, n_p), ring masses (n, R) kg) of rollouts ``start … stop − 1``.

    Rollout i belongs to block b = i // :data:`DRAW_BLOCK`, whose :data:`DRAW_BLOCK` parameter vectors and ring
    masses are drawn from ``default_rng(SeedSequence(seed, spawn_key=(DRAW_KEY, b)))``: a rollout's draw depends
    only on the seed and its index, not on how many rollouts are run or in which batches."""
    rings = problem.mission.rings
    b0, b1 = start // DRAW_BLOCK, (stop - 1) // DRAW_BLOCK + 1 if stop > start else start // DRAW_BLOCK
    Ps, Ms = [], []
    for b in range(b0, b1):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(DRAW_KEY, b)))
        Ps.append(draw_parameters(problem.uncertainty, rng, DRAW_BLOCK, kind))
        Ms.append(draw_ring_masses(rings, rng, DRAW_BLOCK) if rings else np.zeros((DRAW_BLOCK, 0)))
    if not Ps:
        return np.zeros((0, len(problem.uncertainty.names))), np.zeros((0, len(rings)))
    lo, hi = start - b0 * DRAW_BLOCK, stop - b0 * DRAW_BLOCK
    P = np.concatenate(Ps)[lo:hi]
    if problem.mirrored:
        unc = problem.uncertainty
        j = [unc.names.index(n) for n in problem.mirrored]
        P[:, j] = unc.nominal[j] + np.abs(P[:, j] - unc.nominal[j])
    return P, np.concatenate(Ms)[lo:hi]


# ---------------------------------------------------------------------------------------------- executors
def _init_process_worker() -> None:
    import numba

    numba.set_num_threads(1)


class _Executor:
    """Runs lists of :func:`run_chunk` tasks, keeping its pool (process pool, Dask cluster) across batches."""

    def __init__(self, kind: str, workers: int, scheduler: str | None):
        self.kind, self.workers, self.scheduler = kind, workers, scheduler
        self._pool = self._client = self._cluster = self._scattered = None

    def map(self, tasks, bar=None) -> list:
        """Results of ``tasks`` in their order; ``bar`` (a :mod:`flightsamp.progress` bar) counts finished rollouts."""
        from flightsamp.progress import NullBar

        bar = bar or NullBar()
        if self.kind == "serial":
            out = []
            for t in tasks:
                out.append(run_chunk(*t))
                bar.update(len(t[4]))
            return out
        if self.kind == "process":
            return self._map_process(tasks, bar)
        return self._map_dask(tasks, bar)

    def _map_process(self, tasks, bar):
        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            ctx = multiprocessing.get_context("spawn")  # numba's threads do not survive fork
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_init_process_worker)
        from concurrent.futures import as_completed

        futures = [self._pool.submit(run_chunk, *t[:-1], 1) for t in tasks]
        size = {f: len(t[4]) for f, t in zip(futures, tasks)}
        for f in as_completed(futures):
            bar.update(size[f])
        return [f.result() for f in futures]

    def _map_dask(self, tasks, bar):
        if self._client is None:
            from dask.distributed import Client, LocalCluster

            if self.scheduler is None:
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                             silence_logs=logging.WARNING)
                self._client = Client(self._cluster)
            else:
                self._client = Client(self.scheduler)
            self._scattered = self._client.scatter([tasks[0][0], tasks[0][1]], broadcast=True)
        problem, config = self._scattered
        from dask.distributed import as_completed

        futures = [self._client.submit(run_chunk, problem, config, *t[2:-1], 1, pure=False) for t in tasks]
        size = {f.key: len(t[4]) for f, t in zip(futures, tasks)}
        for f in as_completed(futures):
            bar.update(size[f.key])
        return self._client.gather(futures)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        self._pool = self._client = self._cluster = None


# ---------------------------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class SequentialRule:
    """Keep drawing batches of rollouts until the success rate's Clopper–Pearson lower bound (two-sided, ``level``)
    reaches ``until_lower``, or ``max_rollouts`` are spent (see :func:`run_monte_carlo`)."""

    until_lower: float
    max_rollouts: int
    level: float = 0.95

    def __post_init__(self) -> None:
        if not 0.0 < self.until_lower < 1.0:
            raise ValueError(f"until_lower must be in (0, 1), got {self.until_lower}")
        if self.max_rollouts < 1:
            raise ValueError("max_rollouts must be >= 1")


def run_monte_carlo(problem: ValidationProblem, rollouts: int = 100, seed: int = 0, *, config: MonteCarloConfig | None = None,
                    executor: str = "serial", workers: int | None = None, scheduler: str | None = None,
                    sequential: SequentialRule | None = None, level: float = 0.95, on_batch=None) -> ValidationReport:
    """Simulate ``rollouts`` draws of the true parameters along the plan and report (see the module docstring).

    Parameters
    ----------
    executor : "serial" (in-process, numba threads), "process" (local process pool) or "dask"
        (LocalCluster of ``workers`` processes, or the cluster at ``scheduler``, e.g. "tcp://host:8786").
    workers : number of processes (default: the CPU count).
    sequential : with a :class:`SequentialRule`, ``rollouts`` is the batch size: batches are drawn until the lower
        bound of the success rate's interval reaches ``sequential.until_lower`` (checked after every batch) or
        ``sequential.max_rollouts`` are spent. Rollout i is the same whatever the batch size (:func:`draw_rollouts`),
        so a run that stops at n rollouts reports what a fixed run of n rollouts reports.
    level : confidence level of the reported intervals (two-sided Clopper–Pearson).
    on_batch : called as ``on_batch(n_done, successes, SuccessInterval)`` after every batch (progress).
    """
    from flightsamp.sim.success import success_interval

    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if rollouts < 1:
        raise ValueError("rollouts must be >= 1")
    config = config or MonteCarloConfig()
    if config.sim is None:
        config = replace(config, sim=default_sim_config(problem.system))
    import os

    workers = int(workers or os.cpu_count() or 1)
    t_start = time.perf_counter()
    rings = problem.mission.rings
    reference = None
    nominal_cfg = replace(config.sim, mocap=type(config.sim.mocap)())
    nom_sim = problem.simulator(nominal_cfg)
    nom_bodies = nom_sim.bodies_from_params([problem.nominal])
    nom_x0 = nom_sim.hover_states(problem.desired, nom_bodies) if problem.settled else None
    nom = nom_sim.run(problem.desired, nom_bodies, ring_mass_kg=np.zeros((1, len(rings))), x0=nom_x0)
    if problem.r_q is not None:
        reference = problem.q_n if (config.tube_reference == "plan" and problem.q_n is not None) else nom.q_samples[0]

    batch, budget = (rollouts, rollouts) if sequential is None else (rollouts, sequential.max_rollouts)
    cs = config.chunk_size
    parts: list = []
    n = successes = looks = 0
    stop_reason = None
    pool = _Executor(executor, workers, scheduler)
    from flightsamp.progress import bar as progress_bar

    bar = progress_bar(budget, "Monte Carlo", unit="rollout")
    try:
        while n < budget:
            m = min(batch, budget - n)
            P, ring_mass = draw_rollouts(problem, seed, n, n + m, config.draws)
            tasks = [(problem, config, seed, n + s, P[s : s + cs], ring_mass[s : s + cs], reference, None) for s in range(0, m, cs)]
            log.info("Monte Carlo: rollouts %d-%d in %d chunks on %s (%d workers)", n, n + m - 1, len(tasks), executor, workers)
            new = pool.map(tasks, bar)
            parts += new
            n += m
            looks += 1
            successes += int(sum(np.sum(p["outcome"] == OUTCOME_CODES.index(Outcome.SUCCESS)) for p in new))
            ci = success_interval(successes, n, level if sequential is None else sequential.level)
            bar.set_postfix_str(f"success {successes}/{n}")
            if on_batch is not None:
                on_batch(n, successes, ci)
            if sequential is not None and ci.lower >= sequential.until_lower:
                stop_reason = "reached"
                break
        else:
            stop_reason = "budget"
    finally:
        bar.close()
        pool.close()
    wall = time.perf_counter() - t_start
    report = _assemble(problem, config, parts, n, seed, nom, executor, workers, scheduler, wall, level)
    if sequential is not None:
        from flightsamp.sim.success import sequential_lower_bound

        planned = math.ceil(sequential.max_rollouts / batch)
        report.summary["sequential"] = {
            "until_ci_lower": sequential.until_lower, "max_rollouts": sequential.max_rollouts, "batch": batch, "level": sequential.level,
            "looks": looks, "planned_looks": planned, "stopped": stop_reason,
            "valid_lower": sequential_lower_bound(successes, n, sequential.level, planned),
        }
        if stop_reason == "budget":
            report.summary.setdefault("warnings", []).append(
                f"the budget of {sequential.max_rollouts} rollouts was spent before the success rate's "
                f"{100 * sequential.level:g} % lower bound reached {sequential.until_lower:g} "
                f"(it is {report.summary['success_ci']['lower']:.3f})")
    return report


def _cat(parts, key):
    return np.concatenate([p[key] for p in parts])


def _rate(x) -> float:
    return float(np.mean(x)) if len(x) else math.nan


def tube_coverage_interval(worst_ratio, level: float = 0.95, scale: float = 1.0):
    """The share of rollouts inside the tubes ``scale`` · r_q as a Clopper–Pearson interval at ``level``
    (:func:`~flightsamp.sim.success.success_interval`): a rollout is inside when its ``worst_tube_ratio`` (max over
    samples and tube components of |Δq_i| / r_q,i; NaN: diverged, outside) is at most ``scale``. The report's
    ``tube_coverage_ci`` is the one of ``scale`` 1."""
    from flightsamp.sim.success import success_interval

    worst = np.asarray(worst_ratio, dtype=float)
    return success_interval(int(np.sum(worst <= scale)), len(worst), level)


def _assemble(problem, config, parts, rollouts, seed, nom, executor, workers, scheduler, wall, level=0.95) -> ValidationReport:
    from flightsamp.sim.success import success_interval

    outcome = _cat(parts, "outcome")
    success = outcome == OUTCOME_CODES.index(Outcome.SUCCESS)
    rings = problem.mission.rings
    caught = _cat(parts, "rings_caught")
    miss = _cat(parts, "ring_miss_m")
    obstacles = [o for p in parts for o in p["obstacle"]]
    goal_err = _cat(parts, "goal_error_m")
    s = {
        "rollouts": int(rollouts),
        "seed": int(seed),
        "success_rate": _rate(success),
        "success_ci": success_interval(int(success.sum()), len(success), level).to_dict(),
        "collision_rate": _rate(_cat(parts, "collided")),
        "saturation_rate": _rate(_cat(parts, "saturated")),
    }
    if rings:
        s["ring_success_rate"] = _rate(caught.all(axis=1))
        s["ring_success_ci"] = success_interval(int(caught.all(axis=1).sum()), len(caught), level).to_dict()
        s["ring_catch_rate"] = {r.name: _rate(caught[:, j]) for j, r in enumerate(rings)}
        s["ring_miss_m"] = {
            r.name: {"median": float(np.median(miss[:, j])), "p90": float(np.quantile(miss[:, j], 0.9)),
                     "max": float(np.max(miss[:, j])) if np.all(np.isfinite(miss[:, j])) else None}
            for j, r in enumerate(rings)
        }
    tube = None
    dev_max = np.zeros((len(problem.desired), 0))
    ratio_max = np.zeros((len(problem.desired), 0))
    comps = problem.state_layout.indices(config.tube_components)
    if problem.r_q is not None:
        worst = _cat(parts, "worst_tube_ratio")
        s["tube_coverage"] = _rate(worst <= 1.0)
        s["tube_coverage_ci"] = tube_coverage_interval(worst, level).to_dict()
        s["worst_tube_ratio"] = float(worst.max()) if np.all(np.isfinite(worst)) else None
        dev_max = np.max(np.stack([p["deviation_max"] for p in parts]), axis=0)
        ratio_max = np.max(np.stack([p["ratio_max"] for p in parts]), axis=0)
        tube = problem.r_q[:, comps]
    else:
        worst = np.full(rollouts, np.nan)
        s["tube_coverage"] = None
        s["worst_tube_ratio"] = None
    s["wall_s"] = float(wall)
    s["goal_rate"] = _rate(goal_err <= problem.goal_tolerance_m)
    s["goal_error_m"] = {"median": float(np.median(goal_err)), "max": float(np.max(goal_err)) if np.all(np.isfinite(goal_err)) else None}
    s["divergence_rate"] = _rate(_cat(parts, "diverged"))
    s["outcomes"] = {o.value: int(np.sum(outcome == i)) for i, o in enumerate(OUTCOME_CODES)}
    hit = {}
    for o in obstacles:
        if o is not None:
            hit[o] = hit.get(o, 0) + 1
    s["obstacles_hit"] = dict(sorted(hit.items()))
    s["u_commanded_range"] = [float(_cat(parts, "u_min_commanded").min()), float(_cat(parts, "u_max_commanded").max())]
    c = config.sim
    s["mission"] = problem.mission.name
    s["system"] = problem.system
    s["duration_s"] = float(len(problem.desired) * problem.desired.dt_s)
    s["uncertainty"] = dict(zip(problem.uncertainty.names, problem.uncertainty.delta.tolist()))
    s["draws"] = config.draws
    s["goal_tolerance_m"] = problem.goal_tolerance_m
    s["tube_components"] = list(config.tube_components)
    s["tube_reference"] = config.tube_reference
    s["tube_window"] = "until the first ring is caught" if rings else "whole plan"
    s["simulator"] = {
        "integrator": c.integrator, "rate_hz": c.rate_hz, "controller_rate_hz": c.controller_rate_hz,
        "clip_inputs": c.clip_inputs, "motor_tau_s": c.motor_tau_s, "hold_s": c.hold_s, "record_rate_hz": c.record_rate_hz,
        "mocap": {"latency_s": c.mocap.latency_s, "pos_sigma_m": c.mocap.pos_sigma_m, "vel_sigma_m_s": c.mocap.vel_sigma_m_s,
                  "att_sigma_rad": c.mocap.att_sigma_rad, "omega_sigma_rad_s": c.mocap.omega_sigma_rad_s},
    }
    s["warnings"] = tube_warnings(s)
    s["executor"] = executor if scheduler is None else f"dask@{scheduler}"
    s["workers"] = workers
    paths = np.concatenate([p["paths"] for p in parts]) if parts else np.zeros((0, 0, 3))
    d = problem.desired
    pos = problem.state_layout["pos"]
    return ValidationReport(
        summary=s, time_s=d.time_s, desired_pos=d.samples[:, d.layout["pos"]], nominal_pos=nom.q_samples[0, :, pos],
        paths=paths, path_time_s=parts[0]["path_time_s"], path_success=success[: len(paths)], deviation_max=dev_max,
        ratio_max=ratio_max,
        tube=tube, tube_components=tuple(problem.state_layout.components[i] for i in comps),
        per_rollout={"outcome": outcome, "success": success, "goal_error_m": goal_err, "worst_tube_ratio": worst, "ring_miss_m": miss},
    )
