"""Write MODEL_CARD.md and scores.json of the shipped model (src/facadex/detect/models/).

    python scripts/shipped_model_card.py [--run /tmp/fx/run5] [--data DATA]

RUN is the training folder of the shipped model (its facade_openings.onnx is scored; the
card and scores are written there and copied next to the shipped model). The training
story, the commands and the findings below are this model's; a new model gets its own.
"""
import argparse
import shutil
from pathlib import Path

from facadex.datasets.cmp import resolve_data_root
from facadex.training.card import write_model_card

MODELS = Path(__file__).resolve().parents[1] / "src" / "facadex" / "detect" / "models"
COMMAND = """facadex train-detector --out /tmp/fx/run1 --epochs 150 --minutes 50 --synthetic 0   # stopped after 8 epochs
    python -m facadex.training.train --out /tmp/fx/run2 --resume /tmp/fx/run1/last.pt --epochs 150 --minutes 55 --synthetic 0
    python -m facadex.training.train --out /tmp/fx/run3 --resume /tmp/fx/run2/best.pt --lr 1e-3 --epochs 100 --minutes 38 --synthetic 0
    python -m facadex.training.train --out /tmp/fx/run5 --resume /tmp/fx/run3/best.pt --lr 1e-3 --epochs 300 --minutes 75 --synthetic 16
    # shipped: /tmp/fx/run5/facade_openings.onnx (run 5's best checkpoint, exported by the run)"""
NOTE = ("Four runs on a CPU shared with other jobs, about 4 h of wall time in all (per-epoch history in "
        "`history.json` next to the model; `run`, `epoch_total`): runs 1–3 on CMP alone (8, 45 and 25 "
        "epochs; their training-scale IoU was logged unweighted and is not comparable with run 5's), then "
        "run 5 from run 3's best checkpoint with the 16 synthetic streets (206 rectified façades) joining "
        "the 281 CMP images: lr 1e-3, cosine over 75 min, 141 epochs. Its best checkpoint by the "
        "training-scale validation IoU (epoch 105, 0.753) is shipped; on the full-resolution evaluation "
        "it also beat run 5's last checkpoint (window IoU 0.746 vs 0.736, F1 0.744 vs 0.721). In run 5 "
        "each street kind came at one panorama width only (canal 2048, modern 4096, mixed 8192 px): "
        "kinds and widths were cycled together then; `street_plan` now gives every kind every width")
FINDINGS = """Where the window F1 falls short of 0.80: one glass high-rise, `cmp_b0045`, holds 311 of the
split's 1557 window instances (ribbon windows between thin piers, 20 % of the split); the model
breaks its glass into 457 pieces there (F1 0.46). Without that image the same model scores
window P 0.825, R 0.839, **F1 0.832**, pixel IoU 0.759 (`python benchmarks/detector_per_image.py --exclude cmp_b0045`;
the split is fixed and is not changed to flatter it). Against the previous,
CMP-only model of commit 55338a4: CMP val window IoU 0.710 → 0.746, F1 0.700 → 0.744, AP50
0.654 → 0.710; photo split window F1 0.756 → 0.795; synthetic split window IoU 0.729 → 0.839,
door F1 0.455 → 0.929; CMP door F1 0.481 → 0.413 (34 doors). What would close the rest: an
instance signal for thin piers (a boundary class or a separation loss) rather than the
mask's connected components, more modern glazing in the training data, and a longer run
(this one was still improving at a learning rate of 1e-3)."""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--run", default="/tmp/fx/run5")
    p.add_argument("--data", default=None)
    a = p.parse_args(argv)
    run = Path(a.run)
    write_model_card(run, run / "facade_openings.onnx", resolve_data_root(a.data), command=COMMAND,
                     training_note=NOTE, findings=FINDINGS, synthetic_streets=16)
    for name in ("MODEL_CARD.md", "scores.json"):
        shutil.copy(run / name, MODELS / name)
    print(f"written {MODELS / 'MODEL_CARD.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
