"""The exit statuses of docs/cli.md: usage 2, bad input data 3, output 4, internal error 70.

Success (0) and some buildings failed (1) need a real run: tests/cli/test_reconstruct_cli.py.
"""

import errno
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

import facadex.citymodel.validate as validate_module
from facadex import fileio
from facadex.cli import exits
from facadex.cli.main import cli
from tests.citymodel.test_validate import box_lod3


@pytest.fixture
def inputs(tmp_path):
    """A JPEG where the city model should be, and a table that is fine."""
    jpeg = tmp_path / "photo.jpg"
    Image.fromarray(np.zeros((8, 16, 3), np.uint8)).save(jpeg)
    table = tmp_path / "panos.csv"
    table.write_text("image_id,lat,lon,heading_deg\np1,52.0,4.3,10\n")
    return tmp_path, jpeg, table


def _reconstruct(city, table, out, *more):
    return CliRunner().invoke(cli, ["reconstruct", "--city-model", str(city), "--panoramas", str(table),
                                    "--out", str(out), *more])


def test_the_codes_are_distinct_and_documented():
    codes = [exits.OK, exits.NEGATIVE_RESULT, exits.USAGE, exits.BAD_INPUT, exits.OUTPUT_FAILED, exits.INTERNAL_ERROR,
             exits.INTERRUPTED]
    assert codes == [0, 1, 2, 3, 4, 70, 130]
    doc = (Path(__file__).resolve().parents[2] / "docs" / "cli.md").read_text()
    for code in codes:
        assert f"| {code} |" in doc


def test_unknown_option_is_a_usage_error():
    res = CliRunner().invoke(cli, ["reconstruct", "--no-such-option"])
    # click 8.3 writes "No such option: --x", 8.4 "No such option '--x'"
    assert res.exit_code == exits.USAGE and "No such option" in res.output and "--no-such-option" in res.output


def test_out_into_a_missing_folder_is_refused_and_not_created(inputs):
    tmp, jpeg, table = inputs
    res = _reconstruct(jpeg, table, tmp / "nowhere" / "deeper" / "lod3.city.json")
    assert res.exit_code == exits.USAGE
    assert "Invalid value for '--out'" in res.output and "nowhere/deeper' does not exist; create it first" in res.output
    assert not (tmp / "nowhere").exists()
    res = _reconstruct(jpeg, table, tmp / "o.city.json", "--report", str(tmp / "nowhere" / "report"))
    assert res.exit_code == exits.USAGE and "Invalid value for '--report'" in res.output
    res = CliRunner().invoke(cli, ["validate", str(jpeg), "--json", str(table / "errors.json")])
    assert res.exit_code == exits.USAGE and "panos.csv' is not a folder" in res.output


@pytest.mark.parametrize("spec, message", [("magic", "unknown detector 'magic'"), ("onnx:", "'onnx:' needs the model's path"),
                                           ("onnx:/no/such/model.onnx", "the ONNX model '/no/such/model.onnx' does not exist")])
def test_bad_detector_spec_is_a_usage_error(inputs, spec, message):
    tmp, jpeg, table = inputs
    res = _reconstruct(jpeg, table, tmp / "o.city.json", "--detector", spec)
    assert res.exit_code == exits.USAGE and message in res.output


def test_a_jpeg_as_city_model_is_bad_input_in_one_line(inputs):
    tmp, jpeg, table = inputs
    proc = subprocess.run([sys.executable, "-m", "facadex.cli", "reconstruct", "--city-model", str(jpeg),
                           "--panoramas", str(table), "--out", str(tmp / "o.city.json")], capture_output=True, text=True)
    assert proc.returncode == exits.BAD_INPUT
    assert proc.stderr.strip().splitlines() == [
        f"facadex: error: {jpeg} is not CityJSON: it is a JPEG image, not text; give a CityJSON (.city.json) "
        "or CityJSONSeq (.city.jsonl) file"]
    assert not (tmp / "o.city.json").exists() and not (tmp / "o.work").exists()


def test_an_unwritable_output_is_an_output_error(inputs, monkeypatch):
    tmp, jpeg, table = inputs
    good = tmp / "box.city.json"
    good.write_text(json.dumps(box_lod3()))

    def disk_full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fileio.os, "replace", disk_full)
    res = CliRunner().invoke(cli, ["validate", str(good), "--json", str(tmp / "errors.json")])
    assert res.exit_code == exits.OUTPUT_FAILED, res.output
    assert res.output.strip().splitlines()[-1] == f"facadex: error: cannot write {tmp / 'errors.json'}: No space left on device"
    assert sorted(p.name for p in tmp.iterdir()) == ["box.city.json", "panos.csv", "photo.jpg"]  # no temporary left


def test_a_file_where_the_work_folder_goes_is_an_output_error(inputs):
    tmp, jpeg, table = inputs
    (tmp / "o.work").write_text("not a folder")
    res = _reconstruct(jpeg, table, tmp / "o.city.json")
    assert res.exit_code == exits.OUTPUT_FAILED, res.output
    assert res.output.strip() == (f"facadex: error: cannot use {tmp / 'o.work' / 'results'} as the result store: a file "
                                  "stands where its folder should be; move the file or choose another output")


def test_a_bug_is_an_internal_error_with_its_traceback(inputs, monkeypatch):
    tmp, jpeg, table = inputs
    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(validate_module, "validate", broken)
    res = CliRunner().invoke(cli, ["validate", str(jpeg)])
    assert res.exit_code == exits.INTERNAL_ERROR
    assert "Traceback" in res.output and "ZeroDivisionError: a bug" in res.output
    assert res.output.strip().splitlines()[-1] == ("facadex: internal error (ZeroDivisionError): a bug; this is a bug "
                                                   "in facadex, please report it with the traceback above")


def test_ctrl_c_is_130_and_says_how_to_resume(inputs, monkeypatch):
    tmp, jpeg, table = inputs

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(validate_module, "validate", interrupted)
    res = CliRunner().invoke(cli, ["validate", str(jpeg)])
    assert res.exit_code == exits.INTERRUPTED
    assert res.output.strip().splitlines()[-1] == ("facadex: interrupted; what was finished is kept (reconstruct: run "
                                                   "the same command again to resume)")


def test_reconstruct_takes_inputs_as_urls_and_names_a_missing_one(tmp_path):
    """--city-model and --panoramas take fsspec URLs (docs/batch.md); one with nothing at it,
    or a local path that does not exist, is a usage error naming it, with nothing written."""
    pytest.importorskip("fsspec")
    model = tmp_path / "m.city.json"
    model.write_text("{}")
    out = tmp_path / "o.city.json"
    res = CliRunner().invoke(cli, ["reconstruct", "--city-model", model.as_uri(),
                                    "--panoramas", (tmp_path / "none.csv").as_uri(), "--out", str(out)])
    assert res.exit_code == exits.USAGE
    assert "Invalid value for '--panoramas'" in res.output and "nothing at 'file://" in res.output
    res = CliRunner().invoke(cli, ["reconstruct", "--city-model", str(tmp_path / "gone.city.json"),
                                    "--panoramas", model.as_uri(), "--out", str(out)])
    assert res.exit_code == exits.USAGE and "gone.city.json' does not exist" in res.output
    assert not out.exists() and not (tmp_path / "o.work").exists()
