"""The LOD3 energy model of each building as files (honeybee ``model.hbjson`` and ``in.idf``).

The same model as the LOD3 run of ``facadex energy`` (one zone per storey, the openings'
glazed parts, party walls adiabatic, neighbours as shades), without running it.
"""

from __future__ import annotations

from pathlib import Path

from facadex.citymodel.lod import building_ids as all_building_ids
from facadex.energy.model import VARIANT_LOD3, build_energy_model, require_honeybee
from facadex.energy.programs import get_program
from facadex.energy.shell import read_shells
from facadex.energy.simulate import SimulationSetup
from facadex.energy.weather import read_weather
from facadex.energy.zoning import (
    neighbours_within,
    party_wall_regions,
    split_storeys,
    storey_levels,
)
from facadex.fileio import atomic_write_text
from facadex.pipeline.store import building_file_name

__all__ = ["write_energy_models"]


def write_energy_models(model, weather_path, out_dir, ids=None, *, program: str = "large-office",
                        glazing_fraction: float = 0.75, shade_radius_m: float = 50.0) -> list[Path]:
    """Write ``OUT/models/<building>/{model.hbjson,in.idf}``; the paths written."""
    require_honeybee()
    from honeybee_energy.writer import model_to_idf

    prog = get_program(program)
    weather = read_weather(weather_path)
    ids = list(ids) if ids else all_building_ids(model)
    shells, _ = read_shells(model, default_glazing_fraction=glazing_fraction)
    paths = []
    for b in ids:
        shell = shells.get(b)
        if shell is None:
            continue
        neighbours = neighbours_within(shells, b, shade_radius_m)
        zones, _ = split_storeys(shell, storey_levels(shell), party_wall_regions(shell, neighbours))
        shades = [s.points for nb in neighbours for s in nb.surfaces if s.kind in ("wall", "roof")]
        em = build_energy_model(shell, zones, prog, weather.climate_zone, variant=VARIANT_LOD3, shades=shades)
        folder = Path(out_dir) / "models" / building_file_name(b)[: -len(".json")]
        folder.mkdir(parents=True, exist_ok=True)
        paths.append(Path(em.model.to_hbjson("model", str(folder))))
        paths.append(atomic_write_text(folder / "in.idf", SimulationSetup().to_idf(weather.epw) + model_to_idf(em.model)))
    return paths
