"""Plots of an energy study (PNG, matplotlib's Agg backend; written atomically)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from facadex.fileio import atomic_write_bytes

__all__ = ["plot_monthly", "plot_wwr_change"]

_MONTHS = ["Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec"]


def _figure():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    fig.clf()
    return atomic_write_bytes(Path(path), buf.getvalue())


def plot_monthly(totals: dict, path, *, title: str = "") -> Path:
    """Monthly heating and cooling, baseline against LOD3, as grouped bars (paper Fig. 15).

    ``totals`` is a tile or building record with ``monthly[variant][heating_kwh|cooling_kwh]``.
    """
    plt = _figure()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    x = np.arange(12)
    for ax, what, colours in zip(axes, ("heating", "cooling"), (("#f4a582", "#b2182b"), ("#92c5de", "#2166ac"))):
        before = totals["monthly"]["baseline"][f"{what}_kwh"]
        after = totals["monthly"]["lod3"][f"{what}_kwh"]
        ax.bar(x - 0.2, before, 0.4, label="before: LOD2 + baseline WWR", color=colours[0])
        ax.bar(x + 0.2, after, 0.4, label="after: LOD3 openings", color=colours[1])
        ax.set_xticks(x, _MONTHS)
        ax.set_xlabel("month")
        ax.set_ylabel(f"{what} energy (kWh)")
        ax.set_title(f"{what.capitalize()} {title}".strip())
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_wwr_change(rows: list[dict], path) -> Path:
    """Per building: the LOD3 window-to-wall ratio against the % change of heating and cooling."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for what, colour in (("heating", "#b2182b"), ("cooling", "#2166ac")):
        pts = [(r["wwr_lod3"], r[f"{what}_change_pct"]) for r in rows if r[f"{what}_change_pct"] is not None]
        if pts:
            ax.scatter([p[0] for p in pts], [p[1] for p in pts], label=what, color=colour, s=18)
    ax.axhline(0, color="grey", lw=0.8)
    ax.set_xlabel("LOD3 window-to-wall ratio (-)")
    ax.set_ylabel("change after − before (%)")
    ax.set_title("Energy change against the reconstructed WWR")
    ax.legend(fontsize=8)
    return _save(fig, path)
