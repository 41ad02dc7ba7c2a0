"""A district run killed with SIGKILL and started again loses nothing finished and redoes nothing finished.

The district is ``benchmarks/district.py``'s (the same mechanism as
``benchmarks/bench_district.py``): a rendered 4-building street (512 px, oracle detector,
pose refinement off to keep the test short) repeated 75 times on a grid, its panoramas
reused through symbolic links with shifted positions: 300 buildings, a few hundred
rather than the issue's 1,000 so that the suite stays within minutes on a small machine.
A run in a 2-process pool (buildings in chunks) is killed, process group and all, once
about a third of the results are stored; the rerun must take every stored result as it
is (files untouched) and process exactly the others; in the end every copy of the street
has the same openings as the first copy (so nothing was lost or written twice). The same
on a Dask LocalCluster, whose scheduler dies with the killed client: a 40-building
district, resumed on a new cluster, ends with exactly the openings of an uninterrupted run.
``benchmarks/bench_resume.py`` does it at 1,000 buildings.
"""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facadex.pipeline.job import ReconstructOptions
from facadex.pipeline.run import reconstruct
from facadex.pipeline.store import ResultStore
from tests.pipeline.conftest import load_district_module

COPIES = 75
OPTIONS = ReconstructOptions(detector="oracle", refine_pose=False)


@pytest.fixture(scope="module")
def district(street, district_tools, tmp_path_factory):
    mod = district_tools
    return mod, mod.make_district(street.city_model, street.panoramas, tmp_path_factory.mktemp("district"),
                                  copies=COPIES)


def test_district_copies_are_shifted_exactly(district):
    from facadex.citymodel.reader import load_city_model
    from facadex.panorama.metadata import read_panorama_table
    from facadex.panorama.placement import place_panoramas

    _, d = district
    model = load_city_model(d.city_model)
    assert d.n_buildings == 4 * COPIES and len(model.city_objects) >= d.n_buildings
    placed = place_panoramas(list(read_panorama_table(d.panoramas).records), crs=model.crs, origin=model.origin)
    n = d.n_panoramas // COPIES
    lo, hi = model.vertices[:, :2].min(axis=0), model.vertices[:, :2].max(axis=0)
    assert len(placed) == d.n_panoramas and n >= 2
    first = np.array([p.position for p in placed[:n]])
    for k in (1, COPIES - 1):
        shift = np.array([p.position for p in placed[k * n:(k + 1) * n]]) - first
        np.testing.assert_allclose(shift, np.broadcast_to(shift[0], shift.shape), atol=2e-3)  # one rigid shift
        assert np.hypot(*shift[0, :2]) > 300.0 and abs(shift[0, 2]) < 1e-6
        heading = [p.heading_grid_deg - q.heading_grid_deg for p, q in zip(placed[k * n:(k + 1) * n], placed[:n])]
        np.testing.assert_allclose(heading, 0.0, atol=1e-5)  # the grid heading is kept
    assert np.all(hi - lo > 1000.0)
    assert Path(d.folder / placed[n].record.image_path).resolve() == Path(placed[0].record.image_path).resolve()


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _per_copy(rows: list[dict]) -> dict[int, dict]:
    """{copy: {(building of the street, kind): (count, Σ width, Σ height, Σ sill)}} of an openings table.

    Sums, not sorted sizes: a size on a rounding boundary (1.245 m) may print as 1.24 in one
    copy and 1.25 in another.
    """
    out: dict[int, dict] = {}
    for r in rows:
        base, _, k = r["building_id"].partition("~")
        per = out.setdefault(int(k or 0), {})
        n, w, h, s = per.get((base, r["type"]), (0, 0.0, 0.0, 0.0))
        per[(base, r["type"])] = (n + 1, w + float(r["width_m"]), h + float(r["height_m"]),
                                  s + float(r["sill_height_m"]))
    return out


def _run_and_kill(d, out: Path, results: Path, backend: str, at_least: int) -> dict:
    """Run ``reconstruct`` on the district in a child process (``backend``: its keyword
    arguments as code), SIGKILL it, process group and all, once ``at_least`` results are
    stored; ``{file name: (mtime, content)}`` of what was stored."""
    code = ("from facadex.pipeline.run import reconstruct\n"
            "from facadex.pipeline.job import ReconstructOptions\n"
            f"reconstruct({str(d.city_model)!r}, {str(d.panoramas)!r}, {str(out)!r}, "
            f"options=ReconstructOptions(detector='oracle', refine_pose=False), {backend}, resume=False)\n")
    # a session of its own: the kill takes the pool's or cluster's workers with it, as a lost machine would
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    rc, err = load_district_module().kill_when_stored(proc, results, at_least, timeout_s=900)
    assert rc == -signal.SIGKILL, err
    stored = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in results.glob("*.json")}
    assert at_least <= len(stored) < d.n_buildings
    assert not out.exists()  # nothing half-written
    return stored


@pytest.mark.slow
def test_killed_district_run_resumes_without_losing_or_redoing(district, tmp_path):
    _, d = district
    out = tmp_path / "district_lod3.city.json"
    results = tmp_path / "district_lod3.work" / "results" / "buildings"
    stored = _run_and_kill(d, out, results, "workers=2", d.n_buildings // 3)

    again = reconstruct(d.city_model, d.panoramas, out, options=OPTIONS, workers=2)
    batch = again.summary["batch"]
    assert len(batch["resumed"]) == len(stored)  # nothing finished is lost ...
    assert batch["processed"] == d.n_buildings - len(stored)  # ... or done again
    for name, (mtime, content) in stored.items():
        p = results / name
        assert p.stat().st_mtime_ns == mtime and p.read_bytes() == content
    assert sum(1 for _ in results.glob("*.json")) == d.n_buildings
    assert batch["counts"]["failed"] == 0

    copies = _per_copy(_rows(again.openings_csv))
    assert sum(v[0] for v in copies[0].values()) >= 10
    assert sorted(copies) == list(range(COPIES))
    for k in range(1, COPIES):
        assert copies[k].keys() == copies[0].keys(), k
        for key, (n, *sums) in copies[0].items():
            assert copies[k][key][0] == n, (k, key)  # no opening lost or written twice
            # sizes within 2 cm per opening: the copies' local coordinates differ by
            # kilometres, and a snap in the regulariser may fall a few cm the other way
            np.testing.assert_allclose(copies[k][key][1:], sums, atol=0.02 * n)


DASK_COPIES = 10


@pytest.mark.slow
def test_killed_dask_run_resumes_without_losing_or_redoing(street, district_tools, tmp_path):
    """The same on a Dask LocalCluster (its scheduler lives in the killed client): a
    40-building district, killed once a third is stored and resumed on a new cluster, ends
    with exactly the openings of an uninterrupted (serial) run."""
    pytest.importorskip("distributed")
    d = district_tools.make_district(street.city_model, street.panoramas, tmp_path / "district",
                                         copies=DASK_COPIES)
    reference = reconstruct(d.city_model, d.panoramas, tmp_path / "serial" / "lod3.city.json", options=OPTIONS,
                            resume=False)
    out = tmp_path / "dask" / "lod3.city.json"
    results = tmp_path / "dask" / "lod3.work" / "results" / "buildings"
    stored = _run_and_kill(d, out, results, "workers=2, scheduler='local-dask'", d.n_buildings // 3)

    again = reconstruct(d.city_model, d.panoramas, out, options=OPTIONS, workers=2, scheduler="local-dask")
    batch = again.summary["batch"]
    assert "dask" in batch["backend"]
    assert len(batch["resumed"]) == len(stored)
    assert batch["processed"] == d.n_buildings - len(stored)
    for name, (mtime, content) in stored.items():
        p = results / name
        assert p.stat().st_mtime_ns == mtime and p.read_bytes() == content
    assert sorted(ResultStore(results.parent).done_ids()) == sorted(
        ResultStore(reference.work_dir / "results").done_ids())
    assert batch["counts"]["failed"] == 0
    assert _rows(again.openings_csv) == _rows(reference.openings_csv)
    assert len(_rows(reference.openings_csv)) >= 10 * DASK_COPIES
