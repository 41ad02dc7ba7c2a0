"""LOD1 blocks from footprints and façade quads: orientation, closure, validity, footprints."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from facadex.citymodel.blocks import (
    BLOCK_LOD,
    DEFAULT_DEPTH_M,
    blocks_document,
    blocks_from_outlines,
    footprint_from_quads,
    solid_from_footprint,
)
from facadex.citymodel.facades import extract_facades
from facadex.citymodel.reader import load_city_model_from_dict
from facadex.citymodel.validate import validate
from facadex.errors import GeometryError, InputError


def quad(a, b, z0=0.0, z1=10.0):
    """A façade quad in the layout of facade_outlines.json: top a, top b, bottom b, bottom a."""
    (ax, ay), (bx, by) = a, b
    return [[ax, ay, z1], [bx, by, z1], [bx, by, z0], [ax, ay, z0]]


def newell(points: np.ndarray) -> np.ndarray:
    """Area vector of a planar ring (right-hand rule)."""
    p, q = points, np.roll(points, -1, axis=0)
    return 0.5 * np.cross(p, q).sum(axis=0)


def surfaces(vertices, shell):
    """Each surface's outer ring points and its area vector."""
    return [(vertices[s[0]], newell(vertices[s[0]])) for s in shell[0]]


def signed_volume(vertices, shell) -> float:
    """Divergence theorem over the shell's rings (outer minus holes); > 0 when outward."""
    vol = 0.0
    for s in shell[0]:
        for ring in s:
            p = vertices[ring]
            vol += np.einsum("ij,ij->", p[:1].repeat(len(p) - 2, 0), np.cross(p[1:-1], p[2:])) / 6.0
    return vol


# ----------------------------------------------------------------------------- solid_from_footprint


def test_box_surfaces_point_outward_and_shell_is_closed():
    v, shell, values = solid_from_footprint([(0, 0), (4, 0), (4, 3), (0, 3)], 2.0, 12.0)
    assert values == [[0, 1, 2, 2, 2, 2]]
    centre = np.array([2.0, 1.5, 7.0])
    expected = {0: (0, 0, -12.0), 1: (0, 0, 12.0)}  # ground, roof area vectors (4 × 3 m)
    for k, (pts, a) in enumerate(surfaces(v, shell)):
        assert np.dot(a, pts.mean(axis=0) - centre) > 0  # outward
        if k in expected:
            np.testing.assert_allclose(a, expected[k], atol=1e-9)
    walls = [np.linalg.norm(a) for _, a in surfaces(v, shell)[2:]]
    np.testing.assert_allclose(sorted(walls), [30.0, 30.0, 40.0, 40.0])
    # every directed edge appears once, and its reverse once: closed, consistently oriented
    edges = [(r[i], r[(i + 1) % len(r)]) for s in shell[0] for r in s for i in range(len(r))]
    assert len(edges) == len(set(edges)) == 2 * 4 + 4 * 4
    assert all((b, a) in set(edges) for a, b in edges)
    assert signed_volume(v, shell) == pytest.approx(4 * 3 * 10)


def test_clockwise_input_is_normalised():
    ccw = solid_from_footprint([(0, 0), (4, 0), (4, 3), (0, 3)], 0.0, 5.0)
    cw = solid_from_footprint([(0, 3), (4, 3), (4, 0), (0, 0)], 0.0, 5.0)
    assert signed_volume(cw[0], cw[1]) == pytest.approx(signed_volume(ccw[0], ccw[1])) == pytest.approx(60.0)
    np.testing.assert_allclose(surfaces(*cw[:2])[1][1], (0, 0, 12.0))  # roof faces up


def test_courtyard_walls_face_the_courtyard():
    outer = [(0, 0), (20, 0), (20, 20), (0, 20)]
    hole = [(5, 5), (15, 5), (15, 15), (5, 15)]
    v, shell, values = solid_from_footprint(Polygon(outer, [hole]), 0.0, 9.0)
    assert len(shell[0][0]) == 2 and len(shell[0][1]) == 2  # ground and roof keep the hole
    assert len(values[0]) == 2 + 8
    court_walls = [s for s in shell[0][2:] if np.all(np.abs(v[s[0]][:, :2] - 10).max(axis=1) <= 5 + 1e-9)]
    assert len(court_walls) == 4
    for s in court_walls:
        pts = v[s[0]]
        assert np.dot(newell(pts)[:2], np.array([10.0, 10.0]) - pts[:, :2].mean(axis=0)) > 0
    assert signed_volume(v, shell) == pytest.approx((400 - 100) * 9.0)
    doc = blocks_document({"b": (Polygon(outer, [hole]), 0.0, 9.0)})
    assert validate(doc) == []


@pytest.mark.parametrize("bad", [[(0, 0), (1, 1), (2, 2)], [(0, 0), (2, 2), (2, 0), (0, 2)]])
def test_degenerate_or_crossing_footprints_raise(bad):
    with pytest.raises(GeometryError):
        solid_from_footprint(bad, 0.0, 3.0)


def test_height_must_be_positive():
    with pytest.raises(GeometryError, match="above"):
        solid_from_footprint([(0, 0), (1, 0), (1, 1)], 3.0, 3.0)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(3, 12), seed=st.integers(0, 2**31 - 1), height=st.floats(1.0, 80.0))
def test_star_footprints_make_valid_solids_of_the_right_volume(n, seed, height):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    ang = ang[np.diff(np.r_[ang, ang[0] + 2 * np.pi]) > 0.05]
    if len(ang) < 3:
        return
    r = rng.uniform(5.0, 30.0, len(ang))
    pts = np.column_stack([r * np.cos(ang), r * np.sin(ang)]) + [121000.0, 487000.0]
    poly = Polygon(pts)
    if not poly.is_valid or poly.area < 1.0:
        return
    v, shell, _ = solid_from_footprint(poly, 1.0, 1.0 + height)
    assert signed_volume(v - v.mean(axis=0), shell) == pytest.approx(poly.area * height, rel=1e-6)
    assert validate(blocks_document({"b": (poly, 1.0, 1.0 + height)}), schema=False) == []


# ----------------------------------------------------------------------------- footprint_from_quads


def test_single_quad_goes_away_from_the_camera():
    q = quad((0, 0), (10, 0))
    south = footprint_from_quads([q], camera_xy=(5, -20), depth_m=8)
    north = footprint_from_quads([q], camera_xy=(5, 20), depth_m=8)
    assert south.bounds == (0.0, 0.0, 10.0, 8.0)
    assert north.bounds == (0.0, -8.0, 10.0, 0.0)
    # without a camera: behind the ring's right-hand normal. Ring top a→b (+x), then down:
    # its normal is (+x) × (−z) = +y, so the block goes to −y.
    assert footprint_from_quads([q], depth_m=8).bounds == (0.0, -8.0, 10.0, 0.0)
    assert footprint_from_quads([q]).area == pytest.approx(10 * DEFAULT_DEPTH_M)
    # the nearest of several cameras decides
    assert footprint_from_quads([q], camera_xy=[(5, 3), (500, -500)], depth_m=8).bounds == (0.0, -8.0, 10.0, 0.0)


def test_camera_on_the_facade_line_is_refused():
    with pytest.raises(InputError, match="line"):
        footprint_from_quads([quad((0, 0), (10, 0))], camera_xy=(30, 0))


def test_closed_chain_in_any_order_and_direction_is_the_outline():
    a, b, c, d = (0, 0), (12, 0), (12, 7), (0, 7)
    quads = [quad(c, b), quad(a, b), quad(d, a), quad(c, d)]  # shuffled, mixed directions
    fp = footprint_from_quads(quads, camera_xy=(100, 100))
    assert fp.geom_type == "Polygon" and fp.area == pytest.approx(84.0)
    assert fp.exterior.is_ccw


def test_corner_is_completed_to_a_parallelogram():
    fp = footprint_from_quads([quad((0, 0), (10, 0)), quad((10, 0), (13, 6))])
    assert fp.area == pytest.approx(60.0)  # |(10,0) × (3,6)|
    np.testing.assert_allclose(sorted(map(tuple, np.asarray(fp.exterior.coords)[:-1])),
                               [(0, 0), (3, 6), (10, 0), (13, 6)], atol=1e-9)


def test_open_chain_is_closed_straight():
    fp = footprint_from_quads([quad((0, 0), (10, 0)), quad((10, 0), (10, 5)), quad((10, 5), (4, 9))])
    assert fp.area == pytest.approx(Polygon([(0, 0), (10, 0), (10, 5), (4, 9)]).area)


def test_crossing_chain_is_refused():
    with pytest.raises(GeometryError, match="simple polygon"):
        footprint_from_quads([quad((0, 0), (10, 0)), quad((10, 0), (0, 5)), quad((0, 5), (10, 5))])


def test_porch_in_front_of_a_front_becomes_a_bump():
    front = quad((0, 0), (0, 40))  # a wall along y, camera to the east
    porch = quad((2, 15), (2, 25))
    fp = footprint_from_quads([front, porch], camera_xy=(80, 20), depth_m=10)
    assert fp.geom_type == "Polygon"
    assert fp.bounds == (-10.0, 0.0, 2.0, 40.0)
    assert fp.area == pytest.approx(40 * 10 + 10 * 2)


@pytest.mark.parametrize("bad, msg", [([[0, 0, 0], [1, 0, 0], [1, 1, 0]], "height"),
                                       ([[0, 0], [1, 0], [1, 1]], "x, y, z"),
                                       ([[0, 0, 5], [0, 0, 5], [0, 0, 0], [0, 0, 0]], "zero-length"),
                                       ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 0, 5]], "two bottom")])
def test_malformed_quads(bad, msg):
    with pytest.raises(InputError, match=msg):
        footprint_from_quads([bad])


# ----------------------------------------------------------------------------- documents


def outlines_doc():
    return {
        "note": "test",
        "facades": {
            "hall": {"front": quad((121000, 487000), (121000, 487030), 0.5, 20.0)},
            "corner": {"a": quad((121040, 487000), (121060, 487000), 0, 15),
                       "b": quad((121060, 487000), (121060, 487012), 0, 15)},
            "uvmapping": {},
        },
        "cameras": {"s.py": {"camera_rd": [121030.0, 487015.0, 2.0], "panorama": "p.jpg"}},
    }


def test_blocks_from_outlines_document():
    doc = blocks_from_outlines(outlines_doc(), ground_z=1.0, depth_m=9.0)
    assert doc["type"] == "CityJSON" and doc["version"] == "2.0"
    assert doc["metadata"]["referenceSystem"] == "https://www.opengis.net/def/crs/EPSG/0/7415"
    assert sorted(doc["CityObjects"]) == ["corner", "hall"]
    hall = doc["CityObjects"]["hall"]
    g = hall["geometry"][0]
    assert g["type"] == "Solid" and g["lod"] == BLOCK_LOD
    assert hall["attributes"]["measuredHeight"] == pytest.approx(19.5)
    assert hall["attributes"]["footprint_source"] == "one façade + 9 m depth"
    assert doc["CityObjects"]["corner"]["attributes"]["footprint_source"] == "corner completed"
    assert validate(doc) == []
    V = np.asarray(doc["vertices"]) * doc["transform"]["scale"] + doc["transform"]["translate"]
    idx = np.unique(np.concatenate([np.ravel(r) for s in g["boundaries"][0] for r in s]))
    np.testing.assert_allclose(V[idx].min(axis=0), [121000 - 9.0, 487000, 1.5])  # away from the camera (east)
    np.testing.assert_allclose(V[idx].max(axis=0), [121000, 487030, 21.0])


def test_blocks_read_back_as_facades_facing_the_camera():
    doc = blocks_from_outlines(outlines_doc(), ground_z=1.0, depth_m=9.0)
    model = load_city_model_from_dict(json.loads(json.dumps(doc)))
    facades = extract_facades(model)
    by_b = {}
    for f in facades:
        by_b.setdefault(f.building_id, []).append(f)
    assert len(by_b["hall"]) == 4 and len(by_b["corner"]) == 4
    front = max(by_b["hall"], key=lambda f: f.centroid_local[0])  # the quad's wall, not the block's back
    assert front.area_m2 == pytest.approx(30 * 19.5, rel=1e-3)
    n = front.normal_at(np.array([front.u_range[0] + 1.0]))[0]
    cam = np.array([121030.0, 487015.0]) - model.origin[:2]
    to_cam = cam - front.centroid_local[:2]
    assert n[:2] @ to_cam / np.linalg.norm(to_cam) > 0.99  # the camera is straight in front


def test_outlines_errors_name_the_building():
    d = outlines_doc()
    d["facades"]["bad"] = {"x": [[0, 0, 0], [1, 0, 0], [1, 1, 0]]}
    with pytest.raises(InputError, match="'bad'"):
        blocks_from_outlines(d)
    with pytest.raises(InputError, match="not in the outlines"):
        blocks_from_outlines(outlines_doc(), buildings=["hall", "nope"])
    with pytest.raises(InputError, match="crs"):
        blocks_from_outlines(outlines_doc(), crs="RD")


def test_footprint_in_pieces_gives_building_parts():
    doc = blocks_from_outlines({"two": {"a": quad((0, 0), (10, 0)), "b": quad((50, 0), (60, 0))}},
                               crs="EPSG:28992", camera_rd=(30, -30), depth_m=5)
    objs = doc["CityObjects"]
    assert objs["two"]["children"] == ["two-0", "two-1"] and objs["two"]["geometry"] == []
    assert [objs[p]["type"] for p in ("two-0", "two-1")] == ["BuildingPart"] * 2
    assert all(objs[p]["parents"] == ["two"] and objs[p]["geometry"][0]["type"] == "Solid" for p in ("two-0", "two-1"))
    assert validate(doc) == []
    facades = extract_facades(load_city_model_from_dict(doc))
    assert len(facades) == 8 and {f.building_id for f in facades} == {"two"}


def test_real_facade_outlines(shared_data):
    src = json.loads((shared_data / "amsterdam" / "facade_outlines.json").read_text())
    doc = blocks_from_outlines(src, ground_z=1.0)
    assert sorted(doc["CityObjects"]) == sorted(k for k, v in src["facades"].items() if v)
    assert validate(doc) == []
    model = load_city_model_from_dict(doc)
    facades = [f for f in extract_facades(model) if f.building_id == "paleis"]
    # the Royal Palace front faces the Dam camera (east): the largest east-facing façades
    cam = np.asarray(src["cameras"]["sample.py"]["camera_rd"][:2]) - model.origin[:2]
    east = [f for f in facades if f.normal_at(np.array([f.u_range[0] + 0.5]))[0][0] > 0.99]
    assert 3 <= len(east) <= 4  # voorgevel north and south of the stair block, and the block's front
    for f in east:
        assert cam[0] > f.centroid_local[0] + 80  # about 86-88 m in front


def test_corner_footprint_matches_the_lod2_model(shared_data):
    """Two façade quads of the Kattenburg tower, completed to a parallelogram, vs its LoD2 ground."""
    from shapely.ops import unary_union

    d = shared_data / "amsterdam"
    src = json.loads((d / "facade_outlines.json").read_text())
    fp = footprint_from_quads([np.asarray(q, float) for q in src["facades"]["pand_0363100012143961"].values()])
    model = load_city_model_from_dict(json.loads((d / "kattenburg_0363100012143961.city.json").read_text()))
    (obj,) = model.document["CityObjects"].values()
    g = obj["geometry"][0]
    kinds = [g["semantics"]["surfaces"][v]["type"] for v in g["semantics"]["values"]]
    ground = unary_union([Polygon(model.vertices[s[0]][:, :2]) for s, k in zip(g["boundaries"], kinds)
                          if k == "GroundSurface"])
    assert ground.area == pytest.approx(138.7, abs=1.0)
    assert fp.intersection(ground).area / fp.union(ground).area >= 0.95
    assert fp.hausdorff_distance(ground) <= 1.0
