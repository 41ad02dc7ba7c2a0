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

import contextlib
import io
import os
import pickle
import re
import tempfile
import time
from collections import defaultdict
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from scipy.spatial import cKDTree

from facadex.citymodel.facade import Facade
from facadex.citymodel.facades import extract_facades
from facadex.citymodel.lod import available_lods
from facadex.citymodel.lod3 import cut_facades, lod3_source
from facadex.citymodel.mesh import BuildingMesh, building_triangles
from facadex.citymodel.opening import Opening
from facadex.citymodel.part import model_part
from facadex.citymodel.reader import building_ids as model_building_ids
from facadex.detect import get_detector
from facadex.detect.oracle import OracleDetector
from facadex.errors import FacadexError, ImageError, InputError
from facadex.evaluate.agreement import cross_view_agreement
from facadex.evaluate.frds import frds, frds_for_facade, reproject_openings_to_rectified
from facadex.fileio import atomic_write_bytes
from facadex.geometry.polygon import fill_polygons
from facadex.geometry.raycast import RayCaster
from facadex.geometry.spherical import vector_to_pixel
from facadex.panorama.decode import check_equirectangular_size, decode_panorama, decoded_width, read_panorama_size
from facadex.panorama.placement import GROUND_RADIUS_M, place_panoramas
from facadex.panorama.rectify import rectify_facade, rectify_labels
from facadex.panorama.rectify_perspective import rectify_perspective, rectify_perspective_labels
from facadex.panorama.validity import usable_mask
from facadex.pipeline.batch import TaskOutcome
from facadex.pipeline.client_assist import ClientWorker, SharedItems
from facadex.pipeline.drawing import draw_on_crop, draw_on_panorama, draw_on_rectified, write_image
from facadex.pipeline.schedulers import ProcessPoolBackend, SerialBackend, worker_cache, worker_state
from facadex.reconstruct import level, pose
from facadex.reconstruct.fusion import (
    ViewOpenings,
    facade_confidence,
    fuse_views,
    pair_weights,
    pose_weight,
    register_views,
)
from facadex.reconstruct.paper_camera import as_pinhole, estimate_paper_camera, openings_from_crop, perspective_crop
from facadex.reconstruct.photo_pose import refine_photo_or_note
from facadex.reconstruct.regularise import RegulariseOptions, regularise
from facadex.reconstruct.views import ViewSelection, select_views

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
    refine_pose : bool
        Correct each panorama's position and heading against the model's edges before view
        selection (:func:`refine_poses`).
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
    refine_pose: bool = True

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
    decode_widths: dict  # image_id -> the one width it is decoded at (the largest its views need)
    views: dict  # facade_id -> list[ViewCandidate]
    rejections: dict  # facade_id -> reason
    report_dir: str | None = None
    notes: tuple[str, ...] = field(default=())
    #: stage -> {"wall": s, "cpu": s} of the preparation (façades, placement, select, pose);
    #: pose CPU includes the pool's workers
    prepare_seconds: dict = field(default_factory=dict)
    #: image_id -> held-out edge residual (px at the pose fit's width) of the pose in use,
    #: for the fusion's view weights (:func:`facadex.reconstruct.fusion.pose_weight`)
    pose_residual_px: dict = field(default_factory=dict)
    #: building_id -> the part of the city model its façades' LOD3 cut reads
    #: (:func:`facadex.citymodel.lod3.lod3_source`); only in the shards of
    #: :func:`save_job_shards`, whose workers then cut the building's LOD3 walls
    lod3_sources: dict = field(default_factory=dict)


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


#: Buildings per job shard and per view-selection task (consecutive in spatial order). A
#: worker holds the shards of the buildings it runs now, never the whole district, so its
#: memory does not grow with the run; a few chunks of buildings share one shard.
SHARD_BUILDINGS = 32
#: Margin (m) around a shard's façades and cameras within which its mesh is kept.
SHARD_MESH_MARGIN_M = 1.0
#: Fewest buildings for which the façades, the mesh and the first view selection are made on
#: the workers. The client makes the façades at ~6 ms a building (4096-px street, 2 cores)
#: while a fresh pool's workers are still importing (~1.4 s): below ~500 buildings shipping
#: them waits longer than it spreads.
FACADES_ON_WORKERS_MIN_BUILDINGS = 512


def selection_stretch(n_buildings: int, workers: int) -> int:
    """Buildings per view-selection task: at most :data:`SHARD_BUILDINGS`, in a number of
    tasks that is a multiple of ``workers``, as even as that allows, so that no worker is
    left with a short tail while the others wait (a street of 40 buildings on 2 workers:
    20 and 20, not 32 and 8; 70 buildings: 18, 18, 18 and 16, not 32, 32 and 6).

    >>> selection_stretch(40, 2), selection_stretch(70, 2), selection_stretch(5000, 2), selection_stretch(3, 4)
    (20, 18, 32, 1)
    """
    n, w = max(1, int(n_buildings)), max(1, int(workers))
    n_tasks = -(-n // SHARD_BUILDINGS)
    n_tasks = -(-n_tasks // w) * w  # every worker gets as many tasks
    return max(1, -(-n // n_tasks))


def select_views_on(backend, facades, panoramas, mesh, widths: dict, rules: dict,
                    shard_buildings: int | None = None):
    """:func:`~facadex.reconstruct.views.select_views` of ``facades`` run on ``backend``'s workers.

    The façades go out in stretches of ``shard_buildings`` buildings in spatial order
    (default :func:`selection_stretch`), each
    with the panoramas within reach of its façades and the mesh triangles between those
    and the façades (:func:`_meets_boxes`): a view's visibility rays run from its camera to
    points of the façade, so they stay inside that box. A façade's views depend only on
    the façade, the panoramas within reach and what lies between (the selection ranks each
    façade's candidates on their own), so the views are those of one call over everything.

    Returns
    -------
    (ViewSelection, float)
        The selection, and the CPU seconds its tasks took on the workers.
    """
    facades = list(facades)
    by_building: dict[str, list] = {}
    for f in facades:
        by_building.setdefault(f.building_id, []).append(f)
    order = spatial_order({f.facade_id: f for f in facades},
                          {b: tuple(f.facade_id for f in fs) for b, fs in by_building.items()})
    if shard_buildings is None:
        shard_buildings = selection_stretch(len(order), backend.workers)
    P = np.stack([np.asarray(p.position, float) for p in panoramas])
    tree = cKDTree(P[:, :2])
    tri = mesh.triangles[..., :2]
    t_lo, t_hi = tri.min(axis=1), tri.max(axis=1)
    reach = float(rules["max_distance_m"])
    tasks = []
    for start in range(0, len(order), shard_buildings):
        fs = [f for b in order[start:start + shard_buildings] for f in by_building[b]]
        boxes, near = [], set()
        for f in fs:
            outline = f.to_local(np.asarray(f.polygon_uv, float))[:, :2]
            centre = outline.mean(axis=0)
            radius = float(np.max(np.linalg.norm(outline - centre, axis=1)))
            cand = tree.query_ball_point(centre, radius + reach + SHARD_MESH_MARGIN_M)
            near.update(cand)
            boxes.append(_box_around(outline, P[cand, :2]))
        keep = np.flatnonzero(_meets_boxes(t_lo, t_hi, boxes))
        # building indices renumbered to the buildings present, so a task carries only their ids
        present, local = np.unique(mesh.building_index[keep], return_inverse=True)
        panos = tuple(panoramas[i] for i in sorted(near))
        tasks.append((tuple(fs), panos, mesh.triangles[keep], local.astype(np.int32),
                      tuple(mesh.building_ids[i] for i in present),
                      {p.image_id: widths[p.image_id] for p in panos}))
    chosen: dict = {}
    rejections: dict = {}
    stats: dict = {}
    cpu = 0.0
    for done in backend.map_unordered(_ViewSelector(rules), tasks):
        if done.error is not None:
            raise done.error
        sel, task_cpu = done.value
        chosen.update(sel.chosen)
        rejections.update(sel.rejections)
        for k, v in sel.stats.items():
            stats[k] = stats.get(k, 0) + v
        cpu += task_cpu
    # in the façades' order, as one call over all of them gives them
    chosen = {f.facade_id: chosen[f.facade_id] for f in facades if f.facade_id in chosen}
    rejections = {f.facade_id: rejections[f.facade_id] for f in facades if f.facade_id in rejections}
    return ViewSelection(chosen, rejections, stats), cpu


def _on_workers(backend) -> bool:
    """Whether the preparation's steps go to ``backend``'s workers: only where there are
    several (with one, shipping the work costs more than it spreads)."""
    return backend is not None and not isinstance(backend, SerialBackend) and backend.workers >= 2


def facades_and_mesh_on(backend, model, lod=None, stretch_buildings: int = SHARD_BUILDINGS):
    """:func:`~facadex.citymodel.facades.extract_facades` and
    :func:`~facadex.citymodel.mesh.building_triangles` of every building of ``model``, run
    on ``backend``'s workers.

    The buildings go out in stretches of ``stretch_buildings`` in document order, each
    as its own small model (:func:`~facadex.citymodel.part.model_part`): a building's
    façades and triangles depend only on its own geometry, so they are those of one call
    over the whole model, in the same order (tested).

    Returns
    -------
    (list of Facade, BuildingMesh, float)
        The façades, the mesh, and the CPU seconds the tasks took on the workers.
    """
    every = model_building_ids(model)
    stretches = [every[i:i + stretch_buildings] for i in range(0, len(every), stretch_buildings)]
    # the stretch's own ids go with its part: a part also holds its buildings' children, and
    # a child without a parent link would otherwise count as a building of its own
    tasks = ((k, tuple(ids), model_part(model, ids)) for k, ids in enumerate(stretches))
    got: dict[int, tuple] = {}
    cpu = 0.0
    for done in backend.map_unordered(_FacadeMaker(lod), tasks):
        if done.error is not None:
            raise done.error
        k, facades, mesh, task_cpu = done.value
        got[k] = (facades, mesh)
        cpu += task_cpu
    facades = [f for k in range(len(stretches)) for f in got[k][0]]
    meshes = [got[k][1] for k in range(len(stretches))]
    offsets = np.cumsum([0] + [len(ids) for ids in stretches])
    mesh = BuildingMesh(
        triangles=np.concatenate([m.triangles for m in meshes]) if meshes else np.zeros((0, 3, 3)),
        building_index=(np.concatenate([m.building_index + offsets[k] for k, m in enumerate(meshes)]).astype(np.int32)
                        if meshes else np.zeros(0, np.int32)),
        building_ids=tuple(every))
    return facades, mesh, cpu


class _FacadeMaker:
    """Picklable façades and mesh of one stretch of buildings:
    ``(k, building ids, model part) -> (k, façades, mesh, CPU s)``."""

    def __init__(self, lod):
        self.lod = lod

    def __call__(self, task):
        k, ids, part = task
        c0 = time.process_time()
        facades = extract_facades(part, ids, lod=self.lod)
        mesh = building_triangles(part, ids, lod=self.lod)
        return k, facades, mesh, time.process_time() - c0


class _ViewSelector:
    """Picklable view selection of one stretch of façades:
    ``(façades, panoramas, triangles, ids, building ids, widths) -> (ViewSelection, CPU s)``."""

    def __init__(self, rules: dict):
        self.rules = dict(rules)

    def __call__(self, task):
        facades, panoramas, triangles, ids, building_ids, widths = task
        c0 = time.process_time()
        sel = select_views(facades, panoramas, RayCaster(triangles, ids), widths=widths, building_ids=building_ids,
                           **self.rules)
        return sel, time.process_time() - c0


def prepare_job(model, table, options: ReconstructOptions, *, building_ids=None, report_dir=None,
                workers: int = 1, backend=None, mesh_path=None) -> PreparedJob:
    """Façades, ray caster, placed panoramas and chosen views for a whole run.

    ``workers``, or ``backend`` (the batch's process pool or Dask cluster), run the pose
    fits; the mesh is written to ``mesh_path`` for their workers (see :func:`refine_poses`).
    """


    clock = _Clock()
    if _on_workers(backend) and len(model_building_ids(model)) >= FACADES_ON_WORKERS_MIN_BUILDINGS:
        all_facades, mesh, worker_cpu = facades_and_mesh_on(backend, model, options.lod)
    else:
        all_facades, mesh, worker_cpu = extract_facades(model, lod=options.lod), None, 0.0
    if not all_facades:
        lods = sorted({str(lod) for b in model_building_ids(model) for lod in available_lods(model, b)})
        raise InputError(f"no walls found in the model{f' at LOD {options.lod}' if options.lod else ''}; "
                         f"the buildings have LODs {', '.join(lods) or 'none'}")
    every = model_building_ids(model)
    wanted = list(dict.fromkeys(building_ids)) if building_ids else every
    missing = sorted(set(wanted) - set(every))
    if missing:
        raise InputError(f"buildings not found in the model: {', '.join(missing[:5])}" + (" …" if len(missing) > 5 else ""))
    wanted_set = set(wanted)
    facades = [f for f in all_facades if f.building_id in wanted_set]
    by_building: dict[str, list[str]] = {b: [] for b in wanted}  # buildings without walls stay listed
    for f in facades:
        by_building[f.building_id].append(f.facade_id)
    mesh = building_triangles(model, lod=options.lod) if mesh is None else mesh
    caster = RayCaster.from_building_mesh(mesh)
    clock.lap("facades", extra_cpu=worker_cpu)
    records = list(table.records)
    notes: list[str] = []
    # a camera without an elevation stands on the ground of the façades it can see (within
    # reach of the view selection), at an assumed height the pose fit then searches
    placed = place_panoramas(records, crs=model.crs, origin=model.origin, facades=all_facades,
                             default_camera_height_m=options.camera_height_m, skip_unplaceable=True,
                             ground_radius_m=max(GROUND_RADIUS_M, options.max_distance_m))
    placed_ids = {p.image_id for p in placed}
    far = [r.image_id for r in records if r.image_id not in placed_ids]
    if far:
        notes.append(f"{len(far)} panoramas left out: no usable camera elevation (no camera_z_m, and no geoid "
                     f"for an ellipsoidal height) and no building within reach to take the ground from "
                     f"({', '.join(far[:3])}{' …' if len(far) > 3 else ''})")
    widths, usable = {}, []
    for p in placed:
        try:  # a bad image costs its own views only, never the run
            w, h = read_panorama_size(p.record.image_path)
            if p.is_perspective:  # a photo: its camera fitted to the file's size
                p = p.with_image_size(w, h)
            else:
                check_equirectangular_size(w, h, p.record.image_path)
        except ImageError as exc:
            notes.append(f"panorama {p.image_id} left out: {exc}")
            continue
        widths[p.image_id] = w
        usable.append(p)
    placed = usable
    clock.lap("placement")
    if not placed:
        raise InputError("no usable panorama: " + ("; ".join(notes) if notes else "the table is empty"))
    # the paper's method uses one panorama per façade: choosing more would only make the
    # pose refinement fit panoramas no façade uses
    max_views = 1 if options.camera_model == "paper" else options.max_views

    rules = {"max_distance_m": options.max_distance_m, "max_angle_deg": options.max_angle_deg,
             "min_visible_fraction": options.min_visible_fraction, "max_views": max_views,
             "px_per_m": options.px_per_m}
    remote_cpu = [0.0]

    def select(panos, of=facades, in_client=False):
        if in_client or not _on_workers(backend):
            return select_views(of, panos, caster, widths=widths, building_ids=mesh.building_ids, **rules)
        sel, cpu = select_views_on(backend, of, panos, mesh, widths, rules)
        remote_cpu[0] += cpu
        return sel

    # a small run's first selection is made in the client, like its façades: a fresh pool's
    # workers are still importing (~1.4 s) and the client would only wait for them
    selection = select(placed, in_client=len(wanted) < FACADES_ON_WORKERS_MIN_BUILDINGS)
    clock.lap("select", extra_cpu=remote_cpu[0])
    remote_cpu[0] = 0.0
    residuals: dict = {}
    if options.refine_pose:
        placed, worker_cpu = refine_poses(placed, selection, all_facades, caster, options, notes, workers=workers,
                                          backend=backend, native_widths=widths, mesh_path=mesh_path,
                                          residuals=residuals)
        clock.lap("pose", extra_cpu=worker_cpu)
        selection = select(placed)
    # decode widths from the views of every façade, so that they do not depend on which
    # buildings this run does
    everyone = selection if len(facades) == len(all_facades) else select(placed, all_facades)
    decode_widths = panorama_decode_widths(everyone, widths, options)
    clock.lap("select", extra_cpu=remote_cpu[0])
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
        prepare_seconds=clock.laps,
        pose_residual_px=residuals,
    )


class _Clock:
    """Wall and CPU seconds of the preparation's steps (summed per name)."""

    def __init__(self):
        self.laps: dict[str, dict[str, float]] = {}
        self._t = _now()

    def lap(self, name: str, extra_cpu: float = 0.0) -> None:
        t = _now()
        lap = self.laps.setdefault(name, {"wall": 0.0, "cpu": 0.0})
        lap["wall"] = round(lap["wall"] + t[0] - self._t[0], 4)
        lap["cpu"] = round(lap["cpu"] + t[1] - self._t[1] + extra_cpu, 4)
        self._t = t


#: Width of the pose fit's finest search level (:func:`facadex.reconstruct.pose.refine_pose`).
POSE_WORK_WIDTH = 2048
#: The pose fit's panorama is decoded at the smallest JPEG reduction at least this wide
#: (8000 px → 2000, 4096 → 2048, 2048 → 2048): a fixed working resolution, so the fit
#: costs the same whatever the input's size.
POSE_DECODE_WIDTH = 1900
#: The usable (nadir) mask is found on a copy at most this wide, whatever the input: its
#: cost at full resolution grows with the image (0.15 s CPU at 4096 px, 0.02 s at 2048
#: here) and rectification and the pose fit sample it at their own scale.
USABLE_MASK_WIDTH = 2048


def panorama_decode_widths(selection, native_widths: dict, options: ReconstructOptions) -> dict:
    """``{image_id: width}``: one decode width per panorama, the largest its chosen views need.

    Each panorama is then decoded once per worker (one cache entry) instead of once per
    distinct view scale. The width depends only on the selection, which the caller makes
    over every façade of the model, so a building's result never depends on which other
    buildings run.
    """
    out: dict = {}
    for cands in selection.chosen.values():
        for c in cands:
            native = native_widths[c.image_id]
            want = decode_width(native, c.m_per_px, options.px_per_m, options.decode_margin)
            out[c.image_id] = max(out.get(c.image_id, 0), decoded_width(native, want))
    return out


def refine_poses(placed, selection, facades, caster, options, notes, *, workers: int = 1, backend=None,
                 native_widths=None, mesh_path=None, residuals: dict | None = None) -> tuple[list, float]:
    """Correct each used panorama's position and heading against the model's edges.

    Every panorama that some façade chose is decoded (at about the pose fit's working
    width, :data:`POSE_DECODE_WIDTH`, by JPEG DCT scaling) and
    :func:`facadex.reconstruct.pose.refine_pose` fits (dx, dy, dz, dheading) to the
    façades around it (the height too, where it is an assumption:
    :func:`unknown_height_range`); a fit its judge refuses is not applied, and each
    panorama's note says which and why. Deterministic
    per panorama, so results never depend on which buildings run.

    The fits run on ``backend`` (any :class:`~facadex.pipeline.schedulers.Backend`: the
    batch's process pool or Dask cluster; by default a pool of ``workers`` processes when
    there are enough panoramas): each worker builds one ray caster from the mesh, written
    to ``mesh_path`` (``.npz``; a temporary folder when not given; on a cluster it must
    lie where the workers see it). The panorama goes through the worker's panorama
    cache, keyed by its decoded width (``native_widths`` gives it): where the worker lives
    on after the fits (this process, a Dask worker) a building whose views need the same
    width finds it decoded. With a process pool, this process fits too, from the same
    items, until the pool's first fit comes back (:mod:`facadex.pipeline.client_assist`): the
    pool's workers take a second or more to start, and the same fits made here come out
    the same (they are not isolated: a fit that crashed its process natively would take
    the run with it, as in a serial run; its image is not cached here). ``residuals``,
    when given, receives ``{image_id: held-out edge residual px}`` of the pose each
    panorama keeps (where a fit ran).

    Returns
    -------
    (list of PlacedPanorama, float)
        The panoramas (corrected where a fit was accepted) and the CPU seconds the fits
        took in other processes (0 when they ran here).
    """

    used = {c.image_id for cands in selection.chosen.values() for c in cands}
    # how far each panorama looks for the façades it serves: where an unmeasured tilt
    # would move their openings, its levelling is measured (level_worth_measuring)
    reach: dict = {}
    for cands in selection.chosen.values():
        for c in cands:
            reach[c.image_id] = max(reach.get(c.image_id, 0.0), float(c.distance_m))
    centres = np.array([f.centroid_local for f in facades])
    tasks = []
    for k, p in enumerate(placed):
        if p.image_id in used:
            near = np.flatnonzero(np.linalg.norm(centres[:, :2] - p.position[:2], axis=1) <= options.max_distance_m)
            tasks.append((k, p, [facades[i] for i in near]))
    own = backend is None  # a pool started here is closed here; the caller's stays up
    if own:
        backend = ProcessPoolBackend(workers) if workers > 1 else SerialBackend()
    if backend.workers > 1 and len(tasks) < 2 * backend.workers:
        if own:
            backend.close()
        own, backend = True, SerialBackend()  # starting workers costs more than a few fits
    # always the same image for a panorama (so every backend fits the same pose), under
    # the cache key the per-building stage uses for that width
    native = native_widths or {}
    items = [(i, p, near, decoded_width(native[p.image_id], POSE_DECODE_WIDTH) if p.image_id in native
              else POSE_DECODE_WIDTH, reach.get(p.image_id, 0.0)) for i, (_, p, near) in enumerate(tasks)]
    results = [None] * len(tasks)
    remote_cpu = 0.0

    def record(done, remote: bool) -> None:
        nonlocal remote_cpu
        i, p = done.item[:2]
        if done.error:
            results[i] = (None, f"pose of {p.image_id} not refined: {type(done.error).__name__}: {done.error}",
                          float("nan"))
        else:
            new, note, residual, cpu = done.value
            results[i] = (new, note, residual)
            remote_cpu += cpu if remote else 0.0

    with tempfile.TemporaryDirectory(prefix="facadex-pose-") as tmp, _closing(backend if own else None):
        if isinstance(backend, SerialBackend):
            fit = _PoseFitter(None, caster)
        else:
            mesh_path = save_mesh(caster.triangles, caster.ids, Path(mesh_path or Path(tmp) / "mesh.npz"))
            fit = _PoseFitter(str(mesh_path))
        # The batch's isolating backends: a panorama whose fit kills its worker (out of
        # memory, a native crash) keeps its published pose, the others go on.
        # while a pool starts (its workers import the pipeline), this process fits too,
        # from the same items, until the pool's first result: the same fits, sooner
        source = SharedItems(items)
        assist = (ClientWorker(_PoseFitter(None, caster, cached=False), source)
                  if _client_may_assist(backend) else None)
        try:
            for done in backend.map_unordered(fit, source):
                if assist is not None:
                    assist.stop()  # the pool is up: its workers take the rest
                record(done, remote=not isinstance(backend, SerialBackend))
        finally:
            assisted = assist.join() if assist is not None else []
        for done in assisted:
            record(done, remote=False)
    for i, (_, p, _) in enumerate(tasks):
        if results[i] is None:  # an item no backend reported: keep the published pose, say so
            results[i] = (None, f"pose of {p.image_id} not refined: its fit reported no result", float("nan"))
    out = list(placed)
    n_ok = n_level = 0
    for (k, p, _), (new, note, residual) in zip(tasks, results):
        if note:
            notes.append(note)
        if residuals is not None and np.isfinite(residual):
            residuals[p.image_id] = round(float(residual), 3)
        if new is not None:
            out[k] = new
            n_ok += note.startswith(f"pose of {p.image_id} accepted")
            n_level += (new.record.pitch_deg, new.record.roll_deg) != (p.record.pitch_deg, p.record.roll_deg)
    notes.append(f"pose refined for {n_ok} of {len(used)} panoramas in use (fits accepted, a pose the fit did not "
                 f"clearly improve kept as confirmed; see each panorama's note)"
                 + (f"; {n_level} levelled from their vertical edges" if n_level else ""))
    return out, remote_cpu


def _client_may_assist(backend) -> bool:
    """Whether this process may fit beside ``backend``'s workers while they start.

    Only a process pool's workers start slowly enough to be worth it (a Dask cluster's are
    up). Not with the ``fork`` start method: the pool forks its workers as items are
    submitted, and a child forked while the client's thread is inside OpenCV or numpy
    inherits their locks held, and may deadlock.
    """
    return isinstance(backend, ProcessPoolBackend) and backend.start_method != "fork"


@contextlib.contextmanager
def _closing(backend):
    try:
        yield backend
    finally:
        if backend is not None:
            backend.close()


def _refine_one(p, near, caster, width: int, reach_m: float = 0.0, decoded=None):
    """(corrected panorama or None, note, held-out residual px) for one panorama, decoded at ``width``.

    The note says whether the fit was accepted or refused and why (the judge's evidence,
    :meth:`facadex.reconstruct.pose.PoseRefinement.note`). A camera whose elevation is
    local ground + an assumed height (no ``camera_z_m``, geoid or ``camera_height_m``)
    has its height searched within :data:`facadex.reconstruct.pose.UNKNOWN_HEIGHT_RANGE_M`.
    Where the panorama serves façades ``reach_m`` away, farther than an unmeasured tilt
    tolerates, and its given pose does not already fit, its levelling is measured
    (:func:`_measured_level`) and the fit tries it.
    """
    if p.is_perspective:
        return refine_photo_or_note(p, near, caster)
    level_note: list[str] = []

    def measured_level():  # called by the fit only where the given pose does not already fit
        try:
            tilt, note = _measured_level(p)
        except (FacadexError, cv2.error, MemoryError) as exc:  # optional: the fit goes on level as given
            tilt, note = None, f"levelling of {p.image_id} not measured: {exc}"
        level_note.append(note)
        return tilt

    try:
        img, usable = (decoded or _decoded)(p.record.image_path, width)
        r = pose.refine_pose(img, p, near, raycaster=caster, usable=usable, work_width=POSE_WORK_WIDTH,
                             z_range=unknown_height_range(p, near),
                             level=measured_level if level.level_worth_measuring(reach_m) else None)
    except FacadexError as exc:
        return None, f"pose of {p.image_id} not refined: {exc}", float("nan")
    new = r.apply(p) if r.accepted or r.levelled else None
    return new, "; ".join([r.note(p.image_id), *level_note]), r.residual_px


def _measured_level(p) -> tuple[tuple[float, float] | None, str]:
    """(measured ``(pitch_deg, roll_deg)`` to try, or None; a note) for one panorama.

    Measured by :func:`facadex.reconstruct.level.measure_tilt` at
    :data:`~facadex.reconstruct.level.LEVEL_WIDTH` px, and offered to the pose fit only
    where it is confident against the table's own pitch and roll
    (:meth:`~facadex.reconstruct.level.Tilt.differs_from`: off by more than three standard
    errors): the data decide, not the source's name. The fit then applies it only where
    the outline confirms it (``refine_pose(level=...)``). :func:`_refine_one` asks for it
    only where the panorama serves façades far enough for a tilt to matter
    (:func:`~facadex.reconstruct.level.level_worth_measuring`) and its given pose does not
    already fit.
    """
    # decoded for this alone (no usable mask, not cached: nothing else needs this width)
    tilt = level.measure_tilt(decode_panorama(p.record.image_path, min_width=level.LEVEL_WIDTH))
    if tilt is None:
        return None, f"levelling of {p.image_id} not measured: too few vertical edges"
    rec = p.record
    if not tilt.differs_from(rec.pitch_deg, rec.roll_deg):
        return None, tilt.note(p.image_id) + f": the table's pitch {rec.pitch_deg:+.2f}°, roll {rec.roll_deg:+.2f}° agree"
    return (tilt.pitch_deg, tilt.roll_deg), tilt.note(p.image_id)


def unknown_height_range(p, near) -> tuple[float, float] | None:
    """Camera elevations to search for ``p`` when its height is an assumption, else None.

    Only ``"ground+height"`` placements without the record's own ``camera_height_m`` are
    unknown; the range is local ground (the lowest wall vertex of ``near``) +
    :data:`~facadex.reconstruct.pose.UNKNOWN_HEIGHT_RANGE_M`.
    """
    if p.z_source != "ground+height" or p.record.camera_height_m is not None:
        return None
    ground = pose.local_ground_z(near)
    if ground is None:
        return None
    lo, hi = pose.UNKNOWN_HEIGHT_RANGE_M
    return ground + lo, ground + hi


def _refine_or_note(p, near, caster, width: int = POSE_DECODE_WIDTH, reach_m: float = 0.0, decoded=None):
    """:func:`_refine_one`, with an unexpected error kept as a note (the published pose
    stays), as the process pool reports it: pose refinement never costs the run."""
    try:
        return _refine_one(p, near, caster, width, reach_m, decoded=decoded or _decoded)
    except Exception as exc:  # noqa: BLE001 - an optional correction; the note says what failed
        return None, f"pose of {p.image_id} not refined: {type(exc).__name__}: {exc}", float("nan")


class _PoseFitter:
    """Picklable pose fit: ``(i, panorama, façades, width, reach m) -> (new or None, note, residual px, CPU s)``.

    It carries the path of the mesh (``.npz``), not the mesh: a Dask task ships its
    function every time. Each worker process builds its ray caster once per mesh file
    (in :func:`worker_state`). In this process a caster can be handed over directly.
    """

    def __init__(self, mesh_path: str | None, caster=None, cached: bool = True):
        self.mesh_path, self._caster, self.cached = mesh_path, caster, cached

    def __getstate__(self):
        return {"mesh_path": self.mesh_path, "_caster": None, "cached": self.cached}

    def _get_caster(self):
        if self._caster is not None:
            return self._caster

        st = os.stat(self.mesh_path)
        key = ("facadex-pose-caster", self.mesh_path, st.st_mtime_ns, st.st_size)
        state = worker_state()
        held = state.get("facadex-pose-caster")
        if held is None or held[0] != key:  # one caster, for the mesh this worker fits against now
            with np.load(self.mesh_path) as z:
                held = (key, RayCaster(z["triangles"], z["ids"]))
            state["facadex-pose-caster"] = held
        return held[1]

    def __call__(self, task):
        _, p, near, width, reach_m = task
        c0 = time.process_time()
        new, note, residual = _refine_or_note(p, near, self._get_caster(), width, reach_m,
                                              decoded=_decoded if self.cached else _decoded_uncached)
        return new, note, residual, time.process_time() - c0


def save_mesh(triangles: np.ndarray, ids: np.ndarray, path: Path) -> Path:
    """A building mesh as ``.npz`` (``triangles``, ``ids``), for the pose fits' workers."""

    buf = io.BytesIO()
    np.savez(buf, triangles=triangles, ids=ids)
    return atomic_write_bytes(path, buf.getvalue())


def save_job(job: PreparedJob, path: Path) -> Path:
    """The whole job as one pickle (what :func:`load_job` reads back)."""
    return atomic_write_bytes(path, pickle.dumps(job, protocol=pickle.HIGHEST_PROTOCOL))


_INDEX_NAME = "index.pkl"


def job_shard(job: PreparedJob, building_ids, model=None) -> PreparedJob:
    """The part of ``job`` that ``building_ids`` need, with the same result for each of them.

    It keeps their façades, views and rejections, the panoramas those views use, and the
    mesh triangles whose xy extent meets the box around their façades and cameras (plus
    :data:`SHARD_MESH_MARGIN_M`): every ray rectification casts runs from a camera to a
    point of the façade, so it stays inside that box, and so do the triangles it can hit
    first (the façade's own included). Triangles keep their global building index, and
    ``mesh_building_ids`` stays whole (a few bytes per building). With the city ``model``,
    the shard also carries each building's :func:`~facadex.citymodel.lod3.lod3_source`,
    so that its worker cuts the building's LOD3 walls (:class:`BuildingWorker`).
    """
    ids = [b for b in dict.fromkeys(building_ids) if b in job.facades_by_building]
    fids = [f for b in ids for f in job.facades_by_building[b]]
    views = {f: job.views[f] for f in fids if f in job.views}
    used = sorted({c.image_id for cands in views.values() for c in cands})
    boxes = []
    for f in fids:  # one box per façade: its outline and the cameras of its views
        outline = job.facades[f].to_local(np.asarray(job.facades[f].polygon_uv, float))[:, :2]
        cameras = [np.asarray(job.panoramas[c.image_id].position, float)[:2] for c in views.get(f, ())]
        boxes.append(_box_around(outline, np.reshape(cameras, (-1, 2))))
    tri = job.mesh_triangles[..., :2]
    keep = _meets_boxes(tri.min(axis=1), tri.max(axis=1), boxes)
    return replace(
        job,
        facades={f: job.facades[f] for f in fids},
        facades_by_building={b: job.facades_by_building[b] for b in ids},
        mesh_triangles=np.ascontiguousarray(job.mesh_triangles[keep]),
        mesh_ids=np.ascontiguousarray(job.mesh_ids[keep]),
        panoramas={i: job.panoramas[i] for i in used},
        native_widths={i: job.native_widths[i] for i in used},
        decode_widths={i: job.decode_widths[i] for i in used if i in job.decode_widths},
        views=views,
        rejections={f: job.rejections[f] for f in fids if f in job.rejections},
        pose_residual_px={i: job.pose_residual_px[i] for i in used if i in job.pose_residual_px},
        notes=(),
        lod3_sources={} if model is None else
        {b: lod3_source(model, [job.facades[f] for f in job.facades_by_building[b]]) for b in ids
         if job.facades_by_building[b]},
    )


def _box_around(outline: np.ndarray, cameras: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The xy box (lo, hi) holding a façade's ``outline`` and the ``cameras`` (k, 2) that
    may see it, grown by :data:`SHARD_MESH_MARGIN_M`: the rays between them stay inside."""
    pts = np.concatenate([outline, cameras]) if len(cameras) else outline
    return pts.min(axis=0) - SHARD_MESH_MARGIN_M, pts.max(axis=0) + SHARD_MESH_MARGIN_M


def _meets_boxes(lo: np.ndarray, hi: np.ndarray, boxes, cell_m: float = 5.0) -> np.ndarray:
    """Which xy extents ``[lo, hi]`` (n, 2) meet the union of ``boxes`` ((lo, hi) pairs).

    Conservative on a raster of ``cell_m``: an extent that meets a cell some box meets is
    kept, so nothing a box needs is lost, and a stretch of buildings along two rows of a
    grid does not keep everything between them (as its bounding box would).
    """
    if not boxes or not len(lo):
        return np.zeros(len(lo), bool)
    b_lo = np.array([b[0] for b in boxes])
    b_hi = np.array([b[1] for b in boxes])
    origin = b_lo.min(axis=0)
    shape = np.floor((b_hi.max(axis=0) - origin) / cell_m).astype(int) + 1
    marked = np.zeros(shape[::-1] + 1, np.int64)  # rows y, columns x, one spare row and column
    for a, b in zip(np.floor((b_lo - origin) / cell_m).astype(int), np.floor((b_hi - origin) / cell_m).astype(int)):
        marked[a[1]:b[1] + 1, a[0]:b[0] + 1] = 1
    area = np.zeros((marked.shape[0] + 1, marked.shape[1] + 1), np.int64)  # summed-area table
    area[1:, 1:] = marked.cumsum(0).cumsum(1)
    i0 = np.clip(np.floor((lo - origin) / cell_m).astype(int), 0, shape)
    i1 = np.clip(np.floor((hi - origin) / cell_m).astype(int), -1, shape - 1) + 1
    inside = np.all(hi >= origin, axis=1) & np.all(i1 > i0, axis=1)
    i1 = np.maximum(i1, i0)
    hits = area[i1[:, 1], i1[:, 0]] - area[i0[:, 1], i1[:, 0]] - area[i1[:, 1], i0[:, 0]] + area[i0[:, 1], i0[:, 0]]
    return inside & (hits > 0)


def save_job_shards(job: PreparedJob, order, folder: Path, shard_buildings: int = SHARD_BUILDINGS, *,
                    model=None) -> Path:
    """The job as shards of ``shard_buildings`` consecutive buildings of ``order``, and an index.

    ``folder/shard-NNNNN.pkl`` holds :func:`job_shard` of each stretch; ``folder/index.pkl``
    maps every building id to its shard's file name (written last, so a folder with an
    index is complete). Shards of an earlier run in ``folder`` are removed first; with the
    city ``model``, each shard carries its buildings' LOD3 sources. Returns the index's
    path, which :class:`BuildingWorker` takes.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.pkl"):
        old.unlink()
    order = list(order)
    where: dict[str, str] = {}
    for k, start in enumerate(range(0, len(order), shard_buildings)):
        ids = order[start:start + shard_buildings]
        name = f"shard-{k:05d}.pkl"
        atomic_write_bytes(folder / name, pickle.dumps(job_shard(job, ids, model), protocol=pickle.HIGHEST_PROTOCOL))
        where.update((b, name) for b in ids)
    index = {"facadex_job_index": 1, "shards": where}
    return atomic_write_bytes(folder / _INDEX_NAME, pickle.dumps(index, protocol=pickle.HIGHEST_PROTOCOL))


# ----------------------------------------------------------------------------- per worker


def _worker_job(job_path: str, building_id: str | None = None) -> PreparedJob:
    """The job at ``job_path`` (a :func:`save_job` file, or the index of
    :func:`save_job_shards`: then the shard that holds ``building_id``).

    Each file is loaded once per worker and per version: the keys hold its mtime and
    size, so a later run that rewrites a job at the same path (other buildings or options)
    is never served the earlier one. A worker keeps the index and its four most recent
    shards (consecutive chunks of buildings mostly share one), so its memory stays flat
    however large the district.
    """
    held = _load_versioned(job_path, worker_cache("facadex-job", max_items=4))
    if not (isinstance(held, dict) and "facadex_job_index" in held):
        return held
    return _load_versioned(_shard_path(held, Path(job_path), building_id),
                           worker_cache("facadex-job-shards", max_items=4))


def _shard_path(index: dict, index_path: Path, building_id: str | None) -> str:
    """The file of the shard that holds ``building_id``, from a :func:`save_job_shards` index."""
    name = index["shards"].get(building_id)
    if name is None:
        raise InputError(f"building {building_id!r} is not in the job at {index_path}")
    return str(index_path.with_name(name))


def read_job_of(work_dir: Path, building_id: str) -> PreparedJob:
    """The prepared job (its shard) that a finished run in ``work_dir`` (``OUT.work``) used
    for ``building_id``: the poses, façades and views it ran with (for tools that inspect a
    run; the workers read shards through :func:`_worker_job`)."""
    index_path = Path(work_dir) / "job" / _INDEX_NAME
    if not index_path.exists():
        raise InputError(f"{work_dir} holds no prepared job ({index_path} is missing): run reconstruct first")
    return _read_pickle(_shard_path(_read_pickle(str(index_path)), index_path, building_id))


def _load_versioned(path: str, cache):
    st = os.stat(path)
    return cache.get_or_create((path, st.st_mtime_ns, st.st_size), lambda: _read_pickle(path))


def _read_pickle(path: str):
    with open(path, "rb") as fh:
        return pickle.load(fh)


def _raycaster(job: PreparedJob):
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
            state[key] = OracleDetector()
        else:
            state[key] = get_detector(spec)
    return state[key]


def _decoded(path: Path, min_width: int):
    """Decoded panorama + its usable mask (found at ≤ :data:`USABLE_MASK_WIDTH`), cached per worker."""
    # buildings run in spatial order, so a few recent panoramas serve almost every hit
    cache = worker_cache("facadex-panoramas", max_items=16, max_bytes=512 * 2**20,
                         sizeof=lambda v: v[0].nbytes + v[1].nbytes)
    key = (str(path), int(min_width))
    hit = cache.get(key)
    if hit is None:
        hit = _decoded_uncached(path, min_width)
        cache.put(key, hit)
    return hit


def _decoded_uncached(path: Path, min_width: int):
    """:func:`_decoded` without the cache: the same arrays, kept by no one (a pose fit the
    client makes while a pool starts: its buildings run in the workers)."""
    img = decode_panorama(path, min_width=min_width)
    return img, usable_mask(img, max_width=USABLE_MASK_WIDTH)


def _enlarged(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A boolean mask resampled (nearest) to ``shape``."""

    return cv2.resize(mask.astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST).astype(bool)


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
    """Picklable ``work(building_id)`` for :func:`facadex.pipeline.batch.run_batch`.

    It carries a path only (a Dask task ships its function every time): a job file of
    :func:`save_job`, or the index of :func:`save_job_shards`, from which each worker
    loads the shard of the building it runs.
    """

    def __init__(self, job_path: str | Path):
        self.job_path = str(job_path)

    def __call__(self, building_id: str) -> TaskOutcome:
        job = _worker_job(self.job_path, building_id)
        return with_lod3_cut(process_building(building_id, job), job)


#: Key of the LOD3 cut records in a building's payload (:func:`with_lod3_cut`).
LOD3_CUT_KEY = "lod3_cut"


def with_lod3_cut(outcome: TaskOutcome, job: PreparedJob) -> TaskOutcome:
    """``outcome`` with its façades' LOD3 cut (:func:`facadex.citymodel.lod3.cut_facades`)
    in the payload, where the job carries the building's source (a shard's).

    The LOD3 writer then only puts the cut polygons on its vertex list: the costly
    shapely part of writing a district runs on the workers, spread like the buildings.
    The records cover the façades the writer takes (those done, in the job's order) with
    the openings as stored (the payload's rounded values), so the writer's document is
    the one it would make itself. A cut that fails leaves the outcome as it was: the
    writer cuts that building itself.
    """
    source = job.lod3_sources.get(outcome.building_id)
    payload = outcome.payload or {}
    done = [f for f in payload.get("facades", []) if f.get("status") == "done"]
    if outcome.status != "done" or source is None or not done:
        return outcome
    c0 = _now()
    try:
        records = cut_facades(source, [job.facades[f["facade_id"]] for f in done],
                              [opening_from_dict(f["facade_id"], d) for f in done for d in f.get("openings", [])])
    except Exception:  # noqa: BLE001 - an optimisation: the writer cuts what is missing
        return outcome
    t = _now()
    payload = {**payload, LOD3_CUT_KEY: records,
               "timings": {**payload.get("timings", {}), "lod3_cut": round(t[0] - c0[0], 4)},
               "cpu_timings": {**payload.get("cpu_timings", {}), "lod3_cut": round(t[1] - c0[1], 4)}}
    return replace(outcome, payload=payload)


# ----------------------------------------------------------------------------- the step


def _now() -> tuple[float, float]:
    """(wall, CPU) seconds: the CPU figure of a stage holds on a loaded machine, the wall one does not."""
    return time.perf_counter(), time.process_time()


@dataclass
class _Timer:
    seconds: dict = field(default_factory=lambda: defaultdict(float))
    cpu_seconds: dict = field(default_factory=lambda: defaultdict(float))

    def add(self, stage: str, t0: tuple[float, float]) -> tuple[float, float]:
        t = _now()
        self.seconds[stage] += t[0] - t0[0]
        self.cpu_seconds[stage] += t[1] - t0[1]
        return t


def _detections_to_openings(dets, rect, facade_id, pano_id, captured_at) -> list[Opening]:
    out = []
    for d in dets:
        uv = rect.px_to_uv(np.asarray(d.polygon_px, float))
        x, y = uv[:, 0], uv[:, 1]
        if np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) < 0:  # image y points down
            uv = uv[::-1].copy()
        out.append(Opening(facade_id, d.kind, uv, float(d.score), pano_id, captured_at, d.glazing_fraction))
    return out


def _detect(detector_spec: str, image, valid, m_per_px, image_path: Path, resample_labels):
    """Detections in one view's image (rectified façade or crop): the detector's, or, for the
    oracle, the truth labels of ``image_path`` resampled into the view by ``resample_labels``
    (given instance * 4 + class in one array, so that one resampling serves both layers)."""
    det = _detector(detector_spec)
    if detector_spec != "oracle":
        return det.detect(image, valid, m_per_px)
    ids, classes = _labels(image_path)
    both = resample_labels(ids.astype(np.int64) * 4 + classes)
    return det.detect_labels(both // 4, both % 4, valid, m_per_px)


def _view_spherical(job, facade, cand, timer, t0, building_index):
    """Rectify, detect and convert one view with the exact camera."""
    opts = job.options
    pano = job.panoramas[cand.image_id]
    # one width per panorama (the largest its views need, chosen over every façade, so a
    # building's result never depends on which other buildings run): one decode per worker
    image, usable = _decoded(pano.record.image_path, job.decode_widths[cand.image_id])
    t0 = timer.add("decode", t0)
    cam = pano.camera(image.shape[1])
    rect = rectify_facade(facade, image, cam, px_per_m=opts.px_per_m, raycaster=_raycaster(job),
                          facade_building_id=building_index, usable=usable, panorama_id=cand.image_id,
                          source_density=False)  # nothing downstream reads it
    t0 = timer.add("rectify", t0)
    dets = _detect(opts.detector, rect.image, rect.valid, rect.m_per_px, pano.record.image_path,
                   lambda L: rectify_labels(facade, L, pano.camera(L.shape[1]), px_per_m=rect.px_per_m))
    t0 = timer.add("detect", t0)
    raw = _detections_to_openings(dets, rect, facade.facade_id, cand.image_id, pano.record.captured_at)
    return rect, image, cam, dets, raw, t0


def _view_paper(job, facade, cand, timer, t0):
    """The paper's baseline: perspective crop, estimated camera, back-projection."""
    opts = job.options
    pano = job.panoramas[cand.image_id]
    image, usable = _decoded(pano.record.image_path, job.native_widths[cand.image_id])
    if usable.shape != image.shape[:2]:  # the crop wants the mask at the image's size
        usable = _enlarged(usable, image.shape[:2])
    t0 = timer.add("decode", t0)
    cam = pano.camera(image.shape[1])
    crop = perspective_crop(image, cam, facade, panorama_valid=usable, panorama_id=cand.image_id)
    paper_cam = estimate_paper_camera(crop, facade)
    t0 = timer.add("rectify", t0)
    # the paper knows no metric scale in the crop: judge sizes at the façade's mean density
    m_per_px = facade.area_m2 ** 0.5 / max(float(crop.facade_mask.sum()) ** 0.5, 1.0)
    dets = _detect(opts.detector, crop.image, crop.valid & crop.facade_mask, m_per_px, pano.record.image_path,
                   lambda L: _crop_labels(L, pano.camera(L.shape[1]), crop))
    t0 = timer.add("detect", t0)
    raw = openings_from_crop(dets, crop, facade, paper_cam, panorama_id=cand.image_id,
                             captured_at=pano.record.captured_at)
    return (crop, paper_cam), image, cam, dets, raw, t0


def _view_photo(job, facade, cand, timer, t0, building_index):
    """Rectify (one remap), detect and convert one view of a perspective photo."""
    opts = job.options
    photo = job.panoramas[cand.image_id]
    path = photo.record.image_path
    want = decode_width(job.native_widths[cand.image_id], cand.m_per_px, opts.px_per_m, opts.decode_margin)
    cache = worker_cache("facadex-photos", max_items=16, max_bytes=256 * 2**20, sizeof=lambda v: v.nbytes)
    key = (str(path), decoded_width(job.native_widths[cand.image_id], want))
    image = cache.get(key)
    if image is None:
        image = decode_panorama(path, min_width=key[1], equirectangular=False)
        cache.put(key, image)
    t0 = timer.add("decode", t0)
    cam = photo.photo_camera(image.shape[1], image.shape[0])
    rect = rectify_perspective(facade, image, cam, px_per_m=opts.px_per_m, raycaster=_raycaster(job),
                               facade_building_id=building_index, panorama_id=cand.image_id)
    t0 = timer.add("rectify", t0)
    dets = _detect(opts.detector, rect.image, rect.valid, rect.m_per_px, path,
                   lambda L: rectify_perspective_labels(facade, L, photo.photo_camera(L.shape[1], L.shape[0]),
                                                        px_per_m=rect.px_per_m))
    t0 = timer.add("detect", t0)
    raw = _detections_to_openings(dets, rect, facade.facade_id, cand.image_id, photo.record.captured_at)
    return rect, image, cam, dets, raw, t0


def _crop_labels(labels, camera, crop) -> np.ndarray:
    """A label panorama seen through a crop's (true) perspective camera, nearest neighbour."""
    pin = crop.camera
    xs, ys = np.meshgrid(np.arange(pin.width, dtype=float), np.arange(pin.height, dtype=float))
    rays = pin.pixel_to_ray(np.stack([xs, ys], axis=-1))
    col, row = vector_to_pixel(rays @ camera.R_local_from_cam, labels.shape[1])
    c = np.mod(np.round(col).astype(int), labels.shape[1])
    r = np.clip(np.round(row).astype(int), 0, labels.shape[0] - 1)
    return labels[r, c]


def _process_view(job, facade, cand, timer, building_index, reg):
    """One (façade, panorama) pair: openings, scores and (optionally) report pictures."""
    opts = job.options
    t0 = _now()
    if opts.camera_model == "paper":
        (crop, paper_cam), image, cam, dets, raw, t0 = _view_paper(job, facade, cand, timer, t0)
        rect = None
    else:
        view = _view_photo if job.panoramas[cand.image_id].is_perspective else _view_spherical
        rect, image, cam, dets, raw, t0 = view(job, facade, cand, timer, t0, building_index)
    ops = regularise(raw, facade, reg)
    t0 = timer.add("regularise", t0)
    residual = job.pose_residual_px.get(cand.image_id)
    row = {"panorama_id": cand.image_id, "distance_m": round(cand.distance_m, 2),
           "angle_deg": round(cand.angle_deg, 1), "visible_fraction": round(cand.visible_fraction, 3),
           "score": round(cand.score, 4), "pose_residual_px": residual, "pose_weight": round(pose_weight(residual), 4),
           "n_detections": len(dets), "frds": None}
    # FRDS (paper Eq. 5): the final openings re-projected into the view the detector looked
    # at, against the detector's own instances there (as circular as the paper's score)
    if dets:
        if rect is not None:
            ref = fill_polygons([np.asarray(d.polygon_px, float) for d in dets], rect.shape)
            row["frds"] = round(frds(reproject_openings_to_rectified(ops, rect), ref, valid=rect.valid), 4)
        else:
            ref = fill_polygons([np.asarray(d.polygon_px, float) for d in dets], crop.shape)
            row["frds"] = round(frds_for_facade(ops, facade, as_pinhole(paper_cam), ref,
                                                valid=crop.valid & crop.facade_mask), 4)
    t0 = timer.add("score", t0)
    if job.report_dir:
        try:
            row.update(_report_images(job, facade, rect, crop if rect is None else None, image, cam, ops, dets,
                                      cand.image_id))
        except Exception as exc:  # noqa: BLE001 - a picture never costs the result
            row["report_error"] = f"{type(exc).__name__}: {exc}"
        timer.add("report", t0)
    return row, ViewOpenings(cand.image_id, cand.score * pose_weight(residual), tuple(ops), rect)


def process_building(building_id: str, job: PreparedJob) -> TaskOutcome:
    """Openings for every façade of one building (see the module docstring)."""
    t_start = time.perf_counter()
    timer = _Timer()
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
        if not cands:
            facades_out.append({"facade_id": fid, "status": "skipped",
                                "reason": job.rejections.get(fid, "no usable view"),
                                "area_m2": round(facade.area_m2, 3)})
            continue
        views, view_rows, errors = [], [], []
        for cand in cands:
            try:
                row, view = _process_view(job, facade, cand, timer, building_index, reg)
            except Exception as exc:  # noqa: BLE001 - this view is lost, the others go on
                errors.append(f"{cand.image_id}: {type(exc).__name__}: {exc}")
                view_rows.append({"panorama_id": cand.image_id, "error": errors[-1]})
                continue
            view_rows.append(row)
            views.append(view)
        if not views:
            facades_out.append({"facade_id": fid, "status": "failed", "reason": "; ".join(errors)[:300],
                                "views": view_rows, "area_m2": round(facade.area_m2, 3)})
            continue
        t0 = _now()
        # the views on their common frame, once: fused there, how far they agree there, and
        # each view's move onto it (its pose's disagreement with the others, as the openings see it)
        moved, moves = register_views(views)
        fused = regularise(fuse_views(moved, register=False), facade, reg) if len(views) > 1 else list(views[0].openings)
        agreement = view_agreement(moved, facade)
        for row, m in zip((r for r in view_rows if "error" not in r), moves):
            row["registration_shift_m"] = [round(float(m[0]), 3), round(float(m[1]), 3)] if len(views) > 1 else None
        timer.add("fuse", t0)
        win_area = sum(o.area_m2 for o in fused if o.kind == "window")
        facades_out.append({
            "facade_id": fid, "status": "done", "views": view_rows,
            "area_m2": round(facade.area_m2, 3),
            # WWR = window area / wall area (doors not counted), as in the LOD3 attributes
            "wwr": round(win_area / facade.area_m2, 4) if facade.area_m2 > 0 else 0.0,
            "door_area_m2": round(sum(o.area_m2 for o in fused if o.kind == "door"), 3),
            "n_windows": sum(o.kind == "window" for o in fused),
            "n_doors": sum(o.kind == "door" for o in fused),
            # how far the views agree (mask IoU in the wall, None with one view), and the
            # façade's confidence (best pose weight × agreement)
            "agreement": agreement,
            "agreement_unregistered": view_agreement(views, facade),
            "confidence": facade_confidence([r["pose_weight"] for r in view_rows if "pose_weight" in r], agreement),
            "openings": [opening_to_dict(o) for o in fused],
        })
    payload = {"facades": facades_out, "timings": {k: round(v, 4) for k, v in timer.seconds.items()},
               "cpu_timings": {k: round(v, 4) for k, v in timer.cpu_seconds.items()}}
    seconds = time.perf_counter() - t_start
    if any(f["status"] == "done" for f in facades_out):
        return TaskOutcome.done(building_id, payload, seconds=seconds)
    reasons = "; ".join(sorted({f["reason"] for f in facades_out}))[:300]
    if any(f["status"] == "failed" for f in facades_out):
        return TaskOutcome.failed(building_id, reasons, payload, seconds=seconds)
    return TaskOutcome.skipped(building_id, reasons, payload, seconds=seconds)


def view_agreement(views: list[ViewOpenings], facade: Facade) -> float | None:
    """Weighted mean mask IoU, in the wall, of every pair of a façade's views (None with one).

    The views as given: :func:`process_building` passes them moved onto their common frame
    (:func:`facadex.reconstruct.fusion.register_views`, as fused), where the agreement is
    that of the openings fused rather than of the poses' offsets, and as they come
    (``agreement_unregistered``).
    """
    pairs = pair_weights(views)
    if not pairs:
        return None
    ious = [cross_view_agreement(views[i].openings, views[j].openings, region_uv=facade.polygon_uv).mask_iou
            for i, j, _ in pairs]
    w = np.array([max(p[2], 1e-9) for p in pairs])
    return round(float(np.dot(w, ious) / w.sum()), 4)


def _report_images(job, facade, rect, crop, image, cam, ops, dets, panorama_id) -> dict:
    """Pictures for the report: the view the detector saw, and the panorama around the façade."""
    root = Path(job.report_dir)
    stem = _safe(f"{facade.facade_id}__{panorama_id}")
    r_rel, p_rel = f"img/{stem}_rect.jpg", f"img/{stem}_pano.jpg"
    raw = [np.asarray(d.polygon_px) for d in dets]
    view = draw_on_rectified(rect, ops, raw) if rect is not None else draw_on_crop(crop, facade, ops, raw)
    write_image(root / r_rel, view)
    write_image(root / p_rel, draw_on_panorama(image, cam, facade, ops))
    return {"image_rectified": r_rel, "image_panorama": p_rel}


def opening_to_dict(o: Opening) -> dict:
    return {"kind": o.kind, "polygon_uv": np.round(o.polygon_uv, 4).tolist(), "score": round(float(o.score), 4),
            "panorama_id": o.panorama_id, "captured_at": o.captured_at,
            "glazing_fraction": None if o.glazing_fraction is None else round(float(o.glazing_fraction), 3)}


def opening_from_dict(facade_id: str, d: dict) -> Opening:
    return Opening(facade_id, d["kind"], np.asarray(d["polygon_uv"], float), d.get("score", 1.0),
                   d.get("panorama_id"), d.get("captured_at"), d.get("glazing_fraction"))
