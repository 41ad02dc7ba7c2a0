"""Time the panorama renderer on a 20-building street (issue 3: ≤ 10 s for 4096×2048).

    .venv/bin/python benchmarks/bench_render.py [--width 4096] [--buildings 20] [--repeat 3]

Prints, per run, wall-clock and CPU seconds of one panorama (the first run includes the
one-off scene compilation: pixel boxes need none, but the opening lookup grids are built
once per scene), and the median over the repeats. CPU seconds are the honest figure on a
shared machine; wall seconds are what a user waits on an idle one.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=4096)
    ap.add_argument("--buildings", type=int, default=20)
    ap.add_argument("--kind", default="mixed", choices=["canal", "modern", "mixed"])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()

    from facadex.synthetic.render import render_panorama
    from facadex.synthetic.street import make_street

    t0 = time.perf_counter()
    scene = make_street(args.seed, args.buildings, args.kind)
    t_scene = time.perf_counter() - t0
    spot = scene.cameras[len(scene.cameras) // 2]
    print(f"street: {args.kind}, {args.buildings} buildings, {len(scene.facades)} façades, "
          f"{len(scene.openings)} openings, {len(scene.occluders)} occluder primitives; built in {t_scene:.2f} s")
    walls, cpus = [], []
    for i in range(args.repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        r = render_panorama(scene, spot.position, spot.heading_deg, 0.0, 0.0, args.width, seed=i,
                            car_mask=True, jpeg_quality=90, noise=2.0)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        walls.append(wall)
        cpus.append(cpu)
        n_inst = len(np.unique(r.instance_ids)) - 1
        print(f"run {i}: {args.width}x{args.width // 2}  wall {wall:6.2f} s  cpu {cpu:6.2f} s  "
              f"({n_inst} openings visible){'  [includes scene compilation]' if i == 0 else ''}")
    print(f"median: wall {statistics.median(walls):.2f} s, cpu {statistics.median(cpus):.2f} s")


if __name__ == "__main__":
    main()
