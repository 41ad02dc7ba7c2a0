"""Tests of facadex.citymodel.lod3: the writer's output always validates, keeps the source,
and holds the openings where they were asked for (areas, notches, splits, attributes)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import shapely
import shapely.errors
from shapely.geometry import Polygon

from facadex import __version__
from facadex.citymodel import lod3
from facadex.citymodel.facade import Facade, FacadeSegment, SurfaceRef
from facadex.citymodel.lod3 import build_lod3_document, reference_system_url, write_lod3
from facadex.citymodel.model import CityModel
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.citymodel.validate import validate
from facadex.errors import InputError, OutputError

UP = np.array([0.0, 0.0, 1.0])
ORIGIN = np.array([85000.0, 446000.0, 0.0])


# --------------------------------------------------------------------------- builders


def _model(vertices_local, objects, *, version="2.0", crs="EPSG:7415", extra=None) -> CityModel:
    doc = {"type": "CityJSON", "version": version, "CityObjects": objects}
    doc["metadata"] = {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"}
    doc.update(extra or {})
    v = np.asarray(vertices_local, dtype=np.float64) + ORIGIN
    return CityModel(document=doc, vertices=v, origin=ORIGIN.copy(), crs=crs, version=version,
                     feature_roots=[list(objects)])


def _segment(model, refs, normal, u_start=0.0, origin=None) -> FacadeSegment:
    """A planar segment over some surfaces; origin at (u_start, v = 0)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(UP, n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    pts = np.concatenate([
        model.vertices_local[np.concatenate([np.asarray(r) for r in _surface(model, r)])] for r in refs
    ])
    if origin is None:
        origin = (pts @ u).min() * u + (pts @ v).min() * v + (pts[0] @ n) * n
    width = float(np.ptp((pts - origin) @ u))
    return FacadeSegment(np.asarray(origin, float), u, v, n, u_start, u_start + width, tuple(refs))


def _surface(model, ref):
    node = model.city_objects[ref.object_id]["geometry"][ref.geometry_index]["boundaries"]
    for i in ref.path:
        node = node[i]
    return node


def _facade(model, fid, building, segments) -> Facade:
    polys = []
    for seg in segments:
        for ref in seg.surfaces:
            ring = model.vertices_local[_surface(model, ref)[0]] - seg.origin
            polys.append(Polygon(np.stack([ring @ seg.u_axis + seg.u_start, ring @ seg.v_axis], axis=1)))
    outline = shapely.geometry.polygon.orient(shapely.union_all(polys).buffer(0), 1.0)
    ring = np.asarray(outline.exterior.coords)[:-1]
    objects = tuple(dict.fromkeys(r.object_id for s in segments for r in s.surfaces))
    return Facade(fid, building, objects, "2.2", tuple(segments), ring)


def box_model():
    """A 10 x 8 x 6 m box (Building "B" + BuildingPart "B-0" with the Solid, 3DBAG style)."""
    V = [[0, 0, 0], [10, 0, 0], [10, 8, 0], [0, 8, 0], [0, 0, 6], [10, 0, 6], [10, 8, 6], [0, 8, 6]]
    solid = {
        "type": "Solid",
        "lod": "2.2",
        "boundaries": [[[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]],
        "semantics": {
            "surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface", "on_footprint_edge": True}],
            "values": [[0, 1, 2, 2, 2, 2]],
        },
    }
    objects = {
        "B": {"type": "Building", "attributes": {"bouwjaar": 1930}, "children": ["B-0"]},
        "B-0": {"type": "BuildingPart", "parents": ["B"], "geometry": [solid]},
    }
    model = _model(V, objects)
    normals = {2: (0, -1, 0), 3: (1, 0, 0), 4: (0, 1, 0), 5: (-1, 0, 0)}
    facades = [
        _facade(model, f"B/{k}", "B", [_segment(model, [SurfaceRef("B-0", 0, (0, s))], normals[s])])
        for k, s in enumerate((2, 3, 4, 5))
    ]
    return model, facades


def split_model():
    """The box with its east wall cut in two (at y = 4) and its north wall cut at z = 3,
    the neighbours carrying the cut vertices (watertight, as 3DBAG's cut walls are)."""
    V = [[0, 0, 0], [10, 0, 0], [10, 8, 0], [0, 8, 0], [0, 0, 6], [10, 0, 6], [10, 8, 6], [0, 8, 6],
         [10, 4, 0], [10, 4, 6], [10, 8, 3], [0, 8, 3]]
    solid = {
        "type": "Solid",
        "lod": "2.2",
        "boundaries": [[
            [[0, 3, 2, 8, 1]],  # ground
            [[4, 5, 9, 6, 7]],  # roof
            [[0, 1, 5, 4]],  # south
            [[1, 8, 9, 5]],  # east, y 0..4
            [[8, 2, 10, 6, 9]],  # east, y 4..8
            [[2, 3, 11, 10]],  # north, z 0..3
            [[10, 11, 7, 6]],  # north, z 3..6
            [[3, 0, 4, 7, 11]],  # west
        ]],
        "semantics": {
            "surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
            "values": [[0, 1, 2, 2, 2, 2, 2, 2]],
        },
    }
    objects = {"S": {"type": "Building", "geometry": [solid]}}
    model = _model(V, objects)
    east = _facade(model, "S/1", "S", [_segment(model, [SurfaceRef("S", 0, (0, 3)), SurfaceRef("S", 0, (0, 4))], (1, 0, 0))])
    north = _facade(model, "S/2", "S", [_segment(model, [SurfaceRef("S", 0, (0, 5)), SurfaceRef("S", 0, (0, 6))], (0, 1, 0))])
    return model, [east, north]


def chain_model():
    """A building whose south side is a chain of four narrow wall segments (a curved
    façade) turning by 5-10°, with its unrolled façade."""
    foot = np.array([[0, 0], [2, -0.3], [4, -0.4], [6, -0.3], [8, 0], [8, 6], [0, 6]], float)
    n = len(foot)
    H = 6.0
    V = [[x, y, 0.0] for x, y in foot] + [[x, y, H] for x, y in foot]
    ground = [[list(range(n))[::-1]]]
    roof = [[list(range(n, 2 * n))]]
    walls = [[[i, (i + 1) % n, (i + 1) % n + n, i + n]] for i in range(n)]
    solid = {
        "type": "Solid",
        "lod": "2.2",
        "boundaries": [ground + roof + walls],
        "semantics": {
            "surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
            "values": [[0, 1] + [2] * n],
        },
    }
    model = _model(V, {"C": {"type": "Building", "geometry": [solid]}})
    segs, u0 = [], 0.0
    for k in range(4):
        a, b = np.r_[foot[k], 0.0], np.r_[foot[k + 1], 0.0]
        u = (b - a) / np.linalg.norm(b - a)
        normal = np.cross(u, UP)
        seg = FacadeSegment(a, u, UP.copy(), normal, u0, u0 + float(np.linalg.norm(b - a)),
                            (SurfaceRef("C", 0, (0, 2 + k)),))
        segs.append(seg)
        u0 = seg.u_end
    poly = np.array([[0, 0], [u0, 0], [u0, H], [0, H]], float)
    return model, [Facade("C/0", "C", ("C",), "2.2", tuple(segs), poly)], segs


def _lod3(doc, oid):
    return [g for g in doc["CityObjects"][oid]["geometry"] if g["lod"].startswith("3")]


def _decoded(doc):
    return np.asarray(doc["vertices"], float) * doc["transform"]["scale"] + doc["transform"]["translate"]


def _area_vec(P):
    return 0.5 * np.cross(P, np.roll(P, -1, axis=0)).sum(axis=0)


def _surfaces(g):
    """(rings, semantic object) per surface of a Solid's exterior shell."""
    sem = g["semantics"]
    return [(s, sem["surfaces"][v] if v is not None else None) for s, v in zip(g["boundaries"][0], sem["values"][0])]


def _shell_volume(doc, g):
    V = _decoded(doc) - ORIGIN
    vol = 0.0
    for rings, _ in _surfaces(g):
        for r in rings:
            P = V[r]
            vol += P[0] @ _area_vec(P) / 3.0
    return vol


def _opening_area(doc, g, kind):
    V = _decoded(doc)
    return sum(np.linalg.norm(_area_vec(V[rings[0]] - V[rings[0]][0])) for rings, so in _surfaces(g) if so and so["type"] == kind)


# --------------------------------------------------------------------------- box


def test_box_window_door_and_edge_openings_validate():
    model, facades = box_model()
    south, east = facades[0], facades[1]
    openings = [
        Opening(south.facade_id, "window", rectangle_uv(3, 1, 5, 2.5), score=0.9, panorama_id="pano-1", captured_at="2021-05-01"),
        Opening(south.facade_id, "door", rectangle_uv(6, 0.03, 7, 2.2), score=0.8, panorama_id="pano-2", captured_at="2022-06-02"),
        Opening(east.facade_id, "window", rectangle_uv(-1, 1, 1, 2.5)),  # crosses the left edge: clipped
        Opening(east.facade_id, "window", rectangle_uv(2, 5, 3, 7)),  # crosses the roof line: clipped
        Opening(east.facade_id, "window", rectangle_uv(7.9, 3, 9.9, 4)),  # 0.1 m² of 2 m² left: dropped
    ]
    before = json.dumps(model.document, sort_keys=True)
    doc = build_lod3_document(model, facades, openings, provenance={"run": "test-42"})
    assert json.dumps(model.document, sort_keys=True) == before  # pure
    assert validate(doc) == []
    (g,) = _lod3(doc, "B-0")
    assert g["lod"] == "3.0" and g["type"] == "Solid"
    # the solid is still the same 480 m³ box, watertight and outward
    assert _shell_volume(doc, g) == pytest.approx(480.0, abs=1e-3)
    # opening areas as written: 3 m² window + 1 m² (clipped) + 1 m² (clipped); door 1 x 2.2
    assert _opening_area(doc, g, "Window") == pytest.approx(3.0 + 1.5 + 1.0, abs=1e-3)
    assert _opening_area(doc, g, "Door") == pytest.approx(2.2, abs=1e-3)
    kinds = [so["type"] for _, so in _surfaces(g) if so]
    assert kinds.count("Window") == 3 and kinds.count("Door") == 1
    # the door is a notch: the south wall has exactly one hole (the window), and the
    # ground ring got the door's two bottom corners
    walls = [rings for rings, so in _surfaces(g) if so and so["type"] == "WallSurface" and so.get("children")]
    assert sorted(len(w) for w in walls) == [1, 2]
    V = _decoded(doc) - ORIGIN
    ground = next(rings for rings, so in _surfaces(g) if so and so["type"] == "GroundSurface")[0]
    gpts = {tuple(np.round(V[i], 3)) for i in ground}
    assert {(6.0, 0.0, 0.0), (7.0, 0.0, 0.0)} <= gpts
    # parent/children point at each other; openings keep their score and panorama
    sem = g["semantics"]["surfaces"]
    door = next(so for so in sem if so["type"] == "Door")
    assert door["facadex_panorama_id"] == "pano-2" and door["facadex_score"] == 0.8
    assert door["facadex_glazing_fraction"] == 0.2  # not measured: the stated default for a door
    assert door["facadex_opening_id"] == "B/0#1"
    for i, so in enumerate(sem):
        if so["type"] in ("Window", "Door"):
            assert i in sem[so["parent"]]["children"]
    # the original geometry and attributes are kept
    assert doc["CityObjects"]["B-0"]["geometry"][0] == model.city_objects["B-0"]["geometry"][0]
    assert doc["CityObjects"]["B"]["attributes"]["bouwjaar"] == 1930
    np.testing.assert_allclose(_decoded(doc)[: len(model.vertices)], model.vertices, atol=6e-4)


def test_box_attributes_and_provenance():
    model, facades = box_model()
    south, east = facades[0], facades[1]
    openings = [
        Opening(south.facade_id, "window", rectangle_uv(3, 1, 5, 2.5), panorama_id="pano-1", captured_at="2021-05-01"),
        Opening(south.facade_id, "window", rectangle_uv(6, 1, 7, 2.5), panorama_id="pano-1", captured_at="2021-05-01"),
        Opening(south.facade_id, "door", rectangle_uv(8, 0.0, 9, 2.2), panorama_id="pano-2", captured_at="2022-06-02"),
        Opening(east.facade_id, "window", rectangle_uv(7.9, 3, 9.9, 4)),  # dropped
    ]
    doc = build_lod3_document(model, facades, openings, provenance={"run": "test-42"})
    for oid in ("B", "B-0"):
        a = doc["CityObjects"][oid]["attributes"]
        assert a["facadex_wwr_by_facade"] == {"B/0": pytest.approx(4.5 / 60, abs=1e-4), "B/1": 0.0, "B/2": 0.0, "B/3": 0.0}
        assert a["facadex_wwr"] == pytest.approx(4.5 / 216, abs=1e-4)
        assert a["facadex_window_count"] == 2 and a["facadex_door_count"] == 1
        assert a["facadex_window_area_m2"] == pytest.approx(4.5) and a["facadex_door_area_m2"] == pytest.approx(2.2)
        assert a["facadex_facade_area_m2"] == pytest.approx(216.0)
        assert a["facadex_openings_dropped"] == 1
        prov = a["facadex_provenance"]
        assert prov["panorama_ids"] == ["pano-1", "pano-2"]
        assert prov["captured_at"] == ["2021-05-01", "2022-06-02"]
        assert prov["facadex_version"] == __version__ and prov["run"] == "test-42"
        assert prov["source_lod"] == ["2.2"] and prov["lod3_lod"] == "3.0"
    assert validate(doc) == []


def test_facade_attributes_on_the_wall_surface():
    """The pipeline's per-façade agreement and confidence land on that façade's WallSurface only."""
    model, facades = box_model()
    south = facades[0]
    openings = [Opening(south.facade_id, "window", rectangle_uv(3, 1, 5, 2.5))]
    attrs = {south.facade_id: {"facadex_agreement": 0.71, "facadex_confidence": 0.64}}
    doc = build_lod3_document(model, facades, openings, facade_attributes=attrs)
    walls = [s for oid in ("B", "B-0") for g in doc["CityObjects"][oid].get("geometry", []) if g["lod"] == "3.0"
             for s in g["semantics"]["surfaces"] if s["type"] == "WallSurface"]
    tagged = [s for s in walls if "facadex_confidence" in s]
    assert len(tagged) == 1 and tagged[0]["facadex_agreement"] == 0.71 and tagged[0]["facadex_confidence"] == 0.64
    assert tagged[0]["children"]  # the wall of the window
    assert len(walls) > len(tagged)  # the other façades' walls carry none
    assert validate(doc) == []
    with pytest.raises(InputError):
        build_lod3_document(model, facades, openings, facade_attributes={south.facade_id: {"x": object()}})


def test_transform_crs_and_integer_vertices():
    model, facades = box_model()
    doc = build_lod3_document(model, facades, [Opening("B/0", "window", rectangle_uv(3, 1, 5, 2.5))])
    assert doc["version"] == "2.0" and doc["type"] == "CityJSON"
    assert doc["transform"]["scale"] == [0.001, 0.001, 0.001]
    assert np.abs(np.asarray(doc["transform"]["translate"]) - ORIGIN).max() < 1.0
    assert all(isinstance(c, int) for v in doc["vertices"] for c in v)
    assert doc["metadata"]["referenceSystem"] == "https://www.opengis.net/def/crs/EPSG/0/7415"
    assert reference_system_url("EPSG:2056") == "https://www.opengis.net/def/crs/EPSG/0/2056"
    assert reference_system_url(None) is None


def test_overlapping_openings_and_lod_choice():
    model, facades = box_model()
    ops = [
        Opening("B/0", "window", rectangle_uv(3, 1, 5, 2.5), score=0.9),
        Opening("B/0", "window", rectangle_uv(4, 1, 6, 2.5), score=0.5),  # loses the overlap + 2 cm
    ]
    doc = build_lod3_document(model, facades, ops, lod="3.2")
    (g,) = _lod3(doc, "B-0")
    assert g["lod"] == "3.2"
    assert _opening_area(doc, g, "Window") == pytest.approx(3.0 + 0.98 * 1.5, abs=1e-3)
    assert validate(doc) == []
    with pytest.raises(InputError, match="lod"):
        build_lod3_document(model, facades, ops, lod="2.2")
    with pytest.raises(InputError, match="JSON"):
        build_lod3_document(model, facades, ops, provenance={"when": object()})
    with pytest.raises(InputError, match="not among"):
        build_lod3_document(model, facades, [Opening("X/9", "window", rectangle_uv(0, 0, 1, 1))])


# --------------------------------------------------------------------------- split walls


def test_openings_across_split_wall_pieces():
    model, facades = split_model()
    east, north = facades
    assert east.u_range == pytest.approx((0.0, 8.0))
    ops = [
        Opening(east.facade_id, "window", rectangle_uv(3, 3, 5, 4.5)),  # over the cut at u = 4
        Opening(east.facade_id, "door", rectangle_uv(3.5, 0.02, 4.5, 2.2)),  # over the cut, at the ground
        Opening(north.facade_id, "window", rectangle_uv(2, 2.5, 4, 3.5)),  # over the cut at z = 3
    ]
    doc = build_lod3_document(model, facades, ops)
    assert validate(doc) == []
    (g,) = _lod3(doc, "S")
    assert _shell_volume(doc, g) == pytest.approx(480.0, abs=1e-3)
    kinds = [so["type"] for _, so in _surfaces(g) if so]
    # the coplanar pieces under each opening are merged into one wall: each opening is one
    # polygon (it was split in two, one part per piece, before the pieces were merged)
    assert kinds.count("Window") == 2 and kinds.count("Door") == 1
    assert kinds.count("WallSurface") == 6 - 2  # the east and the north pair merged
    assert _opening_area(doc, g, "Window") == pytest.approx(3.0 + 2.0, abs=1e-3)
    assert _opening_area(doc, g, "Door") == pytest.approx(2.2, abs=1e-3)
    # the merged walls (and the door notched into the east one) keep the cut vertices that
    # the ground, the roof and the west wall use
    V = _decoded(doc) - ORIGIN
    written = [{tuple(np.round(V[i], 3)) for r in rings for i in r} for rings, so in _surfaces(g)
               if so and (so.get("children") or so["type"] == "Door")]
    assert {(10.0, 4.0, 0.0), (10.0, 4.0, 6.0), (10.0, 8.0, 3.0), (0.0, 8.0, 3.0)} <= set().union(*written)
    a = doc["CityObjects"]["S"]["attributes"]
    assert a["facadex_window_count"] == 2 and a["facadex_door_count"] == 1  # counted once each
    ids = sorted(so["facadex_opening_id"] for _, so in _surfaces(g) if so and so["type"] in ("Window", "Door"))
    assert ids == ["S/1#0", "S/1#1", "S/2#0"]


# --------------------------------------------------------------------------- chained façade


def test_opening_over_a_chained_curved_facade():
    model, facades, segs = chain_model()
    (_f,) = facades
    bounds = [(s.u_start, s.u_end) for s in segs]
    assert bounds[1][0] < 2.5 < bounds[1][1] and bounds[2][0] < 4.5 < bounds[2][1]
    ops = [
        Opening("C/0", "window", rectangle_uv(1.5, 1.0, 4.5, 2.5)),  # over segments 0, 1, 2
        Opening("C/0", "door", rectangle_uv(5.5, 0.0, 6.6, 2.2)),  # over segments 2 and 3
    ]
    doc = build_lod3_document(model, facades, ops)
    assert validate(doc) == []
    (g,) = _lod3(doc, "C")
    parts = [(rings, so) for rings, so in _surfaces(g) if so and so["type"] in ("Window", "Door")]
    assert sum(so["type"] == "Window" for _, so in parts) == 3
    assert sum(so["type"] == "Door" for _, so in parts) == 2
    # unrolled lengths are kept on each segment: 3 m x 1.5 m and 1.1 m x 2.2 m
    assert _opening_area(doc, g, "Window") == pytest.approx(4.5, abs=2e-3)
    assert _opening_area(doc, g, "Door") == pytest.approx(1.1 * 2.2, abs=2e-3)
    # each part lies on its own segment's plane and faces outwards
    V = _decoded(doc) - ORIGIN
    for rings, _so in parts:
        P = V[rings[0]]
        n = _area_vec(P - P[0])
        n /= np.linalg.norm(n)
        k = int(np.argmax([n @ s.normal for s in segs]))
        assert n @ segs[k].normal > 0.999
        assert np.abs((P - segs[k].origin) @ segs[k].normal).max() < 1e-3
    # volume unchanged: the prism's footprint area x 6 m
    foot = Polygon([[0, 0], [2, -0.3], [4, -0.4], [6, -0.3], [8, 0], [8, 6], [0, 6]])
    assert _shell_volume(doc, g) == pytest.approx(foot.area * 6.0, abs=1e-2)


# --------------------------------------------------------------------------- upgrade, files


def test_cityjson_11_input_is_upgraded():
    model, facades = box_model()
    model.document["version"] = "1.1"
    model.document["metadata"] = {"referenceSystem": "urn:ogc:def:crs:EPSG::7415",
                                  "pointOfContact": {"contactName": "x", "emailAddress": "a@b.c", "address": "Street 1"}}
    model.city_objects["B-0"]["geometry"][0]["lod"] = 2.2
    model.version = "1.1"
    doc = build_lod3_document(model, facades, [Opening("B/0", "window", rectangle_uv(3, 1, 5, 2.5))])
    assert doc["version"] == "2.0"
    assert doc["CityObjects"]["B-0"]["geometry"][0]["lod"] == "2.2"
    assert doc["metadata"]["referenceSystem"] == "https://www.opengis.net/def/crs/EPSG/0/7415"
    assert doc["metadata"]["pointOfContact"]["address"] == {"address": "Street 1"}
    assert validate(doc) == []


def test_write_cityjson_and_cityjsonseq(tmp_path):
    model, facades = box_model()
    ops = [Opening("B/0", "window", rectangle_uv(3, 1, 5, 2.5)), Opening("B/1", "door", rectangle_uv(3, 0, 4, 2.2))]
    p1 = write_lod3(model, facades, ops, tmp_path / "out.city.json")
    assert validate(p1) == []
    doc = json.loads(p1.read_text())
    assert doc == build_lod3_document(model, facades, ops)
    p2 = write_lod3(model, facades, ops, tmp_path / "out.city.jsonl")
    lines = p2.read_text().splitlines()
    assert len(lines) == 2  # header + one feature (Building B with its part)
    header, feature = map(json.loads, lines)
    assert header["type"] == "CityJSON" and header["CityObjects"] == {} and header["vertices"] == []
    assert feature["type"] == "CityJSONFeature" and feature["id"] == "B"
    assert set(feature["CityObjects"]) == {"B", "B-0"}
    assert validate(p2) == []
    with pytest.raises(OutputError, match="format"):
        write_lod3(model, facades, ops, tmp_path / "out.obj")


@pytest.fixture
def cjio_cityjson():
    """cjio's reader; cjio swaps the json module's float encoder on import, so restore it."""
    import json.encoder as enc

    saved = enc.c_make_encoder
    from cjio import cityjson

    yield cityjson
    enc.c_make_encoder = saved
    if hasattr(enc, "float"):  # cjio's FloatEncoder; the stdlib module has no such name
        del enc.float


def test_cjio_round_trip(tmp_path, cjio_cityjson):
    cityjson = cjio_cityjson

    model, facades = split_model()
    ops = [Opening("S/1", "window", rectangle_uv(3, 3, 5, 4.5)), Opening("S/1", "door", rectangle_uv(3.5, 0.0, 4.5, 2.2))]
    path = write_lod3(model, facades, ops, tmp_path / "lod3.city.json")
    with open(path) as fh:
        cm = cityjson.reader(fh)
    assert cm.get_version() == "2.0"
    cm.decompress()
    cm.compress(3)
    out = tmp_path / "cjio.city.json"
    out.write_text(json.dumps(cm.j))
    assert validate(out) == []
    again = json.loads(out.read_text())
    (g,) = _lod3(again, "S")
    assert _opening_area(again, g, "Window") == pytest.approx(3.0, abs=1e-3)


def test_cityjson_lib_round_trip(tmp_path):
    import cityjson_lib

    model, facades, _ = chain_model()
    ops = [Opening("C/0", "window", rectangle_uv(1.5, 1.0, 4.5, 2.5)), Opening("C/0", "door", rectangle_uv(5.5, 0.0, 6.6, 2.2))]
    path = write_lod3(model, facades, ops, tmp_path / "lod3.city.json")
    cm = cityjson_lib.CityModel.parse_document_bytes(path.read_bytes())
    assert cm.cityobject_ids() == ["C"]
    back = json.loads(cm.serialize_document_bytes())
    assert validate(back) == []
    (g,) = _lod3(back, "C")
    assert _opening_area(back, g, "Window") == pytest.approx(4.5, abs=2e-3)


# --------------------------------------------------------------------------- real files


def _grid_openings(f, rng):
    (u0, u1), (v0, v1) = f.u_range, f.v_range
    if u1 - u0 < 1.5 or v1 - v0 < 2.5:
        return []
    nx = int((u1 - u0) // 2.5)
    ops = []
    for i in range(nx):
        uc = u0 + (i + 0.5) * (u1 - u0) / nx
        for vb in np.arange(0.9, v1 - v0 - 1.2, 3.0):
            ops.append(Opening(f.facade_id, "window", rectangle_uv(uc - 0.6, vb, uc + 0.6, vb + 1.4), score=float(rng.random())))
    ops.append(Opening(f.facade_id, "door", rectangle_uv(u0 + 0.3, 0.01, u0 + 1.2, 2.1), panorama_id="p", captured_at="2020-01-01"))
    ops.append(Opening(f.facade_id, "window", rectangle_uv(u1 - 0.5, 1.0, u1 + 0.5, 2.0)))  # crosses the edge
    return ops


@pytest.mark.data
@pytest.mark.parametrize(
    "name",
    [
        "duckdb_3dbag_delft_v2/delft_subset.city.jsonl",
        "cjio_tests/multi_lod.json",
        "citybuf_3dbag_v2/one_feature.city.jsonl",
        "../amsterdam/kattenburg_0363100012143961.city.json",
    ],
)
def test_real_models_lod3_validates(shared_data, name, tmp_path):
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.reader import load_city_model

    model = load_city_model(shared_data / "cityjson" / name)
    facades = extract_facades(model)
    rng = np.random.default_rng(7)
    ops = [o for f in facades for o in _grid_openings(f, rng)]
    assert len(ops) > 5
    suffix = ".city.jsonl" if name.endswith("jsonl") else ".city.json"
    path = write_lod3(model, facades, ops, tmp_path / f"out{suffix}", provenance={"test": name})
    errors = validate(path)
    assert errors == [], [str(e) for e in errors[:5]]
    back = load_city_model(path)
    assert set(back.city_objects) == set(model.city_objects)
    doc = json.loads(path.read_text()) if suffix == ".city.json" else None
    if doc is not None:
        n3 = sum(1 for o in doc["CityObjects"].values() for g in o.get("geometry", []) if g["lod"] == "3.0")
        assert n3 == len({(r.object_id, r.geometry_index) for f in facades for r in f.surfaces})
        won = sum(o.get("attributes", {}).get("facadex_window_count", 0) for o in doc["CityObjects"].values() if o["type"] == "Building")
        assert 0.6 * sum(o.kind == "window" for o in ops) <= won <= sum(o.kind == "window" for o in ops)


@pytest.mark.data
def test_real_11_tile_adds_no_errors(shared_data):
    """A CityJSON 1.1 3DBAG tile: the LOD3 geometries are valid, and the upgraded source
    keeps exactly the errors it had (none of them added by the writer)."""
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.reader import load_city_model

    model = load_city_model(shared_data / "cityjson" / "cjdb_3dbag_v2021" / "5870_ext.jsonl")
    facades = extract_facades(model)
    rng = np.random.default_rng(3)
    ops = [o for f in facades[:150] for o in _grid_openings(f, rng)]
    doc = build_lod3_document(model, facades[:150], ops)
    errors = validate(doc, schema=False)
    assert errors == [], [str(e) for e in errors[:5]]
    schema_errors = validate(doc, geometry=False)
    # the source's own "BuildingZ" object (no "+": not CityJSON) is the only schema error
    assert {e.message for e in schema_errors} == {"unknown city object type 'BuildingZ'"}


# --------------------------------------------------------------------------- more cases


def test_door_on_sloping_ground_becomes_a_notch():
    """The ground rises 0.3 m along the south wall; a door whose sill is 2 cm above the
    ground *at the door* (but 0.2 m above the façade's lowest point) is a notch."""
    model, _facades = box_model()
    raised = model.vertices.copy()
    raised[[1, 2], 2] += 0.3  # (10, 0, 0) and (10, 8, 0) go up 0.3 m
    model = dataclasses.replace(model, vertices=raised)  # a new model: its local vertices are computed anew
    south = _facade(model, "B/0", "B", [_segment(model, [SurfaceRef("B-0", 0, (0, 2))], (0, -1, 0))])
    ops = [Opening("B/0", "door", rectangle_uv(6, 0.2, 7, 2.4)), Opening("B/0", "window", rectangle_uv(2, 0.5, 3, 1.5))]
    doc = build_lod3_document(model, [south], ops)
    assert validate(doc) == []
    (g,) = _lod3(doc, "B-0")
    V = _decoded(doc) - ORIGIN
    ground = next(rings for rings, so in _surfaces(g) if so and so["type"] == "GroundSurface")[0]
    gz = {tuple(np.round(V[i][:2], 3)): V[i][2] for i in ground}
    assert gz[(6.0, 0.0)] == pytest.approx(0.18, abs=1e-3) and gz[(7.0, 0.0)] == pytest.approx(0.21, abs=1e-3)
    # the door reaches down to the ground: 1 m wide, from the sloping ground to 2.4 m
    assert _opening_area(doc, g, "Door") == pytest.approx(2.4 - 0.195, abs=2e-3)
    # the window stays a hole (the ground is untouched there)
    assert (2.0, 0.0) not in gz
    walls = [rings for rings, so in _surfaces(g) if so and so.get("children")]
    assert [len(w) for w in walls] == [2]
    # ground z = 0.03 x under a flat roof at 6 m: 8 m x (60 - 1.5) m²
    assert _shell_volume(doc, g) == pytest.approx(8 * (60 - 1.5), abs=2e-3)


@pytest.mark.parametrize(
    "breakage, rule",
    [
        ("flip", "opening_orientation"),
        ("no_hole", "opening_without_hole"),
        ("drop_surface", "missing_opening_surface"),
        ("off_plane", "opening_not_coplanar"),
        ("outside", "opening_outside_parent"),
        ("bad_type", "semantic_type"),
        ("bad_lod", "lod"),
    ],
)
def test_broken_writer_output_is_caught(breakage, rule):
    model, facades = split_model()
    doc = build_lod3_document(model, facades, [Opening("S/2", "window", rectangle_uv(2, 1, 4, 2.0))])
    assert validate(doc) == []
    g = _lod3(doc, "S")[0]
    shell = g["boundaries"][0]
    values = g["semantics"]["values"][0]
    sems = g["semantics"]["surfaces"]
    w = next(i for i, v in enumerate(values) if v is not None and sems[v]["type"] == "Window")
    wall = next(i for i, rings in enumerate(shell) if len(rings) > 1)
    if breakage == "flip":
        shell[w][0].reverse()
    elif breakage == "no_hole":
        del shell[wall][1:]
    elif breakage == "drop_surface":
        del shell[w]
        del values[w]
    elif breakage in ("off_plane", "outside"):
        shift = np.array([0, 300, 0]) if breakage == "off_plane" else np.array([-30000, 0, 0])
        ids = []
        for i in shell[w][0]:
            doc["vertices"].append((np.asarray(doc["vertices"][i]) + shift).tolist())
            ids.append(len(doc["vertices"]) - 1)
        shell[w][0] = ids
    elif breakage == "bad_type":
        sems[values[w]]["type"] = "TrafficArea"
    elif breakage == "bad_lod":
        g["lod"] = "3.7"
    errors = validate(doc)
    named = [e for e in errors if e.rule == rule]
    assert named, [str(e) for e in errors]
    assert all(e.object_id == "S" for e in named)


def test_multisurface_source_and_inside_out_source():
    # the same box as a MultiSurface (as in the Amsterdam conversion)
    model, facades = box_model()
    g = model.city_objects["B-0"]["geometry"][0]
    g["type"] = "MultiSurface"
    g["boundaries"] = g["boundaries"][0]
    g["semantics"]["values"] = g["semantics"]["values"][0]
    facades = [
        Facade(f.facade_id, f.building_id, f.object_ids, f.lod,
               tuple(FacadeSegment(s.origin, s.u_axis, s.v_axis, s.normal, s.u_start, s.u_end,
                                   tuple(SurfaceRef(r.object_id, r.geometry_index, r.path[1:]) for r in s.surfaces))
                     for s in f.segments), f.polygon_uv)
        for f in facades
    ]
    ops = [Opening("B/0", "window", rectangle_uv(3, 1, 5, 2.5)), Opening("B/0", "door", rectangle_uv(6, 0.0, 7, 2.2))]
    doc = build_lod3_document(model, facades, ops)
    assert validate(doc) == []
    g3 = _lod3(doc, "B-0")[0]
    assert g3["type"] == "MultiSurface"
    kinds = [doc_s["type"] for doc_s in g3["semantics"]["surfaces"]]
    assert kinds.count("Window") == 1 and kinds.count("Door") == 1

    # an inside-out source (every ring reversed): the LOD3 copy is inside out the same
    # way, and nothing else is wrong with it
    model, facades = box_model()
    for surface in model.city_objects["B-0"]["geometry"][0]["boundaries"][0]:
        for ring in surface:
            ring.reverse()
    doc = build_lod3_document(model, facades, ops)
    errors = validate(doc)
    assert {(e.geometry_index, e.rule) for e in errors} == {(0, "shell_wrong_orientation"), (1, "shell_wrong_orientation")}


def test_arched_window_polygon():
    """A non-rectangular opening (a round-arched window, 12 segments on the arch)."""
    model, facades = box_model()
    t = np.linspace(0.0, np.pi, 13)
    arch = np.c_[4.0 + 0.6 * np.cos(t), 2.5 + 0.6 * np.sin(t)]
    poly = np.vstack([[[3.4, 1.0], [4.6, 1.0]], arch])  # CCW: bottom edge, then the arch
    doc = build_lod3_document(model, facades, [Opening("B/0", "window", poly)])
    assert validate(doc) == []
    (g,) = _lod3(doc, "B-0")
    expected = Polygon(poly).area
    assert _opening_area(doc, g, "Window") == pytest.approx(expected, abs=1e-3)
    assert doc["CityObjects"]["B"]["attributes"]["facadex_wwr_by_facade"]["B/0"] == pytest.approx(expected / 60, abs=1e-4)


@pytest.mark.parametrize("second, kind", [
    ((5.0, 1.0, 7.0, 2.5), "window"),  # shares the first one's right edge (a split at a mullion)
    ((4.99, 1.2, 7.0, 2.3), "window"),  # overlaps it by 1 cm
    ((5.008, 1.0, 7.0, 2.5), "window"),  # 8 mm from it (would have been snapped onto it)
    ((5.0, 0.0, 6.0, 2.2), "door"),  # a door at the ground against the window's edge
])
def test_touching_openings_stay_separate(second, kind):
    """Openings that touch or nearly touch each other are both written, a 2 cm wall strip
    apart, and read back as two openings (the pipeline's valley split makes such pairs;
    sharing an edge, they read back as one and the benchmark counted one as lost)."""
    from facadex.evaluate.metrics import read_lod3_openings

    model, facades = box_model()
    ops = [
        Opening("B/0", "window", rectangle_uv(3, 1, 5, 2.5), score=0.9),
        Opening("B/0", kind, rectangle_uv(*second), score=0.5),
    ]
    doc = build_lod3_document(model, facades, ops)
    assert validate(doc) == []
    (g,) = _lod3(doc, "B-0")
    assert _shell_volume(doc, g) == pytest.approx(480.0, abs=1e-3)
    assert doc["CityObjects"]["B"]["attributes"]["facadex_openings_dropped"] == 0
    _u0, v0, u1, v1 = second
    # the first keeps all of itself; the second loses what is left of u = 5.02
    want_second = (u1 - 5.02) * (v1 - v0)
    if kind == "window":
        assert _opening_area(doc, g, "Window") == pytest.approx(3.0 + want_second, abs=2e-3)
    else:
        assert _opening_area(doc, g, "Window") == pytest.approx(3.0, abs=1e-3)
        # only where it runs along the window (v 0.98..2.2) does the door give up 2 cm
        assert _opening_area(doc, g, "Door") == pytest.approx(2.2 - 0.02 * (2.2 - 0.98), abs=2e-3)
    ids = sorted(so["facadex_opening_id"] for _, so in _surfaces(g) if so and so["type"] in ("Window", "Door"))
    assert ids == ["B/0#0", "B/0#1"]
    # the gap between them is wall, 2 cm wide
    V = _decoded(doc) - ORIGIN
    polys = [Polygon(V[rings[0]][:, [0, 2]]) for rings, so in _surfaces(g) if so and so["type"] in ("Window", "Door")]
    assert polys[0].distance(polys[1]) == pytest.approx(0.02, abs=1.5e-3)
    _, back, _ = read_lod3_openings(model_from_doc(doc))
    assert len(back) == 2


def model_from_doc(doc):
    import os
    import tempfile

    from facadex.citymodel.reader import load_city_model

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "x.city.json")
        with open(path, "w") as fh:
            json.dump(doc, fh)
        return load_city_model(path)


def _pair_case(which):
    if which == "slanted-bottom":
        # the first window's bottom corner at u = 8 snaps onto the ground, the one at 7.12 is
        # exactly 2 cm up and stays: the second one's cut corner lands a hair above the ground
        model, facades = box_model()
        ops = [Opening("B/1", "window", rectangle_uv(7.12, 0.02, 8.22, 1.53), score=0.5),
               Opening("B/1", "window", rectangle_uv(5.83, -0.11, 7.81, 1.85), score=0.1)]
        # 5.83..7.10 full height, plus 7.10..7.81 above the first one's strip (v > 1.55)
        want = (7.10 - 5.83) * 1.85 + (7.81 - 7.10) * (1.85 - 1.55)
    else:
        # two doors meeting on the seam of two wall pieces (u = 4): the cut must not be
        # snapped back onto the seam
        model, facades = split_model()
        ops = [Opening("S/1", "door", rectangle_uv(3.28, 0.02, 4.0, 0.87), score=0.7),
               Opening("S/1", "door", rectangle_uv(4.0, -0.1, 5.32, 1.83), score=0.1)]
        # 4.02..5.32 below the first door's strip (v < 0.89), 4.0..5.32 above it
        want = (5.32 - 4.02) * 0.89 + (5.32 - 4.0) * (1.83 - 0.89)
    return model, facades, ops, want


@pytest.mark.parametrize("which", ["slanted-bottom", "on-a-seam"])
def test_gap_between_openings_at_wall_edges_validates(which):
    """The 2 cm strip between two openings at a wall edge or a seam of wall pieces keeps
    the output valid (corners of the cut a hair off the edge go onto it; corners 2 cm off
    stay, so the strip is not snapped away)."""
    model, facades, ops, want = _pair_case(which)
    doc = build_lod3_document(model, facades, ops)
    assert validate(doc) == []
    oid = "B-0" if which == "slanted-bottom" else "S"
    (g,) = _lod3(doc, oid)
    assert _shell_volume(doc, g) == pytest.approx(480.0, abs=1e-3)
    V = _decoded(doc) - ORIGIN
    by_id: dict = {}
    for rings, so in _surfaces(g):
        if so and so["type"] in ("Window", "Door"):
            by_id.setdefault(so["facadex_opening_id"], []).append(Polygon(V[rings[0]][:, [1, 2]]))
    first, second = (shapely.union_all(by_id[k]) for k in sorted(by_id))
    assert sorted(by_id) == [f"{ops[0].facade_id}#0", f"{ops[0].facade_id}#1"]
    assert first.distance(second) == pytest.approx(0.02, abs=1.5e-3)
    assert second.area == pytest.approx(want, abs=3e-3)


def _arched(u0, v0, u1, v1, n=13):
    """A rectangle u0..u1 x v0..v1 with a half-circle on top (n points on the arc)."""
    t = np.linspace(0, np.pi, n)
    arc = np.stack([(u0 + u1) / 2 + (u1 - u0) / 2 * np.cos(t), v1 + (u1 - u0) / 2 * np.sin(t)], axis=1)
    return np.vstack([[[u0, v0], [u1, v0]], arc])


def test_gap_around_an_arched_door_leaves_no_spike():
    """An arched window overlapping an arched door is cut back around the door's arch;
    where the cut grazes the window's own side it would leave a spike under a millimetre
    wide (folded by welding: the ring touched itself). Both are written, 2 cm apart."""
    model, facades = box_model()
    ops = [Opening("B/0", "door", _arched(7.51, 0.02, 8.1, 1.53), score=0.9),
           Opening("B/0", "window", _arched(6.4, 0.0, 8.11, 1.94), score=0.4)]
    doc = build_lod3_document(model, facades, ops)
    assert validate(doc) == []
    (g,) = _lod3(doc, "B-0")
    assert _shell_volume(doc, g) == pytest.approx(480.0, abs=1e-3)
    V = _decoded(doc) - ORIGIN
    by_kind = {so["type"]: Polygon(V[rings[0]][:, [0, 2]]) for rings, so in _surfaces(g) if so and so["type"] in ("Window", "Door")}
    door, window = by_kind["Door"], by_kind["Window"]
    assert door.area == pytest.approx(Polygon(_arched(7.51, 0.0, 8.1, 1.53)).area, abs=2e-3)  # whole, down to the ground
    assert door.distance(window) == pytest.approx(0.02, abs=1.5e-3)
    # the window keeps what lies 2 cm or more from the door
    want = Polygon(_arched(6.4, 0.0, 8.11, 1.94)).difference(door.buffer(0.02, join_style="mitre")).area
    assert window.area == pytest.approx(want, rel=0.01)


def test_a_facade_geos_cannot_overlay_is_reported_not_dropped_silently(monkeypatch):
    """GEOS failing on one façade: that façade keeps its wall uncut, its openings count as
    dropped and ``facadex_openings_not_cut`` names it; the other façades are cut as usual."""
    real = lod3._place_openings

    def failing(pieces, openings, opts):
        if any(p.ref.path == (0, 2) for p in pieces):  # the south wall, façade B/0
            raise shapely.errors.GEOSException("TopologyException: side location conflict")
        return real(pieces, openings, opts)

    monkeypatch.setattr(lod3, "_place_openings", failing)
    model, facades = box_model()
    ops = [Opening("B/0", "window", rectangle_uv(3, 1, 5, 2.5)), Opening("B/0", "door", rectangle_uv(6, 0, 7, 2.2)),
           Opening("B/1", "window", rectangle_uv(3, 1, 5, 2.5))]
    doc = build_lod3_document(model, facades, ops)
    assert validate(doc) == []
    for oid in ("B", "B-0"):
        a = doc["CityObjects"][oid]["attributes"]
        assert set(a["facadex_openings_not_cut"]) == {"B/0"}
        assert "GEOS" in a["facadex_openings_not_cut"]["B/0"] and "2 openings not cut" in a["facadex_openings_not_cut"]["B/0"]
        assert a["facadex_openings_dropped"] == 2
        assert a["facadex_window_count"] == 1 and a["facadex_door_count"] == 0
    (g,) = _lod3(doc, "B-0")
    assert _opening_area(doc, g, "Window") == pytest.approx(3.0, abs=1e-3)  # B/1's window only
    south = g["boundaries"][0][2]
    assert south == model.city_objects["B-0"]["geometry"][0]["boundaries"][0][2]  # uncut
    assert _shell_volume(doc, g) == pytest.approx(480.0, abs=1e-3)


# --------------------------------------------------------------------------- streamed writing


def _box_buildings(boxes):
    """Boxes ``(name, (x0, y0, x1, y1, height))``, each with its own vertices and a Building
    + BuildingPart, in the given order; the south façade of each, in the same order."""
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    V, objects = [], {}
    for name, (x0, y0, x1, y1, h) in boxes:
        k = len(V)
        V += [[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, h], [x1, y0, h], [x1, y1, h], [x0, y1, h]]
        solid = {"type": "Solid", "lod": "2.2", "boundaries": [[[[k + i for i in f]] for f in faces]],
                 "semantics": {"surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
                               "values": [[0, 1, 2, 2, 2, 2]]}}
        objects[name] = {"type": "Building", "children": [f"{name}-0"]}
        objects[f"{name}-0"] = {"type": "BuildingPart", "parents": [name], "geometry": [solid]}
    model = _model(V, objects)
    model.feature_roots[:] = [[b, f"{b}-0"] for b, _ in boxes]
    facades = [_facade(model, f"{b}/0", b, [_segment(model, [SurfaceRef(f"{b}-0", 0, (0, 2))], (0, -1, 0))])
               for b, _ in boxes]
    return model, facades


def terrace_model():
    """Two boxes side by side, "A" (x 0…10) then "B" (x 10…20), each with its own copy of
    the vertices of the party wall (welded on the output grid, as 3DBAG's neighbours are),
    and a Building + BuildingPart each; the south façade of each, in document order."""
    return _box_buildings([("A", (0.0, 0, 10.0, 8, 6)), ("B", (10.0, 0, 20.0, 8, 6))])


def _terrace_openings():
    # B's window ends 1 cm from the party wall: snapped onto it, it puts two new vertices on
    # the shared edge x = 10, which A (written before B's façade is cut) must carry too
    return [Opening("A/0", "window", rectangle_uv(2, 2, 4, 4)), Opening("B/0", "window", rectangle_uv(0.01, 2, 2, 4)),
            Opening("B/0", "door", rectangle_uv(5, 0.01, 6, 2.2))]


def t_junction_model():
    """A box "A" (x 0…10, y 0…8) and, first in the model, a 4 × 3 × 3 m annex "B" (x 3…7,
    y -3…0) against A's south wall, whose vertices lie on A's edges without being A's (a
    T-junction); the south façades of B then A, in document order."""
    return _box_buildings([("B", (3, -3, 7, 0, 3)), ("A", (0, 0, 10, 8, 6))])


def _t_junction_openings():
    # A's doors stand on its ground edge, which runs under B's north wall: their corners at
    # x 3 and 7 are B's vertices, those at x 5 and 5.5 go into B's ground ring, which is
    # made before A's façade is cut
    return [Opening("B/0", "window", rectangle_uv(1, 1, 2, 2)),
            Opening("A/0", "door", rectangle_uv(3, 0, 5, 2.2)), Opening("A/0", "door", rectangle_uv(5.5, 0, 7, 2.2))]


#: SHA-256 of the files the writer made before it streamed (main at 81bf69e, which built the
#: whole document, then one string of it): the streamed files are the same bytes
BEFORE_STREAMING = {
    ("street", ".city.json"): "6e1e3fa36e237117dcb679571b6851e3e748b58b0094b33b7c11d5ad2bdaccc9",
    ("street", ".city.jsonl"): "67097406f96dde5eaa18945adaa77106a5b33fd633ad54e88cc1130b9555bae4",
    ("street reversed", ".city.json"): "5cf66c37f4d41b0dd08e5d6dc46c6d34204a86714c44dd5d35cfea027a778c03",
    ("street reversed", ".city.jsonl"): "84c37d4053129b9e5f39157ad87024a009cdec587dc8ebbf901b7f1ad8720d67",
    ("terrace", ".city.json"): "81e9562ba0b2a798cb132160078463e2db4b5b78f43497ea1612f611862559de",
    ("terrace", ".city.jsonl"): "65de4d64382e03c1c11e2230b3b7bf05549ea0ab96f63fa173a0cbf5fec7631f",
    ("terrace reversed", ".city.json"): "b75383f09889ae94b52ed4725e8375916dd82e8517c5617b3674044f4592a7b5",
    ("terrace reversed", ".city.jsonl"): "891704769d031bdcb969dcaa5c06cd95611e0573aca06666b5cfdd1579f7c286",
    ("t-junction", ".city.json"): "be2eff20de0e38e5bd9af720239c156b2bce8dc1335d08f78eeb7fed1b8908dc",
    ("t-junction", ".city.jsonl"): "804627b99f726514838bb10041f26116b5eb200c11d38038fabf947c028acf24",
    ("t-junction reversed", ".city.json"): "0f9c88389c8c07dd82912d1ebafed87637b03a0e861df2f12298ef54f2ec760c",
    ("t-junction reversed", ".city.jsonl"): "37567904a9ca87851c1f22130dbd2e34ddc639aa715b369e1df0a91279037986",
}


@pytest.mark.parametrize("suffix", [".city.json", ".city.jsonl"])
@pytest.mark.parametrize("case", ["street", "street reversed", "street, run provenance", "terrace", "terrace reversed",
                                  "t-junction", "t-junction reversed"])
def test_the_streamed_file_holds_the_bytes_of_the_whole_document(case, suffix, tmp_path):
    import hashlib

    from facadex.synthetic.street import make_street

    if case.startswith("street"):
        s = make_street(3, 6, kind="mixed")
        model, facades, ops, kw = s.model, list(s.facades), list(s.openings), {"provenance": {"detector": "truth"}}
    elif case.startswith("terrace"):
        (model, facades), ops, kw = terrace_model(), _terrace_openings(), {}
    else:
        (model, facades), ops, kw = t_junction_model(), _t_junction_openings(), {}
    if case.endswith("reversed"):  # façades in another order than the objects: all cut before the first
        facades = facades[::-1]
        kw = {}
    if case.endswith("run provenance"):  # lists and dicts every object holds, shared with the caller
        kw = {"provenance": {"panoramas": sorted({o.panorama_id for o in ops if o.panorama_id}) + ["ü/é"],
                             "captured": ["2020-05-01"], "options": {"px_per_m": 20.0}, "detector": "truth"}}
    before = json.dumps(model.document)
    path = write_lod3(model, facades, ops, tmp_path / f"out{suffix}", **kw)
    assert json.dumps(model.document) == before  # the streamed objects share the model's members, unchanged
    doc = build_lod3_document(model, facades, ops, **kw)
    whole = (json.dumps(doc, separators=(",", ":")) if suffix == ".city.json"
             else "\n".join(lod3.to_cityjsonseq_lines(doc, model)) + "\n")
    assert path.read_text() == whole
    if (case, suffix) in BEFORE_STREAMING:
        assert hashlib.sha256(path.read_bytes()).hexdigest() == BEFORE_STREAMING[(case, suffix)]
    assert validate(path) == []


@pytest.mark.parametrize("chunk", [1, 8192])
def test_an_annex_waits_for_the_facade_its_vertices_lie_on(chunk, monkeypatch):
    # B's vertices lie on A's ground edge (not welded to A's): B-0 is made once A/0 is cut
    monkeypatch.setattr(lod3, "_NEAR_CHUNK", chunk)
    model, facades = t_junction_model()
    asm = lod3._Lod3Assembly(model, facades, _t_junction_openings(), lod="3.0", provenance=None,
                             facade_attributes=None, opts=lod3.CutOptions())
    assert asm.need == {"B": 0, "B-0": 1, "A": 1, "A-0": 1}
    doc = build_lod3_document(model, facades, _t_junction_openings())
    (g,) = _lod3(doc, "B-0")
    ground = g["boundaries"][0][0][0]
    V = np.asarray(doc["vertices"]) * 0.001 + doc["transform"]["translate"] - np.asarray(model.origin)
    assert [tuple(np.round(V[i], 3)) for i in ground] == [(3, -3, 0), (3, 0, 0), (5, 0, 0), (5.5, 0, 0), (7, 0, 0), (7, -3, 0)]


def test_a_facade_id_given_twice_is_refused(tmp_path):
    model, facades = terrace_model()
    twice = [facades[0], facades[1], facades[0]]
    with pytest.raises(InputError, match="'A/0'"):
        build_lod3_document(model, twice, _terrace_openings())
    with pytest.raises(InputError, match="given more than once"):
        write_lod3(model, twice, _terrace_openings(), tmp_path / "out.city.json")
    assert not (tmp_path / "out.city.json").exists()


def test_a_neighbour_carries_the_vertices_a_later_facade_puts_on_their_shared_edge():
    model, facades = terrace_model()
    cut_when_made = {}
    real = lod3._Lod3Assembly.objects

    def watched(self):
        for oid, obj in real(self):
            cut_when_made[oid] = self.cut_count
            yield oid, obj

    lod3._Lod3Assembly.objects = watched
    try:
        doc = build_lod3_document(model, facades, _terrace_openings())
    finally:
        lod3._Lod3Assembly.objects = real
    # A shares the party wall's (welded) vertices with B: it waits for B's façade
    assert cut_when_made == {"A": 1, "A-0": 2, "B": 2, "B-0": 2}
    V = np.asarray(doc["vertices"]) * lod3.SCALE + np.asarray(doc["transform"]["translate"]) - ORIGIN
    a_rings = [r for g in doc["CityObjects"]["A-0"]["geometry"] if g["lod"] == "3.0"
               for shell in g["boundaries"] for surface in shell for r in surface]
    on_edge = {tuple(np.round(V[i], 3)) for r in a_rings for i in r if abs(V[i][0] - 10) < 1e-6 and V[i][1] == 0}
    assert on_edge == {(10.0, 0.0, 0.0), (10.0, 0.0, 2.0), (10.0, 0.0, 4.0), (10.0, 0.0, 6.0)}
    assert validate(doc) == []


def test_a_street_is_written_a_building_or_two_at_a_time():
    from facadex.synthetic.street import make_street

    s = make_street(3, 6, kind="mixed")
    held = []
    edges_added: set = set()
    real = lod3._Lod3Assembly.objects
    assemblies = []

    def watched(self):
        assemblies.append(self)
        for oid, obj in real(self):
            held.append((len(self.placed), sum(len(v) for v in self.geometries.values()), len(self.edges.chains)))
            edges_added.update(self.edges.chains)
            yield oid, obj

    lod3._Lod3Assembly.objects = watched
    try:
        build_lod3_document(s.model, list(s.facades), list(s.openings))
    finally:
        lod3._Lod3Assembly.objects = real
    per_building = max(sum(f.building_id == b for f in s.facades) for b in {f.building_id for f in s.facades})
    assert len(held) == len(s.model.city_objects) >= 6
    # a terraced building waits for its neighbour's façades (they share the party wall's
    # vertices), never for more: two buildings' façades and LOD3 geometries at a time
    assert max(p for p, _, _ in held) <= 2 * per_building and max(g for _, g, _ in held) <= 2
    # and the new vertices on source edges go with the last object that can take them
    # (the bytes are pinned by the streaming test): 6 edges in all, at most 3 held
    assert len(edges_added) == 6 and max(e for _, _, e in held) == 3
    edges = assemblies[0].edges
    assert (edges.chains, edges.ts, edges.at, edges.rank, dict(edges.of_vertex), edges.adders) == ({},) * 6


def test_the_writer_welds_on_one_vertex_grid(monkeypatch):
    model, facades = terrace_model()
    made = []
    real = lod3.GridVertices.__init__

    def counted(self, *a, **k):
        made.append(len(a[0]))
        real(self, *a, **k)

    monkeypatch.setattr(lod3.GridVertices, "__init__", counted)
    doc = build_lod3_document(model, facades, _terrace_openings())  # cut here, not precut
    assert made == [len(model.vertices)] and validate(doc) == []


def test_precut_of_is_asked_once_per_building_and_gives_the_same_document():
    model, facades = terrace_model()
    ops = _terrace_openings()
    records = lod3.cut_facades(model, facades, ops)
    asked = []

    def of(building_id):
        asked.append(building_id)
        return {k: v for k, v in records.items() if k.startswith(building_id + "/")}

    assert build_lod3_document(model, facades, ops, precut_of=of) == build_lod3_document(model, facades, ops)
    assert asked == ["A", "B"]
