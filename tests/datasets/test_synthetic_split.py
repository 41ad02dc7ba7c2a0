"""The rendered evaluation splits: plain synthetic façades and façades dressed in CMP photos."""

from __future__ import annotations

import numpy as np
import pytest


def test_photo_split_dresses_the_same_facades_in_validation_photos(shared_data):
    from facadex.detect.evaluate import evaluate, iter_split
    from facadex.detect.oracle import OracleDetector

    plain = dict(iter_split("synthetic", limit=3))
    photo = dict(iter_split("photo", shared_data, limit=3))
    assert set(plain) == set(photo) and len(photo) == 3
    for name, s in photo.items():
        assert s.image.shape == plain[name].image.shape
        assert s.instances.max() >= 1 and len(s.instance_kinds) == s.instances.max()
        # the photo replaced the procedural wall: the pictures differ, the truth too
        assert np.abs(s.image.astype(float) - plain[name].image.astype(float)).mean() > 10
    row = evaluate(OracleDetector(), "photo", shared_data, limit=3)
    # the oracle drops openings mostly hidden, so a little under 1
    assert 0.9 <= row["window_f1"] <= 1.0


def test_photo_split_needs_the_data_folder():
    from facadex.detect.evaluate import iter_split
    from facadex.errors import InputError

    with pytest.raises(InputError, match="data folder"):
        next(iter_split("photo", None))


def test_street_plan_gives_every_kind_every_width():
    from facadex.datasets.synthetic_split import street_plan
    from facadex.datasets.synthetic_training import KINDS, WIDTHS

    n = len(KINDS) * len(WIDTHS)  # one full round of kinds per width
    plan = street_plan(range(1000, 1000 + n), KINDS, WIDTHS)
    assert [p[0] for p in plan] == list(range(1000, 1000 + n))
    assert {(k, w) for _, k, w in plan} == {(k, w) for k in KINDS for w in WIDTHS}
    assert street_plan([5, 6], "mixed", 2048) == [(5, "mixed", 2048), (6, "mixed", 2048)]
