"""The model card written next to a trained model (no torch needed).

:func:`write_model_card` scores the exported model and the classical baseline on the CMP
validation split (and the toy façades), and writes ``MODEL_CARD.md`` with the data set,
its terms and citation, the target definition, the command and the score table; the rows
also go to ``scores.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

from facadex.datasets import synthetic_training as sd
from facadex.detect.classical import ClassicalDetector
from facadex.detect.evaluate import evaluate_many, format_table
from facadex.detect.onnx_backend import OnnxDetector
from facadex.training.quantise import FLOAT_MODEL, is_quantised

CITATION = (
    "R. Tyleček and R. Šára, \"Spatial Pattern Templates for Recognition of Objects with "
    "Regular Structure\", Proc. GCPR 2013, Saarbrücken, Germany."
)


def _history_summary(folder: Path) -> str:
    h = folder / "history.json"
    if not h.exists():
        return "(no training history next to the model)"
    hist = json.loads(h.read_text())
    vals = [r for r in hist if "window_iou" in r]
    best = max(vals, key=lambda r: r["window_iou"]) if vals else None
    s = f"{len(hist)} epochs in {hist[-1]['elapsed_s'] / 60:.0f} min; final loss {hist[-1]['loss']:.3f}"
    if best:
        s += (f"; best validation window IoU at the training scale {best['window_iou']:.3f} "
              f"(epoch {best['epoch']}), the checkpoint exported")
    return s


def _run_config(folder: Path) -> dict | None:
    """The ``config.json`` that :func:`facadex.training.train.train` writes into its run
    folder; None when the folder has none."""
    cfg = folder / "config.json"
    return json.loads(cfg.read_text()) if cfg.exists() else None


def _trained_synthetic_streets(folder: Path) -> int | None:
    """How many synthetic streets the run in ``folder`` trained on (from its ``config.json``);
    None when it is not recorded."""
    c = _run_config(folder)
    return None if c is None else int(c.get("synthetic_streets", 0))


def synthetic_data_text(folder: Path, n_streets: int | None) -> tuple[str, str]:
    """The card's paragraph on the synthetic training data and its note on what the model saw.

    Parameters
    ----------
    folder : Path
        The run folder; its ``config.json`` says whether shopping streets joined (they are
        synthetic data too, with or without the ``--synthetic`` streets).
    n_streets : int or None
        The ``--synthetic`` streets trained on; None when that is not recorded.

    Returns
    -------
    (str, str)
        The paragraph, and the note for the photo split ("seen").
    """
    n_shops = int((_run_config(folder) or {}).get("shop_streets", 0))
    shops = (f"{n_shops} streets of the generator's \"shops\" kind (three in four buildings a shop "
             f"front; seeds from {sd.SHOP_FIRST_SEED}, {sd.SHOP_PHOTO_FRACTION:.0%} of their façades in a "
             "CMP training photo; `--shop-streets`)")
    other_streets = "the synthetic rows use other streets than training; the photo split uses CMP validation photos"
    if n_streets:
        build = sd._BUILD_SIGNATURE.parameters
        widths = ", ".join(str(w) for w in sd.WIDTHS)
        text = (
            f"Synthetic façades (`facadex.datasets.synthetic_training`): {n_streets} procedural streets "
            f"(seeds from {sd.FIRST_TRAIN_SEED}; the evaluation streets use seeds 1–3), "
            f"{build['photo_fraction'].default:.0%} of whose façades wear a CMP **training** photo, "
            f"rendered as panoramas at {widths} px from {build['cameras_per_street'].default} cameras "
            "each and rectified at 20 px/m with the pipeline's own rectification; what a panorama "
            "cannot show (out of view, behind trees, cars, poles) is ignored by the loss. They join "
            "the CMP images in every epoch.")
        if n_shops:
            text += f" {shops} join them."
        return text, other_streets
    if n_shops:  # shopping streets without the --synthetic ones are still synthetic data
        text = ("Synthetic façades (`facadex.datasets.synthetic_training`): no procedural streets of "
                f"the mixed kinds (`--synthetic 0`), but {shops}, rendered as panoramas and rectified at "
                "20 px/m with the pipeline's own rectification; what a panorama cannot show is ignored "
                "by the loss. They join the CMP images in every epoch.")
        return text, other_streets
    if n_streets == 0:
        return "No synthetic façades in training (`--synthetic 0`).", "the model never saw synthetic data"
    return ("Whether synthetic façades were in the training data is not recorded "
            "(the checkpoint holds no training configuration).",
            "the model's training data beyond CMP is not recorded")


def door_occluders_text(folder: Path) -> str:
    """The augmentation paragraph's sentence on street occluders over doors (drawn over CMP
    and synthetic crops alike), from the run's ``config.json``, with a leading space; "" when
    the run used none or records nothing."""
    p = (_run_config(folder) or {}).get("door_occluders", 0)
    if not p:
        return ""
    return (f" In {p:.0%} of the crops holding a door a car, van, person or tree is drawn in front "
            "of it, standing on its bottom edge, with the truth under it **kept** in the loss "
            "(`--door-occluders`, `facadex.training.street_occluders`): CMP boxes the whole door "
            "behind a parked car.")


def _quantisation_text(quantised: bool, float_beside: bool) -> str:
    if not quantised:
        return "Float32 weights and arithmetic (not quantised: `--no-quantise`)."
    text = ("Quantisation (`facadex.training.quantise`, run by the training after the export): int8 "
            "static QDQ for onnxruntime's CPU kernels, weights per output channel in 7 bits "
            "(`reduce_range`: x86 CPUs without VNNI add uint8 × int8 pairs in int16 with saturation), "
            "uint8 activations whose ranges are the min/max over 256 px crops of the training data "
            "(seed 0: two from each of 48 CMP training images drawn, one from each of 48 synthetic training "
            "façades drawn, of those at least 256 px each way at the training resolution); the stem "
            "convolution, which sees the normalised image, stays float.")
    if float_beside:
        text += (f" The float export `{FLOAT_MODEL}` lies beside it: `--resume` and the quantisation "
                 "read that one, and the table below scores it too (\"its float model\").")
    return text


def write_model_card(folder: Path, onnx_path: Path, data_root, command: str,
                     extra_rows: list[dict] | None = None, synthetic: bool = True,
                     training_note: str | None = None, synthetic_streets: int | None = None,
                     findings: str | None = None, figures: str | None = None) -> Path:
    """Evaluate ``onnx_path`` and the classical baseline, write ``folder/MODEL_CARD.md``.

    ``synthetic`` adds the rendered splits ("synthetic" and "photo", a few minutes);
    ``synthetic_streets`` is how many synthetic streets the model trained on (None: not
    recorded, and the card says so; :func:`facadex.training.train.checkpoint_synthetic_streets`
    reads it from a checkpoint); ``findings`` is a paragraph on what the scores show (what
    fails, what would fix it), printed under the verdict; ``figures`` is Markdown (pictures
    and their captions) printed after it.
    """
    folder = Path(folder)
    model = OnnxDetector(onnx_path, name="shipped model (onnx)")
    pair = [model, ClassicalDetector()]  # each split read or rendered once for all
    float_model = Path(onnx_path).with_name(FLOAT_MODEL)
    quantised = is_quantised(onnx_path)
    if quantised and float_model.exists():  # what the quantisation costs, split by split
        pair.insert(1, OnnxDetector(float_model, name="its float model (onnx fp32)"))
    rows = evaluate_many(pair, "val", data_root) + evaluate_many(pair, "toy")
    if synthetic:
        rows += evaluate_many(pair, "synthetic") + evaluate_many(pair, "photo", data_root)
    synthetic_text, seen = synthetic_data_text(folder, synthetic_streets)
    rows += extra_rows or []
    (folder / "scores.json").write_text(json.dumps(rows, indent=1))
    size_mb = Path(onnx_path).stat().st_size / 1e6
    m = rows[0]
    verdict = (
        f"window pixel IoU {m['window_iou']:.3f} (target ≥ 0.70), window F1@0.5 {m['window_f1']:.3f} "
        f"(target ≥ 0.80), door F1@0.5 {m['door_f1']:.3f}"
    )
    text = f"""# Model card: facadex window/door segmentation (`{Path(onnx_path).name}`)

## What it is
A compact U-Net (`facadex.training.network.FacadeNet`: MobileNetV2-style inverted
residual blocks, stride-2 stem, 5 levels, ≈ 0.8 M parameters, {size_mb:.1f} MB ONNX, opset 17,
dynamic N/H/W) that labels each pixel of a **rectified façade image at 0.05 m/px
(20 px/m)** as background, window or door. facadex's default detector
(`get_detector("default")`) runs it with onnxruntime on the CPU and turns the masks into
openings (`facadex.detect.postprocess`).

Input `image`: float32 N×3×H×W, RGB / 255 normalised with mean (0.485, 0.456, 0.406) and
std (0.229, 0.224, 0.225), H and W multiples of 32, invalid pixels black. Output
`logits`: float32 N×3×H×W (background, window, door).

## Data
CMP Facade Database, base set (Tyleček & Šára): 331 rectified façade photographs with
12-class label maps and per-object boxes. **Terms: research use** (as stated by the
authors; cite the paper below). The data is not redistributed with facadex; the weights are
derived from it and carry the same research-use terms.

Citation: {CITATION}

Split: a fixed validation list of 50 images (15 %, seeded choice, `seed=13`) committed as
`facadex/datasets/cmp_val_split.txt`; the other 281 images train.

{synthetic_text}

Target — **whole openings**: CMP's label maps paint blinds and shutters (label 8) over the
window (label 3), which cuts openings into pieces, while an energy modeller needs the
whole opening. The xml object boxes (whose `<x>` tags hold the *row* fractions and `<y>`
the column fractions) enclose each whole window/door with its blinds; inside each box the
pixels labelled window, door or blind, holes filled, become the opening (the box itself
when the label map disagrees with it). This keeps arched tops arched (the box corners above
an arch are façade in the label map). Window/door label pixels outside every box keep their
class. Doors win where a door box and a window box overlap. CMP labels French/balcony
doors on upper floors as doors; we keep that.

Scale: CMP has no metric scale; each image gets `m_per_px` from its median window-box
height taken as 1.5 m (`facadex.datasets.cmp.estimate_m_per_px`), is resampled to 0.04 m/px
for the cache and cropped at 0.05 m/px × a random scale factor in [0.7, 1.4]. The same
assigned scale is given to the detectors in the CMP evaluation (scale only, never positions).

Augmentation (`facadex.training.augment`): random scale, perspective residue (crop corners
moved by N(0, 3 px)), horizontal flip, colour (saturation, brightness, contrast, white
balance, gamma), vignetting, a low-resolution round trip (shrunk to 9–15 px/m and resampled
back: a façade 30–40 m from the camera), Gaussian blur, noise, JPEG re-encoding, occluders
(textured ellipses, ignored by the loss) and partial invalid masks (black half-planes and
boxes labelled background).{door_occluders_text(folder)}

Training: 256×256 crops, batch 8, AdamW (weight decay 1e-4), warm-up + cosine schedule over
the wall-clock budget, loss = cross-entropy (door weight 2; background pixels in gaps
narrower than 7 px between openings, i.e. piers, weight 4) + 0.5 × soft Dice (window,
door); CPU. `--resume` takes a checkpoint or an exported model (the shipped ONNX: its
folded batch norms are calibrated back on training crops,
`facadex.training.network.load_folded_onnx`). {training_note or _history_summary(folder)}.

{_quantisation_text(quantised, float_model.exists())}

Command:

    {command}

## Scores
CMP validation split (50 images, each at its own resolution with the assigned scale;
openings are what the detector returns, rasterised; instances matched at mask IoU ≥ 0.5,
VOC rule), the drawn toy façades (`facadex.detect.toy`), rendered synthetic street
façades rectified from panoramas with the renderer's truth (`facadex.datasets.synthetic_split`)
and the same streets dressed in CMP validation photos ("photo"; {seen}). "mask win IoU" is
the raw argmax mask before post-processing. The classical backend is the baseline.

{format_table(rows)}

Result: {verdict}.

{findings or ''}

{figures or ''}

Reproduce: `facadex evaluate-detector --detector default --detector classical --split val` (and
`--split toy`, `--split synthetic`, `--split photo`).

## Limits
* Its only real photographs are CMP's (mostly European, frontal, many of them ornate);
  rectified panorama façades are blurrier, have masked areas and are seen obliquely,
  which the augmentation and the rendered synthetic façades only approximate.
* The scale is assigned from annotation statistics, so the model expects windows of
  roughly 1–2.5 m height at 0.05 m/px; far smaller or larger openings are out of range.
* Ground-floor shop fronts are labelled window or door inconsistently in CMP; door scores
  rest on few instances ({m['door_n_true']} in the validation split).
"""
    out = folder / "MODEL_CARD.md"
    out.write_text(text)
    return out
