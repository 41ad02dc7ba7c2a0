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
    for line in demo_lines(res, n_buildings, width, detector):
        click.echo(line)


# what view selection's short reasons mean, for the demo's reader
_WHY = {"behind": " (faces away from every panorama)", "occluded": " (other buildings hide it)",
        "too oblique": " (seen only at a grazing angle)", "too far": " (no panorama near enough)"}


def _scores_line(o: dict) -> list[str]:
    lines = [f"    openings: {o['n_truth']} true, {o['n_pred']} found, {o['tp']} matched at IoU >= 0.5"]
    if o.get("f1") is not None:
        lines.append(f"    precision {o['precision']:.3f}  recall {o['recall']:.3f}  F1 {o['f1']:.3f}")
    if o.get("corner_error_median_m") is not None:
        lines.append(f"    corner error median {o['corner_error_median_m']:.3f} m (p95 {o['corner_error_p95_m']:.3f} m), "
                     f"mean matched IoU {o['mean_iou']:.3f}")
    return lines


def demo_lines(res, n_buildings: int, width: int, detector: str) -> list[str]:
    """What the demo prints: where the results are, the scores, what was not seen, how to look."""
    s, cov = res.scores, res.scores.coverage
    share = cov["truth_openings_seen"] / cov["truth_openings"] if cov["truth_openings"] else 0.0
    out = [(f"facadex demo: a synthetic street of {n_buildings} buildings, {res.inputs.n_panoramas} panoramas "
           f"of {width} px, detector {detector}"),
           f"  inputs: {res.inputs.city_model.parent}",
           f"  LOD3:   {res.outputs.city_model}",
           f"  report: {res.outputs.report}",
           (f"Where a panorama sees the façade ({cov['facades_seen']} of {cov['facades']} façades, "
           f"{cov['truth_openings_seen']} of {cov['truth_openings']} true openings = {share:.0%} coverage):")]
    out += _scores_line(s.seen["overall"])
    wwr = (s.seen.get("wwr") or {}).get("mean_abs_error")
    if wwr is not None:
        out.append(f"    WWR error (mean abs.) {wwr:.3f}")
    out.append("Over all the truth (openings on façades no panorama sees count as missed):")
    out += _scores_line(s.all_truth["overall"])
    if s.unseen:
        n = sum(s.unseen.values())
        out.append(f"What it cannot see: {n} façade{'' if n == 1 else 's'} without openings written")
        out += [f"    {k} x {reason}{_WHY.get(reason, '')}" for reason, k in list(s.unseen.items())[:5]]
    out.append("See it in 3D:")
    out.append(f"    facadex view {res.outputs.city_model} --report {res.outputs.report.parent}")
    out.append(f"done in {res.seconds:.1f} s")
    return out
