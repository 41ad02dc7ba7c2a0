"""Ray casting and view selection on a synthetic 3DBAG-tile-sized scene.

Scene: 600 buildings on a 1 km × 1 km grid of blocks (each building three boxes of
6–25 m height: 21,600 triangles, 7,200 façades), 2,000 panoramas every ~12 m along the
streets between the rows of buildings. Prints

* ray-caster build time and the cost of 10^6 rays (first_hit and occluded, 60 m rays);
* ``select_views`` with the defaults (60 m, 75°, 30 % visible, 2 views): wall time,
  pairs within reach, rays cast, rounds, façades chosen / rejected by reason.

Usage: ``.venv/bin/python benchmarks/bench_views.py [--rays 1000000] [--seed 0]``
"""

from __future__ import annotations

import argparse
import collections
import os
import time
from pathlib import Path

import numpy as np

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.geometry.raycast import RayCaster, box_triangles
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.views import select_views

UP = np.array([0.0, 0.0, 1.0])


def box_facades(box, bid: str) -> list[Facade]:
    """The four walls of an axis-aligned box as façades (outward normals)."""
    x0, y0, z0, x1, y1, z1 = box
    ring = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
    out = []
    for i in range(4):
        a, b = ring[i], ring[i + 1]
        L = float(np.linalg.norm(b - a))
        u = np.r_[(b - a) / L, 0.0]
        seg = FacadeSegment(np.r_[a, z0], u, UP.copy(), np.cross(u, UP), 0.0, L)
        poly = np.array([[0, 0], [L, 0], [L, z1 - z0], [0, z1 - z0]], float)
        out.append(Facade(f"{bid}/{i}", bid, (bid,), "2.2", (seg,), poly))
    return out


def scene(seed: int = 0):
    rng = np.random.default_rng(seed)
    boxes, owner = [], []
    for i in range(25):
        for j in range(24):
            x0, y0 = i * 40.0, j * 40.0
            for k in range(3):
                w, d, h = rng.uniform(6, 10), rng.uniform(8, 12), rng.uniform(6, 25)
                boxes.append([x0 + k * 10, y0, 0.0, x0 + k * 10 + w, y0 + d, h])
                owner.append(len(owner) // 3)
    tri, box_idx = box_triangles(boxes)
    building_ids = [f"B{b}" for b in range(600)]
    facades = [f for n, b in enumerate(boxes) for f in box_facades(b, f"B{n // 3}")]
    # make façade ids unique per box while keeping the building id
    facades = [Facade(f"{f.building_id}/{n}", f.building_id, f.object_ids, f.lod, f.segments, f.polygon_uv)
               for n, f in enumerate(facades)]
    pans = []
    for j in range(24):  # streets at y = 40 j + 26, one panorama every 12 m
        y = 40.0 * j + 26.0
        for x in np.arange(0.0, 996.0, 12.0):
            if len(pans) >= 2000:
                break
            rec = PanoramaRecord(f"P{len(pans)}", Path("x.jpg"), 0.0, 0.0, 0.0)
            pans.append(PlacedPanorama(rec, np.array([x + rng.uniform(-1, 1), y + rng.uniform(-1, 1), 2.5]), 0.0, "camera_z_m"))
    return tri, box_idx // 3, building_ids, facades, pans


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t = time.perf_counter()
    tri, ids, building_ids, facades, pans = scene(args.seed)
    print(f"scene: {len(building_ids)} buildings, {len(tri)} triangles, {len(facades)} façades, {len(pans)} panoramas "
          f"({time.perf_counter() - t:.2f} s)")
    t = time.perf_counter()
    rc = RayCaster(tri, ids)
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall times inflate on a busy machine)")
    print(f"RayCaster build: {1e3 * (time.perf_counter() - t):.0f} ms (cell {rc.cell_size_m:.1f} m, grid {rc._n[0]}×{rc._n[1]})")
    rng = np.random.default_rng(args.seed)
    n = args.rays
    o = np.column_stack([rng.uniform(0, 1000, n), rng.uniform(0, 960, n), np.full(n, 2.5)])
    d = rng.normal(size=(n, 3))
    d[:, 2] = np.abs(d[:, 2]) * 0.3
    t, c = time.perf_counter(), time.process_time()
    dist, _, _ = rc.first_hit(o, d, 60.0)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    print(f"first_hit: {n} rays of 60 m in {dt:.2f} s wall, {dc:.2f} s CPU ({n / dt / 1e3:.0f} k rays/s wall, "
          f"{np.isfinite(dist).mean():.0%} hit)")
    tg = o + d / np.linalg.norm(d, axis=1)[:, None] * 40.0
    t, c = time.perf_counter(), time.process_time()
    occ = rc.occluded(o, tg)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    print(f"occluded: {n} segments of 40 m in {dt:.2f} s wall, {dc:.2f} s CPU ({n / dt / 1e3:.0f} k rays/s wall, "
          f"{occ.mean():.0%} occluded)")
    t, c = time.perf_counter(), time.process_time()
    sel = select_views(facades, pans, rc, building_ids=building_ids)
    dt, dc = time.perf_counter() - t, time.process_time() - c
    reasons = collections.Counter(r.split(" (")[0] for r in sel.rejections.values())
    print(f"select_views: {len(facades)} façades × {len(pans)} panoramas in {dt:.2f} s wall, {dc:.2f} s CPU; "
          f"{sel.stats['pairs']} pairs within reach, {sel.stats['rays']} rays, {sel.stats['rounds']} rounds")
    print(f"  chosen for {len(sel.chosen)} façades ({sum(len(v) for v in sel.chosen.values())} views); rejected: {dict(reasons)}")


if __name__ == "__main__":
    main()
