"""The evaluate-detector command on the toy split; what it writes is read back."""

import json

from click.testing import CliRunner

from facadex.cli.main import cli


def test_evaluate_detector_toy_json(tmp_path):
    out = tmp_path / "rows.json"
    res = CliRunner().invoke(cli, ["evaluate-detector", "--detector", "oracle", "--detector", "classical",
                                   "--split", "toy", "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert "| oracle | toy | 4 |" in res.output
    rows = json.loads(out.read_text())
    oracle, classical = rows
    assert oracle["window_f1"] == 1.0 and oracle["door_f1"] == 1.0 and oracle["window_iou"] == 1.0
    assert oracle["window_n_true"] == 3 * 4 - 1 + 4 * 6 - 1 + 2 * 3 + 5 * 5 - 1
    assert 0.8 <= classical["window_f1"] <= 1.0
    assert 0.6 <= classical["window_iou"] <= 1.0


def test_unknown_detector_is_one_clear_line():
    res = CliRunner().invoke(cli, ["evaluate-detector", "--detector", "magic", "--split", "toy"])
    assert res.exit_code == 2  # a usage error, found before any work
    assert "unknown detector 'magic'; valid: default, onnx:PATH, classical, oracle" in res.output
