"""``facadex reconstruct`` as a user runs it: exit statuses 0 and 1, and kill -9 then resume.

A small rendered street (6 buildings, 1024-px panoramas, oracle detector) is reconstructed
by the command in a subprocess. The run that is killed with SIGKILL once two buildings are
stored (seen in ``OUT.work/results/buildings/``) and then run again must keep every stored
building untouched (same bytes, same mtime: not recomputed), compute only the rest, and
write the same LOD3, openings CSV/GeoJSON and summary (timings and resume counters aside)
as the run that was never interrupted.
"""

import json
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from facadex.apps.demo import write_scene_inputs
from facadex.cli import exits
from facadex.pipeline.job import LABELS_SUFFIX
from facadex.synthetic.street import make_street

N_BUILDINGS = 6
OUTPUTS = ("lod3.city.json", "lod3.openings.csv", "lod3.openings.geojson")
# what differs between two runs of the same work: clocks, and how much of it was resumed
VOLATILE_SUMMARY = ("seconds", "stage_seconds_total", "stage_cpu_seconds_total")
VOLATILE_BATCH = ("resumed", "processed", "wall_seconds", "rate")


def command(inputs, out, *more) -> list[str]:
    return [sys.executable, "-m", "facadex.cli", "reconstruct", "--city-model", str(inputs.city_model),
            "--panoramas", str(inputs.panoramas), "--out", str(out), "--detector", "oracle", *more]


def stable_summary(path) -> dict:
    summary = json.loads(path.read_text())
    for key in VOLATILE_SUMMARY:
        summary.pop(key)
    for key in VOLATILE_BATCH:
        summary["batch"].pop(key)
    return summary


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    folder = tmp_path_factory.mktemp("street-cli")
    scene = make_street(5, N_BUILDINGS, kind="mixed")
    return write_scene_inputs(scene, folder / "in", width=1024, seed=5)


@pytest.fixture(scope="module")
def uninterrupted(street, tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "lod3.city.json"
    proc = subprocess.run(command(street, out), capture_output=True, text=True)
    return out, proc


def test_a_clean_run_exits_0(uninterrupted):
    out, proc = uninterrupted
    assert proc.returncode == exits.OK, proc.stderr[-2000:]
    summary = json.loads(out.with_name("lod3.summary.json").read_text())
    assert summary["batch"]["counts"].get("failed", 0) == 0 and summary["batch"]["total"] == N_BUILDINGS
    assert summary["counts"]["openings"] >= 10
    assert f"{summary['batch']['counts'].get('done', 0)} buildings done" in proc.stdout


def test_killed_run_resumes_without_recomputing_and_ends_identical(street, uninterrupted, tmp_path):
    whole, _ = uninterrupted
    out = tmp_path / "lod3.city.json"
    stored_dir = tmp_path / "lod3.work" / "results" / "buildings"
    proc = subprocess.Popen(command(street, out), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if stored_dir.is_dir() and sum(1 for _ in stored_dir.glob("*.json")) >= 2:
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.005)
    finally:
        if proc.poll() is None:
            proc.kill()
        _, err = proc.communicate(timeout=120)  # a worker left alive would hold stderr open
    assert proc.returncode == -signal.SIGKILL, err.decode()[-2000:]
    kept = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in stored_dir.glob("*.json")}
    assert 2 <= len(kept) < N_BUILDINGS
    assert not any((tmp_path / name).exists() for name in OUTPUTS)  # no final file yet, none half-written

    again = subprocess.run(command(street, out), capture_output=True, text=True)
    assert again.returncode == exits.OK, again.stderr[-2000:]
    batch = json.loads(out.with_name("lod3.summary.json").read_text())["batch"]
    assert len(batch["resumed"]) == len(kept) and batch["processed"] == N_BUILDINGS - len(kept)
    for name, (mtime, data) in kept.items():  # not recomputed: not even rewritten
        path = stored_dir / name
        assert path.stat().st_mtime_ns == mtime and path.read_bytes() == data, name
    assert len(list(stored_dir.glob("*.json"))) == N_BUILDINGS
    assert not list(stored_dir.glob(".*.tmp"))  # the killed run's temporary files were cleaned
    for name in OUTPUTS:
        assert (tmp_path / name).read_bytes() == whole.with_name(name).read_bytes(), name
    assert stable_summary(out.with_name("lod3.summary.json")) == stable_summary(whole.with_name("lod3.summary.json"))


def test_some_buildings_failed_exits_1_with_every_output(street, tmp_path):
    inputs_dir = tmp_path / "in"
    shutil.copytree(street.city_model.parent, inputs_dir)
    labels = sorted(inputs_dir.rglob(f"*{LABELS_SUFFIX}"))
    for path in labels[1:]:  # the oracle sees only through the first panorama now
        path.unlink()
    inputs = replace(street, city_model=inputs_dir / street.city_model.name,
                     tables={"panoramas": inputs_dir / street.panoramas.name})
    out = tmp_path / "lod3.city.json"
    proc = subprocess.run(command(inputs, out, "--no-refine-pose"), capture_output=True, text=True)
    assert proc.returncode == exits.NEGATIVE_RESULT, proc.stderr[-2000:]
    summary = json.loads(out.with_name("lod3.summary.json").read_text())
    counts = summary["batch"]["counts"]
    assert counts.get("failed", 0) >= 1 and counts.get("failed", 0) + counts.get("done", 0) + counts.get("skipped", 0) == N_BUILDINGS
    failed = [b for b in summary["buildings"] if b["status"] == "failed"]
    assert all("the oracle detector needs truth labels" in b["reason"] for b in failed)
    assert all(out.with_name(name).exists() for name in OUTPUTS)
    assert f"{counts['failed']} failed" in proc.stdout
