"""merge_models: objects, vertex offsets, origin, CRS/id/version checks, write round trips."""

import copy
import json

import numpy as np
import pytest

from facadex.citymodel.facades import extract_facades
from facadex.citymodel.lod3 import write_lod3
from facadex.citymodel.merge import merge_models
from facadex.citymodel.model import CityModel
from facadex.citymodel.reader import load_city_model, load_city_model_from_dict, load_city_model_from_features
from facadex.errors import CityModelError, CRSError

RD = "https://www.opengis.net/def/crs/EPSG/0/7415"


def _box(x0, y0, w=10.0, d=6.0, h=8.0):
    v = [[x0, y0, 0], [x0 + w, y0, 0], [x0 + w, y0 + d, 0], [x0, y0 + d, 0],
         [x0, y0, h], [x0 + w, y0, h], [x0 + w, y0 + d, h], [x0, y0 + d, h]]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    return v, shell


def doc_of(prefix, corners, *, crs=RD, version="2.0", translate=(85000.0, 447000.0, 0.0), extra=None):
    """Buildings (Building + BuildingPart with an LOD2.2 Solid) at the given corners, quantised."""
    objects, verts = {}, []
    for k, (x0, y0) in enumerate(corners):
        v, shell = _box(x0, y0)
        off = len(verts)
        verts += v
        sh = [[[i + off for i in r] for r in s] for s in shell]
        bid = f"{prefix}.{k}"
        objects[bid] = {"type": "Building", "attributes": {"n": k}, "children": [f"{bid}-0"]}
        objects[f"{bid}-0"] = {
            "type": "BuildingPart", "parents": [bid],
            "geometry": [{"type": "Solid", "lod": "2.2", "boundaries": [sh],
                          "semantics": {"surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"},
                                                     {"type": "WallSurface"}], "values": [[0, 1, 2, 2, 2, 2]]}}],
        }
    q = np.round((np.asarray(verts, float) - translate) / 0.001).astype(int).tolist()
    doc = {"type": "CityJSON", "version": version,
           "transform": {"scale": [0.001] * 3, "translate": list(translate)},
           "metadata": {"referenceSystem": crs} if crs else {}, "CityObjects": objects, "vertices": q}
    doc.update(extra or {})
    return doc


def model_of(*args, **kw) -> CityModel:
    return load_city_model_from_dict(doc_of(*args, **kw))


def _object_points(model, oid):
    g = model.city_objects[oid]["geometry"][0]
    idx = [i for shell in g["boundaries"] for surf in shell for ring in surf for i in ring]
    return model.vertices[idx]


def test_objects_vertices_and_origin():
    a = model_of("A", [(85010.0, 447010.0), (85040.0, 447010.0)])
    b = model_of("B", [(85610.0, 447410.0)], translate=(85600.0, 447400.0, 0.0))
    m = merge_models([a, b])
    assert list(m.city_objects) == ["A.0", "A.0-0", "A.1", "A.1-0", "B.0", "B.0-0"]
    assert m.vertices.shape == (24, 3)
    np.testing.assert_array_equal(m.vertices, np.concatenate([a.vertices, b.vertices]))
    for src, oid in [(a, "A.0-0"), (a, "A.1-0"), (b, "B.0-0")]:
        np.testing.assert_allclose(_object_points(m, oid), _object_points(src, oid), atol=0)
    # B's indices are offset by A's 16 vertices
    assert min(i for s in m.city_objects["B.0-0"]["geometry"][0]["boundaries"][0] for r in s for i in r) == 16
    # bbox x 85010..85620 → centre 85315 → 85300; y 447010..447416 → 447213 → 447200; z 0
    np.testing.assert_array_equal(m.origin, [85300.0, 447200.0, 0.0])
    assert m.crs == "EPSG:7415" and m.version == "2.0" and m.source_format == "cityjson"
    assert m.feature_roots == [list(m.city_objects)]
    assert m.city_objects["B.0"]["children"] == ["B.0-0"] and m.city_objects["B.0-0"]["parents"] == ["B.0"]
    assert m.city_objects["A.1"]["attributes"] == {"n": 1}


def test_inputs_unchanged_and_single_model_is_a_copy():
    a = model_of("A", [(85010.0, 447010.0)])
    b = model_of("B", [(85110.0, 447010.0)])
    before_a, before_b = copy.deepcopy(a.document), copy.deepcopy(b.document)
    verts_b = b.vertices.copy()
    m = merge_models([a, b])
    m.city_objects["B.0-0"]["geometry"][0]["boundaries"][0][0][0][0] = -1
    assert a.document == before_a and b.document == before_b
    np.testing.assert_array_equal(b.vertices, verts_b)
    one = merge_models([a])
    assert one.document == a.document and one.document is not a.document
    np.testing.assert_array_equal(one.vertices, a.vertices)


def test_crs_must_match():
    a = model_of("A", [(85010.0, 447010.0)])
    other = model_of("B", [(85110.0, 447010.0)], crs="https://www.opengis.net/def/crs/EPSG/0/28992")
    with pytest.raises(CRSError, match="EPSG:7415.*EPSG:28992"):
        merge_models([a, other])
    none = model_of("C", [(85110.0, 447010.0)], crs=None)
    with pytest.raises(CRSError, match="no CRS"):
        merge_models([a, none])
    # all without a CRS is fine
    assert merge_models([none, model_of("D", [(85210.0, 447010.0)], crs=None)]).crs is None


def test_duplicate_ids_are_named():
    a = model_of("A", [(85010.0, 447010.0)])
    again = model_of("A", [(85510.0, 447010.0)])
    with pytest.raises(CityModelError, match=r"'A\.0'.*model 1.*model 2"):
        merge_models([a, again])


def test_nothing_versions_and_types_refused():
    with pytest.raises(CityModelError, match="at least one"):
        merge_models([])
    a = model_of("A", [(85010.0, 447010.0)])
    old = model_of("B", [(85110.0, 447010.0)], version="1.1")
    with pytest.raises(CityModelError, match="CityJSON 2.0.*CityJSON 1.1"):
        merge_models([a, old])
    with pytest.raises(CityModelError, match="dict"):
        merge_models([a, {"CityObjects": {}}])


def test_metadata_extent_extensions_and_appearance():
    ext = {"+Noise": {"url": "https://example.org/noise.ext.json", "version": "1.0"}}
    a = model_of("A", [(85010.0, 447010.0)], extra={"extensions": ext, "appearance": {"materials": [{"name": "m"}]}})
    a.document["metadata"]["geographicalExtent"] = [0, 0, 0, 1, 1, 1]
    a.document["metadata"]["title"] = "first"
    b = model_of("B", [(85110.0, 447010.0)], extra={"extensions": ext, "+extra": 5})
    m = merge_models([a, b])
    assert m.document["metadata"]["title"] == "first"
    assert m.document["metadata"]["geographicalExtent"] == pytest.approx([85010, 447010, 0, 85120, 447016, 8])
    assert m.document["extensions"] == ext and m.document["+extra"] == 5
    assert m.document["appearance"] == {"materials": [{"name": "m"}]}
    two = model_of("C", [(85210.0, 447010.0)], extra={"appearance": {"materials": [{"name": "n"}]}})
    with pytest.raises(CityModelError, match="appearances"):
        merge_models([a, two])
    clash = model_of("D", [(85310.0, 447010.0)], extra={"extensions": {"+Noise": {"url": "x", "version": "2"}}})
    with pytest.raises(CityModelError, match=r"\+Noise"):
        merge_models([a, clash])


def test_geometry_templates_are_offset():
    def with_template(prefix, x):
        m = model_of(prefix, [(x, 447010.0)])
        m.document["geometry-templates"] = {
            "templates": [{"type": "MultiSurface", "lod": "1", "boundaries": [[[0, 1, 2]]]}],
            "vertices-templates": [[0, 0, 0], [1, 0, 0], [0, 1, 0]]}
        m.city_objects[f"{prefix}.tree"] = {"type": "SolitaryVegetationObject", "geometry": [
            {"type": "GeometryInstance", "template": 0, "boundaries": [3], "transformationMatrix": list(range(16))}]}
        return m

    m = merge_models([with_template("A", 85010.0), with_template("B", 85110.0)])
    t = m.document["geometry-templates"]
    assert len(t["templates"]) == 2 and len(t["vertices-templates"]) == 6
    assert t["templates"][1]["boundaries"] == [[[3, 4, 5]]]
    inst = m.city_objects["B.tree"]["geometry"][0]
    assert inst["template"] == 1 and inst["boundaries"] == [8 + 3]
    assert m.city_objects["A.tree"]["geometry"][0] == {**inst, "template": 0, "boundaries": [3]}


def _to_features(doc):
    header = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices")}
    header.update(CityObjects={}, vertices=[])
    feats = []
    for bid, obj in doc["CityObjects"].items():
        if obj.get("parents"):
            continue
        ids = [bid] + obj.get("children", [])
        sub = {oid: copy.deepcopy(doc["CityObjects"][oid]) for oid in ids}
        feats.append({"type": "CityJSONFeature", "id": bid, "CityObjects": sub, "vertices": doc["vertices"]})
    return header, feats


def test_cityjsonseq_features_kept():
    da = doc_of("A", [(85010.0, 447010.0), (85040.0, 447010.0)])
    db = doc_of("B", [(85310.0, 447010.0)])
    a, b = (load_city_model_from_features(*_to_features(d)) for d in (da, db))
    m = merge_models([a, b])
    assert m.source_format == "cityjsonseq"
    assert m.feature_roots == [["A.0", "A.0-0"], ["A.1", "A.1-0"], ["B.0", "B.0-0"]]
    np.testing.assert_allclose(_object_points(m, "B.0-0"), _object_points(b, "B.0-0"), atol=0)
    mixed = merge_models([a, load_city_model_from_dict(db)])
    assert mixed.source_format == "cityjson" and mixed.feature_roots == [list(mixed.city_objects)]


@pytest.mark.parametrize("suffix", [".city.json", ".city.jsonl"])
def test_written_with_the_lod3_writer_round_trips(tmp_path, suffix):
    a = model_of("A", [(85010.0, 447010.0), (85040.0, 447010.0)])
    b = model_of("B", [(86010.0, 447510.0)], translate=(86000.0, 447500.0, 0.0))
    m = merge_models([a, b])
    path = write_lod3(m, [], [], tmp_path / f"tile{suffix}")
    back = load_city_model(path)
    assert set(back.city_objects) == set(m.city_objects)
    for oid in ("A.0-0", "A.1-0", "B.0-0"):
        np.testing.assert_allclose(_object_points(back, oid), _object_points(m, oid), atol=5e-4)
    n = len(extract_facades(back))
    assert n == len(extract_facades(a)) + len(extract_facades(b)) == 12
    if suffix == ".city.json":
        doc = json.loads(path.read_text())
        assert doc["metadata"]["referenceSystem"].endswith("/7415")
