"""Decode one 8000×4000 Amsterdam JPEG at full, 1/2, 1/4 and 1/8 scale (median of 5 runs).

Usage: ``python benchmarks/bench_decode.py [IMAGE]`` (default: panorama 000149 in
../shared/data/amsterdam or $FACADEX_DATA/amsterdam). Prints wall and CPU milliseconds per
decode through JPEG DCT scaling (Pillow's draft mode), against a full decode reduced with
``cv2.resize`` (INTER_AREA) to the same size, and for the usable-pixel mask of each decode
(in full, and as the pipeline finds it: on a copy at most 2048 px wide).
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

import cv2

from facadex.panorama.decode import decode_panorama, read_panorama_size
from facadex.panorama.validity import usable_mask
from facadex.pipeline.job import USABLE_MASK_WIDTH


def default_image() -> Path:
    root = Path(os.environ.get("FACADEX_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    return root / "amsterdam" / "TMX7316010203-000724_pano_0000_000149.jpg"


def main(argv: list[str]) -> int:
    path = Path(argv[1]) if len(argv) > 1 else default_image()
    if not path.exists():
        print(f"image not found: {path}", file=sys.stderr)
        return 1
    width, height = read_panorama_size(path)
    t = []
    for _ in range(20):
        t0 = time.perf_counter()
        read_panorama_size(path)
        t.append(time.perf_counter() - t0)
    print(f"{path.name}: {width}×{height}, {path.stat().st_size / 1e6:.1f} MB")
    print(f"header only            {1000 * statistics.median(t):8.2f} ms")
    for factor in (1, 2, 4, 8):
        min_width = width // factor
        runs = []
        cpu = []
        for _ in range(5):
            t0, c0 = time.perf_counter(), time.process_time()
            img = decode_panorama(path, min_width=min_width)
            runs.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        print(f"1/{factor} → {img.shape[1]:>4}×{img.shape[0]:<4}   {1000 * statistics.median(runs):8.1f} ms wall "
              f"{1000 * statistics.median(cpu):8.1f} ms CPU (DCT scaling, median of 5)")
        if factor > 1:
            full_cpu = []
            for _ in range(3):
                c0 = time.process_time()
                cv2.resize(decode_panorama(path), (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)
                full_cpu.append(time.process_time() - c0)
            print(f"    full decode + resize   {1000 * statistics.median(full_cpu):8.1f} ms CPU (median of 3)")
        mask_runs = []
        for _ in range(3):
            t0 = time.perf_counter()
            usable_mask(img)
            mask_runs.append(time.perf_counter() - t0)
        print(f"    usable_mask            {1000 * statistics.median(mask_runs):8.1f} ms (median of 3)")
        if img.shape[1] > USABLE_MASK_WIDTH:  # what the pipeline does: the mask of a ≤ 2048-px copy
            mask_cpu = []
            for _ in range(3):
                c0 = time.process_time()
                usable_mask(img, max_width=USABLE_MASK_WIDTH)
                mask_cpu.append(time.process_time() - c0)
            print(f"    usable_mask(max_width={USABLE_MASK_WIDTH}) {1000 * statistics.median(mask_cpu):6.1f} ms CPU "
                  f"(median of 3; reduction included)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
