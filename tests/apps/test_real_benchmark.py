"""``facadex benchmark real``: the scores on known answers, the shipped truth set, and one run on real data."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from facadex.apps.real_benchmark import (
    DEFAULT_TRUTH,
    TruthFacade,
    centre_matches,
    drop_ignored,
    load_truth,
    pooled,
    score_view,
    shift_ceiling,
)
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.cli.main import cli
from facadex.errors import InputError
from facadex.pipeline.store import ResultStore


def win(u0, v0, u1, v1, kind="window"):
    return Opening("f", kind, rectangle_uv(u0, v0, u1, v1))


def facade(openings, ignore=()):
    return TruthFacade("k", "f", "b", "m", tuple(openings), tuple(np.asarray(g, float) for g in ignore), "p", 0.1)


def test_centre_matches_are_one_to_one():
    truth = [win(0, 0, 1, 2), win(2, 0, 3, 2)]
    # two predictions centred in the first window, one in neither, one in the second
    pred = [win(0.2, 0.5, 0.8, 1.5), win(0.3, 0.2, 0.7, 1.0), win(1.2, 0, 1.8, 1), win(2.4, 1.0, 3.4, 1.8)]
    assert centre_matches(truth, pred) == 2
    assert centre_matches(truth, []) == 0 and centre_matches([], pred) == 0


def test_drop_ignored_keeps_what_is_mostly_outside():
    ignore = [np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)]
    pred = [win(1, 1, 2, 2), win(3.5, 1, 4.5, 2), win(3.8, 1, 4.8, 2), win(6, 1, 7, 2)]
    kept = drop_ignored(pred, ignore)
    # inside (dropped), half inside (dropped: ≥ 50 %), 20 % inside (kept), outside (kept)
    assert [o.bounds[0] for o in kept] == [3.8, 6.0]


def test_score_view_known_answer():
    truth = facade([win(1, 1, 2, 3), win(3, 1, 4, 3), win(5, 1, 6, 3)], ignore=[[[0, 0], [10, 0], [10, 0.5], [0, 0.5]]])
    pred = [win(1, 1, 2, 3),            # exact
            win(3.0, 1.0, 4.0, 2.0),    # the glass only: centre inside, IoU 0.5 exactly
            win(5.0, 2.2, 6.0, 3.0),    # a fragment: centre inside, IoU 0.4
            win(8, 1, 9, 2),            # a false one
            win(1, 0, 2, 0.4)]          # inside the ignore region: not scored
    wall = rectangle_uv(0, 0, 10, 4)
    s = score_view("v", truth, pred, wall)
    assert (s.n_truth, s.n_pred, s.tp_iou, s.tp_centre) == (3, 4, 2, 3)
    assert s.precision == pytest.approx(0.5) and s.recall == pytest.approx(2 / 3)
    assert s.f1 == pytest.approx(4 / 7)
    assert s.centre_f1 == pytest.approx(2 * 0.75 * 1.0 / 1.75)
    assert s.mean_iou == pytest.approx(0.75)
    # corner errors of the two IoU matches: 0 ×4, then 0, 0, 1, 1 → median 0
    assert s.corner_median_m == pytest.approx(0.0)
    # WWR outside the ignore strip (wall 10 × 3.5): truth 6 m², found 2 + 1 + 0.8 + 1 m²
    assert s.wwr_truth == pytest.approx(6 / 35) and s.wwr_pred == pytest.approx(4.8 / 35)
    assert s.wwr_abs_error == pytest.approx(1.2 / 35)
    p = pooled([s, s])
    assert (p.n_truth, p.tp_iou, p.tp_centre) == (6, 4, 6)
    assert p.f1 == pytest.approx(s.f1) and p.wwr_abs_error == pytest.approx(s.wwr_abs_error)


def test_the_shipped_truth_set():
    ts = load_truth(DEFAULT_TRUTH)
    counts = {k: len(f.openings) for k, f in ts.facades.items()}
    assert counts == {"kattenburg-south": 59, "kattenburg-west": 8, "palace-stair-block": 35}
    assert len(ts.views) == 4
    for f in ts.facades.values():
        for o in f.openings:
            w, h = o.width_m, o.height_m
            assert 0.5 <= w <= 4.0 and 1.0 <= h <= 4.5, (f.key, o.bounds)  # façade windows, doors, shop fronts
            assert o.bounds[0] >= 0.0 and o.bounds[1] >= 0.0
        # no two true openings overlap
        b = np.array([o.bounds for o in f.openings])
        for i in range(len(b)):
            ov = (np.minimum(b[i, 2], b[:, 2]) - np.maximum(b[i, 0], b[:, 0]) > 1e-9) & \
                 (np.minimum(b[i, 3], b[:, 3]) - np.maximum(b[i, 1], b[:, 1]) > 1e-9)
            assert ov.sum() == 1, (f.key, b[i])


def test_a_bad_truth_file_is_refused(tmp_path):
    with pytest.raises(InputError, match="no truth set"):
        load_truth(tmp_path / "nope.json")
    (tmp_path / "t.json").write_text(json.dumps({"facades": []}))
    with pytest.raises(InputError, match="not a truth set"):
        load_truth(tmp_path / "t.json")


def test_shift_ceiling_known_answer():
    """Three windows found 0.3 m right and 0.4 m down, one missed: one translation puts the
    three back (F1 6/7 = 0.857 from 0); the miss stays, whatever the pose."""
    truth = facade([win(u, 2, u + 1, 4) for u in (0, 2, 4, 6)])
    pred = [win(u + 0.3, 1.6, u + 1.3, 3.6) for u in (0, 2, 4)]
    c = shift_ceiling(truth, pred)
    assert c["f1"] == 0.0  # as found: 0.7 × 1.6 m of each 1 × 2 m window overlap, IoU 1.12 / 2.88 = 0.39
    assert c["best_f1"] == pytest.approx(6 / 7)
    assert (c["du_m"], c["dv_m"]) == (pytest.approx(-0.3), pytest.approx(0.4))
    assert c["mean_iou"] == pytest.approx(1.0)
    assert shift_ceiling(truth, [])["best_f1"] == 0.0


def test_benchmark_real_on_the_shared_panoramas(shared_data, tmp_path):
    if not (shared_data / "amsterdam" / "kattenburg_0363100012143961.city.json").is_file():
        pytest.skip("no Amsterdam data")
    r = CliRunner().invoke(cli, ["benchmark", "real", "--data", str(shared_data), "--out", str(tmp_path),
                                 "--detector", "default"])
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "real.json").read_text())
    views = {v["label"]: v for v in res["views"]}
    assert len(views) == 4 and all(v["status"] == "done" for v in views.values())
    south = views["kattenburg-south from 000149"]
    # the street front's windows found in place and at their outline: the goals
    # (centre F1 ≥ 0.90, F1@0.5 ≥ 0.70; docs/accuracy.md has 0.96 / 0.96)
    assert 0.90 <= south["centre_f1"] <= 1.0
    assert 0.70 <= south["f1"] <= 1.0
    assert 0.0 <= south["wwr_abs_error"] <= 0.2
    assert 0.85 <= views["kattenburg-west from 000063"]["centre_f1"] <= 1.0
    assert 0.75 <= views["palace-stair-block from 001622"]["centre_f1"] <= 1.0
    assert 0.0 <= res["pooled"]["wwr_abs_error"] <= 0.3
    assert "| pooled |" in (tmp_path / "real.md").read_text()
    # the west façade with both its views in one run (fusion registers them): as good as the near view
    (fused,) = res["fused"]
    assert fused["label"].startswith("kattenburg-west fused") and fused["status"] == "done"
    assert 0.85 <= fused["centre_f1"] <= 1.0 and 0.7 <= fused["f1"] <= 1.0
    # its summary: the agreement on the registered views, and each view's move onto the
    # common frame (the near view anchors it; 000215 goes down the wall)
    oc = ResultStore(tmp_path / "fused_kattenburg-west" / "out.work" / "results").get("NL.IMBAG.Pand.0363100012143961")
    (row,) = [f for f in oc.payload["facades"] if f["facade_id"] == "NL.IMBAG.Pand.0363100012143961/2"]
    assert row["agreement_unregistered"] < row["agreement"] <= 1.0
    moves = {v["panorama_id"].rsplit("_", 1)[-1]: v["registration_shift_m"] for v in row["views"]}
    assert abs(moves["000063"][1]) < 0.15 and -0.6 <= moves["000215"][1] <= -0.15
    # the pair registered by their matched openings: 000215's windows sit up the wall
    (agree,) = res["agreement"]
    assert agree["shift_pairs"] >= 3 and -0.8 <= agree["shift_dv_m"] <= -0.2
    assert agree["mask_iou"] < agree["registered_mask_iou"] <= 1.0
    # the levelling: 000215 (68 m) is tilted enough to lift the west windows; the near views are not
    level = {v["view"]: v for v in res["levelling"]}
    assert len(level) == 4 and all(v["n_edges"] >= 50 and v["se_deg"] < 0.1 for v in level.values())
    assert 0.35 <= level["kattenburg-west from 000215"]["tilt_deg"] <= 1.0
    assert 0.3 <= level["kattenburg-west from 000215"]["wall_shift_m"] <= 1.2
    assert abs(level["kattenburg-west from 000063"]["wall_shift_m"]) < 0.1
    # the near views are never measured by the pipeline, so they run with the table's level
    assert (level["kattenburg-west from 000063"]["run_pitch_deg"], level["kattenburg-west from 000063"]["run_roll_deg"]) \
        == (0.0, 0.0)
    # what a pose correction could give each view at most (one wall translation)
    ceil = {c["view"]: c for c in res["shift_ceiling"]}
    assert len(ceil) == 4 and all(c["f1"] <= c["best_f1"] <= 1.0 for c in ceil.values())
    assert all(abs(c["du_m"]) <= 1.0 and abs(c["dv_m"]) <= 1.0 for c in ceil.values())


def test_benchmark_real_without_camera_heights(shared_data, tmp_path):
    """``--no-camera-z``: the far west view (000215, 68 m) runs from a table without
    ``camera_z_m``; it stands on the tower's ground at the assumed height and its pose
    fit searches the height and says so."""
    if not (shared_data / "amsterdam" / "kattenburg_0363100012143961.city.json").is_file():
        pytest.skip("no Amsterdam data")
    from facadex.apps.real_benchmark import DEFAULT_TRUTH

    doc = json.loads(DEFAULT_TRUTH.read_text())
    doc["views"] = [v for v in doc["views"] if v["panorama_id"].endswith("000215")]
    assert len(doc["views"]) == 1 and doc["views"][0]["camera_z_from_ellipsoidal"]
    doc["facades"] = [f for f in doc["facades"] if f["key"] == doc["views"][0]["facade"]]
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps(doc))
    r = CliRunner().invoke(cli, ["benchmark", "real", "--data", str(shared_data), "--out", str(tmp_path / "out"),
                                 "--truth", str(truth), "--no-camera-z"])
    assert r.exit_code == 0, r.output
    (run,) = (tmp_path / "out").glob("view0_*")
    assert "camera_z_m" not in (run / "panoramas.csv").read_text().splitlines()[0]
    notes = json.loads((run / "out.summary.json").read_text())["inputs"]["notes"]
    (pose,) = [n for n in notes if n.startswith("pose of ")]
    assert "height searched" in pose
    # 73 m away: its levelling is measured and put to the outline, which decides
    assert "levelling of" in pose and ("levelled: measured" in pose or "levelling not applied" in pose)
    (view,) = json.loads((tmp_path / "out" / "real.json").read_text())["views"]
    assert view["status"] == "done" and 0.5 <= view["centre_f1"] <= 1.0
