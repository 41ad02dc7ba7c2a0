"""Planes of polygons and the wall frame.

* :func:`ring_area_vectors` — Newell's method for many rings at once: the area vector
  ``A = ½ Σ p_i × p_{i+1}`` of each ring (direction = normal by the right-hand rule of the
  ring's order, length = area). CityJSON rings are counter-clockwise seen from outside, so
  for a well-oriented surface ``A`` points outward.
* :func:`fit_plane` — least-squares plane (SVD) through points.
* :func:`wall_frame` — the (u, v, n) frame of a wall, as docs/conventions.md defines it:
  ``u = normalize(up × n)`` (right, seen from outside), ``v = n × u`` (up).
"""

from __future__ import annotations

import numpy as np

from facadex.errors import GeometryError
from facadex.geometry.checks import as_points

__all__ = [
    "UP",
    "ring_area_vectors",
    "newell_normal",
    "fit_plane",
    "wall_frame",
    "plane_basis",
    "project_to_plane",
]

UP = np.array([0.0, 0.0, 1.0])


def ring_area_vectors(points: np.ndarray, ring_starts: np.ndarray) -> np.ndarray:
    """Area vectors of many rings stored back to back (Newell's method, vectorised).

    Parameters
    ----------
    points : (P, 3) float64
        The vertices of all rings, ring after ring, each ring not closed (last != first).
    ring_starts : (R,) int
        Index in ``points`` of each ring's first vertex, increasing; ring ``r`` ends where
        ring ``r + 1`` starts.

    Returns
    -------
    (R, 3) float64
        ``½ Σ (p_i − p_0) × (p_{i+1} − p_0)`` per ring: the normal times the area. Rings
        of fewer than 3 vertices give zero vectors.

    Examples
    --------
    >>> sq = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0.]])
    >>> ring_area_vectors(sq, np.array([0])).tolist()
    [[0.0, 0.0, 2.0]]
    """
    points = as_points(points, 3, "points").reshape(-1, 3)
    starts = np.asarray(ring_starts, dtype=np.int64).reshape(-1)
    if len(starts) == 0:
        return np.zeros((0, 3))
    ends = np.append(starts[1:], len(points))
    if np.any(ends <= starts):
        raise GeometryError("ring_starts must be strictly increasing and inside points (an empty ring?)")
    ring = np.repeat(np.arange(len(starts)), ends - starts)
    nxt = np.arange(len(points)) + 1
    nxt[ends - 1] = starts
    rel = points - points[starts][ring]
    cross = np.cross(rel, rel[nxt])
    return 0.5 * np.add.reduceat(cross, starts, axis=0)


def newell_normal(ring) -> np.ndarray:
    """Unit normal of one ring (right-hand rule of its vertex order).

    >>> newell_normal([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]]).round(12).tolist()
    [0.0, -1.0, 0.0]
    """
    ring = as_points(ring, 3, "ring").reshape(-1, 3)
    a = ring_area_vectors(ring, np.array([0]))[0]
    norm = np.linalg.norm(a)
    if not norm > 1e-12:
        raise GeometryError(f"ring of {len(ring)} vertices has no area; its normal is undefined")
    return a / norm


def fit_plane(points) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane through points (SVD of the centred points).

    Returns
    -------
    normal : (3,) unit
        Direction of least variance; its sign is arbitrary (orient it yourself).
    centroid : (3,)
    """
    pts = as_points(points, 3, "points").reshape(-1, 3)
    if len(pts) < 3:
        raise GeometryError(f"a plane needs at least 3 points; got {len(pts)}")
    centroid = pts.mean(axis=0)
    _, s, vt = np.linalg.svd(pts - centroid, full_matrices=False)
    if s[1] <= 1e-9 * max(s[0], 1e-300):
        raise GeometryError("the points are collinear; the plane is undefined")
    return vt[2], centroid


def wall_frame(normal, *, min_horizontal: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The wall frame ``(u, v, n)`` for an outward normal.

    ``n`` is the normalised input, ``u = normalize(up × n)`` points right seen from
    outside, ``v = n × u`` points up in the wall plane. Vectorised over leading axes.

    Raises
    ------
    GeometryError
        When the normal is (nearly) vertical, so that ``up × n`` has no direction.

    Examples
    --------
    >>> u, v, n = wall_frame([0, -1, 0])     # a wall facing south
    >>> (u.round(12) + 0.0).tolist(), (v.round(12) + 0.0).tolist()
    ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    """
    n = as_points(normal, 3, "normal")
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    if n.ndim == 1:
        length = float(np.hypot(n[0], n[1]))
        if length < min_horizontal:
            raise GeometryError(f"normal {np.asarray(normal).tolist()} is vertical: a wall frame needs a horizontal component")
        u = np.array([-n[1] / length, n[0] / length, 0.0])
        v = np.array([n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]])
        return u, v, n
    u = np.cross(UP, n)
    length = np.linalg.norm(u, axis=-1, keepdims=True)
    if np.any(length < min_horizontal):
        raise GeometryError(f"normal {np.asarray(normal).tolist()} is vertical: a wall frame needs a horizontal component")
    u = u / length
    v = np.cross(n, u)
    return u, v, n


def plane_basis(normal) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane of ``normal`` (right-handed with it).

    The wall frame's (u, v) where ``|n_z| < 0.9``, else x projected on the plane and ``n × e1``.
    """
    n = as_points(normal, 3, "normal").reshape(3)
    n = n / np.linalg.norm(n)
    if abs(n[2]) < 0.9:
        e1 = np.array([-n[1], n[0], 0.0])
    else:
        e1 = np.array([1.0 - n[0] * n[0], -n[0] * n[1], -n[0] * n[2]])
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.array([n[1] * e1[2] - n[2] * e1[1], n[2] * e1[0] - n[0] * e1[2], n[0] * e1[1] - n[1] * e1[0]])
    return e1, e2


def project_to_plane(points, origin, e1, e2) -> np.ndarray:
    """Coordinates ``((p − o)·e1, (p − o)·e2)`` of points in a plane basis, ``(..., 2)``."""
    d = as_points(points, 3, "points") - np.asarray(origin, dtype=np.float64)
    return np.stack([d @ np.asarray(e1, float), d @ np.asarray(e2, float)], axis=-1)
