"""The ``reconstruct`` action: city model + panoramas in, LOD3 + tables + report out.

Outputs for ``--out OUT.city.json`` (or ``.city.jsonl``)::

    OUT.city.json            LOD3 CityJSON 2.0 (CityJSONSeq for .city.jsonl)
    OUT.openings.csv         one row per opening
    OUT.openings.geojson     the same, 3D polygons in the model CRS
    OUT.summary.json         run summary + a status per building
    OUT.work/                the prepared job and one result file per building (resume)
    REPORT/index.html        with --report REPORT

Every file is written atomically; a building's result is stored the moment it is done,
so a killed run loses nothing finished and a rerun (resume) skips it.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from facadex import __version__
from facadex.citymodel.lod3 import write_lod3
from facadex.citymodel.reader import load_city_model
from facadex.detect import get_detector
from facadex.detect.onnx_backend import DEFAULT_MODEL
from facadex.errors import InputError, OutputError
from facadex.fileio import atomic_write_text, fetched_once
from facadex.panorama.metadata import read_panorama_table
from facadex.pipeline.batch import run_batch
from facadex.pipeline.job import (
    LOD3_CUT_KEY,
    BuildingWorker,
    PreparedJob,
    ReconstructOptions,
    opening_from_dict,
    prepare_job,
    save_job_shards,
    spatial_order,
)
from facadex.pipeline.report import tile_map_of, write_report
from facadex.pipeline.schedulers import SerialBackend, default_workers, make_backend
from facadex.pipeline.store import ResultStore, input_fingerprint
from facadex.pipeline.tables import write_openings_tables

CITYJSON_SUFFIXES = (".city.json", ".json")
CITYJSONSEQ_SUFFIXES = (".city.jsonl", ".jsonl")
#: Most buildings sent to a worker as one task (neighbours, sharing their panoramas).
MAX_CHUNK = 8
#: What a pool's workers import as they start (the pose fits', view selection's and
#: buildings' code).
WORKER_PRELOAD = ("facadex.pipeline.job",)


@dataclass(frozen=True)
class RunOutputs:
    """Paths written by :func:`reconstruct` and the run summary."""

    city_model: Path
    openings_csv: Path
    openings_geojson: Path
    summary_json: Path
    work_dir: Path
    report: Path | None
    summary: dict


def output_stem(out: Path) -> Path:
    """``a/b.city.json`` → ``a/b``: where the side files go."""
    name = out.name
    for suf in CITYJSONSEQ_SUFFIXES + CITYJSON_SUFFIXES:
        if name.endswith(suf):
            return out.with_name(name[: -len(suf)])
    raise InputError(f"--out must end in .city.json, .json, .city.jsonl or .jsonl; got {out.name}")


def check_writable(folder: Path) -> None:
    """Fail before any work when the output folder cannot be written."""
    probe = folder
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK):
        raise OutputError(f"cannot write to {folder}: {'not a folder' if not probe.is_dir() else 'permission denied'}")


def reconstruct(city_model_path, panoramas_path, out_path, *, images_dir=None, options=ReconstructOptions(),
                building_ids=None, workers: int | None = 1, scheduler: str | None = None, resume: bool = True,
                report_dir=None, progress=None) -> RunOutputs:
    """Run the whole pipeline (see the module docstring).

    ``workers`` local processes (``None``: the cores this process may use,
    :func:`~facadex.pipeline.schedulers.default_workers`, the CLI's default), or the Dask
    ``scheduler``, run both the pose fits of the preparation and the buildings, on one
    backend (one Dask cluster: its workers keep what they decoded for the pose fits).

    Missing folders above ``out_path`` and ``report_dir`` are created (scripts build run
    trees this way); the ``facadex reconstruct`` command refuses them instead, so that a
    mistyped ``--out`` is not silently made. An existing path that cannot be written is an
    :class:`~facadex.errors.OutputError` before any work.
    """

    t0 = time.perf_counter()
    out_path = Path(out_path)
    stem = output_stem(out_path)
    check_writable(out_path.parent)
    if report_dir is not None:
        check_writable(Path(report_dir))
    check_detector(options.detector)  # a bad --detector fails here, before any work
    work_dir = stem.with_name(stem.name + ".work")
    store = ResultStore(work_dir / "results")
    # what the results depend on: options and the inputs' content (not where they lie)
    clock = ClientClock()
    detector_model = detector_fingerprint(options.detector)  # read once here only: not kept
    with fetched_once():  # an input at a URL is fetched once, for its fingerprint and its parse
        config = {"options": options.as_dict(), "city_model": input_fingerprint(city_model_path),
                  "panoramas": input_fingerprint(panoramas_path), "facadex": __version__,
                  "detector_model": detector_model,
                  "images": str(Path(images_dir).resolve()) if images_dir else None,
                  "report": str(Path(report_dir).resolve()) if report_dir else None}
        if resume:
            store.check_manifest(config)  # changed options are refused before the preparation, not after
        model = load_city_model(city_model_path)
        table = read_panorama_table(panoramas_path, images_dir=images_dir)
    clock.lap("read")
    if progress is not None:
        for line in table.describe().splitlines():
            progress.note(line)
    workers = default_workers() if workers is None else int(workers)
    # a pool's workers start now, without waiting, and get the per-building code imported
    # (~1.4 s of CPU: once, by the forkserver) while this process extracts the façades and
    # places the panoramas; after the inputs are read, so that a file that cannot be read
    # fails at once rather than after the pool has come up
    backend = make_backend(workers, scheduler, preload=WORKER_PRELOAD)
    try:
        backend.start()
        clock.lap("start_backend")
        t_prep = time.perf_counter()
        job = prepare_job(model, table, options, building_ids=building_ids, report_dir=report_dir,
                          backend=backend, mesh_path=work_dir / "mesh.npz")
        t_prep = time.perf_counter() - t_prep
        clock.lap("prepare")
        if progress is not None:
            for line in job.notes:
                progress.note(line)
        order = spatial_order(job.facades, job.facades_by_building)
        # each worker loads only the shards of the buildings it runs: its memory does not
        # grow with the district
        job_path = save_job_shards(job, order, work_dir / "job", model=model)
        clock.lap("save_job")
        # consecutive buildings (neighbours in spatial order, sharing panoramas) go to one
        # worker, so two workers rarely decode the same panorama; small enough to balance
        # the workers and to lose little when a run is killed (a chunk is stored whole);
        # one by one only in this process (a one-thread Dask cluster pays per task too)
        chunk = 1 if isinstance(backend, SerialBackend) else max(1, min(MAX_CHUNK, len(order) // (4 * backend.workers)))
        summary = run_batch(dispatch_order(order, chunk, backend.workers), BuildingWorker(job_path), store=store,
                            backend=backend, chunk=chunk, detach=(LOD3_CUT_KEY,),
                            resume=resume, progress=progress, config=config)
        clock.lap("batch")
    finally:
        backend.close()
    return write_outputs(model, job, store, order, out_path, summary=summary.as_dict(),
                         seconds={"prepare": round(t_prep, 3), "total": round(time.perf_counter() - t0, 3),
                                  "prepare_stages": job.prepare_seconds},
                         report_dir=report_dir, work_dir=work_dir, table_notes=table.describe(), clock=clock)


class ClientClock:
    """Wall and CPU seconds of the client's own stages (this process, every thread of it).

    The CPU figure is the process's: with a ``local-dask`` cluster it includes the
    scheduler, which runs in this process; the workers' CPU is not in it. What the
    summary's ``seconds.client`` holds, so that the serial part of a run (Amdahl's) can be
    read without an idle machine.
    """

    def __init__(self):
        self.laps: dict[str, dict[str, float]] = {}
        self._t = (time.perf_counter(), time.process_time())

    def lap(self, name: str) -> None:
        t = (time.perf_counter(), time.process_time())
        self.laps[name] = {"wall": round(t[0] - self._t[0], 3), "cpu": round(t[1] - self._t[1], 3)}
        self._t = t


def dispatch_order(order: list[str], chunk: int, workers: int) -> list[str]:
    """``order`` with its chunks interleaved from ``workers`` contiguous stretches.

    Chunks of consecutive buildings go to whichever worker is free; sent in spatial order,
    neighbouring chunks (sharing panoramas) land on alternate workers and each decodes
    the same panoramas. Sent one chunk from each of ``workers`` stretches in turn, a
    worker tends to get the chunk that follows its last one (on the 40-building street,
    2 workers: 37 decodes of its 30 panoramas instead of 53, in a simulation with random
    task times). The chunks themselves are unchanged; a short last chunk stays last.

    >>> dispatch_order(list("abcdefgh"), 2, 2)
    ['a', 'b', 'e', 'f', 'c', 'd', 'g', 'h']
    >>> dispatch_order(list("abcdefg"), 2, 2)
    ['a', 'b', 'e', 'f', 'c', 'd', 'g']
    """
    if workers <= 1 or chunk < 1:
        return list(order)
    chunks = [order[i:i + chunk] for i in range(0, len(order), chunk)]
    tail = [chunks.pop()] if chunks and len(chunks[-1]) < chunk else []
    per = -(-len(chunks) // workers)
    stretches = [chunks[i * per:(i + 1) * per] for i in range(workers)]
    out: list[str] = []
    for i in range(per):
        for stretch in stretches:
            if i < len(stretch):
                out += stretch[i]
    for c in tail:
        out += c
    return out


def check_detector(spec: str) -> None:
    """Load the detector once here so that a bad spec or a missing model is one clear error."""
    if spec == "oracle":
        return

    get_detector(spec)


def detector_fingerprint(spec: str) -> dict | None:
    """The weights behind a detector spec (so that resuming never mixes two models)."""
    if spec == "default":
        return input_fingerprint(DEFAULT_MODEL)
    if spec.startswith("onnx:"):
        return input_fingerprint(spec[len("onnx:"):])
    return None


def collect(job: PreparedJob, store, building_ids) -> tuple[list, list[dict]]:
    """Openings and stored outcomes of the given buildings, without their LOD3 cut records
    (the bulk of a result, read back one building at a time by :func:`stored_cuts`)."""
    openings, outcomes = [], []
    for b in building_ids:
        oc = store.get(b, detached=False)  # the cut is stored apart (run_batch(detach=))
        if oc is None:
            continue
        d = oc.as_dict()
        if d.get("payload") and LOD3_CUT_KEY in d["payload"]:
            d["payload"] = {k: v for k, v in d["payload"].items() if k != LOD3_CUT_KEY}
        outcomes.append(d)
        for f in (oc.payload or {}).get("facades", []):
            for o in f.get("openings", []):
                openings.append(opening_from_dict(f["facade_id"], o))
    return openings, outcomes


def stored_cuts(store):
    """Building id → the LOD3 cut records its worker made (:func:`~facadex.pipeline.job.with_lod3_cut`),
    read from ``store`` when the LOD3 writer gets to the building (``precut_of``)."""

    def cuts_of(building_id: str) -> dict:  # only the detached file: the outcome was read by collect
        return store.detached(building_id).get(LOD3_CUT_KEY) or {}

    return cuts_of


def write_outputs(model, job: PreparedJob, store, building_ids, out_path: Path, *, summary: dict, seconds: dict,
                  report_dir=None, work_dir=None, table_notes: str = "", clock: ClientClock | None = None
                  ) -> RunOutputs:
    """The LOD3 model, the openings tables, the summary (and the report) from the stored results.

    ``clock``, when given, gets a lap per step (``collect``, ``lod3``, ``tables``); its laps
    go into the summary as ``seconds.client``, and the summary's own write and the report's
    are added to the returned summary after the file is written.
    """
    clock = clock or ClientClock()
    stem = output_stem(out_path)
    openings, outcomes = collect(job, store, building_ids)
    clock.lap("collect")
    panos = sorted({o.panorama_id for o in openings if o.panorama_id})
    dates = sorted({o.captured_at for o in openings if o.captured_at})
    # each object's provenance names its own panoramas (``panorama_ids``); the run's whole
    # list goes to the summary only: in every object it made the file grow as buildings ×
    # panoramas (13.8 kB a building at 1,000 buildings and 775 panoramas)
    provenance = {"camera_model": job.options.camera_model, "detector": job.options.detector,
                  "px_per_m": job.options.px_per_m}
    # only façades that were seen get LOD3 openings and a WWR; the others stay as they were
    seen = {f["facade_id"] for oc in outcomes for f in (oc.get("payload") or {}).get("facades", [])
            if f.get("status") == "done"}
    facades = list(job.facades.values())
    # the per-façade agreement of its views and confidence, on its LOD3 wall surface
    quality = {f["facade_id"]: {k: v for k, v in (("facadex_agreement", f.get("agreement")),
                                                   ("facadex_confidence", f.get("confidence"))) if v is not None}
               for oc in outcomes for f in (oc.get("payload") or {}).get("facades", []) if f.get("status") == "done"}
    # each building's walls as its worker cut them (job.with_lod3_cut): placed on the
    # shared vertex list here, not cut again; read back building by building as the
    # writer streams the model, so they are never all in memory
    city = write_lod3(model, [f for f in facades if f.facade_id in seen], openings, out_path, provenance=provenance,
                      facade_attributes=quality, precut_of=stored_cuts(store))
    clock.lap("lod3")
    # one building's rows at a time (its openings are consecutive in ``openings``)
    by_building = itertools.groupby(openings, key=lambda o: job.facades[o.facade_id].building_id)
    csv_path, gj_path = write_openings_tables((group for _, group in by_building), job.facades, model.origin,
                                              model.crs, stem.with_name(stem.name + ".openings.csv"),
                                              stem.with_name(stem.name + ".openings.geojson"))
    clock.lap("tables")
    timings: dict[str, float] = {}
    cpu: dict[str, float] = {}
    for oc in outcomes:
        for k, v in (oc.get("payload") or {}).get("timings", {}).items():
            timings[k] = timings.get(k, 0.0) + v
        for k, v in (oc.get("payload") or {}).get("cpu_timings", {}).items():
            cpu[k] = cpu.get(k, 0.0) + v
    n_done = sum(1 for oc in outcomes if oc["status"] == "done")
    full = {
        "facadex": __version__,
        "inputs": {"panorama_table": table_notes.splitlines(), "notes": list(job.notes)},
        "options": job.options.as_dict(),
        "batch": summary,
        "seconds": {**seconds, "client": dict(clock.laps)},
        "stage_seconds_total": {k: round(v, 3) for k, v in sorted(timings.items())},
        "stage_cpu_seconds_total": {k: round(v, 3) for k, v in sorted(cpu.items())},
        "panoramas_used": {"ids": panos, "captured": dates},
        "counts": {"buildings": len(outcomes), "buildings_done": n_done, "facades": len(facades),
                   "openings": len(openings), "windows": sum(o.kind == "window" for o in openings),
                   "doors": sum(o.kind == "door" for o in openings)},
        "buildings": [{"building_id": oc["building_id"], "status": oc["status"], "reason": oc.get("reason"),
                       "facades": [{k: f.get(k) for k in ("facade_id", "status", "reason", "area_m2", "wwr", "n_windows", "n_doors", "agreement", "confidence", "views")}
                                   for f in (oc.get("payload") or {}).get("facades", [])]}
                      for oc in outcomes],
    }
    summary_path = atomic_write_text(stem.with_name(stem.name + ".summary.json"), json.dumps(full, indent=1))
    report = None
    if report_dir is not None:
        report = write_report(report_dir, {"camera model": job.options.camera_model, "detector": job.options.detector},
                              outcomes, files={"LOD3 model": city.name, "openings table": f"{csv_path.name}, {gj_path.name}",
                                               "summary": summary_path.name},
                              tile_map=tile_map_of(model, job.facades, job.panoramas), model_path=city)
    clock.lap("summary_report")
    full["seconds"]["client"] = dict(clock.laps)
    return RunOutputs(city, csv_path, gj_path, summary_path, Path(work_dir) if work_dir else stem, report, full)
