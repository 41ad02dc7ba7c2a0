"""Score detector backends on the CMP validation split and on drawn toy façades.

:func:`evaluate` runs one detector over a split and returns its table row
(:class:`facadex.detect.metrics.ScoreAccumulator`); :func:`format_table` prints rows as a
Markdown table. Splits:

* ``"val"`` / ``"train"``: the CMP Facade Database split (:mod:`facadex.datasets.cmp`),
  whole-opening truth, images at their own resolution with the assigned ``m_per_px``;
* ``"toy"``: a handful of :func:`facadex.detect.toy.grid_facade` façades;
* ``"synthetic"``: rendered street panoramas rectified onto their façades with the
  renderer's truth (:mod:`facadex.datasets.synthetic_split`; a few minutes of rendering);
* ``"photo"``: the same streets with every façade dressed in a CMP **validation** photo
  (whose boxes become the truth), so real façade photos reach the detector through the
  panorama and the rectification, as in the pipeline (needs the data folder).

Backends that expose ``predict_probabilities`` (the ONNX and classical ones) also get the
raw mask IoU (argmax of the probabilities) next to the IoU of their final openings.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from facadex.datasets.cmp import load_sample, read_split
from facadex.datasets.cmp_photos import cmp_photos
from facadex.datasets.synthetic_split import synthetic_facades
from facadex.detect.base import Detector
from facadex.detect.metrics import ScoreAccumulator
from facadex.detect.oracle import OracleDetector
from facadex.detect.postprocess import probabilities_to_detections
from facadex.detect.toy import grid_facade
from facadex.errors import InputError

SPLITS = ("val", "train", "toy", "synthetic", "photo")


def iter_split(split: str, data_root: str | Path | None = None, limit: int | None = None) -> Iterator:
    """Samples with ``image, valid, m_per_px, classes, instances, instance_kinds``."""
    if split == "toy":
        params = [dict(rows=3, cols=4, seed=0), dict(rows=4, cols=6, seed=1, m_per_px=0.04),
                  dict(rows=2, cols=3, seed=2, door=False, window_w_m=0.9),
                  dict(rows=5, cols=5, seed=3, m_per_px=0.06, glass_rgb=(90, 110, 120))]
        for p in params[:limit]:
            yield "toy", grid_facade(**p)
        return
    if split in ("synthetic", "photo"):
        photos = None
        if split == "photo":
            if data_root is None:
                raise InputError("the photo split needs the data folder (--data or $FACADEX_DATA)")

            photos = cmp_photos(data_root, "val")
        for i, item in enumerate(synthetic_facades(seeds=(1, 2, 3), cameras_per_scene=2,
                                                   photos=photos, photo_fraction=1.0)):
            if limit is not None and i >= limit:
                return
            yield item
        return
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
    if data_root is None:
        raise InputError("the CMP splits need the data folder (--data or $FACADEX_DATA)")

    names = read_split(split, data_root)[:limit]
    for n in names:
        s = load_sample(n, str(data_root))
        yield n, s
        load_sample.cache_clear()


class _DetectorScore:
    """One detector's running scores over a split (openings, and the raw mask IoU)."""

    def __init__(self, detector: Detector):
        self.detector = detector
        self.acc = ScoreAccumulator(getattr(detector, "name", type(detector).__name__))
        self.mask = np.zeros((2, 3))
        self.has_probs = hasattr(detector, "predict_probabilities") and hasattr(detector, "postprocess")

    def add(self, s, valid) -> None:
        det = self.detector
        t0 = time.perf_counter()
        if isinstance(det, OracleDetector):
            dets = det.detect_labels(s.instances, s.classes, valid, s.m_per_px)
        elif self.has_probs:
            p = det.predict_probabilities(s.image, valid, s.m_per_px)
            dets = probabilities_to_detections(p, valid, s.m_per_px, s.image, det.postprocess)
            am = p.argmax(axis=0)
            for k in (1, 2):
                a, b = (am == k) & valid, (s.classes == k) & valid
                self.mask[0, k] += np.logical_and(a, b).sum()
                self.mask[1, k] += np.logical_or(a, b).sum()
        else:
            dets = det.detect(s.image, valid, s.m_per_px)
        self.acc.add(dets, s.classes, s.instances, s.instance_kinds, valid, time.perf_counter() - t0)

    def row(self, split: str) -> dict:
        row = self.acc.result()
        row["split"] = split
        if self.has_probs:
            iou = self.mask[0] / np.maximum(self.mask[1], 1)
            row["mask_window_iou"], row["mask_door_iou"] = float(iou[1]), float(iou[2])
        return row


def evaluate_many(detectors, split: str = "val", data_root=None, limit: int | None = None) -> list[dict]:
    """Score several detectors on one pass over a split (each sample is loaded or rendered
    once); returns one table row per detector, in order."""
    scores = [_DetectorScore(d) for d in detectors]
    for _, s in iter_split(split, data_root, limit):
        valid = getattr(s, "valid", None)
        if valid is None:
            valid = np.ones(s.classes.shape, bool)
        for sc in scores:
            sc.add(s, valid)
    return [sc.row(split) for sc in scores]


def evaluate(detector: Detector, split: str = "val", data_root=None, limit: int | None = None) -> dict:
    """Score one detector on a split; returns its table row (see :mod:`facadex.detect.metrics`)."""
    return evaluate_many([detector], split, data_root, limit)[0]


COLUMNS = [
    ("detector", "detector", "{}"), ("split", "split", "{}"), ("images", "images", "{}"),
    ("window IoU", "window_iou", "{:.3f}"), ("door IoU", "door_iou", "{:.3f}"),
    ("mask win IoU", "mask_window_iou", "{:.3f}"),
    ("win P", "window_precision", "{:.3f}"), ("win R", "window_recall", "{:.3f}"),
    ("win F1@.5", "window_f1", "{:.3f}"), ("win AP50", "window_ap50", "{:.3f}"),
    ("door P", "door_precision", "{:.3f}"), ("door R", "door_recall", "{:.3f}"),
    ("door F1@.5", "door_f1", "{:.3f}"), ("door AP50", "door_ap50", "{:.3f}"),
    ("opening F1@.5", "opening_f1", "{:.3f}"), ("ms/img", "ms_per_image", "{:.0f}"),
]


def format_table(rows: list[dict]) -> str:
    """Markdown table of evaluation rows (missing values as '–')."""
    head = "| " + " | ".join(c[0] for c in COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in COLUMNS) + "|"
    lines = [head, sep]
    for r in rows:
        cells = []
        for _, key, fmt in COLUMNS:
            v = r.get(key)
            if v is None or (isinstance(v, float) and not np.isfinite(v)):
                cells.append("–")
            else:
                cells.append(fmt.format(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
