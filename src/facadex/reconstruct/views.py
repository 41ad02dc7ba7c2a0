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
(visible fraction taken as 1; for a photo, as the share of samples in its frustum) first, in rounds over all façades at once, until each
façade has ``max_views`` accepted views or no candidate left. A façade without an
accepted view records the reason of its best-rejected candidate: the occluded one with
the best score if any was ray cast, else the least oblique one, else ``"behind"``; or
``"no panorama within 60 m"`` when no camera is that close to any point of it.

Perspective photos (placed records with ``is_perspective``) take part as panoramas do, but
see only their frustum (:mod:`facadex.reconstruct.frustum`): a sample counts as visible
only where it projects inside the photo, ``m_per_px`` is the pinhole projection's (the
median over the samples the photo sees), and a façade that faces a photo but lies outside
every photo's view is rejected as ``"outside the photos' field of view"``. Photos taken
from one position (to the centimetre) are one *viewpoint*: ``max_views`` counts
viewpoints, and every accepted photo of a chosen viewpoint is kept (together they see what
a panorama there would), so a façade is seen from ``max_views`` places either way.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from facadex.errors import InputError
from facadex.geometry.polygon import points_in_polygon
from facadex.panorama.rectify import surface_m_per_px
from facadex.reconstruct.frustum import frustum_masks, photo_cameras, photo_m_per_px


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
    """Sample points of a façade: centres of a regular grid over its (u, v) box, inside its polygon.

    The box is cut into ``ceil(extent / s)`` equal cells per axis, ``s`` the spacing:
    ``spacing_m``, or larger when the façade would need more than ``max_samples``
    points. A façade too small for any cell centre inside gets the mean of its polygon
    vertices as its single sample.
    """
    poly = np.asarray(facade.polygon_uv, dtype=np.float64)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    ext = np.maximum(hi - lo, 1e-9)
    area = max(facade.area_m2, 1e-9)
    s = max(float(spacing_m), float(np.sqrt(area / max_samples)))
    n = np.maximum(np.ceil(ext / s - 1e-9), 1).astype(np.int64)
    while n[0] * n[1] > 4 * max_samples and (n > 1).any():  # a polygon much smaller than its box
        n = np.maximum(n // 2, 1)
    gu = lo[0] + (np.arange(n[0]) + 0.5) * ext[0] / n[0]
    gv = lo[1] + (np.arange(n[1]) + 0.5) * ext[1] / n[1]
    uv = np.stack(np.meshgrid(gu, gv), axis=-1).reshape(-1, 2)
    is_box = poly.shape[0] == 4 and np.all((poly == lo) | (poly == hi))
    if not is_box:
        uv = uv[points_in_polygon(uv[:, 0], uv[:, 1], poly)]
    if uv.shape[0] > max_samples:
        uv = uv[np.linspace(0, uv.shape[0] - 1, max_samples).round().astype(np.int64)]
    if uv.shape[0] == 0:
        uv = poly.mean(axis=0, keepdims=True)
    segs = facade.segments
    k = facade.segment_index(uv[:, 0])
    allp = facade.to_local(np.vstack([uv, poly]))
    X = allp[: uv.shape[0]]
    centre = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    radius = float(np.linalg.norm(allp - centre, axis=1).max())
    if not facade.is_planar:  # chord corners of a curved façade are covered by its segment origins
        o = np.stack([sg.origin for sg in segs])
        radius = max(radius, float(np.linalg.norm(o - centre, axis=1).max()))
    return _Samples(
        X,
        np.stack([sg.normal for sg in segs])[k],
        np.stack([sg.u_axis for sg in segs])[k],
        np.stack([sg.v_axis for sg in segs])[k],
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
    ab = poly[np.r_[1 : len(poly), 0]] - a
    L2 = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
    ap = p[:, None, :] - a[None]
    t = np.clip(np.sum(ap * ab, axis=2) / L2, 0.0, 1.0)
    q = ap - t[..., None] * ab[None]
    dist = np.sqrt(np.min(np.sum(q * q, axis=2), axis=1))
    return dist, points_in_polygon(p[:, 0], p[:, 1], poly)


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
    min_elevation_deg: float | None = None,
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
    min_elevation_deg : float, optional
        Samples seen below this elevation (camera frame) do not count as visible: the
        panoramas' unusable bottom band (e.g. about -54° for the City of Amsterdam's car
        mask, see :func:`facadex.panorama.validity.nadir_cutoff_el_rad`).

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
    stats = {"pairs": 0, "rays": 0, "rounds": 0}
    no_reach = f"no panorama within {max_distance_m:g} m"
    if not facs:
        return ViewSelection({}, {}, stats)
    if not pans:
        return ViewSelection({}, {f.facade_id: no_reach for f in facs}, stats)

    P = np.stack([np.asarray(p.position, float) for p in pans])
    photos = photo_cameras(pans)  # None for panoramas
    photo_mpp: dict[int, float] = {}  # pair index → the photo's m_per_px there
    R = np.stack([np.asarray(p.R_local_from_cam, float) for p in pans])
    own_of_facade = np.full(len(facs), -1, dtype=np.int64)
    if building_ids is not None:
        index = {b: i for i, b in enumerate(building_ids)}
        own_of_facade = np.array([index.get(f.building_id, -1) for f in facs], dtype=np.int64)
    samples = [facade_samples(f, sample_spacing_m, max_samples) for f in facs]
    offsets = np.cumsum([0] + [smp.points.shape[0] for smp in samples])
    pts = np.concatenate([smp.points for smp in samples])
    nrm = np.concatenate([smp.normals for smp in samples])
    uax = np.concatenate([smp.u_axes for smp in samples])
    vax = np.concatenate([smp.v_axes for smp in samples])
    tree = cKDTree(P)
    centres = np.stack([smp.centre for smp in samples])
    near = tree.query_ball_point(centres, np.array([smp.radius for smp in samples]) + max_distance_m)

    # per façade: candidates within reach, facing samples, reference sample
    pf, pp, pdist, pref = [], [], [], []
    fronts: list[np.ndarray] = []  # per façade (Q_f, S_f) bool: sample faces the camera
    in_views: list[np.ndarray] = []  # ... and lies in the camera's frustum (photos)
    seeable: list[np.ndarray] = []  # ... and lies above min_elevation_deg
    sin_min_el = None if min_elevation_deg is None else np.sin(np.radians(min_elevation_deg))
    first_pair = np.zeros(len(facs) + 1, dtype=np.int64)
    for fi, (f, smp, cand) in enumerate(zip(facs, samples, near)):
        cand = np.asarray(cand, dtype=np.int64)
        if cand.size:
            dist = facade_distance(f, P[cand])
            keep = dist <= max_distance_m
            cand, dist = cand[keep], dist[keep]
        if cand.size == 0:
            fronts.append(np.zeros((0, smp.points.shape[0]), bool))
            in_views.append(fronts[-1])
            seeable.append(fronts[-1])
            first_pair[fi + 1] = first_pair[fi]
            continue
        to_pt = smp.points[None] - P[cand][:, None, :]  # (Q, S, 3) camera → sample
        front = np.einsum("qsd,sd->qs", to_pt, smp.normals) < 0
        fronts.append(front)
        in_view = front & frustum_masks(photos, cand, smp.points)
        in_views.append(in_view)
        if sin_min_el is None:
            seeable.append(in_view)
        else:  # elevation in each camera's own frame: z of R_cam_from_local · (X - C)
            z_cam = np.einsum("qsd,qd->qs", to_pt, R[cand][:, :, 2])  # the camera's up axis in local
            seeable.append(in_view & (z_cam >= sin_min_el * np.linalg.norm(to_pt, axis=2)))
        for q in np.flatnonzero([photos[i] is not None for i in cand]):
            m = photo_m_per_px(photos[cand[q]], smp.points[in_view[q]], smp.u_axes[in_view[q]], smp.v_axes[in_view[q]])
            photo_mpp[int(first_pair[fi]) + int(q)] = float(np.median(m)) if m.size else np.inf
        pf.append(np.full(cand.size, fi))
        pp.append(cand)
        pdist.append(dist)
        pref.append(offsets[fi] + _reference_sample(smp, front))
        first_pair[fi + 1] = first_pair[fi] + cand.size
    if not pf:
        return ViewSelection({}, {f.facade_id: no_reach for f in facs}, stats)
    pf = np.concatenate(pf)
    pp = np.concatenate(pp)
    pdist = np.concatenate(pdist)
    pref = np.concatenate(pref)
    n_front = np.concatenate([fr.sum(axis=1) for fr in fronts])
    n_in_view = np.concatenate([iv.sum(axis=1) for iv in in_views])
    stats["pairs"] = int(pf.size)

    # geometry of every pair at once
    X, C = pts[pref], P[pp]
    vec = C - X
    cosang = np.einsum("qd,qd->q", vec, nrm[pref]) / np.maximum(np.linalg.norm(vec, axis=1), 1e-12)
    angle = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    mpp = surface_m_per_px(X, C, R[pp], W[pp], uax[pref], vax[pref])
    if photo_mpp:
        mpp[np.fromiter(photo_mpp, np.int64)] = np.fromiter(photo_mpp.values(), np.float64)
    geom = np.clip(cosang, 0.0, 1.0) * m_ref / (m_ref + mpp)
    geo_ok = (n_in_view > 0) & (cosang >= np.cos(np.radians(max_angle_deg))) & (cosang > 0)

    # rank of each geometrically acceptable pair within its façade, best provisional score first
    # a photo's share of the façade in its frustum is known before any ray is cast: it
    # discounts the provisional score (a panorama's stays 1)
    n_samples = np.array([samples[fi].points.shape[0] for fi in pf], dtype=np.float64)
    is_photo = np.array([photos[i] is not None for i in pp], dtype=bool)
    provisional = geom * np.where(is_photo, n_in_view / n_samples, 1.0)
    order = np.lexsort((-provisional, ~geo_ok, pf))
    rank = np.empty(pf.size, dtype=np.int64)
    grp_start = first_pair[pf[order]]
    rank[order] = np.arange(pf.size) - grp_start
    visible = np.full(pf.size, np.nan)
    spot = _viewpoints(P, photos)[pp]  # photos from one position are one viewpoint
    n_ok = np.bincount(pf[geo_ok], minlength=len(facs))
    accepted = np.zeros(len(facs), dtype=np.int64)
    done_upto = np.zeros(len(facs), dtype=np.int64)  # ranks [0, done_upto) have been tested
    while True:
        need = max_views - accepted
        window = np.where(need > 0, np.minimum(done_upto + need, n_ok), done_upto)
        todo = np.flatnonzero(geo_ok & (rank >= done_upto[pf]) & (rank < window[pf]))
        if todo.size == 0:
            break
        done_upto = window
        stats["rounds"] += 1
        visible[todo] = _visible_fractions(todo, pf, pp, first_pair, seeable, samples, P, raycaster, own_of_facade, stats)
        accepted = _viewpoints_accepted(pf, spot, visible >= min_visible_fraction, len(facs))
    # the other photos of each chosen viewpoint: one more round, so that all its photos count
    rest = np.flatnonzero(geo_ok & np.isnan(visible) & is_photo)
    if rest.size:
        passed = np.flatnonzero(visible >= min_visible_fraction)
        passed = passed[np.lexsort((-(visible[passed] * geom[passed]), pf[passed]))]
        groups, starts = np.unique(pf[passed], return_index=True)
        chosen_spots = {(int(fi), int(s)) for fi, rows in zip(groups, np.split(passed, starts[1:]))
                        for s in spot[rows[_first_viewpoints(spot[rows], max_views)]]}
        todo = rest[[(int(pf[q]), int(spot[q])) in chosen_spots for q in rest]]
        if todo.size:
            stats["rounds"] += 1
            visible[todo] = _visible_fractions(todo, pf, pp, first_pair, seeable, samples, P, raycaster,
                                               own_of_facade, stats)

    score = np.where(np.isnan(visible), np.nan, visible * geom)
    chosen: dict[str, tuple[ViewCandidate, ...]] = {}
    rejections: dict[str, str] = {}
    passed = np.flatnonzero(visible >= min_visible_fraction)
    passed = passed[np.lexsort((-score[passed], pf[passed]))]
    groups, starts = np.unique(pf[passed], return_index=True)
    for fi, rows in zip(groups, np.split(passed, starts[1:])):
        f = facs[fi]
        chosen[f.facade_id] = tuple(
            ViewCandidate(f.facade_id, pans[pp[q]].image_id, float(pdist[q]), float(angle[q]), float(visible[q]),
                          float(mpp[q]), float(score[q]))
            for q in rows[_first_viewpoints(spot[rows], max_views)]
        )
    for fi, f in enumerate(facs):
        if f.facade_id in chosen:
            continue
        rows = np.arange(first_pair[fi], first_pair[fi + 1])
        if rows.size == 0:
            rejections[f.facade_id] = no_reach
            continue
        tested = rows[~np.isnan(visible[rows])]
        if tested.size:
            q = tested[np.lexsort((-geom[tested], -score[tested]))[0]]
            rejections[f.facade_id] = f"occluded (visible {100 * visible[q]:.0f}%)"
            continue
        facing = rows[(n_front[rows] > 0) & (cosang[rows] > 0)]
        oblique = facing[n_in_view[facing] > 0]
        if oblique.size:
            rejections[f.facade_id] = f"too oblique ({angle[oblique].min():.0f}°)"
        elif facing.size:
            rejections[f.facade_id] = "outside the photos' field of view"
        else:
            rejections[f.facade_id] = "behind"
    return ViewSelection(chosen, rejections, stats)


def _viewpoints(P: np.ndarray, photos: Sequence) -> np.ndarray:
    """A viewpoint id per camera: photos taken from one position (to the cm) share one, a panorama has its own."""
    key = [("photo",) + tuple(np.round(P[i], 2)) if cam is not None else ("panorama", i) for i, cam in enumerate(photos)]
    ids: dict = {}
    return np.array([ids.setdefault(k, len(ids)) for k in key], dtype=np.int64)


def _viewpoints_accepted(pf: np.ndarray, spot: np.ndarray, passed: np.ndarray, n_facades: int) -> np.ndarray:
    """Per façade, how many distinct viewpoints have an accepted view."""
    ok = np.flatnonzero(passed)
    if ok.size == 0:
        return np.zeros(n_facades, dtype=np.int64)
    pairs = np.unique(np.stack([pf[ok], spot[ok]]), axis=1)
    return np.bincount(pairs[0], minlength=n_facades)


def _first_viewpoints(spots: np.ndarray, max_views: int) -> np.ndarray:
    """Indices (in order) of the views whose viewpoint is among the first ``max_views`` distinct ones.

    >>> _first_viewpoints(np.array([4, 4, 7, 4, 9, 7]), 2).tolist()
    [0, 1, 2, 3, 5]
    """
    kept: list[int] = []
    for s in spots:
        if s not in kept and len(kept) < max_views:
            kept.append(int(s))
    return np.flatnonzero(np.isin(spots, kept))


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


def _visible_fractions(todo, pf, pp, first_pair, fronts, samples, P, raycaster, own_of_facade, stats):
    """Visible fraction of the pairs ``todo``: facing samples not blocked, over all samples."""
    masks = [fronts[pf[q]][q - first_pair[pf[q]]] for q in todo]
    counts = np.array([int(m.sum()) for m in masks], dtype=np.int64)
    n_samples = np.array([m.size for m in masks], dtype=np.float64)
    total = int(counts.sum())
    stats["rays"] += total
    if raycaster is None or total == 0:
        return counts / n_samples
    origins = np.repeat(P[pp[todo]], counts, axis=0)
    targets = np.concatenate([samples[pf[q]].points[m] for q, m in zip(todo, masks)])
    own = np.repeat(own_of_facade[pf[todo]], counts)
    own_arg = None if np.all(own < 0) else own
    blocked = raycaster.blocked(origins, targets, own_arg)
    seen = np.bincount(np.repeat(np.arange(todo.size), counts), weights=~blocked, minlength=todo.size)
    return seen / n_samples
