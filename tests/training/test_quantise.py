"""The int8 quantisation of the exported model (facadex.training.quantise)."""

import numpy as np
import pytest

from facadex.detect import OnnxDetector
from facadex.detect.onnx_backend import DEFAULT_MODEL
from facadex.detect.toy import grid_facade
from facadex.training.quantise import FLOAT_MODEL, calibration_crops, is_quantised, quantise_model

onnx = pytest.importorskip("onnx")
FLOAT_PATH = DEFAULT_MODEL.with_name(FLOAT_MODEL)


def _probabilities(model_path):
    f = grid_facade(rows=9, cols=10, m_per_px=0.05)
    img = np.ascontiguousarray(f.image[:512, :512])
    valid = np.ones(img.shape[:2], bool)
    return OnnxDetector(model_path, threads=1).predict_probabilities(img, valid, 0.05)


def test_quantised_model_keeps_the_stem_float_the_metadata_and_the_probabilities(tmp_path):
    drawn = grid_facade(rows=5, cols=6, m_per_px=0.05).image  # 310 x 336
    crops = [np.ascontiguousarray(drawn[r:r + 256, c:c + 256]) for r, c in ((0, 0), (40, 60))]
    out = quantise_model(FLOAT_PATH, tmp_path / "int8.onnx", crops)
    assert is_quantised(out) and not is_quantised(FLOAT_PATH)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["int8.onnx"]  # the prepared copy is gone
    proto = onnx.load(str(out))
    weights = {i.name for i in proto.graph.initializer}
    convs = [n for n in proto.graph.node if n.op_type == "Conv"]
    # the stem reads its float weight directly; every other convolution a dequantised one
    assert convs[0].name.startswith("/stem/") and convs[0].input[1] in weights
    assert not any(n.input[1] in weights for n in convs[1:])
    assert {p.key: p.value for p in proto.metadata_props}["facadex.m_per_px"] == "0.05"
    ref, got = _probabilities(FLOAT_PATH), _probabilities(out)
    assert got.shape == ref.shape == (3, 512, 512)
    assert np.abs(got - ref).mean() < 0.005
    assert 0.995 < (got.argmax(0) == ref.argmax(0)).mean() <= 1.0


def test_shipped_model_is_the_quantised_float_export():
    assert is_quantised(DEFAULT_MODEL) and FLOAT_PATH.is_file()
    ref, got = _probabilities(FLOAT_PATH), _probabilities(DEFAULT_MODEL)
    assert np.abs(got - ref).mean() < 0.005
    assert 0.995 < (got.argmax(0) == ref.argmax(0)).mean() <= 1.0


def test_calibration_crops_come_from_the_training_data_and_repeat(shared_data):
    synthetic = [(np.full((300, 400, 3), 7, np.uint8), None, 0.05, 1.0),
                 (np.zeros((100, 400, 3), np.uint8), None, 0.05, 1.0)]  # too small: no crop
    a = calibration_crops(shared_data, 0.05, synthetic, n_cmp=3, n_synthetic=2, seed=1)
    b = calibration_crops(shared_data, 0.05, synthetic, n_cmp=3, n_synthetic=2, seed=1)
    # two per CMP training image large enough at 0.05 m/px, one from the large synthetic façade
    assert 3 <= len(a) <= 7 and len(a) % 2 == 1
    assert all(c.shape == (256, 256, 3) and c.dtype == np.uint8 for c in a)
    assert (a[-1] == 7).all()
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and len(a) == len(b)


def test_resuming_from_a_quantised_model_is_refused(tmp_path):
    pytest.importorskip("torch")
    from facadex.errors import InputError
    from facadex.training.train import TrainConfig, train

    with pytest.raises(InputError, match="quantised model; resume from the float model"):
        train(TrainConfig(out=str(tmp_path / "run"), data_root=str(tmp_path), resume=str(DEFAULT_MODEL)))
    assert not (tmp_path / "run").exists()
