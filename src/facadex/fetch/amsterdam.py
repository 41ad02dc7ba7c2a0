"""The City of Amsterdam panorama API: the panoramas in a WGS84 bounding box.

Endpoint (open, no key): ``GET https://api.data.amsterdam.nl/panorama/panoramas/`` with
``bbox=minlon,minlat,maxlon,maxlat``, ``srid=4326``, ``page_size`` and optionally
``timestamp_after`` (ISO date: only panoramas taken after it); the answer is HAL
JSON: records under ``_embedded.panoramas``, the next page at ``_links.next.href`` (null on
the last page). A record (as in ../shared/data/amsterdam/*.json) has ``pano_id``,
``timestamp`` (ISO 8601), ``geometry.coordinates = [lon, lat, h]`` (WGS84, ``h``
ellipsoidal) and the image links ``_links.equirectangular_full`` (8000 × 4000),
``equirectangular_medium`` (4000 × 2000) and ``equirectangular_small`` (2000 × 1000).

The published equirectangular images are north-centred and levelled (docs/formats.md), so
every item gets heading = pitch = roll = 0; the record's own ``heading/pitch/roll`` are
the vehicle's and are not used.
"""

from __future__ import annotations

from collections.abc import Iterator

from facadex.errors import EmptyAreaError, FetchError
from facadex.fetch.bbox import BBox
from facadex.fetch.http import HttpClient
from facadex.fetch.panoramas import PanoramaItem

__all__ = ["DEFAULT_AMSTERDAM_URL", "SIZES", "amsterdam_panoramas"]

DEFAULT_AMSTERDAM_URL = "https://api.data.amsterdam.nl/panorama/panoramas/"
SIZES = {"full": "equirectangular_full", "medium": "equirectangular_medium", "small": "equirectangular_small"}
MAX_PAGES = 10_000  # a guard against a server whose 'next' link loops


def _pages(client: HttpClient, url: str, params: dict) -> Iterator[list]:
    seen = set()
    page, next_params = url, params
    for _ in range(MAX_PAGES):
        doc = client.get_json(page, next_params)
        if not isinstance(doc, dict):
            raise FetchError(f"the Amsterdam panorama API at {url} answered with something that is not a JSON object")
        records = (doc.get("_embedded") or {}).get("panoramas")
        if not isinstance(records, list):
            raise FetchError(f"the Amsterdam panorama API at {url} answered without '_embedded.panoramas'; "
                             "is --base-url the panoramas list endpoint?")
        yield records
        nxt = ((doc.get("_links") or {}).get("next") or {}).get("href")
        if not nxt or nxt in seen:
            return
        seen.add(nxt)
        page, next_params = nxt, None
    raise FetchError(f"the Amsterdam panorama API at {url} returned more than {MAX_PAGES} pages; use a smaller bbox")


def _item(record: dict, size: str) -> PanoramaItem | None:
    try:
        lon, lat = (float(c) for c in record["geometry"]["coordinates"][:2])
        pano_id = str(record["pano_id"])
    except (KeyError, TypeError, ValueError):
        return None
    coords = record["geometry"]["coordinates"]
    h = float(coords[2]) if len(coords) > 2 and coords[2] is not None else None
    url = ((record.get("_links") or {}).get(SIZES[size]) or {}).get("href")
    if not url:
        return None
    return PanoramaItem(image_id=pano_id, url=str(url), lat=lat, lon=lon, heading_deg=0.0, source="amsterdam",
                        captured_at=record.get("timestamp"), altitude_ellipsoidal_m=h)


def amsterdam_panoramas(client: HttpClient, bbox: BBox, *, base_url: str = DEFAULT_AMSTERDAM_URL,
                        size: str = "medium", page_size: int = 100, since: str | None = None,
                        max_panoramas: int | None = None) -> list[PanoramaItem]:
    """The panoramas whose position lies in ``bbox`` (any CRS; queried in WGS84).

    ``since`` (``YYYY-MM-DD``) keeps only panoramas taken after that date: the city has
    driven most streets every year or two, so a box holds several missions at one spot.

    Raises
    ------
    EmptyAreaError
        The API has no panorama in the box.
    FetchError
        An answer that is not the documented list.
    """
    if size not in SIZES:
        raise FetchError(f"size must be one of {', '.join(SIZES)}; got {size!r}")
    box = bbox.to_crs("EPSG:4326")
    params = {"bbox": box.text(7), "srid": 4326, "page_size": int(page_size), "timestamp_after": since}
    items, skipped = [], 0
    for records in _pages(client, base_url, params):
        for record in records:
            item = _item(record, size) if isinstance(record, dict) else None
            if item is None:
                skipped += 1
                continue
            if box.intersects(item.lon, item.lat, item.lon, item.lat):  # pages may spill past the box
                items.append(item)
        if max_panoramas is not None and len(items) >= max_panoramas:
            items = items[:max_panoramas]
            break
    if not items:
        why = f" ({skipped} record(s) without a position or a {SIZES[size]} link)" if skipped else ""
        raise EmptyAreaError(f"the Amsterdam panorama API has no panorama in bbox {box.text()} (lon/lat){why}; "
                             "its coverage is the municipality of Amsterdam and surroundings: check the bbox "
                             "(longitude first) and --crs")
    return items
