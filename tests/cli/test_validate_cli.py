"""The ``facadex validate`` command: exit codes, one line per error, the --json report."""

from __future__ import annotations

import json

from click.testing import CliRunner

from facadex.cli.main import cli
from tests.citymodel.test_validate import WINDOW, box_lod3


def _run(*args):
    return CliRunner().invoke(cli, ["validate", *map(str, args)])


def test_valid_file_exits_0(tmp_path):
    path = tmp_path / "box.city.json"
    path.write_text(json.dumps(box_lod3()))
    out = tmp_path / "report.json"
    res = _run(path, "--json", out)
    assert res.exit_code == 0, res.output
    report = json.loads(out.read_text())
    assert report["valid"] is True and report["errors"] == [] and report["counts"] == {}


def test_invalid_file_exits_1_with_a_line_per_error(tmp_path):
    doc = box_lod3()
    g = doc["CityObjects"]["B1-0"]["geometry"][0]
    g["boundaries"][0][WINDOW][0].reverse()
    g["lod"] = "7"
    path = tmp_path / "broken.city.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "report.json"
    res = _run(path, "--json", out, "--no-schema")
    assert res.exit_code == 1
    report = json.loads(out.read_text())
    lines = [ln for ln in res.stdout.splitlines() if ln.strip()]
    assert len(lines) == len(report["errors"]) >= 3
    assert any(ln.startswith("object B1-0, geometry 0, surface 0/6: opening_orientation:") for ln in lines)
    assert any(": lod:" in ln for ln in lines)
    assert not any(e["rule"] == "schema" for e in report["errors"])  # --no-schema
    flipped = [e for e in report["errors"] if e["rule"] == "opening_orientation"]
    assert flipped == [{"object_id": "B1-0", "geometry_index": 0, "surface": [0, WINDOW],
                        "rule": "opening_orientation", "message": flipped[0]["message"]}]
    # with the schema the lod is also a schema error
    res = _run(path)
    assert res.exit_code == 1 and ": schema: " in res.stdout


def test_not_json_exits_3_and_a_missing_file_2(tmp_path):
    path = tmp_path / "bad.city.json"
    path.write_text("this is not json")
    res = _run(path)
    assert res.exit_code == 3  # bad input data
    assert "not JSON" in res.output
    res = _run(tmp_path / "missing.city.json")
    assert res.exit_code == 2 and "missing.city.json' does not exist" in res.output  # usage


def test_a_photo_is_named_as_a_photo_not_a_decoding_error(tmp_path):
    photo = tmp_path / "photo.jpg"
    photo.write_bytes(b"\xff\xd8\xff\xe0\x00\x10JFIF\x00" + bytes(64))
    res = _run(photo)
    assert res.exit_code == 3
    assert "photo.jpg is not CityJSON: it is a JPEG image" in res.output
    assert "codec" not in res.output
    latin1 = tmp_path / "latin1.city.json"
    latin1.write_bytes('{"type": "CityJSON", "metadata": {"title": "Stra\xdfe"}}'.encode("latin-1"))
    res = _run(latin1)
    assert res.exit_code == 3 and "not UTF-8 text (byte 0xdf at offset 48)" in res.output


def test_writer_output_validates_on_the_command_line(tmp_path):
    from facadex.citymodel.lod3 import write_lod3
    from facadex.citymodel.opening import Opening, rectangle_uv
    from tests.citymodel.test_lod3 import split_model

    model, facades = split_model()
    ops = [Opening("S/1", "window", rectangle_uv(3, 3, 5, 4.5)), Opening("S/1", "door", rectangle_uv(3.5, 0.0, 4.5, 2.2))]
    for name in ("lod3.city.json", "lod3.city.jsonl"):
        path = write_lod3(model, facades, ops, tmp_path / name)
        res = _run(path, "--json", tmp_path / "r.json")
        assert res.exit_code == 0, res.output
        assert json.loads((tmp_path / "r.json").read_text())["valid"] is True
