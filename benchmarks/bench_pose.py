"""Time one pose refinement of a 2048-px panorama (the case tests/reconstruct/test_pose.py checks).

Usage: ``python benchmarks/bench_pose.py [--runs N]``. Renders the synthetic street of seed
3 ("modern", 8 buildings) at 2048 px from its middle camera, perturbs the pose by the
fixed draw of seed 3 (±1 m, ±0.5 m, ±1°) and prints the wall and CPU seconds of
:func:`facadex.reconstruct.pose.refine_pose` (median and max of N runs after one warm-up)
beside the position error before and after. The test suite asserts the values, never the
time; the budget the figures are read against is 1 s per panorama.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.pose import refine_pose
from facadex.synthetic.render import render_panorama
from facadex.synthetic.street import make_street

WIDTH = 2048


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args(argv[1:])
    scene = make_street(3, 8, "modern")
    cam = scene.cameras[len(scene.cameras) // 2]
    image = render_panorama(scene, cam.position, cam.heading_deg, 0.0, 0.0, WIDTH, seed=3, threads=1).rgb
    d = np.random.default_rng(3).uniform(-1.0, 1.0, 4) * np.array([1.0, 1.0, 0.5, 1.0])
    heading = float(cam.heading_deg) + d[3]
    record = PanoramaRecord("pano", Path("pano.jpg"), 52.37, 4.90, heading)
    placed = PlacedPanorama(record, cam.position + d[:3], heading, "camera_z_m")
    res = refine_pose(image, placed, scene.facades)  # warm-up (imports, caches)
    wall, cpu = [], []
    for _ in range(args.runs):
        t, tc = time.perf_counter(), time.process_time()
        res = refine_pose(image, placed, scene.facades)
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - tc)
    before = float(np.hypot(d[0], d[1]))
    after = float(np.hypot(*(res.position - cam.position)[:2]))
    print(f"refine_pose, {WIDTH}-px panorama, {res.n_edges} edge samples, {res.reason}: "
          f"horizontal error {before:.3f} m -> {after:.3f} m")
    print(f"wall {statistics.median(wall):.3f} s median, {max(wall):.3f} s max; "
          f"CPU {statistics.median(cpu):.3f} s median, {max(cpu):.3f} s max ({args.runs} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
