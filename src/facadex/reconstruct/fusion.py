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
openings less). How far the views of a façade agree is reported beside the fused openings
(:func:`pair_weights` weighs each pair; the pipeline measures each pair's mask IoU in the
wall and records their weighted mean as the façade's ``agreement``), and
:func:`facade_confidence` sums both up in one figure.
"""

from __future__ import annotations

import math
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


def fuse_views(views: list[ViewOpenings], *, match_iou: float = 0.3, seen_threshold: float = 0.5,
               contain_threshold: float = 0.7) -> list[Opening]:
    """Merge the openings of several views of the same façade (module docstring)."""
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
            seen = max((seen_fraction(e.rectified, o.polygon_uv) for e in earlier if e.rectified is not None), default=0.0)
            if seen < seen_threshold:
                fused.append(o)
                weights.append(view.weight * max(o.score, 1e-3))
        earlier.append(view)
    return fused
