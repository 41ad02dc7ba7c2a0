"""Automatic view selection: which panoramas see each façade best.

For every façade and every placed panorama within reach (a KD-tree over camera
positions) the selection measures

* ``distance_m`` — from the camera to the closest point of the façade (exact for planar
  polygons; per-segment rectangles for chained façades);
* ``angle_deg`` — between the outward normal and the vector from the façade to the
  camera, at the façade's *reference point*: the centre of its sample points for a planar
  façade; for a chain, the sample nearest to the centre (in u, v) of the samples facing
  the camera (the visible part). 0° = head-on, 90° = grazing;
* ``visible_fraction`` — the share of the façade's sample points (a grid every
  ``sample_spacing_m``, coarsened to at most ``max_samples`` points) that face the camera
  and are not hidden: a ray from the camera to the point meets no triangle of another
  building more than 5 cm before it, and none of its own building more than 0.3 m before
  it (:meth:`RayCaster.blocked`; the façade never hides itself, other walls of the same
  building do);
* ``m_per_px`` — metres on the façade per panorama pixel at the reference point, along
  the worst-resolved direction, at the panorama's native width
  (:func:`facadex.panorama.rectify.surface_m_per_px`);

and scores the view::

    score = visible_fraction · cos(angle) · m_ref / (m_ref + m_per_px)

with ``m_ref = 1 / px_per_m`` (0.05 m for the default 20 px/m rectification): a view
that resolves the façade at the rectified resolution loses half its score to
resolution, a much sharper one almost nothing.

A candidate is rejected, in this order, when the camera is behind the façade (no sample
faces it: ``"behind"``), the angle exceeds ``max_angle_deg`` (``"too oblique (81°)"``),
or the visible fraction is below ``min_visible_fraction`` (``"occluded (visible 12%)"``).
Rays are cast only for candidates that pass the geometric tests, best provisional score
(visible fraction taken as 1) first, in rounds over all façades at once, until each
façade has ``max_views`` accepted views or no candidate left. A façade without an
accepted view records the reason of its best-rejected candidate (occluded beats too
oblique beats behind; ties by score, then angle), or ``"no panorama within 60 m"``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from facadex.errors import InputError
from facadex.panorama.rectify import facade_grid, polygon_mask, surface_m_per_px


@dataclass(frozen=True)
class ViewCandidate:
    """One (façade, panorama) pair as measured by :func:`select_views`."""

    facade_id: str
    image_id: str
    distance_m: float
    angle_deg: float
    visible_fraction: float
    m_per_px: float
    score: float


@dataclass(frozen=True)
class ViewSelection:
    """The chosen views per façade (best first) and why the others got none.

    Attributes
    ----------
    chosen : dict[str, tuple[ViewCandidate, ...]]
        Façade id → accepted views, best score first (only façades with at least one).
    rejections : dict[str, str]
        Façade id → reason, for every façade without an accepted view.
    stats : dict
        ``pairs`` (candidates within reach), ``rays`` cast, ``rounds``.
    """

    chosen: dict[str, tuple[ViewCandidate, ...]]
    rejections: dict[str, str]
    stats: dict = field(default_factory=dict, compare=False)

    def views(self, facade_id: str) -> tuple[ViewCandidate, ...]:
        """Accepted views of a façade (empty when it was rejected)."""
        return self.chosen.get(facade_id, ())

    def by_image(self) -> dict[str, list[str]]:
        """Image id → façade ids it was chosen for (decode each panorama once)."""
        out: dict[str, list[str]] = {}
        for fid, cands in self.chosen.items():
            for c in cands:
                out.setdefault(c.image_id, []).append(fid)
        return out


@dataclass
class _Samples:
    points: np.ndarray  # (S, 3)
    normals: np.ndarray  # (S, 3)
    u_axes: np.ndarray
    v_axes: np.ndarray
    uv: np.ndarray  # (S, 2)
    centre: np.ndarray  # (3,) bounding-sphere centre
    radius: float


def facade_samples(facade, spacing_m: float = 1.0, max_samples: int = 32) -> _Samples:
    """Sample points of a façade: pixel centres of a coarse rectified grid inside its polygon.

    The spacing grows above ``spacing_m`` when the façade would need more than
    ``max_samples`` points. A façade too small for any grid centre gets the mean of its
    polygon vertices as its single sample.
    """
    area = max(facade.area_m2, 1e-9)
    s = max(float(spacing_m), float(np.sqrt(area / max_samples)))
    grid = facade_grid(facade, 1.0 / s, max_size_px=10**6)
    mask = polygon_mask(facade, grid)
    uv = grid.pixel_uv()[mask]
    if uv.shape[0] > max_samples:  # the bounding box was much larger than the polygon's area
        keep = np.linspace(0, uv.shape[0] - 1, max_samples).round().astype(int)
        uv = uv[keep]
    if uv.shape[0] == 0:
        uv = np.asarray(facade.polygon_uv, float).mean(axis=0, keepdims=True)
    k = facade.segment_index(uv[:, 0])
    segs = facade.segments
    X = facade.to_local(uv)
    corners = facade.to_local(np.asarray(facade.polygon_uv, float))
    allp = np.vstack([X, corners, np.stack([s.origin for s in segs])])
    centre = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    radius = float(np.linalg.norm(allp - centre, axis=1).max())
    return _Samples(
        X,
        np.stack([s.normal for s in segs])[k],
        np.stack([s.u_axis for s in segs])[k],
        np.stack([s.v_axis for s in segs])[k],
        uv,
        centre,
        radius,
    )


def facade_distance(facade, points) -> np.ndarray:
    """Distance (m) from points ``(P, 3)`` to the closest point of the façade.

    Exact for a planar façade (its polygon); for a chain each segment is taken as the
    rectangle ``[u_start, u_end] × v_range``.
    """
    C = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if facade.is_planar:
        seg = facade.segments[0]
        d = C - seg.origin
        uc = d @ seg.u_axis + seg.u_start
        vc = d @ seg.v_axis
        h = d @ seg.normal
        dist2d, inside = _point_polygon_distance(np.stack([uc, vc], axis=1), np.asarray(facade.polygon_uv, float))
        return np.sqrt(h * h + np.where(inside, 0.0, dist2d) ** 2)
    v0, v1 = facade.v_range
    o = np.stack([s.origin for s in facade.segments])  # (K, 3)
    ua = np.stack([s.u_axis for s in facade.segments])
    va = np.stack([s.v_axis for s in facade.segments])
    L = np.array([s.u_end - s.u_start for s in facade.segments])
    d = C[:, None, :] - o[None]  # (P, K, 3)
    a = np.einsum("pkd,kd->pk", d, ua)
    b = np.einsum("pkd,kd->pk", d, va)
    q = o[None] + np.clip(a, 0.0, L)[..., None] * ua + np.clip(b, v0, v1)[..., None] * va
    return np.linalg.norm(C[:, None, :] - q, axis=2).min(axis=1)


def _point_polygon_distance(p, poly):
    """2D points ``(P, 2)`` vs a polygon ``(E, 2)``: distance to its boundary, and inside (even–odd)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    ap = p[:, None, :] - a[None]
    t = np.clip(np.sum(ap * ab, axis=2) / L2, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    dist = np.linalg.norm(p[:, None, :] - q, axis=2).min(axis=1)
    y = p[:, 1:2]
    crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = a[None, :, 0] + (y - a[None, :, 1]) * ab[None, :, 0] / ab[None, :, 1]
    inside = (np.sum(crosses & (p[:, :1] < xc), axis=1) % 2) == 1
    return dist, inside


def _widths_for(panoramas, widths) -> np.ndarray:
    if isinstance(widths, Mapping):
        missing = [p.image_id for p in panoramas if p.image_id not in widths]
        if missing:
            raise InputError(f"no native width given for panorama(s) {missing[:5]} (pass widths=)")
        return np.array([int(widths[p.image_id]) for p in panoramas], dtype=np.float64)
    w = int(widths)
    if w <= 0 or w % 2:
        raise InputError(f"widths must be a positive even pixel count or a mapping; got {widths}")
    return np.full(len(panoramas), float(w))


@dataclass
class _Pair:
    f: int  # façade index
    p: int  # panorama index
    distance: float
    angle: float
    mpp: float
    geom_score: float
    front: np.ndarray  # (S,) bool
    visible: float = np.nan


def select_views(
    facades: Sequence,
    panoramas: Sequence,
    raycaster,
    *,
    max_distance_m: float = 60.0,
    max_angle_deg: float = 75.0,
    min_visible_fraction: float = 0.3,
    max_views: int = 2,
    widths: int | Mapping[str, int] = 8000,
    px_per_m: float = 20.0,
    building_ids: Sequence[str] | None = None,
    sample_spacing_m: float = 1.0,
    max_samples: int = 32,
) -> ViewSelection:
    """Measure, score and choose the panoramas that see each façade best.

    Parameters
    ----------
    facades : sequence of Facade
    panoramas : sequence of PlacedPanorama
        (anything with ``image_id``, ``position`` and ``R_local_from_cam``).
    raycaster : RayCaster or None
        Every building of the model. ``None`` skips ray casting (visible fraction = the
        share of samples facing the camera) — for tests and quick looks.
    max_distance_m, max_angle_deg, min_visible_fraction, max_views
        Acceptance rules (see the module docstring).
    widths : int or mapping image_id → int
        Native panorama widths in pixels (for ``m_per_px``).
    px_per_m : float
        Rectification resolution; sets ``m_ref = 1 / px_per_m`` of the score.
    building_ids : sequence of str, optional
        The raycaster's id → building id (``BuildingMesh.building_ids``). When given, a
        façade's own building is recognised (its own mesh gets the 0.3 m tolerance);
        otherwise every triangle blocks from 5 cm.
    sample_spacing_m, max_samples : float, int
        Visibility sample grid.

    Returns
    -------
    ViewSelection
    """
    if max_views < 1:
        raise InputError(f"max_views must be >= 1; got {max_views}")
    pans = list(panoramas)
    facs = list(facades)
    W = _widths_for(pans, widths)
    m_ref = 1.0 / float(px_per_m)
    own_index = None
    if building_ids is not None:
        own_index = {b: i for i, b in enumerate(building_ids)}
    chosen: dict[str, tuple[ViewCandidate, ...]] = {}
    rejections: dict[str, str] = {}
    stats = {"pairs": 0, "rays": 0, "rounds": 0}
    if not facs:
        return ViewSelection(chosen, rejections, stats)
    no_reach = f"no panorama within {max_distance_m:g} m"
    if not pans:
        return ViewSelection(chosen, {f.facade_id: no_reach for f in facs}, stats)

    P = np.stack([np.asarray(p.position, float) for p in pans])
    R = np.stack([np.asarray(p.R_local_from_cam, float) for p in pans])
    tree = cKDTree(P)
    samples = [facade_samples(f, sample_spacing_m, max_samples) for f in facs]
    centres = np.stack([s.centre for s in samples])
    radii = np.array([s.radius for s in samples]) + max_distance_m
    near = tree.query_ball_point(centres, radii)
    cos_max = np.cos(np.radians(max_angle_deg))

    geo_ok: list[list[_Pair]] = []
    geo_bad: list[list[_Pair]] = []  # behind or too oblique
    for fi, (f, smp, cand) in enumerate(zip(facs, samples, near)):
        ok_list: list[_Pair] = []
        bad_list: list[_Pair] = []
        geo_ok.append(ok_list)
        geo_bad.append(bad_list)
        if not cand:
            continue
        cand = np.asarray(cand, dtype=np.int64)
        dist = facade_distance(f, P[cand])
        sel = dist <= max_distance_m
        cand, dist = cand[sel], dist[sel]
        if cand.size == 0:
            continue
        stats["pairs"] += int(cand.size)
        C = P[cand]  # (Q, 3)
        to_cam = C[:, None, :] - smp.points[None]  # (Q, S, 3)
        front = np.einsum("qsd,sd->qs", to_cam, smp.normals) > 0
        ref = _reference_sample(smp, front)  # (Q,)
        X = smp.points[ref]
        n = smp.normals[ref]
        vec = C - X
        rng = np.linalg.norm(vec, axis=1)
        cosang = np.einsum("qd,qd->q", vec, n) / np.maximum(rng, 1e-12)
        angle = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
        mpp = surface_m_per_px(X, C, R[cand], W[cand], smp.u_axes[ref], smp.v_axes[ref])
        geom = np.clip(cosang, 0.0, 1.0) * m_ref / (m_ref + mpp)
        anyfront = front.any(axis=1)
        for q in range(cand.size):
            pair = _Pair(fi, int(cand[q]), float(dist[q]), float(angle[q]), float(mpp[q]), float(geom[q]), front[q])
            if anyfront[q] and cosang[q] >= cos_max and cosang[q] > 0:
                ok_list.append(pair)
            else:
                bad_list.append(pair)
        ok_list.sort(key=lambda pr: -pr.geom_score)

    # ray casting in rounds over all façades at once
    accepted: list[list[_Pair]] = [[] for _ in facs]
    tested: list[list[_Pair]] = [[] for _ in facs]
    cursor = np.zeros(len(facs), dtype=np.int64)
    batch = max_views
    while True:
        todo: list[_Pair] = []
        for fi in range(len(facs)):
            need = max_views - len(accepted[fi])
            if need <= 0 or cursor[fi] >= len(geo_ok[fi]):
                continue
            take = geo_ok[fi][cursor[fi] : cursor[fi] + max(batch, need)]
            cursor[fi] += len(take)
            todo.extend(take)
        if not todo:
            break
        stats["rounds"] += 1
        _measure_visibility(todo, samples, facs, P, raycaster, own_index, stats)
        for pr in todo:
            tested[pr.f].append(pr)
            if pr.visible >= min_visible_fraction and len(accepted[pr.f]) < max_views:
                accepted[pr.f].append(pr)
        # keep the best views even if a later round found better ones than an earlier
        for fi in {pr.f for pr in todo}:
            accepted[fi].sort(key=lambda pr: -_score(pr))

    for fi, f in enumerate(facs):
        if accepted[fi]:
            best = sorted((pr for pr in tested[fi] if pr.visible >= min_visible_fraction), key=lambda pr: -_score(pr))
            chosen[f.facade_id] = tuple(_candidate(f, pans[pr.p], pr) for pr in best[:max_views])
            continue
        if not geo_ok[fi] and not geo_bad[fi]:
            rejections[f.facade_id] = no_reach
        elif tested[fi]:
            pr = max(tested[fi], key=_score_or_geom)
            rejections[f.facade_id] = f"occluded (visible {100 * pr.visible:.0f}%)"
        else:
            oblique = [pr for pr in geo_bad[fi] if pr.front.any() and pr.angle < 90.0]
            if oblique:
                pr = min(oblique, key=lambda pr: pr.angle)
                rejections[f.facade_id] = f"too oblique ({pr.angle:.0f}°)"
            else:
                rejections[f.facade_id] = "behind"
    return ViewSelection(chosen, rejections, stats)


def _score(pr: _Pair) -> float:
    return pr.visible * pr.geom_score


def _score_or_geom(pr: _Pair) -> tuple[float, float]:
    return (_score(pr), pr.geom_score)


def _candidate(f, pan, pr: _Pair) -> ViewCandidate:
    return ViewCandidate(
        facade_id=f.facade_id,
        image_id=pan.image_id,
        distance_m=pr.distance,
        angle_deg=pr.angle,
        visible_fraction=pr.visible,
        m_per_px=pr.mpp,
        score=_score(pr),
    )


def _reference_sample(smp: _Samples, front: np.ndarray) -> np.ndarray:
    """Index of each camera's reference sample (see the module docstring), ``(Q,)``."""
    S = smp.points.shape[0]
    if S == 1:
        return np.zeros(front.shape[0], dtype=np.int64)
    if np.all(smp.normals == smp.normals[0]):  # planar: the sample nearest to the centroid
        c = smp.uv.mean(axis=0)
        return np.full(front.shape[0], int(np.argmin(np.sum((smp.uv - c) ** 2, axis=1))), dtype=np.int64)
    w = front.astype(np.float64)
    cnt = w.sum(axis=1, keepdims=True)
    w = np.where(cnt > 0, w / np.maximum(cnt, 1), 1.0 / S)
    c = w @ smp.uv  # (Q, 2) centre of the facing samples
    d2 = np.sum((smp.uv[None] - c[:, None]) ** 2, axis=2)
    d2 = np.where(front | (cnt == 0), d2, np.inf)
    return np.argmin(d2, axis=1)


def _measure_visibility(todo, samples, facs, P, raycaster, own_index, stats):
    """Fill ``visible`` of each pair: facing samples not blocked, over all samples."""
    counts = np.array([int(pr.front.sum()) for pr in todo])
    total = int(counts.sum())
    stats["rays"] += total
    if raycaster is None or total == 0:
        for pr, c in zip(todo, counts):
            pr.visible = c / pr.front.size
        return
    origins = np.repeat(np.stack([P[pr.p] for pr in todo]), counts, axis=0)
    targets = np.concatenate([samples[pr.f].points[pr.front] for pr in todo])
    own = None
    if own_index is not None:
        own = np.repeat(np.array([own_index.get(facs[pr.f].building_id, -1) for pr in todo]), counts)
    blocked = raycaster.blocked(origins, targets, own)
    seen = np.bincount(np.repeat(np.arange(len(todo)), counts), weights=~blocked, minlength=len(todo))
    for k, pr in enumerate(todo):
        pr.visible = float(seen[k]) / pr.front.size
