"""Position, compass and capture time of phone photos from their EXIF, where a table lacks them.

Phones write the GPS position (``GPSLatitude``/``GPSLongitude`` with their N/S, E/W refs, as
degree-minute-second rationals), the compass bearing the lens faced (``GPSImgDirection``,
``GPSImgDirectionRef`` ``T`` true or ``M`` magnetic north) and ``DateTimeOriginal``.
:func:`fill_from_exif` copies them into the rows of a panorama table that describe photos
(``camera_type`` perspective or fisheye) and leave those fields empty, before the table is
read, so that every rule of :func:`facadex.panorama.metadata.read_panorama_table` applies to
them as to any column. A magnetic bearing is used as it is (the declination, about 2° in the
Netherlands, stays in the heading) and a note says so. The focal length is read elsewhere
(:mod:`facadex.panorama.camera_columns`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PIL import Image, UnidentifiedImageError

from facadex.panorama.camera_columns import PHOTO_TYPES, camera_columns

__all__ = ["ExifPose", "exif_pose", "fill_from_exif"]

_GPS_IFD, _EXIF_IFD = 0x8825, 0x8769
_LAT_REF, _LAT, _LON_REF, _LON, _DIR_REF, _DIR = 1, 2, 3, 4, 16, 17
_DATETIME_ORIGINAL = 0x9003


@dataclass(frozen=True)
class ExifPose:
    """What a photo's EXIF says of where and when it was taken (``None`` where it says nothing)."""

    lat: float | None = None
    lon: float | None = None
    heading_deg: float | None = None
    heading_magnetic: bool = False
    captured_at: str | None = None


def _degrees(dms, ref) -> float | None:
    try:
        d, m, s = (float(x) for x in dms)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    value = d + m / 60.0 + s / 3600.0
    return -value if str(ref).strip().upper() in ("S", "W") else value


def exif_pose(path) -> ExifPose:
    """Read GPS position, image direction and ``DateTimeOriginal`` (ISO, local time as written).

    A file that is missing or holds no EXIF gives an empty :class:`ExifPose`.
    """
    try:
        with Image.open(path) as im:
            exif = im.getexif()
            gps, sub = exif.get_ifd(_GPS_IFD), exif.get_ifd(_EXIF_IFD)
    except (OSError, UnidentifiedImageError):
        return ExifPose()
    lat = _degrees(gps.get(_LAT), gps.get(_LAT_REF)) if _LAT in gps else None
    lon = _degrees(gps.get(_LON), gps.get(_LON_REF)) if _LON in gps else None
    heading = None
    if _DIR in gps:
        try:
            heading = float(gps[_DIR]) % 360.0
        except (TypeError, ValueError, ZeroDivisionError):
            heading = None
    when = sub.get(_DATETIME_ORIGINAL)
    captured = None
    if isinstance(when, str) and len(when) >= 19:  # "YYYY:MM:DD HH:MM:SS"
        captured = when[:10].replace(":", "-") + "T" + when[11:19]
    return ExifPose(lat, lon, heading, str(gps.get(_DIR_REF, "T")).strip().upper() == "M", captured)


def _column(headers: Sequence[str], aliases: Sequence[str]) -> str | None:
    names = {str(h).strip().lower(): h for h in headers}
    return next((names[a] for a in aliases if a in names), None)


def _empty(v: Any) -> bool:
    return v is None or (isinstance(v, str) and not v.strip())


def fill_from_exif(rows: list[dict], base: Path, aliases: Mapping[str, Sequence[str]]) -> tuple[list[dict], list[str]]:
    """Fill the empty position, heading and time of photo rows from their images' EXIF.

    Parameters
    ----------
    rows : list of dict
        The table's rows (original column names); changed copies are returned.
    base : Path
        The folder relative image paths resolve against.
    aliases : mapping
        Canonical field → accepted column names (the table reader's ``ALIASES``): a value
        goes into the column the table already uses for it, else the canonical name.

    Returns
    -------
    (rows, notes)
    """
    headers = list(dict.fromkeys(k for r in rows for k in r))
    cols = camera_columns(headers)
    if cols.camera_type is None:
        return rows, []
    target = {canon: _column(headers, (canon,) + tuple(aliases.get(canon, ()))) or canon
              for canon in ("lat", "lon", "heading_deg", "captured_at")}
    image_col = _column(headers, ("image_path",) + tuple(aliases.get("image_path", ())))
    filled: dict[str, int] = {}
    magnetic = 0
    out = []
    for row in rows:
        kind = str(row.get(cols.camera_type) or "").strip().lower()
        need = [c for c, k in target.items() if _empty(row.get(k))]
        if kind not in PHOTO_TYPES or not need or image_col is None or _empty(row.get(image_col)):
            out.append(row)
            continue
        p = Path(str(row[image_col])).expanduser()
        pose = exif_pose(p if p.is_absolute() else base / p)
        row = dict(row)
        for canon in need:
            value = getattr(pose, canon)
            if value is not None:
                row[target[canon]] = value
                filled[canon] = filled.get(canon, 0) + 1
                magnetic += canon == "heading_deg" and pose.heading_magnetic
        out.append(row)
    notes = [f"{canon}: {n} photo(s) from EXIF" for canon, n in filled.items()]
    if magnetic:
        notes.append(f"heading_deg: {magnetic} EXIF bearing(s) are magnetic (GPSImgDirectionRef M), used uncorrected")
    return out, notes
