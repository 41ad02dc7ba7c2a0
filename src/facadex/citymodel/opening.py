"""The opening record: a window or door in a façade's (u, v) frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from facadex.errors import InputError

OpeningKind = Literal["window", "door"]
OPENING_KINDS: tuple[str, ...] = ("window", "door")
#: Glazed share of an opening where no image measured it (docs/conventions.md): a window's
#: frame takes about 30 % of the hole; a door is mostly opaque.
DEFAULT_GLAZING_FRACTION = {"window": 0.7, "door": 0.2}


@dataclass(frozen=True)
class Opening:
    """A window or door on a façade.

    Attributes
    ----------
    facade_id : str
        The façade (see :class:`facadex.citymodel.facade.Facade`).
    kind : {"window", "door"}
    polygon_uv : (N, 2) float64
        Outline in the façade's (u, v) metres, counter-clockwise, not closed.
    score : float
        Detector confidence in [0, 1] (1 for truth).
    panorama_id : str or None
        The panorama it was seen in (None for truth).
    captured_at : str or None
        That panorama's capture time (ISO 8601).
    glazing_fraction : float or None
        The glazed share of the outline, as measured (None: not measured; see
        :attr:`glazing`).
    """

    facade_id: str
    kind: OpeningKind
    polygon_uv: np.ndarray
    score: float = 1.0
    panorama_id: str | None = None
    captured_at: str | None = None
    glazing_fraction: float | None = None

    def __post_init__(self):
        if self.kind not in OPENING_KINDS:
            raise InputError(f"opening kind must be one of {OPENING_KINDS}; got {self.kind!r}")
        try:
            poly = np.asarray(self.polygon_uv, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"opening {self.kind} on façade {self.facade_id!r}: polygon_uv is not an "
                             f"array of (u, v) numbers ({exc})") from None
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
            raise InputError(
                f"opening {self.kind} on façade {self.facade_id!r}: polygon_uv must be (N>=3, 2) finite (u, v) "
                f"metres; got shape {poly.shape}" + ("" if poly.ndim != 2 or not poly.size else ", with NaN or inf")
            )
        object.__setattr__(self, "polygon_uv", poly)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(u_min, v_min, u_max, v_max)."""
        return (*self.polygon_uv.min(axis=0), *self.polygon_uv.max(axis=0))

    @property
    def width_m(self) -> float:
        return float(np.ptp(self.polygon_uv[:, 0]))

    @property
    def height_m(self) -> float:
        return float(np.ptp(self.polygon_uv[:, 1]))

    @property
    def glazing(self) -> float:
        """The glazed share: measured where there is a measurement, else the stated default."""
        return DEFAULT_GLAZING_FRACTION[self.kind] if self.glazing_fraction is None else float(self.glazing_fraction)

    @property
    def sill_m(self) -> float:
        return float(self.polygon_uv[:, 1].min())

    @property
    def area_m2(self) -> float:
        x, y = self.polygon_uv[:, 0], self.polygon_uv[:, 1]
        # the shoelace formula; concatenate is np.roll(·, -1) at a fraction of its cost
        return float(0.5 * abs(np.dot(x, np.concatenate((y[1:], y[:1]))) - np.dot(y, np.concatenate((x[1:], x[:1])))))


def rectangle_uv(u0: float, v0: float, u1: float, v1: float) -> np.ndarray:
    """Counter-clockwise rectangle ``(4, 2)`` from two corners."""
    return np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], dtype=np.float64)
