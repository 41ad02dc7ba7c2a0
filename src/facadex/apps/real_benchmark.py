"""``facadex benchmark real``: the pipeline on real panoramas against a hand-checked truth set.

The truth set (``benchmarks/data/real_truth/amsterdam_openings.json``, its README says how
it was made) holds, per façade of a real city model, the openings by the convention of
docs/conventions.md (the hole in the wall, the outer edge of its frame) as rectangles in the
façade's wall frame (u, v metres), plus *ignore regions*: parts of the wall where what
counts as an opening is a matter of definition (recessed loggias, a cluttered ground
floor). Each *view* of the set names a panorama; the pipeline runs on that panorama alone
(``max_views=1``), and the façade's openings are scored against its truth:

* **F1@0.5**: one-to-one matches at IoU ≥ 0.5 (:func:`facadex.evaluate.metrics.match_openings`).
* **Centre F1**: one-to-one matches where the prediction's centroid lies inside the true
  opening (a maximum bipartite matching): "found in place", whatever its size.
* **Mean IoU** and **corner error** (median, p95) over the IoU matches.
* **WWR error**: window area over wall area, both restricted to the wall outside the ignore
  regions, truth against prediction.

A prediction whose area lies mostly (≥ 50 %) inside an ignore region is left out before
scoring (it is neither a true nor a false positive). Pooled scores add the counts of all
views. Where a façade has several views, their cross-view agreement (mask IoU in the wall,
:func:`facadex.evaluate.agreement.cross_view_agreement`) is reported too: as the single-view
runs give it, and after registering the pair by their matched openings
(:func:`facadex.reconstruct.fusion.register_openings`: the shift found is the pose error
between the views, as the openings see it); and the façade is run once more with all its
views together (the pipeline's fusion, which registers the views, weighted by their
quality), scored against the truth as "fused".

Per view, the **shift ceiling** (:func:`shift_ceiling`): the best F1@0.5 that one translation
of the view's openings in the wall gives, i.e. what any pose correction could give it at
most; what it leaves is the openings' (missed, split, mis-sized). Per view, the panorama's **levelling** is measured from its vertical edges
(:func:`facadex.reconstruct.level.measure_tilt`, at :data:`facadex.reconstruct.level.LEVEL_WIDTH` px) with what the
tilt, ignored, does to the façade: the rise of its openings up the wall at the façade's
bearing and distance (:meth:`facadex.reconstruct.level.Tilt.wall_shift_m`).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from facadex.citymodel.blocks import blocks_from_outlines
from facadex.citymodel.facades import extract_facades
from facadex.citymodel.opening import Opening
from facadex.citymodel.reader import load_city_model
from facadex.errors import InputError
from facadex.evaluate.agreement import cross_view_agreement
from facadex.evaluate.metrics import detection_scores, json_clean, match_openings
from facadex.panorama.decode import decode_panorama
from facadex.pipeline.job import ReconstructOptions, opening_from_dict, read_job_of
from facadex.pipeline.run import reconstruct
from facadex.pipeline.store import ResultStore
from facadex.reconstruct.fusion import register_openings
from facadex.reconstruct.level import LEVEL_WIDTH, measure_tilt

#: The truth set kept in this repository (found from a source checkout).
DEFAULT_TRUTH = Path(__file__).resolve().parents[3] / "benchmarks" / "data" / "real_truth" / "amsterdam_openings.json"
IGNORE_FRACTION = 0.5  # a prediction this much inside an ignore region is not scored


@dataclass(frozen=True)
class TruthFacade:
    """The hand-checked openings of one façade, in its wall frame."""

    key: str
    facade_id: str
    building_id: str
    city_model: str
    openings: tuple[Opening, ...]
    ignore_uv: tuple[np.ndarray, ...]
    annotated_from: str
    uncertainty_m: float


@dataclass(frozen=True)
class TruthView:
    """A panorama of the set and the façade it is scored on."""

    facade: str
    panorama_id: str
    city_model: str
    camera_z_from_ellipsoidal: bool = False
    max_distance_m: float = 60.0

    @property
    def label(self) -> str:
        return f"{self.facade} from {self.panorama_id.rsplit('_', 1)[-1]}"


@dataclass(frozen=True)
class TruthSet:
    path: Path
    facades: dict[str, TruthFacade]
    views: tuple[TruthView, ...]
    city_models: dict[str, dict]
    geoid_height_m: float


def load_truth(path: str | Path = DEFAULT_TRUTH) -> TruthSet:
    """Read a truth set (the format of ``benchmarks/data/real_truth``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no truth set at {path}: pass --truth FILE (benchmarks/data/real_truth/ in a checkout)")
    doc = json.loads(path.read_text())
    try:
        unc = doc.get("uncertainty_m", {})
        models = doc["city_models"]
        facades = {}
        for f in doc["facades"]:
            ops = tuple(Opening(f["facade_id"], o["kind"], np.asarray(o["polygon_uv"], float)) for o in f["openings"])
            model = f.get("city_model") or next(v["city_model"] for v in doc["views"] if v["facade"] == f["key"])
            facades[f["key"]] = TruthFacade(f["key"], f["facade_id"], f["building_id"], model, ops,
                                            tuple(np.asarray(g, float) for g in f.get("ignore_uv", [])),
                                            f.get("annotated_from", ""), float(unc.get(f["key"], math.nan)))
        views = tuple(TruthView(v["facade"], v["panorama_id"], v["city_model"],
                                bool(v.get("camera_z_from_ellipsoidal", False)), float(v.get("max_distance_m", 60.0)))
                      for v in doc["views"])
        geoid = float(doc.get("geoid_height_m", 43.4))
    except (KeyError, StopIteration, TypeError, ValueError) as exc:
        raise InputError(f"{path} is not a truth set ({type(exc).__name__}: {exc})") from exc
    for v in views:
        if v.facade not in facades or v.city_model not in models:
            raise InputError(f"{path}: view {v.panorama_id} names an unknown façade or city model")
    return TruthSet(path, facades, views, models, geoid)


# ----------------------------------------------------------------------------- scoring


def _polygon(p) -> Polygon:
    poly = Polygon(np.asarray(p, float))
    return poly if poly.is_valid else poly.buffer(0)


def drop_ignored(pred: Sequence[Opening], ignore_uv: Sequence[np.ndarray],
                 fraction: float = IGNORE_FRACTION) -> list[Opening]:
    """The predictions that lie less than ``fraction`` of their area inside the ignore regions."""
    if not ignore_uv:
        return list(pred)
    region = unary_union([_polygon(g) for g in ignore_uv])
    out = []
    for o in pred:
        p = _polygon(o.polygon_uv)
        if p.area <= 0 or p.intersection(region).area / p.area < fraction:
            out.append(o)
    return out


def centre_matches(truth: Sequence[Opening], pred: Sequence[Opening]) -> int:
    """One-to-one pairs (maximum matching) whose prediction centroid lies inside the truth."""
    if not truth or not pred:
        return 0
    tp = [_polygon(t.polygon_uv) for t in truth]
    centres = [Point(_polygon(p.polygon_uv).centroid) for p in pred]
    inside = np.array([[t.covers(c) for c in centres] for t in tp], float)
    rows, cols = linear_sum_assignment(inside, maximize=True)
    return int(inside[rows, cols].sum())


def wall_wwr(openings: Sequence[Opening], wall: Polygon) -> float:
    """Window area (union) inside ``wall`` over the wall's area."""
    wins = [_polygon(o.polygon_uv) for o in openings if o.kind == "window"]
    if wall.area <= 0:
        return math.nan
    return float(unary_union(wins).intersection(wall).area / wall.area) if wins else 0.0


@dataclass(frozen=True)
class ViewScore:
    """Scores of one view (or, pooled, of several) against the truth."""

    label: str
    status: str
    n_truth: int
    n_pred: int
    tp_iou: int
    tp_centre: int
    f1: float
    precision: float
    recall: float
    centre_f1: float
    mean_iou: float
    corner_median_m: float
    corner_p95_m: float
    wwr_truth: float
    wwr_pred: float
    wwr_abs_error: float
    ious: tuple[float, ...] = ()
    corners_m: tuple[float, ...] = ()

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("ious")
        d.pop("corners_m")
        return json_clean(d)


def _f1(tp: int, n_truth: int, n_pred: int) -> tuple[float, float, float]:
    p = tp / n_pred if n_pred else (1.0 if n_truth == 0 else 0.0)
    r = tp / n_truth if n_truth else 1.0
    return p, r, (2 * p * r / (p + r) if p + r > 0 else 0.0)


def score_view(label: str, truth: TruthFacade, pred: Sequence[Opening], facade_polygon_uv, status: str = "done",
               iou_threshold: float = 0.5) -> ViewScore:
    """Score one view's openings of a façade against its truth (module docstring)."""
    pred = drop_ignored(pred, truth.ignore_uv)
    t = list(truth.openings)
    matches = match_openings(t, pred, iou_threshold=iou_threshold)
    d = detection_scores(len(t), len(pred), matches)
    tc = centre_matches(t, pred)
    cp, cr, cf = _f1(tc, len(t), len(pred))
    wall = _polygon(facade_polygon_uv)
    if truth.ignore_uv:
        wall = wall.difference(unary_union([_polygon(g) for g in truth.ignore_uv]))
    wt, wp = wall_wwr(t, wall), wall_wwr(pred, wall)
    return ViewScore(label, status, len(t), len(pred), d.tp, tc, d.f1, d.precision, d.recall, cf, d.mean_iou,
                     d.corner_error_median_m, d.corner_error_p95_m, wt, wp, abs(wp - wt),
                     tuple(m.iou for m in matches), tuple(c for m in matches for c in m.corner_errors_m))


def _box_f1(tb: np.ndarray, pb: np.ndarray, iou_threshold: float) -> tuple[float, float]:
    """(F1, summed IoU) of one-to-one IoU matches between two sets of boxes ``(N, 4)`` (u0, v0, u1, v1)."""
    if len(tb) == 0 or len(pb) == 0:
        return 0.0, 0.0
    w = np.clip(np.minimum(tb[:, None, 2], pb[None, :, 2]) - np.maximum(tb[:, None, 0], pb[None, :, 0]), 0, None)
    h = np.clip(np.minimum(tb[:, None, 3], pb[None, :, 3]) - np.maximum(tb[:, None, 1], pb[None, :, 1]), 0, None)
    inter = w * h
    area = lambda b: (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])  # noqa: E731
    iou = inter / np.maximum(area(tb)[:, None] + area(pb)[None, :] - inter, 1e-12)
    ok = iou >= iou_threshold - 1e-12
    if not ok.any():
        return 0.0, 0.0
    rows, cols = linear_sum_assignment(np.where(ok, iou, 0.0), maximize=True)
    hit = ok[rows, cols]
    return 2.0 * int(hit.sum()) / (len(tb) + len(pb)), float(iou[rows, cols][hit].sum())


def shift_ceiling(truth: TruthFacade, pred: Sequence[Opening], *, max_shift_m: float = 1.0, step_m: float = 0.05,
                  iou_threshold: float = 0.5) -> dict:
    """The best F1@``iou_threshold`` that one translation of the predictions in the wall gives.

    What a pose correction could give a view at most: at street distances a camera's
    height or pitch moves the openings of a wall up it, and x, y or heading along it,
    nearly as one translation; what a translation cannot mend (an opening missed, split
    or of the wrong size) is the openings'. Scored on the bounding boxes (the openings
    here are rectangles), after dropping the ignored predictions, over a grid of shifts
    within ``max_shift_m`` every ``step_m``. Returns ``{"f1": F1 at no shift, "best_f1",
    "du_m", "dv_m", "mean_iou"}`` (of equal F1, the shift with the largest summed IoU of
    the matches: where the openings sit best).
    """
    pred = drop_ignored(pred, truth.ignore_uv)
    tb = np.array([o.bounds for o in truth.openings], float).reshape(-1, 4)
    pb = np.array([o.bounds for o in pred], float).reshape(-1, 4)
    steps = np.arange(-max_shift_m, max_shift_m + 1e-9, step_m)
    unshifted = _box_f1(tb, pb, iou_threshold)
    best = (unshifted, 0.0, 0.0)  # a shift is reported only where it does better
    for du in steps:
        for dv in steps:
            key = _box_f1(tb, pb + [du, dv, du, dv], iou_threshold)
            if key > best[0]:
                best = (key, float(du), float(dv))
    (f1, sum_iou), du, dv = best
    n_hit = f1 * (len(tb) + len(pb)) / 2.0
    return {"f1": unshifted[0], "best_f1": f1, "du_m": round(du, 3), "dv_m": round(dv, 3),
            "mean_iou": sum_iou / n_hit if n_hit else math.nan}


def pooled(scores: Sequence[ViewScore], label: str = "pooled") -> ViewScore:
    """Counts added over views; IoU and corners over all matches; WWR error averaged."""
    nt, npred = sum(s.n_truth for s in scores), sum(s.n_pred for s in scores)
    ti, tc = sum(s.tp_iou for s in scores), sum(s.tp_centre for s in scores)
    p, r, f = _f1(ti, nt, npred)
    _, _, cf = _f1(tc, nt, npred)
    ious = np.array([x for s in scores for x in s.ious])
    corners = np.array([x for s in scores for x in s.corners_m])
    nan = math.nan
    err = [s.wwr_abs_error for s in scores if math.isfinite(s.wwr_abs_error)]
    return ViewScore(label, "", nt, npred, ti, tc, f, p, r, cf, float(ious.mean()) if len(ious) else nan,
                     float(np.median(corners)) if len(corners) else nan,
                     float(np.percentile(corners, 95)) if len(corners) else nan, nan, nan,
                     float(np.mean(err)) if err else nan)


# ----------------------------------------------------------------------------- running


def panorama_table(src: Path, dst: Path, panorama_id: str | Sequence[str], *,
                   camera_z_from_ellipsoidal: bool | Sequence[bool], geoid_height_m: float) -> Path:
    """Rows of a panorama table (one per id, in order); with ``camera_z_from_ellipsoidal``
    (per id, or one for all), ``camera_z_m = h − N`` (no geoid grid offline: ``N`` is the
    truth set's stated quasi-geoid height)."""
    ids = [panorama_id] if isinstance(panorama_id, str) else list(panorama_id)
    with_z = ([camera_z_from_ellipsoidal] * len(ids) if isinstance(camera_z_from_ellipsoidal, bool)
              else list(camera_z_from_ellipsoidal))
    with open(src, newline="") as fh:
        reader = csv.DictReader(fh)
        table = list(reader)
        fields = list(reader.fieldnames or [])
    rows = []
    for pid in ids:
        found = [r for r in table if pid in (r.get("pano_id"), r.get("image_id"), r.get("id"))]
        if len(found) != 1:
            raise InputError(f"{src} has {len(found)} rows for panorama {pid} (one expected)")
        rows.append(dict(found[0]))
    if any(with_z):
        fields.append("camera_z_m")
    for pid, row, z in zip(ids, rows, with_z):
        if not z:
            continue
        h = row.get("h_ellipsoidal_m") or row.get("altitude_ellipsoidal_m")
        if not h:
            raise InputError(f"{src}: panorama {pid} has no ellipsoidal height for camera_z_m")
        row["camera_z_m"] = f"{float(h) - geoid_height_m:.3f}"
    with open(dst, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return dst


def city_model_file(spec: dict, data_root: Path, work: Path, key: str) -> Path:
    """The city model of a truth set entry: a file under the data root, or LOD1 blocks
    built from façade outlines (:func:`facadex.citymodel.blocks.blocks_from_outlines`)."""
    if "path" in spec:
        return data_root / spec["path"]
    outlines = json.loads((data_root / spec["outlines"]).read_text())
    path = work / f"{key}.city.json"
    path.write_text(json.dumps(blocks_from_outlines(outlines, ground_z=float(spec.get("ground_z", 0.0)),
                                                    buildings=spec.get("buildings"))))
    return path


@dataclass(frozen=True)
class RealBenchmarkResult:
    detector: str
    views: tuple[ViewScore, ...]
    by_facade: tuple[ViewScore, ...]
    total: ViewScore
    agreement: tuple[dict, ...]
    notes: tuple[str, ...]
    fused: tuple[ViewScore, ...] = ()
    levelling: tuple[dict, ...] = ()
    ceilings: tuple[dict, ...] = ()

    def as_dict(self) -> dict:
        return json_clean({"detector": self.detector, "views": [v.as_dict() for v in self.views],
                           "by_facade": [v.as_dict() for v in self.by_facade], "pooled": self.total.as_dict(),
                           "fused": [v.as_dict() for v in self.fused], "agreement": list(self.agreement),
                           "levelling": list(self.levelling), "shift_ceiling": list(self.ceilings),
                           "notes": list(self.notes)})

    def markdown(self) -> str:
        head = ("| view | status | truth / found | F1@0.5 (P / R) | centre F1 | mean IoU | corner median / p95 (m) "
                "| WWR truth / found | WWR abs. error |")
        lines = [head, "|---|---|---|---|---|---|---|---|---|"]

        def f(x, d=3):
            return "–" if x is None or not math.isfinite(x) else f"{x:.{d}f}"

        def table(*columns):  # a blank line, a header row and its rule
            return ["", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]

        for s in (*self.views, *self.by_facade, self.total, *self.fused):
            lines.append(f"| {s.label} | {s.status} | {s.n_truth} / {s.n_pred} | {f(s.f1, 2)} ({f(s.precision, 2)} / "
                         f"{f(s.recall, 2)}) | {f(s.centre_f1, 2)} | {f(s.mean_iou)} | {f(s.corner_median_m, 2)} / "
                         f"{f(s.corner_p95_m, 2)} | {f(s.wwr_truth)} / {f(s.wwr_pred)} | {f(s.wwr_abs_error)} |")
        if self.agreement:
            lines += table("façade", "views", "mask IoU", "F1@0.5", "registered: shift du, dv (m), pairs", "mask IoU",
                           "F1@0.5")
            for a in self.agreement:
                reg = (f"{a['shift_du_m']:+.2f}, {a['shift_dv_m']:+.2f}, {a['shift_pairs']}" if a.get("shift_pairs")
                       else "not registered")
                lines.append(f"| {a['facade']} | {a['view_a']} vs {a['view_b']} | {f(a['mask_iou'])} | {f(a['f1'], 2)} "
                             f"| {reg} | {f(a.get('registered_mask_iou'))} | {f(a.get('registered_f1'), 2)} |")
        if self.levelling:
            lines += table("view", "tilt ° (± se)", "pitch °", "roll °", "vertical edges", "bearing °", "distance m",
                           "openings' rise if ignored (m)", "the run's pitch, roll °")
            for v in self.levelling:
                lines.append(f"| {v['view']} | {f(v['tilt_deg'], 2)} (± {f(v['se_deg'], 2)}) | {f(v['pitch_deg'], 2)} "
                             f"| {f(v['roll_deg'], 2)} | {v['n_edges']} | {f(v['bearing_deg'], 1)} "
                             f"| {f(v['distance_m'], 1)} | {f(v['wall_shift_m'], 2)} "
                             f"| {v['run_pitch_deg']:+.2f}, {v['run_roll_deg']:+.2f} |")
        if self.ceilings:
            lines += table("view", "F1@0.5 on boxes", "at the best wall shift", "shift du, dv (m)", "mean IoU there")
            for c in self.ceilings:
                lines.append(f"| {c['view']} | {f(c['f1'], 2)} | {f(c['best_f1'], 2)} | {c['du_m']:+.2f}, "
                             f"{c['dv_m']:+.2f} | {f(c['mean_iou'])} |")
        return "\n".join(lines + [f"- {n}" for n in self.notes])


def _levelling(out, image_path: Path, building_id: str, facade_id: str, label: str) -> dict | None:
    """The panorama's tilt (:func:`measure_tilt`) and what it does to the façade, from the
    run's prepared job (the pose the run used)."""
    job = read_job_of(out.work_dir, building_id)
    placed = next(iter(job.panoramas.values()))
    tilt = measure_tilt(decode_panorama(image_path, min_width=LEVEL_WIDTH))
    if tilt is None:
        return None
    d = job.facades[facade_id].centroid_local - placed.position
    bearing = float(np.degrees(np.arctan2(d[0], d[1])) - placed.heading_grid_deg)
    dist = float(np.hypot(d[0], d[1]))
    return {"view": label, "tilt_deg": tilt.tilt_deg, "se_deg": tilt.se_deg, "pitch_deg": tilt.pitch_deg,
            "roll_deg": tilt.roll_deg, "n_edges": tilt.n_edges, "bearing_deg": bearing % 360.0, "distance_m": dist,
            "wall_shift_m": tilt.wall_shift_m(bearing, dist),
            # the pipeline's own pitch and roll for the run (the table's, or a levelling its
            # pose fit confirmed)
            "run_pitch_deg": placed.record.pitch_deg, "run_roll_deg": placed.record.roll_deg}


def _facade_row(out, building_id: str, facade_id: str) -> dict | None:
    oc = ResultStore(out.work_dir / "results").get(building_id)
    if oc is None:
        return None
    return next((r for r in oc.payload.get("facades", []) if r["facade_id"] == facade_id), None)


def run_view(model_path: Path, table: Path, run_dir: Path, images_dir: Path, options: ReconstructOptions,
             truth: TruthFacade):
    """``facadex reconstruct`` of the truth façade's building from one table into ``run_dir``:
    (the run, the façade's openings, ``"done"`` or what it ended as and why)."""
    out = reconstruct(model_path, table, run_dir / "out.city.json", images_dir=images_dir, options=options,
                      building_ids=[truth.building_id], workers=1, resume=False)
    row = _facade_row(out, truth.building_id, truth.facade_id)
    if row is None or row["status"] != "done":
        return out, [], "no result" if row is None else f"{row['status']}: {row.get('reason', '')}"
    return out, [opening_from_dict(truth.facade_id, o) for o in row["openings"]], "done"


def _fused_run(ts: TruthSet, key: str, idx: list[int], data_root: Path, out_dir: Path, base: ReconstructOptions,
               detector: str, camera_z: bool, models: dict, polygons: dict, notes: list,
               progress: Callable[[str], None] | None) -> ViewScore:
    """One run of façade ``key`` with all its views ``idx`` together, scored against the truth."""
    tf = ts.facades[key]
    views = [ts.views[k] for k in idx]
    label = f"{key} fused ({' + '.join(v.panorama_id.rsplit('_', 1)[-1] for v in views)})"
    run_dir = out_dir / f"fused_{key}"
    run_dir.mkdir(exist_ok=True)
    table = panorama_table(data_root / "amsterdam" / "panoramas.csv", run_dir / "panoramas.csv",
                           [v.panorama_id for v in views],
                           camera_z_from_ellipsoidal=[camera_z and v.camera_z_from_ellipsoidal for v in views],
                           geoid_height_m=ts.geoid_height_m)
    opts = ReconstructOptions(**{**base.as_dict(), "detector": detector,
                                 "max_distance_m": max(v.max_distance_m for v in views), "max_views": len(views)})
    if progress:
        progress(f"{label}: reconstruct")
    out = reconstruct(models[views[0].city_model], table, run_dir / "out.city.json", images_dir=data_root / "amsterdam",
                      options=opts, building_ids=[tf.building_id], workers=1, resume=False)
    row = _facade_row(out, tf.building_id, tf.facade_id)
    if row is None or row["status"] != "done":
        why = "no result" if row is None else f"{row['status']}: {row.get('reason', '')}"
        notes.append(f"{label}: {why}")
        return score_view(label, tf, [], polygons[tf.facade_id], why.split(":")[0])
    seen = sorted(r["panorama_id"].rsplit("_", 1)[-1] for r in row["views"])
    moves = ", ".join(f"{r['panorama_id'].rsplit('_', 1)[-1]} {r['registration_shift_m']}" for r in row["views"]
                      if r.get("registration_shift_m") is not None)
    notes.append(f"{label}: views used {', '.join(seen)}; agreement {row.get('agreement')} (registered; "
                 f"{row.get('agreement_unregistered')} as the views come), confidence {row.get('confidence')}; "
                 f"each view's move onto the common frame (du, dv m): {moves or 'none'}")
    return score_view(label, tf, [opening_from_dict(tf.facade_id, o) for o in row["openings"]],
                      polygons[tf.facade_id])


def run_real_benchmark(data_root: str | Path, out_dir: str | Path, *, truth: str | Path = DEFAULT_TRUTH,
                       detector: str = "default", options: ReconstructOptions | None = None,
                       camera_z: bool = True, progress: Callable[[str], None] | None = None, fuse: bool = True,
                       levelling: bool = True) -> RealBenchmarkResult:
    """Run every view of the truth set through ``facadex reconstruct`` and score it.

    Parameters
    ----------
    data_root : path
        The folder holding the truth set's data (``amsterdam/`` for the shipped set).
    out_dir : path
        Runs, tables and ``real.json`` / ``real.md`` go here.
    truth : path
        The truth set (default: the one in this repository).
    detector : str
        As ``facadex reconstruct --detector``.
    options : ReconstructOptions, optional
        Base options; the detector, ``max_distance_m`` and ``max_views=1`` are set per view.
    camera_z : bool
        Give ``camera_z_m`` where a view asks for it (``camera_z_from_ellipsoidal``);
        False gives it to none: every camera stands on the ground of the façades within
        the view's reach at an assumed height, which the pose fit searches.
    fuse : bool
        Run each façade with several views once more with all of them (scored as "fused").
    levelling : bool
        Measure each view's levelling (:func:`facadex.reconstruct.level.measure_tilt`).
    """
    ts = load_truth(truth)
    data_root, out_dir = Path(data_root), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    base = options or ReconstructOptions()
    models, polygons, scores, notes, per_view_openings, levels, fused, ceilings = {}, {}, [], [], {}, [], [], []
    for k, view in enumerate(ts.views):
        tf = ts.facades[view.facade]
        if view.city_model not in models:
            models[view.city_model] = city_model_file(ts.city_models[view.city_model], data_root, out_dir,
                                                      view.city_model)
            polygons.update({f.facade_id: f.polygon_uv for f in extract_facades(load_city_model(models[view.city_model]))})
        if tf.facade_id not in polygons:
            raise InputError(f"façade {tf.facade_id} of the truth set is not in city model {view.city_model}")
        run_dir = out_dir / f"view{k}_{view.panorama_id.rsplit('_', 1)[-1]}"
        run_dir.mkdir(exist_ok=True)
        table = panorama_table(data_root / "amsterdam" / "panoramas.csv", run_dir / "panoramas.csv", view.panorama_id,
                               camera_z_from_ellipsoidal=camera_z and view.camera_z_from_ellipsoidal,
                               geoid_height_m=ts.geoid_height_m)
        opts = ReconstructOptions(**{**base.as_dict(), "detector": detector, "max_distance_m": view.max_distance_m,
                                     "max_views": 1})
        if progress:
            progress(f"{view.label}: reconstruct")
        out, pred, status = run_view(models[view.city_model], table, run_dir, data_root / "amsterdam", opts, tf)
        row = _facade_row(out, tf.building_id, tf.facade_id)
        if status != "done":
            notes.append(f"{view.label}: {status}")
            status = status.split(":")[0]
        per_view_openings[k] = pred
        scores.append(score_view(view.label, tf, pred, polygons[tf.facade_id], status))
        ceilings.append({"view": view.label, **shift_ceiling(tf, pred)})
        if levelling and row is not None:
            lv = _levelling(out, data_root / "amsterdam" / f"{view.panorama_id}.jpg", tf.building_id, tf.facade_id,
                            view.label)
            if lv is not None:
                levels.append(lv)
    by_facade = []
    agreement = []
    for key in ts.facades:
        idx = [k for k, v in enumerate(ts.views) if v.facade == key]
        if len(idx) > 1:
            by_facade.append(pooled([scores[k] for k in idx], f"{key} (all views)"))
            tf = ts.facades[key]
            for a, b in zip(idx, idx[1:]):
                s = cross_view_agreement(per_view_openings[a], per_view_openings[b], region_uv=polygons[tf.facade_id],
                                         facade_id=tf.facade_id)
                entry = {"facade": key, "view_a": ts.views[a].panorama_id.rsplit("_", 1)[-1],
                         "view_b": ts.views[b].panorama_id.rsplit("_", 1)[-1], "mask_iou": s.mask_iou, "f1": s.f1}
                reg = register_openings(per_view_openings[a], per_view_openings[b])
                if reg is not None:
                    moved = [Opening(o.facade_id, o.kind, o.polygon_uv + reg.shift) for o in per_view_openings[b]]
                    r = cross_view_agreement(per_view_openings[a], moved, region_uv=polygons[tf.facade_id],
                                             facade_id=tf.facade_id)
                    entry.update(shift_du_m=reg.du_m, shift_dv_m=reg.dv_m, shift_pairs=reg.n_pairs,
                                 registered_mask_iou=r.mask_iou, registered_f1=r.f1)
                agreement.append(entry)
            if fuse:
                fused.append(_fused_run(ts, key, idx, data_root, out_dir, base, detector, camera_z, models, polygons,
                                        notes, progress))
    result = RealBenchmarkResult(detector, tuple(scores), tuple(by_facade), pooled(scores), tuple(agreement),
                                 tuple(notes), tuple(fused), tuple(levels), tuple(ceilings))
    (out_dir / "real.json").write_text(json.dumps(result.as_dict(), indent=1))
    (out_dir / "real.md").write_text(result.markdown() + "\n")
    return result
