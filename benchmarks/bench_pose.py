"""Time one pose refinement per panorama at 2048, 4096 and 8000 px (decode included).

Usage: ``python benchmarks/bench_pose.py [--runs N] [--widths 2048,4096,8000]``. Renders the
synthetic street of seed 3 ("modern", 8 buildings) from its middle camera at each width,
writes it as a JPEG (quality 90), perturbs the pose by the fixed draw of seed 3 (±1 m,
±0.5 m, ±1°) — and, on a second line, leaves it exact (what a good pose costs: it is
confirmed after the first coarse fit) — and prints, per width, the wall and CPU seconds (median and max of N runs
after one warm-up) of what the batch does per panorama: decode at the pose fit's width
(``facadex.pipeline.job.POSE_DECODE_WIDTH``, JPEG DCT scaling) and
:func:`facadex.reconstruct.pose.refine_pose` at ``POSE_WORK_WIDTH``, beside the position
error before and after and the fit's verdict. The fit works at a fixed resolution, so the
figures should not grow with the input's width. A third line per width times the levelling
measurement a fit asks for where its panorama serves a far façade and the given pose is not
confirmed early (decode at ``facadex.reconstruct.level.LEVEL_WIDTH`` and
:func:`facadex.reconstruct.level.measure_tilt`), with the edge search at
``LEVEL_SEARCH_SCALE`` and, for comparison, at OpenCV's own 0.8. The test suite asserts the
values, never the time; the budget the figures are read against is 1 s per panorama.

``--tile DIR`` (a tile of ``benchmarks/make_tile.py``: ``tile.city.json``, ``panoramas.csv``)
instead times the batch's own pose preparation (``facadex.pipeline.job.prepare_job``,
default options, one process) and prints, per panorama, the CPU seconds of
:func:`~facadex.reconstruct.pose.refine_pose` (the levelling measurement it asks for
included), the fits it ran, the verdict and what the rescue of a refused fit did, then the
mean and the sum.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from facadex.panorama.decode import decode_panorama
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.pipeline import job
from facadex.reconstruct import level
from facadex.reconstruct.pose import CONFIRMED, refine_pose
from facadex.synthetic.render import render_panorama
from facadex.synthetic.street import make_street


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--widths", default="2048,4096,8000")
    parser.add_argument("--tile", help="time the pose preparation of every panorama of this tile instead")
    args = parser.parse_args(argv[1:])
    if args.tile:
        return time_tile(Path(args.tile))
    scene = make_street(3, 8, "modern")
    cam = scene.cameras[len(scene.cameras) // 2]
    d = np.random.default_rng(3).uniform(-1.0, 1.0, 4) * np.array([1.0, 1.0, 0.5, 1.0])
    heading = float(cam.heading_deg) + d[3]
    decode_width = getattr(job, "POSE_DECODE_WIDTH", job.POSE_WORK_WIDTH)
    with tempfile.TemporaryDirectory(prefix="facadex-bench-pose-") as tmp:
        for width in (int(w) for w in args.widths.split(",")):
            rgb = render_panorama(scene, cam.position, cam.heading_deg, 0.0, 0.0, width, seed=3, threads=1).rgb
            path = Path(tmp) / f"pano{width}.jpg"
            Image.fromarray(rgb).save(path, quality=90)
            for label, offset, head in (("1 m / 1° draw", d[:3], heading), ("exact pose", np.zeros(3), cam.heading_deg)):
                record = PanoramaRecord("pano", path, 52.37, 4.90, head)
                placed = PlacedPanorama(record, cam.position + offset, head, "camera_z_m")

                def once(path=path, placed=placed):
                    img = decode_panorama(path, min_width=decode_width)
                    return img, refine_pose(img, placed, scene.facades, work_width=job.POSE_WORK_WIDTH)

                img, res = once()  # warm-up (imports, caches)
                wall, cpu = [], []
                for _ in range(args.runs):
                    t, tc = time.perf_counter(), time.process_time()
                    img, res = once()
                    wall.append(time.perf_counter() - t)
                    cpu.append(time.process_time() - tc)
                before = float(np.hypot(offset[0], offset[1]))
                after = float(np.hypot(*(res.position - cam.position)[:2]))
                verdict = (("confirmed" if res.reason == CONFIRMED else "accepted") if res.accepted
                           else "refused: " + res.reason)
                print(f"{width} px (decoded {img.shape[1]}, fit at {res.work_width}), {label}: {res.n_edges} edge "
                      f"samples, {verdict} after {res.starts} start(s), horizontal error {before:.3f} m -> "
                      f"{after:.3f} m; wall {statistics.median(wall):.3f} s median, {max(wall):.3f} s max; "
                      f"CPU {statistics.median(cpu):.3f} s median, {max(cpu):.3f} s max ({args.runs} runs)")
            parts = []
            for scale in (level.LEVEL_SEARCH_SCALE, 0.8):
                cpu, tilt = [], None
                for _ in range(args.runs):
                    tc = time.process_time()
                    tilt = level.measure_tilt(decode_panorama(path, min_width=level.LEVEL_WIDTH), search_scale=scale)
                    cpu.append(time.process_time() - tc)
                parts.append(f"search at {scale}: CPU {statistics.median(cpu):.3f} s median"
                             + (f" ({tilt.n_edges} edges, tilt {tilt.tilt_deg:.3f}°)" if tilt else " (too few edges)"))
            print(f"{width} px, levelling measured at {level.LEVEL_WIDTH} px (decode included): " + "; ".join(parts))
    return 0


def time_tile(tile: Path) -> int:
    """Per-panorama CPU of the pose preparation of a tile (module docstring)."""
    from facadex.citymodel.reader import load_city_model
    from facadex.panorama.metadata import read_panorama_table
    from facadex.reconstruct import pose

    rows, fits = [], [0]
    refine, fit = pose.refine_pose, pose.fit_pose

    def counted_fit(*a, **k):
        fits[0] += 1
        return fit(*a, **k)

    def timed(image, placed, facades, **options):
        fits[0] = 0
        t, tc = time.perf_counter(), time.process_time()
        res = refine(image, placed, facades, **options)
        rows.append((placed.image_id, time.process_time() - tc, time.perf_counter() - t, fits[0], res))
        return res

    pose.refine_pose, pose.fit_pose = timed, counted_fit
    try:
        job.prepare_job(load_city_model(tile / "tile.city.json"), read_panorama_table(tile / "panoramas.csv"),
                        job.ReconstructOptions(), workers=1)
    finally:
        pose.refine_pose, pose.fit_pose = refine, fit
    for image_id, cpu, wall, n_fits, res in rows:
        verdict = (("confirmed" if res.reason == CONFIRMED else "accepted") if res.accepted
                   else "refused: " + res.reason)
        print(f"{image_id}: CPU {cpu:.3f} s, wall {wall:.3f} s, {n_fits} fit(s), {res.starts} start(s), {verdict}"
              + (f"; rescue: {res.rescue}" if res.rescue else ""))
    cpu = [r[1] for r in rows]
    print(f"{len(rows)} panoramas: pose CPU {statistics.mean(cpu):.3f} s mean, {max(cpu):.3f} s max, "
          f"{sum(cpu):.2f} s in all (load {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
