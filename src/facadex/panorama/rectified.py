"""The rectified façade image and its pixel ↔ (u, v) mapping.

A rectified façade is the panorama resampled onto the façade's (u, v) frame at
``px_per_m`` pixels per metre. Row 0 is the top. Pixel centre ``(col, row)`` sits at::

    u = u_min + (col + 0.5) / px_per_m
    v = v_max - (row + 0.5) / px_per_m

so a pixel covers ``[u_min + col/ppm, u_min + (col+1)/ppm]`` and the image spans exactly
``[u_min, u_min + W/ppm] × [v_max - H/ppm, v_max]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facadex.geometry.checks import as_points


@dataclass(frozen=True)
class RectifiedFacade:
    """A façade image in metric (u, v) with its validity mask.

    Attributes
    ----------
    facade_id, panorama_id : str
    image : (H, W, 3) uint8 RGB
    valid : (H, W) bool
        True where the pixel shows this façade: inside its polygon, inside the panorama's
        usable area, not hidden by another building, dense enough.
    px_per_m : float
    u_min, v_max : float
        (u, v) of the image's top-left corner (not a pixel centre).
    m_per_px_source : (H, W) float32 or None
        Metres on the façade per source-panorama pixel (the native resolution there).
    """

    facade_id: str
    panorama_id: str
    image: np.ndarray
    valid: np.ndarray
    px_per_m: float
    u_min: float
    v_max: float
    m_per_px_source: np.ndarray | None = field(default=None, repr=False)

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape

    @property
    def m_per_px(self) -> float:
        return 1.0 / self.px_per_m

    def px_to_uv(self, xy) -> np.ndarray:
        """Pixel coordinates ``(x=col, y=row)`` (centres at integers) → (u, v)."""
        xy = as_points(xy, 2, "xy")
        u = self.u_min + (xy[..., 0] + 0.5) / self.px_per_m
        v = self.v_max - (xy[..., 1] + 0.5) / self.px_per_m
        return np.stack([u, v], axis=-1)

    def uv_to_px(self, uv) -> np.ndarray:
        """(u, v) → pixel coordinates ``(x=col, y=row)``."""
        uv = as_points(uv, 2, "uv")
        x = (uv[..., 0] - self.u_min) * self.px_per_m - 0.5
        y = (self.v_max - uv[..., 1]) * self.px_per_m - 0.5
        return np.stack([x, y], axis=-1)
