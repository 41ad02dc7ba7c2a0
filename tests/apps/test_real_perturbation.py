"""``facadex benchmark real --perturb``: the table rows it writes, the verdicts it reads, one run on real data."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner

from facadex.apps.real_perturbation import (
    M_PER_DEG_LAT,
    PERTURBATIONS,
    Perturbation,
    PerturbationStudy,
    PoseOf,
    not_placed_run,
    perturbations_named,
    perturbed_row,
    pose_left,
    pose_verdict,
)
from facadex.cli.main import cli
from facadex.errors import InputError

ROW = {"pano_id": "p", "lat": "52.379205", "lon": "4.923131", "h_ellipsoidal_m": "47.011", "heading_deg": "0.0",
       "pitch_deg": "0.0", "roll_deg": "0.0"}


def test_perturbed_rows_move_what_they_say():
    east = perturbed_row(ROW, Perturbation("x", dx_m=1.0), 3.5)
    metres_per_deg_lon = M_PER_DEG_LAT * math.cos(math.radians(52.379205))
    assert (float(east["lon"]) - 4.923131) * metres_per_deg_lon == pytest.approx(1.0, abs=1e-3)
    assert float(east["lat"]) == pytest.approx(52.379205, abs=1e-12) and "camera_z_m" not in east
    north = perturbed_row(ROW, Perturbation("y", dy_m=-1.0), 3.5)
    assert (float(north["lat"]) - 52.379205) * M_PER_DEG_LAT == pytest.approx(-1.0, abs=1e-3)
    up = perturbed_row(ROW, Perturbation("z", dz_m=0.6), 3.5)
    assert float(up["camera_z_m"]) == pytest.approx(4.1) and up["h_ellipsoidal_m"] == "47.011"
    gone = perturbed_row({**ROW, "camera_z_m": "3.5", "Camera_Height": "2.5", "source": "x"},
                         Perturbation("z?", drop_z=True), 3.5)
    assert gone["camera_z_m"] == "" and gone["h_ellipsoidal_m"] == "" and gone["Camera_Height"] == ""
    assert gone["source"] == "x" and float(gone["lat"]) == pytest.approx(52.379205, abs=1e-12)
    turned = perturbed_row(ROW, Perturbation("a", dheading_deg=-1.0, dpitch_deg=1.0, droll_deg=-1.0), 3.5)
    assert [float(turned[k]) for k in ("heading_deg", "pitch_deg", "roll_deg")] == [-1.0, 1.0, -1.0]
    assert ROW["lat"] == "52.379205"  # the given row is left alone


def test_pose_differences_wrap_the_heading():
    a = PoseOf(1.0, 2.0, 3.0, 359.5, 0.2, -0.1)
    b = PoseOf(0.5, 2.5, 2.4, 0.5, 0.0, 0.0)
    d = a.minus(b)
    assert d["dheading_deg"] == pytest.approx(-1.0)
    assert (d["dx_m"], d["dy_m"]) == pytest.approx((0.5, -0.5)) and d["dz_m"] == pytest.approx(0.6)
    assert (d["dpitch_deg"], d["droll_deg"]) == pytest.approx((0.2, -0.1))


def test_verdicts_are_read_from_the_notes():
    notes = ["something else",
             "pose of A refused (held-out edges did not confirm it (4.75 → 4.34 px)): fit dx +0.99 m, dy -0.99 m",
             "pose of B accepted (given pose confirmed): fit dx +0.00 m", "pose of C accepted: fit dx +0.10 m",
             "pose of D not refined: panorama too small"]
    assert pose_verdict(notes, "A") == ("refused", "held-out edges did not confirm it (4.75 → 4.34 px)", notes[1])
    assert pose_verdict(notes, "B")[:2] == ("confirmed", "")
    assert pose_verdict(notes, "C")[:2] == ("accepted", "")
    assert pose_verdict(notes, "D")[:2] == ("not fitted", "panorama too small")
    assert pose_verdict(notes, "E") == ("not fitted", "", "")


def test_perturbations_by_name():
    assert perturbations_named(["all"]) == PERTURBATIONS
    (p,) = perturbations_named(["roll -1°"])
    assert p.droll_deg == -1.0 and p.dz_m is None
    assert perturbations_named(["z+0.6m", "z unknown"])[1].drop_z
    with pytest.raises(InputError, match="unknown perturbation"):
        perturbations_named(["z +7 m"])
    with pytest.raises(InputError, match="'all' stands alone"):
        perturbations_named(["all", "z +3 m"])
    assert perturbations_named(["all", "all"]) == PERTURBATIONS
    twice = perturbations_named(["z +3 m", "x +1 m", "z+3m"])
    assert [p.name for p in twice] == ["z +3 m", "x +1 m"]


def test_an_unplaceable_perturbation_is_a_verdict():
    r = not_placed_run("000149 view", "z unknown", "table.csv: its panorama could not be placed")
    assert r.verdict == "not placed" and not r.recovered
    assert math.isnan(r.error_in["dz_m"]) and math.isnan(r.f1_vs_reference)
    md = PerturbationStudy((), (r,)).markdown()
    assert "| 000149 view | z unknown | not placed (table.csv: its panorama could not be placed) | – | – |" in md
    assert "recovered: 0 of 1" in md
    json.dumps(PerturbationStudy((), (r,)).as_dict(), allow_nan=False)  # NaN written as null


def test_the_pose_left_of_a_panorama_the_run_did_not_place_is_unknown():
    ref = PoseOf(1.0, 2.0, 3.0, 10.0, 0.0, 0.0)
    placed = SimpleNamespace(position=np.array([1.5, 2.0, 3.0]), heading_grid_deg=11.0,
                             record=SimpleNamespace(pitch_deg=0.0, roll_deg=0.0))
    job = SimpleNamespace(panoramas={"a": placed})
    assert pose_left(job, "a", ref)["dx_m"] == pytest.approx(0.5)
    assert pose_left(job, "a", ref)["dheading_deg"] == pytest.approx(1.0)
    assert all(math.isnan(v) for v in pose_left(job, "b", ref).values())


def test_a_tilted_table_on_the_street_front_is_levelled(shared_data, tmp_path):
    """000149 (the street front, 10 m) with the table's roll 1° off: the outline fit alone
    was refused (round 4); the vertical edges level the camera and the openings come back."""
    if not (shared_data / "amsterdam" / "kattenburg_0363100012143961.city.json").is_file():
        pytest.skip("no Amsterdam data")
    r = CliRunner().invoke(cli, ["benchmark", "real", "--data", str(shared_data), "--out", str(tmp_path),
                                 "--perturb", "roll -1°", "--view", "000149"])
    assert r.exit_code == 0, r.output
    res = json.loads((tmp_path / "perturb.json").read_text())
    (ref,) = res["reference"]
    assert ref["verdict"] == "accepted" and 0.9 <= ref["centre_f1_vs_truth"] <= 1.0
    (run,) = res["runs"]
    assert run["perturbation"] == "roll -1°" and run["error_in"]["droll_deg"] == pytest.approx(-1.0)
    assert "vertical edges" in run["note"] and "levelled" in run["note"]
    assert abs(run["error_left"]["droll_deg"]) < 0.4 and abs(run["error_left"]["dpitch_deg"]) < 0.4
    assert np.hypot(run["error_left"]["dx_m"], run["error_left"]["dy_m"]) < 0.5
    assert run["recovered"] and 0.8 <= run["f1_vs_reference"] <= 1.0
    assert "| kattenburg-south from 000149 | roll -1° |" in (tmp_path / "perturb.md").read_text()
