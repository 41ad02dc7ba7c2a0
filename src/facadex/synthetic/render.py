"""The panorama renderer: exact equirectangular ray casting of a scene, in numpy.

Every pixel ``(col, row)`` is the ray of :class:`facadex.geometry.spherical.SphericalCamera`
(pixel centres at integers, ``R_local_from_cam = Rz(-heading)·Rx(pitch)·Ry(roll)``), so a
point the renderer draws at a pixel projects back to that pixel with the project's own
camera. How it stays fast without a GPU:

* **Separable rays.** ``d_local = cos(el)·(sin(az)·R₀ + cos(az)·R₁) + sin(el)·R₂`` with
  ``R_k`` the columns of ``R_local_from_cam``: a dot product of ``d`` with any fixed vector
  is an outer product of a per-row and a per-column term, so ray–plane hits cost a few
  multiply-adds per pixel.
* **Per-surface pixel boxes.** Each planar piece (a façade segment, a roof plane) is
  intersected only inside the pixel bounding box of its projected outline (densely
  sampled edges; the azimuth wrap and the poles handled), with a z-buffer.
* **Deferred shading.** Textures are evaluated once per visible pixel from the hit's
  metric (u, v), analytically (:mod:`facadex.synthetic.textures`).

Truth layers: ``instance_ids`` (0 = none, ``k + 1`` = ``scene.openings[k]``), ``classes``
(0 none, 1 window, 2 door) and ``depth`` (range along the ray in metres, ``inf`` for sky).
An opening's instance covers its whole outline in the wall plane (frame and reveal
included) where nothing stands in front of it. Under the optional car mask the truth
layers are 0 (nothing is seen there); ``depth`` keeps the geometric range.
"""

from __future__ import annotations

import csv
import datetime
import io
import os
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from facadex.errors import GeometryError, InputError
from facadex.fileio import atomic_write_bytes, atomic_write_text
from facadex.geometry.geodesy import WGS84_2D, get_transformer, grid_bearing_of_true_north_deg, horizontal_crs
from facadex.geometry.plane import newell_normal
from facadex.geometry.polygon import points_in_polygon
from facadex.geometry.rotation import R_local_from_cam
from facadex.geometry.spherical import SphericalCamera
from facadex.synthetic.scene import Scene
from facadex.synthetic.textures import (
    FacadeAppearance,
    _box_joint,
    cell_value,
    fbm,
    hash01,
    roof_rgb,
    value_noise,
    wall_rgb,
)

CLASS_NONE, CLASS_WINDOW, CLASS_DOOR = 0, 1, 2
_TINTS = [np.array(t, np.float32) for t in ((0.55, 0.7, 0.85), (0.5, 0.75, 0.6), (0.75, 0.62, 0.45), (0.5, 0.52, 0.55))]
_ID_SKY, _ID_GROUND = -1, -2
_CELL_M = 0.025  # opening lookup grid on each façade


@dataclass(frozen=True)
class RenderedPanorama:
    """One rendered panorama and its per-pixel truth.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    instance_ids : (H, W) int32
        0 = no opening, ``k + 1`` = ``scene.openings[k]``.
    classes : (H, W) uint8
        0 none/background, 1 window, 2 door.
    depth : (H, W) float32
        Range along each ray (metres), ``inf`` where it meets nothing (sky).
    position : (3,) float64
        Camera centre, local frame.
    heading_deg, pitch_deg, roll_deg : float
        The pose rendered (heading relative to *grid* north of the model CRS).
    image_id : str
    """

    rgb: np.ndarray
    instance_ids: np.ndarray
    classes: np.ndarray
    depth: np.ndarray
    position: np.ndarray
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    image_id: str = "pano"

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def camera(self) -> SphericalCamera:
        """The exact camera of this render."""
        return SphericalCamera.from_pose(self.position, self.heading_deg, self.pitch_deg, self.roll_deg, self.width)


# ---------------------------------------------------------------------------------------
# scene compilation (cached on the scene)
# ---------------------------------------------------------------------------------------
@dataclass
class _Plane:
    o: np.ndarray
    a: np.ndarray
    b: np.ndarray
    n: np.ndarray
    a_off: float
    poly: np.ndarray  # (K, 2) in (a + a_off, b)
    rect: tuple | None  # (a0, b0, a1, b1) when poly is its own bounding box
    kind: str  # "facade" | "roof"
    index: int  # façade index or roof index
    corners3d: np.ndarray = field(init=False)

    def __post_init__(self):
        self.corners3d = self.o + (self.poly[:, :1] - self.a_off) * self.a + self.poly[:, 1:] * self.b


def _as_rect(poly: np.ndarray):
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    if len(poly) == 4 and np.all(np.isclose(poly, lo, atol=1e-9) | np.isclose(poly, hi, atol=1e-9)):
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    return None


def _compile(scene: Scene) -> dict:
    cached = scene._cache.get("compiled")
    if cached is not None:
        return cached

    planes: list[_Plane] = []
    for fi, f in enumerate(scene.facades):
        outline = Polygon(f.polygon_uv)
        for seg in f.segments:
            if f.is_planar:
                pieces = [np.asarray(f.polygon_uv)]
            else:
                part = outline.intersection(box(seg.u_start, -1e6, seg.u_end, 1e6))
                geoms = getattr(part, "geoms", [part])
                pieces = [np.asarray(g.exterior.coords)[:-1] for g in geoms if g.geom_type == "Polygon" and g.area > 1e-6]
            for poly in pieces:
                planes.append(_Plane(seg.origin, seg.u_axis, seg.v_axis, seg.normal, float(seg.u_start), poly,
                                     _as_rect(poly), "facade", fi))
    for ri, roof in enumerate(scene.roofs):
        ring = roof.ring
        try:
            n = newell_normal(ring)
        except GeometryError:
            continue
        e = ring[1] - ring[0]
        a = e - (e @ n) * n
        if np.linalg.norm(a) < 1e-9:
            continue
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        poly = np.stack([(ring - ring[0]) @ a, (ring - ring[0]) @ b], axis=-1)
        planes.append(_Plane(ring[0], a, b, n, 0.0, poly, _as_rect(poly), "roof", ri))

    # opening lookup grids per façade
    grids = {}
    by_facade: dict[str, list[int]] = {}
    for k, o in enumerate(scene.openings):
        by_facade.setdefault(o.facade_id, []).append(k)
    inner = {}
    decor = {}
    for fi, f in enumerate(scene.facades):
        ks = by_facade.get(f.facade_id, [])
        if not ks:
            continue
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        w = int(np.ceil((u1 - u0) / _CELL_M)) + 4
        h = int(np.ceil((v1 - v0) / _CELL_M)) + 4
        first = np.full((h, w), -1, np.int32)
        last = np.full((h, w), -1, np.int32)
        for k in ks:
            poly = scene.openings[k].polygon_uv
            grown = Polygon(poly).buffer(0.03, join_style=2)
            pts = np.asarray(grown.exterior.coords)
            px = np.round(np.stack([(pts[:, 0] - u0) / _CELL_M + 2, (pts[:, 1] - v0) / _CELL_M + 2], -1)).astype(np.int32)
            m = np.zeros((h, w), np.uint8)
            cv2.fillPoly(m, [px], 1)
            m = cv2.dilate(m, np.ones((3, 3), np.uint8)).astype(bool)
            last[m] = k
            first[m & (first < 0)] = k
            app = scene.appearances.get(f.facade_id, FacadeAppearance())
            shrunk = Polygon(poly).buffer(-app.frame_m, join_style=2)
            inner[k] = np.asarray(shrunk.exterior.coords)[:-1] if (not shrunk.is_empty and shrunk.geom_type == "Polygon") else None
        grids[fi] = (u0, v0, first, last)
        app = scene.appearances.get(f.facade_id, FacadeAppearance())
        rects, colours, styles = _decorations(f, [scene.openings[k] for k in ks], app)
        if rects:
            dm = np.full((h, w), -1, np.int16)
            for i, (a0, b0, a1, b1) in enumerate(rects):
                c0 = int(round((a0 - u0) / _CELL_M + 2))
                c1 = int(round((a1 - u0) / _CELL_M + 2))
                r0 = int(round((b0 - v0) / _CELL_M + 2))
                r1 = int(round((b1 - v0) / _CELL_M + 2))
                dm[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = i
            decor[fi] = (dm, np.asarray(colours, np.float32), np.asarray(styles, np.int8))
    out = {"planes": planes, "grids": grids, "inner": inner, "decor": decor}
    scene._cache["compiled"] = out
    return out


_SHUTTERS = [(0.1, 0.3, 0.15), (0.15, 0.25, 0.45), (0.9, 0.9, 0.88), (0.35, 0.2, 0.12), (0.5, 0.55, 0.5)]
_SIGNS = [(0.7, 0.1, 0.1), (0.1, 0.2, 0.5), (0.08, 0.08, 0.08), (0.9, 0.75, 0.2), (0.1, 0.4, 0.2), (0.95, 0.95, 0.95)]


def _decorations(facade, openings, app: FacadeAppearance):
    """Wall paint around openings — sills, lintels, shutters, shop signs — seeded per façade.

    They are distractors, not openings: each rectangle keeps clear of every opening and
    stays on the façade. Returns (rects, colours, styles) with style 1 = lettering.
    """
    if app.material == "image" or not openings:
        return [], [], []
    rng = np.random.default_rng(app.seed + 77)
    outline = Polygon(facade.polygon_uv)
    taken = unary_union([Polygon(o.polygon_uv).buffer(0.02) for o in openings])
    sills = rng.random() < 0.6
    lintels = rng.random() < (0.5 if app.material == "brick" else 0.2)
    shutters = rng.random() < 0.2
    signs = rng.random() < 0.7
    sill_rgb = app.sill_rgb
    lintel_rgb = tuple(float(x) for x in np.clip(np.asarray(app.base_rgb) * rng.uniform(0.6, 1.4), 0, 1))
    shutter_rgb = _SHUTTERS[int(rng.integers(len(_SHUTTERS)))]
    rects, colours, styles = [], [], []

    def add(r, rgb, style=0):
        b = box(*r)
        if outline.contains(b) and not b.intersects(taken) and not any(b.intersects(box(*q)) for q in rects):
            rects.append(r)
            colours.append(rgb)
            styles.append(style)

    for o in openings:
        a0, b0, a1, b1 = o.bounds
        if o.kind == "window" and sills and b0 > 0.4:
            add((a0 - 0.05, b0 - 0.075, a1 + 0.05, b0 - 0.005), sill_rgb)
        if lintels and len(o.polygon_uv) == 4:
            add((a0 - 0.08, b1 + 0.005, a1 + 0.08, b1 + 0.12), lintel_rgb)
        if o.kind == "window" and shutters and a1 - a0 < 1.6:
            sw = 0.5 * (a1 - a0)
            add((a0 - sw - 0.04, b0, a0 - 0.04, b1), shutter_rgb)
            add((a1 + 0.04, b0, a1 + sw + 0.04, b1), shutter_rgb)
        if signs and b0 < 0.8 and b1 - b0 > 2.0 and a1 - a0 > 1.8:
            add((a0, b1 + 0.15, a1, b1 + rng.uniform(0.45, 0.7)), _SIGNS[int(rng.integers(len(_SIGNS)))], 1)
    return rects, colours, styles


# ---------------------------------------------------------------------------------------
# geometry helpers
# ---------------------------------------------------------------------------------------
def _pixel_box(cam: SphericalCamera, pts3d: np.ndarray, closed: bool, W: int, H: int, pole_up: bool, pole_down: bool):
    """Row range and column intervals covering the projection of a polygon's outline."""
    P = np.asarray(pts3d)
    if closed:
        Q = np.roll(P, -1, axis=0)
        seg_len = np.linalg.norm(Q - P, axis=1)
        dist = np.maximum(np.minimum(np.linalg.norm(P - cam.position, axis=1), np.linalg.norm(Q - cam.position, axis=1)), 0.05)
        n = np.clip(np.ceil(seg_len / dist * W / (2 * np.pi) / 3.0) + 2, 2, 4000).astype(int)
        samples = [P[i] + np.linspace(0, 1, n[i], endpoint=False)[:, None] * (Q[i] - P[i]) for i in range(len(P))]
        S = np.vstack(samples)
    else:
        S = P
    col, row, rng = cam.project(S)
    ok = rng > 1e-6
    col, row = col[ok], row[ok]
    if len(col) == 0:
        return None
    pad = 2
    r0 = int(np.floor(row.min())) - pad
    r1 = int(np.ceil(row.max())) + pad
    if pole_up:
        r0 = 0
    if pole_down:
        r1 = H - 1
    r0, r1 = max(r0, 0), min(r1, H - 1)
    if r1 < r0:
        return None
    if pole_up or pole_down:
        return r0, r1, [(0, W - 1)]
    c = np.sort(col)
    gaps = np.diff(np.concatenate([c, [c[0] + W]]))
    g = int(np.argmax(gaps))
    if g == len(c) - 1:  # largest gap across the seam: no wrap
        lo, hi = c[0], c[-1]
        return r0, r1, [(max(int(np.floor(lo)) - pad, 0), min(int(np.ceil(hi)) + pad, W - 1))]
    lo, hi = c[g + 1], c[g] + W  # covered arc wraps the seam
    intervals = [(max(int(np.floor(lo)) - pad, 0), W - 1), (0, min(int(np.ceil(hi - W)) + pad, W - 1))]
    if gaps[g] < 2 * pad + 2:
        intervals = [(0, W - 1)]
    return r0, r1, intervals


class _Rays:
    """Separable ray directions of one camera: per-row and per-column factors."""

    def __init__(self, R: np.ndarray, W: int):
        H = W // 2
        az = (np.arange(W) / W - 0.5) * 2 * np.pi
        el = (0.5 - np.arange(H) / H) * np.pi
        self.sa, self.ca = np.sin(az), np.cos(az)
        self.se, self.ce = np.sin(el), np.cos(el)
        self.R = R
        self.W, self.H = W, H
        self._col = [(self.sa * R[j, 0] + self.ca * R[j, 1]).astype(np.float32) for j in range(3)]
        self._row = [(self.se * R[j, 2]).astype(np.float32) for j in range(3)]
        self._ce32 = self.ce.astype(np.float32)

    def dot(self, vec, r0, r1, c0, c1) -> np.ndarray:
        """``vec · d`` over the pixel box, float32 ``(r1-r0+1, c1-c0+1)``."""
        k = vec @ self.R  # components along the cam axes
        col = (self.sa[c0:c1 + 1] * k[0] + self.ca[c0:c1 + 1] * k[1]).astype(np.float32)
        ce = self.ce[r0:r1 + 1].astype(np.float32)[:, None]
        se = (self.se[r0:r1 + 1] * k[2]).astype(np.float32)[:, None]
        return ce * col[None, :] + se

    def dirs_at(self, rows, cols) -> np.ndarray:
        """Unit local directions at pixel indices, ``(N, 3)`` float32."""
        ce = self._ce32[rows]
        out = np.empty((len(rows), 3), np.float32)
        for j in range(3):
            out[:, j] = ce * self._col[j][cols] + self._row[j][rows]
        return out


# ---------------------------------------------------------------------------------------
# shading
# ---------------------------------------------------------------------------------------
def _sky_rgb(d: np.ndarray, sky: dict) -> np.ndarray:
    z = np.clip(d[:, 2], 0.0, 1.0).astype(np.float32)
    t = np.sqrt(z)[:, None]
    rgb = sky["horizon"][None] * (1 - t) + sky["zenith"][None] * t
    if sky["clouds"] > 0:
        zz = np.maximum(d[:, 2], 0.03)
        cl = fbm(d[:, 0] / zz * 1.5, d[:, 1] / zz * 1.5, sky["seed"], 4)
        c = np.clip((cl - (1.0 - sky["clouds"])) * 3.0, 0, 1)[:, None].astype(np.float32)
        rgb = rgb * (1 - c) + sky["cloud_rgb"][None] * c
    sun = sky["sun"]
    glow = np.clip(d @ sun, 0, 1).astype(np.float32) ** 64
    rgb = rgb + 0.5 * glow[:, None] * sky["sun_strength"]
    return np.clip(rgb, 0, 1)


def _reflection_rgb(r: np.ndarray, sky: dict, seed: int) -> np.ndarray:
    """What glass mirrors: sky above, a blurred city band near the horizon, pavement below."""
    out = _sky_rgb(r, sky)
    el = r[:, 2]
    az = np.arctan2(r[:, 0], r[:, 1])
    city = (0.25 + 0.35 * fbm(az * 6.0, el * 3.0, seed, 3))[:, None] * np.array([1.0, 0.97, 0.93], np.float32)
    wcity = np.clip(1.0 - el / 0.35, 0, 1)[:, None].astype(np.float32)
    out = out * (1 - wcity) + city.astype(np.float32) * wcity
    out[el < 0] = np.float32(0.3)
    return out


def _shade_openings(scene, comp, fi, app, u, v, d, n, u_axis, v_axis, rgb, inst, cls, light, sky, unlit=None):
    """Colour opening pixels of one façade (in place) and fill the truth layers."""
    grid = comp["grids"].get(fi)
    if grid is None:
        return
    u0, v0, first, last = grid
    gi = np.clip(((v - v0) / _CELL_M + 2).astype(np.int64), 0, first.shape[0] - 1)
    gj = np.clip(((u - u0) / _CELL_M + 2).astype(np.int64), 0, first.shape[1] - 1)
    cand = first[gi, gj]
    cand2 = last[gi, gj]
    idx = np.flatnonzero(cand >= 0)
    if len(idx) == 0:
        return
    openings = scene.openings
    owner = np.full(len(u), -1, np.int64)
    for pass_cand in (cand, cand2):
        todo = idx[owner[idx] < 0]
        if len(todo) == 0:
            break
        ks = pass_cand[todo]
        order = np.argsort(ks, kind="stable")
        todo, ks = todo[order], ks[order]
        bounds = np.flatnonzero(np.diff(ks)) + 1
        for grp in np.split(np.arange(len(todo)), bounds):
            k = int(ks[grp[0]])
            sel = todo[grp]
            poly = openings[k].polygon_uv
            inside = points_in_polygon(u[sel], v[sel], poly)
            owner[sel[inside]] = k
    hit = np.flatnonzero(owner >= 0)
    if len(hit) == 0:
        return
    inst[hit] = owner[hit] + 1
    kinds = np.array([CLASS_DOOR if openings[k].kind == "door" else CLASS_WINDOW for k in range(len(openings))], np.uint8)
    cls[hit] = kinds[owner[hit]]
    if app.material == "image" and app.image is not None:
        return  # the photo shows its own openings
    # per-opening shading
    dn = d[hit] @ n
    du = d[hit] @ u_axis
    dv = d[hit] @ v_axis
    cosang = np.clip(-dn, 0.05, 1.0)
    uu, vv = u[hit].astype(np.float64), v[hit].astype(np.float64)
    order = np.argsort(owner[hit], kind="stable")
    ks = owner[hit][order]
    bounds = np.flatnonzero(np.diff(ks)) + 1
    base = np.asarray(app.base_rgb, np.float32)
    for grp in np.split(order, bounds):
        k = int(owner[hit][grp[0]])
        op = openings[k]
        a0, b0, a1, b1 = op.bounds
        depth = app.reveal_m if op.kind == "window" else 0.5 * app.reveal_m
        s = depth / cosang[grp]
        up = uu[grp] + du[grp] * s
        vp = vv[grp] + dv[grp] * s
        in_hole = points_in_polygon(up, vp, op.polygon_uv) if depth > 0 else np.ones(len(grp), bool)
        col = np.empty((len(grp), 3), np.float32)
        # reveal: soffit darker, sill lighter, jambs between
        rv = ~in_hole
        if rv.any():
            f = np.where(vp[rv] > b1, 0.45, np.where(vp[rv] < b0, 0.85, 0.62)).astype(np.float32)
            col[rv] = base[None] * f[:, None] * light
        g = np.flatnonzero(in_hole)
        if len(g):
            inner = comp["inner"].get(k)
            in_glass = points_in_polygon(up[g], vp[g], inner) if inner is not None else np.zeros(len(g), bool)
            sx = (up[g] - a0) / max(a1 - a0, 1e-6)
            ty = (vp[g] - b0) / max(b1 - b0, 1e-6)
            mw = 0.6 * app.frame_m
            wdt, hgt = a1 - a0, b1 - b0
            frame = ~in_glass
            if op.kind == "window":
                m = app.mullion if (k % 7) else "none"
                if m in ("cross", "vertical") and wdt > 0.7:
                    frame |= np.abs(sx - 0.5) * wdt < mw / 2
                if m in ("cross", "transom") and hgt > 1.0:
                    frame |= np.abs(ty - 0.72) * hgt < mw / 2
                if m == "grid":
                    nx = max(1, int(round(wdt / 0.45)))
                    ny = max(1, int(round(hgt / 0.45)))
                    frame |= (np.abs(np.mod(sx * nx + 0.5, 1.0) - 0.5) * wdt / nx < mw / 3) & (sx > 0.02) & (sx < 0.98)
                    frame |= (np.abs(np.mod(ty * ny + 0.5, 1.0) - 0.5) * hgt / ny < mw / 3) & (ty > 0.02) & (ty < 0.98)
                fcol = np.asarray(app.frame_rgb, np.float32)[None] * light
                glass_idx = np.flatnonzero(~frame)
                c = np.broadcast_to(fcol, (len(g), 3)).copy()
                if len(glass_idx):
                    gg = grp[g[glass_idx]]
                    dd = d[hit][gg]
                    r = dd - 2.0 * (dd @ n)[:, None] * n[None]
                    refl = _reflection_rgb(r, sky, app.seed + k)
                    state = hash01(np.array([k]), np.array([scene.seed]), app.seed)[0]
                    inside_rgb = np.broadcast_to(np.asarray(app.interior_rgb, np.float32), (len(gg), 3)).copy()
                    inside_rgb *= (0.7 + 0.6 * value_noise(sx[glass_idx] * 3, ty[glass_idx] * 3, k))[:, None]
                    cur = np.asarray(app.curtain_rgb, np.float32)
                    sxg, tyg = sx[glass_idx], ty[glass_idx]
                    if state < app.curtain_prob:  # side curtains with folds
                        wc = 0.18 + 0.2 * hash01(np.array([k]), np.array([1]), app.seed)[0]
                        m2 = (sxg < wc) | (sxg > 1 - wc)
                        fold = (0.8 + 0.2 * np.sin(sxg * wdt * 40.0)).astype(np.float32)
                        inside_rgb[m2] = cur[None] * fold[m2, None]
                    elif state < app.curtain_prob + app.blind_prob:  # blinds down to a height
                        hb = 0.3 + 0.6 * hash01(np.array([k]), np.array([2]), app.seed)[0]
                        m2 = tyg > 1 - hb
                        slat = (0.85 + 0.15 * (np.mod(tyg * hgt, 0.05) > 0.025)).astype(np.float32)
                        inside_rgb[m2] = cur[None] * 0.9 * slat[m2, None]
                    elif state > 0.92:  # net curtain: bright, translucent
                        inside_rgb = inside_rgb * 0.3 + cur[None] * 0.6
                    elif state > 0.86 and sky["direct"] < 0.2:  # a lit room on a dull day
                        inside_rgb = inside_rgb * 0.5 + np.array([0.75, 0.62, 0.42], np.float32)[None] * 0.5
                    refl_k, tint = app.reflectivity, np.asarray(app.glass_rgb, np.float32)
                    g_hash = float(hash01(np.array([app.seed]), np.array([7]), 99)[0])
                    if app.material in ("panel", "cladding") and g_hash < 0.5:  # tinted, mirror-like glazing
                        tint = _TINTS[int(g_hash * 2 * len(_TINTS)) % len(_TINTS)]
                        refl_k = max(refl_k, 0.75)
                        refl = refl * tint[None] * 1.3
                    R = np.float32(refl_k) * (0.35 + 0.65 * (1 - cosang[gg]) ** 3)[:, None].astype(np.float32)
                    c[glass_idx] = (inside_rgb * tint[None] * 1.6 * light) * (1 - R) + refl * R
                    if unlit is not None:  # glass shows the interior and the sky: sun shadows do not darken it
                        unlit[hit[grp[g[glass_idx]]]] = True
                col[g] = c
            else:  # door
                dcol = np.asarray(app.door_rgb, np.float32)
                c = np.broadcast_to(dcol[None] * light, (len(g), 3)).copy()
                if app.door_style == "panel":
                    groove = ((np.abs(sx - 0.15) * wdt < 0.02) | (np.abs(sx - 0.85) * wdt < 0.02)
                              | (np.abs(ty - 0.1) * hgt < 0.02) | (np.abs(ty - 0.48) * hgt < 0.02)
                              | (np.abs(ty - 0.55) * hgt < 0.02) | (np.abs(ty - 0.9) * hgt < 0.02))
                    groove &= (sx > 0.13) & (sx < 0.87) & (ty > 0.08) & (ty < 0.92)
                    c[groove] *= 0.55
                elif app.door_style == "glass":
                    gl = (ty > 0.55) & (ty < 0.92) & (sx > 0.15) & (sx < 0.85)
                    c[gl] = np.asarray(app.glass_rgb, np.float32)[None] * 0.35
                else:
                    c *= (0.9 + 0.1 * (np.mod(sx * wdt, 0.12) > 0.01))[:, None].astype(np.float32)
                handle = (np.abs(sx - 0.85) * wdt < 0.03) & (np.abs(ty - 0.42) * hgt < 0.03)
                c[handle] = np.float32(0.8)
                c[frame] = np.asarray(app.frame_rgb, np.float32)[None] * light * 0.9
                col[g] = c
        rgb[hit[grp]] = col


def _ground_rgb(scene: Scene, x, y, d, sky, seed, t=None, width: int = 4096) -> np.ndarray:
    """Pavement tiles, asphalt with lane marks and curbs, or canal water, at ground (x, y)."""
    st = scene.street
    tile = 0.3
    footprint = None if t is None else t * np.float32(2 * np.pi / width) / np.maximum(np.abs(d[:, 2]), np.float32(0.05))
    h, jw = _tiles(x, y, tile, seed, footprint)
    g = (np.float32(0.52) + np.float32(0.12) * (h - np.float32(0.5))) * (1 - jw) + np.float32(0.38) * jw
    out = np.stack([g, g * np.float32(0.98), g * np.float32(0.95)], axis=-1)
    if st is None:
        return out
    ox, oy = st.origin_xy
    dx, dy = st.direction_xy
    lat = (x - np.float32(ox)) * np.float32(-dy) + (y - np.float32(oy)) * np.float32(dx)
    along = (x - np.float32(ox)) * np.float32(dx) + (y - np.float32(oy)) * np.float32(dy)
    alat = np.abs(lat)
    road = np.flatnonzero(alat < st.road_half_width_m)
    if st.water:
        if len(road):
            r = d[road].copy()
            r[:, 2] = -r[:, 2]
            ripple = value_noise(along[road] * 2.0, lat[road] * 6.0, seed + 5)[:, None]
            w = np.array([0.08, 0.13, 0.13], np.float32)[None] * (0.8 + 0.4 * ripple) + 0.35 * _sky_rgb(r, sky) * (0.7 + 0.3 * ripple)
            out[road] = w
    else:
        if len(road):
            a = np.float32(0.22) + np.float32(0.06) * value_noise(x[road] * 2.0, y[road] * 2.0, seed + 3)
            mark = (alat[road] < 0.07) & (np.mod(along[road], 6.0) < 3.0)
            a = np.where(mark, np.float32(0.85), a)
            out[road] = np.stack([a, a, a * np.float32(1.03)], axis=-1)
    edge = np.abs(alat - st.road_half_width_m) < (0.25 if st.water else 0.12)
    out[edge] = np.float32(0.6)
    return out


def _tiles(x, y, size, seed, footprint=None):
    """Pavement tiles: a value per tile and the joint coverage (box-filtered when far)."""
    row = np.floor(y / size)
    col = np.floor(x / size)
    if footprint is None:
        fx = x - col * size
        fy = y - row * size
        cov = ((fx < 0.01) | (fy < 0.01)).astype(np.float32)
    else:
        cx = _box_joint(x, size, 0.01, footprint)
        cy = _box_joint(y, size, 0.01, footprint)
        cov = cx + cy - cx * cy
    return cell_value(col, row, seed), cov


# ---------------------------------------------------------------------------------------
# occluders
# ---------------------------------------------------------------------------------------
def _occluder_hits(o, c, D):
    """Ray hits of one occluder: (t, normal) with t = inf where missed; D is (N, 3)."""
    if o.shape == "sphere":
        oc = c - o.center
        b = D @ oc
        cc = oc @ oc - o.radius**2
        disc = b * b - cc
        ok = disc >= 0
        t = np.where(ok, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
        t = np.where(t > 1e-6, t, np.inf)
        p = c + np.where(np.isfinite(t), t, 0.0)[:, None] * D
        nrm = (p - o.center) / o.radius
        if o.sparsity > 0:
            q = p
            f = np.float32(5.0)
            leaf = (value_noise(q[:, 0] * f, q[:, 1] * f, 977) + value_noise(q[:, 1] * f, q[:, 2] * f, 978)
                    + value_noise(q[:, 2] * f, q[:, 0] * f, 979)) / 3.0
            leaf = (leaf - 0.5) * 2.2 + 0.5  # the average of three is narrow: stretch it
            t = np.where(leaf < o.sparsity, np.inf, t)
        return t, nrm
    if o.shape == "cylinder":
        ox, oy = c[0] - o.center[0], c[1] - o.center[1]
        a = D[:, 0] ** 2 + D[:, 1] ** 2
        b = 2 * (ox * D[:, 0] + oy * D[:, 1])
        cc = ox * ox + oy * oy - o.radius**2
        disc = b * b - 4 * a * cc
        ok = (disc >= 0) & (a > 1e-12)
        t = np.where(ok, (-b - np.sqrt(np.maximum(disc, 0))) / np.maximum(2 * a, 1e-12), np.inf)
        z = c[2] + np.where(np.isfinite(t), t, 0.0) * D[:, 2]
        z = np.where(np.isfinite(t), z, -np.inf)
        t = np.where((t > 1e-6) & (z >= o.center[2]) & (z <= o.center[2] + o.height), t, np.inf)
        p = c + np.where(np.isfinite(t), t, 0)[:, None] * D
        nrm = np.stack([p[:, 0] - o.center[0], p[:, 1] - o.center[1], np.zeros(len(t))], -1) / max(o.radius, 1e-9)
        return t, nrm
    # box
    yaw = np.radians(o.yaw_deg)
    cy, sy = np.cos(yaw), np.sin(yaw)
    Rb = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1.0]])  # box → local
    oc = (c - o.center) @ Rb
    Db = D @ Rb
    hs = np.asarray(o.half_size)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / Db
        t1 = (-hs - oc) * inv
        t2 = (hs - oc) * inv
    tmin_ax = np.minimum(t1, t2)
    tmax = np.nanmin(np.maximum(t1, t2), axis=1)
    axis = np.nanargmax(tmin_ax, axis=1)
    tmin = np.nanmax(tmin_ax, axis=1)
    t = np.where((tmax >= tmin) & (tmin > 1e-6), tmin, np.inf)
    if o.sparsity > 0:  # a railing: vertical bars every 12 cm under a hand rail
        pb = oc + np.where(np.isfinite(t), t, 0.0)[:, None] * Db
        bar = np.mod(pb[:, 0] + hs[0], 0.12) < 0.12 * (1.0 - o.sparsity)
        rail = (pb[:, 2] > hs[2] - 0.06) | (pb[:, 2] < -hs[2] + 0.05)
        t = np.where(bar | rail, t, np.inf)
    nb = np.zeros_like(Db)
    nb[np.arange(len(t)), axis] = -np.sign(Db[np.arange(len(t)), axis])
    return t, nb @ Rb.T


class _ShadowMap:
    """Sun shadows: an orthographic depth map seen from the sun, with 2×2 filtered lookups.

    Sun-view coordinates ``x = p·e1``, ``y = p·e2`` and depth ``d = p·s`` (larger = nearer
    the sun); every planar surface and occluder of the scene is rasterised keeping the
    largest depth. A point is lit where nothing lies nearer the sun at its cell (beyond a
    slope-scaled bias).
    """

    def __init__(self, scene: Scene, planes, sun: np.ndarray, cell_m: float = 0.05, max_px: int = 6000):
        s = np.asarray(sun, dtype=np.float64)
        s = s / np.linalg.norm(s)
        e1 = np.cross([0.0, 0.0, 1.0], s)
        e1 = e1 / np.linalg.norm(e1) if np.linalg.norm(e1) > 1e-9 else np.array([1.0, 0.0, 0.0])
        e2 = np.cross(s, e1)
        self.s, self.e1, self.e2 = s, e1, e2
        pts = [pl.corners3d for pl in planes] + [np.array(o.bounds()) for o in scene.occluders]
        if not pts:
            self.smap = None
            return
        P = np.vstack(pts)
        x, y = P @ e1, P @ e2
        self.x0, self.y0 = float(x.min() - 1.0), float(y.min() - 1.0)
        ext = max(float(x.max() + 1.0 - self.x0), float(y.max() + 1.0 - self.y0))
        self.cell = max(cell_m, ext / max_px)
        w = int(np.ceil((x.max() + 1.0 - self.x0) / self.cell)) + 1
        h = int(np.ceil((y.max() + 1.0 - self.y0) / self.cell)) + 1
        smap = np.full((h, w), -np.inf, np.float32)
        shift = 4

        def fill(poly_xy, depth_fn):
            px = (poly_xy[:, 0] - self.x0) / self.cell - 0.5
            py = (poly_xy[:, 1] - self.y0) / self.cell - 0.5
            c0, c1 = max(int(np.floor(px.min())), 0), min(int(np.ceil(px.max())) + 1, w)
            r0, r1 = max(int(np.floor(py.min())), 0), min(int(np.ceil(py.max())) + 1, h)
            if c1 <= c0 or r1 <= r0:
                return
            m = np.zeros((r1 - r0, c1 - c0), np.uint8)
            q = np.round(np.stack([px - c0, py - r0], -1) * (1 << shift)).astype(np.int32)
            cv2.fillPoly(m, [q], 1, lineType=cv2.LINE_8, shift=shift)
            rr, cc = np.nonzero(m)
            if len(rr) == 0:
                return
            xs = self.x0 + (cc + c0 + 0.5) * self.cell
            ys = self.y0 + (rr + r0 + 0.5) * self.cell
            d = depth_fn(xs, ys)
            sub = smap[r0:r1, c0:c1]
            sub[rr, cc] = np.maximum(sub[rr, cc], d.astype(np.float32))

        for pl in planes:
            ns = float(pl.n @ s)
            if abs(ns) < 0.02:
                continue
            k = float(pl.n @ pl.o)
            a1, a2 = float(pl.n @ e1), float(pl.n @ e2)
            cxy = np.stack([pl.corners3d @ e1, pl.corners3d @ e2], -1)
            fill(cxy, lambda xs, ys, k=k, a1=a1, a2=a2, ns=ns: (k - xs * a1 - ys * a2) / ns)
        for o in scene.occluders:
            c = o.center
            if o.shape == "sphere":
                cx, cy, cd, r = float(c @ e1), float(c @ e2), float(c @ s), o.radius
                ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
                ring = np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang)], -1)
                fill(ring, lambda xs, ys, cx=cx, cy=cy, cd=cd, r=r:
                     cd + np.sqrt(np.maximum(r * r - (xs - cx) ** 2 - (ys - cy) ** 2, 0.0)))
            elif o.shape == "cylinder":
                b, t = c, c + [0.0, 0.0, o.height]
                bxy, txy = np.array([b @ e1, b @ e2]), np.array([t @ e1, t @ e2])
                ax = txy - bxy
                L = float(np.linalg.norm(ax))
                perp = np.array([-ax[1], ax[0]]) / L if L > 1e-9 else np.array([1.0, 0.0])
                r = o.radius
                ring = np.array([bxy + r * perp, txy + r * perp, txy - r * perp, bxy - r * perp])
                db, dt = float(b @ s), float(t @ s)

                def dfn(xs, ys, bxy=bxy, ax=ax, L=L, db=db, dt=dt, r=r):
                    tt = np.clip(((xs - bxy[0]) * ax[0] + (ys - bxy[1]) * ax[1]) / max(L * L, 1e-12), 0, 1)
                    return db + tt * (dt - db) + r

                fill(ring, dfn)
            else:
                lo, hi = o.bounds()
                yaw = np.radians(o.yaw_deg)
                Rb = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
                hs = np.asarray(o.half_size)
                corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * hs @ Rb.T + c
                cxy = np.stack([corners @ e1, corners @ e2], -1).astype(np.float32)
                hull = cv2.convexHull(cxy).reshape(-1, 2).astype(np.float64)
                dmax = float((corners @ s).max())
                fill(hull, lambda xs, ys, dmax=dmax: np.full(len(xs), dmax))
        self.smap = smap

    def lit(self, pts: np.ndarray, bias) -> np.ndarray:
        """Lit fraction in [0, 1] of each point ``(N, 3)`` (2×2 percentage-closer filter)."""
        if self.smap is None:
            return np.ones(len(pts), np.float32)
        P = np.asarray(pts, np.float32)
        e1, e2, sv = (np.asarray(a, np.float32) for a in (self.e1, self.e2, self.s))
        inv = np.float32(1.0 / self.cell)
        x = (P[:, 0] * e1[0] + P[:, 1] * e1[1] + P[:, 2] * e1[2] - np.float32(self.x0)) * inv - np.float32(0.5)
        y = (P[:, 0] * e2[0] + P[:, 1] * e2[1] + P[:, 2] * e2[2] - np.float32(self.y0)) * inv - np.float32(0.5)
        d = P[:, 0] * sv[0] + P[:, 1] * sv[1] + P[:, 2] * sv[2] + np.float32(bias)
        h, w = self.smap.shape
        xf = np.floor(x)
        yf = np.floor(y)
        fx = x - xf
        fy = y - yf
        xi0 = np.clip(xf.astype(np.int32), 0, w - 1)
        xi1 = np.minimum(xi0 + 1, w - 1)
        yi0 = np.clip(yf.astype(np.int32), 0, h - 1) * w
        yi1 = np.minimum(yi0 + w, (h - 1) * w)
        flat = self.smap.ravel()
        top = (np.take(flat, yi0 + xi0) <= d) * (1 - fx) + (np.take(flat, yi0 + xi1) <= d) * fx
        bot = (np.take(flat, yi1 + xi0) <= d) * (1 - fx) + (np.take(flat, yi1 + xi1) <= d) * fx
        return (top * (1 - fy) + bot * fy).astype(np.float32)

    def bias_for(self, normal) -> float:
        c = abs(float(np.asarray(normal) @ self.s))
        return 0.03 + 1.5 * self.cell * np.sqrt(max(1 - c * c, 0.0)) / max(c, 0.05)


# ---------------------------------------------------------------------------------------
# the renderer
# ---------------------------------------------------------------------------------------
def _sky_params(rng) -> dict:
    kind = rng.choice(["clear", "hazy", "overcast"], p=[0.45, 0.3, 0.25])
    if kind == "clear":
        horizon, zenith, clouds = [0.78, 0.85, 0.92], [0.3, 0.5, 0.85], rng.uniform(0.0, 0.4)
    elif kind == "hazy":
        horizon, zenith, clouds = [0.85, 0.86, 0.86], [0.55, 0.65, 0.8], rng.uniform(0.2, 0.6)
    else:
        horizon, zenith, clouds = [0.75, 0.76, 0.78], [0.62, 0.64, 0.67], rng.uniform(0.0, 0.3)
    sun_az, sun_el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(15), np.radians(60))
    sun = np.array([np.cos(sun_el) * np.sin(sun_az), np.cos(sun_el) * np.cos(sun_az), np.sin(sun_el)])
    return {
        "horizon": np.asarray(horizon, np.float32) * rng.uniform(0.95, 1.05, 3).astype(np.float32),
        "zenith": np.asarray(zenith, np.float32) * rng.uniform(0.93, 1.07, 3).astype(np.float32),
        "clouds": float(clouds),
        "cloud_rgb": np.float32(rng.uniform(0.8, 0.97)) * np.ones(3, np.float32),
        "sun": sun,
        "sun_strength": np.float32(1.0 if kind == "clear" else 0.3),
        "direct": float(rng.uniform(0.6, 0.9) if kind == "clear" else rng.uniform(0.25, 0.4) if kind == "hazy"
                        else rng.uniform(0.02, 0.1)),
        "ambient": float(rng.uniform(0.45, 0.6) if kind == "clear" else rng.uniform(0.6, 0.7) if kind == "hazy"
                         else rng.uniform(0.75, 0.85)),
        "seed": int(rng.integers(1 << 30)),
    }


def _threads(threads) -> int:
    if threads is None:
        return max(1, min(2, os.cpu_count() or 1))
    return max(1, int(threads))


def _row_bands(plane_boxes, H: int, W: int, R, n: int) -> list[tuple[int, int]]:
    """Split the rows into ``n`` bands of about equal work (plane boxes and ground rows)."""
    if n <= 1 or H < 16:
        return [(0, H)]
    cost = np.full(H, 0.05 * W)
    for _, _, (r0, r1, intervals) in plane_boxes:
        cost[r0:r1 + 1] += sum(c1 - c0 + 1 for c0, c1 in intervals)
    el = (0.5 - np.arange(H) / H) * np.pi
    cost[el < np.radians(2.0) - np.arcsin(min(1.0, float(np.hypot(R[2, 0], R[2, 1]))))] += 0.6 * W  # ground rows
    cum = np.cumsum(cost)
    cuts = [0] + [int(np.searchsorted(cum, cum[-1] * k / n)) for k in range(1, n)] + [H]
    cuts = sorted(set(min(max(x, 0), H) for x in cuts))
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


def _render_rows(ctx: dict, lo: int, hi: int) -> None:
    """Geometry and shading of rows ``lo ≤ row < hi`` (bands write disjoint rows)."""
    scene, comp, planes, rays, c = ctx["scene"], ctx["comp"], ctx["planes"], ctx["rays"], ctx["c"]
    W, sky, sun, shadows = ctx["W"], ctx["sky"], ctx["sun"], ctx["shadows"]
    depth, ids, U, V = ctx["depth"], ctx["ids"], ctx["U"], ctx["V"]
    rgb, inst, classes = ctx["rgb"], ctx["inst"], ctx["classes"]
    boxes = {}
    for pi, num, (r0, r1, intervals) in ctx["plane_boxes"]:
        r0, r1 = max(r0, lo), min(r1, hi - 1)
        if r1 < r0:
            continue
        pl = planes[pi]
        ca = float((c - pl.o) @ pl.a + pl.a_off)
        cb = float((c - pl.o) @ pl.b)
        kept = []
        for c0, c1 in intervals:
            nd = rays.dot(pl.n, r0, r1, c0, c1)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.float32(num) / nd
            pa = np.float32(ca) + t * rays.dot(pl.a, r0, r1, c0, c1)
            pb = np.float32(cb) + t * rays.dot(pl.b, r0, r1, c0, c1)
            if pl.rect is not None:
                a0, b0, a1, b1 = pl.rect
                m = (pa >= a0) & (pa <= a1) & (pb >= b0) & (pb <= b1)
            else:
                m = points_in_polygon(pa, pb, pl.poly)
            dsub = depth[r0:r1 + 1, c0:c1 + 1]
            m &= (t > 1e-4) & (t < dsub)
            if not m.any():
                continue
            np.copyto(dsub, t, where=m)
            np.copyto(ids[r0:r1 + 1, c0:c1 + 1], np.int32(pi), where=m)
            np.copyto(U[r0:r1 + 1, c0:c1 + 1], pa, where=m)
            np.copyto(V[r0:r1 + 1, c0:c1 + 1], pb, where=m)
            kept.append((c0, c1))
        boxes[pi] = (r0, r1, kept)

    # ground plane (deferred)
    dz = rays.dot(np.array([0.0, 0.0, 1.0]), lo, hi - 1, 0, W - 1)
    gz = np.float32(scene.ground_z - c[2])
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = gz / dz
    dsub = depth[lo:hi]
    mg = (dz < -1e-7) & (tg > 0) & (tg < dsub)
    np.copyto(dsub, tg, where=mg)
    np.copyto(ids[lo:hi], np.int32(_ID_GROUND), where=mg)
    del dz, tg, mg

    # occluders: forward shaded
    for oi, (r0, r1, intervals) in ctx["occ_boxes"]:
        r0, r1 = max(r0, lo), min(r1, hi - 1)
        if r1 < r0:
            continue
        o = scene.occluders[oi]
        lo_b, hi_b = o.bounds()
        oc = c - 0.5 * (lo_b + hi_b)
        cc0 = np.float32(oc @ oc - 0.25 * float((hi_b - lo_b) @ (hi_b - lo_b)))
        for c0, c1 in intervals:
            # bounding-sphere pre-test, separable; exact test only on its pixels
            bb = rays.dot(oc, r0, r1, c0, c1)
            disc = bb * bb - cc0
            cand = (disc >= 0) & (-bb - np.sqrt(np.maximum(disc, 0)) < depth[r0:r1 + 1, c0:c1 + 1])
            rr, cc = np.nonzero(cand)
            if len(rr) == 0:
                continue
            rr += r0
            cc += c0
            D = rays.dirs_at(rr, cc).astype(np.float64)
            t, nrm = _occluder_hits(o, c, D)
            m = np.isfinite(t) & (t < depth[rr, cc])
            if not m.any():
                continue
            rr, cc, t, nrm = rr[m], cc[m], t[m], nrm[m]
            depth[rr, cc] = t
            ids[rr, cc] = len(planes) + 1  # occluder: no opening
            lam = np.clip(nrm @ sun, 0, 1) * sky["direct"] + sky["ambient"]
            p = c + t[:, None] * D[m]
            tex = 0.85 + 0.3 * value_noise(p[:, 0] * 5 + p[:, 2] * 3, p[:, 1] * 5 - p[:, 2] * 2, 31)
            col = np.asarray(o.rgb, np.float32)[None] * (lam * tex)[:, None].astype(np.float32)
            if o.kind == "car":  # glossy paint mirrors the sky a little
                r = D[m] - 2 * (np.sum(D[m] * nrm, axis=1))[:, None] * nrm
                col = 0.75 * col + 0.25 * _sky_rgb(r, sky)
            rgb[rr, cc] = col

    flat_rgb = rgb.reshape(-1, 3)
    flat_inst = inst.reshape(-1)
    flat_cls = classes.reshape(-1)
    # façades and roofs: deferred shading in each plane's pixel box
    for pi, (r0, r1, kept) in boxes.items():
        pl = planes[pi]
        for c0, c1 in kept:
            sub = ids[r0:r1 + 1, c0:c1 + 1] == pi
            rr, cc = np.nonzero(sub)
            if len(rr) == 0:
                continue
            rr += r0
            cc += c0
            flat = rr * W + cc
            u = U[rr, cc]
            v = V[rr, cc]
            d = rays.dirs_at(rr, cc)
            ambient = sky["ambient"] + 0.05 * float(hash01(np.array([pi]), np.array([0]), scene.seed)[0])
            direct = sky["direct"] * max(0.0, float(pl.n @ sun))
            light = np.float32(ambient + direct)
            sf = None  # per-pixel sun-shadow factor in [ambient/light, 1]
            if shadows is not None and direct > 1e-3:
                hits = c.astype(np.float32) + depth[rr, cc][:, None] * d
                lit = shadows.lit(hits, shadows.bias_for(pl.n))
                sf = (np.float32(ambient / (ambient + direct)) + np.float32(direct / (ambient + direct)) * lit)[:, None]
            if pl.kind == "roof":
                roof = scene.roofs[pl.index]
                col = roof_rgb(roof.rgb, u, v, roof.seed, roof.tiled) * light
                flat_rgb[flat] = col * sf if sf is not None else col
                continue
            f = scene.facades[pl.index]
            app = scene.appearances.get(f.facade_id, FacadeAppearance())
            cos_inc = np.abs(d @ pl.n.astype(np.float32))
            footprint = depth[rr, cc] * np.float32(2 * np.pi / W) / np.maximum(cos_inc, 0.2)
            col = wall_rgb(app, u, v, footprint)
            dec = comp["decor"].get(pl.index)
            if dec is not None:
                dm, dcol, dsty = dec
                u0g, v0g = comp["grids"][pl.index][:2]
                gi = np.clip(((v - v0g) / _CELL_M + 2).astype(np.int64), 0, dm.shape[0] - 1)
                gj = np.clip(((u - u0g) / _CELL_M + 2).astype(np.int64), 0, dm.shape[1] - 1)
                di = dm[gi, gj]
                md = np.flatnonzero(di >= 0)
                if len(md):
                    dd = di[md]
                    cd = dcol[dd] * (0.92 + 0.16 * value_noise(u[md] * 8.0, v[md] * 8.0, app.seed + 3))[:, None]
                    letters = dsty[dd] == 1
                    if letters.any():
                        lu, lv = u[md][letters], v[md][letters]
                        blk = cell_value(np.floor(lu / 0.11), np.floor(lv / 0.16), app.seed + 5) > 0.45
                        gap = (np.mod(lu, 0.11) < 0.025) | (np.mod(lv, 0.16) < 0.03)
                        ink = blk & ~gap
                        cl = cd[letters]
                        cl[ink] = 1.0 - cl[ink]
                        cd[letters] = cl
                    col[md] = cd
            if app.material == "image" and app.image is not None:
                img, inside = app.image.sample(u, v)
                col[inside] = img[inside]
            col *= light
            c_rgb = col
            c_inst = np.zeros(len(u), np.int32)
            c_cls = np.zeros(len(u), np.uint8)
            unlit = np.zeros(len(u), bool) if sf is not None else None
            _shade_openings(scene, comp, pl.index, app, u, v, d, pl.n, pl.a, pl.b, c_rgb, c_inst, c_cls, light, sky, unlit)
            if sf is not None:
                c_rgb = np.where(unlit[:, None], c_rgb, c_rgb * sf)
            flat_rgb[flat] = c_rgb
            flat_inst[flat] = c_inst
            flat_cls[flat] = c_cls

    # ground
    gr, gc = np.nonzero(ids[lo:hi] == _ID_GROUND)
    gr += lo
    if len(gr):
        D = rays.dirs_at(gr, gc)
        t = depth[gr, gc]
        x = np.float32(c[0]) + t * D[:, 0]
        y = np.float32(c[1]) + t * D[:, 1]
        col = _ground_rgb(scene, x, y, D, sky, scene.seed + 1, t, W)
        amb, dirl = sky["ambient"] + 0.05, sky["direct"] * max(0.0, float(sun[2]))
        if shadows is not None and dirl > 1e-3:
            z = np.full(len(x), scene.ground_z, np.float32)
            lit = shadows.lit(np.stack([x, y, z], -1), shadows.bias_for([0.0, 0.0, 1.0]))
            col *= (np.float32(amb) + np.float32(dirl) * lit)[:, None]
        else:
            col *= np.float32(amb + dirl)
        flat_rgb[gr * W + gc] = col


def render_panorama(
    scene: Scene,
    position_local,
    heading_deg: float = 0.0,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    width: int = 4096,
    *,
    seed: int,
    car_mask: bool = False,
    jpeg_quality: int | None = None,
    exposure: float = 1.0,
    noise: float = 0.0,
    image_id: str = "pano",
    shadows: bool = True,
    threads: int | None = None,
) -> RenderedPanorama:
    """Render one equirectangular panorama of ``scene`` and its per-pixel truth.

    Parameters
    ----------
    scene : Scene
    position_local : (3,) array_like
        Camera centre, local frame (metres).
    heading_deg, pitch_deg, roll_deg : float
        Pose as in :func:`facadex.geometry.rotation.R_local_from_cam` (heading relative to
        grid north).
    width : int
        Image width (even); the height is ``width // 2``.
    seed : int
        Sky, sun and sensor noise (the scene's own look is fixed by the scene).
    car_mask : bool
        Black out the bottom of the panorama like a recording car's mask (truth 0 there).
    jpeg_quality : int, optional
        Pass the image through JPEG at this quality (1–100).
    exposure : float
        Gain on the linear colours (1 = as designed; e.g. 0.6–1.6 for exposure changes).
    noise : float
        Standard deviation of Gaussian sensor noise, in 8-bit levels.
    image_id : str
    shadows : bool
        Cast sun shadows (buildings, roofs, occluders) on façades, roofs and the ground
        (only under a clear enough sky; they never change the truth layers).
    threads : int, optional
        Row bands rendered in parallel threads (default: up to 2, the cores here); the
        image does not depend on it.

    Returns
    -------
    RenderedPanorama
    """
    shadows_on = bool(shadows)
    if width <= 0 or width % 2:
        raise InputError(f"width must be a positive even number; got {width}")
    if jpeg_quality is not None and not 1 <= int(jpeg_quality) <= 100:
        raise InputError(f"jpeg_quality must be in 1..100; got {jpeg_quality}")
    rng = np.random.default_rng(seed)
    sky = _sky_params(rng)
    c = np.asarray(position_local, dtype=np.float64).reshape(3)
    R = R_local_from_cam(heading_deg, pitch_deg, roll_deg)
    cam = SphericalCamera(c, R, width)
    W, H = width, width // 2
    rays = _Rays(R, W)
    comp = _compile(scene)
    planes = comp["planes"]

    sun = sky["sun"]
    depth = np.full((H, W), np.inf, np.float32)
    ids = np.full((H, W), _ID_SKY, np.int32)
    U = np.zeros((H, W), np.float32)
    V = np.zeros((H, W), np.float32)
    rgb = np.zeros((H, W, 3), np.float32)
    inst = np.zeros((H, W), np.int32)
    classes = np.zeros((H, W), np.uint8)

    # pixel boxes of every plane and occluder (the whole image), then bands of rows
    plane_boxes = []
    up_dir, down_dir = R[:, 2], -R[:, 2]
    for pi, pl in enumerate(planes):
        num = float(pl.n @ (pl.o - c))
        if abs(num) < 1e-6:
            continue  # camera in the plane: sees it edge-on
        poles = []
        for pdir in (up_dir, down_dir):
            den = float(pl.n @ pdir)
            hitp = False
            if abs(den) > 1e-12 and num / den > 0:
                q = c + num / den * pdir
                qa = (q - pl.o) @ pl.a + pl.a_off
                qb = (q - pl.o) @ pl.b
                hitp = bool(points_in_polygon(np.array([qa]), np.array([qb]), pl.poly)[0])
            poles.append(hitp)
        box = _pixel_box(cam, pl.corners3d, True, W, H, poles[0], poles[1])
        if box is not None:
            plane_boxes.append((pi, num, box))
    occ_boxes = []
    for oi, o in enumerate(scene.occluders):
        lo, hi = o.bounds()
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        over = lo[0] - 1 <= c[0] <= hi[0] + 1 and lo[1] - 1 <= c[1] <= hi[1] + 1
        edges = np.vstack([corners[i] + np.linspace(0, 1, 24)[:, None] * (corners[j] - corners[i])
                           for i in range(8) for j in range(i + 1, 8)])
        box = _pixel_box(cam, edges, False, W, H, over and hi[2] > c[2], over and lo[2] < c[2])
        if box is not None:
            occ_boxes.append((oi, box))
    shadows = _ShadowMap(scene, planes, sun) if (shadows_on and sky["direct"] > 0.15) else None
    ctx = dict(scene=scene, comp=comp, planes=planes, rays=rays, c=c, W=W, H=H, sky=sky, sun=sun, shadows=shadows,
               depth=depth, ids=ids, U=U, V=V, rgb=rgb, inst=inst, classes=classes,
               plane_boxes=plane_boxes, occ_boxes=occ_boxes, R=R)
    bands = _row_bands(plane_boxes, H, W, R, _threads(threads))
    if len(bands) == 1:
        _render_rows(ctx, *bands[0])
    else:
        with ThreadPoolExecutor(max_workers=len(bands)) as pool:
            for f in [pool.submit(_render_rows, ctx, lo, hi) for lo, hi in bands]:
                f.result()

    # sky: smooth, so shaded at a quarter of the resolution and interpolated
    sky_mask = ids == _ID_SKY
    if sky_mask.any():
        step = 4 if W >= 256 else 1
        rs = np.arange(0, H, step)
        cs = np.arange(0, W, step)
        rr, cc = np.meshgrid(rs, cs, indexing="ij")
        small = _sky_rgb(rays.dirs_at(rr.ravel(), cc.ravel()), sky).reshape(len(rs), len(cs), 3)
        full = cv2.resize(small, (len(cs) * step, len(rs) * step), interpolation=cv2.INTER_LINEAR)[:H, :W]
        np.copyto(rgb, full, where=sky_mask[:, :, None])

    # camera: exposure, noise, mask, JPEG
    img = rgb
    np.multiply(img, np.float32(exposure * 255.0), out=img)
    if noise > 0:
        nz = rng.standard_normal(size=img.shape, dtype=np.float32)
        np.multiply(nz, np.float32(noise), out=nz)
        np.add(img, nz, out=img)
        del nz
    np.add(img, np.float32(0.5), out=img)
    np.clip(img, 0, 255, out=img)
    out = img.astype(np.uint8)
    del img, rgb
    if car_mask:
        az = (np.arange(W) / W - 0.5) * 2 * np.pi
        el_lim = np.radians(-62.0 + 10.0 * np.abs(np.cos(az)))  # longer car to the front and back
        rows = np.arange(H)[:, None]
        lim_row = (0.5 - el_lim / np.pi) * H
        m = rows >= lim_row[None, :]
        out[m] = 0
        inst[m] = 0
        classes[m] = 0
    if jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:  # pragma: no cover
            raise InputError("JPEG encoding failed")
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1].copy()
    return RenderedPanorama(out, inst, classes, depth, c, float(heading_deg), float(pitch_deg), float(roll_deg), image_id)


def render_scene(scene: Scene, width: int = 2048, *, seed: int = 0, **kwargs) -> Iterator[RenderedPanorama]:
    """Render every camera spot of a scene in turn (ids ``"<kind><seed>_<label>"``, spot ``i``
    with ``seed + i``); one panorama is held at a time. ``kwargs`` go to
    :func:`render_panorama`."""
    for i, spot in enumerate(scene.cameras):
        yield render_panorama(scene, spot.position, spot.heading_deg, 0.0, 0.0, width, seed=seed + i,
                              image_id=f"{scene.kind}{scene.seed}_{spot.label or i}", **kwargs)


def save_render_truth(render: RenderedPanorama, path) -> Path:
    """Write a render's truth layers and pose to ``.npz`` (atomic, compressed).

    Keys: ``instance_ids``, ``classes``, ``depth``, ``position``, ``pose_deg`` (heading,
    pitch, roll), ``image_id``.
    """
    buf = io.BytesIO()
    np.savez_compressed(buf, instance_ids=render.instance_ids, classes=render.classes, depth=render.depth,
                        position=render.position, pose_deg=np.array([render.heading_deg, render.pitch_deg, render.roll_deg]),
                        image_id=np.array(render.image_id))
    return atomic_write_bytes(path, buf.getvalue())


def load_render_truth(path, rgb=None) -> RenderedPanorama:
    """Read :func:`save_render_truth` output (``rgb`` may be given, else zeros)."""
    try:
        with np.load(Path(path)) as z:
            ids, cls, depth = z["instance_ids"], z["classes"], z["depth"]
            pos, pose, image_id = z["position"], z["pose_deg"], str(z["image_id"])
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"cannot read render truth {path}: {exc}") from exc
    if rgb is None:
        rgb = np.zeros((*ids.shape, 3), np.uint8)
    return RenderedPanorama(np.asarray(rgb), ids, cls, depth, pos, float(pose[0]), float(pose[1]), float(pose[2]), image_id)


# ---------------------------------------------------------------------------------------
# metadata table
# ---------------------------------------------------------------------------------------
METADATA_COLUMNS = ("image_id", "image_path", "lat", "lon", "heading_deg", "pitch_deg", "roll_deg",
                    "captured_at", "camera_z_m", "source")


def save_panorama(render: RenderedPanorama, path, quality: int = 95) -> Path:
    """Write the RGB image (JPEG for .jpg/.jpeg, else PNG), atomically."""
    path = Path(path)
    ext = ".jpg" if path.suffix.lower() in (".jpg", ".jpeg") else ".png"
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if ext == ".jpg" else []
    ok, buf = cv2.imencode(ext, render.rgb[:, :, ::-1], params)
    if not ok:  # pragma: no cover
        raise InputError(f"cannot encode {path}")
    return atomic_write_bytes(path, buf.tobytes())


def make_metadata_table(
    scene: Scene,
    renders: Sequence[RenderedPanorama],
    path,
    *,
    gps_sigma_m: float = 0.0,
    heading_sigma_deg: float = 0.0,
    pitch_sigma_deg: float = 0.0,
    roll_sigma_deg: float = 0.0,
    height_sigma_m: float = 0.0,
    seed: int = 0,
    write_images: bool = True,
    image_suffix: str = ".jpg",
    start_time: str = "2024-06-01T10:00:00+00:00",
    source: str = "facadex-synthetic",
    elevation: str = "camera_z_m",
) -> Path:
    """Write the canonical panorama table (CSV) for rendered panoramas, with injected errors.

    Positions go from the local frame to the model CRS (``+ model.origin``) and to WGS84
    through the CRS's horizontal part with pyproj (``always_xy=True``); headings become
    compass bearings: ``heading_true = heading_grid - grid_bearing_of_true_north``. Errors
    are drawn from ``np.random.default_rng(seed)``: GPS (σ per horizontal axis, metres),
    heading/pitch/roll (σ, degrees), camera height (σ, metres, on ``camera_z_m``).

    ``elevation`` picks the height column: ``"camera_z_m"`` (camera elevation in the
    model's vertical datum, the default), ``"camera_height_m"`` (above the scene's flat
    ground) or ``"none"`` (no height: the reader must fall back to ground + a default).

    With ``write_images`` each render is saved beside the table as
    ``<image_id><image_suffix>`` and ``image_path`` is that file name (relative to the
    table's folder). ``captured_at`` counts seconds from ``start_time``.
    """
    path = Path(path)
    crs = scene.crs or "EPSG:7415"
    horiz = horizontal_crs(crs)
    tr = get_transformer(horiz, WGS84_2D)
    rng = np.random.default_rng(seed)
    t0 = datetime.datetime.fromisoformat(start_time)
    if elevation not in ("camera_z_m", "camera_height_m", "none"):
        raise InputError(f"elevation must be camera_z_m, camera_height_m or none; got {elevation!r}")
    columns = [c for c in METADATA_COLUMNS if c != "camera_z_m" or elevation != "none"]
    if elevation == "camera_height_m":
        columns[columns.index("camera_z_m")] = "camera_height_m"
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    origin = np.asarray(scene.model.origin, dtype=np.float64)
    for i, r in enumerate(renders):
        world = origin + r.position
        ex, ey = rng.normal(0.0, gps_sigma_m, 2) if gps_sigma_m > 0 else (0.0, 0.0)
        dh = rng.normal(0.0, heading_sigma_deg) if heading_sigma_deg > 0 else 0.0
        dp = rng.normal(0.0, pitch_sigma_deg) if pitch_sigma_deg > 0 else 0.0
        dr = rng.normal(0.0, roll_sigma_deg) if roll_sigma_deg > 0 else 0.0
        dzh = rng.normal(0.0, height_sigma_m) if height_sigma_m > 0 else 0.0
        lon, lat = tr.transform(world[0] + ex, world[1] + ey)
        gamma = float(grid_bearing_of_true_north_deg(lon, lat, horiz))
        heading_true = (r.heading_deg - gamma + dh) % 360.0
        name = f"{r.image_id}{image_suffix}"
        if write_images:
            save_panorama(r, path.parent / name)
        row = [r.image_id, name, f"{lat:.9f}", f"{lon:.9f}", f"{heading_true:.6f}", f"{r.pitch_deg + dp:.6f}",
               f"{r.roll_deg + dr:.6f}", (t0 + datetime.timedelta(seconds=i)).isoformat()]
        if elevation == "camera_z_m":
            row.append(f"{world[2] + dzh:.4f}")
        elif elevation == "camera_height_m":
            row.append(f"{r.position[2] - scene.ground_z + dzh:.4f}")
        w.writerow(row + [source])
    return atomic_write_text(path, buf.getvalue())
