"""The rescue of a refused fit (:func:`refine_pose`), its decisions checked on a stubbed fit.

:func:`facadex.reconstruct.pose.fit_pose` and :func:`~facadex.reconstruct.level.measure_tilt`
are replaced by stand-ins that record what they were asked and answer as told, so each
branch of the rescue is tested exactly: which levelling the height search runs with, when a
measured levelling is kept, where the height window stops, that photos are not rescued and
that a failed measurement keeps the first fit's refusal.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from facadex.geometry.perspective import RadialIntrinsics
from facadex.geometry.rotation import R_local_from_cam
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct import pose
from facadex.reconstruct.level import Tilt

IMAGE = np.zeros((64, 128, 3), np.uint8)
GROUND = 1.0
Z0 = 3.5  # the table's camera elevation: 2.5 m above GROUND


@dataclass(frozen=True)
class _Wall:
    """A façade stand-in: a 10 × 8 m wall in the x-z plane standing on GROUND."""

    polygon_uv: tuple = ((0.0, 0.0), (10.0, 0.0), (10.0, 8.0), (0.0, 8.0))

    def to_local(self, uv):
        uv = np.asarray(uv, float)
        return np.stack([uv[:, 0], np.full(len(uv), 12.0), uv[:, 1] + GROUND], axis=1)


FACADES = [_Wall()]


def _refusal(placed, **kw) -> pose.PoseRefinement:
    base = dict(position=np.asarray(placed.position, float), heading_grid_deg=placed.heading_grid_deg,
                delta=np.zeros(4), cost_before=4.0, cost_after=4.0, n_edges=200, accepted=False,
                reason="held-out edges rose", held_out_before=4.0, held_out_after=4.5)
    return pose.PoseRefinement(**{**base, **kw})


def _acceptance(placed, dz) -> pose.PoseRefinement:
    return _refusal(placed, position=np.asarray(placed.position, float) + [0.0, 0.0, dz], accepted=True,
                    reason="ok", delta=np.array([0.0, 0.0, dz, 0.0]), held_out_after=1.0, height_searched=True)


class _Fit:
    """``fit_pose`` stand-in: answers each call with ``answer(call_number, placed, options)``."""

    def __init__(self, answer):
        self.answer, self.calls = answer, []

    def __call__(self, image, placed, facades, **options):
        self.calls.append((placed, options))
        return self.answer(len(self.calls), placed, options)


def _tilt(pitch_deg, roll_deg, se_deg=0.05) -> Tilt:
    up = R_local_from_cam(0.0, pitch_deg, roll_deg).T @ np.array([0.0, 0.0, 1.0])
    return Tilt(up, pitch_deg, roll_deg, se_deg, 80, 128)


def _placed(pitch_deg=0.0, roll_deg=0.0, intrinsics=None) -> PlacedPanorama:
    rec = PanoramaRecord("pano", Path("pano.jpg"), 52.37, 4.90, 10.0, pitch_deg, roll_deg, intrinsics=intrinsics)
    return PlacedPanorama(rec, np.array([2.0, 0.0, Z0]), 10.0, "camera_z_m")


@pytest.fixture
def no_tilt(monkeypatch):
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: pytest.fail("the levelling was measured"))


def test_the_height_search_runs_with_a_confirmed_level_option(monkeypatch, no_tilt):
    """The first fit confirmed ``level=`` (levelled) but was refused: the height search is
    fitted with that levelling, so the accepted height belongs to the pitch and roll applied."""
    placed = _placed()

    def answer(n, p, options):
        if n == 1:
            return _refusal(p, levelled=True, level_deg=(1.0, 0.5), level_held_out=2.0, level_table_held_out=4.0)
        return _acceptance(p, 3.0)

    fit = _Fit(answer)
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, placed, FACADES, level=(1.0, 0.5))
    assert len(fit.calls) == 2
    searched, options = fit.calls[1]
    assert (searched.record.pitch_deg, searched.record.roll_deg) == (1.0, 0.5)
    assert options["level"] is None
    assert r.accepted and r.levelled and r.level_deg == (1.0, 0.5)
    out = r.apply(placed)
    assert (out.record.pitch_deg, out.record.roll_deg) == (1.0, 0.5)
    assert out.position[2] == pytest.approx(Z0 + 3.0)
    assert "(levelled): accepted" in r.rescue


@pytest.mark.parametrize("levelled_held_out, kept", [(5.1, False), (4.9, True), (3.7, True)])
def test_a_refused_levelling_is_kept_unless_the_outline_contradicts_it(monkeypatch, levelled_held_out, kept):
    """A gross tilt (1.5° off the table's level) whose refit is refused: kept unless the
    held-out cost at the given position rises by more than ``LEVEL_VETO_PX`` (1 px): 4.0 →
    5.1 is vetoed, 4.0 → 4.9 and 4.0 → 3.7 are not. The height search (refused too) then
    runs with what was kept."""
    placed = _placed()
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: _tilt(1.5, 0.0))

    def answer(n, p, options):
        return _refusal(p, held_out_before=4.0 if n == 1 else levelled_held_out)

    fit = _Fit(answer)
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, placed, FACADES)
    assert not r.accepted and r.levelled == kept
    assert len(fit.calls) == 3
    assert fit.calls[1][0].record.pitch_deg == 1.5  # the levelled refit
    assert fit.calls[2][0].record.pitch_deg == (1.5 if kept else 0.0)  # the height search
    out = r.apply(placed)
    assert out.record.pitch_deg == (1.5 if kept else 0.0)
    np.testing.assert_array_equal(out.position, placed.position)
    assert ("not levelled (the outline contradicts it)" in r.rescue) != kept


def test_an_accepted_levelled_refit_is_kept(monkeypatch):
    placed = _placed(pitch_deg=1.0)
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: _tilt(0.0, 0.0))
    fit = _Fit(lambda n, p, o: _refusal(p) if n == 1 else replace(_acceptance(p, 0.0), held_out_before=4.0))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, placed, FACADES)
    assert r.accepted and r.levelled and r.level_deg == (0.0, 0.0) and len(fit.calls) == 2
    assert r.apply(placed).record.pitch_deg == 0.0


def test_a_small_tilt_is_not_levelled(monkeypatch):
    """0.5° off (under GROSS_TILT_DEG, 0.75°) though ten standard errors: the table's level stays."""
    placed = _placed()
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: _tilt(0.5, 0.0))
    fit = _Fit(lambda n, p, o: _refusal(p))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, placed, FACADES)
    assert not r.levelled and len(fit.calls) == 2  # the first fit and the height search
    assert "0.50° off the given levelling" in r.rescue


def test_the_height_window_stops_above_the_ground(monkeypatch, no_tilt):
    """Given 2.5 m above the ground, the ±5 m window's low end (−2.5 m: underground) is
    raised to the ground + 0.5 m (UNKNOWN_HEIGHT_RANGE_M's least height)."""
    placed = _placed()
    fit = _Fit(lambda n, p, o: _refusal(p))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, placed, FACADES, usable=np.zeros((32, 64), bool))  # tilt not measured
    lo, hi = fit.calls[1][1]["z_range"]
    assert lo == pytest.approx(GROUND + pose.UNKNOWN_HEIGHT_RANGE_M[0])
    assert hi == pytest.approx(Z0 + pose.RESCUE_HEIGHT_M)
    assert "-2.0 … +5 m (floored above the ground)" in r.rescue
    # high enough above the ground, the window is the full ±5 m
    far = replace(placed, position=np.array([2.0, 0.0, GROUND + 8.0]))
    fit.calls.clear()
    pose.refine_pose(IMAGE, far, FACADES, usable=np.zeros((32, 64), bool))
    assert fit.calls[1][1]["z_range"] == pytest.approx((GROUND + 3.0, GROUND + 13.0))


def test_a_photo_is_not_rescued(monkeypatch, no_tilt):
    photo = _placed(intrinsics=RadialIntrinsics(0.5, 704, 528))
    fit = _Fit(lambda n, p, o: _refusal(p))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, photo, FACADES)
    assert len(fit.calls) == 1 and not r.accepted and r.rescue == ""


def test_a_failed_levelling_measurement_keeps_the_refusal(monkeypatch):
    placed = _placed()

    def broken(*a, **k):
        raise cv2.error("LSD failed")

    monkeypatch.setattr(pose, "measure_tilt", broken)
    fit = _Fit(lambda n, p, o: _refusal(p))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, placed, FACADES)
    assert not r.accepted and not r.levelled and r.reason == "held-out edges rose"
    assert "vertical edges not measured: " in r.rescue and "LSD failed" in r.rescue
    assert len(fit.calls) == 2 and "height searched" in r.rescue


def test_a_refusal_for_want_of_evidence_is_not_rescued(monkeypatch, no_tilt):
    fit = _Fit(lambda n, p, o: _refusal(p, reason="too few contrasting edges (12)", no_evidence=True))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, _placed(), FACADES)
    assert len(fit.calls) == 1 and r.no_evidence and r.rescue == ""


def test_a_fit_without_outline_says_it_lacks_evidence():
    """The real fit, with no façade at all: refused for want of evidence, not on the judge's."""
    r = pose.fit_pose(np.zeros((512, 1024, 3), np.uint8), _placed(), [])
    assert not r.accepted and r.no_evidence and r.reason == "no façade outline"


@pytest.mark.parametrize("offset_px, rescued", [(0.3, False), (0.5, False), (0.6, True), (float("nan"), True)])
def test_a_start_with_its_roofline_on_the_image_is_not_rescued(monkeypatch, offset_px, rescued):
    """The rescue's cue: the refused fit's start has its non-vertical outline edges within
    RESCUE_MIN_OFFSET_PX (0.5 px) of the image's: no levelling measured, no height search.
    Beyond it, or not measured (NaN), the rescue runs."""
    calls = []
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: calls.append("tilt") or _tilt(0.0, 0.0))
    fit = _Fit(lambda n, p, o: _refusal(p, vertical_offset_px=offset_px))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, _placed(), FACADES)
    assert not r.accepted and r.reason == "held-out edges rose"
    assert len(fit.calls) == (2 if rescued else 1) and calls == (["tilt"] if rescued else [])
    assert r.rescue.startswith("not tried") != rescued


@pytest.mark.parametrize("work_width, tried", [(2048, False), (1024, True)])
def test_the_rescue_cue_is_an_angle_not_a_pixel_count(monkeypatch, work_width, tried):
    """0.3 px off at 2048 px is within RESCUE_MIN_OFFSET_PX (0.5 px at 2048); the same
    0.3 px at a 1024-px working width is twice the angle, beyond it (0.25 px there)."""
    placed = _placed()
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: _tilt(0.0, 0.0))
    fit = _Fit(lambda n, p, o: _refusal(p, work_width=work_width, vertical_offset_px=0.3))
    monkeypatch.setattr(pose, "fit_pose", fit)
    r = pose.refine_pose(IMAGE, placed, FACADES)
    assert r.rescue.startswith("not tried") != tried
    assert len(fit.calls) == (2 if tried else 1)  # the height search ran (the levelling was not grossly off)


@pytest.mark.parametrize("work_width, checked", [(2048, False), (1024, True)])
def test_the_tilt_check_cue_is_an_angle_not_a_pixel_count(monkeypatch, work_width, checked):
    """0.2 px left at 2048 px is within TILT_CHECK_OFFSET_PX (0.3 px at 2048); at 1024 px
    it is beyond (0.15 px there), and the vertical edges are measured."""
    placed = _placed()
    measured = []
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: measured.append(1) or _tilt(0.0, 0.0))
    accepted = replace(_acceptance(placed, 0.0), work_width=work_width, vertical_offset_after_px=0.2,
                       height_searched=False)
    monkeypatch.setattr(pose, "fit_pose", _Fit(lambda n, p, o: accepted))
    r = pose.refine_pose(IMAGE, placed, FACADES)
    assert r.accepted and bool(measured) == checked
    assert r.rescue.startswith("tilt check") == checked
