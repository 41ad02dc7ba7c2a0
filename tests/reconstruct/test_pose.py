"""Pose refinement on synthetic streets: the renderer gives the exact pose.

Each scene is a procedural street (``make_street``) rendered at 2048 px from one of its
camera spots; the metadata pose handed to :func:`refine_pose` is the true one perturbed by
up to ±1 m in x/y, ±0.5 m in z and ±1° in heading (fixed draws, so the test is repeatable).

Run ``.venv/bin/python -m tests.reconstruct.test_pose`` to print the before/after errors
over 12 perturbed cases and the runtime; ``benchmarks/bench_pose.py`` times one refinement
(CPU and wall; no test asserts a time).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from facadex.errors import ImageError, InputError
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.pose import CONFIRMED, PoseRefinement, corrected_panorama, refine_pose

WIDTH = 2048
SCENES = [(1, "mixed"), (2, "canal"), (3, "modern")]


@dataclass(frozen=True)
class Case:
    scene: object
    image: np.ndarray
    position: np.ndarray
    heading_deg: float


def _render(seed: int, kind: str) -> Case:
    from facadex.synthetic.render import render_panorama
    from facadex.synthetic.street import make_street

    sc = make_street(seed, 8, kind)
    cam = sc.cameras[len(sc.cameras) // 2]
    r = render_panorama(sc, cam.position, cam.heading_deg, 0.0, 0.0, WIDTH, seed=seed, threads=1)
    return Case(sc, r.rgb, cam.position.copy(), float(cam.heading_deg))


def placed_at(position, heading_deg, image_id="pano") -> PlacedPanorama:
    rec = PanoramaRecord(image_id, Path(f"{image_id}.jpg"), 52.37, 4.90, heading_deg)
    return PlacedPanorama(rec, np.asarray(position, float), float(heading_deg), "camera_z_m")


def perturbations(n: int, seed: int = 7) -> np.ndarray:
    """``(n, 4)`` draws of (dx, dy, dz, dheading): ±1 m, ±1 m, ±0.5 m, ±1°."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (n, 4)) * np.array([1.0, 1.0, 0.5, 1.0])


def errors(res: PoseRefinement, case: Case) -> tuple[float, float, float]:
    d = res.position - case.position
    return float(np.hypot(d[0], d[1])), float(abs(d[2])), float(abs(res.heading_grid_deg - case.heading_deg))


@pytest.fixture(scope="module")
def cases() -> list[Case]:
    return [_render(s, k) for s, k in SCENES]


def test_perturbed_poses_are_corrected(cases):
    pert = perturbations(2 * len(cases))
    for i, d in enumerate(pert):
        case = cases[i % len(cases)]
        placed = placed_at(case.position + d[:3], case.heading_deg + d[3])
        res = refine_pose(case.image, placed, case.scene.facades)
        eh, ez, ea = errors(res, case)
        assert res.accepted and res.reason == "ok", (i, res.reason)
        assert res.starts == 11  # metre-sized errors take the multi-start path
        assert eh < 0.25 and ez < 0.15 and ea < 0.2, (i, eh, ez, ea)
        # the error fell by far more than half, and the cost clearly
        assert eh < 0.3 * np.hypot(d[0], d[1]) + 0.05
        assert res.cost_after < 0.6 * res.cost_before and res.n_edges >= 300
        np.testing.assert_allclose(res.delta[:3], res.position - placed.position, atol=1e-12)
        assert res.delta[3] == pytest.approx(res.heading_grid_deg - placed.heading_grid_deg, abs=1e-12)
        fixed = res.apply(placed)
        assert fixed.record is placed.record and fixed.z_source == placed.z_source
        np.testing.assert_array_equal(fixed.position, res.position)
        assert fixed.heading_grid_deg == res.heading_grid_deg
        other = corrected_panorama(placed, res)
        np.testing.assert_array_equal(other.position, fixed.position)
        assert other.heading_grid_deg == fixed.heading_grid_deg


def test_gps_errors_beyond_three_metres_are_corrected_or_left_alone(cases):
    """2-3 sigma GPS draws (a 3.2 m one came up in the accuracy benchmark) lie inside the
    bounds: most are corrected, and one that is not keeps its original pose."""
    shifts = np.array([[3.0, -1.1, 0.2, 0.7], [-2.2, 2.4, -0.2, -0.5], [0.5, 3.4, 0.1, 0.3]])
    corrected = 0
    for case in cases:
        for d in shifts:
            placed = placed_at(case.position + d[:3], case.heading_deg + d[3])
            res = refine_pose(case.image, placed, case.scene.facades)
            eh, ez, ea = errors(res, case)
            if res.accepted:
                assert eh < 0.25 and ez < 0.15 and ea < 0.2, (d, eh, ez, ea)
                corrected += 1
            else:
                np.testing.assert_array_equal(res.position, placed.position)
    assert 7 <= corrected <= 9


def test_exact_pose_stays_put(cases):
    for case in cases:
        placed = placed_at(case.position, case.heading_deg)
        res = refine_pose(case.image, placed, case.scene.facades)
        # the fitted correction itself is tiny, and nothing clearly better is found
        assert np.hypot(res.delta[0], res.delta[1]) < 0.06 and abs(res.delta[2]) < 0.03 and abs(res.delta[3]) < 0.1
        assert 0.3 < res.cost_before < 2.5
        # recognised as good before any fit: its edges (fit and held-out points) already fit
        assert res.starts == 0 and res.cost_after == res.cost_before
        eh, ez, ea = errors(res, case)
        assert eh < 0.06 and ez < 0.03 and ea < 0.1
        # the judge confirms the given pose: the held-out points end good, and a fit that is
        # not clearly better is not applied
        assert res.accepted and res.reason == CONFIRMED, res.reason
        np.testing.assert_array_equal(res.position, case.position)
        assert res.heading_grid_deg == case.heading_deg
        assert 0.0 < res.held_out_after <= 2.0 and res.residual_px == res.held_out_before


def test_raycaster_and_usable_mask_path(cases):
    from facadex.citymodel.mesh import building_triangles
    from facadex.geometry.raycast import RayCaster

    case = cases[0]
    rc = RayCaster.from_building_mesh(building_triangles(case.scene.model))
    usable = np.ones((WIDTH // 4, WIDTH // 2), bool)
    usable[int(0.8 * usable.shape[0]):] = False  # a car mask band below the horizon
    d = np.array([0.8, -0.6, 0.3, -0.8])
    placed = placed_at(case.position + d[:3], case.heading_deg + d[3])
    res = refine_pose(case.image, placed, case.scene.facades, raycaster=rc, usable=usable)
    eh, ez, ea = errors(res, case)
    assert res.accepted and eh < 0.25 and ez < 0.15 and ea < 0.2


def test_noisy_jpeg_car_masked_larger_panorama():
    """Sensor noise, JPEG, a darker exposure, the recording car's mask, a 3072-px input."""
    from facadex.panorama.validity import usable_mask
    from facadex.synthetic.render import render_panorama
    from facadex.synthetic.street import make_street

    sc = make_street(12, 10, "canal")
    cam = sc.cameras[1]
    r = render_panorama(sc, cam.position, cam.heading_deg, 0.0, 0.0, 3072, seed=12, threads=1, noise=4.0,
                        jpeg_quality=80, exposure=0.8, car_mask=True)
    case = Case(sc, r.rgb, cam.position.copy(), float(cam.heading_deg))
    d = np.array([-0.66, 1.39, -0.45, 1.6])
    placed = placed_at(cam.position + d[:3], cam.heading_deg + d[3])
    res = refine_pose(r.rgb, placed, sc.facades, usable=usable_mask(r.rgb))
    eh, ez, ea = errors(res, case)
    assert res.accepted and res.work_width == 2048
    assert eh < 0.25 and ez < 0.15 and ea < 0.2, (eh, ez, ea)


def test_error_beyond_the_bounds_is_rejected(cases):
    case = cases[1]
    placed = placed_at(case.position + np.array([0.9, -0.9, 0.0]), case.heading_deg + 1.0)
    res = refine_pose(case.image, placed, case.scene.facades, max_shift_m=0.3, max_heading_deg=0.3)
    assert not res.accepted
    assert res.reason == "correction at the bounds", res.reason
    assert np.all(np.abs(res.delta[:2]) <= 0.3 + 1e-9) and abs(res.delta[3]) <= 0.3 + 1e-9
    np.testing.assert_array_equal(res.position, placed.position)
    assert res.heading_grid_deg == placed.heading_grid_deg
    assert res.apply(placed).heading_grid_deg == placed.heading_grid_deg


def test_no_contrast_or_no_facades_is_rejected(cases):
    case = cases[0]
    placed = placed_at(case.position, case.heading_deg)
    flat = np.full((WIDTH // 2, WIDTH, 3), 128, np.uint8)
    res = refine_pose(flat, placed, case.scene.facades)
    assert not res.accepted and "contrasting" in res.reason
    np.testing.assert_array_equal(res.position, placed.position)
    res = refine_pose(case.image, placed, [])
    assert not res.accepted and res.reason == "no façade outline"


def test_bad_inputs_raise(cases):
    case = cases[0]
    placed = placed_at(case.position, case.heading_deg)
    with pytest.raises(ImageError):
        refine_pose(np.zeros((100, 100, 3), np.uint8), placed, case.scene.facades)
    with pytest.raises(InputError):
        refine_pose(case.image, placed, case.scene.facades, usable=np.ones((10, 10), bool))


def test_refinement_at_2048_is_repeatable(cases):
    """The case benchmarks/bench_pose.py times: corrected, and the same answer twice."""
    case = cases[2]
    d = perturbations(1, seed=3)[0]
    placed = placed_at(case.position + d[:3], case.heading_deg + d[3])
    first = refine_pose(case.image, placed, case.scene.facades)
    second = refine_pose(case.image, placed, case.scene.facades)
    eh, ez, ea = errors(first, case)
    assert first.accepted and eh < 0.25 and ez < 0.15 and ea < 0.2, (eh, ez, ea)
    np.testing.assert_array_equal(second.position, first.position)
    assert second.heading_grid_deg == first.heading_grid_deg and second.cost_after == first.cost_after


def test_analytic_jacobian_matches_finite_differences():
    from facadex.geometry.rotation import R_local_from_cam
    from facadex.reconstruct.pose import _pose, _project, _project_jacobian

    rng = np.random.default_rng(1)
    X = rng.normal(size=(50, 3)) * 10.0
    C0, R0 = np.array([1.0, 2.0, 1.5]), R_local_from_cam(30.0, 2.0, 1.0)
    p = np.array([0.1, -0.2, 0.05, 0.7])
    col, row, jc, jr = _project_jacobian(X, *_pose(C0, R0, p), 2048)
    c_ref, r_ref, _ = _project(X, *_pose(C0, R0, p), 2048)
    np.testing.assert_allclose(col, c_ref, atol=1e-9)
    np.testing.assert_allclose(row, r_ref, atol=1e-9)
    for j in range(4):
        e = np.zeros(4)
        e[j] = 1e-6
        ca, ra, _ = _project(X, *_pose(C0, R0, p + e), 2048)
        cb, rb, _ = _project(X, *_pose(C0, R0, p - e), 2048)
        np.testing.assert_allclose(jc[:, j], (np.mod(ca - cb + 1024, 2048) - 1024) / 2e-6, atol=1e-5, rtol=1e-5)
        np.testing.assert_allclose(jr[:, j], (ra - rb) / 2e-6, atol=1e-5, rtol=1e-5)
    assert np.abs(jc).max() > 10.0  # not trivially zero


def test_real_amsterdam_panorama(shared_data):
    """Panorama 000149 and the Kattenburg tower (tests/panorama/test_amsterdam_camera.py).

    The hand-made tower-edge fit there finds dy +0.56 m (towards the tower) and leaves the
    tower's edges 5.0 px (median, 8000-px panorama) off, from 19.4 px; the library fit,
    using every façade of the model, must agree on the shift and bring the edges as close.
    """
    from tests.panorama.test_amsterdam_camera import load_scene, measure_edges, tower_facade

    sc = load_scene(shared_data)
    res = refine_pose(sc.image, sc.placed, sc.facades, usable=sc.usable)
    assert res.accepted, res.reason
    assert 0.35 < res.delta[1] < 0.8 and abs(res.delta[0]) < 0.3 and abs(res.delta[2]) < 0.3 and abs(res.delta[3]) < 0.6
    tower = tower_facade(sc)
    before = measure_edges(sc.image, sc.camera, tower)
    after = measure_edges(sc.image, res.apply(sc.placed).camera(sc.image.shape[1]), tower)
    b = np.median(np.abs(before.error_px())[before.keep])
    a = np.median(np.abs(after.error_px())[after.keep])
    assert 15.0 < b < 25.0 and 2.0 < a < 8.0


def main() -> None:  # pragma: no cover - a report, run by hand
    scenes = [(1, "mixed"), (2, "canal"), (3, "modern"), (4, "mixed"), (5, "canal"), (6, "modern")]
    cs = [_render(s, k) for s, k in scenes]
    pert = perturbations(12, seed=11)
    rows = []
    for i, d in enumerate(pert):
        case = cs[i % len(cs)]
        placed = placed_at(case.position + d[:3], case.heading_deg + d[3])
        t, tc = time.perf_counter(), time.process_time()
        res = refine_pose(case.image, placed, case.scene.facades)
        dt, dtc = time.perf_counter() - t, time.process_time() - tc
        eh, ez, ea = errors(res, case)
        rows.append((np.hypot(d[0], d[1]), abs(d[2]), abs(d[3]), eh, ez, ea, dt, res.accepted, dtc))
        print(f"{scenes[i % len(cs)]} before h {rows[-1][0]:.3f} m z {rows[-1][1]:.3f} m hd {rows[-1][2]:.3f}° → "
              f"after h {eh:.3f} m z {ez:.3f} m hd {ea:.3f}°  {res.reason} n={res.n_edges} "
              f"cost {res.cost_before:.2f}→{res.cost_after:.2f} px  {dt:.2f} s")
    a = np.array(rows, float)
    med = np.median(a, axis=0)
    print(f"median before: h {med[0]:.3f} m, z {med[1]:.3f} m, heading {med[2]:.3f}°; "
          f"after: h {med[3]:.3f} m, z {med[4]:.3f} m, heading {med[5]:.3f}°; max after h {a[:, 3].max():.3f} m, "
          f"heading {a[:, 5].max():.3f}°; wall median {med[6]:.2f} s, max {a[:, 6].max():.2f} s; CPU median {med[8]:.2f} s, max {a[:, 8].max():.2f} s; accepted {int(a[:, 7].sum())}/{len(a)}")


if __name__ == "__main__":  # pragma: no cover
    main()
