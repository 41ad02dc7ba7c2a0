"""Panorama pose refinement: fit camera x, y, z and heading to the façades' outline edges.

GPS and heading errors of a street-level panorama (≈ 1 m, ≈ 1°) move every projected
façade by tens of pixels; rectification and fusion then put the openings decimetres off.
The city model itself is a strong cue: the outline of each visible façade (its vertical
wall edges and its roof/top line) shows in the panorama as a strong intensity step, against
the sky or the neighbouring wall. :func:`refine_pose` fits a 4-parameter correction
``(dx, dy, dz, dheading)`` that moves the projected outline onto those steps.

Method (a moving-edges / ICP scheme, coarse to fine):

1. **Model edges.** Every façade outline edge except the bottom one (the ground line,
   hidden by cars and low in contrast; ``use_ground_line`` adds it) is densified every
   ``step_m`` in the façade's (u, v) frame, each point with its 3D tangent. Every
   ``holdout_every``-th point is **held out**: the fit never sees it, the judge does.
   The non-vertical edges above the foot (eaves, ridges, gables) are the **roofline**.
2. **Visibility** (once, at the given pose). A point is kept when its façade faces the
   camera, it is not occluded (``raycaster.blocked`` when a
   :class:`~facadex.geometry.raycast.RayCaster` is given, otherwise a ray test against all
   the façades' own polygons), it lies within ±80° of the horizon and, when ``usable`` is
   given, on a usable pixel (not the recording car / nadir band).
3. **Image evidence.** A gradient image of the panorama (grey, Gaussian blur, Sobel) at
   widths ``W/8, W/4, W/2, W`` with ``W = min(image width, work_width)`` — a fixed working
   resolution, whatever the input's size — and the **sky** (:func:`facadex.reconstruct.sky.sky_mask`:
   bright, smooth, connected to the zenith; found at 1024 px) as a second gradient image
   per level. Each projected outline point samples ``|∇I · n|`` along its image normal
   ``n`` within ``±search_px`` and takes the strongest peak (sub-pixel parabola) above
   ``min_gradient``, mildly preferring the near ones; each roofline point does the same on
   the sky's edge. Points without such a peak do not take part (no contrast, or no sky).
4. **Fit.** ``scipy.optimize.least_squares`` (within the bounds, analytic Jacobian) of the
   signed normal distances ``n · (found − projected(p))`` of the edge points and, weighted
   by ``sky_weight``, of the roofline points to the sky's edge (at the coarser levels, where
   it steers the fit clear of window bands and cornices; the finest level fits the edges
   alone: as precise, and cheaper); **iteratively reweighted**
   (Cauchy weights: the edge of a car, a tree or a neighbour the model lacks weighs almost
   nothing) with the metadata pose as a **Gaussian prior** (:data:`PRIOR_SIGMA`, worth
   :data:`PRIOR_POINTS` points; none on z when the height is unknown), which holds the
   directions the outline leaves free. The search is repeated from the new pose (a few
   rounds per level). **Unknown height** (``z_range``: the table gives no elevation, e.g.
   a camera on a bridge): a 1-D scan over z every ``z_step_m`` at the coarsest level,
   scored by the edge and sky costs, gives the start (and the runner-up basin one more).
   The coarsest level starts from there. When the given pose already fits the edges at
   the finest level (the fit's points and the held-out ones, cost ≤ ``good_cost_px``;
   the height known), it is **confirmed before any fit** (``starts == 0``: an exact pose
   costs the edge images, the sky and two cost evaluations, about 0.1 s). When it fits, or
   the first fit, carried through every level, ends within 0.15 m / 0.15° of it at such a
   cost, the pose is good and nothing else is tried (``starts == 1``); otherwise ten more
   starts around it (heading ±1.5°, x/y ±1 m, diagonals) escape a wrong basin, and the
   finest-level cost plus the prior's pull (:data:`BASIN_PRIOR_PX` per σ²) picks the basin.
   **A measured levelling** (``level``: pitch and roll from the vertical edges,
   :func:`facadex.reconstruct.level.measure_tilt`, or a function that measures them) is
   asked for only when the given pose was not confirmed that way, and used only when the
   held-out outline points at the given position come ``level_min_gain_px`` closer with it
   (``PoseRefinement.levelled``); the fit then starts from the levelled camera, and
   :meth:`PoseRefinement.apply` sets the pitch and roll even where the fit is refused.
5. **The judge** (evidence the fit did not minimise). The fit is *accepted* when it lies
   inside the bounds with at least ``min_edges`` supported points, its cost on the
   **held-out points** (mean capped normal distance to the nearest strong edge at the
   finest level, no-edge points counting as the cap) ends at most ``good_cost_px`` or
   falls by ``min_gain`` (relative) and never rises by more than :data:`MAX_HELD_OUT_RISE_PX`, and the share of
   the roofline drawn **over the sky** (its pixel just inside the façade is sky) does not
   rise by more than ``max_sky_gain``; otherwise it is *refused* and the original pose is
   kept (``accepted=False``; ``reason`` and :meth:`PoseRefinement.note` say why). An
   accepted fit that is good but not ``min_gain`` better on the held-out points confirms
   the given pose, which is kept (:data:`CONFIRMED`).
6. **The rescue** (:func:`refine_pose`; :func:`fit_pose` is steps 1–5; panoramas only, a
   perspective photo's refusal stands). A fit the judge refuses (not for want of edges)
   is tried again with evidence the outline fit does not use: the **vertical edges**
   measured at the fit's width (:func:`facadex.reconstruct.level.measure_tilt`, ≈ 0.1 s)
   level a camera whose given pitch and roll are off by more than :data:`GROSS_TILT_DEG`
   (beyond what leaning walls bias the measurement), and the fit runs again from the
   levelled camera; the levelling is kept unless that fit is refused and the held-out
   outline at the given position gets clearly worse with it (:data:`LEVEL_VETO_PX`: a
   refused fit's outline is weak evidence). Then, where the height
   was given, the **height is searched** within ``± RESCUE_HEIGHT_M`` of it, not below the
   local ground (a wrong datum, a camera on a bridge: beyond the fit's ``± max_height_m``),
   with the levelling in effect. Each is judged again by step 5; the first accepted wins.
   A pose that is confirmed or accepted at once never pays for it, nor does a refused fit
   whose start has its **non-vertical outline edges** (eaves, ridges) on their image
   edges: their median distance to them at the pose the fit starts from (the given pose,
   or its levelled camera where a ``level`` was confirmed; ``vertical_offset_px``) at most
   :data:`RESCUE_MIN_OFFSET_PX` (stated at 2048 px, scaled to the fit's working width:
   :func:`at_work_width`). What the rescue mends lifts or lowers them by pixels (a
   tilt by a sine of the bearing, a height error by the inverse distance), while the
   outline cost of an exact pose may be as high as that of a wrong one (a street with
   little contrast: edges not found count as the cap).
7. **The tilt check** (:func:`refine_pose`, panoramas only). An outline fit can absorb a
   real tilt into position and heading and still be accepted (a 1° roll: the camera
   0.2–0.4 m off). A fit accepted as ``"ok"`` that leaves its roofline more than
   :data:`TILT_CHECK_OFFSET_PX` off the image's (``vertical_offset_after_px``, scaled as
   the rescue's; fits of a plain position and heading error leave 0.08–0.23 px at 2048 px,
   up to three quarters of it) has its vertical edges
   measured as in step 6; grossly off the given levelling, the fit runs again from the
   levelled camera and replaces the first where the judge accepts it and its held-out
   cost is no more than :data:`MAX_HELD_OUT_RISE_PX` higher.

Heading convention: ``R_local_from_cam = Rz(−heading) · Rx(pitch) · Ry(roll)``
(docs/conventions.md), so a heading change ``dh`` is ``Rz(−dh) · R``; pitch and roll are kept
(or replaced by a confirmed levelling, never fitted: at façade distances they trade with
the height almost exactly).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.optimize import least_squares

from facadex.errors import FacadexError, ImageError, InputError
from facadex.geometry.polygon import points_in_polygon
from facadex.geometry.rotation import R_local_from_cam, rot_z
from facadex.geometry.spherical import angles_to_pixel
from facadex.panorama.record import PlacedPanorama
from facadex.reconstruct.level import measure_tilt
from facadex.reconstruct.sky import sky_mask


@dataclass(frozen=True)
class PoseRefinement:
    """The outcome of :func:`refine_pose`.

    Attributes
    ----------
    position : (3,) float64
        Camera centre to use, local frame: the refined one when ``accepted``, else the
        original.
    heading_grid_deg : float
        Grid heading to use (refined when ``accepted``, else the original).
    delta : (4,) float64
        The fitted correction ``(dx_m, dy_m, dz_m, dheading_deg)`` (reported also when it
        was rejected; it is applied only when ``accepted``).
    cost_before, cost_after : float
        Mean capped normal distance (pixels of the finest search level) from the projected
        outline points the fit used to the nearest strong image edge, at the original and
        the fitted pose.
    n_edges : int
        Outline points with a contrasting image edge at the fitted pose.
    accepted : bool
        Whether the judge accepted the fit: the pose to use is then the fitted one
        (``reason == "ok"``) or, where the fit ended good but not clearly better on the
        held-out points, the given one, confirmed (``reason ==`` :data:`CONFIRMED`).
    reason : str
        ``"ok"`` or :data:`CONFIRMED` when accepted, else why not.
    work_width : int
        Width (pixels) of the finest search level; the costs are in its pixels.
    starts : int
        Coarse-level starts fitted: 0 when the given pose fitted the edges well enough to be
        confirmed before any fit, 1 when it was recognised as good after the first fit,
        else ``n_starts`` (one more with a second height basin).
    held_out_before, held_out_after : float
        The same cost on the held-out outline points (the fit never saw them): the judge.
    sky_inside_before, sky_inside_after : float
        Share of the roofline points whose pixel just inside the façade is sky (a model
        drawn over the sky): the judge's second test; NaN without sky or roofline.
    height_searched : bool
        Whether the camera height was unknown and scanned (``z_range``).
    level_deg : (float, float) or None
        A measured levelling ``(pitch_deg, roll_deg)`` that was tried (``level``), else None.
    levelled : bool
        Whether that levelling was confirmed by the outline (held-out edges at the given
        position at least ``level_min_gain_px`` closer) — or, in the rescue of a refused
        fit (:func:`refine_pose`), measured from the vertical edges grossly off the given
        one and not contradicted by the outline (:data:`LEVEL_VETO_PX`) — and used: the fit
        ran on it, and :meth:`apply` sets it even where the fit itself was refused.
    level_held_out, level_table_held_out : float
        The held-out cost at the given position with the tried levelling and with the
        table's pitch and roll (NaN without a levelling to try).
    rescue : str
        What the rescue of a refused fit, or the tilt check of an accepted one, did
        (:func:`refine_pose`), empty when neither ran.
    vertical_offset_px : float
        Median normal distance (pixels of the finest level) from the non-vertical outline
        edges (eaves, ridges, roof lines: within 60° of horizontal on the image) at the pose
        the fit starts from to the image edges found for them: how far a tilt or a height
        error lifts or lowers the model on the image (:data:`RESCUE_MIN_OFFSET_PX`); NaN
        where not measured (a pose confirmed before any fit, fewer than
        :data:`MIN_OFFSET_EDGES` such edges found).
    vertical_offset_after_px : float
        The same at the fitted pose of a fit accepted as ``"ok"`` (NaN otherwise): what is
        left there, the cue of the tilt check (:data:`TILT_CHECK_OFFSET_PX`).
    no_evidence : bool
        Whether the fit was refused for want of evidence (no façade outline, too few
        visible outline points or contrasting edges) rather than on the judge's: such a
        refusal is not rescued.
    """

    position: np.ndarray
    heading_grid_deg: float
    delta: np.ndarray
    cost_before: float
    cost_after: float
    n_edges: int
    accepted: bool
    reason: str
    work_width: int = 0
    starts: int = 0
    held_out_before: float = float("nan")
    held_out_after: float = float("nan")
    sky_inside_before: float = float("nan")
    sky_inside_after: float = float("nan")
    height_searched: bool = False
    level_deg: tuple[float, float] | None = None
    levelled: bool = False
    level_held_out: float = float("nan")
    level_table_held_out: float = float("nan")
    rescue: str = ""
    vertical_offset_px: float = float("nan")
    vertical_offset_after_px: float = float("nan")
    no_evidence: bool = False

    @property
    def residual_px(self) -> float:
        """Held-out edge cost of the pose in use (the fitted one when accepted, else the
        given one): what fusion weighs a view's pose by; NaN when nothing was measured."""
        return float(self.held_out_after if self.accepted and self.reason != CONFIRMED else self.held_out_before)

    def note(self, image_id: str) -> str:
        """One line for the run summary: accepted or refused, why, and the judge's evidence."""
        dx, dy, dz, dh = self.delta
        verdict = ("accepted" + (" (given pose confirmed)" if self.reason == CONFIRMED else "") if self.accepted
                   else f"refused ({self.reason})")
        parts = [f"pose of {image_id} {verdict}: fit dx {dx:+.2f} m, dy {dy:+.2f} m, dz {dz:+.2f} m"
                 f"{' (height searched)' if self.height_searched else ''}, heading {dh:+.2f}°"]
        if np.isfinite(self.held_out_before) and np.isfinite(self.held_out_after):
            parts.append(f"held-out edges {self.held_out_before:.2f} → {self.held_out_after:.2f} px")
        if np.isfinite(self.sky_inside_before) and np.isfinite(self.sky_inside_after):
            parts.append(f"roofline over sky {self.sky_inside_before:.0%} → {self.sky_inside_after:.0%}")
        parts.append(f"at {self.work_width} px")
        if self.level_deg is not None:
            verb = "levelled" if self.levelled else "levelling not applied"
            parts.append(f"{verb}: measured pitch {self.level_deg[0]:+.2f}°, roll {self.level_deg[1]:+.2f}°, held-out "
                         f"edges at the given position {self.level_table_held_out:.2f} → {self.level_held_out:.2f} px")
        if self.rescue:
            parts.append(f"rescue: {self.rescue}")
        return "; ".join(parts)

    def apply(self, placed: PlacedPanorama) -> PlacedPanorama:
        """``placed`` with this position and heading (unchanged when not accepted) and, when
        ``levelled``, the measured pitch and roll."""
        out = replace(placed, position=np.array(self.position, dtype=np.float64),
                      heading_grid_deg=float(self.heading_grid_deg))
        if self.levelled:
            out = replace(out, record=replace(out.record, pitch_deg=float(self.level_deg[0]),
                                              roll_deg=float(self.level_deg[1])))
        return out


def corrected_panorama(placed: PlacedPanorama, refinement: PoseRefinement) -> PlacedPanorama:
    """The corrected :class:`PlacedPanorama` (same as ``refinement.apply(placed)``)."""
    return refinement.apply(placed)


# ----------------------------------------------------------------------------- model edges


@dataclass(frozen=True)
class _EdgePoints:
    points: np.ndarray  # (N, 3) local
    tangents: np.ndarray  # (N, 3) unit, along the outline edge
    normals: np.ndarray  # (N, 3) outward façade normal at the point


def _outline_points(facades: Sequence, step_m: float, min_height_m: float = 0.0, ground: bool = False) -> _EdgePoints:
    """Points every ``step_m`` along the façades' outline edges except the bottom one, or
    (``ground=True``) along the bottom one only: the ground line."""
    pts, tans, nors = [], [], []
    for f in facades:
        poly = np.asarray(f.polygon_uv, dtype=np.float64)
        if poly.shape[0] < 3:
            continue
        v_min = poly[:, 1].min()
        a, b = poly, np.roll(poly, -1, axis=0)
        seg_len = np.linalg.norm(b - a, axis=1)
        bottom = (a[:, 1] < v_min + 0.3) & (b[:, 1] < v_min + 0.3)
        keep = (bottom if ground else ~bottom) & (seg_len > 0.3)
        if not np.any(keep):
            continue
        a, b, seg_len = a[keep], b[keep], seg_len[keep]
        n = np.maximum(np.ceil(seg_len / step_m).astype(int), 1)
        e = np.repeat(np.arange(a.shape[0]), n)
        # sample centres of n equal pieces (corners themselves are left out: ambiguous)
        k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        s = (k + 0.5) / n[e]
        uv = a[e] + s[:, None] * (b[e] - a[e])
        # the street level is cluttered (cars, trees, people): only the ground line itself
        hi = np.ones(uv.shape[0], bool) if ground else uv[:, 1] >= v_min + min_height_m
        uv, e = uv[hi], e[hi]
        if uv.shape[0] == 0:
            continue
        X = f.to_local(uv)
        eps = 1e-3 * (b[e] - a[e]) / seg_len[e, None]
        T = f.to_local(uv + eps) - f.to_local(uv - eps)
        T /= np.maximum(np.linalg.norm(T, axis=1, keepdims=True), 1e-12)
        segs = f.segments
        seg_normals = np.stack([sg.normal for sg in segs])
        N = seg_normals[f.segment_index(uv[:, 0])] if len(segs) > 1 else np.broadcast_to(seg_normals[0], X.shape)
        pts.append(X)
        tans.append(T)
        nors.append(np.asarray(N, dtype=np.float64))
    if not pts:
        z = np.zeros((0, 3))
        return _EdgePoints(z, z, z)
    return _EdgePoints(np.concatenate(pts), np.concatenate(tans), np.concatenate(nors))


def _occluded_by_facades(C: np.ndarray, X: np.ndarray, facades: Sequence, margin_m: float = 0.1) -> np.ndarray:
    """Whether a façade polygon lies between the camera and each point (not within ``margin_m`` of it)."""
    V = X - C
    L = np.linalg.norm(V, axis=1)
    t_max = 1.0 - margin_m / np.maximum(L, 1e-9)
    out = np.zeros(X.shape[0], dtype=bool)
    for f in facades:
        poly = np.asarray(f.polygon_uv, dtype=np.float64)
        for sg in f.segments:
            den = V @ sg.normal
            with np.errstate(divide="ignore", invalid="ignore"):
                t = ((sg.origin - C) @ sg.normal) / den
            cand = (~out) & np.isfinite(t) & (t > 1e-6) & (t < t_max)
            if not np.any(cand):
                continue
            ci = np.flatnonzero(cand)
            H = C + t[ci, None] * V[ci]
            u = (H - sg.origin) @ sg.u_axis + sg.u_start
            v = (H - sg.origin) @ sg.v_axis
            on = (u >= sg.u_start - 1e-6) & (u <= sg.u_end + 1e-6)
            if not np.any(on):
                continue
            ci, u, v = ci[on], u[on], v[on]
            out[ci[points_in_polygon(u, v, poly)]] = True
    return out


# ----------------------------------------------------------------------------- image side


def _gradient_pyramid(image: np.ndarray, widths: Sequence[int]):
    gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    levels = []
    for w in widths:
        g = gray if w == gray.shape[1] else cv2.resize(gray, (w, w // 2), interpolation=cv2.INTER_AREA)
        g = cv2.GaussianBlur(g.astype(np.float32), (0, 0), 1.0)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        levels.append((w, gx, gy))
    return levels


#: ``PoseRefinement.reason`` of an accepted fit that keeps the given pose (good, not clearly better).
CONFIRMED = "ok (given pose confirmed)"

#: Standard deviations of the metadata pose's prior: x, y, z (m), heading (°).
PRIOR_SIGMA = np.array([1.5, 1.5, 0.7, 1.0])
#: The prior weighs as much as this many edge points one pixel off (edge residuals share
#: model errors, so they are far fewer independent measurements than points).
PRIOR_POINTS = 50.0

#: Cost (pixels of the finest level) a basin pays per σ² of prior distance when basins are compared.
BASIN_PRIOR_PX = 0.1

#: Width at which the sky is found (it is a coarse region; its edge is refined per level).
SKY_WIDTH = 1024
#: Weakest step of the blurred sky mask (0 → 1) that counts as the sky's edge.
SKY_MIN_STEP = 0.05


def _reduced_to(image: np.ndarray, width: int) -> np.ndarray:
    if image.shape[1] == width:
        return image
    return cv2.resize(image, (width, width // 2), interpolation=cv2.INTER_AREA)


def _mask_pyramid(mask: np.ndarray, widths: Sequence[int], valid: np.ndarray | None = None):
    """Gradient levels (as :func:`_gradient_pyramid`) of a boolean mask, resampled to each
    width; zero where ``valid`` (same shape as ``mask``) is False."""
    m = mask.astype(np.float32)
    levels = []
    for w in widths:
        inter = cv2.INTER_AREA if w < m.shape[1] else cv2.INTER_LINEAR
        g = m if w == m.shape[1] else cv2.resize(m, (w, w // 2), interpolation=inter)
        g = cv2.GaussianBlur(g, (0, 0), 1.0)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        if valid is not None:
            ok = cv2.resize(valid.astype(np.uint8), (w, w // 2), interpolation=cv2.INTER_NEAREST).astype(bool)
            gx[~ok] = 0.0
            gy[~ok] = 0.0
        levels.append((w, gx, gy))
    return levels


def _project(X: np.ndarray, C: np.ndarray, R: np.ndarray, width: int):
    """(col in [0, W), row, elevation in rad) of local points for camera centre ``C``, ``R_local_from_cam`` ``R``."""
    d = (X - C) @ R  # = R^T (X - C) per row: camera-frame vectors
    az = np.arctan2(d[:, 0], d[:, 1])
    el = np.arcsin(np.clip(d[:, 2] / np.maximum(np.linalg.norm(d, axis=1), 1e-12), -1.0, 1.0))
    col, row = angles_to_pixel(az, el, width)
    return col, row, el


def _project_jacobian(X: np.ndarray, C: np.ndarray, R: np.ndarray, width: int):
    """(col, row, ∂col/∂p, ∂row/∂p) of local points; ``p = (dx, dy, dz, dheading_deg)``.

    The derivatives are analytic (four finite-difference projections per Jacobian cost
    four times as much): with ``d = Rᵀ (X − C)``, ``az = atan2(d₀, d₁)``,
    ``el = atan2(d₂, ρ)``, ``ρ = |(d₀, d₁)|``, a shift ``t`` gives ``∂d/∂t = −R`` (rows) and
    a heading change ``θ`` (``R → Rz(−θ) R``) gives ``∂d/∂θ = −((X − C) K) R`` with ``K``
    the cross-product matrix of the z axis.
    """
    V = X - C
    d = V @ R
    rho2 = d[:, 0] ** 2 + d[:, 1] ** 2
    rho = np.sqrt(np.maximum(rho2, 1e-24))
    r2 = rho2 + d[:, 2] ** 2
    az = np.arctan2(d[:, 0], d[:, 1])
    el = np.arctan2(d[:, 2], rho)
    col, row = angles_to_pixel(az, el, width)
    # ∂d/∂p, (N, 3 components, 4 parameters)
    Jd = np.empty((X.shape[0], 3, 4))
    Jd[:, :, :3] = -R.T[None]
    VK = np.stack([V[:, 1], -V[:, 0], np.zeros_like(V[:, 0])], axis=1)
    Jd[:, :, 3] = -(VK @ R) * (np.pi / 180.0)
    daz = (d[:, 1, None] * Jd[:, 0] - d[:, 0, None] * Jd[:, 1]) / np.maximum(rho2, 1e-24)[:, None]
    k = -d[:, 2] / (rho * np.maximum(r2, 1e-24))
    del_ = (k * d[:, 0])[:, None] * Jd[:, 0] + (k * d[:, 1])[:, None] * Jd[:, 1] + (rho / np.maximum(r2, 1e-24))[:, None] * Jd[:, 2]
    s = width / (2.0 * np.pi)
    return col, row, s * daz, -s * del_


def _wrap(dc: np.ndarray, width: int) -> np.ndarray:
    return np.mod(dc + width / 2.0, width) - width / 2.0


def _pose(C0, R0, p):
    return C0 + p[:3], rot_z(-np.radians(p[3])) @ R0


def _image_normals(E: _EdgePoints, C, R, width, col, row):
    c2, r2, _ = _project(E.points + 0.05 * E.tangents, C, R, width)
    tx, ty = _wrap(c2 - col, width), r2 - row
    nrm = np.hypot(tx, ty)
    ok = nrm > 1e-6
    nx, ny = np.where(ok, -ty / np.where(ok, nrm, 1.0), 0.0), np.where(ok, tx / np.where(ok, nrm, 1.0), 0.0)
    return nx, ny, ok


def _search(level, col, row, nx, ny, radius: int, min_gradient: float):
    """Signed offset (px, along n) of the strongest ``|∇I·n|`` peak within ±radius, NaN if none."""
    width, gx, gy = level
    off = np.arange(-radius, radius + 1, dtype=np.float32)
    mx = (col[:, None] + off[None, :] * nx[:, None]).astype(np.float32)
    my = (row[:, None] + off[None, :] * ny[:, None]).astype(np.float32)
    mx = np.mod(mx, np.float32(width))  # the panorama wraps around in azimuth
    sx = cv2.remap(gx, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    sy = cv2.remap(gy, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    prof = np.abs(sx * nx[:, None].astype(np.float32) + sy * ny[:, None].astype(np.float32))
    score = prof * (1.0 - 0.3 * (off / max(radius, 1)) ** 2)[None, :]
    k = np.argmax(score, axis=1)
    i = np.arange(prof.shape[0])
    peak = prof[i, k]
    kk = np.clip(k, 1, 2 * radius - 1)
    a, b, c = prof[i, kk - 1], prof[i, kk], prof[i, kk + 1]
    den = a - 2 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        sub = np.where((den < 0) & (k == kk), 0.5 * (a - c) / den, 0.0)
    s = k - radius + np.clip(sub, -0.5, 0.5)
    interior = (k > 0) & (k < 2 * radius)  # a peak at the window's end is only a slope
    good = (peak >= min_gradient) & interior
    return np.where(good, s, np.nan)


# ----------------------------------------------------------------------------- main


#: A measured vertical this far (degrees) off the given levelling levels the camera without
#: the outline's confirmation (:func:`refine_pose`): beyond the bias of leaning walls and
#: poles (up to 0.7° on the shared panoramas, whose levelling is good to 0.3°).
GROSS_TILT_DEG = 0.75
#: Rise (pixels) of the held-out cost at the given position that vetoes such a levelling.
#: A refused fit's outline is weak evidence (on the shared panoramas a right levelling of a
#: 1° table error raised it by up to 0.57 px), so it vetoes only a clear contradiction.
LEVEL_VETO_PX = 1.0
#: Share of the image that must show the scene (``usable``) for the rescue to measure the
#: vertical edges: a panorama (less its nadir band), not a photo resampled onto one.
MIN_USABLE_FOR_TILT = 0.5
#: Median distance (pixels at the :data:`WORK_WIDTH` of 2048 px: at a fit's working width
#: ``W`` it is ``W / WORK_WIDTH`` of this, :func:`at_work_width`, so the same angle) from the
#: start pose's non-vertical outline edges to their image edges
#: (``PoseRefinement.vertical_offset_px``) up to which a refused fit is not rescued. The errors the rescue mends lift or lower those edges by
#: pixels: on synthetic streets at 2048 px (14 camera spots, JPEG and noise) z +1.5 m,
#: z +3 m, pitch 1° and roll 0.75° or 1° give 1.39-4.50 px (z -1.5 m, the fit's own reach,
#: 0.69 once); on the shared Amsterdam panoramas, right or perturbed (their models' roofs
#: are approximate), 0.79-4.6 px. Exact poses leave 0.07-0.20 px on the same streets and
#: 0.09-0.49 px on 59 of the 60 panoramas of the 2048- and 4096-px synthetic tiles (the
#: other 0.68: it pays for a rescue that finds nothing, as every refused fit did before).
RESCUE_MIN_OFFSET_PX = 0.5
#: Roofline offset left at an accepted fit's pose (``vertical_offset_after_px``; pixels at
#: the :data:`WORK_WIDTH` of 2048 px, scaled as :data:`RESCUE_MIN_OFFSET_PX`) above which
#: its vertical edges are checked for a tilt the fit absorbed into position and heading
#: (:func:`refine_pose`). On synthetic streets at 2048 px (10 camera spots) fits accepted
#: from 1 m / 1° errors leave 0.08-0.23 px; those accepted with a 1° roll left in the table
#: (8 of 20 such cases; the rest are refused, and rescued) leave 0.33-2.30 px, their
#: positions 0.22-0.39 m off.
TILT_CHECK_OFFSET_PX = 0.3
#: Fewest such edges with an image edge found that measure that offset (fewer: not measured,
#: and a refused fit is rescued).
MIN_OFFSET_EDGES = 10
#: Half-width (m) of the height window searched when a given height's fit is refused.
RESCUE_HEIGHT_M = 5.0

#: Outline cost (pixels of the finest level) of a good pose (:func:`fit_pose` ``good_cost_px``).
GOOD_COST_PX = 2.0
#: Default width (pixels) of the fit's finest search level (:func:`fit_pose` ``work_width``).
WORK_WIDTH = 2048
#: Default bound (m) of the fit's height change when the height is given (``max_height_m``).
MAX_HEIGHT_M = 1.5
#: Default fall (pixels) of the held-out cost that confirms a levelling (``level_min_gain_px``).
LEVEL_MIN_GAIN_PX = 0.25
#: Most the held-out cost (pixels of the finest level) may rise and a fit still be accepted
#: (the judge), and a tilt check's levelled fit still replace the first.
MAX_HELD_OUT_RISE_PX = 0.25


def at_work_width(px: float, work_width: int) -> float:
    """``px`` pixels stated at the :data:`WORK_WIDTH` of 2048 px, in pixels of a fit at
    ``work_width`` (the same angle on the panorama; ``px`` itself where the width is unknown).

    >>> at_work_width(0.5, 2048), at_work_width(0.5, 1024), at_work_width(0.5, 0)
    (0.5, 0.25, 0.5)
    """
    return float(px) * work_width / WORK_WIDTH if work_width > 0 else float(px)

#: Camera heights above the local ground searched when the table gives no elevation
#: (a car mast, a tripod, a bicycle, a camera on a bridge or a balcony), metres.
UNKNOWN_HEIGHT_RANGE_M = (0.5, 15.0)


def refine_pose(image: np.ndarray, placed: PlacedPanorama, facades: Sequence, *, rescue: bool = True,
                tilt_check: bool = True, gross_tilt_deg: float = GROSS_TILT_DEG,
                rescue_height_m: float = RESCUE_HEIGHT_M, **options) -> PoseRefinement:
    """Refine a panorama's camera position and heading against the façades' outlines; where
    the judge refuses the fit, try once more with evidence the outline fit does not use.

    The fit itself is :func:`fit_pose` (its parameters, passed as ``options``, are
    documented there; the module docstring says how it works). A panorama's fit it refuses
    on the judge's evidence (not for want of edges) is **rescued** (``rescue``) in two
    steps, each judged again by the same judge. A perspective photo
    (``placed.is_perspective``) is not rescued: its refused fit is returned as it is (its
    resampled frame's edges would count as verticals, and the height search is not
    measured on photos).

    1. **The vertical edges** (at least :data:`MIN_USABLE_FOR_TILT` of the panorama
       ``usable``; skipped where the first fit already confirmed a ``level`` option). The
       panorama's true vertical is measured from its vertical edges at the fit's own width
       (:func:`facadex.reconstruct.level.measure_tilt`, about 0.1 s at 2048 px). Where it
       is off the given pitch and roll by more than ``gross_tilt_deg`` — more than the
       lean of real walls and poles biases it (up to 0.7° on the shared panoramas) — and
       by more than :data:`~facadex.reconstruct.level.TILT_MIN_SIGMAS` standard errors
       (:meth:`~facadex.reconstruct.level.Tilt.differs_from`), the camera is levelled by
       the measurement and fitted again from there. The levelling is kept (``levelled``)
       unless that fit is refused and the held-out outline cost at the given position
       rises with it by more than :data:`LEVEL_VETO_PX`; then it is dropped and the first
       fit's refusal stands. A failed
       measurement is noted and skipped.
    2. **The height.** Where the height was given (no ``z_range``) and the fit is still
       refused, the height is searched within ``± rescue_height_m`` of the given one (a
       table's elevation in the wrong datum, a camera on a bridge; the fit's own bounds are
       ``± max_height_m``), never lower than the local ground (:func:`local_ground_z`)
       plus the least of :data:`UNKNOWN_HEIGHT_RANGE_M`, the prior on z dropped, with the
       levelling in effect (a confirmed ``level`` option or one kept by step 1, else the
       table's): the coarse height scan first, and a fit only where its best height lies
       beyond ``± max_height_m`` (nearer, the refused fit has already been there).

    The first of these the judge accepts is returned; otherwise the refusal (with the
    levelling, when one was kept). ``PoseRefinement.rescue`` says which step ran and what
    it found. A pose that the judge accepts or confirms at once pays nothing for this, nor
    does a refused fit whose start pose (the given one, levelled where ``level`` was
    confirmed) has its non-vertical outline edges on the image's (``vertical_offset_px`` at
    most :data:`RESCUE_MIN_OFFSET_PX`, scaled to the fit's width: :func:`at_work_width`): a tilt beyond
    :data:`GROSS_TILT_DEG` or a height off by more than ``max_height_m``, all the rescue
    can mend, would lift or lower them by pixels. Its note says so.

    Parameters
    ----------
    image, placed, facades
        As :func:`fit_pose`.
    rescue : bool
        Whether a refused fit is rescued.
    tilt_check : bool
        Whether a fit accepted as ``"ok"`` that leaves its roofline more than
        :data:`TILT_CHECK_OFFSET_PX` (scaled to the fit's width) off the image's has its vertical edges measured (as in
        step 1): where they are grossly off the given levelling, the fit runs again from the
        levelled camera, and that fit is kept when the judge accepts it and its held-out
        cost is at most :data:`MAX_HELD_OUT_RISE_PX` above the first's (the fit had absorbed a tilt into the
        position and heading). ``rescue`` notes what it found.
    gross_tilt_deg : float
        Smallest difference (degrees) between the measured and the given vertical that
        levels the camera without the outline's confirmation.
    rescue_height_m : float
        Half-width of the height window of step 2.
    **options
        The fit's settings (:func:`fit_pose`).

    Returns
    -------
    PoseRefinement
    """
    res = fit_pose(image, placed, facades, **options)
    if (tilt_check and res.accepted and res.reason == "ok" and not res.levelled and not placed.is_perspective
            and res.vertical_offset_after_px > at_work_width(TILT_CHECK_OFFSET_PX, res.work_width)):
        return _checked_tilt(image, placed, facades, res, gross_tilt_deg, options)
    if not rescue or res.accepted or res.no_evidence or placed.is_perspective:
        return res
    min_offset = at_work_width(RESCUE_MIN_OFFSET_PX, res.work_width)
    if res.vertical_offset_px <= min_offset:
        # the start pose's eaves and ridges sit on their image edges: the errors the rescue
        # mends (a gross tilt, a height off by metres) would lift or lower them by pixels
        return replace(res, rescue=f"not tried: the roofline at the start pose is {res.vertical_offset_px:.2f} px off "
                                   f"its image edges (≤ {min_offset:.2g} px at {res.work_width} px: no gross tilt "
                                   f"or height error)")
    notes: list[str] = [f"roofline {res.vertical_offset_px:.2f} px off its image edges at the start pose"]
    rec = placed.record
    if not res.levelled:
        res = _rescue_levelling(image, placed, facades, res, notes, gross_tilt_deg, options)
        if res.accepted:
            return replace(res, rescue="; ".join(notes))
    if options.get("z_range") is None and rescue_height_m > 0:
        start = (replace(placed, record=replace(rec, pitch_deg=float(res.level_deg[0]), roll_deg=float(res.level_deg[1])))
                 if res.levelled else placed)
        z0 = float(np.asarray(start.position)[2])
        lo, hi = z0 - rescue_height_m, z0 + rescue_height_m
        ground = local_ground_z(facades)
        if ground is not None:
            lo = max(lo, ground + UNKNOWN_HEIGHT_RANGE_M[0])  # a camera stands above the ground
        if lo < hi:
            searched = fit_pose(image, start, facades, **{**options, "level": None, "z_range": (lo, hi),
                                                            "z_beyond_m": float(options.get("max_height_m", MAX_HEIGHT_M))})
            window = (f"±{rescue_height_m:g} m" if lo == z0 - rescue_height_m
                      else f"{lo - z0:+.1f} … +{rescue_height_m:g} m (floored above the ground)")
            notes.append(f"height searched within {window}{' (levelled)' if res.levelled else ''}: "
                         + ("accepted" if searched.accepted else f"refused ({searched.reason})"))
            if searched.accepted:
                keep = {k: getattr(res, k) for k in ("levelled", "level_deg", "level_held_out", "level_table_held_out")}
                return replace(searched, rescue="; ".join(notes), **keep)
    return replace(res, rescue="; ".join(notes))


def _gross_tilt(image, placed, notes: list[str], gross_tilt_deg: float, options: dict):
    """The panorama's vertical edges measured at the fit's width where they are grossly off
    the given levelling (:data:`GROSS_TILT_DEG` and :meth:`Tilt.differs_from`), else None;
    ``notes`` gets what was seen."""
    usable = options.get("usable")
    # a photo made into a panorama (usable inside its frame only) has the frame's edges for
    # verticals: its levelling is not measured here
    if usable is not None and float(np.mean(usable)) < MIN_USABLE_FOR_TILT:
        return None
    img = np.asarray(image)
    try:
        # at the fit's width (≈ 2000 px: the detector searches at 0.8, level.detector_scale)
        tilt = measure_tilt(_reduced_to(img, min(img.shape[1], int(options.get("work_width", WORK_WIDTH))) // 2 * 2))
    except (FacadexError, cv2.error, MemoryError) as exc:  # optional evidence: the refusal stands
        notes.append(f"vertical edges not measured: {exc}")
        return None
    if tilt is None:
        notes.append("vertical edges: too few to measure the levelling")
        return None
    rec = placed.record
    off = tilt.off_deg(rec.pitch_deg, rec.roll_deg)
    if not (off > gross_tilt_deg and tilt.differs_from(rec.pitch_deg, rec.roll_deg)):
        notes.append(f"vertical edges: {off:.2f}° off the given levelling (± {tilt.se_deg:.2f}°), kept")
        return None
    return tilt


def _levelled_start(placed, tilt):
    """``placed`` with the measured pitch and roll."""
    return replace(placed, record=replace(placed.record, pitch_deg=tilt.pitch_deg, roll_deg=tilt.roll_deg))


def _tilt_seen(tilt, placed, held_given: float, held_levelled: float) -> str:
    """What the vertical edges said, for the notes."""
    off = tilt.off_deg(placed.record.pitch_deg, placed.record.roll_deg)
    return (f"vertical edges: pitch {tilt.pitch_deg:+.2f}°, roll {tilt.roll_deg:+.2f}° "
            f"({off:.2f}° off the given, ± {tilt.se_deg:.2f}°), held-out edges at the given position "
            f"{held_given:.2f} → {held_levelled:.2f} px")


def _rescue_levelling(image, placed, facades, res: PoseRefinement, notes: list[str], gross_tilt_deg: float,
                      options: dict) -> PoseRefinement:
    """Step 1 of :func:`refine_pose`'s rescue: the refused fit ``res`` fitted again from the
    camera levelled by its vertical edges, or ``res`` itself (levelling not measured, not
    grossly off, or contradicted by the held-out outline: :data:`LEVEL_VETO_PX`); ``notes``
    gets what happened."""
    tilt = _gross_tilt(image, placed, notes, gross_tilt_deg, options)
    if tilt is None:
        return res
    refit = fit_pose(image, _levelled_start(placed, tilt), facades, **{**options, "level": None})
    gain = res.held_out_before - refit.held_out_before  # at the given position: the level option's test
    seen = _tilt_seen(tilt, placed, res.held_out_before, refit.held_out_before)
    if not refit.accepted and gain < -LEVEL_VETO_PX:
        notes.append(seen + ", not levelled (the outline contradicts it)")
        return res
    notes.append(seen + ", levelled")
    return replace(refit, levelled=True, level_deg=(tilt.pitch_deg, tilt.roll_deg),
                   level_table_held_out=res.held_out_before, level_held_out=refit.held_out_before)


def _checked_tilt(image, placed, facades, res: PoseRefinement, gross_tilt_deg: float,
                  options: dict) -> PoseRefinement:
    """The tilt check of :func:`refine_pose`: the accepted fit ``res``, or the fit from the
    camera levelled by its vertical edges where they are grossly off and that fit is
    accepted, its held-out cost at most :data:`MAX_HELD_OUT_RISE_PX` above ``res``'s."""
    notes = [f"tilt check (roofline {res.vertical_offset_after_px:.2f} px off at the fitted pose)"]
    tilt = _gross_tilt(image, placed, notes, gross_tilt_deg, options)
    if tilt is None:
        return replace(res, rescue="; ".join(notes))
    refit = fit_pose(image, _levelled_start(placed, tilt), facades, **{**options, "level": None})
    seen = _tilt_seen(tilt, placed, res.held_out_before, refit.held_out_before)
    if not (refit.accepted and refit.residual_px <= res.residual_px + MAX_HELD_OUT_RISE_PX):
        why = f"held-out edges {refit.residual_px:.2f} px" if refit.accepted else f"refused: {refit.reason}"
        notes.append(seen + f", not levelled (the levelled fit: {why})")
        return replace(res, rescue="; ".join(notes))
    notes.append(seen + ", levelled")
    return replace(refit, levelled=True, level_deg=(tilt.pitch_deg, tilt.roll_deg), rescue="; ".join(notes),
                   level_table_held_out=res.held_out_before, level_held_out=refit.held_out_before)


def local_ground_z(facades: Sequence) -> float | None:
    """The local ground's elevation under a camera: the lowest wall vertex of the façades
    it sees (local frame), None without façades."""
    lows = [float(np.min(f.to_local(np.asarray(f.polygon_uv, float))[:, 2])) for f in facades
            if len(f.polygon_uv) > 0]
    return min(lows) if lows else None


def fit_pose(
    image: np.ndarray,
    placed: PlacedPanorama,
    facades: Sequence,
    *,
    raycaster=None,
    usable: np.ndarray | None = None,
    max_shift_m: float = 5.0,
    max_heading_deg: float = 3.0,
    max_height_m: float = MAX_HEIGHT_M,
    z_range: tuple[float, float] | None = None,
    z_step_m: float = 0.5,
    work_width: int = WORK_WIDTH,
    step_m: float = 0.25,
    max_points: int = 4000,
    min_gradient: float = 3.0,
    min_edges: int = 30,
    min_gain: float = 0.25,
    search_px: tuple[int, ...] = (10, 10, 8, 6),
    rounds: int = 3,
    max_range_m: float = 80.0,
    min_height_m: float = 2.0,
    n_starts: int = 11,
    good_cost_px: float = GOOD_COST_PX,
    use_ground_line: bool = False,
    holdout_every: int = 4,
    sky_weight: float = 1.0,
    max_sky_gain: float = 0.05,
    level: tuple[float, float] | Callable[[], tuple[float, float] | None] | None = None,
    level_min_gain_px: float = LEVEL_MIN_GAIN_PX,
    z_beyond_m: float = 0.0,
) -> PoseRefinement:
    """Fit a panorama's camera position and heading to the façades' outlines, and judge the fit
    (:func:`refine_pose` adds the rescue of a refused fit).

    Parameters
    ----------
    image : (H, W, 3) uint8
        The RGB equirectangular panorama (any width; searched at ``≤ work_width``).
    placed : PlacedPanorama
        The panorama with its metadata pose (local frame, grid heading).
    facades : sequence of Facade
        All façades within reach, local frame (also used as occluders when no raycaster).
    raycaster : RayCaster, optional
        Occlusion by the full building mesh (``raycaster.blocked``, own_id None, 0.15 m
        tolerance); else the façades' own polygons occlude.
    usable : (h, w) bool, optional
        Pixels that show the scene (:func:`facadex.panorama.validity.usable_mask`), at any
        resolution with ``w == 2 h``; points on unusable pixels are left out.
    max_shift_m, max_heading_deg, max_height_m : float
        Bounds of the shift along x and along y (each), the heading change and the height
        change (the latter when ``z_range`` is not given).
    z_range : (float, float), optional
        Camera elevations (local frame) to search when the table gives none: the height is
        then unknown, a coarse 1-D scan over ``z_range`` every ``z_step_m`` (scored by the
        outline edges and the roofline against the sky at the coarsest level) picks the
        start, and the fit's z is bounded by ``z_range`` instead of ``± max_height_m``.
        See :data:`UNKNOWN_HEIGHT_RANGE_M`.
    z_step_m : float
        Step of that scan.
    work_width : int
        Width of the finest search level (even).
    step_m : float
        Spacing of the outline points along each edge.
    max_points : int
        At most this many visible points take part (evenly thinned).
    min_gradient : float
        Weakest edge (grey levels per pixel, after a σ = 1 px blur) that counts.
    min_edges : int
        Fewest supported points for a fit.
    min_gain : float
        Relative fall of the held-out cost that accepts a fit that does not already end good.
    search_px : tuple of int
        Search half-window along the normal at each level, coarsest first; level ``i`` of
        ``n`` is searched at width ``W / 2**(n - 1 - i)``.
    rounds : int
        Search-and-fit rounds per level.
    max_range_m : float
        Outline points farther than this are left out.
    min_height_m : float
        Outline points lower than this above the façade's foot are left out (street clutter).
    n_starts : int
        Starts of the coarsest level (1–11: the given pose, heading ±1.5°, x ±1 m, y ±1 m,
        then four diagonal combinations); each distinct result is refined at the finer
        levels and the one with the lowest finest-level cost **inside the bounds** is kept
        (one pinned at a bound wins only when no other is left, and is then rejected).
    good_cost_px : float
        When the finest-level cost at the given pose is at most this on the fit's and on
        the held-out points (and ``z_range`` is not given), the given pose is confirmed
        before any fit (``starts == 0``, ``delta`` zero, ``cost_after == cost_before``).
        When the cost at the given pose is at most this, or the fit from it
        (the first start, all levels) ends within 0.15 m and 0.15° of it with a cost at most
        this, the pose is taken as good and the other starts are skipped
        (``PoseRefinement.starts == 1``). A fit whose held-out cost ends at most this is
        good enough to accept without a further fall.
    use_ground_line : bool
        Whether the façades' bottom edges (the ground line, where visible and usable) take
        part beside the other outline edges: with the roofline they pin the height.
    holdout_every : int
        Every ``holdout_every``-th outline point is held out of the fit and judges it.
    sky_weight : float
        Weight of the roofline-against-sky residuals beside the edge residuals at the coarser
        levels (0: edges only).
    max_sky_gain : float
        Largest rise of the share of the roofline that lies over sky (the judge's second test).
    level : (float, float) or callable, optional
        A levelling measured apart from the outline (``(pitch_deg, roll_deg)``, e.g. from the
        vertical edges: :func:`facadex.reconstruct.level.measure_tilt`) to try instead of the
        table's pitch and roll, or a function of no arguments that measures it (returning
        None when it has nothing to offer): it is called only when the given pose is not
        confirmed before any fit (a pose whose outline already fits needs no levelling,
        and the measurement costs more than the fit). It is used (``levelled``) only when
        the outline confirms it: the held-out cost at the given position falls by at least
        ``level_min_gain_px``.
        (A leaning wall or pole biases the vertical edges by a few tenths of a degree, as
        much as the tilts it measures: the outline is the check.)
    level_min_gain_px : float
        That fall, pixels of the finest level (the judge's own noise allowance on the
        held-out cost: a levelling that does not beat it is not told from no levelling).
    z_beyond_m : float
        With ``z_range``: when the height scan's best height lies within this of the given
        one, stop there, refused (a fit within that reach was already judged; the rescue
        of :func:`refine_pose` uses it). 0 (the default) never stops: a best height equal
        to the given one is fitted like any other.

    Returns
    -------
    PoseRefinement

    Raises
    ------
    ImageError
        When ``image`` is not an ``(H, 2H, 3)`` uint8 array.
    InputError
        When ``usable`` is not 2D with twice as many columns as rows, or ``z_range`` is
        empty.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or img.shape[1] != 2 * img.shape[0]:
        raise ImageError(f"panorama must be (H, 2H, 3) uint8 RGB; got {img.shape} {img.dtype}")
    if usable is not None:
        usable = np.asarray(usable, dtype=bool)
        if usable.ndim != 2 or usable.shape[1] != 2 * usable.shape[0]:
            raise InputError(f"usable mask must be (h, 2h); got {usable.shape}")
    C0 = np.asarray(placed.position, dtype=np.float64).reshape(3)
    R0 = placed.R_local_from_cam
    h0 = float(placed.heading_grid_deg)
    if z_range is not None and not (z_range[0] < z_range[1]):
        raise InputError(f"z_range must be (low, high) with low < high; got {z_range}")
    W = int(min(img.shape[1], work_width))
    if len(search_px) < 1 or min(search_px) < 2:
        raise InputError(f"search_px must hold at least one window of >= 2 px; got {search_px}")
    nlev = len(search_px)
    W = W // 2 ** (nlev + 1) * 2 ** (nlev + 1)
    if W < 64 * 2 ** (nlev - 1):
        raise ImageError(f"panorama too small for {nlev} search levels: width {img.shape[1]} (work width {W})")
    widths = [W // 2 ** (nlev - 1 - i) for i in range(nlev)]
    caps = [min(max_points, 500 * 2**i) for i in range(nlev)]
    zero = np.zeros(4)
    searched = z_range is not None

    n_tried = 0
    judged: dict = {}

    def rejected(reason, delta=zero, cb=np.nan, ca=np.nan, n=0, no_evidence=False):
        return PoseRefinement(C0.copy(), h0, np.asarray(delta, float), float(cb), float(ca), int(n), False, reason, W,
                              n_tried, height_searched=searched, no_evidence=no_evidence, **judged)

    # -- visible outline points at the given pose (at a height inside the scanned range,
    # the visibility hardly changes: the façades face the street either way)
    E = _outline_points(list(facades), step_m, min_height_m)
    is_ground = np.zeros(E.points.shape[0], bool)
    if use_ground_line:
        G = _outline_points(list(facades), step_m, ground=True)
        E = _EdgePoints(*(np.concatenate([a, b]) for a, b in ((E.points, G.points), (E.tangents, G.tangents),
                                                                (E.normals, G.normals))))
        is_ground = np.concatenate([is_ground, np.ones(G.points.shape[0], bool)])
    if E.points.shape[0] == 0:
        return rejected("no façade outline", no_evidence=True)
    V = C0 - E.points
    rng = np.linalg.norm(V, axis=1)
    keep = (np.einsum("ij,ij->i", V, E.normals) > 0.05 * rng) & (rng > 1.0) & (rng < max_range_m)
    col, row, el = _project(E.points, C0, R0, W)
    keep &= np.abs(el) < np.radians(80.0)
    if usable is not None and np.any(keep):
        uh, uw = usable.shape
        ui = np.clip((row * uh / (W / 2.0)).astype(int), 0, uh - 1)
        uj = np.clip((col * uw / W).astype(int), 0, uw - 1)
        keep &= usable[ui, uj]
    idx = np.flatnonzero(keep)
    if idx.size:
        if raycaster is not None:
            blocked = np.asarray(raycaster.blocked(np.broadcast_to(C0, (idx.size, 3)), E.points[idx], eps=0.15), bool)
        else:
            blocked = _occluded_by_facades(C0, E.points[idx], list(facades))
        idx = idx[~blocked]
    if idx.size > max_points:
        idx = idx[np.linspace(0, idx.size - 1, max_points).astype(int)]
    if idx.size < min_edges:
        return rejected(f"too few visible outline points ({idx.size})", no_evidence=True)
    # every k-th point (along the outline) is held out: the fit never sees it, the judge does
    held = (np.arange(idx.size) % max(holdout_every, 2)) == max(holdout_every, 2) - 1
    roof = (np.abs(E.tangents[idx, 2]) < 0.8) & ~is_ground[idx]  # not vertical: an eave, a ridge, a gable
    fit_pts = _EdgePoints(E.points[idx[~held]], E.tangents[idx[~held]], E.normals[idx[~held]])
    held_pts = _EdgePoints(E.points[idx[held]], E.tangents[idx[held]], E.normals[idx[held]])
    roof_pts = _EdgePoints(*(a[idx[roof]] for a in (E.points, E.tangents, E.normals)))
    sky_fit = _EdgePoints(*(a[idx[roof & ~held]] for a in (E.points, E.tangents, E.normals)))

    levels = _gradient_pyramid(img, widths)
    sky = sky_mask(_reduced_to(img, min(W, SKY_WIDTH)))
    sky_valid = None
    if usable is not None:  # no sky edge where the image does not show the scene (a photo's frame)
        hs, ws = sky.shape
        sky_valid = cv2.erode(cv2.resize(usable.astype(np.uint8), (ws, hs), interpolation=cv2.INTER_NEAREST),
                              np.ones((7, 7), np.uint8)).astype(bool)
        sky &= sky_valid
    sky_cache: dict = {}

    def sky_level(k):
        """The sky's gradient level ``k``, made when first needed (the finest one only
        serves basin selection, which a pose recognised as good never reaches)."""
        k %= nlev
        if k not in sky_cache:
            sky_cache[k] = _mask_pyramid(sky, [widths[k]], sky_valid)[0]
        return sky_cache[k]

    use_sky = sky_weight > 0 and sky_fit.points.shape[0] > 0 and bool(sky.any())
    z0 = float(C0[2])
    lb = np.array([-max_shift_m, -max_shift_m, -max_height_m, -max_heading_deg])
    ub = -lb.copy()
    if searched:
        lb[2], ub[2] = float(z_range[0]) - z0, float(z_range[1]) - z0
    # scales: 1 px at the finest level ≈ this much, for the prior and x_scale
    x_scale = np.array([0.3, 0.3, 0.2, 0.3])
    prior = np.ones(4)
    if searched:
        prior[2] = 0.0  # no pull towards a height nobody measured

    def measure(pts, level, p, radius, threshold):
        C, R = _pose(C0, R0, p)
        w = level[0]
        c, r, _ = _project(pts.points, C, R, w)
        nx, ny, ok = _image_normals(pts, C, R, w, c, r)
        s = _search(level, c, r, nx, ny, radius, threshold)
        s[~ok] = np.nan
        return c, r, nx, ny, s

    def capped(s, cap):
        return np.where(np.isfinite(s), np.minimum(np.abs(s), cap), cap)

    def roofline_offset(p) -> float | None:
        """Median distance (finest level) from the outline edges within 60° of horizontal on
        the image (eaves, ridges) to their image edges at ``p``; None with too few found:
        what a tilt or a height error lifts or lowers (the rescue's cue, the tilt check)."""
        _, _, _, ny, s = measure(fit_pts, levels[-1], p, search_px[-1], min_gradient)
        flat = np.isfinite(s) & (np.abs(ny) > 0.5)
        return float(np.median(np.abs(s[flat]))) if int(flat.sum()) >= MIN_OFFSET_EDGES else None

    def cost_at(p, pts=fit_pts, k=-1):
        """(mean capped edge distance, supported points) at level ``k``; NaN without points."""
        if pts.points.shape[0] == 0:
            return float("nan"), 0
        s = measure(pts, levels[k], p, search_px[k], min_gradient)[4]
        return float(capped(s, float(search_px[k])).mean()), int(np.isfinite(s).sum())

    def sky_cost(p, k=-1):
        if not use_sky:
            return 0.0
        s = measure(sky_fit, sky_level(k), p, search_px[k], SKY_MIN_STEP)[4]
        return float(capped(s, float(search_px[k])).mean())

    def total_cost(p, k=-1):
        c, _ = cost_at(p, k=k)
        return c + sky_weight * sky_cost(p, k) if use_sky else c

    def sky_inside(p):
        """Share of the roofline points whose pixel just inside the façade (below) is sky."""
        if roof_pts.points.shape[0] == 0 or not sky.any():
            return np.nan
        C, R = _pose(C0, R0, p)
        hs, ws = sky.shape
        c, r, _ = _project(roof_pts.points, C, R, ws)
        r = r + 3.0 * ws / 2048.0  # 3 px of the 2048-px level below the edge
        i = np.clip(np.round(r).astype(int), 0, hs - 1)
        j = np.mod(np.round(c).astype(int), ws)
        seen = np.ones(i.shape, bool) if sky_valid is None else sky_valid[i, j]
        return float(sky[i, j][seen].mean()) if np.any(seen) else np.nan

    def icp(k, p, cap):
        """Search-and-fit rounds at level ``k`` from ``p`` (at most ``cap`` points); None when too few contrast."""
        level, radius = levels[k], search_px[k]
        w = level[0]
        f_scale = max(1.0, radius / 4.0)
        for _ in range(rounds):
            groups = []
            c, r, nx, ny, s = measure(fit_pts, level, p, radius, min_gradient)
            m = np.isfinite(s)
            n_used = int(m.sum())
            if n_used < min_edges:
                return None
            if n_used > cap:  # evenly thinned: the coarse levels need no more
                thin = np.ones(n_used, bool)
                thin[np.linspace(0, n_used - 1, cap).astype(int)] = False
                m[np.flatnonzero(m)[thin]] = False
            groups.append((fit_pts.points[m], c[m] + s[m] * nx[m], r[m] + s[m] * ny[m], nx[m], ny[m], 1.0))
            if use_sky and k < nlev - 1:  # the sky steers the coarse levels; the finest is the edges'
                c, r, nx, ny, s = measure(sky_fit, sky_level(k), p, radius, SKY_MIN_STEP)
                m = np.isfinite(s)
                if np.any(m):
                    groups.append((sky_fit.points[m], c[m] + s[m] * nx[m], r[m] + s[m] * ny[m], nx[m], ny[m],
                                   sky_weight))
            Xm = np.concatenate([g[0] for g in groups])
            qc, qr = np.concatenate([g[1] for g in groups]), np.concatenate([g[2] for g in groups])
            nxm, nym = np.concatenate([g[3] for g in groups]), np.concatenate([g[4] for g in groups])
            wt = np.concatenate([np.full(g[0].shape[0], g[5]) for g in groups])
            # the metadata pose as a Gaussian prior, worth PRIOR_POINTS edge points of 1 px:
            # it holds the directions the outline leaves free (a far façade seen head-on
            # trades heading against a sideways shift) and gives way where edges are many
            lam = np.sqrt(n_used / PRIOR_POINTS) * prior / PRIOR_SIGMA

            def resid(q, wr, Xm=Xm, qc=qc, qr=qr, nxm=nxm, nym=nym, w=w, lam=lam, wt=wt):
                C, R = _pose(C0, R0, q)
                pc, pr, _ = _project(Xm, C, R, w)
                e = wr * wt * (nxm * _wrap(qc - pc, w) + nym * (qr - pr))
                return np.concatenate([e, lam * q])

            def jac(q, wr, Xm=Xm, nxm=nxm, nym=nym, w=w, lam=lam, wt=wt):
                C, R = _pose(C0, R0, q)
                _, _, jc, jr = _project_jacobian(Xm, C, R, w)
                return np.vstack([-(wr * wt)[:, None] * (nxm[:, None] * jc + nym[:, None] * jr), np.diag(lam)])

            # iteratively reweighted (Cauchy; the weights from the residuals at the round's
            # start, the rounds re-measure): a residual of a few f_scale (an edge of a car, a
            # tree, a neighbour the model lacks) weighs almost nothing, while the prior rows
            # stay quadratic (a robust loss on them would let degenerate fits drift)
            q = np.clip(p, lb * 0.999, ub * 0.999)
            e = resid(q, np.ones(Xm.shape[0]))[: Xm.shape[0]] / np.maximum(wt, 1e-12)
            wr = 1.0 / np.sqrt(1.0 + (e / f_scale) ** 2)
            q = least_squares(resid, q, jac=jac, bounds=(lb, ub), x_scale=x_scale, method="trf", max_nfev=30,
                              args=(wr,)).x
            step = q - p
            p = q
            if np.all(np.abs(step) < 0.005):
                break
        return p

    cost_before, n_before = cost_at(zero)
    judged.update(held_out_before=cost_at(zero, held_pts)[0], sky_inside_before=sky_inside(zero))
    if (not searched and n_before >= min_edges and cost_before <= good_cost_px
            and judged["held_out_before"] <= good_cost_px):
        # The given pose already fits the edges at the finest level, on the points a fit
        # would use and on the held-out ones: it is confirmed before any fit. (A fit from
        # here would end in this basin, and the judge keeps a pose this good unless the
        # held-out points improve by min_gain; the coarsest level says nothing more: from
        # exact poses its fit wanders up to a metre in z and a degree in heading, as its
        # pixels are 1.4° wide.) No levelling is tried either: the outline already fits.
        judged.update(held_out_after=judged["held_out_before"], sky_inside_after=judged["sky_inside_before"])
        return PoseRefinement(C0.copy(), h0, zero.copy(), cost_before, cost_before, n_before, True, CONFIRMED, W,
                              0, height_searched=searched, **judged)

    level = level() if callable(level) else level
    if level is not None:
        # a levelling measured elsewhere, checked on the held-out outline at the given position
        held_table = judged["held_out_before"]
        R_table, R0 = R0, R_local_from_cam(h0, float(level[0]), float(level[1]))
        held_level = cost_at(zero, held_pts)[0]
        ok = bool(np.isfinite(held_level) and held_level <= held_table - level_min_gain_px)
        if ok:  # the fit starts from the levelled camera
            cost_before, n_before = cost_at(zero)
            judged.update(held_out_before=held_level, sky_inside_before=sky_inside(zero))
        else:
            R0 = R_table
        judged.update(level_deg=(float(level[0]), float(level[1])), levelled=ok, level_held_out=held_level,
                      level_table_held_out=held_table)

    # how far the start's eaves and ridges sit above or below their image edges: what a
    # tilt or a height error does, and the rescue's cue (refine_pose)
    if (offset := roofline_offset(zero)) is not None:
        judged["vertical_offset_px"] = offset

    # -- the height: scanned at the coarsest level when the table gives none
    base = zero.copy()
    z_starts = [0.0]
    if searched:
        zs = np.arange(lb[2], ub[2] + 1e-9, max(z_step_m, 0.05))
        scores = np.array([total_cost(np.array([0.0, 0.0, dz, 0.0]), k=0) for dz in zs])
        order = np.argsort(scores, kind="stable")
        z_starts = [float(zs[order[0]])]
        for j in order[1:]:  # the runner-up basin, at least 1.5 m away
            if abs(zs[j] - z_starts[0]) >= 1.5:
                z_starts.append(float(zs[j]))
                break
        base[2] = z_starts[0]
        if z_beyond_m > 0 and abs(z_starts[0]) <= z_beyond_m:  # (0: a best at the given height is fitted too)
            return rejected(f"the height scan's best is {z_starts[0]:+.1f} m, within the fit's reach")

    sh, hd = min(1.0, max_shift_m), min(1.5, max_heading_deg)
    offsets = [np.array(v, float) for v in ((0, 0, 0, 0), (0, 0, 0, hd), (0, 0, 0, -hd), (sh, 0, 0, 0), (-sh, 0, 0, 0),
                                              (0, sh, 0, 0), (0, -sh, 0, 0), (sh, sh, 0, hd), (-sh, -sh, 0, -hd),
                                              (sh, -sh, 0, hd), (-sh, sh, 0, -hd))][: max(1, n_starts)]
    starts = [base + o for o in offsets]
    starts[1:1] = [np.array([0.0, 0.0, z, 0.0]) for z in z_starts[1:]]
    same = np.full(4, 0.15)  # two fits closer than this (m, m, m, °) are one basin

    def finer(q):
        """``q`` refined through the finer levels; (q, None) or (None, width that failed)."""
        for k in range(1, nlev):
            q = icp(k, q, caps[k])
            if q is None:
                return None, levels[k][0]
        return q, None

    def at_bounds(q):
        # the same box as the optimiser's bounds (per axis), not a disc inside it
        span = 0.02 * (ub - lb) / 2.0
        return bool(np.any(q <= lb + span) or np.any(q >= ub - span))

    # A good pose is recognised after the first fit: when the given pose already fits the
    # edges (a low cost), or the coarse-to-fine fit from it ends within one basin of it at a
    # low cost, the pose sits in the basin the image supports and the other starts (which
    # exist to escape a wrong basin 0.5-1.5 m away, where the cost stays high) are not run:
    # a fifth of the work. The judge below still decides on the first fit.
    first = icp(0, starts[0], caps[0])
    refined, failed = [], None
    hb = judged["held_out_before"]
    if first is not None:
        q, failed = finer(first)
        if q is not None and (cost_before <= good_cost_px
                              or (np.all(np.abs(q - base) < same) and cost_at(q)[0] <= good_cost_px)):
            refined, n_tried = [q], 1
    if not refined:
        # coarse level from a few starts (the ICP has local minima: a neighbour's edge or a
        # window band can capture the outline); the finest-level cost picks the basin
        basins = [] if first is None else [first]
        for p0 in starts[1:]:
            q = icp(0, p0, caps[0])
            if q is not None and not any(np.all(np.abs(q - b) < same) for b in basins):
                basins.append(q)
        n_tried = len(starts)
        if not basins:
            return rejected("too few contrasting edges at the coarsest level", zero, cost_before, no_evidence=True)
        for q in basins:
            q, f = finer(q)
            if q is None:
                failed = f
            else:
                refined.append(q)

    # the finest-level cost (edges and sky) picks the winner among those inside the bounds
    # (a basin pinned at a bound is a wrong one that slid there, e.g. onto a cornice of a
    # photographed façade; it wins only when nothing else is left, and is then rejected)
    # plus the prior's pull (in the cost's pixels): of two basins that fit alike, the one
    # nearer the metadata wins (a far façade's edges barely tell them apart)
    p, best_key = None, (True, np.inf)
    for q in refined:
        key = (at_bounds(q), total_cost(q) + BASIN_PRIOR_PX * float(np.sum((prior * q / PRIOR_SIGMA) ** 2)))
        if key < best_key:
            p, best_key = q, key
    if p is None:
        return rejected(f"too few contrasting edges at width {failed}", zero, cost_before, no_evidence=True)
    cost_after, n_edges = cost_at(p)
    ha = cost_at(p, held_pts)[0]
    sb, sa = judged["sky_inside_before"], sky_inside(p)
    judged.update(held_out_after=ha, sky_inside_after=sa)

    # -- the judge: evidence the fit did not minimise (held-out outline points, the sky)
    if at_bounds(p):
        return rejected("correction at the bounds", p, cost_before, cost_after, n_edges)
    if n_edges < min_edges:
        return rejected(f"too few contrasting edges ({n_edges})", p, cost_before, cost_after, n_edges,
                        no_evidence=True)
    if ha > hb + MAX_HELD_OUT_RISE_PX:
        return rejected(f"held-out edges disagree ({hb:.2f} → {ha:.2f} px)", p, cost_before, cost_after, n_edges)
    if not (ha <= good_cost_px or ha <= (1.0 - min_gain) * hb):
        return rejected(f"held-out edges did not confirm it ({hb:.2f} → {ha:.2f} px)", p, cost_before, cost_after,
                        n_edges)
    if np.isfinite(sb) and np.isfinite(sa) and sa > sb + max_sky_gain:
        return rejected(f"the roofline moved onto the sky ({sb:.0%} → {sa:.0%} of it over sky)", p, cost_before,
                        cost_after, n_edges)
    if not ha <= (1.0 - min_gain) * hb:
        # good, but not clearly better than the given pose on the held-out points: the image
        # confirms the given pose, and a change it does not call for is not applied
        return PoseRefinement(C0.copy(), h0, p.copy(), cost_before, cost_after, n_edges, True, CONFIRMED, W, n_tried,
                              height_searched=searched, **judged)
    if (offset := roofline_offset(p)) is not None:  # what the fit left of a tilt (the tilt check)
        judged["vertical_offset_after_px"] = offset
    return PoseRefinement(C0 + p[:3], h0 + float(p[3]), p.copy(), cost_before, cost_after, n_edges, True, "ok", W,
                          n_tried, height_searched=searched, **judged)
