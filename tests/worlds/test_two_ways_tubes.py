"""The 2-Ways slit separates the thesis's two uncertainty levels (§4.2.3.2): the straight time-optimal
kinospline through it is robustly collision-free with δp_low tubes and in collision with δp_high tubes."""

from pathlib import Path

import numpy as np

from flightsamp.dynamics.params import chapter4_uncertainty
from flightsamp.steering.kinospline import steer
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.worlds.feasibility import FeasibilityChecker
from flightsamp.worlds.mission import load_mission

MISSION = Path(__file__).parents[2] / "missions" / "two_ways.toml"


def test_slit_passes_low_and_blocks_high_position_tubes():
    m = load_mission(MISSION)
    start = np.array([[*m.start.q_d[[i, 3 + i, 6 + i]]] for i in range(3)] + [[0.0, 0.0, 0.0]])
    goal = np.array([[*m.goal.q_d[[i, 3 + i, 6 + i]]] for i in range(3)] + [[0.0, 0.0, 0.0]])
    traj = steer(start, goal).sample(m.dt_s)
    with FeasibilityChecker.from_mission(m) as fc:
        status = {}
        for level in ("low", "high"):
            r = quadrotor_lee(uncertainty=chapter4_uncertainty(level), nominal=m.params).tubes(traj)
            status[level] = fc.check_states(r.q_n, r.r_pos)
        plain = fc.check_states(r.q_n, np.zeros_like(r.r_pos))
    assert plain, plain.reason
    assert status["low"], status["low"].reason
    assert not status["high"] and "collision" in status["high"].reason.lower()
