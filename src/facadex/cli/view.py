"""``facadex view MODEL``: the model in a 3D viewer in the browser, served on 127.0.0.1."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import click

from facadex.viewer.server import make_server
from facadex.viewer.site import export_viewer, make_page


def _stop(signum, frame):
    raise KeyboardInterrupt


@click.command("view")
@click.argument("model", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--report", "report_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="The model's report folder (reconstruct --report): façade pictures and per-façade results.")
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True,
              help="Port on 127.0.0.1; 0 picks a free one.")
@click.option("--export", "export_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Write the page as a folder that opens from disk instead of serving it.")
def view(model: Path, report_dir: Path | None, port: int, export_dir: Path | None) -> None:
    """Show MODEL (CityJSON) in 3D: walls, roofs, windows and doors, LOD2/LOD3, attributes on click.

    Serves on 127.0.0.1 only, until Ctrl-C (exit status 0). With --export, writes the page
    and exits.
    """
    if not model.is_file():
        raise click.BadParameter(f"no such file: {model}", param_hint="MODEL")
    if export_dir is not None:
        index = export_viewer(model, export_dir, report_dir)
        click.echo(f"viewer written: {index} (open it in a browser)")
        return
    page = make_page(model, report_dir)
    server = make_server(page, model, report_dir, port=port)
    n = len(page.scene["buildings"])
    click.echo(f"facadex view: {n} building{'' if n == 1 else 's'} of {model.name} at {server.url}  (Ctrl-C stops)")
    signal.signal(signal.SIGTERM, _stop)  # a supervisor's stop ends like Ctrl-C
    try:
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        click.echo("facadex view: stopped", err=True)
    finally:
        server.server_close()
    sys.exit(0)
