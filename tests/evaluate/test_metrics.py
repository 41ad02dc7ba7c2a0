"""Opening metrics on hand-made cases with known answers, and on LOD3 files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.errors import InputError
from facadex.evaluate.metrics import (
    corner_errors,
    detection_scores,
    evaluate_files,
    evaluate_openings,
    match_openings,
)
from facadex.geometry.polygon import polygon_iou


def sq(fid, u, v, s=1.0, kind="window"):
    return Opening(fid, kind, rectangle_uv(u, v, u + s, v + s))


GRID = [sq("f1", 1.0 + 2 * i, 2.0 + 3 * j) for i in range(4) for j in range(3)] + [sq("f2", 0.5, 0.0, 1.0, "door")]


def test_identical_sets_score_one():
    res = evaluate_openings(GRID, GRID, {"f1": 100.0, "f2": 20.0})
    o = res.overall
    assert (o.n_truth, o.n_pred, o.tp, o.fp, o.fn) == (13, 13, 13, 0, 0)
    assert o.precision == o.recall == o.f1 == 1.0
    assert o.mean_iou == pytest.approx(1.0)
    assert o.corner_error_median_m == 0.0 and o.corner_error_p95_m == 0.0
    assert res.wwr.mean_abs_error == 0.0
    assert res.by_kind["door"].tp == 1 and res.by_kind["window"].tp == 12


def test_shift_known_iou_and_corner_error():
    # 1 × 1 squares shifted 0.5 m: IoU = 0.5 / 1.5 = 1/3, below 0.5: no match
    shifted = [Opening(o.facade_id, o.kind, o.polygon_uv + [0.5, 0.0]) for o in GRID]
    res = evaluate_openings(GRID, shifted)
    assert res.overall.tp == 0 and res.overall.recall == 0.0 and math.isnan(res.overall.mean_iou)
    res = evaluate_openings(GRID, shifted, iou_threshold=0.3)
    assert res.overall.tp == 13
    assert res.overall.mean_iou == pytest.approx(1 / 3, abs=1e-12)
    assert res.overall.corner_error_median_m == pytest.approx(0.5)
    # shifted 0.2 m along u and 0.1 m along v: IoU = 0.8·0.9 / (2 − 0.72), corner error √0.05
    moved = [Opening(o.facade_id, o.kind, o.polygon_uv + [0.2, 0.1]) for o in GRID]
    res = evaluate_openings(GRID, moved)
    assert res.overall.tp == 13
    assert res.overall.mean_iou == pytest.approx(0.72 / 1.28, abs=1e-12)
    assert res.overall.corner_error_median_m == pytest.approx(math.sqrt(0.05))
    assert res.overall.corner_error_p95_m == pytest.approx(math.sqrt(0.05))


def test_empty_prediction_and_empty_truth():
    res = evaluate_openings(GRID, [])
    o = res.overall
    assert o.recall == 0.0 and o.precision == 0.0 and o.f1 == 0.0 and o.fn == 13
    assert math.isnan(o.mean_iou) and math.isnan(o.corner_error_median_m)
    res = evaluate_openings([], GRID)
    assert res.overall.recall == 1.0 and res.overall.precision == 0.0 and res.overall.fp == 13
    res = evaluate_openings([], [])
    assert res.overall.precision == res.overall.recall == res.overall.f1 == 1.0
    assert res.as_dict()["overall"]["mean_iou"] is None  # NaN → null in JSON


def test_partial_detection_counts():
    pred = GRID[:6] + [sq("f1", 30.0, 30.0)]  # six right, one false positive
    s = evaluate_openings(GRID, pred).overall
    assert (s.tp, s.fp, s.fn) == (6, 1, 7)
    assert s.precision == pytest.approx(6 / 7) and s.recall == pytest.approx(6 / 13)
    assert s.f1 == pytest.approx(2 * 6 / (2 * 6 + 1 + 7))


def test_matching_is_one_to_one_and_per_facade():
    t = [sq("a", 0, 0)]
    p = [sq("a", 0.05, 0), sq("a", 0.0, 0.02), sq("b", 0, 0)]
    m = match_openings(t, p)
    assert len(m) == 1 and m[0].pred_index == 1  # the better of the two
    s = detection_scores(1, 3, m)
    assert (s.tp, s.fp) == (1, 2)
    # kinds: a window found as a door matches unless same_kind
    d = [sq("a", 0, 0, kind="door")]
    assert len(match_openings(t, d)) == 1 and len(match_openings(t, d, same_kind=True)) == 0
    with pytest.raises(InputError):
        match_openings(t, p, iou_threshold=0.0)


def test_hungarian_beats_greedy():
    # greedy (best pair first) would take (t0, p1) = 0.82 and leave t1 unmatched;
    # the assignment maximises total IoU: (t0, p0) + (t1, p1), 0.54 each
    t = [Opening("f", "window", rectangle_uv(0, 0, 1, 1)), Opening("f", "window", rectangle_uv(0.4, 0, 1.4, 1))]
    p = [Opening("f", "window", rectangle_uv(-0.3, 0, 0.7, 1)), Opening("f", "window", rectangle_uv(0.1, 0, 1.1, 1))]
    ious = [[polygon_iou(a.polygon_uv, b.polygon_uv) for b in p] for a in t]
    assert ious[0][1] > ious[0][0] >= 0.5 and ious[1][1] >= 0.5 > ious[1][0]
    assert len(match_openings(t, p)) == 2


def test_wwr_errors():
    truth = [sq("f", 0, 0, 2.0), sq("f", 3, 0, 1.0, "door"), sq("g", 0, 0, 1.0)]
    pred = [sq("f", 0, 0, 1.0), sq("f", 0.5, 0.5, 1.0)]  # overlapping predictions count once
    res = evaluate_openings(truth, pred, {"f": 40.0, "g": 10.0, "h": 5.0})
    by = {r.facade_id: r for r in res.wwr.per_facade}
    assert by["f"].wwr_truth == pytest.approx(4.0 / 40.0)
    assert by["f"].wwr_pred == pytest.approx(1.75 / 40.0)
    assert by["g"].abs_error == pytest.approx(0.1)
    assert by["h"].abs_error == 0.0
    assert res.wwr.max_abs_error == pytest.approx(0.1)
    assert res.wwr.mean_abs_error == pytest.approx((2.25 / 40 + 0.1 + 0) / 3)
    with_doors = evaluate_openings(truth, pred, {"f": 40.0}, include_doors_in_wwr=True)
    assert with_doors.wwr.per_facade[0].wwr_truth == pytest.approx(5.0 / 40.0)


def test_corner_errors_of_arched_shapes_use_bounding_rectangles():
    from facadex.synthetic.layout import arched_uv

    a = arched_uv(0, 0, 1, 2, 0.5)
    assert corner_errors(a, rectangle_uv(0, 0, 1, 2)) == (0.0, 0.0, 0.0, 0.0)
    assert polygon_iou(a, a) == pytest.approx(1.0)


def test_evaluate_lod3_files_known_shift(tmp_path):
    pytest.importorskip("facadex.citymodel.lod3")
    from facadex.citymodel.lod3 import write_lod3
    from facadex.synthetic.street import make_street

    scene = make_street(6, 4, "mixed")
    truth = write_lod3(scene.model, list(scene.facades), list(scene.openings), tmp_path / "t.city.json")
    shifted = [Opening(o.facade_id, o.kind, o.polygon_uv + [0.1, 0.0]) for o in scene.openings]
    pred = write_lod3(scene.model, list(scene.facades), shifted, tmp_path / "p.city.json")
    res = evaluate_files(truth, pred)
    expected = np.mean([polygon_iou(a.polygon_uv, b.polygon_uv) for a, b in zip(scene.openings, shifted)])
    assert res.overall.n_truth == res.overall.n_pred == res.overall.tp == len(scene.openings)
    assert res.overall.mean_iou == pytest.approx(expected, abs=1e-4)
    assert res.overall.corner_error_median_m == pytest.approx(0.1, abs=1e-3)
    assert res.overall.corner_error_p95_m == pytest.approx(0.1, abs=1e-3)
    assert res.wwr.max_abs_error < 1e-3
    # half of the openings missing
    half = list(scene.openings)[::2]
    pred2 = write_lod3(scene.model, list(scene.facades), half, tmp_path / "p2.city.json")
    r2 = evaluate_files(truth, pred2)
    assert r2.overall.tp == len(half) and r2.overall.precision == 1.0
    assert r2.overall.recall == pytest.approx(len(half) / len(scene.openings))
    assert r2.wwr.mean_abs_error > 0.005


def test_evaluate_files_errors(tmp_path):
    with pytest.raises(InputError):
        evaluate_files(tmp_path / "missing.json", tmp_path / "missing.json")


def test_evaluate_cityjsonseq_files(tmp_path):
    pytest.importorskip("facadex.citymodel.lod3")
    from facadex.citymodel.lod3 import write_lod3
    from facadex.synthetic.street import make_street

    scene = make_street(12, 3, "modern")
    truth = write_lod3(scene.model, list(scene.facades), list(scene.openings), tmp_path / "t.city.jsonl")
    drop_doors = [o for o in scene.openings if o.kind == "window"]
    pred = write_lod3(scene.model, list(scene.facades), drop_doors, tmp_path / "p.city.jsonl")
    res = evaluate_files(truth, pred)
    n_doors = sum(o.kind == "door" for o in scene.openings)
    assert n_doors > 0
    assert res.by_kind["door"].recall == 0.0 and res.by_kind["window"].f1 == 1.0
    assert res.overall.fn == n_doors
    # doors are not windows: the WWR is unchanged
    assert res.wwr.max_abs_error < 1e-6


def test_scores_by_facade():
    pred = GRID[:12] + [sq("f3", 0, 0)]  # f1 complete, f2's door missed, f3 is a false positive
    res = evaluate_openings(GRID, pred)
    bf = res.by_facade
    assert set(bf) == {"f1", "f2", "f3"}
    assert bf["f1"].f1 == 1.0 and bf["f2"].recall == 0.0 and bf["f3"].precision == 0.0 and bf["f3"].recall == 1.0
    assert sum(s.tp for s in bf.values()) == res.overall.tp == 12
    assert set(res.as_dict(with_matches=True)["by_facade"]) == {"f1", "f2", "f3"}


def test_truth_file_scores_one_against_itself_on_3dbag(shared_data, tmp_path):
    """3DBAG walls with steps: parallel planes a few cm apart must pair with themselves."""
    pytest.importorskip("facadex.citymodel.lod3")
    from facadex.citymodel.reader import load_city_model
    from facadex.synthetic.scene import model_facades, scene_from_city_model, write_truth

    model = load_city_model(shared_data / "cityjson" / "cjdb_3dbag_v2021" / "5870_ext.jsonl")
    keep = {"NL.IMBAG.Pand.0518100000245482", "NL.IMBAG.Pand.0518100000273544", "NL.IMBAG.Pand.0518100000279293"}
    facades = [f for f in model_facades(model) if f.building_id in keep]
    assert len({f.building_id for f in facades}) == 3
    scene = scene_from_city_model(model, 1, facades=facades, n_cameras=1)
    path = write_truth(scene, tmp_path / "truth.city.json")
    res = evaluate_files(path, path)
    assert res.overall.n_truth >= len(scene.openings) > 10
    assert res.overall.f1 == 1.0 and res.overall.mean_iou == pytest.approx(1.0)


def test_evaluate_files_refuses_another_crs(tmp_path):
    pytest.importorskip("facadex.citymodel.lod3")
    import json as _json

    from facadex.citymodel.lod3 import write_lod3
    from facadex.errors import CRSError
    from facadex.synthetic.street import make_street

    scene = make_street(2, 2, "modern")
    t = write_lod3(scene.model, list(scene.facades), list(scene.openings), tmp_path / "t.city.json")
    doc = _json.loads(t.read_text())
    doc["metadata"]["referenceSystem"] = "https://www.opengis.net/def/crs/EPSG/0/2056"
    (tmp_path / "p.city.json").write_text(_json.dumps(doc))
    with pytest.raises(CRSError):
        evaluate_files(t, tmp_path / "p.city.json")


def test_touching_openings_stay_two_when_the_file_names_them(tmp_path):
    from facadex.citymodel.lod3 import write_lod3
    from facadex.citymodel.opening import Opening, rectangle_uv
    from facadex.evaluate.metrics import read_lod3_openings
    from tests.citymodel.test_lod3 import split_model

    model, facades = split_model()
    ops = [Opening("S/1", "window", rectangle_uv(3, 3, 4, 4.5)), Opening("S/1", "window", rectangle_uv(4, 3, 5, 4.5))]
    path = write_lod3(model, facades, ops, tmp_path / "two.city.json")
    _, openings, _ = read_lod3_openings(path)
    assert [kind for _, kind, _ in openings] == ["window", "window"]
