"""Ground-truth metrics for openings: matching, detection scores, corner error, WWR error.

Everything is measured in the wall plane, in metres, per façade:

* **Matching.** Openings of one façade are matched one-to-one by IoU of their polygons
  (shapely) with the Hungarian method (:func:`scipy.optimize.linear_sum_assignment`,
  maximising the summed IoU over pairs whose IoU reaches the threshold, 0.5 by default).
  Openings of different façades never match; with ``same_kind=True`` a window never
  matches a door.
* **Detection.** ``tp`` = matched pairs, ``fp = n_pred - tp``, ``fn = n_truth - tp``;
  precision ``tp / n_pred``, recall ``tp / n_truth``, F1 their harmonic mean. Conventions
  for empty sets: with no prediction, precision is 0 — unless there is no truth either,
  when precision, recall and F1 are all 1 (nothing to find, nothing found); with no truth,
  recall is 1 (nothing was missed) and precision is 0 if anything was predicted.
* **Mean matched IoU**: the mean IoU of the matched pairs (NaN when there are none).
* **Corner error**: for each matched pair the distances between corresponding corners of
  the two bounding rectangles (bottom-left, bottom-right, top-right, top-left), all
  corners pooled; median, 95th percentile and mean (NaN when nothing matched).
* **WWR**: window area (union of the windows; doors too with ``include_doors``) over the
  façade's area; the absolute error per façade, with its mean, median and maximum over
  the façades of the truth (a façade with no truth opening counts, with WWR 0).

:func:`evaluate_openings` works on :class:`~facadex.citymodel.opening.Opening` lists;
:func:`evaluate_files` reads two LOD3 CityJSON files (or facadex openings JSON files).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from shapely.affinity import affine_transform
from shapely.geometry import Polygon
from shapely.ops import unary_union

from facadex.citymodel.boundaries import SURFACE_DEPTH, iter_surfaces
from facadex.citymodel.model import CityModel
from facadex.citymodel.opening import Opening
from facadex.citymodel.reader import load_city_model
from facadex.errors import CRSError, InputError
from facadex.geometry.plane import newell_normal
from facadex.geometry.polygon import iou_matrix, valid_polygon
from facadex.synthetic.scene import load_openings

DEFAULT_IOU = 0.5


# ---------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------
def json_clean(v):
    """NaN and infinities → None, recursively (strict JSON).

    >>> json_clean({'a': [1.0, float('nan')]})
    {'a': [1.0, None]}
    """
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_clean(x) for x in v]
    return v


@dataclass(frozen=True)
class MatchedPair:
    """One truth–prediction pair: indices into the inputs, IoU and corner errors (m)."""

    facade_id: str
    truth_index: int
    pred_index: int
    kind_truth: str
    kind_pred: str
    iou: float
    corner_errors_m: tuple[float, float, float, float]

    def as_dict(self) -> dict:
        return json_clean(asdict(self))


@dataclass(frozen=True)
class DetectionScores:
    """Detection and geometry scores of one set of openings (see the module docstring)."""

    n_truth: int
    n_pred: int
    tp: int
    fp: int
    fn: int
    precision: float
    recall: float
    f1: float
    mean_iou: float
    corner_error_median_m: float
    corner_error_p95_m: float
    corner_error_mean_m: float

    def as_dict(self) -> dict:
        """Plain dict for JSON (NaN → None)."""
        return json_clean(asdict(self))


@dataclass(frozen=True)
class FacadeWWR:
    facade_id: str
    area_m2: float
    wwr_truth: float
    wwr_pred: float
    abs_error: float


@dataclass(frozen=True)
class WWRScores:
    """WWR per façade and its absolute errors (NaN summaries when no façade has an area)."""

    per_facade: tuple[FacadeWWR, ...]
    mean_abs_error: float
    median_abs_error: float
    max_abs_error: float
    include_doors: bool = False

    def as_dict(self) -> dict:
        return json_clean({
            "mean_abs_error": self.mean_abs_error,
            "median_abs_error": self.median_abs_error,
            "max_abs_error": self.max_abs_error,
            "include_doors": self.include_doors,
            "per_facade": [asdict(f) for f in self.per_facade],
        })


@dataclass(frozen=True)
class EvaluationResult:
    """All scores of a prediction against the truth."""

    overall: DetectionScores
    by_kind: Mapping[str, DetectionScores]
    wwr: WWRScores | None
    matches: tuple[MatchedPair, ...]
    iou_threshold: float = DEFAULT_IOU
    notes: tuple[str, ...] = field(default=())
    by_facade: Mapping[str, DetectionScores] = field(default_factory=dict)

    def as_dict(self, with_matches: bool = False) -> dict:
        out = {
            "iou_threshold": self.iou_threshold,
            "overall": self.overall.as_dict(),
            "by_kind": {k: v.as_dict() for k, v in self.by_kind.items()},
            "wwr": self.wwr.as_dict() if self.wwr is not None else None,
            "notes": list(self.notes),
        }
        if with_matches:
            out["matches"] = [m.as_dict() for m in self.matches]
            out["by_facade"] = {k: v.as_dict() for k, v in self.by_facade.items()}
        return out


# ---------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------
def corner_errors(truth_poly, pred_poly) -> tuple[float, float, float, float]:
    """Distances (m) between corresponding corners of the two bounding rectangles.

    Order: bottom-left, bottom-right, top-right, top-left.

    >>> from facadex.citymodel.opening import rectangle_uv
    >>> corner_errors(rectangle_uv(0, 0, 1, 1), rectangle_uv(0.3, 0.4, 1.3, 1.4))
    (0.5, 0.5, 0.5, 0.5)
    """
    t = np.asarray(truth_poly, float)
    p = np.asarray(pred_poly, float)
    (a0, b0), (a1, b1) = t.min(axis=0), t.max(axis=0)
    (c0, d0), (c1, d1) = p.min(axis=0), p.max(axis=0)
    tc = np.array([[a0, b0], [a1, b0], [a1, b1], [a0, b1]])
    pc = np.array([[c0, d0], [c1, d0], [c1, d1], [c0, d1]])
    return tuple(float(x) for x in np.round(np.linalg.norm(tc - pc, axis=1), 12))


# ---------------------------------------------------------------------------------------
# matching and scores
# ---------------------------------------------------------------------------------------
def match_openings(truth: Sequence[Opening], pred: Sequence[Opening], *, iou_threshold: float = DEFAULT_IOU,
                   same_kind: bool = False) -> list[MatchedPair]:
    """One-to-one matches per façade with IoU ≥ ``iou_threshold`` (Hungarian, max IoU)."""
    if not 0.0 < iou_threshold <= 1.0:
        raise InputError(f"iou_threshold must be in (0, 1]; got {iou_threshold}")
    t_by: dict[str, list[int]] = {}
    p_by: dict[str, list[int]] = {}
    for i, o in enumerate(truth):
        t_by.setdefault(o.facade_id, []).append(i)
    for j, o in enumerate(pred):
        p_by.setdefault(o.facade_id, []).append(j)
    pairs: list[MatchedPair] = []
    for fid in sorted(set(t_by) & set(p_by)):
        ti, pj = t_by[fid], p_by[fid]
        M = iou_matrix([truth[i].polygon_uv for i in ti], [pred[j].polygon_uv for j in pj])
        if same_kind:
            kt = np.array([truth[i].kind for i in ti])
            kp = np.array([pred[j].kind for j in pj])
            M = np.where(kt[:, None] == kp[None, :], M, 0.0)
        eligible = M >= iou_threshold - 1e-12
        if not eligible.any():
            continue
        rows, cols = linear_sum_assignment(np.where(eligible, M, 0.0), maximize=True)
        for r, c in zip(rows, cols):
            if eligible[r, c]:
                t, p = truth[ti[r]], pred[pj[c]]
                pairs.append(MatchedPair(fid, ti[r], pj[c], t.kind, p.kind, float(M[r, c]),
                                         corner_errors(t.polygon_uv, p.polygon_uv)))
    return pairs


def detection_scores(n_truth: int, n_pred: int, matches: Sequence[MatchedPair]) -> DetectionScores:
    """Scores from counts and matches (empty-set conventions in the module docstring)."""
    tp = len(matches)
    fp, fn = n_pred - tp, n_truth - tp
    if n_truth == 0 and n_pred == 0:
        precision = recall = f1 = 1.0
    else:
        precision = tp / n_pred if n_pred else 0.0
        recall = tp / n_truth if n_truth else 1.0
        f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    ious = np.array([m.iou for m in matches])
    corners = np.array([c for m in matches for c in m.corner_errors_m])
    nan = float("nan")
    return DetectionScores(
        n_truth, n_pred, tp, fp, fn, float(precision), float(recall), float(f1),
        float(ious.mean()) if len(ious) else nan,
        float(np.median(corners)) if len(corners) else nan,
        float(np.percentile(corners, 95)) if len(corners) else nan,
        float(corners.mean()) if len(corners) else nan,
    )


def opening_area_by_facade(openings: Sequence[Opening], include_doors: bool = False) -> dict[str, float]:
    """Area (m²) of the union of each façade's windows (and doors), overlaps counted once."""
    groups: dict[str, list] = {}
    for o in openings:
        if o.kind == "window" or include_doors:
            groups.setdefault(o.facade_id, []).append(valid_polygon(o.polygon_uv))
    return {fid: float(unary_union(ps).area) for fid, ps in groups.items()}


def wwr_scores(truth: Sequence[Opening], pred: Sequence[Opening], facade_areas: Mapping[str, float], *,
               include_doors: bool = False) -> WWRScores:
    """WWR per façade of ``facade_areas`` for truth and prediction, and the absolute errors."""
    at = opening_area_by_facade(truth, include_doors)
    ap = opening_area_by_facade(pred, include_doors)
    rows = []
    for fid in sorted(facade_areas):
        area = float(facade_areas[fid])
        if not area > 0:
            continue
        wt = at.get(fid, 0.0) / area
        wp = ap.get(fid, 0.0) / area
        rows.append(FacadeWWR(fid, area, wt, wp, abs(wp - wt)))
    err = np.array([r.abs_error for r in rows])
    nan = float("nan")
    return WWRScores(tuple(rows), float(err.mean()) if len(err) else nan, float(np.median(err)) if len(err) else nan,
                     float(err.max()) if len(err) else nan, include_doors)


def _areas(facade_areas) -> dict[str, float] | None:
    if facade_areas is None:
        return None
    if isinstance(facade_areas, Mapping):
        return {str(k): float(v) for k, v in facade_areas.items()}
    return {f.facade_id: float(f.area_m2) for f in facade_areas}


def evaluate_openings(
    truth: Sequence[Opening],
    pred: Sequence[Opening],
    facade_areas=None,
    *,
    iou_threshold: float = DEFAULT_IOU,
    same_kind: bool = False,
    include_doors_in_wwr: bool = False,
) -> EvaluationResult:
    """Score predicted openings against the truth.

    Parameters
    ----------
    truth, pred : sequence of Opening
        Polygons in each façade's (u, v) frame; façades are told apart by ``facade_id``.
    facade_areas : mapping facade_id → m², or sequence of Facade, optional
        Needed for WWR (``Facade.area_m2``); without it ``wwr`` is None.
    iou_threshold : float
        Minimum IoU of a match (0.5).
    same_kind : bool
        Only match windows with windows and doors with doors (``overall`` then counts a
        window found as a door as a miss and a false positive).
    include_doors_in_wwr : bool

    Returns
    -------
    EvaluationResult
        ``overall`` over all openings; ``by_kind`` per kind ("window", "door"), matching
        within the kind; ``by_facade`` per façade id (of the truth or the prediction).
    """
    truth, pred = list(truth), list(pred)
    matches = match_openings(truth, pred, iou_threshold=iou_threshold, same_kind=same_kind)
    overall = detection_scores(len(truth), len(pred), matches)
    by_kind = {}
    for kind in ("window", "door"):
        t = [o for o in truth if o.kind == kind]
        p = [o for o in pred if o.kind == kind]
        by_kind[kind] = detection_scores(len(t), len(p), match_openings(t, p, iou_threshold=iou_threshold))
    by_facade = {}
    t_count: dict[str, int] = {}
    p_count: dict[str, int] = {}
    for o in truth:
        t_count[o.facade_id] = t_count.get(o.facade_id, 0) + 1
    for o in pred:
        p_count[o.facade_id] = p_count.get(o.facade_id, 0) + 1
    matches_of: dict[str, list] = {}
    for m in matches:
        matches_of.setdefault(m.facade_id, []).append(m)
    for fid in sorted(set(t_count) | set(p_count)):
        by_facade[fid] = detection_scores(t_count.get(fid, 0), p_count.get(fid, 0), matches_of.get(fid, []))
    areas = _areas(facade_areas)
    wwr = wwr_scores(truth, pred, areas, include_doors=include_doors_in_wwr) if areas is not None else None
    notes = []
    if areas is not None:
        unknown = sorted({o.facade_id for o in truth} - set(areas))
        if unknown:
            notes.append(f"{len(unknown)} truth façade(s) without an area are left out of WWR")
    return EvaluationResult(overall, by_kind, wwr, tuple(matches), float(iou_threshold), tuple(notes), by_facade)


# ---------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class WallGroup:
    """Coplanar LOD3 wall surfaces of one building, with a plane frame (world − offset)."""

    group_id: str
    building_id: str
    normal: np.ndarray
    offset_m: float  # n · p of the plane
    u_axis: np.ndarray
    v_axis: np.ndarray
    outline: object  # shapely geometry: union of walls and openings in (u, v)

    @property
    def area_m2(self) -> float:
        return float(self.outline.area)

    def uv(self, pts: np.ndarray) -> np.ndarray:
        return np.stack([pts @ self.u_axis, pts @ self.v_axis], axis=-1)


def _frame(n: np.ndarray):
    up = np.array([0.0, 0.0, 1.0])
    u = np.cross(up, n)
    if np.linalg.norm(u) < 1e-9:
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return u, v / np.linalg.norm(v)


def read_lod3_openings(path, *, offset=None, lod_prefix: str = "3", plane_tol_m: float = 0.15,
                       angle_tol_deg: float = 3.0, crs: str | None = None
                       ) -> tuple[list[WallGroup], list[tuple[int, str, np.ndarray]], np.ndarray]:
    """Wall groups and openings of the LOD3 geometries of a CityJSON file (or CityModel).

    Reads every geometry whose ``lod`` starts with ``lod_prefix`` ("3"). Wall surfaces
    (``WallSurface``) of a building are grouped by plane (normals within
    ``angle_tol_deg``, plane offsets within ``plane_tol_m``); a ``Window``/``Door`` surface
    goes to the group of its ``parent`` wall (semantic ``parent`` → a wall of that
    geometry), else to the group whose plane is nearest. Pieces of one opening split over
    several wall pieces (the writer does this where walls meet) are merged again (parts
    of the same kind that touch within 2 mm, where the file gives no `facadex_opening_id`).

    Coordinates are world minus ``offset`` (default: this model's origin). With ``crs``
    given, a file in another CRS is refused (:class:`~facadex.errors.CRSError`).

    Returns
    -------
    groups : list of WallGroup
    openings : list of (group index, kind, (N, 3) ring)
    offset : (3,) the offset used
    """
    model = path if isinstance(path, CityModel) else load_city_model(path)
    if crs is not None and model.crs is not None and model.crs != crs:
        raise CRSError(f"{path} is in {model.crs}, the truth in {crs}: compare models in one CRS")
    off = np.asarray(model.origin if offset is None else offset, dtype=np.float64)
    V = model.vertices - off
    cos_tol = math.cos(math.radians(angle_tol_deg))

    walls_by_b: dict[str, list] = {}  # building → [(normal, ring, area_vec, key)]
    ops_raw: list = []  # (building, kind, ring, parent key or None)
    for oid, obj in model.city_objects.items():
        bid = (obj.get("parents") or [oid])[0]
        for gi, g in enumerate(obj.get("geometry") or []):
            if not str(g.get("lod", "")).startswith(lod_prefix) or g.get("type") not in SURFACE_DEPTH:
                continue
            sem = g.get("semantics") or {}
            surfs = sem.get("surfaces") or []
            for _, surface, sv in iter_surfaces(g["boundaries"], SURFACE_DEPTH[g["type"]], sem.get("values")):
                if not surface or len(surface[0]) < 3:
                    continue
                stype = surfs[sv].get("type") if isinstance(sv, int) and sv < len(surfs) else None
                ring = V[np.asarray(surface[0], dtype=np.int64)]
                if stype == "WallSurface":
                    try:
                        n = newell_normal(ring)
                    except Exception:
                        continue
                    walls_by_b.setdefault(bid, []).append((n, ring, (oid, gi, sv)))
                elif stype in ("Window", "Door"):
                    parent = surfs[sv].get("parent")
                    ops_raw.append((bid, "window" if stype == "Window" else "door", ring,
                                    (oid, gi, parent) if isinstance(parent, int) else None,
                                    surfs[sv].get("facadex_opening_id")))

    groups: list[WallGroup] = []
    key_to_group: dict = {}
    planes_by_b: dict[str, list[int]] = {}
    for bid in sorted(walls_by_b):
        members: list[list] = []
        for n, ring, key in walls_by_b[bid]:
            off_n = float(n @ ring.mean(axis=0))
            for m in members:
                if float(n @ m[0]) >= cos_tol and abs(off_n - m[1]) <= plane_tol_m:
                    m[2].append((ring, key))
                    break
            else:
                members.append([n, off_n, [(ring, key)]])
        for k, (n, off_n, items) in enumerate(members):
            u, v = _frame(n)
            polys = []
            for ring, _ in items:
                p = Polygon(np.stack([ring @ u, ring @ v], axis=-1))
                polys.append(p if p.is_valid else p.buffer(0))
            az = (math.degrees(math.atan2(n[0], n[1])) + 360.0) % 360.0
            gid = f"{bid}@{az:05.1f}"
            if any(g.group_id == gid for g in groups):
                gid = f"{gid}#{k}"
            groups.append(WallGroup(gid, bid, n, off_n, u, v, unary_union(polys)))
            gidx = len(groups) - 1
            planes_by_b.setdefault(bid, []).append(gidx)
            for _, key in items:
                key_to_group.setdefault(key, gidx)

    parts: dict[tuple[int, str], list] = {}
    for bid, kind, ring, pkey, opening_id in ops_raw:
        gidx = key_to_group.get(pkey) if pkey is not None else None
        if gidx is None:
            cands = planes_by_b.get(bid, [])
            if not cands:
                continue
            try:
                n = newell_normal(ring)
            except Exception:
                continue
            c = ring.mean(axis=0)
            best = min(cands, key=lambda i: abs(float(groups[i].normal @ c) - groups[i].offset_m) + (1 - abs(float(groups[i].normal @ n))))
            gidx = best
        # pieces of one opening (split over wall pieces) share the writer's opening id;
        # without ids, pieces that touch are taken to be one opening
        parts.setdefault((gidx, kind, opening_id), []).append(ring)
    openings = []
    for (gidx, kind, opening_id), rings in parts.items():
        g = groups[gidx]
        polys = [Polygon(g.uv(r)) for r in rings]
        if opening_id is not None:
            comps = [unary_union(polys)]
        else:
            merged = unary_union([p.buffer(0.002, join_style=2) for p in polys])
            comps = list(getattr(merged, "geoms", [merged]))
        for comp in comps:
            member = [p for p in polys if comp.intersects(p)]
            shape = unary_union(member)
            shape = shape if shape.geom_type == "Polygon" else shape.convex_hull
            ring2 = np.asarray(shape.exterior.coords)[:-1]
            ring3 = ring2[:, :1] * g.u_axis + ring2[:, 1:] * g.v_axis + g.offset_m * g.normal
            openings.append((gidx, kind, ring3))
    # a façade's area counts its openings too (doors at the ground are notches of the wall)
    extra: dict[int, list] = {}
    for gidx, _kind, ring3 in openings:
        extra.setdefault(gidx, []).append(Polygon(groups[gidx].uv(ring3)))
    for gidx, polys in extra.items():
        g = groups[gidx]
        groups[gidx] = WallGroup(g.group_id, g.building_id, g.normal, g.offset_m, g.u_axis, g.v_axis,
                                 unary_union([g.outline, *polys]))
    return groups, openings, off


def _is_openings_json(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096).decode("utf-8", "replace")
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from exc
    return '"facadex-openings"' in head


def evaluate_files(truth_path, pred_path, *, iou_threshold: float = DEFAULT_IOU, same_kind: bool = False,
                   include_doors_in_wwr: bool = False, facade_areas=None) -> EvaluationResult:
    """Score a predicted LOD3 CityJSON file against a truth LOD3 CityJSON file.

    Both files are read with :func:`read_lod3_openings` in the truth's frame (world minus
    the truth model's origin). Each predicted wall group is paired with the truth group
    of the same building whose plane agrees (normals within 5°, offsets within 0.3 m)
    and whose outline overlaps it most; predicted openings are expressed in that truth
    group's (u, v) frame. Openings on unpaired predicted walls are false positives.
    Façade areas for WWR are the truth groups' areas (walls and openings united).

    Files in the facadex openings JSON format (:func:`facadex.synthetic.scene.save_openings`)
    are read as they are (façade ids must agree; pass ``facade_areas`` for WWR).
    """
    truth_path, pred_path = Path(truth_path), Path(pred_path)
    for p in (truth_path, pred_path):
        if not p.is_file():
            raise InputError(f"no such file: {p}")
    t_json, p_json = _is_openings_json(truth_path), _is_openings_json(pred_path)
    if t_json or p_json:
        if not (t_json and p_json):
            raise InputError("compare an openings JSON file with another openings JSON file, or LOD3 with LOD3")

        return evaluate_openings(load_openings(truth_path), load_openings(pred_path), facade_areas,
                                 iou_threshold=iou_threshold, same_kind=same_kind,
                                 include_doors_in_wwr=include_doors_in_wwr)

    truth_model = load_city_model(truth_path)
    tg, tops, off = read_lod3_openings(truth_model)
    pg, pops, _ = read_lod3_openings(pred_path, offset=off, crs=truth_model.crs)
    if not tg:
        raise InputError(f"{truth_path} has no LOD3 wall surfaces")

    cos5 = math.cos(math.radians(5.0))
    pair: dict[int, int] = {}
    for j, g in enumerate(pg):
        if g.outline.is_empty:
            continue
        best, best_score = None, 0.0
        for i, t in enumerate(tg):
            if t.building_id != g.building_id or float(t.normal @ g.normal) < cos5 or abs(t.offset_m - g.offset_m) > 0.3:
                continue
            # the predicted outline in the truth's (u, v) frame
            m = [g.u_axis @ t.u_axis, g.v_axis @ t.u_axis, g.u_axis @ t.v_axis, g.v_axis @ t.v_axis,
                 g.offset_m * (g.normal @ t.u_axis), g.offset_m * (g.normal @ t.v_axis)]
            ov = affine_transform(g.outline, [float(x) for x in m]).intersection(t.outline).area
            # the same plane wins over a parallel one close by (steps, recesses)
            score = ov * math.exp(-abs(t.offset_m - g.offset_m) / 0.05) * float(t.normal @ g.normal) ** 8
            if score > best_score:
                best, best_score = i, score
        if best is not None:
            pair[j] = best
    truth_ops = [Opening(tg[gi].group_id, kind, tg[gi].uv(r)) for gi, kind, r in tops]
    pred_ops = []
    for gj, kind, r in pops:
        gi = pair.get(gj)
        if gi is None:
            pred_ops.append(Opening(f"unpaired:{pg[gj].group_id}", kind, pg[gj].uv(r)))
        else:
            pred_ops.append(Opening(tg[gi].group_id, kind, tg[gi].uv(r)))
    areas = _areas(facade_areas) if facade_areas is not None else {g.group_id: g.area_m2 for g in tg}
    res = evaluate_openings(truth_ops, pred_ops, areas, iou_threshold=iou_threshold, same_kind=same_kind,
                            include_doors_in_wwr=include_doors_in_wwr)
    unpaired = len(pg) - len(pair)
    notes = res.notes + ((f"{unpaired} predicted wall group(s) matched no truth wall",) if unpaired else ())
    return EvaluationResult(res.overall, res.by_kind, res.wwr, res.matches, res.iou_threshold, notes, res.by_facade)
