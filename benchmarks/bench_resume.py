"""Kill a district run with SIGKILL, start it again, and check that nothing finished was lost or redone.

The district is ``benchmarks/district.py``'s (the benchmark tile repeated on a grid, default
1,000 buildings). Three runs of ``reconstruct``, each in a child process of its own session:

1. **uninterrupted**, into ``OUT/reference`` (the outputs to compare with);
2. **killed**: the same run into ``OUT/resumed``, killed with SIGKILL — its process group,
   workers and all, as a lost machine would be — once ``--kill-at`` of the buildings have a
   stored result; every stored result file is then recorded (name, mtime, SHA-256);
3. **resumed**: the same command again (``resume=True``, what rerunning the CLI does).

Checked and printed: the resumed run took every stored result as it was (``resumed`` =
the files stored before the kill; each file's mtime and content unchanged, and those of
its detached LOD3 cut, ``results/detached/<name>.<pair>.json``), processed
exactly the others (``processed`` = total - stored), failed none, left one result per
building; and its openings table and LOD3 model are byte-identical to the uninterrupted
run's. Wall and CPU seconds (the child and its workers, sampled from /proc) per run::

    .venv/bin/python benchmarks/bench_resume.py --tile /tmp/fx-t2048 --size 1000 \\
        [--config pool2|dask2] [--detector oracle] [--exact-poses] [--kill-at 0.33] \\
        [--out /tmp/facadex-resume] [--json OUT.json]

Exit status 0 when every check holds, 1 otherwise.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from bench_pipeline import CONFIGS, DescendantRSS, pick_detector  # noqa: E402 (after the path)
from district import kill_when_stored, make_district  # noqa: E402

RUN = """
import json, sys
from facadex.pipeline.job import ReconstructOptions
from facadex.pipeline.run import reconstruct
a = json.loads(sys.argv[1])
out = reconstruct(a["city"], a["table"], a["out"], options=ReconstructOptions(**a["options"]),
                  workers=a["workers"], scheduler=a["scheduler"], resume=a["resume"])
print(json.dumps(out.summary["batch"]))
"""


def _args(district, out: Path, config: str, options: dict, resume: bool) -> str:
    cfg = CONFIGS[config]
    return json.dumps({"city": str(district.city_model), "table": str(district.panoramas), "out": str(out),
                       "options": options, "workers": cfg["workers"], "scheduler": cfg["scheduler"],
                       "resume": resume})


def _start(arg: str) -> subprocess.Popen:
    # a session of its own, so that the kill takes the pool's or the cluster's workers too
    return subprocess.Popen([sys.executable, "-c", RUN, arg], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=ROOT, start_new_session=True, text=True)


def _finish(proc: subprocess.Popen, what: str) -> dict:
    stdout, stderr = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"the {what} run failed ({proc.returncode}):\n{stderr[-3000:]}")
    return json.loads(stdout.strip().splitlines()[-1])


def _timed(fn):
    """``(fn(), wall s, CPU s, peak RSS MB)``: CPU and RSS of this process's descendants
    (the run and its workers) sampled from /proc; RSS of the largest one."""
    t, c = time.perf_counter(), time.process_time()
    with DescendantRSS() as sampler:
        value = fn()
    return (value, round(time.perf_counter() - t, 2), round(time.process_time() - c + sampler.workers_cpu_s, 2),
            round(sampler.max_one_mb))


def _stored(results: Path) -> dict[str, tuple[int, str]]:
    return {p.name: (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in results.glob("*.json")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tile", type=Path, default=Path("/tmp/facadex-tile"), help="a make_tile.py folder")
    parser.add_argument("--size", type=int, default=1000, help="district size (buildings)")
    parser.add_argument("--config", default="pool2", choices=sorted(k for k in CONFIGS if not k.endswith("tuned")))
    parser.add_argument("--detector", default="auto")
    parser.add_argument("--exact-poses", action="store_true", help="no pose refinement (the tile's poses are exact)")
    parser.add_argument("--kill-at", type=float, default=1 / 3, help="fraction of buildings stored before the kill")
    parser.add_argument("--out", type=Path, default=Path("/tmp/facadex-resume"))
    parser.add_argument("--json", type=Path, default=None)
    a = parser.parse_args(argv)
    tile = json.loads((a.tile / "tile.json").read_text())
    copies = max(1, math.ceil(a.size / tile["buildings"]))
    district = make_district(a.tile / "tile.city.json", a.tile / "panoramas.csv", a.out / "district", copies=copies)
    options = {"detector": pick_detector(a.detector), "refine_pose": not a.exact_poses}
    n = district.n_buildings
    print(f"district: {n} buildings, {district.n_panoramas} panoramas ({copies} copies of a "
          f"{tile['params']['width']}-px tile); {a.config}, {options}; load {os.getloadavg()[0]:.1f}", flush=True)

    ref_out, out = a.out / "reference" / "lod3.city.json", a.out / "resumed" / "lod3.city.json"
    for o in (ref_out, out):  # old results would be counted as stored before the kill
        shutil.rmtree(o.parent, ignore_errors=True)
        o.parent.mkdir(parents=True)
    ref, ref_wall, ref_cpu, ref_rss = _timed(lambda: _finish(_start(_args(district, ref_out, a.config, options, False)),
                                                    "uninterrupted"))
    print(f"  uninterrupted: {ref['processed']} buildings, {ref_wall:.1f} s wall, {ref_cpu:.1f} s CPU, "
          f"largest process {ref_rss} MB", flush=True)

    results = out.parent / "lod3.work" / "results" / "buildings"
    at_least = max(1, int(n * a.kill_at))
    proc = None

    def killed():
        nonlocal proc
        proc = _start(_args(district, out, a.config, options, False))
        return kill_when_stored(proc, results, at_least)[0]

    rc, kill_wall, kill_cpu, _ = _timed(killed)
    before = _stored(results)
    # a stored result's detached members (its LOD3 cut, ``<name>.<pair>.json``, written just before it) stay too
    detached = results.parent / "detached"
    before_apart = {k: v for k, v in _stored(detached).items() if k.rsplit(".", 2)[0] + ".json" in before}
    half_written = out.exists()
    print(f"  killed (return code {rc}) after {kill_wall:.1f} s wall, {kill_cpu:.1f} s CPU: "
          f"{len(before)} results stored", flush=True)

    batch, res_wall, res_cpu, res_rss = _timed(lambda: _finish(_start(_args(district, out, a.config, options, True)),
                                                      "resumed"))
    after = _stored(results)
    after_apart = _stored(detached)
    print(f"  resumed: {len(batch['resumed'])} taken from the store, {batch['processed']} processed, "
          f"{res_wall:.1f} s wall, {res_cpu:.1f} s CPU, largest process {res_rss} MB", flush=True)

    checks = {
        "killed by SIGKILL": rc == -signal.SIGKILL,
        "killed part-way (some stored, not all)": 0 < len(before) < n,
        "nothing half-written (no LOD3 model after the kill)": not half_written,
        "every stored result taken as it was": len(batch["resumed"]) == len(before),
        "only the others processed": batch["processed"] == n - len(before),
        "stored files untouched (mtime and content)": all(after.get(k) == v for k, v in before.items()),
        "their detached LOD3 cuts untouched": bool(before_apart) and all(
            after_apart.get(k) == v for k, v in before_apart.items()),
        "one result per building": len(after) == n,
        "no failures": batch["counts"].get("failed", 0) == 0 and ref["counts"].get("failed", 0) == 0,
        "openings table identical to the uninterrupted run": (
            out.with_name("lod3.openings.csv").read_bytes() == ref_out.with_name("lod3.openings.csv").read_bytes()),
        "LOD3 model identical to the uninterrupted run": out.read_bytes() == ref_out.read_bytes(),
    }
    for name, ok in checks.items():
        print(f"  [{'ok' if ok else 'FAILED'}] {name}")
    print(f"resume after SIGKILL: {len(before)} of {n} kept, {batch['processed']} processed (those not stored); "
          f"killed + resumed {kill_wall + res_wall:.1f} s wall against {ref_wall:.1f} uninterrupted")
    if a.json:
        a.json.write_text(json.dumps({
            "buildings": n, "config": a.config, "options": options, "stored_before_resume": len(before),
            "uninterrupted": {"wall_s": ref_wall, "cpu_s": ref_cpu, "peak_rss_mb": ref_rss, "batch": ref},
            "killed": {"wall_s": kill_wall, "cpu_s": kill_cpu, "return_code": rc},
            "resumed": {"wall_s": res_wall, "cpu_s": res_cpu, "peak_rss_mb": res_rss, "resumed": len(batch["resumed"]),
                        "processed": batch["processed"], "counts": batch["counts"]},
            "checks": checks}, indent=1))
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
