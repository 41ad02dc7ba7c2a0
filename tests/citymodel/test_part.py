"""A part of a city model (facadex.citymodel.part): its buildings' objects on their own
vertices, without the members that grow with the whole model."""

from __future__ import annotations

import dataclasses

import numpy as np

from facadex.citymodel.facades import extract_facades
from facadex.citymodel.lod import building_ids
from facadex.citymodel.model import CityModel
from facadex.citymodel.part import model_part
from facadex.synthetic.street import make_street


def test_a_part_ships_its_buildings_not_the_whole_models_textures_or_templates():
    model = make_street(3, 6, kind="mixed").model
    heavy = {**model.document,
             "appearance": {"textures": [{"type": "PNG", "image": f"t{i}.png"} for i in range(500)],
                            "vertices-texture": [[0.5, 0.5]] * 5000},
             "geometry-templates": {"templates": [], "vertices-templates": [[0.0, 0.0, 0.0]] * 5000},
             "metadata": {"title": "street"}}
    model = dataclasses.replace(model, document=heavy)
    ids = list(building_ids(model))[1:3]
    part = model_part(model, ids)
    assert "appearance" not in part.document and "geometry-templates" not in part.document
    assert part.document["metadata"] is heavy["metadata"]  # small members shared, not copied
    assert set(part.city_objects) == set(ids) and len(part.vertices) < len(model.vertices)
    whole = [f for f in extract_facades(model) if f.building_id in ids]
    got = extract_facades(part, ids)
    assert [f.facade_id for f in got] == [f.facade_id for f in whole] and len(got) >= 4
    for a, b in zip(got, whole):
        np.testing.assert_array_equal(a.polygon_uv, b.polygon_uv)
    assert isinstance(part, CityModel) and "appearance" in model.document  # the whole is unchanged


def test_a_parts_geometries_hold_no_index_into_the_members_it_leaves_out():
    import copy

    import pytest

    from facadex.citymodel.boundaries import INDEX_DEPTH, flatten
    from facadex.citymodel.part import INDEXES_INTO_WHOLE_MODEL
    from facadex.errors import UnsupportedGeometryError

    model = make_street(3, 6, kind="mixed").model
    doc = copy.deepcopy(model.document)
    ids = list(building_ids(model))
    textured = ids[1]
    # the textures and materials of a textured CityJSON (CityJSON 2.0 §appearance): per
    # theme, an index per surface (material) or per ring vertex (texture)
    for g in doc["CityObjects"][textured]["geometry"]:
        g["material"] = {"paint": {"value": 0}}
        g["texture"] = {"photo": {"values": [[[[0, 0, 1, 2, 3]]]]}}
    doc["appearance"] = {"materials": [{"name": "brick"}], "textures": [{"type": "PNG", "image": "wall.png"}],
                         "vertices-texture": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]}
    # and a building drawn with a template, placed at one of the model's vertices
    anchor = len(model.vertices) - 1
    doc["CityObjects"]["tree"] = {"type": "Building", "geometry": [
        {"type": "GeometryInstance", "template": 0, "boundaries": [anchor],
         "transformationMatrix": [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]}]}
    doc["geometry-templates"] = {"templates": [{"type": "MultiPoint", "lod": "1", "boundaries": [0]}],
                                 "vertices-templates": [[0.0, 0.0, 0.0]]}
    whole = dataclasses.replace(model, document=doc)
    before = copy.deepcopy(doc)
    part = model_part(whole, [textured, "tree"])
    for oid in (textured, "tree"):
        for g, source in zip(part.city_objects[oid]["geometry"], whole.city_objects[oid]["geometry"]):
            assert not set(INDEXES_INTO_WHOLE_MODEL) & set(g)
            # everything else as it was, the boundaries on the part's own vertices
            assert {k: v for k, v in g.items() if k != "boundaries"} == \
                {k: v for k, v in source.items() if k not in INDEXES_INTO_WHOLE_MODEL + ("boundaries",)}
            depth = INDEX_DEPTH[g["type"]]
            np.testing.assert_array_equal(part.vertices[flatten(g["boundaries"], depth).indices],
                                          whole.vertices[flatten(source["boundaries"], depth).indices])
    assert part.city_objects["tree"]["geometry"][0]["boundaries"] == [len(part.vertices) - 1]
    assert doc == before  # the whole keeps its textures, materials and template
    # the façades of the textured building are those of the whole; the template still refused
    assert [f.facade_id for f in extract_facades(part, [textured])] == \
        [f.facade_id for f in extract_facades(whole, [textured])]
    with pytest.raises(UnsupportedGeometryError, match="GeometryInstance"):
        extract_facades(part, ["tree"])
