"""Detector scores: pixel IoU per class, instance precision / recall / F1 at IoU 0.5, AP50.

All scores compare detections with truth label images of the same façade image:

* **pixel IoU** of a class: detections rasterised (pixel centres inside the polygon; a
  door drawn over a window), intersection over union with the true class pixels, summed
  over all images before dividing, invalid pixels ignored;
* **instances**: a detection matches the unmatched true instance of its class with the
  highest mask IoU if that IoU is ≥ 0.5, detections taken by descending score (the
  PASCAL VOC rule); precision = TP / detections, recall = TP / true instances,
  F1 = 2PR / (P + R); "opening" is the same with the class ignored;
* **AP50**: the area under the precision–recall curve of that ranking (all-points
  interpolation, VOC 2010+).

True instances lying mostly under the invalid mask are not counted (a detector must not
invent them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from facadex.detect.base import Detection

KINDS = ("window", "door")
_CLS = {"window": 1, "door": 2}


def rasterize_polygon(poly: np.ndarray, shape: tuple[int, int]):
    """Pixels whose centres lie inside ``poly`` (x=col, y=row), as ``(mask, (r0, c0))``.

    ``mask`` covers only the polygon's bounding box, whose top-left pixel is ``(r0, c0)``.

    >>> m, o = rasterize_polygon(np.array([[1.5, 1.5], [4.5, 1.5], [4.5, 3.5], [1.5, 3.5]]), (10, 10))
    >>> int(m.sum()), o
    (6, (2, 2))
    """
    poly = np.asarray(poly, dtype=np.float64)
    h, w = shape
    c0 = max(0, int(np.ceil(poly[:, 0].min())))
    c1 = min(w - 1, int(np.floor(poly[:, 0].max())))
    r0 = max(0, int(np.ceil(poly[:, 1].min())))
    r1 = min(h - 1, int(np.floor(poly[:, 1].max())))
    if c1 < c0 or r1 < r0:
        return np.zeros((0, 0), bool), (r0, c0)
    ys = np.arange(r0, r1 + 1, dtype=np.float64)[:, None, None]
    xs = np.arange(c0, c1 + 1, dtype=np.float64)[None, :, None]
    xa, ya = poly[:, 0], poly[:, 1]
    xb, yb = np.roll(xa, -1), np.roll(ya, -1)
    crosses = (ya > ys) != (yb > ys)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = xa + (ys - ya) * (xb - xa) / (yb - ya)
    inside = np.logical_and(crosses, xs < xint).sum(axis=2) % 2 == 1
    return inside, (r0, c0)


def detections_to_labels(detections: list[Detection], shape: tuple[int, int]):
    """``(classes uint8, instances int32)`` images of detections (doors drawn last)."""
    classes = np.zeros(shape, np.uint8)
    instances = np.zeros(shape, np.int32)
    order = sorted(range(len(detections)), key=lambda i: detections[i].kind == "door")
    for i in order:
        d = detections[i]
        m, (r0, c0) = rasterize_polygon(d.polygon_px, shape)
        if m.size == 0:
            continue
        sl = (slice(r0, r0 + m.shape[0]), slice(c0, c0 + m.shape[1]))
        classes[sl][m] = _CLS[d.kind]
        instances[sl][m] = i + 1
    return classes, instances


@dataclass
class _Masks:
    kinds: list
    scores: list
    masks: list  # (mask, r0, c0)


def _true_instances(instances, kinds, valid, max_invalid=0.5) -> _Masks:
    out = _Masks([], [], [])
    for k, sl in enumerate(ndimage.find_objects(np.asarray(instances)), start=1):
        if sl is None or k > len(kinds):
            continue
        m = instances[sl] == k
        if (m & ~valid[sl]).sum() > max_invalid * m.sum():
            continue
        out.kinds.append(kinds[k - 1])
        out.scores.append(1.0)
        out.masks.append((m, sl[0].start, sl[1].start))
    return out


def _iou(a, b) -> float:
    ma, ra, ca = a
    mb, rb, cb = b
    r0, c0 = max(ra, rb), max(ca, cb)
    r1 = min(ra + ma.shape[0], rb + mb.shape[0])
    c1 = min(ca + ma.shape[1], cb + mb.shape[1])
    if r1 <= r0 or c1 <= c0:
        return 0.0
    inter = np.logical_and(ma[r0 - ra:r1 - ra, c0 - ca:c1 - ca], mb[r0 - rb:r1 - rb, c0 - cb:c1 - cb]).sum()
    union = ma.sum() + mb.sum() - inter
    return float(inter / union) if union else 0.0


def match(pred: _Masks, true: _Masks, kind: str | None, iou_min: float = 0.5):
    """Greedy VOC matching; returns (scores, is_tp, n_true) for one kind (None: any)."""
    pi = [i for i, k in enumerate(pred.kinds) if kind is None or k == kind]
    ti = [j for j, k in enumerate(true.kinds) if kind is None or k == kind]
    pi.sort(key=lambda i: -pred.scores[i])
    used = set()
    scores, tps = [], []
    for i in pi:
        best, bj = iou_min, None
        for j in ti:
            if j in used:
                continue
            v = _iou(pred.masks[i], true.masks[j])
            if v >= best:
                best, bj = v, j
        scores.append(pred.scores[i])
        tps.append(bj is not None)
        if bj is not None:
            used.add(bj)
    return scores, tps, len(ti)


def average_precision(scores, is_tp, n_true: int) -> float:
    """VOC all-points AP of a ranked list.

    >>> average_precision([0.9, 0.8, 0.7], [True, False, True], 2)
    0.8333333333333333
    """
    if n_true == 0:
        return float("nan")
    if len(scores) == 0:
        return 0.0
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    tp = np.asarray(is_tp, dtype=np.float64)[order]
    ctp = np.cumsum(tp)
    rec = ctp / n_true
    prec = ctp / np.arange(1, len(tp) + 1)
    mrec = np.concatenate([[0.0], rec, [1.0]])
    mpre = np.concatenate([[0.0], prec, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    idx = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]))


@dataclass
class ScoreAccumulator:
    """Adds up the scores of a detector over images; :meth:`result` gives the table row."""

    name: str
    inter: np.ndarray = field(default_factory=lambda: np.zeros(3))
    union: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ranked: dict = field(default_factory=lambda: {k: ([], [], 0) for k in (*KINDS, "opening")})
    n_images: int = 0
    seconds: float = 0.0

    def add(self, detections: list[Detection], true_classes: np.ndarray, true_instances: np.ndarray,
            true_kinds, valid: np.ndarray | None = None, seconds: float = 0.0) -> None:
        shape = true_classes.shape
        valid = np.ones(shape, bool) if valid is None else np.asarray(valid, bool)
        pc, _ = detections_to_labels(detections, shape)
        for k in (1, 2):
            a = (pc == k) & valid
            b = (true_classes == k) & valid
            self.inter[k] += np.logical_and(a, b).sum()
            self.union[k] += np.logical_or(a, b).sum()
        pred = _Masks([], [], [])
        for d in detections:
            m, (r0, c0) = rasterize_polygon(d.polygon_px, shape)
            if m.size and m.any():
                pred.kinds.append(d.kind)
                pred.scores.append(float(d.score))
                pred.masks.append((m, r0, c0))
        true = _true_instances(np.asarray(true_instances), list(true_kinds), valid)
        for k in (*KINDS, "opening"):
            s, t, n = match(pred, true, None if k == "opening" else k)
            S, T, N = self.ranked[k]
            self.ranked[k] = (S + s, T + t, N + n)
        self.n_images += 1
        self.seconds += seconds

    def result(self) -> dict:
        iou = self.inter / np.maximum(self.union, 1)
        row = {"detector": self.name, "images": self.n_images,
               "window_iou": float(iou[1]), "door_iou": float(iou[2])}
        for k in (*KINDS, "opening"):
            s, t, n = self.ranked[k]
            tp = int(np.sum(t))
            p = tp / len(t) if t else float("nan") if n == 0 else 0.0
            r = tp / n if n else float("nan")
            f1 = 2 * p * r / (p + r) if (p + r) > 0 else 0.0
            row.update({f"{k}_precision": p, f"{k}_recall": r, f"{k}_f1": f1,
                        f"{k}_ap50": average_precision(s, t, n), f"{k}_n_true": n, f"{k}_n_pred": len(t)})
        row["ms_per_image"] = 1000 * self.seconds / max(self.n_images, 1)
        return row
