"""Tube conformance on synthetic flights with known answers, and on the real window flights."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.logs.conformance import flight_tubes, parse_delta_p, tube_conformance
from flightsamp.logs.flight import Flight, Series
from flightsamp.logs.genom import read_genom_flight
from flightsamp.trajectory import hover

from .logs_testdata import CAMP


def _flight(t, pos):
    mocap = Series(t, {"pos": pos, "quat": np.tile([1.0, 0, 0, 0], (len(t), 1))})
    return Flight(name="synthetic", epoch_ns=0, desired=hover([0, 0, 1], 101, 0.01), mocap=mocap)


def test_known_deviations():
    tt = np.linspace(0.0, 1.0, 101)
    q_n = np.zeros((101, 13))
    q_n[:, 2] = 1.0
    r_q = np.zeros((101, 13))
    r_q[:, :3] = 0.01 + 0.09 * tt[:, None]          # 1 cm at t = 0 growing to 10 cm
    t = np.linspace(-0.2, 1.2, 141)                 # samples outside the desired span are ignored
    pos = np.column_stack([np.zeros_like(t), np.zeros_like(t), np.ones_like(t)])
    r_at = 0.01 + 0.09 * t
    late = t >= 0.5 - 1e-9
    pos[late, 1] = 2.0 * r_at[late]                 # y leaves the tube at t = 0.5 with |Δ|/r = 2
    c = tube_conformance(_flight(t, pos), q_n, r_q, tt)
    n_in = int(((t >= 0) & (t <= 1)).sum())
    n_late = int((late & (t <= 1)).sum())
    assert c.n_samples == n_in
    assert c.share_inside["x"] == 1.0 and c.share_inside["z"] == 1.0
    assert c.share_inside["y"] == pytest.approx(1 - n_late / n_in)
    assert c.share_inside_all == c.share_inside["y"]
    assert c.worst_ratio == pytest.approx(2.0) and c.worst_ratio_axis == "y"
    assert c.first_exit_time_s == pytest.approx(0.5)
    c0 = tube_conformance(_flight(t, np.column_stack([0 * t, 0 * t, 1 + 0 * t])), q_n, r_q, tt)
    assert c0.share_inside_all == 1.0 and c0.worst_ratio == 0.0 and c0.first_exit_time_s is None


def test_radius_floor_keeps_the_worst_ratio_finite():
    tt = np.linspace(0.0, 1.0, 11)
    q_n = np.zeros((11, 13))
    r_q = np.zeros((11, 13))
    r_q[1:, :3] = 0.05
    t = np.linspace(0.0, 1.0, 11)
    pos = np.full((11, 3), 0.01)
    c = tube_conformance(_flight(t, pos), q_n, r_q, tt, radius_floor_m=1e-3)
    assert c.n_below_floor == 1 and c.first_exit_time_s == 0.0       # r = 0 at the start: outside
    assert c.worst_ratio == pytest.approx(0.2)


def test_delta_p_parsing():
    u = parse_delta_p("m=7%,x_cx=0.03,J_z=10%")
    assert u.names == ("m", "x_cx", "J_z")
    np.testing.assert_allclose(u.delta, [0.07 * 1.113, 0.03, 0.1 * 0.007])
    assert parse_delta_p("chapter6").names == ("m", "x_cx", "x_cy", "J_x", "J_y", "J_z")
    for bad in ("m=x", "foo=1", "m", ""):
        with pytest.raises(ValueError):
            parse_delta_p(bad)


def test_real_window_flights_against_thesis_tubes():
    """57-94 % of the mocap samples of the window flights lie inside nominal ± r_q (thesis δp and gains)."""
    shares = []
    for name in ("window/RRTstar/Traj_0", "window/RRTstar/Traj_1", "window/SARRTstar/Traj_0", "window/SARRTstar/Traj_1"):
        f = read_genom_flight(CAMP / name)
        res = flight_tubes(f)
        c = tube_conformance(f, res.q_n, res.r_q, res.time_s)
        shares.append(c.share_inside_all)
        assert c.first_exit_time_s is not None and c.first_exit_time_s < 0.05   # the tube starts at 0
        # starting the tubes from the measured state never makes them fit worse on these flights
        m = flight_tubes(f, start="measured")
        assert tube_conformance(f, m.q_n, m.r_q, m.time_s).share_inside_all >= c.share_inside_all
    assert min(shares) == pytest.approx(0.57, abs=0.01) and max(shares) == pytest.approx(0.94, abs=0.01)
