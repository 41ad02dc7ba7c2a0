"""The accuracy benchmark: its pieces on hand-made cases, and a tiny run asserting the Must-hold.

The tiny run (one short street, oracle detector, exact poses, 20 px/m, 4096 px panoramas)
takes ~30 s on two busy cores: it renders two panoramas at the issue's size and runs the
pipeline twice (exact and paper camera). It is the only end-to-end check of the Must-hold
bands, hence the time.
"""

from __future__ import annotations

import csv
import math

import pytest
from click.testing import CliRunner

from facadex.apps.accuracy import (
    EXACT,
    REALISTIC,
    BenchmarkSet,
    MustHoldPass,
    PoseNoise,
    StreetSpec,
    markdown_must_hold,
    markdown_table,
    pool_scores,
    run_accuracy_benchmark,
    subset_scores,
    write_benchmark_inputs,
)
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.errors import InputError
from facadex.evaluate.metrics import evaluate_openings
from facadex.pipeline.results import facades_within


def _op(fid, u0, v0, u1, v1, kind="window"):
    return Opening(fid, kind, rectangle_uv(u0, v0, u1, v1))


# ------------------------------------------------------------------------------- pieces
def test_facades_within_needs_every_view_inside_inclusive_limits():
    views = {
        "edge": [{"distance_m": 30.0, "angle_deg": 60.0}],
        "far": [{"distance_m": 30.01, "angle_deg": 0.0}],
        "steep": [{"distance_m": 5.0, "angle_deg": 60.5}],
        "mixed": [{"distance_m": 10.0, "angle_deg": 10.0}, {"distance_m": 41.0, "angle_deg": 10.0}],
        "none": [],
    }
    assert facades_within(views, 30.0, 60.0) == {"edge"}
    assert facades_within(views, 50.0, 61.0) == {"edge", "far", "steep", "mixed"}


def test_pool_scores_pools_counts_and_corners_not_medians():
    # scene A: two windows found exactly; scene B: one window shifted by 0.25 m in u
    # (IoU 0.75/1.25 = 0.6, four corners 0.25 m off) and one missed
    a = evaluate_openings([_op("A", 0, 0, 1, 1), _op("A", 2, 0, 3, 1)],
                          [_op("A", 0, 0, 1, 1), _op("A", 2, 0, 3, 1)], {"A": 20.0})
    b = evaluate_openings([_op("B", 0, 0, 1, 1), _op("B", 5, 0, 6, 1)],
                          [_op("B", 0.25, 0, 1.25, 1)], {"B": 10.0})
    p = pool_scores([a, b])
    assert (p.n_truth, p.n_pred, p.tp) == (4, 3, 3)
    assert p.precision == pytest.approx(1.0) and p.recall == pytest.approx(0.75)
    assert p.f1 == pytest.approx(2 * 0.75 / 1.75)
    assert p.mean_iou == pytest.approx((1 + 1 + 0.6) / 3)
    # 12 corners: 8 at 0, 4 at 0.25 → median 0, p95 0.25; a median of medians would be 0.125
    assert p.corner_error_median_m == pytest.approx(0.0)
    assert p.corner_error_p95_m == pytest.approx(0.25)
    # WWR: A exact (0), B truth 2/10, pred 1/10 → mean over the two façades 0.05
    assert p.n_facades_wwr == 2 and p.wwr_abs_error_mean == pytest.approx(0.05)


def test_pool_scores_of_nothing_found():
    r = evaluate_openings([_op("A", 0, 0, 1, 1)], [], {"A": 5.0})
    p = pool_scores([r])
    assert p.recall == 0.0 and p.tp == 0 and math.isnan(p.mean_iou) and math.isnan(p.corner_error_median_m)


class _Facade:
    def __init__(self, fid):
        self.facade_id = fid


class _Scene:
    def __init__(self, facades, openings, areas):
        self.facades = [_Facade(f) for f in facades]
        self.openings = openings
        self._areas = areas

    def facade_areas(self):
        return dict(self._areas)


def test_subset_scores_keeps_only_facades_within_the_limits():
    truth = [_op("near", 0, 0, 1, 1), _op("far", 0, 0, 1, 1)]
    scene = _Scene(["near", "far"], truth, {"near": 10.0, "far": 10.0})
    pred = [_op("near", 0, 0, 1, 1), _op("far", 3, 0, 4, 1)]  # the far one is wrong
    views = {"near": [{"distance_m": 12, "angle_deg": 20}], "far": [{"distance_m": 35, "angle_deg": 20}]}
    ev, n = subset_scores(scene, pred, views, 30.0, 60.0)
    assert n == 1 and (ev.overall.n_truth, ev.overall.tp) == (1, 1) and ev.overall.mean_iou == pytest.approx(1.0)
    with pytest.raises(InputError, match="not in the scene"):
        subset_scores(scene, pred, {**views, "ghost": []}, 30.0, 60.0)


def test_markdown_prints_missing_values_as_dashes():
    r = evaluate_openings([_op("A", 0, 0, 1, 1)], [], {"A": 5.0})
    from facadex.apps.accuracy import RunScores, SubsetScores

    row = RunScores("oracle", "paper", "exact", 2048, 1, 0, 1, pool_scores([r]), float("nan"), 0, 1.5, 0.5)
    line = markdown_table([row]).splitlines()[2]
    assert line.startswith("| oracle | paper | exact | 1 / 0 / 0 | – | – | – |") and line.endswith("| – | 1.50 | 0.50 |")
    sub = SubsetScores(4096, "spherical", 1, pool_scores([r]), "4096 px")
    assert not sub.holds and markdown_must_hold([sub]).splitlines()[2].endswith("| 0.000 | no |")


def test_benchmark_set_needs_streets_and_the_exact_level():
    with pytest.raises(InputError):
        BenchmarkSet(streets=())
    with pytest.raises(InputError):
        BenchmarkSet(streets=(StreetSpec("mixed", 1, 2),), noise=(REALISTIC,))
    assert PoseNoise("x").is_exact and not REALISTIC.is_exact
    assert REALISTIC.table_kwargs() == {"gps_sigma_m": 1.0, "heading_sigma_deg": 1.0, "height_sigma_m": 0.5,
                                        "pitch_sigma_deg": 0.0, "roll_sigma_deg": 0.0}
    assert MustHoldPass(4096, 0.0).label == "4096 px, no occluders"
    assert MustHoldPass(4096, 0.0, attachments=False).label == "4096 px, no occluders or balconies/awnings"
    assert StreetSpec("mixed", 3, 2, occluder_density=0.0, attachments=False).label == "mixed3_occ0_noatt"


def test_inputs_share_images_and_differ_only_by_the_injected_pose_errors(tmp_path):
    from facadex.citymodel.opening import rectangle_uv as r
    from facadex.synthetic.street import make_box_scene

    scene = make_box_scene([("window", r(2, 3, 3.2, 4.5))], distance_m=10.0)
    big = PoseNoise("big", gps_sigma_m=5.0, heading_sigma_deg=3.0, height_sigma_m=1.0)
    inp = write_benchmark_inputs(scene, tmp_path, width=256, noise=(EXACT, big), seed=3)
    assert inp.n_panoramas == 1 and set(inp.tables) == {"exact", "big"}
    rows = {k: list(csv.DictReader(open(p))) for k, p in inp.tables.items()}
    e, n = rows["exact"][0], rows["big"][0]
    assert e["image_path"] == n["image_path"] and (tmp_path / e["image_path"]).is_file()
    assert (tmp_path / e["image_path"].replace(".jpg", ".labels.npz")).is_file()
    assert inp.truth.is_file() and inp.city_model.is_file()
    # the exact table puts the camera where it was rendered: 2 m above the ground, heading 0 (grid)
    z = float(scene.model.origin[2]) + scene.cameras[0].position[2]
    assert float(e["camera_z_m"]) == pytest.approx(z, abs=1e-3)
    dz = abs(float(n["camera_z_m"]) - z)
    dlat_m = abs(float(n["lat"]) - float(e["lat"])) * 111_000
    assert 0 < dz < 5.0 and 0 < dlat_m < 30.0  # σ 1 m and 5 m: moved, not wildly
    assert float(n["heading_deg"]) != pytest.approx(float(e["heading_deg"]), abs=1e-4)


def test_cli_accuracy_help_names_its_options():
    from facadex.cli.main import cli

    out = CliRunner().invoke(cli, ["benchmark", "accuracy", "--help"]).output
    for opt in ("--quick", "--out", "--width", "--must-hold-width", "--detector", "--photos", "--data"):
        assert opt in out
    both = CliRunner().invoke(cli, ["benchmark", "accuracy", "--quick", "--photos"])
    assert both.exit_code == 2 and "choose one" in both.output
    for args, why in ((["--data", "/tmp"], "goes with --photos"),
                      (["--photos", "--must-hold-width", "4096"], "no Must-hold renderings")):
        res = CliRunner().invoke(cli, ["benchmark", "accuracy", *args])
        assert res.exit_code == 2 and why in res.output, res.output


def test_photo_streets_wear_validation_photos_whose_boxes_are_the_truth(shared_data):
    from facadex.apps.accuracy import FULL_SET, PHOTO_SET
    from facadex.datasets.cmp_photos import cmp_photos

    street = StreetSpec("mixed", 3, 3, photo_fraction=1.0)
    assert street.label == "mixed3_photo1"
    with pytest.raises(InputError, match="photos"):
        street.make_scene()
    plain = StreetSpec("mixed", 3, 3).make_scene()
    photos = cmp_photos(shared_data, "val")
    dressed = street.make_scene(photos)
    # same buildings and cameras; the openings are now the photos' boxes
    assert [f.facade_id for f in dressed.facades] == [f.facade_id for f in plain.facades]
    assert len(dressed.cameras) == len(plain.cameras)
    assert {o.facade_id for o in dressed.openings} <= {o.facade_id for o in plain.openings}
    assert sorted(o.polygon_uv.tobytes() for o in dressed.openings) != sorted(o.polygon_uv.tobytes() for o in plain.openings)
    assert [s.seed for s in PHOTO_SET.streets] == [s.seed for s in FULL_SET.streets]
    assert all(s.photo_fraction == 1.0 for s in PHOTO_SET.streets) and PHOTO_SET.camera_models == ("spherical",)


# ------------------------------------------------------------------------------- tiny run
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One short street (3 buildings, 1 panorama at 4096 px, no occluders or balconies), oracle, exact poses."""
    bench = BenchmarkSet(streets=(StreetSpec("mixed", 5, 3, max_cameras=1, occluder_density=0.0, attachments=False),),
                         width=4096,
                         detectors=("oracle",), noise=(EXACT,))
    out = tmp_path_factory.mktemp("accuracy")
    return bench, run_accuracy_benchmark(out, bench), out


def _subsets(res):
    floor, reg, exact, paper = res.must_hold
    assert floor.label.startswith("truth rasterised at 20 px/m") and reg.label.startswith("truth through the regul")
    assert exact.label == paper.label == "4096 px (main runs)"
    assert reg.scores.n_truth == exact.scores.n_truth and reg.scores.mean_iou >= 0.9
    return floor, exact, paper


def test_tiny_run_must_hold_with_the_exact_camera(tiny):
    bench, res, out = tiny
    floor, exact, paper = _subsets(res)
    assert (exact.camera_model, paper.camera_model) == ("spherical", "paper")
    assert exact.n_facades == paper.n_facades >= 3
    s = exact.scores
    assert s.n_truth >= 40 and s.recall >= 0.95 and s.precision >= 0.95
    # the Must-hold bands (and a floor: a 20 px/m grid cannot be perfect)
    assert 0.005 <= s.corner_error_median_m <= 0.05
    assert 0.95 <= s.mean_iou <= 0.995
    assert exact.holds
    # a perfect detector on the 20 px/m grid: all found, IoU a little above the pipeline's
    f = floor.scores
    assert f.n_truth == s.n_truth and f.recall == 1.0 and f.corner_error_median_m <= 0.025
    assert s.mean_iou - 0.03 <= f.mean_iou <= 0.995
    assert (out / "accuracy.md").read_text().count("| yes |") >= 2


def test_tiny_run_paper_camera_is_worse_by_a_margin(tiny):
    bench, res, out = tiny
    floor, exact, paper = _subsets(res)
    e, p = exact.scores, paper.scores
    # the paper's affine camera shifts openings by decimetres at 11-15 m and 17-45 degrees
    assert p.corner_error_median_m >= max(0.15, 4 * e.corner_error_median_m)
    assert p.corner_error_median_m <= 1.5
    assert p.f1 <= e.f1 - 0.5
    assert (0.0 if math.isnan(p.mean_iou) else p.mean_iou) <= e.mean_iou - 0.2
    assert not paper.holds


def test_tiny_run_table_rows_and_timings(tiny):
    bench, res, out = tiny
    by_cam = {r.camera_model: r for r in res.rows}
    assert set(by_cam) == {"spherical", "paper"} and all(r.noise == "exact" for r in res.rows)
    sph = by_cam["spherical"]
    # every façade of the street was seen, and FRDS (Eq. 5, exact camera only) is near 1 for the oracle
    assert sph.n_buildings == 3 and sph.n_buildings_failed == 0
    assert 0.95 <= sph.frds_mean <= 1.0 and sph.n_frds_views >= 3
    # the paper path's FRDS (where the pipeline records one) re-projects with the paper's own
    # camera: it stays high although the openings are decimetres off (docs/paper-baseline.md §4)
    pap = by_cam["paper"]
    assert math.isnan(pap.frds_mean) or (pap.frds_mean >= 0.9 and pap.scores.corner_error_median_m >= 0.15)
    # the timings are recorded (their size is a benchmark's business, not a test's)
    assert all(math.isfinite(t) and t > 0 for t in (sph.cpu_seconds_per_building, sph.seconds_per_building))
    # the file-level evaluation (truth LOD3 vs written LOD3) agrees with the subset's (openings)
    sub = res.must_hold[2].scores
    assert sph.scores.tp == sub.tp and sph.scores.mean_iou == pytest.approx(sub.mean_iou, abs=2e-3)
    assert res.view_stats["n_facades_subset"] == res.must_hold[2].n_facades
    doc = (out / "accuracy.json").read_text()
    assert '"must_hold"' in doc and "NaN" not in doc
