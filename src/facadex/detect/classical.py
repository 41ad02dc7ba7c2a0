"""The classical detector: no learning, a baseline and a fallback.

Openings differ from the wall they sit in: darker glass, another colour, strong edges
around them, and they repeat in floors and columns. The steps:

1. **Wall colour**: the median CIELAB colour of the valid pixels.
2. **Opening evidence**: a mix of darkness below the wall's lightness and colour distance
   from the wall, and edge density, each scaled by its 95th percentile, smoothed over
   ``smooth_m``; an Otsu threshold over the valid pixels, together with an absolute
   contrast of ``min_contrast`` CIELAB units (so a blank wall stays blank), makes a binary
   map, cleaned by opening/closing.
3. **Regular-grid prior**: the row profile of the binary map finds the floors (row bands
   where the profile is above half its robust maximum); inside each floor the column
   profile finds the window columns. Grid cells that are filled to at least
   ``cell_fill`` become openings of probability 0.9; components outside the grid count
   only if they are rectangular (bounding-box fill ≥ 0.7, probability 0.7).
4. **Doors**: cells / components that reach the bottom of the visible façade and are at
   least 1.8 m tall get door probability.

The probability map goes through the same post-processing as the learned models
(:func:`facadex.detect.postprocess.probabilities_to_detections`).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage

from facadex.detect.base import Detection
from facadex.detect.postprocess import (
    PostprocessConfig,
    _bottom_of_valid,
    check_inputs,
    probabilities_to_detections,
)


def _bands(profile: np.ndarray, frac: float, min_len: int) -> list[tuple[int, int]]:
    """Runs ``[a, b)`` where ``profile`` exceeds ``frac`` of its robust maximum."""
    if profile.size == 0:
        return []
    top = np.percentile(profile, 98)
    if top <= 0:
        return []
    on = np.concatenate([[False], profile > frac * top, [False]])
    d = np.diff(on.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends) if b - a >= min_len]


class ClassicalDetector:
    """Edges, colour and projection profiles with a regular-grid prior (see the module text)."""

    name = "classical"

    def __init__(self, smooth_m: float = 0.05, cell_fill: float = 0.45, band_fraction: float = 0.4,
                 min_contrast: float = 12.0,
                 postprocess: PostprocessConfig = PostprocessConfig(refine_edges=True)):
        self.smooth_m = smooth_m
        self.min_contrast = min_contrast
        self.cell_fill = cell_fill
        self.band_fraction = band_fraction
        self.postprocess = postprocess

    def opening_evidence(self, image: np.ndarray, valid: np.ndarray, m_per_px: float) -> np.ndarray:
        """Binary opening map ``(H, W)`` bool from colour and darkness (steps 1–2)."""
        lab = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2LAB).astype(np.float32)
        v = np.asarray(valid, bool)
        if v.sum() < 16:
            return np.zeros(v.shape, bool)
        wall = np.median(lab[v], axis=0)
        dark = np.maximum(wall[0] - lab[..., 0], 0)
        dist = np.sqrt(((lab[..., 1:] - wall[1:]) ** 2).sum(-1) + 0.25 * (lab[..., 0] - wall[0]) ** 2)
        # edges: glass panes and frames are busy
        grey = lab[..., 0]
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
        sig = max(self.smooth_m / m_per_px, 0.5)
        edge = cv2.GaussianBlur(np.hypot(gx, gy), (0, 0), 2 * sig)

        def scaled(a):
            s = np.percentile(a[v], 95)
            return a / s if s > 0 else a * 0

        ev = 0.55 * scaled(dark) + 0.3 * scaled(dist) + 0.15 * scaled(edge)
        ev = cv2.GaussianBlur(ev.astype(np.float32), (0, 0), sig)
        ev[~v] = 0
        u8 = np.clip(ev / max(np.percentile(ev[v], 99.5), 1e-6) * 255, 0, 255).astype(np.uint8)
        thr, _ = cv2.threshold(u8[v][:, None], 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        # and an absolute contrast: Otsu splits even a blank wall's noise in two
        contrast = cv2.GaussianBlur(np.maximum(dark, dist).astype(np.float32), (0, 0), sig)
        binary = (u8 > thr) & v & (contrast >= self.min_contrast)
        k = max(1, int(round(0.15 / m_per_px)))
        ker = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
        b = cv2.morphologyEx(binary.astype(np.uint8), cv2.MORPH_OPEN, ker)
        b = cv2.morphologyEx(b, cv2.MORPH_CLOSE, ker)
        return b.astype(bool) & v

    def predict_probabilities(self, image: np.ndarray, valid: np.ndarray, m_per_px: float) -> np.ndarray:
        """Class probabilities ``(3, H, W)`` from the evidence and the grid prior (steps 3–4)."""
        check_inputs(image, valid, m_per_px)
        v = np.asarray(valid, bool)
        b = self.opening_evidence(image, v, m_per_px)
        h, w = b.shape
        p_open = np.zeros((h, w), np.float32)
        min_len = max(2, int(round(0.3 / m_per_px)))
        nv_rows = np.maximum(v.sum(axis=1), 1)
        row_prof = b.sum(axis=1) / nv_rows
        for r0, r1 in _bands(row_prof, self.band_fraction, min_len):
            band = b[r0:r1]
            nv = np.maximum(v[r0:r1].sum(axis=0), 1)
            col_prof = band.sum(axis=0) / nv
            for c0, c1 in _bands(col_prof, self.band_fraction, min_len):
                cell = band[:, c0:c1]
                if cell.mean() >= self.cell_fill:
                    # the cell's own rows (a floor band may be taller than its windows)
                    rows = np.flatnonzero(cell.mean(axis=1) >= 0.5)
                    if rows.size:
                        p_open[r0 + rows[0]:r0 + rows[-1] + 1, c0:c1] = 0.9
        lab, n = ndimage.label(b & (p_open == 0))
        for i, sl in enumerate(ndimage.find_objects(lab), start=1):
            if sl is None:
                continue
            comp = lab[sl] == i
            if comp.mean() >= 0.7:
                p_open[sl][comp] = 0.7
        p_open[~v] = 0
        # doors: tall and standing on the bottom of the visible façade
        p_door = np.zeros_like(p_open)
        bottom = _bottom_of_valid(v)
        olab, _ = ndimage.label(p_open > 0)
        for i, sl in enumerate(ndimage.find_objects(olab), start=1):
            if sl is None:
                continue
            tall = (sl[0].stop - sl[0].start) * m_per_px >= 1.8
            bot = bottom[sl[1]]
            bot = bot[bot >= 0]
            touches = bot.size and (np.median(bot) - (sl[0].stop - 1)) * m_per_px <= 0.6
            if tall and touches:
                m = olab[sl] == i
                p_door[sl][m] = p_open[sl][m] * 0.8
        p_win = p_open - p_door
        return np.stack([1 - p_open, p_win, p_door]).astype(np.float32)

    def detect(self, image: np.ndarray, valid: np.ndarray, m_per_px: float) -> list[Detection]:
        """Openings in one rectified façade image (see :mod:`facadex.detect.base`)."""
        p = self.predict_probabilities(image, valid, m_per_px)
        return probabilities_to_detections(p, valid, m_per_px, image, self.postprocess)
