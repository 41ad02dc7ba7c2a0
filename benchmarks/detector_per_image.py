"""Per-image window scores of a detector on a CMP split, and the pooled scores without some images.

    python benchmarks/detector_per_image.py [--detector default|onnx:PATH|classical] [--split val]
        [--exclude cmp_b0045] [--data DATA] [--top 15]

Prints the images with the most window instances first (truth, predicted, F1@0.5, pixel IoU),
then the pooled window scores over the whole split and over the split without the
``--exclude`` images: which façades decide the split's instance F1.
"""

from __future__ import annotations

import argparse

import numpy as np

from facadex.datasets.cmp import resolve_data_root
from facadex.detect.evaluate import iter_split
from facadex.detect.metrics import ScoreAccumulator
from facadex.detect.registry import get_detector

KEYS = ("window_iou", "window_precision", "window_recall", "window_f1", "window_n_true", "window_n_pred")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--detector", default="default")
    p.add_argument("--split", default="val", choices=["val", "train"])
    p.add_argument("--exclude", action="append", default=[], metavar="NAME")
    p.add_argument("--data", default=None)
    p.add_argument("--top", type=int, default=15)
    a = p.parse_args(argv)
    det = get_detector(a.detector)
    pooled, kept = ScoreAccumulator("all"), ScoreAccumulator("kept")
    rows = []
    for name, s in iter_split(a.split, resolve_data_root(a.data)):
        valid = np.ones(s.classes.shape, bool)
        found = det.detect(s.image, valid, s.m_per_px)
        one = ScoreAccumulator(name)
        for acc in (pooled, one) if name in a.exclude else (pooled, kept, one):
            acc.add(found, s.classes, s.instances, s.instance_kinds, valid)
        r = one.result()
        rows.append((name, r["window_n_true"], r["window_n_pred"], r["window_f1"], r["window_iou"]))
    print(f"{'image':<12} {'true':>5} {'pred':>5} {'F1':>6} {'IoU':>6}")
    for name, nt, npred, f1, iou in sorted(rows, key=lambda r: -r[1])[: a.top]:
        print(f"{name:<12} {nt:>5} {npred:>5} {f1:>6.3f} {iou:>6.3f}")
    for label, acc in (("whole split", pooled), (f"without {', '.join(a.exclude) or 'nothing'}", kept)):
        r = acc.result()
        print(f"{label}: " + ", ".join(f"{k.replace('window_', '')} {r[k]:.3f}" if isinstance(r[k], float)
                                        else f"{k.replace('window_', '')} {r[k]}" for k in KEYS))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
