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
