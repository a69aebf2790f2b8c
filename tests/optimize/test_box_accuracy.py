"""A-Optim's radii of interest (eq. 6.1: position, attitude, perch tip, the tip in a ring plane) follow the tubes'
uncertainty set: over the box they are Σ_j |S_ij| δp_j of the same sensitivities S, and they bound box draws."""

import numpy as np

from flightsamp.dynamics.params import UncertainParameters, chapter6_uncertainty
from flightsamp.examples import quadrotor_figure_eight
from flightsamp.optimize.base import (
    _SL,
    AccuracyCost,
    _attitude_sensitivity,
    attitude_radii,
    body_point,
    body_point_radii,
    body_point_sensitivity,
)
from flightsamp.systems.quadrotor import quadrotor_lee

TIP = (0.25, 0.25, -0.0875)


def test_accuracy_radii_follow_the_set():
    traj = quadrotor_figure_eight(40)
    unc = chapter6_uncertainty()
    ell = quadrotor_lee(uncertainty=unc).tubes(traj, store_sensitivity=True)
    box = quadrotor_lee(uncertainty=unc.with_set("box")).tubes(traj, store_sensitivity=True)
    cost = AccuracyCost(interest=("pos", "att", "tip"), tip_body_m=TIP)
    d = unc.delta
    k = 30
    for t, f in ((ell, lambda S: np.sqrt(S**2 @ d**2)), (box, lambda S: np.abs(S) @ d)):
        q, Pi = t.q_n[k], t.Pi[k]
        expect = np.concatenate([
            f(Pi[_SL["pos"]]),
            f(_attitude_sensitivity(q[_SL["quat"]], Pi[_SL["quat"]])),
            f(body_point_sensitivity(q, Pi[_SL["pos"]], Pi[_SL["quat"]], TIP)),
        ])
        np.testing.assert_allclose(cost.radii(t, k), expect, rtol=1e-12, atol=1e-15)
    r_e, r_b = cost.radii(ell, k), cost.radii(box, k)
    assert np.all(r_b >= r_e * (1 - 1e-12)) and np.all(r_b <= np.sqrt(unc.n) * r_e * (1 + 1e-12))
    assert np.max(r_b / r_e) > 1.2
    # the functions take the set explicitly too
    np.testing.assert_array_equal(attitude_radii(box.q_n[k, _SL["quat"]], box.Pi[k, _SL["quat"]], d, "box"), r_b[3:6])
    np.testing.assert_array_equal(body_point_radii(box.q_n[k], box.Pi[k, _SL["pos"]], box.Pi[k, _SL["quat"]], d, TIP, "box"), r_b[6:])


def test_box_tip_radius_bounds_the_tip_under_box_corners_at_small_delta():
    """The perch tip's box radius holds every corner of a small box (first order), and the ellipsoid's does not."""
    import itertools

    traj = quadrotor_figure_eight(50)
    base = chapter6_uncertainty()
    small = UncertainParameters(base.names, base.nominal, base.delta * 0.05, "box")
    cl = quadrotor_lee(uncertainty=small)
    t = cl.tubes(traj, store_sensitivity=True)
    corners = small.nominal + np.array(list(itertools.product((-1.0, 1.0), repeat=small.n))) * small.delta
    sim = cl.simulate(traj, corners)
    dev = np.abs(body_point(sim.q, TIP) - body_point(t.q_n, TIP))  # (corners, N, 3)
    r_box = body_point_radii(t.q_n, t.Pi[:, _SL["pos"]], t.Pi[:, _SL["quat"]], small.delta, TIP, "box")
    r_ell = body_point_radii(t.q_n, t.Pi[:, _SL["pos"]], t.Pi[:, _SL["quat"]], small.delta, TIP)
    assert np.mean(dev <= 1.02 * r_box + 1e-12) >= 0.99
    assert np.max(dev[:, 5:] / r_ell[5:]) > 1.3
