"""Write MODEL_CARD.md, scores.json and the card's pictures for the shipped model.

    python scripts/shipped_model_card.py [--run /tmp/det_run/v2] [--data DATA]

RUN is the training folder of the shipped model (its facade_openings.onnx is scored, and
its float export facade_openings_fp32.onnx beside it; the card and scores are written there
and copied next to the shipped model, the pictures go to docs/img/). The training story, the commands and the findings below are this model's; a
new model gets its own. Besides the score table the card gets the scores per rendered
street kind and panorama width, the CMP validation images that lose the most windows
(truth | detections) and the training curve (`facadex.training.evidence`).
"""
import argparse
import json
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
    python -m facadex.training.quantise src/facadex/detect/models/facade_openings_fp32.onnx --out src/facadex/detect/models/facade_openings.onnx --synthetic-cache /tmp/det_run/v2/synthetic_train.npz --synthetic 24"""
NOTE = ("Five runs on a CPU shared with other jobs (per-epoch history in `history.json` next to the "
        "model; `run`, `epoch_total`): runs 1–3 on CMP alone (8, 45 and 25 epochs; their training-scale "
        "IoU was logged unweighted and is not comparable with the later runs'), run 5 from run 3's best "
        "checkpoint with 16 synthetic streets (206 rectified façades; lr 1e-3, 141 epochs in 75 min, "
        "2 threads), whose best checkpoint shipped before this one, then run 6: fine-tuned from run 5's "
        "exported ONNX with the vignetting, the low-resolution round trip, the pier weight of the loss "
        "and 24 synthetic streets with modern streets twice (321 rectified façades) joining the 281 CMP "
        "images; lr 7e-4, cosine over 80 min, 1 torch thread on a machine at load average 5–9, so only "
        "27 epochs. Its training-scale validation window IoU dipped to 0.700 at epoch 5 and came back to "
        "0.747 at the end (run 5's best: 0.753); its last checkpoint is the best and is shipped, since "
        "with the post-processing it beats run 5 on the CMP validation window F1, the synthetic and photo "
        "window F1 and the demo (run 5, same post-processing: val F1 0.794, IoU 0.752; synthetic F1 "
        "0.917; photo F1 0.794; demo seen-façade recall 0.929)")
FINDINGS = """Where the window F1 falls short: one glass high-rise, `cmp_b0045`, holds 311 of the split's
1557 window instances (ribbon windows between piers, 20 % of the split). The model's probability
dips at the mullion in the middle of each pane, so the probability split cut most panes in halves
there; the post-processing now joins pieces whose gap is frame, not wall (`frame_merge_gap_m`;
with run 5's model: that image F1 0.45 → 0.58, the split 0.744 → 0.782), and windows have no widest
size any more (ribbon windows; 0.782 → 0.794 with run 5's model). The rest of that image is windows
the model does not see (mean probability under the 0.8 floor), and `cmp_b0103`, whose glazing bars
are as wide as 0.6 m at its assigned scale and whose many-coloured wall hides the frame: its
windows still come out in pieces (second row of the picture below). The probability split also
cut windows at glazing bars the model half saw, so pieces of one kind now join again where the
gap keeps a mean opening probability of at least 0.6 (`frame_merge_prob`; same model: CMP
validation window F1 0.806 → 0.833, 0.824 → 0.831 without `cmp_b0045`; synthetic 0.937 → 0.939;
photo 0.797 → 0.799; but canal 4096 px 0.885 → 0.836, where open shutters between two windows
get a high opening probability and the two join). Doors: 15 of the 34 validation
doors get no door probability at all (dark doorways, shop entrances); the post-processing cannot
find them. Against run 5 (same post-processing) run 6 loses a little where doors are few: synthetic
door F1 0.929 → 0.897 (one spurious door of 15), photo door F1 0.333 → 0.267 (8 doors) and photo
window IoU 0.669 → 0.651. What would close the rest: an instance signal learnt by the network (a
boundary or centre head) rather than profiles of the mask, more modern glazing and doors in real
photographs, and a longer run than 27 epochs."""


def curve_history(history: list[dict]) -> list[dict]:
    """The run whose training-scale IoU is comparable (the last one of a multi-run history)."""
    runs = [r.get("run") for r in history]
    last = runs[-1]
    return [r for r in history if r.get("run") == last] if last is not None else history


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", default="/tmp/det_run/v2")
    p.add_argument("--data", default=None)
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads")
    a = p.parse_args(argv)
    run = Path(a.run)
    data = resolve_data_root(a.data)
    onnx_path = run / "facade_openings.onnx"
    model = OnnxDetector(onnx_path, threads=a.threads, name="shipped model (onnx)")
    kinds = scores_by_street_kind(model)
    write_png(IMAGES / WORST_PNG, worst_images_grid(worst_images(model, data, n=4), height=240), levels=16)
    history = run / "history.json"
    if not history.exists():
        history = MODELS / "history.json"
    write_png(IMAGES / CURVE_PNG, training_curve(curve_history(json.loads(history.read_text()))))
    figures = f"""Scores per rendered street kind and panorama width (one street each, seed 1, two cameras;
rows `<kind> <width> px` of the table above, model only): a 2048 px panorama gives the blurry
façades of the demo, 4096 px sharper ones. The modern streets (ribbon windows, curtain walls,
dark glass) score lowest. "ms/img" is wall time on the machine the card was made on, shared
with other jobs (load average about 9 when this card was written): compare CPU figures from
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
