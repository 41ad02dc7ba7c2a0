"""Time the shipped detector on a 512×512 façade on this machine's CPU.

    python benchmarks/bench_detector.py [--threads 2] [--repeat 20] [--model PATH]

Prints the median and the 90th percentile of (a) onnxruntime inference alone (one
1×3×512×512 forward pass) and (b) the whole ``detect`` call (normalisation, inference,
softmax, post-processing to openings), plus the classical backend for comparison. The
image is a drawn toy façade (facadex.detect.toy) at 0.05 m/px, the model's own resolution,
so no resampling is timed.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def timeit(fn, repeat):
    fn()  # warm-up
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ts = np.array(ts) * 1000
    return float(np.median(ts)), float(np.percentile(ts, 90))


def main(argv=None):
    from facadex.detect import ClassicalDetector, OnnxDetector
    from facadex.detect.onnx_backend import DEFAULT_MODEL
    from facadex.detect.toy import grid_facade

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=20)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    a = p.parse_args(argv)

    f = grid_facade(rows=6, cols=10, m_per_px=0.05)
    img = np.ascontiguousarray(f.image[:512, :512])
    valid = np.ones(img.shape[:2], bool)
    assert img.shape[:2] == (512, 512), img.shape
    det = OnnxDetector(a.model, threads=a.threads)
    x = np.zeros((1, 3, 512, 512), np.float32)
    x[0] = ((img / 255.0 - [0.485, 0.456, 0.406]) / [0.229, 0.224, 0.225]).transpose(2, 0, 1)
    inf = timeit(lambda: det.session.run(None, {det.input_name: x}), a.repeat)
    full = timeit(lambda: det.detect(img, valid, 0.05), a.repeat)
    cls = timeit(lambda: ClassicalDetector().detect(img, valid, 0.05), max(3, a.repeat // 4))
    n = len(det.detect(img, valid, 0.05))
    print(f"machine: {os.cpu_count()} CPUs visible, onnxruntime intra-op threads = {a.threads}")
    print(f"model: {a.model} ({os.path.getsize(a.model) / 1e6:.2f} MB)")
    print(f"onnxruntime inference 1x3x512x512 : median {inf[0]:6.1f} ms   p90 {inf[1]:6.1f} ms")
    print(f"detect() incl. post-processing    : median {full[0]:6.1f} ms   p90 {full[1]:6.1f} ms   ({n} openings)")
    print(f"classical detect() for comparison : median {cls[0]:6.1f} ms   p90 {cls[1]:6.1f} ms")
    print(f"budget 150 ms for inference: {'met' if inf[0] <= 150 else 'NOT met'}")


if __name__ == "__main__":
    main()
