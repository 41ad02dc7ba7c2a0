"""Tile-scale speed of ``reconstruct``: per-building time by stage, 1 vs 2 workers, Dask.

Builds (or reuses) the synthetic tile of :mod:`benchmarks.make_tile` (default 26 streets ×
8 buildings = 208 buildings, 2048-px panoramas, cached in ``--tile``), then runs the whole
pipeline on it with the shipped detector (``default`` when
``src/facadex/detect/models/facade_openings.onnx`` exists, else ``classical``; the
output says which) in each configuration, every one in a fresh child process and with
``resume=False``::

    .venv/bin/python benchmarks/bench_pipeline.py [--tile /tmp/facadex-tile [--tile ...]]
        [--configs serial,pool2,dask2,dask2-tuned] [--detector auto] [--limit N] [--json OUT.json]
        [--keep DIR] [--no-floor] [--exact-poses] [--compare BASE_SRC]

Several ``--tile`` folders (e.g. the same street at 2048, 4096 and 8000 px) run one after
the other and print side by side. ``--compare BASE_SRC`` runs every (tile, configuration)
twice in a row, first with ``PYTHONPATH=BASE_SRC`` (another checkout's ``src``, e.g. a
``git worktree`` of main) and then with this tree, so that base and branch are measured
in one sitting under the same load; the ``openings sha256`` line then says whether the
two produced the same openings table byte for byte.

Printed per configuration: seconds per building by stage — read (model + table), select
(= prepare: façades, ray caster, placement, view selection), decode, rectify, detect,
regularise, fuse, report, batch overhead (batch wall not spent in the stages: job load,
result store, scheduling), write (LOD3 + tables + summary) — then wall s/building,
buildings/s, the speed-up over ``serial``, peak RSS of the run's process (VmHWM), of
its largest waited-for child (``RUSAGE_CHILDREN`` ru_maxrss) and of its workers (sampled
from /proc: the largest one and the largest sum), and the load
average (1 min) before and after: the machine is shared, so the figures are only as good
as the load beside them. Stage seconds are summed over buildings (CPU-side work); with 2
workers they overlap, so their sum exceeds the wall time. CPU s/building (this process
plus its workers, sampled from /proc) does not depend on the load the way wall time does:
on a loaded machine it is the better estimate of what an idle one would do.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SHIPPED_MODEL = ROOT / "src" / "facadex" / "detect" / "models" / "facade_openings.onnx"
CONFIGS = {
    "serial": {"workers": 1, "scheduler": None},
    "pool2": {"workers": 2, "scheduler": None},
    "default": {"workers": None, "scheduler": None},  # the CLI's default: one process per core
    "dask1": {"workers": 1, "scheduler": "local-dask"},
    "dask2": {"workers": 2, "scheduler": "local-dask"},
    # the same, with Dask's worker environment and profiler changed (see docs/speed.md)
    "dask2-tuned": {"workers": 2, "scheduler": "local-dask", "dask_config": {
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
        "distributed.worker.profile.enabled": False}},
}
STAGES = ("read", "select", "decode", "rectify", "detect", "regularise", "fuse", "report", "batch_overhead", "write")
#: the preparation's parts (``select`` above is their sum), from the summary's ``prepare_stages``
PREPARE_STAGES = ("facades", "placement", "select", "pose")
#: per-building stages with a CPU figure in the summary (``stage_cpu_seconds_total``);
#: ``lod3_cut``: the building's LOD3 walls cut on its worker (``job.with_lod3_cut``)
CPU_STAGES = ("decode", "rectify", "detect", "regularise", "score", "fuse", "report", "lod3_cut")


def decode_floor(table_path: Path) -> dict:
    """Wall and CPU seconds to decode every panorama of the table once, in full (the floor).

    Measured in the same process just before the run, so that it sees the same load.
    """
    from facadex.panorama.decode import decode_panorama
    from facadex.panorama.metadata import read_panorama_table

    paths = [r.image_path for r in read_panorama_table(table_path).records]
    t, c = time.perf_counter(), time.process_time()
    for p in paths:
        decode_panorama(p)
    return {"panoramas": len(paths), "wall_s": round(time.perf_counter() - t, 3),
            "cpu_s": round(time.process_time() - c, 3)}


def pick_detector(spec: str) -> str:
    """``auto``: the shipped model when present, else the classical fallback."""
    if spec != "auto":
        return spec
    return "default" if SHIPPED_MODEL.is_file() else "classical"


def _peak_rss_mb() -> dict:
    hwm = None
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                hwm = int(line.split()[1]) / 1024.0
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # KiB on Linux
    return {"self_mb": round(hwm or 0.0, 1), "children_mb": round(children, 1)}


class DescendantRSS:
    """Samples the resident memory of this process's descendants (pool and Dask workers).

    ``RUSAGE_CHILDREN`` only sees children that were waited for, and a forkserver pool's
    workers are the forkserver's children, so the workers are also sampled from /proc
    every ``interval`` seconds: the largest single descendant and the largest sum.
    """

    def __init__(self, interval: float = 0.5):
        import threading

        self.interval = interval
        self.max_one_mb = 0.0
        self.max_sum_mb = 0.0
        self.cpu_s: dict[int, float] = {}  # last seen user + system CPU seconds per descendant
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _descendants(root: int) -> list[int]:
        parent = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    with open(f"/proc/{d}/stat") as fh:
                        parent[int(d)] = int(fh.read().rsplit(")", 1)[1].split()[1])
                except (OSError, ValueError, IndexError):
                    pass
        out, todo = [], [root]
        while todo:
            p = todo.pop()
            kids = [c for c, pp in parent.items() if pp == p]
            out += kids
            todo += kids
        return out

    @staticmethod
    def _cpu(pid: int) -> float | None:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                f = fh.read().rsplit(")", 1)[1].split()
            return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, ValueError, IndexError):
            return None

    @property
    def workers_cpu_s(self) -> float:
        return sum(self.cpu_s.values())

    @staticmethod
    def _rss_mb(pid: int) -> float:
        try:
            with open(f"/proc/{pid}/status") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1]) / 1024.0
        except OSError:
            pass
        return 0.0

    def _run(self):
        me = os.getpid()
        while not self._stop.wait(self.interval):
            kids = self._descendants(me)
            rss = [self._rss_mb(p) for p in kids]
            for p in kids:
                c = self._cpu(p)
                if c is not None:
                    self.cpu_s[p] = c
            if rss:
                self.max_one_mb = max(self.max_one_mb, max(rss))
                self.max_sum_mb = max(self.max_sum_mb, sum(rss))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def run_one(tile: Path, config: str, detector: str, limit: int | None, work: Path, floor: bool = True,
            refine_pose: bool = True) -> dict:
    """One configuration in this process; the figures as a dict (``refine_pose=False``: the
    table's poses taken as exact, as ``--exact-poses`` asks)."""
    import logging

    from facadex.citymodel.reader import load_city_model
    from facadex.panorama.metadata import read_panorama_table
    from facadex.pipeline.job import ReconstructOptions
    from facadex.pipeline.run import reconstruct

    logging.getLogger("distributed").setLevel(logging.ERROR)
    city, table = tile / "tile.city.json", tile / "panoramas.csv"
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    model = load_city_model(city)
    read_panorama_table(table)
    t_read = time.perf_counter() - t0
    ids = None
    if limit:
        from facadex.citymodel.lod import building_ids

        ids = list(building_ids(model))[:limit]
    del model
    cfg = CONFIGS[config]
    if cfg.get("dask_config"):
        import dask

        dask.config.set(cfg["dask_config"])
    floor = decode_floor(table) if floor else {"panoramas": 0, "wall_s": 0.0, "cpu_s": 0.0}
    t0 = time.perf_counter()
    c0 = time.process_time()
    with DescendantRSS() as sampler:
        out = reconstruct(city, table, work / "tile_lod3.city.json", options=ReconstructOptions(detector=detector, refine_pose=refine_pose),
                          building_ids=ids, workers=cfg["workers"], scheduler=cfg["scheduler"], resume=False)
    wall = time.perf_counter() - t0
    cpu_self = time.process_time() - c0
    cpu = cpu_self + sampler.workers_cpu_s
    s = out.summary
    n = s["counts"]["buildings"]
    stages = dict(s["stage_seconds_total"])
    batch_wall = s["batch"]["wall_seconds"]
    from facadex.pipeline.schedulers import default_workers

    n_workers = cfg["workers"] or default_workers()
    in_stages = sum(stages.values()) / n_workers
    row = {
        "config": config, "backend": s["batch"]["backend"], "detector": detector, "refine_pose": refine_pose,
        "buildings": n,
        "buildings_done": s["counts"]["buildings_done"], "facades": s["counts"]["facades"],
        "openings": s["counts"]["openings"], "failed": s["batch"]["counts"]["failed"],
        "facades_failed": sum(f["status"] == "failed" for b in s["buildings"] for f in b["facades"]),
        "wall_s": round(wall, 2), "batch_wall_s": round(batch_wall, 2),
        "seconds_total": {"read": t_read, "select": s["seconds"]["prepare"],
                          **{k: stages.get(k, 0.0) for k in ("decode", "rectify", "detect", "regularise", "fuse", "report")},
                          "batch_overhead": max(0.0, batch_wall - in_stages) * n_workers,
                          "write": max(0.0, wall - s["seconds"]["prepare"] - batch_wall - t_read)},
        "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in os.getloadavg()],
        "rss": {**_peak_rss_mb(), "worker_max_mb": round(sampler.max_one_mb, 1),
                "workers_sum_mb": round(sampler.max_sum_mb, 1)},
    }
    prep = s["seconds"].get("prepare_stages", {})
    row["prepare_s"] = {k: prep.get(k, {"wall": 0.0, "cpu": 0.0}) for k in PREPARE_STAGES}
    cpu_stages = s.get("stage_cpu_seconds_total", {})
    row["cpu_seconds_total"] = {**{f"prepare:{k}": v["cpu"] for k, v in row["prepare_s"].items()},
                                **{k: cpu_stages.get(k, 0.0) for k in CPU_STAGES}}
    row["per_building_cpu_s"] = {k: round(v / max(n, 1), 4) for k, v in row["cpu_seconds_total"].items()}
    row["decode_floor"] = floor
    row["per_building_s"] = {k: round(v / max(n, 1), 4) for k, v in row["seconds_total"].items()}
    row["s_per_building"] = round(wall / max(n, 1), 4)
    row["cpu_s"] = round(cpu, 2)
    row["cpu_self_s"] = round(cpu_self, 2)
    row["cpu_workers_s"] = round(sampler.workers_cpu_s, 2)
    row["cpu_s_per_building"] = round(cpu / max(n, 1), 4)
    row["buildings_per_s"] = round(n / wall, 3) if wall > 0 else 0.0
    row["openings_sha256"] = hashlib.sha256(out.openings_csv.read_bytes()).hexdigest()
    import facadex

    row["facadex_src"] = str(Path(facadex.__file__).resolve().parent.parent)
    return row


def _child(args, config: str, detector: str, tile: Path | None = None, src: Path | None = None,
           label: str | None = None) -> dict:
    """Run one configuration in a fresh interpreter (own peak RSS, no caches shared), on
    ``tile`` (default ``args.tile``), importing facadex from ``src`` when given."""
    tile = tile or args.tile
    label = label or config
    with tempfile.TemporaryDirectory(prefix=f"facadex-bench-{config}-") as tmp:
        work = args.keep / label if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, str(Path(__file__).resolve()), "--tile", str(tile), "--one", config,
               "--detector", detector, "--work", str(work)] + (["--limit", str(args.limit)] if args.limit else []) \
            + ([] if getattr(args, "floor", True) else ["--no-floor"]) \
            + (["--exact-poses"] if getattr(args, "exact_poses", False) else [])
        env = dict(os.environ)
        if src is not None:
            env["PYTHONPATH"] = os.pathsep.join([str(Path(src).resolve())] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
        if proc.returncode != 0:
            raise SystemExit(f"{label} failed:\n{proc.stderr[-3000:]}")
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        row["label"] = label
        return row


def format_rows(rows: list[dict]) -> str:
    base = next((r for r in rows if r["config"] == "serial"), None)
    names = [r.get("label", r["config"]) for r in rows]
    wide = max([12] + [len(n) + 2 for n in names])
    lines = [f"{'s/building by stage':<22}" + "".join(f"{n:>{wide}}" for n in names)]
    for st in STAGES:
        lines.append(f"  {st:<20}" + "".join(f"{r['per_building_s'][st]:>{wide}.4f}" for r in rows))
        if st == "select" and "prepare_s" in rows[0]:
            for k in PREPARE_STAGES:
                lines.append(f"    {k:<18}" + "".join(f"{r['prepare_s'][k]['wall'] / max(r['buildings'], 1):>{wide}.4f}"
                                                 for r in rows))
    lines.append(f"{'CPU s/building by stage':<22}")
    for st in rows[0].get("cpu_seconds_total", {}):
        lines.append(f"  {st:<20}" + "".join(f"{r['per_building_cpu_s'].get(st, 0.0):>{wide}.4f}" for r in rows))
    lines.append(f"{'decode floor wall s':<22}" + "".join(f"{r['decode_floor']['wall_s']:>{wide}.2f}" for r in rows))
    lines.append(f"{'decode floor CPU s':<22}" + "".join(f"{r['decode_floor']['cpu_s']:>{wide}.2f}" for r in rows))
    ratio = lambda a, b: f"{a / b:.1f}" if b > 0 else "–"  # noqa: E731 - no floor measured (--no-floor)
    lines.append(f"{'run wall / floor wall':<22}" + "".join(f"{ratio(r['wall_s'], r['decode_floor']['wall_s']):>{wide}}" for r in rows))
    lines.append(f"{'run CPU / floor CPU':<22}" + "".join(f"{ratio(r['cpu_s'], r['decode_floor']['cpu_s']):>{wide}}" for r in rows))
    lines.append(f"{'wall s/building':<22}" + "".join(f"{r['s_per_building']:>{wide}.4f}" for r in rows))
    lines.append(f"{'CPU s/building':<22}" + "".join(f"{r['cpu_s_per_building']:>{wide}.4f}" for r in rows))
    lines.append(f"{'  of which workers':<22}" + "".join(f"{r['cpu_workers_s'] / max(r['buildings'], 1):>{wide}.4f}" for r in rows))
    lines.append(f"{'buildings/s':<22}" + "".join(f"{r['buildings_per_s']:>{wide}.2f}" for r in rows))
    if base:
        lines.append(f"{'speed-up vs serial':<22}" + "".join(f"{base['wall_s'] / r['wall_s']:>{wide}.2f}" for r in rows))
    lines.append(f"{'wall s (run)':<22}" + "".join(f"{r['wall_s']:>{wide}.1f}" for r in rows))
    lines.append(f"{'peak RSS self MB':<22}" + "".join(f"{r['rss']['self_mb']:>{wide}.0f}" for r in rows))
    lines.append(f"{'peak RSS child MB':<22}" + "".join(f"{r['rss']['children_mb']:>{wide}.0f}" for r in rows))
    lines.append(f"{'peak RSS worker MB':<22}" + "".join(f"{r['rss']['worker_max_mb']:>{wide}.0f}" for r in rows))
    lines.append(f"{'peak RSS workers Σ MB':<22}" + "".join(f"{r['rss']['workers_sum_mb']:>{wide}.0f}" for r in rows))
    lines.append(f"{'load 1-min before':<22}" + "".join(f"{r['load_before'][0]:>{wide}.2f}" for r in rows))
    lines.append(f"{'load 1-min after':<22}" + "".join(f"{r['load_after'][0]:>{wide}.2f}" for r in rows))
    lines.append(f"{'done/buildings':<22}" + "".join(f"{str(r['buildings_done']) + '/' + str(r['buildings']):>{wide}}" for r in rows))
    lines.append(f"{'openings':<22}" + "".join(f"{r['openings']:>{wide}}" for r in rows))
    lines.append(f"{'façades failed':<22}" + "".join(f"{r['facades_failed']:>{wide}}" for r in rows))
    lines.append(f"{'decode floor s/bldg':<22}" + "".join(f"{r['decode_floor']['wall_s'] / max(r['buildings'], 1):>{wide}.4f}" for r in rows))
    lines.append(f"{'openings sha256':<22}" + "".join(f"{r.get('openings_sha256', '?')[:10]:>{wide}}" for r in rows))
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tile", type=Path, action="append", default=None,
                        help="tile folder (made if missing; default /tmp/facadex-tile); repeat to run several side by side")
    parser.add_argument("--streets", type=int, default=26, help="(for a new tile; an existing one is used as made)")
    parser.add_argument("--remake", action="store_true", help="make the tile with --streets/--buildings/--width")
    parser.add_argument("--buildings", type=int, default=8, help="buildings per street")
    parser.add_argument("--width", type=int, default=2048)
    parser.add_argument("--configs", default="serial,pool2,dask2,dask2-tuned", help=f"comma list of {', '.join(CONFIGS)}")
    parser.add_argument("--detector", default="auto", help="auto (shipped model, else classical), or a detector spec")
    parser.add_argument("--limit", type=int, default=None, help="only the first N buildings (quick runs)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument("--keep", type=Path, default=None, help="keep each run's outputs in KEEP/<label>")
    parser.add_argument("--no-floor", dest="floor", action="store_false",
                        help="skip the decode floor (decoding every panorama once before each run)")
    parser.add_argument("--exact-poses", action="store_true",
                        help="take the table's poses as exact (no pose refinement; the synthetic tile's are)")
    parser.add_argument("--compare", type=Path, default=None, metavar="BASE_SRC",
                        help="also run each case with PYTHONPATH=BASE_SRC (another checkout's src), just before this tree")
    parser.add_argument("--one", choices=sorted(CONFIGS), help=argparse.SUPPRESS)
    parser.add_argument("--work", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    tiles = args.tile or [Path("/tmp/facadex-tile")]
    detector = pick_detector(args.detector)
    if args.one:
        print(json.dumps(run_one(tiles[0], args.one, detector, args.limit, args.work, args.floor,
                                 refine_pose=not args.exact_poses)))
        return 0

    sys.path.insert(0, str(HERE))
    from make_tile import make_tile

    configs = [c.strip() for c in args.configs.split(",") if c.strip()]
    for config in configs:
        if config not in CONFIGS:
            raise SystemExit(f"unknown config {config!r}; valid: {', '.join(CONFIGS)}")
    rows, made = [], []
    for folder in tiles:
        manifest = folder / "tile.json"
        if manifest.is_file() and not args.remake:  # a tile made earlier, with whatever parameters
            p = json.loads(manifest.read_text())["params"]
            streets, buildings, width = p["streets"], p["buildings"], p["width"]
            extra = {"seed": p["seed"], "spacing": p["spacing_m"], "columns": p["columns"]}
        else:
            streets, buildings, width, extra = args.streets, args.buildings, args.width, {}
        tile = make_tile(folder, streets=streets, buildings=buildings, width=width,
                         log=lambda m: print(m, file=sys.stderr, flush=True), **extra)
        made.append({"folder": str(folder), "width": width, "buildings": tile.n_buildings, "panoramas": tile.n_panoramas})
        print(f"tile: {tile.n_buildings} buildings, {tile.n_panoramas} panoramas of {width} px ({tile.folder}); "
              f"detector: {detector}"
              + ("" if detector == "default" else f" (shipped model {'absent' if not SHIPPED_MODEL.is_file() else 'present'})"))
        print(f"machine: {os.cpu_count()} cores, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        for config in configs:
            runs = ([("base", args.compare)] if args.compare else []) + [("this", None)]
            for who, src in runs:
                label = config if len(tiles) == 1 and not args.compare else \
                    "/".join(x for x in (str(width) if len(tiles) > 1 else "", config, who if args.compare else "") if x)
                rows.append(_child(args, config, detector, tile=folder, src=src, label=label))
                r = rows[-1]
                r["tile_width"] = width
                print(f"  {label}: {r['wall_s']:.1f} s, {r['backend']}, facadex from {r.get('facadex_src', '?')}, "
                      f"load {r['load_before'][0]:.2f} → {r['load_after'][0]:.2f}", flush=True)
    print(format_rows(rows))
    if args.json:
        args.json.write_text(json.dumps({"tiles": made, "tile": {k: made[0][k] for k in ("buildings", "panoramas")},
                                         "detector": detector, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
