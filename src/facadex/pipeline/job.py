"""One building as a pure step.

:func:`prepare_job` does the work that needs the whole model once (façades, the ray
caster over every building, panorama placement, view selection — all fast) and gives a
:class:`PreparedJob`, small enough to pickle. :func:`process_building` then takes one
building id and returns a :class:`~facadex.pipeline.batch.TaskOutcome` whose payload holds
its openings and a status per façade: decode (cached per worker), rectify, detect,
openings in (u, v), regularise, fuse views, score. It reads the job and the images and
writes nothing but the report pictures (when asked), so a building can run anywhere and
be rerun at will.
"""

from __future__ import annotations

import pickle
import re
import time
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from facadex.citymodel.facade import Facade
from facadex.errors import FacadexError, ImageError, InputError
from facadex.pipeline.batch import TaskOutcome
from facadex.pipeline.schedulers import worker_cache, worker_state
from facadex.reconstruct.fusion import ViewOpenings, fuse_views
from facadex.reconstruct.opening import Opening
from facadex.reconstruct.regularise import RegulariseOptions, regularise

CameraModel = Literal["spherical", "paper"]
LABELS_SUFFIX = ".labels.npz"


@dataclass(frozen=True)
class ReconstructOptions:
    """What shapes the results (all of it goes into the run's manifest).

    Attributes
    ----------
    detector : str
        ``default``, ``classical``, ``onnx:PATH`` or ``oracle`` (reads ``<image>.labels.npz``
        truth beside each panorama; for tests and benchmarks).
    camera_model : {"spherical", "paper"}
        The exact camera (rectification) or the paper's estimated pinhole camera (baseline).
    px_per_m : float
        Rectified ground resolution.
    max_distance_m, max_angle_deg, min_visible_fraction, max_views
        View selection (see :mod:`facadex.reconstruct.views`).
    lod : str or None
        Source LOD (default: 2.2 > 1.3 > 1.2 > best present).
    camera_height_m : float or None
        Camera height above local ground when the table gives no elevation.
    decode_margin : float
        Decode panoramas so that the source has at least ``decode_margin`` × the rectified
        pixel density on the façade (JPEG DCT scaling picks the power of two).
    """

    detector: str = "default"
    camera_model: CameraModel = "spherical"
    px_per_m: float = 20.0
    max_distance_m: float = 60.0
    max_angle_deg: float = 75.0
    min_visible_fraction: float = 0.3
    max_views: int = 2
    lod: str | None = None
    camera_height_m: float | None = None
    decode_margin: float = 1.5

    def __post_init__(self):
        if self.camera_model not in ("spherical", "paper"):
            raise InputError(f"camera model must be 'spherical' or 'paper'; got {self.camera_model!r}")
        if not self.px_per_m > 0:
            raise InputError(f"px_per_m must be positive; got {self.px_per_m}")

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class PreparedJob:
    """Everything a worker needs for any building (pickled once per run)."""

    options: ReconstructOptions
    facades: dict[str, Facade]
    facades_by_building: dict[str, tuple[str, ...]]
    mesh_triangles: np.ndarray
    mesh_ids: np.ndarray
    mesh_building_ids: tuple[str, ...]
    panoramas: dict  # image_id -> PlacedPanorama
    native_widths: dict  # image_id -> int
    decode_widths: dict  # image_id -> int, the width each panorama is decoded at
    views: dict  # facade_id -> list[ViewCandidate]
    rejections: dict  # facade_id -> reason
    report_dir: str | None = None
    notes: tuple[str, ...] = field(default=())


def labels_path(image_path: Path) -> Path:
    """Where the oracle detector finds the truth labels of a panorama."""
    image_path = Path(image_path)
    return image_path.with_name(image_path.stem + LABELS_SUFFIX)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


# ----------------------------------------------------------------------------- preparation


def spatial_order(facades: dict[str, Facade], by_building: dict[str, tuple[str, ...]], cell_m: float = 150.0) -> list[str]:
    """Buildings ordered cell by cell so that neighbours (sharing panoramas) run together."""
    keys = {}
    for b, fids in by_building.items():
        c = np.mean([facades[f].centroid_local for f in fids], axis=0)
        keys[b] = (int(c[0] // cell_m), int(c[1] // cell_m), float(c[0]), b)
    return sorted(by_building, key=lambda b: keys[b])


def prepare_job(model, table, options: ReconstructOptions, *, building_ids=None, report_dir=None) -> PreparedJob:
    """Façades, ray caster, placed panoramas and chosen views for a whole run."""
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.mesh import building_triangles
    from facadex.geometry.raycast import RayCaster
    from facadex.panorama.decode import check_equirectangular_size, read_panorama_size
    from facadex.panorama.placement import place_panoramas
    from facadex.reconstruct.views import select_views

    all_facades = extract_facades(model, lod=options.lod)
    wanted = set(building_ids) if building_ids else None
    if wanted is not None:
        known = {f.building_id for f in all_facades}
        missing = sorted(wanted - known)
        if missing:
            raise InputError(f"buildings not found (or without walls) in the model: {', '.join(missing[:5])}"
                             + (" …" if len(missing) > 5 else ""))
    facades = [f for f in all_facades if wanted is None or f.building_id in wanted]
    by_building: dict[str, list[str]] = defaultdict(list)
    for f in facades:
        by_building[f.building_id].append(f.facade_id)
    mesh = building_triangles(model, lod=options.lod)
    caster = RayCaster.from_building_mesh(mesh)
    records = list(table.records)
    notes: list[str] = []
    placed = place_panoramas(records, crs=model.crs, origin=model.origin, facades=all_facades,
                             default_camera_height_m=options.camera_height_m, skip_unplaceable=True)
    placed_ids = {p.image_id for p in placed}
    far = [r.image_id for r in records if r.image_id not in placed_ids]
    if far:
        notes.append(f"{len(far)} panoramas left out: no elevation given and no building within reach to "
                     f"stand on ({', '.join(far[:3])}{' …' if len(far) > 3 else ''})")
    widths, usable = {}, []
    for p in placed:
        try:  # a bad image costs its own views only, never the run
            w, h = read_panorama_size(p.record.image_path)
            check_equirectangular_size(w, h, p.record.image_path)
        except ImageError as exc:
            notes.append(f"panorama {p.image_id} left out: {exc}")
            continue
        widths[p.image_id] = w
        usable.append(p)
    placed = usable
    if not placed:
        raise InputError("no usable panorama: " + ("; ".join(notes) if notes else "the table is empty"))
    selection = select_views(facades, placed, caster, max_distance_m=options.max_distance_m,
                             max_angle_deg=options.max_angle_deg,
                             min_visible_fraction=options.min_visible_fraction,
                             max_views=options.max_views, widths=widths, px_per_m=options.px_per_m,
                             building_ids=mesh.building_ids)
    # one decode width per panorama, the finest any façade that uses it needs: each worker
    # then decodes a panorama once, whichever building asks first
    decode_widths: dict[str, int] = {}
    for cands in selection.chosen.values():
        for c in cands:
            w = decode_width(widths[c.image_id], c.m_per_px, options.px_per_m, options.decode_margin)
            decode_widths[c.image_id] = max(w, decode_widths.get(c.image_id, 0))
    return PreparedJob(
        options=options,
        facades={f.facade_id: f for f in facades},
        facades_by_building={b: tuple(v) for b, v in by_building.items()},
        mesh_triangles=mesh.triangles,
        mesh_ids=mesh.building_index,
        mesh_building_ids=tuple(mesh.building_ids),
        panoramas={p.image_id: p for p in placed},
        native_widths=widths,
        decode_widths=decode_widths,
        views={k: list(v) for k, v in selection.chosen.items()},
        rejections=dict(selection.rejections),
        report_dir=str(report_dir) if report_dir else None,
        notes=tuple(notes),
    )


def save_job(job: PreparedJob, path: Path) -> Path:
    from facadex.fileio import atomic_write_bytes

    return atomic_write_bytes(path, pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))


# ----------------------------------------------------------------------------- per worker


def _worker_job(job_path: str) -> PreparedJob:
    """The job at ``job_path``, loaded once per worker and per version of the file.

    The key holds the file's mtime and size: a later run that rewrites the job at the
    same path (other buildings or options) is never served the earlier one.
    """
    import os

    st = os.stat(job_path)
    state = worker_state()
    key = ("facadex-job", job_path, st.st_mtime_ns, st.st_size)
    if key not in state:
        for old in [k for k in state if isinstance(k, tuple) and k[:2] == ("facadex-job", job_path)]:
            del state[old]
        with open(job_path, "rb") as fh:
            state[key] = pickle.load(fh)
    return state[key]


def _raycaster(job: PreparedJob):
    from facadex.geometry.raycast import RayCaster

    state = worker_state()
    held = state.get("facadex-raycaster")
    if held is None or held[0] is not job:  # one caster, for the job this worker runs now
        held = (job, RayCaster(job.mesh_triangles, job.mesh_ids))
        state["facadex-raycaster"] = held
    return held[1]


def _detector(spec: str):
    state = worker_state()
    key = ("facadex-detector", spec)
    if key not in state:
        if spec == "oracle":
            from facadex.detect.oracle import OracleDetector

            state[key] = OracleDetector()
        else:
            from facadex.detect import get_detector

            state[key] = get_detector(spec)
    return state[key]


def _decoded(path: Path, min_width: int):
    """Decoded panorama + its usable mask, cached per worker (bounded by bytes)."""
    from facadex.panorama.decode import decode_panorama
    from facadex.panorama.validity import usable_mask

    cache = worker_cache("facadex-panoramas", max_items=64, max_bytes=768 * 2**20,
                         sizeof=lambda v: v[0].nbytes + v[1].nbytes)
    key = (str(path), int(min_width))
    hit = cache.get(key)
    if hit is None:
        img = decode_panorama(path, min_width=min_width)
        hit = (img, usable_mask(img))
        cache.put(key, hit)
    return hit


def _labels(path: Path):
    lp = labels_path(path)
    if not lp.exists():
        raise InputError(f"the oracle detector needs truth labels at {lp}")
    cache = worker_cache("facadex-labels", max_items=8)
    hit = cache.get(str(lp))
    if hit is None:
        with np.load(lp) as z:
            hit = (z["instance_ids"], z["classes"])
        cache.put(str(lp), hit)
    return hit


def decode_width(native_width: int, m_per_px_native: float, px_per_m: float, margin: float) -> int:
    """Smallest width whose density on the façade is ``margin`` × the rectified one.

    >>> decode_width(8000, 0.01, 20.0, 1.5)   # 100 px/m natively, 30 px/m needed
    2400
    """
    need = round(native_width * min(1.0, m_per_px_native * px_per_m * margin), 6)
    return int(min(native_width, max(512, np.ceil(need))))


class BuildingWorker:
    """Picklable ``work(building_id)`` for :func:`facadex.pipeline.batch.run_batch`."""

    def __init__(self, job_path: str | Path):
        self.job_path = str(job_path)

    def __call__(self, building_id: str) -> TaskOutcome:
        return process_building(building_id, _worker_job(self.job_path))


# ----------------------------------------------------------------------------- the step


@dataclass
class _Timer:
    seconds: dict = field(default_factory=lambda: defaultdict(float))

    def add(self, stage: str, t0: float) -> float:
        t = time.perf_counter()
        self.seconds[stage] += t - t0
        return t


def _detections_to_openings(dets, rect, facade_id, pano_id, captured_at) -> list[Opening]:
    out = []
    for d in dets:
        uv = rect.px_to_uv(np.asarray(d.polygon_px, float))
        x, y = uv[:, 0], uv[:, 1]
        if np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) < 0:  # image y points down
            uv = uv[::-1].copy()
        out.append(Opening(facade_id, d.kind, uv, float(d.score), pano_id, captured_at))
    return out


def _rasterise(openings: list[Opening], rect) -> np.ndarray:
    import cv2

    mask = np.zeros(rect.valid.shape, np.uint8)
    for o in openings:
        px = rect.uv_to_px(o.polygon_uv) + 0.5  # pixel edges → cv2's pixel-centre grid
        cv2.fillPoly(mask, [np.round(px * 8).astype(np.int32)], 1, shift=3)
    return mask.astype(bool)


def _view_spherical(job, facade, cand, timer, t0, building_index):
    """Rectify, detect and convert one view with the exact camera."""
    from facadex.panorama.rectify import rectify_facade, rectify_labels

    opts = job.options
    pano = job.panoramas[cand.image_id]
    image, usable = _decoded(pano.record.image_path, job.decode_widths[cand.image_id])
    t0 = timer.add("decode", t0)
    cam = pano.camera(image.shape[1])
    rect = rectify_facade(facade, image, cam, px_per_m=opts.px_per_m, raycaster=_raycaster(job),
                          facade_building_id=building_index, usable=usable, panorama_id=cand.image_id)
    t0 = timer.add("rectify", t0)
    det = _detector(opts.detector)
    if opts.detector == "oracle":
        ids, classes = _labels(pano.record.image_path)
        lab_cam = pano.camera(ids.shape[1])
        r_ids = rectify_labels(facade, ids, lab_cam, px_per_m=rect.px_per_m)
        r_cls = rectify_labels(facade, classes, lab_cam, px_per_m=rect.px_per_m)
        dets = det.detect_labels(r_ids, r_cls, rect.valid, rect.m_per_px)
    else:
        dets = det.detect(rect.image, rect.valid, rect.m_per_px)
    t0 = timer.add("detect", t0)
    raw = _detections_to_openings(dets, rect, facade.facade_id, cand.image_id, pano.record.captured_at)
    return rect, image, cam, dets, raw, t0


def _view_paper(job, facade, cand, timer, t0):
    """The paper's baseline: perspective crop, estimated camera, back-projection."""
    from facadex.reconstruct.paper_camera import estimate_paper_camera, openings_from_crop, perspective_crop

    opts = job.options
    pano = job.panoramas[cand.image_id]
    image, usable = _decoded(pano.record.image_path, job.native_widths[cand.image_id])
    t0 = timer.add("decode", t0)
    cam = pano.camera(image.shape[1])
    crop = perspective_crop(image, cam, facade, panorama_valid=usable, panorama_id=cand.image_id)
    paper_cam = estimate_paper_camera(crop, facade)
    t0 = timer.add("rectify", t0)
    det = _detector(opts.detector)
    # the paper knows no metric scale in the crop: judge sizes at the façade's mean density
    m_per_px = facade.area_m2 ** 0.5 / max(float(crop.facade_mask.sum()) ** 0.5, 1.0)
    valid = crop.valid & crop.facade_mask
    if opts.detector == "oracle":
        ids, classes = _labels(pano.record.image_path)
        r_ids, r_cls = _crop_labels(ids, pano.camera(ids.shape[1]), crop), _crop_labels(classes, pano.camera(ids.shape[1]), crop)
        dets = det.detect_labels(r_ids, r_cls, valid, m_per_px)
    else:
        dets = det.detect(crop.image, valid, m_per_px)
    t0 = timer.add("detect", t0)
    raw = openings_from_crop(dets, crop, facade, paper_cam, panorama_id=cand.image_id,
                             captured_at=pano.record.captured_at)
    return crop, image, cam, dets, raw, t0


def _crop_labels(labels, camera, crop) -> np.ndarray:
    """A label panorama seen through a crop's (true) perspective camera, nearest neighbour."""
    from facadex.geometry.spherical import vector_to_pixel

    pin = crop.camera
    xs, ys = np.meshgrid(np.arange(pin.width, dtype=float), np.arange(pin.height, dtype=float))
    rays = pin.pixel_to_ray(np.stack([xs, ys], axis=-1))
    col, row = vector_to_pixel(rays @ camera.R_local_from_cam, labels.shape[1])
    c = np.mod(np.round(col).astype(int), labels.shape[1])
    r = np.clip(np.round(row).astype(int), 0, labels.shape[0] - 1)
    return labels[r, c]


def process_building(building_id: str, job: PreparedJob) -> TaskOutcome:
    """Openings for every façade of one building (see the module docstring)."""
    t_start = time.perf_counter()
    timer = _Timer()
    opts = job.options
    reg = RegulariseOptions()
    fids = job.facades_by_building.get(building_id)
    if not fids:
        return TaskOutcome.skipped(building_id, "no walls found in the model", {"facades": []})
    try:
        building_index = job.mesh_building_ids.index(building_id)
    except ValueError:
        building_index = None
    facades_out = []
    for fid in fids:
        facade = job.facades[fid]
        cands = job.views.get(fid) or []
        if opts.camera_model == "paper":  # the paper's method: one panorama per façade
            cands = cands[:1]
        if not cands:
            facades_out.append({"facade_id": fid, "status": "skipped",
                                "reason": job.rejections.get(fid, "no usable view"),
                                "area_m2": round(facade.area_m2, 3)})
            continue
        views, view_rows, errors = [], [], []
        for cand in cands:
            t0 = time.perf_counter()
            try:
                if opts.camera_model == "paper":
                    seen, image, cam, dets, raw, t0 = _view_paper(job, facade, cand, timer, t0)
                    rect_for_fusion = None
                else:
                    seen, image, cam, dets, raw, t0 = _view_spherical(job, facade, cand, timer, t0, building_index)
                    rect_for_fusion = seen
            except FacadexError as exc:  # this view is lost, the others go on
                errors.append(f"{cand.image_id}: {type(exc).__name__}: {exc}")
                view_rows.append({"panorama_id": cand.image_id, "error": errors[-1]})
                continue
            ops = regularise(raw, facade, reg)
            t0 = timer.add("regularise", t0)
            row = {"panorama_id": cand.image_id, "distance_m": round(cand.distance_m, 2),
                   "angle_deg": round(cand.angle_deg, 1), "visible_fraction": round(cand.visible_fraction, 3),
                   "score": round(cand.score, 4), "n_detections": len(dets)}
            if rect_for_fusion is not None:
                from facadex.evaluate.frds import frds

                ref = _rasterise(raw, seen)
                row["frds"] = round(frds(_rasterise(ops, seen), ref, valid=seen.valid), 4) if raw else None
            if job.report_dir and rect_for_fusion is not None:
                row.update(_report_images(job, facade, seen, image, cam, ops, dets))
            timer.add("report", t0)
            view_rows.append(row)
            views.append(ViewOpenings(cand.image_id, cand.score, tuple(ops), rect_for_fusion))
        if not views:
            facades_out.append({"facade_id": fid, "status": "failed", "reason": "; ".join(errors)[:300],
                                "views": view_rows, "area_m2": round(facade.area_m2, 3)})
            continue
        t0 = time.perf_counter()
        fused = regularise(fuse_views(views), facade, reg) if len(views) > 1 else list(views[0].openings)
        timer.add("fuse", t0)
        win_area = sum(o.area_m2 for o in fused)
        facades_out.append({
            "facade_id": fid, "status": "done", "views": view_rows,
            "area_m2": round(facade.area_m2, 3),
            "wwr": round(win_area / facade.area_m2, 4) if facade.area_m2 > 0 else 0.0,
            "n_windows": sum(o.kind == "window" for o in fused),
            "n_doors": sum(o.kind == "door" for o in fused),
            "openings": [opening_to_dict(o) for o in fused],
        })
    payload = {"facades": facades_out, "timings": {k: round(v, 4) for k, v in timer.seconds.items()}}
    seconds = time.perf_counter() - t_start
    if any(f["status"] == "done" for f in facades_out):
        return TaskOutcome.done(building_id, payload, seconds=seconds)
    reasons = "; ".join(sorted({f["reason"] for f in facades_out}))[:300]
    if any(f["status"] == "failed" for f in facades_out):
        return TaskOutcome.failed(building_id, reasons, payload, seconds=seconds)
    return TaskOutcome.skipped(building_id, reasons, payload, seconds=seconds)


def _report_images(job, facade, rect, image, cam, ops, dets) -> dict:
    from facadex.pipeline.drawing import draw_on_panorama, draw_on_rectified, write_image

    root = Path(job.report_dir)
    stem = _safe(f"{facade.facade_id}__{rect.panorama_id}")
    r_rel, p_rel = f"img/{stem}_rect.jpg", f"img/{stem}_pano.jpg"
    write_image(root / r_rel, draw_on_rectified(rect, ops, [np.asarray(d.polygon_px) for d in dets]))
    write_image(root / p_rel, draw_on_panorama(image, cam, facade, ops))
    return {"image_rectified": r_rel, "image_panorama": p_rel}


def opening_to_dict(o: Opening) -> dict:
    return {"kind": o.kind, "polygon_uv": np.round(o.polygon_uv, 4).tolist(), "score": round(float(o.score), 4),
            "panorama_id": o.panorama_id, "captured_at": o.captured_at}


def opening_from_dict(facade_id: str, d: dict) -> Opening:
    return Opening(facade_id, d["kind"], np.asarray(d["polygon_uv"], float), d.get("score", 1.0),
                   d.get("panorama_id"), d.get("captured_at"))
