"""The phase, shared and offset tube bounds (flightsamp.calibration.bound.tube_bound, best_centre_offset): optima known
by hand, and the order of the model classes (a finer class's optimum is never above a coarser one's)."""

import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsamp.calibration.bound import best_centre_offset, free_tube_bound, tube_bound


def _flight(name, dev, speed, dt=0.05, t0=0.0):
    dev = np.asarray(dev, dtype=float)
    return types.SimpleNamespace(name=name, time_s=t0 + np.arange(len(dev)) * dt, dev_m=dev,
                                 ref_speed_m_s=np.asarray(speed, dtype=float))


def test_phase_tube_follows_hover_and_fast_transit_and_spends_the_budget_where_it_pays():
    # one flight, 12 hover samples (|d| 1 cm, one 3 cm spike) then 8 fast-transit samples (|d| 3 cm, one 5.5 cm
    # spike); 1 sample may lie outside (target 0.95 of 20). Leaving the hover spike out saves 2 cm × 12 samples, the
    # fast one 2.5 cm × 8: the best phase tube is 1 cm in hover and 5.5 cm in fast transit, mean (12 + 44) / 20 =
    # 2.8 cm (the other choice: 3 cm); the best box leaves the 5.5 cm spike out and is 3 cm everywhere
    d = np.concatenate([np.full((12, 3), 0.01), np.full((8, 3), -0.03)])
    d[4] = 0.03
    d[15] = -0.055
    speed = np.r_[np.zeros(12), np.full(8, 1.0)]
    fl = [_flight("exp/A/0", d, speed)]
    phase = tube_bound(fl, 0.95, "phase")
    box = tube_bound(fl, 0.95, "box")
    assert phase.optimal and box.optimal
    assert phase.mean_radius_m == pytest.approx(0.028)
    assert box.mean_radius_m == pytest.approx(0.03)
    assert phase.groups["exp/A"]["radius_m"] == {"hover": pytest.approx([0.01] * 3),
                                                 "fast_transit": pytest.approx([0.055] * 3)}
    assert phase.ratio_lower == pytest.approx(phase.ratio)
    assert phase.ratio == pytest.approx(0.028 / np.sqrt(np.mean(d ** 2)))
    assert phase.coverage["exp/A/0"] == pytest.approx(0.95)


def test_shared_phase_tube_takes_the_larger_experiment_per_phase():
    # two experiments, no sample may lie outside (10 samples, target 0.95): hover 1 cm / 2 cm, transit 3 cm / 1 cm.
    # Per experiment the tubes hug each; shared, hover takes 2 cm and transit 3 cm for both
    a = np.concatenate([np.full((5, 3), 0.01), np.full((5, 3), 0.03)])
    b = np.concatenate([np.full((5, 3), -0.02), np.full((5, 3), 0.01)])
    speed = np.r_[np.zeros(5), np.full(5, 0.5)]
    fl = [_flight("exp/A/0", a, speed), _flight("exp/B/0", b, speed)]
    own = tube_bound(fl, 0.95, "phase")
    shared = tube_bound(fl, 0.95, "phase", shared=True)
    assert own.mean_radius_m == pytest.approx((0.01 + 0.03 + 0.02 + 0.01) / 4)
    assert shared.mean_radius_m == pytest.approx((0.02 + 0.03) / 2)
    assert shared.radius_m == {"hover": pytest.approx([0.02] * 3), "transit": pytest.approx([0.03] * 3)}
    assert shared.groups["exp/B"]["mean_radius_m"] == pytest.approx(0.025)
    assert shared.groups["exp/B"]["mean_radius_lower_m"] is None


@st.composite
def _experiments(draw):
    """2–3 experiments of 1–2 flights each; the flights of an experiment share a reference (speed profile and time
    grid), one of them may start a sample later; deviations drawn at the cm scale."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    flights = []
    for g in range(draw(st.integers(2, 3))):
        n = draw(st.integers(8, 14))
        speed = rng.choice([0.0, 0.5, 1.2], size=n + 1)
        for j in range(draw(st.integers(1, 2))):
            s = int(rng.integers(0, 2))
            dev = rng.normal(0.01 * rng.uniform(-1, 1), 0.01, (n, 3))
            flights.append(_flight(f"exp/{g}/{j}", dev, speed[s:s + n], t0=0.05 * s))
    return flights, draw(st.sampled_from([0.8, 0.9]))


@settings(max_examples=20, deadline=None)
@given(_experiments())
def test_model_classes_are_ordered(case):
    # every box is a phase tube, every phase tube a phase × time-bin tube and (flights of an experiment sharing a
    # reference) a free-radius tube; per-experiment tubes include every shared one
    flights, target = case
    r = {kind: tube_bound(flights, target, kind, time_bin_s=0.2).mean_radius_m for kind in ("free", "box", "phase", "phase_time")}
    s = {kind: tube_bound(flights, target, kind, shared=True, time_bin_s=0.2).mean_radius_m
         for kind in ("box", "phase", "phase_time")}
    eps = 1e-9
    assert r["free"] <= r["phase"] + eps
    assert r["phase_time"] <= r["phase"] + eps <= r["box"] + 2 * eps
    assert s["phase_time"] <= s["phase"] + eps <= s["box"] + 2 * eps
    for kind in s:
        assert r[kind] <= s[kind] + eps
    assert free_tube_bound(flights, target, constant=True).mean_radius_m == pytest.approx(r["box"])


def _box(dx, c):
    # one flight, no sample outside, deviations on x only: the box is max |d − c| per axis; (mean radius, RMS of d − c)
    d = np.zeros((len(dx), 3))
    d[:, 0] = dx
    e = d - c
    return np.abs(e).max(axis=0).sum() / 3, np.sqrt(np.mean(e ** 2))


DX = np.array([0.01, 0.01, 0.01, -0.01, 0.05, 0.0, 0.02, 0.01, 0.015, 0.03])   # median 1 cm, range −1…5 cm


def _offset_flight():
    d = np.zeros((10, 3))
    d[:, 0] = DX
    return [_flight("exp/A/0", d, np.zeros(10))]


def test_offset_search_with_the_given_rms_centres_the_box_on_the_mid_range():
    # a fixed denominator (RMS of the deviations as given): the offset only narrows the box, best at the mid-range
    # of x (2 cm, box ±3 cm) and 0 on y and z (their deviations are 0)
    found = best_centre_offset(_offset_flight(), 0.95, "box", span_m=0.04, tol_m=1e-4, denominator="given")
    rms = np.sqrt(np.mean(DX ** 2) / 3)
    assert found.offset_m[0] == pytest.approx(0.02, abs=2e-4)
    assert found.offset_m[1] == pytest.approx(0.0, abs=2e-4) and found.offset_m[2] == pytest.approx(0.0, abs=2e-4)
    assert found.ratio == pytest.approx(0.03 / 3 / rms, rel=1e-2)
    assert found.ratio_at_zero == pytest.approx(0.05 / 3 / rms)
    assert not found.at_edge


def test_offset_search_from_the_centre_finds_the_best_of_its_span():
    # RMS of d − c: the ratio falls again as the centre leaves the samples, so the best in median ± 4 cm is compared
    # with a dense scan of that span (y and z stay 0)
    found = best_centre_offset(_offset_flight(), 0.95, "box", span_m=0.04, tol_m=1e-4)
    scan = [np.divide(*_box(DX, np.array([c, 0, 0]))) for c in np.linspace(0.01 - 0.04, 0.01 + 0.04, 1601)]
    assert found.ratio == pytest.approx(min(scan), rel=1e-3)
    assert found.ratio <= found.ratio_at_zero
    assert found.offset_m[1] == pytest.approx(0.0, abs=1e-3) and found.offset_m[2] == pytest.approx(0.0, abs=1e-3)
    assert found.bound.ratio == pytest.approx(np.divide(*_box(DX, np.array(found.offset_m))))


def test_rejects_what_is_not_defined():
    fl = [_flight("exp/A/0", np.zeros((5, 3)), np.zeros(5))]
    with pytest.raises(ValueError, match="not defined across experiments"):
        tube_bound(fl, 0.95, "free", shared=True)
    with pytest.raises(ValueError, match="unknown tube radius kind"):
        tube_bound(fl, 0.95, "phases")
    nospeed = [types.SimpleNamespace(name="exp/A/0", time_s=np.arange(5) * 0.05, dev_m=np.zeros((5, 3)), ref_speed_m_s=None)]
    with pytest.raises(ValueError, match="reference speed"):
        tube_bound(nospeed, 0.95, "phase")
    with pytest.raises(ValueError, match="offset"):
        tube_bound(fl, 0.95, "box", offset_m=[np.nan, 0, 0])
