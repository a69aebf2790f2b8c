"""The free-radius tube bound (flightsamp.calibration.bound): optimal tubes known analytically or by enumeration."""

import itertools
import types

import numpy as np
import pytest

from flightsamp.calibration.bound import free_tube_bound, group_bound


def _flight(name, dev, dt=0.05):
    return types.SimpleNamespace(name=name, time_s=np.arange(len(dev)) * dt, dev_m=np.asarray(dev, dtype=float))


def test_spikes_are_left_outside_and_the_tube_hugs_the_rest():
    # two flights of one experiment, |dev| = 1 cm on every axis but one spike each (at different times): the best tube
    # leaves each spike outside (1 of 20 samples allowed) and is 1 cm everywhere
    a = np.full((20, 3), 0.01)
    b = -np.full((20, 3), 0.01)
    a[3] = 0.10
    b[7] = [0.0, -0.2, 0.05]
    bound = free_tube_bound([_flight("exp/A/0", a), _flight("exp/A/1", b)], target=0.95)
    assert bound.optimal
    assert bound.mean_radius_m == pytest.approx(0.01)
    assert bound.ratio_lower == pytest.approx(bound.ratio)
    rms = np.sqrt(np.mean(np.concatenate([a.ravel(), b.ravel()]) ** 2))
    assert bound.ratio == pytest.approx(0.01 / rms)
    assert min(bound.coverage.values()) >= 0.95


def test_groups_do_not_share_radii():
    # a calm and a rough experiment of one flight each: each group's tube follows its own flight, and is 0 at the one
    # sample it leaves outside (no sibling flight needs it there)
    calm = np.full((20, 3), 0.01)
    rough = np.full((20, 3), 0.05)
    bound = free_tube_bound([_flight("exp/A/0", calm), _flight("exp/B/0", rough)], target=0.95)
    assert bound.groups["exp/A"]["mean_radius_m"] == pytest.approx(0.01 * 19 / 20)
    assert bound.groups["exp/B"]["mean_radius_m"] == pytest.approx(0.05 * 19 / 20)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("constant", [False, True])
def test_matches_enumeration_of_the_samples_left_outside(seed, constant):
    # 3 flights, 5 samples each on a shared grid (one of them starts a sample later), 1 sample each may lie outside
    # (target 0.8): every choice enumerated, the tube of each choice is the largest |deviation| kept per grid point
    rng = np.random.default_rng(seed)
    devs = [rng.normal(0, 0.02, (5, 3)) for _ in range(3)]
    times = [np.arange(5) * 0.05, np.arange(5) * 0.05, (np.arange(5) + 1) * 0.05]
    K = 6
    best = np.inf
    for drop in itertools.product(range(5), repeat=3):
        r = np.zeros((1 if constant else K, 3))
        for f, (t, d) in enumerate(zip(times, devs)):
            k = np.zeros(5, int) if constant else np.rint(t / 0.05).astype(int)
            keep = np.arange(5) != drop[f]
            np.maximum.at(r, k[keep], np.abs(d[keep]))
        total = sum(r[np.zeros(5, int) if constant else np.rint(t / 0.05).astype(int)].sum() for t in times)
        best = min(best, total)
    sol = group_bound(times, devs, 0.8, 0.05, constant=constant)
    assert sol["optimal"]
    assert sol["total"] == pytest.approx(best, rel=1e-7)
    assert all(o.sum() <= 1 for o in sol["outside"])


def test_rejects_bad_target():
    with pytest.raises(ValueError, match="target"):
        free_tube_bound([_flight("a/0", np.zeros((5, 3)))], target=1.0)
