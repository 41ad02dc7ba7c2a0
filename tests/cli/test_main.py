"""The command group: every registered command loads and documents itself."""

import subprocess
import sys

import pytest
from click.testing import CliRunner

from facadex.cli.main import COMMANDS, cli


def test_group_help_lists_every_command():
    res = CliRunner().invoke(cli, ["--help"])
    assert res.exit_code == 0, res.output
    for name in COMMANDS:
        assert name in res.output


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_command_help(name):
    res = CliRunner().invoke(cli, [name, "--help"])
    assert res.exit_code == 0, res.output
    assert "Usage:" in res.output and "--help" in res.output


def test_reconstruct_help_names_the_options():
    out = CliRunner().invoke(cli, ["reconstruct", "--help"]).output
    for opt in ("--city-model", "--panoramas", "--images", "--out", "--report", "--detector", "--camera-model",
                "--workers", "--scheduler", "--buildings", "--resume"):
        assert opt in out


def test_console_script_and_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.city.json"
    bad.write_text("{")
    table = tmp_path / "t.csv"
    table.write_text("image_id,lat,lon,heading_deg\n")
    proc = subprocess.run([sys.executable, "-m", "facadex.cli", "reconstruct", "--city-model", str(bad),
                           "--panoramas", str(table), "--out", str(tmp_path / "o.city.json")],
                          capture_output=True, text=True)
    assert proc.returncode == 3  # bad input data (docs/cli.md)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines[-1].startswith("facadex: error:") and "Traceback" not in proc.stderr
