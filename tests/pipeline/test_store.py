"""ResultStore: file names, atomic round trips, statuses, manifest checks."""

from __future__ import annotations

import hashlib
import json
import os
import re

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from facadex.errors import InputError, OutputError
from facadex.pipeline.batch import TaskOutcome
from facadex.pipeline.store import ManifestMismatchError, ResultStore, building_file_name

NAME_RE = re.compile(r"^[A-Za-z0-9_%~-][A-Za-z0-9._%~-]*\.json$")


def _files(root):
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


# ----------------------------------------------------------------------------- names


@pytest.mark.parametrize(
    ("building_id", "name"),
    [
        ("NL.IMBAG.Pand.0503100000013175", "NL.IMBAG.Pand.0503100000013175.json"),
        ("tile/12", "tile%2F12.json"),
        ("urn:bag:42", "urn%3Abag%3A42.json"),
        ("a%2Fb", "a%252Fb.json"),  # a literal "%" is escaped, so this differs from "a/b"
        ("..", "%2E..json"),
        ("x~y", "x%7Ey.json"),
        ("Straße 1", "Stra%C3%9Fe%201.json"),
    ],
)
def test_file_names_known_answers(building_id, name):
    assert building_file_name(building_id) == name


@given(st.lists(st.text(min_size=1, max_size=300), min_size=1, max_size=8, unique=True))
@example(["a/b", "a%2Fb", "a:b", "a%3Ab"])
@example(["x" * 400, "x" * 399 + "y"])
@settings(max_examples=150, deadline=None)
def test_file_names_are_safe_and_injective(ids):
    names = [building_file_name(i) for i in ids]
    assert len(set(names)) == len(ids)
    for name in names:
        assert NAME_RE.match(name), name
        assert len(name.encode()) <= 165


@pytest.mark.parametrize("bad", ["", None, 12])
def test_file_name_rejects_empty_or_non_string(bad):
    with pytest.raises(InputError, match="non-empty string"):
        building_file_name(bad)


# -------------------------------------------------------------------------- outcomes


def test_put_get_round_trip_with_numpy_payload(tmp_path):
    store = ResultStore(tmp_path / "s")
    store.prepare()
    outcome = TaskOutcome.done(
        "NL.IMBAG.Pand.0503100000013175",
        {"wwr": np.float64(0.25), "n": np.int64(7), "uv": np.array([[1.0, 2.0], [3.0, 4.5]]),
         "facades": ("f0", "f1")},
        seconds=1.5,
    )
    path = store.put(outcome)
    assert path == tmp_path / "s" / "buildings" / "NL.IMBAG.Pand.0503100000013175.json"
    back = store.get(outcome.building_id)
    assert back == TaskOutcome.done(
        outcome.building_id,
        {"wwr": 0.25, "n": 7, "uv": [[1.0, 2.0], [3.0, 4.5]], "facades": ["f0", "f1"]},
        seconds=1.5,
    )
    assert type(back.payload["n"]) is int
    assert store.get("absent") is None
    assert outcome.building_id in store and "absent" not in store


def test_statuses_done_finished_and_iteration(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    store.put(TaskOutcome.done("a/1", {"k": 1}))
    store.put(TaskOutcome.skipped("b:2", "no panorama within 40 m"))
    store.put(TaskOutcome.failed("c", "ValueError: boom"))
    store.put(TaskOutcome.done("c", {"k": 3}, reason="retried"))  # replaces the failure
    store.put(TaskOutcome.failed("d", "RuntimeError: x"))
    assert store.done_ids() == {"a/1", "c"}
    assert store.finished_ids() == {"a/1", "b:2", "c"}
    assert store.statuses()["b:2"] == ("skipped", "no panorama within 40 m")
    assert store.statuses()["d"].status == "failed"
    assert sorted(o.building_id for o in store.iter_outcomes()) == ["a/1", "b:2", "c", "d"]
    in_order = [o.building_id for o in store.iter_outcomes(["d", "nope", "a/1", "c"])]
    assert in_order == ["d", "a/1", "c"]
    assert len(store) == 4
    assert store.delete("d") and not store.delete("d")
    assert len(store) == 3


def test_unreadable_and_misplaced_files_are_reported_not_trusted(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    store.put(TaskOutcome.done("good"))
    (store.buildings_dir / "broken.json").write_text('{"facadex_outcome": 1, "building_id": ')
    # a valid outcome under another building's file name
    (store.buildings_dir / "elsewhere.json").write_text(TaskOutcome.done("moved").to_json())
    statuses, unreadable = store.scan()
    assert set(statuses) == {"good"}
    assert sorted(p.name for p in unreadable) == ["broken.json", "elsewhere.json"]
    assert store.get("broken") is None


def test_case_collision_is_refused(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    # what a case-insensitive file system does: "b" lands in the file of "B"
    store.path_for("b").write_text(TaskOutcome.done("B").to_json())
    with pytest.raises(OutputError, match="already holds building 'B'"):
        store.put(TaskOutcome.done("b"))


def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path, monkeypatch):
    store = ResultStore(tmp_path)
    store.prepare()
    store.put(TaskOutcome.done("a", {"v": 1}))

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OutputError, match="No space left on device"):
        store.put(TaskOutcome.done("a", {"v": 2}))
    monkeypatch.undo()
    assert store.get("a").payload == {"v": 1}
    assert _files(tmp_path) == ["buildings/a.json"]


def test_stale_temp_files_removed(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    store.put(TaskOutcome.done("a"))
    (store.buildings_dir / ".b.json.x1y2.tmp").write_text('{"half')
    (tmp_path / ".manifest.json.abc.tmp").write_text("")
    assert store.remove_stale_temp_files() == 2
    assert _files(tmp_path) == ["buildings/a.json"]


def test_prepare_on_unwritable_root(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="cannot create the result store"):
        ResultStore(blocker / "store").prepare()


def test_clear_removes_outcomes_and_manifest(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    store.write_manifest({"detector": "default"})
    for i in range(3):
        store.put(TaskOutcome.done(f"b{i}"))
    assert store.clear() == 3
    assert store.read_manifest() is None and len(store) == 0


# -------------------------------------------------------------------------- manifest


def test_manifest_fresh_match_and_mismatch(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    config = {"detector": "default", "camera_model": "spherical", "px_per_m": 20, "max_range_m": 40.0,
              "buildings": ("a", "b")}
    assert store.check_manifest(config) == f"new result store at {tmp_path}"
    store.write_manifest(config)
    data = json.loads(store.manifest_path.read_text())
    assert data["facadex_store"] == 1 and len(data["fingerprint"]) == 64
    assert data["config"]["buildings"] == ["a", "b"]
    # a tuple and a list are the same option once written as JSON
    assert store.check_manifest({**config, "buildings": ["a", "b"]}) is None
    store.put(TaskOutcome.done("a"))
    changed = {**config, "detector": "classical", "max_range_m": 30.0}
    del changed["px_per_m"]
    changed["refine_pose"] = True
    with pytest.raises(ManifestMismatchError) as info:
        store.check_manifest(changed)
    message = str(info.value)
    assert 'detector: "default" -> "classical"' in message
    assert "max_range_m: 40.0 -> 30.0" in message
    assert "px_per_m: 20 -> (absent)" in message
    assert "refine_pose: (absent) -> true" in message
    assert "camera_model" not in message
    assert "use a new output folder, or run with --no-resume" in message
    assert isinstance(info.value, ValueError)


def test_results_without_manifest_are_refused(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    store.put(TaskOutcome.done("a"))
    with pytest.raises(ManifestMismatchError, match="holds 1 building result.*but no manifest"):
        store.check_manifest({"detector": "default"})


def test_manifest_rejects_unserialisable_config(tmp_path):
    store = ResultStore(tmp_path)
    with pytest.raises(InputError, match="JSON-serialisable"):
        store.write_manifest({"detector": object()})
    with pytest.raises(InputError, match="JSON-serialisable"):
        store.check_manifest({"threshold": float("nan")})


def test_corrupt_manifest_is_a_clear_error(tmp_path):
    store = ResultStore(tmp_path)
    store.prepare()
    store.manifest_path.write_text("[1, 2")
    with pytest.raises(InputError, match="cannot read the store manifest"):
        store.check_manifest({})
    store.manifest_path.write_text('{"something": "else"}')
    with pytest.raises(InputError, match="not a facadex store manifest"):
        store.read_manifest()


def test_input_fingerprint_known_answer_and_change_detection(tmp_path):
    from facadex.pipeline.store import input_fingerprint

    model = tmp_path / "data" / "model.city.json"
    model.parent.mkdir()
    model.write_bytes(b"abc")
    fp = input_fingerprint(model)
    assert fp == {"name": "model.city.json", "size": 3,
                  "sha256": "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"}
    assert input_fingerprint(model, content=False) == {"name": "model.city.json", "size": 3}
    moved = tmp_path / "elsewhere" / "model.city.json"
    moved.parent.mkdir()
    moved.write_bytes(b"abc")
    assert input_fingerprint(moved) == fp  # the folder does not matter
    store = ResultStore(tmp_path / "out")
    store.prepare()
    store.write_manifest({"city_model": fp})
    store.put(TaskOutcome.done("a"))
    model.write_bytes(b"abd")
    with pytest.raises(ManifestMismatchError, match="city_model: "):
        store.check_manifest({"city_model": input_fingerprint(model)})
    with pytest.raises(InputError, match="cannot read input"):
        input_fingerprint(tmp_path / "missing.json")


class _RecordedReads:
    """An opened input that records how much each read asked for (and may hide its size,
    as a streamed HTTP file does)."""

    def __init__(self, fh, reads, size=True):
        self._fh, self._reads, self._size = fh, reads, size

    @property
    def size(self):
        return self._fh.size if self._size else None

    def read(self, n=-1):
        self._reads.append(n)
        return self._fh.read(n)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._fh.close()
        return False


def test_a_url_is_fingerprinted_block_by_block_and_sized_without_reading(tmp_path, monkeypatch):
    fsspec = pytest.importorskip("fsspec")
    import hashlib

    from facadex.fileio import fetched_once
    from facadex.pipeline import store as store_module

    data = bytes(range(256)) * 10_000  # 2.56 MB: more than two read blocks
    fsspec.filesystem("memory").pipe("/r5fp/model.city.json", data)
    url = "memory://r5fp/model.city.json"
    local = tmp_path / "model.city.json"
    local.write_bytes(data)
    want = {"name": "model.city.json", "size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    reads, hide_size = [], [False]
    real_open = store_module.open_input
    monkeypatch.setattr(store_module, "open_input",
                        lambda p: _RecordedReads(real_open(p), reads, not hide_size[0]) if isinstance(p, str) else real_open(p))
    try:
        assert store_module.input_fingerprint(url) == want == store_module.input_fingerprint(local)
        assert reads and all(0 < n <= 1 << 20 for n in reads)  # never the whole file at once
        reads.clear()
        assert store_module.input_fingerprint(url, content=False) == {"name": "model.city.json", "size": len(data)}
        assert reads == []  # the size from the store, nothing read
        hide_size[0] = True  # a streamed file that does not know its size: counted block by block
        assert store_module.input_fingerprint(url, content=False) == {"name": "model.city.json", "size": len(data)}
        assert reads and all(0 < n <= 1 << 20 for n in reads)
        reads.clear()
        with fetched_once():  # the run parses it next: read whole once, the parse gets it from memory
            assert store_module.input_fingerprint(url) == want
            fsspec.filesystem("memory").rm("/r5fp/model.city.json")
            assert store_module.read_input_bytes(url) == data
    finally:
        if fsspec.filesystem("memory").exists("/r5fp/model.city.json"):
            fsspec.filesystem("memory").rm("/r5fp/model.city.json")


# ----------------------------------------------------------------- detached members


def test_detached_members_are_stored_apart_and_read_only_when_asked(tmp_path):
    from facadex.pipeline.batch import detached_json

    store = ResultStore(tmp_path / "s")
    store.prepare()
    main = TaskOutcome.done("tile/1:a", {"facades": [1, 2]}, seconds=0.5)
    store.put_json(main.building_id, main.to_json(), detached=detached_json(main.building_id, {"cut": {"f": [3]}}))
    # the outcome's own file is a whole outcome without them; they lie in detached/
    on_disk = json.loads(store.path_for("tile/1:a").read_text())
    assert on_disk["payload"] == {"facades": [1, 2]}
    # named after the outcome's file and a hash of its text
    pair = hashlib.sha256(main.to_json().encode()).hexdigest()[:16]
    assert store.detached_path_for("tile/1:a") == tmp_path / "s" / "detached" / f"tile%2F1%3Aa.{pair}.json"
    assert store.get("tile/1:a") == TaskOutcome.done("tile/1:a", {"facades": [1, 2], "cut": {"f": [3]}}, seconds=0.5)
    assert store.get("tile/1:a", detached=False) == main
    assert store.detached("tile/1:a") == {"cut": {"f": [3]}} and store.detached("absent") == {}
    assert [o.payload for o in store.iter_outcomes()] == [{"facades": [1, 2], "cut": {"f": [3]}}]
    assert [o.payload for o in store.iter_outcomes(["tile/1:a"], detached=False)] == [{"facades": [1, 2]}]
    assert store.statuses() == {"tile/1:a": ("done", None)} and len(store) == 1
    # an outcome stored without detached members takes the old ones away (a rerun that failed)
    store.put(TaskOutcome.failed("tile/1:a", "ValueError: boom"))
    assert not list(store.detached_dir.glob("tile*")) and store.get("tile/1:a").payload == {}
    # another building's file, or one that is not facadex's, is not taken
    store.put(TaskOutcome.done("b", {"n": 1}))
    store.detached_path_for("b").write_text(detached_json("c", {"cut": 1}))
    assert store.detached("b") == {} and store.get("b").payload == {"n": 1}
    store.detached_path_for("b").write_text('{"cut": 1}')
    assert store.detached("b") == {}
    # and they go with their outcome
    store.put_json("d", TaskOutcome.done("d").to_json(), detached=detached_json("d", {"cut": 2}))
    assert store.delete("d") and store.detached_path_for("d") is None and not list(store.detached_dir.glob("d.*"))
    assert not store.delete("d") and "d" not in store
    store.put_json("e", TaskOutcome.done("e").to_json(), detached=detached_json("e", {"cut": 2}))
    assert store.clear() == 3 and not list(store.detached_dir.glob("*.json"))


class _Killed(BaseException):
    """A kill between two writes (not an Exception: nothing may catch it on the way)."""


def _dies_at_write(monkeypatch, n, kill=_Killed):
    """Make the store's ``n``-th write from now (0-based) raise ``kill``."""
    from facadex.pipeline import store as store_module

    real, calls = store_module.atomic_write_text, [0]

    def write(path, text):
        calls[0] += 1
        if calls[0] == n + 1:
            raise kill
        return real(path, text)

    monkeypatch.setattr(store_module, "atomic_write_text", write)


@pytest.mark.parametrize("kill", [_Killed, OutputError("cannot write x: No space left on device")])
def test_a_write_cut_short_leaves_the_old_outcome_with_its_own_members(tmp_path, monkeypatch, kill):
    from facadex.pipeline.batch import detached_json

    store = ResultStore(tmp_path)
    store.prepare()
    old = TaskOutcome.done("b", {"facades": ["OLD"]})
    store.put_json("b", old.to_json(), detached=detached_json("b", {"cut": "OLD"}))
    # the new members are written, the new outcome is not
    _dies_at_write(monkeypatch, 1, kill)
    with pytest.raises(kill if isinstance(kill, type) else type(kill)):
        store.put_json("b", TaskOutcome.done("b", {"facades": ["NEW"]}).to_json(),
                       detached=detached_json("b", {"cut": "NEW"}))
    monkeypatch.undo()
    assert store.get("b").payload == {"facades": ["OLD"], "cut": "OLD"}
    assert store.detached("b") == {"cut": "OLD"}
    assert [o.payload for o in store.iter_outcomes()] == [{"facades": ["OLD"], "cut": "OLD"}]
    assert len(list(store.detached_dir.glob("b.*.json"))) == 2  # the new one is left over...
    assert store.remove_stale_temp_files() == 1  # ...until the next run's clean-up
    assert list(store.detached_dir.glob("b.*.json")) == [store.detached_path_for("b")]
    assert store.get("b").payload == {"facades": ["OLD"], "cut": "OLD"}


def test_an_outcome_without_members_replaces_one_with_them_without_losing_them(tmp_path, monkeypatch):
    from facadex.pipeline import store as store_module
    from facadex.pipeline.batch import detached_json

    store = ResultStore(tmp_path)
    store.prepare()
    old = TaskOutcome.done("b", {"facades": ["OLD"]})
    store.put_json("b", old.to_json(), detached=detached_json("b", {"cut": "OLD"}))
    # killed before the new (failed) outcome is written: the old one keeps its members
    _dies_at_write(monkeypatch, 0)
    with pytest.raises(_Killed):
        store.put(TaskOutcome.failed("b", "boom"))
    monkeypatch.undo()
    assert store.get("b").payload == {"facades": ["OLD"], "cut": "OLD"} and store.finished_ids() == {"b"}
    # killed after the new outcome, before the old members went: they are not joined to it
    def killed(path):
        raise _Killed

    monkeypatch.setattr(store_module.ResultStore, "_drop_members", staticmethod(killed))
    with pytest.raises(_Killed):
        store.put(TaskOutcome.failed("b", "boom"))
    monkeypatch.undo()
    assert store.get("b").payload == {} and store.detached("b") == {} and store.finished_ids() == set()
    assert store.remove_stale_temp_files() == 1 and not list(store.detached_dir.iterdir())


def test_members_files_of_another_building_with_a_dotted_id_are_left_alone(tmp_path):
    from facadex.pipeline.batch import detached_json

    store = ResultStore(tmp_path)
    store.prepare()
    for bid in ("NL", "NL.1"):
        store.put_json(bid, TaskOutcome.done(bid).to_json(), detached=detached_json(bid, {"cut": bid}))
    store.put(TaskOutcome.failed("NL", "boom"))  # removes NL's members, not NL.1's
    assert store.detached("NL.1") == {"cut": "NL.1"} and store.detached("NL") == {}
    assert [p.name.split(".")[:2] for p in store.detached_dir.iterdir()] == [["NL", "1"]]
    assert store.remove_stale_temp_files() == 0
    assert store.delete("NL") and store.detached("NL.1") == {"cut": "NL.1"}


def test_delete_that_cannot_remove_names_the_file(tmp_path, monkeypatch):
    store = ResultStore(tmp_path)
    store.prepare()
    store.put(TaskOutcome.done("a"))

    def refused(self, missing_ok=False):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(type(store.path_for("a")), "unlink", refused)
    with pytest.raises(OutputError, match=r"cannot remove the stored result .*a\.json: Permission denied; check"):
        store.delete("a")
    monkeypatch.undo()
    assert store.get("a") == TaskOutcome.done("a")
