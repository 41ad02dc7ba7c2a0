"""Write MODEL_CARD.md, scores.json and the card's pictures for the shipped model.

    python scripts/shipped_model_card.py [--run /tmp/det_run/v9] [--data DATA] [--threads 2] [--load TEXT]

RUN is the training folder of the shipped model (its facade_openings.onnx is scored, and
its float export facade_openings_fp32.onnx beside it; the card and scores are written there
and copied next to the shipped model, the pictures go to docs/img/). The training story, the commands and the findings below are this model's; a
new model gets its own. Besides the score table the card gets the scores per rendered
street kind and panorama width, the CMP validation images that lose the most windows
(truth | detections) and the training curve (`facadex.training.evidence`).
"""
import argparse
import json
import os
import shutil
from pathlib import Path

from facadex.datasets.cmp import resolve_data_root
from facadex.detect.onnx_backend import OnnxDetector
from facadex.training.card import write_model_card
from facadex.training.evidence import (
    scores_by_street_kind,
    training_curve,
    worst_images,
    worst_images_grid,
    write_png,
)

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "src" / "facadex" / "detect" / "models"
IMAGES = ROOT / "docs" / "img"
WORST_PNG = "detector-worst-val.png"
CURVE_PNG = "detector-training-curve.png"
COMMAND = """facadex train-detector --out /tmp/fx/run1 --epochs 150 --minutes 50 --synthetic 0   # stopped after 8 epochs
    python -m facadex.training.train --out /tmp/fx/run2 --resume /tmp/fx/run1/last.pt --epochs 150 --minutes 55 --synthetic 0
    python -m facadex.training.train --out /tmp/fx/run3 --resume /tmp/fx/run2/best.pt --lr 1e-3 --epochs 100 --minutes 38 --synthetic 0
    python -m facadex.training.train --out /tmp/fx/run5 --resume /tmp/fx/run3/best.pt --lr 1e-3 --epochs 300 --minutes 75 --synthetic 16
    # run 6, from run 5's exported model (the previous shipped facade_openings.onnx, git 579f86e):
    python -m facadex.training.train --out /tmp/det_run/v2 --resume src/facadex/detect/models/facade_openings.onnx --lr 7e-4 --epochs 300 --minutes 80 --synthetic 24 --threads 1 --seed 0 --no-card
    # run 6's float export: /tmp/det_run/v2/facade_openings.onnx (its best checkpoint = its last, epoch 27), shipped as
    # facade_openings_fp32.onnx; seed 0 in every run. The shipped facade_openings.onnx is its int8 version (what
    # today's training command writes after the export; /tmp/det_run/v2/synthetic_train.npz is run 6's --synthetic 24 cache):
    python -m facadex.training.quantise src/facadex/detect/models/facade_openings_fp32.onnx --out src/facadex/detect/models/facade_openings.onnx --synthetic-cache /tmp/det_run/v2/synthetic_train.npz --synthetic 24
    # run 9 (shipped), from run 6's float export (then the shipped facade_openings_fp32.onnx, git b1f4f47),
    # run 6's --synthetic 24 cache copied into the run folder first (it still matches: nothing rendered again):
    nice -n 10 python -m facadex.training.train --out /tmp/det_run/v9 --resume src/facadex/detect/models/facade_openings_fp32.onnx --lr 5e-4 --epochs 300 --minutes 62 --synthetic 24 --shop-streets 6 --threads 1 --seed 0 --door-occluders 0.6 --no-card
    # it exports its best checkpoint (epoch 10 of 19) to facade_openings_fp32.onnx and quantises it to
    # facade_openings.onnx (60 calibration crops, seed 0); both shipped"""
NOTE = ("Six runs on a CPU shared with other jobs (per-epoch history in `history.json` next to the "
        "model; `run`, `epoch_total`): runs 1–3 on CMP alone (8, 45 and 25 epochs; their training-scale "
        "IoU was logged unweighted and is not comparable with the later runs'), run 5 from run 3's best "
        "checkpoint with 16 synthetic streets (206 rectified façades; lr 1e-3, 141 epochs in 75 min, "
        "2 threads), run 6 fine-tuned from run 5's exported ONNX with the vignetting, the low-resolution "
        "round trip, the pier weight of the loss and 24 synthetic streets (321 rectified façades; lr 7e-4, "
        "27 epochs in 80 min, 1 thread), shipped until this one; then run 9 (runs 7 and 8, not shipped, "
        "are in docs/detector.md): fine-tuned from run 6's float export with the street occluders over "
        "doors (truth kept) in 60 % of the crops holding a door and 6 shopping streets (93 more rectified "
        "façades, 88 with a door) beside run 6's 24 streets and the 281 CMP images; lr 5e-4, cosine over "
        "62 min, 1 torch thread under `nice -n 10` on a machine at load average 5–11, 19 epochs. Its "
        "training-scale validation IoU (window / door) at epochs 5, 10, 15, 19: 0.739 / 0.309, "
        "0.749 / 0.342, 0.746 / 0.334, 0.748 / 0.320 (run 6 at its end: 0.747 / 0.319); the best, epoch 10, "
        "is exported and shipped")
FINDINGS = """Against run 6 (the model shipped before, int8, the same post-processing): CMP validation window
F1 0.831 → 0.860, window IoU 0.748 → 0.752, door F1 0.433 → 0.475 (door precision 0.500 → 0.560,
recall 0.382 → 0.412: 14 of the 34 doors found instead of 13); photo split window F1 0.804 → 0.818,
IoU 0.655 → 0.681, door F1 0.267 → 0.353; canal street at 4096 px window F1 0.836 → 0.891, modern
0.779 → 0.823. It loses on the synthetic split (window F1 0.939 → 0.918, IoU 0.875 → 0.864, door F1
0.929 → 0.867: two spurious doors, the same 13 of 15 found), on the mixed street at 4096 px (window
F1 0.930 → 0.884) and on the demo (seen-façade recall 0.971 → 0.943). Of
the validation doors that got no opening, `cmp_b0001`'s two dark arched entrances now get one (one
found as a door, one as a window) and `cmp_b0116`'s door comes out as a window; a door of `cmp_b0245`
that came out as a window is now a door, one of `cmp_b0155` goes the other way. The five doors half
hidden by parked cars are still missed. Where the window F1 still falls short: one glass high-rise, `cmp_b0045`, holds 311 of the
split's 1557 window instances (ribbon windows between piers), whose panes the probability split cuts
at their mullions (the joins of the post-processing mend most of it, docs/detector.md), and
`cmp_b0103`, whose glazing bars are as wide as 0.6 m at its assigned scale. What would close the
rest: an instance signal learnt by the network (a boundary or centre head) rather than profiles of
the mask, and more real photographs of doors behind cars and of shop entrances."""


def curve_history(history: list[dict]) -> list[dict]:
    """The run whose training-scale IoU is comparable (the last one of a multi-run history)."""
    runs = [r.get("run") for r in history]
    last = runs[-1]
    return [r for r in history if r.get("run") == last] if last is not None else history


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", default="/tmp/det_run/v9")
    p.add_argument("--data", default=None)
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads")
    p.add_argument("--load", default=None, metavar="TEXT",
                   help="the machine's load while the card was scored, as the card should state it "
                        "(e.g. '4-11'); default: the 1- and 15-minute load averages when scoring ends")
    a = p.parse_args(argv)
    run = Path(a.run)
    data = resolve_data_root(a.data)
    onnx_path = run / "facade_openings.onnx"
    model = OnnxDetector(onnx_path, threads=a.threads, name="shipped model (onnx)")
    kinds = scores_by_street_kind(model)
    load = a.load or "{:.1f} (1 min) and {:.1f} (15 min) as the scoring ended".format(*os.getloadavg()[::2])
    write_png(IMAGES / WORST_PNG, worst_images_grid(worst_images(model, data, n=4), height=240), levels=16)
    history = run / "history.json"
    if not history.exists():
        history = MODELS / "history.json"
    write_png(IMAGES / CURVE_PNG, training_curve(curve_history(json.loads(history.read_text()))))
    figures = f"""Scores per rendered street kind and panorama width (one street each, seed 1, two cameras;
rows `<kind> <width> px` of the table above, model only): a 2048 px panorama gives the blurry
façades of the demo, 4096 px sharper ones. The modern streets (ribbon windows, curtain walls,
dark glass) score lowest. "ms/img" is wall time on the machine the card was made on, shared
with other jobs (load average {load}): compare CPU figures from
`benchmarks/bench_detector.py`, not these.

The four CMP validation images that lose the most window instances (missed + spurious): truth
outlines (green) | detections (red windows, blue doors):

![worst CMP validation images](../../../../docs/img/{WORST_PNG})

Training curve of the last run (training loss, validation window IoU at the training scale):

![training curve](../../../../docs/img/{CURVE_PNG})"""
    write_model_card(run, onnx_path, data, command=COMMAND, training_note=NOTE, findings=FINDINGS,
                     synthetic_streets=24, extra_rows=kinds, figures=figures)
    for name in ("MODEL_CARD.md", "scores.json"):
        if run.resolve() != MODELS.resolve():
            shutil.copy(run / name, MODELS / name)
    print(f"written {MODELS / 'MODEL_CARD.md'}, {IMAGES / WORST_PNG}, {IMAGES / CURVE_PNG}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
