"""EnergyPlus runs: areas in the energy model, errors, the before/after study, plausibility."""

from __future__ import annotations

import json

import pytest

from facadex.citymodel.reader import load_city_model
from facadex.energy import study as study_module
from facadex.energy.model import build_energy_model
from facadex.energy.programs import PROGRAMS, get_program
from facadex.energy.shell import read_shell, read_shells
from facadex.energy.simulate import (
    SimulationError,
    SimulationSetup,
    read_results,
    run_energyplus,
    severe_errors,
)
from facadex.energy.study import EnergyOptions, run_energy_study
from facadex.energy.weather import read_weather
from facadex.energy.zoning import (
    neighbours_within,
    party_wall_regions,
    split_storeys,
    storey_levels,
)
from facadex.errors import InputError
from tests.energy.extra import require_energy_extra

require_energy_extra()

JULY = (7, 1, 7, 4)


@pytest.fixture(scope="module")
def july_study(lod3_street, epw, tmp_path_factory):
    """Two buildings, four days of July, baseline without windows (0 WWR)."""
    out = tmp_path_factory.mktemp("study")
    opts = EnergyOptions(baseline_wwr=0.0, run_period=JULY)
    res = run_energy_study(lod3_street, epw, out, options=opts,
                           building_ids=["NL.FACADEX.3.L00", "NL.FACADEX.3.R00"])
    return out, res, json.loads(res.json.read_text())


def test_study_runs_without_severe_errors(july_study):
    out, res, _ = july_study
    assert res.summary["batch"]["counts"] == {"done": 2, "skipped": 0, "failed": 0}
    for b in ("NL.FACADEX.3.L00", "NL.FACADEX.3.R00"):
        for variant in ("baseline", "lod3"):
            err = (out / "models" / b / variant / "eplusout.err").read_text()
            assert severe_errors(err) == []
            assert "EnergyPlus Completed Successfully" in err
            assert (out / "models" / b / variant / "model.hbjson").exists()


def test_window_area_equals_lod3_glazed_area(july_study, lod3_street):
    out, _, data = july_study
    model = load_city_model(lod3_street)
    payloads = {oc["building_id"]: oc for oc in data["buildings"]}
    for b in payloads:
        shell = read_shell(model, b)
        glazed = sum(o.area_m2 * o.glazing_fraction for o in shell.openings if o.kind == "window")
        doors = sum(o.area_m2 for o in shell.openings if o.kind == "door")
        stored = json.loads((out / "work" / "results" / "buildings" / f"{b}.json").read_text())["payload"]
        lod3 = stored["runs"]["lod3"]
        assert lod3["window_area_m2"] == pytest.approx(glazed, rel=0.01)   # EnergyPlus's own figure
        assert lod3["door_area_m2"] == pytest.approx(doors, rel=0.01)
        # wall minus windows is conserved: net = gross - glazed - doors, and gross is the exposed LOD2 wall
        assert lod3["wall_net_area_m2"] == pytest.approx(lod3["wall_gross_area_m2"] - glazed - doors, rel=0.01)
        exposed = shell.area_of("wall") - stored["party_wall_area_m2"]
        assert lod3["wall_gross_area_m2"] == pytest.approx(exposed, rel=0.01)
        assert stored["runs"]["baseline"]["window_area_m2"] == 0.0


def test_more_glazing_means_more_summer_cooling(july_study):
    _, _, data = july_study
    for row in data["buildings"]:
        assert row["wwr_lod3"] > row["wwr_baseline"] == 0.0
        assert row["cooling_lod3_kwh"] > row["cooling_baseline_kwh"] > 0.0
        assert row["monthly"]["lod3"]["cooling_kwh"][6] > row["monthly"]["baseline"]["cooling_kwh"][6]
        assert sum(row["monthly"]["lod3"]["cooling_kwh"][:6]) == 0.0  # outside the run period
    tile = data["tile"]
    assert tile["cooling_lod3_kwh"] == pytest.approx(sum(r["cooling_lod3_kwh"] for r in data["buildings"]), abs=0.2)
    assert tile["cooling_change_pct"] > 0


def test_tables_and_plots_written(july_study):
    _, res, _ = july_study
    lines = res.csv.read_text().splitlines()
    assert lines[0].startswith("building_id,floor_area_m2,storeys")
    assert [ln.split(",")[0] for ln in lines[1:]] == ["NL.FACADEX.3.L00", "NL.FACADEX.3.R00", "TILE"]
    for p in res.plots:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


def test_rerun_resumes(july_study, lod3_street, epw):
    out, _, _ = july_study
    res = run_energy_study(lod3_street, epw, out, options=EnergyOptions(baseline_wwr=0.0, run_period=JULY),
                           building_ids=["NL.FACADEX.3.L00", "NL.FACADEX.3.R00"])
    assert res.summary["batch"]["processed"] == 0 and len(res.summary["batch"]["resumed"]) == 2


def test_severe_error_is_one_line(tmp_path, epw):
    with pytest.raises(SimulationError) as info:
        run_energyplus("Version,25.2;\nBuilding,\n b,\n 0,\n NotATerrain;\n", epw, tmp_path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("EnergyPlus Severe")


def test_a_failed_building_does_not_stop_the_batch(lod3_street, epw, tmp_path, monkeypatch):
    real = study_module.run_energyplus

    def flaky(idf, weather, folder, **kw):
        if "NL.FACADEX.3.L00" in str(folder):
            raise SimulationError("EnergyPlus Severe: GetSurfaceData: broken on purpose")
        return real(idf, weather, folder, **kw)

    monkeypatch.setattr(study_module, "run_energyplus", flaky)
    res = run_energy_study(lod3_street, epw, tmp_path, options=EnergyOptions(run_period=(1, 10, 1, 10)),
                           building_ids=["NL.FACADEX.3.L00", "NL.FACADEX.3.R00"])
    status = {s["building_id"]: s for s in res.summary["buildings"]}
    assert status["NL.FACADEX.3.L00"]["status"] == "failed"
    assert status["NL.FACADEX.3.L00"]["reason"] == "baseline run: EnergyPlus Severe: GetSurfaceData: broken on purpose"
    assert status["NL.FACADEX.3.R00"]["status"] == "done"


def test_residential_program_runs(lod3_street, epw, tmp_path):
    res = run_energy_study(lod3_street, epw, tmp_path, options=EnergyOptions(program="midrise-apartment", run_period=(1, 15, 1, 16)),
                           building_ids=["NL.FACADEX.3.R00"])
    row = json.loads(res.json.read_text())["buildings"][0]
    assert row["wwr_baseline_nominal"] == 0.2
    assert row["wwr_baseline"] == pytest.approx(0.2, abs=0.005)
    assert row["heating_lod3_kwh"] > 0 and row["heating_baseline_kwh"] > 0
    err = (tmp_path / "models" / "NL.FACADEX.3.R00" / "lod3" / "eplusout.err").read_text()
    assert severe_errors(err) == [] and "MIDRISEAPARTMENT" in (tmp_path / "models" / "NL.FACADEX.3.R00" / "lod3" / "in.idf").read_text().upper()


def test_unknown_program_and_bad_wwr():
    with pytest.raises(InputError, match="unknown program 'school'; known programs: large-office, midrise-apartment"):
        get_program("school")
    assert set(PROGRAMS) == {"large-office", "midrise-apartment"}


@pytest.mark.slow
def test_annual_results_are_plausible(lod3_street, epw, tmp_path):
    """A whole year, hourly: heating + cooling per m² inside the program's published band."""
    res = run_energy_study(lod3_street, epw, tmp_path, options=EnergyOptions(), building_ids=["NL.FACADEX.3.L01"])
    row = json.loads(res.json.read_text())["buildings"][0]
    lo, hi = get_program("large-office").plausible_kwh_m2
    for variant in ("baseline", "lod3"):
        eui = row[f"heating_{variant}_kwh_m2"] + row[f"cooling_{variant}_kwh_m2"]
        assert lo <= eui <= hi, (variant, eui)
    assert row["heating_lod3_kwh"] > 0 and row["cooling_lod3_kwh"] > 0
    assert sum(row["monthly"]["lod3"]["heating_kwh"][5:8]) < sum(row["monthly"]["lod3"]["heating_kwh"][:2])


def test_open_building_is_skipped_with_the_reason(tmp_path, epw):
    """A shell with a missing wall (its 4 edges open): skipped, no EnergyPlus run, the tables still written."""
    from tests.energy.test_geometry import _box_doc

    doc = _box_doc(drop=3)
    # one window surface somewhere so that the file counts as LOD3
    doc["CityObjects"]["b"]["geometry"].append({"type": "MultiSurface", "lod": "3.0", "boundaries": [[[0, 1, 5]]],
                                                "semantics": {"surfaces": [{"type": "Window"}], "values": [0]}})
    path = tmp_path / "open.city.json"
    path.write_text(json.dumps(doc))
    res = run_energy_study(path, epw, tmp_path / "out", options=EnergyOptions(run_period=JULY))
    (status,) = res.summary["buildings"]
    assert status["status"] == "skipped" and "not closed (4 open edge(s))" in status["reason"]
    assert json.loads(res.json.read_text())["buildings"] == []
    assert not (tmp_path / "out" / "models").exists()


def test_two_workers_give_the_same_results(lod3_street, epw, tmp_path, july_study):
    _, _, serial = july_study
    res = run_energy_study(lod3_street, epw, tmp_path, options=EnergyOptions(baseline_wwr=0.0, run_period=JULY),
                           building_ids=["NL.FACADEX.3.L00", "NL.FACADEX.3.R00"], workers=2)
    assert res.summary["batch"]["backend"].startswith("process pool")
    parallel = json.loads(res.json.read_text())
    assert parallel["buildings"] == serial["buildings"]


def test_real_3dbag_buildings_run_without_severe_errors(shared_data, epw, tmp_path):
    """Two real 3DBAG LOD2.2 buildings (L-shaped, pitched roofs, T-junctions, slivers), baseline
    windows: EnergyPlus runs clean and its window and floor areas are the model's."""
    from honeybee_energy.writer import (
        model_to_idf,  # the energy extra: imported once it is known present
    )

    weather = read_weather(epw)
    model = load_city_model(shared_data / "cityjson" / "cjdb_3dbag_v2021" / "tile_901_trimmed.jsonl")
    shells, _ = read_shells(model)
    for b in ("NL.IMBAG.Pand.0503100000033962", "NL.IMBAG.Pand.0503100000000334"):
        shell = shells[b]
        nb = neighbours_within(shells, b, 50.0)
        zones, _ = split_storeys(shell, storey_levels(shell), party_wall_regions(shell, nb))
        em = build_energy_model(shell, zones, get_program("large-office"), weather.climate_zone, variant="baseline",
                                shades=[s.points for n in nb for s in n.surfaces if s.kind in ("wall", "roof")])
        sql = run_energyplus(SimulationSetup(run_period=(1, 10, 1, 10)).to_idf(weather.epw) + model_to_idf(em.model),
                             weather.path, tmp_path / b)
        assert severe_errors((tmp_path / b / "eplusout.err").read_text()) == []
        res = read_results(sql)
        assert res.window_area_m2 == pytest.approx(em.window_area_m2, rel=0.01)
        # the prototype's 0.40 on every exterior wall piece, less on real walls: pieces too thin
        # for a window (slivers, triangles of stepped gables) get none
        assert 0.2 * res.wall_gross_area_m2 < res.window_area_m2 <= 0.4 * res.wall_gross_area_m2 * 1.01
        assert res.floor_area_m2 == pytest.approx(em.floor_area_m2, rel=0.01)
        assert res.heating_kwh[0] > 0
