"""Tests of facadex.citymodel.validate: a good LOD3 box passes; each way of breaking it is
caught with its rule named."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from facadex.citymodel.validate import ValidationError, load_cityjson_any, summarize, validate
from facadex.errors import CityModelError

# vertices in mm (transform scale 0.001): a 10 x 8 x 6 m box, a window (3..5 m x 1..2.5 m)
# in the south wall y = 0 and a door (3..4 m x 0..2.2 m) at the ground of the east wall x = 10.
BOX_VERTICES = [
    [0, 0, 0], [10000, 0, 0], [10000, 8000, 0], [0, 8000, 0],
    [0, 0, 6000], [10000, 0, 6000], [10000, 8000, 6000], [0, 8000, 6000],
    [3000, 0, 1000], [5000, 0, 1000], [5000, 0, 2500], [3000, 0, 2500],
    [10000, 3000, 0], [10000, 4000, 0], [10000, 4000, 2200], [10000, 3000, 2200],
]
WINDOW = 6  # surface index of the window in the shell
DOOR = 7


def box_lod3() -> dict:
    return {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": [0.001, 0.001, 0.001], "translate": [85000.0, 446000.0, 0.0]},
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
        "CityObjects": {
            "B1": {"type": "Building", "children": ["B1-0"]},
            "B1-0": {
                "type": "BuildingPart",
                "parents": ["B1"],
                "geometry": [
                    {
                        "type": "Solid",
                        "lod": "3.0",
                        "boundaries": [[
                            [[0, 3, 2, 13, 12, 1]],  # ground, split at the door
                            [[4, 5, 6, 7]],  # roof
                            [[0, 1, 5, 4], [8, 11, 10, 9]],  # south wall with the window's hole
                            [[1, 12, 15, 14, 13, 2, 6, 5]],  # east wall, notched by the door
                            [[2, 3, 7, 6]],
                            [[3, 0, 4, 7]],
                            [[8, 9, 10, 11]],  # window
                            [[12, 13, 14, 15]],  # door
                        ]],
                        "semantics": {
                            "surfaces": [
                                {"type": "GroundSurface"},
                                {"type": "RoofSurface"},
                                {"type": "WallSurface", "children": [5]},
                                {"type": "WallSurface", "children": [6]},
                                {"type": "WallSurface"},
                                {"type": "Window", "parent": 2},
                                {"type": "Door", "parent": 3},
                            ],
                            "values": [[0, 1, 2, 3, 4, 4, 5, 6]],
                        },
                    }
                ],
            },
        },
        "vertices": copy.deepcopy(BOX_VERTICES),
    }


def _geom(doc):
    return doc["CityObjects"]["B1-0"]["geometry"][0]


def _rules(errors):
    return {e.rule for e in errors}


def _add_vertices(doc, pts) -> list[int]:
    n = len(doc["vertices"])
    doc["vertices"].extend([list(map(int, p)) for p in pts])
    return list(range(n, n + len(pts)))


def test_good_box_passes():
    assert validate(box_lod3()) == []


def test_reference_box_passes(shared_root):
    path = shared_root / "reference" / "example_box_lod3.city.json"
    assert validate(path) == []


def test_flipped_opening():
    doc = box_lod3()
    _geom(doc)["boundaries"][0][WINDOW][0].reverse()
    errors = validate(doc)
    flipped = [e for e in errors if e.rule == "opening_orientation"]
    assert len(flipped) == 1
    assert flipped[0].object_id == "B1-0" and flipped[0].geometry_index == 0 and flipped[0].surface == (0, WINDOW)
    # the shell sees the same thing: edges used twice in the same direction
    assert "polygon_wrong_orientation" in _rules(errors)


def test_window_without_its_hole():
    doc = box_lod3()
    del _geom(doc)["boundaries"][0][2][1]
    errors = validate(doc)
    assert [e.surface for e in errors if e.rule == "opening_without_hole"] == [(0, WINDOW)]
    assert "shell_not_closed" in _rules(errors)


def test_missing_opening_surface():
    doc = box_lod3()
    g = _geom(doc)
    del g["boundaries"][0][WINDOW]
    del g["semantics"]["values"][0][WINDOW]
    errors = validate(doc)
    assert "missing_opening_surface" in _rules(errors)
    assert "shell_not_closed" in _rules(errors)
    hole = [e for e in errors if e.rule == "hole_not_filled"]
    assert [e.surface for e in hole] == [(0, 2)]


def test_opening_off_its_wall_plane():
    doc = box_lod3()
    # the window moved 0.3 m out of the wall plane (y = -0.3 m), its hole left in place
    ids = _add_vertices(doc, [[x, -300, z] for x, _, z in BOX_VERTICES[8:12]])
    _geom(doc)["boundaries"][0][WINDOW] = [[ids[0], ids[1], ids[2], ids[3]]]
    errors = validate(doc)
    off = [e for e in errors if e.rule == "opening_not_coplanar"]
    assert len(off) == 1 and off[0].surface == (0, WINDOW)
    assert "300.0 mm" in off[0].message
    # within the tolerance it passes the plane check
    doc2 = box_lod3()
    ids = _add_vertices(doc2, [[x, -300, z] for x, _, z in BOX_VERTICES[8:12]])
    _geom(doc2)["boundaries"][0][WINDOW] = [[ids[0], ids[1], ids[2], ids[3]]]
    assert "opening_not_coplanar" not in _rules(validate(doc2, tol_m=0.5))


def test_opening_outside_its_wall():
    doc = box_lod3()
    # the window slid 20 m along the wall: in its plane but away from the wall
    ids = _add_vertices(doc, [[x + 20000, y, z] for x, y, z in BOX_VERTICES[8:12]])
    _geom(doc)["boundaries"][0][WINDOW] = [[ids[0], ids[1], ids[2], ids[3]]]
    errors = validate(doc)
    assert [e.surface for e in errors if e.rule == "opening_outside_parent"] == [(0, WINDOW)]
    assert "opening_not_coplanar" not in _rules(errors)


def test_bad_semantic_type():
    doc = box_lod3()
    _geom(doc)["semantics"]["surfaces"][1]["type"] = "TrafficArea"
    errors = validate(doc)
    bad = [e for e in errors if e.rule == "semantic_type"]
    assert len(bad) == 1 and "TrafficArea" in bad[0].message and bad[0].object_id == "B1-0"
    # an unknown type is a schema error too; an Extension type ("+...") is allowed
    doc["CityObjects"]["B1-0"]["geometry"][0]["semantics"]["surfaces"][1]["type"] = "Roof"
    assert {"semantic_type", "schema"} <= _rules(validate(doc))
    doc["CityObjects"]["B1-0"]["geometry"][0]["semantics"]["surfaces"][1]["type"] = "+GreenRoof"
    assert validate(doc) == []


@pytest.mark.parametrize("lod", ["3.5", "4", 3, "LOD3"])
def test_bad_lod(lod):
    doc = box_lod3()
    _geom(doc)["lod"] = lod
    errors = validate(doc)
    assert [e.rule for e in errors if e.rule != "schema"] == ["lod"]
    assert "schema" in _rules(errors)
    assert _rules(validate(doc, schema=False)) == {"lod"}


def test_parent_children_mismatch():
    doc = box_lod3()
    _geom(doc)["semantics"]["surfaces"][2]["children"] = [6]  # the wall claims the door
    errors = validate(doc)
    msgs = [e.message for e in errors if e.rule == "parent_children"]
    assert len(msgs) == 2  # wall 2 lists 6 (whose parent is 3); window 5 is not listed by 2


def test_non_planar_wall_and_tolerance():
    doc = box_lod3()
    doc["vertices"][5][1] = 100  # wall corner 100 mm out of the south wall plane
    errors = validate(doc, tol_m=0.01)
    np_err = [e for e in errors if e.rule == "non_planar"]
    assert {e.surface for e in np_err} >= {(0, 2)}
    assert "non_planar" not in _rules(validate(doc, tol_m=0.1))


def test_whole_shell_inside_out():
    doc = box_lod3()
    for surface in _geom(doc)["boundaries"][0]:
        for ring in surface:
            ring.reverse()
    errors = validate(doc)
    assert "shell_wrong_orientation" in _rules(errors)
    assert "polygon_wrong_orientation" not in _rules(errors)  # consistently inside out


def test_ring_rules():
    doc = box_lod3()
    g = _geom(doc)
    g["boundaries"][0][2][1].reverse()  # hole oriented like the outer ring
    assert "orientation_rings_same" in _rules(validate(doc))
    doc = box_lod3()
    g = _geom(doc)
    (x,) = _add_vertices(doc, [[2000, 8000, 6000]])
    g["boundaries"][0][4][0] = [2, 3, 6, x]  # bow tie (edges 3-6 and x-2 cross)
    assert "ring_self_intersection" in _rules(validate(doc))
    doc = box_lod3()
    g = _geom(doc)
    g["boundaries"][0][4][0] = [2, 3, 3, 7, 6]
    assert "consecutive_points_same" in _rules(validate(doc))
    doc = box_lod3()
    _geom(doc)["boundaries"][0][4][0] = [2, 3, 99]
    assert [e.rule for e in validate(doc, schema=False)][:1] == ["vertex_index"]


def test_hole_outside_outer_ring():
    doc = box_lod3()
    ids = _add_vertices(doc, [[x + 8000, y, z] for x, y, z in BOX_VERTICES[8:12]])
    g = _geom(doc)
    g["boundaries"][0][2][1] = [ids[0], ids[3], ids[2], ids[1]]
    assert "inner_ring_outside" in _rules(validate(doc))


def test_cityjsonseq_and_error_records(tmp_path):
    doc = box_lod3()
    header = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices")}
    header.update(CityObjects={}, vertices=[])
    feature = {"type": "CityJSONFeature", "id": "B1", "CityObjects": doc["CityObjects"], "vertices": doc["vertices"]}
    path = tmp_path / "box.city.jsonl"
    path.write_text(json.dumps(header) + "\n" + json.dumps(feature) + "\n")
    assert validate(path) == []
    assert len(load_cityjson_any(path)) == 2
    feature["CityObjects"]["B1-0"]["geometry"][0]["lod"] = "9"
    path.write_text(json.dumps(header) + "\n" + json.dumps(feature) + "\n")
    errors = validate(path, schema=False)
    assert errors == [ValidationError("B1-0", 0, None, "lod", errors[0].message)]
    assert "object B1-0, geometry 0: lod:" in str(errors[0])
    assert errors[0].to_dict()["rule"] == "lod"
    assert summarize(errors) == {"lod": 1}


def test_not_json_raises(tmp_path):
    bad = tmp_path / "bad.city.json"
    bad.write_text("{not json")
    with pytest.raises(CityModelError, match="not JSON"):
        validate(bad)
    with pytest.raises(CityModelError, match="CityJSON"):
        validate({"type": "FeatureCollection"})


def test_schema_error_names_object():
    doc = box_lod3()
    doc["CityObjects"]["B1-0"]["geometry"][0]["semantics"]["surfaces"][0] = {"name": "no type"}
    errors = [e for e in validate(doc) if e.rule == "schema"]
    assert errors and errors[0].object_id == "B1-0" and errors[0].geometry_index == 0
    doc = box_lod3()
    del doc["transform"]
    assert any("transform" in e.message for e in validate(doc) if e.rule == "schema")


def test_tile_of_boxes_validates():
    """300 LOD3 boxes in one document: no error (its time: benchmarks/bench_validate.py)."""
    doc = tile_of_boxes(300)
    assert validate(doc) == []


def tile_of_boxes(n: int) -> dict:
    """``n`` copies of the LOD3 box, 20 km apart, each its own Building."""
    doc = box_lod3()
    base = np.asarray(BOX_VERTICES)
    one = doc["CityObjects"]["B1-0"]
    verts, objects = [], {}
    for i in range(n):
        off = len(verts)
        verts.extend((base + [i * 20000, 0, 0]).tolist())
        o = copy.deepcopy(one)
        o["parents"] = [f"B{i}"]
        o["geometry"][0]["boundaries"] = [[[[v + off for v in r] for r in s] for s in o["geometry"][0]["boundaries"][0]]]
        objects[f"B{i}"] = {"type": "Building", "children": [f"B{i}-0"]}
        objects[f"B{i}-0"] = o
    doc["CityObjects"], doc["vertices"] = objects, verts
    return doc
