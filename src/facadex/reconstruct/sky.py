"""Where a panorama shows the sky: a bright, low-texture region connected to the zenith.

The pose fit (:mod:`facadex.reconstruct.pose`) uses the sky in two ways: the roofline of a
modelled building seen against the sky is a clean step of this mask (no window band or
cornice to confuse it), and a model projected *over* the sky is a wrong pose (or a wrong
model), which judges a fit on evidence that the edge fit did not minimise.

The cue is deliberately simple and conservative: a pixel is sky when it is bright (at least
``min_brightness`` of the zenith band's median), smooth (blurred gradient magnitude at most
``max_gradient`` grey levels per pixel) and belongs to a connected region of such pixels that
reaches the top ``top_fraction`` of the panorama (the zenith band; from a street the zenith
is sky unless a tree or a bridge hangs over). Windows that mirror the sky are bright and
smooth but walled in by frames, so they do not connect to the zenith.
"""

from __future__ import annotations

import cv2
import numpy as np

from facadex.errors import ImageError

__all__ = ["sky_mask"]


def sky_mask(image: np.ndarray, *, min_brightness: float = 0.6, max_gradient: float = 4.0,
             top_fraction: float = 0.06, min_zenith_grey: float = 80.0) -> np.ndarray:
    """Boolean ``(H, W)`` mask of the sky in an equirectangular panorama.

    Parameters
    ----------
    image : (H, W, 3) uint8 or (H, W) uint8
        RGB panorama (or its grey levels), ``W == 2 H``; any size (the pose fit passes a
        reduced copy, about 1024 px wide).
    min_brightness : float
        Fraction of the zenith band's median grey level a sky pixel must reach.
    max_gradient : float
        Largest blurred gradient magnitude (grey levels per pixel) of a sky pixel.
    top_fraction : float
        Height of the zenith band, as a fraction of the image height (0.06: 10.8° of elevation).
    min_zenith_grey : float
        Darkest zenith band (median grey level) still taken as sky (below: a ceiling, a
        covered lens, the night).

    Returns
    -------
    (H, W) bool
        All False when the zenith band holds too few smooth pixels or is darker than
        ``min_zenith_grey`` (no sky in view).

    Raises
    ------
    ImageError
        When ``image`` is not an ``(H, 2H[, 3])`` uint8 array.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or img.shape[1] != 2 * img.shape[0] or (
            img.ndim == 3 and img.shape[2] != 3):
        raise ImageError(f"sky_mask needs an (H, 2H[, 3]) uint8 panorama; got {img.shape} {img.dtype}")
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    g = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.5)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
    smooth = np.hypot(gx, gy) <= max_gradient
    h = gray.shape[0]
    band = max(1, int(round(top_fraction * h)))
    top = g[:band][smooth[:band]]
    if top.size < 0.2 * band * gray.shape[1] or np.median(top) < min_zenith_grey:  # the zenith is not sky
        return np.zeros(gray.shape, dtype=bool)
    candidate = smooth & (g >= min_brightness * float(np.median(top)))
    n, labels = cv2.connectedComponents(candidate.astype(np.uint8), connectivity=4)
    if n <= 1:
        return np.zeros(gray.shape, dtype=bool)
    at_top = np.unique(labels[:band][candidate[:band]])
    keep = np.zeros(n, dtype=bool)
    keep[at_top] = True
    keep[0] = False
    # the panorama wraps around: a region cut at the seam is one region
    left, right = labels[:, 0], labels[:, -1]
    seam = (left > 0) & (right > 0)
    for a, b in np.unique(np.stack([left[seam], right[seam]], axis=1), axis=0):
        keep[a] = keep[b] = bool(keep[a] or keep[b])
    sky = keep[labels]
    # the gradient test leaves a halo of a blur's width around everything in front of the
    # sky; grow the sky back into it over bright pixels, so its edge sits at the real step
    # (half-way in brightness between the sky and the dark wall)
    bright = gray.astype(np.float32) >= 0.5 * (float(np.median(top)) + float(np.median(gray)))
    for _ in range(3):
        sky |= cv2.dilate(sky.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & bright
    return sky
