"""Ground-truth scenes: a city model, its façades, true openings, occluders and cameras.

A :class:`Scene` is everything the renderer needs and everything the metrics compare
against. It is built by :func:`facadex.synthetic.street.make_street` (a procedural street)
or :func:`scene_from_city_model` (true openings placed on the walls of a real LOD1/LOD2
model). All coordinates are in the model's *local* frame (``world - model.origin``).

Truth is kept two ways: :func:`write_truth` writes it as LOD3 CityJSON with the project's
writer (``facadex.citymodel.lod3.write_lod3``), and :func:`save_openings` /
:func:`load_openings` keep the openings as JSON in each façade's (u, v) frame.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from facadex.citymodel.facade import Facade
from facadex.citymodel.facades import collect_surfaces, extract_facades
from facadex.citymodel.lod import building_geometries, building_ids, normalise_lod
from facadex.citymodel.lod3 import write_lod3
from facadex.citymodel.model import DEFAULT_LOD_PREFERENCE, CityModel
from facadex.citymodel.opening import Opening
from facadex.errors import CityModelError, GeometryError, InputError
from facadex.fileio import atomic_write_text
from facadex.geometry.plane import ring_area_vectors
from facadex.synthetic.layout import layout_facade
from facadex.synthetic.textures import (
    FacadeAppearance,
    ImageTexture,
    facade_texture_from_image,
    random_appearance,
    with_image,
)

OCCLUDER_SHAPES: tuple[str, ...] = ("sphere", "cylinder", "box")


@dataclass(frozen=True)
class Occluder:
    """A simple primitive standing in front of façades (part of a tree, car, pole, person).

    Attributes
    ----------
    kind : str
        What it belongs to: "tree", "car", "pole", "person" (for statistics and shading).
    shape : {"sphere", "cylinder", "box"}
        Sphere: ``center``, ``radius``. Cylinder: vertical, base centre ``center``,
        ``radius``, ``height``. Box: centre ``center``, ``half_size`` (x, y, z in its own
        frame), rotated by ``yaw_deg`` about z (counter-clockwise seen from above).
    rgb : (3,) float in [0, 1]
    sparsity : float
        Fraction of rays that pass through (foliage, railing bars); 0 for solid objects.
    facade_id : str or None
        The façade it is fixed to (balconies, awnings), None for street objects.
    """

    kind: str
    shape: str
    center: np.ndarray
    rgb: tuple[float, float, float]
    radius: float = 0.0
    height: float = 0.0
    half_size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0
    sparsity: float = 0.0
    facade_id: str | None = None

    def __post_init__(self):
        if self.shape not in OCCLUDER_SHAPES:
            raise InputError(f"occluder shape must be one of {OCCLUDER_SHAPES}; got {self.shape!r}")
        object.__setattr__(self, "center", np.asarray(self.center, dtype=np.float64).reshape(3))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box (min, max), local frame."""
        c = self.center
        if self.shape == "sphere":
            r = np.full(3, self.radius)
            return c - r, c + r
        if self.shape == "cylinder":
            return c - [self.radius, self.radius, 0.0], c + [self.radius, self.radius, self.height]
        hs = np.asarray(self.half_size)
        yaw = np.radians(self.yaw_deg)
        ex = abs(np.cos(yaw)) * hs[0] + abs(np.sin(yaw)) * hs[1]
        ey = abs(np.sin(yaw)) * hs[0] + abs(np.cos(yaw)) * hs[1]
        e = np.array([ex, ey, hs[2]])
        return c - e, c + e


@dataclass(frozen=True)
class CameraSpot:
    """A place to render a panorama from: local position and a suggested grid heading."""

    position: np.ndarray
    heading_deg: float = 0.0
    label: str = ""

    def __post_init__(self):
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64).reshape(3))


@dataclass(frozen=True)
class Surface3D:
    """A planar non-façade surface to render (a roof plane), local frame.

    ``ring`` (N, 3) is the outer ring, any orientation; ``tiled`` picks roof tiles over
    gravel/bitumen.
    """

    ring: np.ndarray
    rgb: tuple[float, float, float]
    tiled: bool = True
    seed: int = 0

    def __post_init__(self):
        object.__setattr__(self, "ring", np.asarray(self.ring, dtype=np.float64).reshape(-1, 3))


@dataclass(frozen=True)
class Street:
    """The street the cameras drive along, for ground shading.

    The centre line passes through ``origin_xy`` along unit ``direction_xy``; within
    ``road_half_width_m`` of it lies the road (or water for a canal), beyond it pavement.
    """

    origin_xy: tuple[float, float]
    direction_xy: tuple[float, float]
    road_half_width_m: float
    water: bool = False


@dataclass(frozen=True)
class Scene:
    """A ground-truth scene.

    Attributes
    ----------
    model : CityModel
        The LOD1/LOD2 model (the document the pipeline reads).
    facades : tuple of Facade
    openings : tuple of Opening
        True openings, ``polygon_uv`` in their façade's frame. The renderer's instance id
        of ``openings[k]`` is ``k + 1``.
    appearances : mapping facade_id → FacadeAppearance
    occluders : tuple of Occluder
    cameras : tuple of CameraSpot
    roofs : tuple of Surface3D
    ground_z : float
        Local height of the flat ground plane.
    street : Street or None
    seed : int
    kind : str
        "canal", "modern", "mixed" (procedural) or "model" (from a real city model).
    """

    model: CityModel
    facades: tuple[Facade, ...]
    openings: tuple[Opening, ...]
    appearances: Mapping[str, FacadeAppearance]
    occluders: tuple[Occluder, ...] = ()
    cameras: tuple[CameraSpot, ...] = ()
    roofs: tuple[Surface3D, ...] = ()
    ground_z: float = 0.0
    street: Street | None = None
    seed: int = 0
    kind: str = "model"
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @cached_property
    def facade_by_id(self) -> dict[str, Facade]:
        return {f.facade_id: f for f in self.facades}

    def openings_of(self, facade_id: str) -> list[Opening]:
        """True openings of one façade, in scene order."""
        return [o for o in self.openings if o.facade_id == facade_id]

    def facade_areas(self) -> dict[str, float]:
        """Façade areas (m²) by id, for WWR."""
        return {f.facade_id: f.area_m2 for f in self.facades}

    @property
    def crs(self) -> str | None:
        return self.model.crs

    def with_facade_photo(self, facade_id: str, texture: ImageTexture, openings: Sequence[Opening]) -> Scene:
        """A copy where one façade wears a photo and its truth is the photo's openings.

        Occluders fixed to that façade (balconies, awnings) are removed.

        Raises :class:`InputError` when an opening names another façade or leaves the
        façade's (u, v) outline.
        """
        if facade_id not in self.facade_by_id:
            raise InputError(f"no façade {facade_id!r} in this scene")

        outline = Polygon(self.facade_by_id[facade_id].polygon_uv).buffer(1e-6)
        for o in openings:
            if o.facade_id != facade_id:
                raise InputError(f"opening of façade {o.facade_id!r} given for {facade_id!r}")
            if not outline.contains(Polygon(o.polygon_uv)):
                raise InputError(f"an opening at {o.bounds} leaves façade {facade_id}")
        kept = tuple(o for o in self.openings if o.facade_id != facade_id) + tuple(openings)
        apps = dict(self.appearances)
        apps[facade_id] = with_image(apps.get(facade_id, FacadeAppearance()), texture)
        # balconies and awnings belonged to the procedural openings: the photo has its own
        occluders = tuple(o for o in self.occluders if o.facade_id != facade_id)
        return replace(self, openings=kept, appearances=apps, occluders=occluders)


#: Height given to a photo's median window box when judging the photo's metric size.
PHOTO_WINDOW_HEIGHT_M = 1.5


def photo_size_mismatch(photo, width_m: float, height_m: float) -> float:
    """How badly a ``(rgb, boxes_px, kinds)`` photo fits a façade box of the given size.

    ``|log(w_photo / width_m)| + |log(h_photo / height_m)|`` with the photo's size in metres
    from its median window height (:data:`PHOTO_WINDOW_HEIGHT_M`); without windows, the
    aspect-ratio mismatch ``|log(aspect_photo / aspect_facade)|``.

    >>> img = np.zeros((300, 200, 3), np.uint8)  # windows 30 px tall: 0.05 m/px, 10 m x 15 m
    >>> round(photo_size_mismatch((img, np.array([[0, 0, 20, 30.0]]), ["window"]), 10.0, 15.0), 6)
    0.0
    >>> round(photo_size_mismatch((img, np.array([[0, 0, 20, 30.0]]), ["window"]), 5.0, 7.5), 3)
    1.386
    """
    rgb, boxes, kinds = photo
    h_px, w_px = rgb.shape[:2]
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    heights = [b[3] - b[1] for b, k in zip(boxes, kinds) if k == "window" and b[3] > b[1]]
    if not heights:
        return abs(float(np.log((w_px / h_px) / max(width_m / max(height_m, 1e-6), 1e-6))))
    m_per_px = PHOTO_WINDOW_HEIGHT_M / float(np.median(heights))
    return (abs(float(np.log(w_px * m_per_px / max(width_m, 1e-6))))
            + abs(float(np.log(h_px * m_per_px / max(height_m, 1e-6)))))


def texture_with_photos(scene: Scene, photos: Sequence, seed: int, *, fraction: float = 1.0,
                        facade_ids: Sequence[str] | None = None, candidates: int = 8) -> Scene:
    """Dress façades in real façade photos whose opening boxes become the truth.

    Parameters
    ----------
    scene : Scene
    photos : sequence of (rgb, boxes_px, kinds)
        Rectified façade photos with their window/door boxes, e.g. from
        :func:`facadex.datasets.cmp_photos.load_cmp_facade`.
    seed : int
    fraction : float
        Share of the target façades that get a photo.
    facade_ids : sequence of str, optional
        Target façades (default: every façade that has true openings, i.e. the visible ones).
    candidates : int
        For each façade, that many random photos are drawn and the one whose **metric size**
        best matches the façade's bounding box is laid over the whole box. A photo's size
        comes from its own windows: the median window box is taken as
        :data:`PHOTO_WINDOW_HEIGHT_M` tall (as the CMP training scale does), so a photo of a
        six-storey block is not squeezed onto a three-storey house with 0.2 m windows. The
        mismatch is ``|log(photo width / façade width)| + |log(photo height / façade
        height)|``; a photo without windows is judged by its aspect ratio alone.

    Openings whose box leaves the façade outline (a gable's corners) are dropped from the
    truth and painted over by nothing: the photo still shows them (like a real photo of a
    wall whose model is coarser than the building).
    """
    if not photos:
        raise InputError("no photos given")
    rng = np.random.default_rng(seed)
    targets = list(facade_ids) if facade_ids is not None else sorted({o.facade_id for o in scene.openings})
    out = scene
    for fid in targets:
        if rng.random() >= fraction:
            continue
        f = scene.facade_by_id[fid]
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        picks = rng.choice(len(photos), size=min(candidates, len(photos)), replace=False)
        best = min(picks, key=lambda i: photo_size_mismatch(photos[i], u1 - u0, v1 - v0))
        rgb, boxes, kinds = photos[int(best)]
        tex, ops = facade_texture_from_image(rgb, boxes, kinds, facade_id=fid, u_range=(u0, u1), v_range=(v0, v1))
        outline = Polygon(f.polygon_uv).buffer(1e-6)
        ops = [o for o in ops if outline.contains(Polygon(o.polygon_uv))]
        out = out.with_facade_photo(fid, tex, ops)
    return out


# ---------------------------------------------------------------------------------------
# truth files
# ---------------------------------------------------------------------------------------
OPENINGS_FORMAT = "facadex-openings"


def save_openings(openings: Sequence[Opening], path) -> Path:
    """Write openings as JSON (atomic): façade id, kind, (u, v) polygon, score, source.

    The file: ``{"format": "facadex-openings", "version": 1, "openings": [{"facade_id",
    "kind", "polygon_uv": [[u, v], ...], "score", "panorama_id", "captured_at"}, ...]}``.
    """
    doc = {
        "format": OPENINGS_FORMAT,
        "version": 1,
        "openings": [
            {
                "facade_id": o.facade_id,
                "kind": o.kind,
                "polygon_uv": np.round(o.polygon_uv, 6).tolist(),
                "score": float(o.score),
                "panorama_id": o.panorama_id,
                "captured_at": o.captured_at,
            }
            for o in openings
        ],
    }
    return atomic_write_text(path, json.dumps(doc, indent=1))


def load_openings(path) -> list[Opening]:
    """Read a file written by :func:`save_openings`."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read openings file {path}: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != OPENINGS_FORMAT:
        raise InputError(f"{path} is not a facadex openings file (format {OPENINGS_FORMAT!r})")
    try:
        return [
            Opening(
                o["facade_id"], o["kind"], np.asarray(o["polygon_uv"], float), float(o.get("score", 1.0)),
                o.get("panorama_id"), o.get("captured_at"),
            )
            for o in doc["openings"]
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"bad opening record in {path}: {exc}") from exc


def write_truth(scene: Scene, path) -> Path:
    """Write the scene's truth as LOD3 CityJSON with the project's writer.

    :func:`facadex.citymodel.lod3.write_lod3` of the scene's model, façades and openings.
    """
    return Path(write_lod3(scene.model, list(scene.facades), list(scene.openings), path))


# ---------------------------------------------------------------------------------------
# city model helpers
# ---------------------------------------------------------------------------------------
def model_facades(model: CityModel) -> list[Facade]:
    """The façades of every building of ``model``: :func:`facadex.citymodel.facades.extract_facades`."""
    return list(extract_facades(model))


def roofs_from_model(model: CityModel, rng: np.random.Generator, lod_preference=DEFAULT_LOD_PREFERENCE) -> list[Surface3D]:
    """Upward-facing non-wall surfaces of the model's buildings as renderable roof planes.

    Each building's geometry at the project's LOD choice
    (:func:`facadex.citymodel.lod.building_geometries`; LOD 0, a footprint, is skipped), its
    surfaces read by :func:`facadex.citymodel.facades.collect_surfaces` (outer rings, local
    frame, file orientation). Kept: ``RoofSurface`` and other non-wall, non-ground
    semantic surfaces that do not face down, and, without semantics, surfaces that are not
    vertical (``|n_z| >= 0.1``) and do not face down. Roofs with ``|n_z| < 0.97`` are tiled
    (red or grey at random), flatter ones gravel.
    """
    vertices_local = model.vertices_local
    roofs = []
    for bid in building_ids(model):
        geoms = building_geometries(model, bid, lod_preference=lod_preference)
        if not geoms or normalise_lod(model.city_objects[geoms[0][0]]["geometry"][geoms[0][1]].get("lod", "")) == "0":
            continue
        surf = collect_surfaces(model, geoms)
        outer = np.flatnonzero(surf.ring_is_outer)
        if len(outer) == 0:
            continue
        pts = vertices_local[surf.vertex_index]
        ends = np.append(surf.ring_starts[1:], len(pts))
        area = ring_area_vectors(pts, surf.ring_starts)[outer]
        norm = np.linalg.norm(area, axis=1)
        for r, a, length in zip(outer, area, norm):
            stype = surf.semantic[surf.ring_surface[r]]
            if stype in ("WallSurface", "GroundSurface") or not length > 1e-12:
                continue
            nz = a[2] / length
            if stype is None and abs(nz) < 0.1:
                continue
            if nz < -0.1 and stype != "RoofSurface":
                continue
            tiled = abs(nz) < 0.97
            rgb = (0.55, 0.22, 0.15) if rng.random() < 0.5 else (0.22, 0.22, 0.24)
            if not tiled:
                rgb = (0.35, 0.35, 0.34)
            roofs.append(Surface3D(pts[surf.ring_starts[r]:ends[r]].copy(), rgb, tiled, int(rng.integers(1 << 30))))
    return roofs


def transfer_openings(openings: Sequence[Opening], source: Mapping[str, Facade], targets: Sequence[Facade],
                      tol_m: float = 0.05) -> list[Opening]:
    """Re-express openings given on ``source`` façades on the coplanar ``targets``.

    Each opening goes to the planar target whose plane holds its centroid (within
    ``tol_m``, normals within ~2.5°) and whose outline contains it. Raises
    :class:`GeometryError` for an opening no target holds.
    """
    planar = [t for t in targets if t.is_planar]
    outlines = {t.facade_id: Polygon(t.polygon_uv).buffer(tol_m) for t in planar}
    out = []
    for o in openings:
        src = source[o.facade_id]
        pts = src.to_local(o.polygon_uv)
        c = pts.mean(axis=0)
        n_src = src.normal_at(float(o.polygon_uv[:, 0].mean()))
        hit = None
        for t in planar:
            seg = t.segments[0]
            if float(seg.normal @ n_src) < 0.999 or abs(float((c - seg.origin) @ seg.normal)) > tol_m:
                continue
            uv = t.to_uv(pts)
            if outlines[t.facade_id].contains(Point(uv.mean(axis=0))):
                hit = (t, uv)
                break
        if hit is None:
            raise GeometryError(f"no façade of the model holds the opening at {o.bounds} of {o.facade_id}")
        out.append(replace(o, facade_id=hit[0].facade_id, polygon_uv=hit[1]))
    return out


# ---------------------------------------------------------------------------------------
# scenes from a real model
# ---------------------------------------------------------------------------------------
def scene_from_city_model(
    model: CityModel,
    seed: int,
    *,
    facades: Sequence[Facade] | None = None,
    n_cameras: int = 12,
    distance_range_m: tuple[float, float] = (8.0, 30.0),
    camera_height_m: float = 2.5,
    min_facade_width_m: float = 2.0,
    min_facade_height_m: float = 2.5,
    occluders_per_camera: float = 1.5,
) -> Scene:
    """Place true openings on every façade of a real LOD1/LOD2 model and pick cameras.

    Parameters
    ----------
    model : CityModel
    seed : int
        Everything random (styles, layouts, appearances, cameras) follows from it.
    facades : sequence of Facade, optional
        Default: :func:`model_facades`.
    n_cameras : int
        Camera spots in front of randomly chosen façades (weighted by area), at
        ``distance_range_m`` along the normal, shifted sideways, outside every footprint.
    camera_height_m : float
        Above the bottom of the façade the camera looks at (so hilly models work); the
        scene's one flat ground plane lies at the lowest camera's ground.
    min_facade_width_m, min_facade_height_m : float
        Smaller façades get no openings.
    occluders_per_camera : float
        Mean number of trees/poles/people placed near each camera.
    """
    rng = np.random.default_rng(seed)
    facades = list(model_facades(model) if facades is None else facades)
    if not facades:
        raise CityModelError("the city model has no walls to put openings on")
    building_style: dict[str, str] = {}
    openings: list[Opening] = []
    appearances: dict[str, FacadeAppearance] = {}
    for f in facades:
        style = building_style.setdefault(f.building_id, str(rng.choice(["canal", "modern", "shop"])))
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        appearances[f.facade_id] = random_appearance(rng, style)
        if u1 - u0 < min_facade_width_m or v1 - v0 < min_facade_height_m:
            continue
        openings += layout_facade(rng, f.polygon_uv, style, facade_id=f.facade_id, with_door=bool(rng.random() < 0.6))
    roofs = roofs_from_model(model, rng)

    # footprints: the horizontal projection of each building's walls (convex hull per building)
    per_building: dict[str, list[np.ndarray]] = {}
    for f in facades:
        per_building.setdefault(f.building_id, []).append(f.to_local(f.polygon_uv)[:, :2])
    prints = unary_union([Polygon(np.vstack(p)).convex_hull for p in per_building.values()]).buffer(1.0)

    weights = np.array([max(f.area_m2, 0.0) for f in facades])
    weights = weights / weights.sum()
    cameras: list[CameraSpot] = []
    occluders: list[Occluder] = []
    tries = 0
    while len(cameras) < n_cameras and tries < 50 * n_cameras:
        tries += 1
        f = facades[int(rng.choice(len(facades), p=weights))]
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        uc = rng.uniform(u0, u1)
        seg = f.segments[int(f.segment_index(uc))]
        d = rng.uniform(*distance_range_m)
        angle = np.radians(rng.uniform(-60, 60))
        base = f.to_local([[uc, 0.0]])[0]
        horiz_n = np.array([seg.normal[0], seg.normal[1], 0.0])
        if np.linalg.norm(horiz_n) < 1e-6:
            continue
        horiz_n /= np.linalg.norm(horiz_n)
        dirn = np.cos(angle) * horiz_n + np.sin(angle) * np.array([seg.u_axis[0], seg.u_axis[1], 0.0])
        p = base + d * dirn
        p[2] = base[2] + camera_height_m  # the ground of the façade it looks at (models may be hilly)
        if prints.contains(Point(p[0], p[1])):
            continue
        if any(np.linalg.norm(c.position[:2] - p[:2]) < 3.0 for c in cameras):
            continue
        look = base - p
        heading = float(np.degrees(np.arctan2(look[0], look[1])) + rng.uniform(-90, 90))
        cameras.append(CameraSpot(p, heading, f"cam{len(cameras):03d}"))
        for _ in range(rng.poisson(occluders_per_camera)):
            r = rng.uniform(2.5, 0.8 * d)
            q = p - r * dirn + rng.uniform(-2, 2) * np.array([-dirn[1], dirn[0], 0.0])
            q[2] = base[2]
            if prints.buffer(1.5).contains(Point(q[0], q[1])):
                continue
            occluders += _random_street_object(rng, q, str(rng.choice(["tree", "pole", "person"])))
    # keep occluders clear of every camera
    occluders = [o for o in occluders if all(_clear_of(o, c.position, 1.0) for c in cameras)]
    # one flat ground plane, at the lowest camera's ground: no camera ends up below it
    if cameras:
        ground_z = float(min(c.position[2] for c in cameras) - camera_height_m)
    else:
        ground_z = float(min(f.to_local([[0.5 * sum(f.u_range), 0.0]])[0, 2] for f in facades))
    return Scene(model, tuple(facades), tuple(openings), appearances, tuple(occluders), tuple(cameras),
                 tuple(roofs), ground_z, None, int(seed), "model")


def _clear_of(o: Occluder, p: np.ndarray, margin: float) -> bool:
    lo, hi = o.bounds()
    return bool(np.any(p < lo - margin) or np.any(p > hi + margin))


def _random_street_object(rng: np.random.Generator, foot: np.ndarray, kind: str, yaw_deg: float = 0.0) -> list[Occluder]:
    """Primitives for one street object standing at ``foot`` (local, on the ground)."""
    foot = np.asarray(foot, dtype=np.float64)
    if kind == "tree":
        trunk_h = rng.uniform(2.5, 4.5)
        crown_r = rng.uniform(1.5, 3.5)
        green = tuple(float(x) for x in np.clip(np.array([0.18, 0.32, 0.12]) * rng.uniform(0.7, 1.3, 3), 0, 1))
        return [
            Occluder("tree", "cylinder", foot, (0.25, 0.2, 0.16), radius=rng.uniform(0.12, 0.25), height=trunk_h + crown_r),
            Occluder("tree", "sphere", foot + [0, 0, trunk_h + crown_r * 0.8], green, radius=crown_r,
                     sparsity=float(rng.uniform(0.1, 0.45))),
        ]
    if kind == "pole":
        h = rng.uniform(3.5, 7.0)
        grey = float(rng.uniform(0.15, 0.5))
        return [Occluder("pole", "cylinder", foot, (grey, grey, grey + 0.02), radius=rng.uniform(0.05, 0.1), height=h)]
    if kind == "person":
        h = rng.uniform(1.5, 1.9)
        shirt = tuple(float(x) for x in rng.uniform(0.05, 0.9, 3))
        return [
            Occluder("person", "cylinder", foot, shirt, radius=rng.uniform(0.17, 0.24), height=h - 0.25),
            Occluder("person", "sphere", foot + [0, 0, h - 0.12], (0.8, 0.62, 0.5), radius=0.12),
        ]
    if kind == "car":
        colour = tuple(float(x) for x in np.clip(rng.choice([[0.1, 0.1, 0.1], [0.8, 0.8, 0.82], [0.5, 0.05, 0.05],
                                                           [0.1, 0.15, 0.4], [0.45, 0.45, 0.47]]) * rng.uniform(0.8, 1.2), 0, 1))
        length, width = rng.uniform(3.8, 4.8), rng.uniform(1.7, 1.9)
        body_h = rng.uniform(0.7, 0.9)
        return [
            Occluder("car", "box", foot + [0, 0, 0.25 + body_h / 2], colour, half_size=(length / 2, width / 2, body_h / 2), yaw_deg=yaw_deg),
            Occluder("car", "box", foot + [0, 0, 0.25 + body_h + 0.3], (0.12, 0.14, 0.16),
                     half_size=(length * 0.3, width / 2 - 0.08, 0.3), yaw_deg=yaw_deg),
        ]
    raise InputError(f"unknown street object {kind!r}")
