"""The built-in demo and the synthetic inputs that benchmarks and tests share.

:func:`write_scene_inputs` turns a ground-truth :class:`~facadex.synthetic.scene.Scene` into
exactly what a user would bring: an LOD2 CityJSON file, panorama JPEGs with a canonical
metadata table, plus the truth (LOD3 CityJSON) and per-pixel truth labels for the oracle
detector. :func:`run_demo` renders a small street, runs the whole pipeline on it and
scores the result against the truth.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facadex.fileio import atomic_write_bytes
from facadex.pipeline.job import ReconstructOptions, labels_path


@dataclass(frozen=True)
class SceneInputs:
    """Files written for one synthetic scene."""

    city_model: Path
    panoramas: Path
    truth: Path
    n_panoramas: int
    render_seconds: float


def save_labels(render, image_path: Path) -> Path:
    """Per-pixel truth beside a panorama image, in the oracle's format (docs/formats.md)."""
    import io

    buf = io.BytesIO()
    np.savez_compressed(buf, instance_ids=render.instance_ids.astype(np.int32), classes=render.classes.astype(np.uint8))
    return atomic_write_bytes(labels_path(image_path), buf.getvalue())


def write_scene_inputs(scene, folder, *, width: int = 2048, seed: int = 0, labels: bool = True,
                       render_kwargs: dict | None = None, table_kwargs: dict | None = None,
                       progress=None) -> SceneInputs:
    """Render every camera of ``scene`` and write model, table, images, labels and truth.

    ``render_kwargs`` go to :func:`facadex.synthetic.render.render_panorama` (car mask, JPEG,
    noise, exposure); ``table_kwargs`` to :func:`facadex.synthetic.render.make_metadata_table`
    (injected pose errors).
    """
    from facadex.citymodel.lod3 import write_lod3
    from facadex.synthetic.render import make_metadata_table, render_panorama
    from facadex.synthetic.scene import write_truth

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    city = write_lod3(scene.model, [], [], folder / "street.city.json")
    truth = write_truth(scene, folder / "truth.city.json")
    t0 = time.perf_counter()
    renders = []
    for i, spot in enumerate(scene.cameras):
        r = render_panorama(scene, spot.position, spot.heading_deg, 0.0, 0.0, width, seed=seed + i,
                            image_id=f"{scene.kind}{scene.seed}_{spot.label or i}", **(render_kwargs or {}))
        renders.append(r)
        if progress is not None:
            progress.note(f"rendered panorama {i + 1}/{len(scene.cameras)}")
    seconds = time.perf_counter() - t0
    table = make_metadata_table(scene, renders, folder / "panoramas.csv", seed=seed, **(table_kwargs or {}))
    if labels:
        for r in renders:
            save_labels(r, folder / f"{r.image_id}.jpg")
    return SceneInputs(Path(city), Path(table), Path(truth), len(renders), seconds)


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
    outputs: object  # RunOutputs
    scores: DemoScores
    seconds: float


def score_demo(scene, work_dir, summary: dict) -> DemoScores:
    """Score a finished run of ``scene`` over all truth and over the façades seen."""
    from facadex.evaluate.benchmark import facades_within, read_run_results
    from facadex.evaluate.metrics import evaluate_openings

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
    from facadex.pipeline.run import reconstruct
    from facadex.synthetic.street import make_street

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    scene = make_street(seed, n_buildings, kind="mixed")
    inputs = write_scene_inputs(scene, out_dir / "inputs", width=width, seed=seed,
                                render_kwargs={"jpeg_quality": 90, "noise": 2.0}, progress=progress)
    outputs = reconstruct(inputs.city_model, inputs.panoramas, out_dir / "street_lod3.city.json",
                          options=ReconstructOptions(detector=detector), workers=workers, resume=False,
                          report_dir=out_dir / "report", progress=progress)
    scores = score_demo(scene, outputs.work_dir, outputs.summary)
    return DemoResult(inputs, outputs, scores, time.perf_counter() - t0)
