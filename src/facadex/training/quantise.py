"""Int8 quantisation of the exported model for the CPU runtime (onnxruntime static QDQ).

    python -m facadex.training.quantise FP32.onnx --out INT8.onnx [--synthetic-cache NPZ [--synthetic N]] [--data DATA]

The training (:func:`facadex.training.train.run`) calls :func:`quantise_model` after the
export, so the shipped int8 model is re-made by the one training command; this entry point
re-makes it from a float model alone.

What is quantised and why (measured on the CMP validation, synthetic and photo splits
against the float model, docs/detector.md):

* weights int8 per output channel, activations uint8, ranges from the min/max of the
  activations over calibration crops of the **training** data (CMP training images and,
  given the run's cache, its rectified synthetic façades), never the evaluation splits;
* ``reduce_range``: 7-bit weights. On an x86 CPU without VNNI onnxruntime multiplies
  uint8 × int8 pairs and adds them in int16 with saturation; full-range weights overflow
  there (synthetic window F1 0.921 instead of the float model's 0.939; 7 bits: 0.936);
* the stem convolution stays float: its input is the normalised image, whose three
  channels have different ranges under one scale (CMP validation window F1 0.812 with the
  stem quantised, 0.829 without, before ``reduce_range``).

No torch here: quantisation needs onnxruntime (a core dependency) and ``onnx`` (the
``train`` extra).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from facadex.datasets.cmp import load_sample, read_split, resample, resolve_data_root
from facadex.datasets.synthetic_training import load_or_build, read_cache
from facadex.detect.onnx_backend import normalised_planes
from facadex.errors import InputError

#: What a training run writes: the float export (what ``--resume`` and the quantisation
#: read) and the int8 model that ships.
FLOAT_MODEL = "facade_openings_fp32.onnx"
MODEL = "facade_openings.onnx"
#: Side of a calibration crop (the training crop size).
CALIBRATION_CROP = 256
#: Name prefix of the graph nodes that stay float (FacadeNet's first convolution).
FLOAT_PREFIXES = ("/stem/",)


def calibration_crops(data_root: str | Path, m_per_px: float, synthetic: list | None = None,
                      n_cmp: int = 48, n_synthetic: int = 48, seed: int = 0) -> list[np.ndarray]:
    """RGB uint8 crops (``CALIBRATION_CROP`` square) at ``m_per_px``, drawn with ``seed``.

    Two crops from each of ``n_cmp`` CMP training images drawn and one from each of
    ``n_synthetic`` of the ``synthetic`` training façades drawn; an image smaller than a crop
    either way gives none (of run 6's, 23 and 14 were large enough: 60 crops). The façades are
    ``(image, labels, m_per_px, weight)`` tuples at the training resolution, as
    :func:`facadex.datasets.synthetic_training.load_or_build` returns them.
    """
    rng = np.random.default_rng(seed)
    names = read_split("train", data_root)
    size = CALIBRATION_CROP
    crops = []

    def crop_of(img):
        h, w = img.shape[:2]
        r, c = rng.integers(0, h - size + 1), rng.integers(0, w - size + 1)
        return np.ascontiguousarray(img[r:r + size, c:c + size])

    for name in rng.choice(names, min(n_cmp, len(names)), replace=False):
        s = resample(load_sample(str(name), str(data_root)), m_per_px)
        load_sample.cache_clear()
        if min(s.classes.shape) >= size:
            crops.extend(crop_of(s.image) for _ in range(2))
    if synthetic:
        for i in rng.choice(len(synthetic), min(n_synthetic, len(synthetic)), replace=False):
            img = synthetic[i][0]
            if min(img.shape[:2]) >= size:
                crops.append(crop_of(img))
    if not crops:
        raise InputError(f"no calibration crops of {size} px from the CMP training images under {data_root}")
    return crops


def quantise_model(fp32_path: str | Path, out_path: str | Path, crops: list[np.ndarray]) -> Path:
    """Write the int8 QDQ version of the float model ``fp32_path`` to ``out_path``, its
    activation ranges measured on ``crops`` (RGB uint8); the metadata stays."""
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    fp32_path, out_path = Path(fp32_path), Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    # the input normalised as detect() does it (the model contract)
    batches = [{"image": normalised_planes(c)[None]} for c in crops]

    class _Crops(CalibrationDataReader):
        def __init__(self):
            self._it = iter(batches)

        def get_next(self):
            return next(self._it, None)

    prepared = out_path.with_name(out_path.stem + ".prepared.onnx")
    try:
        # folds constants and infers shapes, so that quantisation sees every tensor; the
        # symbolic pass cannot resolve the dynamic H/W through Resize, onnx's own can
        quant_pre_process(str(fp32_path), str(prepared), skip_symbolic_shape=True)
        import onnx

        floats = [n.name for n in onnx.load(str(prepared)).graph.node if n.name.startswith(FLOAT_PREFIXES)]
        quantize_static(str(prepared), str(out_path), _Crops(), quant_format=QuantFormat.QDQ,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True,
                        reduce_range=True, calibrate_method=CalibrationMethod.MinMax,
                        nodes_to_exclude=floats)
    finally:
        prepared.unlink(missing_ok=True)
    return out_path


def is_quantised(onnx_path: str | Path) -> bool:
    """Whether an ONNX file holds quantised (QDQ or QLinear) operators."""
    import onnx

    ops = {n.op_type for n in onnx.load(str(onnx_path)).graph.node}
    return bool(ops & {"QuantizeLinear", "DequantizeLinear", "QLinearConv"})


def main(argv=None) -> int:
    from facadex.training.train import TRAIN_M_PER_PX

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("model", help="the float model (e.g. src/facadex/detect/models/facade_openings_fp32.onnx)")
    p.add_argument("--out", required=True, help="the int8 model to write")
    p.add_argument("--data", default=None, help="CMP folder or data root (default: ../shared/data or $FACADEX_DATA)")
    p.add_argument("--synthetic-cache", default=None, metavar="NPZ",
                   help="a training run's synthetic_train.npz: its façades join the calibration crops")
    p.add_argument("--synthetic", type=int, default=None, metavar="N",
                   help="with --synthetic-cache: the run's --synthetic; renders the cache again when it "
                        "is missing or was made otherwise (as the training does)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    data = resolve_data_root(a.data)
    synthetic = None
    if a.synthetic_cache and a.synthetic is not None:
        synthetic = load_or_build(a.synthetic_cache, a.synthetic, data)
    elif a.synthetic_cache:
        synthetic = read_cache(a.synthetic_cache)
    quantise_model(a.model, a.out, calibration_crops(data, TRAIN_M_PER_PX, synthetic, seed=a.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
