"""Geodesy helpers: WGS84 positions into a city model's CRS, grid north, heights.

Every transformation goes through pyproj with ``always_xy=True`` (longitude/easting first,
whatever the CRS's official axis order) and is cached per (source, target) pair, because
building a ``Transformer`` costs milliseconds while using one costs microseconds.

A city model's CRS is a string such as ``"EPSG:7415"`` (RD New + NAP height, a compound
CRS). Horizontal positions use its horizontal part (``EPSG:28992``); heights need its
vertical datum, which for NAP is only reachable through the NLGEO2018 geoid grid
(``nl_nsgi_nlgeo2018.tif``). PROJ's data folder here has no grids and network access is
off, so :func:`ellipsoidal_to_model_height` returns ``None`` there and
:func:`geoid_status` says why; pyproj's "ballpark" vertical transformation (which copies
the ellipsoidal height unchanged, a ~43 m error in the Netherlands) is never used.

**Grid north.** ``heading_grid = heading_true + grid_bearing_of_true_north_deg(...)``. In
Amsterdam (west of RD's central meridian 5°23'15.5" E) meridians lean east as they run
north, so true north lies about +0.39° clockwise of grid north.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pyproj
from pyproj import Transformer
from pyproj.transformer import TransformerGroup

from facadex.errors import CRSError

#: Geographic WGS84, 2D (lon, lat) and 3D (lon, lat, ellipsoidal height).
WGS84_2D = "EPSG:4326"
WGS84_3D = "EPSG:4979"


def _crs_key(crs) -> str:
    """A hashable, canonical key for a CRS given as string, int or ``pyproj.CRS``."""
    if crs is None:
        raise CRSError("no CRS given: the city model has no metadata.referenceSystem; pass crs= explicitly")
    if isinstance(crs, pyproj.CRS):
        return crs.srs
    if isinstance(crs, int):
        return f"EPSG:{crs}"
    return str(crs)


@lru_cache(maxsize=64)
def _parse_crs(key: str):
    try:
        return pyproj.CRS.from_user_input(key)
    except pyproj.exceptions.CRSError as exc:
        raise CRSError(f"unknown CRS {key!r}: {exc}") from exc


@lru_cache(maxsize=64)
def _horizontal_crs(key: str):
    crs = _parse_crs(key)
    if crs.is_compound:
        for sub in crs.sub_crs_list:
            if sub.is_projected or sub.is_geographic:
                return sub
        raise CRSError(f"compound CRS {key!r} has no horizontal component")
    if crs.is_vertical:
        raise CRSError(f"CRS {key!r} is vertical only; a horizontal CRS is needed")
    return crs


def horizontal_crs(crs):
    """The horizontal part of ``crs`` (``EPSG:7415`` → ``EPSG:28992``) as a ``pyproj.CRS``.

    >>> horizontal_crs("EPSG:7415").to_epsg()
    28992
    """
    return _horizontal_crs(_crs_key(crs))


@lru_cache(maxsize=128)
def _transformer(src_key: str, dst_key: str):
    return Transformer.from_crs(_parse_crs(src_key), _parse_crs(dst_key), always_xy=True)


def get_transformer(src, dst):
    """A cached ``pyproj.Transformer`` from ``src`` to ``dst`` with ``always_xy=True``."""
    return _transformer(_crs_key(src), _crs_key(dst))


def _as_float(value):
    arr = np.asarray(value, dtype=np.float64)
    return float(arr) if arr.ndim == 0 else arr


def lonlat_to_crs(lon, lat, crs):
    """WGS84 longitude/latitude (degrees) → easting/northing in the horizontal part of ``crs``.

    Parameters
    ----------
    lon, lat : float or array_like
        Degrees, WGS84. Arrays of the same shape are transformed in one call.
    crs : str, int or pyproj.CRS
        Target CRS; for a compound CRS its horizontal component is used.

    Returns
    -------
    (x, y) : floats or float64 arrays, metres for a projected CRS.

    Raises
    ------
    CRSError
        When the CRS is unknown or the point falls outside what the CRS can represent.

    Examples
    --------
    >>> x, y = lonlat_to_crs(5.387206, 52.155174, "EPSG:28992")   # Amersfoort, RD origin
    >>> round(x / 1000), round(y / 1000)
    (155, 463)
    """
    lon_a = np.asarray(lon, dtype=np.float64)
    lat_a = np.asarray(lat, dtype=np.float64)
    h = horizontal_crs(crs)
    t = _transformer(WGS84_2D, h.srs)
    x, y = t.transform(lon_a, lat_a)
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    bad = ~(np.isfinite(x) & np.isfinite(y))
    if np.any(bad & np.isfinite(lon_a) & np.isfinite(lat_a)):
        i = int(np.flatnonzero(np.ravel(bad))[0])
        raise CRSError(
            f"lon/lat ({np.ravel(lon_a)[i]:.6f}, {np.ravel(lat_a)[i]:.6f}) cannot be projected to {_crs_key(crs)}"
        )
    return _as_float(x), _as_float(y)


def grid_bearing_of_true_north_deg(lon, lat, crs, *, step_deg: float = 1e-4):
    """Grid bearing (degrees, clockwise from grid north) of the true-north direction.

    Measured numerically: project the point and a point ``step_deg`` further north and take
    the bearing of that step in the grid. ``heading_grid = heading_true + result``.

    Positive west of a transverse/stereographic projection's central meridian in the
    northern hemisphere (true north leans east of grid north), negative east of it.

    >>> round(grid_bearing_of_true_north_deg(4.9, 52.37, "EPSG:28992"), 2)
    0.39
    """
    lon_a = np.asarray(lon, dtype=np.float64)
    lat_a = np.asarray(lat, dtype=np.float64)
    x0, y0 = lonlat_to_crs(lon_a, lat_a, crs)
    x1, y1 = lonlat_to_crs(lon_a, lat_a + step_deg, crs)
    gamma = np.degrees(np.arctan2(np.subtract(x1, x0), np.subtract(y1, y0)))
    return _as_float(gamma)


@dataclass(frozen=True)
class GeoidStatus:
    """Whether ellipsoidal heights can be turned into a CRS's vertical datum offline.

    ``available`` is True when pyproj has a non-ballpark 3D transformation from WGS84
    (ellipsoidal height) to ``crs``; ``reason`` says which operation is used, or what is
    missing and how to get it.
    """

    crs: str
    available: bool
    reason: str


@lru_cache(maxsize=32)
def _geoid(key: str):
    crs = _parse_crs(key)
    name = key if len(key) <= 40 else crs.name
    has_vertical = crs.is_compound and any(s.is_vertical for s in crs.sub_crs_list)
    if not has_vertical and len(crs.axis_info) != 3:
        return None, GeoidStatus(name, False, f"{name} has no vertical datum, so no camera elevation can be derived")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        group = TransformerGroup(_parse_crs(WGS84_3D), crs, always_xy=True)
    for t in group.transformers:
        if "ballpark vertical" not in t.description.lower():
            return t, GeoidStatus(name, True, f"WGS84 ellipsoidal height → {name} via {t.description}")
    missing = sorted({g.short_name for op in group.unavailable_operations for g in op.grids if not g.available})
    where = pyproj.datadir.get_data_dir()
    net = "on" if pyproj.network.is_network_enabled() else "off"
    if missing:
        fix = (
            f"missing grid(s) {', '.join(missing)} (PROJ data dir {where}, network {net}); "
            f"install them with `projsync --file {missing[0]}` or download from https://cdn.proj.org into "
            "that folder (or set PROJ_NETWORK=ON), or give camera_z_m in the table"
        )
    else:
        fix = f"pyproj knows no transformation from WGS84 ellipsoidal height to {name}"
    return None, GeoidStatus(name, False, f"no geoid for {name}: {fix}")


def geoid_status(crs) -> GeoidStatus:
    """Say whether :func:`ellipsoidal_to_model_height` can work for ``crs`` here, and why."""
    return _geoid(_crs_key(crs))[1]


def ellipsoidal_to_model_height(lon, lat, h_ell, crs):
    """WGS84 ellipsoidal height → height in ``crs``'s vertical datum, or None.

    Parameters
    ----------
    lon, lat : float or array_like
        Degrees, WGS84.
    h_ell : float or array_like
        Height above the WGS84 ellipsoid, metres.
    crs : str, int or pyproj.CRS
        The city model's CRS; must be compound with a vertical datum (e.g. ``EPSG:7415``)
        or a 3D geographic CRS.

    Returns
    -------
    float, float64 array, or None
        None when no geoid transformation is available offline (see :func:`geoid_status`
        for the reason); never the ballpark copy of the ellipsoidal height.
    """
    key = _crs_key(crs)
    t, status = _geoid(key)
    if not status.available:
        return None
    h = np.asarray(h_ell, dtype=np.float64)
    _, _, z = t.transform(np.asarray(lon, np.float64), np.asarray(lat, np.float64), h)
    z = np.asarray(z, dtype=np.float64)
    if not np.all(np.isfinite(z)):
        return None
    return _as_float(z)
