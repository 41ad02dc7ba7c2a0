"""Panorama downloads shared by every source: images on disk and the table ``reconstruct`` reads.

A source lister (:mod:`facadex.fetch.amsterdam`, :mod:`facadex.fetch.mapillary`) turns its
API's records into :class:`PanoramaItem` s; :func:`download_panoramas` fetches their images
into ``out_dir/images/`` and writes ``out_dir/panoramas.csv`` in the canonical columns of
docs/formats.md (``image_id, image_path, lat, lon, heading_deg, pitch_deg, roll_deg,
captured_at, altitude_ellipsoidal_m, source``), image paths relative to the table; when an
item is a photo, the camera columns of docs/formats.md follow (``camera_type,
camera_parameters, width, height``: Mapillary's names, read by
:mod:`facadex.panorama.camera_columns`; empty for the panoramas among them).

Resume: an image already in ``images/`` is not downloaded again (downloads land under a
temporary name and are renamed when complete and decodable, so a file there is whole).
An image that fails is reported and left out of the table; the others are kept.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, UnidentifiedImageError

from facadex.errors import FetchError
from facadex.fetch.http import HttpClient, redact_url
from facadex.fileio import atomic_write_text

__all__ = ["CAMERA_COLUMNS", "TABLE_COLUMNS", "PanoramaFetchResult", "PanoramaItem", "download_panoramas", "image_file_name"]

TABLE_FILE = "panoramas.csv"
IMAGES_DIR = "images"
TABLE_COLUMNS: tuple[str, ...] = ("image_id", "image_path", "lat", "lon", "heading_deg", "pitch_deg", "roll_deg",
                                  "captured_at", "altitude_ellipsoidal_m", "source")
#: Written after :data:`TABLE_COLUMNS` when any item is a photo.
CAMERA_COLUMNS: tuple[str, ...] = ("camera_type", "camera_parameters", "width", "height")
_UNSAFE = re.compile(r"[^0-9A-Za-z_.-]")
_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp")

#: ``progress(done, total, label)`` after each image.
Progress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class PanoramaItem:
    """One panorama (or photo) to download, in the table's terms.

    ``heading_deg`` is the compass bearing (true north, clockwise) of the image's centre
    column (a photo's: its optical axis); ``captured_at`` ISO 8601 text. A photo has a
    ``camera_type`` (``perspective``, ``fisheye``, ``brown``), its ``camera_parameters`` as
    published (focal normalised by the larger image side) and the ``width``/``height`` they
    were made for; a panorama leaves them ``None``.
    """

    image_id: str
    url: str
    lat: float
    lon: float
    heading_deg: float
    source: str
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    captured_at: str | None = None
    altitude_ellipsoidal_m: float | None = None
    camera_type: str | None = None
    camera_parameters: tuple[float, ...] | None = None
    width: int | None = None
    height: int | None = None

    @property
    def is_photo(self) -> bool:
        return self.camera_type is not None


@dataclass(frozen=True)
class PanoramaFetchResult:
    """What :func:`download_panoramas` wrote."""

    table: Path
    images: int
    downloaded: tuple[str, ...]
    reused: tuple[str, ...]
    failed: tuple[tuple[str, str], ...]  # (image id, reason)


def image_file_name(item: PanoramaItem) -> str:
    """A safe file name: the id with unsafe characters replaced, the URL's image suffix.

    >>> image_file_name(PanoramaItem("a/b c", "http://x/p.png?sig=1", 0, 0, 0, "s"))
    'a_b_c.png'
    """
    tail = item.url.split("?", 1)[0].rsplit("/", 1)[-1].lower()
    suffix = next((s for s in _IMAGE_SUFFIXES if tail.endswith(s)), ".jpg")
    return _UNSAFE.sub("_", item.image_id) + suffix


def _decodable(path: Path) -> str | None:
    """None when ``path`` is an image PIL can read, else why not."""
    try:
        with Image.open(path) as im:
            im.verify()
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        return f"not a readable image ({exc.__class__.__name__}: {exc})"
    return None


def _cell(value: float | None, fmt: str) -> str:
    return "" if value is None or (isinstance(value, float) and not math.isfinite(value)) else format(value, fmt)


def _camera_cells(item: PanoramaItem) -> list[str]:
    if not item.is_photo:
        return ["", "", "", ""]
    params = json.dumps(list(item.camera_parameters)) if item.camera_parameters is not None else ""
    return [str(item.camera_type), params, "" if item.width is None else str(item.width),
            "" if item.height is None else str(item.height)]


def download_panoramas(items: Sequence[PanoramaItem], out_dir, client: HttpClient, *,
                       progress: Progress | None = None) -> PanoramaFetchResult:
    """Fetch each item's image into ``out_dir/images`` and write ``out_dir/panoramas.csv``.

    Items with the same ``image_id`` are kept once (the first). The table lists the images
    on disk at the end, in the order of ``items``.
    """
    out = Path(out_dir)
    folder = out / IMAGES_DIR
    unique: dict[str, PanoramaItem] = {}
    for item in items:
        unique.setdefault(item.image_id, item)
    with_cameras = any(item.is_photo for item in unique.values())
    downloaded, reused, failed, rows = [], [], [], []
    names: dict[str, str] = {}
    for k, item in enumerate(unique.values()):
        name = image_file_name(item)
        if name in names:
            raise FetchError(f"panoramas {names[name]!r} and {item.image_id!r} map to one file name {name!r}")
        names[name] = item.image_id
        path = folder / name
        if path.is_file() and _decodable(path) is None:
            reused.append(item.image_id)
        else:
            try:
                client.download(item.url, path)
                problem = _decodable(path)
                if problem is not None:
                    path.unlink(missing_ok=True)
                    raise FetchError(f"{redact_url(item.url)}: {problem}")
                downloaded.append(item.image_id)
            except FetchError as exc:
                failed.append((item.image_id, str(exc)))
        if path.is_file():
            rows.append([item.image_id, f"{IMAGES_DIR}/{name}", f"{item.lat:.9f}", f"{item.lon:.9f}",
                         f"{item.heading_deg % 360.0:.6f}", f"{item.pitch_deg:.6f}", f"{item.roll_deg:.6f}",
                         item.captured_at or "", _cell(item.altitude_ellipsoidal_m, ".4f"), item.source]
                        + (_camera_cells(item) if with_cameras else []))
        if progress is not None:
            progress(k + 1, len(unique), item.image_id)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(TABLE_COLUMNS + (CAMERA_COLUMNS if with_cameras else ()))
    writer.writerows(rows)
    table = atomic_write_text(out / TABLE_FILE, buf.getvalue())
    return PanoramaFetchResult(table, len(rows), tuple(downloaded), tuple(reused), tuple(failed))
