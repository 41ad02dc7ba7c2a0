"""Opening layouts: floors and bays of windows and doors on one façade, seeded.

A layout is drawn on a façade's (u, v) outline (metres, ``v = 0`` at the façade's lowest
point, ``u = 0`` at its left end seen from outside) and returns true
:class:`~facadex.citymodel.opening.Opening` records. Sizes and spacings follow common
Dutch and European street architecture:

* ``"canal"``: narrow houses, 3–5 floors, tall narrow windows (0.8–1.3 m × 1.4–2.3 m), a
  ground-floor door, an attic window in the gable; a third of them with arched tops;
* ``"modern"``: 3.0–3.6 m floors with wide windows, ribbons or floor-to-ceiling glazing,
  an entrance (single or double door) on the ground floor;
* ``"shop"``: a shop front (large ground-floor glazing 2–5 m wide beside a door) under
  canal-like or modern upper floors.

Any style may be made *irregular* (jittered positions and sizes, missing windows). Every
opening lies inside the façade outline shrunk by a margin, openings do not overlap (a gap
of at least ``MIN_GAP_M``), and doors touch the ground (``v_min == 0``).
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import LineString, Polygon, box
from shapely.prepared import prep

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.errors import InputError

STYLES: tuple[str, ...] = ("canal", "modern", "shop")
MARGIN_M = 0.25  # openings stay this far inside the façade outline
MIN_GAP_M = 0.15  # and this far from each other

# size bounds every generated opening respects (width, height in metres)
WINDOW_SIZE_RANGE_M = ((0.4, 12.0), (0.4, 3.6))
DOOR_SIZE_RANGE_M = ((0.8, 2.6), (1.9, 3.0))


def arched_uv(u0: float, v0: float, u1: float, v1: float, rise: float, n_arc: int = 9) -> np.ndarray:
    """Counter-clockwise outline of an opening with an arched top.

    The sides rise to ``v1 - rise``; a circular arc of height ``rise`` (≤ half the width;
    equal to it for a round arch) joins them at the apex ``v1``.

    >>> p = arched_uv(0.0, 0.0, 1.0, 2.0, 0.5)
    >>> p.shape, float(p[:, 1].max()), float(p[:, 0].min()), float(p[:, 0].max())
    ((11, 2), 2.0, 0.0, 1.0)
    """
    half = 0.5 * (u1 - u0)
    rise = float(np.clip(rise, 1e-3, half))
    spring = v1 - rise
    # circle through the two springing points and the apex
    radius = (half**2 + rise**2) / (2.0 * rise)
    cu, cv = 0.5 * (u0 + u1), v1 - radius
    a0 = np.arctan2(spring - cv, half)
    ang = np.linspace(a0, np.pi - a0, n_arc)
    arc = np.stack([cu + radius * np.cos(ang), cv + radius * np.sin(ang)], axis=-1)
    arc[0] = (u1, spring)
    arc[-1] = (u0, spring)
    return np.vstack([[[u0, v0], [u1, v0]], arc])


class _Placer:
    """Accepts candidate openings that fit the façade and keep clear of each other."""

    def __init__(self, outline_uv: np.ndarray):
        outline = Polygon(outline_uv)
        if not outline.is_valid or outline.area <= 0:
            raise InputError("façade outline must be a valid polygon with positive area")
        self.outline = outline.buffer(1e-6, join_style=2)
        self.allowed = outline.buffer(-MARGIN_M, join_style=2)
        self._allowed = prep(self.allowed) if not self.allowed.is_empty else None
        self.kept: list[tuple[str, np.ndarray]] = []
        self._shapes: list[Polygon] = []

    def add(self, kind: str, poly: np.ndarray) -> bool:
        shape = Polygon(poly)
        if not shape.is_valid or shape.area <= 0 or self._allowed is None:
            return False
        (wmin, wmax), (hmin, hmax) = DOOR_SIZE_RANGE_M if kind == "door" else WINDOW_SIZE_RANGE_M
        w, h = np.ptp(poly, axis=0)
        if not (wmin <= w <= wmax and hmin <= h <= hmax):
            return False
        if kind == "door":
            # a door stands on the ground: only the part above the margin must keep it
            vb = float(poly[:, 1].min())
            upper = shape.intersection(box(-1e9, vb + MARGIN_M, 1e9, 1e9))
            if not (self.outline.contains(shape) and self.allowed.buffer(1e-9).contains(upper)):
                return False
        elif not self._allowed.contains(shape):
            return False
        grown = shape.buffer(MIN_GAP_M, join_style=2)
        if any(grown.intersects(s) for s in self._shapes):
            return False
        self.kept.append((kind, poly))
        self._shapes.append(shape)
        return True


def _window(rng, u0, v0, w, h, arch: str) -> np.ndarray:
    if arch == "round":
        return arched_uv(u0, v0, u0 + w, v0 + h, 0.5 * w)
    if arch == "segmental":
        return arched_uv(u0, v0, u0 + w, v0 + h, rng.uniform(0.12, 0.3) * w)
    return rectangle_uv(u0, v0, u0 + w, v0 + h)


def layout_facade(
    rng: np.random.Generator,
    outline_uv,
    style: str,
    *,
    facade_id: str,
    irregular: bool | None = None,
    with_door: bool = True,
) -> list[Opening]:
    """Draw the true openings of one façade.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness (pass ``np.random.default_rng(seed)``).
    outline_uv : (N, 2) array_like
        The façade outline in its (u, v) frame, metres.
    style : {"canal", "modern", "shop"}
    facade_id : str
        Written into every opening.
    irregular : bool, optional
        Jitter positions and sizes and drop some windows; drawn at random (15 %) if None.
    with_door : bool
        Put a door (or an entrance) on the ground floor.

    Returns
    -------
    list of Opening
        Doors first, then windows from the bottom floor up, left to right. Empty when the
        façade is too small for any opening.
    """
    if style not in STYLES:
        raise InputError(f"style must be one of {STYLES}; got {style!r}")
    outline = np.asarray(outline_uv, dtype=np.float64)
    if outline.ndim != 2 or outline.shape[1] != 2 or len(outline) < 3:
        raise InputError(f"outline_uv must be (N>=3, 2); got {outline.shape}")
    if irregular is None:
        irregular = bool(rng.random() < 0.15)
    place = _Placer(outline)
    if place._allowed is None:
        return []
    umin, vmin = outline.min(axis=0)
    umax, vmax = outline.max(axis=0)
    width = umax - umin
    # eaves height: the highest v at which the outline still spans most of the width
    probe = np.linspace(vmin, vmax, 200)
    spans = np.array([_span(place.allowed, umin, umax, v) for v in probe])
    full = probe[spans >= 0.6 * max(width - 2 * MARGIN_M, 1e-9)]
    eaves = float(full.max()) + MARGIN_M if len(full) else vmax

    if style == "canal":
        ground_fh = rng.uniform(3.2, 4.0)
        fh = rng.uniform(2.7, 3.2)
        bay = rng.uniform(1.5, 2.2)
        win_w = min(rng.uniform(0.8, 1.3), bay - 0.4)
        arch = rng.choice(["none", "none", "segmental", "round"], p=[0.4, 0.27, 0.2, 0.13])
        upper = "canal"
    elif style == "modern":
        ground_fh = rng.uniform(3.3, 4.2)
        fh = rng.uniform(3.0, 3.6)
        upper = rng.choice(["wide", "ribbon", "curtain"], p=[0.5, 0.3, 0.2])
        bay = rng.uniform(2.4, 4.0)
        win_w = min(rng.uniform(1.5, 3.0), bay - 0.4)
        arch = "none"
    else:  # shop
        ground_fh = rng.uniform(3.8, 4.6)
        fh = rng.uniform(2.8, 3.4)
        upper = rng.choice(["canal", "wide"])
        bay = rng.uniform(1.6, 2.4) if upper == "canal" else rng.uniform(2.4, 3.6)
        win_w = min(rng.uniform(0.9, 1.4) if upper == "canal" else rng.uniform(1.4, 2.6), bay - 0.4)
        arch = rng.choice(["none", "segmental"], p=[0.8, 0.2])

    usable = width - 2 * MARGIN_M
    n_bays = max(1, int(np.floor(usable / bay)))
    bay = usable / n_bays
    centres = umin + MARGIN_M + bay * (np.arange(n_bays) + 0.5)

    # ---- ground floor -----------------------------------------------------------------
    door_bay = int(rng.integers(n_bays))
    if with_door and ground_fh < eaves:
        if style == "modern" and bay >= 2.2 and rng.random() < 0.5:
            dw = rng.uniform(1.6, min(2.4, bay - 0.3))
        else:
            dw = rng.uniform(0.9, 1.3)
        dh = rng.uniform(2.1, min(2.7, ground_fh - 0.5))
        du = centres[door_bay] - dw / 2 + (rng.uniform(-0.2, 0.2) if irregular else 0.0)
        place.add("door", rectangle_uv(du, vmin, du + dw, vmin + dh))
    if ground_fh < eaves:
        if style == "shop":
            sill = rng.uniform(0.3, 0.6)
            top = ground_fh - rng.uniform(0.5, 0.9)
            door_poly = next((p for k, p in place.kept if k == "door"), None)
            pieces = [(umin + MARGIN_M, umax - MARGIN_M)]
            if door_poly is not None:
                d0, d1 = door_poly[:, 0].min(), door_poly[:, 0].max()
                pieces = [(umin + MARGIN_M, d0 - 0.3), (d1 + 0.3, umax - MARGIN_M)]
            for a, b in pieces:
                span = b - a
                if span < 1.0:
                    continue
                n = max(1, int(np.ceil(span / 5.0)))
                step = span / n
                for i in range(n):
                    place.add("window", rectangle_uv(a + i * step + (0.1 if i else 0.0), vmin + sill,
                                                     a + (i + 1) * step - (0.1 if i < n - 1 else 0.0), vmin + top))
        else:
            sill = rng.uniform(0.7, 1.1)
            gh = min(rng.uniform(1.4, 2.2), ground_fh - sill - 0.4)
            for i, c in enumerate(centres):
                if i == door_bay and with_door:
                    continue
                place.add("window", _window(rng, c - win_w / 2, vmin + sill, win_w, gh, "none"))

    # ---- upper floors -----------------------------------------------------------------
    level = vmin + ground_fh
    floor = 1
    while level + 1.6 < eaves:
        top_floor = level + fh > eaves - 0.3
        if upper == "canal":
            sill = rng.uniform(0.6, 0.9)
            h = min(rng.uniform(1.5, 2.3) * (0.8 if top_floor else 1.0), fh - sill - 0.3)
            for c in centres:
                place.add("window", _window(rng, c - win_w / 2, level + sill, win_w, h, str(arch)))
        elif upper == "wide":
            sill = rng.uniform(0.8, 1.0)
            h = min(rng.uniform(1.4, 2.0), fh - sill - 0.3)
            for c in centres:
                place.add("window", rectangle_uv(c - win_w / 2, level + sill, c + win_w / 2, level + sill + h))
        elif upper == "ribbon":
            sill = rng.uniform(0.8, 1.1)
            h = min(rng.uniform(1.2, 1.8), fh - sill - 0.3)
            a, b = umin + MARGIN_M + rng.uniform(0.2, 1.2), umax - MARGIN_M - rng.uniform(0.2, 1.2)
            n = max(1, int(np.ceil((b - a) / 11.0)))
            step = (b - a) / n
            for i in range(n):
                place.add("window", rectangle_uv(a + i * step + (0.15 if i else 0.0), level + sill,
                                                 a + (i + 1) * step - (0.15 if i < n - 1 else 0.0), level + sill + h))
        else:  # curtain wall: floor-to-ceiling glazing per bay
            sill = rng.uniform(0.1, 0.3)
            h = min(fh - sill - rng.uniform(0.3, 0.6), 3.2)
            w = bay - rng.uniform(0.2, 0.4)
            for c in centres:
                place.add("window", rectangle_uv(c - w / 2, level + sill, c + w / 2, level + sill + h))
        level += fh
        floor += 1

    # ---- attic window in a gable --------------------------------------------------------
    if vmax - eaves > 2.0:
        aw, ah = rng.uniform(0.6, 1.0), rng.uniform(0.8, 1.4)
        cu = 0.5 * (umin + umax)
        av = eaves + rng.uniform(0.3, 0.6)
        place.add("window", _window(rng, cu - aw / 2, av, aw, ah, str(arch)))

    kept = place.kept
    if irregular:
        kept = _irregular(rng, outline, kept)
    return [Opening(facade_id, kind, poly) for kind, poly in kept]


def _span(allowed, umin, umax, v) -> float:
    """Length of the horizontal line at ``v`` inside ``allowed``."""
    return allowed.intersection(LineString([(umin - 1, v), (umax + 1, v)])).length


def _irregular(rng, outline, kept):
    """Jitter, resize and drop windows (doors stay put), keeping every invariant."""
    place = _Placer(outline)
    for kind, poly in kept:
        if kind == "door":
            place.add(kind, poly)
    for kind, poly in kept:
        if kind == "door" or rng.random() < 0.2:
            continue
        c = poly.mean(axis=0)
        s = rng.uniform(0.8, 1.2, size=2)
        moved = (poly - c) * s + c + rng.uniform(-0.35, 0.35, size=2)
        if not place.add(kind, moved):
            place.add(kind, poly)
    return place.kept
