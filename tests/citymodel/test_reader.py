import json
from pathlib import Path

import numpy as np
import pytest

from facadex.citymodel.model import CityModel
from facadex.citymodel.reader import (
    available_lods,
    building_geometries,
    building_ids,
    load_city_model,
    load_city_model_from_dict,
    load_city_model_from_features,
    normalise_lod,
)
from facadex.errors import CityModelError, CRSError, UnsupportedGeometryError

SCALE = [0.001, 0.001, 0.001]
TRANSLATE = [85000.0, 447000.0, 0.0]


def _quantise(xyz):
    return np.round((np.asarray(xyz, float) - TRANSLATE) / SCALE).astype(int).tolist()


def _box_solid(x0, y0, w, d, h):
    """Vertices and outward-oriented Solid boundaries of an axis-aligned box."""
    v = [
        [x0, y0, 0], [x0 + w, y0, 0], [x0 + w, y0 + d, 0], [x0, y0 + d, 0],
        [x0, y0, h], [x0 + w, y0, h], [x0 + w, y0 + d, h], [x0, y0 + d, h],
    ]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    return v, shell


def bag_like_document(version="2.0"):
    """Two 3DBAG-style buildings: Building (LOD 0) + BuildingPart (LOD 1.2 and 2.2)."""
    objects, verts = {}, []
    for k, (x0, y0) in enumerate([(85010.0, 447010.0), (85040.0, 447010.0)]):
        v, shell = _box_solid(x0, y0, 10.0, 6.0, 8.0)
        off = len(verts)
        verts += v
        sh = [[[i + off for i in r] for r in s] for s in shell]
        bid = f"NL.IMBAG.Pand.{k}"
        objects[bid] = {
            "type": "Building",
            "attributes": {"bouwjaar": 1900 + k},
            "children": [f"{bid}-0"],
            "geometry": [{"type": "MultiSurface", "lod": "0", "boundaries": [sh[0]]}],
        }
        objects[f"{bid}-0"] = {
            "type": "BuildingPart",
            "parents": [bid],
            "geometry": [
                {"type": "Solid", "lod": "1.2", "boundaries": [sh]},
                {"type": "Solid", "lod": "2.2", "boundaries": [sh],
                 "semantics": {"surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
                               "values": [[0, 1, 2, 2, 2, 2]]}},
            ],
        }
    return {
        "type": "CityJSON",
        "version": version,
        "transform": {"scale": SCALE, "translate": TRANSLATE},
        "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
        "CityObjects": objects,
        "vertices": _quantise(verts),
        "+extra": {"kept": True},
    }


def _to_seq(doc):
    """Split a CityJSON document into CityJSONSeq lines (one feature per building)."""
    header = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices")}
    header.update(CityObjects={}, vertices=[])
    lines = [json.dumps(header)]
    verts = doc["vertices"]
    for bid, obj in doc["CityObjects"].items():
        if obj.get("parents"):
            continue
        ids = [bid] + obj.get("children", [])
        used = sorted({i for oid in ids for g in doc["CityObjects"][oid]["geometry"] for i in _flat(g["boundaries"])})
        remap = {old: new for new, old in enumerate(used)}
        fobjs = {}
        for oid in ids:
            o = json.loads(json.dumps(doc["CityObjects"][oid]))
            for g in o["geometry"]:
                g["boundaries"] = _remap(g["boundaries"], remap)
            fobjs[oid] = o
        lines.append(json.dumps({"type": "CityJSONFeature", "id": bid, "CityObjects": fobjs, "vertices": [verts[i] for i in used]}))
    return "\n".join(lines) + "\n"


def _flat(b):
    return [b] if isinstance(b, int) else [i for x in b for i in _flat(x)]


def _remap(b, m):
    return m[b] if isinstance(b, int) else [_remap(x, m) for x in b]


def test_quantisation_round_trip():
    doc = bag_like_document()
    model = load_city_model_from_dict(doc)
    assert isinstance(model, CityModel)
    assert model.vertices.dtype == np.float64 and model.vertices.shape == (16, 3)
    np.testing.assert_allclose(model.vertices[0], [85010.0, 447010.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(model.vertices[6], [85020.0, 447016.0, 8.0], atol=1e-9)
    requantised = np.round((model.vertices - TRANSLATE) / SCALE).astype(int)
    np.testing.assert_array_equal(requantised, doc["vertices"])
    assert "vertices" not in model.document and "transform" not in model.document
    assert model.document["+extra"] == {"kept": True}
    assert model.crs == "EPSG:7415" and model.version == "2.0" and model.source_format == "cityjson"
    assert model.feature_roots == [list(doc["CityObjects"])]
    # origin: bbox centre rounded to 100 m, z = 0; local coordinates are small
    np.testing.assert_array_equal(model.origin, [85000.0, 447000.0, 0.0])
    assert np.abs(model.vertices_local).max() < 100


def test_document_not_modified():
    doc = bag_like_document()
    before = json.dumps(doc, sort_keys=True)
    load_city_model_from_dict(doc)
    assert json.dumps(doc, sort_keys=True) == before


def test_cityjsonseq_merges_features_with_offsets(tmp_path):
    doc = bag_like_document("1.1")
    path = tmp_path / "two.city.jsonl"
    path.write_text(_to_seq(doc))
    seq = load_city_model(path)
    plain = load_city_model_from_dict(doc)
    assert seq.source_format == "cityjsonseq" and seq.version == "1.1"
    assert seq.feature_roots == [["NL.IMBAG.Pand.0", "NL.IMBAG.Pand.0-0"], ["NL.IMBAG.Pand.1", "NL.IMBAG.Pand.1-0"]]
    assert len(seq.vertices) == 16
    # every boundary of the merged model points at the same coordinates as in the plain file
    for oid, obj in plain.city_objects.items():
        for g_plain, g_seq in zip(obj["geometry"], seq.city_objects[oid]["geometry"]):
            a = plain.vertices[np.array(_flat(g_plain["boundaries"]))]
            b = seq.vertices[np.array(_flat(g_seq["boundaries"]))]
            np.testing.assert_allclose(a, b, atol=1e-9)
    # the second feature's indices were offset past the first feature's 8 vertices
    assert min(_flat(seq.city_objects["NL.IMBAG.Pand.1-0"]["geometry"][0]["boundaries"])) == 8
    assert building_ids(seq) == building_ids(plain) == ["NL.IMBAG.Pand.0", "NL.IMBAG.Pand.1"]


def test_seq_duplicate_ids_refused():
    doc = bag_like_document()
    header = {"type": "CityJSON", "version": "2.0", "transform": doc["transform"], "CityObjects": {}, "vertices": []}
    feat = {"type": "CityJSONFeature", "id": "a", "CityObjects": {"a": {"type": "Building"}}, "vertices": []}
    with pytest.raises(CityModelError, match="'a' appears twice"):
        load_city_model_from_features(header, [feat, feat])


def test_lod_choice_3dbag_layout():
    model = load_city_model_from_dict(bag_like_document())
    bid = "NL.IMBAG.Pand.1"
    assert available_lods(model, bid) == ["0", "1.2", "2.2"]
    assert building_geometries(model, bid) == [("NL.IMBAG.Pand.1-0", 1)]
    assert building_geometries(model, bid, lod="1.2") == [("NL.IMBAG.Pand.1-0", 0)]
    assert building_geometries(model, bid, lod=0) == [("NL.IMBAG.Pand.1", 0)]
    assert building_geometries(model, bid, lod_preference=("1.3", "1.2")) == [("NL.IMBAG.Pand.1-0", 0)]
    # nothing preferred present: the highest LOD present
    assert building_geometries(model, bid, lod_preference=("3",)) == [("NL.IMBAG.Pand.1-0", 1)]
    with pytest.raises(CityModelError, match=r"LOD 1\.3 .*present: 0, 1\.2, 2\.2"):
        building_geometries(model, bid, lod="1.3")
    with pytest.raises(CityModelError, match="no city object"):
        building_geometries(model, "nope")


def test_lod_numbers_and_strings_compare_equal():
    assert normalise_lod(2) == normalise_lod("2.0") == normalise_lod(2.0) == "2"
    assert normalise_lod(1.3) == normalise_lod("1.3") == "1.3"


def test_templates_refused_with_object_id():
    doc = bag_like_document()
    doc["geometry-templates"] = {"templates": [], "vertices-templates": []}
    doc["CityObjects"]["NL.IMBAG.Pand.0-0"]["geometry"].append(
        {"type": "GeometryInstance", "template": 0, "boundaries": [0], "transformationMatrix": list(np.eye(4).ravel())}
    )
    with pytest.raises(UnsupportedGeometryError, match=r"'NL\.IMBAG\.Pand\.0-0'.*GeometryInstance"):
        load_city_model_from_dict(doc)


def test_templates_on_other_objects_are_kept():
    doc = bag_like_document()
    doc["CityObjects"]["tree1"] = {"type": "SolitaryVegetationObject", "geometry": [{"type": "GeometryInstance", "template": 0, "boundaries": [0]}]}
    model = load_city_model_from_dict(doc)
    assert model.city_objects["tree1"]["geometry"][0]["type"] == "GeometryInstance"
    assert "tree1" not in building_ids(model)


def test_errors_say_what_to_do(tmp_path):
    with pytest.raises(CityModelError, match="not found"):
        load_city_model(tmp_path / "missing.city.json")
    bad = tmp_path / "bad.city.json"
    bad.write_text('{"type": "CityJSON", "version": ')
    with pytest.raises(CityModelError, match="not valid JSON"):
        load_city_model(bad)
    geo = tmp_path / "x.json"
    geo.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    with pytest.raises(CityModelError, match="not a CityJSON document.*'FeatureCollection'"):
        load_city_model(geo)
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"type": "CityJSON", "version": "0.9", "CityObjects": {}, "vertices": []}))
    with pytest.raises(CityModelError, match="version '0.9' is not supported"):
        load_city_model(old)
    seq = tmp_path / "broken.city.jsonl"
    seq.write_text(json.dumps({"type": "CityJSON", "version": "2.0", "CityObjects": {}, "vertices": []}) + "\n{oops\n")
    with pytest.raises(CityModelError, match="line 2 is not valid JSON"):
        load_city_model(seq)
    with pytest.raises(CityModelError, match="is not a file"):
        load_city_model(tmp_path)


@pytest.mark.parametrize("x, transform", [
    (2**63, None),  # a corrupt integer read as world coordinates
    (10**9 + 1, None),
    (2_000_000, {"scale": [1000.0, 1.0, 1.0], "translate": [0.0, 0.0, 0.0]}),  # a wrong scale: 2e9
])
def test_coordinates_beyond_any_projection_are_refused(x, transform):
    doc = bag_like_document()
    doc.pop("transform", None)
    if transform is not None:
        doc["transform"] = transform
    doc["vertices"][0] = [x, 0, 0]
    with pytest.raises(CityModelError, match="coordinates beyond 1e\\+09"):
        load_city_model_from_dict(doc)


def test_coordinates_within_a_projection_are_read():
    doc = bag_like_document()
    doc.pop("transform", None)
    doc["vertices"][0] = [3.9e7, -3.9e7, 100]
    model = load_city_model_from_dict(doc)
    assert model.vertices[0].tolist() == [3.9e7, -3.9e7, 100.0]


def test_bad_reference_system():
    doc = bag_like_document()
    doc["metadata"]["referenceSystem"] = "Amersfoort please"
    with pytest.raises(CRSError, match="Amersfoort please"):
        load_city_model_from_dict(doc)


def test_lone_feature_without_header(tmp_path):
    feature = {
        "type": "CityJSONFeature", "id": "b",
        "CityObjects": {"b": {"type": "Building", "geographicalExtent": [10, 20, 0, 11, 21, 3],
                              "geometry": [{"type": "MultiSurface", "lod": "1", "boundaries": [[[0, 1, 2]]]}]}},
        "vertices": [[10, 20, 0], [11, 20, 0], [11, 21, 3]],
    }
    path = tmp_path / "lone.city.jsonl"
    path.write_text(json.dumps(feature, indent=2))
    model = load_city_model(path)
    np.testing.assert_array_equal(model.vertices[2], [11, 21, 3])
    feature["vertices"] = [[10000, 20000, 0], [11000, 20000, 0], [11000, 21000, 3000]]
    path.write_text(json.dumps(feature, indent=2))
    with pytest.raises(CityModelError, match="quantised"):
        load_city_model(path)


def _real_files():
    from tests.conftest import _data_dir

    root = _data_dir()
    files = sorted((root / "cityjson").rglob("*.json")) + sorted((root / "cityjson").rglob("*.jsonl"))
    files.append(root / "amsterdam" / "kattenburg_0363100012143961.city.json")
    return [f.relative_to(root).as_posix() for f in files] or ["cityjson/missing"]


# buildings expected in each shared file (counted from the files' own summary)
EXPECTED_BUILDINGS = {
    "503100000000296.city.jsonl": 1, "metadata.json": 0, "one_feature.city.jsonl": 1,
    "5870_ext.jsonl": 55, "tile_901_trimmed.jsonl": 52, "DH_01_subs.city.json": 4,
    "delft.json": 160, "delft_1b.json": 1, "multi_lod.json": 10, "rotterdam_one.json": 1,
    "rotterdam_subset.json": 16, "zurich_subset_lod2.json": 49, "delft_subset.city.jsonl": 10,
    "kattenburg_0363100012143961.city.json": 1,
}


@pytest.mark.parametrize("rel", _real_files())
def test_every_shared_file_loads(shared_data, rel):
    path = shared_data / rel
    model = load_city_model(path)
    n = len(model.vertices)
    assert model.vertices.shape == (n, 3) and np.isfinite(model.vertices).all()
    ids = building_ids(model)
    assert len(ids) == EXPECTED_BUILDINGS[Path(rel).name]
    if n:
        # local coordinates within a few km of the origin, every index in range
        assert np.abs(model.vertices_local[:, :2]).max() < 10_000
        top = max((max(_flat(g["boundaries"]), default=-1) for o in model.city_objects.values()
                   for g in o.get("geometry", []) if g["type"] != "GeometryInstance"), default=-1)
        assert top < n
    if model.crs is not None:
        assert model.crs in ("EPSG:7415", "EPSG:2056")
    for bid in ids:
        geoms = building_geometries(model, bid)
        assert all(oid in model.city_objects for oid, _ in geoms)
