"""Hover-started trajectories shared by the calibration tests."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from flightsamp.logs.flight import Series
from flightsamp.steering.kinospline import steer
from flightsamp.trajectory import DesiredTrajectory

HOVER_S = 10.0


def rest_to_rest(goal=(2.0, 1.0, 0.5), dt=0.05):
    """A 4-axis kinospline from rest at (0, 0, 1.5, 0) to rest at (0, 0, 1.5) + goal: the start is a hover."""
    start = np.zeros((4, 3))
    start[2, 0] = 1.5
    end = start.copy()
    end[:3, 0] += goal
    return steer(start, end).sample(dt)


def with_hover(traj, seconds=HOVER_S):
    """The trajectory preceded by a hover at its first position (the vehicle waits there before the start)."""
    n = int(round(seconds / traj.dt_s))
    q0 = traj.samples[0].copy()
    q0[3:9] = 0.0
    q0[10] = 0.0
    return DesiredTrajectory(np.vstack([np.repeat(q0[None], n, axis=0), traj.samples]), traj.dt_s, traj.layout, traj.t0_s - n * traj.dt_s), n


def simulated_flights(cl, draws, n, seed, goals, name):
    """Rest-to-rest flights to each goal, ``n`` each, simulated by the engine ``cl`` with the true parameters
    ``draws(cl, rng, n)`` (drawn per goal, rng seeded with ``seed``) from the 10 s hover before the start; mocap = the
    simulated positions; ``name.format(seed=, i=goal index, b=run)`` names them."""
    rng = np.random.default_rng(seed)
    out = []
    for i, goal in enumerate(goals):
        traj = rest_to_rest(goal)
        long, k = with_hover(traj)
        sim = cl.simulate(long, draws(cl, rng, n))
        out += [SimpleNamespace(name=name.format(seed=seed, i=i, b=b), desired=traj,
                                mocap=Series(traj.time_s, {"pos": sim.q[b, k:, :3]}), controller=None) for b in range(n)]
    return out
