"""Rectified synthetic façades as extra training data (no torch here).

CMP shows frontal, sharp, fully visible photographs; the pipeline hands the detector
façades rectified from panoramas: blurrier with distance and obliquity, partly black where
the panorama does not see the wall, partly hidden by trees, cars and poles. This module
renders procedural streets (:mod:`facadex.synthetic`), about half of whose façades wear a
**CMP training photo** (never a validation one, so the CMP scores stay clean), and
rectifies every façade a camera sees with the pipeline's own
:func:`facadex.panorama.rectify.rectify_facade`
(:func:`facadex.datasets.synthetic_split.synthetic_facades`).

Each sample is a training-set tuple ``(image, labels, m_per_px, weight)`` like the CMP
cache of :mod:`facadex.training.train`: labels 0/1/2 from the renderer's truth, and
:data:`~facadex.datasets.labels.IGNORE` wherever the truth is not visible (outside the
panorama's view, or behind an occluder: the renderer's depth disagrees with the wall), so
the loss neither rewards nor punishes guesses behind a tree.

Seeds start at :data:`FIRST_TRAIN_SEED`, far from the evaluation streets (seeds 1–3 of the
"synthetic" split, 202/303/405 of the accuracy benchmark). The set is cached in one
``.npz`` so that a resumed run does not render again.
"""

from __future__ import annotations

import inspect
import io
import json
import logging
import time
from pathlib import Path

import numpy as np

from facadex.datasets.cmp import read_split
from facadex.datasets.cmp_photos import cmp_photos
from facadex.datasets.labels import IGNORE
from facadex.datasets.synthetic_split import synthetic_facades
from facadex.errors import InputError
from facadex.fileio import atomic_write_bytes

log = logging.getLogger(__name__)

#: Bumped whenever the rendering or the photo choice changes what a cached set holds.
CACHE_VERSION = 2
#: First street seed used for training; evaluation streets use small seeds.
FIRST_TRAIN_SEED = 1000
#: Street kinds and panorama widths cycled over the seeds (the widths span a demo's
#: 2048 px to a survey camera's 8192 px, i.e. blurry to sharp at 20 px/m). "modern" comes
#: twice: its ribbon windows and curtain walls (glass bays between thin piers) are what
#: the detector misses most.
KINDS = ("canal", "modern", "mixed", "modern")
WIDTHS = (2048, 4096, 8192)
#: Shopping streets (:func:`facadex.synthetic.street.make_street` kind "shops": three in
#: four buildings a shop front), an optional second set: the shop entrances and glass doors
#: between shop windows that the detector misses on CMP. Their seeds start here, and fewer
#: of their façades wear a CMP photo (which would replace the rendered shop front).
SHOP_KINDS = ("shops",)
SHOP_FIRST_SEED = 2000
SHOP_PHOTO_FRACTION = 0.25


def cmp_training_photos(data_root: str | Path) -> list:
    """``(rgb, boxes, kinds)`` of every CMP image of the **training** split."""
    return cmp_photos(data_root, "train")


def build_synthetic_training_set(n_streets: int, data_root: str | Path, *, first_seed: int = FIRST_TRAIN_SEED,
                                 cameras_per_street: int = 3, photo_fraction: float = 0.5,
                                 kinds: tuple[str, ...] = KINDS) -> list:
    """Render ``n_streets`` streets and return their rectified façades as training tuples.

    ``kinds`` cycle over the seeds (:func:`facadex.datasets.synthetic_split.street_plan`);
    e.g. :data:`SHOP_KINDS` with :data:`SHOP_FIRST_SEED` for the shopping streets.
    """
    if n_streets < 1:
        raise InputError(f"n_streets must be >= 1, got {n_streets}")
    photos = cmp_training_photos(data_root)
    t0 = time.time()
    out = []
    seeds = range(first_seed, first_seed + n_streets)
    for _name, f in synthetic_facades(seeds=seeds, n_buildings=6, width=WIDTHS, kind=tuple(kinds),
                                     cameras_per_scene=cameras_per_street, photos=photos,
                                     photo_fraction=photo_fraction, max_angle_deg=65.0,
                                     max_distance_m=35.0, min_valid_fraction=0.25):
        labels = np.where(f.valid, f.classes, IGNORE).astype(np.uint8)
        out.append((np.ascontiguousarray(f.image), labels, float(f.m_per_px), 1.0))
    log.info("rendered %d synthetic training façades from %d streets in %.0f s",
             len(out), n_streets, time.time() - t0)
    return out


# the cache key is made from the real signature (defaults included), whatever is patched in
_BUILD_SIGNATURE = inspect.signature(build_synthetic_training_set)


def read_cache(cache_path: str | Path) -> list:
    """The ``(image, labels, m_per_px, 1.0)`` façades of a cache that :func:`load_or_build`
    wrote, whatever parameters made it."""
    with np.load(cache_path, allow_pickle=False) as z:
        return [(z[f"image{i}"], z[f"labels{i}"], float(z["m_per_px"][i]), 1.0) for i in range(int(z["count"]))]


def load_or_build(cache_path: str | Path, n_streets: int, data_root: str | Path, **kwargs) -> list:
    """The set cached at ``cache_path`` if it was made with the same parameters, else built and saved.

    The cache remembers every argument of :func:`build_synthetic_training_set` (defaults
    filled in), the street kinds and widths, :data:`CACHE_VERSION` and the CMP training
    split's names (a photo that has moved to the validation split must not stay in the
    training data); any difference renders the set again.
    """
    cache_path = Path(cache_path)
    bound = _BUILD_SIGNATURE.bind(n_streets, data_root, **kwargs)
    bound.apply_defaults()
    # "kinds" keeps its old place in the key, so a cache made before it was a parameter still matches
    args = {k: v for k, v in bound.arguments.items() if k not in ("data_root", "kinds")}
    key = json.dumps({"version": CACHE_VERSION, "kinds": tuple(bound.arguments["kinds"]), "widths": WIDTHS, **args,
                      "train_photos": sorted(read_split("train", data_root))}, sort_keys=True)
    if cache_path.exists():
        with np.load(cache_path, allow_pickle=False) as z:
            if "key" in z.files and str(z["key"]) == key:
                return read_cache(cache_path)
        log.info("synthetic cache %s was made with other parameters: rendering again", cache_path)
    samples = build_synthetic_training_set(n_streets, data_root, **kwargs)
    arrays = {"key": np.array(key), "count": np.int64(len(samples)),
              "m_per_px": np.array([s[2] for s in samples], np.float64)}
    for i, (img, lab, _, _) in enumerate(samples):
        arrays[f"image{i}"], arrays[f"labels{i}"] = img, lab
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(cache_path, buf.getvalue())
    return samples
