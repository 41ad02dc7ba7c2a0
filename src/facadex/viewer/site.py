"""The viewer page of one model: the files it is made of, and a static export of them.

The page is the same whether it is served (:mod:`facadex.viewer.server`) or written to a
folder (:func:`export_viewer`)::

    index.html  viewer.js  viewer.css
    vendor/three.js   vendor/LICENSE      three.js as a classic script, and its licence
    scene.js          window.FACADEX_SCENE = {...}: the model (facadex.viewer.scene)
    report/…          the report's pictures of the façades (export: copied; server: served)

Everything is loaded with classic ``<script>`` tags and ``<img>`` elements, never fetched,
so an exported folder opens from disk (``file://``).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from facadex.citymodel.reader import load_city_model
from facadex.errors import CityModelError, OutputError
from facadex.fileio import atomic_write_bytes
from facadex.viewer.assets import (
    PAGE_FILES,
    classic_three_script,
    page_file,
    three_licence,
)
from facadex.viewer.reportdata import read_report_index
from facadex.viewer.scene import build_scene

__all__ = ["REPORT_PREFIX", "ViewerPage", "export_viewer", "make_page"]

REPORT_PREFIX = "report/"


@dataclass(frozen=True)
class ViewerPage:
    """The files of a viewer page (path in the page → bytes) and the report pictures it shows.

    Attributes
    ----------
    files : dict str → bytes
        ``index.html``, ``viewer.js``, ``viewer.css``, ``vendor/three.js``,
        ``vendor/LICENSE``, ``scene.js``.
    report_files : tuple of str
        Paths, relative to the report folder, of the pictures the scene refers to.
    scene : dict
        The scene (:func:`facadex.viewer.scene.build_scene`), report attached.
    """

    files: dict
    report_files: tuple[str, ...]
    scene: dict


def scene_script(scene: dict) -> bytes:
    """``scene.js``: the scene as a script that sets ``window.FACADEX_SCENE``."""
    text = json.dumps(scene, separators=(",", ":"), ensure_ascii=True)
    return ("window.FACADEX_SCENE=" + text.replace("</", "<\\/") + ";\n").encode("ascii")


def make_page(model_path, report_dir=None, *, report_base: str = REPORT_PREFIX) -> ViewerPage:
    """Build the page of a model, with the report's results and pictures where a folder is given.

    Parameters
    ----------
    model_path : path
        A CityJSON / CityJSONSeq file (usually facadex's LOD3 output).
    report_dir : path, optional
        The model's report folder (``reconstruct --report``).
    report_base : str
        URL prefix, relative to the page, under which the report's pictures are found.

    Raises
    ------
    CityModelError
        The model is not CityJSON.
    InputError
        The report folder is missing, not a facadex report, or of another model.
    """
    try:
        model = load_city_model(Path(model_path))
    except CityModelError as exc:
        if "CityJSON" in str(exc):
            raise
        raise CityModelError(f"{exc}; facadex view shows CityJSON 1.1/2.0 (.city.json) and CityJSONSeq "
                             "(.city.jsonl) models") from exc
    scene = build_scene(model, name=Path(model_path).name)
    pictures: list[str] = []
    if report_dir is not None:
        index = read_report_index(report_dir, [b["id"] for b in scene["buildings"]], model_name=Path(model_path).name)
        scene["report"] = {"base": report_base, "buildings": index}
        for b in index.values():
            for f in b["facades"].values():
                for v in f["views"]:
                    pictures += [v[k] for k in ("image_rectified", "image_panorama") if v.get(k)]
    files = {name: page_file(name) for name in PAGE_FILES}
    files["vendor/three.js"] = classic_three_script().encode("utf-8")
    files["vendor/LICENSE"] = three_licence()
    files["scene.js"] = scene_script(scene)
    return ViewerPage(files, tuple(dict.fromkeys(pictures)), scene)


def _inside(root: Path, rel: str) -> Path | None:
    """``root / rel`` when it is a file inside ``root`` (no ``..``, no absolute path), else None."""
    target = (root / rel).resolve()
    return target if target.is_relative_to(root.resolve()) and target.is_file() else None


def export_viewer(model_path, out_dir, report_dir=None) -> Path:
    """Write the viewer page of a model as a folder that opens from disk.

    The report's pictures are copied under ``out_dir/report/``, except when ``out_dir``
    lies inside the report folder (the report's own 3D view), where the page refers to
    them in place.

    Returns
    -------
    Path
        ``out_dir/index.html``.

    Raises
    ------
    CityModelError, InputError
        See :func:`make_page`.
    OutputError
        ``out_dir`` cannot be written.
    """
    out = Path(out_dir)
    inside_report = report_dir is not None and out.resolve().is_relative_to(Path(report_dir).resolve())
    base = (Path(os.path.relpath(Path(report_dir).resolve(), out.resolve())).as_posix() + "/") if inside_report else REPORT_PREFIX
    page = make_page(model_path, report_dir, report_base=base)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, data in page.files.items():
            atomic_write_bytes(out / name, data)
        if report_dir is not None and not inside_report:
            for rel in page.report_files:
                src = _inside(Path(report_dir), rel)
                if src is not None:
                    dst = out / REPORT_PREFIX / rel
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(src, dst)
    except OSError as exc:
        raise OutputError(f"cannot write the viewer to {out}: {exc.strerror or exc}") from exc
    return out / "index.html"
