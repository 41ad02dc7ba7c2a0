"""What a finished run holds per façade: its openings and the views that gave them.

Read back from the run's result store (:class:`~facadex.pipeline.store.ResultStore`), for the
applications that score a run against a truth (the demo, the accuracy benchmark).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from facadex.pipeline.job import opening_from_dict
from facadex.pipeline.store import ResultStore

__all__ = ["facades_within", "read_run_results"]


def read_run_results(work_dir) -> tuple[list, dict[str, list[dict]], int]:
    """Predicted openings, the views used and the views lost of every façade of a finished run.

    Parameters
    ----------
    work_dir : path
        ``RunOutputs.work_dir`` (its ``results`` store).

    Returns
    -------
    openings : list of Opening
        In the pipeline's façade frames (``facade_id`` as the pipeline names them).
    views : dict facade_id → list of view dicts
        ``distance_m``, ``angle_deg``, ``frds`` (exact camera), … as recorded per view
        that gave openings; façades skipped by view selection have an empty list.
    n_view_errors : int
        Views that raised (recorded with an ``error`` instead of the view's figures).
    """
    store = ResultStore(Path(work_dir) / "results")
    openings, views, n_errors = [], {}, 0
    for oc in store.iter_outcomes(detached=False):  # the facades only: the bulky LOD3 cuts stay unread
        for f in (oc.payload or {}).get("facades", []):
            rows = list(f.get("views") or [])
            views[f["facade_id"]] = [v for v in rows if "error" not in v]
            n_errors += len(rows) - len(views[f["facade_id"]])
            openings += [opening_from_dict(f["facade_id"], d) for d in f.get("openings", [])]
    return openings, views, n_errors


def facades_within(views: Mapping[str, Sequence[Mapping]], max_distance_m: float, max_angle_deg: float) -> set[str]:
    """Façades with at least one view, every one of them within both limits.

    >>> sorted(facades_within({"a": [{"distance_m": 12, "angle_deg": 10}],
    ...                        "b": [{"distance_m": 12, "angle_deg": 10}, {"distance_m": 35, "angle_deg": 5}],
    ...                        "c": []}, 30, 60))
    ['a']
    """
    return {fid for fid, vs in views.items()
            if vs and all(float(v["distance_m"]) <= max_distance_m and float(v["angle_deg"]) <= max_angle_deg
                          for v in vs)}
