"""The accuracy benchmark: seeded synthetic streets, reconstructed and scored against the truth.

A fixed set of procedural streets (:func:`facadex.synthetic.street.make_street`, several
kinds and seeds) is rendered once per street (:func:`write_benchmark_inputs`: the LOD2
model, panorama JPEGs, per-pixel truth labels, the truth LOD3 file and one panorama table
per pose-noise level), then reconstructed end to end with
:func:`facadex.pipeline.run.reconstruct` for every (detector, camera model, pose noise)
and scored with :func:`facadex.evaluate.metrics.evaluate_files` against the truth LOD3.

What the table holds, per (detector, camera, noise), pooled over the streets:

* openings matched one-to-one by IoU in the wall plane: precision / recall / F1 at IoU 0.5
  (counts summed over streets), mean matched IoU, corner error median and 95th percentile
  (all matched corners of all streets pooled);
* WWR absolute error, the mean over all truth façades;
* FRDS (the paper's Eq. 5), the mean of the per-view values the pipeline records (exact
  camera only: the paper path records none);
* seconds per building: wall time of ``reconstruct`` (preparation included) over the
  buildings processed, and the process CPU time likewise (the machine may be shared).

The **Must-hold subset** (issue 3): façades all of whose chosen views lie within
``subset_distance_m`` (30 m) and ``subset_angle_deg`` (60°), oracle detector, exact poses,
20 px/m. Those façades are read from the run's stored per-building results (their
``views``), and their openings scored with :func:`facadex.evaluate.metrics.evaluate_openings`
against the scene's truth openings (the scene and the pipeline take their façades from the
same model with the same extractor, so façade ids agree; :func:`subset_scores` checks it).
The subset is scored on the main runs and on extra *Must-hold passes*
(:class:`MustHoldPass`): the same streets rendered at 4096 px (the panorama size of the
issue), because a 2048 px panorama samples a façade 30 m away at only
``2048 / (2π · 30) ≈ 11`` px/m, coarser than the 20 px/m grid; and the same at 4096 px
without occluders, balconies and awnings, which separates what the geometry costs from what
trees, cars and balconies hide (the oracle reads the rendered truth, so an opening half
behind a tree is half an opening).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from facadex import __version__
from facadex.apps.demo import SceneInputs, write_scene_inputs
from facadex.citymodel.opening import Opening  # noqa: F401 - used by the doctests
from facadex.datasets.cmp_photos import cmp_photos
from facadex.detect import get_detector
from facadex.errors import DetectorError, InputError
from facadex.evaluate.metrics import detection_scores, evaluate_files, evaluate_openings, json_clean
from facadex.fileio import atomic_write_text
from facadex.pipeline.job import ReconstructOptions
from facadex.pipeline.results import facades_within, read_run_results
from facadex.pipeline.run import reconstruct
from facadex.reconstruct.regularise import regularise
from facadex.synthetic.scene import texture_with_photos
from facadex.synthetic.street import make_street

__all__ = [
    "EXACT",
    "FULL_SET",
    "QUICK_SET",
    "PHOTO_SET",
    "REALISTIC",
    "BenchmarkResult",
    "BenchmarkSet",
    "MustHoldPass",
    "PoseNoise",
    "RunScores",
    "StreetSpec",
    "SubsetScores",
    "pool_scores",
    "run_accuracy_benchmark",
    "subset_scores",
    "truth_on_grid",
    "truth_regularised",
    "write_benchmark_inputs",
]


# ---------------------------------------------------------------------------------------
# the set
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StreetSpec:
    """One procedural street of the set: ``make_street(seed, n_buildings, kind=kind)``.

    ``max_cameras`` keeps only the first cameras along the street (smaller, faster sets);
    ``occluder_density`` scales the trees, cars, poles and people (0: none);
    ``attachments`` keeps the balconies and shop awnings (False: the same street without);
    ``photo_fraction`` dresses that share of the façades with openings in real façade
    photos (:func:`facadex.synthetic.scene.texture_with_photos`, the photos' boxes become
    the truth), which :meth:`make_scene` then needs.
    """

    kind: str
    seed: int
    n_buildings: int
    max_cameras: int | None = None
    occluder_density: float = 1.0
    attachments: bool = True
    photo_fraction: float = 0.0

    @property
    def label(self) -> str:
        return (f"{self.kind}{self.seed}" + ("" if self.occluder_density == 1.0 else f"_occ{self.occluder_density:g}")
                + ("" if self.attachments else "_noatt")
                + ("" if self.photo_fraction == 0 else f"_photo{self.photo_fraction:g}"))

    def make_scene(self, photos=None):
        kw = {} if self.attachments else {"attachments": False}
        scene = make_street(self.seed, self.n_buildings, kind=self.kind, occluder_density=self.occluder_density, **kw)
        if self.photo_fraction > 0:
            if not photos:
                raise InputError(f"street {self.label} is dressed in façade photos: give the photos "
                                 "(facadex benchmark accuracy --photos --data DATA)")
            scene = texture_with_photos(scene, photos, self.seed, fraction=self.photo_fraction)
        if self.max_cameras is not None:
            if self.max_cameras < 1:
                raise InputError(f"max_cameras must be >= 1; got {self.max_cameras}")
            scene = replace(scene, cameras=scene.cameras[: self.max_cameras])
        return scene


@dataclass(frozen=True)
class PoseNoise:
    """Errors injected into the panorama table (σ of zero-mean Gaussians)."""

    name: str
    gps_sigma_m: float = 0.0
    heading_sigma_deg: float = 0.0
    height_sigma_m: float = 0.0
    pitch_sigma_deg: float = 0.0
    roll_sigma_deg: float = 0.0

    @property
    def is_exact(self) -> bool:
        return not any((self.gps_sigma_m, self.heading_sigma_deg, self.height_sigma_m,
                        self.pitch_sigma_deg, self.roll_sigma_deg))

    def table_kwargs(self) -> dict:
        """Keyword arguments of :func:`facadex.synthetic.render.make_metadata_table`."""
        return {"gps_sigma_m": self.gps_sigma_m, "heading_sigma_deg": self.heading_sigma_deg,
                "height_sigma_m": self.height_sigma_m, "pitch_sigma_deg": self.pitch_sigma_deg,
                "roll_sigma_deg": self.roll_sigma_deg}


EXACT = PoseNoise("exact")
REALISTIC = PoseNoise("GPS 1 m, heading 1°, height 0.5 m", gps_sigma_m=1.0, heading_sigma_deg=1.0, height_sigma_m=0.5)


@dataclass(frozen=True)
class MustHoldPass:
    """An extra rendering of the streets, scored on the Must-hold subset only.

    ``occluder_density`` and ``attachments`` replace each street's own; ``camera_models``
    are run with the oracle detector at exact poses.
    """

    width: int
    occluder_density: float = 1.0
    camera_models: tuple[str, ...] = ("spherical", "paper")
    attachments: bool = True

    @property
    def label(self) -> str:
        occ = (", no occluders" if self.occluder_density == 0 else
               ("" if self.occluder_density == 1.0 else f", occluders ×{self.occluder_density:g}"))
        if not self.attachments:
            occ = occ.replace("no occluders", "no occluders or balconies/awnings") if occ else ", no balconies/awnings"
        return f"{self.width} px{occ}"


@dataclass(frozen=True)
class BenchmarkSet:
    """Everything that fixes the benchmark (all of it goes into the result's ``config``).

    Attributes
    ----------
    streets : tuple of StreetSpec
    width : int
        Rendered panorama width (px) of the main table.
    detectors, camera_models : tuple of str
        Every combination is run; a detector that cannot load (the shipped model not yet
        in the package) is skipped with a note.
    noise : tuple of PoseNoise
    px_per_m, max_distance_m, max_angle_deg : float
        Pipeline options: rectified resolution, and the views allowed (8–40 m and 0–70°
        by default: the scenes put cameras at ≥ 8 m).
    subset_distance_m, subset_angle_deg : float
        The Must-hold subset.
    must_hold_passes : tuple of MustHoldPass
        Extra renderings of every street for the Must-hold subset alone (oracle, exact
        poses).
    render_kwargs : mapping
        For :func:`facadex.synthetic.render.render_panorama` (sensor noise, JPEG).
    photo_root : str, optional
        Data folder holding ``cmp/``: streets with a ``photo_fraction`` wear its
        **validation** photos (never seen by the shipped model in training).
    """

    streets: tuple[StreetSpec, ...]
    width: int = 2048
    detectors: tuple[str, ...] = ("oracle", "default")
    camera_models: tuple[str, ...] = ("spherical", "paper")
    noise: tuple[PoseNoise, ...] = (EXACT, REALISTIC)
    px_per_m: float = 20.0
    max_distance_m: float = 40.0
    max_angle_deg: float = 70.0
    subset_distance_m: float = 30.0
    subset_angle_deg: float = 60.0
    must_hold_passes: tuple[MustHoldPass, ...] = ()
    render_kwargs: Mapping = field(default_factory=lambda: {"jpeg_quality": 90, "noise": 2.0})
    photo_root: str | None = None

    def __post_init__(self):
        if not self.streets:
            raise InputError("a benchmark set needs at least one street")
        if not self.noise or not any(n.is_exact for n in self.noise):
            raise InputError("a benchmark set needs the exact-pose level (the Must-hold subset uses it)")

    def as_dict(self) -> dict:
        d = asdict(self)
        d["render_kwargs"] = dict(self.render_kwargs)
        d["must_hold_passes"] = [{**asdict(m), "label": m.label} for m in self.must_hold_passes]
        return d


FULL_SET = BenchmarkSet(
    streets=(StreetSpec("canal", 405, 10), StreetSpec("modern", 202, 6), StreetSpec("mixed", 303, 8)),
    must_hold_passes=(MustHoldPass(4096),
                      MustHoldPass(4096, occluder_density=0.0, camera_models=("spherical",), attachments=False)),
)
QUICK_SET = BenchmarkSet(streets=(StreetSpec("mixed", 11, 6, max_cameras=3),))
#: The full set's streets with every façade that has openings dressed in a CMP validation
#: photo: real façades seen through the panorama and the rectification, the closest we
#: have to the held-out "synthetic streets textured with real façade photos". Give it the
#: data folder: ``replace(PHOTO_SET, photo_root=DATA)``.
PHOTO_SET = BenchmarkSet(
    streets=tuple(replace(s, photo_fraction=1.0) for s in FULL_SET.streets),
    camera_models=("spherical",),
)


# ---------------------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------------------
def write_benchmark_inputs(scene, folder, *, width: int, noise: Sequence[PoseNoise] = (EXACT,), seed: int = 0,
                           render_kwargs: Mapping | None = None, progress: Callable[[str], None] | None = None
                           ) -> SceneInputs:
    """Render every camera of ``scene`` once and write the inputs of all noise levels.

    :func:`facadex.apps.demo.write_scene_inputs` with one table per noise level
    (``panoramas_<k>.csv``, errors drawn from ``default_rng(seed)``) sharing the images and
    labels; the returned ``tables`` are keyed by the level's name.
    """
    if not noise:
        raise InputError("write_benchmark_inputs needs at least one noise level")
    stems = [f"panoramas_{k}" for k in range(len(noise))]
    inputs = write_scene_inputs(scene, folder, width=width, seed=seed, render_kwargs=render_kwargs,
                                tables={stem: level.table_kwargs() for stem, level in zip(stems, noise)},
                                progress=None if progress is None else (lambda msg: progress("  " + msg)))
    return replace(inputs, tables={level.name: inputs.tables[stem] for stem, level in zip(stems, noise)})


# ---------------------------------------------------------------------------------------
# scoring helpers
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PooledScores:
    """Detection and geometry scores pooled over several evaluations."""

    n_truth: int
    n_pred: int
    tp: int
    precision: float
    recall: float
    f1: float
    mean_iou: float
    corner_error_median_m: float
    corner_error_p95_m: float
    wwr_abs_error_mean: float
    n_facades_wwr: int


def pool_scores(results: Iterable) -> PooledScores:
    """Pool :class:`~facadex.evaluate.metrics.EvaluationResult` s of disjoint scenes.

    Counts add up; IoU and corner errors are pooled over all matches (so the median is
    the median of all corners, not a median of medians); the WWR error is the mean over
    all façades of all results.
    """
    results = list(results)
    n_truth = sum(r.overall.n_truth for r in results)
    n_pred = sum(r.overall.n_pred for r in results)
    matches = [m for r in results for m in r.matches]
    d = detection_scores(n_truth, n_pred, matches)
    wwr = [f.abs_error for r in results if r.wwr is not None for f in r.wwr.per_facade]
    return PooledScores(n_truth, n_pred, d.tp, d.precision, d.recall, d.f1, d.mean_iou, d.corner_error_median_m,
                        d.corner_error_p95_m, float(np.mean(wwr)) if wwr else float("nan"), len(wwr))


@dataclass(frozen=True)
class SubsetScores:
    """The Must-hold subset of one (camera, width) run, pooled over the streets."""

    width: int
    camera_model: str
    n_facades: int
    scores: PooledScores
    label: str = ""
    corner_limit_m: float = 0.05
    iou_min: float = 0.95

    @property
    def holds(self) -> bool:
        s = self.scores
        return bool(s.corner_error_median_m <= self.corner_limit_m and s.mean_iou >= self.iou_min)


def subset_scores(scene, openings, views, max_distance_m: float, max_angle_deg: float, *, keep=None):
    """Score the façades of :func:`facades_within` against the scene's truth openings.

    ``keep`` (a set of façade ids) replaces the selection by ``views``: the benchmark
    scores the paper camera on the façades the exact camera's run selected, so that both
    rows count the same façades (the paper's method uses one view per façade, ours two).

    Returns ``(EvaluationResult, n_facades)``. Raises :class:`InputError` when a façade of
    the run is unknown to the scene (the two façade extractions disagree: the subset would
    be meaningless).
    """
    known = {f.facade_id for f in scene.facades}
    unknown = sorted(set(views) - known)
    if unknown:
        raise InputError(f"{len(unknown)} façade id(s) of the run are not in the scene (e.g. {unknown[0]}); "
                         "the pipeline and the scene extracted different façades")
    if keep is None:
        keep = facades_within(views, max_distance_m, max_angle_deg)
    truth = [o for o in scene.openings if o.facade_id in keep]
    pred = [o for o in openings if o.facade_id in keep]
    areas = {fid: a for fid, a in scene.facade_areas().items() if fid in keep}
    return evaluate_openings(truth, pred, areas), len(keep)


def truth_on_grid(scene, facade_ids, px_per_m: float) -> tuple[list, list]:
    """The truth openings of ``facade_ids`` and the same rasterised on the rectified grid.

    Every vertex moves to the nearest pixel edge of the façade's rectified grid
    (``u = u_min + k / px_per_m``, ``v = v_max - k / px_per_m``): what a perfect per-pixel
    detector at ``px_per_m`` returns. Scoring the second list against the first gives the
    resolution floor of the IoU and corner error.

    >>> from types import SimpleNamespace as NS
    >>> from facadex.citymodel.opening import rectangle_uv
    >>> f = NS(facade_id="f", u_range=(0.0, 10.0), v_range=(0.0, 8.0))
    >>> sc = NS(facades=[f], openings=[Opening("f", "window", rectangle_uv(1.01, 2.03, 2.26, 3.5))])
    >>> truth, grid = truth_on_grid(sc, {"f"}, 20.0)
    >>> np.round(grid[0].bounds, 3).tolist()
    [1.0, 2.05, 2.25, 3.5]
    """
    fac = {f.facade_id: f for f in scene.facades}
    truth, snapped = [], []
    for o in scene.openings:
        if o.facade_id not in facade_ids:
            continue
        f = fac[o.facade_id]
        u_min, v_max = float(f.u_range[0]), float(f.v_range[1])
        uv = np.asarray(o.polygon_uv, dtype=np.float64)
        u = u_min + np.round((uv[:, 0] - u_min) * px_per_m) / px_per_m
        v = v_max - np.round((v_max - uv[:, 1]) * px_per_m) / px_per_m
        truth.append(o)
        snapped.append(replace(o, polygon_uv=np.stack([u, v], axis=-1)))
    return truth, snapped


def truth_regularised(scene, facade_ids) -> tuple[list, list]:
    """The truth openings of ``facade_ids`` and the same passed through the pipeline's regulariser.

    :func:`facadex.reconstruct.regularise.regularise` with its default options, per
    façade: what the regularisation alone (clip, plausible sizes, row/column snapping,
    overlaps) does to perfect input.
    """
    fac = {f.facade_id: f for f in scene.facades}
    truth, out = [], []
    for fid in sorted(facade_ids):
        ops = [o for o in scene.openings if o.facade_id == fid]
        if ops:
            truth += ops
            out += regularise(ops, fac[fid])
    return truth, out


# ---------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunScores:
    """One row of the table: a (detector, camera, noise) combination over all streets."""

    detector: str
    camera_model: str
    noise: str
    width: int
    n_buildings: int
    n_buildings_failed: int
    n_facades_done: int
    scores: PooledScores
    frds_mean: float
    n_frds_views: int
    seconds_per_building: float
    cpu_seconds_per_building: float
    n_view_errors: int = 0
    n_lost_in_writer: int = 0


@dataclass(frozen=True)
class BenchmarkResult:
    """The table rows, the Must-hold subset, the views used and notes."""

    rows: tuple[RunScores, ...]
    must_hold: tuple[SubsetScores, ...]
    config: dict
    view_stats: dict
    notes: tuple[str, ...]
    seconds: float

    def as_dict(self) -> dict:
        return json_clean({
            "config": self.config,
            "rows": [asdict(r) for r in self.rows],
            "must_hold": [{**asdict(s), "holds": s.holds} for s in self.must_hold],
            "view_stats": self.view_stats,
            "notes": list(self.notes),
            "seconds": self.seconds,
        })

    def markdown(self) -> str:
        """The main table, the Must-hold table and the views used, as markdown."""
        return "\n".join([markdown_table(self.rows), "", markdown_must_hold(self.must_hold), "",
                          markdown_views(self.view_stats)] + ([""] + [f"- {n}" for n in self.notes] if self.notes else []))


def _f(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}f}"


def markdown_table(rows: Sequence[RunScores]) -> str:
    """The main table (one row per detector, camera, noise).

    >>> head, rule = markdown_table([]).splitlines()
    >>> head.split(" | ")[:3], rule.count("---")
    (['| detector', 'camera', 'poses'], 14)
    """
    head = ("| detector | camera | poses | openings (truth / found / matched) | corner error median (m) "
            "| corner error p95 (m) | mean matched IoU | P@0.5 | R@0.5 | F1@0.5 | WWR abs. error | FRDS "
            "| s / building (wall) | s / building (CPU) |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        s = r.scores
        lines.append(f"| {r.detector} | {r.camera_model} | {r.noise} | {s.n_truth} / {s.n_pred} / {s.tp} "
                     f"| {_f(s.corner_error_median_m)} | {_f(s.corner_error_p95_m)} | {_f(s.mean_iou)} "
                     f"| {_f(s.precision)} | {_f(s.recall)} | {_f(s.f1)} | {_f(s.wwr_abs_error_mean)} "
                     f"| {_f(r.frds_mean)} | {_f(r.seconds_per_building, 2)} | {_f(r.cpu_seconds_per_building, 2)} |")
    return "\n".join(lines)


def markdown_must_hold(subsets: Sequence[SubsetScores]) -> str:
    """The Must-hold table: oracle detector, exact poses, façades within the limits."""
    head = ("| panoramas | camera | façades | openings (truth / found / matched) | corner error median (m) "
            "| corner error p95 (m) | mean matched IoU | recall | median ≤ 0.05 m and IoU ≥ 0.95 |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for s in subsets:
        p = s.scores
        lines.append(f"| {s.label or f'{s.width} px'} | {s.camera_model} | {s.n_facades} | {p.n_truth} / {p.n_pred} / {p.tp} "
                     f"| {_f(p.corner_error_median_m)} | {_f(p.corner_error_p95_m)} | {_f(p.mean_iou, 4)} "
                     f"| {_f(p.recall)} | {'yes' if s.holds else 'no'} |")
    return "\n".join(lines)


def markdown_views(stats: Mapping) -> str:
    """One paragraph: how many views, over which distances and angles."""
    if not stats or not stats.get("n_views"):
        return "Views used: none."
    return (f"Views used (oracle, exact camera, exact poses, main width): {stats['n_views']} views of "
            f"{stats['n_facades']} façades on {stats['n_buildings']} buildings; distance "
            f"{stats['distance_m'][0]:.1f}–{stats['distance_m'][1]:.1f} m (median {stats['distance_median_m']:.1f}), "
            f"angle to the normal {stats['angle_deg'][0]:.1f}–{stats['angle_deg'][1]:.1f}° "
            f"(median {stats['angle_median_deg']:.1f}); {stats['n_facades_subset']} façades have every view within "
            f"{stats['subset_distance_m']:g} m and {stats['subset_angle_deg']:g}°.")


def _view_stats(all_views: Sequence[Mapping[str, list]], subset_distance_m, subset_angle_deg, n_buildings) -> dict:
    vs = [v for views in all_views for vlist in views.values() for v in vlist]
    if not vs:
        return {"n_views": 0}
    d = np.array([float(v["distance_m"]) for v in vs])
    a = np.array([float(v["angle_deg"]) for v in vs])
    n_sub = sum(len(facades_within(views, subset_distance_m, subset_angle_deg)) for views in all_views)
    return {"n_views": len(vs), "n_facades": sum(sum(1 for x in views.values() if x) for views in all_views),
            "n_buildings": n_buildings, "distance_m": [float(d.min()), float(d.max())],
            "distance_median_m": float(np.median(d)), "angle_deg": [float(a.min()), float(a.max())],
            "angle_median_deg": float(np.median(a)), "n_facades_subset": int(n_sub),
            "subset_distance_m": subset_distance_m, "subset_angle_deg": subset_angle_deg}


def _detector_available(spec: str) -> str | None:
    """None when the detector loads, else the reason."""
    if spec == "oracle":
        return None

    try:
        get_detector(spec)
    except DetectorError as exc:
        return str(exc)
    return None


def run_accuracy_benchmark(out_dir, bench: BenchmarkSet = FULL_SET, *, workers: int = 1,
                           progress: Callable[[str], None] | None = None) -> BenchmarkResult:
    """Render the set, reconstruct every combination, score it; write the results.

    Parameters
    ----------
    out_dir : path
        Inputs go to ``out_dir/inputs/<street>_w<width>/``, runs to ``out_dir/runs/…``;
        ``out_dir/accuracy.json`` and ``out_dir/accuracy.md`` hold the result.
    bench : BenchmarkSet
        :data:`FULL_SET` (24 buildings, 10–15 minutes on two busy cores) or
        :data:`QUICK_SET` (one short street, 1–2 minutes).
    workers : int
        Passed to :func:`~facadex.pipeline.run.reconstruct` (1: in-process; the CPU
        seconds are then those of the pipeline alone).
    progress : callable, optional
        Called with one line of text per step.

    Returns
    -------
    BenchmarkResult
    """
    say = progress or (lambda _msg: None)
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    notes: list[str] = []
    detectors = []
    for spec in bench.detectors:
        why = _detector_available(spec)
        if why is None:
            detectors.append(spec)
        else:
            notes.append(f"detector {spec!r} skipped: {why}")
    photos = None
    if any(s.photo_fraction > 0 for s in bench.streets):
        if not bench.photo_root:
            raise InputError("this benchmark set dresses façades in CMP photos: set its photo_root "
                             "(facadex benchmark accuracy --photos --data DATA)")

        photos = cmp_photos(bench.photo_root, "val")
    scenes = [(s, s.make_scene(photos)) for s in bench.streets]

    def run_one(street, scene, inputs, width, detector, camera, level):
        opts = ReconstructOptions(detector=detector, camera_model=camera, px_per_m=bench.px_per_m,
                                  max_distance_m=bench.max_distance_m, max_angle_deg=bench.max_angle_deg)
        tag = f"{detector}_{camera}_{'exact' if level.is_exact else 'noisy'}".replace(":", "_").replace("/", "_")
        out = out_dir / "runs" / f"{street.label}_w{width}" / f"{tag}.city.json"
        w0, c0 = time.perf_counter(), time.process_time()
        res = reconstruct(inputs.city_model, inputs.tables[level.name], out, options=opts, workers=workers,
                          resume=False)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        ev = evaluate_files(inputs.truth, res.city_model)
        openings, views, n_err = read_run_results(res.work_dir)
        failed = sum(1 for b in res.summary["buildings"] if b["status"] == "failed")
        lost = len(openings) - ev.overall.n_pred  # found by the pipeline, not in the LOD3 file as read
        say(f"  {street.label} {detector}/{camera}/{tag.rsplit('_', 1)[1]}: F1 {ev.overall.f1:.3f}, "
            f"IoU {_f(ev.overall.mean_iou)}, corner median {_f(ev.overall.corner_error_median_m)} m, {wall:.1f} s")
        return {"eval": ev, "openings": openings, "views": views, "view_errors": n_err, "wall": wall, "cpu": cpu,
                "failed": failed, "lost_in_writer": lost,
                "buildings": len(res.summary["buildings"]), "scene": scene}

    runs: dict[tuple, list[dict]] = {}
    for street, scene in scenes:
        say(f"{street.label}: {street.n_buildings} buildings, {len(scene.cameras)} panoramas")
        inputs = write_benchmark_inputs(scene, out_dir / "inputs" / f"{street.label}_w{bench.width}",
                                        width=bench.width, noise=bench.noise, seed=street.seed,
                                        render_kwargs=bench.render_kwargs, progress=say)
        for detector in detectors:
            for camera in bench.camera_models:
                for level in bench.noise:
                    key = (detector, camera, level.name, 0)
                    runs.setdefault(key, []).append(run_one(street, scene, inputs, bench.width, detector, camera, level))
        if "oracle" not in detectors:
            continue
        for k, mh in enumerate(bench.must_hold_passes, start=1):
            st = replace(street, occluder_density=mh.occluder_density, attachments=mh.attachments)
            sc = st.make_scene(photos) if st != street else scene
            inputs_mh = write_benchmark_inputs(sc, out_dir / "inputs" / f"{st.label}_w{mh.width}", width=mh.width,
                                               noise=(EXACT,), seed=street.seed, render_kwargs=bench.render_kwargs,
                                               progress=say)
            for camera in mh.camera_models:
                runs.setdefault(("oracle", camera, EXACT.name, k), []).append(
                    run_one(st, sc, inputs_mh, mh.width, "oracle", camera, EXACT))

    rows = []
    for (detector, camera, noise_name, pass_no), items in runs.items():
        if pass_no != 0:
            continue
        frds = [float(v["frds"]) for it in items for vs in it["views"].values() for v in vs
                if v.get("frds") is not None]
        n_b = sum(it["buildings"] for it in items)
        rows.append(RunScores(
            detector, camera, noise_name, bench.width, n_b, sum(it["failed"] for it in items),
            sum(1 for it in items for vs in it["views"].values() if vs), pool_scores(it["eval"] for it in items),
            float(np.mean(frds)) if frds else float("nan"), len(frds),
            sum(it["wall"] for it in items) / max(n_b, 1), sum(it["cpu"] for it in items) / max(n_b, 1),
            sum(it["view_errors"] for it in items), sum(it["lost_in_writer"] for it in items)))
    must = []
    exact_name = next(n.name for n in bench.noise if n.is_exact)
    keeps = {}  # (pass, street index) → façades of the exact camera's subset
    for (detector, camera, noise_name, pass_no), items in runs.items():
        if (detector, camera, noise_name) == ("oracle", "spherical", exact_name):
            for i, it in enumerate(items):
                keeps[(pass_no, i)] = facades_within(it["views"], bench.subset_distance_m, bench.subset_angle_deg)
    for (detector, camera, noise_name, pass_no), items in runs.items():
        if detector != "oracle" or noise_name != exact_name:
            continue
        mh = bench.must_hold_passes[pass_no - 1] if pass_no else None
        width = mh.width if mh else bench.width
        label = mh.label if mh else f"{bench.width} px (main runs)"
        evs, floors, regs, n_f = [], [], [], 0
        for i, it in enumerate(items):
            keep = keeps.get((pass_no, i))
            ev, n = subset_scores(it["scene"], it["openings"], it["views"], bench.subset_distance_m,
                                  bench.subset_angle_deg, keep=keep)
            evs.append(ev)
            n_f += n
            if pass_no == 0 and camera == "spherical":
                floors.append(evaluate_openings(*truth_on_grid(it["scene"], keep, bench.px_per_m)))
                regs.append(evaluate_openings(*truth_regularised(it["scene"], keep)))
        must.append((pass_no, SubsetScores(width, camera, n_f, pool_scores(evs), label)))
        if floors:
            must.append((-1, SubsetScores(0, "–", n_f, pool_scores(floors),
                                          f"truth rasterised at {bench.px_per_m:g} px/m (a perfect detector)")))
            must.append((-1, SubsetScores(0, "–", n_f, pool_scores(regs),
                                          "truth through the regulariser alone (no camera, no detector)")))
    order = {"spherical": 0, "paper": 1}
    must = [s for _, s in sorted(must, key=lambda ps: (ps[0], order.get(ps[1].camera_model, 2)))]
    oracle_exact = runs.get(("oracle", "spherical", exact_name, 0), [])
    stats = _view_stats([it["views"] for it in oracle_exact], bench.subset_distance_m, bench.subset_angle_deg,
                        sum(it["buildings"] for it in oracle_exact))
    for r in rows:
        if r.n_buildings_failed or r.n_view_errors:
            notes.append(f"{r.detector}/{r.camera_model}/{r.noise}: {r.n_buildings_failed} building(s) failed, "
                         f"{r.n_view_errors} view(s) raised (see the runs' summary.json)")
        if r.n_lost_in_writer:
            notes.append(f"{r.detector}/{r.camera_model}/{r.noise}: {r.n_lost_in_writer} opening(s) the pipeline "
                         "found are missing from the LOD3 file as read back (dropped by the writer, or merged "
                         "with a touching neighbour by the reader; the table scores the file)")

    config = {**bench.as_dict(), "detectors_run": detectors, "workers": workers, "facadex": __version__}
    result = BenchmarkResult(tuple(rows), tuple(must), config, stats, tuple(notes), time.perf_counter() - t_start)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "accuracy.json", json.dumps(result.as_dict(), indent=1, allow_nan=False))
    atomic_write_text(out_dir / "accuracy.md", result.markdown() + "\n")
    return result
