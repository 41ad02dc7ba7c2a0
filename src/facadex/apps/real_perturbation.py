"""``facadex benchmark real --perturb``: what a wrong table pose does to the real views.

The held-out panoramas come with poses that are off in ways the shared ones are not (a
camera on a bridge, a height off by half a metre or not given at all, a tilt, a heading
bias). This study puts each shared view of the truth set through ``facadex reconstruct``
twice over: once as the truth set gives it (the **reference** run: the pose it ends
with, fitted or as given, and its openings) and once per :class:`Perturbation` of its
table row — the camera elevation (``camera_z_m``) moved or emptied, the heading, pitch or
roll turned, the position moved east or north — and reports, per view and perturbation:

* the pose fit's verdict and why (the run's own note, :meth:`PoseRefinement.note`);
* the **pose error** the perturbation put in (the perturbed table pose, as placed, minus
  the reference pose) and the one left after the fit (the pose the run ends with minus the
  reference pose): x, y, z (m), heading, pitch, roll (°);
* the openings' **F1@0.5 and centre F1 against the reference run's openings** (1.00: the
  perturbation changed nothing) and against the hand-checked truth.

A perturbation counts as **recovered** when the openings come back within noise of the
reference run: F1@0.5 against it at least :data:`RECOVERED_F1` and centre F1 at least
:data:`RECOVERED_CENTRE_F1`. Nothing here is keyed to a panorama: the same perturbations
are applied to every view, relative to its own reference pose.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from facadex.apps.real_benchmark import (
    DEFAULT_TRUTH,
    TruthFacade,
    TruthSet,
    city_model_file,
    drop_ignored,
    load_truth,
    panorama_table,
    run_view,
    score_view,
)
from facadex.citymodel.facades import extract_facades
from facadex.citymodel.reader import load_city_model
from facadex.errors import InputError
from facadex.evaluate.metrics import json_clean
from facadex.panorama.metadata import ALIASES, read_panorama_table
from facadex.panorama.placement import GROUND_RADIUS_M, place_panoramas
from facadex.pipeline.job import ReconstructOptions, read_job_of

#: F1@0.5 against the reference run's openings from which a perturbation counts as recovered.
RECOVERED_F1 = 0.8
#: Centre F1 against the reference run's openings from which a perturbation counts as recovered.
RECOVERED_CENTRE_F1 = 0.9
#: Metres per degree of latitude (WGS84, mid-latitudes: good to 0.5 % for a 1 m move,
#: and the move actually applied is measured from the placement anyway).
M_PER_DEG_LAT = 111_250.0


@dataclass(frozen=True)
class Perturbation:
    """A change to one table row, relative to the view's reference pose.

    ``dz_m`` sets ``camera_z_m`` to the reference camera elevation + ``dz_m`` (a table that
    gives the height, wrongly); ``drop_z`` empties it (and the ellipsoidal height and the
    camera's height above the ground: the height is then unknown and searched). ``dx_m`` / ``dy_m`` move the position east /
    north; the angles are added to the row's heading, pitch and roll.
    """

    name: str
    dx_m: float = 0.0
    dy_m: float = 0.0
    dz_m: float | None = None
    dheading_deg: float = 0.0
    dpitch_deg: float = 0.0
    droll_deg: float = 0.0
    drop_z: bool = False


#: The study's perturbations (the pose errors the held-out panoramas may carry).
PERTURBATIONS = (
    Perturbation("z +0.6 m", dz_m=0.6),
    Perturbation("z -0.6 m", dz_m=-0.6),
    Perturbation("z +3 m", dz_m=3.0),
    Perturbation("z unknown", drop_z=True),
    Perturbation("heading +1°", dheading_deg=1.0),
    Perturbation("heading -1°", dheading_deg=-1.0),
    Perturbation("pitch +1°", dpitch_deg=1.0),
    Perturbation("roll -1°", droll_deg=-1.0),
    Perturbation("x +1 m", dx_m=1.0),
    Perturbation("y -1 m", dy_m=-1.0),
)


def perturbations_named(names: Sequence[str]) -> tuple[Perturbation, ...]:
    """The :data:`PERTURBATIONS` with these names, each once, in the order given (all of
    them for ``["all"]``).

    Raises
    ------
    InputError
        For an unknown name, or ``"all"`` given beside other names.
    """
    names = list(names)
    if "all" in names:
        if len(set(names)) > 1:
            raise InputError(f"perturbation 'all' stands alone; got {names}: give 'all' or a list of names")
        return PERTURBATIONS
    known = {p.name.replace(" ", ""): p for p in PERTURBATIONS}
    out: list[Perturbation] = []
    for n in names:
        key = n.replace(" ", "")
        if key not in known:
            raise InputError(f"unknown perturbation {n!r}: choose from {', '.join(p.name for p in PERTURBATIONS)} "
                             "or 'all'")
        if known[key] not in out:
            out.append(known[key])
    return tuple(out)


@dataclass(frozen=True)
class PoseOf:
    """A panorama's pose in the model's local frame."""

    x: float
    y: float
    z: float
    heading_deg: float
    pitch_deg: float
    roll_deg: float

    @classmethod
    def of(cls, placed) -> PoseOf:
        return cls(*(float(v) for v in placed.position), float(placed.heading_grid_deg),
                   float(placed.record.pitch_deg), float(placed.record.roll_deg))

    def minus(self, other: PoseOf) -> dict:
        """``self − other``: ``{dx_m, dy_m, dz_m, dheading_deg, dpitch_deg, droll_deg}``."""
        dh = (self.heading_deg - other.heading_deg + 180.0) % 360.0 - 180.0
        return {"dx_m": self.x - other.x, "dy_m": self.y - other.y, "dz_m": self.z - other.z, "dheading_deg": dh,
                "dpitch_deg": self.pitch_deg - other.pitch_deg, "droll_deg": self.roll_deg - other.roll_deg}


@dataclass(frozen=True)
class PerturbedRun:
    """One view under one perturbation."""

    view: str
    perturbation: str
    verdict: str
    reason: str
    error_in: dict
    error_left: dict
    f1_vs_reference: float
    centre_f1_vs_reference: float
    f1_vs_truth: float
    centre_f1_vs_truth: float
    note: str

    @property
    def recovered(self) -> bool:
        eps = 1e-9  # 8 of 10 matched is F1 0.8 to the last bit
        return bool(self.f1_vs_reference >= RECOVERED_F1 - eps and self.centre_f1_vs_reference >= RECOVERED_CENTRE_F1 - eps)


@dataclass(frozen=True)
class PerturbationStudy:
    reference: tuple[dict, ...]
    runs: tuple[PerturbedRun, ...]

    def as_dict(self) -> dict:
        return json_clean({"reference": list(self.reference),
                           "runs": [{**asdict(r), "recovered": r.recovered} for r in self.runs]})

    def markdown(self) -> str:
        def f(x, d=2):
            return "–" if x is None or not math.isfinite(x) else f"{x:.{d}f}"

        def err(e):
            if not all(math.isfinite(v) for v in e.values()):
                return "–"
            return (f"{e['dx_m']:+.2f}, {e['dy_m']:+.2f}, {e['dz_m']:+.2f} m; {e['dheading_deg']:+.2f}°, "
                    f"{e['dpitch_deg']:+.2f}°, {e['droll_deg']:+.2f}°")

        lines = ["| view | reference: fit | F1@0.5 / centre F1 vs truth |", "|---|---|---|"]
        for r in self.reference:
            lines.append(f"| {r['view']} | {r['verdict']} | {f(r['f1_vs_truth'])} / {f(r['centre_f1_vs_truth'])} |")
        lines += ["", "| view | perturbation | fit | error put in (x, y, z; heading, pitch, roll) | error left | "
                      "vs reference F1@0.5 / centre F1 | vs truth F1@0.5 / centre F1 | recovered |",
                  "|---|---|---|---|---|---|---|---|"]
        for r in self.runs:
            verdict = r.verdict if not r.reason else f"{r.verdict} ({r.reason})"
            lines.append(f"| {r.view} | {r.perturbation} | {verdict} | {err(r.error_in)} | {err(r.error_left)} | "
                         f"{f(r.f1_vs_reference)} / {f(r.centre_f1_vs_reference)} | {f(r.f1_vs_truth)} / "
                         f"{f(r.centre_f1_vs_truth)} | {'yes' if r.recovered else 'no'} |")
        n = len(self.runs)
        lines.append(f"\nrecovered: {sum(r.recovered for r in self.runs)} of {n}")
        return "\n".join(lines)


_VERDICT = re.compile(r"pose of \S+ (accepted(?: \(given pose confirmed\))?|refused \((.*?)\)): fit")


def pose_verdict(notes: Sequence[str], image_id: str) -> tuple[str, str, str]:
    """(``accepted``, ``confirmed``, ``refused`` or ``not fitted``; the refusal's reason; the
    whole note) of a panorama's pose fit, read from a run's notes."""
    for n in notes:
        if n.startswith(f"pose of {image_id} "):
            m = _VERDICT.match(n)
            if m is None:
                return "not fitted", n.split(": ", 1)[-1], n
            v = m.group(1)
            if v.startswith("refused"):
                # the reason may hold parentheses of its own: take what precedes "): fit"
                return "refused", n.split(" refused (", 1)[1].split("): fit", 1)[0], n
            return ("confirmed" if "confirmed" in v else "accepted"), "", n
    return "not fitted", "", ""


#: The table columns (any spelling :data:`facadex.panorama.metadata.ALIASES` reads) that give
#: a camera's height: all emptied by ``drop_z``.
_HEIGHT_COLUMNS = frozenset(name for canon in ("camera_z_m", "altitude_ellipsoidal_m", "camera_height_m")
                            for name in (canon, *ALIASES[canon]))


def perturbed_row(row: dict, p: Perturbation, reference_z_m: float) -> dict:
    """A table row (csv ``dict``) with perturbation ``p``; ``reference_z_m`` is the reference
    camera elevation in the model's vertical datum."""
    out = dict(row)
    lat = float(row["lat"])
    out["lat"] = f"{lat + p.dy_m / M_PER_DEG_LAT:.9f}"
    out["lon"] = f"{float(row['lon']) + p.dx_m / (M_PER_DEG_LAT * math.cos(math.radians(lat))):.9f}"
    for col, d in (("heading_deg", p.dheading_deg), ("pitch_deg", p.dpitch_deg), ("roll_deg", p.droll_deg)):
        out[col] = f"{float(row.get(col) or 0.0) + d:.6f}"
    if p.drop_z:
        out["camera_z_m"] = ""
        for col in out:  # every spelling the table reader takes for a height
            if col.strip().lower() in _HEIGHT_COLUMNS:
                out[col] = ""
    elif p.dz_m is not None:
        out["camera_z_m"] = f"{reference_z_m + p.dz_m:.3f}"
    return out


def _write_rows(path: Path, rows: list[dict]) -> Path:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return path


#: The pose differences of a panorama that has no pose (not placed).
NO_POSE = {"dx_m": math.nan, "dy_m": math.nan, "dz_m": math.nan, "dheading_deg": math.nan, "dpitch_deg": math.nan,
           "droll_deg": math.nan}


def not_placed_run(view: str, perturbation: str, reason: str) -> PerturbedRun:
    """The record of a perturbation that leaves the panorama unplaceable: no run, no pose,
    no openings (never recovered)."""
    nan = math.nan
    return PerturbedRun(view, perturbation, "not placed", reason, dict(NO_POSE), dict(NO_POSE), nan, nan, nan, nan,
                        f"{perturbation}: {reason}")


def pose_left(job, image_id: str, reference: PoseOf) -> dict:
    """The run's pose of ``image_id`` minus the reference pose (:data:`NO_POSE` when the run
    did not place the panorama)."""
    placed = job.panoramas.get(image_id)
    return dict(NO_POSE) if placed is None else PoseOf.of(placed).minus(reference)


def _run_notes(out) -> list[str]:
    """The notes of a run (its summary's ``inputs.notes``: the pose fits' verdicts among them)."""
    return list(out.summary.get("inputs", {}).get("notes", []))


def _table_pose(model_path: Path, table: Path, images_dir: Path, options: ReconstructOptions, facades) -> PoseOf:
    """The pose a table row is placed at (as ``prepare_job`` places it, before any fit)."""
    model = load_city_model(model_path)
    records = list(read_panorama_table(table, images_dir=images_dir).records)
    placed = place_panoramas(records, crs=model.crs, origin=model.origin, facades=facades,
                             default_camera_height_m=options.camera_height_m, skip_unplaceable=True,
                             ground_radius_m=max(GROUND_RADIUS_M, options.max_distance_m))
    if not placed:
        raise InputError(f"{table}: its panorama could not be placed")
    return PoseOf.of(placed[0])


def run_perturbation_study(data_root: str | Path, out_dir: str | Path, *, truth: str | Path = DEFAULT_TRUTH,
                           detector: str = "default", perturbations: Sequence[Perturbation] = PERTURBATIONS,
                           options: ReconstructOptions | None = None, views: Sequence[str] | None = None,
                           progress: Callable[[str], None] | None = None) -> PerturbationStudy:
    """Run every view of the truth set unperturbed and under each perturbation (module docstring).

    Parameters
    ----------
    data_root, out_dir, truth, detector, options
        As :func:`facadex.apps.real_benchmark.run_real_benchmark` (the views' own
        ``camera_z_from_ellipsoidal`` is honoured for the reference runs).
    perturbations : sequence of Perturbation
        What to apply to each view's table row.
    views : sequence of str, optional
        Only the views whose panorama id ends with one of these (all by default).

    Returns
    -------
    PerturbationStudy
        Also written to ``out_dir/perturb.json`` and ``out_dir/perturb.md``.
    """
    ts: TruthSet = load_truth(truth)
    data_root, out_dir = Path(data_root), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    base = options or ReconstructOptions()
    images = data_root / "amsterdam"
    models, polygons, facades_of = {}, {}, {}
    reference, runs = [], []
    chosen = [v for v in ts.views if views is None or any(v.panorama_id.endswith(s) for s in views)]
    if not chosen:
        raise InputError(f"no view of {ts.path} matches {list(views or [])}")
    for k, view in enumerate(chosen):
        tf: TruthFacade = ts.facades[view.facade]
        if view.city_model not in models:
            models[view.city_model] = city_model_file(ts.city_models[view.city_model], data_root, out_dir,
                                                      view.city_model)
            facades_of[view.city_model] = extract_facades(load_city_model(models[view.city_model]))
            polygons.update({f.facade_id: f.polygon_uv for f in facades_of[view.city_model]})
        model_path = models[view.city_model]
        opts = ReconstructOptions(**{**base.as_dict(), "detector": detector, "max_distance_m": view.max_distance_m,
                                     "max_views": 1})
        short = f"view{k}_{view.panorama_id.rsplit('_', 1)[-1]}"  # two views may share a panorama
        ref_dir = out_dir / f"{short}_reference"
        ref_dir.mkdir(exist_ok=True)
        table = panorama_table(images / "panoramas.csv", ref_dir / "panoramas.csv", view.panorama_id,
                               camera_z_from_ellipsoidal=view.camera_z_from_ellipsoidal,
                               geoid_height_m=ts.geoid_height_m)
        if progress:
            progress(f"{view.label}: reference run")
        out, ref_pred, status = run_view(model_path, table, ref_dir, images, opts, tf)
        job = read_job_of(out.work_dir, tf.building_id)
        ref_pose = PoseOf.of(job.panoramas[view.panorama_id])
        verdict, reason, _ = pose_verdict(_run_notes(out), view.panorama_id)
        s = score_view(view.label, tf, ref_pred, polygons[tf.facade_id], status)
        reference.append({"view": view.label, "verdict": verdict if not reason else f"{verdict} ({reason})",
                          "pose": asdict(ref_pose), "f1_vs_truth": s.f1, "centre_f1_vs_truth": s.centre_f1})
        # the reference's openings as the truth, less those the scoring leaves out anyway
        as_truth = replace(tf, openings=tuple(drop_ignored(ref_pred, tf.ignore_uv)))
        with open(table, newline="") as fh:
            row = next(csv.DictReader(fh))
        z_datum = ref_pose.z + float(load_city_model(model_path).origin[2])
        for p in perturbations:
            name = re.sub(r"[^A-Za-z0-9+-]+", "_", p.name)
            run_dir = out_dir / f"{short}_{name}"
            run_dir.mkdir(exist_ok=True)
            ptable = _write_rows(run_dir / "panoramas.csv", [perturbed_row(row, p, z_datum)])
            try:
                put_in = _table_pose(model_path, ptable, images, opts, facades_of[view.city_model]).minus(ref_pose)
            except InputError as exc:  # the perturbed row cannot be placed: a verdict, not the study's end
                runs.append(not_placed_run(view.label, p.name, str(exc)))
                continue
            if progress:
                progress(f"{view.label}: {p.name}")
            out, pred, status = run_view(model_path, ptable, run_dir, images, opts, tf)
            job = read_job_of(out.work_dir, tf.building_id)
            left = pose_left(job, view.panorama_id, ref_pose)
            verdict, reason, note = pose_verdict(_run_notes(out), view.panorama_id)
            if view.panorama_id not in job.panoramas:
                verdict, reason = "not placed", reason or "the run did not place the panorama"
            vs_ref = score_view(view.label, as_truth, pred, polygons[tf.facade_id], status)
            vs_truth = score_view(view.label, tf, pred, polygons[tf.facade_id], status)
            runs.append(PerturbedRun(view.label, p.name, verdict, reason, put_in, left, vs_ref.f1, vs_ref.centre_f1,
                                     vs_truth.f1, vs_truth.centre_f1, note))
    study = PerturbationStudy(tuple(reference), tuple(runs))
    (out_dir / "perturb.json").write_text(json.dumps(study.as_dict(), indent=1))
    (out_dir / "perturb.md").write_text(study.markdown() + "\n")
    return study

