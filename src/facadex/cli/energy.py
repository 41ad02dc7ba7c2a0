"""``facadex energy``: a thin command over :func:`facadex.energy.study.run_energy_study`."""

from __future__ import annotations

import sys

import click

from facadex.cli.checks import output_in_existing_folder
from facadex.energy.shell import DEFAULT_GLAZING_FRACTION
from facadex.energy.study import EnergyOptions, run_energy_study
from facadex.errors import InputError
from facadex.pipeline.progress import make_progress


def _period(text: str | None):
    if not text:
        return None
    try:
        a, b = text.split(":")
        m0, d0 = (int(v) for v in a.split("-"))
        m1, d1 = (int(v) for v in b.split("-"))
    except ValueError:
        raise InputError(f"--run-period must look like MM-DD:MM-DD (e.g. 07-01:07-07), got {text!r}") from None
    return (m0, d0, m1, d1)


@click.command()
@click.option("--city-model", "city_model", required=True, type=click.Path(exists=True, dir_okay=False),
              help="LOD3 CityJSON written by `facadex reconstruct` (LOD2 shell + Window/Door surfaces).")
@click.option("--weather", required=True, type=click.Path(exists=True, dir_okay=False), help="EnergyPlus weather file (.epw).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), callback=output_in_existing_folder,
              help="Output folder (created; the folder above it must exist).")
@click.option("--buildings", default=None, help="Comma-separated building ids (default: all).")
@click.option("--program", default="large-office", show_default=True,
              help="Building program: large-office (DOE prototype, as the paper) or midrise-apartment.")
@click.option("--baseline-wwr", type=float, default=None, help="Baseline window-to-wall ratio (default: the program's).")
@click.option("--storey-height", "storey_height_m", type=float, default=None,
              help="Storey height (m); default: the model's attributes, else 3 m.")
@click.option("--glazing-fraction", type=float, default=None,
              help="Glazed share of an opening without facadex_glazing_fraction (default 0.75).")
@click.option("--timesteps", "timesteps_per_hour", type=int, default=2, show_default=True,
              help="Zone timesteps per hour (2: ≤ 3 s per annual run, within 1 % of 4; see docs/energy.md).")
@click.option("--run-period", default=None, help="MM-DD:MM-DD (default: the whole year).")
@click.option("--workers", type=int, default=1, show_default=True, help="Local worker processes.")
@click.option("--scheduler", default=None, help="Dask scheduler address (tcp://HOST:PORT) or 'local-dask'.")
@click.option("--resume/--no-resume", default=True, show_default=True,
              help="Skip buildings a previous run of the same options finished.")
def energy(city_model, weather, out_dir, buildings, program, baseline_wwr, storey_height_m, glazing_fraction,
           timesteps_per_hour, run_period, workers, scheduler, resume):
    """Heating and cooling per building before (LOD2 + baseline WWR) and after (LOD3 openings), with EnergyPlus."""
    opts = EnergyOptions(program=program, baseline_wwr=baseline_wwr, storey_height_m=storey_height_m,
                         glazing_fraction=DEFAULT_GLAZING_FRACTION if glazing_fraction is None else glazing_fraction,
                         timesteps_per_hour=timesteps_per_hour, run_period=_period(run_period))
    ids = [b.strip() for b in buildings.split(",") if b.strip()] if buildings else None
    out = run_energy_study(city_model, weather, out_dir, options=opts, building_ids=ids, workers=workers,
                           scheduler=scheduler, resume=resume, progress=make_progress(0))
    b = out.summary["batch"]["counts"]
    for s in out.summary["buildings"]:
        if s["status"] != "done":
            click.echo(f"{s['building_id']}: {s['status']}: {s['reason']}", err=True)
    click.echo(f"{b.get('done', 0)} buildings done, {b.get('skipped', 0)} skipped, {b.get('failed', 0)} failed")
    click.echo(f"wrote {out.csv}, {out.json.name}, " + ", ".join(p.name for p in out.plots) + f", {out.summary_json.name}")
    if b.get("failed", 0):
        sys.exit(1)
