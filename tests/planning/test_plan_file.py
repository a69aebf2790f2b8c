"""Plan files are what is flown: one content hash over everything flown or judged, segments that must rebuild the
samples, no non-finite number, no wrong JSON type, no unknown key (``docs/plans.md``, "What load_plan refuses")."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest

from flightsamp.cli import main
from flightsamp.planning.plan_file import (
    MAX_COORD_M,
    SAMPLE_TOLERANCE,
    VERSION,
    PlanFileError,
    content_hash,
    load_plan,
    normalize_plan,
)

WINDOW = "missions/window.toml"


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "window.json"
    assert main(["plan", WINDOW, "--planner", "sarrt", "--seed", "0", "--max-iterations", "400", "-q", "-o", str(out)]) == 0
    return out


@pytest.fixture
def obj(plan_path):
    return json.loads(plan_path.read_text())


def write(tmp_path, o, name="p.json"):
    path = tmp_path / name
    path.write_text(json.dumps(o))  # NaN and Infinity written as the JSON extensions Python reads back
    return path


def reseal(o):
    """The object with the content hash of its (edited) content, as a careful forger would write it."""
    o["content_hash"] = content_hash(normalize_plan(o))
    return o


def refused(tmp_path, o, match):
    path = write(tmp_path, o)
    with pytest.raises(PlanFileError, match=match) as e:
        load_plan(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{path}: "), msg
    return msg


# ------------------------------------------------------------------------------------------- the hash
def test_the_written_hash_is_the_loaded_one_and_a_version_2_file_of_the_same_plan_has_it_too(tmp_path, plan_path, obj):
    assert obj["version"] == VERSION == 3 and len(obj["content_hash"]) == 16
    plan = load_plan(plan_path)
    assert plan.content_hash == obj["content_hash"]
    v2 = dict(obj, version=2)
    del v2["content_hash"]
    assert load_plan(write(tmp_path, v2)).content_hash == plan.content_hash
    # an integer where the writer put a float is the same content
    same = copy.deepcopy(obj)
    same["segments"][0]["t0_s"] = 0
    same["model"]["input_limits"]["u_min"] = [int(x) for x in obj["model"]["input_limits"]["u_min"]]
    assert load_plan(write(tmp_path, same)).content_hash == plan.content_hash


@pytest.mark.parametrize("edit", [
    lambda o: o["segments"][0]["limits"][0].__setitem__(0, o["segments"][0]["limits"][0][0] * 2),  # flown
    lambda o: o["nominal"]["q_n"][5].__setitem__(7, 0.5),                                         # tracking monitor
    lambda o: o["tubes"]["r_q"][5].__setitem__(0, 1.0),                                           # tube checks
    lambda o: o["tubes"]["r_u"][5].__setitem__(0, 1.0),
    lambda o: o["nominal"]["u_n"][5].__setitem__(0, 1.0),
    lambda o: o["model"]["gains"]["k_x"].__setitem__(0, 21.0),                                     # validate's controller
    lambda o: o["model"]["nominal_parameters"].__setitem__("m", 1.2),                             # the model
    lambda o: o["model"]["uncertainty"]["delta"].__setitem__(0, 0.5),
    lambda o: o["model"]["input_limits"]["u_max"].__setitem__(0, 9000.0),
    lambda o: o["model"].__setitem__("integrator", "euler"),
], ids=["segment limits", "q_n", "r_q", "r_u", "u_n", "gains", "nominal parameters", "delta p", "input limits", "integrator"])
def test_the_hash_covers_what_is_flown_or_judged_and_a_version_3_file_must_match_it(tmp_path, obj, edit):
    before = content_hash(normalize_plan(obj))
    edited = copy.deepcopy(obj)
    edit(edited)
    after = content_hash(normalize_plan(edited))
    assert after != before
    msg = refused(tmp_path, edited, "content_hash|disagree")  # the edit is seen (by the rebuild for the segment limits)
    if "content_hash" in msg:
        assert f"the file says {before}, its content hashes to {after}" in msg


def test_the_hash_leaves_out_what_is_neither_flown_nor_judged(obj):
    h = content_hash(normalize_plan(obj))
    other = copy.deepcopy(obj)
    other["stats"]["iterations"] = 1
    other["cost"]["duration_s"] = 99.0
    other["planner"]["seed"] = 7
    other["mission"]["path"] = "elsewhere/window.toml"
    other["robust"] = not obj["robust"]
    assert content_hash(normalize_plan(other)) == h


def test_fly_validate_and_review_print_and_log_the_same_hash(tmp_path, plan_path, obj, capsys):
    from flightsamp.bridge.reference import load_flight_plan

    h = obj["content_hash"]
    assert load_flight_plan(plan_path).hash() == h  # fly's preflight line and its log's plan_hash metadata
    report = tmp_path / "r.json"
    assert main(["validate", str(plan_path), "--rollouts", "1", "--executor", "serial", "--no-collisions", "--json", str(report)]) == 0
    assert f"plan hash {h}" in capsys.readouterr().out
    assert json.loads(report.read_text())["plan_hash"] == h
    assert main(["review", str(plan_path), "-o", str(tmp_path / "p.rrd")]) == 0
    assert f"plan hash {h}" in capsys.readouterr().out
    assert main(["review", str(report), "-o", str(tmp_path / "r.rrd")]) == 0
    assert f"plan hash {h}" in capsys.readouterr().out


# ------------------------------------------------------------------------------- segments vs samples
def test_moving_one_segment_goal_by_0_6_m_is_refused(tmp_path, obj):
    """The segments are flown, the samples validated: a file where they differ is refused, hash or no hash."""
    assert len(obj["segments"]) >= 2
    o = copy.deepcopy(obj)
    o["segments"][1]["goal"][0][0] += 0.6  # and the next segment starts there: the flown path stays continuous
    o["segments"][2]["start"][0][0] += 0.6
    v2 = dict(o, version=2)
    del v2["content_hash"]
    msg = refused(tmp_path, v2, r"segments\[1\]: rebuilds samples .* m away in position .*disagree")
    assert f"tolerance {SAMPLE_TOLERANCE:g}" in msg
    refused(tmp_path, reseal(o), r"segments\[1\]: rebuilds samples")


def test_a_sample_moved_beyond_the_tolerance_is_refused_within_it_accepted(tmp_path, obj):
    o = copy.deepcopy(obj)
    o["samples"]["pos_m"][30][1] += 0.3 * SAMPLE_TOLERANCE
    assert load_plan(write(tmp_path, reseal(o))).desired.samples[30, 1] == o["samples"]["pos_m"][30][1]
    o["samples"]["pos_m"][30][1] += 3 * SAMPLE_TOLERANCE
    refused(tmp_path, reseal(o), r"segments\[\d\]: rebuilds samples")
    o = copy.deepcopy(obj)
    o["samples"]["pos_m"][-1][2] += 0.01  # the goal row: the terminal segment's end
    refused(tmp_path, reseal(o), rf"segments\[{len(obj['segments']) - 1}\]: rebuilds samples")


@pytest.mark.parametrize("edit,match", [
    (lambda o: o["segments"][1].__setitem__("t0_s", o["segments"][1]["t0_s"] + 0.3), r"segments\[1\]\.t0_s: must be first_sample dt"),
    (lambda o: o["segments"][1].__setitem__("first_sample", 3), r"segments\[1\]\.first_sample: must be 20"),
    (lambda o: o["segments"][0].__setitem__("terminal", True), r"segments\[0\]\.terminal: only the last segment is terminal"),
    (lambda o: o["samples"]["t_s"].__setitem__(4, 0.25), r"samples\.t_s\[4\]: sample 4 must be at k dt"),
    (lambda o: o["segments"][-1].__setitem__("n_samples", o["segments"][-1]["n_samples"] + 1), "segments: their samples add up to"),
    (lambda o: o.__setitem__("segments", []), "segments: expected a non-empty array"),
])
def test_inconsistent_segment_bookkeeping_is_refused(tmp_path, obj, edit, match):
    o = copy.deepcopy(obj)
    edit(o)
    refused(tmp_path, o, match)


# ------------------------------------------------------------------------------------ non-finite numbers
@pytest.mark.parametrize("edit,match", [
    (lambda o: o["tubes"].__setitem__("r_q", [[math.nan] * 13 for _ in o["tubes"]["r_q"]]), r"tubes\.r_q\[0\]\[0\]: must be finite, got nan"),
    (lambda o: o["nominal"]["q_n"][3].__setitem__(0, math.inf), r"nominal\.q_n\[3\]\[0\]: must be finite, got inf"),
    (lambda o: o["nominal"]["q_n"][3].__setitem__(6, -math.inf), r"nominal\.q_n\[3\]\[6\]: must be finite"),
    (lambda o: o["samples"]["yaw_rad"].__setitem__(2, math.nan), r"samples\.yaw_rad\[2\]: must be finite"),
    (lambda o: o["model"]["gains"]["k_R"].__setitem__(1, math.nan), r"model\.gains\.k_R\[1\]: must be finite"),
    (lambda o: o["model"].__setitem__("dt_s", math.inf), r"model\.dt_s: must be finite"),
    (lambda o: o["segments"][0]["goal"][1].__setitem__(1, math.nan), r"segments\[0\]\.goal\[1\]\[1\]: must be finite"),
    (lambda o: o["cost"].__setitem__("duration_s", math.nan), r"cost\.duration_s: must be finite"),
    (lambda o: o["tubes"]["r_q"][2].__setitem__(0, -0.1), r"tubes\.r_q\[2\]\[0\]: must be within"),
    (lambda o: o["samples"]["pos_m"][5].__setitem__(0, 1e38), rf"samples\.pos_m\[5\]\[0\]: must be within \[{-MAX_COORD_M}, {MAX_COORD_M}\]"),
], ids=["all-NaN r_q", "inf q_n", "-inf q_n", "NaN yaw", "NaN gain", "inf dt", "NaN segment goal", "NaN cost", "negative r_q",
        "1e38 m sample"])
def test_non_finite_and_out_of_range_numbers_are_refused(tmp_path, obj, edit, match):
    o = copy.deepcopy(obj)
    edit(o)
    refused(tmp_path, o, match)


# ------------------------------------------------------------------------------ types and unknown keys
@pytest.mark.parametrize("edit,match", [
    (lambda o: o.__setitem__("version", True), "version: unsupported version a boolean"),
    (lambda o: o.__setitem__("version", 2.0), "version: unsupported version float 2.0"),
    (lambda o: o["model"].__setitem__("dt_s", "0.05"), r"model\.dt_s: expected a number, got the string '0.05'"),
    (lambda o: o["model"].__setitem__("dt_s", True), r"model\.dt_s: expected a number, got a boolean"),
    (lambda o: o["model"]["gains"]["k_x"].__setitem__(0, "20"), r"model\.gains\.k_x\[0\]: expected a number"),
    (lambda o: o["model"].__setitem__("substeps", 1.0), r"model\.substeps: expected an integer, got float 1.0"),
    (lambda o: o["segments"][0].__setitem__("n_samples", "20"), r"segments\[0\]\.n_samples: expected an integer"),
    (lambda o: o["segments"][0].__setitem__("terminal", 0), r"segments\[0\]\.terminal: expected true or false, got int 0"),
    (lambda o: o.__setitem__("robust", 1), "robust: expected true or false, got int 1"),
    (lambda o: o["mission"].__setitem__("path", 5), r"mission\.path: expected a string, got int 5"),
    (lambda o: o["mission"].__setitem__("path", None), r"mission\.path: expected a string, got null"),
    (lambda o: o["mission"].__setitem__("path", ["missions/window.toml"]), r"mission\.path: expected a string, got an array of 1"),
    (lambda o: o.__setitem__("samples", []), "samples: expected an object, got an array of 0"),
    (lambda o: o["tubes"].__setitem__("r_q", o["tubes"]["r_q"][:-1]), r"tubes\.r_q: expected \d+ elements"),
    (lambda o: o["model"]["uncertainty"]["names"].__setitem__(0, "mass"), r"model\.uncertainty\.names\[0\]: must be one of"),
    (lambda o: o.__setitem__("extra", 1), "extra: unknown key"),
    (lambda o: o["model"].__setitem__("mass", 1.0), r"model\.mass: unknown key"),
    (lambda o: o["segments"][2].__setitem__("speed", 1.0), r"segments\[2\]\.speed: unknown key"),
    (lambda o: o["segments"][0]["cuts"][0].__setitem__("exact", True), r"segments\[0\]\.cuts\[0\]\.exact: unknown key"),
    (lambda o: o.pop("tubes"), "tubes: missing"),
    (lambda o: o.pop("content_hash"), "content_hash: missing"),
    (lambda o: o.__setitem__("content_hash", "XYZ"), "content_hash: expected 16 lowercase hex digits"),
])
def test_wrong_json_types_and_unknown_keys_are_refused(tmp_path, obj, edit, match):
    o = copy.deepcopy(obj)
    edit(o)
    refused(tmp_path, o, match)


# ------------------------------------------------------------------------- numbers and depth no reader holds
def test_huge_integers_and_deep_nesting_are_refused_in_one_line(tmp_path, obj):
    text = json.dumps(obj, separators=(",", ":"))
    big = "9" * 400
    cases = {
        '"seed":0': (f'"seed":{big}', r"planner\.seed: must be an integer in \[0, 18446744073709551615\], got a 400-digit integer"),
        '"substeps":1': (f'"substeps":{big}', r"model\.substeps: must be an integer in \[1, 1000\], got a 400-digit integer"),
        '"dt_s":0.05': (f'"dt_s":{big}', r"model\.dt_s: number out of range \(a 400-digit integer\)"),
    }
    for old, (new, match) in cases.items():
        assert old in text
        (tmp_path / "p.json").write_text(text.replace(old, new, 1))
        with pytest.raises(PlanFileError, match=match):
            load_plan(tmp_path / "p.json")
    for raw, match in ((text.replace('"substeps":1', '"substeps":1' + "0" * 5000, 1), "not a plan file: Exceeds the limit"),
                       ("[" * 100_000 + "]" * 100_000, "not a plan file: JSON nested too deeply"),
                       ("[1, 2]", r"\(top level\): expected a plan object"), ("", "not a plan file")):
        (tmp_path / "p.json").write_text(raw)
        with pytest.raises(PlanFileError, match=match):
            load_plan(tmp_path / "p.json")
    o = copy.deepcopy(obj)
    o["stats"]["deep"] = json.loads("[" * 40 + "]" * 40)
    refused(tmp_path, o, r"stats\.deep(\[0\])+: nested deeper than 32 levels")
    o = copy.deepcopy(obj)
    o["planner"]["options"]["x"] = 10**30
    refused(tmp_path, o, r"planner\.options\.x: must be an integer in")


@pytest.mark.parametrize("command", [["validate", "{p}", "--executor", "serial"], ["review", "{p}", "-o", "{d}/x.rrd"], ["fly", "{p}"]])
def test_the_commands_exit_2_with_one_line_on_a_bad_plan(tmp_path, obj, command, capsys):
    bad = [dict(obj, version=True), dict(obj, mission=dict(obj["mission"], path=5))]
    o = copy.deepcopy(obj)
    o["tubes"]["r_q"] = [[math.nan] * 13 for _ in o["tubes"]["r_q"]]
    bad.append(o)
    for b in bad:
        p = write(tmp_path, b)
        assert main([a.format(p=p, d=tmp_path) for a in command]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err


def test_the_logged_mission_hash_is_of_the_bytes_the_plan_loaded(tmp_path, obj):
    """fly's log names the mission by the hash of the bytes load_flight_plan parsed: an edit of the file after the
    plan was loaded does not change it."""
    import hashlib

    from flightsamp.bridge.reference import load_flight_plan
    from flightsamp.cli.fly import _mission_metadata

    mission = tmp_path / "window.toml"
    original = Path(WINDOW).read_bytes()
    mission.write_bytes(original)
    o = copy.deepcopy(obj)
    o["mission"]["path"] = str(mission)
    plan = load_flight_plan(write(tmp_path, o))
    assert plan.mission is not None and plan.mission.name == "window"
    mission.write_bytes(original + b"\n# edited after the plan was loaded\n")
    meta = _mission_metadata(plan)
    assert meta["mission_sha256"] == hashlib.sha256(original).hexdigest()
    assert Path(meta["mission"]) == mission.resolve()
