"""Fuzzing the panorama table reader: any table is records or one MetadataError naming the file.

Random bytes, CSV tables with one cell replaced by anything, JSON records and GeoJSON
features with one value of any type put anywhere (or deleted): the reader returns a
:class:`PanoramaTable` or raises a :class:`FacadexError` whose message names the table,
never a bare ``TypeError``/``AttributeError``/``OverflowError``.
"""

from __future__ import annotations

import csv
import io
import json
import math

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from facadex.errors import FacadexError, MetadataError
from facadex.panorama.metadata import read_panorama_table
from tests.jsonfuzz import json_paths, with_value_at

FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

HEADER = ["image_id", "image_path", "lat", "lon", "heading_deg", "pitch_deg", "roll_deg", "captured_at",
          "camera_height_m", "source"]
ROWS = [["a", "a.jpg", "52.37", "4.89", "10.5", "0.5", "-0.5", "2020-01-02T03:04:05Z", "2.5", "gsv"],
        ["b", "b.jpg", "52.38", "4.90", "200", "0", "0", "1600000000", "", "gsv"]]
CELL = st.one_of(st.text(max_size=6), st.sampled_from(["nan", "inf", "-inf", "1e400", "9" * 400, "1e11", "0x10",
                                                        "../../etc/passwd", "/abs/a.jpg", "POINT (4 52)", "1,5",
                                                        '"', "\x00", "rad", "-91", "720.5"]))
ANY_VALUE = st.one_of(
    st.none(), st.booleans(), st.integers(-400, 400), st.integers(2**63, 2**1100), st.just(math.nan), st.just(-math.inf),
    st.floats(-1e3, 1e3), st.text(max_size=5), st.lists(st.integers(-5, 5), max_size=3),
    st.dictionaries(st.sampled_from(["type", "coordinates", "x"]), st.one_of(st.text(max_size=5), st.lists(st.floats(-200, 200), max_size=4)), max_size=2),
)


def check_reads_or_fails_clearly(path, **kwargs) -> None:
    try:
        table = read_panorama_table(path, **kwargs)
    except FacadexError as exc:
        assert isinstance(exc, MetadataError), repr(exc)
        assert str(path) in str(exc), str(exc)
        return
    for r in table.records:  # what placement relies on: finite numbers in range, a string id
        assert isinstance(r.image_id, str) and r.image_id
        assert -90 <= r.lat <= 90 and -180 <= r.lon <= 180 and 0 <= r.heading_deg < 360
        assert all(math.isfinite(v) for v in (r.pitch_deg, r.roll_deg))


@pytest.fixture
def folder(tmp_path):
    for name in ("a.jpg", "b.jpg"):
        (tmp_path / name).write_bytes(b"\xff\xd8\xff\xd9")
    return tmp_path


@FUZZ
@given(data=st.binary(max_size=200), suffix=st.sampled_from([".csv", ".json", ".geojson"]))
@example(data=b"[" * 5000, suffix=".json")
@example(data=b"\xff\xd8\xff\xe0\x00\x10JFIF", suffix=".csv")
@example(data=b"image_id,lat\n" + b"x" * 10, suffix=".csv")
def test_random_bytes(folder, data, suffix):
    path = folder / f"t{suffix}"
    path.write_bytes(data)
    check_reads_or_fails_clearly(path)


@FUZZ
@given(row=st.integers(0, len(ROWS) - 1), col=st.integers(0, len(HEADER) - 1), cell=CELL)
@example(row=0, col=2, cell="1e400")
@example(row=0, col=7, cell="9" * 400)
@example(row=1, col=7, cell="1e300")
@example(row=0, col=4, cell="nan")
@example(row=0, col=1, cell="~0")  # a user's home that does not exist
@example(row=0, col=1, cell="9" * 400)  # a file name too long to look up
def test_csv_one_cell_replaced(folder, row, col, cell):
    rows = [list(r) for r in ROWS]
    rows[row][col] = cell
    out = io.StringIO()
    csv.writer(out).writerows([HEADER, *rows])
    path = folder / "t.csv"
    path.write_text(out.getvalue())
    check_reads_or_fails_clearly(path)


def _records():
    return [dict(zip(HEADER, r)) for r in ROWS]


def _features():
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "id": r["image_id"], "geometry": {"type": "Point", "coordinates": [float(r["lon"]), float(r["lat"]), 1.0]},
         "properties": {k: v for k, v in r.items() if k not in ("lat", "lon")}} for r in _records()]}


DOCS = {"records": _records(), "features": _features(), "mapillary": {"data": _records()}}
WHERE = [(name, p) for name, doc in DOCS.items() for p in json_paths(doc) if p]


@FUZZ
@given(where=st.sampled_from(WHERE), value=ANY_VALUE, delete=st.booleans())
@example(where=("records", (0, "lat")), value=2**1100, delete=False)
@example(where=("records", (0, "captured_at")), value=1e300, delete=False)
@example(where=("records", (0, "image_id")), value=[1, 2], delete=False)
@example(where=("features", ("features", 0, "geometry", "coordinates")), value=["x", "y"], delete=False)
@example(where=("features", ("features", 0, "geometry", "coordinates", 0)), value=None, delete=False)
@example(where=("features", ("features", 0, "properties")), value=[1], delete=False)
@example(where=("features", ("features",)), value=5, delete=False)
@example(where=("mapillary", ("data", 1)), value=3, delete=False)
@example(where=("mapillary", ("data", 1, "heading_deg")), value=-2.225073858507e-311, delete=False)  # % 360 gave 360.0
@example(where=("records", (1, "captured_at")), value=2**1100, delete=False)
def test_json_one_value_replaced_or_deleted(folder, where, value, delete):
    name, path_in_doc = where
    path = folder / "t.json"
    path.write_text(json.dumps(with_value_at(DOCS[name], path_in_doc, value, delete)))
    check_reads_or_fails_clearly(path)
