"""Ray casting against triangle soups (the buildings of a city model).

:class:`RayCaster` holds triangles in the local frame with an integer id per triangle
(typically the building index) and answers, for many rays at once,

* :meth:`RayCaster.first_hit` — distance, id and triangle of the nearest hit;
* :meth:`RayCaster.occluded` — whether anything lies between origins and targets.

Spatial index
-------------
A uniform 2D grid over x/y (cells are infinite columns in z). A triangle is stored in
every cell its xy projection overlaps (separating-axis test, not just its bounding box);
each cell also keeps the z range of its triangles. Rays walk the grid with a vectorised
2D DDA (Amanatides & Woo): at each step every live ray visits one cell; rays whose z range
inside the cell misses the cell's z range skip it; the candidate (ray, triangle) pairs are
tested with a vectorised Möller–Trumbore; a ray stops once its nearest hit lies inside the
cells already visited (or, for :meth:`occluded`, at its first blocking hit).

A ray parallel to a triangle's plane never hits it (``|det|`` below a relative tolerance):
there is no fallback to an intersection at the origin. A zero-length direction is an
error.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from facadex.errors import GeometryError, InputError
from facadex.geometry.checks import as_points

#: Relative tolerance of the Möller–Trumbore determinant (``|det| / (|e1| |e2|)``).
PARALLEL_TOL = 1e-10
#: Barycentric slack so that rays through shared triangle edges do not leak.
EDGE_TOL = 1e-9


class RayCaster:
    """Nearest-hit and occlusion queries for many rays against a triangle soup.

    Parameters
    ----------
    triangles : (T, 3, 3) float
        Triangle vertices in the local frame (metres).
    ids : (T,) int
        An id per triangle (e.g. the building index); reported by :meth:`first_hit` and
        used by ``ignore_id`` in :meth:`occluded`.
    cell_size_m : float, optional
        Grid cell size. Default: ``clip(sqrt(area / T), 2, 25)`` m, ``area`` the xy
        extent of the scene.
    chunk_rays : int
        Rays processed together (bounds the memory of the candidate pairs).
    threads : int
        Chunks cast in parallel threads (numpy releases the GIL in much of the array
        work). Only worth it on idle cores: on a busy 2-core machine 2 threads were slower
        than 1. Results do not depend on it.

    Examples
    --------
    >>> tri = np.array([[[0, 5, 0], [10, 5, 0], [0, 5, 10]]], float)
    >>> rc = RayCaster(tri, np.array([7]))
    >>> dist, ids, tris = rc.first_hit([1.0, 0.0, 1.0], [0.0, 1.0, 0.0])
    >>> float(dist), int(ids), int(tris)
    (5.0, 7, 0)
    """

    def __init__(self, triangles, ids, *, cell_size_m: float | None = None, chunk_rays: int = 32768, threads: int = 1):
        tri = np.asarray(triangles, dtype=np.float64)
        if tri.ndim != 3 or tri.shape[1:] != (3, 3):
            raise InputError(f"triangles must have shape (T, 3, 3); got {tri.shape}")
        ids = np.asarray(ids)
        if ids.shape != (tri.shape[0],) or not np.issubdtype(ids.dtype, np.integer):
            raise InputError(f"ids must be an integer array of shape ({tri.shape[0]},); got {ids.dtype} {ids.shape}")
        if not np.all(np.isfinite(tri)):
            raise InputError("triangles contain non-finite coordinates")
        self.triangles = tri
        self.ids = ids.astype(np.int64)
        self.chunk_rays = int(chunk_rays)
        self.threads = max(1, int(threads))
        self._v0 = tri[:, 0].copy()
        self._e1 = tri[:, 1] - tri[:, 0]
        self._e2 = tri[:, 2] - tri[:, 0]
        self._det_scale = np.linalg.norm(self._e1, axis=1) * np.linalg.norm(self._e2, axis=1) * PARALLEL_TOL
        self._build_grid(cell_size_m)

    # ------------------------------------------------------------------ index
    @property
    def n_triangles(self) -> int:
        return int(self.triangles.shape[0])

    @classmethod
    def from_building_mesh(cls, mesh, **kwargs) -> RayCaster:
        """Build from a ``BuildingMesh`` (``triangles``, ``building_index``)."""
        return cls(mesh.triangles, mesh.building_index, **kwargs)

    def _build_grid(self, cell_size_m):
        tri = self.triangles
        T = tri.shape[0]
        if T == 0:
            lo = np.zeros(2)
            hi = np.ones(2)
        else:
            lo = tri[..., :2].min(axis=(0, 1))
            hi = tri[..., :2].max(axis=(0, 1))
        extent = np.maximum(hi - lo, 1e-6)
        if cell_size_m is None:
            cs = float(np.clip(np.sqrt(extent[0] * extent[1] / max(T, 1)), 2.0, 25.0))
        else:
            cs = float(cell_size_m)
            if not cs > 0:
                raise InputError(f"cell_size_m must be > 0; got {cell_size_m}")
        n = np.maximum(np.ceil(extent / cs).astype(np.int64), 1)
        # keep the grid bounded in memory for absurd inputs
        while n[0] * n[1] > 4_000_000:
            cs *= 2.0
            n = np.maximum(np.ceil(extent / cs).astype(np.int64), 1)
        self.cell_size_m = cs
        self._grid_lo = lo - 1e-6
        self._n = n
        nx, ny = int(n[0]), int(n[1])
        pad = 1e-7 * cs
        if T:
            tlo = tri[..., :2].min(axis=1)
            thi = tri[..., :2].max(axis=1)
            c0 = np.clip(np.floor((tlo - self._grid_lo - pad) / cs).astype(np.int64), 0, n - 1)
            c1 = np.clip(np.floor((thi - self._grid_lo + pad) / cs).astype(np.int64), 0, n - 1)
            span = c1 - c0 + 1
            cnt = span[:, 0] * span[:, 1]
            t_of = np.repeat(np.arange(T), cnt)
            k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            cx = c0[t_of, 0] + k % span[t_of, 0]
            cy = c0[t_of, 1] + k // span[t_of, 0]
            keep = _tri_box_overlap_2d(
                tri[t_of, :, :2],
                self._grid_lo + np.stack([cx, cy], axis=1) * cs - pad,
                self._grid_lo + np.stack([cx + 1, cy + 1], axis=1) * cs + pad,
            )
            t_of, cell = t_of[keep], (cy * nx + cx)[keep]
        else:
            t_of = np.zeros(0, np.int64)
            cell = np.zeros(0, np.int64)
        order = np.argsort(cell, kind="stable")
        self._cell_tris = t_of[order]
        counts = np.bincount(cell, minlength=nx * ny)
        self._cell_count = counts
        self._cell_start = np.cumsum(counts) - counts
        zmin = np.full(nx * ny, np.inf)
        zmax = np.full(nx * ny, -np.inf)
        if T:
            np.minimum.at(zmin, cell, tri[t_of, :, 2].min(axis=1))
            np.maximum.at(zmax, cell, tri[t_of, :, 2].max(axis=1))
        self._cell_zmin = zmin
        self._cell_zmax = zmax

    # ---------------------------------------------------------------- queries
    def first_hit(self, origins, dirs, max_dist=np.inf, *, t_min: float = 1e-9):
        """Nearest hit along each ray.

        Parameters
        ----------
        origins, dirs : (..., 3) float
            Ray starts and directions (any non-zero length; normalised inside), broadcast
            against each other.
        max_dist : float or (...) float
            Hits farther than this (metres) are ignored.
        t_min : float
            Hits closer than this (metres) are ignored (a ray starting on a surface).

        Returns
        -------
        dist : (...) float64
            Distance in metres to the nearest hit; ``inf`` where nothing is hit.
        id : (...) int64
            Id of the triangle hit; -1 where nothing is hit.
        tri : (...) int64
            Index of the triangle hit; -1 where nothing is hit.
        """
        o, d, shape = self._prepare(origins, dirs)
        tmax = np.broadcast_to(np.asarray(max_dist, dtype=np.float64), shape).reshape(-1)
        dist, tri = self._cast(o, d, np.zeros_like(tmax) + t_min, tmax, None, any_hit=False)
        hit = tri >= 0
        ids = np.where(hit, self.ids[np.where(hit, tri, 0)] if self.n_triangles else -1, -1)
        return dist.reshape(shape), ids.reshape(shape), tri.reshape(shape)

    def occluded(self, origins, targets, ignore_id=None, eps: float = 1e-3, *, rel_eps: float = 1e-6):
        """Whether a triangle lies strictly between each origin and its target.

        A hit counts when its distance ``t`` satisfies ``t_min < t < L - tol`` with ``L`` the
        origin–target distance, ``tol = eps + rel_eps · L`` and ``t_min = 1e-9`` — so a
        target lying on a surface does not occlude itself — and its id differs from
        ``ignore_id``.

        Parameters
        ----------
        origins, targets : (..., 3) float
            Broadcast against each other.
        ignore_id : int or (...) int, optional
            Triangles with this id (per ray when an array) never occlude.
        eps : float
            Absolute tolerance in metres before the target.

        Returns
        -------
        (...) bool
        """
        o = as_points(origins, 3, "origins")
        t = as_points(targets, 3, "targets")
        o, t = np.broadcast_arrays(o, t)
        shape = o.shape[:-1]
        o = o.reshape(-1, 3)
        vec = t.reshape(-1, 3) - o
        L = np.linalg.norm(vec, axis=1)
        out = np.zeros(L.shape, dtype=bool)
        live = L > 0
        if ignore_id is None:
            ign = None
        else:
            ign = np.broadcast_to(np.asarray(ignore_id, dtype=np.int64), shape).reshape(-1)
        if np.any(live):
            idx = np.flatnonzero(live)
            d = vec[idx] / L[idx, None]
            tmax = L[idx] - (eps + rel_eps * L[idx])
            _, tri = self._cast(
                o[idx], d, np.full(idx.size, 1e-9), tmax,
                None if ign is None else (ign[idx], np.full(idx.size, -np.inf)), any_hit=True,
            )
            out[idx] = tri >= 0
        return out.reshape(shape)

    def blocked(self, origins, targets, own_id=None, *, eps: float = 0.05, own_tolerance: float = 0.3):
        """Occlusion of a building's own surface points, tolerant to its own mesh.

        A target (a point on a façade of building ``own_id``) is blocked when a triangle
        meets the segment more than ``own_tolerance`` before the target, or a triangle
        whose id is not ``own_id`` meets it more than ``eps`` before the target (one
        any-hit cast). So the façade never hides
        itself (even where the façade's plane and the mesh differ by a few centimetres),
        while other walls of the same building (an L-shaped block) and all other
        buildings do hide it. With ``own_id=None`` every triangle blocks from ``eps``.

        Parameters
        ----------
        origins, targets : (..., 3) float
        own_id : int or (...) int, optional
        eps, own_tolerance : float
            Metres.

        Returns
        -------
        (...) bool
        """
        if own_id is None:
            return self.occluded(origins, targets, eps=eps, rel_eps=0.0)
        o = as_points(origins, 3, "origins")
        t = as_points(targets, 3, "targets")
        o, t = np.broadcast_arrays(o, t)
        shape = o.shape[:-1]
        vec = (t - o).reshape(-1, 3)
        L = np.linalg.norm(vec, axis=1)
        own = np.broadcast_to(np.asarray(own_id, dtype=np.int64), shape).reshape(-1)
        out = np.zeros(L.shape, dtype=bool)
        live = L > eps
        if np.any(live):
            idx = np.flatnonzero(live)
            Li = L[idx]
            _, tri = self._cast(
                o.reshape(-1, 3)[idx], vec[idx] / Li[:, None], np.full(idx.size, 1e-9), Li - eps,
                (own[idx], Li - own_tolerance), any_hit=True,
            )
            out[idx] = tri >= 0
        return out.reshape(shape)

    # --------------------------------------------------------------- internals
    def _prepare(self, origins, dirs):
        o = as_points(origins, 3, "origins")
        d = as_points(dirs, 3, "dirs")
        o, d = np.broadcast_arrays(o, d)
        shape = o.shape[:-1]
        o = o.reshape(-1, 3)
        d = d.reshape(-1, 3)
        norm = np.linalg.norm(d, axis=1)
        if np.any(norm == 0) or not np.all(np.isfinite(norm)):
            raise GeometryError("ray directions must be finite and non-zero")
        return o, d / norm[:, None], shape

    def _cast(self, o, d, tmin, tmax, ignore, any_hit):
        n = o.shape[0]
        best_t = np.full(n, np.inf)
        best_tri = np.full(n, -1, dtype=np.int64)
        if self.n_triangles == 0 or n == 0:
            return best_t, best_tri

        def run(s):
            sl = slice(s, min(n, s + self.chunk_rays))
            ig = None if ignore is None else (ignore[0][sl], ignore[1][sl])
            best_t[sl], best_tri[sl] = self._cast_chunk(o[sl], d[sl], tmin[sl], tmax[sl], ig, any_hit)

        starts = range(0, n, self.chunk_rays)
        if self.threads > 1 and len(starts) > 1:
            with ThreadPoolExecutor(self.threads) as pool:  # numpy releases the GIL in the array work
                list(pool.map(run, starts))
        else:
            for s in starts:
                run(s)
        return best_t, best_tri

    def _cast_chunk(self, o, d, tmin, tmax, ignore, any_hit):
        n = o.shape[0]
        cs = self.cell_size_m
        lo = self._grid_lo
        nx, ny = int(self._n[0]), int(self._n[1])
        hi = lo + self._n * cs
        best_t = np.full(n, np.inf)
        best_tri = np.full(n, -1, dtype=np.int64)

        # clip each ray to the grid's xy box (slabs)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d[:, :2]
            ta = (lo - o[:, :2]) * inv
            tb = (hi - o[:, :2]) * inv
        par = d[:, :2] == 0
        inside = (o[:, :2] >= lo) & (o[:, :2] <= hi)
        t_near = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
        t_far = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
        t0 = np.maximum(np.maximum(t_near[:, 0], t_near[:, 1]), tmin)
        t1 = np.minimum(np.minimum(t_far[:, 0], t_far[:, 1]), tmax)
        live = t0 <= t1
        ray = np.flatnonzero(live)
        if ray.size == 0:
            return best_t, best_tri
        t_enter = t0[ray]
        t_end = t1[ray]
        oo = o[ray]
        dd = d[ray]
        p = oo[:, :2] + dd[:, :2] * t_enter[:, None]
        cell = np.clip(np.floor((p - lo) / cs).astype(np.int64), 0, self._n - 1)
        step = np.sign(dd[:, :2]).astype(np.int64)
        with np.errstate(divide="ignore", invalid="ignore"):
            adx = np.abs(dd[:, :2])
            t_delta = np.where(adx > 0, cs / adx, np.inf)
            bound = lo + (cell + (step > 0)) * cs
            t_next = np.where(adx > 0, (bound - oo[:, :2]) / dd[:, :2], np.inf)
        t_lo_ray = tmin[ray]
        ign = None if ignore is None else (ignore[0][ray], ignore[1][ray])
        cur_best = np.full(ray.size, np.inf)
        cur_tri = np.full(ray.size, -1, dtype=np.int64)

        while ray.size:
            t_exit = np.minimum(np.minimum(t_next[:, 0], t_next[:, 1]), t_end)
            cid = cell[:, 1] * nx + cell[:, 0]
            z_a = oo[:, 2] + dd[:, 2] * t_enter
            z_b = oo[:, 2] + dd[:, 2] * t_exit
            zlo = np.minimum(z_a, z_b)
            zhi = np.maximum(z_a, z_b)
            cnt = np.where((zhi >= self._cell_zmin[cid] - 1e-9) & (zlo <= self._cell_zmax[cid] + 1e-9), self._cell_count[cid], 0)
            total = int(cnt.sum())
            if total:
                self._test_pairs(cnt, cid, oo, dd, t_lo_ray, t_end, ign, cur_best, cur_tri, any_hit)
            if any_hit:
                done = (cur_tri >= 0) | (t_exit >= t_end)
            else:
                done = (cur_best <= t_exit) | (t_exit >= t_end)
            # advance along x or y
            go_x = t_next[:, 0] <= t_next[:, 1]
            t_enter = np.where(go_x, t_next[:, 0], t_next[:, 1])
            cell[go_x, 0] += step[go_x, 0]
            cell[~go_x, 1] += step[~go_x, 1]
            t_next[go_x, 0] += t_delta[go_x, 0]
            t_next[~go_x, 1] += t_delta[~go_x, 1]
            done |= (cell[:, 0] < 0) | (cell[:, 0] >= nx) | (cell[:, 1] < 0) | (cell[:, 1] >= ny)
            if np.any(done):
                best_t[ray[done]] = cur_best[done]
                best_tri[ray[done]] = cur_tri[done]
                keep = ~done
                ray = ray[keep]
                t_enter, t_end, oo, dd = t_enter[keep], t_end[keep], oo[keep], dd[keep]
                cell, step, t_delta, t_next = cell[keep], step[keep], t_delta[keep], t_next[keep]
                t_lo_ray, cur_best, cur_tri = t_lo_ray[keep], cur_best[keep], cur_tri[keep]
                if ign is not None:
                    ign = (ign[0][keep], ign[1][keep])
        return best_t, best_tri

    def _test_pairs(self, cnt, cid, oo, dd, t_lo, t_end, ign, cur_best, cur_tri, any_hit):
        nz = np.flatnonzero(cnt)
        c = cnt[nz]
        total = int(c.sum())
        first = np.cumsum(c) - c
        pr = np.repeat(nz, c)
        pos = np.arange(total) - np.repeat(first, c) + np.repeat(self._cell_start[cid[nz]], c)
        tri = self._cell_tris[pos]
        t, ok = _moller_trumbore(oo[pr], dd[pr], self._v0[tri], self._e1[tri], self._e2[tri], self._det_scale[tri])
        ok &= (t > t_lo[pr]) & (t <= t_end[pr])
        if ign is not None:  # (id, t_own): triangles of that id only count up to t_own
            ok &= (self.ids[tri] != ign[0][pr]) | (t <= ign[1][pr])
        t = np.where(ok, t, np.inf)
        gmin = np.minimum.reduceat(t, first)
        better = gmin < cur_best[nz]
        if not np.any(better):
            return
        # triangle achieving the group minimum
        is_min = ok & (t == np.repeat(gmin, c))
        hit_pairs = np.flatnonzero(is_min)
        rays_hit = pr[hit_pairs]
        win = np.full(cur_tri.shape, -1, dtype=np.int64)
        win[rays_hit[::-1]] = tri[hit_pairs[::-1]]  # first pair of each ray wins
        upd = nz[better]
        cur_best[upd] = gmin[better]
        cur_tri[upd] = win[upd]


def _moller_trumbore(o, d, v0, e1, e2, det_scale):
    """Vectorised Möller–Trumbore; returns ``(t, ok)`` per pair (``t`` meaningless where not ok)."""
    px = d[:, 1] * e2[:, 2] - d[:, 2] * e2[:, 1]
    py = d[:, 2] * e2[:, 0] - d[:, 0] * e2[:, 2]
    pz = d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]
    det = e1[:, 0] * px + e1[:, 1] * py + e1[:, 2] * pz
    ok = np.abs(det) > det_scale
    inv = 1.0 / np.where(ok, det, 1.0)
    tv = o - v0
    u = (tv[:, 0] * px + tv[:, 1] * py + tv[:, 2] * pz) * inv
    ok &= (u >= -EDGE_TOL) & (u <= 1.0 + EDGE_TOL)
    qx = tv[:, 1] * e1[:, 2] - tv[:, 2] * e1[:, 1]
    qy = tv[:, 2] * e1[:, 0] - tv[:, 0] * e1[:, 2]
    qz = tv[:, 0] * e1[:, 1] - tv[:, 1] * e1[:, 0]
    v = (d[:, 0] * qx + d[:, 1] * qy + d[:, 2] * qz) * inv
    ok &= (v >= -EDGE_TOL) & (u + v <= 1.0 + EDGE_TOL)
    t = (e2[:, 0] * qx + e2[:, 1] * qy + e2[:, 2] * qz) * inv
    return t, ok


def _tri_box_overlap_2d(tri_xy, box_lo, box_hi):
    """Separating-axis test of 2D triangles ``(P, 3, 2)`` against boxes ``(P, 2)``.

    The box axes are assumed already tested (cells come from the triangle's bounding
    box); the three edge normals of the triangle are tested here. Degenerate triangles
    (vertical walls project to segments) are handled: a zero normal never separates.
    """
    keep = np.ones(tri_xy.shape[0], dtype=bool)
    corners = np.stack(
        [box_lo, np.stack([box_hi[:, 0], box_lo[:, 1]], 1), box_hi, np.stack([box_lo[:, 0], box_hi[:, 1]], 1)], axis=1
    )  # (P, 4, 2)
    for i in range(3):
        a = tri_xy[:, i]
        b = tri_xy[:, (i + 1) % 3]
        nrm = np.stack([-(b[:, 1] - a[:, 1]), b[:, 0] - a[:, 0]], axis=1)
        pt = np.einsum("pkd,pd->pk", tri_xy, nrm)
        pb = np.einsum("pkd,pd->pk", corners, nrm)
        sep = (pb.max(axis=1) < pt.min(axis=1)) | (pb.min(axis=1) > pt.max(axis=1))
        keep &= ~sep
    return keep


def box_triangles(boxes) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned boxes → outward-oriented triangles (12 per box) and the box index.

    A small scene builder for tests and benchmarks.

    Parameters
    ----------
    boxes : (B, 6) float
        ``(xmin, ymin, zmin, xmax, ymax, zmax)`` per box.

    Returns
    -------
    triangles : (12 B, 3, 3) float64
    box_index : (12 B,) int64

    >>> tri, idx = box_triangles([[0, 0, 0, 1, 1, 1]])
    >>> tri.shape, idx.tolist() == [0] * 12
    ((12, 3, 3), True)
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 6)
    lo, hi = b[:, None, :3], b[:, None, 3:]
    bits = np.array([[(k >> 0) & 1, (k >> 1) & 1, (k >> 2) & 1] for k in range(8)], dtype=np.float64)
    corners = lo + bits[None] * (hi - lo)  # (B, 8, 3), corner k = (x bit0, y bit1, z bit2)
    # two triangles per face, counter-clockwise seen from outside
    faces = np.array(
        [
            [0, 2, 3], [0, 3, 1],  # z = min (normal -z)
            [4, 5, 7], [4, 7, 6],  # z = max (+z)
            [0, 1, 5], [0, 5, 4],  # y = min (-y)
            [2, 6, 7], [2, 7, 3],  # y = max (+y)
            [0, 4, 6], [0, 6, 2],  # x = min (-x)
            [1, 3, 7], [1, 7, 5],  # x = max (+x)
        ]
    )
    tri = corners[:, faces].reshape(-1, 3, 3)
    return tri, np.repeat(np.arange(b.shape[0]), 12)
