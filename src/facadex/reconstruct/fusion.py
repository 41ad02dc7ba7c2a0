"""Fusion of the openings that several panoramas give for one façade.

Views are taken best first (by their view-selection score). Openings of a later view
that match an opening already kept (IoU in the wall plane ≥ ``match_iou``) refine it: the
rectangle edges become the weighted mean (weight = view score × detection score), the
kind and provenance of the heavier side stay. An opening of a later view that contains (intersection over the smaller area ≥
``contain_threshold``) a kept one that it does not match replaces it when it is larger:
the better view saw only a fragment, hidden by a tree or a car. Any other opening that only
a later view has is added when the earlier views did not see that part of the wall (less
than ``seen_fraction`` of its area valid in their rectified images): where the better view
looked and found nothing, it is trusted.

The view weight is the view-selection score (distance, angle to the normal, visible fraction,
resolution: :mod:`facadex.reconstruct.views`) times :func:`pose_weight` of the pose fit's
held-out edge residual (a view whose pose the image does not confirm moves the fused
openings less). **Registration** (a joint fit of the views of one façade, :func:`register_views`): before
merging, the views are moved onto a common frame by their matched openings. Each view's
translation in the wall against the heaviest view is found from the openings both saw
(one-to-one pairs of like size whose centres differ by one consistent shift, at least
:data:`REGISTER_MIN_PAIRS` of them), and the common frame is the mean of the views'
frames weighted by the square of their weights (below; a weight read as an inverse
uncertainty, this is the inverse-variance mean): a far view whose pose puts its windows
half a metre up the wall is moved onto the near, well-posed one, not the other way round. A shift
smaller than :data:`REGISTER_MIN_SHIFT_M` is left alone (within what the pose fits leave: averaging the edges does better there).

How far the views of a façade agree is reported beside the fused openings
(:func:`pair_weights` weighs each pair; the pipeline measures each pair's mask IoU in the
wall, on the views as registered, and records their weighted mean as the façade's
``agreement``, with each view's move onto the common frame), and
:func:`facade_confidence` sums both up in one figure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.geometry.polygon import iou_matrix, valid_polygon
from facadex.panorama.rectified import RectifiedFacade
from facadex.reconstruct.regularise import is_axis_rectangle


@dataclass(frozen=True)
class ViewOpenings:
    """The openings one panorama gave for a façade, with what that view could see."""

    panorama_id: str
    weight: float
    openings: tuple[Opening, ...]
    rectified: RectifiedFacade | None = None


def seen_fraction(rectified: RectifiedFacade, polygon_uv: np.ndarray) -> float:
    """Fraction of a polygon's bounding box that is valid in a rectified view."""
    xy = rectified.uv_to_px(polygon_uv)
    h, w = rectified.valid.shape
    x0, y0 = np.floor(xy.min(axis=0) + 0.5).astype(int)
    x1, y1 = np.ceil(xy.max(axis=0) + 0.5).astype(int)
    x0, x1 = np.clip([x0, x1], 0, w)
    y0, y1 = np.clip([y0, y1], 0, h)
    full = max((np.ptp(xy[:, 0])) * (np.ptp(xy[:, 1])), 1.0)
    if x1 <= x0 or y1 <= y0:
        return 0.0
    return float(min(1.0, rectified.valid[y0:y1, x0:x1].sum() / full))


def _merge(a: Opening, wa: float, b: Opening, wb: float) -> Opening:
    heavier = a if wa >= wb else b
    if not (is_axis_rectangle(a.polygon_uv) and is_axis_rectangle(b.polygon_uv)):
        return heavier
    ba, bb = np.array(a.bounds), np.array(b.bounds)
    u0, v0, u1, v1 = (wa * ba + wb * bb) / (wa + wb)
    return replace(heavier, polygon_uv=rectangle_uv(u0, v0, u1, v1), score=max(a.score, b.score))


def _best_containment(fused: list[Opening], o: Opening) -> tuple[int, float]:
    """The kept opening that overlaps ``o`` most, by intersection over the smaller area."""
    if not fused:
        return -1, 0.0
    po = valid_polygon(o.polygon_uv)
    best, best_i = 0.0, -1
    for i, f in enumerate(fused):
        pf = valid_polygon(f.polygon_uv)
        if not pf.intersects(po):
            continue
        small = min(pf.area, po.area)
        ios = pf.intersection(po).area / small if small > 0 else 0.0
        if ios > best:
            best, best_i = ios, i
    return best_i, best


#: Held-out edge residual (px at the pose fit's ~2048-px width) at which a view weighs half.
POSE_RESIDUAL_HALF_PX = 3.0


def pose_weight(residual_px: float | None, half_px: float = POSE_RESIDUAL_HALF_PX) -> float:
    """Weight in (0, 1] of a view from its pose fit's held-out residual: ``1 / (1 + (r / half)²)``.

    ``None`` or NaN (no fit ran: refinement off, too few edges) gives 1: nothing is known
    against the pose, as before pose fits weighed in.

    >>> pose_weight(0.0), pose_weight(3.0), round(pose_weight(6.0), 2), pose_weight(None)
    (1.0, 0.5, 0.2, 1.0)
    """
    if residual_px is None or not math.isfinite(residual_px):
        return 1.0
    return 1.0 / (1.0 + (max(float(residual_px), 0.0) / half_px) ** 2)


def facade_confidence(pose_weights: list[float], agreement: float | None) -> float:
    """A façade's confidence in [0, 1]: the best view's :func:`pose_weight`, times the
    views' agreement (mask IoU in the wall) where several views could be compared.

    >>> facade_confidence([0.5, 0.8], 0.75), facade_confidence([0.9], None)
    (0.6, 0.9)
    """
    best = max(pose_weights, default=0.0)
    return round(best * (1.0 if agreement is None else float(agreement)), 4)


def pair_weights(views: list[ViewOpenings]) -> list[tuple[int, int, float]]:
    """Every pair of views with its weight (the product of the views' quality weights), for
    a per-façade agreement that trusts pairs of good views most."""
    return [(i, j, float(views[i].weight * views[j].weight))
            for i in range(len(views)) for j in range(i + 1, len(views))]


#: Fewest matched opening pairs that register one view onto another.
REGISTER_MIN_PAIRS = 3
#: Largest registration shift searched (m): below half the spacing of a façade's windows,
#: so that a lattice shifted by one whole bay is not taken for a match.
REGISTER_MAX_SHIFT_M = 1.0
#: Shifts smaller than this are not applied (m): within what the pose fits leave, where
#: averaging the views' edges does better (on the synthetic streets with noisy poses,
#: registering shifts of 0.1-0.25 m raised the oracle's corner error, median 0.051 ->
#: 0.076 m; from 0.25 m on it left them as they were).
REGISTER_MIN_SHIFT_M = 0.25
#: Pairs agree on a shift when their centre differences lie this close to it (m).
REGISTER_TOLERANCE_M = 0.15


@dataclass(frozen=True)
class Registration:
    """The shift that puts a view's openings onto a reference view's (wall metres)."""

    du_m: float
    dv_m: float
    n_pairs: int

    @property
    def shift(self) -> np.ndarray:
        return np.array([self.du_m, self.dv_m])


def _centres_and_sizes(openings) -> tuple[np.ndarray, np.ndarray]:
    b = np.array([o.bounds for o in openings], float).reshape(-1, 4)
    return (b[:, :2] + b[:, 2:]) / 2.0, b[:, 2:] - b[:, :2]


def register_openings(reference: Sequence[Opening], other: Sequence[Opening], *,
                      max_shift_m: float = REGISTER_MAX_SHIFT_M, tolerance_m: float = REGISTER_TOLERANCE_M,
                      min_pairs: int = REGISTER_MIN_PAIRS, size_ratio: float = 1.35) -> Registration | None:
    """The translation ``t`` with ``other + t ≈ reference``, from openings both show.

    Candidate pairs are one opening of each side of like size (width and height within
    ``size_ratio``) whose centres lie within ``max_shift_m``; every pair proposes its
    centre difference as the shift, the shift that the most pairs agree with (within
    ``tolerance_m``, each opening used once; ties go to the smaller shift) wins, and the
    median of its pairs' differences is the answer. None when fewer than ``min_pairs``
    pairs agree.

    >>> from facadex.citymodel.opening import rectangle_uv
    >>> ref = [Opening("f", "window", rectangle_uv(u, 2, u + 1, 4)) for u in (0, 2, 4)]
    >>> oth = [Opening("f", "window", rectangle_uv(u + 0.1, 2.5, u + 1.1, 4.5)) for u in (0, 2, 4)]
    >>> r = register_openings(ref, oth); round(r.du_m, 2), round(r.dv_m, 2), r.n_pairs
    (-0.1, -0.5, 3)
    """
    if len(reference) < min_pairs or len(other) < min_pairs:
        return None
    ca, sa = _centres_and_sizes(reference)
    cb, sb = _centres_and_sizes(other)
    d = ca[:, None, :] - cb[None, :, :]  # (A, B, 2): the shift each pair proposes
    ratio = np.maximum(sa[:, None, :], sb[None, :, :]) / np.maximum(np.minimum(sa[:, None, :], sb[None, :, :]), 1e-6)
    cand = (np.linalg.norm(d, axis=2) <= max_shift_m) & np.all(ratio <= size_ratio, axis=2)
    ia, ib = np.nonzero(cand)
    if ia.size < min_pairs:
        return None
    best, best_key = None, (0, 0.0)
    for k in range(ia.size):
        t = d[ia[k], ib[k]]
        near = np.linalg.norm(d[ia, ib] - t, axis=1) <= tolerance_m
        # one-to-one: each opening of either side counts once
        used_a, used_b, pairs = set(), set(), []
        for j in np.flatnonzero(near)[np.argsort(np.linalg.norm(d[ia[near], ib[near]] - t, axis=1))]:
            if ia[j] not in used_a and ib[j] not in used_b:
                used_a.add(ia[j])
                used_b.add(ib[j])
                pairs.append(j)
        key = (len(pairs), -float(np.linalg.norm(t)))
        if key > best_key:
            best, best_key = pairs, key
    if best is None or len(best) < min_pairs:
        return None
    t = np.median(d[ia[best], ib[best]], axis=0)
    return Registration(float(t[0]), float(t[1]), len(best))


def _shifted(o: Opening, t: np.ndarray) -> Opening:
    return replace(o, polygon_uv=np.asarray(o.polygon_uv, float) + t)


def register_views(views: list[ViewOpenings], *, min_shift_m: float = REGISTER_MIN_SHIFT_M
                   ) -> tuple[list[ViewOpenings], list[np.ndarray]]:
    """The views moved onto a common frame by their matched openings (a joint fit).

    Each view is registered onto the heaviest (:func:`register_openings`); with ``t_v`` the
    shift that puts view ``v`` on the heaviest one (0 for it, and for a view that cannot be
    registered or needs less than ``min_shift_m``), the common frame is the mean
    ``c = Σ w_v² t_v / Σ w_v²`` (a view's weight read as its inverse uncertainty) and view
    ``v`` moves by ``t_v − c``. Returns the moved views
    and each view's move (m, in the given order).

    >>> from facadex.citymodel.opening import rectangle_uv
    >>> ws = lambda dv: tuple(Opening("f", "window", rectangle_uv(u, 2 + dv, u + 1, 4 + dv)) for u in (0, 2, 4))
    >>> _, moves = register_views([ViewOpenings("near", 3.0, ws(0.0)), ViewOpenings("far", 1.0, ws(0.4))])
    >>> [np.round(m, 2).tolist() for m in moves]
    [[0.0, 0.04], [0.0, -0.36]]
    """
    if len(views) < 2:
        return list(views), [np.zeros(2) for _ in views]
    ref = int(np.argmax([v.weight for v in views]))
    t = []
    for k, v in enumerate(views):
        r = None if k == ref else register_openings(views[ref].openings, v.openings)
        t.append(np.zeros(2) if r is None or np.linalg.norm(r.shift) < min_shift_m else r.shift)
    w = np.array([max(v.weight, 0.0) for v in views]) ** 2
    c = (w[:, None] * np.array(t)).sum(axis=0) / max(w.sum(), 1e-12)
    moves = [tk - c for tk in t]
    if not any(np.any(tk) for tk in t):
        return list(views), [np.zeros(2) for _ in views]
    out = [replace(v, openings=tuple(_shifted(o, m) for o in v.openings)) for v, m in zip(views, moves)]
    return out, moves


def fuse_views(views: list[ViewOpenings], *, match_iou: float = 0.3, seen_threshold: float = 0.5,
               contain_threshold: float = 0.7, register: bool = True) -> list[Opening]:
    """Merge the openings of several views of the same façade (module docstring); with
    ``register``, the views are first moved onto a common frame (:func:`register_views`)."""
    moved = {}  # id(view) -> its move: its rectified image stays in its own frame
    if register:
        views, moves = register_views(list(views))
        moved = {id(v): m for v, m in zip(views, moves)}
    views = sorted(views, key=lambda v: -v.weight)
    if not views:
        return []
    fused = list(views[0].openings)
    weights = [views[0].weight * max(o.score, 1e-3) for o in fused]
    earlier = [views[0]]
    for view in views[1:]:
        new = list(view.openings)
        matched_new = set()
        if fused and new:
            m = iou_matrix([o.polygon_uv for o in fused], [o.polygon_uv for o in new])
            rows, cols = linear_sum_assignment(-m)
            for i, j in zip(rows, cols):
                if m[i, j] >= match_iou:
                    wj = view.weight * max(new[j].score, 1e-3)
                    fused[i] = _merge(fused[i], weights[i], new[j], wj)
                    weights[i] += wj
                    matched_new.add(j)
        for j, o in enumerate(new):
            if j in matched_new:
                continue
            i, ios = _best_containment(fused, o)
            if ios >= contain_threshold:
                # one view saw a fragment of what the other saw whole (a tree, a car in
                # front): the whole one stands
                if o.area_m2 > fused[i].area_m2:
                    fused[i] = o
                    weights[i] = view.weight * max(o.score, 1e-3)
                continue
            seen = max((seen_fraction(e.rectified, o.polygon_uv - moved.get(id(e), 0.0)) for e in earlier
                        if e.rectified is not None), default=0.0)
            if seen < seen_threshold:
                fused.append(o)
                weights.append(view.weight * max(o.score, 1e-3))
        earlier.append(view)
    return fused
