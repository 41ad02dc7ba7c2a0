"""Time the shipped detector on a 512×512 façade on this machine's CPU.

    python benchmarks/bench_detector.py [--threads 2] [--repeat 20] [--model PATH]

Prints the median and the 90th percentile of (a) onnxruntime inference alone (one
1×3×512×512 forward pass), (b) the whole ``detect`` call (normalisation, inference,
softmax, post-processing to openings) and (c) the post-processing alone
(``probabilities_to_detections`` on the model's probabilities of that façade), plus the
classical backend for comparison. The image is a drawn toy façade (facadex.detect.toy) at
0.05 m/px, the model's own resolution, so no resampling is timed.

Inference, ``detect`` and the post-processing are timed in alternation (one call of each per
round), so all three see the same load: on a shared machine their CPU ratios are steadier
than any one time, and the script prints ``detect`` scaled to an inference time you measured
on a quiet machine (``--quiet-inference-ms``).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def timeit(fn, repeat):
    """(median wall ms, p90 wall ms, median CPU ms of this process) over ``repeat`` calls."""
    fn()  # warm-up
    ts, cs = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    ts = np.array(ts) * 1000
    return float(np.median(ts)), float(np.percentile(ts, 90)), float(np.median(cs) * 1000)


def timeit_alternating(fns, repeat):
    """Per function: (median wall ms, p90 wall ms, median CPU ms), calling each once per round."""
    for fn in fns:
        fn()  # warm-up
    ts = [[] for _ in fns]
    cs = [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            ts[k].append(time.perf_counter() - t0)
            cs[k].append(time.process_time() - c0)
    return [(float(np.median(t) * 1000), float(np.percentile(t, 90) * 1000), float(np.median(c) * 1000))
            for t, c in zip(ts, cs)]


def main(argv=None):
    from facadex.detect import ClassicalDetector, OnnxDetector
    from facadex.detect.onnx_backend import DEFAULT_MODEL
    from facadex.detect.postprocess import probabilities_to_detections
    from facadex.detect.toy import grid_facade

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=20)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--quiet-inference-ms", type=float, default=None,
                   help="inference CPU ms measured on a quiet machine: detect() is also printed scaled to it")
    a = p.parse_args(argv)

    f = grid_facade(rows=9, cols=10, m_per_px=0.05)
    img = np.ascontiguousarray(f.image[:512, :512])
    valid = np.ones(img.shape[:2], bool)
    assert img.shape[:2] == (512, 512), img.shape
    det = OnnxDetector(a.model, threads=a.threads)
    x = np.zeros((1, 3, 512, 512), np.float32)
    x[0] = ((img / 255.0 - [0.485, 0.456, 0.406]) / [0.229, 0.224, 0.225]).transpose(2, 0, 1)
    probs = det.predict_probabilities(img, valid, 0.05)
    inf, full, post = timeit_alternating([lambda: det.session.run(None, {det.input_name: x}),
                                          lambda: det.detect(img, valid, 0.05),
                                          lambda: probabilities_to_detections(probs, valid, 0.05, img, det.postprocess)],
                                         a.repeat)
    cls = timeit(lambda: ClassicalDetector().detect(img, valid, 0.05), max(3, a.repeat // 4))
    n = len(det.detect(img, valid, 0.05))
    load = os.getloadavg()[0]
    print(f"machine: {os.cpu_count()} CPUs visible, load average {load:.1f}, onnxruntime intra-op threads = {a.threads}")
    if load > 0.5 * (os.cpu_count() or 1):
        print("  (the CPUs are shared with other work now: wall times are inflated; the CPU time "
              "of this process, divided by the threads, is what an idle machine would show)")
    print(f"model: {a.model} ({os.path.getsize(a.model) / 1e6:.2f} MB)")
    for label, t in (("onnxruntime inference 1x3x512x512", inf), ("detect() incl. post-processing", full),
                     ("post-processing alone", post), ("classical detect() for comparison", cls)):
        print(f"{label:34s}: wall median {t[0]:6.1f} ms  p90 {t[1]:6.1f} ms  | CPU {t[2]:6.1f} ms")
    print(f"({n} openings found by detect())")
    ratio = full[2] / inf[2]
    print(f"detect() / inference CPU ratio: {ratio:.2f}" + (
        f" -> detect() at a quiet inference of {a.quiet_inference_ms:.1f} ms: {ratio * a.quiet_inference_ms:.1f} ms CPU"
        if a.quiet_inference_ms else ""))
    print(f"budget 150 ms wall for inference: {'met' if inf[0] <= 150 else 'NOT met'}"
          f" (CPU time / threads = {inf[2] / a.threads:.1f} ms)")


if __name__ == "__main__":
    main()
