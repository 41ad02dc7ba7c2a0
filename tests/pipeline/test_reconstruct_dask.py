"""reconstruct on every backend gives the same openings; resume and subsets process only what is left.

A small rendered street (4 buildings, 1024-px panoramas, oracle detector) is reconstructed
serially, in a 2-process pool and on a 2-worker Dask LocalCluster (loopback): the openings
tables must be identical row for row. Then the resume rules of the real pipeline: a rerun
processes nothing, and a run of some buildings followed by the full list processes only
the rest and ends with the same table as the full run. A run killed with SIGKILL and
resumed: tests/cli/test_reconstruct_cli.py.
"""

import csv
import json

import pytest

from facadex.apps.demo import write_scene_inputs
from facadex.pipeline.job import ReconstructOptions
from facadex.pipeline.run import reconstruct
from facadex.synthetic.street import make_street

ORACLE = ReconstructOptions(detector="oracle")


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    folder = tmp_path_factory.mktemp("street-dask")
    scene = make_street(11, 4, kind="mixed")
    return scene, write_scene_inputs(scene, folder, width=1024, seed=3)


@pytest.fixture(scope="module")
def serial(street, tmp_path_factory):
    _, inputs = street
    out = tmp_path_factory.mktemp("serial")
    return reconstruct(inputs.city_model, inputs.panoramas, out / "lod3.city.json", options=ORACLE, resume=False)


def rows(run) -> list[dict]:
    with open(run.openings_csv, newline="") as fh:
        return list(csv.DictReader(fh))


def lod3_openings(run) -> dict:
    """Window/Door surface counts per building in the written LOD3 file."""
    doc = json.loads(run.city_model.read_text())
    counts = {}
    for oid, obj in doc["CityObjects"].items():
        for g in obj.get("geometry", []):
            if str(g.get("lod", "")).startswith("3"):
                types = [s["type"] for s in g.get("semantics", {}).get("surfaces", [])]
                counts[oid] = (types.count("Window"), types.count("Door"))
    return counts


def test_serial_run_finds_openings(street, serial):
    scene, _ = street
    table = rows(serial)
    counts = serial.summary["counts"]
    assert serial.summary["batch"]["processed"] == counts["buildings"] == 4
    assert len(table) == counts["openings"] >= 10
    assert {r["building_id"] for r in table} <= set(scene.model.city_objects)


@pytest.mark.parametrize("backend", [{"workers": 2}, {"workers": 2, "scheduler": "local-dask"}],
                         ids=["process-pool", "local-dask"])
def test_backends_give_identical_openings(street, serial, tmp_path, backend):
    if "scheduler" in backend:
        pytest.importorskip("distributed")
    _, inputs = street
    run = reconstruct(inputs.city_model, inputs.panoramas, tmp_path / "lod3.city.json", options=ORACLE,
                      resume=False, **backend)
    batch = run.summary["batch"]
    assert batch["processed"] == 4 and batch["counts"] == serial.summary["batch"]["counts"]
    expected = "dask" if "scheduler" in backend else "process pool (2 workers)"
    assert expected in batch["backend"].lower()
    assert rows(run) == rows(serial)
    assert lod3_openings(run) == lod3_openings(serial)


def test_rerun_processes_nothing(street, serial):
    _, inputs = street
    again = reconstruct(inputs.city_model, inputs.panoramas, serial.city_model, options=ORACLE)
    batch = again.summary["batch"]
    assert batch["processed"] == 0
    assert sorted(batch["resumed"]) == sorted(b["building_id"] for b in serial.summary["buildings"])
    assert rows(again) == rows(serial)


def test_subset_then_full_processes_only_the_rest(street, serial, tmp_path):
    _, inputs = street
    order = [b["building_id"] for b in serial.summary["buildings"]]
    first = order[:2]
    out = tmp_path / "lod3.city.json"
    # the subset runs in pool processes: this process never caches its (smaller) job
    part = reconstruct(inputs.city_model, inputs.panoramas, out, options=ORACLE, building_ids=first, workers=2)
    assert part.summary["batch"]["processed"] == 2
    assert {r["building_id"] for r in rows(part)} == set(first)
    full = reconstruct(inputs.city_model, inputs.panoramas, out, options=ORACLE)
    batch = full.summary["batch"]
    assert batch["processed"] == len(order) - 2
    assert sorted(batch["resumed"]) == sorted(first)
    assert rows(full) == rows(serial)


def test_subset_then_full_in_one_process(street, serial, tmp_path):
    _, inputs = street
    order = [b["building_id"] for b in serial.summary["buildings"]]
    out = tmp_path / "lod3.city.json"
    reconstruct(inputs.city_model, inputs.panoramas, out, options=ORACLE, building_ids=order[:2])
    full = reconstruct(inputs.city_model, inputs.panoramas, out, options=ORACLE)
    assert full.summary["batch"]["processed"] == len(order) - 2
    assert rows(full) == rows(serial)
