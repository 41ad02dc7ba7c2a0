"""``facadex evaluate``: score a predicted LOD3 model against a truth LOD3 model."""

from __future__ import annotations

import json
import math

import click
from rich.console import Console
from rich.table import Table

from facadex.cli.checks import output_in_existing_folder
from facadex.evaluate.metrics import evaluate_files
from facadex.fileio import atomic_write_text


def _fmt(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


@click.command("evaluate")
@click.option("--truth", "truth_path", required=True, type=click.Path(exists=True, dir_okay=False),
              help="Truth LOD3 CityJSON (or facadex openings JSON).")
@click.option("--pred", "pred_path", required=True, type=click.Path(exists=True, dir_okay=False),
              help="Predicted LOD3 CityJSON (or facadex openings JSON).")
@click.option("--json", "json_out", type=click.Path(dir_okay=False), default=None, callback=output_in_existing_folder,
              help="Also write every score (and the matches) to this JSON file.")
@click.option("--iou", "iou_threshold", type=click.FloatRange(0.0, 1.0, min_open=True), default=0.5,
              show_default=True, help="IoU a match needs.")
@click.option("--same-kind/--any-kind", default=False, show_default=True,
              help="Only match windows with windows and doors with doors.")
@click.option("--wwr-doors/--wwr-windows", "include_doors", default=False, show_default=True,
              help="Count doors in the window-to-wall ratio.")
@click.option("--per-facade", is_flag=True, help="Also print one row per façade.")
def evaluate(truth_path, pred_path, json_out, iou_threshold, same_kind, include_doors, per_facade):
    """Opening IoU in the wall plane, precision/recall/F1, corner error (m) and WWR error."""
    res = evaluate_files(truth_path, pred_path, iou_threshold=iou_threshold, same_kind=same_kind,
                         include_doors_in_wwr=include_doors)
    table = Table(title=f"facadex evaluate (IoU ≥ {iou_threshold:g})")
    table.add_column("metric")
    for name in ("all", "windows", "doors"):
        table.add_column(name, justify="right")
    rows = [("truth openings", "n_truth", 0), ("predicted openings", "n_pred", 0), ("true positives", "tp", 0),
            ("precision", "precision", 3), ("recall", "recall", 3), ("F1", "f1", 3),
            ("mean matched IoU", "mean_iou", 3), ("corner error median (m)", "corner_error_median_m", 3),
            ("corner error p95 (m)", "corner_error_p95_m", 3)]
    sets = [res.overall, res.by_kind["window"], res.by_kind["door"]]
    for label, attr, digits in rows:
        table.add_row(label, *[_fmt(getattr(s, attr), digits) for s in sets])
    if res.wwr is not None:
        table.add_row("WWR abs. error mean", _fmt(res.wwr.mean_abs_error), "", "")
        table.add_row("WWR abs. error median", _fmt(res.wwr.median_abs_error), "", "")
        table.add_row("WWR abs. error max", _fmt(res.wwr.max_abs_error), "", "")
        table.add_row("façades", str(len(res.wwr.per_facade)), "", "")
    console = Console(width=120)
    console.print(table)
    if per_facade:
        wwr = {r.facade_id: r for r in res.wwr.per_facade} if res.wwr is not None else {}
        ft = Table(title="per façade")
        for name in ("façade", "truth", "pred", "tp", "F1", "mean IoU", "WWR truth", "WWR pred"):
            if name == "façade":
                ft.add_column(name, overflow="fold")
            else:
                ft.add_column(name, justify="right")
        for fid, sc in res.by_facade.items():
            w = wwr.get(fid)
            ft.add_row(fid, str(sc.n_truth), str(sc.n_pred), str(sc.tp), _fmt(sc.f1), _fmt(sc.mean_iou),
                       _fmt(w.wwr_truth) if w else "–", _fmt(w.wwr_pred) if w else "–")
        console.print(ft)
    for note in res.notes:
        console.print(f"note: {note}")
    if json_out:
        doc = res.as_dict(with_matches=True)
        doc["truth"] = str(truth_path)
        doc["pred"] = str(pred_path)
        atomic_write_text(json_out, json.dumps(doc, indent=1, allow_nan=False))
        console.print(f"wrote {json_out}")
