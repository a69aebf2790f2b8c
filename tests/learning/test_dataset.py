"""Dataset generation (§5.2.3): determinism across Dask worker counts, storage round trip, contents."""

import numpy as np
import pytest

from flightsamp.learning.dataset import DatasetConfig, Scaling, TubeDataset, generate_split, local_client

SMALL = DatasetConfig(d_max=2.0)  # 40 samples per trajectory


def _same(a: TubeDataset, b: TubeDataset) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("desired", "r_q", "r_u", "u"))


def test_same_seed_same_dataset_with_1_and_2_workers():
    serial = generate_split(SMALL, "train", 6, seed=3, chunk_size=2)
    results = []
    client = local_client(2)  # one cluster (worker start-up dominates this test): 2 workers, then one retired
    try:
        assert len(client.scheduler_info()["workers"]) == 2
        results.append(generate_split(SMALL, "train", 6, seed=3, client=client, chunk_size=2))
        client.retire_workers(workers=[next(iter(client.scheduler_info()["workers"]))], close_workers=True)
        assert len(client.scheduler_info()["workers"]) == 1
        results.append(generate_split(SMALL, "train", 6, seed=3, client=client, chunk_size=3))
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    assert _same(serial, results[0]) and _same(serial, results[1])
    other = generate_split(SMALL, "train", 6, seed=4, chunk_size=2)
    assert not np.array_equal(other.desired, serial.desired)


def test_contents_and_round_trip(tmp_path):
    ds = generate_split(SMALL, "train", 4, seed=0)
    T = SMALL.n_samples
    assert ds.desired.shape == (4, T, 11) and ds.r_q.shape == (4, T, 3) and ds.r_u.shape == (4, T, 4) and ds.u.shape == (4, T, 4)
    # every trajectory starts at hover, different from the others, within the steering limits
    assert np.allclose(ds.desired[:, 0, 3:11], 0.0)
    assert len({ds.desired[i, -1, 0] for i in range(4)}) == 4
    assert np.abs(ds.desired[..., 3:6]).max() <= 5.0 + 1e-5 and np.abs(ds.desired[..., 6:9]).max() <= 1.5 + 1e-5
    # tubes start at zero (exact hover start) and grow; inputs hover-like at the start
    assert np.allclose(ds.r_q[:, 0], 0.0) and ds.r_q[:, -1].min() > 0
    assert np.allclose(ds.u[:, 0], ds.u[0, 0]) and ds.u[0, 0].min() > 1000
    p = ds.save(tmp_path / "train.npz")
    back = TubeDataset.load(p)
    assert _same(ds, back) and back.meta["config"]["d_max"] == 2.0 and back.meta["closed_loop"]["p_names"][0] == "m"
    # the test split uses the longer local distance d_l = 2 s: faster trajectories
    test = generate_split(SMALL, "test", 4, seed=0)
    assert test.meta["split"] == "test"


def test_scaling_by_steering_limits():
    ds = generate_split(SMALL, "val", 3, seed=1)
    sc = Scaling.fit(ds)
    x = sc.inputs(ds.desired)
    assert x.shape == (3, SMALL.n_samples, 7) and np.abs(x).max() <= 1.0 + 1e-6
    assert np.allclose(sc.in_bound, [5, 5, 5, 1.5, 1.5, 1.5, 0.5])
    y = sc.scale_targets(np.concatenate([ds.r_q, ds.r_u, ds.u], axis=-1))
    r_q, r_u, u = sc.unscale(y)
    assert np.allclose(r_q, ds.r_q, rtol=1e-5, atol=1e-7) and np.allclose(u, ds.u, rtol=1e-5)


def test_diff_drive_variant():
    cfg = DatasetConfig(system="diff_drive", d_max=2.0)
    ds = generate_split(cfg, "train", 2, seed=0)
    assert ds.desired.shape == (2, 40, 6) and ds.r_q.shape == (2, 40, 2) and ds.u.shape == (2, 40, 2)
    speed = np.linalg.norm(ds.desired[:, 2:-2, 2:4], axis=-1)
    assert np.allclose(speed, 1.0, atol=0.05)  # v_magn = 1 m/s along Dubins curves


def test_bad_inputs():
    with pytest.raises(ValueError):
        DatasetConfig(system="boat")
    with pytest.raises(ValueError):
        generate_split(SMALL, "holdout", 2, seed=0)
