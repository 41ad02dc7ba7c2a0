"""Place panoramas in a city model's local frame: position, grid heading, camera elevation.

For each :class:`~facadex.panorama.record.PanoramaRecord`:

* **position** — WGS84 lat/lon → the model CRS's horizontal part (pyproj,
  ``always_xy=True``), minus the model origin;
* **heading** — ``heading_grid = heading_true + γ`` with γ the grid bearing of true north
  at the camera (:func:`~facadex.geometry.geodesy.grid_bearing_of_true_north_deg`);
* **elevation**, first that applies (recorded in ``PlacedPanorama.z_source``):

  1. ``"camera_z_m"`` — the table's camera elevation, already in the model's vertical datum;
  2. ``"geoid"`` — ``altitude_ellipsoidal_m`` through a geoid, where pyproj has one offline
     (for EPSG:7415 that needs the NLGEO2018 grid; see
     :func:`~facadex.geometry.geodesy.geoid_status`);
  3. ``"ground+height"`` — local ground (the lowest wall vertex of the façades within
     ``ground_radius_m``, 30 m by default) + a camera height: the record's
     ``camera_height_m``, else ``camera_height_by_source[source]``, else
     ``default_camera_height_m``, else :data:`DEFAULT_CAMERA_HEIGHT_M` for the source,
     else 2.5 m.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.spatial import cKDTree

from facadex.errors import CRSError, MetadataError
from facadex.geometry.geodesy import (
    ellipsoidal_to_model_height,
    geoid_status,
    grid_bearing_of_true_north_deg,
    horizontal_crs,
    lonlat_to_crs,
)
from facadex.panorama.record import PanoramaRecord, PlacedPanorama

#: Camera height above the local ground per source, metres. Assumptions, refinable:
#: gsv / streetlevel: Google's car mast (≈ 2.5 m); amsterdam: roof-mounted mobile-mapping
#: rig (2.5 m fits the Kattenburg scene: API h 46.93 m − geoid ≈ 43.4 m − ground ≈ 1.0 m
#: NAP); mapillary / kartaview: mostly action cameras on car roofs or helmets, so 2.0 m.
DEFAULT_CAMERA_HEIGHT_M: dict[str, float] = {
    "gsv": 2.5,
    "streetlevel": 2.5,
    "amsterdam": 2.5,
    "mapillary": 2.0,
    "kartaview": 2.0,
}
FALLBACK_CAMERA_HEIGHT_M = 2.5
GROUND_RADIUS_M = 30.0
#: Panoramas farther than this (horizontally) from the model origin mean a CRS mismatch.
MAX_DISTANCE_FROM_ORIGIN_M = 50_000.0
_DENSIFY_STEP_M = 1.0


def camera_height_for(
    record: PanoramaRecord,
    *,
    default_camera_height_m: float | None = None,
    camera_height_by_source: Mapping[str, float] | None = None,
) -> float:
    """The camera height above ground used for ``record`` (see the module docstring).

    >>> from pathlib import Path
    >>> r = PanoramaRecord("a", Path("a.jpg"), 52.0, 4.0, 0.0, source="mapillary")
    >>> camera_height_for(r), camera_height_for(r, camera_height_by_source={"mapillary": 1.7})
    (2.0, 1.7)
    """
    if record.camera_height_m is not None:
        return float(record.camera_height_m)
    src = (record.source or "").lower()
    by_source = {k.lower(): v for k, v in (camera_height_by_source or {}).items()}
    if src in by_source:
        return float(by_source[src])
    if default_camera_height_m is not None:
        return float(default_camera_height_m)
    return DEFAULT_CAMERA_HEIGHT_M.get(src, FALLBACK_CAMERA_HEIGHT_M)


def _facade_outlines(facades) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Densified outline points (xy), their façade index, and each façade's lowest z."""
    pts, owner, base_z = [], [], []
    for i, f in enumerate(facades):
        ring = f.to_local(np.asarray(f.polygon_uv, dtype=np.float64))  # (N, 3) local
        base_z.append(float(ring[:, 2].min()))
        a = ring[:, :2]
        b = np.roll(a, -1, axis=0)
        n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / _DENSIFY_STEP_M).astype(int), 1)
        k = np.repeat(np.arange(len(a)), n)
        t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
        pts.append(a[k] + t[:, None] * (b - a)[k])
        owner.append(np.full(len(k), i))
    if not pts:
        return np.zeros((0, 2)), np.zeros(0, int), np.zeros(0)
    return np.concatenate(pts), np.concatenate(owner), np.asarray(base_z)


def local_ground_z(points_xy, facades, *, radius_m: float = GROUND_RADIUS_M) -> tuple[np.ndarray, np.ndarray]:
    """Local ground height at each point: the lowest wall vertex of the façades nearby.

    Parameters
    ----------
    points_xy : (N, 2) array_like
        Horizontal positions, local frame.
    facades : sequence of Facade
        Local frame.
    radius_m : float
        A façade counts when any point of its outline is within this horizontal distance.

    Returns
    -------
    ground_z : (N,) float64
        NaN where no façade is within ``radius_m``.
    nearest_m : (N,) float64
        Horizontal distance to the nearest façade outline (inf without façades).
    """
    q = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(q), np.nan)
    pts, owner, base_z = _facade_outlines(facades)
    if len(pts) == 0:
        return out, np.full(len(q), np.inf)
    tree = cKDTree(pts)
    nearest, _ = tree.query(q, k=1)
    for i, idx in enumerate(tree.query_ball_point(q, r=radius_m)):
        if idx:
            out[i] = base_z[np.unique(owner[idx])].min()
    return out, np.asarray(nearest, dtype=np.float64)


def place_panoramas(
    records: Sequence[PanoramaRecord],
    *,
    crs,
    origin,
    facades=None,
    default_camera_height_m: float | None = None,
    camera_height_by_source: Mapping[str, float] | None = None,
    ground_radius_m: float = GROUND_RADIUS_M,
    skip_unplaceable: bool = False,
) -> list[PlacedPanorama]:
    """Place panorama records in a city model's local frame.

    Parameters
    ----------
    records : sequence of PanoramaRecord
    crs : str, int or pyproj.CRS
        The city model's CRS (``CityModel.crs``, e.g. ``"EPSG:7415"``); must be projected.
    origin : (3,) array_like
        The model's local origin (``CityModel.origin``); ``local = world - origin``.
    facades : sequence of Facade, optional
        Local frame; needed for the ``"ground+height"`` elevation.
    default_camera_height_m : float, optional
        Camera height above ground for every source without a record value or a
        ``camera_height_by_source`` entry (overrides :data:`DEFAULT_CAMERA_HEIGHT_M`).
    camera_height_by_source : mapping, optional
        Source name → camera height above ground, metres.
    ground_radius_m : float
        Search radius for the façades that give the local ground.
    skip_unplaceable : bool
        Leave out panoramas with no elevation source (no façade within reach) instead of
        raising.

    Returns
    -------
    list of PlacedPanorama, in the order of ``records`` (less any skipped).

    Raises
    ------
    CRSError
        Missing or non-projected CRS; positions farther than 50 km from the origin.
    MetadataError
        A panorama whose elevation cannot be found; the message lists the options.
    """
    records = list(records)
    if not records:
        return []
    if crs is None:
        raise CRSError("the city model has no CRS (metadata.referenceSystem); panoramas cannot be placed")
    h = horizontal_crs(crs)
    if not h.is_projected:
        raise CRSError(f"model CRS {crs} is not projected (metres are needed to place panoramas)")
    origin = np.asarray(origin, dtype=np.float64).reshape(-1)
    if origin.shape != (3,):
        raise CRSError(f"origin must have shape (3,), got {origin.shape}")

    lon = np.array([r.lon for r in records], dtype=np.float64)
    lat = np.array([r.lat for r in records], dtype=np.float64)
    x, y = lonlat_to_crs(lon, lat, crs)
    xy_local = np.stack([np.atleast_1d(x) - origin[0], np.atleast_1d(y) - origin[1]], axis=-1)
    dist = np.hypot(xy_local[:, 0], xy_local[:, 1])
    far = dist > MAX_DISTANCE_FROM_ORIGIN_M
    if np.any(far):
        i = int(np.argmax(dist))
        raise CRSError(
            f"{int(far.sum())} of {len(records)} panoramas land more than {MAX_DISTANCE_FROM_ORIGIN_M / 1000:.0f} km "
            f"from the model origin in {crs} (e.g. {records[i].image_id} at lat {lat[i]:.6f}, lon {lon[i]:.6f}: "
            f"{dist[i] / 1000:.1f} km away): the model's CRS does not match where the panoramas are, or the "
            "panoramas belong to another area"
        )
    gamma = np.atleast_1d(grid_bearing_of_true_north_deg(lon, lat, crs))
    heading_grid = (np.array([r.heading_deg for r in records]) + gamma) % 360.0

    z_local = np.full(len(records), np.nan)
    z_source = np.array([""] * len(records), dtype=object)
    cz = np.array([np.nan if r.camera_z_m is None else r.camera_z_m for r in records], dtype=np.float64)
    has_cz = np.isfinite(cz)
    z_local[has_cz] = cz[has_cz] - origin[2]
    z_source[has_cz] = "camera_z_m"

    h_ell = np.array([np.nan if r.altitude_ellipsoidal_m is None else r.altitude_ellipsoidal_m for r in records])
    want_geoid = ~has_cz & np.isfinite(h_ell)
    status = geoid_status(crs)
    if np.any(want_geoid) and status.available:
        zg = ellipsoidal_to_model_height(lon[want_geoid], lat[want_geoid], h_ell[want_geoid], crs)
        if zg is not None:
            idx = np.flatnonzero(want_geoid)
            z_local[idx] = np.atleast_1d(zg) - origin[2]
            z_source[idx] = "geoid"

    need = np.flatnonzero(~np.isfinite(z_local))
    keep = np.ones(len(records), dtype=bool)
    if len(need):
        if not facades:
            ids = ", ".join(records[i].image_id for i in need[:3]) + (" ..." if len(need) > 3 else "")
            raise MetadataError(
                f"{len(need)} panorama(s) ({ids}) have no camera elevation: give camera_z_m (in the model's "
                f"vertical datum) in the table, or ellipsoidal heights with a geoid available ({status.reason}), "
                "or pass facades= so the local ground + a camera height can be used"
            )
        ground, nearest = local_ground_z(xy_local[need], facades, radius_m=ground_radius_m)
        ok = np.isfinite(ground)
        if not np.all(ok) and not skip_unplaceable:
            bad = need[~ok]
            desc = ", ".join(f"{records[i].image_id} ({nearest[j]:.0f} m)" for j, i in zip(np.flatnonzero(~ok)[:3], bad[:3]))
            raise MetadataError(
                f"{len(bad)} panorama(s) have no façade within {ground_radius_m:g} m to take the ground from "
                f"(nearest: {desc}); give camera_z_m, widen ground_radius_m, or pass skip_unplaceable=True"
            )
        heights = np.array(
            [
                camera_height_for(
                    records[i],
                    default_camera_height_m=default_camera_height_m,
                    camera_height_by_source=camera_height_by_source,
                )
                for i in need
            ]
        )
        z_local[need[ok]] = ground[ok] + heights[ok]
        z_source[need[ok]] = "ground+height"
        keep[need[~ok]] = False

    placed = []
    for i, r in enumerate(records):
        if not keep[i]:
            continue
        placed.append(
            PlacedPanorama(
                record=r,
                position=np.array([xy_local[i, 0], xy_local[i, 1], z_local[i]], dtype=np.float64),
                heading_grid_deg=float(heading_grid[i]),
                z_source=str(z_source[i]),
            )
        )
    return placed
