"""The model card's evidence beyond the score table (numpy + OpenCV; no torch, no matplotlib).

* :func:`scores_by_street_kind`: the detector scored per kind of rendered street (canal,
  modern, mixed) and per panorama width (2048 px: a demo's blurry façades; 4096 px), on
  evaluation seeds that training never uses;
* :func:`worst_images` and :func:`worst_images_grid`: the CMP validation images where the
  detector loses the most window instances, drawn as truth | prediction pairs;
* :func:`training_curve`: loss and validation IoU per epoch from a run's ``history.json``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from facadex.datasets.synthetic_split import synthetic_facades
from facadex.detect.base import Detection, Detector
from facadex.detect.evaluate import iter_split
from facadex.detect.metrics import ScoreAccumulator
from facadex.errors import OutputError

#: Street kinds and panorama widths of :func:`scores_by_street_kind`.
STREET_KINDS = ("canal", "modern", "mixed")
KIND_WIDTHS = (2048, 4096)
TRUTH_RGB = (40, 220, 40)
WINDOW_RGB = (230, 30, 30)
DOOR_RGB = (40, 90, 255)


def scores_by_street_kind(detector: Detector, kinds=STREET_KINDS, widths=KIND_WIDTHS, seed: int = 1,
                          cameras: int = 2) -> list[dict]:
    """One score row per (street kind, panorama width): ``split`` = ``"<kind> <width> px"``.

    Each row scores the rectified façades of one rendered street (``seed``; the evaluation
    seeds 1–3 are far from the training streets') seen from ``cameras`` camera spots.
    """
    rows = []
    for kind in kinds:
        for width in widths:
            acc = ScoreAccumulator(getattr(detector, "name", type(detector).__name__))
            for _, f in synthetic_facades(seeds=(seed,), width=width, kind=kind, cameras_per_scene=cameras):
                t0 = time.perf_counter()
                dets = detector.detect(f.image, f.valid, f.m_per_px)
                acc.add(dets, f.classes, f.instances, f.instance_kinds, f.valid, time.perf_counter() - t0)
            row = acc.result()
            row["split"] = f"{kind} {width} px"
            rows.append(row)
    return rows


@dataclass(frozen=True)
class ImageResult:
    """One validation image with its truth, the detections and its window scores."""

    name: str
    image: np.ndarray = field(repr=False)
    instances: np.ndarray = field(repr=False)
    detections: tuple[Detection, ...] = field(repr=False)
    n_true: int
    n_pred: int
    f1: float

    @property
    def lost(self) -> int:
        """Window instances the image costs the split: missed truths plus spurious detections."""
        tp = round(0.5 * self.f1 * (self.n_true + self.n_pred))
        return self.n_true + self.n_pred - 2 * tp


def worst_images(detector: Detector, data_root, n: int = 4, split: str = "val") -> list[ImageResult]:
    """The ``n`` images of a CMP split that lose the most window instances (see
    :attr:`ImageResult.lost`), worst first."""
    kept: list[ImageResult] = []
    for name, s in iter_split(split, data_root):
        valid = np.ones(s.classes.shape, bool)
        dets = detector.detect(s.image, valid, s.m_per_px)
        acc = ScoreAccumulator(name)
        acc.add(dets, s.classes, s.instances, s.instance_kinds, valid)
        r = acc.result()
        kept.append(ImageResult(name, s.image, s.instances, tuple(dets), int(r["window_n_true"]),
                                int(r["window_n_pred"]), float(r["window_f1"])))
        kept = sorted(kept, key=lambda x: -x.lost)[:n]  # hold n images, not the split
    return kept


def _outlines(image: np.ndarray, polygons, colours, scale: float) -> np.ndarray:
    out = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    for poly, rgb in zip(polygons, colours):
        pts = np.round((np.asarray(poly, float) + 0.5) * scale - 0.5).astype(np.int32)
        cv2.polylines(out, [pts], True, rgb, 1, cv2.LINE_AA)
    return out


def _truth_polygons(instances: np.ndarray) -> list[np.ndarray]:
    polys = []
    for k in range(1, int(instances.max()) + 1):
        m = (instances == k).astype(np.uint8)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        polys += [c[:, 0, :].astype(float) for c in contours if len(c) >= 3]
    return polys


def _caption(panel: np.ndarray, text: str) -> np.ndarray:
    bar = np.full((18, panel.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, panel], axis=0)


def worst_images_grid(results: list[ImageResult], height: int = 300) -> np.ndarray:
    """RGB grid, one row per image: truth outlines (green) | detections (red windows, blue
    doors), each panel ``height`` px high with its caption."""
    rows = []
    for r in results:
        scale = height / r.image.shape[0]
        truth = _outlines(r.image, _truth_polygons(r.instances), [TRUTH_RGB] * 10**6, scale)
        pred = _outlines(r.image, [d.polygon_px for d in r.detections],
                         [WINDOW_RGB if d.kind == "window" else DOOR_RGB for d in r.detections], scale)
        gap = np.full((truth.shape[0] + 18, 6, 3), 255, np.uint8)
        rows.append(np.concatenate([_caption(truth, f"{r.name}: truth, {r.n_true} windows"), gap,
                                    _caption(pred, f"detected {r.n_pred}, window F1 {r.f1:.2f}")], axis=1))
    width = max(x.shape[1] for x in rows)
    rows = [np.pad(x, ((0, 6), (0, width - x.shape[1]), (0, 0)), constant_values=255) for x in rows]
    return np.concatenate(rows, axis=0)


def training_curve(history: list[dict], size=(720, 360)) -> np.ndarray:
    """RGB chart of a run's ``history.json``: training loss (black, left axis) and the
    validation window IoU at the training scale (red, right axis) per epoch."""
    w, h = size
    left, right, top, bottom = 60, 60, 30, 40
    img = np.full((h, w, 3), 255, np.uint8)
    epochs = np.array([r["epoch"] for r in history], float)
    loss = np.array([r["loss"] for r in history], float)
    val = [(r["epoch"], r["window_iou"]) for r in history if "window_iou" in r]
    x0, x1 = epochs.min(), max(epochs.max(), epochs.min() + 1)
    lo, hi = float(loss.min()), float(loss.max())
    lo, hi = lo - 0.05 * (hi - lo + 1e-6), hi + 0.05 * (hi - lo + 1e-6)

    def px(e, y, ylo, yhi):
        return (int(left + (e - x0) / (x1 - x0) * (w - left - right)),
                int(h - bottom - (y - ylo) / (yhi - ylo) * (h - top - bottom)))

    cv2.rectangle(img, (left, top), (w - right, h - bottom), (160, 160, 160), 1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for k in range(5):
        f = k / 4
        y = int(h - bottom - f * (h - top - bottom))
        cv2.putText(img, f"{lo + f * (hi - lo):.3f}", (4, y + 4), font, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
        e = x0 + f * (x1 - x0)
        cv2.putText(img, f"{e:.0f}", (px(e, lo, lo, hi)[0] - 8, h - bottom + 15), font, 0.35, (0, 0, 0), 1,
                    cv2.LINE_AA)
    pts = np.array([px(e, y, lo, hi) for e, y in zip(epochs, loss)], np.int32)
    cv2.polylines(img, [pts], False, (0, 0, 0), 1, cv2.LINE_AA)
    if val:
        vlo = min(v for _, v in val)
        vhi = max(v for _, v in val)
        vlo, vhi = vlo - 0.1 * (vhi - vlo + 1e-3), vhi + 0.1 * (vhi - vlo + 1e-3)
        vp = np.array([px(e, v, vlo, vhi) for e, v in val], np.int32)
        cv2.polylines(img, [vp], False, (220, 30, 30), 1, cv2.LINE_AA)
        for p in vp:
            cv2.circle(img, tuple(int(c) for c in p), 3, (220, 30, 30), -1, cv2.LINE_AA)
        for k in range(5):
            f = k / 4
            y = int(h - bottom - f * (h - top - bottom))
            cv2.putText(img, f"{vlo + f * (vhi - vlo):.3f}", (w - right + 4, y + 4), font, 0.35, (220, 30, 30), 1,
                        cv2.LINE_AA)
    cv2.putText(img, "training loss (black) and validation window IoU (red) per epoch", (left, 18), font, 0.45,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "epoch", (w // 2 - 20, h - 8), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def write_png(path: str | Path, rgb: np.ndarray, levels: int | None = None) -> Path:
    """Write an RGB image as a compressed PNG; ``levels`` (e.g. 16) posterises each channel
    to that many values first, which makes a photograph's PNG several times smaller."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if levels is not None:
        step = 256 // levels
        rgb = (rgb // step) * step + step // 2
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OutputError(f"cannot write {path}: check that the folder is writable")
    return path
