"""Properties of the LOD3 writer on random openings, checked by our validator and by trimesh.

For walls that are split (coplanar pieces), chained (segments turning by a few degrees),
sloped (a gable house on sloping ground) and curved (a round tower, a half-round front):

* ``validate`` (schema and geometry, as ``facadex validate``) finds no error;
* trimesh, an independent reading of the same shell (each surface triangulated with its
  holes, vertices merged by their integer coordinates), finds it watertight and
  consistently wound, with the volume of the LOD2 solid;
* areas are conserved: LOD3 wall area + opening area = LOD2 wall area, and the openings'
  written areas are the areas the writer reports (``facadex_window_area_m2``, ...);
* openings placed apart from each other and from the wall's edges are written whole: each
  one semantic object, one polygon wherever its wall pieces are one plane, with the area
  asked for.
"""

from __future__ import annotations

import collections

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from facadex.citymodel.facades import extract_facades
from facadex.citymodel.lod3 import build_lod3_document
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.citymodel.validate import validate
from tests.citymodel.test_lod3 import _model, chain_model, split_model

SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- models


def _solid(surfaces: list, kinds: list[int]) -> dict:
    return {
        "type": "Solid",
        "lod": "2.2",
        "boundaries": [[[r] for r in surfaces]],
        "semantics": {
            "surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
            "values": [kinds],
        },
    }


def prism(foot, height: float, oid: str = "T"):
    """A flat-roofed prism over a counter-clockwise footprint, its façades from extract_facades."""
    foot = np.asarray(foot, float)
    n = len(foot)
    V = [[x, y, 0.0] for x, y in foot] + [[x, y, height] for x, y in foot]
    walls = [[i, (i + 1) % n, (i + 1) % n + n, i + n] for i in range(n)]
    solid = _solid([list(range(n))[::-1], list(range(n, 2 * n))] + walls, [0, 1] + [2] * n)
    model = _model(V, {oid: {"type": "Building", "geometry": [solid]}})
    return model, extract_facades(model)


def gable_house():
    """10 x 8 m, eaves at 6 m, ridge at 9 m along x; the ground rises 0.3 m to the east and
    the south wall is cut in two at x = 5 (the ground and the roof carry the cut's vertices)."""
    V = [[0, 0, 0], [10, 0, 0.3], [10, 8, 0.3], [0, 8, 0], [0, 0, 6], [10, 0, 6], [10, 8, 6], [0, 8, 6],
         [0, 4, 9], [10, 4, 9], [5, 0, 0.15], [5, 0, 6]]
    surfaces = [
        [0, 3, 2, 1, 10],  # ground
        [4, 11, 5, 9, 8],  # roof, south slope
        [9, 6, 7, 8],  # roof, north slope
        [0, 10, 11, 4],  # south, x 0..5
        [10, 1, 5, 11],  # south, x 5..10
        [1, 2, 6, 9, 5],  # east gable
        [2, 3, 7, 6],  # north
        [3, 0, 4, 8, 7],  # west gable
    ]
    model = _model(V, {"G": {"type": "Building", "geometry": [_solid(surfaces, [0, 1, 1, 2, 2, 2, 2, 2])]}})
    return model, extract_facades(model)


def round_tower():
    t = np.radians(np.arange(0, 360, 15))
    return prism(np.round(np.c_[5 * np.cos(t), 5 * np.sin(t)], 3), 8.0)


def half_round():
    a = np.radians(np.arange(-90, 91, 15))
    front = np.round(np.c_[6 + 4 * np.cos(a), 4 + 4 * np.sin(a)], 3)
    return prism(np.vstack([[[0, 0]], front, [[0, 8]]]), 7.0)


MODELS = {
    "split": split_model,
    "chained": lambda: chain_model()[:2],
    "sloped": gable_house,
    "curved": round_tower,
    "half-round": half_round,
}


# --------------------------------------------------------------------------- independent checks


def _decoded(doc) -> np.ndarray:
    return np.asarray(doc["vertices"], float) * doc["transform"]["scale"]


def _frame(P: np.ndarray):
    q = P - P[0]
    n = np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)
    n /= np.linalg.norm(n)
    e1 = np.cross([0.0, 0.0, 1.0], n) if abs(n[2]) < 0.9 else np.cross([1.0, 0.0, 0.0], n)
    e1 /= np.linalg.norm(e1)
    return P[0], e1, np.cross(n, e1)


def shell_mesh(doc, geom) -> trimesh.Trimesh:
    """The exterior shell of a Solid as a trimesh: each surface (holes included) triangulated
    in its plane without new points, vertices merged by their integer coordinates."""
    V = _decoded(doc)
    _, canon = np.unique(np.asarray(doc["vertices"]), axis=0, return_inverse=True)
    canon = canon.reshape(-1)
    faces = []
    for surface in geom["boundaries"][0]:
        o, e1, e2 = _frame(V[surface[0]])
        rings2 = [np.stack([(V[r] - o) @ e1, (V[r] - o) @ e2], axis=1) for r in surface]
        ids = np.concatenate([np.asarray(r) for r in surface])
        tree = cKDTree(np.concatenate(rings2))
        tris = shapely.constrained_delaunay_triangles(Polygon(rings2[0], rings2[1:]))
        for tri in shapely.get_parts(tris):
            xy = np.asarray(tri.exterior.coords)[:3]
            d, k = tree.query(xy)
            assert d.max() < 1e-9  # the triangulation added no point
            a, b, c = canon[ids[k]]
            (x1, y1), (x2, y2) = xy[1] - xy[0], xy[2] - xy[0]
            area = x1 * y2 - y1 * x2
            faces.append((a, b, c) if area > 0 else (a, c, b))
    return trimesh.Trimesh(vertices=np.asarray(doc["vertices"], float)[np.unique(canon, return_index=True)[1]]
                           * doc["transform"]["scale"], faces=np.asarray(faces), process=False)


def _area(V, rings) -> float:
    def vec(P):
        q = P - P[0]
        return 0.5 * np.cross(q, np.roll(q, -1, axis=0)).sum(axis=0)

    return float(np.linalg.norm(vec(V[rings[0]])) - sum(np.linalg.norm(vec(V[r])) for r in rings[1:]))


def areas_by_type(doc, geom) -> dict[str, float]:
    V = _decoded(doc)
    sem = geom["semantics"]
    out: dict[str, float] = collections.defaultdict(float)
    for rings, v in zip(geom["boundaries"][0], sem["values"][0]):
        out[sem["surfaces"][v]["type"] if v is not None else "none"] += _area(V, rings)
    return out


def _geometries(doc, oid):
    geoms = doc["CityObjects"][oid]["geometry"]
    (lod2,) = [g for g in geoms if g["lod"] == "2.2"]
    (lod3,) = [g for g in geoms if g["lod"].startswith("3")]
    return lod2, lod3


#: The output's 1 mm grid moves a new vertex by up to half a cell's diagonal (m).
Q_M = 0.5 * np.sqrt(3) * 0.001


def _perimeters(doc, geom, kinds) -> float:
    V = _decoded(doc)
    sem = geom["semantics"]
    return sum(float(np.linalg.norm(V[r] - V[np.roll(r, -1)], axis=1).sum())
               for rings, v in zip(geom["boundaries"][0], sem["values"][0])
               if v is not None and sem["surfaces"][v]["type"] in kinds for r in rings)


def check_document(doc, oid: str) -> tuple[dict, dict]:
    """Every property that holds whatever the openings; returns the LOD2 and LOD3 areas by type.

    Tolerances come from the grids alone: the output's 1 mm grid moves a new vertex by up to
    ``Q_M``, so an area changes by up to ``Q_M`` times the length of the rings it is on
    (half that for the walls' outline, the ground and the roof: only the triangle at a
    moved vertex changes) and the volume by up to ``Q_M`` times the wall area; the areas
    reported are measured before the 2 mm grid, which moves an edge by up to 1 mm.
    """
    errors = validate(doc)
    assert errors == [], [str(e) for e in errors[:5]]
    lod2, lod3 = _geometries(doc, oid)
    before, after = shell_mesh(doc, lod2), shell_mesh(doc, lod3)
    assert before.is_watertight and before.is_winding_consistent
    assert after.is_watertight, "the LOD3 shell has open or non-manifold edges"
    assert after.is_winding_consistent, "the LOD3 shell is not consistently oriented"
    a2, a3 = areas_by_type(doc, lod2), areas_by_type(doc, lod3)
    assert after.volume == pytest.approx(before.volume, abs=Q_M * a2["WallSurface"])
    opened = a3.get("Window", 0.0) + a3.get("Door", 0.0)
    outline = _perimeters(doc, lod2, {"WallSurface"})
    assert a3["WallSurface"] + opened == pytest.approx(a2["WallSurface"], abs=0.5 * Q_M * outline + 1e-6)
    for kind in ("GroundSurface", "RoofSurface"):  # new vertices on their edges only
        assert a3[kind] == pytest.approx(a2[kind], abs=0.5 * Q_M * _perimeters(doc, lod2, {kind}) + 1e-6)
    attrs = doc["CityObjects"][oid]["attributes"]
    for kind in ("Window", "Door"):  # reported before the 2 mm grid (an edge moves by 1 mm on it)
        tol = (0.001 + Q_M) * _perimeters(doc, lod3, {kind}) + 5e-4
        assert a3.get(kind, 0.0) == pytest.approx(attrs[f"facadex_{kind.lower()}_area_m2"], abs=tol)
    # one semantic object per opening (its polygons all point at it)
    sems = [s for s in lod3["semantics"]["surfaces"] if s["type"] in ("Window", "Door")]
    ids = [s["facadex_opening_id"] for s in sems]
    assert len(ids) == len(set(ids)) == attrs["facadex_window_count"] + attrs["facadex_door_count"]
    return a2, a3


# --------------------------------------------------------------------------- strategies


@st.composite
def wild_openings(draw, facades):
    """Openings anywhere on (and beyond) the façades: overlapping, crossing edges, doors."""
    ops = []
    for f in facades:
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        for _ in range(draw(st.integers(0, 5))):
            kind = draw(st.sampled_from(["window", "window", "window", "door"]))
            w = draw(st.floats(0.3, 3.0))
            h = draw(st.floats(0.5, 3.0))
            a = draw(st.floats(u0 - 0.5, u1 - 0.2))
            b = draw(st.floats(v0 - 0.05, v0 + 0.08)) if kind == "door" else draw(st.floats(v0 - 0.3, v1 - 0.2))
            ops.append(Opening(f.facade_id, kind, rectangle_uv(a, b, a + w, b + h), score=draw(st.floats(0.0, 1.0))))
    return ops


@st.composite
def clean_windows(draw, facades):
    """Windows in separate cells of each façade, at least 10 cm inside the wall and 20 cm apart."""
    ops = []
    for f in facades:
        outline = Polygon(f.polygon_uv)
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        for cu in np.arange(u0, u1 - 1.5, 2.0):
            for cv in np.arange(v0, v1 - 1.5, 2.0):
                if not draw(st.booleans()):
                    continue
                a = cu + draw(st.floats(0.1, 0.6))
                b = cv + draw(st.floats(0.1, 0.6))
                ring = rectangle_uv(a, b, a + draw(st.floats(0.4, 1.2)), b + draw(st.floats(0.4, 1.2)))
                if outline.buffer(-0.1, join_style="mitre").contains(Polygon(ring)):
                    ops.append(Opening(f.facade_id, "window", ring, score=draw(st.floats(0.0, 1.0))))
    return ops


# --------------------------------------------------------------------------- properties


def _oid(model):
    (oid,) = [k for k, o in model.city_objects.items() if o.get("geometry")]
    return oid


def _written(shape, strategy, data):
    """The model of ``shape``, openings drawn with ``strategy`` and the LOD3 document."""
    model, facades = MODELS[shape]()
    ops = data.draw(strategy(facades))
    return model, ops, build_lod3_document(model, facades, ops)


@pytest.mark.parametrize("shape", sorted(MODELS))
@SETTINGS
@given(data=st.data())
def test_wild_openings_keep_the_shell(shape, data):
    model, _, doc = _written(shape, wild_openings, data)
    check_document(doc, _oid(model))


@pytest.mark.parametrize("shape", sorted(MODELS))
@SETTINGS
@given(data=st.data())
def test_clean_windows_are_written_whole(shape, data):
    model, ops, doc = _written(shape, clean_windows, data)
    facades = MODELS[shape]()[1]
    oid = _oid(model)
    _, a3 = check_document(doc, oid)
    attrs = doc["CityObjects"][oid]["attributes"]
    assert attrs["facadex_window_count"] == len(ops) and attrs["facadex_openings_dropped"] == 0
    # the areas asked for (the 2 mm grid moves an edge by at most 1 mm, the output grid by Q_M)
    want = sum(Polygon(o.polygon_uv).area for o in ops)
    tol = sum((0.001 + Q_M) * Polygon(o.polygon_uv).length for o in ops) + 1e-6
    assert a3.get("Window", 0.0) == pytest.approx(want, abs=tol)
    # one polygon per window wherever its wall is one plane
    _, lod3 = _geometries(doc, oid)
    sem = lod3["semantics"]
    per = collections.Counter(sem["surfaces"][v]["facadex_opening_id"] for v in sem["values"][0]
                              if v is not None and sem["surfaces"][v]["type"] == "Window")
    planar = {f.facade_id for f in facades if f.is_planar}
    for k, n in per.items():
        if k.split("#")[0] in planar:
            assert n == 1, k


@example(u=1.0, v=1.0)  # inside the first piece
@example(u=4.0, v=2.8)  # over both cuts of the east wall
@settings(max_examples=10, deadline=None)
@given(u=st.floats(-0.5, 7.0), v=st.floats(-0.2, 4.5))
def test_window_over_split_pieces_is_one_polygon(u, v):
    """The east wall of the split model is two coplanar pieces: a window anywhere on it is
    one polygon (and one semantic object), its pieces merged into one wall under it."""
    model, facades = split_model()
    ops = [Opening("S/1", "window", rectangle_uv(u, v, u + 1.5, v + 1.2))]
    doc = build_lod3_document(model, facades, ops)
    check_document(doc, "S")
    _, lod3 = _geometries(doc, "S")
    kinds = [lod3["semantics"]["surfaces"][x]["type"] for x in lod3["semantics"]["values"][0] if x is not None]
    assert kinds.count("Window") == doc["CityObjects"]["S"]["attributes"]["facadex_window_count"] <= 1


FOUND = {
    # cases hypothesis found (each broke an earlier version of the writer), kept as examples
    "corner-over-sloping-ground": ("sloped", [("G/0", (0, 0, 1, 1), 0.0), ("G/0", (0, 0, 1.5, 1), 0.0)]),
    "strip-cut-off-at-a-seam": ("curved", [("T/0", (1, 0, 2, 2), 0.0), ("T/0", (0, 0, 1.91015625, 1), 1.0)]),
    "across-the-gable-edge": ("sloped", [("G/0", (0, 0, 1, 1), 0.0), ("G/1", (0, 0, 1, 1), 0.0),
                                         ("G/1", (1, 5.875, 2, 6.875), 0.0)]),
    "hair-under-the-keep-out": ("split", [("S/1", (1, 0, 2, 1), 0.0), ("S/1", (0, 0.02148438, 1, 1.02148438), 1.0)]),
    "clipped-at-the-unrolled-end": ("curved", [("T/0", (30.375, 1, 31.375, 4), 0.0)]),
}


@pytest.mark.parametrize("case", sorted(FOUND))
def test_found_cases(case):
    shape, rects = FOUND[case]
    model, facades = MODELS[shape]()
    ops = [Opening(fid, "window", rectangle_uv(*r), score=s) for fid, r, s in rects]
    check_document(build_lod3_document(model, facades, ops), _oid(model))
