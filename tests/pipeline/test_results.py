"""Reading a finished run's façades back from its result store."""

from __future__ import annotations

import pytest

from facadex.pipeline.batch import TaskOutcome, detached_json
from facadex.pipeline.results import read_run_results
from facadex.pipeline.store import ResultStore


def test_read_run_results_takes_the_facades_and_leaves_the_detached_members_unread(tmp_path, monkeypatch):
    store = ResultStore(tmp_path / "results")
    store.prepare()
    facade = {"facade_id": "b/0", "openings": [],
              "views": [{"distance_m": 12.0, "angle_deg": 20.0}, {"error": "ValueError: x"}]}
    outcome = TaskOutcome.done("b", {"facades": [facade]})
    store.put_json("b", outcome.to_json(), detached=detached_json("b", {"lod3_cut": {"b/0": [1, 2]}}))

    def unread(*args):
        raise AssertionError("a detached members file was read")

    monkeypatch.setattr(ResultStore, "_members", staticmethod(unread))
    openings, views, n_errors = read_run_results(tmp_path)
    assert openings == [] and views == {"b/0": [{"distance_m": 12.0, "angle_deg": 20.0}]} and n_errors == 1
    assert "b" in store and "c" not in store  # membership reads only the outcome too
    with pytest.raises(AssertionError, match="members file was read"):
        store.get("b")
