"""Perspective photos against panoramas of the same street (issue 13, part 4): F1@0.5 of each.

For each seeded street, one rendering per camera position gives its panorama and its
photos (facadex.apps.photo_inputs.write_street_views); both go through
``reconstruct`` with each detector and are scored against the truth LOD3. Prints one line
per (street, detector, camera), with wall and CPU seconds (the machine may be loaded).

    .venv/bin/python benchmarks/photos_vs_panoramas.py --out /tmp/facadex-photos --street 11:4 --street 23:4
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from facadex.apps.photo_inputs import write_street_views
from facadex.evaluate.metrics import evaluate_files
from facadex.geometry.perspective import RadialIntrinsics
from facadex.pipeline.job import ReconstructOptions
from facadex.pipeline.run import reconstruct
from facadex.synthetic.street import make_street


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--street", action="append", default=None, help="SEED:BUILDINGS (repeatable; default 11:4)")
    ap.add_argument("--detector", action="append", default=None, help="default, oracle, ... (repeatable)")
    ap.add_argument("--width", type=int, default=2048, help="panorama width")
    ap.add_argument("--photo", default="0.5,704,528,-0.05,0.005", help="focal,width,height,k1,k2")
    a = ap.parse_args()
    f, w, h, k1, k2 = (float(x) for x in a.photo.split(","))
    photo = RadialIntrinsics(f, int(w), int(h), k1, k2)
    for spec in a.street or ["11:4"]:
        seed, n = (int(x) for x in spec.split(":"))
        folder = a.out / f"street_{seed}_{n}"
        views = write_street_views(make_street(seed, n, kind="mixed"), folder, width=a.width, intrinsics=photo, seed=seed)
        print(f"street {seed}:{n}: {views.n_panoramas} panoramas, {views.n_photos} photos", flush=True)
        for det in a.detector or ["oracle", "default"]:
            f1 = {}
            for name, table in (("panoramas", views.panoramas), ("photos", views.photos)):
                t, c = time.perf_counter(), time.process_time()
                run = reconstruct(views.city_model, table, folder / f"{name}_{det}.city.json",
                                  options=ReconstructOptions(detector=det), resume=False)
                s = evaluate_files(views.truth, run.city_model).overall.as_dict()
                f1[name] = s["f1"]
                print(f"  {det:8s} {name:9s} F1 {s['f1']:.3f}  P {s['precision']:.3f}  R {s['recall']:.3f}  "
                      f"corner median {s['corner_error_median_m']:.3f} m  "
                      f"({time.perf_counter() - t:.1f} s wall, {time.process_time() - c:.1f} s CPU)", flush=True)
            print(f"  {det:8s} photos − panoramas: {f1['photos'] - f1['panoramas']:+.3f}", flush=True)


if __name__ == "__main__":
    main()
