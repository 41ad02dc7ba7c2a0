"""The CMP Facade Database (base) as window/door training and evaluation data.

No torch here: the evaluation of a detector reads CMP through this module from a plain
install. Torch lives in :mod:`facadex.training`.

What we read
------------
``cmp_bNNNN.jpg`` (rectified façade photo), ``cmp_bNNNN.png`` (palette label image,
1 background … 3 window, 4 door, 8 blind …) and ``cmp_bNNNN.xml`` (one axis-aligned box per
annotated object, normalised coordinates). The xml boxes are stored as
``<x>r0</x><x>r1</x><y>c0</y><y>c1</y>``: despite the tag names, ``x`` is the **row**
fraction and ``y`` the **column** fraction (checked against the label image: window boxes
read this way hold 84 % window + 9 % blind pixels, read the other way round they miss).

The target: whole openings
--------------------------
An energy modeller needs the whole opening, including a closed blind or shutter. The png
labels a blind as ``8`` on top of the window, so the png window class alone cuts openings
into pieces. We build the target from the xml object boxes: inside each window (door) box,
the pixels labelled window, door or blind — with the holes of that union filled — become
window (door). Where the png shows window/door pixels outside every box (rare annotation
gaps) they keep their png class. Arched windows stay arched (the box corners above an arch
are façade in the png and stay background), so the model can learn non-rectangular tops.

Scale
-----
CMP images have no metric scale. We assign one per image from its annotation: the median
window-box height is taken as :data:`ASSUMED_WINDOW_HEIGHT_M` (1.5 m), which makes
``m_per_px``. This is the scale the model is trained at (resampled to
:data:`facadex.training.train.TRAIN_M_PER_PX`) and the scale handed to detectors in the CMP
evaluation. It uses the annotation for scale only (never for positions); in the real
pipeline the rectified façade's scale is known exactly.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from scipy import ndimage

from facadex.datasets.labels import CLASS_NAMES
from facadex.errors import InputError

#: Height given to the median CMP window to fix an image's scale.
ASSUMED_WINDOW_HEIGHT_M = 1.5

CMP_FACADE, CMP_WINDOW, CMP_DOOR, CMP_BLIND = 2, 3, 4, 8
SPLIT_FILE = Path(__file__).with_name("cmp_val_split.txt")

_OBJ = re.compile(
    r"<x>([^<]+)</x><x>([^<]+)</x><y>([^<]+)</y><y>([^<]+)</y></points><label>(\d+)</label>"
)


@dataclass(frozen=True)
class CmpBox:
    """One xml object box in pixels: rows ``[r0, r1)``, columns ``[c0, c1)``."""

    label: int
    r0: int
    r1: int
    c0: int
    c1: int

    @property
    def height(self) -> int:
        return self.r1 - self.r0


@dataclass(frozen=True)
class CmpSample:
    """One CMP façade with its three-class target.

    Attributes
    ----------
    name : str
        ``cmp_bNNNN``.
    image : (H, W, 3) uint8 RGB
    classes : (H, W) uint8
        0 background, 1 window, 2 door (whole openings, see the module text).
    instances : (H, W) int32
        0 background, k > 0 the k-th opening (one per de-duplicated xml box).
    instance_kinds : tuple of str
        ``instance_kinds[k - 1]`` is the class name of instance ``k``.
    m_per_px : float
        Assigned scale (see the module text).
    """

    name: str
    image: np.ndarray = field(repr=False)
    classes: np.ndarray = field(repr=False)
    instances: np.ndarray = field(repr=False)
    instance_kinds: tuple[str, ...]
    m_per_px: float


def resolve_data_root(data: str | Path | None = None) -> str:
    """The data folder that holds ``cmp/``: ``data`` if given, else ``$FACADEX_DATA``, else
    ``../shared/data`` beside the working directory or beside this source checkout."""
    if data:
        return str(data)
    env = os.environ.get("FACADEX_DATA")
    if env:
        return env
    for guess in (Path.cwd().parent / "shared" / "data",
                  Path(__file__).resolve().parents[3].parent / "shared" / "data"):
        if guess.is_dir():
            return str(guess)
    raise InputError("where is the data folder (the one holding cmp/)? pass --data or set FACADEX_DATA")


def cmp_dir(data_root: str | Path) -> Path:
    """The folder with ``cmp_b*.jpg`` under a data root (``…/data`` or ``…/cmp/base``)."""
    root = Path(data_root)
    for cand in (root, root / "base", root / "cmp" / "base"):
        if any(cand.glob("cmp_b*.jpg")):
            return cand
    raise InputError(f"no CMP images (cmp_b*.jpg) under {root}")


def list_names(data_root: str | Path) -> list[str]:
    """All sample names (``cmp_bNNNN``) that have jpg, png and xml, sorted."""
    d = cmp_dir(data_root)
    return sorted(
        p.stem for p in d.glob("cmp_b*.jpg")
        if p.with_suffix(".png").exists() and p.with_suffix(".xml").exists()
    )


def read_split(split: str, data_root: str | Path) -> list[str]:
    """Names of the ``"train"`` or ``"val"`` split.

    ``val`` is the fixed list in ``cmp_val_split.txt`` (committed); ``train`` is every
    other name present under ``data_root``.
    """
    val = [s.strip() for s in SPLIT_FILE.read_text().splitlines()
           if s.strip() and not s.startswith("#")]
    if split == "val":
        return val
    if split == "train":
        vs = set(val)
        return [n for n in list_names(data_root) if n not in vs]
    raise InputError(f"unknown CMP split {split!r}; valid: 'train', 'val'")


def make_split(names: list[str], fraction: float = 0.15, seed: int = 13) -> list[str]:
    """The seeded validation choice that wrote ``cmp_val_split.txt``.

    >>> make_split([f"n{i}" for i in range(20)], 0.1, seed=1)
    ['n10', 'n8']
    """
    rng = np.random.default_rng(seed)
    k = int(round(len(names) * fraction))
    pick = rng.choice(len(names), size=k, replace=False)
    return sorted(names[i] for i in pick)


def parse_boxes(xml_text: str, shape: tuple[int, int]) -> list[CmpBox]:
    """The object boxes of one CMP xml, in pixels of an image of ``shape`` (H, W).

    >>> t = "<object><points><x>0.1</x><x>0.3</x><y>0.5</y><y>0.9</y></points>"
    >>> t += "<label>3</label></object>"
    >>> parse_boxes(t, (100, 200))
    [CmpBox(label=3, r0=10, r1=30, c0=100, c1=180)]
    """
    h, w = shape
    text = re.sub(r"\s+", "", xml_text)
    out = []
    for m in _OBJ.finditer(text):
        a, b, c, d = (float(v) for v in m.groups()[:4])
        r0, r1 = sorted((a, b))
        c0, c1 = sorted((c, d))
        box = CmpBox(int(m.group(5)), int(round(r0 * h)), int(round(r1 * h)),
                     int(round(c0 * w)), int(round(c1 * w)))
        if box.r1 > box.r0 and box.c1 > box.c0:
            out.append(box)
    return out


def dedupe_boxes(boxes: list[CmpBox], iou_max: float = 0.5) -> list[CmpBox]:
    """Drop boxes overlapping an earlier box of the same label by IoU > ``iou_max``."""
    keep: list[CmpBox] = []
    for b in boxes:
        dup = False
        for k in keep:
            if k.label != b.label:
                continue
            ih = min(b.r1, k.r1) - max(b.r0, k.r0)
            iw = min(b.c1, k.c1) - max(b.c0, k.c0)
            if ih <= 0 or iw <= 0:
                continue
            inter = ih * iw
            union = (b.r1 - b.r0) * (b.c1 - b.c0) + (k.r1 - k.r0) * (k.c1 - k.c0) - inter
            if inter / union > iou_max:
                dup = True
                break
        if not dup:
            keep.append(b)
    return keep


def build_target(labels: np.ndarray, boxes: list[CmpBox]):
    """Whole-opening class and instance images from the png labels and the xml boxes.

    Returns ``(classes, instances, kinds)`` as described in :class:`CmpSample`. Doors are
    painted after windows, so a door box wins where the two overlap.
    """
    h, w = labels.shape
    classes = np.zeros((h, w), np.uint8)
    instances = np.zeros((h, w), np.int32)
    opening_px = np.isin(labels, (CMP_WINDOW, CMP_DOOR, CMP_BLIND))
    kinds: list[str] = []
    ordered = [b for b in boxes if b.label == CMP_WINDOW] + [b for b in boxes if b.label == CMP_DOOR]
    for b in dedupe_boxes(ordered):
        sub = opening_px[b.r0:b.r1, b.c0:b.c1]
        fill = ndimage.binary_fill_holes(sub)
        if fill.sum() < 0.2 * fill.size:  # the png disagrees with the box: trust the box
            fill = np.ones_like(fill)
        cls = 1 if b.label == CMP_WINDOW else 2
        classes[b.r0:b.r1, b.c0:b.c1][fill] = cls
        kinds.append(CLASS_NAMES[cls])
        instances[b.r0:b.r1, b.c0:b.c1][fill] = len(kinds)
    # png openings outside every box keep their class (no instance)
    outside = classes == 0
    classes[outside & (labels == CMP_WINDOW)] = 1
    classes[outside & (labels == CMP_DOOR)] = 2
    return classes, instances, tuple(kinds)


def estimate_m_per_px(boxes: list[CmpBox]) -> float:
    """Scale of a CMP image: median window-box height ↦ 1.5 m (doors if no window)."""
    hs = [b.height for b in boxes if b.label == CMP_WINDOW]
    if not hs:
        hs = [b.height / 1.5 for b in boxes if b.label == CMP_DOOR]  # doors ≈ 2.25 m
    if not hs:
        return 0.02
    return ASSUMED_WINDOW_HEIGHT_M / float(np.median(hs))


@lru_cache(maxsize=64)
def load_sample(name: str, data_root: str) -> CmpSample:
    """Read one CMP sample (cached per process)."""
    d = cmp_dir(data_root)
    try:
        image = np.asarray(Image.open(d / f"{name}.jpg").convert("RGB"))
        labels = np.asarray(Image.open(d / f"{name}.png"))
        xml = (d / f"{name}.xml").read_text(errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read CMP sample {name} under {d}: {exc}") from exc
    if labels.shape != image.shape[:2]:
        raise InputError(f"{name}: label image {labels.shape} does not match {image.shape[:2]}")
    boxes = parse_boxes(xml, labels.shape)
    classes, instances, kinds = build_target(labels, boxes)
    return CmpSample(name, image, classes, instances, kinds, estimate_m_per_px(boxes))


def resample(sample: CmpSample, m_per_px: float) -> CmpSample:
    """The sample resampled to ``m_per_px`` (area for the image, nearest for labels)."""
    f = sample.m_per_px / m_per_px
    h, w = sample.classes.shape
    nh, nw = max(8, int(round(h * f))), max(8, int(round(w * f)))
    interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
    image = cv2.resize(sample.image, (nw, nh), interpolation=interp)
    classes = cv2.resize(sample.classes, (nw, nh), interpolation=cv2.INTER_NEAREST)
    instances = cv2.resize(sample.instances, (nw, nh), interpolation=cv2.INTER_NEAREST)
    return CmpSample(sample.name, image, classes, instances, sample.instance_kinds,
                     sample.m_per_px * w / nw)
