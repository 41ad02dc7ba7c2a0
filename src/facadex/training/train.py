"""Train the shipped window/door model on CMP, export it to ONNX, write its model card.

Run ``facadex train-detector --out DIR`` or ``python -m facadex.training.train --out DIR``.
CPU by default with 2 torch threads; ``--device cuda`` where a GPU exists (never needed).

The loop draws one augmented ``crop × crop`` crop per training image per epoch
(:mod:`facadex.training.augment`), optimises cross-entropy + soft Dice with AdamW and a
warm-up + cosine schedule, validates the window IoU on the fixed CMP validation split every
``val_every`` epochs (whole images at the training resolution), and keeps ``last.pt`` and
``best.pt`` checkpoints in ``DIR``, so a stopped run can still be exported
(:func:`export_onnx`). The schedule's progress is ``max(epoch / epochs, elapsed /
time_limit)``, so a wall-clock budget anneals the learning rate as well as ending the run.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from facadex.datasets.cmp import load_sample, read_split, resample, resolve_data_root
from facadex.datasets.labels import IGNORE
from facadex.datasets.synthetic_training import (
    SHOP_FIRST_SEED,
    SHOP_KINDS,
    SHOP_PHOTO_FRACTION,
    load_or_build,
    read_cache,
)
from facadex.errors import InputError
from facadex.training.augment import AugmentConfig, random_crop
from facadex.training.card import _trained_synthetic_streets, write_model_card
from facadex.training.quantise import FLOAT_MODEL, MODEL, calibration_crops, is_quantised, quantise_model

log = logging.getLogger(__name__)

#: Resolution the shipped model is trained at: 20 px/m, the rectification default.
TRAIN_M_PER_PX = 0.05

#: Resolution of the cached training images (finer than TRAIN_M_PER_PX, for scale jitter).
CACHE_M_PER_PX = 0.04


@dataclass(frozen=True)
class TrainConfig:
    out: str
    data_root: str
    epochs: int = 140
    time_limit_min: float = 50.0
    batch: int = 8
    crop: int = 256
    lr: float = 2e-3
    weight_decay: float = 1e-4
    door_weight: float = 2.0
    #: Loss weight of the background pixels in narrow gaps between openings (piers,
    #: mullion walls): where a closing of ``gap_px`` pixels would join two openings. The
    #: post-processing separates instances along these gaps, so missing one costs more
    #: than a pixel elsewhere.
    gap_weight: float = 4.0
    gap_px: int = 7
    #: Loss weight of the pixels within ``outline_px`` of an opening's outline (both sides):
    #: the window IoU and the F1 at IoU 0.5 are decided by where the mask's edges fall
    #: against CMP's whole-opening boxes, not by the inside of the opening. 1 = off.
    outline_weight: float = 1.0
    outline_px: int = 2
    val_every: int = 5
    threads: int = 2
    device: str = "cpu"
    seed: int = 0
    resume: str | None = None
    #: Procedural streets rendered and rectified as extra training façades
    #: (:mod:`facadex.datasets.synthetic_training`); 0 trains on CMP alone.
    synthetic_streets: int = 16
    #: Shopping streets rendered as a second synthetic set (``OUT/synthetic_shops.npz``;
    #: :data:`facadex.datasets.synthetic_training.SHOP_KINDS`); 0: none.
    shop_streets: int = 0
    #: Share of the crops of images with doors that are centred on a door
    #: (:attr:`facadex.training.augment.AugmentConfig.p_door_centre`).
    door_crops: float = 0.0
    #: Share of the crops holding a door that get a car, person or tree in front of it,
    #: the door's truth kept (:attr:`facadex.training.augment.AugmentConfig.p_door_occluder`).
    door_occluders: float = 0.0

    def __post_init__(self):
        # the shares are probabilities and the street counts counts: refused here, before the
        # minutes of rendering and caching a run spends ahead of its first epoch
        for name in ("door_crops", "door_occluders"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(f"--{name.replace('_', '-')} is a share of the crops, "
                                 f"between 0 and 1; got {getattr(self, name):g}")
        if self.shop_streets < 0:
            raise InputError(f"--shop-streets counts streets, 0 or more; got {self.shop_streets}")


def _cache(names, data_root, m_per_px):
    """``(image, classes, m_per_px, weight)`` per name, resampled to ``m_per_px``.

    ``weight`` = native pixels per resampled pixel, so that a validation IoU pooled with
    these weights matches the IoU pooled at the images' own resolutions (the evaluation's),
    instead of letting one upsampled high-rise dominate.
    """
    out = []
    for n in names:
        orig = load_sample(n, data_root)
        s = resample(orig, m_per_px)
        out.append((s.image, s.classes, s.m_per_px, orig.classes.size / s.classes.size))
        load_sample.cache_clear()
    return out


def _normalise(img_u8):
    import torch

    from facadex.training.network import MEAN, STD

    x = torch.from_numpy(img_u8).float().div_(255.0)
    x = x.permute(0, 3, 1, 2) if x.ndim == 4 else x.permute(2, 0, 1)[None]
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    return (x - mean) / std


def gap_pixels(target, size: int):
    """``(N, H, W)`` bool: background pixels that a closing of ``size`` px fills between
    openings (classes 1, 2) of ``target`` ``(N, H, W)`` int64."""
    from torch.nn import functional as F

    pad = size // 2
    # a margin of background, so that the closing neither grows nor keeps anything at the border
    opening = F.pad(((target == 1) | (target == 2)).float().unsqueeze(1), (pad, pad, pad, pad))
    grown = F.max_pool2d(opening, size, 1, pad)
    closed = 1 - F.max_pool2d(1 - grown, size, 1, pad)  # erosion of the dilation
    return (closed[:, 0, pad:-pad, pad:-pad] > 0.5) & (target == 0)


def outline_pixels(target, width: int):
    """``(N, H, W)`` bool: pixels of ``target`` ``(N, H, W)`` int64 within ``width`` px
    (chessboard distance) of an outline between background and an opening (classes 1, 2),
    on both sides; ignored pixels count as neither."""
    from torch.nn import functional as F

    size = 2 * width + 1
    opening = ((target == 1) | (target == 2)).float().unsqueeze(1)
    back = (target == 0).float().unsqueeze(1)
    # an opening pixel near background, or a background pixel near an opening
    near_back = F.max_pool2d(back, size, 1, width)[:, 0] > 0.5
    near_opening = F.max_pool2d(opening, size, 1, width)[:, 0] > 0.5
    return (opening[:, 0].bool() & near_back) | (back[:, 0].bool() & near_opening)


def _loss(logits, target, weights, gap_weight: float = 1.0, gap_px: int = 7,
          outline_weight: float = 1.0, outline_px: int = 2):
    from torch.nn import functional as F

    pixel = F.cross_entropy(logits, target, weight=weights, ignore_index=IGNORE, reduction="none")
    # the mean of weighted CE, as cross_entropy's own weighted mean, with gaps and outlines
    # weighted more
    w = weights[target.clamp(max=2)] * (target != IGNORE)
    if gap_weight != 1.0:
        g = 1 + (gap_weight - 1) * gap_pixels(target, gap_px).float()
        w, pixel = w * g, pixel * g
    if outline_weight != 1.0:
        o = 1 + (outline_weight - 1) * outline_pixels(target, outline_px).float()
        w, pixel = w * o, pixel * o
    ce = pixel.sum() / w.sum().clamp(min=1e-6)
    valid = (target != IGNORE).unsqueeze(1).float()
    prob = logits.softmax(1) * valid
    onehot = F.one_hot(target.clamp(max=2), 3).permute(0, 3, 1, 2).float() * valid
    inter = (prob * onehot).sum((0, 2, 3))
    denom = prob.sum((0, 2, 3)) + onehot.sum((0, 2, 3))
    dice = 1 - (2 * inter + 1) / (denom + 1)
    return ce + 0.5 * dice[1:].mean(), ce.detach()


def _pad32(img):
    h, w = img.shape[:2]
    ph, pw = (-h) % 32, (-w) % 32
    return np.pad(img, ((0, ph), (0, pw), (0, 0))), h, w


def validate(model, val, device) -> dict:
    """Pixel IoU of window and door over the validation images (at the training scale,
    each image weighted by its native pixel count, see :func:`_cache`)."""
    import torch

    model.eval()
    inter = np.zeros(3)
    union = np.zeros(3)
    with torch.no_grad():
        for img, cls, _, weight in val:
            p, h, w = _pad32(img)
            pred = model(_normalise(p).to(device)).argmax(1)[0, :h, :w].cpu().numpy()
            for k in (1, 2):
                a, b = pred == k, cls == k
                inter[k] += weight * np.logical_and(a, b).sum()
                union[k] += weight * np.logical_or(a, b).sum()
    model.train()
    iou = inter / np.maximum(union, 1)
    return {"window_iou": float(iou[1]), "door_iou": float(iou[2])}


def train(cfg: TrainConfig) -> Path:
    """Run the training; returns the path of the best checkpoint."""
    import torch

    from facadex.training.network import FacadeNet, count_parameters, load_folded_onnx

    if cfg.resume and str(cfg.resume).endswith(".onnx") and is_quantised(cfg.resume):
        raise InputError(f"{cfg.resume} is a quantised model; resume from the float model it was made "
                         f"from ({FLOAT_MODEL} beside it)")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    if cfg.device == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda asked for, but torch sees no CUDA device")
    device = torch.device(cfg.device)

    t0 = time.time()
    train_names = read_split("train", cfg.data_root)
    val_names = read_split("val", cfg.data_root)
    train_set = _cache(train_names, cfg.data_root, CACHE_M_PER_PX)
    val_set = _cache(val_names, cfg.data_root, TRAIN_M_PER_PX)
    log.info("cached %d train / %d val images in %.0f s", len(train_set), len(val_set), time.time() - t0)
    if cfg.synthetic_streets > 0:
        synthetic = load_or_build(out / "synthetic_train.npz", cfg.synthetic_streets, cfg.data_root)
        log.info("%d rectified synthetic façades from %d streets join the training set",
                 len(synthetic), cfg.synthetic_streets)
        train_set = train_set + synthetic
    if cfg.shop_streets > 0:
        shops = load_or_build(out / "synthetic_shops.npz", cfg.shop_streets, cfg.data_root,
                              first_seed=SHOP_FIRST_SEED, kinds=SHOP_KINDS, photo_fraction=SHOP_PHOTO_FRACTION)
        log.info("%d rectified façades from %d shopping streets join the training set", len(shops), cfg.shop_streets)
        train_set = train_set + shops

    (out / "config.json").write_text(json.dumps(asdict(cfg), indent=1))
    model = FacadeNet()
    aug = AugmentConfig(size=cfg.crop, p_door_centre=cfg.door_crops, p_door_occluder=cfg.door_occluders)
    if cfg.resume and str(cfg.resume).endswith(".onnx"):
        # an exported model (the shipped one): its folded batch norms are measured again on
        # 32 plain training crops (a generator of its own, so the run's draws stay the same)
        calib_rng = np.random.default_rng(cfg.seed + 1)
        plain = AugmentConfig(size=cfg.crop, p_flip=0, p_blur=0, p_noise=0, p_jpeg=0, p_occluder=0,
                              p_invalid=0, p_vignette=0, p_lowres=0)
        picks = calib_rng.choice(len(train_set), size=min(32, len(train_set)), replace=False)
        crops = [random_crop(*train_set[i][:3], TRAIN_M_PER_PX, calib_rng, plain)[0] for i in picks]
        load_folded_onnx(model, cfg.resume, _normalise(np.stack(crops)))
        log.info("started from the exported model %s (batch norms calibrated on %d crops)", cfg.resume, len(crops))
    elif cfg.resume:
        state = torch.load(cfg.resume, map_location="cpu", weights_only=False)
        model.load_state_dict(state["model"])
        log.info("resumed weights from %s (epoch %s)", cfg.resume, state.get("epoch"))
    model = model.to(device)
    log.info("FacadeNet: %d parameters", count_parameters(model))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    weights = torch.tensor([1.0, 1.0, cfg.door_weight], device=device)
    steps_per_epoch = math.ceil(len(train_set) / cfg.batch)
    history = []
    best = -1.0
    t_start = time.time()
    for epoch in range(cfg.epochs):
        order = rng.permutation(len(train_set))
        losses = []
        for b in range(steps_per_epoch):
            progress = max((epoch + b / steps_per_epoch) / cfg.epochs,
                           (time.time() - t_start) / (60 * cfg.time_limit_min))
            lr = cfg.lr * min(1.0, (epoch * steps_per_epoch + b + 1) / 100)
            lr *= 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))
            for g in opt.param_groups:
                g["lr"] = max(lr, cfg.lr * 0.01)
            idx = order[b * cfg.batch:(b + 1) * cfg.batch]
            pairs = [random_crop(train_set[i][0], train_set[i][1], train_set[i][2], TRAIN_M_PER_PX, rng, aug)
                     for i in idx]
            x = _normalise(np.stack([p[0] for p in pairs])).to(device)
            y = torch.from_numpy(np.stack([p[1] for p in pairs]).astype(np.int64)).to(device)
            loss, ce = _loss(model(x), y, weights, cfg.gap_weight, cfg.gap_px, cfg.outline_weight, cfg.outline_px)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        elapsed = time.time() - t_start
        done = elapsed > 60 * cfg.time_limit_min or epoch == cfg.epochs - 1
        rec = {"epoch": epoch + 1, "loss": float(np.mean(losses)), "elapsed_s": round(elapsed)}
        if (epoch + 1) % cfg.val_every == 0 or done:
            rec.update(validate(model, val_set, device))
            if rec["window_iou"] > best:
                best = rec["window_iou"]
                torch.save({"model": model.state_dict(), "epoch": epoch + 1, "val": rec, "config": asdict(cfg)},
                           out / "best.pt")
        torch.save({"model": model.state_dict(), "epoch": epoch + 1, "config": asdict(cfg)}, out / "last.pt")
        history.append(rec)
        (out / "history.json").write_text(json.dumps(history, indent=1))
        log.info("%s", rec)
        if done:
            break
    return out / "best.pt"


def export_onnx(checkpoint: str | Path, onnx_path: str | Path, opset: int = 17) -> Path:
    """Export a checkpoint to ONNX (input ``image`` N×3×H×W, output ``logits``; dynamic N/H/W)."""
    import torch

    from facadex.training.network import FacadeNet

    model = FacadeNet()
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)
    model.load_state_dict(state["model"])
    model.eval()
    onnx_path = Path(onnx_path)
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, 3, 256, 256)
    torch.onnx.export(
        model, dummy, str(onnx_path), input_names=["image"], output_names=["logits"],
        dynamic_axes={"image": {0: "n", 2: "h", 3: "w"}, "logits": {0: "n", 2: "h", 3: "w"}},
        opset_version=opset, dynamo=False,
    )
    import onnx

    proto = onnx.load(str(onnx_path))
    for k, v in (("facadex.m_per_px", str(TRAIN_M_PER_PX)), ("facadex.classes", "background,window,door"),
                 ("facadex.normalise", "rgb/255, mean 0.485,0.456,0.406, std 0.229,0.224,0.225"),
                 ("facadex.data", "CMP Facade Database base (Tylecek & Sara, GCPR 2013), research use; "
                                  "facadex synthetic streets")):
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.save(proto, str(onnx_path))
    return onnx_path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--data", default=None, help="CMP folder or data root (default: ../shared/data or $FACADEX_DATA)")
    p.add_argument("--epochs", type=int, default=TrainConfig.epochs)
    p.add_argument("--minutes", type=float, default=TrainConfig.time_limit_min)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--resume", default=None,
                   help="start from this checkpoint's weights (.pt) or from an exported model (.onnx, e.g. the shipped one)")
    p.add_argument("--seed", type=int, default=TrainConfig.seed)
    p.add_argument("--lr", type=float, default=TrainConfig.lr)
    p.add_argument("--synthetic", type=int, default=TrainConfig.synthetic_streets, metavar="N",
                   help="render N synthetic streets as extra rectified training façades (0: CMP only; "
                        "cached in OUT/synthetic_train.npz)")
    p.add_argument("--shop-streets", type=int, default=TrainConfig.shop_streets, metavar="N",
                   help="also render N shopping streets (mostly shop fronts; cached in OUT/synthetic_shops.npz)")
    p.add_argument("--door-crops", type=float, default=TrainConfig.door_crops, metavar="P",
                   help="centre this share of the crops of images with doors on a door (default 0)")
    p.add_argument("--door-occluders", type=float, default=TrainConfig.door_occluders, metavar="P",
                   help="draw a car, person or tree over a door in this share of the crops holding one, "
                        "the door's truth kept in the loss (default 0)")
    p.add_argument("--door-weight", type=float, default=TrainConfig.door_weight, metavar="W",
                   help="cross-entropy weight of door pixels (default %(default)g)")
    p.add_argument("--outline-weight", type=float, default=TrainConfig.outline_weight, metavar="W",
                   help="cross-entropy weight of pixels within 2 px of an opening outline (default 1: off)")
    p.add_argument("--no-card", action="store_true", help="skip the evaluation + model card")
    p.add_argument("--no-quantise", action="store_true",
                   help=f"ship the float export as OUT/{MODEL} (default: OUT/{FLOAT_MODEL} quantised to int8)")
    p.add_argument("--export-only", default=None, metavar="CKPT",
                   help=f"only export CKPT to OUT/{FLOAT_MODEL} and OUT/{MODEL} (and write the card)")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    if a.export_only:
        onnx_path = export_models(a.export_only, a.out, resolve_data_root(a.data), quantise=not a.no_quantise)
        if not a.no_card:
            write_model_card(Path(a.out), onnx_path, resolve_data_root(a.data),
                             command=f"python -m facadex.training.train --out {a.out} --export-only {a.export_only}",
                             synthetic_streets=checkpoint_synthetic_streets(a.export_only))
        return 0
    run(a.out, a.data, a.epochs, a.minutes, a.device, a.threads, card=not a.no_card,
        resume=a.resume, lr=a.lr, synthetic=a.synthetic, seed=a.seed,
        door_crops=a.door_crops, door_weight=a.door_weight, outline_weight=a.outline_weight,
        door_occluders=a.door_occluders, shop_streets=a.shop_streets, quantise=not a.no_quantise)
    return 0


def export_models(checkpoint: str | Path, out: str | Path, data_root: str | Path, quantise: bool = True) -> Path:
    """Export ``checkpoint`` to ``OUT/facade_openings_fp32.onnx`` and quantise it to
    ``OUT/facade_openings.onnx``, calibrated on crops of the CMP training images and of the
    run's synthetic façades (``OUT/synthetic_train.npz`` when there); returns the model to ship."""
    out = Path(out)
    fp32 = export_onnx(checkpoint, out / FLOAT_MODEL)
    if not quantise:
        fp32.replace(out / MODEL)
        return out / MODEL
    cache = out / "synthetic_train.npz"
    synthetic = read_cache(cache) if cache.exists() else None
    crops = calibration_crops(data_root, TRAIN_M_PER_PX, synthetic)
    log.info("quantising %s on %d calibration crops", fp32, len(crops))
    return quantise_model(fp32, out / MODEL, crops)


def checkpoint_synthetic_streets(checkpoint: str | Path) -> int | None:
    """The ``synthetic_streets`` a checkpoint was trained with: from its own ``config``, else
    from the ``config.json`` of its run folder; None when neither records it."""
    import torch

    cfg = torch.load(checkpoint, map_location="cpu", weights_only=False).get("config")
    if cfg is None:  # an older checkpoint: its run folder may say
        return _trained_synthetic_streets(Path(checkpoint).parent)
    return int(cfg.get("synthetic_streets", 0))


def run(out, data=None, epochs=TrainConfig.epochs, minutes=TrainConfig.time_limit_min,
        device="cpu", threads=2, card=True, resume=None, lr=TrainConfig.lr,
        synthetic=TrainConfig.synthetic_streets, seed=TrainConfig.seed,
        door_crops=TrainConfig.door_crops, door_weight=TrainConfig.door_weight,
        outline_weight=TrainConfig.outline_weight, door_occluders=TrainConfig.door_occluders,
        shop_streets=TrainConfig.shop_streets, quantise=True) -> Path:
    """Train, export ``DIR/facade_openings_fp32.onnx`` and its int8 version ``DIR/facade_openings.onnx``
    (the float one itself with ``quantise=False``), and (optionally) write ``DIR/MODEL_CARD.md``."""
    data = resolve_data_root(data)
    cfg = TrainConfig(out=str(out), data_root=str(data), epochs=epochs, time_limit_min=minutes,
                      device=device, threads=threads, resume=resume, lr=lr,
                      synthetic_streets=synthetic, seed=seed, door_crops=door_crops,
                      door_weight=door_weight, outline_weight=outline_weight,
                      door_occluders=door_occluders, shop_streets=shop_streets)
    best = train(cfg)
    onnx_path = export_models(best, out, data, quantise)
    if card:
        write_model_card(Path(out), onnx_path, data, command=_command(cfg),
                         synthetic_streets=cfg.synthetic_streets)
    return onnx_path


def _command(cfg: TrainConfig) -> str:
    """The command line that repeats the run of ``cfg``: ``facadex train-detector`` (every
    option written here is one of its options), or ``python -m facadex.training.train`` for a
    fine-tuning run (``--resume``, ``--lr``)."""
    cmd = (f"facadex train-detector --out {cfg.out} --epochs {cfg.epochs} "
           f"--minutes {cfg.time_limit_min:g} --device {cfg.device} --synthetic {cfg.synthetic_streets}")
    if cfg.resume:
        cmd = f"python -m facadex.training.train --out {cfg.out} --resume {cfg.resume} --lr {cfg.lr:g} " \
              f"--epochs {cfg.epochs} --minutes {cfg.time_limit_min:g} --synthetic {cfg.synthetic_streets}"
    if cfg.threads != 2:
        cmd += f" --threads {cfg.threads}"
    if cfg.seed != TrainConfig.seed:
        cmd += f" --seed {cfg.seed}"
    if cfg.door_crops != TrainConfig.door_crops:
        cmd += f" --door-crops {cfg.door_crops:g}"
    if cfg.shop_streets != TrainConfig.shop_streets:
        cmd += f" --shop-streets {cfg.shop_streets}"
    if cfg.door_occluders != TrainConfig.door_occluders:
        cmd += f" --door-occluders {cfg.door_occluders:g}"
    if cfg.door_weight != TrainConfig.door_weight:
        cmd += f" --door-weight {cfg.door_weight:g}"
    if cfg.outline_weight != TrainConfig.outline_weight:
        cmd += f" --outline-weight {cfg.outline_weight:g}"
    return cmd


if __name__ == "__main__":
    raise SystemExit(main())
