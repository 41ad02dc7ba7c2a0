"""``facadex evaluate-detector`` and ``facadex train-detector``: thin commands over
:mod:`facadex.detect.evaluate` and :mod:`facadex.training.train`."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import click

from facadex.cli.checks import detector_spec, output_in_existing_folder
from facadex.datasets.cmp import resolve_data_root
from facadex.detect.evaluate import evaluate_many, format_table
from facadex.detect.registry import get_detector
from facadex.errors import InputError
from facadex.fileio import atomic_write_text
from facadex.training.train import TrainConfig, run


@click.command("evaluate-detector")
@click.option("--detector", "specs", multiple=True, default=("default", "classical"), show_default=True,
              callback=detector_spec,
              help="Backend spec(s): default, onnx:PATH, classical, oracle. Repeat to compare.")
@click.option("--split", default="val", show_default=True, type=click.Choice(["val", "train", "toy", "synthetic", "photo"]))
@click.option("--data", default=None, help="CMP folder or data root (default: $FACADEX_DATA or ../shared/data).")
@click.option("--limit", type=int, default=None, help="Only the first N images of the split.")
@click.option("--threads", type=int, default=2, show_default=True, help="onnxruntime intra-op threads.")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, callback=output_in_existing_folder,
              help="Write the rows as JSON.")
def evaluate_detector(specs, split, data, limit, threads, json_out):
    """Score detector backends: pixel IoU, instance P/R/F1@0.5 and AP50 per class."""
    root = None if split in ("toy", "synthetic") else resolve_data_root(data)
    rows = evaluate_many([get_detector(s, threads=threads) for s in specs], split, root, limit)
    click.echo(format_table(rows))
    if json_out:
        atomic_write_text(json_out, json.dumps(rows, indent=1))


@click.command("train-detector")
@click.option("--out", required=True, type=click.Path(file_okay=False), callback=output_in_existing_folder,
              help="Output folder.")
@click.option("--data", default=None, help="CMP folder or data root.")
@click.option("--epochs", type=int, default=140, show_default=True)
@click.option("--minutes", type=float, default=50.0, show_default=True, help="Wall-clock budget.")
@click.option("--device", type=click.Choice(["cpu", "cuda"]), default="cpu", show_default=True)
@click.option("--threads", type=int, default=2, show_default=True, help="torch threads.")
@click.option("--synthetic", type=int, default=16, show_default=True, metavar="N",
              help="Synthetic streets rendered as extra rectified training façades (0: CMP only).")
@click.option("--shop-streets", type=int, default=TrainConfig.shop_streets, show_default=True, metavar="N",
              help="Also render N shopping streets (mostly shop fronts) as training façades.")
@click.option("--seed", type=int, default=TrainConfig.seed, show_default=True)
@click.option("--door-crops", type=float, default=TrainConfig.door_crops, show_default=True, metavar="P",
              help="Centre this share of the crops of images with doors on a door.")
@click.option("--door-occluders", type=float, default=TrainConfig.door_occluders, show_default=True, metavar="P",
              help="Draw a car, van, person or tree over a door in this share of the crops holding one, "
                   "the door's truth kept in the loss.")
@click.option("--door-weight", type=float, default=TrainConfig.door_weight, show_default=True, metavar="W",
              help="Cross-entropy weight of door pixels.")
@click.option("--outline-weight", type=float, default=TrainConfig.outline_weight, show_default=True, metavar="W",
              help="Cross-entropy weight of pixels within 2 px of an opening outline (1: off).")
def train_detector(out, data, epochs, minutes, device, threads, synthetic, shop_streets, seed, door_crops,
                   door_occluders, door_weight, outline_weight):
    """Train the window/door model on CMP (+ rectified synthetic façades), export ONNX and
    write the model card (needs torch)."""
    try:
        import torch  # noqa: F401
    except ImportError as exc:
        raise InputError("training needs torch: pip install 'facadex[train]' (torch==2.13.0)") from exc

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    path = run(out, resolve_data_root(data), epochs, minutes, device, threads, synthetic=synthetic,
               seed=seed, door_crops=door_crops, door_weight=door_weight, outline_weight=outline_weight,
               door_occluders=door_occluders, shop_streets=shop_streets)
    click.echo(f"model: {path}")
    click.echo(f"card:  {Path(out) / 'MODEL_CARD.md'}")
