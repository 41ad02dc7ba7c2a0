"""One call per panorama source: list the area, download the images, write the table.

:func:`fetch_panoramas` picks the lister of ``source`` (``amsterdam`` or ``mapillary``)
and hands its items to :func:`facadex.fetch.panoramas.download_panoramas`. Mapillary's
token goes only to the Graph API client; the image links it returns are signed CDN URLs
and are fetched by a client without it, so the token never leaves for another host.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from facadex.errors import FetchError
from facadex.fetch.amsterdam import DEFAULT_AMSTERDAM_URL, amsterdam_panoramas
from facadex.fetch.bbox import BBox
from facadex.fetch.http import HttpClient, RetryPolicy
from facadex.fetch.mapillary import DEFAULT_MAPILLARY_URL, mapillary_client, mapillary_panoramas, token_from_env
from facadex.fetch.panoramas import PanoramaFetchResult, download_panoramas

__all__ = ["DEFAULT_BASE_URLS", "SOURCES", "PanoramaFetch", "fetch_panoramas"]

SOURCES = ("amsterdam", "mapillary")
DEFAULT_BASE_URLS = {"amsterdam": DEFAULT_AMSTERDAM_URL, "mapillary": DEFAULT_MAPILLARY_URL}


@dataclass(frozen=True)
class PanoramaFetch:
    """The download's result and what the listing left out (e.g. Mapillary's perspective photos)."""

    result: PanoramaFetchResult
    listed: int
    skipped: dict


def fetch_panoramas(source: str, bbox: BBox, out_dir, *, base_url: str | None = None, token: str | None = None,
                    size: str = "medium", resolution: str = "2048", since: str | None = None,
                    max_panoramas: int | None = None, cameras: str = "all",
                    policy: RetryPolicy = RetryPolicy(), sleep: Callable[[float], None] | None = None,
                    notify: Callable[[str], None] | None = None,
                    progress: Callable[[int, int, str], None] | None = None) -> PanoramaFetch:
    """Download the panoramas of ``bbox`` from ``source`` into ``out_dir`` (images + panoramas.csv).

    Parameters
    ----------
    source : {"amsterdam", "mapillary"}
    bbox : BBox
    out_dir : path
    base_url : str, optional
        The API's base (tests point it at a local server); default the public one.
    token : str, optional
        Mapillary's access token; default ``$MAPILLARY_ACCESS_TOKEN``.
    size : {"full", "medium", "small"}
        Amsterdam image size (8000, 4000 or 2000 px wide).
    resolution : {"2048", "original"}
        Mapillary image size.
    since : str, optional
        ``YYYY-MM-DD``: only panoramas taken after it (Amsterdam: the API's
        ``timestamp_after``; Mapillary: its ``start_captured_at``).
    max_panoramas : int, optional
        Stop listing after this many.
    cameras : {"all", "spherical"}
        Mapillary: keep its perspective, fisheye and Brown photos too (with their camera
        columns), or its 360° images only. Amsterdam publishes panoramas only.
    policy, sleep, notify
        Retry policy, sleeper and retry messages of the HTTP clients.
    progress : callable, optional
        ``progress(done, total, image_id)`` per image.
    """
    if source not in SOURCES:
        raise FetchError(f"unknown panorama source {source!r}; choose one of {', '.join(SOURCES)}")
    extra = {"sleep": sleep} if sleep is not None else {}
    plain = HttpClient(policy=policy, notify=notify, **extra)
    url = base_url or DEFAULT_BASE_URLS[source]
    if source == "amsterdam":
        items = amsterdam_panoramas(plain, bbox, base_url=url, size=size, since=since, max_panoramas=max_panoramas)
        skipped: dict = {}
    else:
        api = mapillary_client(token if token is not None else token_from_env(), policy=policy, sleep=sleep,
                               notify=notify)
        listing = mapillary_panoramas(api, bbox, base_url=url, resolution=resolution, since=since,
                                      max_panoramas=max_panoramas, cameras=cameras)
        items, skipped = list(listing.items), dict(listing.skipped)
    result = download_panoramas(items, out_dir, plain, progress=progress)
    return PanoramaFetch(result, len(items), skipped)
