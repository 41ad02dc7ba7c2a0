"""``facadex fetch``: thin commands over :mod:`facadex.fetch` (3DBAG tiles, panoramas)."""

from __future__ import annotations

import os
import sys
from datetime import date

import click
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from facadex.fetch.bbox import parse_bbox
from facadex.fetch.http import HttpClient
from facadex.fetch.sources import fetch_panoramas
from facadex.fetch.threedbag import DEFAULT_TILE_INDEX_URL, DEFAULT_TILE_LAYER, fetch_3dbag

BASE_URL_ENV = {"3dbag": "FACADEX_3DBAG_TILE_INDEX_URL", "amsterdam": "FACADEX_AMSTERDAM_URL",
                "mapillary": "FACADEX_MAPILLARY_URL"}


class _Bar:
    """A rich progress bar on a terminal, a line per step elsewhere (both on stderr)."""

    def __init__(self, what: str):
        self.what = what
        self._rich = None
        self._task = None
        if sys.stderr.isatty():
            self._rich = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                  TimeRemainingColumn(), transient=False)

    def __call__(self, done: int, total: int, label: str) -> None:
        if self._rich is None:
            click.echo(f"[facadex] {done}/{total} {self.what} ({label})", err=True)
            return
        if self._task is None:
            self._rich.start()
            self._task = self._rich.add_task(self.what, total=total)
        self._rich.update(self._task, completed=done, total=total)

    def note(self, message: str) -> None:
        click.echo(f"[facadex] {message}", err=True)

    def close(self) -> None:
        if self._rich is not None and self._task is not None:
            self._rich.stop()


def _date(text: str | None) -> str | None:
    if text is None:
        return None
    try:
        return date.fromisoformat(text).isoformat()
    except ValueError:
        raise click.UsageError(f"--since {text!r}: give a date as YYYY-MM-DD") from None


def _base_url(option: str | None, key: str) -> str | None:
    return option or os.environ.get(BASE_URL_ENV[key]) or None


@click.group("fetch")
def fetch():
    """Download inputs for an area: 3DBAG tiles, panoramas (docs/fetch.md)."""


@fetch.command("3dbag")
@click.option("--bbox", default=None, help="MINX,MINY,MAXX,MAXY (x = easting/longitude first).")
@click.option("--crs", default="EPSG:28992", show_default=True, help="CRS of --bbox (e.g. EPSG:4326 for lon/lat).")
@click.option("--tile", "tile_id", default=None, help="A 3DBAG tile id such as 9/284/556 (instead of --bbox).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--whole-tiles", is_flag=True, help="With --bbox: keep every building of the tiles, not only those in the box.")
@click.option("--tile-index-url", default=None,
              help=f"The tile index WFS (default 3DBAG's; env {BASE_URL_ENV['3dbag']}).")
@click.option("--tile-layer", default=None, help="The WFS layer of the tile index (default BAG3D:Tiles).")
def fetch_3dbag_command(bbox, crs, tile_id, out_dir, whole_tiles, tile_index_url, tile_layer):
    """3DBAG tiles for a bbox or a tile id, verified and merged into OUT/3dbag.city.jsonl."""
    if (bbox is None) == (tile_id is None):
        raise click.UsageError("give exactly one of --bbox and --tile")
    box = parse_bbox(bbox, crs) if bbox is not None else None
    bar = _Bar("tiles")
    try:
        result = fetch_3dbag(out_dir, bbox=box, tile_id=tile_id, client=HttpClient(notify=bar.note),
                             index_url=_base_url(tile_index_url, "3dbag") or DEFAULT_TILE_INDEX_URL,
                             layer=tile_layer or DEFAULT_TILE_LAYER, clip=not whole_tiles, progress=bar)
    finally:
        bar.close()
    for note in result.notes:
        click.echo(f"note: {note}", err=True)
    click.echo(f"{len(result.tiles)} tile(s) ({len(result.downloaded)} downloaded, {len(result.reused)} reused), "
               f"{result.buildings} buildings")
    click.echo(f"wrote {result.city_model} (use: facadex reconstruct --city-model {result.city_model} ...)")


@fetch.command("panoramas")
@click.option("--source", type=click.Choice(["amsterdam", "mapillary"]), required=True, help="Panorama source.")
@click.option("--bbox", required=True, help="MINX,MINY,MAXX,MAXY (longitude first for EPSG:4326).")
@click.option("--crs", default="EPSG:4326", show_default=True, help="CRS of --bbox (e.g. EPSG:28992).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--size", type=click.Choice(["full", "medium", "small"]), default="medium", show_default=True,
              help="Amsterdam image size (8000, 4000, 2000 px wide).")
@click.option("--resolution", type=click.Choice(["2048", "original"]), default="2048", show_default=True,
              help="Mapillary image size.")
@click.option("--cameras", type=click.Choice(["all", "spherical"]), default="all", show_default=True,
              help="Mapillary: keep perspective/fisheye/Brown photos too (all) or 360° images only.")
@click.option("--since", default=None, help="YYYY-MM-DD: only panoramas taken after this date.")
@click.option("--max", "max_panoramas", type=click.IntRange(min=1), default=None, help="At most this many panoramas.")
@click.option("--base-url", default=None,
              help="API base URL (default the public one; env FACADEX_AMSTERDAM_URL / FACADEX_MAPILLARY_URL).")
def fetch_panoramas_command(source, bbox, crs, out_dir, size, resolution, cameras, since, max_panoramas, base_url):
    """Panoramas in a bbox: images in OUT/images and the table OUT/panoramas.csv.

    Mapillary needs a client access token in $MAPILLARY_ACCESS_TOKEN (never written or logged).
    """
    box = parse_bbox(bbox, crs)
    bar = _Bar("panoramas")
    try:
        out = fetch_panoramas(source, box, out_dir, base_url=_base_url(base_url, source), size=size,
                              resolution=resolution, cameras=cameras, since=_date(since), max_panoramas=max_panoramas,
                              notify=bar.note, progress=bar)
    finally:
        bar.close()
    r = out.result
    if out.skipped:
        click.echo("left out: " + ", ".join(f"{n} {k}" for k, n in sorted(out.skipped.items())), err=True)
    for image_id, reason in r.failed:
        click.echo(f"failed: {image_id}: {reason}", err=True)
    click.echo(f"{r.images} panoramas ({len(r.downloaded)} downloaded, {len(r.reused)} reused, {len(r.failed)} failed)")
    click.echo(f"wrote {r.table} (use: facadex reconstruct --panoramas {r.table} ...)")
    if r.failed:
        sys.exit(1)
