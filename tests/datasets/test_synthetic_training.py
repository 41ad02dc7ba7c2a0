"""Rectified synthetic façades as training data: labels, ignore areas, photos, cache."""

from __future__ import annotations

import numpy as np
import pytest

from facadex.datasets.labels import IGNORE


@pytest.fixture(scope="module")
def one_street(shared_data, tmp_path_factory):
    from facadex.datasets.synthetic_training import load_or_build

    cache = tmp_path_factory.mktemp("syn") / "synthetic_train.npz"
    samples = load_or_build(cache, 1, shared_data, cameras_per_street=1)
    return cache, samples


def test_samples_are_training_tuples_with_truth_and_ignore(one_street):
    _, samples = one_street
    assert 2 <= len(samples) <= 20
    n_window = n_ignore = 0
    for image, labels, m_per_px, weight in samples:
        assert image.dtype == np.uint8 and image.shape == labels.shape + (3,)
        assert set(np.unique(labels).tolist()) <= {0, 1, 2, IGNORE}
        assert m_per_px == pytest.approx(0.05) and weight == 1.0
        n_window += int((labels == 1).sum())
        n_ignore += int((labels == IGNORE).sum())
        # a window is a plausible share of a façade, not all of it
        visible = labels != IGNORE
        assert (labels[visible] == 0).mean() > 0.3
    assert n_window > 1000 and n_ignore > 0


def test_photo_facades_come_from_the_training_split_only(shared_data):
    from facadex.datasets.cmp import read_split
    from facadex.datasets.synthetic_training import cmp_training_photos

    photos = cmp_training_photos(shared_data)
    assert len(photos) == len(read_split("train", shared_data)) > len(read_split("val", shared_data))
    rgb, boxes, kinds = photos[0]
    assert boxes.shape[1] == 4 and len(kinds) == len(boxes) > 0


def test_cache_round_trip(one_street, shared_data):
    from facadex.datasets.synthetic_training import load_or_build

    cache, samples = one_street
    again = load_or_build(cache, 1, shared_data, cameras_per_street=1)  # read back, nothing rendered
    assert len(again) == len(samples)
    for (a_img, a_lab, a_m, _), (b_img, b_lab, b_m, _) in zip(samples, again):
        np.testing.assert_array_equal(a_img, b_img)
        np.testing.assert_array_equal(a_lab, b_lab)
        assert a_m == b_m


def test_zero_streets_is_refused(shared_data):
    from facadex.datasets.synthetic_training import build_synthetic_training_set
    from facadex.errors import InputError

    with pytest.raises(InputError, match="n_streets"):
        build_synthetic_training_set(0, shared_data)


def test_cache_made_with_other_parameters_is_rendered_again(one_street, shared_data, tmp_path, monkeypatch):
    import shutil

    import facadex.datasets.synthetic_training as sd

    cache, samples = one_street
    copy = tmp_path / "copy.npz"
    shutil.copy(cache, copy)
    calls = []

    def fake_build(n, root, **kw):
        calls.append((n, kw))
        return samples[:1]

    monkeypatch.setattr(sd, "build_synthetic_training_set", fake_build)
    assert len(sd.load_or_build(copy, 1, shared_data, cameras_per_street=1)) == len(samples)
    assert calls == []
    assert len(sd.load_or_build(copy, 1, shared_data, cameras_per_street=2)) == 1
    assert calls == [(1, {"cameras_per_street": 2})]
    assert len(sd.load_or_build(copy, 1, shared_data, cameras_per_street=2)) == 1  # saved, not rebuilt
    assert len(calls) == 1


def test_card_reads_the_synthetic_streets_or_says_it_does_not_know(tmp_path):
    import json

    from facadex.training.card import _trained_synthetic_streets

    assert _trained_synthetic_streets(tmp_path) is None
    (tmp_path / "config.json").write_text(json.dumps({"synthetic_streets": 16}))
    assert _trained_synthetic_streets(tmp_path) == 16
    (tmp_path / "config.json").write_text(json.dumps({"epochs": 3}))
    assert _trained_synthetic_streets(tmp_path) == 0


def _shop_front_share(kind: str, seeds=range(2000, 2006)) -> float:
    """Share of the street façades with a door that have a shop window (a ground-floor
    window from below 0.7 m, at least 2.5 m tall)."""
    from facadex.synthetic.street import make_street

    n_shop = n_facades = 0
    for seed in seeds:
        by_facade: dict = {}
        for o in make_street(seed, n_buildings=6, kind=kind).openings:
            by_facade.setdefault(o.facade_id, []).append(o)
        for ops in by_facade.values():
            if not any(o.kind == "door" for o in ops):
                continue
            ground = min(o.polygon_uv[:, 1].min() for o in ops)
            n_facades += 1
            n_shop += any(o.kind == "window" and o.polygon_uv[:, 1].min() - ground < 0.7
                          and np.ptp(o.polygon_uv[:, 1]) >= 2.5 for o in ops)
    return n_shop / n_facades


def test_shopping_streets_are_mostly_shop_fronts():
    # 25 of 36 door façades for these seeds; a canal street 4 of 36, a mixed one 11
    assert 0.55 <= _shop_front_share("shops") <= 0.9
    assert _shop_front_share("canal") <= 0.25
    assert _shop_front_share("mixed") <= 0.45


def test_street_kinds_are_part_of_the_cache_key(one_street, shared_data, tmp_path, monkeypatch):
    import shutil

    import facadex.datasets.synthetic_training as sd

    cache, samples = one_street
    copy = tmp_path / "copy.npz"
    shutil.copy(cache, copy)
    calls = []
    monkeypatch.setattr(sd, "build_synthetic_training_set", lambda n, root, **kw: calls.append(kw) or samples[:1])
    # the default kinds given by name: the cache made without the argument still serves
    assert len(sd.load_or_build(copy, 1, shared_data, cameras_per_street=1, kinds=sd.KINDS)) == len(samples)
    assert calls == []
    assert len(sd.load_or_build(copy, 1, shared_data, cameras_per_street=1, kinds=sd.SHOP_KINDS)) == 1
    assert calls == [{"cameras_per_street": 1, "kinds": sd.SHOP_KINDS}]


def test_a_cache_keyed_before_street_kinds_were_a_parameter_still_serves(shared_data, tmp_path, monkeypatch):
    """The key as ``load_or_build`` wrote it before ``kinds`` was an argument of the build
    (commit b517105): the module's fixed ``KINDS`` in the "kinds" field and the other build
    arguments beside it, written out here field by field, not by the code under test."""
    import json

    import facadex.datasets.synthetic_training as sd
    from facadex.datasets.cmp import read_split

    old_key = json.dumps({"version": sd.CACHE_VERSION, "kinds": sd.KINDS, "widths": sd.WIDTHS,
                          "n_streets": 2, "first_seed": sd.FIRST_TRAIN_SEED, "cameras_per_street": 1,
                          "photo_fraction": 0.5,
                          "train_photos": sorted(read_split("train", shared_data))}, sort_keys=True)
    image = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    labels = np.array([[0, 1, 2, IGNORE, 0, 1]] * 4, np.uint8)
    cache = tmp_path / "synthetic_train.npz"
    np.savez_compressed(cache, key=np.array(old_key), count=np.int64(1), m_per_px=np.array([0.05]),
                        image0=image, labels0=labels)
    built = []
    monkeypatch.setattr(sd, "build_synthetic_training_set", lambda n, root, **kw: built.append(kw) or [])
    for kwargs in ({}, {"kinds": sd.KINDS}):  # the default kinds, implicit or by name
        (got,) = sd.load_or_build(cache, 2, shared_data, cameras_per_street=1, **kwargs)
        np.testing.assert_array_equal(got[0], image)
        np.testing.assert_array_equal(got[1], labels)
        assert got[2:] == (0.05, 1.0)
    assert built == []
    # any other parameter still renders again
    assert sd.load_or_build(cache, 2, shared_data, cameras_per_street=2) == []
    assert built == [{"cameras_per_street": 2}]
