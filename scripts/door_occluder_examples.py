"""Draw docs/img/detector-door-occluders.png: training crops with a street occluder over a door.

    python scripts/door_occluder_examples.py [--data DATA] [--seed 0] [--n 4] [--out PNG]

CMP **training** images with a door, drawn in a seeded order, each cropped as the training
does with ``--door-crops 1 --door-occluders 1`` (``facadex.training.augment.random_crop``:
the crop centred on a door, a car, van, person or tree drawn in front of it) and every other
augmentation off, so the picture shows the occluder alone; the door truth of the crop, which
the loss keeps, is outlined in blue (its bounding boxes).
"""
import argparse
from pathlib import Path

import cv2
import numpy as np

from facadex.datasets.cmp import load_sample, read_split, resample, resolve_data_root
from facadex.training.augment import AugmentConfig, random_crop
from facadex.training.evidence import DOOR_RGB, write_png
from facadex.training.train import CACHE_M_PER_PX, TRAIN_M_PER_PX

ROOT = Path(__file__).resolve().parents[1]
OCCLUDER_ONLY = AugmentConfig(corner_sigma_px=0.0, p_flip=0, p_blur=0, p_noise=0, p_jpeg=0, p_occluder=0,
                              p_invalid=0, p_vignette=0, p_lowres=0, p_door_centre=1.0, p_door_occluder=1.0)


def door_boxes(labels: np.ndarray, image: np.ndarray) -> np.ndarray:
    """``image`` with the bounding box of each door region of ``labels`` drawn in blue."""
    out = image.copy()
    n, _, stats, _ = cv2.connectedComponentsWithStats((labels == 2).astype(np.uint8), connectivity=8)
    for x, y, w, h, _area in stats[1:n]:
        cv2.rectangle(out, (int(x), int(y)), (int(x + w - 1), int(y + h - 1)), DOOR_RGB, 1)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n", type=int, default=4, help="crops side by side")
    p.add_argument("--out", default=str(ROOT / "docs" / "img" / "detector-door-occluders.png"))
    a = p.parse_args(argv)
    root = resolve_data_root(a.data)
    rng = np.random.default_rng(a.seed)
    names = read_split("train", root)
    panels = []
    for i in rng.permutation(len(names)):
        sample = resample(load_sample(names[i], root), CACHE_M_PER_PX)
        load_sample.cache_clear()
        if not (sample.classes == 2).any():
            continue
        image, labels = random_crop(sample.image, sample.classes, sample.m_per_px, TRAIN_M_PER_PX, rng,
                                    OCCLUDER_ONLY)
        if not (labels == 2).any():  # the perspective residue is off, but a door may still be cut off
            continue
        panels.append(door_boxes(labels, image))
        print(names[i])
        if len(panels) == a.n:
            break
    write_png(a.out, np.concatenate(panels, axis=1), levels=32)  # posterised: a smaller PNG
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
