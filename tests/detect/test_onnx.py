"""ONNX backends: the user-model contract on hand-built graphs, and the shipped model."""

import subprocess
import sys

import numpy as np
import pytest

from facadex.detect import Detection, Detector, OnnxDetector, get_detector
from facadex.detect.onnx_backend import DEFAULT_MODEL
from facadex.errors import DetectorError


def darkness_model(path, out_channels=3, m_per_px=None):
    """logits = (s, -s, -10) with s = the sum of the normalised channels: dark = window."""
    import onnx
    from onnx import TensorProto, helper

    w = np.zeros((out_channels, 3, 1, 1), np.float32)
    b = np.zeros(out_channels, np.float32)
    w[0] = 2.0
    if out_channels > 1:
        w[1] = -2.0
    if out_channels > 2:
        b[2] = -10.0
    graph = helper.make_graph(
        [helper.make_node("Conv", ["image", "w", "b"], ["logits"])],
        "darkness",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, ["n", 3, "h", "w"])],
        [helper.make_tensor_value_info("logits", TensorProto.FLOAT, ["n", out_channels, "h", "w"])],
        [helper.make_tensor("w", TensorProto.FLOAT, w.shape, w.ravel()),
         helper.make_tensor("b", TensorProto.FLOAT, b.shape, b)],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    if m_per_px is not None:
        e = model.metadata_props.add()
        e.key, e.value = "facadex.m_per_px", str(m_per_px)
    onnx.save(model, str(path))
    return path


def dark_windows(m_per_px):
    """A light wall with three dark windows of 1.0 × 1.5 m (truth in metres)."""
    s = 1 / m_per_px
    h, w = int(8 * s), int(10 * s)
    img = np.full((h, w, 3), 220, np.uint8)
    truth = []
    for x0_m in (1.0, 4.0, 7.0):
        c0, c1, r0, r1 = int(x0_m * s), int((x0_m + 1.0) * s), int(2 * s), int(3.5 * s)
        img[r0:r1, c0:c1] = 30
        truth.append((c0 - 0.5, r0 - 0.5, c1 - 0.5, r1 - 0.5))
    return img, np.ones((h, w), bool), truth


@pytest.mark.parametrize("m_per_px, tile", [(0.05, 1024), (0.025, 1024), (0.05, 64)])
def test_user_model_contract_scales_and_tiles(tmp_path, m_per_px, tile):
    path = darkness_model(tmp_path / "dark.onnx")
    det = OnnxDetector(path, tile=tile, overlap=32 if tile == 64 else 128)
    assert isinstance(det, Detector) and det.model_m_per_px == 0.05
    img, valid, truth = dark_windows(m_per_px)
    ds = sorted(det.detect(img, valid, m_per_px), key=lambda d: d.polygon_px[:, 0].min())
    assert len(ds) == 3
    tol = 1.5 * 0.05 / m_per_px  # one model pixel, plus rounding
    for d, (x0, y0, x1, y1) in zip(ds, truth):
        assert d.kind == "window"
        b = (*d.polygon_px.min(axis=0), *d.polygon_px.max(axis=0))
        assert np.allclose(b, (x0, y0, x1, y1), atol=tol)


def test_spec_metadata_and_errors(tmp_path):
    path = darkness_model(tmp_path / "dark.onnx", m_per_px=0.1)
    det = get_detector(f"onnx:{path}")
    assert det.model_m_per_px == 0.1 and det.name == f"onnx:{path}"
    p = det.predict_probabilities(*dark_windows(0.05)[:2], 0.05)
    assert p.shape[0] == 3 and np.allclose(p.sum(axis=0), 1, atol=1e-5)
    bad = darkness_model(tmp_path / "two.onnx", out_channels=2)
    with pytest.raises(DetectorError, match="N, 3, H, W"):
        OnnxDetector(bad).detect(*dark_windows(0.05)[:2], 0.05)
    with pytest.raises(DetectorError, match="not found"):
        get_detector(f"onnx:{tmp_path / 'missing.onnx'}")
    with pytest.raises(DetectorError, match="valid: default, onnx:PATH, classical, oracle"):
        get_detector("yolo")


def test_shipped_model_runs_on_512(tmp_path):
    assert DEFAULT_MODEL.is_file() and DEFAULT_MODEL.stat().st_size < 10e6
    det = get_detector("default")
    img, valid, _ = dark_windows(0.05)
    img = np.ascontiguousarray(img[:512, :512])
    ds = det.detect(img, np.ones(img.shape[:2], bool), 0.05)
    assert isinstance(ds, list) and all(isinstance(d, Detection) for d in ds)
    assert all(d.kind in ("window", "door") and 0 <= d.score <= 1 and d.polygon_px.shape[1] == 2 for d in ds)


def test_default_detector_does_not_import_torch():
    code = ("import sys, numpy as np; from facadex.detect import get_detector; "
            "d = get_detector('default'); d.detect(np.zeros((64, 64, 3), np.uint8), np.ones((64, 64), bool), 0.05); "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.data
def test_shipped_model_window_iou_on_cmp_val(shared_data):
    """Five fixed validation façades: the shipped model's openings overlap the truth."""
    from facadex.datasets.cmp import load_sample, read_split
    from facadex.detect.metrics import ScoreAccumulator

    names = ["cmp_b0001", "cmp_b0092", "cmp_b0231", "cmp_b0267", "cmp_b0279"]
    assert set(names) <= set(read_split("val", shared_data))
    det = get_detector("default")
    acc = ScoreAccumulator("default")
    for n in names:
        s = load_sample(n, str(shared_data))
        valid = np.ones(s.classes.shape, bool)
        acc.add(det.detect(s.image, valid, s.m_per_px), s.classes, s.instances, s.instance_kinds, valid)
    r = acc.result()
    assert 0.65 <= r["window_iou"] <= 1.0
    assert 0.7 <= r["window_f1"] <= 1.0
