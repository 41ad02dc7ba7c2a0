"""Drawn façades with known openings, for tests and a quick sanity split.

:func:`grid_facade` paints a light, slightly textured wall with a regular grid of dark
windows (panes, frames) and, optionally, a door on the ground floor, at a given pixel
size. It returns the image with its truth label images, so any backend can be scored
against it with :class:`facadex.detect.metrics.ScoreAccumulator`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ToyFacade:
    image: np.ndarray = field(repr=False)  # (H, W, 3) uint8 RGB
    valid: np.ndarray = field(repr=False)  # (H, W) bool
    classes: np.ndarray = field(repr=False)  # 0 bg, 1 window, 2 door
    instances: np.ndarray = field(repr=False)  # 0 none, k instance k
    instance_kinds: tuple[str, ...]
    m_per_px: float


def grid_facade(rows: int = 4, cols: int = 5, m_per_px: float = 0.05, window_w_m: float = 1.2,
                window_h_m: float = 1.5, bay_m: float = 2.8, floor_m: float = 3.0, door: bool = True,
                seed: int = 0, wall_rgb=(214, 200, 180), glass_rgb=(55, 65, 80)) -> ToyFacade:
    """A façade of ``rows × cols`` windows (the ground floor's middle bay a door if ``door``).

    >>> f = grid_facade(2, 3, door=False)
    >>> f.instance_kinds
    ('window', 'window', 'window', 'window', 'window', 'window')
    """
    rng = np.random.default_rng(seed)
    W = int(round((cols * bay_m) / m_per_px))
    H = int(round((rows * floor_m + 0.5) / m_per_px))
    img = np.empty((H, W, 3), np.float32)
    img[:] = wall_rgb
    img += rng.normal(0, 4, size=(H, W, 1))
    classes = np.zeros((H, W), np.uint8)
    instances = np.zeros((H, W), np.int32)
    kinds: list[str] = []
    ww, wh = window_w_m / m_per_px, window_h_m / m_per_px
    for r in range(rows):
        floor_bottom = H - 0.5 / m_per_px - r * floor_m / m_per_px  # v of this floor's base (rows)
        for c in range(cols):
            cx = (c + 0.5) * bay_m / m_per_px
            if door and r == 0 and c == cols // 2:
                dw, dh = 1.1 / m_per_px, 2.2 / m_per_px
                x0, x1 = int(round(cx - dw / 2)), int(round(cx + dw / 2))
                y1 = H
                y0 = int(round(H - dh))
                img[y0:y1, x0:x1] = (90, 60, 40)
                img[y0:y1, x0:x1] += rng.normal(0, 5, size=(y1 - y0, x1 - x0, 1))
                kinds.append("door")
                classes[y0:y1, x0:x1] = 2
                instances[y0:y1, x0:x1] = len(kinds)
                continue
            sill = floor_bottom - 0.9 / m_per_px
            x0, x1 = int(round(cx - ww / 2)), int(round(cx + ww / 2))
            y0, y1 = int(round(sill - wh)), int(round(sill))
            img[y0:y1, x0:x1] = glass_rgb
            img[y0:y1, x0:x1] += rng.normal(0, 6, size=(y1 - y0, x1 - x0, 1))
            f = max(1, int(round(0.06 / m_per_px)))  # frame and mullion, lighter
            img[y0:y0 + f, x0:x1] = (235, 235, 235)
            img[y1 - f:y1, x0:x1] = (235, 235, 235)
            img[y0:y1, x0:x0 + f] = (235, 235, 235)
            img[y0:y1, x1 - f:x1] = (235, 235, 235)
            mid = (x0 + x1) // 2
            img[y0:y1, mid - f // 2:mid - f // 2 + f] = (235, 235, 235)
            kinds.append("window")
            classes[y0:y1, x0:x1] = 1
            instances[y0:y1, x0:x1] = len(kinds)
    image = np.clip(img, 0, 255).astype(np.uint8)
    return ToyFacade(image, np.ones((H, W), bool), classes, instances, tuple(kinds), m_per_px)
