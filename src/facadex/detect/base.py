"""The detector protocol.

A detector looks at one rectified façade image and returns opening instances in pixels.

* ``image``: ``(H, W, 3)`` uint8, **RGB**, row 0 at the top of the façade;
* ``valid``: ``(H, W)`` bool, False where the pixel is not façade (occluded, outside the
  polygon, outside the panorama); a detector must not invent openings there;
* ``m_per_px``: the ground resolution (metres per pixel, same along both axes), so that
  sizes can be judged in metres.

Output polygons are in pixel coordinates ``(x, y) = (col, row)`` with pixel centres at
integers; a pixel spans ``[x - 0.5, x + 0.5]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One opening found in a façade image."""

    kind: str  # "window" or "door"
    polygon_px: np.ndarray  # (N, 2) float64, (x=col, y=row)
    score: float
    #: share of the outline the mask saw as glass (None: not measured)
    glazing_fraction: float | None = None


@runtime_checkable
class Detector(Protocol):
    name: str

    def detect(self, image: np.ndarray, valid: np.ndarray, m_per_px: float) -> list[Detection]:
        """Find the openings in one rectified façade image."""
        ...
