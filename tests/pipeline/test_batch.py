"""run_batch: same outcomes on every backend, resume, interruption, manifest, progress."""

from __future__ import annotations

import functools
import io
import itertools
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from facadex.errors import InputError, OutputError
from facadex.pipeline.batch import BatchSummary, TaskOutcome, call_work, run_batch
from facadex.pipeline.progress import PlainProgress
from facadex.pipeline.schedulers import SerialBackend, WorkerInitError, worker_state
from facadex.pipeline.store import ManifestMismatchError, ResultStore

# a LocalCluster's HTTP server moves off a busy port 8787 with a warning: harmless here
pytestmark = pytest.mark.filterwarnings("ignore:Port \\d+ is already in use:UserWarning")

REPO = Path(__file__).resolve().parents[2]
IDS = [f"NL.IMBAG.Pand.05031000000{i:05d}" for i in range(12)] + ["tile/7:b", "tile/7:c"]

# ------------------------------------------------------------------ toy work functions
# Module level so the process pool and Dask can pickle them by reference.


def _number(building_id: str) -> int:
    return int(building_id[-5:]) if building_id[-5:].isdigit() else ord(building_id[-1])


def toy_work(building_id: str, *, scale: int = 1) -> TaskOutcome:
    """n % 5 == 3 raises, n % 5 == 4 is skipped, the rest done with known payloads."""
    n = _number(building_id)
    if n % 5 == 3:
        raise ValueError(f"no walls in {building_id}")
    if n % 5 == 4:
        return TaskOutcome.skipped(building_id, "no panorama within 40 m")
    return TaskOutcome.done(
        building_id, {"n": n, "square": scale * n * n, "corners": np.arange(3) * n}
    )


def expected_outcome(building_id: str, scale: int = 1) -> tuple:
    n = _number(building_id)
    if n % 5 == 3:
        return ("failed", f"ValueError: no walls in {building_id}", None)
    if n % 5 == 4:
        return ("skipped", "no panorama within 40 m", {})
    return ("done", None, {"n": n, "square": scale * n * n, "corners": [0, n, 2 * n]})


def toy_work_after_init(building_id: str, *, scale: int = 1) -> TaskOutcome:
    """toy_work, but only in a process whose worker_init (init_counter) ran exactly once."""
    calls = worker_state().get("init_calls")
    if calls != 1 or worker_state().get("init_pid") != os.getpid():
        raise RuntimeError(f"worker_init ran {calls} times in this process")
    return toy_work(building_id, scale=scale)


def never_fails(building_id: str) -> TaskOutcome:
    return TaskOutcome.done(building_id, {"n": _number(building_id), "retried": True})


def init_counter() -> None:
    state = worker_state()
    state["init_calls"] = state.get("init_calls", 0) + 1
    state["init_pid"] = os.getpid()


def report_init(building_id: str) -> TaskOutcome:
    state = worker_state()
    return TaskOutcome.done(
        building_id, {"pid": os.getpid(), "init_pid": state.get("init_pid"),
                      "init_calls": state.get("init_calls")}
    )


def failing_init() -> None:
    raise FileNotFoundError("detector weights missing: model.onnx")


def slow_work(building_id: str) -> TaskOutcome:
    time.sleep(0.05)
    return TaskOutcome.done(building_id, {"n": _number(building_id)})


class InterruptAfter:
    """Work that presses Ctrl-C on its k-th call (serial backend: state is in-process)."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.calls: list[str] = []

    def __call__(self, building_id: str) -> TaskOutcome:
        self.calls.append(building_id)
        if len(self.calls) == self.k:
            raise KeyboardInterrupt
        return toy_work(building_id)


# ----------------------------------------------------------------------------- helpers


def stored_view(store: ResultStore) -> dict:
    """{id: (status, reason, payload)}, dropping timings and tracebacks."""
    view = {}
    for o in store.iter_outcomes():
        payload = None if o.status == "failed" else o.payload
        view[o.building_id] = (o.status, o.reason, payload)
    return view


def assert_clean(root: Path) -> None:
    """Every file in the store is complete JSON; no temporary file is left."""
    for path in root.rglob("*"):
        if path.is_file():
            assert not path.name.startswith("."), f"leftover temp file {path}"
            json.loads(path.read_text())


def check_toy_summary(summary: BatchSummary, ids=IDS) -> None:
    expected = {bid: expected_outcome(bid) for bid in ids}
    for status in ("done", "skipped", "failed"):
        want = tuple(b for b in ids if expected[b][0] == status)
        assert summary.ids[status] == want
        assert summary.counts[status] == len(want)
    assert summary.reasons == {b: e[1] for b, e in expected.items() if e[0] != "done"}
    assert summary.total == len(ids)


@pytest.fixture(scope="module")
def serial_reference(tmp_path_factory):
    store = ResultStore(tmp_path_factory.mktemp("serial"))
    summary = run_batch(IDS, toy_work, store=store)
    return summary, stored_view(store)


# ------------------------------------------------------------------------------ tests


def test_serial_known_outcomes(serial_reference, tmp_path):
    summary, view = serial_reference
    check_toy_summary(summary)
    assert summary.counts == {"done": 8, "skipped": 3, "failed": 3}
    assert summary.processed == 14 and summary.resumed == () and not summary.ok
    assert summary.backend == "serial (1 worker)"
    assert view == {bid: expected_outcome(bid) for bid in IDS}
    assert summary.rate == pytest.approx(summary.processed / summary.wall_seconds)
    assert json.loads(json.dumps(summary.as_dict()))["counts"] == summary.counts


def test_failed_outcome_keeps_error_and_traceback(tmp_path):
    store = ResultStore(tmp_path)
    run_batch(IDS[:4], toy_work, store=store)
    failed = store.get(IDS[3])
    assert failed.status == "failed"
    assert failed.reason == f"ValueError: no walls in {IDS[3]}"
    assert failed.payload["error_type"] == "ValueError"
    assert any("toy_work" in line for line in failed.payload["traceback"])
    assert failed.seconds >= 0
    assert_clean(tmp_path)


def test_process_pool_gives_the_serial_outcomes(serial_reference, tmp_path):
    _, reference = serial_reference
    store = ResultStore(tmp_path)
    summary = run_batch(IDS, toy_work_after_init, store=store, workers=2, max_inflight=3,
                        worker_init=init_counter)
    check_toy_summary(summary)
    assert summary.backend == "process pool (2 workers)"
    assert stored_view(store) == reference
    assert_clean(tmp_path)


def test_dask_local_cluster_gives_the_serial_outcomes(serial_reference, tmp_path):
    pytest.importorskip("distributed")
    _, reference = serial_reference
    store = ResultStore(tmp_path)
    work = functools.partial(toy_work_after_init, scale=1)
    summary = run_batch(IDS, work, store=store, workers=2, scheduler="local-dask", chunk=2,
                        worker_init=init_counter)
    check_toy_summary(summary)
    assert summary.backend == "dask local cluster (2 threads)"
    assert stored_view(store) == reference
    assert_clean(tmp_path)


def test_dask_address_with_worker_init(tmp_path):
    distributed = pytest.importorskip("distributed")
    import logging

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None, silence_logs=logging.ERROR) as cluster:
        store = ResultStore(tmp_path)
        worker_state().pop("init_calls", None)
        summary = run_batch(IDS[:6], report_init, store=store, scheduler=cluster.scheduler_address,
                            worker_init=init_counter)
    assert summary.counts["done"] == 6
    payloads = [store.get(b).payload for b in IDS[:6]]
    # threaded workers share this process: one initialisation for the whole run
    assert {p["init_calls"] for p in payloads} == {1}
    assert {p["pid"] for p in payloads} == {os.getpid()}
    worker_state().pop("init_calls", None)
    worker_state().pop("init_pid", None)


def test_chunks_give_the_same_outcomes(serial_reference, tmp_path):
    _, reference = serial_reference
    store = ResultStore(tmp_path)
    summary = run_batch(IDS, toy_work, store=store, chunk=4)
    check_toy_summary(summary)
    assert stored_view(store) == reference


def test_worker_init_once_per_process(tmp_path):
    store = ResultStore(tmp_path)
    ids = [f"b{i:05d}" for i in range(16)]
    summary = run_batch(ids, report_init, store=store, workers=2, worker_init=init_counter)
    assert summary.counts["done"] == 16
    payloads = [store.get(b).payload for b in ids]
    assert all(p["init_calls"] == 1 for p in payloads)
    assert all(p["init_pid"] == p["pid"] for p in payloads)
    assert os.getpid() not in {p["pid"] for p in payloads}
    assert 1 <= len({p["pid"] for p in payloads}) <= 2


@pytest.mark.parametrize("workers", [1, 2])
def test_failing_worker_init_stops_the_batch(tmp_path, workers):
    with pytest.raises(WorkerInitError, match="FileNotFoundError: detector weights missing"):
        run_batch(IDS[:3], toy_work, store=ResultStore(tmp_path), workers=workers,
                  worker_init=failing_init)
    assert len(ResultStore(tmp_path)) == 0


def test_resume_skips_finished_and_retries_failed(tmp_path):
    store = ResultStore(tmp_path)
    first = run_batch(IDS, toy_work, store=store)
    failed = first.ids["failed"]
    assert len(failed) == 3
    finished_files = {store.path_for(b) for b in IDS if b not in failed}
    before = {p: p.stat().st_mtime_ns for p in finished_files}
    second = run_batch(IDS, never_fails, store=store)
    assert second.processed == 3
    assert set(second.resumed) == set(IDS) - set(failed)
    assert second.counts == {"done": 11, "skipped": 3, "failed": 0} and second.ok
    for bid in failed:
        assert store.get(bid).payload == {"n": _number(bid), "retried": True}
        assert bid not in second.reasons
    # finished files were not rewritten
    assert {p: p.stat().st_mtime_ns for p in finished_files} == before
    # the skipped ones keep their reason in the summary
    assert {b: second.reasons[b] for b in first.ids["skipped"]} == {
        b: "no panorama within 40 m" for b in first.ids["skipped"]}
    third = run_batch(IDS, never_fails, store=store, resume=False)
    assert third.processed == len(IDS) and third.resumed == ()
    assert third.counts == {"done": 14, "skipped": 0, "failed": 0}


def test_duplicates_run_once_and_bad_arguments(tmp_path):
    calls = []

    def work(bid):
        calls.append(bid)
        return TaskOutcome.done(bid)

    summary = run_batch(["a", "b", "a"], work, store=ResultStore(tmp_path))
    assert calls == ["a", "b"] and summary.total == 2
    with pytest.raises(InputError, match="non-empty string"):
        run_batch(["a", ""], work, store=ResultStore(tmp_path))
    with pytest.raises(InputError, match="not one string"):
        run_batch("abc", work, store=ResultStore(tmp_path))
    with pytest.raises(InputError, match="workers must be >= 1"):
        run_batch(["a"], work, store=ResultStore(tmp_path), workers=0)
    with pytest.raises(InputError, match="chunk must be >= 1"):
        run_batch(["a"], work, store=ResultStore(tmp_path), chunk=0)
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    with pytest.raises(OutputError, match="cannot create the result store"):
        run_batch(["a"], work, store=ResultStore(blocker / "out"))


def test_bad_returns_become_failures(tmp_path):
    def work(bid):
        if bid == "nan":
            return TaskOutcome.done(bid, {"frds": float("nan")})
        if bid == "object":
            return TaskOutcome.done(bid, {"detector": object()})
        if bid == "wrong-id":
            return TaskOutcome.done("someone-else")
        if bid == "not-outcome":
            return {"status": "done"}
        if bid == "no-reason":
            return TaskOutcome(bid, "skipped", None)
        return TaskOutcome.done(bid, {"frds": 0.91})

    ids = ["nan", "object", "wrong-id", "not-outcome", "no-reason", "fine"]
    summary = run_batch(ids, work, store=ResultStore(tmp_path))
    assert summary.ids["done"] == ("fine",)
    r = summary.reasons
    assert r["nan"].startswith("the result payload is not JSON-serialisable: Out of range float")
    assert r["object"] == "the result payload is not JSON-serialisable: object is not JSON-serialisable"
    assert r["wrong-id"] == "work returned the outcome of 'someone-else' when asked for 'wrong-id'"
    assert r["not-outcome"] == "work returned dict, not a TaskOutcome"
    assert r["no-reason"] == "InputError: a 'skipped' outcome ('no-reason') needs a reason"
    assert_clean(tmp_path)


def test_keyboard_interrupt_keeps_finished_work(tmp_path):
    store = ResultStore(tmp_path)
    out = io.StringIO()
    work = InterruptAfter(6)
    with pytest.raises(KeyboardInterrupt):
        run_batch(IDS, work, store=store, progress=PlainProgress(len(IDS), stream=out))
    assert sorted(o.building_id for o in store.iter_outcomes()) == sorted(IDS[:5])
    assert "stopped (KeyboardInterrupt): 5 result(s) of this run are stored" in out.getvalue()
    assert_clean(tmp_path)
    rerun = InterruptAfter(10_000)
    summary = run_batch(IDS, rerun, store=store)
    # the 5 finished ones are not redone; the failed one among them (IDS[3]) is retried
    assert rerun.calls == [IDS[3]] + IDS[5:]
    check_toy_summary(summary)


def test_killed_process_loses_nothing_finished(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO)!r})
        from facadex.pipeline.batch import run_batch
        from facadex.pipeline.store import ResultStore
        from tests.pipeline.test_batch import slow_work
        ids = [f"b{{i:05d}}" for i in range(200)]
        run_batch(ids, slow_work, store=ResultStore(sys.argv[1]))
    """)
    proc = subprocess.Popen([sys.executable, "-c", script, str(tmp_path)])
    buildings = tmp_path / "buildings"
    deadline = time.monotonic() + 30
    try:
        while time.monotonic() < deadline:
            if buildings.is_dir() and sum(1 for _ in buildings.glob("*.json")) >= 8:
                break
            time.sleep(0.02)
        else:
            pytest.fail("the child batch wrote nothing in 30 s")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    store = ResultStore(tmp_path)
    stored, unreadable = store.scan()
    assert unreadable == []
    k = len(stored)
    assert 8 <= k < 200
    assert all(s.status == "done" for s in stored.values())
    ids = [f"b{i:05d}" for i in range(200)]
    # serial work, writes overlapped by a few threads: what is stored is (nearly) a prefix
    assert set(stored) <= set(ids[: k + 8])
    calls = []

    def counting(bid):
        calls.append(bid)
        return TaskOutcome.done(bid, {"n": _number(bid)})

    summary = run_batch(ids, counting, store=store)
    assert calls == [b for b in ids if b not in stored]  # exactly the rest, nothing twice
    assert summary.counts["done"] == 200 and len(summary.resumed) == k
    assert_clean(tmp_path)


def test_worker_crash_fails_only_its_building(tmp_path):
    store = ResultStore(tmp_path)
    ids = [f"b{i:05d}" for i in range(10)] + ["crash-me"]
    summary = run_batch(ids, crash_on_request, store=store, workers=2)
    assert summary.ids["failed"] == ("crash-me",)
    assert summary.reasons["crash-me"].startswith("process pool: WorkerLostError: the worker process died")
    assert summary.counts["done"] == 10
    assert store.get("crash-me").payload["error_type"] == "WorkerLostError"


def crash_on_request(building_id: str) -> TaskOutcome:
    if building_id == "crash-me":
        os._exit(9)
    return TaskOutcome.done(building_id)


def test_manifest_mismatch_refused_then_no_resume_starts_over(tmp_path):
    store = ResultStore(tmp_path)
    config = {"detector": "default", "camera_model": "spherical"}
    run_batch(IDS[:5], toy_work, store=store, config=config)
    assert store.read_manifest() == config
    # same options: resumes
    assert run_batch(IDS[:5], toy_work, store=store, config=dict(config)).processed == 1
    changed = {**config, "detector": "classical"}
    with pytest.raises(ManifestMismatchError) as info:
        run_batch(IDS[:5], toy_work, store=store, config=changed)
    assert 'detector: "default" -> "classical"' in str(info.value)
    assert "use a new output folder, or run with --no-resume" in str(info.value)
    assert len(store) == 5  # nothing touched
    out = io.StringIO()
    summary = run_batch(IDS[:2], toy_work, store=store, config=changed, resume=False,
                        progress=PlainProgress(2, stream=out))
    assert "--no-resume: discarded 5 result(s) made with other options" in out.getvalue()
    assert summary.processed == 2 and len(store) == 2
    assert store.read_manifest() == changed


def test_plain_progress_lines_on_a_non_tty_stream(tmp_path):
    store = ResultStore(tmp_path)
    ids = IDS[:10]
    run_batch(ids[:4], toy_work, store=store)  # 4 finished earlier (one of them failed)
    out = io.StringIO()
    clock = itertools.count(100.0, 0.5)  # each reading: half a second later
    progress = PlainProgress(10, stream=out, every=3, clock=lambda: next(clock))
    summary = run_batch(ids, toy_work, store=store, progress=progress)
    assert summary.processed == 7 and len(summary.resumed) == 3
    assert out.getvalue().splitlines() == [
        "[facadex] resuming: 3 of 10 buildings already finished",
        # clock: start at 100.5, one update per 0.5 s; rate = processed / elapsed
        "[facadex] 6/10 buildings (60%), 2.0/s, ETA 2s, 1 skipped, 1 failed",
        "[facadex] 9/10 buildings (90%), 2.0/s, ETA 0s, 1 skipped, 2 failed",
        "[facadex] 10/10 buildings (100%), 2.0/s, ETA 0s, 2 skipped, 2 failed",
        "[facadex] processed 7 buildings in 4s (1.8/s): 3 done, 2 skipped, 2 failed",
    ]


def test_call_work_turns_exceptions_into_failures():
    outcome = call_work(toy_work, IDS[3])
    assert (outcome.status, outcome.reason) == ("failed", f"ValueError: no walls in {IDS[3]}")
    with pytest.raises(SystemExit):
        call_work(lambda b: sys.exit(2), "x")
    ok = call_work(toy_work, IDS[0])
    assert ok.status == "done" and ok.seconds >= 0


def test_task_outcome_validation():
    with pytest.raises(InputError, match="must be one of done, skipped, failed"):
        TaskOutcome("a", "ok")
    with pytest.raises(InputError, match="needs a reason"):
        TaskOutcome.failed("a", "  ")
    with pytest.raises(InputError, match="payload of 'a' must be a dict"):
        TaskOutcome("a", "done", None, [1])
    with pytest.raises(InputError, match="finite and >= 0"):
        TaskOutcome.done("a", seconds=-1.0)
    with pytest.raises(InputError, match="not a facadex building outcome"):
        TaskOutcome.from_json('{"building_id": "a", "status": "done"}')


class _FakeTerminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_rich_bar_on_a_terminal(tmp_path, monkeypatch):
    from facadex.pipeline.progress import RichProgress, make_progress

    # rich reads these: pin a plain colour terminal whatever the test machine has
    monkeypatch.setenv("TERM", "xterm-256color")
    monkeypatch.setenv("COLUMNS", "120")
    for name in ("NO_COLOR", "FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE"):
        monkeypatch.delenv(name, raising=False)

    out = _FakeTerminal()
    progress = make_progress(len(IDS), stream=out)
    assert isinstance(progress, RichProgress)
    run_batch(IDS, toy_work, store=ResultStore(tmp_path), progress=progress)
    text = out.getvalue()
    assert "\x1b[" in text  # live bar drawn with terminal control codes
    assert "14/14" in text and "100%" in text and "3 skipped, 3 failed" in text
    assert "[facadex] processed 14 buildings in " in text.rstrip().splitlines()[-1]
    assert text.rstrip().endswith(": 8 done, 3 skipped, 3 failed")
    assert isinstance(make_progress(3, stream=io.StringIO()), PlainProgress)
    assert isinstance(make_progress(3, stream=out, plain=True), PlainProgress)


def test_unpicklable_work_is_a_clear_error_for_the_pool(tmp_path):
    def local_work(bid):  # a local function cannot be pickled by reference
        return TaskOutcome.done(bid)

    with pytest.raises(InputError, match="work function must be picklable to run in a process pool"):
        run_batch(["a", "b"], local_work, store=ResultStore(tmp_path), workers=2)
    assert len(ResultStore(tmp_path)) == 0
    # the same function is fine in-process
    assert run_batch(["a", "b"], local_work, store=ResultStore(tmp_path)).counts["done"] == 2


class RecordingBackend(SerialBackend):
    def __init__(self) -> None:
        self.closed = 0
        self.items: list = []

    def map_unordered(self, fn, items):
        for item in items:
            self.items.append(item)
            yield from super().map_unordered(fn, [item])

    def close(self) -> None:
        self.closed += 1


def test_explicit_backend_is_used_and_closed(tmp_path):
    backend = RecordingBackend()
    summary = run_batch(IDS[:5], toy_work, store=ResultStore(tmp_path), backend=backend, chunk=2)
    assert backend.items == [tuple(IDS[0:2]), tuple(IDS[2:4]), (IDS[4],)]
    assert backend.closed == 1 and summary.backend == "serial (1 worker)"
    idle = RecordingBackend()  # nothing left to run: still closed
    assert run_batch(IDS[:5], toy_work, store=ResultStore(tmp_path), backend=idle).processed == 1
    assert idle.closed == 1 and idle.items == [(IDS[3],)]  # only the failed one is retried
    done = RecordingBackend()
    run_batch(IDS[:3], toy_work, store=ResultStore(tmp_path), backend=done)
    assert done.closed == 1 and done.items == []


def init_with_cache() -> None:
    from facadex.pipeline.schedulers import worker_cache

    worker_cache("test-init-cache", max_items=4).put("warm", os.getpid())


def use_init_cache(building_id: str) -> TaskOutcome:
    from facadex.pipeline.schedulers import worker_cache

    cache = worker_cache("test-init-cache", max_items=4)
    return TaskOutcome.done(building_id, {"warm": cache.get("warm") == os.getpid()})


@pytest.mark.parametrize("workers", [1, 2])
def test_worker_init_may_create_worker_caches(tmp_path, workers):
    # the initialiser runs under the init lock; the caches must not need that same lock
    import threading

    result = {}

    def run():
        result["summary"] = run_batch(IDS[:4], use_init_cache, store=ResultStore(tmp_path),
                                      workers=workers, worker_init=init_with_cache)

    try:
        thread = threading.Thread(target=run, daemon=True)  # a deadlock fails, not hangs
        thread.start()
        thread.join(timeout=60)
        assert not thread.is_alive(), "run_batch deadlocked in worker_init"
        assert result["summary"].counts["done"] == 4
        assert all(o.payload["warm"] for o in ResultStore(tmp_path).iter_outcomes())
    finally:
        worker_state().pop("test-init-cache", None)


def big_payload(building_id: str) -> TaskOutcome:
    return TaskOutcome.done(building_id, {"mask": "x" * 200_000})


def _peak_bytes(n: int, root: Path) -> int:
    import tracemalloc

    ids = [f"b{i:05d}" for i in range(n)]
    tracemalloc.start()
    try:
        summary = run_batch(ids, big_payload, store=ResultStore(root))
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        assert summary.counts["done"] == n


def test_payloads_stream_to_the_store_not_memory(tmp_path):
    # 200 kB payloads; the write queue holds at most 16 of them (about 3.2 MB of text)
    peak_150 = _peak_bytes(150, tmp_path / "a")  # 30 MB of payload in all
    peak_300 = _peak_bytes(300, tmp_path / "b")  # 60 MB
    assert peak_150 < 8_000_000, f"peak {peak_150 / 1e6:.1f} MB"
    assert peak_300 < 1.3 * peak_150 + 1_000_000, (peak_150, peak_300)  # flat, not doubling
    assert len(ResultStore(tmp_path / "b").get("b00299").payload["mask"]) == 200_000


class FailingStore(ResultStore):
    """A store whose disk fills up at the n-th write."""

    def __init__(self, root, fail_at: int) -> None:
        super().__init__(root)
        self.fail_at = fail_at
        self.writes = 0

    def put_json(self, building_id, text):
        self.writes += 1
        if self.writes == self.fail_at:
            raise OutputError(f"cannot write {self.path_for(building_id)}: No space left on device")
        return super().put_json(building_id, text)


def test_store_write_error_stops_the_batch_and_keeps_the_rest(tmp_path):
    store = FailingStore(tmp_path, fail_at=4)
    ids = [f"b{i:05d}" for i in range(40)]
    out = io.StringIO()
    with pytest.raises(OutputError, match="No space left on device"):
        run_batch(ids, never_fails, store=store, progress=PlainProgress(40, stream=out))
    kept = ResultStore(tmp_path).statuses()
    assert 3 <= len(kept) < 40 and ids[3] not in kept
    assert "stopped (OutputError: cannot write" in out.getvalue()
    assert f"{len(kept)} result(s) of this run are stored" in out.getvalue()
    assert_clean(tmp_path)
    summary = run_batch(ids, never_fails, store=ResultStore(tmp_path))
    assert summary.processed == 40 - len(kept) and summary.counts["done"] == 40


def bulky_work(building_id: str) -> TaskOutcome:
    n = _number(building_id)
    payload = {"n": n, "bulk": list(range(n % 5))} if n % 2 else {"n": n}
    return TaskOutcome.done(building_id, payload)


@pytest.mark.parametrize("workers", [1, 2])
def test_detached_members_travel_and_are_stored_apart(tmp_path, workers):
    store = ResultStore(tmp_path / "r")
    summary = run_batch(IDS, bulky_work, store=store, workers=workers, detach=("bulk",), chunk=3)
    assert summary.counts == {"done": len(IDS), "skipped": 0, "failed": 0}
    for bid in IDS:
        assert store.get(bid) == TaskOutcome(bid, "done", None, bulky_work(bid).payload, store.get(bid).seconds)
        assert store.get(bid, detached=False).payload == {"n": _number(bid)}
        # only the buildings that had the member have a detached file
        assert store.detached_path_for(bid).exists() == ("bulk" in bulky_work(bid).payload)
