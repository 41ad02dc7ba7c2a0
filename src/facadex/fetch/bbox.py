"""A bounding box in a named CRS, parsed from the command line and moved between CRSs.

Axis order is always x first (easting, or longitude), as pyproj with ``always_xy=True``
and every source used here (3DBAG's WFS in EPSG:28992, the Amsterdam and Mapillary APIs
in WGS84 longitude/latitude) read it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from facadex.errors import InputError
from facadex.geometry.geodesy import get_transformer

__all__ = ["BBox", "parse_bbox"]

_EDGE_SAMPLES = 21  # points per edge when a box is reprojected (its edges curve)


@dataclass(frozen=True)
class BBox:
    """``(min_x, min_y, max_x, max_y)`` in ``crs`` (an ``"EPSG:<code>"`` string)."""

    min_x: float
    min_y: float
    max_x: float
    max_y: float
    crs: str

    def __post_init__(self):
        values = (self.min_x, self.min_y, self.max_x, self.max_y)
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"bbox {values} has a value that is not a finite number")
        if self.min_x >= self.max_x or self.min_y >= self.max_y:
            raise InputError(
                f"bbox {values} is empty or inverted: give MINX,MINY,MAXX,MAXY with min < max "
                "(x = easting or longitude first)"
            )

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.min_x, self.min_y, self.max_x, self.max_y)

    def text(self, digits: int = 6) -> str:
        """``"minx,miny,maxx,maxy"`` for a query string.

        >>> BBox(4.9, 52.37, 4.91, 52.38, "EPSG:4326").text()
        '4.9,52.37,4.91,52.38'
        >>> BBox(120000, 487000, 121500, 487400, "EPSG:28992").text(0)
        '120000,487000,121500,487400'
        """
        texts = (f"{v:.{digits}f}" for v in self.as_tuple())
        return ",".join(t.rstrip("0").rstrip(".") if "." in t else t for t in texts)

    def to_crs(self, crs: str) -> BBox:
        """The smallest box in ``crs`` that holds this one (edges sampled, not just corners)."""
        if crs.upper() == self.crs.upper():
            return self
        t = np.linspace(0.0, 1.0, _EDGE_SAMPLES)
        xs = np.concatenate([self.min_x + t * (self.max_x - self.min_x)] * 2
                            + [np.full_like(t, self.min_x), np.full_like(t, self.max_x)])
        ys = np.concatenate([np.full_like(t, self.min_y), np.full_like(t, self.max_y)]
                            + [self.min_y + t * (self.max_y - self.min_y)] * 2)
        x2, y2 = get_transformer(self.crs, crs).transform(xs, ys)
        x2, y2 = np.asarray(x2), np.asarray(y2)
        if not (np.all(np.isfinite(x2)) and np.all(np.isfinite(y2))):
            raise InputError(f"bbox {self.text()} ({self.crs}) cannot be expressed in {crs}; check --crs")
        return BBox(float(x2.min()), float(y2.min()), float(x2.max()), float(y2.max()), crs)

    def intersects(self, min_x: float, min_y: float, max_x: float, max_y: float) -> bool:
        """Whether a box in the same CRS overlaps this one (touching counts)."""
        return not (max_x < self.min_x or min_x > self.max_x or max_y < self.min_y or min_y > self.max_y)

    def split(self, max_side: float) -> list[BBox]:
        """Cells of at most ``max_side`` per side covering the box, row by row.

        >>> [b.as_tuple() for b in BBox(0, 0, 3, 1, "EPSG:4326").split(2)]
        [(0.0, 0.0, 1.5, 1.0), (1.5, 0.0, 3.0, 1.0)]
        """
        nx = max(1, math.ceil((self.max_x - self.min_x) / max_side - 1e-9))
        ny = max(1, math.ceil((self.max_y - self.min_y) / max_side - 1e-9))
        xs = np.linspace(self.min_x, self.max_x, nx + 1)
        ys = np.linspace(self.min_y, self.max_y, ny + 1)
        return [BBox(float(xs[i]), float(ys[j]), float(xs[i + 1]), float(ys[j + 1]), self.crs)
                for j in range(ny) for i in range(nx)]


def parse_bbox(text: str, crs: str) -> BBox:
    """``"MINX,MINY,MAXX,MAXY"`` → :class:`BBox` in ``crs`` (``"EPSG:28992"``, ``"4326"``, ...).

    >>> parse_bbox("121000, 487000, 121500, 487400", "28992")
    BBox(min_x=121000.0, min_y=487000.0, max_x=121500.0, max_y=487400.0, crs='EPSG:28992')
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) != 4:
        raise InputError(f"--bbox {text!r}: give four comma-separated numbers MINX,MINY,MAXX,MAXY")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"--bbox {text!r}: every part must be a number (MINX,MINY,MAXX,MAXY)") from None
    code = str(crs).strip().upper()
    if code.startswith("EPSG:"):
        code = code[5:]
    if not code.isdigit():
        raise InputError(f"--crs {crs!r}: give an EPSG code such as 28992 or EPSG:4326")
    return BBox(*values, crs=f"EPSG:{int(code)}")
