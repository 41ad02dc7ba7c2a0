"""Training data: CMP reading and the whole-opening target, augmentation, the network."""

import numpy as np
import pytest

from facadex.datasets.cmp import (
    CmpBox,
    build_target,
    estimate_m_per_px,
    list_names,
    load_sample,
    parse_boxes,
    read_split,
)
from facadex.datasets.labels import IGNORE
from facadex.detect.toy import grid_facade
from facadex.training.augment import AugmentConfig, random_crop


def test_whole_opening_target_unites_window_and_blind_inside_box():
    labels = np.full((40, 40), 2, np.uint8)  # façade
    labels[5:25, 5:15] = 3  # window
    labels[5:25, 5:8] = 8  # a blind over its left part
    labels[10, 10] = 6  # a sill pixel inside: a hole, filled
    labels[30:40, 20:30] = 4  # a door
    labels[0:3, 30:33] = 3  # window pixels outside every box
    boxes = [CmpBox(3, 5, 25, 5, 15), CmpBox(4, 30, 40, 20, 30), CmpBox(3, 5, 25, 5, 15)]  # a duplicate
    cls, inst, kinds = build_target(labels, boxes)
    assert kinds == ("window", "door")
    assert (cls[5:25, 5:15] == 1).all() and (inst[5:25, 5:15] == 1).all()
    assert (cls[30:40, 20:30] == 2).all() and (inst[30:40, 20:30] == 2).all()
    assert (cls[0:3, 30:33] == 1).all() and (inst[0:3, 30:33] == 0).all()
    assert (cls == 1).sum() == 200 + 9 and (cls == 2).sum() == 100


def test_scale_from_median_window_height():
    boxes = [CmpBox(3, 0, 30, 0, 10), CmpBox(3, 0, 50, 0, 10), CmpBox(3, 0, 40, 0, 10)]
    assert estimate_m_per_px(boxes) == pytest.approx(1.5 / 40)
    assert estimate_m_per_px([CmpBox(4, 0, 90, 0, 40)]) == pytest.approx(1.5 / 60)


def test_random_crop_shapes_labels_and_determinism():
    f = grid_facade(rows=3, cols=4)
    a = random_crop(f.image, f.classes, f.m_per_px, 0.05, np.random.default_rng(3), AugmentConfig(size=128))
    b = random_crop(f.image, f.classes, f.m_per_px, 0.05, np.random.default_rng(3), AugmentConfig(size=128))
    assert a[0].shape == (128, 128, 3) and a[0].dtype == np.uint8 and a[1].shape == (128, 128)
    assert set(np.unique(a[1])) <= {0, 1, 2, IGNORE}
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    plain = AugmentConfig(size=128, scale_range=(1.0, 1.0), corner_sigma_px=0.0, p_flip=0, p_blur=0,
                          p_noise=0, p_jpeg=0, p_occluder=0, p_invalid=0)
    # without geometric jitter the window fraction of a crop matches the façade's (± crop position)
    fr = [np.mean(random_crop(f.image, f.classes, f.m_per_px, 0.05, np.random.default_rng(s), plain)[1] == 1)
          for s in range(8)]
    assert 0.5 * np.mean(f.classes == 1) <= np.mean(fr) <= 1.6 * np.mean(f.classes == 1)


def test_network_shapes_and_size():
    torch = pytest.importorskip("torch")
    from facadex.training.network import FacadeNet, count_parameters

    net = FacadeNet().eval()
    n = count_parameters(net)
    assert 0.5e6 <= n <= 2e6
    with torch.no_grad():
        y = net(torch.zeros(1, 3, 64, 96))
    assert tuple(y.shape) == (1, 3, 64, 96)


def test_parse_boxes_swapped_tags():
    t = "<object>\r<points>\r<x>\r0.25\r</x>\r<x>\r0.5\r</x>\r<y>\r0.1\r</y>\r<y>\r0.2\r</y>\r</points>\r<label>\r4\r</label>\r</object>"
    assert parse_boxes(t, (200, 100)) == [CmpBox(4, 50, 100, 10, 20)]


@pytest.mark.data
def test_cmp_boxes_hold_window_pixels_and_split_is_fixed(shared_data):
    names = list_names(shared_data)
    val, train = read_split("val", shared_data), read_split("train", shared_data)
    assert len(val) == 50 and not set(val) & set(train) and sorted(val + train) == names
    s = load_sample("cmp_b0050", str(shared_data))
    assert set(np.unique(s.classes)) <= {0, 1, 2}
    assert s.instance_kinds.count("window") == 9
    assert 0.005 <= s.m_per_px <= 0.1
    # each window instance is mostly real window pixels of the label image (tags read swapped)
    from PIL import Image

    lab = np.asarray(Image.open(shared_data / "cmp" / "base" / "cmp_b0050.png"))
    for k in range(1, len(s.instance_kinds) + 1):
        assert np.isin(lab[s.instances == k], (3, 4, 8)).mean() >= 0.9


def test_data_root_prefers_the_argument_then_the_environment(monkeypatch, tmp_path, shared_data):
    from facadex.datasets.cmp import resolve_data_root

    monkeypatch.setenv("FACADEX_DATA", str(tmp_path / "env"))
    assert resolve_data_root(tmp_path / "given") == str(tmp_path / "given")
    assert resolve_data_root(None) == str(tmp_path / "env")
    monkeypatch.delenv("FACADEX_DATA")
    found = resolve_data_root(None)  # ../shared/data beside the checkout (it exists here)
    assert found.endswith("shared/data")


def test_low_resolution_round_trip_blurs_edges_keeps_size_and_level():
    from facadex.training.augment import _low_resolution

    img = np.zeros((64, 64, 3), np.uint8)
    img[:, 32:] = 200  # one sharp vertical edge
    out = _low_resolution(img, 0.5, np.random.default_rng(0))
    assert out.shape == img.shape and out.dtype == np.uint8
    assert abs(float(out.mean()) - float(img.mean())) < 3.0
    row = out[32, :, 0].astype(int)
    assert row[:28].max() <= 5 and row[36:].min() >= 195  # far from the edge: unchanged
    assert 20 <= row[31] <= 180 or 20 <= row[32] <= 180  # at the edge: blurred across a pixel


def test_vignette_only_darkens():
    from facadex.training.augment import _vignette

    img = np.full((50, 80, 3), 200, np.uint8)
    for seed in range(5):
        out = _vignette(img, np.random.default_rng(seed))
        assert out.max() <= 200 and out.min() >= 0.35 * 200 - 1
        assert out.mean() < 200


def test_gap_pixels_mark_narrow_piers_only():
    torch = pytest.importorskip("torch")
    from facadex.training.train import gap_pixels

    t = torch.zeros(1, 20, 40, dtype=torch.int64)
    t[0, 5:15, 1:11] = 1  # one column from the left border
    t[0, 5:15, 14:20] = 2  # 3 px pier after the first: a gap
    t[0, 5:15, 27:35] = 1  # 7 px pier: wider than the 7 px closing can bridge
    g = gap_pixels(t, 7)[0]
    assert g.sum().item() == 30
    assert g[5:15, 11:14].all() and not g[:, 20:27].any()
    assert not g[:, 0].any()  # the border is not a gap


def test_shipped_onnx_loads_back_into_facadenet():
    torch = pytest.importorskip("torch")
    pytest.importorskip("onnx")
    import onnxruntime as ort

    from facadex.detect.onnx_backend import DEFAULT_MODEL
    from facadex.training.network import FacadeNet, load_folded_onnx
    from facadex.training.quantise import FLOAT_MODEL

    float_model = DEFAULT_MODEL.with_name(FLOAT_MODEL)  # the export the shipped int8 model was made from

    rng = np.random.default_rng(0)
    calib = torch.from_numpy(rng.normal(size=(4, 3, 64, 64)).astype(np.float32))
    net = load_folded_onnx(FacadeNet(), float_model, calib).eval()
    x = rng.normal(size=(1, 3, 64, 96)).astype(np.float32)
    with torch.no_grad():
        ours = net(torch.from_numpy(x)).numpy()
    theirs = ort.InferenceSession(str(float_model), providers=["CPUExecutionProvider"]).run(None, {"image": x})[0]
    assert np.abs(ours - theirs).max() < 1e-3 * max(1.0, np.abs(theirs).max())
    # in training mode the calibrated batch norms see their own statistics: same output
    net.train()
    with torch.no_grad():
        again = net(calib).numpy()
        net.eval()
        ref = net(calib).numpy()
    assert np.abs(again - ref).max() < 1e-2 * max(1.0, np.abs(ref).max())


def test_door_centred_crops_hold_the_door():
    # a wide façade with one small door far from most crop positions
    image = np.full((300, 1200, 3), 180, np.uint8)
    classes = np.zeros((300, 1200), np.uint8)
    classes[240:300, 1100:1130] = 2
    plain = dict(size=96, scale_range=(1.0, 1.0), corner_sigma_px=0.0, p_flip=0, p_blur=0, p_noise=0,
                 p_jpeg=0, p_occluder=0, p_invalid=0, p_vignette=0, p_lowres=0)

    def share_with_door(p_door):
        rng = np.random.default_rng(0)
        cfg = AugmentConfig(p_door_centre=p_door, **plain)
        return np.mean([(random_crop(image, classes, 0.05, 0.05, rng, cfg)[1] == 2).any() for _ in range(60)])

    assert share_with_door(0.0) < 0.2  # a uniform crop seldom meets it
    assert share_with_door(1.0) == 1.0  # a door-centred crop always holds door pixels
    assert 0.3 <= share_with_door(0.5) <= 0.8
    # an image without doors: the option changes nothing but the draw
    no_door = np.zeros_like(classes)
    lab = random_crop(image, no_door, 0.05, 0.05, np.random.default_rng(1), AugmentConfig(p_door_centre=1.0, **plain))[1]
    assert lab.shape == (96, 96) and not lab.any()


def test_outline_pixels_mark_a_band_on_both_sides_of_the_outline():
    torch = pytest.importorskip("torch")
    from facadex.training.train import _loss, outline_pixels

    t = torch.zeros(1, 20, 24, dtype=torch.int64)
    t[0, 5:15, 5:15] = 1  # a 10 x 10 opening
    t[0, :, 20:] = 255  # ignored pixels are neither side of an outline
    o = outline_pixels(t, 2)[0]
    # rows/cols 3..16 minus the untouched inside 7..12: 14² − 6² pixels
    assert o.sum().item() == 14 * 14 - 6 * 6
    assert o[3:17, 3:17].sum().item() == 160 and not o[7:13, 7:13].any() and not o[:, 20:].any()
    # a weight above 1 makes the outline count more: a mistake only there costs more
    logits = torch.zeros(1, 3, 20, 24)
    logits[0, 0] = 5.0
    logits[0, 1][t[0] == 1] = 10.0  # right everywhere ...
    logits[0, 1, 5, 5:15] = -10.0  # ... but the opening's top row
    w = torch.tensor([1.0, 1.0, 2.0])
    plain, weighted = _loss(logits, t, w)[1], _loss(logits, t, w, outline_weight=3.0)[1]
    assert 1.0 < weighted.item() / plain.item() < 3.0
