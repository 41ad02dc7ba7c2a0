"""The camera of each row of a panorama table: a panorama, or a perspective / fisheye photo.

Mapillary's own field names are read as they are (Graph API v4 image fields):

* ``camera_type`` — ``"spherical"`` or ``"equirectangular"`` (a 360° panorama, the default
  when the column is absent or empty), ``"perspective"``, ``"fisheye"`` or ``"brown"`` (a photo);
* ``camera_parameters`` — ``[focal, k1, k2]``, the focal length normalised by the larger
  image side (OpenSfM's convention), as a list (JSON) or a JSON list string (CSV); ``[focal]``
  alone means no distortion; for ``"brown"`` ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]``
  (focal lengths and principal point normalised likewise, the principal point relative to
  the image centre);
* ``width``, ``height`` — the image size the parameters were made for (the focal is
  normalised, so a smaller download of the same image needs no other value).

For a photo whose row lacks ``camera_parameters`` (a phone photo), the focal length comes from
the image's EXIF ``FocalLengthIn35mmFilm`` (``focal = f₃₅ / 36 mm``, the 35 mm frame's
larger side) with no distortion; a photo lacking ``width``/``height`` takes them from its
image header. A Brown photo needs its ``camera_parameters``. Anything else is refused with a :class:`MetadataError` that names the row.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PIL import Image, UnidentifiedImageError

from facadex.errors import FacadexError, MetadataError
from facadex.geometry.perspective import BROWN, BrownIntrinsics, Intrinsics, RadialIntrinsics

__all__ = ["CameraColumns", "PANORAMA_TYPES", "PHOTO_TYPES", "camera_columns", "row_intrinsics"]

#: ``camera_type`` values of 360° panoramas and of photos (Mapillary's spellings).
PANORAMA_TYPES = ("spherical", "equirectangular")
PHOTO_TYPES = ("perspective", "fisheye", BROWN)

_ALIASES = {
    "camera_type": ("camera_type", "projection_type"),
    "camera_parameters": ("camera_parameters",),
    "width": ("width", "image_width", "width_px"),
    "height": ("height", "image_height", "height_px"),
}
#: EXIF tag of the 35 mm-equivalent focal length (in the Exif IFD).
_EXIF_IFD, _FOCAL_35MM = 0x8769, 0xA405
_FRAME_35MM_LONG_SIDE_MM = 36.0


@dataclass(frozen=True)
class CameraColumns:
    """The table's camera columns (original header names; ``None`` where absent)."""

    camera_type: str | None = None
    camera_parameters: str | None = None
    width: str | None = None
    height: str | None = None

    def used(self) -> dict[str, str]:
        """Field → column read, for the table's description."""
        return {k: v for k, v in self.__dict__.items() if v is not None}


def camera_columns(headers: Sequence[str]) -> CameraColumns:
    """Find the camera columns among ``headers`` (case and spaces ignored)."""
    names = {str(h).strip().lower().replace(" ", "_"): h for h in headers}
    found = {}
    for field, aliases in _ALIASES.items():
        found[field] = next((names[a] for a in aliases if a in names), None)
    return CameraColumns(**found)


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, str) and not v.strip()) or (isinstance(v, float) and math.isnan(v))


_RADIAL_HELP = "[focal, k1, k2] (focal normalised by the larger image side)"
_BROWN_HELP = ("[fx, fy, cx, cy, k1, k2, p1, p2, k3] (focal lengths and principal point normalised by the "
               "larger image side, the principal point relative to the image centre)")


def _parameters(value: Any, where: str, kind: str) -> list[float]:
    """The camera's numbers from a list or a JSON list string (``"0.8 -0.1 0.02"`` also read).

    ``[focal, k1, k2]`` (1-3 values) for the radial models, nine for ``brown``.
    """
    help_ = _BROWN_HELP if kind == BROWN else _RADIAL_HELP
    v = value
    if isinstance(v, str):
        text = v.strip()
        try:
            v = json.loads(text) if text.startswith("[") else [float(x) for x in text.replace(",", " ").split()]
        except (ValueError, json.JSONDecodeError) as exc:
            raise MetadataError(f"{where}: camera_parameters {value!r} is not a list of numbers {help_}") from exc
    if isinstance(v, (int, float)):
        v = [v]
    lengths = (9,) if kind == BROWN else (1, 2, 3)
    if not isinstance(v, (list, tuple)) or len(v) not in lengths:
        raise MetadataError(f"{where}: camera_parameters {value!r} must be {help_} for camera_type {kind!r}")
    try:
        out = [float(x) for x in v]
    except (TypeError, ValueError) as exc:
        raise MetadataError(f"{where}: camera_parameters {value!r} holds a value that is not a number") from exc
    focals = out[:2] if kind == BROWN else out[:1]
    if not all(math.isfinite(x) for x in out) or min(focals) <= 0:
        raise MetadataError(f"{where}: camera_parameters {value!r}: the focal must be a positive number and "
                            "the distortion finite")
    if max(focals) > 20:
        raise MetadataError(f"{where}: camera_parameters focal {max(focals)} is not normalised by the larger image "
                            "side (expected about 0.3-3); divide a focal in pixels by max(width, height)")
    return out


def _size(value: Any, name: str, where: str) -> int | None:
    if _missing(value):
        return None
    try:
        f = float(value)
    except (TypeError, ValueError) as exc:
        raise MetadataError(f"{where}: {name} {value!r} is not a number of pixels") from exc
    if not (f > 0 and f == int(f)):
        raise MetadataError(f"{where}: {name} {value!r} must be a positive whole number of pixels")
    return int(f)


def _exif_focal(path: Path | None, where: str) -> float:
    """Normalised focal from EXIF ``FocalLengthIn35mmFilm``, or a :class:`MetadataError`."""
    hint = ("give camera_parameters [focal, k1, k2] (focal normalised by the larger image side) in the table, "
            "or use images whose EXIF has FocalLengthIn35mmFilm")
    if path is None or not Path(path).exists():
        raise MetadataError(f"{where}: a photo with no camera_parameters and no image to read EXIF from; {hint}")
    try:
        with Image.open(path) as im:
            f35 = im.getexif().get_ifd(_EXIF_IFD).get(_FOCAL_35MM)
    except (OSError, UnidentifiedImageError) as exc:
        raise MetadataError(f"{where}: cannot read EXIF of {path}: {exc}; {hint}") from exc
    if not f35 or float(f35) <= 0:
        raise MetadataError(f"{where}: no camera_parameters, and {path} has no EXIF FocalLengthIn35mmFilm; {hint}")
    return float(f35) / _FRAME_35MM_LONG_SIDE_MM


def _image_size(path: Path | None, where: str) -> tuple[int, int]:
    if path is None or not Path(path).exists():
        raise MetadataError(f"{where}: a photo needs its image size: give width and height columns "
                            "(the size camera_parameters were made for) or the image file")
    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (OSError, UnidentifiedImageError) as exc:
        raise MetadataError(f"{where}: cannot read the size of {path}: {exc}") from exc


def row_intrinsics(row: Mapping[str, Any], cols: CameraColumns, image_path: Path | None,
                   where: str) -> Intrinsics | None:
    """The camera of one row: ``None`` for a panorama, else the photo's intrinsics.

    Parameters
    ----------
    row : mapping
        The table row (original column names).
    cols : CameraColumns
    image_path : Path or None
        The row's image (for EXIF and the header size when the table lacks them).
    where : str
        How messages name the row (``"row 3 (id abc)"``).

    Raises
    ------
    MetadataError
        An unknown ``camera_type``; unreadable ``camera_parameters``, ``width`` or ``height``;
        a photo whose focal or size can be found nowhere.
    """
    kind_raw = row.get(cols.camera_type) if cols.camera_type else None
    if _missing(kind_raw):
        return None
    kind = str(kind_raw).strip().lower()
    if kind in PANORAMA_TYPES:
        return None
    if kind not in PHOTO_TYPES:
        raise MetadataError(f"{where}: camera_type {kind_raw!r} is not read; facadex reads "
                            f"{', '.join(PHOTO_TYPES + PANORAMA_TYPES)} (Mapillary's names)")
    raw = row.get(cols.camera_parameters) if cols.camera_parameters else None
    if _missing(raw) and kind == BROWN:
        raise MetadataError(f"{where}: a brown photo needs camera_parameters {_BROWN_HELP}")
    params = _parameters(raw, where, kind) if not _missing(raw) else [_exif_focal(image_path, where)]
    w = _size(row.get(cols.width) if cols.width else None, "width", where)
    h = _size(row.get(cols.height) if cols.height else None, "height", where)
    if w is None or h is None:
        w, h = _image_size(image_path, where)
    try:
        if kind == BROWN:
            return BrownIntrinsics.from_mapillary(params, w, h)
        return RadialIntrinsics.from_mapillary(params, w, h, projection=kind)
    except FacadexError as exc:
        raise MetadataError(f"{where}: {exc}") from exc
