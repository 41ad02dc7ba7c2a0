"""A worker loads the shard of the job its buildings need, never the whole district.

The district is ``benchmarks/district.py``'s: a rendered 4-building street (512 px, oracle
detector, pose refinement off) repeated on a grid. A building run from its shard must give
exactly the outcome it gets from the whole job, and a shard must not grow with the
district (what keeps a worker's memory flat from 1k to 5k buildings).
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from facadex.citymodel import lod3
from facadex.citymodel.lod3 import build_lod3_document, cut_facades, lod3_source
from facadex.citymodel.reader import load_city_model
from facadex.errors import InputError
from facadex.panorama.metadata import read_panorama_table
from facadex.pipeline import job as job_module
from facadex.pipeline.job import (
    LOD3_CUT_KEY,
    BuildingWorker,
    ReconstructOptions,
    facades_and_mesh_on,
    job_shard,
    opening_from_dict,
    opening_to_dict,
    prepare_job,
    process_building,
    read_job_of,
    save_job_shards,
    spatial_order,
)
from facadex.pipeline.schedulers import Backend, Completed
from tests.pipeline.conftest import load_district_module

OPTIONS = ReconstructOptions(detector="oracle", refine_pose=False)


def _job(street, folder: Path, copies: int):
    d = load_district_module().make_district(street.city_model, street.panoramas, folder, copies=copies)
    job = prepare_job(load_city_model(d.city_model), read_panorama_table(d.panoramas), OPTIONS)
    return job, spatial_order(job.facades, job.facades_by_building)


@pytest.fixture(scope="module")
def jobs(street, tmp_path_factory):
    return {n: _job(street, tmp_path_factory.mktemp(f"d{n}"), n) for n in (3, 9)}


def _comparable(outcome) -> tuple:
    payload = {k: v for k, v in (outcome.payload or {}).items() if k not in ("timings", "cpu_timings")}
    return outcome.building_id, outcome.status, outcome.reason, payload


def test_a_building_from_its_shard_gets_the_same_outcome(jobs):
    job, order = jobs[3]
    ids = order[4:12]  # a stretch of spatial order over two copies of the street
    shard = job_shard(job, ids)
    assert sorted(shard.facades_by_building) == sorted(ids)
    assert 0 < len(shard.mesh_triangles) < len(job.mesh_triangles)
    assert set(shard.panoramas) < set(job.panoramas)
    assert {c.image_id for v in shard.views.values() for c in v} == set(shard.panoramas)
    done = 0
    for b in ids:
        whole, part = process_building(b, job), process_building(b, shard)
        assert _comparable(part) == _comparable(whole), b
        done += whole.status == "done"
    assert done >= 6


def test_shards_do_not_grow_with_the_district(jobs):
    (small, s_order), (large, l_order) = jobs[3], jobs[9]
    assert len(large.facades) == 3 * len(small.facades)
    # copy 0 of the street (its own ids), in each district
    a = job_shard(small, [b for b in s_order if "~" not in b])
    b = job_shard(large, [b for b in l_order if "~" not in b])
    assert sorted(a.facades) == sorted(b.facades)
    assert len(a.mesh_triangles) == len(b.mesh_triangles) and len(a.panoramas) == len(b.panoramas)
    sa, sb = len(pickle.dumps(a)), len(pickle.dumps(b))
    whole_a, whole_b = len(pickle.dumps(small)), len(pickle.dumps(large))
    assert whole_b > 2.5 * whole_a  # the whole job grows with the district ...
    assert sb < 1.1 * sa  # ... a shard only by the list of building ids (a few bytes each)


def test_saved_shards_serve_every_building_through_the_index(jobs, tmp_path):
    job, order = jobs[3]
    index = save_job_shards(job, order, tmp_path / "job", shard_buildings=5)
    shards = sorted(p.name for p in (tmp_path / "job").glob("shard-*.pkl"))
    assert len(shards) == -(-len(order) // 5)
    with open(index, "rb") as fh:
        where = pickle.load(fh)["shards"]
    assert set(where) == set(order) and set(where.values()) == set(shards)
    work = pickle.loads(pickle.dumps(BuildingWorker(index)))  # what a worker receives: a path
    for b in (order[0], order[7], order[-1]):
        assert _comparable(work(b)) == _comparable(process_building(b, job))
    with pytest.raises(InputError, match="not in the job"):
        work("no-such-building")
    # a rewrite (another run in the same folder) replaces every shard: none of the old stays
    save_job_shards(job, order[:6], tmp_path / "job", shard_buildings=4)
    assert sorted(p.name for p in (tmp_path / "job").glob("shard-*.pkl")) == ["shard-00000.pkl", "shard-00001.pkl"]


def test_a_finished_runs_job_is_read_back_by_building(jobs, tmp_path):
    job, order = jobs[3]
    save_job_shards(job, order, tmp_path / "job", shard_buildings=5)
    for b in (order[0], order[-1]):
        got = read_job_of(tmp_path, b)
        assert b in got.facades_by_building
        assert set(got.facades_by_building[b]) == set(job.facades_by_building[b])
        assert set(got.panoramas) <= set(job.panoramas)
    with pytest.raises(InputError, match="not in the job"):
        read_job_of(tmp_path, "no-such-building")
    with pytest.raises(InputError, match="run reconstruct first"):
        read_job_of(tmp_path / "elsewhere", order[0])


def test_a_shard_keeps_the_triangles_between_its_cameras_and_facades(jobs):
    job, order = jobs[3]
    ids = order[4:12]
    shard = job_shard(job, ids)
    tri = job.mesh_triangles[..., :2]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    needed = np.zeros(len(tri), bool)
    for f in shard.facades:  # what a ray from a camera of the façade's views to the façade can meet
        pts = np.concatenate([job.facades[f].to_local(np.asarray(job.facades[f].polygon_uv, float))[:, :2]]
                             + [np.asarray(job.panoramas[c.image_id].position)[None, :2] for c in shard.views.get(f, ())])
        needed |= np.all(hi >= pts.min(axis=0), axis=1) & np.all(lo <= pts.max(axis=0), axis=1)
    kept = {t.tobytes() for t in shard.mesh_triangles}
    assert {t.tobytes() for t in job.mesh_triangles[needed]} <= kept
    assert needed.sum() <= len(kept) < len(job.mesh_triangles)


def test_meets_boxes_never_misses_and_rarely_keeps_more():
    from facadex.pipeline.job import _meets_boxes

    rng = np.random.default_rng(0)
    boxes = [(np.array([0.0, 0.0]), np.array([10.0, 3.0])), (np.array([100.0, 50.0]), np.array([104.0, 58.0]))]
    lo = rng.uniform(-20, 130, (5000, 2))
    hi = lo + rng.uniform(0, 8, (5000, 2))
    exact = np.zeros(len(lo), bool)
    for a, b in boxes:
        exact |= np.all(hi >= a, axis=1) & np.all(lo <= b, axis=1)
    got = _meets_boxes(lo, hi, boxes, cell_m=5.0)
    assert not np.any(exact & ~got)  # conservative: nothing a box meets is dropped
    assert exact.sum() >= 30 and got.sum() <= 2 * exact.sum()  # ... and the raster stays tight
    assert not _meets_boxes(lo, hi, []).any()


@pytest.fixture(scope="module")
def cut_run(street, jobs, tmp_path_factory):
    """Every building of the 3-copy district run from shards that carry the LOD3 sources."""
    job, order = jobs[3]
    d = load_district_module().make_district(street.city_model, street.panoramas, tmp_path_factory.mktemp("cut"), copies=3)
    model = load_city_model(d.city_model)
    work = BuildingWorker(save_job_shards(job, order, tmp_path_factory.mktemp("job"), model=model))
    outcomes = [json.loads(work(b).to_json()) for b in order]  # as the store keeps them
    return job, model, outcomes


def _lod3_inputs(job, outcomes):
    openings = [opening_from_dict(f["facade_id"], o) for oc in outcomes for f in oc["payload"].get("facades", [])
                for o in f.get("openings", [])]
    seen = {f["facade_id"] for oc in outcomes for f in oc["payload"].get("facades", []) if f["status"] == "done"}
    precut = {k: v for oc in outcomes for k, v in oc["payload"].get(LOD3_CUT_KEY, {}).items()}
    return [f for f in job.facades.values() if f.facade_id in seen], openings, precut


def test_workers_cut_the_lod3_walls_and_the_writer_only_places_them(cut_run, monkeypatch):
    job, model, outcomes = cut_run
    facades, openings, precut = _lod3_inputs(job, outcomes)
    assert len(openings) >= 50 and set(precut) == {f.facade_id for f in facades}
    assert all(oc["payload"]["cpu_timings"]["lod3_cut"] > 0 for oc in outcomes if LOD3_CUT_KEY in oc["payload"])
    reference = build_lod3_document(model, facades, openings)

    def no_cutting(*args, **kwargs):
        raise AssertionError("the writer cut a façade that a worker had cut")

    monkeypatch.setattr(lod3, "_arrange", no_cutting)
    monkeypatch.setattr(lod3, "_Lifter", no_cutting)  # nor lifted any vertex: it only welds them
    monkeypatch.setattr(lod3, "_pieces_of", no_cutting)
    assert build_lod3_document(model, facades, openings, precut=precut) == reference


def test_a_cut_record_that_does_not_fit_is_ignored(cut_run):
    job, model, outcomes = cut_run
    facades, openings, precut = _lod3_inputs(job, outcomes)
    reference = build_lod3_document(model, facades, openings)
    fid = next(f for f, r in precut.items() if r["kept"])
    other = dict(precut)
    other[fid] = {**precut[fid], "opts": {**precut[fid]["opts"], "snap_m": 0.05}}  # other options
    assert build_lod3_document(model, facades, openings, precut=other) == reference
    moved = [o if o.facade_id != fid else opening_from_dict(fid, {**opening_to_dict(o), "score": 0.123})
             for o in openings]  # other openings than the record was cut from
    assert build_lod3_document(model, facades, moved, precut=precut) == build_lod3_document(model, facades, moved)
    broken = {fid: {**precut[fid], "cut": [{"pieces": [999]}]}}  # a damaged record
    assert build_lod3_document(model, facades, openings, precut=broken) == reference
    shifted = {fid: {**precut[fid], "translate": [t + 1.0 for t in precut[fid]["translate"]]}}  # another grid
    assert build_lod3_document(model, facades, openings, precut=shifted) == reference
    cut = precut[fid]["cut"]
    far = [{**cut[0], "walls": [[[len(model.vertices) + 5, 0, 1]]]}, *cut[1:]]  # a vertex the model lacks
    assert build_lod3_document(model, facades, openings, precut={fid: {**precut[fid], "cut": far}}) == reference


def test_a_lod3_source_holds_only_its_buildings_geometry(cut_run):
    job, model, _ = cut_run
    b = next(iter(job.facades_by_building))
    fs = [job.facades[f] for f in job.facades_by_building[b]]
    src = lod3_source(model, fs)
    assert set(src.model.city_objects) == {r.object_id for f in fs for r in f.surfaces}
    assert 0 < len(src.model.vertices) < len(model.vertices) / 5
    np.testing.assert_array_equal(model.vertices[src.vertex_ids], src.model.vertices)
    assert cut_facades(src, fs, []) == cut_facades(model, fs, [])  # the same cut from the part as from the whole


def test_views_selected_in_stretches_are_those_of_one_call(street, tmp_path):
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.mesh import building_triangles
    from facadex.geometry.raycast import RayCaster
    from facadex.panorama.decode import read_panorama_size
    from facadex.panorama.placement import place_panoramas
    from facadex.pipeline.job import select_views_on
    from facadex.pipeline.schedulers import SerialBackend
    from facadex.reconstruct.views import select_views

    d = load_district_module().make_district(street.city_model, street.panoramas, tmp_path / "d", copies=6)
    model = load_city_model(d.city_model)
    facades = extract_facades(model)
    mesh = building_triangles(model)
    placed = place_panoramas(list(read_panorama_table(d.panoramas).records), crs=model.crs, origin=model.origin,
                             facades=facades)
    widths = {p.image_id: read_panorama_size(p.record.image_path)[0] for p in placed}
    rules = {"max_distance_m": 60.0, "max_angle_deg": 75.0, "min_visible_fraction": 0.3, "max_views": 2,
             "px_per_m": 20.0}
    whole = select_views(facades, placed, RayCaster.from_building_mesh(mesh), widths=widths,
                         building_ids=mesh.building_ids, **rules)
    parts, cpu = select_views_on(SerialBackend(), facades, placed, mesh, widths, rules, shard_buildings=3)
    assert len(whole.chosen) >= len(facades) // 5 and whole.rejections  # the street fronts are seen
    assert parts.chosen == whole.chosen and list(parts.chosen) == list(whole.chosen)
    assert parts.rejections == whole.rejections
    assert cpu > 0


class _Shipping(Backend):
    """Two 'workers' in this process: each item and result goes through pickle, as to a pool."""

    calls = 0

    @property
    def workers(self):
        return 2

    def map_unordered(self, fn, items):
        type(self).calls += 1
        for item in items:
            shipped = pickle.loads(pickle.dumps(item))
            yield Completed(item, pickle.loads(pickle.dumps(fn(shipped))), None)


def test_facades_and_mesh_made_in_stretches_are_those_of_one_call(street, tmp_path):
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.mesh import building_triangles

    d = load_district_module().make_district(street.city_model, street.panoramas, tmp_path / "d", copies=5)
    model = load_city_model(d.city_model)
    whole, mesh = extract_facades(model), building_triangles(model)
    facades, parts, cpu = facades_and_mesh_on(_Shipping(), model, stretch_buildings=3)  # stretches across copies
    assert len(whole) >= 20 and [f.facade_id for f in facades] == [f.facade_id for f in whole]
    for a, b in zip(facades, whole):
        assert a.object_ids == b.object_ids and a.lod == b.lod
        np.testing.assert_array_equal(a.polygon_uv, b.polygon_uv)
        assert [s.surfaces for s in a.segments] == [s.surfaces for s in b.segments]
        np.testing.assert_array_equal(np.array([s.origin for s in a.segments]), np.array([s.origin for s in b.segments]))
    assert parts.building_ids == mesh.building_ids
    np.testing.assert_array_equal(parts.triangles, mesh.triangles)
    np.testing.assert_array_equal(parts.building_index, mesh.building_index)
    assert cpu > 0


def test_the_preparation_on_workers_is_the_preparation_here(jobs, street, tmp_path, monkeypatch):
    job, _ = jobs[3]
    d = load_district_module().make_district(street.city_model, street.panoramas, tmp_path / "d", copies=3)
    model, table = load_city_model(d.city_model), read_panorama_table(d.panoramas)
    _Shipping.calls = 0
    here = prepare_job(model, table, OPTIONS, backend=_Shipping())
    assert _Shipping.calls == 0  # a small model's façades and first views are made here
    monkeypatch.setattr(job_module, "FACADES_ON_WORKERS_MIN_BUILDINGS", 1)
    _Shipping.calls = 0
    there = prepare_job(model, table, OPTIONS, backend=_Shipping())
    assert _Shipping.calls == 2  # the façades and the mesh, then the views, on the 'workers'
    assert list(here.facades) == list(there.facades) and here.views == there.views
    assert list(there.facades) == list(job.facades)
    assert there.views == job.views and there.rejections == job.rejections
    assert there.decode_widths == job.decode_widths
    np.testing.assert_array_equal(there.mesh_triangles, job.mesh_triangles)


def test_a_child_linked_one_way_stays_one_building_in_the_stretches(street, tmp_path):
    """A part listed in a building's ``children`` without ``parents`` of its own is a building
    of the file (top level); a stretch's part holds it as its parent's child too, and must
    not count it again there: façades and mesh equal one call over the model."""
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.mesh import building_triangles
    from facadex.citymodel.reader import building_ids

    doc = json.loads(Path(street.city_model).read_text())
    ids = [k for k, v in doc["CityObjects"].items() if v.get("type") == "Building" and not v.get("parents")]
    parent, child = ids[0], ids[1]
    doc["CityObjects"][parent].setdefault("children", []).append(child)
    doc["CityObjects"][child]["type"] = "BuildingPart"  # no "parents": the link goes one way
    path = tmp_path / "one_way.city.json"
    path.write_text(json.dumps(doc))
    model = load_city_model(path)
    assert child in building_ids(model)
    whole, mesh = extract_facades(model), building_triangles(model)
    facades, parts, _ = facades_and_mesh_on(_Shipping(), model, stretch_buildings=1)
    assert [f.facade_id for f in facades] == [f.facade_id for f in whole]
    assert parts.building_ids == mesh.building_ids
    np.testing.assert_array_equal(parts.building_index, mesh.building_index)


@pytest.mark.parametrize("n, workers, stretch, tasks", [
    (70, 2, 18, (18, 18, 18, 16)), (100, 2, 25, (25, 25, 25, 25)), (65, 1, 22, (22, 22, 21)),
    (40, 2, 20, (20, 20)), (33, 4, 9, (9, 9, 9, 6)),
])
def test_the_selection_stretches_are_even(n, workers, stretch, tasks):
    """A multiple of ``workers`` tasks of at most SHARD_BUILDINGS, the last not a short tail."""
    s = job_module.selection_stretch(n, workers)
    assert s == stretch <= job_module.SHARD_BUILDINGS
    assert tuple(len(range(n)[i:i + s]) for i in range(0, n, s)) == tasks
