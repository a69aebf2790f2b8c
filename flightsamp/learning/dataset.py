"""Learned-tube datasets (thesis §5.2.3, Fig. 5.3; §5.5.1 for the differential drive).

A *global trajectory* starts from the hovering state and is grown, like a sampling-based planner, from local
sub-trajectories: an arrival state q_rand is drawn uniformly, connected by the steering method, the local
trajectory truncated at d_l (1 s; 2 s for the test set), until the total distance D_T reaches D_max (15 s of
kinosplines, truncated there). The desired trajectory is then annotated by the exact engine
(:meth:`~flightsamp.sensitivity.closed_loop.ClosedLoop.tubes_batch`, the thesis's Euler scheme at
dt = 0.05 s): nominal inputs u_n, state tube radii r_q (position block) and input tube radii r_u.

Where we differ from the thesis: it connects q_rand to the *nearest* earlier state; a training sequence must
be one continuous desired trajectory for the closed loop to track, so our chain always grows from its last
state (q_prev = the end of the chain). A truncated kinospline can end in a state that is not a valid start
(velocity overshoot on an axis, mostly yaw): the truncation is then shortened by dt until it is.

Determinism: trajectory ``i`` of split ``s`` draws from ``np.random.SeedSequence([seed, s, i])`` only, so a
dataset is the same whatever the number of Dask workers or chunks (``tests/learning``).

Storage (one ``.npz`` per split, ``<out>/<split>.npz``, float32 arrays, fixed length T = D_max / dt):

=========  ==============  =====================================================================
key        shape           content
=========  ==============  =====================================================================
desired    (n, T, n_d)     desired samples in the system's desired layout (quadrotor: pos, vel, acc,
                           yaw, yaw_rate — 11; diff drive: pos, vel, acc — 6), SI units, world ENU
r_q        (n, T, n_pos)   position tube radii, m (3 or 2)
r_u        (n, T, n_u)     input tube radii ((rad/s)² for the quadrotor, rad/s wheel speeds)
u          (n, T, n_u)     nominal inputs (same units)
meta       ()              JSON string: :class:`DatasetConfig`, the closed loop (system, p names, p_n,
                           δp, gains, all nominal parameters, integrator), split, seed, versions, time
=========  ==============  =====================================================================
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED
from flightsamp.systems import SYSTEM_NAMES, get_system
from flightsamp.trajectory import DesiredTrajectory, hold_last

log = logging.getLogger(__name__)

#: Split name → (index in the seed sequence, default size of the thesis §5.2.3).
SPLITS = {"train": (0, 8000), "val": (1, 2000), "test": (2, 1000)}
FORMAT = "flightsamp-tube-dataset"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class DatasetConfig:
    """How a dataset is generated.

    Attributes
    ----------
    system : "quadrotor" (kinosplines, §5.2.3) or "diff_drive" (Dubins, §5.5.1).
    dt_s : float               annotation (controller) step, s.
    d_max : float              total distance D_max per trajectory (s of kinosplines; m of Dubins).
    d_local : float            maximum local distance d_l of the train and val splits.
    d_local_test : float       d_l of the test split (quadrotor: 2 s, the thesis's harder test set).
    limits : tuple             kinospline limits, 4 rows (x, y, z, ψ) of (v, a, j, s) (quadrotor).
    sample_box_m : float       q_rand positions uniform within ±this of the current state, m.
    sample_speed_m_s : float   q_rand velocities uniform in ±this per axis, m/s (accelerations 0).
    v_magn, v_magn_test : float  Dubins speed of train/val and of test, m/s (diff drive).
    turning_radius_m : float   Dubins ρ, m (diff drive).
    """

    system: str = "quadrotor"
    dt_s: float = 0.05
    d_max: float = 15.0
    d_local: float = 1.0
    d_local_test: float = 2.0
    limits: tuple = ((5.0, 1.5, 15.0, 30.0),) * 3 + ((0.5, 0.25, 8.0, 16.0),)
    sample_box_m: float = 10.0
    sample_speed_m_s: float = 2.5
    v_magn: float = 1.0
    v_magn_test: float = 1.1
    turning_radius_m: float = 0.5

    def __post_init__(self):
        if self.system not in SYSTEM_NAMES:
            raise ValueError(f"system must be one of {', '.join(repr(n) for n in SYSTEM_NAMES)}, got {self.system!r}")
        for k in ("dt_s", "d_max", "d_local", "d_local_test", "sample_box_m", "sample_speed_m_s", "v_magn", "v_magn_test",
                  "turning_radius_m"):
            if not getattr(self, k) > 0:
                raise ValueError(f"{k} must be > 0")
        object.__setattr__(self, "limits", tuple(tuple(float(v) for v in row) for row in self.limits))

    @property
    def n_samples(self) -> int:
        """Samples T of every trajectory: D_max / (speed · dt)."""
        speed = self.v_magn if _dubins(self.system) else 1.0
        return int(round(self.d_max / speed / self.dt_s))


#: Tube integrator of the exact engine that annotates the data sets: the thesis's one explicit Euler step per sample,
#: which the shipped learned models were trained on (their cards' ``valid_for.closed_loop.integrator``).
TRAINING_INTEGRATOR = "euler"


def closed_loop_for(system: str):
    """The exact closed loop that annotates a system's data set: its default p, δp, nominal parameters and gains
    (Chapter 6 quadrotor; §4.1.5.1 diff drive) with :data:`TRAINING_INTEGRATOR`."""
    return get_system(system).closed_loop(integrator=TRAINING_INTEGRATOR)


def _dubins(system: str) -> bool:
    """Whether the system's local trajectories are Dubins paths (distances in m at v_magn) rather than kinosplines (s)."""
    return get_system(system).steering_kind == "dubins"


def closed_loop_signature(cl) -> dict:
    """What a learned model is valid for: system, p names, p_n, δp, gains, nominal parameters, integrator, and the
    uncertainty set when it is the box (absent for the ellipsoid, so models trained before the key existed still match
    ellipsoid closed loops, and a box closed loop is refused by an ellipsoid model)."""
    from dataclasses import asdict as _asdict

    unc = cl.uncertainty
    box = {"uncertainty_set": "box"} if unc.set == "box" else {}
    return {
        **box,
        "system": cl.system.spec.name,
        "p_names": list(unc.names),
        "p_n": [float(v) for v in unc.nominal],
        "delta_p": [float(v) for v in unc.delta],
        "gains": {k: list(v) if isinstance(v, tuple) else v for k, v in _asdict(cl.gains).items()},
        "nominal": {k: float(v) for k, v in _asdict(cl.nominal).items()},
        "integrator": cl.integrator,
        "substeps": int(cl.substeps),
    }


# ------------------------------------------------------------------------------------ trajectory generation
def _feasible_start(s: np.ndarray, limits: np.ndarray) -> bool:
    from flightsamp.steering import kinospline as ks

    g = s.copy()
    g[:, 1:] = 0.0
    try:
        ks.steer(s, g, limits)
    except ValueError:
        return False
    return True


def quadrotor_desired(cfg: DatasetConfig, rng: np.random.Generator, d_local: float) -> np.ndarray:
    """One global desired trajectory (T, 11) from the hovering state (Fig. 5.3), kinosplines."""
    from flightsamp.steering import kinospline as ks

    lim = np.ascontiguousarray(cfg.limits, dtype=float)
    dt = cfg.dt_s
    T = cfg.n_samples
    s = np.zeros((4, 3))  # hover at the origin, yaw 0: zero velocities and accelerations (gravity is the controller's)
    parts, n = [], 0
    while n < T:
        g = np.zeros((4, 3))
        g[:3, 0] = s[:3, 0] + rng.uniform(-cfg.sample_box_m, cfg.sample_box_m, 3)
        g[:3, 1] = rng.uniform(-cfg.sample_speed_m_s, cfg.sample_speed_m_s, 3)
        g[3, 0] = s[3, 0] + float(ks.wrap_angle(rng.uniform(-math.pi, math.pi) - s[3, 0]))
        try:
            sp = ks.steer(s, g, lim)
        except ValueError:
            continue
        d = min(d_local, sp.duration, (T - n) * dt)
        k = max(1, int(math.ceil(d / dt - 1e-9)))
        while True:
            tr = sp.truncated(k * dt) if k * dt < sp.duration else sp
            end = np.ascontiguousarray(tr.end_state)
            ok = k * dt >= sp.duration or _feasible_start(end, lim)
            if ok or k == 1:
                break
            k -= 1
        parts.append(hold_last(tr.sample(dt).samples, k))
        n += k
        if not ok:  # one step is still too long: go on from the end with its acceleration dropped
            end[:, 2] = 0.0
        s = end
    return np.vstack(parts)[:T]


def diff_drive_desired(cfg: DatasetConfig, rng: np.random.Generator, v_magn: float) -> np.ndarray:
    """One global desired trajectory (T, 6) of Dubins curves at speed ``v_magn`` (§5.5.1), from (0, 0, 0)."""
    from flightsamp.steering.dubins import shortest_path

    dt = cfg.dt_s
    T = int(round(cfg.d_max / v_magn / dt))
    pose = np.zeros(3)
    pts = [pose[:2].copy()]
    length_total = 0.0
    while length_total < cfg.d_max - 1e-9:
        goal = np.array([*(pose[:2] + rng.uniform(-cfg.sample_box_m, cfg.sample_box_m, 2)), rng.uniform(-math.pi, math.pi)])
        p = shortest_path(pose, goal, cfg.turning_radius_m, v_magn)
        L = min(cfg.d_local, p.length, cfg.d_max - length_total)
        if L <= 1e-9:
            continue
        p = p.truncated(L)
        pose = np.asarray(p.end_state, dtype=float)
        s = np.linspace(0.0, L, max(2, int(math.ceil(L / 0.005))) + 1)[1:]
        pts.append(np.asarray(p.pose_at_length(s))[..., :2].reshape(-1, 2))
        length_total += L
    # resample the whole chain at constant speed on the dt grid; velocities by central differences (the thesis)
    xy = np.vstack(pts)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    s_grid = np.minimum(v_magn * dt * np.arange(T + 1), arc[-1])
    pos = np.stack([np.interp(s_grid, arc, xy[:, 0]), np.interp(s_grid, arc, xy[:, 1])], axis=1)
    vel = np.gradient(pos, dt, axis=0)
    out = np.zeros((T, DIFF_DRIVE_DESIRED.size))
    out[:, DIFF_DRIVE_DESIRED["pos"]] = pos[:T]
    out[:, DIFF_DRIVE_DESIRED["vel"]] = vel[:T]
    return out


def generate_chunk(cfg: DatasetConfig, split: str, seed: int, start: int, stop: int) -> dict:
    """Trajectories ``start … stop-1`` of a split, annotated: dict of float32 arrays (desired, r_q, r_u, u)."""
    idx = SPLITS[split][0]
    cl = closed_loop_for(cfg.system)
    trajs = []
    for i in range(start, stop):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), idx, int(i)]))
        if not _dubins(cfg.system):
            d_l = cfg.d_local_test if split == "test" else cfg.d_local
            smp = quadrotor_desired(cfg, rng, d_l)
            trajs.append(DesiredTrajectory(smp, cfg.dt_s, QUADROTOR_DESIRED))
        else:
            v = cfg.v_magn_test if split == "test" else cfg.v_magn
            trajs.append(DesiredTrajectory(diff_drive_desired(cfg, rng, v), cfg.dt_s, DIFF_DRIVE_DESIRED))
    res = cl.tubes_batch(trajs)
    pos = cl.system.state_layout["pos"]
    return {
        "desired": np.stack([t.samples for t in trajs]).astype(np.float32),
        "r_q": res.r_q[:, :, pos].astype(np.float32),
        "r_u": res.r_u.astype(np.float32),
        "u": res.u_n.astype(np.float32),
    }


# ------------------------------------------------------------------------------------------------ datasets
@dataclass
class TubeDataset:
    """One split in memory (arrays as the storage table above) with its metadata."""

    desired: np.ndarray
    r_q: np.ndarray
    r_u: np.ndarray
    u: np.ndarray
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.desired)

    @property
    def system(self) -> str:
        return self.meta["config"]["system"]

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, desired=self.desired, r_q=self.r_q, r_u=self.r_u, u=self.u, meta=np.array(json.dumps(self.meta)))
        return path

    @classmethod
    def load(cls, path) -> TubeDataset:
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FORMAT:
                raise ValueError(f"{path}: not a {FORMAT} file")
            return cls(z["desired"], z["r_q"], z["r_u"], z["u"], meta)

    def subset(self, n: int) -> TubeDataset:
        return replace(self, desired=self.desired[:n], r_q=self.r_q[:n], r_u=self.r_u[:n], u=self.u[:n])


def _chunks(n: int, size: int) -> list[tuple[int, int]]:
    return [(a, min(n, a + size)) for a in range(0, n, size)]


def generate_split(cfg: DatasetConfig, split: str, n: int, seed: int, client=None, chunk_size: int = 50) -> TubeDataset:
    """Generate ``n`` trajectories of ``split``: on the Dask ``client`` (chunks of ``chunk_size``), serially if None."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {tuple(SPLITS)}, got {split!r}")
    if n < 1:
        raise ValueError("a split needs at least one trajectory")
    t0 = time.perf_counter()
    chunks = _chunks(n, chunk_size)
    from flightsamp.progress import bar

    with bar(n, f"dataset {split}", unit="traj") as pb:  # stderr, per finished chunk (flightsamp.progress)
        if client is None:
            parts = []
            for a, b in chunks:
                parts.append(generate_chunk(cfg, split, seed, a, b))
                pb.update(b - a)
        else:
            from dask.distributed import as_completed

            futures = client.map(generate_chunk, [cfg] * len(chunks), [split] * len(chunks), [seed] * len(chunks),
                                 [a for a, _ in chunks], [b for _, b in chunks], pure=False)
            size = {f.key: b - a for f, (a, b) in zip(futures, chunks)}
            for f in as_completed(futures):
                pb.update(size[f.key])
            parts = client.gather(futures)
    arrays = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    wall = time.perf_counter() - t0
    import flightsamp

    meta = {
        "format": FORMAT, "version": FORMAT_VERSION, "split": split, "n": int(n), "seed": int(seed),
        "config": asdict(cfg), "closed_loop": closed_loop_signature(closed_loop_for(cfg.system)),
        "flightsamp": flightsamp.__version__, "numpy": np.__version__, "wall_time_s": wall,
        "workers": 0 if client is None else len(client.scheduler_info().get("workers", {})),
    }
    log.info("dataset %s: %d trajectories in %.2f s", split, n, wall)
    return TubeDataset(meta=meta, **arrays)


def local_client(n_workers: int | None = None, scheduler: str | None = None):
    """A Dask client: on ``scheduler`` (an address) or on a new LocalCluster of ``n_workers`` single-thread processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    import os

    n = n_workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
    return Client(cluster)


def generate_dataset(out_dir, sizes: dict, cfg: DatasetConfig | None = None, seed: int = 0, client=None,
                     chunk_size: int = 50) -> dict:
    """Generate and save every split of ``sizes`` (``{"train": 8000, "val": 2000, "test": 1000}``) under ``out_dir``.

    Returns {split: (path, wall time s)}.
    """
    cfg = cfg or DatasetConfig()
    out = {}
    for split, n in sizes.items():
        ds = generate_split(cfg, split, n, seed, client, chunk_size)
        out[split] = (ds.save(Path(out_dir) / f"{split}.npz"), ds.meta["wall_time_s"])
    return out


__all__ = ["DatasetConfig", "SPLITS", "TubeDataset", "closed_loop_signature", "generate_chunk", "generate_dataset",
           "generate_split", "local_client"]


# ------------------------------------------------------------------------------------- features and scaling
def feature_slices(system: str) -> list:
    """Columns of the desired layout fed to the network: [v_d, a_d, ψ̇_d] (quadrotor, §5.2.2) or [v_d] (diff drive)."""
    if not _dubins(system):
        L = QUADROTOR_DESIRED
        return [L["vel"], L["acc"], L["yaw_rate"]]
    return [DIFF_DRIVE_DESIRED["vel"]]


def input_bounds(cfg: DatasetConfig) -> np.ndarray:
    """Per-feature bound of the min–max scaling: the steering limits (v_max, a_max per axis, ψ̇_max; or v_magn)."""
    if not _dubins(cfg.system):
        lim = np.asarray(cfg.limits)
        return np.concatenate([lim[:3, 0], lim[:3, 1], lim[3:, 0]])
    return np.full(2, max(cfg.v_magn, cfg.v_magn_test))


@dataclass(frozen=True)
class Scaling:
    """Input min–max scaling to [−1, 1] by the steering bounds and output standard scaling (§5.3.2).

    Attributes
    ----------
    system : str
    in_bound : (n_in,)         x_scaled = x / bound (the generated values never exceed the bounds).
    out_mean, out_std : (n_out,)  of the training targets [r_q, r_u, u].
    n_pos, n_u : int           sizes of r_q and of r_u (= of u).
    """

    system: str
    in_bound: np.ndarray
    out_mean: np.ndarray
    out_std: np.ndarray
    n_pos: int
    n_u: int

    @classmethod
    def fit(cls, train: TubeDataset) -> Scaling:
        cfg = DatasetConfig(**{**train.meta["config"], "limits": tuple(map(tuple, train.meta["config"]["limits"]))})
        y = targets(train).reshape(-1, train.r_q.shape[2] + 2 * train.u.shape[2]).astype(np.float64)
        std = y.std(axis=0)
        return cls(cfg.system, input_bounds(cfg), y.mean(axis=0), np.where(std > 0, std, 1.0), train.r_q.shape[2], train.u.shape[2])

    def inputs(self, desired: np.ndarray) -> np.ndarray:
        """Scaled network inputs (…, n_in) of desired samples (…, n_d), float32."""
        x = np.concatenate([desired[..., s] for s in feature_slices(self.system)], axis=-1)
        return (x / self.in_bound).astype(np.float32)

    def scale_targets(self, y: np.ndarray) -> np.ndarray:
        return ((y - self.out_mean) / self.out_std).astype(np.float32)

    def unscale(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Physical (r_q, r_u, u) of scaled outputs (…, n_out)."""
        y = np.asarray(y, dtype=np.float64) * self.out_std + self.out_mean
        a, b = self.n_pos, self.n_pos + self.n_u
        return y[..., :a], y[..., a:b], y[..., b:]

    def as_dict(self) -> dict:
        return {"system": self.system, "in_bound": self.in_bound.tolist(), "out_mean": self.out_mean.tolist(),
                "out_std": self.out_std.tolist(), "n_pos": self.n_pos, "n_u": self.n_u}

    @classmethod
    def from_dict(cls, d: dict) -> Scaling:
        return cls(d["system"], np.asarray(d["in_bound"], dtype=float), np.asarray(d["out_mean"], dtype=float),
                   np.asarray(d["out_std"], dtype=float), int(d["n_pos"]), int(d["n_u"]))


def targets(ds: TubeDataset) -> np.ndarray:
    """[r_q, r_u, u] per sample, (n, T, n_out)."""
    return np.concatenate([ds.r_q, ds.r_u, ds.u], axis=-1)
