"""Mapillary Graph API v4: the 360° images and photos in a WGS84 bounding box.

``GET https://graph.mapillary.com/images?bbox=minlon,minlat,maxlon,maxlat&fields=…&limit=…``
answers ``{"data": [...], "paging": {"next": URL}}``. Fields read: ``id``,
``computed_geometry`` (else ``geometry``; GeoJSON Points), ``computed_compass_angle`` (else
``compass_angle``; degrees), ``captured_at`` (Unix milliseconds), ``camera_type``
(``spherical``/``equirectangular`` for panoramas; ``perspective``, ``fisheye``, ``brown``
for photos), ``camera_parameters`` (a photo's ``[focal, k1, k2]``, focal normalised by the
larger image side; a Brown camera's ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]``), ``width``, ``height`` (the size those were made for), ``sequence``,
``thumb_original_url`` / ``thumb_2048_url`` (image links). ``cameras="all"`` keeps the
photos too (``perspective``, ``fisheye``, ``brown``: the types ``reconstruct`` reads);
``"spherical"`` only the 360° images.
The box is asked in cells of at most :data:`MAX_CELL_DEG` degrees a side, since the API
refuses large boxes.

The token: read from ``$MAPILLARY_ACCESS_TOKEN`` (or passed in), sent as the header
``Authorization: OAuth <token>`` — never in a URL, so no URL that is logged or quoted in an
error carries it, and it is never written to disk. A 401/403, or an error body with
``"code": 190`` (OAuthException), becomes :class:`~facadex.errors.AuthError` saying the
token is invalid or expired, with the token itself masked out of Mapillary's message.

Heading: Mapillary's compass angle of a 360° image is the bearing of its centre column, of a
photo the bearing of its optical axis; either is the table's ``heading_deg``. Pitch and roll are taken as 0 (levelled; pose
refinement in ``reconstruct`` corrects what is not).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime

from facadex.errors import AuthError, EmptyAreaError, FacadexError, FetchError
from facadex.fetch.bbox import BBox
from facadex.fetch.http import HttpClient, RetryPolicy
from facadex.fetch.panoramas import PanoramaItem

__all__ = [
    "DEFAULT_MAPILLARY_URL",
    "CAMERAS",
    "PANORAMA_CAMERA_TYPES",
    "PHOTO_CAMERA_PARAMETERS",
    "TOKEN_ENV",
    "MapillaryListing",
    "mapillary_client",
    "mapillary_panoramas",
    "token_from_env",
]

DEFAULT_MAPILLARY_URL = "https://graph.mapillary.com"
TOKEN_ENV = "MAPILLARY_ACCESS_TOKEN"
FIELDS = ("id", "captured_at", "computed_compass_angle", "compass_angle", "computed_geometry", "geometry",
          "camera_type", "camera_parameters", "width", "height", "sequence", "thumb_original_url",
          "thumb_2048_url")
PANORAMA_CAMERA_TYPES = frozenset({"spherical", "equirectangular"})
#: Photo camera types kept by ``cameras="all"`` and how many ``camera_parameters`` each takes
#: (docs/formats.md, "Perspective and fisheye photos").
PHOTO_CAMERA_PARAMETERS = {"perspective": (1, 2, 3), "fisheye": (1, 2, 3), "brown": (9,)}
CAMERAS = ("all", "spherical")
RESOLUTIONS = {"original": "thumb_original_url", "2048": "thumb_2048_url"}
MAX_CELL_DEG = 0.01
PAGE_LIMIT = 2000
MAX_PAGES = 1000
_TOKEN_HELP = ("create a client access token at https://www.mapillary.com/dashboard/developers and put it in "
               f"${TOKEN_ENV}")


def token_from_env(environ=os.environ) -> str:
    """The Mapillary token from ``$MAPILLARY_ACCESS_TOKEN``; :class:`AuthError` when unset."""
    token = (environ.get(TOKEN_ENV) or "").strip()
    if not token:
        raise AuthError(f"no Mapillary access token: {_TOKEN_HELP}")
    return token


def _error_hook(token: str):
    def describe(status: int, body: bytes) -> FacadexError | None:
        try:
            err = json.loads(body.decode("utf-8", errors="replace")).get("error") or {}
        except (ValueError, AttributeError):
            err = {}
        code = err.get("code") if isinstance(err, dict) else None
        if status in (401, 403) or code == 190:
            message = str(err.get("message") or "").replace(token, "***") if isinstance(err, dict) else ""
            detail = f" (HTTP {status}, code {code}: {message})" if message else f" (HTTP {status})"
            return AuthError(f"Mapillary refused the access token: it is invalid or expired{detail}; {_TOKEN_HELP}")
        return None

    return describe


def mapillary_client(token: str, *, policy: RetryPolicy = RetryPolicy(), sleep=None, notify=None) -> HttpClient:
    """An :class:`HttpClient` that sends ``token`` in a header and reads Mapillary's errors."""
    kwargs = {"sleep": sleep} if sleep is not None else {}
    return HttpClient(headers={"Authorization": f"OAuth {token}"}, policy=policy, describe_error=_error_hook(token),
                      notify=notify, **kwargs)


@dataclass(frozen=True)
class MapillaryListing:
    """The panoramas (and photos) found, and what was left out (camera type → count)."""

    items: tuple[PanoramaItem, ...]
    skipped: dict


def _point(value) -> tuple[float, float] | None:
    try:
        lon, lat = value["coordinates"][:2]
        return float(lon), float(lat)
    except (KeyError, TypeError, ValueError, IndexError):
        return None


def _iso_ms(value) -> str | None:
    try:
        return datetime.fromtimestamp(float(value) / 1000.0, tz=UTC).isoformat().replace("+00:00", "Z")
    except (TypeError, ValueError, OverflowError, OSError):
        return None


def _pages(client: HttpClient, url: str, params: dict) -> Iterator[list]:
    page, page_params, seen = url, params, set()
    for _ in range(MAX_PAGES):
        doc = client.get_json(page, page_params)
        if not isinstance(doc, dict) or not isinstance(doc.get("data"), list):
            raise FetchError("the Mapillary API answered without a 'data' list; is --base-url the Graph API root?")
        yield doc["data"]
        nxt = (doc.get("paging") or {}).get("next")
        if not nxt or nxt in seen:
            return
        seen.add(nxt)
        page, page_params = nxt, None
    raise FetchError(f"the Mapillary API returned more than {MAX_PAGES} pages for one cell; use a smaller bbox")


def mapillary_panoramas(client: HttpClient, bbox: BBox, *, base_url: str = DEFAULT_MAPILLARY_URL,
                        resolution: str = "2048", since: str | None = None,
                        max_panoramas: int | None = None, cameras: str = "all") -> MapillaryListing:
    """The images whose position lies in ``bbox`` (any CRS; queried in WGS84).

    ``since`` (``YYYY-MM-DD``) is sent as ``start_captured_at`` (images captured after it).
    ``cameras``: ``"all"`` keeps 360° images and photos (with their camera fields),
    ``"spherical"`` the 360° images only.

    Raises
    ------
    AuthError
        The token is refused.
    EmptyAreaError
        No image in the box, or none of the kept camera types (the message counts the others).
    """
    if resolution not in RESOLUTIONS:
        raise FetchError(f"resolution must be one of {', '.join(RESOLUTIONS)}; got {resolution!r}")
    if cameras not in CAMERAS:
        raise FetchError(f"cameras must be one of {', '.join(CAMERAS)}; got {cameras!r}")
    kept = PANORAMA_CAMERA_TYPES | (frozenset(PHOTO_CAMERA_PARAMETERS) if cameras == "all" else frozenset())
    box = bbox.to_crs("EPSG:4326")
    url = base_url.rstrip("/") + "/images"
    items: dict[str, PanoramaItem] = {}
    skipped: dict[str, int] = {}
    for cell in box.split(MAX_CELL_DEG):
        params = {"bbox": cell.text(7), "fields": ",".join(FIELDS), "limit": PAGE_LIMIT,
                  "start_captured_at": f"{since}T00:00:00Z" if since else None}
        for records in _pages(client, url, params):
            for rec in records:
                kind = str(rec.get("camera_type") or "unknown").lower() if isinstance(rec, dict) else "unknown"
                item = _item(rec, resolution, kind) if kind in kept else None
                if item is None:
                    key = kind if kind not in kept else f"{kind} without position/heading/image/camera_parameters"
                    skipped[key] = skipped.get(key, 0) + 1
                    continue
                if box.intersects(item.lon, item.lat, item.lon, item.lat):
                    items.setdefault(item.image_id, item)
            if max_panoramas is not None and len(items) >= max_panoramas:
                break
        if max_panoramas is not None and len(items) >= max_panoramas:
            break
    found = list(items.values())[:max_panoramas] if max_panoramas is not None else list(items.values())
    if not found:
        others = ", ".join(f"{n} {k}" for k, n in sorted(skipped.items()))
        what = "360° image" if cameras == "spherical" else "360° image or photo"
        raise EmptyAreaError(f"Mapillary has no {what} in bbox {box.text()} (lon/lat)"
                             + (f"; found only {others}" if others else "")
                             + "; check the bbox (longitude first) and --crs, or try a wider area")
    return MapillaryListing(tuple(found), skipped)


def _camera(rec: dict, kind: str) -> dict | None:
    """A photo's camera fields for :class:`PanoramaItem`; ``None`` when they are unusable.

    A photo without ``camera_parameters`` is left out: Mapillary's thumbnails carry no EXIF
    to take a focal length from.
    """
    params = rec.get("camera_parameters")
    if not isinstance(params, list) or len(params) not in PHOTO_CAMERA_PARAMETERS[kind]:
        return None
    try:
        values = tuple(float(x) for x in params)
        width = int(rec["width"]) if rec.get("width") else None
        height = int(rec["height"]) if rec.get("height") else None
    except (TypeError, ValueError):
        return None
    if not all(math.isfinite(x) for x in values) or values[0] <= 0:
        return None
    return {"camera_type": kind, "camera_parameters": values, "width": width, "height": height}


def _item(rec: dict, resolution: str, kind: str) -> PanoramaItem | None:
    pos = _point(rec.get("computed_geometry")) or _point(rec.get("geometry"))
    heading = rec.get("computed_compass_angle")
    if heading is None:
        heading = rec.get("compass_angle")
    url = rec.get(RESOLUTIONS[resolution]) or rec.get("thumb_2048_url") or rec.get("thumb_original_url")
    if pos is None or heading is None or not url or rec.get("id") is None:
        return None
    try:
        heading = float(heading)
    except (TypeError, ValueError):
        return None
    camera = _camera(rec, kind) if kind not in PANORAMA_CAMERA_TYPES else {}
    if camera is None:
        return None
    return PanoramaItem(image_id=str(rec["id"]), url=str(url), lat=pos[1], lon=pos[0], heading_deg=heading,
                        source="mapillary", captured_at=_iso_ms(rec.get("captured_at")), **camera)
