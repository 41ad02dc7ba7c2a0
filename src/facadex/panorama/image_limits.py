"""The largest panorama facadex decodes, checked from the header before any pixel is.

The biggest street-level panoramas published are 16384 × 8192 (Google Street View at its
full zoom, some 360° cameras' stitches); the City of Amsterdam's are 8000 × 4000. A header
that claims more is a mistake or a decompression bomb (a small file that would inflate to
gigabytes): it is refused with a :class:`~facadex.errors.ImageError` before decoding.
Pillow's own guard (``Image.MAX_IMAGE_PIXELS``) refuses above about 179 million pixels
when the file is opened; this limit is lower, stated, and says what to do.
"""

from __future__ import annotations

from facadex.errors import ImageError

#: Widest panorama decoded, in pixels.
MAX_PANORAMA_WIDTH_PX = 16384
#: Most pixels decoded (16384 × 8192, about 134 million; 400 MiB as RGB).
MAX_PANORAMA_PIXELS = MAX_PANORAMA_WIDTH_PX * (MAX_PANORAMA_WIDTH_PX // 2)


def check_image_size(width: int, height: int, path=None) -> None:
    """Raise :class:`ImageError` for a size no panorama has (call it before decoding).

    >>> check_image_size(8000, 4000)
    >>> check_image_size(40000, 20000, "big.jpg")
    Traceback (most recent call last):
    ...
    facadex.errors.ImageError: big.jpg: 40000×20000 px is larger than the 16384×8192 px (134 megapixel) panoramas facadex decodes; downscale it (e.g. to 8192×4096) first
    """
    where = f"{path}: " if path is not None else ""
    if width <= 0 or height <= 0:
        raise ImageError(f"{where}the image header gives an empty size {width}×{height}")
    if width > MAX_PANORAMA_WIDTH_PX or width * height > MAX_PANORAMA_PIXELS:
        raise ImageError(
            f"{where}{width}×{height} px is larger than the {MAX_PANORAMA_WIDTH_PX}×{MAX_PANORAMA_WIDTH_PX // 2} px "
            f"({MAX_PANORAMA_PIXELS // 10**6} megapixel) panoramas facadex decodes; downscale it "
            f"(e.g. to {MAX_PANORAMA_WIDTH_PX // 2}×{MAX_PANORAMA_WIDTH_PX // 4}) first"
        )
