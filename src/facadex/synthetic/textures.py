"""Procedural textures evaluated analytically at metric coordinates, and photo textures.

Every texture here is a pure function of the surface coordinates (metres) and a seed, so a
pixel's colour does not depend on the camera: the same wall point has the same colour in
every panorama (a requirement for cross-view tests). Colours are float32 RGB in [0, 1]
(linear-ish; the renderer applies exposure and converts to uint8 at the end).

* :func:`value_noise` / :func:`fbm`: hashed lattice noise (no global state, no tables);
* :class:`FacadeAppearance`: how one façade looks (material, colours, frames, glass,
  curtains, doors, weathering), drawn by :func:`random_appearance`;
* :func:`wall_rgb`: brick with mortar and bond, plaster, stone blocks, panels or
  cladding, with plinth, cornice bands, streaks and dirt;
* :class:`ImageTexture` and :func:`facade_texture_from_image`: texture a façade with a
  real photo (e.g. a CMP rectified façade, read by :mod:`facadex.datasets.cmp_photos`) whose
  opening boxes become the truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import numpy as np

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.errors import ImageError, InputError

MATERIALS: tuple[str, ...] = ("brick", "plaster", "stone", "panel", "cladding", "image")


# ---------------------------------------------------------------------------------------
# noise
# ---------------------------------------------------------------------------------------
def hash01(ix, iy, seed: int) -> np.ndarray:
    """Hash integer lattice coordinates to float32 in [0, 1); vectorised, stateless.

    >>> a = hash01(np.array([0, 1, -5]), np.array([0, 0, 7]), 3)
    >>> bool(((a >= 0) & (a < 1)).all()), bool(np.array_equal(a, hash01(np.array([0, 1, -5]), np.array([0, 0, 7]), 3)))
    (True, True)
    """
    x = np.asarray(ix).astype(np.int32, copy=False).view(np.uint32)
    y = np.asarray(iy).astype(np.int32, copy=False).view(np.uint32)
    h = x * np.uint32(0x8DA6B343) ^ y * np.uint32(0xD8163841) ^ np.uint32((seed * 0x9E3779B1 + 0x7F4A7C15) & 0xFFFFFFFF)
    h ^= h >> np.uint32(15)
    h *= np.uint32(0x2C1B3C6D)
    h ^= h >> np.uint32(12)
    h *= np.uint32(0x297A2D39)
    h ^= h >> np.uint32(15)
    return (h >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


_TABLE = 256
_CHUNK = 4096


_N_TABLES = 64


@lru_cache(maxsize=_N_TABLES)
def _base_table(k: int) -> np.ndarray:
    return np.random.default_rng(0x5EED0000 + k).random((_TABLE, _TABLE), dtype=np.float32)


def _noise_table(seed: int) -> tuple[np.ndarray, float, float]:
    """The lattice of the noise for one seed: one of 64 shared tables and an offset."""
    seed = int(seed) & 0xFFFFFFFF
    h = hash01(np.array([seed]), np.array([seed >> 16]), 12345)[0]
    g = hash01(np.array([seed]), np.array([seed >> 8]), 54321)[0]
    return _base_table(seed % _N_TABLES), float(h) * _TABLE, float(g) * _TABLE


def _lookup(table: np.ndarray, x, y, nearest: bool) -> np.ndarray:
    """Sample a periodic table at real coordinates with OpenCV (bilinear or nearest)."""
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float32)
    shape = np.broadcast(x, y).shape
    xf = np.broadcast_to(x, shape).ravel()
    yf = np.broadcast_to(y, shape).ravel()
    n = xf.size
    if n == 0:
        return np.zeros(shape, np.float32)
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    out = np.empty(n, np.float32)
    main = (n // _CHUNK) * _CHUNK
    if main:
        out[:main] = cv2.remap(table, xf[:main].reshape(-1, _CHUNK), yf[:main].reshape(-1, _CHUNK), interp,
                               borderMode=cv2.BORDER_WRAP).ravel()
    if main < n:
        out[main:] = cv2.remap(table, xf[main:].reshape(1, -1), yf[main:].reshape(1, -1), interp,
                               borderMode=cv2.BORDER_WRAP).ravel()
    return out.reshape(shape)


def cell_value(ix, iy, seed: int) -> np.ndarray:
    """A uniform value in [0, 1) per integer cell (periodic every 256 cells), fast."""
    table, ox, oy = _noise_table(seed)
    return _lookup(table, np.asarray(ix, np.float32) + np.float32(np.floor(ox)), np.asarray(iy, np.float32) + np.float32(np.floor(oy)), True)


def value_noise(x, y, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1) at real coordinates (lattice spacing 1, period 256)."""
    table, ox, oy = _noise_table(seed)
    return _lookup(table, np.asarray(x, np.float32) + np.float32(ox), np.asarray(y, np.float32) + np.float32(oy), False)


def fbm(x, y, seed: int, octaves: int = 3) -> np.ndarray:
    """Fractal sum of :func:`value_noise` octaves, normalised to [0, 1)."""
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float32)
    total = np.zeros(np.broadcast(x, y).shape, np.float32)
    amp, norm, f = 1.0, 0.0, 1.0
    for k in range(octaves):
        total += np.float32(amp) * value_noise(x * np.float32(f), y * np.float32(f), seed + 101 * k)
        norm += amp
        amp *= 0.5
        f *= 2.03
    return total / np.float32(norm)


# ---------------------------------------------------------------------------------------
# appearance
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImageTexture:
    """A photo laid on a façade: image column 0 at ``u_range[0]``, row 0 at ``v_range[1]``.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    u_range, v_range : (float, float)
        The façade rectangle (metres) the image covers; outside it the façade's procedural
        material shows.
    """

    rgb: np.ndarray
    u_range: tuple[float, float]
    v_range: tuple[float, float]

    def __post_init__(self):
        rgb = np.asarray(self.rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ImageError(f"an image texture must be (H, W, 3) uint8; got {rgb.shape} {rgb.dtype}")
        if not (self.u_range[1] > self.u_range[0] and self.v_range[1] > self.v_range[0]):
            raise InputError(f"image texture ranges must be increasing; got {self.u_range}, {self.v_range}")
        object.__setattr__(self, "rgb", rgb)

    def sample(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear colours at (u, v): ``(N, 3)`` float32 in [0, 1] and an inside mask."""
        h, w = self.rgb.shape[:2]
        (u0, u1), (v0, v1) = self.u_range, self.v_range
        x = (np.asarray(u, np.float64) - u0) / (u1 - u0) * w - 0.5
        y = (v1 - np.asarray(v, np.float64)) / (v1 - v0) * h - 0.5
        inside = (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)
        x = np.clip(x, 0, w - 1)
        y = np.clip(y, 0, h - 1)
        x0 = np.minimum(np.floor(x).astype(np.int64), w - 2 if w > 1 else 0)
        y0 = np.minimum(np.floor(y).astype(np.int64), h - 2 if h > 1 else 0)
        fx = (x - x0).astype(np.float32)[:, None]
        fy = (y - y0).astype(np.float32)[:, None]
        x1 = np.minimum(x0 + 1, w - 1)
        y1 = np.minimum(y0 + 1, h - 1)
        img = self.rgb
        a, b = img[y0, x0].astype(np.float32), img[y0, x1].astype(np.float32)
        c, d = img[y1, x0].astype(np.float32), img[y1, x1].astype(np.float32)
        out = ((a + (b - a) * fx) * (1 - fy) + (c + (d - c) * fx) * fy) * np.float32(1.0 / 255.0)
        return out, inside


@dataclass(frozen=True)
class FacadeAppearance:
    """How one façade looks. Colours are RGB triples in [0, 1]; lengths in metres.

    ``material`` is one of :data:`MATERIALS`; ``image`` (an :class:`ImageTexture`) replaces
    the procedural wall *and* openings where it covers the façade ("image" material).
    """

    material: str = "plaster"
    base_rgb: tuple[float, float, float] = (0.8, 0.78, 0.72)
    mortar_rgb: tuple[float, float, float] = (0.75, 0.73, 0.7)
    brick_m: tuple[float, float] = (0.21, 0.065)
    joint_m: float = 0.012
    noise_amp: float = 0.12
    weathering: float = 0.3
    plinth_m: float = 0.0
    plinth_rgb: tuple[float, float, float] = (0.3, 0.3, 0.32)
    band_v_m: tuple[float, ...] = ()
    band_rgb: tuple[float, float, float] = (0.85, 0.84, 0.8)
    band_m: float = 0.2
    frame_rgb: tuple[float, float, float] = (0.95, 0.95, 0.93)
    frame_m: float = 0.07
    mullion: str = "cross"  # none | cross | vertical | transom | grid
    glass_rgb: tuple[float, float, float] = (0.55, 0.62, 0.66)
    reflectivity: float = 0.5
    interior_rgb: tuple[float, float, float] = (0.08, 0.08, 0.09)
    curtain_prob: float = 0.3
    blind_prob: float = 0.2
    curtain_rgb: tuple[float, float, float] = (0.85, 0.82, 0.75)
    door_rgb: tuple[float, float, float] = (0.25, 0.15, 0.1)
    door_style: str = "panel"  # panel | glass | plain
    reveal_m: float = 0.12
    sill_rgb: tuple[float, float, float] = (0.8, 0.8, 0.78)
    seed: int = 0
    image: ImageTexture | None = field(default=None, compare=False)


_BRICKS = [(0.45, 0.2, 0.14), (0.55, 0.27, 0.18), (0.38, 0.18, 0.14), (0.6, 0.45, 0.3), (0.28, 0.16, 0.13),
           (0.7, 0.58, 0.4), (0.5, 0.33, 0.25)]
_PLASTERS = [(0.88, 0.86, 0.8), (0.93, 0.9, 0.78), (0.75, 0.74, 0.72), (0.86, 0.78, 0.64), (0.7, 0.78, 0.8),
             (0.9, 0.8, 0.78), (0.6, 0.58, 0.55), (0.95, 0.95, 0.94)]
_PANELS = [(0.35, 0.36, 0.38), (0.55, 0.56, 0.58), (0.2, 0.21, 0.23), (0.75, 0.72, 0.66), (0.45, 0.32, 0.22),
           (0.62, 0.2, 0.16)]
_FRAMES = [(0.95, 0.95, 0.93), (0.12, 0.12, 0.12), (0.1, 0.22, 0.15), (0.45, 0.3, 0.2), (0.6, 0.6, 0.62),
           (0.85, 0.82, 0.72)]
_DOORS = [(0.25, 0.15, 0.1), (0.08, 0.15, 0.1), (0.08, 0.08, 0.1), (0.5, 0.1, 0.08), (0.15, 0.2, 0.35),
          (0.45, 0.32, 0.2), (0.7, 0.7, 0.7)]


def _jitter(rng, rgb, amount=0.06):
    return tuple(float(x) for x in np.clip(np.asarray(rgb) * (1 + rng.uniform(-amount, amount, 3)), 0, 1))


def random_appearance(rng: np.random.Generator, style: str, *, floor_lines_m=()) -> FacadeAppearance:
    """Draw a façade appearance for a building style ("canal", "modern", "shop", "plain")."""
    if style == "canal":
        material = rng.choice(["brick", "brick", "brick", "plaster", "stone"])
    elif style == "modern":
        material = rng.choice(["panel", "cladding", "plaster", "brick", "stone"])
    else:
        material = rng.choice(["brick", "plaster", "stone", "panel", "cladding"])
    material = str(material)
    pal = {"brick": _BRICKS, "plaster": _PLASTERS, "stone": _PLASTERS, "panel": _PANELS, "cladding": _PANELS}[material]
    base = _jitter(rng, pal[rng.integers(len(pal))], 0.1)
    mortar = _jitter(rng, (0.8, 0.78, 0.74) if rng.random() < 0.7 else (0.35, 0.34, 0.33))
    brick_w = rng.uniform(0.18, 0.24) if material == "brick" else rng.uniform(0.4, 0.9)
    brick_h = rng.uniform(0.05, 0.075) if material == "brick" else rng.uniform(0.25, 0.45)
    if material == "panel":
        brick_w, brick_h = rng.uniform(0.9, 2.5), rng.uniform(0.6, 3.0)
    if material == "cladding":
        brick_w, brick_h = rng.uniform(2.0, 5.0), rng.uniform(0.1, 0.3)
    bands = tuple(float(v) for v in floor_lines_m) if rng.random() < 0.35 else ()
    return FacadeAppearance(
        material=material,
        base_rgb=base,
        mortar_rgb=mortar,
        brick_m=(float(brick_w), float(brick_h)),
        joint_m=float(rng.uniform(0.008, 0.015) if material == "brick" else rng.uniform(0.005, 0.02)),
        noise_amp=float(rng.uniform(0.05, 0.25)),
        weathering=float(rng.uniform(0.0, 0.8)),
        plinth_m=float(rng.choice([0.0, rng.uniform(0.3, 0.9)])),
        plinth_rgb=_jitter(rng, (0.3, 0.3, 0.32), 0.3),
        band_v_m=bands,
        band_rgb=_jitter(rng, (0.88, 0.87, 0.83), 0.1),
        band_m=float(rng.uniform(0.1, 0.35)),
        frame_rgb=_jitter(rng, _FRAMES[rng.integers(len(_FRAMES))], 0.05),
        frame_m=float(rng.uniform(0.04, 0.12)),
        mullion=str(rng.choice(["none", "cross", "vertical", "transom", "grid"], p=[0.3, 0.25, 0.2, 0.15, 0.1])),
        glass_rgb=_jitter(rng, (0.5, 0.58, 0.62), 0.15),
        reflectivity=float(rng.uniform(0.2, 0.85)),
        interior_rgb=_jitter(rng, (0.07, 0.07, 0.08), 0.5),
        curtain_prob=float(rng.uniform(0.0, 0.6)),
        blind_prob=float(rng.uniform(0.0, 0.4)),
        curtain_rgb=_jitter(rng, (0.85, 0.82, 0.75), 0.2),
        door_rgb=_jitter(rng, _DOORS[rng.integers(len(_DOORS))], 0.1),
        door_style=str(rng.choice(["panel", "glass", "plain"])),
        reveal_m=float(rng.uniform(0.0, 0.25)),
        sill_rgb=_jitter(rng, (0.8, 0.8, 0.78), 0.15),
        seed=int(rng.integers(1 << 30)),
    )


# ---------------------------------------------------------------------------------------
# wall texture
# ---------------------------------------------------------------------------------------
def _box_joint(x, period: float, joint: float, footprint):
    """Share of a pixel ``footprint`` wide centred at ``x`` covered by joints.

    The joints are the last ``joint`` metres of every ``period``; the coverage is the
    exact box filter of that pulse train (so thin joints fade instead of aliasing).
    """
    def J(t):
        k = np.floor(t / period)
        return k * joint + np.clip(t - k * period - (period - joint), 0.0, joint)

    f = np.maximum(np.asarray(footprint, np.float32), np.float32(1e-4))
    return np.clip((J(x + 0.5 * f) - J(x - 0.5 * f)) / f, 0.0, 1.0)


def _masonry(u, v, bw, bh, joint, seed, stagger=0.5, footprint=None):
    """Brick-like blocks: a per-block value and the joint coverage of each point."""
    ph = bh + joint
    pw = bw + joint
    row = np.floor(v / ph)
    off = np.where(np.mod(row, 2) == 1, stagger * pw, 0.0).astype(np.float32)
    col = np.floor((u + off) / pw)
    if footprint is None:
        fu = (u + off) - col * pw
        fv = v - row * ph
        cov = ((fu > bw) | (fv > bh)).astype(np.float32)
    else:
        cu = _box_joint(u + off, pw, joint, footprint)
        cv = _box_joint(v, ph, joint, footprint)
        cov = cu + cv - cu * cv
    return cell_value(col, row, seed), cov


def wall_rgb(app: FacadeAppearance, u, v, footprint_m=None) -> np.ndarray:
    """Wall colour at façade coordinates ``(u, v)`` (metres), ``(N, 3)`` float32 in [0, 1].

    ``footprint_m`` (optional, per point) is the size of a pixel on the wall; masonry
    joints and per-block variation fade to their mean where pixels grow larger than a
    block (anti-aliasing).
    """
    u = np.asarray(u, dtype=np.float32).ravel()
    v = np.asarray(v, dtype=np.float32).ravel()
    base = np.asarray(app.base_rgb, np.float32)
    s = app.seed
    bw, bh = app.brick_m
    fade = None
    if footprint_m is not None:
        fade = np.clip(1.0 - (np.asarray(footprint_m, np.float32).ravel() - 2 * app.joint_m) / max(bh, 1e-3), 0.0, 1.0)[:, None]
    if app.material == "brick":
        h, jw = _masonry(u, v, bw, bh, app.joint_m, s, footprint=footprint_m)
        jw = jw[:, None]
        var = app.noise_amp * 2.0 * (h - 0.5)
        hue = cell_value(np.floor(u / 0.23), np.floor(v / 0.077), s + 7)
        tint = 0.08 * (hue[:, None] - 0.5) * np.array([1.0, -0.5, -1.0], np.float32)
        if fade is not None:
            var, tint = var * fade[:, 0], tint * fade
        brick = base[None] * (1.0 + var)[:, None] * (1.0 + tint)
        rgb = brick * (1 - jw) + np.asarray(app.mortar_rgb, np.float32)[None] * jw
    elif app.material in ("stone", "panel", "cladding"):
        stagger = {"stone": 0.37, "panel": 0.0, "cladding": 0.3}[app.material]
        h, jw = _masonry(u, v, bw, bh, app.joint_m, s, stagger=stagger, footprint=footprint_m)
        jw = jw[:, None]
        amp = app.noise_amp if app.material == "stone" else 0.6 * app.noise_amp
        var = amp * (h - 0.5)
        if fade is not None:
            var = var * fade[:, 0]
        block = base[None] * (1.0 + var)[:, None]
        rgb = block * (1 - jw) + base[None] * (0.72 if app.material == "stone" else 0.45) * jw
    else:  # plaster (and the fallback of "image" outside its photo)
        rgb = np.broadcast_to(base[None], (len(u), 3)).copy()
    grain = fbm(u * 3.0, v * 3.0, s + 11, 2) - 0.5
    blotch = fbm(u * 0.35, v * 0.35, s + 13, 3) - 0.5
    rgb = rgb * (1.0 + (0.25 * app.noise_amp * grain + 0.8 * app.noise_amp * blotch))[:, None]
    if app.band_v_m:
        bands = np.asarray(app.band_v_m, np.float32)
        near = np.min(np.abs(v[:, None] - bands[None]), axis=1) < 0.5 * app.band_m
        rgb = np.where(near[:, None], np.asarray(app.band_rgb, np.float32)[None] * (1 + 0.05 * grain[:, None]), rgb)
    if app.plinth_m > 0:
        rgb = np.where((v < app.plinth_m)[:, None], np.asarray(app.plinth_rgb, np.float32)[None] * (1 + 0.2 * grain[:, None]), rgb)
    if app.weathering > 0:
        streak = value_noise(u * 6.0, v * 0.15, s + 17) * value_noise(u * 1.1, v * 0.4, s + 19)
        dirt = np.exp(-np.maximum(v, 0.0) / 0.7) * 0.35 + 0.45 * streak
        rgb = rgb * (1.0 - app.weathering * dirt)[:, None]
    return np.clip(rgb, 0.0, 1.0).astype(np.float32)


def roof_rgb(base_rgb, a, b, seed: int, tiled: bool) -> np.ndarray:
    """Roof colour at in-plane coordinates (``b`` up the slope): tiles or gravel."""
    a = np.asarray(a, np.float32).ravel()
    b = np.asarray(b, np.float32).ravel()
    base = np.asarray(base_rgb, np.float32)
    if tiled:
        h, jw = _masonry(a, b, 0.24, 0.3, 0.02, seed)
        rgb = base[None] * (0.85 + 0.3 * h)[:, None]
        fv = np.mod(b, 0.32) / 0.32
        rgb = rgb * (0.75 + 0.25 * fv)[:, None]
        rgb = rgb * (1 - jw[:, None]) + base[None] * 0.5 * jw[:, None]
    else:
        rgb = base[None] * (0.85 + 0.3 * fbm(a * 4, b * 4, seed, 2))[:, None]
    return np.clip(rgb, 0, 1).astype(np.float32)


# ---------------------------------------------------------------------------------------
# photo textures
# ---------------------------------------------------------------------------------------
def facade_texture_from_image(
    image,
    boxes_px,
    kinds,
    *,
    facade_id: str,
    u_range: tuple[float, float],
    v_range: tuple[float, float],
) -> tuple[ImageTexture, list[Opening]]:
    """Lay a rectified façade photo on a façade and turn its opening boxes into truth.

    Parameters
    ----------
    image : (H, W, 3) uint8
        RGB photo of a rectified façade (row 0 at the top).
    boxes_px : (K, 4) array_like
        Opening boxes ``(x0, y0, x1, y1)`` in image pixels (edges, not centres:
        ``0 <= x0 < x1 <= W``).
    kinds : sequence of {"window", "door"}
        One per box.
    facade_id : str
    u_range, v_range : (float, float)
        The façade rectangle, metres, that the whole image covers.

    Returns
    -------
    (ImageTexture, list of Opening)
        Set ``FacadeAppearance(material="image", image=texture)`` on the façade and use the
        openings as its truth (see :meth:`facadex.synthetic.scene.Scene.with_facade_photo`).

    Examples
    --------
    >>> img = np.zeros((100, 50, 3), np.uint8)
    >>> tex, ops = facade_texture_from_image(img, [[10, 20, 20, 40]], ["window"], facade_id="b/0",
    ...                                      u_range=(0.0, 5.0), v_range=(0.0, 10.0))
    >>> [float(b) for b in ops[0].bounds]
    [1.0, 6.0, 2.0, 8.0]
    """
    rgb = np.asarray(image)
    tex = ImageTexture(rgb, (float(u_range[0]), float(u_range[1])), (float(v_range[0]), float(v_range[1])))
    boxes = np.asarray(boxes_px, dtype=np.float64).reshape(-1, 4)
    kinds = list(kinds)
    if len(kinds) != len(boxes):
        raise InputError(f"need one kind per box; got {len(kinds)} kinds for {len(boxes)} boxes")
    h, w = rgb.shape[:2]
    su = (u_range[1] - u_range[0]) / w
    sv = (v_range[1] - v_range[0]) / h
    openings = []
    for (x0, y0, x1, y1), kind in zip(boxes, kinds):
        if not (x1 > x0 and y1 > y0):
            raise InputError(f"box {(x0, y0, x1, y1)} is empty")
        u0, u1 = u_range[0] + x0 * su, u_range[0] + x1 * su
        v0, v1 = v_range[1] - y1 * sv, v_range[1] - y0 * sv
        openings.append(Opening(facade_id, kind, rectangle_uv(u0, v0, u1, v1)))
    return tex, openings


def with_image(app: FacadeAppearance, texture: ImageTexture) -> FacadeAppearance:
    """The same appearance with a photo laid on it."""
    return replace(app, material="image", image=texture)
