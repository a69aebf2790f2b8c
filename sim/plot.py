"""Plots of a validation report (the only matplotlib importer of ``sim``).

:func:`figure_report` (written by :func:`plot_report`):

- left, top: the world seen from above (obstacle footprints, rings) with the rollouts in green (success) or red
  (failure), the desired path in black, start and goal markers and the goal tolerance, like thesis Figs. 4.6/6.3;
- left, bottom (quadrotor): the x–z side view of the obstacles the desired path crosses in the top view (the window's
  bars above and below its opening, the floor; not the posts beside the path), with the rollouts' x–z;
- right, per tube component: the largest |Δq_i| / r_q,i over the rollouts against time with the tube edge 1.0, and
  the radius r_q,i (mm, right axis): a ratio shows violations at tiny radii that deviations in metres hide;
- the title: success rate with its confidence interval; the report's warnings (rollouts leaving their tubes, a
  sequential budget spent) in red above the panels.

Units: m (world ENU) on the maps, s on time axes, the ratio is dimensionless. Differential-drive reports have no
side view (their rollouts are planar paths).
"""

from __future__ import annotations

import numpy as np

from flightsamp.worlds.geometry import Box, aabb, rpy_matrix

#: colours of the plot (matplotlib names)
COLORS = {"success": "tab:green", "failure": "tab:red", "desired": "black", "nominal": "tab:blue", "obstacle": "0.6",
          "ring": "tab:orange", "start": "tab:blue", "goal": "gold", "ratio": "tab:red", "radius": "0.45"}


def footprint(shape) -> np.ndarray:
    """Outline (K, 2) of a shape seen from above, m (world ENU x, y): the convex hull of a box's corners (yawed
    boxes of the diff-drive worlds drawn as they are), the bounding rectangle of other shapes."""
    lo, hi = aabb(shape)
    if not isinstance(shape, Box):
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    half = 0.5 * np.asarray(shape.size_m, dtype=float)
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    pts = (np.asarray(shape.center_m, dtype=float) + (signs * half) @ rpy_matrix(shape.rpy_rad).T)[:, :2]
    pts = np.unique(np.round(pts, 12), axis=0)  # sorted by x, then y: Andrew's monotone chain
    cross = lambda o, a, b: (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])  # noqa: E731
    hull = []
    for seq in (pts, pts[::-1]):
        part = []
        for q in seq:
            while len(part) >= 2 and cross(part[-2], part[-1], q) <= 0:
                part.pop()
            part.append(q)
        hull.extend(part[:-1])
    return np.array(hull)


def path_obstacles(mission, desired_pos: np.ndarray, step_m: float = 0.01) -> list:
    """The obstacles of ``mission`` whose top-view bounding rectangle contains a point of the desired path (positions
    (N, 2 or 3), m, resampled every ``step_m`` so thin walls are not stepped over): those a side view along the path
    shows (the bars above and below a window; not the posts beside the opening)."""
    p = np.asarray(desired_pos, dtype=float)[:, :2]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] > 0:
        t = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step_m)) + 1))
        p = np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])
    out = []
    for o in mission.obstacles_with_rings():
        lo, hi = aabb(o)
        if np.any((p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])):
            out.append(o)
    return out


def _ci_text(d: dict) -> str:
    return f"{100 * d['level']:g} % CI {100 * d['lower']:.1f}–{100 * d['upper']:.1f} %"


def _top_view(ax, report, mission, lo_w, hi_w) -> None:
    """The top view (x–y, ENU m): obstacles and rings, the rollouts' paths (success/failure), the desired path, start,
    goal and its tolerance; the figure's legend below the maps."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch, Polygon

    s = report.summary
    ceiling = hi_w[2] if len(hi_w) > 2 else np.inf  # planar worlds: no ceiling
    for o in mission.obstacles_with_rings():
        lo, hi = aabb(o)
        if hi[2] - lo[2] > 0 and lo[2] < ceiling and (hi[0] - lo[0]) * (hi[1] - lo[1]) < 10:
            ax.add_patch(Polygon(footprint(o), closed=True, color=COLORS["obstacle"], alpha=0.6, lw=0))
    for r in mission.rings:
        ax.plot(*r.center_m[:2], "o", color=COLORS["ring"], ms=6)
    for p, ok in zip(report.paths, report.path_success):
        good = np.isfinite(p[:, 0])
        ax.plot(p[good, 0], p[good, 1], color=COLORS["success" if ok else "failure"], lw=0.6, alpha=0.5)
    d = report.desired_pos
    ax.plot(d[:, 0], d[:, 1], color=COLORS["desired"], lw=1.5)
    ax.plot(*d[0, :2], "^", color=COLORS["start"], ms=10, mec="k", zorder=5)
    ax.plot(*d[-1, :2], "*", color=COLORS["goal"], ms=16, mec="k", zorder=5)
    tol = s.get("goal_tolerance_m")
    if tol:
        ax.add_patch(Circle(d[-1, :2], tol, fill=False, ec="k", lw=0.8, ls=":"))
    ax.set_xlim(lo_w[0] - 0.5, hi_w[0] + 0.5)
    ax.set_ylim(lo_w[1] - 0.5, hi_w[1] + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, ENU)")
    ax.set_ylabel("y (m, ENU)")
    ax.set_title("top view")
    n_fail = int(np.sum(~np.asarray(report.path_success, dtype=bool)))
    handles = [Line2D([], [], color=COLORS["desired"], lw=1.5, label="desired path"),
               Line2D([], [], color=COLORS["success"], lw=1, label=f"rollout, success ({len(report.paths) - n_fail} shown)"),
               Line2D([], [], color=COLORS["failure"], lw=1, label=f"rollout, failure ({n_fail} shown)"),
               Line2D([], [], marker="^", ls="", color=COLORS["start"], mec="k", ms=9, label="start"),
               Line2D([], [], marker="*", ls="", color=COLORS["goal"], mec="k", ms=13,
                      label="goal" + (f" (tolerance {100 * tol:.0f} cm)" if tol else "")),
               Patch(color=COLORS["obstacle"], alpha=0.6, label="obstacle")]
    if mission.rings:
        handles.append(Line2D([], [], marker="o", ls="", color=COLORS["ring"], label="ring"))
    # below the maps, so it hides no start, goal or path
    ax.figure.legend(handles=handles, fontsize=8, loc="lower center", ncol=4, bbox_to_anchor=(0.3, 0.005), framealpha=0.85)



def _side_view(side, report, mission, lo_w, hi_w) -> None:
    """The side view (x–z, ENU m) of the obstacles the desired path crosses from above, with the paths."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    d = report.desired_pos
    for o in path_obstacles(mission, d):
        lo, hi = aabb(o)
        side.add_patch(Rectangle((lo[0], lo[2]), hi[0] - lo[0], hi[2] - lo[2], color=COLORS["obstacle"], alpha=0.6, lw=0,
                                 label=getattr(o, "name", "obstacle")))
    for r in mission.rings:
        side.plot(r.center_m[0], r.center_m[2], "o", color=COLORS["ring"], ms=6)
    for p, ok in zip(report.paths, report.path_success):
        good = np.isfinite(p[:, 0])
        side.plot(p[good, 0], p[good, 2], color=COLORS["success" if ok else "failure"], lw=0.6, alpha=0.5)
    side.plot(d[:, 0], d[:, 2], color=COLORS["desired"], lw=1.5, label="desired path")
    side.plot(d[0, 0], d[0, 2], "^", color=COLORS["start"], ms=10, mec="k", zorder=5, label="start")
    side.plot(d[-1, 0], d[-1, 2], "*", color=COLORS["goal"], ms=16, mec="k", zorder=5, label="goal")
    side.set_ylim(lo_w[2] - 0.1, hi_w[2] + 0.3)
    side.set_aspect("equal")
    side.set_xlabel("x (m, ENU)")
    side.set_ylabel("z (m, ENU)")
    side.set_title("side view (x–z) of the obstacles the path crosses from above")
    side.legend(handles=[Line2D([], [], color=COLORS["desired"], lw=1.5, label="desired path"),
                         Patch(color=COLORS["obstacle"], alpha=0.6, label="obstacle on the path (section)")],
                fontsize=8, loc="upper left", framealpha=0.85)



def _ratio_panels(fig, gs, report, n_c: int) -> None:
    """One panel per tube component: max over rollouts of |Δ|/r against time (s), the tube edge, the radius (mm, right
    axis); a note where the plan carries no tubes."""
    t = report.time_s
    for i in range(n_c):
        a = fig.add_subplot(gs[i, 1], label=f"ratio {report.tube_components[i]}")
        ratio = np.asarray(report.ratio_max[:, i], dtype=float)
        shown = np.where(np.isfinite(ratio), ratio, np.nan)
        a.plot(t, shown, color=COLORS["ratio"], lw=1.2, label="max over rollouts of |Δ|/r")
        a.axhline(1.0, color="k", ls="--", lw=1.0, label="tube edge |Δ| = r")
        over = shown > 1.0
        if np.any(over):
            a.fill_between(t, 1.0, shown, where=over, color=COLORS["ratio"], alpha=0.3, label="outside the tube")
        elif i == 0:
            a.fill_between([], [], [], color=COLORS["ratio"], alpha=0.3, label="outside the tube")   # for the legend
        peak = np.nanmax(shown) if np.any(np.isfinite(shown)) else 1.0
        a.set_ylim(0.0, max(1.25, 1.1 * min(peak, 10.0)))
        a.set_ylabel(f"|Δ{report.tube_components[i]}| / r (–)")
        if report.tube is not None:
            b = a.twinx()
            b.plot(t, 1e3 * report.tube[:, i], color=COLORS["radius"], ls=":", lw=1.0)
            b.set_ylabel(f"r_{report.tube_components[i]} (mm)", color=COLORS["radius"])
            b.tick_params(axis="y", colors=COLORS["radius"])
            b.set_ylim(bottom=0.0)
            a.plot([], [], color=COLORS["radius"], ls=":", label="tube radius r (mm, right)")
        if i == 0:
            a.legend(fontsize=8, loc="lower right", framealpha=0.85)
            a.set_title("deviation from the nominal rollout over the tube radius")
        if i < n_c - 1:
            a.tick_params(labelbottom=False)
        else:
            a.set_xlabel("t (s)")
    if n_c == 0:
        a = fig.add_subplot(gs[0, 1], label="no tubes")
        a.text(0.5, 0.5, "the plan carries no tubes", ha="center", va="center", transform=a.transAxes)
        a.set_axis_off()



def _title(fig, s: dict, warnings: list) -> None:
    """The figure's title (mission, rollouts, success rate and its CI, tube coverage) and the report's warnings."""
    ci = s.get("success_ci")
    title = f"{s['mission']}: {s['rollouts']} rollouts, success {100 * s['success_rate']:.1f} %"
    if ci:
        title += f" ({ci['successes']}/{ci['n']}, {_ci_text(ci)})"
    if s.get("tube_coverage") is not None:
        title += f"; inside the tubes {100 * s['tube_coverage']:.1f} %"
    fig.suptitle(title, fontsize=13, y=0.985)
    for j, w in enumerate(warnings):
        fig.text(0.5, 0.95 - 0.03 * j, "WARNING: " + w, ha="center", va="top", color="white", fontsize=10, fontweight="bold",
                 bbox={"facecolor": "tab:red", "edgecolor": "none", "pad": 4}, gid="warning")


def figure_report(report, mission):
    """The matplotlib Figure of ``report`` (a :class:`~flightsamp.sim.report.ValidationReport`) on ``mission``'s world (see
    the module docstring); axes are labelled ``top view``, ``side view`` and ``ratio <component>`` (``Axes.get_label``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = report.summary
    n_c = report.ratio_max.shape[1] if report.ratio_max is not None else 0
    planar = report.desired_pos.shape[1] < 3
    lo_w, hi_w = np.asarray(mission.world.bounds_min_m, dtype=float), np.asarray(mission.world.bounds_max_m, dtype=float)
    warnings = list(s.get("warnings", []))
    fig = plt.figure(figsize=(14, 9 if not planar else 8))
    top_margin = 0.9 - 0.03 * len(warnings)
    gs = fig.add_gridspec(max(n_c, 1), 2, width_ratios=[1.15, 1.0], left=0.06, right=0.94, bottom=0.13, top=top_margin,
                          wspace=0.22, hspace=0.35)
    if planar:
        ax = fig.add_subplot(gs[:, 0], label="top view")
        side = None
    else:
        heights = [hi_w[1] - lo_w[1] + 1.0, hi_w[2] - lo_w[2] + 0.6]
        left = gs[:, 0].subgridspec(2, 1, height_ratios=heights, hspace=0.3)
        ax = fig.add_subplot(left[0], label="top view")
        side = fig.add_subplot(left[1], label="side view", sharex=ax)

    # ---- top view
    _top_view(ax, report, mission, lo_w, hi_w)
    # ---- side view through the path
    if side is not None:
        _side_view(side, report, mission, lo_w, hi_w)
    # ---- |Δ|/r per tube component
    _ratio_panels(fig, gs, report, n_c)
    _title(fig, s, warnings)
    return fig


def plot_report(report, mission, path) -> None:
    """Write :func:`figure_report` of ``report`` on ``mission``'s world to ``path`` (any format matplotlib writes)."""
    import matplotlib.pyplot as plt

    fig = figure_report(report, mission)
    fig.savefig(path, dpi=110)
    plt.close(fig)
