"""FRDS, the Façade Re-projection Dice Score of the reference method (Ma et al., Eq. 5).

    FRDS = 2 Σᵢ rpᵢ gtᵢ / (Σᵢ rpᵢ² + Σᵢ gtᵢ²)

over the N pixels of a perspective view of the façade, with ``rp`` the re-projected
openings (1 inside an opening, 0 elsewhere: "a virtual photo of the target façade taken at
the street view camera location", Section 3.5) and ``gt`` the image reference (the
segmentation's opening mask, Fig. 6(b)). For binary masks this is the Dice coefficient
``2 |A ∩ B| / (|A| + |B|)``.

Edge cases (the paper does not state them; our choices):

* both masks empty: the denominator is 0. The paper says "when the reprojection result
  perfectly matches the reference image, the FRDS value equals 1", and two empty masks
  match perfectly, so the score is 1.0 (``both_empty=`` changes it, e.g. to NaN to leave
  such façades out of a mean);
* one empty, the other not: 0.0 (the formula gives it);
* ``valid``: pixels outside it are dropped from every sum (the paper uses the whole image).

Note what FRDS measures: with the paper's own camera, re-projecting openings that were
back-projected through that same camera returns the detections' own outlines, so FRDS
against the segmentation only scores how well boxes fit the mask (the "circular"
evaluation of DESIGN.md), whatever the metric error on the wall.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from facadex.citymodel.facade import Facade
from facadex.citymodel.opening import Opening
from facadex.errors import GeometryError, InputError
from facadex.geometry.polygon import fill_polygons
from facadex.geometry.spherical import SphericalCamera
from facadex.panorama.rectified import RectifiedFacade
from facadex.reconstruct.paper_camera import as_pinhole, densify_uv


def _mask_values(mask, name: str) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2:
        raise InputError(f"{name} must be a 2D mask; got shape {m.shape}")
    m = m.astype(np.float64)
    if not np.all(np.isfinite(m)) or m.min(initial=0.0) < 0 or m.max(initial=0.0) > 1:
        raise InputError(f"{name} values must lie in [0, 1]")
    return m


def frds(pred_mask, ref_mask, *, valid=None, both_empty: float = 1.0) -> float:
    """FRDS (Eq. 5) of a re-projection mask against a reference mask.

    Parameters
    ----------
    pred_mask, ref_mask : (H, W) bool, or numbers in [0, 1]
        ``rp`` and ``gt``; Eq. 5 is applied to the values as they are (so soft masks
        give the soft Dice).
    valid : (H, W) bool, optional
        Pixels that count; all when omitted.
    both_empty : float
        Returned when both masks are empty (all zeros) on the counted pixels.

    Returns
    -------
    float in [0, 1].

    Examples
    --------
    >>> a = np.zeros((4, 4), bool); a[:, :2] = True
    >>> b = np.zeros((4, 4), bool); b[:, 1:3] = True
    >>> frds(a, a), frds(a, ~a), frds(a, b)
    (1.0, 0.0, 0.5)
    """
    # boolean masks are scored by counting pixels: the same float (sums of ones are exact
    # integers in float64), without float copies of the images
    binary = _is_bool_mask(pred_mask) and _is_bool_mask(ref_mask)
    rp = np.asarray(pred_mask) if binary else _mask_values(pred_mask, "pred_mask")
    gt = np.asarray(ref_mask) if binary else _mask_values(ref_mask, "ref_mask")
    if rp.shape != gt.shape:
        raise InputError(f"masks differ in shape: {rp.shape} vs {gt.shape}")
    if valid is not None:
        v = np.asarray(valid)
        if v.shape != rp.shape:
            raise InputError(f"valid must be {rp.shape}; got {v.shape}")
        v = v.astype(bool)
        rp, gt = (rp & v, gt & v) if binary else (rp[v], gt[v])
    if binary:
        den = float(np.count_nonzero(rp) + np.count_nonzero(gt))
        both = float(np.count_nonzero(rp & gt))
    else:
        den = float(np.sum(rp * rp) + np.sum(gt * gt))
        both = np.sum(rp * gt)
    if den == 0.0:
        return float(both_empty)
    return float(2.0 * both / den)


def _is_bool_mask(mask) -> bool:
    return isinstance(mask, np.ndarray) and mask.dtype == bool and mask.ndim == 2


def _opening_points(opening: Opening, facade: Facade, step_m: float | None) -> np.ndarray:
    if opening.facade_id != facade.facade_id:
        raise InputError(f"opening belongs to façade {opening.facade_id}, not {facade.facade_id}")
    poly = opening.polygon_uv if step_m is None else densify_uv(opening.polygon_uv, step_m)
    return facade.to_local(poly)


def reproject_openings(openings: Sequence[Opening], facade: Facade, camera, shape=None, *, step_m: float = 0.25) -> np.ndarray:
    """Rasterise openings re-projected into a perspective view: the paper's "virtual photo".

    Parameters
    ----------
    openings : sequence of Opening
        On ``facade``.
    facade : Facade
    camera : PinholeCamera, PaperCamera or PerspectiveCrop (its true camera)
        The view; its image size is the mask's unless ``shape`` says otherwise.
    shape : (H, W), optional
        Must equal the camera's image size when given.
    step_m : float
        Edges are densified to this spacing on chained façades (on a planar façade a
        straight edge stays straight and its vertices suffice).

    Returns
    -------
    (H, W) bool, True where a pixel centre is inside a re-projected opening
    (:func:`facadex.reconstruct.paper_camera.fill_polygons`).

    Raises
    ------
    GeometryError
        An opening vertex at or behind the camera (no clipping is attempted).
    """
    cam = as_pinhole(camera)
    if shape is not None and tuple(shape)[:2] != cam.shape:
        raise InputError(f"shape {tuple(shape)[:2]} differs from the camera's image size {cam.shape}")
    polys = []
    for op in openings:
        xy, depth = cam.project(_opening_points(op, facade, None if facade.is_planar else step_m))
        if np.any(~(depth > 0)):
            raise GeometryError(f"an opening of façade {facade.facade_id} lies behind the camera")
        polys.append(xy)
    return fill_polygons(polys, cam.shape)


def frds_for_facade(openings: Sequence[Opening], facade: Facade, crop_or_camera, reference_mask, *, valid=None, both_empty: float = 1.0) -> float:
    """FRDS of openings re-projected through a perspective camera vs a reference mask.

    This is the paper's evaluation (Section 3.5): ``camera`` is the paper's estimate
    (its own score) or a crop's true camera (a fair re-projection); ``reference_mask`` is
    the opening mask in that crop (e.g. the segmentation's, or the truth's).
    """
    ref = np.asarray(reference_mask)
    pred = reproject_openings(openings, facade, crop_or_camera, ref.shape[:2])
    return frds(pred, ref, valid=valid, both_empty=both_empty)


def reproject_openings_to_rectified(openings: Sequence[Opening], rectified: RectifiedFacade) -> np.ndarray:
    """Rasterise openings into a rectified façade image (the exact pipeline's own view).

    There the mapping is linear (:meth:`RectifiedFacade.uv_to_px`), so FRDS against the
    detector's mask in the rectified view is ``frds(reproject_openings_to_rectified(...),
    mask)``: as circular as the paper's, and reported only for comparison.
    """
    polys = []
    for op in openings:
        if op.facade_id != rectified.facade_id:
            raise InputError(f"opening belongs to façade {op.facade_id}, not {rectified.facade_id}")
        polys.append(rectified.uv_to_px(op.polygon_uv))
    return fill_polygons(polys, rectified.shape)


def _wrap_diff(d: np.ndarray, width: int) -> np.ndarray:
    return (d + width / 2.0) % width - width / 2.0


def reproject_openings_to_panorama(
    openings: Sequence[Opening], facade: Facade, camera: SphericalCamera, shape, *, step_m: float = 0.1
) -> np.ndarray:
    """Rasterise openings re-projected into an equirectangular panorama.

    Edges are densified to ``step_m`` on the wall (straight wall edges are curves in the
    panorama), projected with the exact spherical camera, unwrapped across the left/right
    seam and filled (twice where an opening straddles the seam).

    Parameters
    ----------
    openings : sequence of Opening
    facade : Facade
    camera : SphericalCamera
        Rescaled to ``shape``'s width when it differs.
    shape : (H, W) with ``W == 2 H``
        The panorama's size (the mask's).

    Returns
    -------
    (H, W) bool

    Raises
    ------
    GeometryError
        An opening that surrounds a pole of the panorama (directly above or below the
        camera) or contains the camera centre.
    """
    H, W = (int(s) for s in tuple(shape)[:2])
    if W != 2 * H or H <= 0:
        raise InputError(f"an equirectangular panorama has W = 2 H; got {(H, W)}")
    cam = camera if camera.width == W else camera.with_width(W)
    polys = []
    for op in openings:
        col, row, rng = cam.project(_opening_points(op, facade, step_m))
        if np.any(~(rng > 0)):
            raise GeometryError(f"an opening of façade {facade.facade_id} passes through the camera centre")
        steps = _wrap_diff(np.diff(col), W)
        c = np.concatenate([[col[0]], col[0] + np.cumsum(steps)])
        closing = c[-1] + _wrap_diff(col[0] - col[-1], W) - c[0]
        if abs(closing) > W / 2:
            raise GeometryError(f"an opening of façade {facade.facade_id} surrounds a pole of the panorama")
        xy = np.stack([c, row], axis=-1)
        polys.append(xy)
        if c.min() < -0.5:
            polys.append(xy + [W, 0.0])
        if c.max() > W - 0.5:
            polys.append(xy - [W, 0.0])
    return fill_polygons(polys, (H, W))


__all__ = [
    "frds",
    "frds_for_facade",
    "reproject_openings",
    "reproject_openings_to_panorama",
    "reproject_openings_to_rectified",
]
