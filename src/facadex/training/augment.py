"""Training crops with augmentation (numpy + OpenCV; no torch).

One call of :func:`random_crop` makes a ``size × size`` training pair from a cached sample
with a single perspective warp that combines

* **scale**: the target resolution is ``target_m_per_px · s`` with ``log s`` uniform in
  ``log(scale_range)`` (the CMP scale is itself an estimate, and rectified façades have
  some scale error);
* **perspective residue**: the four corners of the crop moved by N(0, ``corner_sigma_px``),
  the residue a slightly wrong camera pose leaves after rectification;
* a horizontal flip;

followed by colour jitter (brightness, contrast, saturation, gamma), vignetting (the
darker corners of a panorama's lens, carried onto the façade), a **low-resolution
round trip** (the crop shrunk to ``lowres_px_per_m`` and resampled back up: a façade
30–40 m from the camera is sampled at 10–15 px/m and the rectification blows it up to
20 px/m, bilinear blur and all), Gaussian blur, sensor noise, JPEG re-encoding,
occluders (random blobs whose pixels get the ignore label) and partial invalid masks
(black half-planes and boxes labelled background, as the rectification leaves where the
façade is not seen).

With ``p_door_occluder`` > 0 a car, van, person or tree is drawn in front of a door of the
crop (:mod:`facadex.training.street_occluders`) right after the warp, so that it gets the
colour and the blur of the rest of the crop; unlike the blobs its pixels **keep** their
truth: the model is asked for the door behind the car, as CMP's whole-opening boxes and
the opening convention want.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from facadex.datasets.labels import IGNORE
from facadex.training.street_occluders import occlude_ground_openings


@dataclass(frozen=True)
class AugmentConfig:
    size: int = 256
    scale_range: tuple[float, float] = (0.7, 1.4)
    corner_sigma_px: float = 3.0
    p_flip: float = 0.5
    p_blur: float = 0.3
    p_noise: float = 0.3
    p_jpeg: float = 0.3
    p_occluder: float = 0.3
    p_invalid: float = 0.3
    p_vignette: float = 0.3
    p_lowres: float = 0.3
    #: The resolution the low-resolution round trip passes through (px/m; the crop is at
    #: 20 px/m ÷ the scale factor).
    lowres_px_per_m: tuple[float, float] = (9.0, 15.0)
    #: Probability that a crop of an image with doors is centred on a random door pixel
    #: (doors are ~2 % of the pixels and one per façade at most; without it a crop seldom
    #: holds one). 0 keeps the plain uniform crop position.
    p_door_centre: float = 0.0
    #: Probability that a crop holding a door gets a street occluder (car, van, person,
    #: tree) in front of it with the truth under it kept
    #: (:func:`facadex.training.street_occluders.occlude_ground_openings`). 0: off, and
    #: no random number is drawn for it (earlier runs' crops stay the same).
    p_door_occluder: float = 0.0


def _colour(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    x = img.astype(np.float32) / 255.0
    grey = x.mean(axis=2, keepdims=True)
    x = grey + (x - grey) * rng.uniform(0.6, 1.4)  # saturation
    x = x * rng.uniform(0.75, 1.25) + rng.uniform(-0.08, 0.08)  # brightness
    m = x.mean()
    x = m + (x - m) * rng.uniform(0.7, 1.3)  # contrast
    x = x * rng.uniform(0.92, 1.08, size=3).astype(np.float32)  # white balance
    x = np.clip(x, 0, 1) ** rng.uniform(0.75, 1.35)  # gamma
    return (x * 255).astype(np.uint8)


def _vignette(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Radial fall-off ``1 − a·r²`` around a random centre (``r`` = 1 at the crop's half-diagonal)."""
    h, w = img.shape[:2]
    cy, cx = rng.uniform(-0.5, 1.5) * h, rng.uniform(-0.5, 1.5) * w
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((yy - cy) ** 2 + (xx - cx) ** 2) / (0.25 * (h * h + w * w))
    gain = np.clip(1.0 - rng.uniform(0.1, 0.35) * r2, 0.35, 1.0)
    return np.clip(img * gain[..., None], 0, 255).astype(np.uint8)


def _low_resolution(img: np.ndarray, factor: float, rng: np.random.Generator) -> np.ndarray:
    """Shrink by ``factor`` (< 1) and resample back up, as a distant façade's rectification does."""
    h, w = img.shape[:2]
    small = cv2.resize(img, (max(4, int(round(w * factor))), max(4, int(round(h * factor)))),
                       interpolation=cv2.INTER_AREA)
    up = cv2.INTER_LINEAR if rng.random() < 0.7 else cv2.INTER_CUBIC
    return cv2.resize(small, (w, h), interpolation=up)


def _occluders(img, lab, rng):
    h, w = lab.shape
    for _ in range(rng.integers(1, 4)):
        mask = np.zeros((h, w), np.uint8)
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        axes = (int(rng.integers(8, w // 4)), int(rng.integers(8, h // 4)))
        cv2.ellipse(mask, c, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        m = mask.astype(bool)
        base = rng.integers(0, 256, size=3)
        tex = rng.normal(0, rng.uniform(5, 40), size=(h, w, 1))
        img[m] = np.clip(base + tex[m], 0, 255).astype(np.uint8)
        lab[m] = IGNORE


def _invalid(img, lab, rng):
    h, w = lab.shape
    yy, xx = np.mgrid[0:h, 0:w]
    if rng.random() < 0.5:  # a half-plane (a neighbour building, the panorama's edge)
        a = rng.uniform(0, 2 * np.pi)
        d = (xx - w / 2) * np.cos(a) + (yy - h / 2) * np.sin(a)
        m = d > rng.uniform(0.1, 0.45) * min(h, w)
    else:  # a box (a car mask, a pole)
        x0, y0 = rng.integers(0, w), rng.integers(0, h)
        m = (xx >= x0) & (xx < x0 + rng.integers(10, w // 2)) & (yy >= y0) & (yy < y0 + rng.integers(10, h // 2))
    img[m] = 0
    lab[m] = 0


def random_crop(image: np.ndarray, classes: np.ndarray, m_per_px: float, target_m_per_px: float,
                rng: np.random.Generator, cfg: AugmentConfig = AugmentConfig()):
    """One augmented ``(image (S,S,3) uint8, labels (S,S) uint8)`` training pair.

    ``labels`` holds 0/1/2 and :data:`IGNORE` under occluders.
    """
    s = cfg.size
    scale = np.exp(rng.uniform(*np.log(cfg.scale_range)))
    f = m_per_px / (target_m_per_px * scale)  # source px → output px
    h, w = classes.shape
    span = s / f  # crop side in source pixels
    x0 = rng.uniform(min(0.0, w - span), max(0.0, w - span))
    y0 = rng.uniform(min(0.0, h - span), max(0.0, h - span))
    if cfg.p_door_centre > 0 and rng.random() < cfg.p_door_centre:
        rows, cols = np.nonzero(classes == 2)
        if rows.size:
            k = int(rng.integers(rows.size))
            x0 = float(np.clip(cols[k] - span / 2, min(0.0, w - span), max(0.0, w - span)))
            y0 = float(np.clip(rows[k] - span / 2, min(0.0, h - span), max(0.0, h - span)))
    src = np.array([[x0, y0], [x0 + span, y0], [x0 + span, y0 + span], [x0, y0 + span]], np.float32)
    dst = np.array([[0, 0], [s, 0], [s, s], [0, s]], np.float32)
    dst = dst + rng.normal(0, cfg.corner_sigma_px, size=(4, 2)).astype(np.float32)
    if rng.random() < cfg.p_flip:
        dst = dst[[1, 0, 3, 2]]
    M = cv2.getPerspectiveTransform(src, dst)
    interp = cv2.INTER_AREA if f < 0.7 else cv2.INTER_LINEAR
    img = cv2.warpPerspective(image, M, (s, s), flags=interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    lab = cv2.warpPerspective(classes, M, (s, s), flags=cv2.INTER_NEAREST,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    if cfg.p_door_occluder > 0 and rng.random() < cfg.p_door_occluder:
        occlude_ground_openings(img, lab, 1.0 / (target_m_per_px * scale), rng)
    img = _colour(img, rng)
    if rng.random() < cfg.p_vignette:
        img = _vignette(img, rng)
    if rng.random() < cfg.p_lowres:
        px_per_m = 1.0 / (target_m_per_px * scale)
        img = _low_resolution(img, min(1.0, rng.uniform(*cfg.lowres_px_per_m) / px_per_m), rng)
    if rng.random() < cfg.p_blur:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 1.5))
    if rng.random() < cfg.p_noise:
        img = np.clip(img + rng.normal(0, rng.uniform(2, 8), img.shape), 0, 255).astype(np.uint8)
    if rng.random() < cfg.p_jpeg:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 90))])
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    img = np.ascontiguousarray(img)
    lab = np.ascontiguousarray(lab)
    if rng.random() < cfg.p_occluder:
        _occluders(img, lab, rng)
    if rng.random() < cfg.p_invalid:
        _invalid(img, lab, rng)
    return img, lab
