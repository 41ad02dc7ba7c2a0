"""What a perspective photo sees of a façade: its frustum and its resolution there.

A panorama sees every direction; a photo only its frustum — points in front of the camera,
within the distortion model's valid radius and projecting inside the image
(:meth:`facadex.geometry.perspective.PerspectiveCamera.project`). View selection
(:func:`facadex.reconstruct.views.select_views`) counts a façade sample as visible from a
photo only inside that frustum, and measures the photo's resolution on the façade with the
pinhole projection: metres per photo pixel in the worst-resolved direction,
``1 / σ_min(J)``, ``J = ∂(col, row)/∂(u, v)`` by a central difference of ``step_m`` along
the façade's axes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from facadex.geometry.perspective import PerspectiveCamera

__all__ = ["frustum_masks", "photo_cameras", "photo_m_per_px"]


def photo_cameras(placed: Sequence) -> list[PerspectiveCamera | None]:
    """Each placed view's photo camera at its native size, ``None`` for a panorama.

    Anything without ``is_perspective`` (a panorama, a test stand-in) counts as a panorama.
    """
    return [p.photo_camera() if getattr(p, "is_perspective", False) else None for p in placed]


def frustum_masks(cameras: Sequence[PerspectiveCamera | None], which: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(Q, S)`` bool: sample ``s`` lies in the frustum of camera ``which[q]`` (always for panoramas)."""
    out = np.ones((len(which), points.shape[0]), dtype=bool)
    for q, i in enumerate(which):
        cam = cameras[i]
        if cam is not None:
            col, row, _ = cam.project(points)
            out[q] = cam.in_image(col, row)
    return out


def photo_m_per_px(camera: PerspectiveCamera, points, u_axes, v_axes, step_m: float = 0.05) -> np.ndarray:
    """Metres on the façade per photo pixel, worst direction, at ``points`` ``(S, 3)`` (inf where unseen).

    >>> from facadex.geometry.perspective import RadialIntrinsics
    >>> cam = PerspectiveCamera.from_pose([0, 0, 0], 0, 0, 0, RadialIntrinsics(0.5, 1000, 800))
    >>> float(photo_m_per_px(cam, [[0, 10, 0]], [[1, 0, 0]], [[0, 0, 1]])[0])  # 10 m / (0.5 · 1000 px)
    0.02
    """
    X = np.asarray(points, float).reshape(-1, 3)
    du = 0.5 * step_m * np.asarray(u_axes, float).reshape(-1, 3)
    dv = 0.5 * step_m * np.asarray(v_axes, float).reshape(-1, 3)
    cu1, ru1, _ = camera.project(X + du)
    cu0, ru0, _ = camera.project(X - du)
    cv1, rv1, _ = camera.project(X + dv)
    cv0, rv0, _ = camera.project(X - dv)
    J = np.stack([np.stack([cu1 - cu0, cv1 - cv0], -1), np.stack([ru1 - ru0, rv1 - rv0], -1)], -2) / step_m
    ok = np.all(np.isfinite(J), axis=(-2, -1))
    smin = np.linalg.svd(np.where(ok[:, None, None], J, 0.0), compute_uv=False)[:, -1]
    with np.errstate(divide="ignore"):
        return np.where(ok & (smin > 0), 1.0 / np.where(smin > 0, smin, 1.0), np.inf)
