"""Mission geometry as plain arrays (boxes, ring circles) and as a ``foxglove.SceneUpdate``."""

from __future__ import annotations

import numpy as np


def mission_boxes(mission) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """``(name, centre (3,), half sizes (3,), quaternion wxyz (4,))`` of every obstacle and ring stand.

    Cylinders, spheres and meshes are drawn as their enclosing boxes.
    """
    from scipy.spatial.transform import Rotation

    from flightsamp.worlds.geometry import rpy_matrix, shape_local_box

    out = []
    for shape in mission.obstacles_with_rings():
        c, h = shape_local_box(shape)
        q = Rotation.from_matrix(rpy_matrix(shape.rpy_rad)).as_quat(scalar_first=True)
        out.append((shape.name, np.asarray(c, float), np.asarray(h, float), q))
    return out


def ring_circles(mission, n: int = 48) -> list[tuple[str, np.ndarray]]:
    """``(name, points (n+1, 3))``: each ring's mid-torus circle, closed."""
    out = []
    for r in mission.rings:
        nrm = np.asarray(r.normal, float) / np.linalg.norm(r.normal)
        a = np.cross(nrm, [0.0, 0.0, 1.0])
        if np.linalg.norm(a) < 1e-6:
            a = np.cross(nrm, [1.0, 0.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(nrm, a)
        rad = 0.5 * (r.inner_radius_m + r.outer_radius_m)
        th = np.linspace(0, 2 * np.pi, n + 1)
        out.append((r.name, np.asarray(r.center_m, float) + rad * (np.outer(np.cos(th), a) + np.outer(np.sin(th), b))))
    return out


def mission_scene(mission, t_ns: int):
    """A ``foxglove.SceneUpdate`` with the mission's boxes (grey cubes) and rings (orange line loops), frame 'world'."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    su = SceneUpdate()
    e = su.entities.add()
    e.frame_id, e.id = "world", "mission/obstacles"
    e.timestamp.seconds, e.timestamp.nanos = divmod(int(t_ns), 1_000_000_000)
    for _, c, h, q in mission_boxes(mission):
        cube = e.cubes.add()
        cube.pose.position.x, cube.pose.position.y, cube.pose.position.z = c.tolist()
        cube.pose.orientation.w, cube.pose.orientation.x, cube.pose.orientation.y, cube.pose.orientation.z = q.tolist()
        cube.size.x, cube.size.y, cube.size.z = (2 * h).tolist()
        cube.color.r, cube.color.g, cube.color.b, cube.color.a = 0.6, 0.6, 0.65, 0.35
    for name, pts in ring_circles(mission):
        r = su.entities.add()
        r.frame_id, r.id = "world", f"mission/rings/{name}"
        r.timestamp.seconds, r.timestamp.nanos = e.timestamp.seconds, e.timestamp.nanos
        line = r.lines.add()
        line.type = line.Type.LINE_STRIP
        line.thickness = 0.005
        line.pose.orientation.w = 1.0
        for p in pts:
            pt = line.points.add()
            pt.x, pt.y, pt.z = p.tolist()
        line.color.r, line.color.g, line.color.b, line.color.a = 1.0, 0.5, 0.0, 1.0
    return su


def plan_scene(su, desired_pos_m: np.ndarray, q_n: np.ndarray | None, r_q: np.ndarray | None, t_ns: int, *,
               every: int = 5):
    """Add the plan to a ``foxglove.SceneUpdate`` ``su`` (frame 'world', ENU m): ``plan/desired`` (the desired path, a
    blue line strip) and, with tubes, ``plan/tube``: one axis-aligned ellipsoid per ``every`` samples, centred on the
    nominal position ``q_n[:, :3]`` with semi-axes the position tube radii ``r_q[:, :3]`` (eq. 3.5), translucent green."""
    sec, nanos = divmod(int(t_ns), 1_000_000_000)
    e = su.entities.add()
    e.frame_id, e.id = "world", "plan/desired"
    e.timestamp.seconds, e.timestamp.nanos = sec, nanos
    line = e.lines.add()
    line.type = line.Type.LINE_STRIP
    line.thickness = 0.01
    line.pose.orientation.w = 1.0
    for p in np.asarray(desired_pos_m, float):
        pt = line.points.add()
        pt.x, pt.y, pt.z = p.tolist()
    line.color.r, line.color.g, line.color.b, line.color.a = 0.1, 0.4, 1.0, 1.0
    if q_n is None or r_q is None:
        return su
    t = su.entities.add()
    t.frame_id, t.id = "world", "plan/tube"
    t.timestamp.seconds, t.timestamp.nanos = sec, nanos
    for c, r in zip(np.asarray(q_n, float)[::every, :3], np.asarray(r_q, float)[::every, :3]):
        sp = t.spheres.add()
        sp.pose.position.x, sp.pose.position.y, sp.pose.position.z = c.tolist()
        sp.pose.orientation.w = 1.0
        sp.size.x, sp.size.y, sp.size.z = (2.0 * np.maximum(r, 1e-4)).tolist()
        sp.color.r, sp.color.g, sp.color.b, sp.color.a = 0.2, 0.8, 0.3, 0.25
    return su
