"""Options shared by several commands."""

from __future__ import annotations

import click

from facadex.cli.checks import detector_spec
from facadex.pipeline.job import ReconstructOptions

_D = ReconstructOptions()


def pipeline_options(f):
    """Detector, camera model and resolution options, with the library's defaults."""
    for opt in reversed([
        click.option("--detector", default=_D.detector, show_default=True, callback=detector_spec,
                     help="default (shipped model), classical, onnx:PATH, or oracle (truth labels; tests)."),
        click.option("--camera-model", type=click.Choice(["spherical", "paper"]), default=_D.camera_model,
                     show_default=True, help="Exact spherical camera, or the paper's estimated pinhole camera (baseline)."),
        click.option("--px-per-m", type=float, default=_D.px_per_m, show_default=True,
                     help="Rectified façade resolution."),
        click.option("--max-distance", "max_distance_m", type=float, default=_D.max_distance_m, show_default=True,
                     help="Panoramas farther from a façade (m) are not considered."),
        click.option("--max-views", type=int, default=_D.max_views, show_default=True,
                     help="Panoramas fused per façade."),
        click.option("--lod", default=None, help="Source LOD (default: 2.2 > 1.3 > 1.2 > best present)."),
        click.option("--camera-height", "camera_height_m", type=float, default=None,
                     help="Camera height above ground (m) when the table gives no elevation."),
        click.option("--refine-pose/--no-refine-pose", default=_D.refine_pose, show_default=True,
                     help="Correct panorama positions and headings against the model's edges."),
    ]):
        f = opt(f)
    return f


def options_from(kw: dict) -> ReconstructOptions:
    return ReconstructOptions(detector=kw["detector"], camera_model=kw["camera_model"], px_per_m=kw["px_per_m"],
                              max_distance_m=kw["max_distance_m"], max_views=kw["max_views"], lod=kw["lod"],
                              camera_height_m=kw["camera_height_m"], refine_pose=kw["refine_pose"])
