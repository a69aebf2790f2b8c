"""A rerun recording (.rrd) of a flight, a plan or a Monte Carlo report, with a blueprint, written headless.

Entities (timeline ``t``: s from the flight's origin):

- ``world/obstacles`` (Boxes3D), ``world/rings`` (LineStrips3D): the mission.
- ``world/plan/desired``, ``world/plan/nominal`` (paths), ``world/plan/tube`` (Ellipsoids3D with half sizes r_pos
  along the nominal path), ``world/flight/mocap_path``, ``world/flight/state_path``.
- ``world/flight/mocap``, ``world/flight/desired`` (Points3D over time), ``world/flight/body`` (Transform3D of
  the state estimate with a box).
- ``error/{x,y,z}/deviation`` (measured − nominal), ``error/{x,y,z}/upper`` (+r), ``error/{x,y,z}/lower`` (−r).
- ``inputs/u{1..4}/flown``, ``inputs/u{i}/nominal``, ``inputs/u{i}/upper`` (u_n + r_u), ``inputs/u{i}/lower``, ``inputs/u_max``, ``inputs/u_min``.
- ``events`` (TextLog), ``report`` (TextDocument: conformance or Monte Carlo summary).
- Monte Carlo reports (:func:`monte_carlo_input`, with the report's ``.rollouts.npz`` sidecar): ``world/rollouts/success``,
  ``world/rollouts/failure`` (LineStrips3D, one strip per kept rollout), ``world/rollouts/points`` (Points3D of every
  kept rollout at each time, green or red), ``world/plan/desired``, ``world/plan/nominal`` (the simulated nominal
  rollout), ``ratio/{x,y,z}/max`` (max over the rollouts of |Δ|/r per axis) and ``ratio/{x,y,z}/edge`` (1.0).

Bulk data go through ``rr.send_columns`` (one call per entity, not one ``rr.log`` per sample).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

AXES = ("x", "y", "z")


@dataclass
class ReviewInput:
    """What a recording shows; every part is optional.

    flight : Flight or None.
    desired : DesiredTrajectory or None (default: the flight's).
    tubes : dict with ``time_s`` (N,), ``q_n`` (N, 13), ``r_q`` (N, 13), optionally ``u_n``, ``r_u`` (N, 4); or None.
    mission : Mission or None.
    u_min, u_max : input limits (4,) or None.
    text : markdown shown in the ``report`` view (conformance, Monte Carlo summary).
    rollouts : (K, T, 3) positions, m (K, T, 2 for a planar robot, shown at z = 0), with ``rollout_time_s`` (T,), s,
        and ``rollout_success`` (K,) bool, or None.
    strips : {name: (N, 3) positions, m} shown as ``world/plan/<name>`` paths, or None.
    ratios : ``{"time_s": (N,), "ratio_max": (N, n_c), "components": [...]}`` (|Δ|/r over time), or None.
    """

    flight: object = None
    desired: object = None
    tubes: dict | None = None
    mission: object = None
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    text: str = ""
    rollouts: np.ndarray | None = None
    rollout_time_s: np.ndarray | None = None
    name: str = "flightsamp"
    rollout_success: np.ndarray | None = None
    strips: dict | None = None
    ratios: dict | None = None


def blueprint(has_inputs: bool = True, has_error: bool = True, has_ratio: bool = False):
    """3D world on the left; position error vs tube radius, |Δ|/r per axis and inputs vs limits on the right."""
    import rerun.blueprint as rrb

    right = [rrb.TimeSeriesView(origin="/error", name="position error vs tube radius [m]")] if has_error else []
    if has_ratio:
        right.append(rrb.TimeSeriesView(origin="/ratio", name="|Δ|/r per axis (1 = tube edge)"))
    if has_inputs:
        right.append(rrb.TimeSeriesView(origin="/inputs", name="inputs vs limits"))
    right.append(rrb.Tabs(rrb.TextDocumentView(origin="/report", name="report"), rrb.TextLogView(origin="/events", name="events")))
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Spatial3DView(origin="/world", name="world"), rrb.Vertical(*right), column_shares=[3, 2]),
        collapse_panels=True,
    )


def _strip(rec, rr, path: str, pts: np.ndarray, color, radius: float = 0.005) -> None:
    pts = np.asarray(pts, dtype=np.float32)
    if len(pts) >= 2:
        rec.log(path, rr.LineStrips3D([pts], colors=[color], radii=[radius]), static=True)


def _scalars(rec, rr, path: str, t: np.ndarray, v: np.ndarray, color=None, name: str | None = None, width: float = 1.0) -> None:
    v = np.asarray(v, dtype=np.float64)
    m = np.isfinite(v)
    if not m.any():
        return
    rec.log(path, rr.SeriesLines(colors=[color] if color is not None else None, names=[name] if name else None, widths=[width]), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn("t", duration=np.asarray(t, dtype=np.float64)[m])], columns=rr.Scalars.columns(scalars=v[m]))


def write_review(inp: ReviewInput, out_path, spawn: bool = False,
                 on_section: Callable[[int, int, str], None] | None = None) -> dict:
    """Build the recording and save it to ``out_path`` (.rrd); ``spawn`` also opens a viewer. Returns counts.

    ``on_section(done, total, name)``, when given, is called after each section of the recording is logged ("scene",
    "desired", "tubes", "flight", "input limits", "rollouts", "plan strips", "ratios", "report": those the input has),
    with the sections done so far and their number, e.g. to draw a progress bar; it prints nothing itself."""
    import rerun as rr

    flight = inp.flight
    desired = inp.desired if inp.desired is not None else (flight.desired if flight is not None else None)
    has_inputs = (flight is not None and flight.motors is not None) or (inp.tubes is not None and "u_n" in inp.tubes)
    rec = rr.RecordingStream("flightsamp_review")
    bp = blueprint(has_inputs, has_error=flight is not None or inp.tubes is not None or inp.ratios is None,
                   has_ratio=inp.ratios is not None)
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(out_path), default_blueprint=bp)
    counts = {"columns": 0}
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    tubes = inp.tubes

    def rollouts() -> None:
        counts["columns"] += _rollouts(rec, rr, inp)

    def strips() -> None:
        for name, pts in (inp.strips or {}).items():
            _strip(rec, rr, f"world/plan/{name}", _xyz(pts), STRIP_COLORS.get(name, (200, 200, 200)), 0.004)

    def report() -> None:
        rec.log("report", rr.TextDocument(inp.text or f"# {inp.name}", media_type=rr.MediaType.MARKDOWN), static=True)

    sections = [(name, fn) for name, present, fn in (
        ("scene", inp.mission is not None, lambda: _log_scene(rec, rr, inp.mission, counts)),
        ("desired", desired is not None, lambda: _log_desired(rec, rr, desired, counts)),
        ("tubes", tubes is not None, lambda: _log_tubes(rec, rr, tubes, counts)),
        ("flight", flight is not None, lambda: _log_flight(rec, rr, flight, tubes, desired, counts)),
        ("input limits", has_inputs, lambda: _log_input_limits(rec, rr, inp, desired)),
        ("rollouts", inp.rollouts is not None and len(inp.rollouts) > 0, rollouts),
        ("plan strips", bool(inp.strips), strips),
        ("ratios", inp.ratios is not None, lambda: _log_ratios(rec, rr, inp.ratios, counts)),
        ("report", True, report),
    ) if present]
    for done, (name, fn) in enumerate(sections, 1):   # the order of the recording's sections is fixed
        fn()
        if on_section is not None:
            on_section(done, len(sections), name)
    rec.flush()
    if spawn:
        rr.spawn(recording=rec, default_blueprint=bp)
    rec.disconnect()
    counts["bytes"] = Path(out_path).stat().st_size
    return counts


def _log_scene(rec, rr, mission, counts: dict) -> None:
    """The mission's obstacles (boxes) and rings, static, in ``world`` (ENU, m)."""
    from flightsamp.logs.scene import mission_boxes, ring_circles

    boxes = mission_boxes(mission)
    if boxes:
        q = np.array([b[3] for b in boxes])
        rec.log("world/obstacles", rr.Boxes3D(centers=[b[1] for b in boxes], half_sizes=[b[2] for b in boxes],
                                               quaternions=[rr.Quaternion(xyzw=[x, y, z, w]) for w, x, y, z in q],
                                               colors=[(150, 150, 165, 160)] * len(boxes), labels=[b[0] for b in boxes],
                                               show_labels=False), static=True)
    rings = ring_circles(mission)
    if rings:
        rec.log("world/rings", rr.LineStrips3D([r[1] for r in rings], colors=[(255, 128, 0)], radii=[0.004],
                                                labels=[r[0] for r in rings]), static=True)
    counts["obstacles"] = len(boxes)


def _log_desired(rec, rr, desired, counts: dict) -> None:
    """The desired path (static strip) and the desired position over time."""
    _strip(rec, rr, "world/plan/desired", desired["pos"], (255, 170, 0))
    t_d = desired.time_s
    rec.send_columns("world/flight/desired", indexes=[rr.TimeColumn("t", duration=t_d)],
                     columns=rr.Points3D.columns(positions=desired["pos"]).partition([1] * len(t_d)))
    rec.log("world/flight/desired", rr.Points3D.from_fields(radii=[0.02], colors=[(255, 170, 0)]), static=True)
    counts["columns"] += 1


def _log_tubes(rec, rr, tubes: dict, counts: dict) -> None:
    """The nominal path, tube ellipsoids (every ≈ 1/400 of the samples), ±r per axis, and the nominal inputs ± r_u."""
    tt, qn, rq = tubes["time_s"], tubes["q_n"], tubes["r_q"]
    _strip(rec, rr, "world/plan/nominal", qn[:, :3], (60, 160, 255), 0.003)
    step = max(1, len(tt) // 400)
    idx = np.arange(0, len(tt), step)
    rec.log("world/plan/tube", rr.Ellipsoids3D(centers=qn[idx, :3], half_sizes=np.maximum(rq[idx, :3], 1e-3),
                                                colors=[(60, 160, 255, 60)]), static=True)
    for i, ax in enumerate(AXES):
        _scalars(rec, rr, f"error/{ax}/upper", tt, rq[:, i], (60, 160, 255), f"+r_{ax}")
        _scalars(rec, rr, f"error/{ax}/lower", tt, -rq[:, i], (60, 160, 255), f"-r_{ax}")
        counts["columns"] += 2
    if "u_n" in tubes and tubes.get("u_n") is not None:
        un, ru = tubes["u_n"], tubes.get("r_u")
        for i in range(un.shape[1]):
            _scalars(rec, rr, f"inputs/u{i + 1}/nominal", tt, un[:, i], (60, 160, 255), f"u{i + 1} nominal")
            if ru is not None:
                _scalars(rec, rr, f"inputs/u{i + 1}/upper", tt, un[:, i] + ru[:, i], (120, 190, 255), f"u{i + 1} + r_u")
                _scalars(rec, rr, f"inputs/u{i + 1}/lower", tt, un[:, i] - ru[:, i], (120, 190, 255), f"u{i + 1} - r_u")
            counts["columns"] += 3


def _log_flight(rec, rr, flight, tubes, desired, counts: dict) -> None:
    """The flown paths, mocap points, body boxes, the deviation from the reference per axis, motors and events."""
    for name, s, color in (("mocap", flight.mocap, (40, 200, 80)), ("state", flight.state, (200, 60, 200))):
        if s is None or not len(s):
            continue
        _strip(rec, rr, f"world/flight/{name}_path", s["pos"], color, 0.003)
    if flight.mocap is not None and len(flight.mocap):
        m = flight.mocap
        rec.log("world/flight/mocap", rr.Points3D.from_fields(radii=[0.025], colors=[(40, 200, 80)]), static=True)
        rec.send_columns("world/flight/mocap", indexes=[rr.TimeColumn("t", duration=m.time_s)],
                         columns=rr.Points3D.columns(positions=m["pos"]).partition([1] * len(m)))
        counts["columns"] += 1
    if flight.state is not None and len(flight.state):
        s = flight.state
        q = s["quat"]
        rec.log("world/flight/body", rr.Boxes3D(half_sizes=[[0.25, 0.25, 0.05]], colors=[(200, 60, 200, 120)]), static=True)
        rec.send_columns("world/flight/body", indexes=[rr.TimeColumn("t", duration=s.time_s)],
                         columns=rr.Transform3D.columns(translation=s["pos"], quaternion=np.column_stack([q[:, 1:], q[:, :1]])))
        counts["columns"] += 1
    meas = flight.mocap if flight.mocap is not None and len(flight.mocap) else flight.state
    if meas is not None and len(meas) and (tubes is not None or desired is not None):
        if tubes is not None:
            ref_t, ref = tubes["time_s"], tubes["q_n"][:, :3]
        else:
            ref_t, ref = desired.time_s, desired["pos"]
        msk = (meas.time_s >= ref_t[0]) & (meas.time_s <= ref_t[-1])
        t = meas.time_s[msk]
        for i, ax in enumerate(AXES):
            dev = meas["pos"][msk, i] - np.interp(t, ref_t, ref[:, i])
            _scalars(rec, rr, f"error/{ax}/deviation", t, dev, (40, 200, 80), f"Δ{ax}", 1.5)
            counts["columns"] += 1
    if flight.motors is not None and len(flight.motors):
        mo = flight.motors
        for i in range(mo["u"].shape[1]):
            _scalars(rec, rr, f"inputs/u{i + 1}/flown", mo.time_s, mo["u"][:, i], None, f"u{i + 1} flown")
            counts["columns"] += 1
    if flight.events:
        rec.send_columns("events", indexes=[rr.TimeColumn("t", duration=[e[0] for e in flight.events])],
                         columns=rr.TextLog.columns(text=[e[2] for e in flight.events], level=[e[1] for e in flight.events]))


def _log_input_limits(rec, rr, inp: ReviewInput, desired) -> None:
    """``u_max``/``u_min`` as horizontal lines over the reviewed span."""
    t0, t1 = _span(inp, desired)
    for lim, name in ((inp.u_max, "u_max"), (inp.u_min, "u_min")):
        if lim is not None:
            v = float(np.max(lim)) if name == "u_max" else float(np.min(lim))
            _scalars(rec, rr, f"inputs/{name}", np.array([t0, t1]), np.array([v, v]), (230, 40, 40), name, 2.0)


def _log_ratios(rec, rr, ratios: dict, counts: dict) -> None:
    """max |Δ|/r per tube component over time, with the tube edge (1.0)."""
    rt, ratio = np.asarray(ratios["time_s"], dtype=float), np.asarray(ratios["ratio_max"], dtype=float)
    for i, c in enumerate(ratios["components"]):
        _scalars(rec, rr, f"ratio/{c}/max", rt, ratio[:, i], (230, 40, 40), f"max |Δ{c}|/r", 1.5)
        _scalars(rec, rr, f"ratio/{c}/edge", rt[[0, -1]], np.ones(2), (0, 0, 0), "tube edge", 1.0)
        counts["columns"] += 2


ROLLOUT_COLORS = {True: (40, 180, 80), False: (230, 40, 40)}
STRIP_COLORS = {"desired": (255, 170, 0), "nominal": (60, 160, 255)}


def _xyz(p) -> np.ndarray:
    """Positions (…, 3) float32; planar (…, 2) ones at z = 0."""
    p = np.asarray(p, dtype=np.float32)
    return p if p.shape[-1] == 3 else np.concatenate([p, np.zeros((*p.shape[:-1], 1), dtype=np.float32)], axis=-1)


def _rollouts(rec, rr, inp: ReviewInput) -> int:
    """The Monte Carlo rollouts: static strips (success, failure) and their positions over time (one send_columns)."""
    R = _xyz(inp.rollouts)
    ok = np.ones(len(R), dtype=bool) if inp.rollout_success is None else np.asarray(inp.rollout_success, dtype=bool)
    for name, sel in (("success", ok), ("failure", ~ok)):
        strips = [r[np.all(np.isfinite(r), axis=1)] for r in R[sel]]
        strips = [r for r in strips if len(r) >= 2]
        if strips:
            color = ROLLOUT_COLORS[name == "success"]
            rec.log(f"world/rollouts/{name}", rr.LineStrips3D(strips, colors=[(*color, 110)], radii=[0.002]), static=True)
    if inp.rollout_time_s is None:
        return 0
    t = np.asarray(inp.rollout_time_s, dtype=np.float64)
    per_t = np.transpose(R, (1, 0, 2))                                  # (T, K, 3)
    fin = np.all(np.isfinite(per_t), axis=2)                            # diverged rollouts leave the view
    colors = np.array([ROLLOUT_COLORS[bool(b)] for b in ok], dtype=np.uint8)
    pos = per_t[fin]
    cols = np.broadcast_to(colors[None], (len(t), len(R), 3))[fin]
    rec.log("world/rollouts/points", rr.Points3D.from_fields(radii=[0.015]), static=True)
    rec.send_columns("world/rollouts/points", indexes=[rr.TimeColumn("t", duration=t)],
                     columns=rr.Points3D.columns(positions=pos, colors=cols).partition(fin.sum(axis=1).tolist()))
    return 1


def _span(inp: ReviewInput, desired) -> tuple[float, float]:
    if inp.flight is not None:
        return inp.flight.time_span_s
    if desired is not None:
        return float(desired.time_s[0]), float(desired.time_s[-1])
    return 0.0, 1.0


# ------------------------------------------------------------------------------------------- inputs
def tubes_dict(res) -> dict:
    """A TubeResult (or a plan's arrays) as the ``tubes`` mapping of :class:`ReviewInput`."""
    return {"time_s": res.time_s, "q_n": res.q_n, "r_q": res.r_q, "u_n": res.u_n, "r_u": res.r_u}


def conformance_markdown(c) -> str:
    d = c.to_dict()
    lines = [f"# Tube conformance: {d['flight']}", "", f"measured: {d['measured']}, tubes: {d['tube_source']}, {d['n_samples']} samples", "",
             "| axis | inside | max r (m) | RMS Δ (m) |", "|---|---|---|---|"]
    for ax in AXES:
        lines.append(f"| {ax} | {100 * d['share_inside'][ax]:.1f} % | {d['max_radius_m'][ax]:.4f} | {d['rms_deviation_m'][ax]:.4f} |")
    lines += ["", f"all axes inside: {100 * d['share_inside_all']:.1f} %", "",
              f"worst |Δ|/r: {d['worst_ratio']:.2f} ({d['worst_ratio_axis']}, t = {d['worst_ratio_time_s']:.2f} s)", "",
              "first exit: " + ("never" if d["first_exit_time_s"] is None else f"{d['first_exit_time_s']:.3f} s")]
    return "\n".join(lines)


def monte_carlo_markdown(summary: dict) -> str:
    """The report as markdown: success with its interval, the warnings, then every scalar key."""
    lines = ["# Monte Carlo report", ""]
    ci = summary.get("success_ci")
    if isinstance(ci, dict) and {"lower", "upper", "level"} <= ci.keys():
        lines += [f"**success {100 * summary['success_rate']:.1f} %** ({ci.get('successes')}/{ci.get('n')}, "
                  f"{100 * ci['level']:g} % Clopper–Pearson interval {100 * ci['lower']:.1f}–{100 * ci['upper']:.1f} %)", ""]
    for w in summary.get("warnings", []) or []:
        lines += [f"> **WARNING**: {w}", ""]
    lines += ["| key | value |", "|---|---|"]
    for k, v in summary.items():
        if isinstance(v, int | float | str | bool) or v is None:
            lines.append(f"| {k} | {v} |")
    return "\n".join(lines)


def _existing(path, folder: Path) -> Path | None:
    """``path`` as given, or relative to ``folder``, when it is a file."""
    if not path:
        return None
    for p in (Path(path), folder / path):
        if p.is_file():
            return p
    return None


def monte_carlo_input(report_path, summary: dict, mission=None, *, rollouts) -> ReviewInput:
    """What a review of a Monte Carlo report (``flightsamp validate --json``) shows: its summary, and from its
    ``rollouts_file`` sidecar (docs/validate.md) the kept rollouts, the desired path, the nominal rollout and the
    per-axis |Δ|/r; the world from ``mission``, else the report's ``mission_path`` (as written, or relative to the
    report's folder) when the file exists. Without the sidecar only the text. ``rollouts`` reads the sidecar: an object
    with ``rollouts_path(report_path) -> Path`` and ``load_rollouts(path) -> dict`` (the simulator's :mod:`flightsamp.sim.report`,
    passed in by the CLI so that the logs package does not import the simulator)."""
    load_rollouts, rollouts_path = rollouts.load_rollouts, rollouts.rollouts_path
    folder = Path(report_path).resolve().parent
    if mission is None and (mp := _existing(summary.get("mission_path"), folder)) is not None:
        from flightsamp.worlds import load_mission

        mission = load_mission(mp, check_collisions=False)
    inp = ReviewInput(mission=mission, text=monte_carlo_markdown(summary), name=Path(report_path).stem)
    side = _existing(summary.get("rollouts_file"), folder)
    if side is None and summary.get("rollouts_file") is None and rollouts_path(report_path).is_file():
        side = rollouts_path(report_path)
    if side is None:
        if summary.get("rollouts_file"):
            log.warning("%s: its rollouts file %s is missing: text only", report_path, summary["rollouts_file"])
        return inp
    z = load_rollouts(side)
    inp.rollouts, inp.rollout_time_s, inp.rollout_success = z["paths"], z["path_time_s"], z["path_success"]
    inp.strips = {"desired": z["desired_pos"], "nominal": z["nominal_pos"]}
    if z["ratio_max"].shape[1]:
        inp.ratios = {"time_s": z["time_s"], "ratio_max": z["ratio_max"], "components": [str(c) for c in z["tube_components"]]}
    return inp
