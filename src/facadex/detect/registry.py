"""Detector backends by name: ``get_detector("default" | "onnx:PATH" | "classical" | "oracle")``."""

from __future__ import annotations

from facadex.detect.base import Detector
from facadex.detect.classical import ClassicalDetector
from facadex.detect.onnx_backend import DEFAULT_MODEL, OnnxDetector
from facadex.detect.oracle import OracleDetector
from facadex.errors import DetectorError

VALID_SPECS = ("default", "onnx:PATH", "classical", "oracle")


def get_detector(spec: str = "default", threads: int = 2) -> Detector:
    """A detector backend from its spec.

    Parameters
    ----------
    spec : str
        ``"default"``: the shipped ONNX model (onnxruntime on the CPU);
        ``"onnx:PATH"``: a user's ONNX model with the same contract (docs/detector.md);
        ``"classical"``: colour, edges and projection profiles with a grid prior;
        ``"oracle"``: reads truth label images (:class:`~facadex.detect.oracle.OracleDetector`).
    threads : int
        onnxruntime intra-op threads (ONNX backends only).

    Raises
    ------
    DetectorError
        For an unknown spec (the message lists the valid ones) or a model that cannot load.

    >>> get_detector("classical").name
    'classical'
    """
    if not isinstance(spec, str):
        raise DetectorError(f"detector spec must be a string; got {spec!r}")
    s = spec.strip()
    if s == "default":
        if not DEFAULT_MODEL.is_file():
            raise DetectorError(f"the shipped model is missing from the package: {DEFAULT_MODEL}")
        return OnnxDetector(DEFAULT_MODEL, threads=threads, name="default")
    if s.startswith("onnx:"):
        path = s[len("onnx:"):]
        if not path:
            raise DetectorError("detector spec 'onnx:' needs a path, e.g. onnx:my_model.onnx")
        return OnnxDetector(path, threads=threads)
    if s == "classical":
        return ClassicalDetector()
    if s == "oracle":
        return OracleDetector()
    raise DetectorError(f"unknown detector {spec!r}; valid: {', '.join(VALID_SPECS)}")
