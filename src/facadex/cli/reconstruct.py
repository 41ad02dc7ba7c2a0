"""``facadex reconstruct``: a thin command over :func:`facadex.pipeline.run.reconstruct`."""

from __future__ import annotations

import sys

import click

from facadex.cli.checks import existing_input_file, output_in_existing_folder
from facadex.cli.exits import NEGATIVE_RESULT
from facadex.cli.options import options_from, pipeline_options
from facadex.pipeline.progress import make_progress
from facadex.pipeline.run import reconstruct as run


@click.command()
@click.option("--city-model", "city_model", required=True, callback=existing_input_file,
              help="CityJSON (.city.json) or CityJSONSeq (.city.jsonl) LOD1/LOD2 model: a path or an fsspec URL.")
@click.option("--panoramas", required=True, callback=existing_input_file,
              help="Panorama metadata table (CSV/JSON/GeoJSON; see docs/formats.md): a path or an fsspec URL.")
@click.option("--images", "images_dir", type=click.Path(exists=True, file_okay=False), default=None,
              help="Folder that relative image paths resolve against (default: the table's folder).")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False), callback=output_in_existing_folder,
              help="Output LOD3 file: .city.json (CityJSON 2.0) or .city.jsonl (CityJSONSeq), in an existing folder.")
@click.option("--report", "report_dir", type=click.Path(file_okay=False), default=None,
              callback=output_in_existing_folder, help="Write a static HTML report to this folder.")
@pipeline_options
@click.option("--workers", type=int, default=None,
              help="Local worker processes (default: the cores this process may use).")
@click.option("--scheduler", default=None, help="Dask scheduler address (tcp://HOST:PORT) or 'local-dask'.")
@click.option("--buildings", default=None, help="Comma-separated building ids (default: all).")
@click.option("--resume/--no-resume", default=True, show_default=True,
              help="Skip buildings a previous run of the same options finished.")
def reconstruct(city_model, panoramas, images_dir, out_path, report_dir, workers, scheduler, buildings, resume, **kw):
    """Find the windows and doors of every façade and write an LOD3 model.

    Exit status: 0 done, 1 some buildings failed (every output is still written), 2 usage
    error, 3 bad input data, 4 an output cannot be written (docs/cli.md).
    """
    progress = make_progress(0)
    ids = [b.strip() for b in buildings.split(",") if b.strip()] if buildings else None
    out = run(city_model, panoramas, out_path, images_dir=images_dir, options=options_from(kw), building_ids=ids,
              workers=workers, scheduler=scheduler, resume=resume, report_dir=report_dir, progress=progress)
    c = out.summary["counts"]
    b = out.summary["batch"]["counts"]
    click.echo(f"{b.get('done', 0)} buildings done, {b.get('skipped', 0)} skipped, {b.get('failed', 0)} failed; "
               f"{c['windows']} windows, {c['doors']} doors")
    click.echo(f"wrote {out.city_model}, {out.openings_csv.name}, {out.openings_geojson.name}, {out.summary_json.name}"
               + (f"; report {out.report}" if out.report else ""))
    if b.get("failed", 0):
        sys.exit(NEGATIVE_RESULT)
