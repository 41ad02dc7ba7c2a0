"""From a bbox to LOD3 with no manual step: fetched model + fetched panoramas into reconstruct."""

import json

import numpy as np
from click.testing import CliRunner

from facadex.citymodel.lod import building_ids
from facadex.citymodel.reader import load_city_model
from facadex.citymodel.validate import validate
from facadex.cli.main import cli
from facadex.evaluate.metrics import evaluate_files
from facadex.fetch.bbox import BBox
from facadex.fetch.http import HttpClient
from facadex.fetch.sources import fetch_panoramas
from facadex.fetch.threedbag import fetch_3dbag
from tests.fetch.conftest import AMS_RECORD, FAST, AmsterdamAPI, TileIndex


def test_bbox_to_lod3(server, sleeps, street, shared_data, tmp_path):
    scene = street["scene"]
    doc = json.loads(street["model"].read_text())
    TileIndex(server, {"9/100/200": doc})
    api = AmsterdamAPI(server, json.loads((shared_data / AMS_RECORD).read_text()), street["panos"])
    lon = [p["lon"] for p in street["panos"]]
    lat = [p["lat"] for p in street["panos"]]
    box = BBox(min(lon) - 4e-4, min(lat) - 4e-4, max(lon) + 4e-4, max(lat) + 4e-4, "EPSG:4326")

    model = fetch_3dbag(tmp_path / "model", bbox=box, client=HttpClient(policy=FAST, sleep=sleeps.append),
                        index_url=server.url("/api/BAG3D/wfs"))
    panos = fetch_panoramas("amsterdam", box, tmp_path / "panos", base_url=api.url, policy=FAST, sleep=sleeps.append)
    fetched = load_city_model(model.city_model)
    assert sorted(building_ids(fetched)) == sorted(building_ids(scene.model))
    def points(m):  # terraced buildings share vertices; the fetched features each hold their own copy
        return np.unique(np.round(m.vertices, 3), axis=0)

    assert np.array_equal(points(fetched), points(scene.model))

    lod3_path = tmp_path / "lod3.city.json"
    run = CliRunner().invoke(cli, ["reconstruct", "--city-model", str(model.city_model), "--panoramas",
                                   str(panos.result.table), "--out", str(lod3_path), "--detector", "default"])
    assert run.exit_code == 0, run.output
    assert validate(lod3_path) == []
    lod3 = json.loads(lod3_path.read_text())
    lods = {str(g["lod"]) for o in lod3["CityObjects"].values() for g in o.get("geometry", [])}
    assert lods & {"3", "3.0"}
    summary = json.loads(lod3_path.with_name("lod3.summary.json").read_text())
    assert summary["counts"]["windows"] > 10
    scores = evaluate_files(street["truth"], lod3_path).overall.as_dict()
    assert 0.75 <= scores["f1"] <= 1.0 and 0.0 <= scores["corner_error_median_m"] <= 0.10
