"""The built-in demo and the synthetic inputs that benchmarks and tests share.

:func:`write_scene_inputs` turns a ground-truth :class:`~facadex.synthetic.scene.Scene` into
exactly what a user would bring: an LOD2 CityJSON file, panorama JPEGs with canonical
metadata tables, plus the truth (LOD3 CityJSON) and per-pixel truth labels for the oracle
detector. :func:`run_demo` renders a small street, runs the whole pipeline on it and
scores the result against the truth.
"""

from __future__ import annotations

import io
import re
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from facadex.citymodel.lod3 import write_lod3
from facadex.errors import InputError
from facadex.evaluate.metrics import evaluate_openings
from facadex.fileio import atomic_write_bytes
from facadex.pipeline.job import ReconstructOptions, labels_path
from facadex.pipeline.results import facades_within, read_run_results
from facadex.pipeline.run import RunOutputs, reconstruct
from facadex.synthetic.render import make_metadata_table, render_scene, save_panorama
from facadex.synthetic.scene import write_truth
from facadex.synthetic.street import make_street


@dataclass(frozen=True)
class SceneInputs:
    """Files written for one synthetic scene.

    ``tables`` holds the panorama tables by name; they share the images and differ only by
    the pose errors injected into them.
    """

    city_model: Path
    truth: Path
    tables: Mapping[str, Path]
    n_panoramas: int
    render_seconds: float

    @property
    def panoramas(self) -> Path:
        """The panorama table of inputs written with a single one (the default)."""
        if len(self.tables) != 1:
            raise InputError(f"these inputs have {len(self.tables)} panorama tables "
                             f"({', '.join(self.tables)}): pick one from .tables")
        return next(iter(self.tables.values()))


def save_labels(render, image_path: Path) -> Path:
    """Per-pixel truth beside a panorama image, in the oracle's format (docs/formats.md)."""
    buf = io.BytesIO()
    np.savez_compressed(buf, instance_ids=render.instance_ids.astype(np.int32), classes=render.classes.astype(np.uint8))
    return atomic_write_bytes(labels_path(image_path), buf.getvalue())


def write_scene_inputs(scene, folder, *, width: int = 2048, seed: int = 0, labels: bool = True,
                       render_kwargs: Mapping | None = None, tables: Mapping[str, Mapping] | None = None,
                       progress: Callable[[str], None] | None = None) -> SceneInputs:
    """Render every camera of ``scene`` once and write model, tables, images, labels and truth.

    Parameters
    ----------
    scene : Scene
    folder : path
        Created if needed; everything goes into it.
    width : int
        Panorama width (px).
    seed : int
        Panorama ``i`` is rendered with ``seed + i``; the tables' pose errors are drawn from
        ``default_rng(seed)``.
    labels : bool
        Write the oracle's per-pixel truth beside each image.
    render_kwargs : mapping, optional
        For :func:`facadex.synthetic.render.render_panorama` (car mask, JPEG, noise, exposure).
    tables : mapping of str to mapping, optional
        One panorama table ``<name>.csv`` per entry, written with these keyword arguments of
        :func:`facadex.synthetic.render.make_metadata_table` (injected pose errors); by default
        one exact table, ``panoramas.csv``. The images and labels are shared by all of them.
    progress : callable, optional
        Called with one line of text per rendered panorama.

    Each render is written and dropped at once, so memory stays at one panorama.
    """
    tables = {"panoramas": {}} if tables is None else tables
    if not tables:
        raise InputError("write_scene_inputs needs at least one panorama table")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    city = write_lod3(scene.model, [], [], folder / "street.city.json")
    truth = write_truth(scene, folder / "truth.city.json")
    poses = []
    t0 = time.perf_counter()
    for i, r in enumerate(render_scene(scene, width, seed=seed, **dict(render_kwargs or {}))):
        image = save_panorama(r, folder / f"{r.image_id}.jpg")
        if labels:
            save_labels(r, image)
        # the tables need the pose only: keep it, drop the pixels
        tiny = np.zeros((1, 2), np.int32)
        poses.append(replace(r, rgb=np.zeros((1, 2, 3), np.uint8), instance_ids=tiny, classes=tiny.astype(np.uint8),
                             depth=tiny.astype(np.float32)))
        if progress is not None:
            progress(f"rendered panorama {i + 1}/{len(scene.cameras)} ({width} px)")
    seconds = time.perf_counter() - t0
    paths = {name: Path(make_metadata_table(scene, poses, folder / f"{name}.csv", seed=seed, write_images=False,
                                            **kwargs))
             for name, kwargs in tables.items()}
    return SceneInputs(Path(city), Path(truth), paths, len(poses), seconds)


@dataclass(frozen=True)
class DemoScores:
    """The demo's accuracy: over all truth, and over the façades a panorama saw.

    ``all_truth`` and ``seen`` are :class:`~facadex.evaluate.metrics.EvaluationResult` dicts
    (the pipeline's openings against the scene's truth, in the same façade frames);
    ``coverage`` counts façades and truth openings, all and seen; ``unseen`` counts the
    façades left out per reason.
    """

    all_truth: dict
    seen: dict
    coverage: dict
    unseen: dict


@dataclass(frozen=True)
class DemoResult:
    inputs: SceneInputs
    outputs: RunOutputs
    scores: DemoScores
    seconds: float


def score_demo(scene, work_dir, summary: dict) -> DemoScores:
    """Score a finished run of ``scene`` over all truth and over the façades seen."""
    openings, views, _ = read_run_results(work_dir)
    seen = facades_within(views, float("inf"), float("inf"))
    areas = scene.facade_areas()
    all_ev = evaluate_openings(scene.openings, openings, areas)
    seen_ev = evaluate_openings([o for o in scene.openings if o.facade_id in seen],
                                [o for o in openings if o.facade_id in seen],
                                {k: a for k, a in areas.items() if k in seen})
    # reasons grouped without their figures ("too oblique (81°)" → "too oblique")
    unseen = Counter(re.sub(r"\s*\(.*?\)", "", str(f.get("reason") or f.get("status"))).strip()
                     for b in summary.get("buildings", []) for f in b.get("facades", []) if f.get("status") != "done")
    coverage = {"facades": len(scene.facades), "facades_seen": len(seen), "truth_openings": len(scene.openings),
                "truth_openings_seen": sum(o.facade_id in seen for o in scene.openings)}
    return DemoScores(all_ev.as_dict(), seen_ev.as_dict(), coverage, dict(unseen.most_common()))


def run_demo(out_dir, *, seed: int = 7, n_buildings: int = 6, width: int = 2048, detector: str = "default",
             workers: int = 1, progress=None) -> DemoResult:
    """Render a small street, reconstruct it (LOD3, tables, report with its 3D view), score it."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    scene = make_street(seed, n_buildings, kind="mixed")
    inputs = write_scene_inputs(scene, out_dir / "inputs", width=width, seed=seed,
                                render_kwargs={"jpeg_quality": 90, "noise": 2.0},
                                progress=None if progress is None else progress.note)
    outputs = reconstruct(inputs.city_model, inputs.panoramas, out_dir / "street_lod3.city.json",
                          options=ReconstructOptions(detector=detector), workers=workers, resume=False,
                          report_dir=out_dir / "report", progress=progress)
    scores = score_demo(scene, outputs.work_dir, outputs.summary)
    return DemoResult(inputs, outputs, scores, time.perf_counter() - t0)
