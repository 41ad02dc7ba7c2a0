"""Street occluders over doors: drawn to size, deterministic, and the truth under them kept."""

import numpy as np
import pytest

from facadex.datasets.labels import IGNORE
from facadex.training import augment, street_occluders
from facadex.training.augment import AugmentConfig, random_crop
from facadex.training.street_occluders import ground_openings, occlude_ground_openings

PPM = 20.0  # px per m


def _street_front():
    """A 16 m × 8 m façade at 20 px/m: a door 1.2 × 2.4 m on the ground (row 159 is the
    bottom), a shop window beside it from 0.4 m and an upper-floor window."""
    img = np.full((160, 320, 3), 170, np.uint8)
    lab = np.zeros((160, 320), np.uint8)
    lab[112:160, 140:164] = 2  # door, rows 112..159
    img[lab == 2] = (90, 60, 40)
    lab[100:152, 180:260] = 1  # shop window, bottom 0.4 m above the ground
    lab[20:60, 40:70] = 1  # upper floor
    img[lab == 1] = (60, 80, 90)
    return img, lab


def _only(monkeypatch, kind):
    monkeypatch.setattr(street_occluders, "KIND_ODDS", {kind: 1.0})


def test_ground_openings_are_the_doors_and_the_windows_beside_them():
    _, lab = _street_front()
    doors, windows = ground_openings(lab, PPM)
    assert doors == [(140, 112, 163, 159)]
    assert windows == [(180, 100, 259, 151)]  # not the upper-floor window
    lab[140:160, 0:20] = 2  # a door cut by the crop to 1 m ... and one of 0.5 m
    lab[150:160, 300:320] = 2
    doors, _ = ground_openings(lab, PPM)
    assert sorted(doors) == [(0, 140, 19, 159), (140, 112, 163, 159)]


@pytest.mark.parametrize("kind", ["car", "person", "tree"])
def test_the_truth_stays_and_only_the_occluder_is_drawn(monkeypatch, kind):
    _only(monkeypatch, kind)
    img, lab = _street_front()
    before_img, before_lab = img.copy(), lab.copy()
    drawn = occlude_ground_openings(img, lab, PPM, np.random.default_rng(4))
    np.testing.assert_array_equal(lab, before_lab)  # the labels are never touched
    assert drawn.any() and drawn.dtype == bool
    np.testing.assert_array_equal(img[~drawn], before_img[~drawn])  # outside the occluder: untouched
    assert (img[drawn] != before_img[drawn]).any(axis=1).mean() > 0.9
    rows, cols = np.nonzero(drawn)
    # standing on the ground line (the door's bottom, + at most 0.3 m)
    assert 159 - 0.3 * PPM <= rows.max() <= 159 + 0.3 * PPM
    height = (rows.max() - rows.min() + 1) / PPM
    width = (cols.max() - cols.min() + 1) / PPM
    if kind == "car":
        assert 1.2 <= height <= 2.4 and 3.5 <= width <= 6.0
    elif kind == "person":
        assert 1.4 <= height <= 2.0 and 0.35 <= width <= 0.65
    else:
        assert 1.5 <= height <= 5.5 and 1.0 <= width <= 7.0
        r, g, b = img[drawn].astype(float).mean(axis=0)
        assert g > r and g > b  # leaves
    # in front of a ground-floor opening, covering part of it
    assert (drawn & (lab > 0)).sum() > 0.1 * PPM * PPM


def test_the_same_generator_state_draws_the_same_occluder():
    outs = []
    for seed in (7, 7, 8):
        img, lab = _street_front()
        occlude_ground_openings(img, lab, PPM, np.random.default_rng(seed))
        outs.append(img)
    np.testing.assert_array_equal(outs[0], outs[1])
    assert not np.array_equal(outs[0], outs[2])


def test_a_crop_without_a_door_is_left_alone():
    img, lab = _street_front()
    lab[lab == 2] = 0
    before = img.copy()
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    drawn = occlude_ground_openings(img, lab, PPM, rng)
    assert not drawn.any()
    np.testing.assert_array_equal(img, before)
    assert rng.bit_generator.state == state  # nothing drawn from the generator either


@pytest.mark.parametrize("scale", [1.0, 1.25])
def test_random_crop_draws_an_occluder_at_the_crop_scale_and_keeps_the_door_truth(monkeypatch, scale):
    img, lab = _street_front()
    plain = dict(size=128, scale_range=(scale, scale), corner_sigma_px=0.0, p_flip=0, p_blur=0, p_noise=0,
                 p_jpeg=0, p_occluder=0, p_invalid=0, p_vignette=0, p_lowres=0, p_door_centre=1.0)
    # colour jitter off (it draws from the generator, so the crops with and without the
    # occluder would differ everywhere); every other step is off by its probability
    monkeypatch.setattr(augment, "_colour", lambda im, rng: im)
    calls = []

    def spy(image, labels, px_per_m, rng):
        before = image.copy()
        drawn = occlude_ground_openings(image, labels, px_per_m, rng)
        calls.append((px_per_m, before, image.copy(), drawn))
        return drawn

    monkeypatch.setattr(augment, "occlude_ground_openings", spy)
    for seed in range(6):
        calls.clear()
        a_img, a_lab = random_crop(img, lab, 0.05, 0.05, np.random.default_rng(seed),
                                   AugmentConfig(p_door_occluder=1.0, **plain))
        assert len(calls) == 1
        px_per_m, before, after, drawn = calls[0]
        assert px_per_m == pytest.approx(PPM / scale)  # the crop's own scale, not the source's
        assert drawn.any()
        ref_img, ref_lab = random_crop(img, lab, 0.05, 0.05, np.random.default_rng(seed),
                                       AugmentConfig(p_door_occluder=0.0, **plain))
        assert len(calls) == 1  # off: not called
        np.testing.assert_array_equal(before, ref_img)  # drawn on the crop itself
        np.testing.assert_array_equal(a_img, after)  # and the drawing reaches the output
        np.testing.assert_array_equal(a_img[~drawn], ref_img[~drawn])  # only under its mask
        assert (a_img[drawn] != ref_img[drawn]).any(axis=1).mean() > 0.9
        assert (drawn & (a_lab > 0)).any()  # in front of the door or the shop window beside it
        np.testing.assert_array_equal(a_lab, ref_lab)  # whose truth is still asked for
        assert IGNORE not in a_lab and (a_lab == 2).any()


def test_the_run_command_records_the_occluders_and_the_shopping_streets():
    from facadex.training.train import TrainConfig, _command

    cfg = TrainConfig(out="/tmp/r", data_root="/d", resume="m.onnx", lr=5e-4, threads=1,
                      door_occluders=0.6, shop_streets=6)
    cmd = _command(cfg)
    assert "--door-occluders 0.6" in cmd and "--shop-streets 6" in cmd and "--threads 1" in cmd
    plain = _command(TrainConfig(out="/tmp/r", data_root="/d"))
    assert "--door-occluders" not in plain and "--shop-streets" not in plain


def _card_text(monkeypatch, folder, config, synthetic_streets):
    """The card ``write_model_card`` writes for a run folder holding ``config``, with the
    scoring replaced by one fixed row (the text is under test, not the scores)."""
    import json

    from facadex.training import card

    row = {"window_iou": 0.75, "window_f1": 0.86, "door_f1": 0.47, "door_n_true": 34}
    monkeypatch.setattr(card, "evaluate_many", lambda *a, **k: [dict(row)])
    monkeypatch.setattr(card, "format_table", lambda rows: "(table)")
    monkeypatch.setattr(card, "OnnxDetector", lambda *a, **k: None)
    monkeypatch.setattr(card, "ClassicalDetector", lambda: None)
    monkeypatch.setattr(card, "is_quantised", lambda path: False)
    onnx = folder / "facade_openings.onnx"
    onnx.write_bytes(b"0" * 1000)
    if config is not None:
        (folder / "config.json").write_text(json.dumps(config))
    return card.write_model_card(folder, onnx, None, command="cmd", synthetic=False,
                                 synthetic_streets=synthetic_streets).read_text()


def test_a_run_of_shopping_streets_alone_has_a_card_that_says_it_saw_synthetic_data(monkeypatch, tmp_path):
    text = _card_text(monkeypatch, tmp_path, {"synthetic_streets": 0, "shop_streets": 6,
                                              "door_occluders": 0.6}, synthetic_streets=0)
    assert "never saw synthetic data" not in text and "No synthetic façades" not in text
    assert "6 streets of the generator's \"shops\" kind" in text and "`--synthetic 0`" in text
    assert "the synthetic rows use other streets than training" in text
    # the occluders are augmentation (CMP crops get them too), in that paragraph
    augmentation = text[text.index("Augmentation ("):text.index("Training: 256")]
    assert "In 60% of the crops holding a door" in augmentation


def test_the_card_names_the_occluders_and_the_shopping_streets_of_its_run(monkeypatch, tmp_path):
    from facadex.training.card import door_occluders_text, synthetic_data_text

    assert door_occluders_text(tmp_path) == ""  # nothing recorded
    text, seen = synthetic_data_text(tmp_path, None)
    assert "is not recorded" in text and "not recorded" in seen
    text, seen = synthetic_data_text(tmp_path, 0)
    assert text == "No synthetic façades in training (`--synthetic 0`)."
    assert seen == "the model never saw synthetic data"
    full = _card_text(monkeypatch, tmp_path, {"synthetic_streets": 24}, synthetic_streets=24)
    assert "24 procedural streets" in full and "shops" not in full  # neither extra used
    assert "crops holding a door" not in full
    full = _card_text(monkeypatch, tmp_path, {"synthetic_streets": 24, "shop_streets": 6,
                                              "door_occluders": 0.6}, synthetic_streets=24)
    assert "24 procedural streets" in full
    assert "6 streets of the generator's \"shops\" kind" in full and "join them." in full
    augmentation = full[full.index("Augmentation ("):full.index("Training: 256")]
    assert "In 60% of the crops holding a door" in augmentation
