"""The report folder as the viewer uses it: per-building and per-façade results and pictures.

A report folder (:func:`facadex.pipeline.report.write_report`) holds ``report.json``
beside ``index.html``: the model file it describes, and per building its status and per
façade the status, WWR, counts and the views used with their pictures (paths relative to
the folder). :func:`read_report_index` reads it and checks that it belongs to the model.
"""

from __future__ import annotations

import json
from pathlib import Path

from facadex.errors import InputError

__all__ = ["REPORT_INDEX", "read_report_index"]

REPORT_INDEX = "report.json"
REPORT_FORMAT = "facadex-report"
_VIEW_KEYS = ("panorama_id", "distance_m", "angle_deg", "visible_fraction", "score", "frds", "n_detections",
              "image_rectified", "image_panorama")
_FACADE_KEYS = ("status", "reason", "area_m2", "wwr", "n_windows", "n_doors")


def read_report_index(report_dir, building_ids, *, model_name: str | None = None) -> dict:
    """The report's buildings and façades, keyed by id, checked against a model.

    Parameters
    ----------
    report_dir : path
        A folder written by ``facadex reconstruct --report``.
    building_ids : iterable of str
        The buildings of the model shown.
    model_name : str, optional
        The model's file name, for the messages.

    Returns
    -------
    dict
        ``{building_id: {"status", "reason", "facades": {facade_id: {..., "views": [...]}}}}``,
        only buildings of the model.

    Raises
    ------
    InputError
        No such folder, no ``report.json`` in it, or a report of other buildings (none of
        the report's buildings is in the model, or some are missing from it).
    """
    folder = Path(report_dir)
    if not folder.is_dir():
        raise InputError(f"report folder {folder} does not exist; pass the folder given to reconstruct --report")
    path = folder / REPORT_INDEX
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{folder} has no {REPORT_INDEX}: it is not a facadex report folder, or one made by an "
                         "older facadex; rerun reconstruct with --report") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read {path}: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != REPORT_FORMAT or not isinstance(doc.get("buildings"), list):
        raise InputError(f"{path} is not a facadex report index (format {REPORT_FORMAT!r} expected)")
    known = set(building_ids)
    entries = [b for b in doc["buildings"] if isinstance(b, dict) and "building_id" in b]
    ids = {str(b["building_id"]) for b in entries}
    what = model_name or "the model"
    described = f"the report of {doc.get('model')}" if doc.get("model") else "the report"
    if ids and not ids & known:
        raise InputError(f"{folder} does not match {what}: none of its {len(ids)} buildings (e.g. {min(ids)}) "
                         f"is in the model ({described}); pass the report written with this model")
    missing = sorted(ids - known)
    if missing:
        raise InputError(f"{folder} does not match {what}: {len(missing)} of its buildings are not in the model "
                         f"(e.g. {missing[0]}; {described})")
    out = {}
    for b in entries:
        facades = {}
        for f in b.get("facades") or []:
            if not isinstance(f, dict) or "facade_id" not in f:
                continue
            entry = {k: f.get(k) for k in _FACADE_KEYS if f.get(k) is not None}
            entry["views"] = [{k: v.get(k) for k in _VIEW_KEYS if v.get(k) is not None}
                              for v in f.get("views") or [] if isinstance(v, dict)]
            facades[str(f["facade_id"])] = entry
        out[str(b["building_id"])] = {"status": b.get("status"), "reason": b.get("reason"), "facades": facades}
    return out
