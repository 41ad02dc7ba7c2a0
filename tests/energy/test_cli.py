"""The energy and export commands: bad input gives one line, a non-zero exit and no output."""

from __future__ import annotations

import csv
import json

import pytest
from click.testing import CliRunner

from facadex.cli.main import cli
from tests.energy.extra import require_energy_extra

require_energy_extra()


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.mark.parametrize("case", ["not_epw", "no_openings", "unknown_program"])
def test_bad_input_one_line_nonzero_nothing_written(case, lod3_street, lod2_street, epw, tmp_path):
    out = tmp_path / "out"
    model, weather, program = lod3_street, epw, "large-office"
    if case == "not_epw":
        weather = tmp_path / "weather.epw"
        weather.write_text("this is not weather\n")
    elif case == "no_openings":
        model = lod2_street
    else:
        program = "school"
    r = _run("energy", "--city-model", model, "--weather", weather, "--out", out, "--program", program)
    assert r.exit_code != 0
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("facadex: error: ")
    assert {"not_epw": "is not an EPW", "no_openings": "no Window or Door", "unknown_program": "unknown program 'school'"}[case] in lines[0]
    assert not out.exists()


def test_export_wwr_tables(lod3_street, tmp_path):
    r = _run("export", "--city-model", lod3_street, "--out", tmp_path)
    assert r.exit_code == 0, r.output
    facades = list(csv.DictReader((tmp_path / "wwr_facades.csv").open()))
    cea = {row["Name"]: row for row in csv.DictReader((tmp_path / "wwr_buildings.csv").open())}
    gj = json.loads((tmp_path / "wwr_buildings.geojson").read_text())
    assert set(cea) == {"NL.FACADEX.3.L00", "NL.FACADEX.3.L01", "NL.FACADEX.3.R00"}
    assert list(next(iter(cea.values()))) == ["Name", "wwr_north", "wwr_east", "wwr_south", "wwr_west"]
    for f in gj["features"]:
        p = f["properties"]
        b = p["id"]
        mine = [row for row in facades if row["building_id"] == b]
        wall = sum(float(row["wall_area_m2"]) for row in mine)
        win = sum(float(row["window_area_m2"]) for row in mine)
        assert p["window_to_wall_ratio"] == pytest.approx(win / wall, abs=1e-3)
        for o in ("north", "east", "south", "west"):
            sub = [row for row in mine if row["orientation"] == o]
            w = sum(float(row["wall_area_m2"]) for row in sub)
            expect = sum(float(row["window_area_m2"]) for row in sub) / w if w else 0.0
            assert float(cea[b][f"wwr_{o}"]) == pytest.approx(expect, abs=1e-3) == p[f"wwr_{o}"]
        lon, lat = f["geometry"]["coordinates"][0][0]
        assert 3.0 < lon < 7.5 and 50.5 < lat < 53.7  # EPSG:7415 (the Netherlands) to WGS 84
    assert sum(1 for row in facades if float(row["window_area_m2"]) > 0) >= 3


def test_export_energy_models(lod3_street, epw, tmp_path):
    r = _run("export", "--city-model", lod3_street, "--out", tmp_path, "--buildings", "NL.FACADEX.3.R00",
             "--models", "--weather", epw)
    assert r.exit_code == 0, r.output
    folder = tmp_path / "models" / "NL.FACADEX.3.R00"
    idf = (folder / "in.idf").read_text()
    # 16 openings (windows and doors) on R00; one crossing a storey slab becomes two pieces
    assert 16 <= idf.count("FenestrationSurface:Detailed,") <= 24
    assert json.loads((folder / "model.hbjson").read_text())["type"] == "Model"


def test_energy_command_writes_tables_and_plots(lod3_street, epw, tmp_path):
    out = tmp_path / "energy"
    r = _run("energy", "--city-model", lod3_street, "--weather", epw, "--out", out, "--buildings", "NL.FACADEX.3.R00",
             "--run-period", "01-10:01-11", "--baseline-wwr", "0.3")
    assert r.exit_code == 0, r.output
    assert "1 buildings done, 0 skipped, 0 failed" in r.output
    rows = list(csv.DictReader((out / "energy.csv").open()))
    assert [row["building_id"] for row in rows] == ["NL.FACADEX.3.R00", "TILE"]
    assert float(rows[0]["wwr_baseline_nominal"]) == 0.3
    assert float(rows[0]["wwr_baseline"]) == pytest.approx(0.3, abs=0.005)  # as EnergyPlus has it
    assert float(rows[0]["heating_lod3_kwh"]) > 0 and float(rows[0]["baseline_heating_kwh_m01"]) > 0
    assert float(rows[0]["baseline_heating_kwh_m07"]) == 0.0  # outside the run period
    assert {p.name for p in out.iterdir()} >= {"energy.csv", "energy.json", "monthly.png", "wwr_change.png", "summary.json"}
    bad = _run("energy", "--city-model", lod3_street, "--weather", epw, "--out", out, "--run-period", "July")
    assert bad.exit_code != 0 and "--run-period must look like MM-DD:MM-DD" in bad.output
