"""Opening detectors on rectified façade images (see :mod:`facadex.detect.base`).

Backends: ``get_detector("default")`` (the shipped ONNX model), ``"onnx:PATH"``,
``"classical"`` and ``"oracle"``; see docs/detector.md.
"""

from facadex.detect.base import Detection, Detector
from facadex.detect.classical import ClassicalDetector
from facadex.detect.onnx_backend import OnnxDetector
from facadex.detect.oracle import OracleDetector
from facadex.detect.postprocess import PostprocessConfig, probabilities_to_detections
from facadex.detect.registry import VALID_SPECS, get_detector

__all__ = [
    "ClassicalDetector",
    "Detection",
    "Detector",
    "OnnxDetector",
    "OracleDetector",
    "PostprocessConfig",
    "VALID_SPECS",
    "get_detector",
    "probabilities_to_detections",
]
