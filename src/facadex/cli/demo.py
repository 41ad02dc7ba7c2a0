"""``facadex demo``: a synthetic street, reconstructed end to end and scored."""

from __future__ import annotations

from pathlib import Path

import click

from facadex.apps.demo import run_demo
from facadex.cli.checks import detector_spec, output_in_existing_folder
from facadex.pipeline.progress import make_progress


@click.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="facadex-demo", show_default=True,
              callback=output_in_existing_folder,
              help="Folder for the inputs, the LOD3 result and the report.")
@click.option("--seed", type=int, default=7, show_default=True, help="Scene seed.")
@click.option("--buildings", "n_buildings", type=int, default=6, show_default=True, help="Buildings on the street.")
@click.option("--width", type=int, default=2048, show_default=True, help="Rendered panorama width (px).")
@click.option("--detector", default="default", show_default=True, callback=detector_spec,
              help="default, classical, onnx:PATH or oracle.")
@click.option("--workers", type=int, default=1, show_default=True)
def demo(out_dir, seed, n_buildings, width, detector, workers):
    """Render a synthetic street, reconstruct its LOD3 model and print the accuracy."""
    res = run_demo(Path(out_dir), seed=seed, n_buildings=n_buildings, width=width, detector=detector,
                   workers=workers, progress=make_progress(0))
    s = res.scores
    click.echo(f"inputs: {res.inputs.city_model.parent} ({res.inputs.n_panoramas} panoramas)")
    click.echo(f"LOD3:   {res.outputs.city_model}")
    click.echo(f"report: {res.outputs.report}")
    click.echo("accuracy against the truth:")
    o = s["overall"]
    click.echo(f"  openings: {o['n_truth']} true, {o['n_pred']} found, {o['tp']} matched at IoU >= {s['iou_threshold']}")
    for key in ("precision", "recall", "f1", "mean_iou", "corner_error_median_m", "corner_error_p95_m"):
        if o.get(key) is not None:
            click.echo(f"  {key:24s} {o[key]:.3f}")
    if s.get("wwr") and s["wwr"].get("mean_abs_error") is not None:
        click.echo(f"  {'wwr_abs_error_mean':24s} {s['wwr']['mean_abs_error']:.3f}")
    click.echo(f"done in {res.seconds:.1f} s")
