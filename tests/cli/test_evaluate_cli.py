"""facadex evaluate: reads two LOD3 files, prints a table, writes the JSON it reports."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from facadex.citymodel.opening import Opening
from facadex.cli.main import cli


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    pytest.importorskip("facadex.citymodel.lod3")
    from facadex.citymodel.lod3 import write_lod3
    from facadex.synthetic.street import make_street

    d = tmp_path_factory.mktemp("eval")
    scene = make_street(9, 3, "canal")
    t = write_lod3(scene.model, list(scene.facades), list(scene.openings), d / "truth.city.json")
    pred = [Opening(o.facade_id, o.kind, o.polygon_uv + [0.05, 0.0]) for o in scene.openings[1:]]
    p = write_lod3(scene.model, list(scene.facades), pred, d / "pred.city.json")
    return scene, t, p, d


def test_evaluate_prints_and_writes_json(files):
    scene, t, p, d = files
    out = d / "scores.json"
    res = CliRunner().invoke(cli, ["evaluate", "--truth", str(t), "--pred", str(p), "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert "precision" in res.output and "corner error median (m)" in res.output
    doc = json.loads(out.read_text())
    n = len(scene.openings)
    assert doc["overall"]["n_truth"] == n and doc["overall"]["tp"] == n - 1
    assert doc["overall"]["recall"] == pytest.approx((n - 1) / n)
    assert doc["overall"]["precision"] == 1.0
    assert doc["overall"]["corner_error_median_m"] == pytest.approx(0.05, abs=1e-3)
    assert len(doc["matches"]) == n - 1
    assert f"{(n - 1) / n:.3f}" in res.output


def test_evaluate_stricter_threshold(files):
    scene, t, p, d = files
    out = d / "strict.json"
    res = CliRunner().invoke(cli, ["evaluate", "--truth", str(t), "--pred", str(p), "--iou", "0.999", "--json", str(out)])
    assert res.exit_code == 0
    assert json.loads(out.read_text())["overall"]["tp"] == 0


def test_evaluate_missing_file_is_one_clear_line(tmp_path):
    res = CliRunner().invoke(cli, ["evaluate", "--truth", str(tmp_path / "nope.json"), "--pred", str(tmp_path / "nope.json")])
    assert res.exit_code == 2  # a usage error: the file named on the command line is missing
    assert "Invalid value for '--truth'" in res.output and "nope.json' does not exist" in res.output


def test_evaluate_per_facade_rows(files):
    scene, t, p, d = files
    res = CliRunner().invoke(cli, ["evaluate", "--truth", str(t), "--pred", str(p), "--per-facade"])
    assert res.exit_code == 0, res.output
    assert "per façade" in res.output
    buildings = {f.building_id for f in scene.facades}
    assert sum(line.count(b) for line in res.output.splitlines() for b in buildings) >= len(buildings)
