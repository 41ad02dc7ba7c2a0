"""``facadex benchmark``: benchmarks that score the whole pipeline (``accuracy``)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click

from facadex.apps.accuracy import FULL_SET, PHOTO_SET, QUICK_SET, run_accuracy_benchmark
from facadex.apps.real_benchmark import DEFAULT_TRUTH, run_real_benchmark
from facadex.apps.real_perturbation import PERTURBATIONS, perturbations_named, run_perturbation_study
from facadex.cli.checks import detector_spec, output_in_existing_folder
from facadex.datasets.cmp import resolve_data_root


@click.group("benchmark")
def benchmark():
    """Benchmarks of the whole pipeline on seeded synthetic scenes."""


@benchmark.command("accuracy")
@click.option("--quick", is_flag=True, help="One short street, oracle (and shipped) detector: 1–2 minutes.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="facadex-accuracy", show_default=True,
              callback=output_in_existing_folder,
              help="Folder for the rendered inputs, the runs, accuracy.json and accuracy.md.")
@click.option("--width", type=int, default=None, help="Panorama width (px) of the main table (default 2048).")
@click.option("--must-hold-width", type=int, default=None,
              help="Width of the extra Must-hold renderings (full set: 4096, with and without occluders; "
                   "0: none).")
@click.option("--detector", "detectors", multiple=True, callback=detector_spec,
              help="Detectors to run (repeatable; default: oracle and default).")
@click.option("--photos", is_flag=True,
              help="The full set's streets dressed in CMP validation façade photos (needs --data or "
                   "$FACADEX_DATA); spherical camera only.")
@click.option("--data", default=None, help="Data folder holding cmp/ (for --photos).")
@click.option("--workers", type=int, default=1, show_default=True)
def accuracy(quick, out_dir, width, must_hold_width, detectors, photos, data, workers):
    """Corner error, IoU, P/R/F1, WWR error, FRDS and time per building, by detector,
    camera model and pose noise; prints the markdown table (also in OUT/accuracy.md)."""
    if quick and photos:
        raise click.UsageError("--quick and --photos are different sets: choose one")
    if data and not photos:
        raise click.UsageError("--data is the folder of the CMP photos: it goes with --photos")
    if photos and must_hold_width is not None:
        raise click.UsageError("the --photos set has no Must-hold renderings: drop --must-hold-width")
    bench = QUICK_SET if quick else (PHOTO_SET if photos else FULL_SET)
    changes = {}
    if photos:
        changes["photo_root"] = resolve_data_root(data)
    if width is not None:
        changes["width"] = width
    if must_hold_width is not None:
        changes["must_hold_passes"] = tuple(replace(p, width=must_hold_width) for p in bench.must_hold_passes
                                            if must_hold_width > 0)
    if detectors:
        changes["detectors"] = tuple(detectors)
    if changes:
        bench = replace(bench, **changes)
    res = run_accuracy_benchmark(Path(out_dir), bench, workers=workers, progress=lambda m: click.echo(m, err=True))
    click.echo(res.markdown())
    click.echo(f"\n{res.seconds:.0f} s; results in {Path(out_dir) / 'accuracy.json'}", err=True)


@benchmark.command("real")
@click.option("--data", default=None, help="Data folder holding amsterdam/ (default: $FACADEX_DATA or ../shared/data).")
@click.option("--truth", default=None, type=click.Path(dir_okay=False),
              help="Truth set (default: benchmarks/data/real_truth/amsterdam_openings.json of this checkout).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="facadex-real", show_default=True,
              help="Folder for the runs, real.json and real.md.")
@click.option("--detector", default="default", show_default=True, help="As `facadex reconstruct --detector`.")
@click.option("--no-camera-z", is_flag=True,
              help="Give no camera_z_m to any view: every camera height is then assumed and searched by the pose fit.")
@click.option("--perturb", "perturb", multiple=True,
              help="Instead: the perturbation study (repeatable; 'all' or one of: "
                   + ", ".join(repr(p.name) for p in PERTURBATIONS) + "): each view's table pose perturbed, "
                   "the fit's verdict, the pose error left and the openings against the unperturbed run "
                   "(OUT/perturb.md).")
@click.option("--view", "views", multiple=True,
              help="With --perturb: only the views whose panorama id ends with this (repeatable).")
def real(data, truth, out_dir, detector, no_camera_z, perturb, views):
    """F1@0.5, centre F1, mean IoU, corner error and WWR error of the pipeline on real panoramas
    against a hand-checked truth set, per view, per façade and pooled (also in OUT/real.md)."""
    if views and not perturb:
        raise click.UsageError("--view goes with --perturb")
    if perturb:
        if no_camera_z:
            raise click.UsageError("--no-camera-z and --perturb: use --perturb 'z unknown' instead")
        study = run_perturbation_study(Path(resolve_data_root(data)), Path(out_dir), truth=truth or DEFAULT_TRUTH,
                                       detector=detector, perturbations=perturbations_named(perturb),
                                       views=views or None, progress=lambda m: click.echo(m, err=True))
        click.echo(study.markdown())
        return
    res = run_real_benchmark(Path(resolve_data_root(data)), Path(out_dir), truth=truth or DEFAULT_TRUTH,
                             detector=detector, camera_z=not no_camera_z, progress=lambda m: click.echo(m, err=True))
    click.echo(res.markdown())
