"""Rectifying one façade at 20 px/m after decoding (goal ≤ 30 ms), with and without occlusion.

Synthetic case: a 15 m × 12 m façade 15 m in front of the camera of an 8000 × 4000
panorama (a random RGB image: the cost does not depend on the content), at 20 px/m
(300 × 240 px). Timed (median of ``--repeat`` runs):

* ``facade_sampling`` — the exact mapping (u, v) → 3D → panorama pixel, masks, m/px;
* ``rectify_facade`` without a ray caster (mapping + one cv2.remap + usable mask);
* ``rectify_facade`` with occlusion rays (every 0.25 m) against the 600-building scene of
  ``bench_views.py`` (21,600 triangles), the façade's own building flagged;
* ``rectify_labels`` (nearest-neighbour label sampling);
* the same 15 × 12 m façade seen across the panorama's 360° seam (heading 180°).

Printed: best and median wall time and the median CPU time of this process (close to an idle
machine's wall time, the work being single-threaded).

With the shared data present, also the Kattenburg tower façade (10.9 m × 30.4 m) from the
real decoded Amsterdam panorama 000149, with the building's own mesh as occluder.

Usage: ``.venv/bin/python benchmarks/bench_rectify.py [--repeat 15]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.geometry.raycast import RayCaster
from facadex.geometry.spherical import SphericalCamera
from facadex.panorama.rectify import facade_sampling, rectify_facade, rectify_labels

sys.path.insert(0, str(Path(__file__).resolve().parent))


class timed:
    """Best and median wall time and median CPU time (ms) of ``repeat`` runs.

    On a busy machine the wall times inflate; the CPU time of this process is close to
    what an idle machine's wall time would be (the work is single-threaded).
    """

    def __init__(self, fn, repeat: int):
        fn()  # warm-up
        wall, cpu = [], []
        for _ in range(repeat):
            t, c = time.perf_counter(), time.process_time()
            fn()
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        self.best = 1e3 * min(wall)
        self.median = 1e3 * statistics.median(wall)
        self.cpu = 1e3 * statistics.median(cpu)

    def __format__(self, spec) -> str:
        return f"wall best {self.best:6.1f} ms, median {self.median:6.1f} ms; CPU median {self.cpu:6.1f} ms"


def flat_facade(y=15.0, width=15.0, height=12.0) -> Facade:
    u = np.array([1.0, 0.0, 0.0])
    n = np.array([0.0, -1.0, 0.0])
    seg = FacadeSegment(np.array([-width / 2, y, -2.5]), u, np.array([0.0, 0.0, 1.0]), n, 0.0, width)
    return Facade("bench/0", "bench", ("bench",), "2.2", (seg,), np.array([[0, 0], [width, 0], [width, height], [0, height]], float))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (4000, 8000, 3), dtype=np.uint8)
    usable = np.ones((4000, 8000), bool)
    usable[3000:] = False
    labels = rng.integers(0, 5, (4000, 8000), dtype=np.int32)
    f = flat_facade()
    cam = SphericalCamera.from_pose([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 8000)
    seam = SphericalCamera.from_pose([0.0, 0.0, 0.0], 180.0, 0.0, 0.0, 8000)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.repeat} runs each")
    r = rectify_facade(f, image, cam)
    print(f"façade 15 m × 12 m at 20 px/m → {r.image.shape[1]} × {r.image.shape[0]} px, 8000-px panorama")
    print(f"  facade_sampling (mapping only):        {timed(lambda: facade_sampling(f, cam), args.repeat):}")
    print(f"  rectify_facade, no occlusion:          {timed(lambda: rectify_facade(f, image, cam, usable=usable), args.repeat):}")
    print(f"  rectify_facade across the 360° seam:   {timed(lambda: rectify_facade(f, image, seam, usable=usable), args.repeat):}")
    s = facade_sampling(f, cam)
    print(f"  rectify_facade, mapping reused:        "
          f"{timed(lambda: rectify_facade(f, image, cam, usable=usable, sampling=s), args.repeat):}")
    print(f"  rectify_labels (nearest):              {timed(lambda: rectify_labels(f, labels, cam, sampling=s), args.repeat):}")
    from bench_views import scene

    tri, ids, _, _, _ = scene(0)
    rc = RayCaster(tri + np.array([-500.0, -480.0, 0.0]), ids)  # the façade amid the synthetic city
    n_rays = int(np.ceil(r.shape[0] / 5)) * int(np.ceil(r.shape[1] / 5))
    print(f"  rectify_facade + occlusion (~{n_rays} rays vs {len(tri)} triangles): "
          f"{timed(lambda: rectify_facade(f, image, cam, usable=usable, raycaster=rc, facade_building_id=0), args.repeat):}")

    data = Path(os.environ.get("FACADEX_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    if (data / "amsterdam").is_dir():
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from tests.panorama.test_amsterdam_camera import load_scene, tower_facade

        from facadex.citymodel.mesh import building_triangles

        sc = load_scene(data)
        t = tower_facade(sc)
        mesh = building_triangles(sc.model)
        rc2 = RayCaster.from_building_mesh(mesh)
        camr = sc.camera
        rr = rectify_facade(t, sc.image, camr)
        print(f"Amsterdam 000149 tower façade {t.u_range[1]:.1f} m × {t.v_range[1]:.1f} m → {rr.image.shape[1]} × {rr.image.shape[0]} px")
        print(f"  rectify_facade, usable mask:           "
              f"{timed(lambda: rectify_facade(t, sc.image, camr, usable=sc.usable), args.repeat):}")
        print(f"  + occlusion vs its {len(mesh.triangles)} triangles:    "
              f"{timed(lambda: rectify_facade(t, sc.image, camr, usable=sc.usable, raycaster=rc2, facade_building_id=0), args.repeat):}")
    else:
        print(f"(no shared data at {data}: Amsterdam case skipped)")


if __name__ == "__main__":
    main()
