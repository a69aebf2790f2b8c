"""Ring → desired states: the perch tip at the ring centre, perpendicular to the ring, zero acceleration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from worlds_testdata import MISSIONS_DIR

from flightsamp.control.lee import desired_rotation
from flightsamp.layout import QUADROTOR_DESIRED, QUADROTOR_STATE
from flightsamp.worlds import MissionError, load_mission
from flightsamp.worlds.geometry import matrix_to_quat
from flightsamp.worlds.rings import perch_tip_from_desired, perch_tip_from_state, ring_desired_state
from flightsamp.worlds.schema import Perch, Ring

D = QUADROTOR_DESIRED


def hover_state(q_d, g=9.81):
    """The state of a quadrotor tracking q_d exactly: position, velocity and the attitude of R_d."""
    q = np.zeros(QUADROTOR_STATE.size)
    q[QUADROTOR_STATE["pos"]] = q_d[D["pos"]]
    q[QUADROTOR_STATE["vel"]] = q_d[D["vel"]]
    q[QUADROTOR_STATE["quat"]] = matrix_to_quat(desired_rotation(q_d[D["acc"]], float(q_d[D["yaw"]][0]), g))
    return q


@settings(max_examples=200, deadline=None)
@given(
    c=st.tuples(*[st.floats(-3.0, 3.0)] * 3),
    ring_yaw=st.floats(-4.0, 4.0),
    length=st.floats(0.05, 1.0),
    angle=st.floats(-math.pi, math.pi),
    tip_z=st.floats(-0.3, 0.3),
    speed=st.floats(0.0, 2.0),
)
def test_ring_state_puts_the_perch_tip_at_the_ring_centre(c, ring_yaw, length, angle, tip_z, speed):
    n = np.array([math.cos(ring_yaw), math.sin(ring_yaw), 0.0])
    ring = Ring("r", np.array(c), n, 0.02, 0.034, 0.01, (0.01, 0.05), speed)
    perch = Perch(length, angle, tip_z)
    q_d = ring_desired_state(ring, perch)
    tip = perch_tip_from_state(hover_state(q_d), perch)
    assert np.max(np.abs(tip - ring.center_m)) <= 1e-9
    assert np.max(np.abs(perch_tip_from_desired(q_d, perch) - ring.center_m)) <= 1e-9
    # zero acceleration, zero yaw rate, velocity along the ring axis
    assert np.all(q_d[D["acc"]] == 0.0) and q_d[D["yaw_rate"]][0] == 0.0
    np.testing.assert_allclose(q_d[D["vel"]], speed * n, atol=1e-12)
    # the perch (in the world, horizontal) is along the ring axis: perpendicular to the ring plane
    R = desired_rotation(q_d[D["acc"]], float(q_d[D["yaw"]][0]))
    rod = R @ np.array([math.cos(angle), math.sin(angle), 0.0])
    np.testing.assert_allclose(rod, n, atol=1e-12)
    assert -math.pi < q_d[D["yaw"]][0] <= math.pi


def test_ring_catching_states_match_the_flown_reference():
    """Body yaw while threading in rings2/No_opti/Traj_0 was −0.750 and −0.728 rad (trajectory.log)."""
    m = load_mission(MISSIONS_DIR / "ring_catching.toml")
    labels = [w.label for w in m.list_d]
    assert labels[1:3] == ["ring_1", "ring_2"]
    assert m.list_d[1].q_d[D["yaw"]][0] == pytest.approx(-0.750, abs=1e-3)
    assert m.list_d[2].q_d[D["yaw"]][0] == pytest.approx(-0.728, abs=1e-3)
    for w in m.list_d[1:3]:
        ring = m.ring(w.ring)
        assert np.max(np.abs(perch_tip_from_desired(w.q_d, m.robot.perch) - ring.center_m)) <= 1e-9
        assert np.linalg.norm(w.q_d[D["vel"]]) == pytest.approx(0.5)
        assert len(ring.support) == 4


def _ring_mission(tmp_path, ring_lines: str):
    text = (MISSIONS_DIR / "ring_catching.toml").read_text()
    start = text.index('[[rings]]\nname = "ring_1"')
    end = text.index('[[rings]]\nname = "ring_2"')
    f = tmp_path / "rings.toml"
    f.write_text(text[:start] + ring_lines + text[end:])
    return f


RING_1 = '[[rings]]\nname = "ring_1"\n{}\n'


@pytest.mark.parametrize(
    "lines,key,problem",
    [
        ("center_m = [-1.17, 1.055, 1.147]\nnormal = [1.0, 0.0, 0.3]", "rings[0].normal", "must be horizontal"),
        ("center_m = [-1.17, 1.055, 1.147]\nnormal = [0.0, 0.0, 0.0]", "rings[0].normal", "non-zero"),
        ("center_m = [-2.7, 1.055, 1.147]\nyaw_rad = 0.0", "rings[ring_1]", "outside the world bounds"),
        ("center_m = [-1.17, 1.055, 1.147]\nyaw_rad = 0.0\nouter_radius_m = 0.01", "rings[0].outer_radius_m", "greater"),
        ("center_m = [-1.17, 1.055, 1.147]\nyaw_rad = 0.0\nmass_kg = [0.05, 0.01]", "rings[0].mass_kg", "min <= max"),
        ("center_m = [-1.17, 1.055, 1.147]\nyaw_rad = 0.0\nyaw_deg = 0.0", "rings[0].yaw_deg", "wrong unit"),
        # the hub of the quadrotor threading this ring would sit on a tine of ring 2's stand
        ("center_m = [1.71, -0.327, 1.1125]\nyaw_rad = 0.0", "rings[ring_1]", "collides with 'ring_2/"),
    ],
)
def test_unreachable_or_malformed_rings(tmp_path, lines, key, problem):
    f = _ring_mission(tmp_path, RING_1.format(lines))
    with pytest.raises(MissionError) as ei:
        load_mission(f)
    assert key in ei.value.key and problem in ei.value.problem, str(ei.value)


def test_list_d_must_start_and_end_free_and_name_known_rings(tmp_path):
    text = (MISSIONS_DIR / "ring_catching.toml").read_text()
    f = tmp_path / "m.toml"
    f.write_text(text.replace('ring = "ring_2"', 'ring = "ring_9"'))
    with pytest.raises(MissionError, match="no ring named 'ring_9'"):
        load_mission(f)
    f.write_text(text.replace('ring = "ring_2"', 'ring = "ring_1"'))
    with pytest.raises(MissionError, match="appears twice"):
        load_mission(f)
    head, tail = text.split("[[list_d]]\npos_m = [1.3", 1)
    f.write_text(head)
    with pytest.raises(MissionError, match="last desired state cannot be a ring"):
        load_mission(f)
