"""``facadex export``: WWR tables for urban energy tools, and the energy model files."""

from __future__ import annotations

import click

from facadex.citymodel.reader import load_city_model
from facadex.cli.checks import output_in_existing_folder
from facadex.energy.export import write_energy_models
from facadex.energy.wwr import write_wwr_tables
from facadex.errors import InputError


@click.command()
@click.option("--city-model", "city_model", required=True, type=click.Path(exists=True, dir_okay=False),
              help="LOD3 CityJSON written by `facadex reconstruct`.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), callback=output_in_existing_folder,
              help="Output folder (created; the folder above it must exist).")
@click.option("--buildings", default=None, help="Comma-separated building ids (default: all).")
@click.option("--glazing-fraction", type=float, default=0.75, show_default=True,
              help="Glazed share of an opening without facadex_glazing_fraction.")
@click.option("--models/--no-models", default=False, show_default=True,
              help="Also write each building's LOD3 energy model (model.hbjson, in.idf) under OUT/models/.")
@click.option("--program", default="large-office", show_default=True, help="Program of the energy models (with --models).")
@click.option("--weather", type=click.Path(exists=True, dir_okay=False), default=None,
              help="EPW for the climate zone's constructions and the site (with --models).")
def export(city_model, out_dir, buildings, glazing_fraction, models, program, weather):
    """Window-to-wall ratios per façade and orientation (CityEnergyAnalyst, URBANopt, Dragonfly)."""
    ids = [b.strip() for b in buildings.split(",") if b.strip()] if buildings else None
    if models and weather is None:
        raise InputError("--models needs --weather (the EPW gives the climate zone of the constructions)")
    model = load_city_model(city_model)
    paths = write_wwr_tables(model, out_dir, ids, glazing_fraction=glazing_fraction)
    if models:
        paths += write_energy_models(model, weather, out_dir, ids, program=program, glazing_fraction=glazing_fraction)
    click.echo(f"wrote {len(paths)} file(s) to {out_dir}: " + ", ".join(sorted({p.name for p in paths})))
