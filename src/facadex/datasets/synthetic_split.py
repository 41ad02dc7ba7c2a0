"""Rectified synthetic façades with truth, for scoring detectors (needs facadex.synthetic).

A procedural street (:func:`facadex.synthetic.street.make_street`) is rendered from some
of its camera spots (:func:`facadex.synthetic.render.render_panorama`); each façade that
faces a camera within ``max_angle_deg`` and ``max_distance_m`` is rectified at 20 px/m
with the project's own :func:`facadex.panorama.rectify.rectify_facade`, and the
renderer's instance / class truth with :func:`~facadex.panorama.rectify.rectify_labels`
(nearest neighbour). Occlusion comes from the renderer's depth: a rectified pixel is valid
only where the rendered range matches the range to the façade point within 0.3 m, so
trees, cars, poles and other buildings in front are masked, as the pipeline's ray caster
would mask them. Each sample has the fields :func:`facadex.detect.evaluate.evaluate`
reads (``image, valid, m_per_px, classes, instances, instance_kinds``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from facadex.geometry.spherical import SphericalCamera
from facadex.panorama.rectify import facade_sampling, rectify_facade, rectify_labels
from facadex.synthetic.render import render_panorama
from facadex.synthetic.scene import texture_with_photos
from facadex.synthetic.street import make_street


@dataclass(frozen=True)
class SyntheticFacade:
    name: str
    image: np.ndarray = field(repr=False)
    valid: np.ndarray = field(repr=False)
    classes: np.ndarray = field(repr=False)
    instances: np.ndarray = field(repr=False)
    instance_kinds: tuple[str, ...]
    m_per_px: float


def _compact(ids: np.ndarray, classes: np.ndarray, valid: np.ndarray):
    """Instance ids renumbered 1..K in order, with each one's majority class name."""
    pos = ids > 0
    uniq = np.unique(ids[pos])
    out = np.zeros(ids.shape, np.int32)
    kinds = []
    for k, u in enumerate(uniq, start=1):
        m = ids == u
        out[m] = k
        votes = np.bincount(classes[m].clip(0, 2).astype(np.int64), minlength=3)
        kinds.append("door" if votes[2] > votes[1] else "window")
    return out, tuple(kinds)


def street_plan(seeds, kind="mixed", width=4096) -> list[tuple[int, str, int]]:
    """``(seed, kind, width)`` per street: kinds cycle over the seeds, widths over rounds of
    kinds, so every kind meets every width.

    >>> street_plan(range(6), ("canal", "modern", "mixed"), (2048, 4096))[:4]
    [(0, 'canal', 2048), (1, 'modern', 2048), (2, 'mixed', 2048), (3, 'canal', 4096)]
    """
    widths = [width] if np.isscalar(width) else list(width)
    kinds = [kind] if isinstance(kind, str) else list(kind)
    return [(int(seed), kinds[k % len(kinds)], int(widths[(k // len(kinds)) % len(widths)]))
            for k, seed in enumerate(seeds)]


def synthetic_facades(seeds=(1, 2), n_buildings: int = 6, width=4096, cameras_per_scene: int = 2,
                      px_per_m: float = 20.0, max_angle_deg: float = 50.0, max_distance_m: float = 30.0,
                      min_valid_fraction: float = 0.3, kind="mixed", photos=None, photo_fraction: float = 0.5):
    """Yield ``(name, SyntheticFacade)`` pairs (see the module text).

    ``width`` and ``kind`` are one value or a sequence (panorama widths in pixels, street
    kinds of :func:`~facadex.synthetic.street.make_street`): the kinds cycle over the seeds
    and the widths over rounds of kinds, so every kind meets every width (seed ``k`` gets
    ``kind[k % K]`` and ``width[(k // K) % W]``, :func:`street_plan`). With
    ``photos`` (``(rgb, boxes, kinds)`` triples, e.g. from
    :func:`facadex.datasets.cmp_photos.load_cmp_facade`) about ``photo_fraction`` of each
    street's façades wear a real photo (:func:`facadex.synthetic.scene.texture_with_photos`).
    """
    plan = street_plan(seeds, kind, width)
    several_widths = len({w for _, _, w in plan}) > 1
    for seed, street_kind, pano_width in plan:
        scene = make_street(seed, n_buildings=n_buildings, kind=street_kind)
        if photos:
            scene = texture_with_photos(scene, photos, seed, fraction=photo_fraction)
        spots = scene.cameras
        pick = np.linspace(0, len(spots) - 1, min(cameras_per_scene, len(spots))).round().astype(int)
        for si in sorted(set(pick.tolist())):
            spot = spots[si]
            pano = render_panorama(scene, spot.position, spot.heading_deg, 0.0, 0.0, pano_width, seed=seed * 100 + si)
            cam = SphericalCamera.from_pose(spot.position, spot.heading_deg, 0.0, 0.0, pano_width)
            for f in scene.facades:
                c = f.centroid_local
                d = c - spot.position
                dist = np.linalg.norm(d[:2])
                n = f.normal_at(np.array([np.mean(f.u_range)]))[0]
                cosang = -(d[:2] @ n[:2]) / max(dist * np.linalg.norm(n[:2]), 1e-9)
                if dist > max_distance_m or cosang < np.cos(np.radians(max_angle_deg)):
                    continue
                # one mapping for the image and the three truth layers
                sampling = facade_sampling(f, cam, px_per_m=px_per_m)
                rect = rectify_facade(f, pano.rgb, cam, sampling=sampling)
                if rect.valid.mean() < min_valid_fraction:
                    continue
                ids = rectify_labels(f, pano.instance_ids, cam, sampling=sampling)
                cls = rectify_labels(f, pano.classes, cam, sampling=sampling)
                rng_px = rectify_labels(f, pano.depth, cam, sampling=sampling, fill=np.inf)
                expect = np.linalg.norm(sampling.points - spot.position, axis=-1)
                valid = rect.valid & (np.abs(rng_px - expect) < 0.3)
                if valid.mean() < min_valid_fraction or not (ids[valid] > 0).any():
                    continue
                inst, kinds = _compact(ids, cls, valid)
                cls3 = np.where(inst > 0, cls, 0).astype(np.uint8)
                name = f"{f.facade_id}@{si}w{pano_width}" if several_widths else f"{f.facade_id}@{si}"
                yield (name,
                       SyntheticFacade(name, rect.image, valid, cls3, inst, kinds, rect.m_per_px))
