"""Segmentation models run with onnxruntime: the shipped model and users' models.

The model contract (see docs/detector.md):

* input ``image``: float32 ``(N, 3, H, W)``, RGB scaled to [0, 1] then normalised with
  mean ``(0.485, 0.456, 0.406)`` and std ``(0.229, 0.224, 0.225)``; H and W multiples
  of 32 (the image is zero-padded to fit); invalid pixels are black (0 before
  normalisation);
* output (the first): float32 logits ``(N, 3, H, W)`` for background / window / door;
* the image is resampled to the model's resolution before inference: the ONNX metadata
  key ``facadex.m_per_px`` if present, else ``model_m_per_px`` (0.05 m/px, 20 px/m).

Large façades are cut into overlapping tiles (``tile`` px at model resolution, blended
with linear ramps); the probabilities are resampled back to the input image, where
:func:`facadex.detect.postprocess.probabilities_to_detections` turns them into openings.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

from facadex.detect.base import Detection
from facadex.detect.postprocess import PostprocessConfig, check_inputs, probabilities_to_detections
from facadex.errors import DetectorError

MEAN = np.array([0.485, 0.456, 0.406], np.float32)
STD = np.array([0.229, 0.224, 0.225], np.float32)
#: ``(1, 256, 3)``: the normalised value of each 8-bit level per channel, computed as the
#: model contract says (float32 ``(v / 255 − mean) / std``), so a table look-up gives the
#: same floats as the arithmetic on every pixel.
_NORMALISED = ((np.arange(256, dtype=np.float32)[:, None] / 255.0 - MEAN) / STD).reshape(1, 256, 3)
_NORMALISED_PER_CHANNEL = [np.ascontiguousarray(_NORMALISED[0, :, c]) for c in range(3)]
DEFAULT_MODEL = Path(__file__).with_name("models") / "facade_openings.onnx"
DEFAULT_M_PER_PX = 0.05
#: Post-processing for the learned models, tuned on the CMP validation split with the
#: shipped model: a part must have a mean opening probability ≥ 0.8 (window precision
#: 0.53 → 0.72 at about the same recall), parts are also cut at probability valleys below
#: 0.75 of their peaks (two windows merged over a narrow pier: window IoU +0.01, recall
#: +0.02), and edge refinement stays off (it moved edges to glass/frame lines inside the
#: annotated openings: window IoU −0.02). Pieces of one kind whose gap keeps a mean opening
#: probability ≥ 0.6 join again (``frame_merge_prob``: the probability split also cut windows
#: at glazing bars the model half saw; CMP validation window F1 0.806 → 0.833, 0.824 → 0.831
#: without the glass high-rise cmp_b0045; synthetic 0.937 → 0.939, photo 0.797 → 0.799; but
#: canal streets at 4096 px 0.885 → 0.836, whose open shutters between two windows get a high
#: opening probability; 0.4–0.5 join real windows in the photo split, 0.7 gains less).
#: A part that does not reach the bottom of the façade is a door only from 2.0 m tall (1.8 m
#: in :class:`PostprocessConfig`): the model calls shop windows and tall upper-floor windows
#: doors too, and a French door is taller (CMP validation door F1 0.419 → 0.433, window F1
#: 0.832 → 0.831; synthetic door F1 0.897 → 0.929, window 0.936 → 0.939; photo split, canal
#: and modern streets unchanged; docs/detector.md, round 5).
ONNX_POSTPROCESS = PostprocessConfig(min_score=0.8, refine_edges=False, soft_split_ratio=0.75,
                                     frame_merge_prob=0.6, door_min_tall_m=2.0)


@lru_cache(maxsize=8)
def _session(path: str, threads: int):
    try:
        import onnxruntime as ort
    except ImportError as exc:  # pragma: no cover - onnxruntime is a core dependency
        raise DetectorError("onnxruntime is not installed") from exc
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    # no busy-waiting between ops: on a shared or pooled machine spinning threads cost
    # twice the CPU of the inference itself (docs/speed.md)
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        return ort.InferenceSession(path, sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise DetectorError(f"cannot load ONNX model {path}: {exc}") from exc


def normalised_planes(image: np.ndarray) -> np.ndarray:
    """``(3, h, w)`` float32, C-contiguous: the model input of an RGB uint8 image (the
    contract's normalisation, tabulated), written plane by plane, so that no interleaved
    float copy is transposed (a third of the time of one table look-up on all channels)."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise DetectorError(f"the detector takes an RGB uint8 image of shape (h, w, 3), got {image.dtype} {image.shape}")
    out = np.empty((3, *image.shape[:2]), np.float32)
    for c, plane in enumerate(cv2.split(np.ascontiguousarray(image))):
        cv2.LUT(plane, _NORMALISED_PER_CHANNEL[c], dst=out[c])
    return out


def softmax_in_place(logits: np.ndarray) -> np.ndarray:
    """The softmax over the classes of ``(3, h, w)`` float32 logits, written over them: the
    arithmetic of ``exp(l - max) / sum`` over axis 0, plane by plane (the same floats, without
    the temporaries of the axis reductions)."""
    top = np.maximum(logits[0], logits[1])
    np.maximum(top, logits[2], out=top)
    logits -= top
    np.exp(logits, out=logits)
    total = logits[0] + logits[1]
    total += logits[2]
    logits /= total
    return logits


def _ramp(n: int, overlap: int) -> np.ndarray:
    w = np.ones(n, np.float32)
    if overlap > 0:
        r = (np.arange(overlap, dtype=np.float32) + 1) / (overlap + 1)
        w[:overlap] = r
        w[-overlap:] = r[::-1]
    return w


def _starts(total: int, tile: int, step: int) -> list[int]:
    if total <= tile:
        return [0]
    s = list(range(0, total - tile, step)) + [total - tile]
    return sorted(set(s))


class OnnxDetector:
    """A window/door segmentation model in ONNX (see the module text).

    Parameters
    ----------
    path : str or Path
        The .onnx file.
    threads : int
        onnxruntime intra-op threads.
    model_m_per_px : float, optional
        The model's training resolution; default: the model's ``facadex.m_per_px``
        metadata, else 0.05.
    tile, overlap : int
        Tile side and overlap in pixels at model resolution (multiples of 32).
    postprocess : PostprocessConfig
        Default :data:`ONNX_POSTPROCESS`.
    flip_tta : bool
        Also run the mirrored image and average the logits (test-time augmentation,
        twice the inference time).
    name : str
    """

    def __init__(self, path: str | Path, threads: int = 2, model_m_per_px: float | None = None,
                 tile: int = 1024, overlap: int = 128, postprocess: PostprocessConfig = ONNX_POSTPROCESS,
                 flip_tta: bool = False, name: str | None = None):
        self.path = Path(path)
        if not self.path.is_file():
            raise DetectorError(f"ONNX model not found: {self.path}")
        self.threads = int(threads)
        self.session = _session(str(self.path.resolve()), self.threads)
        meta = self.session.get_modelmeta().custom_metadata_map
        self.model_m_per_px = float(model_m_per_px or meta.get("facadex.m_per_px", DEFAULT_M_PER_PX))
        if tile % 32 or overlap % 32 or overlap >= tile:
            raise DetectorError(f"tile ({tile}) and overlap ({overlap}) must be multiples of 32, overlap < tile")
        self.tile, self.overlap = tile, overlap
        self.postprocess = postprocess
        self.flip_tta = bool(flip_tta)
        self.input_name = self.session.get_inputs()[0].name
        self.name = name or f"onnx:{self.path}"

    # ------------------------------------------------------------------ inference
    def _run(self, x: np.ndarray) -> np.ndarray:
        try:
            out = self.session.run(None, {self.input_name: x})[0]
        except Exception as exc:
            raise DetectorError(f"{self.name}: inference failed on input {x.shape}: {exc}") from exc
        if out.ndim != 4 or out.shape[1] != 3 or out.shape[2:] != x.shape[2:]:
            raise DetectorError(f"{self.name}: output must be (N, 3, H, W) logits like the input "
                                f"{x.shape}; got {out.shape}")
        return out

    def logits_at_model_scale(self, image: np.ndarray) -> np.ndarray:
        """``(3, h, w)`` logits for an RGB uint8 image already at model resolution."""
        h, w = image.shape[:2]
        x = normalised_planes(image)
        H, W = max(32, -(-h // 32) * 32), max(32, -(-w // 32) * 32)
        zero = ((0 - MEAN) / STD).astype(np.float32)[:, None, None]
        if H <= self.tile and W <= self.tile:
            if (H, W) == (h, w):
                return self._run(x[None])[0]
            pad = np.broadcast_to(zero, (3, H, W)).copy()
            pad[:, :h, :w] = x
            return self._run(pad[None])[0, :, :h, :w]
        # tiles
        Ht, Wt = max(H, self.tile), max(W, self.tile)
        canvas = np.broadcast_to(zero, (3, Ht, Wt)).copy()
        canvas[:, :h, :w] = x
        acc = np.zeros((3, Ht, Wt), np.float32)
        wsum = np.zeros((Ht, Wt), np.float32)
        t, step = self.tile, self.tile - self.overlap
        wt = np.outer(_ramp(t, self.overlap // 2), _ramp(t, self.overlap // 2))
        for r in _starts(Ht, t, step):
            for c in _starts(Wt, t, step):
                out = self._run(canvas[None, :, r:r + t, c:c + t])[0]
                acc[:, r:r + t, c:c + t] += out * wt
                wsum[r:r + t, c:c + t] += wt
        return (acc / np.maximum(wsum, 1e-6))[:, :h, :w]

    def predict_probabilities(self, image: np.ndarray, valid: np.ndarray, m_per_px: float) -> np.ndarray:
        """Class probabilities ``(3, H, W)`` float32 at the input image's resolution."""
        check_inputs(image, valid, m_per_px)
        h, w = valid.shape
        image = np.ascontiguousarray(image)
        img = image if valid.all() else cv2.bitwise_and(image, image, mask=np.asarray(valid, np.uint8))  # invalid pixels black
        f = m_per_px / self.model_m_per_px
        if abs(f - 1) > 0.02:
            nh, nw = max(8, int(round(h * f))), max(8, int(round(w * f)))
            interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
            img = cv2.resize(img, (nw, nh), interpolation=interp)
        logits = self.logits_at_model_scale(img)
        if self.flip_tta:
            logits = 0.5 * (logits + self.logits_at_model_scale(np.ascontiguousarray(img[:, ::-1]))[:, :, ::-1])
        p = softmax_in_place(logits)
        if p.shape[1:] != (h, w):
            p = cv2.resize(p.transpose(1, 2, 0), (w, h), interpolation=cv2.INTER_LINEAR).transpose(2, 0, 1)
        return np.ascontiguousarray(p, dtype=np.float32)

    def detect(self, image: np.ndarray, valid: np.ndarray, m_per_px: float) -> list[Detection]:
        """Openings in one rectified façade image (see :mod:`facadex.detect.base`)."""
        p = self.predict_probabilities(image, valid, m_per_px)
        return probabilities_to_detections(p, valid, m_per_px, image, self.postprocess)
