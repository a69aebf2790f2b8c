"""The review recording is readable by rerun's own reader and holds the expected entities."""

from __future__ import annotations

import numpy as np

from flightsamp.logs.conformance import flight_tubes
from flightsamp.logs.genom import read_genom_flight
from flightsamp.logs.review import ReviewInput, tubes_dict, write_review
from flightsamp.worlds import load_mission

from .logs_testdata import CAMP, ROOT


def test_review_rrd_of_a_real_flight(tmp_path):
    import rerun.chunk as rc

    f = read_genom_flight(CAMP / "window/SARRTstar/Traj_0")
    mission = load_mission(ROOT / "missions" / "window.toml", check_collisions=False)
    res = flight_tubes(f)
    out = tmp_path / "review.rrd"
    counts = write_review(ReviewInput(flight=f, tubes=tubes_dict(res), mission=mission, u_min=mission.input_limits.u_min,
                                      u_max=mission.input_limits.u_max, text="# test", name=f.name), out)
    assert counts["bytes"] == out.stat().st_size > 0 and counts["obstacles"] == len(mission.obstacles_with_rings())
    reader = rc.RrdReader(out)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    rows: dict[str, int] = {}
    for chunk in reader.store().stream().to_chunks():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    static = {c.entity_path for c in reader.store().stream().to_chunks() if c.is_static}
    assert {"/world/obstacles", "/world/plan/desired", "/world/plan/tube", "/world/flight/mocap_path", "/report"} <= static
    t = f.mocap.time_s
    n_in = int(((t >= res.time_s[0]) & (t <= res.time_s[-1])).sum())
    assert rows["/error/x/deviation"] == n_in
    assert rows["/error/z/upper"] == len(res.time_s)
    assert rows["/world/flight/mocap"] == len(f.mocap)
    assert rows["/world/flight/body"] == len(f.state)
    assert rows["/inputs/u1/flown"] == len(f.motors) == int(np.isfinite(f.motors["u"][:, 0]).sum())
    assert rows["/inputs/u_max"] == 2
