"""Street occluders drawn over ground-floor openings with their truth kept (numpy + OpenCV).

A street photograph or panorama sees many doors half behind a parked car, a van, a person
or a tree. CMP boxes the whole door behind the car (the opening convention: the hole in
the wall, whatever stands in front of it), but a model that has only seen unobstructed
doors gives such a door no opening probability at all. :func:`occlude_ground_openings`
draws one such occluder in front of a door of a training crop (and of the ground-floor
windows beside it) and leaves the labels as they are, so the loss still asks for the door
under it. This is unlike the random blobs of :mod:`facadex.training.augment`, whose pixels
get the ignore label.

The shapes are drawn to metric sizes at the crop's resolution, standing on the door's
bottom edge (the ground line of the crop):

* **car / van**: a dark box body 3.6–5.8 m long and 1.3–2.3 m tall, a narrower cabin with a
  lighter window band (the sky mirrored in the glass), two very dark wheels;
* **person**: a narrow blob 0.4–0.6 m wide and 1.5–1.9 m tall with a head;
* **tree**: a trunk 1–1.8 m tall and a low canopy of overlapping textured green ellipses
  (a street tree or a shrub; 1.2–2.8 m across each).
"""

from __future__ import annotations

import cv2
import numpy as np

#: Relative odds of the occluder kinds.
KIND_ODDS = {"car": 0.55, "person": 0.2, "tree": 0.25}
#: A window is a ground-floor opening when its bottom lies at most this far (m) above the
#: bottom of a door in the crop.
GROUND_WINDOW_M = 1.2
#: Doors shorter than this in the crop (m; cut by the crop's edge) get no occluder.
MIN_DOOR_M = 0.8


def _components(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """``(x0, y0, x1, y1)`` boxes (inclusive) of the 8-connected components of ``mask``."""
    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return [(int(x), int(y), int(x + w - 1), int(y + h - 1)) for x, y, w, h, _ in stats[1:n]]


def ground_openings(lab: np.ndarray, px_per_m: float) -> tuple[list, list]:
    """Doors (class 2) of ``lab`` at least :data:`MIN_DOOR_M` tall, and the windows (class 1)
    whose bottom is within :data:`GROUND_WINDOW_M` of the lowest door bottom; boxes
    ``(x0, y0, x1, y1)`` in pixels."""
    doors = [b for b in _components(lab == 2) if b[3] - b[1] + 1 >= MIN_DOOR_M * px_per_m]
    if not doors:
        return [], []
    ground = max(b[3] for b in doors)
    windows = [b for b in _components(lab == 1) if 0 <= ground - b[3] <= GROUND_WINDOW_M * px_per_m]
    return doors, windows


def _texture(rng, shape, base, sigma):
    """``base`` colour (3,) with per-pixel noise of ``sigma`` and a blurred mottle."""
    h, w = shape
    mottle = cv2.GaussianBlur(rng.normal(0, sigma, (h, w)).astype(np.float32), (0, 0), 3.0) * 2.0
    grain = rng.normal(0, sigma * 0.5, (h, w)).astype(np.float32)
    return np.asarray(base, np.float32)[None, None, :] + (mottle + grain)[..., None]


def _paint(img, layer_mask, colour):
    """Write ``colour`` (H, W, 3 float) into ``img`` where ``layer_mask``; returns the mask."""
    m = layer_mask.astype(bool)
    img[m] = np.clip(colour[m], 0, 255).astype(np.uint8)
    return m


def _car(img, cx, ground, ppm, rng):
    h, w = img.shape[:2]
    van = rng.random() < 0.25
    length = rng.uniform(4.8, 5.8) if van else rng.uniform(3.6, 5.0)
    height = rng.uniform(1.9, 2.3) if van else rng.uniform(1.3, 1.65)
    wheel_r = rng.uniform(0.28, 0.36)
    x0, x1 = cx - length * ppm / 2, cx + length * ppm / 2
    top = ground - height * ppm
    waist = ground - (0.75 if van else 0.55) * height * ppm  # where the cabin starts
    body = np.zeros((h, w), np.uint8)
    # the lower body from just above the road to the waist, with rounded corners
    r = int(max(1, 0.15 * ppm))
    y_low = int(round(ground - 0.15 * ppm))
    cv2.rectangle(body, (int(x0), int(round(waist))), (int(x1), y_low), 1, -1)
    cabin = np.zeros((h, w), np.uint8)
    inset = (0.05 if van else rng.uniform(0.12, 0.22)) * (x1 - x0)
    pts = np.array([[x0 + (0.0 if van else 0.05 * (x1 - x0)), waist], [x0 + inset, top],
                    [x1 - inset * (0.3 if van else 1.0), top], [x1, waist]], np.int32)
    cv2.fillPoly(cabin, [pts], 1)
    body = cv2.dilate(body | cabin, np.ones((r, r), np.uint8)) if r > 1 else body | cabin
    value = rng.uniform(15, 110) if rng.random() < 0.8 else rng.uniform(150, 230)
    hue = rng.uniform(0.7, 1.3, 3)
    base = np.clip(value * hue, 0, 255)
    # shading: darker towards the road
    yy = np.arange(h, dtype=np.float32)[:, None, None]
    shade = 1.0 - 0.25 * np.clip((yy - top) / max(ground - top, 1.0), 0, 1)
    changed = _paint(img, body, _texture(rng, (h, w), base, 4.0) * shade)
    # the window band: the upper part of the cabin, lighter (sky and buildings mirrored)
    band = np.zeros((h, w), np.uint8)
    band_top = top + 0.12 * (waist - top)
    shrink = 0.1 * ppm
    pts = np.array([[x0 + inset * 1.1 + shrink, waist - shrink], [x0 + inset + shrink, band_top],
                    [x1 - inset * (0.3 if van else 1.0) - shrink, band_top], [x1 - shrink * 2, waist - shrink]], np.int32)
    cv2.fillPoly(band, [pts], 1)
    band &= body
    band_base = np.clip(base + rng.uniform(40, 110), 0, 255) * rng.uniform(0.85, 1.05, 3)
    changed |= _paint(img, band, _texture(rng, (h, w), band_base, 6.0))
    # wheels, almost black, on the ground line
    wheels = np.zeros((h, w), np.uint8)
    for f in (0.18, 0.82):
        cv2.circle(wheels, (int(round(x0 + f * (x1 - x0))), int(round(ground - wheel_r * ppm))),
                   int(round(wheel_r * ppm)), 1, -1)
    changed |= _paint(img, wheels, _texture(rng, (h, w), (rng.uniform(10, 35),) * 3, 3.0))
    return changed


def _person(img, cx, ground, ppm, rng):
    h, w = img.shape[:2]
    height = rng.uniform(1.5, 1.9) * ppm
    half_w = rng.uniform(0.2, 0.3) * ppm
    head_r = max(1, int(round(0.11 * ppm)))
    body = np.zeros((h, w), np.uint8)
    cv2.ellipse(body, (int(round(cx)), int(round(ground - 0.45 * height))),
                (max(1, int(round(half_w))), max(1, int(round(0.45 * height)))), 0, 0, 360, 1, -1)
    changed = _paint(img, body, _texture(rng, (h, w), rng.uniform(15, 200, 3), 6.0))
    head = np.zeros((h, w), np.uint8)
    cv2.circle(head, (int(round(cx)), int(round(ground - height + head_r))), head_r, 1, -1)
    skin = np.array([rng.uniform(90, 230)] * 3) * np.array([1.0, 0.82, 0.68])
    changed |= _paint(img, head, _texture(rng, (h, w), skin, 5.0))
    return changed


def _tree(img, cx, ground, ppm, rng):
    h, w = img.shape[:2]
    trunk_top = ground - rng.uniform(1.0, 1.8) * ppm
    half_trunk = max(1, int(round(rng.uniform(0.1, 0.2) * ppm)))
    trunk = np.zeros((h, w), np.uint8)
    cv2.rectangle(trunk, (int(round(cx)) - half_trunk, int(round(trunk_top))),
                  (int(round(cx)) + half_trunk, int(round(ground))), 1, -1)
    changed = _paint(img, trunk, _texture(rng, (h, w), np.array([70, 60, 50]) * rng.uniform(0.6, 1.3), 8.0))
    canopy = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(3, 7))):
        c = (int(round(cx + rng.normal(0, 0.6) * ppm)), int(round(trunk_top - rng.uniform(0.2, 1.0) * ppm)))
        axes = (max(1, int(round(rng.uniform(0.6, 1.4) * ppm))), max(1, int(round(rng.uniform(0.5, 1.1) * ppm))))
        cv2.ellipse(canopy, c, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    green = np.array([rng.uniform(40, 90), rng.uniform(70, 140), rng.uniform(30, 70)])
    leaves = _texture(rng, (h, w), green, 18.0)
    dark = rng.random((h, w)) < 0.2  # holes of shadow between the leaves
    leaves[dark] *= 0.5
    changed |= _paint(img, canopy, leaves)
    return changed


_DRAW = {"car": _car, "person": _person, "tree": _tree}


def occlude_ground_openings(img: np.ndarray, lab: np.ndarray, px_per_m: float,
                            rng: np.random.Generator) -> np.ndarray:
    """Draw one street occluder in front of a random door of ``lab`` into ``img`` (in place).

    Parameters
    ----------
    img : (H, W, 3) uint8
        The crop, changed in place where the occluder is drawn.
    lab : (H, W) uint8
        Its labels (0 background, 1 window, 2 door, ignore): read, never changed — the
        truth under the occluder stays in the loss.
    px_per_m : float
        The crop's resolution, for metric shapes.
    rng : numpy.random.Generator
        All the randomness: the same generator state draws the same occluder.

    Returns
    -------
    (H, W) bool
        The pixels drawn over (none when the crop holds no door of :data:`MIN_DOOR_M`).
    """
    doors, windows = ground_openings(lab, px_per_m)
    if not doors:
        return np.zeros(lab.shape, bool)
    targets = doors + windows
    x0, _, x1, _ = targets[int(rng.integers(len(targets)))]
    ground = max(b[3] for b in doors) + rng.uniform(0.0, 0.3) * px_per_m
    kinds = list(KIND_ODDS)
    kind = kinds[int(rng.choice(len(kinds), p=np.array(list(KIND_ODDS.values())) / sum(KIND_ODDS.values())))]
    # in front of the opening, off its centre by up to a third of its width
    cx = 0.5 * (x0 + x1) + rng.uniform(-1, 1) * (x1 - x0 + 1) / 3
    return _DRAW[kind](img, cx, ground, px_per_m, rng)
