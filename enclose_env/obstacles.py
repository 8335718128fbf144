"""Static obstacles in world coordinates: circles and convex polygons (a two-vertex polygon is a wall
segment), and the compiled pass that adds them to a step.

What they do (``EnvConfig.obstacles``):

* collision: a robot (a disc of radius ``robot_safety_radius`` R_r) collides with an obstacle when its
  centre is closer than R_r to it (inside a polygon counts as distance 0; with R_r = 0 only a robot
  inside a circle or polygon collides, a zero-width wall cannot be touched). It joins the core's
  ``collision`` flag, reward term and ``terminate_on_collision``.
* occlusion (``sensing='camera'`` with ``occlusion=True``): robot i does not see the target when the
  segment from its centre to the target's centre meets an obstacle, or passes closer than R_r to
  another robot's centre (robots are discs of radius R_r > 0).
* ``info['unseen_reason']`` (B, N) int8: why ``target_visible`` is 0, the first test that fails in
  the order the camera checks them (:class:`~enclose_env._layout.UnseenReason`): 0 ``VISIBLE``,
  1 ``OUTSIDE_FOV`` (the usable FOV), 3 ``OUT_OF_RANGE`` (beyond ``camera_range``), 2 ``OCCLUDED`` (so
  an occluded target is in the FOV and in range).

Why hand-written: the tests need a few point/segment/disc/convex-polygon predicates per robot inside
the compiled step (no Python per step), which no geometry library offers in numba; shapely checks
them in ``tests/test_scenarios.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from enclose_env._layout import (  # noqa: F401  (the codes, re-exported)
    OCCLUDED, OUT_OF_RANGE, OUTSIDE_FOV, P_OCCLUDE, P_ROBOT_SAFETY_RADIUS, P_W_COLLISION, VISIBLE, UnseenReason,
)
from enclose_env.util.compiled import njit_cached

#: the most obstacles a config may hold, and the most vertices of one polygon (memory bound)
MAX_OBSTACLES = 1024
MAX_VERTICES = 64
#: ``info['unseen_reason']`` codes (:class:`enclose_env._layout.UnseenReason`) and their words
UNSEEN_REASONS = {int(UnseenReason.VISIBLE): "visible", int(UnseenReason.OUTSIDE_FOV): "outside FOV",
                  int(UnseenReason.OCCLUDED): "occluded", int(UnseenReason.OUT_OF_RANGE): "out of range"}
_LIMIT = 1e6  # MAX_LENGTH of config (not imported: config imports this module)


def _num(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x) or abs(x) > _LIMIT:
        raise ValueError(f"{name} = {value!r} is outside the allowed range [-{_LIMIT:g}, {_LIMIT:g}]")
    return x


@dataclass(frozen=True)
class Circle:
    """A disc obstacle: centre (x, y) and radius > 0, m."""

    center: tuple[float, float]
    radius: float
    kind: str = "circle"

    def __post_init__(self):
        if len(self.center) != 2:
            raise ValueError(f"obstacle circle center must be (x, y), got {self.center!r}")
        object.__setattr__(self, "center", (_num("circle center x", self.center[0]), _num("circle center y", self.center[1])))
        r = _num("circle radius", self.radius)
        if r <= 0:
            raise ValueError(f"circle radius = {self.radius!r} is outside the allowed range (0, {_LIMIT:g}]")
        object.__setattr__(self, "radius", r)


@dataclass(frozen=True)
class Polygon:
    """A convex polygon obstacle (vertices in either order, stored counter-clockwise), or with two
    vertices a wall segment, m."""

    vertices: tuple[tuple[float, float], ...]
    kind: str = "polygon"

    def __post_init__(self):
        try:
            v = np.array([[_num("polygon vertex", a), _num("polygon vertex", b)] for a, b in self.vertices], dtype=float)
        except (TypeError, ValueError) as e:
            if "polygon vertex" in str(e):
                raise
            raise ValueError(f"polygon vertices must be a list of (x, y) pairs, got {self.vertices!r}") from None
        n = len(v)
        if not 2 <= n <= MAX_VERTICES:
            raise ValueError(f"a polygon has {n} vertices; allowed range [2, {MAX_VERTICES}] (2: a wall segment)")
        if n == 2:
            if np.allclose(v[0], v[1], rtol=0, atol=1e-12):
                raise ValueError(f"wall segment {v.tolist()} has zero length")
        else:
            e = np.roll(v, -1, axis=0) - v
            cross = e[:, 0] * np.roll(e, -1, axis=0)[:, 1] - e[:, 1] * np.roll(e, -1, axis=0)[:, 0]
            area2 = float(np.sum(v[:, 0] * np.roll(v, -1, axis=0)[:, 1] - np.roll(v, -1, axis=0)[:, 0] * v[:, 1]))
            scale = float(np.max(np.abs(e))) ** 2
            if abs(area2) <= 1e-12 * scale or np.any(np.sign(area2) * cross < -1e-12 * scale):
                raise ValueError(f"polygon {v.tolist()} is not convex with positive area; give convex polygons")
            if area2 < 0:  # stored counter-clockwise
                v = v[::-1].copy()
        object.__setattr__(self, "vertices", tuple((float(a), float(b)) for a, b in v))


Obstacle = Circle | Polygon


def obstacle_from(data: Any) -> Obstacle:
    """An obstacle from itself or a mapping ``{"kind": "circle", "center": [x, y], "radius": r}`` or
    ``{"kind": "polygon", "vertices": [[x, y], ...]}`` (YAML/JSON configs)."""
    if isinstance(data, (Circle, Polygon)):
        return data
    if not isinstance(data, Mapping):
        raise ValueError(f"an obstacle must be a mapping with kind 'circle' or 'polygon', got {data!r}")
    kind = data.get("kind")
    keys = {"circle": {"kind", "center", "radius"}, "polygon": {"kind", "vertices"}}
    if kind not in keys:
        raise ValueError(f"obstacle kind = {kind!r} is not one of ['circle', 'polygon']")
    unknown = sorted(set(data) - keys[kind])
    missing = sorted(keys[kind] - set(data) - {"kind"})
    if unknown or missing:
        raise ValueError(f"obstacle {kind}: unknown keys {unknown}, missing keys {missing}; keys: {sorted(keys[kind])}")
    if kind == "circle":
        return Circle(tuple(data["center"]), data["radius"])
    return Polygon(tuple(tuple(p) for p in data["vertices"]))


def pack(obstacles) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The kernel's arrays: circles (C, 3) x, y, r; polygon vertices (V, 2), their bounding boxes
    (P, 4) xmin, xmax, ymin, ymax and offsets (P + 1,) int64 (polygon p holds
    vertices[offsets[p]:offsets[p + 1]], counter-clockwise)."""
    circles = [(*o.center, o.radius) for o in obstacles if isinstance(o, Circle)]
    polys = [np.asarray(o.vertices) for o in obstacles if isinstance(o, Polygon)]
    offsets = np.zeros(len(polys) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum([len(p) for p in polys])
    verts = np.concatenate(polys).astype(float) if polys else np.zeros((0, 2))
    boxes = np.array([(p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()) for p in polys]).reshape(-1, 4)
    return np.array(circles, dtype=float).reshape(-1, 3), verts, boxes, offsets


# ---------------------------------------------------------------------- compiled predicates
@njit_cached(nogil=True)
def _seg_point_dist2(ax, ay, bx, by, px, py) -> float:
    """Squared distance from (px, py) to the segment a-b."""
    ex, ey = bx - ax, by - ay
    wx, wy = px - ax, py - ay
    ee = ex * ex + ey * ey
    t = 0.0 if ee == 0.0 else min(max((wx * ex + wy * ey) / ee, 0.0), 1.0)
    dx, dy = wx - t * ex, wy - t * ey
    return dx * dx + dy * dy


@njit_cached(nogil=True)
def _orient(ax, ay, bx, by, cx, cy) -> float:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit_cached(nogil=True)
def _segments_meet(ax, ay, bx, by, cx, cy, dx, dy) -> bool:
    """Segments a-b and c-d share a point (touching counts)."""
    d1, d2 = _orient(cx, cy, dx, dy, ax, ay), _orient(cx, cy, dx, dy, bx, by)
    d3, d4 = _orient(ax, ay, bx, by, cx, cy), _orient(ax, ay, bx, by, dx, dy)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and ((d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return True
    # collinear or touching: an endpoint on the other segment
    return (
        (d1 == 0.0 and _seg_point_dist2(cx, cy, dx, dy, ax, ay) == 0.0)
        or (d2 == 0.0 and _seg_point_dist2(cx, cy, dx, dy, bx, by) == 0.0)
        or (d3 == 0.0 and _seg_point_dist2(ax, ay, bx, by, cx, cy) == 0.0)
        or (d4 == 0.0 and _seg_point_dist2(ax, ay, bx, by, dx, dy) == 0.0)
    )


@njit_cached(nogil=True)
def _inside(verts, lo, hi, px, py) -> bool:
    """(px, py) inside or on the convex counter-clockwise polygon verts[lo:hi] (False for a wall)."""
    if hi - lo < 3:
        return False
    for k in range(lo, hi):
        n = k + 1 if k + 1 < hi else lo
        if _orient(verts[k, 0], verts[k, 1], verts[n, 0], verts[n, 1], px, py) < 0.0:
            return False
    return True


@njit_cached(nogil=True)
def _hits(circles, verts, boxes, offsets, x, y, r) -> bool:
    """A disc of radius r at (x, y) collides with an obstacle: closer than r (inside counts)."""
    for c in range(circles.shape[0]):
        dx, dy, rc = x - circles[c, 0], y - circles[c, 1], circles[c, 2] + r
        if dx * dx + dy * dy < rc * rc:
            return True
    r2 = r * r
    for p in range(offsets.shape[0] - 1):
        if x + r < boxes[p, 0] or x - r > boxes[p, 1] or y + r < boxes[p, 2] or y - r > boxes[p, 3]:
            continue
        lo, hi = offsets[p], offsets[p + 1]
        if _inside(verts, lo, hi, x, y):
            return True
        if r2 > 0.0:
            for k in range(lo, hi if hi - lo > 2 else lo + 1):  # a wall has one edge
                n = k + 1 if k + 1 < hi else lo
                if _seg_point_dist2(verts[k, 0], verts[k, 1], verts[n, 0], verts[n, 1], x, y) < r2:
                    return True
    return False


@njit_cached(nogil=True)
def _blocked(circles, verts, boxes, offsets, ax, ay, bx, by) -> bool:
    """The segment a-b meets an obstacle (passes closer than its radius to a circle's centre, or
    shares a point with a polygon)."""
    xlo, xhi, ylo, yhi = min(ax, bx), max(ax, bx), min(ay, by), max(ay, by)
    for c in range(circles.shape[0]):
        cx, cy, rc = circles[c, 0], circles[c, 1], circles[c, 2]
        if cx + rc < xlo or cx - rc > xhi or cy + rc < ylo or cy - rc > yhi:
            continue
        if _seg_point_dist2(ax, ay, bx, by, cx, cy) < rc * rc:
            return True
    for p in range(offsets.shape[0] - 1):
        if boxes[p, 1] < xlo or boxes[p, 0] > xhi or boxes[p, 3] < ylo or boxes[p, 2] > yhi:
            continue
        lo, hi = offsets[p], offsets[p + 1]
        n_edges = hi - lo if hi - lo > 2 else 1
        for k in range(lo, lo + n_edges):
            n = k + 1 if k + 1 < hi else lo
            if _segments_meet(ax, ay, bx, by, verts[k, 0], verts[k, 1], verts[n, 0], verts[n, 1]):
                return True
        if _inside(verts, lo, hi, ax, ay):  # wholly inside (then both ends are)
            return True
    return False


@njit_cached(nogil=True)
def obstacles_env(b, robots, xt, yt, circles, verts, boxes, offsets, par, visible, collision, rewards,
                  reason) -> None:
    """Obstacles in env b (target at (xt, yt)), called by :func:`enclose_env._kernels.step_observe`
    after its collision test and before its camera model: add obstacle collisions (flag, reward) and,
    with par ``occlude`` (occlusion under camera sensing), remove occluded detections from ``visible``;
    ``reason[b]`` says why a target is unseen (:class:`~enclose_env._layout.UnseenReason`). ``par``: the
    kernel's parameter vector (``enclose_env._layout.PAR``)."""
    rr, w_col, occlude = par[P_ROBOT_SAFETY_RADIUS], par[P_W_COLLISION], par[P_OCCLUDE] != 0.0
    N = robots.shape[1]
    rr2 = rr * rr
    for i in range(N):
        x, y = robots[b, i, 0], robots[b, i, 1]
        if not collision[b, i] and _hits(circles, verts, boxes, offsets, x, y, rr):
            collision[b, i] = True
            rewards[b, i] -= w_col
        if not (occlude and visible[b, i]):
            continue
        hidden = _blocked(circles, verts, boxes, offsets, x, y, xt, yt)
        if not hidden and rr2 > 0.0:
            for j in range(N):
                if j != i and _seg_point_dist2(x, y, xt, yt, robots[b, j, 0], robots[b, j, 1]) < rr2:
                    hidden = True
                    break
        if hidden:
            visible[b, i] = False
            reason[b, i] = OCCLUDED


@njit_cached(nogil=True)
def _ray_limits(poses, dirs, circles, verts, boxes, offsets, rr, step, d_hi, out) -> None:
    for k in range(poses.shape[0]):
        x, y, c, s = poses[k, 0], poses[k, 1], math.cos(poses[k, 2]), math.sin(poses[k, 2])
        for i in range(dirs.shape[0]):
            ux, uy = c * dirs[i, 0] - s * dirs[i, 1], s * dirs[i, 0] + c * dirs[i, 1]
            d = 0.0
            while d + step <= d_hi and not _hits(circles, verts, boxes, offsets, x + (d + step) * ux,
                                                   y + (d + step) * uy, rr):
                d += step
            out[k, i] = d if d + step <= d_hi else d_hi


def ray_clearance(obstacles, poses: np.ndarray, angles: np.ndarray, robot_safety_radius: float, *,
                  step: float = 0.01, d_hi: float = 100.0) -> np.ndarray:
    """(T, N) distance, m, that robot i can sit from the target along its formation ray (angle
    theta_i from the target's heading) before its disc (radius robot_safety_radius) touches an
    obstacle, for target poses (T, 3) x, y, phi: the largest multiple of ``step`` up to which every
    point of the ray keeps the disc clear (so the line of sight along the ray is clear too), capped
    at ``d_hi``. 0 when the target itself is within robot_safety_radius of an obstacle."""
    poses = np.ascontiguousarray(poses, dtype=float).reshape(-1, 3)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=-1).astype(float)
    circles, verts, boxes, offsets = pack(tuple(obstacles))
    out = np.empty((poses.shape[0], dirs.shape[0]))
    _ray_limits(poses, dirs, circles, verts, boxes, offsets, float(robot_safety_radius), float(step), float(d_hi), out)
    return out
