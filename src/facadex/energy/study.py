"""The before/after energy study of a tile, on the batch engine.

For each building two EnergyPlus runs share one shell, one storey split, one program and
one weather file and differ only in their windows: the **baseline** (LOD2 geometry with a
window of the baseline WWR on every exterior wall piece) and **LOD3** (the reconstructed
openings, glazed part only). :class:`BuildingEnergyWorker` does one building and returns a
:class:`~facadex.pipeline.batch.TaskOutcome` (done, skipped with the reason, failed with the
EnergyPlus error on one line); :func:`run_energy_study` checks every input before anything
is written, runs the batch (resumable, a status per building) and writes the tables and
plots. Outputs under ``OUT``::

    energy.csv, energy.json   per building and for the tile: annual and monthly kWh, kWh/m², % change
    monthly.png               the tile's monthly heating and cooling, before and after (paper Fig. 15)
    wwr_change.png            per building: LOD3 WWR against the change in heating and cooling
    summary.json              options, inputs and a status per building
    models/<building>/{baseline,lod3}/in.idf, model.hbjson   the energy models
    work/                     the batch's result store (resume)
"""

from __future__ import annotations

import csv
import functools
import io
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from facadex import __version__
from facadex.citymodel.lod import building_ids as all_building_ids
from facadex.citymodel.reader import load_city_model
from facadex.energy.model import (
    VARIANT_BASELINE,
    VARIANT_LOD3,
    build_energy_model,
    require_honeybee,
)
from facadex.energy.plots import plot_monthly, plot_wwr_change
from facadex.energy.programs import get_program
from facadex.energy.shell import DEFAULT_GLAZING_FRACTION, BuildingShell, read_shells
from facadex.energy.simulate import (
    SimulationError,
    SimulationResult,
    SimulationSetup,
    read_results,
    run_energyplus,
)
from facadex.energy.weather import read_weather
from facadex.energy.zoning import (
    neighbours_within,
    party_wall_regions,
    split_storeys,
    storey_levels,
)
from facadex.errors import InputError, OutputError
from facadex.fileio import atomic_write_text
from facadex.pipeline.batch import TaskOutcome, run_batch
from facadex.pipeline.store import ResultStore, building_file_name, input_fingerprint

__all__ = ["BuildingEnergyWorker", "EnergyOptions", "StudyOutputs", "percent_change", "run_energy_study", "tile_totals"]

VARIANTS = (VARIANT_BASELINE, VARIANT_LOD3)


@dataclass(frozen=True)
class EnergyOptions:
    """What shapes the results (all recorded in the batch manifest).

    Attributes
    ----------
    program : str
        A name of :data:`facadex.energy.programs.PROGRAMS`.
    baseline_wwr : float or None
        Baseline window-to-wall ratio; None: the program's.
    storey_height_m : float or None
        None: from the model's attributes, else 3 m (see :func:`~facadex.energy.zoning.storey_levels`).
    glazing_fraction : float
        Glazed share of an opening without ``facadex_glazing_fraction``.
    timesteps_per_hour : int
    run_period : (m0, d0, m1, d1) or None
        None: the whole year.
    shade_radius_m : float
        Neighbouring buildings closer than this (plan distance of bounding boxes) cast shadows.
    """

    program: str = "large-office"
    baseline_wwr: float | None = None
    storey_height_m: float | None = None
    glazing_fraction: float = DEFAULT_GLAZING_FRACTION
    timesteps_per_hour: int = 2
    run_period: tuple[int, int, int, int] | None = None
    shade_radius_m: float = 50.0

    def as_dict(self) -> dict:
        return asdict(self)

    def setup(self) -> SimulationSetup:
        return SimulationSetup(self.timesteps_per_hour, None if self.run_period is None else tuple(self.run_period))


def percent_change(before: float, after: float) -> float | None:
    """``100 · (after − before) / before``; None when ``before`` is 0.

    >>> percent_change(200.0, 250.0), percent_change(0.0, 1.0)
    (25.0, None)
    """
    return None if before == 0 else 100.0 * (after - before) / before


@functools.lru_cache(maxsize=2)
def _tile(model_path: str, glazing_fraction: float) -> tuple[dict, dict]:
    """Shells of every building of the model and the reasons of those without, once per process.

    Every building needs its neighbours' shells (party walls, shades), so all are read once.
    """
    return read_shells(load_city_model(model_path), default_glazing_fraction=glazing_fraction)


def _wwr(shell: BuildingShell, party: dict) -> tuple[float, float]:
    """(LOD3 opening WWR, glazed WWR) over the exterior (non-party) walls."""
    walls = sum(s.area_m2 - (party[i].area if i in party else 0.0)
                for i, s in enumerate(shell.surfaces) if s.kind == "wall")
    openings = sum(o.area_m2 for o in shell.openings if o.kind == "window")
    glazed = sum(o.area_m2 * o.glazing_fraction for o in shell.openings if o.kind == "window")
    return (openings / walls, glazed / walls) if walls > 0 else (0.0, 0.0)


@dataclass(frozen=True)
class BuildingEnergyWorker:
    """``worker(building_id) -> TaskOutcome``: both runs of one building (picklable)."""

    model_path: str
    weather_path: str
    out_dir: str
    options: EnergyOptions

    def __call__(self, building_id: str) -> TaskOutcome:
        from honeybee_energy.writer import model_to_idf

        opts = self.options
        shells, reasons = _tile(self.model_path, opts.glazing_fraction)
        if building_id in reasons:
            return TaskOutcome.skipped(building_id, reasons[building_id])
        shell = shells[building_id]
        neighbours = neighbours_within(shells, building_id, opts.shade_radius_m)
        party = party_wall_regions(shell, neighbours)
        levels = storey_levels(shell, opts.storey_height_m)
        zones, notes = split_storeys(shell, levels, party)
        notes = list(shell.notes) + notes
        shades = [s.points for nb in neighbours for s in nb.surfaces if s.kind in ("wall", "roof")]
        program = get_program(opts.program)
        weather = read_weather(self.weather_path)
        folder = Path(self.out_dir) / "models" / building_file_name(building_id)[: -len(".json")]
        results: dict[str, dict] = {}
        for variant in VARIANTS:
            em = build_energy_model(shell, zones, program, weather.climate_zone, variant=variant,
                                    baseline_wwr=opts.baseline_wwr, shades=shades, identifier="building")
            notes += [n for n in em.notes if n not in notes]
            run_dir = folder / variant
            run_dir.mkdir(parents=True, exist_ok=True)
            em.model.to_hbjson("model", str(run_dir))
            try:
                sql = run_energyplus(opts.setup().to_idf(weather.epw) + model_to_idf(em.model), weather.path, run_dir)
            except SimulationError as exc:
                return TaskOutcome.failed(building_id, f"{variant} run: {exc}")
            res = read_results(sql)
            results[variant] = {**res.as_dict(), "model_window_area_m2": em.window_area_m2,
                                "model_door_area_m2": em.door_area_m2, "model_wall_area_m2": em.wall_area_m2}
        wwr_open, wwr_glazed = _wwr(shell, party)
        payload = {
            "storeys": levels.n_storeys, "storey_height_m": levels.storey_height_m, "storey_height_source": levels.source,
            "wwr_lod3": wwr_open, "wwr_lod3_glazed": wwr_glazed,
            "wwr_baseline": program.default_wwr if opts.baseline_wwr is None else opts.baseline_wwr,
            "lod3_glazed_area_m2": float(sum(o.area_m2 * o.glazing_fraction for o in shell.openings if o.kind == "window")),
            "glazing_fraction_from_attribute": sum(o.glazing_from_attribute for o in shell.openings),
            "party_wall_area_m2": float(sum(p.area for p in party.values())),
            "neighbours": len(neighbours), "notes": notes, "runs": results,
        }
        return TaskOutcome.done(building_id, payload, reason="; ".join(notes) or None)


@dataclass(frozen=True)
class StudyOutputs:
    """Paths written by :func:`run_energy_study` and the run summary."""

    csv: Path
    json: Path
    plots: tuple[Path, ...]
    summary_json: Path
    summary: dict


def _check_inputs(model, building_ids) -> list[str]:
    ids = all_building_ids(model)
    if building_ids:
        missing = [b for b in building_ids if b not in ids]
        if missing:
            raise InputError(f"building(s) not in the city model: {', '.join(missing[:5])}")
        ids = list(building_ids)
    if not ids:
        raise InputError("the city model holds no building")
    n_open = 0
    for obj in model.city_objects.values():
        for g in obj.get("geometry") or []:
            n_open += sum(1 for s in (g.get("semantics") or {}).get("surfaces") or [] if s.get("type") in ("Window", "Door"))
    if n_open == 0:
        raise InputError("the city model has no Window or Door surfaces: give the LOD3 output of "
                         "`facadex reconstruct` (an LOD2 model has nothing to compare)")
    return ids


def _row(bid: str, payload: dict) -> dict:
    runs = {v: SimulationResult.from_dict(payload["runs"][v]) for v in VARIANTS}
    floor = runs[VARIANT_LOD3].floor_area_m2 or 1.0
    row = {"building_id": bid, "floor_area_m2": round(floor, 2), "storeys": payload["storeys"],
           # the baseline WWR as EnergyPlus has it (wall pieces too thin for a window get none)
           "wwr_baseline": round(runs[VARIANT_BASELINE].window_area_m2 / max(runs[VARIANT_BASELINE].wall_gross_area_m2, 1e-9), 4),
           "wwr_baseline_nominal": round(payload["wwr_baseline"], 4), "wwr_lod3": round(payload["wwr_lod3"], 4),
           "wwr_lod3_glazed": round(payload["wwr_lod3_glazed"], 4)}
    for what in ("heating", "cooling"):
        b = getattr(runs[VARIANT_BASELINE], f"annual_{what}_kwh")
        a = getattr(runs[VARIANT_LOD3], f"annual_{what}_kwh")
        pc = percent_change(b, a)
        row.update({f"{what}_baseline_kwh": round(b, 1), f"{what}_lod3_kwh": round(a, 1),
                    f"{what}_baseline_kwh_m2": round(b / floor, 2), f"{what}_lod3_kwh_m2": round(a / floor, 2),
                    f"{what}_change_pct": None if pc is None else round(pc, 2)})
    row["monthly"] = {v: {"heating_kwh": [round(x, 2) for x in runs[v].heating_kwh],
                          "cooling_kwh": [round(x, 2) for x in runs[v].cooling_kwh]} for v in VARIANTS}
    return row


def tile_totals(rows: list[dict]) -> dict:
    """Sums over buildings: annual and monthly kWh, kWh/m² and % change."""
    floor = sum(r["floor_area_m2"] for r in rows)
    out = {"buildings": len(rows), "floor_area_m2": round(floor, 2)}
    for what in ("heating", "cooling"):
        b = sum(r[f"{what}_baseline_kwh"] for r in rows)
        a = sum(r[f"{what}_lod3_kwh"] for r in rows)
        pc = percent_change(b, a)
        out.update({f"{what}_baseline_kwh": round(b, 1), f"{what}_lod3_kwh": round(a, 1),
                    f"{what}_baseline_kwh_m2": round(b / floor, 2) if floor else None,
                    f"{what}_lod3_kwh_m2": round(a / floor, 2) if floor else None,
                    f"{what}_change_pct": None if pc is None else round(pc, 2)})
    out["monthly"] = {v: {f"{w}_kwh": [round(sum(r["monthly"][v][f"{w}_kwh"][m] for r in rows), 2) for m in range(12)]
                          for w in ("heating", "cooling")} for v in VARIANTS}
    return out


_CSV_COLUMNS = ["building_id", "floor_area_m2", "storeys", "wwr_baseline_nominal", "wwr_baseline", "wwr_lod3",
                "wwr_lod3_glazed",
                "heating_baseline_kwh", "heating_lod3_kwh", "heating_baseline_kwh_m2", "heating_lod3_kwh_m2",
                "heating_change_pct", "cooling_baseline_kwh", "cooling_lod3_kwh", "cooling_baseline_kwh_m2",
                "cooling_lod3_kwh_m2", "cooling_change_pct"]


def _csv(rows: list[dict], tile: dict) -> str:

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(_CSV_COLUMNS + [f"{v}_{what}_kwh_m{m + 1:02d}" for v in VARIANTS for what in ("heating", "cooling")
                               for m in range(12)])
    for r in rows + [{**tile, "building_id": "TILE", "storeys": "", "wwr_baseline_nominal": "", "wwr_baseline": "",
                      "wwr_lod3": "", "wwr_lod3_glazed": ""}]:
        monthly = [r["monthly"][v][f"{what}_kwh"][m] for v in VARIANTS for what in ("heating", "cooling") for m in range(12)]
        w.writerow([("" if r.get(c) is None else r.get(c)) for c in _CSV_COLUMNS] + monthly)
    return buf.getvalue()


def _parse_ids(building_ids):
    return None if not building_ids else list(dict.fromkeys(building_ids))


def run_energy_study(city_model_path, weather_path, out_dir, *, options: EnergyOptions = EnergyOptions(),
                     building_ids=None, workers: int = 1, scheduler: str | None = None, resume: bool = True,
                     progress=None) -> StudyOutputs:
    """Check the inputs, run the batch, write tables and plots (see the module docstring).

    Raises
    ------
    InputError
        An unknown program, a file that is not an EPW, a model without openings, unknown
        building ids, or a missing energy extra; raised before anything is written.
    """

    t0 = time.perf_counter()
    require_honeybee()
    program = get_program(options.program)
    options.setup()  # checks the timestep
    if options.baseline_wwr is not None and not 0.0 <= options.baseline_wwr < 1.0:
        raise InputError(f"--baseline-wwr must be in [0, 1), got {options.baseline_wwr}")
    weather = read_weather(weather_path)
    model = load_city_model(city_model_path)
    ids = _check_inputs(model, _parse_ids(building_ids))
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {out}: {exc.strerror or exc}") from exc
    config = {"options": options.as_dict(), "city_model": input_fingerprint(city_model_path),
              "weather": input_fingerprint(weather_path), "facadex": __version__}
    store = ResultStore(out / "work" / "results")
    worker = BuildingEnergyWorker(str(Path(city_model_path).resolve()), str(Path(weather_path).resolve()),
                                  str(out.resolve()), options)
    batch = run_batch(ids, worker, store=store, workers=workers, scheduler=scheduler, resume=resume,
                      progress=progress, config=config)
    rows, statuses = [], []
    for oc in store.iter_outcomes(ids):
        statuses.append({"building_id": oc.building_id, "status": oc.status, "reason": oc.reason})
        if oc.status == "done":
            rows.append(_row(oc.building_id, oc.payload))
    tile = tile_totals(rows) if rows else None
    data = {"facadex": __version__, "program": asdict(program), "weather": {"file": weather.path.name, "city": weather.city,
            "climate_zone": weather.climate_zone}, "options": options.as_dict(), "tile": tile, "buildings": rows}
    json_path = atomic_write_text(out / "energy.json", json.dumps(data, indent=1))
    csv_path = atomic_write_text(out / "energy.csv", _csv(rows, tile) if rows else ",".join(_CSV_COLUMNS) + "\n")
    plots = []
    if rows:
        plots.append(plot_monthly(tile, out / "monthly.png", title=f"{len(rows)} building(s), {weather.city}"))
        plots.append(plot_wwr_change(rows, out / "wwr_change.png"))
    summary = {"facadex": __version__, "options": options.as_dict(), "batch": batch.as_dict(),
               "seconds": round(time.perf_counter() - t0, 3), "buildings": statuses}
    summary_path = atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    return StudyOutputs(csv_path, json_path, tuple(plots), summary_path, summary)

