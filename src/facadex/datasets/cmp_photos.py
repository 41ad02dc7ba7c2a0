"""CMP Facade Database images as façade photos for the synthetic renderer.

:func:`load_cmp_facade` reads one image with its window/door boxes, :func:`cmp_photos` a
whole split; the ``(rgb, boxes, kinds)`` triples they return are what
:func:`facadex.synthetic.scene.texture_with_photos` lays on procedural façades.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from facadex.datasets.cmp import CMP_DOOR, CMP_FACADE, CMP_WINDOW, cmp_dir, dedupe_boxes, parse_boxes, read_split
from facadex.errors import ImageError, InputError


def load_cmp_facade(jpg_path, *, crop_to_facade: bool = True) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Read a CMP Facade Database image and its window/door boxes.

    Returns the RGB image ``(H, W, 3)`` uint8, boxes ``(K, 4)`` in pixels
    ``(x0, y0, x1, y1)`` and their kinds ("window", "door"), from the ``.xml`` beside the
    ``.jpg``, read by :func:`facadex.datasets.cmp.parse_boxes` (whose ``<x>`` tags are
    **row** fractions; duplicate boxes dropped). With ``crop_to_facade`` the image is cut
    to the annotated "facade" box (the photos also show sky and neighbours) and the boxes
    are clipped to it.
    """
    path = Path(jpg_path)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ImageError(f"cannot read image {path}")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    xml_path = path.with_suffix(".xml")
    try:
        xml = xml_path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read CMP boxes {xml_path}: {exc}") from exc
    h, w = rgb.shape[:2]
    parsed = parse_boxes(xml, (h, w))
    openings = dedupe_boxes([b for b in parsed if b.label in (CMP_WINDOW, CMP_DOOR)])
    boxes = np.array([[b.c0, b.r0, b.c1, b.r1] for b in openings], dtype=np.float64).reshape(-1, 4)
    kinds = ["window" if b.label == CMP_WINDOW else "door" for b in openings]
    facade = [b for b in parsed if b.label == CMP_FACADE]
    if crop_to_facade and facade:
        x0, y0 = min(b.c0 for b in facade), min(b.r0 for b in facade)
        x1, y1 = max(b.c1 for b in facade), max(b.r1 for b in facade)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 - x0 > 8 and y1 - y0 > 8:
            rgb = np.ascontiguousarray(rgb[y0:y1, x0:x1])
            boxes = boxes - [x0, y0, x0, y0]
            boxes[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0, x1 - x0)
            boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0, y1 - y0)
            keep = (boxes[:, 2] - boxes[:, 0] > 1) & (boxes[:, 3] - boxes[:, 1] > 1)
            boxes = boxes[keep]
            kinds = [k for k, m in zip(kinds, keep) if m]
    return rgb, boxes, kinds


def cmp_photos(data_root, split: str) -> list[tuple[np.ndarray, np.ndarray, list[str]]]:
    """:func:`load_cmp_facade` of every image of a CMP split ("train" or "val",
    :func:`facadex.datasets.cmp.read_split`), in the split's order."""
    folder = cmp_dir(data_root)
    return [load_cmp_facade(folder / f"{name}.jpg") for name in read_split(split, data_root)]
