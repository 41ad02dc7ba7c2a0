import csv
import json

import numpy as np
import pytest

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.pipeline import tables
from facadex.pipeline.tables import opening_rows, write_openings_csv, write_openings_geojson


def facade():
    seg = FacadeSegment(np.array([0.0, 0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]),
                        np.array([0, -1.0, 0]), 0.0, 10.0)
    return Facade("b/0", "b", ("b",), "2.2", (seg,), np.array([[0, 0], [10, 0], [10, 8], [0, 8]], float))


def test_rows_csv_geojson(tmp_path):
    f = facade()
    ops = [Opening("b/0", "window", rectangle_uv(2, 3, 3.2, 4.5), 0.8, "p1", "2020-01-01")]
    origin = [1000.0, 2000.0, 1.0]
    rows = opening_rows(ops, {"b/0": f}, origin)
    assert rows[0]["width_m"] == pytest.approx(1.2) and rows[0]["sill_height_m"] == pytest.approx(3.0)
    assert (rows[0]["centre_x"], rows[0]["centre_y"], rows[0]["centre_z"]) == pytest.approx((1002.6, 2000.0, 4.75))
    write_openings_csv(rows, tmp_path / "o.csv")
    back = list(csv.DictReader(open(tmp_path / "o.csv")))
    assert back[0]["type"] == "window" and float(back[0]["area_m2"]) == pytest.approx(1.8)
    write_openings_geojson(ops, {"b/0": f}, origin, "EPSG:7415", tmp_path / "o.geojson")
    gj = json.loads((tmp_path / "o.geojson").read_text())
    ring = gj["features"][0]["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and ring[0] == [1002.0, 2000.0, 4.0]
    assert gj["crs"]["properties"]["name"].endswith("7415")


def test_glazing_fraction_measured_or_the_stated_default(tmp_path):
    from facadex.citymodel.opening import DEFAULT_GLAZING_FRACTION
    from facadex.pipeline.job import opening_from_dict, opening_to_dict

    f = facade()
    measured = Opening("b/0", "window", rectangle_uv(2, 3, 3, 5), glazing_fraction=0.55)
    window, door = Opening("b/0", "window", rectangle_uv(5, 3, 6, 5)), Opening("b/0", "door", rectangle_uv(7, 0, 8, 2.2))
    rows = opening_rows([measured, window, door], {"b/0": f}, [0.0, 0.0, 0.0])
    assert [r["facadex_glazing_fraction"] for r in rows] == [0.55, 0.7, 0.2]
    assert DEFAULT_GLAZING_FRACTION == {"window": 0.7, "door": 0.2}
    write_openings_csv(rows, tmp_path / "o.csv")
    back = list(csv.DictReader(open(tmp_path / "o.csv")))
    assert [float(r["facadex_glazing_fraction"]) for r in back] == [0.55, 0.7, 0.2]
    # the stored result keeps the measurement, and its absence
    assert opening_from_dict("b/0", opening_to_dict(measured)).glazing_fraction == 0.55
    assert opening_from_dict("b/0", opening_to_dict(window)).glazing_fraction is None


@pytest.mark.parametrize("crs", ["EPSG:7415", None])
def test_tables_written_building_by_building_are_the_tables_of_all_openings(tmp_path, crs):
    from facadex.pipeline.tables import write_openings_tables
    from facadex.synthetic.street import make_street

    s = make_street(3, 6, kind="mixed")
    facades = {f.facade_id: f for f in s.facades}
    ops = sorted(s.openings, key=lambda o: facades[o.facade_id].building_id)  # each building's together
    assert len(ops) >= 40
    groups = [[o for o in ops if facades[o.facade_id].building_id == b]
              for b in dict.fromkeys(facades[o.facade_id].building_id for o in ops)]
    write_openings_csv(opening_rows(ops, facades, s.model.origin), tmp_path / "all.csv")
    write_openings_geojson(ops, facades, s.model.origin, crs, tmp_path / "all.geojson")
    write_openings_tables(iter(groups), facades, s.model.origin, crs, tmp_path / "b.csv", tmp_path / "b.geojson")
    assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "all.csv").read_bytes()
    assert (tmp_path / "b.geojson").read_bytes() == (tmp_path / "all.geojson").read_bytes()
    write_openings_tables([], facades, s.model.origin, crs, tmp_path / "e.csv", tmp_path / "e.geojson")
    assert json.loads((tmp_path / "e.geojson").read_text())["features"] == []
    assert (tmp_path / "e.csv").read_text().splitlines() == [",".join(tables.COLUMNS)]
