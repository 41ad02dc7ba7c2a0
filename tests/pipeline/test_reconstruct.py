"""End to end on a small synthetic street: accuracy bands, outputs, resume and bad input."""

import csv
import json
import shutil
import threading

import numpy as np
import pytest

from facadex.apps.demo import write_scene_inputs
from facadex.citymodel.validate import validate
from facadex.errors import CityModelError, CRSError, FacadexError, MetadataError, OutputError
from facadex.evaluate.metrics import evaluate_files
from facadex.pipeline.job import ReconstructOptions
from facadex.pipeline.run import reconstruct
from facadex.pipeline.schedulers import Completed, ProcessPoolBackend
from facadex.pipeline.store import ResultStore
from facadex.synthetic.street import make_street

ORACLE = ReconstructOptions(detector="oracle")


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    folder = tmp_path_factory.mktemp("street")
    scene = make_street(11, 4, kind="mixed")
    inputs = write_scene_inputs(scene, folder, width=1536, seed=3)
    return scene, inputs


@pytest.fixture(scope="module")
def run(street, tmp_path_factory):
    _, inputs = street
    out = tmp_path_factory.mktemp("out")
    return reconstruct(inputs.city_model, inputs.panoramas, out / "lod3.city.json", options=ORACLE,
                       resume=False, report_dir=out / "report")


def test_oracle_accuracy_bands(street, run):
    _, inputs = street
    det = evaluate_files(inputs.truth, run.city_model).overall.as_dict()
    assert 0.8 <= det["precision"] <= 1.0
    assert 0.3 <= det["recall"] <= 1.0  # the street's far sides are seen obliquely or not at all
    assert 0.85 <= det["mean_iou"] <= 1.0
    assert 0.0 <= det["corner_error_median_m"] <= 0.08


def test_outputs_are_valid_and_consistent(run):
    assert validate(run.city_model) == []
    rows = list(csv.DictReader(open(run.openings_csv)))
    counts = run.summary["counts"]
    assert len(rows) == counts["openings"] == counts["windows"] + counts["doors"] > 10
    assert {r["type"] for r in rows} <= {"window", "door"}
    gj = json.loads(run.openings_geojson.read_text())
    assert len(gj["features"]) == len(rows)
    summary = json.loads(run.summary_json.read_text())
    statuses = {b["status"] for b in summary["buildings"]}
    assert statuses <= {"done", "skipped"} and "done" in statuses
    # each object names the panoramas of its own openings; the run's list is the summary's
    doc = json.loads(run.city_model.read_text())
    provs = [o["attributes"]["facadex_provenance"] for o in doc["CityObjects"].values()
             if "facadex_provenance" in o.get("attributes", {})]
    assert provs and all(set(p) >= {"panorama_ids", "camera_model", "detector", "px_per_m"} for p in provs)
    assert not any({"panoramas", "captured"} & set(p) for p in provs)
    used = {r["panorama_id"] for r in rows}
    assert summary["panoramas_used"]["ids"] == sorted(used)
    assert set().union(*(p["panorama_ids"] for p in provs)) == used
    page = run.report.read_text()
    imgs = [s.split('"')[1] for s in page.split('src=')[1:]]
    assert imgs and all((run.report.parent / i).is_file() for i in imgs)


def test_rerun_resumes(street, run):
    _, inputs = street
    again = reconstruct(inputs.city_model, inputs.panoramas, run.city_model, options=ORACLE,
                        report_dir=run.report.parent)
    batch = again.summary["batch"]
    assert batch["processed"] == 0 and len(batch["resumed"]) == run.summary["counts"]["buildings"]
    assert again.summary["counts"]["openings"] == run.summary["counts"]["openings"]


def _copy_inputs(inputs, dst):
    shutil.copytree(inputs.city_model.parent, dst)
    return dst / inputs.city_model.name, dst / inputs.panoramas.name


def test_corrupt_and_misshapen_images_cost_only_their_views(street, tmp_path):
    _, inputs = street
    model, table = _copy_inputs(inputs, tmp_path / "in")
    rows = list(csv.DictReader(open(table)))
    first = tmp_path / "in" / rows[0]["image_path"]
    first.write_bytes(first.read_bytes()[: len(first.read_bytes()) // 3])  # truncated JPEG
    out = reconstruct(model, table, tmp_path / "o.city.json", options=ORACLE, resume=False)
    views = [v for b in json.loads(out.summary_json.read_text())["buildings"] for f in b["facades"] for v in [f]]
    assert views  # the run finished and reported every building
    payload_errors = []
    for p in (tmp_path / "o.work" / "results" / "buildings").glob("*.json"):
        for f in json.loads(p.read_text()).get("payload", {}).get("facades", []):
            payload_errors += [v["error"] for v in f.get("views", []) if "error" in v]
    assert payload_errors and all("ImageError" in e for e in payload_errors)
    assert validate(out.city_model) == []

    import cv2

    second = tmp_path / "in" / rows[1]["image_path"]
    cv2.imwrite(str(second), np.zeros((100, 300, 3), np.uint8))  # 3:1, not a panorama
    out = reconstruct(model, table, tmp_path / "o2.city.json", options=ORACLE, resume=False)
    assert any("not a 2:1" in n for n in out.summary["inputs"]["notes"])


def test_bad_inputs_have_clear_messages(street, tmp_path):
    _, inputs = street
    bad_json = tmp_path / "bad.city.json"
    bad_json.write_text("{not json")
    with pytest.raises(CityModelError):
        reconstruct(bad_json, inputs.panoramas, tmp_path / "x.city.json", options=ORACLE)
    no_pos = tmp_path / "nopos.csv"
    no_pos.write_text("image_id,image_path,heading_deg\na,a.jpg,0\n")
    with pytest.raises(MetadataError):
        reconstruct(inputs.city_model, no_pos, tmp_path / "x.city.json", options=ORACLE)
    far = tmp_path / "far.csv"  # positions in Paris for a model in Amsterdam
    rows = list(csv.DictReader(open(inputs.panoramas)))
    with open(far, "w") as fh:
        w = csv.DictWriter(fh, fieldnames=rows[0].keys())
        w.writeheader()
        for r in rows:
            w.writerow({**r, "lat": 48.85, "lon": 2.35, "image_path": str(inputs.panoramas.parent / r["image_path"])})
    with pytest.raises(CRSError):
        reconstruct(inputs.city_model, far, tmp_path / "x.city.json", options=ORACLE, images_dir=inputs.panoramas.parent)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputError):
        reconstruct(inputs.city_model, inputs.panoramas, blocker / "x.city.json", options=ORACLE)
    with pytest.raises(FacadexError, match="must end in"):
        reconstruct(inputs.city_model, inputs.panoramas, tmp_path / "x.obj", options=ORACLE)
    assert not list(tmp_path.glob("x.*"))  # nothing half-written


def _pose_inputs(street, repeat: int):
    """(façades, ray caster, placed panoramas × ``repeat``, view selection) of the street."""
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.mesh import building_triangles
    from facadex.citymodel.reader import load_city_model
    from facadex.geometry.raycast import RayCaster
    from facadex.panorama.metadata import read_panorama_table
    from facadex.panorama.placement import place_panoramas
    from facadex.reconstruct.views import select_views

    _, inputs = street
    model = load_city_model(inputs.city_model)
    facades = extract_facades(model)
    mesh = building_triangles(model)
    caster = RayCaster.from_building_mesh(mesh)
    records = list(read_panorama_table(inputs.panoramas).records)
    placed = place_panoramas(records, crs=model.crs, origin=model.origin, facades=facades) * repeat
    selection = select_views(facades, placed, caster, widths=1536, building_ids=mesh.building_ids)
    return facades, caster, placed, selection


def test_pose_refinement_in_a_pool_equals_serial(street):
    from facadex.pipeline.job import refine_poses

    facades, caster, placed, selection = _pose_inputs(street, 4)  # 8 tasks
    serial, cpu_here = refine_poses(placed, selection, facades, caster, ORACLE, [], workers=1)
    pooled, cpu_there = refine_poses(placed, selection, facades, caster, ORACLE, [], workers=2)
    assert cpu_here == 0.0 and cpu_there > 0.0  # the pool's CPU is reported, this process's is not
    for a, b in zip(serial, pooled):
        np.testing.assert_allclose(a.position, b.position)
        assert a.heading_grid_deg == b.heading_grid_deg
    # exact poses: whatever is accepted stays within centimetres of the truth
    for a, p in zip(serial, placed):
        assert np.linalg.norm(a.position - p.position) < 0.1


def test_a_pose_item_no_backend_reports_keeps_its_pose_with_a_note(street, monkeypatch):
    """An item taken but never reported (a client thread gone) is a note, not a TypeError."""
    from facadex.pipeline import job

    class LosesOne:  # takes the first item before the pool starts and never reports it
        def __init__(self, fn, source):
            self.lost = next(source)

        def stop(self):
            pass

        def join(self):
            return []

    monkeypatch.setattr(job, "ClientWorker", LosesOne)
    facades, caster, placed, selection = _pose_inputs(street, 2)  # 4 tasks: a pool on 2 workers
    notes: list[str] = []
    out, _ = job.refine_poses(placed, selection, facades, caster, ORACLE, notes, workers=2)
    lost = [n for n in notes if n.endswith("not refined: its fit reported no result")]
    assert len(lost) == 1
    k = next(i for i, p in enumerate(placed) if lost[0].startswith(f"pose of {p.image_id} "))
    np.testing.assert_array_equal(out[k].position, placed[k].position)


class _InProcessPool(ProcessPoolBackend):
    """A process pool in name whose "workers" run here, its first result held back
    until ``hold_until`` is set (a pool still starting), so the client worker's share
    does not depend on a race."""

    def __init__(self, workers, hold_until, **kwargs):
        super().__init__(workers, **kwargs)
        self.hold_until = hold_until

    def map_unordered(self, fn, items):
        for n, item in enumerate(items):
            try:
                done = Completed(item, fn(item), None)
            except Exception as exc:  # noqa: BLE001 - reported with the item, as the pool does
                done = Completed(item, None, exc)
            if n == 0:
                assert self.hold_until.wait(120), "the client worker fitted nothing"
            yield done


def _counting_client_worker(monkeypatch, fitted: list, first_fit: threading.Event):
    from facadex.pipeline import job

    class Counting(job.ClientWorker):
        def __init__(self, fn, source):
            def counted(item):
                try:
                    return fn(item)
                finally:
                    fitted.append(item[0])
                    first_fit.set()
            super().__init__(counted, source)

    monkeypatch.setattr(job, "ClientWorker", Counting)


def test_pose_fits_shared_with_the_client_equal_serial(street, monkeypatch):
    from facadex.pipeline.job import refine_poses

    facades, caster, placed, selection = _pose_inputs(street, 2)  # 4 tasks on 2 "workers"
    serial_notes, serial_res = [], {}
    serial, _ = refine_poses(placed, selection, facades, caster, ORACLE, serial_notes, workers=1,
                             residuals=serial_res)
    fitted, first_fit = [], threading.Event()
    _counting_client_worker(monkeypatch, fitted, first_fit)
    shared_notes, shared_res = [], {}
    shared, _ = refine_poses(placed, selection, facades, caster, ORACLE, shared_notes,
                             backend=_InProcessPool(2, first_fit), residuals=shared_res)
    assert 1 <= len(fitted) < len(placed)  # the client fitted some, the pool the rest
    for a, b in zip(serial, shared):
        np.testing.assert_array_equal(a.position, b.position)
        assert a.heading_grid_deg == b.heading_grid_deg
    assert shared_notes == serial_notes and shared_res == serial_res


def test_no_client_worker_beside_a_fork_pool(street, monkeypatch):
    from facadex.pipeline.job import refine_poses

    facades, caster, placed, selection = _pose_inputs(street, 2)
    fitted, first_fit = [], threading.Event()
    _counting_client_worker(monkeypatch, fitted, first_fit)
    first_fit.set()  # nothing to wait for: the pool fits alone
    notes = []
    refine_poses(placed, selection, facades, caster, ORACLE, notes,
                 backend=_InProcessPool(2, first_fit, start_method="fork"))
    assert fitted == [] and notes[-1].startswith("pose refined for")


def test_pose_refinement_on_dask_equals_serial(street, tmp_path):
    """The pose fits run on a Dask cluster too (its workers read the mesh from a file)."""
    pytest.importorskip("distributed")
    from facadex.pipeline.job import refine_poses
    from facadex.pipeline.schedulers import DaskBackend

    facades, caster, placed, selection = _pose_inputs(street, 3)
    serial, _ = refine_poses(placed, selection, facades, caster, ORACLE, [], workers=1)
    notes = []
    with DaskBackend("local-dask", workers=2) as backend:
        remote, cpu = refine_poses(placed, selection, facades, caster, ORACLE, notes, backend=backend,
                                   mesh_path=tmp_path / "mesh.npz")
    assert cpu > 0.0  # the fits ran in the cluster's worker processes
    assert (tmp_path / "mesh.npz").is_file()
    for a, b in zip(serial, remote):
        np.testing.assert_allclose(a.position, b.position)
        assert a.heading_grid_deg == b.heading_grid_deg
    assert notes[-1].startswith("pose refined for")


def test_a_pose_fit_that_crashes_keeps_the_published_pose(street, monkeypatch):
    import facadex.reconstruct.pose as pose
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.mesh import building_triangles
    from facadex.citymodel.reader import load_city_model
    from facadex.geometry.raycast import RayCaster
    from facadex.panorama.metadata import read_panorama_table
    from facadex.panorama.placement import place_panoramas
    from facadex.pipeline.job import refine_poses
    from facadex.reconstruct.views import select_views

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(pose, "refine_pose", broken)
    _, inputs = street
    model = load_city_model(inputs.city_model)
    facades = extract_facades(model)
    mesh = building_triangles(model)
    caster = RayCaster.from_building_mesh(mesh)
    placed = place_panoramas(list(read_panorama_table(inputs.panoramas).records), crs=model.crs,
                             origin=model.origin, facades=facades)
    selection = select_views(facades, placed, caster, widths=1536, building_ids=mesh.building_ids)
    notes = []
    out, _ = refine_poses(placed, selection, facades, caster, ORACLE, notes, workers=1)
    assert [p.position.tolist() for p in out] == [p.position.tolist() for p in placed]
    assert any("not refined: RuntimeError: boom" in n for n in notes)
    assert notes[-1].startswith("pose refined for 0 of")


def test_changed_options_are_refused_before_any_work(street, run):
    from facadex.pipeline.store import ManifestMismatchError

    _, inputs = street
    job = run.work_dir / "job" / "index.pkl"
    before = job.stat().st_mtime_ns
    with pytest.raises(ManifestMismatchError, match="px_per_m"):
        reconstruct(inputs.city_model, inputs.panoramas, run.city_model,
                    options=ReconstructOptions(detector="oracle", px_per_m=10.0), report_dir=run.report.parent)
    assert job.stat().st_mtime_ns == before  # the earlier run's job is untouched


def test_cli_workers_default_to_the_cores(street, tmp_path, monkeypatch):
    """``facadex reconstruct`` without ``--workers`` asks for one process per usable core."""
    from click.testing import CliRunner

    import facadex.cli.reconstruct as cli_mod
    from facadex.cli.reconstruct import reconstruct as command
    from facadex.pipeline.schedulers import default_workers

    seen = {}

    def fake(*args, workers, **kwargs):
        seen["workers"] = workers
        raise SystemExit(0)

    monkeypatch.setattr(cli_mod, "run", fake)  # the command calls run.reconstruct as `run`
    _, inputs = street
    args = ["--city-model", str(inputs.city_model), "--panoramas", str(inputs.panoramas),
            "--out", str(tmp_path / "o.city.json")]
    CliRunner().invoke(command, args)
    assert seen["workers"] is None  # resolved by run.reconstruct to default_workers()
    CliRunner().invoke(command, args + ["--workers", "3"])
    assert seen["workers"] == 3
    assert default_workers() >= 1


def test_facades_seen_twice_carry_their_views_agreement(run):
    store = ResultStore(run.work_dir / "results")
    done = [f for oc in store.iter_outcomes() for f in (oc.payload or {}).get("facades", []) if f["status"] == "done"]
    twice = [f for f in done if len(f["views"]) > 1]
    once = [f for f in done if len(f["views"]) == 1]
    assert twice
    assert all(f["agreement"] is None for f in once)  # one view: nothing to agree with
    # the oracle's openings from two good views of one wall agree closely
    assert all(0.5 <= f["agreement"] <= 1.0 for f in twice), [f["agreement"] for f in twice]


def test_a_levelling_that_cannot_be_measured_keeps_the_pose_fit(street, monkeypatch):
    """The levelling is optional evidence: a panorama whose levelling decode or measurement
    fails is fitted as if none were asked for, and its note says why."""
    import facadex.pipeline.job as job
    import facadex.reconstruct.level as level
    import facadex.reconstruct.pose as pose
    from facadex.errors import ImageError

    facades, caster, placed, selection = _pose_inputs(street, 1)
    plain, _ = job.refine_poses(placed, selection, facades, caster, ORACLE, [], workers=1)
    fit = pose.refine_pose

    def fit_asking_for_the_level(*args, level=None, **kwargs):
        if level is not None:
            assert level() is None  # what the fit gets from a failed measurement
        return fit(*args, level=None, **kwargs)

    def unreadable(p):
        raise ImageError(f"{p.image_id}: truncated JPEG")

    monkeypatch.setattr(level, "level_worth_measuring", lambda *a, **k: True)
    monkeypatch.setattr(pose, "refine_pose", fit_asking_for_the_level)
    monkeypatch.setattr(job, "_measured_level", unreadable)
    notes: list[str] = []
    out, _ = job.refine_poses(placed, selection, facades, caster, ORACLE, notes, workers=1)
    assert [p.position.tolist() for p in out] == [p.position.tolist() for p in plain]
    assert any("not measured" in n and "truncated JPEG" in n for n in notes)
