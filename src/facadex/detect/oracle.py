"""The oracle detector: openings read from per-pixel truth, to test geometry without detection.

A renderer gives per-pixel truth panoramas (instance ids and classes); rectified with
nearest-neighbour sampling they become label images on the façade. The oracle turns them
into :class:`~facadex.detect.base.Detection` records exactly as a perfect detector would:
one per instance id, class by majority vote, a rectangle where the instance fills its
bounding box (≥ ``rect_fill_min``, corners filled: see
:func:`facadex.detect.postprocess.is_rectangular`), else its simplified contour polygon. What the façade
image does not show is not invented: an instance that lies mostly (``>
max_invalid_fraction``) under the invalid mask is dropped, the rest is clipped to its valid
pixels. No size plausibility is applied (that is the detector's guess, not truth).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from facadex.detect.base import Detection
from facadex.detect.postprocess import check_inputs, contour_polygon, is_rectangular, rectangle_px
from facadex.errors import DetectorError, InputError

_KINDS = {1: "window", 2: "door"}


class OracleDetector:
    """A detector that reads the truth (see the module text).

    Parameters
    ----------
    instance_ids, classes : (H, W) int, optional
        Label images for :meth:`detect`; :meth:`detect_labels` takes them per call.
    rect_fill_min : float
        An instance filling less of its bounding box becomes a polygon.
    max_invalid_fraction : float
        Instances with more of their pixels invalid are dropped.
    """

    name = "oracle"

    def __init__(self, instance_ids: np.ndarray | None = None, classes: np.ndarray | None = None,
                 rect_fill_min: float = 0.9, max_invalid_fraction: float = 0.5,
                 polygon_tol_px: float = 1.0):
        self.instance_ids = instance_ids
        self.classes = classes
        self.rect_fill_min = rect_fill_min
        self.max_invalid_fraction = max_invalid_fraction
        self.polygon_tol_px = polygon_tol_px

    def detect(self, image: np.ndarray, valid: np.ndarray, m_per_px: float) -> list[Detection]:
        """The openings of the label images given at construction (``image`` is unused)."""
        if self.instance_ids is None or self.classes is None:
            raise DetectorError("the oracle needs label images: OracleDetector(instance_ids, classes) "
                                "or OracleDetector().detect_labels(...)")
        return self.detect_labels(self.instance_ids, self.classes, valid, m_per_px)

    def detect_labels(self, instance_ids: np.ndarray, classes: np.ndarray, valid: np.ndarray,
                      m_per_px: float) -> list[Detection]:
        """Openings from label images.

        Parameters
        ----------
        instance_ids : (H, W) int
            0 where no opening, k > 0 for the pixels of opening k.
        classes : (H, W) int
            0 background, 1 window, 2 door.
        valid : (H, W) bool
        m_per_px : float

        Returns
        -------
        list of Detection, ordered by instance id, score 1.
        """
        instance_ids = np.asarray(instance_ids)
        classes = np.asarray(classes)
        if instance_ids.ndim != 2 or not np.issubdtype(instance_ids.dtype, np.integer):
            raise InputError(f"instance_ids must be (H, W) integers; got {instance_ids.shape} {instance_ids.dtype}")
        if classes.shape != instance_ids.shape or not np.issubdtype(classes.dtype, np.integer):
            raise InputError(f"classes must be (H, W) integers like instance_ids {instance_ids.shape}; "
                             f"got {classes.shape} {classes.dtype}")
        check_inputs(None, valid, m_per_px, instance_ids.shape)
        valid = np.asarray(valid, dtype=bool)
        ids = np.where(instance_ids > 0, instance_ids, 0).astype(np.int64)
        if ids.max(initial=0) == 0:
            return []
        # a compact relabelling keeps find_objects small for sparse ids
        uniq, inv = np.unique(ids, return_inverse=True)
        compact = inv.reshape(ids.shape)
        out = []
        for k, sl in enumerate(ndimage.find_objects(compact), start=1):
            if sl is None:
                continue
            inst = compact[sl] == k
            total = inst.sum()
            vis = inst & valid[sl]
            if total - vis.sum() > self.max_invalid_fraction * total or vis.sum() < 1:
                continue
            votes = np.bincount(classes[sl][vis].clip(0, 2).ravel(), minlength=3)
            cls = int(np.argmax(votes[1:]) + 1)
            if votes[cls] == 0:
                continue
            rr, cc = np.nonzero(vis)
            r0, r1, c0, c1 = rr.min(), rr.max(), cc.min(), cc.max()
            R, C = sl[0].start, sl[1].start
            if is_rectangular(vis[r0:r1 + 1, c0:c1 + 1], self.rect_fill_min):
                poly = rectangle_px(C + c0, R + r0, C + c1, R + r1)
            else:
                poly = contour_polygon(vis, self.polygon_tol_px, offset=(C, R))
                if poly is None:
                    poly = rectangle_px(C + c0, R + r0, C + c1, R + r1)
            out.append(Detection(kind=_KINDS[cls], polygon_px=poly, score=1.0))
        return out
