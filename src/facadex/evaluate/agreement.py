"""Cross-view agreement: do two panoramas give the same openings for the same façade?

Where no ground truth exists, the openings reconstructed from two panoramas of one wall
can still be compared with each other. Two figures, both in the wall plane (metres):

* **mask IoU** — the openings of each view are rasterised as a union mask on a common
  (u, v) grid (``resolution_m``, 2 cm by default; a cell counts when its centre lies
  inside); IoU of the two masks. Optionally only inside ``region_uv`` (e.g. the part of
  the façade both panoramas saw). Both masks empty → 1 (the views agree there is
  nothing).
* **instance F1** — the openings of view A matched one-to-one to those of view B
  (:func:`facadex.evaluate.metrics.match_openings`, IoU ≥ 0.5), with precision = matched /
  n_B and recall = matched / n_A (so F1 is symmetric), and the mean IoU of the matches.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from itertools import combinations

import numpy as np

from facadex.citymodel.opening import Opening
from facadex.errors import InputError
from facadex.evaluate.metrics import DEFAULT_IOU, detection_scores, json_clean, match_openings
from facadex.geometry.polygon import points_in_polygon_grid


@dataclass(frozen=True)
class AgreementScores:
    """Agreement of two views on one façade."""

    facade_id: str
    view_a: str
    view_b: str
    n_a: int
    n_b: int
    mask_iou: float
    f1: float
    precision: float
    recall: float
    mean_iou: float
    area_a_m2: float
    area_b_m2: float

    def as_dict(self) -> dict:
        return json_clean(asdict(self))


def rasterise_openings(openings: Sequence[Opening], bounds: tuple[float, float, float, float],
                       resolution_m: float = 0.02) -> np.ndarray:
    """Union mask of opening polygons on a (u, v) grid, row 0 at ``v_max``.

    Cell ``(row, col)`` has centre ``u = u_min + (col + 0.5)·res``,
    ``v = v_max − (row + 0.5)·res`` (the rectified-image convention); it is True when that
    centre lies inside an opening.

    >>> from facadex.citymodel.opening import rectangle_uv
    >>> m = rasterise_openings([Opening("f", "window", rectangle_uv(0, 0, 1, 1))], (0, 0, 2, 1), 0.1)
    >>> m.shape, int(m.sum())
    ((10, 20), 100)
    """
    if resolution_m <= 0:
        raise InputError(f"resolution_m must be > 0; got {resolution_m}")
    u0, v0, u1, v1 = (float(b) for b in bounds)
    if not (u1 > u0 and v1 > v0):
        raise InputError(f"bounds must be (u_min, v_min, u_max, v_max) with positive size; got {bounds}")
    w = max(1, int(round((u1 - u0) / resolution_m)))
    h = max(1, int(round((v1 - v0) / resolution_m)))
    mask = np.zeros((h, w), bool)
    for o in openings:
        p = np.asarray(o.polygon_uv, float)
        # cells whose centres can lie inside the polygon's bounding box
        c0 = max(int(np.floor((p[:, 0].min() - u0) / resolution_m)), 0)
        c1 = min(int(np.ceil((p[:, 0].max() - u0) / resolution_m)), w)
        r0 = max(int(np.floor((v1 - p[:, 1].max()) / resolution_m)), 0)
        r1 = min(int(np.ceil((v1 - p[:, 1].min()) / resolution_m)), h)
        if c1 <= c0 or r1 <= r0:
            continue
        uc = u0 + (np.arange(c0, c1) + 0.5) * resolution_m
        vc = v1 - (np.arange(r0, r1) + 0.5) * resolution_m
        mask[r0:r1, c0:c1] |= points_in_polygon_grid(uc, vc, p)
    return mask


def cross_view_agreement(
    openings_a: Sequence[Opening],
    openings_b: Sequence[Opening],
    *,
    resolution_m: float = 0.02,
    bounds: tuple[float, float, float, float] | None = None,
    region_uv=None,
    iou_threshold: float = DEFAULT_IOU,
    facade_id: str | None = None,
    view_a: str = "a",
    view_b: str = "b",
) -> AgreementScores:
    """Agreement of two views' openings on one façade.

    Parameters
    ----------
    openings_a, openings_b : sequence of Opening
        The openings each view gave for the façade (any ``facade_id``; they are compared
        as one façade).
    resolution_m : float
        Grid cell for the mask IoU.
    bounds : (u_min, v_min, u_max, v_max), optional
        Grid extent (default: the bounding box of all openings, padded by one cell).
    region_uv : (N, 2) array_like, optional
        Compare only inside this polygon (the part both views saw).
    """
    a = [Opening("f", o.kind, o.polygon_uv) for o in openings_a]
    b = [Opening("f", o.kind, o.polygon_uv) for o in openings_b]
    fid = facade_id if facade_id is not None else (openings_a[0].facade_id if openings_a else
                                                    openings_b[0].facade_id if openings_b else "")
    area_a = area_b = 0.0
    if a or b:
        if bounds is None:
            pts = np.vstack([o.polygon_uv for o in a + b])
            lo, hi = pts.min(axis=0) - resolution_m, pts.max(axis=0) + resolution_m
            bounds = (lo[0], lo[1], hi[0], hi[1])
        ma = rasterise_openings(a, bounds, resolution_m)
        mb = rasterise_openings(b, bounds, resolution_m)
        if region_uv is not None:
            reg = rasterise_openings([Opening("f", "window", np.asarray(region_uv, float))], bounds, resolution_m)
            ma &= reg
            mb &= reg
        inter = np.count_nonzero(ma & mb)
        union = np.count_nonzero(ma | mb)
        mask_iou = inter / union if union else 1.0
        area_a = np.count_nonzero(ma) * resolution_m**2
        area_b = np.count_nonzero(mb) * resolution_m**2
    else:
        mask_iou = 1.0
    matches = match_openings(a, b, iou_threshold=iou_threshold)
    s = detection_scores(len(a), len(b), matches)
    return AgreementScores(fid, view_a, view_b, len(a), len(b), float(mask_iou), s.f1, s.precision, s.recall,
                           s.mean_iou, float(area_a), float(area_b))


def pairwise_agreement(openings: Sequence[Opening], *, resolution_m: float = 0.02,
                       iou_threshold: float = DEFAULT_IOU) -> list[AgreementScores]:
    """Agreement of every pair of panoramas that saw the same façade.

    Openings are grouped by ``facade_id`` and ``panorama_id`` (openings without a
    panorama id are ignored); each pair of panoramas of a façade gives one result,
    sorted by façade then panorama ids.
    """
    groups: dict[str, dict[str, list[Opening]]] = {}
    for o in openings:
        if o.panorama_id is None:
            continue
        groups.setdefault(o.facade_id, {}).setdefault(o.panorama_id, []).append(o)
    out = []
    for fid in sorted(groups):
        views = groups[fid]
        for va, vb in combinations(sorted(views), 2):
            out.append(cross_view_agreement(views[va], views[vb], resolution_m=resolution_m,
                                            iou_threshold=iou_threshold, facade_id=fid, view_a=va, view_b=vb))
    return out
