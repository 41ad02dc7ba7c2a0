"""CPU of the per-building stages alone: ``process_building`` over a tile, in one process.

The pool, the pose fits and the writers are left out, so what remains is decode, rectify,
detect, regularise, score and fuse — the figures that move when those stages change, with
less noise than a whole run on a shared machine::

    .venv/bin/python benchmarks/bench_buildings.py --tile /tmp/fx-t4096 [--tile ...]
        [--compare BASE_SRC] [--rounds 2] [--refine-pose]

The job (façades, placement, view selection; pose refinement only with ``--refine-pose``)
is prepared once per tile in a child process and pickled; then each round runs every
building once in a fresh child (one building first, untimed, to make the detector session
and the ray caster), base (``--compare``: ``PYTHONPATH=BASE_SRC``) and this tree in turn.
Printed: CPU s per building by stage and in all, and the 1-minute load before each run.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def prepare(tile: Path, out: Path, refine_pose: bool) -> None:
    from facadex.citymodel.reader import load_city_model
    from facadex.panorama.metadata import read_panorama_table
    from facadex.pipeline.job import ReconstructOptions, prepare_job

    job = prepare_job(load_city_model(tile / "tile.city.json"), read_panorama_table(tile / "panoramas.csv"),
                      ReconstructOptions(refine_pose=refine_pose))
    out.write_bytes(pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))


def run(job_path: Path) -> dict:
    from facadex.pipeline.job import process_building, spatial_order
    from facadex.pipeline.schedulers import worker_state

    job = pickle.loads(job_path.read_bytes())
    order = spatial_order(job.facades, job.facades_by_building)
    load = os.getloadavg()[0]
    process_building(order[-1], job)  # the detector session and the ray caster, made once as in a worker
    for name in ("facadex-panoramas", "facadex-labels"):  # but every panorama decoded in the timed run
        cache = worker_state().get(name)
        if cache is not None:
            cache.clear()
    c = time.process_time()
    outs = [process_building(b, job) for b in order]
    cpu = time.process_time() - c
    stages: collections.Counter = collections.Counter()
    for o in outs:
        stages.update(o.payload.get("cpu_timings", {}))
    n = len(order)
    openings = sum(len(f.get("openings", [])) for o in outs for f in o.payload.get("facades", []))
    return {"buildings": n, "cpu_s_per_building": round(cpu / n, 4), "load": round(load, 2), "openings": openings,
            "stages": {k: round(v / n, 4) for k, v in sorted(stages.items())}}


def _child(args: list[str], src: Path | None) -> str:
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(src.resolve())] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args], capture_output=True, text=True,
                          cwd=ROOT, env=env)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed:\n{proc.stderr[-3000:]}")
    return proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tile", type=Path, action="append", required=False, help="tile folder (repeatable)")
    parser.add_argument("--compare", type=Path, default=None, metavar="BASE_SRC",
                        help="also run with PYTHONPATH=BASE_SRC before this tree, in every round")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--refine-pose", action="store_true", help="prepare the job with pose refinement")
    parser.add_argument("--prepare", nargs=2, type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--run", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.prepare:
        prepare(args.prepare[0], args.prepare[1], args.refine_pose)
        return 0
    if args.run:
        print(json.dumps(run(args.run)))
        return 0
    if not args.tile:
        parser.error("give at least one --tile")
    with tempfile.TemporaryDirectory(prefix="facadex-bench-buildings-") as tmp:
        for tile in args.tile:
            job = Path(tmp) / f"{tile.name}.job.pkl"
            _child(["--prepare", str(tile), str(job)] + (["--refine-pose"] if args.refine_pose else []), None)
            print(f"{tile}: job prepared ({'pose refined' if args.refine_pose else 'poses as given'})", flush=True)
            for k in range(args.rounds):
                for who, src in ([("base", args.compare)] if args.compare else []) + [("this", None)]:
                    r = json.loads(_child(["--run", str(job)], src))
                    stages = "  ".join(f"{s} {v:.4f}" for s, v in r["stages"].items())
                    print(f"  round {k + 1} {who:<4} CPU/building {r['cpu_s_per_building']:.4f}   {stages}   "
                          f"openings {r['openings']}  load {r['load']:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
