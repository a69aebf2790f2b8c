"""Plots of a validation report (the only matplotlib importer of ``sim``).

:func:`plot_report`: left, the world seen from above (obstacle boxes, rings) with the rollouts in green
(success) or red (failure) and the desired path in black, like thesis Figs. 4.6/6.3; right, per tube
component, the largest deviation over the rollouts against the tube radius r_q over time. Quadrotor and
differential-drive reports alike (the diff drive's rollouts are its planar paths).
"""

from __future__ import annotations

import numpy as np

from flightsamp.worlds.geometry import Box, aabb, rpy_matrix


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


def plot_report(report, mission, path) -> None:
    """Write the figure of ``report`` (a :class:`~sim.report.ValidationReport`) on ``mission``'s world to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    n_c = report.deviation_max.shape[1]
    fig = plt.figure(figsize=(12, 6))
    ax = fig.add_subplot(1, 2, 1)
    top = mission.world.bounds_max_m[2] if len(mission.world.bounds_max_m) > 2 else np.inf  # planar worlds: no ceiling
    for o in mission.obstacles_with_rings():
        lo, hi = aabb(o)
        if hi[2] - lo[2] > 0 and lo[2] < top and (hi[0] - lo[0]) * (hi[1] - lo[1]) < 10:
            ax.add_patch(Polygon(footprint(o), closed=True, color="0.6", alpha=0.6, lw=0))
    for r in mission.rings:
        ax.plot(*r.center_m[:2], "o", color="tab:blue", ms=6)
    for p, ok in zip(report.paths, report.path_success):
        good = np.isfinite(p[:, 0])
        ax.plot(p[good, 0], p[good, 1], color="tab:green" if ok else "tab:red", lw=0.6, alpha=0.5)
    ax.plot(report.desired_pos[:, 0], report.desired_pos[:, 1], "k", lw=1.5, label="desired")
    lo, hi = mission.world.bounds_min_m, mission.world.bounds_max_m
    ax.set_xlim(lo[0] - 0.5, hi[0] + 0.5)
    ax.set_ylim(lo[1] - 0.5, hi[1] + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, ENU)")
    ax.set_ylabel("y (m, ENU)")
    s = report.summary
    ax.set_title(f"{s['mission']}: {s['rollouts']} rollouts, success {100 * s['success_rate']:.1f} %")
    for i in range(n_c):
        a = fig.add_subplot(n_c, 2, 2 * i + 2)
        a.plot(report.time_s, report.deviation_max[:, i], color="tab:red", label="max |Δq| over rollouts")
        if report.tube is not None:
            a.plot(report.time_s, report.tube[:, i], "k--", label="tube r_q")
        a.set_ylabel(report.tube_components[i])
        if i == 0:
            a.legend(fontsize=8)
            a.set_title("deviation from the nominal rollout vs tube")
    if n_c:
        a.set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
