"""Panorama image decoding: header reads, JPEG DCT-scaled decoding, an LRU cache.

A façade seen from 20 m needs far fewer pixels than an 8000 × 4000 panorama holds, so
facadex decodes each panorama once, at the lowest power-of-two reduction (1, 1/2, 1/4,
1/8) whose width still reaches what the façades need. For JPEG this uses libjpeg's DCT
scaling, which skips most of the inverse DCT work: through OpenCV (``cv2.imdecode`` with
``IMREAD_REDUCED_COLOR_*``, straight into a numpy array) for colour and grey JPEGs, through
PIL (``Image.draft``) for the rest (CMYK). Both run libjpeg-turbo and give the same pixels;
OpenCV's path costs 15-50 % less CPU (PIL decodes in strips and then copies the image
into the array: 45 against 31 ms CPU for a 4096-px panorama here). Other formats are
decoded in full and reduced with a box filter (``Image.reduce``) so that every format
gives the same sizes.

Images come back as RGB ``uint8`` arrays ``(H, W, 3)``, read-only (they may be shared
through :class:`PanoramaCache`; call ``.copy()`` to modify one).

A panorama is a local path or an fsspec URL (``s3://bucket/pano.jpg``, ``memory://…``;
:mod:`facadex.fileio`): the file is read once, as bytes, and decoded from them (OpenCV and
PIL both take bytes), so an image on object storage is one read; a header read
(:func:`read_panorama_size`) reads only the first blocks.

Truncated files are errors even when some other library has set PIL's global
``ImageFile.LOAD_TRUNCATED_IMAGES``: JPEG and PNG files are checked for their end marker
before decoding.
"""

from __future__ import annotations

import io
import math
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from facadex.cache import BoundedCache
from facadex.errors import ImageError
from facadex.fileio import input_name, is_url, open_input, read_input_bytes
from facadex.panorama.image_limits import check_image_size

#: Reductions JPEG DCT scaling offers (libjpeg also has 3/8 etc.; PIL's draft uses these).
REDUCTIONS: tuple[int, ...] = (1, 2, 4, 8)


def _open(path, data: bytes | None = None):
    """PIL's image of ``path`` (its header read): from the file's bytes ``data`` when
    given, else from the local file."""
    try:
        return Image.open(io.BytesIO(data) if data is not None else path)
    except FileNotFoundError as exc:
        raise ImageError(f"panorama image {path} does not exist") from exc
    except UnidentifiedImageError as exc:
        raise ImageError(f"{path} is not an image PIL can read") from exc
    except Image.DecompressionBombError as exc:
        raise ImageError(f"{path}: {exc}") from exc
    except OSError as exc:
        raise ImageError(f"cannot open {path}: {exc}") from exc


def _read(path) -> bytes:
    """The file's bytes (a local path or an fsspec URL)."""
    try:
        return read_input_bytes(path)
    except FileNotFoundError as exc:
        raise ImageError(f"panorama image {path} does not exist") from exc
    except OSError as exc:
        raise ImageError(f"cannot read {path}: {exc}") from exc


def read_panorama_size(path) -> tuple[int, int]:
    """``(width, height)`` of an image from its header, without decoding the pixels.

    Raises
    ------
    ImageError
        When the file is missing, not an image, or larger than any panorama (image_limits).
    """
    path = input_name(path)
    if not is_url(path):
        im = _open(path)
    else:  # only the header's blocks are read
        try:
            with open_input(path) as fh:
                im = _open(path, fh.read(_HEADER_BYTES))
        except FileNotFoundError as exc:
            raise ImageError(f"panorama image {path} does not exist") from exc
        except OSError as exc:
            raise ImageError(f"cannot read {path}: {exc}") from exc
    try:
        check_image_size(*im.size, path)
        return int(im.size[0]), int(im.size[1])
    finally:
        im.close()


#: Bytes read from a URL for a header: JPEG's SOF marker comes after the EXIF block,
#: which can hold a thumbnail of tens of kB.
_HEADER_BYTES = 256 * 1024


def check_equirectangular_size(width: int, height: int, path=None) -> None:
    """Raise :class:`ImageError` unless ``width == 2 · height`` within one pixel.

    >>> check_equirectangular_size(8000, 4000)
    """
    if width <= 0 or height <= 0 or abs(width - 2 * height) > 1:
        where = f"{path}: " if path is not None else ""
        raise ImageError(
            f"{where}{width}×{height} is not a 2:1 equirectangular panorama (width must be twice the height)"
        )


def reduction_for(width: int, min_width: int | None) -> int:
    """Largest factor in :data:`REDUCTIONS` with ``ceil(width / factor) >= min_width``.

    ``min_width=None`` (or one above ``width``) gives 1: the full image.

    >>> reduction_for(8000, 2000), reduction_for(8000, 2001), reduction_for(8000, None)
    (4, 2, 1)
    """
    if min_width is None:
        return 1
    if min_width <= 0:
        raise ImageError(f"min_width must be positive, got {min_width}")
    for f in sorted(REDUCTIONS, reverse=True):
        if math.ceil(width / f) >= min_width:
            return f
    return 1


def decoded_width(width: int, min_width: int | None) -> int:
    """Width :func:`decode_panorama` returns for an image ``width`` wide.

    >>> decoded_width(8000, 1500)
    2000
    """
    return math.ceil(width / reduction_for(width, min_width))


def _check_complete(path, fmt: str | None, data: bytes) -> None:
    """Refuse JPEG/PNG files (their bytes ``data``) whose end marker is missing (a truncated download)."""
    size, tail = len(data), data[-1024:]
    if fmt == "JPEG" and b"\xff\xd9" not in tail:
        raise ImageError(f"{path} is truncated: the JPEG end-of-image marker is missing ({size} bytes)")
    if fmt == "PNG" and b"IEND" not in tail:
        raise ImageError(f"{path} is truncated: the PNG IEND chunk is missing ({size} bytes)")


def decode_panorama(path, *, min_width: int | None = None, equirectangular: bool = True) -> np.ndarray:
    """Decode an equirectangular panorama as RGB ``uint8``, as small as ``min_width`` allows.

    ``equirectangular=False`` decodes any image the same way (a perspective photo).

    Parameters
    ----------
    path : path-like
    min_width : int, optional
        The smallest width the caller needs. The image is decoded at the lowest reduction
        1/2ᵏ (k ≤ 3) whose width is still ``>= min_width``; ``None`` decodes in full. A
        ``min_width`` above the file's width gives the full image (never upsampled).

    Returns
    -------
    (H, W, 3) uint8, read-only, ``W == 2H`` within one pixel.

    Raises
    ------
    ImageError
        Missing, unreadable, truncated or corrupt files; images that are not 2:1 (the
        message names the file and its size).
    """
    path = input_name(path)
    data = _read(path)
    im = _open(path, data)
    try:
        width, height = im.size
        check_image_size(width, height, path)
        if equirectangular:
            check_equirectangular_size(width, height, path)
        factor = reduction_for(width, min_width)
        target = (math.ceil(width / factor), math.ceil(height / factor))
        fmt = im.format
        _check_complete(path, fmt, data)
        if fmt == "JPEG" and im.mode in ("RGB", "L"):  # YCbCr or grey: libjpeg's own conversion
            arr = _decode_jpeg(path, data, factor, target)
            if arr is not None:
                return arr
        if fmt == "JPEG" and factor > 1:
            im.draft("RGB", target)
        try:
            im.load()
        except (OSError, SyntaxError, ValueError, IndexError, Image.DecompressionBombError) as exc:
            raise ImageError(f"{path} is corrupt or truncated: {exc}") from exc
        if im.mode != "RGB":
            im = im.convert("RGB")
        if im.size != target:
            f = im.size[0] // target[0]
            if f > 1:
                im = im.reduce(f)
            if im.size != target:
                im = im.resize(target, Image.Resampling.BOX)
        arr = np.asarray(im)
    finally:
        im.close()
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:
        raise ImageError(f"{path}: decoded to {arr.dtype} {arr.shape}, expected (H, W, 3) uint8")
    if arr.flags.writeable:
        arr.flags.writeable = False
    return arr


#: ``cv2.imdecode`` flags per reduction: RGB out, EXIF orientation ignored (as PIL's load does)
_CV2_FLAGS = {f: (r & ~cv2.IMREAD_COLOR) | cv2.IMREAD_COLOR_RGB | cv2.IMREAD_IGNORE_ORIENTATION
              for f, r in ((1, 0), (2, cv2.IMREAD_REDUCED_COLOR_2), (4, cv2.IMREAD_REDUCED_COLOR_4),
                           (8, cv2.IMREAD_REDUCED_COLOR_8))}


def _decode_jpeg(path, data: bytes, factor: int, target: tuple[int, int]) -> np.ndarray | None:
    """A JPEG (its bytes ``data``) decoded by OpenCV at 1/``factor``, read-only; ``None``
    when it comes out at another size than ``target`` (PIL's path then decides)."""
    arr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), _CV2_FLAGS[factor])
    if arr is None:
        raise ImageError(f"{path} is corrupt or truncated: OpenCV could not decode it")
    if arr.ndim != 3 or (arr.shape[1], arr.shape[0]) != target:
        return None
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class CacheStats:
    """Counters of a :class:`PanoramaCache`."""

    hits: int
    misses: int
    entries: int
    bytes: int
    max_bytes: int
    evictions: int


class PanoramaCache:
    """A thread-safe LRU cache of decoded panoramas, bounded by bytes.

    Keyed by ``(resolved path, decoded width)``. :meth:`decode` returns a cached image or
    decodes it (once, even when several threads ask for the same key at the same time).
    An image larger than ``max_bytes`` is returned but not kept. The images live in a
    :class:`facadex.cache.BoundedCache`.

    Examples
    --------
    >>> cache = PanoramaCache(max_bytes=200 * 2**20)      # about two 8000×4000 RGB images
    >>> cache.stats().entries
    0
    """

    def __init__(self, max_bytes: int):
        if max_bytes < 0:
            raise ValueError(f"max_bytes must be >= 0, got {max_bytes}")
        self.max_bytes = int(max_bytes)
        self._images: BoundedCache[np.ndarray] = BoundedCache(None, max_bytes=self.max_bytes)
        self._sizes: dict[str, tuple[int, int]] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _key_path(path) -> str:
        return path if is_url(path) else str(Path(path).resolve())

    def __len__(self) -> int:
        return len(self._images)

    @property
    def hits(self) -> int:
        return self._images.hits

    @property
    def misses(self) -> int:
        return self._images.misses

    @property
    def evictions(self) -> int:
        return self._images.evictions

    @property
    def current_bytes(self) -> int:
        return self._images.nbytes

    def stats(self) -> CacheStats:
        c = self._images
        return CacheStats(c.hits, c.misses, len(c), c.nbytes, self.max_bytes, c.evictions)

    def clear(self) -> None:
        self._images.clear()

    def get(self, path, width: int) -> np.ndarray | None:
        """The cached image of ``path`` decoded at ``width``, or None (counts a hit or miss)."""
        return self._images.get((self._key_path(path), int(width)))

    def put(self, path, image: np.ndarray) -> None:
        """Store ``image`` (decoded from ``path``) under its width; evict least recently used."""
        self._images.put((self._key_path(path), int(image.shape[1])), image)

    def _size_of(self, kp: str) -> tuple[int, int]:
        with self._lock:
            size = self._sizes.get(kp)
        if size is None:
            size = read_panorama_size(kp)
            with self._lock:
                self._sizes[kp] = size
        return size

    def decode(self, path, *, min_width: int | None = None) -> np.ndarray:
        """Cached :func:`decode_panorama`: the same arguments give the same array object."""
        kp = self._key_path(path)
        width = decoded_width(self._size_of(kp)[0], min_width)
        return self._images.get_or_create((kp, width), lambda: decode_panorama(kp, min_width=min_width))
