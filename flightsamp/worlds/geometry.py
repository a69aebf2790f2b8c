"""Obstacle and robot shapes, rotations and axis-aligned bounding boxes.

Every shape is a frozen dataclass in world ENU (obstacles) or body FLU (robot parts), SI units.
Composite things a mission file may describe (a wall with a window opening, the fork that holds a
ring) expand here into primitives, so the collision world only ever sees boxes, cylinders, spheres
and meshes.

Quaternions follow :data:`flightsamp.layout.QUADROTOR_STATE`: scalar first (qw, qx, qy, qz), rotating
body vectors into the world frame. pybullet wants (qx, qy, qz, qw); :func:`quat_wxyz_to_xyzw` converts.

>>> import numpy as np
>>> b = Box("wall", center_m=(0.0, 0.0, 1.0), size_m=(0.2, 2.0, 2.0))
>>> lo, hi = aabb(b)
>>> np.allclose(lo, [-0.1, -1.0, 0.0]) and np.allclose(hi, [0.1, 1.0, 2.0])
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


# --------------------------------------------------------------------------------------------- rotations
def rpy_matrix(rpy_rad) -> np.ndarray:
    """Rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll) (ZYX convention, as the arena's Euler angles), shape (3, 3)."""
    r, p, y = (float(a) for a in rpy_rad)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def yaw_matrix(yaw_rad: float) -> np.ndarray:
    """Rotation about world z by ``yaw_rad``, shape (3, 3)."""
    return rpy_matrix((0.0, 0.0, yaw_rad))


def _quat_tensor() -> np.ndarray:
    """T with R_ij = Σ_ab q_a q_b T_abij / ‖q‖² (homogeneous form of the quaternion rotation matrix)."""
    T = np.zeros((4, 4, 3, 3))
    w, x, y, z = range(4)

    def put(i, j, terms):
        for coef, a, b in terms:
            T[a, b, i, j] += coef

    put(0, 0, [(1, w, w), (1, x, x), (-1, y, y), (-1, z, z)])
    put(1, 1, [(1, w, w), (-1, x, x), (1, y, y), (-1, z, z)])
    put(2, 2, [(1, w, w), (-1, x, x), (-1, y, y), (1, z, z)])
    put(0, 1, [(2, x, y), (-2, w, z)])
    put(0, 2, [(2, x, z), (2, w, y)])
    put(1, 0, [(2, x, y), (2, w, z)])
    put(1, 2, [(2, y, z), (-2, w, x)])
    put(2, 0, [(2, x, z), (-2, w, y)])
    put(2, 1, [(2, y, z), (2, w, x)])
    return T.reshape(16, 9)


_QUAT_T = _quat_tensor()


def quat_to_matrix(quat_wxyz) -> np.ndarray:
    """Rotation matrices of quaternions (qw, qx, qy, qz), body → world.

    Parameters
    ----------
    quat_wxyz : array, shape (..., 4)
        Need not be normalised (the homogeneous formula divides by ‖q‖²).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    q = np.asarray(quat_wxyz, dtype=float)
    lead = q.shape[:-1]
    q2 = q.reshape(-1, 4)
    outer = (q2[:, :, None] * q2[:, None, :]).reshape(-1, 16)
    R = (outer @ _QUAT_T) / np.einsum("ni,ni->n", q2, q2)[:, None]
    return R.reshape(lead + (3, 3))


def matrix_to_quat(R) -> np.ndarray:
    """Unit quaternion (qw, qx, qy, qz) with qw ≥ 0 of a rotation matrix, shape (4,)."""
    from flightsamp.dynamics.quadrotor import quaternion_from_matrix

    return quaternion_from_matrix(R)


def yaw_quat(yaw_rad) -> np.ndarray:
    """Quaternions (qw, 0, 0, qz) of pure yaw rotations, shape (..., 4)."""
    yaw = np.asarray(yaw_rad, dtype=float)
    out = np.zeros(yaw.shape + (4,))
    out[..., 0] = np.cos(yaw / 2)
    out[..., 3] = np.sin(yaw / 2)
    return out


def quat_wxyz_to_xyzw(q) -> list[float]:
    """pybullet's quaternion order from ours."""
    return [float(q[1]), float(q[2]), float(q[3]), float(q[0])]


# ------------------------------------------------------------------------------------------------ shapes
@dataclass(frozen=True)
class Box:
    """A box of full side lengths ``size_m`` centred at ``center_m``, rotated by ``rpy_rad`` (ZYX)."""

    name: str
    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind = "box"

    def local_half_extents(self) -> np.ndarray:
        return 0.5 * np.asarray(self.size_m, dtype=float)


@dataclass(frozen=True)
class Cylinder:
    """A cylinder of ``radius_m`` and ``height_m`` along its local z axis, centred at ``center_m``."""

    name: str
    center_m: tuple[float, float, float]
    radius_m: float
    height_m: float
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind = "cylinder"

    def local_half_extents(self) -> np.ndarray:
        return np.array([self.radius_m, self.radius_m, 0.5 * self.height_m])


@dataclass(frozen=True)
class Sphere:
    """A sphere of ``radius_m`` centred at ``center_m``."""

    name: str
    center_m: tuple[float, float, float]
    radius_m: float
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind = "sphere"

    def local_half_extents(self) -> np.ndarray:
        return np.full(3, float(self.radius_m))


@dataclass(frozen=True)
class Mesh:
    """A Wavefront OBJ mesh, vertices scaled by ``scale`` then placed at ``center_m``/``rpy_rad``.

    As an obstacle it is a static concave triangle mesh; as a robot part pybullet uses its convex hull.
    ``vertices_min_m``/``vertices_max_m`` are the (scaled) vertex bounds in the mesh frame, read at load time.
    """

    name: str
    file: str
    center_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vertices_min_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vertices_max_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    kind = "mesh"

    def local_half_extents(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.vertices_max_m) - np.asarray(self.vertices_min_m))

    def local_center(self) -> np.ndarray:
        return 0.5 * (np.asarray(self.vertices_max_m) + np.asarray(self.vertices_min_m))


Shape = Box | Cylinder | Sphere | Mesh


def shape_local_box(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """Centre (in the shape's parent frame) and half extents (in the shape's own frame) of a box enclosing it."""
    c = np.asarray(shape.center_m, dtype=float)
    if isinstance(shape, Mesh):
        c = c + rpy_matrix(shape.rpy_rad) @ shape.local_center()
    return c, shape.local_half_extents()


def aabb(shape: Shape) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box (lower, upper corner) of a shape in its parent frame, m."""
    c, h = shape_local_box(shape)
    if isinstance(shape, Sphere):
        return c - h, c + h
    R = rpy_matrix(shape.rpy_rad)
    if isinstance(shape, Cylinder):
        # tight box of a cylinder: along world axis i, r·sqrt(1 - a_i²) + (h/2)|a_i| with a its axis
        axis = R[:, 2]
        half = shape.radius_m * np.sqrt(np.clip(1.0 - axis**2, 0.0, 1.0)) + 0.5 * shape.height_m * np.abs(axis)
        return c - half, c + half
    half = np.abs(R) @ h
    return c - half, c + half


def obj_vertex_bounds(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper vertex bounds of a Wavefront OBJ file (``v x y z`` lines), m."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                v = np.array([float(t) for t in line.split()[1:4]])
                lo = np.minimum(lo, v)
                hi = np.maximum(hi, v)
    if not np.all(np.isfinite(lo)):
        raise ValueError(f"{path} has no vertices")
    return lo, hi


# ------------------------------------------------------------------------------------------- composites
def window_wall(
    name: str,
    wall_center_m,
    wall_size_m,
    opening_center_m,
    opening_size_m,
    yaw_rad: float = 0.0,
) -> tuple[Box, ...]:
    """A vertical wall slab with a rectangular opening, as up to four boxes (left, right, bottom, top).

    Parameters
    ----------
    name : str
        Prefix of the box names (``name/left`` …).
    wall_center_m : 3 floats
        Centre of the whole slab, world ENU, m.
    wall_size_m : 3 floats
        (thickness along the wall normal, width, height), m. The normal is world x turned by ``yaw_rad``.
    opening_center_m : 2 floats
        Centre of the opening in the wall plane: (lateral offset along the wall width, height z), m,
        the lateral offset measured from the wall centre along the wall's width axis.
    opening_size_m : 2 floats
        (width, height) of the opening, m.
    yaw_rad : float
        Wall normal heading, rad.

    Returns
    -------
    tuple of Box
        The frame pieces; pieces of zero width or height (an opening that touches the wall edge) are left out.
    """
    cx, cy, cz = (float(v) for v in wall_center_m)
    t, w, h = (float(v) for v in wall_size_m)
    ol, oz = (float(v) for v in opening_center_m)
    ow, oh = (float(v) for v in opening_size_m)
    # wall-plane coordinates: s along the width (from -w/2 to w/2), z absolute
    s0, s1 = -w / 2, w / 2
    z0, z1 = cz - h / 2, cz + h / 2
    os0, os1 = ol - ow / 2, ol + ow / 2
    oz0, oz1 = oz - oh / 2, oz + oh / 2
    pieces = {
        "left": (s0, os0, z0, z1),
        "right": (os1, s1, z0, z1),
        "bottom": (os0, os1, z0, oz0),
        "top": (os0, os1, oz1, z1),
    }
    R = yaw_matrix(yaw_rad)
    width_axis = R[:, 1]
    out = []
    for label, (a0, a1, b0, b1) in pieces.items():
        if a1 - a0 <= 1e-12 or b1 - b0 <= 1e-12:
            continue
        sc = 0.5 * (a0 + a1)
        centre = np.array([cx, cy, 0.0]) + sc * width_axis
        centre[2] = 0.5 * (b0 + b1)
        out.append(Box(f"{name}/{label}", tuple(centre.tolist()), (t, a1 - a0, b1 - b0), (0.0, 0.0, float(yaw_rad))))
    return tuple(out)


@dataclass(frozen=True)
class ForkSupport:
    """The stand that holds a ring: a pole from the floor, a cross-bar and two upright tines.

    Dimensions default to the arena's ring stands (``LAAS_indoor_rings_gaz.obj``, camp-flights README §6.2):
    pole top 0.14 m below the ring centre, tines 0.085 m either side of the centre in the ring plane, rising
    to 0.005 m above the centre; the pole's collar is 0.03 m wide.
    """

    drop_m: float = 0.14
    pole_width_m: float = 0.03
    fork_half_width_m: float = 0.085
    tine_width_m: float = 0.01
    tine_top_m: float = 0.005
    floor_z_m: float = 0.0


def fork_support_boxes(name: str, ring_center_m, ring_yaw_rad: float, support: ForkSupport) -> tuple[Box, ...]:
    """Boxes of a ring's fork stand (pole, cross-bar, two tines); the ring axis is world x turned by ``ring_yaw_rad``."""
    c = np.asarray(ring_center_m, dtype=float)
    top = c[2] - support.drop_m
    R = yaw_matrix(ring_yaw_rad)
    lateral = R[:, 1]
    yaw = (0.0, 0.0, float(ring_yaw_rad))
    pw, tw = support.pole_width_m, support.tine_width_m
    boxes = []
    pole_h = top - support.floor_z_m
    if pole_h > 0:
        boxes.append(Box(f"{name}/pole", (c[0], c[1], support.floor_z_m + pole_h / 2), (pw, pw, pole_h), yaw))
    bar_h = tw
    boxes.append(
        Box(f"{name}/bar", (c[0], c[1], top + bar_h / 2), (tw, 2 * support.fork_half_width_m + tw, bar_h), yaw)
    )
    tine_h = c[2] + support.tine_top_m - top
    for side, sign in (("tine_left", 1.0), ("tine_right", -1.0)):
        p = c + sign * support.fork_half_width_m * lateral
        boxes.append(Box(f"{name}/{side}", (p[0], p[1], top + tine_h / 2), (tw, tw, tine_h), yaw))
    return tuple(boxes)
