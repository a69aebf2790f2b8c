"""``[uncertainty] set = "box"``: read from the mission, used by the planner's tubes, recorded in the plan file (only for
the box, so ellipsoid plans are unchanged), and the default draws of ``flightsamp validate``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flightsamp.cli import main
from flightsamp.planning.plan_file import PlanFileError, content_hash, load_plan, normalize_plan
from flightsamp.worlds import MissionError, load_mission

WINDOW = Path("missions/window.toml")


def _mission(tmp_path, extra: str, name="m.toml") -> Path:
    text = WINDOW.read_text().replace("[uncertainty]  ", f"[uncertainty]\n{extra}\n#", 1)
    assert extra in text
    path = tmp_path / name
    path.write_text(text)
    return path


def test_mission_reads_the_set_default_ellipsoid(tmp_path):
    assert load_mission(WINDOW, check_collisions=False).uncertainty.set == "ellipsoid"
    m = load_mission(_mission(tmp_path, 'set = "box"'), check_collisions=False)
    ref = load_mission(WINDOW, check_collisions=False).uncertainty
    assert m.uncertainty.set == "box"
    assert m.uncertainty.names == ref.names and np.array_equal(m.uncertainty.delta, ref.delta)
    with pytest.raises(MissionError, match="set") as e:
        load_mission(_mission(tmp_path, 'set = "cube"'), check_collisions=False)
    assert "\n" not in str(e.value)


def test_a_set_alone_keeps_the_default_ranges(tmp_path):
    text = WINDOW.read_text()
    start = text.index("[uncertainty]")
    end = text.index("J_z = { rel = 0.10 }", start) + len("J_z = { rel = 0.10 }")
    path = tmp_path / "only_set.toml"
    path.write_text(text[:start] + '[uncertainty]\nset = "box"\n' + text[end:])
    m = load_mission(path, check_collisions=False)
    assert m.uncertainty.set == "box" and m.uncertainty.names == ("m", "x_cx", "x_cy", "J_x", "J_y", "J_z")


@pytest.fixture(scope="module")
def box_plan(tmp_path_factory):
    d = tmp_path_factory.mktemp("box")
    mission = _mission(d, 'set = "box"')
    out = d / "box.json"
    assert main(["plan", str(mission), "--planner", "sarrt", "--seed", "0", "--max-iterations", "400", "-q", "-o", str(out)]) == 0
    return out


def test_a_box_plan_records_its_set_and_its_tubes_are_box_tubes(box_plan):
    obj = json.loads(box_plan.read_text())
    assert obj["model"]["uncertainty"]["set"] == "box"
    plan = load_plan(box_plan)
    assert plan.uncertainty.set == "box"
    # the stored tubes are the box's: recompute them from the plan with stored sensitivities
    from flightsamp.systems.quadrotor import quadrotor_lee

    cl = quadrotor_lee(uncertainty=plan.uncertainty, nominal=plan.params, gains=plan.gains, integrator=plan.integrator,
                       substeps=plan.substeps)
    t = cl.tubes(plan.desired, store_sensitivity=True)
    np.testing.assert_allclose(plan.r_q, np.abs(t.Pi) @ plan.uncertainty.delta, rtol=1e-9, atol=1e-12)
    ell = cl.with_options(uncertainty=plan.uncertainty.with_set("ellipsoid")).tubes(plan.desired)
    assert np.all(plan.r_q >= ell.r_q * (1 - 1e-12))
    assert plan.r_q[:, :3].max() > 1.1 * ell.r_q[:, :3].max()


def test_set_key_compatibility(tmp_path, box_plan):
    obj = json.loads(box_plan.read_text())
    # an explicit "ellipsoid" reads as the default and hashes as a file without the key
    ell = json.loads(box_plan.read_text())
    ell["model"]["uncertainty"]["set"] = "ellipsoid"
    plain = json.loads(box_plan.read_text())
    del plain["model"]["uncertainty"]["set"]
    assert content_hash(normalize_plan(ell)) == content_hash(normalize_plan(plain)) != obj["content_hash"]
    plain["content_hash"] = content_hash(normalize_plan(plain))
    (tmp_path / "plain.json").write_text(json.dumps(plain))
    assert load_plan(tmp_path / "plain.json").uncertainty.set == "ellipsoid"
    # the set is hashed: a box plan relabelled as an ellipsoid one no longer matches its hash
    (tmp_path / "relabelled.json").write_text(json.dumps(ell))
    with pytest.raises(PlanFileError, match="content_hash"):
        load_plan(tmp_path / "relabelled.json")
    bad = json.loads(box_plan.read_text())
    bad["model"]["uncertainty"]["set"] = "cube"
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(PlanFileError, match=r"model\.uncertainty\.set"):
        load_plan(tmp_path / "bad.json")


def test_an_ellipsoid_plan_has_no_set_key(tmp_path):
    out = tmp_path / "w.json"
    assert main(["plan", str(WINDOW), "--planner", "sarrt", "--seed", "0", "--max-iterations", "400", "-q", "-o", str(out)]) == 0
    assert "set" not in json.loads(out.read_text())["model"]["uncertainty"]


def test_validate_draws_from_the_plans_set_by_default(tmp_path, box_plan):
    report = tmp_path / "r.json"
    args = ["validate", str(box_plan), "--rollouts", "2", "--executor", "serial", "--no-collisions", "--json", str(report)]
    assert main(args) == 0
    assert json.loads(report.read_text())["draws"] == "box"
    assert main(args + ["--draws", "ellipsoid"]) == 0
    assert json.loads(report.read_text())["draws"] == "ellipsoid"


def test_draw_parameters_follows_the_set():
    from flightsamp.sim.draws import draw_parameters

    from flightsamp.dynamics.params import chapter6_uncertainty

    unc = chapter6_uncertainty()
    rng = lambda: np.random.default_rng(5)  # noqa: E731
    np.testing.assert_array_equal(draw_parameters(unc.with_set("box"), rng(), 50, None), unc.sample_box(rng(), 50))
    np.testing.assert_array_equal(draw_parameters(unc, rng(), 50, None), unc.sample_ellipsoid(rng(), 50))
    np.testing.assert_array_equal(draw_parameters(unc.with_set("box"), rng(), 50), unc.sample_ellipsoid(rng(), 50))


def test_the_learned_tube_model_refuses_a_box_closed_loop():
    """The shipped GRU learned ellipsoid tubes: DeepSARRT on a box mission is refused, not fed ellipsoid radii."""
    from flightsamp.dynamics.params import chapter6_uncertainty
    from flightsamp.learning.backend import LearnedTubeBackend, ModelMismatchError
    from flightsamp.systems.quadrotor import quadrotor_lee

    LearnedTubeBackend.load(closed_loop=quadrotor_lee(integrator="euler"), dt_s=0.05)  # the ellipsoid it was trained for loads
    with pytest.raises(ModelMismatchError, match="uncertainty_set"):
        LearnedTubeBackend.load(closed_loop=quadrotor_lee(uncertainty=chapter6_uncertainty().with_set("box"),
                                                                   integrator="euler"), dt_s=0.05)
