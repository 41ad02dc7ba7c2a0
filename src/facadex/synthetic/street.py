"""Procedural streets: rows of LOD2 buildings as a CityJSON 2.0 document, with truth.

:func:`make_street` draws a street (or a canal with quays) with terraced buildings on one
or both sides, writes them as a CityJSON 2.0 document in EPSG:7415 (RD New + NAP) with
plausible Amsterdam coordinates, reads that document back with the project's reader
(:func:`~facadex.citymodel.reader.load_city_model_from_dict`), takes the façades of that
model (:func:`~facadex.citymodel.facades.extract_facades`) and lays true openings on the
street-facing ones (and on exposed side walls). Occluders line the pavements; cameras
drive along the street at 8–40 m from the façades.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from facadex.citymodel.opening import Opening
from facadex.citymodel.reader import load_city_model_from_dict
from facadex.errors import InputError
from facadex.geometry.plane import newell_normal
from facadex.synthetic.layout import layout_facade
from facadex.synthetic.scene import (
    CameraSpot,
    Occluder,
    Scene,
    Street,
    Surface3D,
    _random_street_object,
    model_facades,
)
from facadex.synthetic.textures import FacadeAppearance, random_appearance

KINDS: tuple[str, ...] = ("canal", "modern", "mixed", "shops")
CRS_URL = "https://www.opengis.net/def/crs/EPSG/0/7415"
_ROOF_TILES = [(0.55, 0.22, 0.15), (0.42, 0.18, 0.13), (0.2, 0.2, 0.22), (0.12, 0.12, 0.13), (0.5, 0.35, 0.25)]


@dataclass(frozen=True)
class _Building:
    bid: str
    side: int  # +1: left of the street (y > 0), -1: right
    x0: float
    x1: float
    depth: float
    eaves: float
    ridge: float  # extra height of the ridge above the eaves (0: flat)
    ridge_along_street: bool
    style: str
    gap_before: bool
    gap_after: bool


def _style_for(rng, kind: str) -> str:
    if kind == "shops":  # a shopping street: mostly shop fronts (training data for shop entrances)
        return "shop" if rng.random() < 0.75 else str(rng.choice(["canal", "modern"]))
    if kind == "canal":
        return "shop" if rng.random() < 0.15 else "canal"
    if kind == "modern":
        return "shop" if rng.random() < 0.2 else "modern"
    return str(rng.choice(["canal", "modern", "shop"]))


def _draw_building(rng, style: str) -> tuple[float, float, float, float, bool]:
    """(width, depth, eaves height, ridge rise, ridge along street)."""
    if style == "canal":
        width = rng.uniform(4.0, 8.0)
        eaves = rng.uniform(3.2, 4.0) + rng.integers(2, 5) * rng.uniform(2.7, 3.1)
        r = rng.random()
        ridge, along = (rng.uniform(2.5, 5.0), False) if r < 0.75 else ((rng.uniform(2.0, 3.5), True) if r < 0.9 else (0.0, True))
    elif style == "modern":
        width = rng.uniform(12.0, 30.0)
        eaves = rng.uniform(3.3, 4.2) + rng.integers(2, 7) * rng.uniform(3.0, 3.6) + 0.6
        ridge, along = (rng.uniform(2.5, 4.0), True) if rng.random() < 0.15 else (0.0, True)
    else:
        width = rng.uniform(5.0, 12.0)
        eaves = rng.uniform(3.8, 4.6) + rng.integers(1, 4) * rng.uniform(2.8, 3.3)
        r = rng.random()
        ridge, along = (0.0, True) if r < 0.5 else ((rng.uniform(2.0, 4.0), True) if r < 0.75 else (rng.uniform(2.5, 4.5), False))
    return float(width), float(rng.uniform(9.0, 15.0)), float(eaves), float(ridge), bool(along)


def _building_surfaces(b: _Building, s_front: float):
    """Rings (street frame, metres) of one building's solid: ground, walls, roofs."""
    y_front = b.side * s_front
    y_back = b.side * (s_front + b.depth)
    ys = sorted([y_front, y_back])
    A, B, C, D = (b.x0, ys[0]), (b.x1, ys[0]), (b.x1, ys[1]), (b.x0, ys[1])  # CCW from above
    foot = [A, B, C, D]
    H, R = b.eaves, b.ridge
    ground = [(*p, 0.0) for p in reversed(foot)]
    walls, roofs = [], []
    for i in range(4):
        p, q = np.array(foot[i]), np.array(foot[(i + 1) % 4])
        along_x = abs(q[0] - p[0]) > abs(q[1] - p[1])
        gable = R > 0 and (along_x != b.ridge_along_street)
        ring = [(*p, 0.0), (*q, 0.0), (*q, H)]
        if gable:
            ring.append((*(0.5 * (p + q)), H + R))
        ring.append((*p, H))
        walls.append(ring)
    if R <= 0:
        roofs.append([(*p, H) for p in foot])
    elif b.ridge_along_street:
        ym = 0.5 * (ys[0] + ys[1])
        roofs.append([(A[0], A[1], H), (B[0], B[1], H), (B[0], ym, H + R), (A[0], ym, H + R)])
        roofs.append([(C[0], C[1], H), (D[0], D[1], H), (D[0], ym, H + R), (C[0], ym, H + R)])
    else:
        xm = 0.5 * (b.x0 + b.x1)
        roofs.append([(B[0], B[1], H), (C[0], C[1], H), (xm, C[1], H + R), (xm, B[1], H + R)])
        roofs.append([(D[0], D[1], H), (A[0], A[1], H), (xm, A[1], H + R), (xm, D[1], H + R)])
    # roofs face up
    roofs = [r if newell_normal(np.array(r))[2] > 0 else r[::-1] for r in roofs]
    return ground, walls, roofs


def _to_local(pts, bearing_deg: float) -> np.ndarray:
    b = np.radians(bearing_deg)
    d = np.array([np.sin(b), np.cos(b)])
    left = np.array([-np.cos(b), np.sin(b)])
    p = np.asarray(pts, dtype=np.float64)
    xy = p[..., :1] * d + p[..., 1:2] * left
    return np.concatenate([xy, p[..., 2:]], axis=-1)


def street_document(buildings, s_front: dict[int, float], bearing_deg: float, origin_world) -> tuple[dict, dict]:
    """The CityJSON 2.0 document of the buildings, and roof rings per building (local)."""
    origin_world = np.asarray(origin_world, dtype=np.float64)
    vertex_index: dict[tuple[int, int, int], int] = {}
    verts: list[tuple[int, int, int]] = []

    def idx(p_local):
        q = tuple(int(v) for v in np.round(np.asarray(p_local) * 1000.0).astype(np.int64))
        if q not in vertex_index:
            vertex_index[q] = len(verts)
            verts.append(q)
        return vertex_index[q]

    objects, roof_rings = {}, {}
    for b in buildings:
        ground, walls, roofs = _building_surfaces(b, s_front[b.side])
        rings = [ground] + walls + roofs
        local = [_to_local(r, bearing_deg) for r in rings]
        shell = [[[idx(p) for p in ring]] for ring in local]
        values = [0] + [1] * len(walls) + [2] * len(roofs)
        objects[b.bid] = {
            "type": "Building",
            "attributes": {"facadex_style": b.style, "roof_type": "flat" if b.ridge <= 0 else "gabled",
                           "b3_h_dak_max": round(b.eaves + b.ridge + origin_world[2], 3)},
            "geometry": [{
                "type": "Solid",
                "lod": "2.2",
                "boundaries": [shell],
                "semantics": {"surfaces": [{"type": "GroundSurface"}, {"type": "WallSurface"}, {"type": "RoofSurface"}],
                              "values": [values]},
            }],
        }
        roof_rings[b.bid] = [np.round(r * 1000.0) / 1000.0 for r in local[1 + len(walls):]]
    doc = {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": [0.001, 0.001, 0.001], "translate": [float(x) for x in origin_world]},
        "metadata": {"referenceSystem": CRS_URL, "title": "facadex synthetic street"},
        "CityObjects": objects,
        "vertices": [list(v) for v in verts],
    }
    return doc, roof_rings


def make_street(
    seed: int,
    n_buildings: int = 12,
    kind: str = "mixed",
    *,
    both_sides: bool = True,
    bearing_deg: float | None = None,
    origin_world=None,
    camera_spacing_m: tuple[float, float] = (7.0, 12.0),
    occluder_density: float = 1.0,
    attachments: bool = True,
) -> Scene:
    """Draw a street of LOD2 buildings with true openings, occluders and cameras.

    Parameters
    ----------
    seed : int
        Everything follows from ``np.random.default_rng(seed)``: same seed, same scene.
    n_buildings : int
        Buildings in all (split over the two sides when ``both_sides``).
    kind : {"canal", "modern", "mixed", "shops"}
        "canal": narrow gabled brick houses along water with quays (far façades 24–40 m
        away); "modern": wide blocks with ribbons/wide windows along a road; "mixed": any
        style per building, shop fronts included; "shops": a road of mostly (3 in 4) shop
        fronts, glazed ground floors beside their doors.
    bearing_deg : float, optional
        Grid bearing of the street (default: random).
    origin_world : (3,) array_like, optional
        World position (EPSG:7415) of the street's start at ground level (default: a
        random point in Amsterdam, ground at −0.5…2 m NAP), rounded to the millimetre.
    camera_spacing_m : (float, float)
        Range of the spacing between consecutive camera spots.
    occluder_density : float
        Scales the number of trees, poles, cars and people (0: none).
    attachments : bool
        Balconies and shop awnings on the façades (drawn either way, so switching them
        off leaves the rest of the scene unchanged).

    Returns
    -------
    Scene
        ``kind`` is the street kind; ``street`` holds the centre line; every façade of
        the model has an appearance, the street-facing ones have openings.
    """
    if kind not in KINDS:
        raise InputError(f"kind must be one of {KINDS}; got {kind!r}")
    if n_buildings < 1:
        raise InputError(f"n_buildings must be >= 1; got {n_buildings}")
    rng = np.random.default_rng(seed)
    if bearing_deg is None:
        bearing_deg = float(rng.uniform(0, 360))
    if origin_world is None:
        origin_world = [rng.uniform(119000, 124000), rng.uniform(485000, 489000), rng.uniform(-0.5, 2.0)]
    origin_world = np.round(np.asarray(origin_world, dtype=np.float64) * 1000.0) / 1000.0

    water = kind == "canal"
    road_half = float(rng.uniform(6.0, 12.0) if water else rng.uniform(3.5, 6.0))
    if water:
        s_front = {1: road_half + rng.uniform(9.5, 13.0), -1: road_half + rng.uniform(9.5, 13.0)}
    else:
        s_front = {1: float(rng.uniform(9.0, 18.0)), -1: float(rng.uniform(9.0, 18.0))}

    sides = [1, -1] if both_sides else [1]
    counts = {1: (n_buildings + 1) // 2, -1: n_buildings // 2} if both_sides else {1: n_buildings}
    buildings: list[_Building] = []
    for side in sides:
        x = float(rng.uniform(-2.0, 2.0))
        gap_before = True
        for i in range(counts[side]):
            style = _style_for(rng, kind)
            width, depth, eaves, ridge, along = _draw_building(rng, style)
            gap_after = bool(rng.random() < 0.15) or i == counts[side] - 1
            bid = f"NL.FACADEX.{seed}.{'L' if side > 0 else 'R'}{i:02d}"
            buildings.append(_Building(bid, side, x, x + width, depth, eaves, ridge, along, style, gap_before, gap_after))
            x += width + (rng.uniform(1.5, 6.0) if gap_after else 0.0)
            gap_before = gap_after
    length = max(b.x1 for b in buildings)

    doc, roof_rings = street_document(buildings, s_front, bearing_deg, origin_world)
    model = load_city_model_from_dict(doc)
    shift = origin_world - model.origin  # generator-local → model-local
    facades = list(model_facades(model))
    info = {b.bid: b for b in buildings}
    dir_local = _to_local([[1.0, 0.0, 0.0]], bearing_deg)[0]
    left_local = _to_local([[0.0, 1.0, 0.0]], bearing_deg)[0]

    openings: list[Opening] = []
    appearances: dict[str, FacadeAppearance] = {}
    fixed: list[Occluder] = []
    for f in facades:
        b = info.get(f.building_id)
        n = f.segments[0].normal
        style = b.style if b else "modern"
        ops: list[Opening] = []
        if b is not None:
            toward_street = float(n @ left_local) * -b.side
            along = float(n @ dir_local)
            if toward_street > 0.9:
                ops = layout_facade(rng, f.polygon_uv, style, facade_id=f.facade_id)
            elif (along < -0.9 and b.gap_before) or (along > 0.9 and b.gap_after):
                if rng.random() < 0.6:
                    ops = layout_facade(rng, f.polygon_uv, style, facade_id=f.facade_id, with_door=False)
        if ops:
            fixed += _attachments(rng, f, ops, style)
        sills = sorted({round(o.sill_m, 1) for o in ops if o.kind == "window"})
        appearances[f.facade_id] = random_appearance(rng, style, floor_lines_m=[s - 0.12 for s in sills])
        openings += ops

    roofs = []
    for bid, rings in roof_rings.items():
        flat = info[bid].ridge <= 0
        rgb = (0.33, 0.33, 0.32) if flat else _ROOF_TILES[int(rng.integers(len(_ROOF_TILES)))]
        for r in rings:
            roofs.append(Surface3D(r + shift, rgb, not flat, int(rng.integers(1 << 30))))

    # cameras along the street
    cameras: list[CameraSpot] = []
    if water:
        lane_side = int(rng.choice([1, -1]))
        lane_lo, lane_hi = road_half + 1.5, s_front[lane_side] - 8.0
        lane = lane_side * rng.uniform(lane_lo, max(lane_lo, lane_hi))
        lane_range = sorted([lane_side * lane_lo, lane_side * max(lane_lo, lane_hi)])
    else:
        lo = max(-s_front[-1] + 8.0, -road_half + 1.0) if both_sides else -road_half + 1.0
        hi = min(s_front[1] - 8.0, road_half - 1.0)
        lane_range = [min(lo, hi), max(lo, hi)]
        lane = rng.uniform(*lane_range)
    reverse = bool(rng.random() < 0.5)
    x_start, x_end = 0.0, length
    lo_sp, hi_sp = camera_spacing_m
    x = float(rng.uniform(0.0, lo_sp))
    if x >= length or length < 1.5 * lo_sp:  # a short row: three spots spread a little beyond it
        x_start, x_end = -4.0, length + 4.0
        lo_sp = hi_sp = (x_end - x_start) / 3.0
        x = x_start + 0.5 * lo_sp
    k = 0
    while x < x_end:
        y = float(np.clip(lane + rng.normal(0.0, 0.4), *lane_range))
        z = float(rng.uniform(2.2, 2.8))
        heading = (bearing_deg + (180.0 if reverse else 0.0) + rng.normal(0.0, 3.0)) % 360.0
        cameras.append(CameraSpot(_to_local([[x, y, z]], bearing_deg)[0] + shift, float(heading), f"cam{k:03d}"))
        k += 1
        x += float(rng.uniform(lo_sp, hi_sp))

    # occluders on the pavements / quays
    occluders: list[Occluder] = []
    yaw = float(90.0 - bearing_deg)  # box x axis along the street (counter-clockwise from east)
    for side in sides:
        pave_lo, pave_hi = road_half + 0.4, s_front[side] - 0.8
        x = float(rng.uniform(0, 6))
        while x < length and occluder_density > 0:
            what = str(rng.choice(["tree", "car", "pole", "person", "none"], p=[0.3, 0.25, 0.15, 0.15, 0.15]))
            if what == "tree":
                y = road_half + (0.8 if water else rng.uniform(0.6, 1.5))
            elif what == "car":
                y = road_half + 1.3 if water else road_half - 1.1
            elif what == "pole":
                y = road_half + 0.5
            else:
                y = rng.uniform(pave_lo, max(pave_lo, pave_hi))
            if what != "none":
                foot = _to_local([[x, side * y, 0.0]], bearing_deg)[0] + shift
                objs = _random_street_object(rng, foot, what, yaw)
                if all(np.linalg.norm(o.center[:2] - c.position[:2]) > _reach(o) + 1.5 for o in objs for c in cameras):
                    occluders += objs
            x += float(rng.uniform(4.0, 12.0) / max(occluder_density, 1e-3))

    occluders += [o for o in fixed if attachments and all(np.linalg.norm(o.center[:2] - c.position[:2]) > _reach(o) + 1.5 for c in cameras)]
    street = Street(tuple(float(v) for v in (shift[:2])), (float(dir_local[0]), float(dir_local[1])), road_half, water)
    return Scene(model, tuple(facades), tuple(openings), appearances, tuple(occluders), tuple(cameras),
                 tuple(roofs), float(shift[2]), street, int(seed), kind)


_BALCONY_RGB = [(0.75, 0.75, 0.73), (0.92, 0.92, 0.9), (0.25, 0.25, 0.27), (0.55, 0.5, 0.45)]
_AWNING_RGB = [(0.6, 0.1, 0.1), (0.1, 0.3, 0.15), (0.15, 0.2, 0.45), (0.85, 0.85, 0.8), (0.5, 0.4, 0.2)]


def _attachments(rng, facade, ops: list[Opening], style: str) -> list[Occluder]:
    """Balconies (slab + railing) and shop awnings in front of some openings of a façade."""
    if not facade.is_planar:
        return []
    seg = facade.segments[0]
    n, u = seg.normal, seg.u_axis
    yaw = float(np.degrees(np.arctan2(u[1], u[0])))
    out: list[Occluder] = []
    if rng.random() < {"modern": 0.35, "canal": 0.05, "shop": 0.15}[style]:
        cols = sorted({round(float(o.polygon_uv[:, 0].mean()), 1) for o in ops if o.kind == "window" and o.sill_m > 2.5})
        chosen = {c for c in cols if rng.random() < rng.uniform(0.3, 1.0)}
        depth = float(rng.uniform(1.1, 1.6))
        rgb = _BALCONY_RGB[int(rng.integers(len(_BALCONY_RGB)))]
        for o in ops:
            a0, b0, a1, b1 = o.bounds
            if o.kind != "window" or b0 < 2.5 or round(float(o.polygon_uv[:, 0].mean()), 1) not in chosen:
                continue
            floor_v = b0 - (0.85 if b1 - b0 < 2.2 else 0.15)
            w = (a1 - a0) + 0.6
            base = facade.to_local([[0.5 * (a0 + a1), floor_v]])[0]
            out.append(Occluder("balcony", "box", base + n * (0.02 + depth / 2) + [0, 0, -0.09], rgb,
                                half_size=(w / 2, depth / 2, 0.09), yaw_deg=yaw, facade_id=facade.facade_id))
            out.append(Occluder("balcony", "box", base + n * (depth - 0.02) + [0, 0, 0.5], rgb,
                                half_size=(w / 2, 0.02, 0.5), yaw_deg=yaw, sparsity=float(rng.uniform(0.5, 0.8)),
                                facade_id=facade.facade_id))
    if style == "shop" and rng.random() < 0.4:
        rgb = _AWNING_RGB[int(rng.integers(len(_AWNING_RGB)))]
        depth = float(rng.uniform(0.9, 1.5))
        for o in ops:
            a0, b0, a1, b1 = o.bounds
            if o.kind != "window" or b0 > 0.8 or b1 - b0 < 2.0:
                continue
            base = facade.to_local([[0.5 * (a0 + a1), b1 + 0.25]])[0]
            w = (a1 - a0) + 0.2
            out.append(Occluder("awning", "box", base + n * (0.02 + depth / 2), rgb, half_size=(w / 2, depth / 2, 0.04),
                                yaw_deg=yaw, facade_id=facade.facade_id))
            out.append(Occluder("awning", "box", base + n * (depth + 0.01) + [0, 0, -0.15], rgb,
                                half_size=(w / 2, 0.01, 0.15), yaw_deg=yaw, facade_id=facade.facade_id))
    return out


def _reach(o: Occluder) -> float:
    lo, hi = o.bounds()
    return float(np.linalg.norm((hi - lo)[:2]) / 2)


def make_box_scene(
    openings_uv: Sequence[tuple[str, np.ndarray]] = (),
    *,
    width_m: float = 10.0,
    height_m: float = 8.0,
    depth_m: float = 8.0,
    distance_m: float = 10.0,
    roof_rise_m: float = 0.0,
    seed: int = 0,
    origin_world=(121000.0, 487000.0, 1.0),
    appearance: FacadeAppearance | None = None,
) -> Scene:
    """One box building whose front façade faces grid south, for tests and demos.

    The front wall runs from local ``(0, distance_m, 0)`` east to ``(width_m, distance_m,
    0)`` (u = east, v = up, normal = −y) in the frame of the model; the camera spot is
    at ``(width_m / 2, 0, 2)`` looking north (heading 0). ``openings_uv`` are
    ``(kind, polygon_uv)`` pairs on the front façade; nothing else carries openings and
    there are no occluders.
    """
    origin_world = np.round(np.asarray(origin_world, dtype=np.float64) * 1000.0) / 1000.0
    b = _Building("NL.FACADEX.BOX", 1, 0.0, float(width_m), float(depth_m), float(height_m), float(roof_rise_m),
                  True, "modern", True, True)
    doc, roof_rings = street_document([b], {1: float(distance_m)}, 90.0, origin_world)
    model = load_city_model_from_dict(doc)
    shift = origin_world - model.origin
    facades = list(model_facades(model))
    front = [f for f in facades if f.is_planar and float(f.segments[0].normal @ [0.0, -1.0, 0.0]) > 0.99]
    if len(front) != 1:
        raise InputError("the box building has no single south-facing façade")
    fid = front[0].facade_id
    openings = tuple(Opening(fid, kind, np.asarray(poly, float)) for kind, poly in openings_uv)
    rng = np.random.default_rng(seed)
    apps = {f.facade_id: (appearance if (appearance is not None and f.facade_id == fid) else random_appearance(rng, "modern"))
            for f in facades}
    roofs = tuple(Surface3D(r + shift, (0.33, 0.33, 0.32), roof_rise_m > 0, seed) for r in roof_rings[b.bid])
    cam = CameraSpot(np.array([width_m / 2, 0.0, 2.0]) + shift, 0.0, "front")
    return Scene(model, tuple(facades), openings, apps, (), (cam,), roofs, float(shift[2]), None, int(seed), "box")
