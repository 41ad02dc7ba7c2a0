"""The command line a training run records repeats it: ``facadex train-detector`` accepts every
option ``_command`` writes, with the values of the run; bad shares and counts are refused."""

import shlex

import pytest

from facadex.cli.detector import train_detector
from facadex.errors import InputError
from facadex.training.train import TrainConfig, _command


def test_the_recorded_command_of_a_run_from_scratch_is_one_train_detector_accepts(tmp_path):
    out = str(tmp_path / "run")
    cfg = TrainConfig(out=out, data_root="/d", epochs=30, time_limit_min=12.5, threads=1,
                      synthetic_streets=0, seed=3, door_crops=0.25, door_occluders=0.6,
                      shop_streets=6, door_weight=4.0, outline_weight=2.0)
    argv = shlex.split(_command(cfg))
    assert argv[:2] == ["facadex", "train-detector"]
    # click parses (and type-checks) every option here; an unknown one raises NoSuchOption
    ctx = train_detector.make_context("train-detector", argv[2:])
    assert ctx.params == dict(out=out, data=None, epochs=30, minutes=12.5, device="cpu", threads=1,
                              synthetic=0, shop_streets=6, seed=3, door_crops=0.25,
                              door_occluders=0.6, door_weight=4.0, outline_weight=2.0)


def test_the_recorded_command_with_the_defaults_parses_to_the_defaults(tmp_path):
    out = str(tmp_path / "run")
    argv = shlex.split(_command(TrainConfig(out=out, data_root="/d")))
    params = train_detector.make_context("train-detector", argv[2:]).params
    assert (params["shop_streets"], params["door_occluders"], params["door_crops"], params["seed"]) == (
        TrainConfig.shop_streets, TrainConfig.door_occluders, TrainConfig.door_crops, TrainConfig.seed)
    assert (params["door_weight"], params["outline_weight"]) == (TrainConfig.door_weight,
                                                                 TrainConfig.outline_weight)


@pytest.mark.parametrize("field, value, message", [
    ("door_occluders", 1.5, "--door-occluders is a share of the crops, between 0 and 1; got 1.5"),
    ("door_occluders", -0.1, "--door-occluders is a share of the crops, between 0 and 1; got -0.1"),
    ("door_crops", 2.0, "--door-crops is a share of the crops, between 0 and 1; got 2"),
    ("shop_streets", -1, "--shop-streets counts streets, 0 or more; got -1"),
])
def test_shares_outside_0_1_and_negative_street_counts_are_refused(field, value, message):
    with pytest.raises(InputError) as err:
        TrainConfig(out="/tmp/r", data_root="/d", **{field: value})
    assert str(err.value) == message


def test_the_edges_of_the_ranges_are_accepted():
    cfg = TrainConfig(out="/tmp/r", data_root="/d", door_occluders=1.0, door_crops=0.0, shop_streets=0)
    assert (cfg.door_occluders, cfg.door_crops, cfg.shop_streets) == (1.0, 0.0, 0)
