"""Robust feasibility of a nominal trajectory: input saturation and collision under uncertainty tubes.

Thesis appendix A. A local trajectory is checked at its samples (the controller's time step), not
continuously:

1. **Inputs** (cheap, first): u_n − r_u ≥ u_min and u_n + r_u ≤ u_max for every sample and input.
   The Lee controller may ask for negative squared rotor speeds; with u_min = 0 that is saturation.
2. **Bounds**: the position tube x_n ± r_x stays inside the world bounds.
3. **Collision** with the robot's position tube, the axis-aligned box of half-widths r = (r_x, r_y, r_z)
   that bounds the uncertainty ellipsoid (eq. 3.8):

   * *broad phase*, vectorised over the whole segment in numpy: each robot part's world AABB at the
     nominal pose, grown by r, against the obstacles' AABBs;
   * *narrow phase*, only for the (sample, part, obstacle) triples the broad phase keeps: the nominal
     distance d and normal n from pybullet's ``getClosestPoints``. d ≤ 0 is a collision; d > ‖r‖ (no point
     within reach) or, for convex obstacles, d > Σ_k |n_k| r_k (the separating plane survives every shift in
     the box) proves the pair free. What remains is decided by one of two methods:

     - ``narrow_phase="exact"`` (default) for box parts against box and cylinder obstacles: the part swept
       over the tube box is the Minkowski sum part ⊕ box, a zonotope, and it meets the obstacle (a box, or a
       cylinder's circumscribed 16-gon prism, at most 2 % of the radius larger) iff the separating-axis test
       over all cross products of generators fails. Exact, hence monotone in r.
     - ``narrow_phase="samples"`` (appendix A, and the fallback for spheres, meshes and non-box parts): the
       part is placed at the box corner that pushes it towards the obstacle and at samples on the box
       surface (a 3 × 3 × 3 grid by default); any contact is a collision. It can miss an obstacle thinner
       than the spacing of the samples, so it is not strictly monotone in r.

With no tubes (r = 0) the same code is the plain collision check of vanilla planners.

pybullet is imported only here, and each :class:`CollisionWorld` owns its own DIRECT client.
"""

from __future__ import annotations

import enum
import functools
import itertools
import logging
import math
from dataclasses import dataclass

import numpy as np

from flightsamp.layout import QUADROTOR_STATE
from flightsamp.worlds.geometry import (
    Box,
    Cylinder,
    Mesh,
    Shape,
    Sphere,
    aabb,
    quat_to_matrix,
    quat_wxyz_to_xyzw,
    rpy_matrix,
    shape_local_box,
)

log = logging.getLogger(__name__)


class Status(enum.Enum):
    """Outcome of a feasibility check; the value is a readable message."""

    FEASIBLE = "feasible"
    SATURATION = "input saturation"
    OUT_OF_BOUNDS = "outside the world bounds"
    COLLISION = "collision"


@dataclass(frozen=True)
class FeasibilityResult:
    """What a feasibility check found.

    Attributes
    ----------
    status : Status
    index : int or None
        First failing sample (row of the inputs), None when feasible.
    obstacle : str or None
        Name of the obstacle hit (COLLISION).
    part : str or None
        Robot part that hits it (COLLISION) .
    input_index : int or None
        Column of the saturating input (SATURATION), or the axis leaving the bounds (OUT_OF_BOUNDS).
    input_name : str or None
        Name of that input (``"u3"``) or axis (``"x"``).
    bound : str or None
        ``"min"`` or ``"max"``: which limit is crossed.
    value, limit : float or None
        The offending value (u_n ± r_u, or x_n ± r_x) and the limit it crosses.
    n_samples : int
        Samples checked.
    n_narrow : int
        Narrow-phase (sample, part, obstacle) triples that reached pybullet.
    """

    status: Status
    index: int | None = None
    obstacle: str | None = None
    part: str | None = None
    input_index: int | None = None
    input_name: str | None = None
    bound: str | None = None
    value: float | None = None
    limit: float | None = None
    n_samples: int = 0
    n_narrow: int = 0

    @property
    def feasible(self) -> bool:
        return self.status is Status.FEASIBLE

    def __bool__(self) -> bool:
        return self.feasible

    @property
    def reason(self) -> str:
        """One line saying why the check failed (or ``"feasible"``)."""
        if self.status is Status.FEASIBLE:
            return "feasible"
        if self.status is Status.COLLISION:
            return f"collision at sample {self.index}: robot part {self.part!r} hits obstacle {self.obstacle!r}"
        side = ">" if self.bound == "max" else "<"
        what = "input" if self.status is Status.SATURATION else "axis"
        return (
            f"{self.status.value} at sample {self.index}: {what} {self.input_name} "
            f"reaches {self.value:.6g} {side} {self.bound} {self.limit:.6g}"
        )


@dataclass(frozen=True)
class _Obstacle:
    name: str
    body: int
    convex: bool
    center: np.ndarray | None = None  # zonotope centre, world, m (None: no exact test)
    generators: np.ndarray | None = None  # (K, 3) half-generators, world, m


@dataclass(frozen=True)
class _Part:
    name: str
    body: int
    offset_body: np.ndarray  # part frame origin in the body frame, m
    rot_body: np.ndarray  # part frame → body frame rotation
    box_center_part: np.ndarray  # centre of the part's bounding box, part frame
    box_half_part: np.ndarray  # its half extents, part frame
    generators_part: np.ndarray | None = None  # (K, 3) zonotope half-generators in the part frame (None: sampling)


@functools.lru_cache(maxsize=8)
def _surface_offsets(points_per_edge: int) -> np.ndarray:
    """Unit offsets on the surface of the cube [−1, 1]³ (grid ``points_per_edge``³), read-only, shape (K, 3)."""
    g = np.linspace(-1.0, 1.0, points_per_edge)
    pts = np.array(list(itertools.product(g, g, g)))
    on_surface = np.any(np.isclose(np.abs(pts), 1.0), axis=1)
    out = pts[on_surface]
    out.setflags(write=False)
    return out


class CollisionWorld:
    """Static obstacles and the robot's parts in a private pybullet DIRECT client.

    Parameters
    ----------
    obstacles : sequence of Shape
        World ENU; names must be unique.
    robot_parts : sequence of Shape
        Body frame; each part is queried on its own (a mesh part through its convex hull).
    planar : bool
        True for the differential drive (positions (x, y), heading; tubes (r_x, r_y)).
    """

    def __init__(self, obstacles, robot_parts, *, planar: bool = False, narrow_phase: str = "exact"):
        if narrow_phase not in ("exact", "samples"):
            raise ValueError(f"narrow_phase must be 'exact' or 'samples', got {narrow_phase!r}")
        self.narrow_phase = narrow_phase
        self._p, self._cid = _connect_quietly()
        self.planar = planar
        try:
            self.obstacles: tuple[_Obstacle, ...] = tuple(self._add_obstacle(o) for o in obstacles)
            self.parts: tuple[_Part, ...] = tuple(self._add_part(s) for s in robot_parts)
        except Exception:
            self.close()
            raise
        if not self.parts:
            self.close()
            raise ValueError("the robot needs at least one collision part")
        boxes = [aabb(o) for o in obstacles]
        self.obstacle_lo = np.array([b[0] for b in boxes]).reshape(-1, 3)
        self.obstacle_hi = np.array([b[1] for b in boxes]).reshape(-1, 3)
        for i, o in enumerate(self.obstacles):  # meshes: trust pybullet's box of the placed mesh
            if not o.convex:
                lo, hi = self._p.getAABB(o.body, physicsClientId=self._cid)
                self.obstacle_lo[i], self.obstacle_hi[i] = lo, hi
        self._part_offset = np.array([p.offset_body for p in self.parts])  # (P, 3)
        self._part_rot = np.array([p.rot_body for p in self.parts])  # (P, 3, 3)
        self._part_box_c = np.array([p.rot_body @ p.box_center_part + p.offset_body for p in self.parts])
        self._part_box_h = np.array([p.box_half_part for p in self.parts])

    @classmethod
    def from_mission(cls, mission, *, narrow_phase: str = "exact") -> CollisionWorld:
        """The world of a :class:`~flightsamp.worlds.schema.Mission` (obstacles, ring stands, robot with perch)."""
        return cls(mission.obstacles_with_rings(), mission.robot.parts(), planar=mission.system_info.planar, narrow_phase=narrow_phase)

    # ------------------------------------------------------------------ construction
    def _shape(self, s: Shape, *, concave: bool) -> int:
        p, cid = self._p, self._cid
        if isinstance(s, Box):
            return p.createCollisionShape(p.GEOM_BOX, halfExtents=(0.5 * np.asarray(s.size_m)).tolist(), physicsClientId=cid)
        if isinstance(s, Cylinder):
            return p.createCollisionShape(p.GEOM_CYLINDER, radius=s.radius_m, height=s.height_m, physicsClientId=cid)
        if isinstance(s, Sphere):
            return p.createCollisionShape(p.GEOM_SPHERE, radius=s.radius_m, physicsClientId=cid)
        if isinstance(s, Mesh):
            flags = p.GEOM_FORCE_CONCAVE_TRIMESH if concave else 0
            return p.createCollisionShape(p.GEOM_MESH, fileName=s.file, meshScale=list(s.scale), flags=flags, physicsClientId=cid)
        raise TypeError(f"unsupported shape {s!r}")

    def _add_obstacle(self, s: Shape) -> _Obstacle:
        shape = self._shape(s, concave=True)
        if shape < 0:
            raise ValueError(f"pybullet could not build obstacle {s.name!r}")
        quat = quat_wxyz_to_xyzw(_rpy_quat(s.rpy_rad))
        body = self._p.createMultiBody(0.0, shape, -1, list(map(float, s.center_m)), quat, physicsClientId=self._cid)
        zono = _zonotope(s)
        if zono is None:
            return _Obstacle(s.name, body, convex=not isinstance(s, Mesh))
        g_local, c_local = zono
        R = rpy_matrix(s.rpy_rad)
        return _Obstacle(s.name, body, True, np.asarray(s.center_m, dtype=float) + R @ c_local, g_local @ R.T)

    def _add_part(self, s: Shape) -> _Part:
        shape = self._shape(s, concave=False)
        if shape < 0:
            raise ValueError(f"pybullet could not build robot part {s.name!r}")
        body = self._p.createMultiBody(0.0, shape, -1, [0.0, 0.0, -1000.0], [0, 0, 0, 1], physicsClientId=self._cid)
        c, h = shape_local_box(s)
        rot = rpy_matrix(s.rpy_rad)
        centre_part = rot.T @ (c - np.asarray(s.center_m, dtype=float))
        zono = _zonotope(s)
        if zono is None or not isinstance(s, Box):  # exact only for box parts; others use sampling
            return _Part(s.name, body, np.asarray(s.center_m, dtype=float), rot, centre_part, h)
        return _Part(s.name, body, np.asarray(s.center_m, dtype=float), rot, centre_part, h, zono[0])

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        cid = getattr(self, "_cid", None)
        if cid is not None and cid >= 0:
            try:
                self._p.disconnect(physicsClientId=cid)
            except Exception:  # pragma: no cover - already gone at interpreter exit
                pass
            self._cid = -1

    def __enter__(self) -> CollisionWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

    # ------------------------------------------------------------------ poses
    def poses(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 3) and rotations (N, 3, 3) of the body from states.

        ``states`` is (N, 13) QUADROTOR_STATE, or (N, 3) [x, y, θ] for a planar world.
        """
        q = np.asarray(states, dtype=float)
        if q.ndim != 2:
            raise ValueError(f"states must be a 2-D array (N, n_q), got shape {q.shape}")
        if self.planar:
            if q.shape[1] != 3:
                raise ValueError(f"differential-drive states must have shape (N, 3) [x, y, theta], got {q.shape}")
            pos = np.column_stack([q[:, 0], q[:, 1], np.zeros(len(q))])
            c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
            R = np.zeros((len(q), 3, 3))
            R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
            return pos, R
        if q.shape[1] != QUADROTOR_STATE.size:
            raise ValueError(f"quadrotor states must have shape (N, {QUADROTOR_STATE.size}), got {q.shape}")
        return q[:, QUADROTOR_STATE["pos"]], quat_to_matrix(q[:, QUADROTOR_STATE["quat"]])

    def part_aabbs(self, pos: np.ndarray, R: np.ndarray, r: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World AABBs (lower, upper), shape (N, P, 3), of every part at every pose, grown by tubes r (N, 3)."""
        centre = pos[:, None, :] + np.einsum("nij,pj->npi", R, self._part_box_c)
        Rw = np.einsum("nij,pjk->npik", R, self._part_rot)  # part → world
        half = np.einsum("npij,pj->npi", np.abs(Rw), self._part_box_h)
        if r is not None:
            half = half + r[:, None, :]
        return centre - half, centre + half

    def broad_phase(self, pos, R, r=None) -> np.ndarray:
        """Candidate triples: bool array (N, P, M), True where a grown part AABB overlaps an obstacle AABB."""
        lo, hi = self.part_aabbs(pos, R, r)
        return np.all(
            (lo[:, :, None, :] <= self.obstacle_hi[None, None, :, :]) & (hi[:, :, None, :] >= self.obstacle_lo[None, None, :, :]),
            axis=-1,
        )

    # ------------------------------------------------------------------ narrow phase
    def _place(self, part: _Part, pos: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, list[float]]:
        """Put ``part`` at body pose (pos, R); returns its world position and pybullet quaternion."""
        wp = pos + R @ part.offset_body
        quat = _matrix_quat_xyzw(R @ part.rot_body)
        self._p.resetBasePositionAndOrientation(part.body, wp.tolist(), quat, physicsClientId=self._cid)
        return wp, quat

    def _closest(self, part: _Part, obs: _Obstacle, distance: float):
        return self._p.getClosestPoints(part.body, obs.body, distance, physicsClientId=self._cid)

    def _pair_collides(self, part: _Part, obs: _Obstacle, pos, R, r, offsets) -> bool:
        """Whether ``part`` at pose (pos, R), shifted anywhere on the tube box surface, touches ``obs``."""
        wp, quat = self._place(part, pos, R)
        reach = float(np.linalg.norm(r)) if r is not None else 0.0
        pts = self._closest(part, obs, reach + 1e-9)
        if not pts:
            return False
        best = min(pts, key=lambda c: c[8])
        d = best[8]
        if d <= 0.0:
            return True
        if r is None or reach == 0.0:
            return False
        n = np.asarray(best[7], dtype=float)  # from the obstacle towards the part
        if obs.convex and d > float(np.abs(n) @ r):
            return False
        if self.narrow_phase == "exact" and part.generators_part is not None and obs.generators is not None:
            Rw = R @ part.rot_body
            c_part = pos + R @ part.offset_body + Rw @ part.box_center_part
            gens = np.vstack([part.generators_part @ Rw.T, np.diag(r), obs.generators])
            return _zonotope_contains(gens, obs.center - c_part)
        shifts = np.vstack([-np.sign(n) * r, offsets * r])  # the corner towards the obstacle first
        reset, cid = self._p.resetBasePositionAndOrientation, self._cid
        for t in wp + shifts:
            reset(part.body, t.tolist(), quat, physicsClientId=cid)
            if self._closest(part, obs, 0.0):
                return True
        return False

    def collide(self, pos, R, r=None, *, points_per_edge: int = 3, first_only: bool = True):
        """Collision of poses (N, 3)/(N, 3, 3) with tubes r (N, 3) or None.

        Returns
        -------
        (hits, n_narrow)
            ``hits``: list of (sample, part name, obstacle name), in sample order (only the first when
            ``first_only``); ``n_narrow``: triples sent to pybullet.
        """
        if len(self.obstacles) == 0:
            return [], 0
        cand = self.broad_phase(pos, R, r)
        hits, n_narrow = [], 0
        if not cand.any():
            return hits, n_narrow
        offsets = _surface_offsets(points_per_edge)
        samples = np.flatnonzero(cand.any(axis=(1, 2)))
        for i in samples:
            ri = None if r is None else r[i]
            hit = None
            for j, k in zip(*np.nonzero(cand[i]), strict=True):
                n_narrow += 1
                part, obs = self.parts[j], self.obstacles[k]
                if self._pair_collides(part, obs, pos[i], R[i], ri, offsets):
                    hit = (int(i), part.name, obs.name)
                    break
            if hit is not None:
                hits.append(hit)
                if first_only:
                    break
        return hits, n_narrow

    def pose_collision(self, pos, quat_wxyz) -> str | None:
        """Name of an obstacle the robot touches at one pose (no tubes), or None."""
        P = np.asarray(pos, dtype=float).reshape(1, 3)
        R = quat_to_matrix(np.asarray(quat_wxyz, dtype=float)).reshape(1, 3, 3)
        hits, _ = self.collide(P, R, None)
        return hits[0][2] if hits else None


class FeasibilityChecker:
    """Robust (and plain) feasibility of nominal trajectories in a mission's world.

    Parameters
    ----------
    world : CollisionWorld
    input_limits : InputLimits or None
        u_min, u_max per input; None skips the input check.
    bounds : (ndarray, ndarray) or None
        Lower/upper bounds of the position, shape (d,) each; None skips the bounds check.
    points_per_edge : int
        Grid of shifts on the tube-box surface in the narrow phase (3 → 26 placements).

    Examples
    --------
    >>> from flightsamp.worlds.mission import load_mission          # doctest: +SKIP
    >>> with FeasibilityChecker.from_mission(load_mission("missions/window.toml")) as fc:  # doctest: +SKIP
    ...     res = fc.check(q_n, r_q, u_n, r_u)
    ...     res.feasible, res.reason
    """

    def __init__(self, world: CollisionWorld, input_limits=None, bounds=None, *, points_per_edge: int = 3, owns_world=False):
        if points_per_edge < 2:
            raise ValueError("points_per_edge must be >= 2")
        self.world = world
        self.input_limits = input_limits
        self.bounds = None if bounds is None else (np.asarray(bounds[0], dtype=float), np.asarray(bounds[1], dtype=float))
        self.points_per_edge = points_per_edge
        self._owns_world = owns_world

    @classmethod
    def from_mission(cls, mission, *, points_per_edge: int = 3, narrow_phase: str = "exact") -> FeasibilityChecker:
        """A checker that owns a new :class:`CollisionWorld` of ``mission`` (close it, or use ``with``)."""
        world = CollisionWorld.from_mission(mission, narrow_phase=narrow_phase)
        bounds = (mission.world.bounds_min_m, mission.world.bounds_max_m)
        return cls(world, mission.input_limits, bounds, points_per_edge=points_per_edge, owns_world=True)

    def close(self) -> None:
        if self._owns_world:
            self.world.close()

    def __enter__(self) -> FeasibilityChecker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ checks
    def check_inputs(self, u_n, r_u=None) -> FeasibilityResult:
        """Robust input check: u_min ≤ u_n − r_u and u_n + r_u ≤ u_max at every sample.

        Parameters
        ----------
        u_n : array (N, m)
            Nominal inputs ((rad/s)² per rotor, or rad/s per wheel), unclipped.
        r_u : array (N, m), optional
            Input tube radii (≥ 0); None for the plain check.
        """
        u = np.asarray(u_n, dtype=float)
        if u.ndim != 2:
            raise ValueError(f"u_n must have shape (N, m), got {u.shape}")
        if self.input_limits is None:
            return FeasibilityResult(Status.FEASIBLE, n_samples=len(u))
        lim = self.input_limits
        if u.shape[1] != len(lim.u_max):
            raise ValueError(f"u_n has {u.shape[1]} inputs, the limits {len(lim.u_max)}")
        r = np.zeros_like(u) if r_u is None else _tube(r_u, u.shape, "r_u")
        hi, lo = u + r, u - r
        ok = (hi <= lim.u_max) & (lo >= lim.u_min)  # NaN compares False: infeasible
        if ok.all():
            return FeasibilityResult(Status.FEASIBLE, n_samples=len(u))
        bad = ~ok
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        j = int(np.flatnonzero(bad[i])[0])
        over = not hi[i, j] <= lim.u_max[j]
        return FeasibilityResult(
            Status.SATURATION,
            index=i,
            input_index=j,
            input_name=lim.names[j],
            bound="max" if over else "min",
            value=float(hi[i, j] if over else lo[i, j]),
            limit=float(lim.u_max[j] if over else lim.u_min[j]),
            n_samples=len(u),
        )

    def check_states(self, q_n, r_q=None, *, first_only: bool = True) -> FeasibilityResult:
        """Bounds and collision check of nominal states with position tubes.

        Parameters
        ----------
        q_n : array (N, 13) or (N, 3)
            Nominal quadrotor states (QUADROTOR_STATE) or differential-drive states [x, y, θ].
        r_q : array (N, 3) or (N, 2), optional
            Position tube radii (r_x, r_y[, r_z]), m, ≥ 0; None for the plain (vanilla) check.
        """
        pos, R = self.world.poses(q_n)
        n = len(pos)
        dim = 2 if self.world.planar else 3
        r = None
        if r_q is not None:
            r = np.zeros((n, 3))
            r[:, :dim] = _tube(r_q, (n, dim), "r_q")
        if not np.all(np.isfinite(pos)) or not np.all(np.isfinite(R)):
            i = int(np.flatnonzero(~(np.isfinite(pos).all(axis=1) & np.isfinite(R).all(axis=(1, 2))))[0])
            return FeasibilityResult(
                Status.OUT_OF_BOUNDS, index=i, input_name="state", bound="max", value=math.nan, limit=math.nan, n_samples=n
            )
        if self.bounds is not None:
            res = self._check_bounds(pos[:, :dim], None if r is None else r[:, :dim])
            if res is not None:
                return res
        hits, n_narrow = self.world.collide(pos, R, r, points_per_edge=self.points_per_edge, first_only=first_only)
        if hits:
            i, part, obs = hits[0]
            return FeasibilityResult(Status.COLLISION, index=i, obstacle=obs, part=part, n_samples=n, n_narrow=n_narrow)
        return FeasibilityResult(Status.FEASIBLE, n_samples=n, n_narrow=n_narrow)

    def _check_bounds(self, p, r) -> FeasibilityResult | None:
        lo_b, hi_b = self.bounds
        rr = np.zeros_like(p) if r is None else r
        hi, lo = p + rr, p - rr
        bad = (hi > hi_b) | (lo < lo_b)
        if not bad.any():
            return None
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        j = int(np.flatnonzero(bad[i])[0])
        over = hi[i, j] > hi_b[j]
        return FeasibilityResult(
            Status.OUT_OF_BOUNDS,
            index=i,
            input_index=j,
            input_name="xyz"[j],
            bound="max" if over else "min",
            value=float(hi[i, j] if over else lo[i, j]),
            limit=float(hi_b[j] if over else lo_b[j]),
            n_samples=len(p),
        )

    def check(self, q_n, r_q=None, u_n=None, r_u=None) -> FeasibilityResult:
        """Full check of one segment: inputs first (cheaper), then bounds and collisions.

        Give tubes for the robust check (SAMP / DeepSAMP planners); leave ``r_q``/``r_u`` as None for the
        plain check of vanilla planners. ``u_n`` None skips the input check.
        """
        if u_n is not None:
            res = self.check_inputs(u_n, r_u)
            if not res.feasible:
                return res
        return self.check_states(q_n, r_q)

    def check_plain(self, q_n, u_n=None) -> FeasibilityResult:
        """Vanilla check: no tubes."""
        return self.check(q_n, None, u_n, None)


#: Half-generators of a regular 16-gon of apothem 1 (a zonotope of 8 segments): it circumscribes the unit
#: circle, exceeding it by at most 1/cos(π/16) − 1 ≈ 2 % of the radius.
_K_POLY = 8


def _unit_polygon_generators() -> np.ndarray:
    ang = np.pi / 2 + np.arange(_K_POLY) * np.pi / _K_POLY
    g = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(_K_POLY)])
    normals = np.column_stack([np.cos(ang - np.pi / 2), np.sin(ang - np.pi / 2), np.zeros(_K_POLY)])
    apothem = np.min(np.abs(normals @ g.T).sum(axis=1))
    return g / apothem


_POLY_G = _unit_polygon_generators()


def _zonotope(s: Shape):
    """(half-generators (K, 3), centre) of a zonotope enclosing ``s`` in its own frame, or None (sphere, mesh)."""
    if isinstance(s, Box):
        return np.diag(0.5 * np.asarray(s.size_m, dtype=float)), np.zeros(3)
    if isinstance(s, Cylinder):
        return np.vstack([s.radius_m * _POLY_G, [0.0, 0.0, 0.5 * s.height_m]]), np.zeros(3)
    return None


def _zonotope_contains(gens: np.ndarray, d: np.ndarray, tol: float = 1e-12) -> bool:
    """Whether d lies in the zonotope {Σ λ_k g_k : |λ_k| ≤ 1} (3-D): the separating-axis test over all
    facet normals g_i × g_j. Touching counts as inside."""
    g = gens[np.linalg.norm(gens, axis=1) > 1e-15]
    i, j = np.triu_indices(len(g), 1)
    n = np.cross(g[i], g[j])
    n = n[np.linalg.norm(n, axis=1) > 1e-12 * np.max(np.linalg.norm(g, axis=1)) ** 2]
    if len(n) == 0:  # pragma: no cover - the obstacle's generators always span 3-D
        return False
    return bool(np.all(np.abs(n @ d) <= np.abs(n @ g.T).sum(axis=1) * (1 + tol) + tol))


def _connect_quietly():
    """pybullet and a DIRECT client, without the banner its C code prints (the CLI's output is ours)."""
    import ctypes
    import os
    import sys

    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = (os.dup(1), os.dup(2))
    except (OSError, ValueError, AttributeError):  # no usable fds: connect and let it print
        import pybullet

        return pybullet, pybullet.connect(pybullet.DIRECT)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        import pybullet

        cid = pybullet.connect(pybullet.DIRECT)
        try:
            ctypes.CDLL(None).fflush(None)
        except (OSError, AttributeError):  # pragma: no cover - no C runtime symbols to flush
            pass
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
        os.close(null)
    if cid < 0:
        raise RuntimeError("pybullet could not open a DIRECT client")
    return pybullet, cid


def _tube(r, shape, name) -> np.ndarray:
    a = np.asarray(r, dtype=float)
    if a.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {a.shape}")
    if a.size and not (a.min() >= 0.0 and a.max() < np.inf):  # NaN fails both comparisons
        raise ValueError(f"{name} must be finite and >= 0")
    return a


def _rpy_quat(rpy) -> np.ndarray:
    from flightsamp.worlds.geometry import matrix_to_quat

    return matrix_to_quat(rpy_matrix(rpy))


def _matrix_quat_xyzw(R) -> list[float]:
    from flightsamp.worlds.geometry import matrix_to_quat

    return quat_wxyz_to_xyzw(matrix_to_quat(R))
