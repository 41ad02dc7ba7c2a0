"""``facadex validate FILE``: CityJSON 2.0 schema + geometric checks (see facadex.citymodel.validate)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from facadex.citymodel import validate as validation
from facadex.cli.checks import output_in_existing_folder
from facadex.cli.exits import NEGATIVE_RESULT
from facadex.fileio import atomic_write_text


@click.command("validate")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--json", "json_out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              callback=output_in_existing_folder, help="Write every error as JSON to this file.")
@click.option("--no-schema", is_flag=True, help="Skip the CityJSON 2.0 JSON-schema check.")
@click.option("--no-geometry", is_flag=True, help="Skip the geometric and semantic checks.")
@click.option("--tol", "tol_m", type=float, default=0.01, show_default=True,
              help="Planarity and opening tolerance in metres.")
def validate(file: Path, json_out: Path | None, no_schema: bool, no_geometry: bool, tol_m: float) -> None:
    """Check FILE (CityJSON 2.0 or CityJSONSeq) against the schema and geometry rules.

    Prints one line per error (object, surface, rule, message). Exit status: 0 valid,
    1 invalid, 2 usage error (FILE missing), 3 when FILE cannot be read as CityJSON.
    """
    errors = validation.validate(file, schema=not no_schema, geometry=not no_geometry, tol_m=tol_m)
    if json_out is not None:
        payload = {
            "file": str(file),
            "valid": not errors,
            "counts": validation.summarize(errors),
            "errors": [e.to_dict() for e in errors],
        }
        atomic_write_text(json_out, json.dumps(payload, indent=1) + "\n")
    for e in errors:
        click.echo(str(e))
    if errors:
        counts = ", ".join(f"{k} {v}" for k, v in sorted(validation.summarize(errors).items()))
        click.echo(f"{file}: INVALID, {len(errors)} error(s): {counts}", err=True)
        sys.exit(NEGATIVE_RESULT)
    click.echo(f"{file}: valid", err=True)
