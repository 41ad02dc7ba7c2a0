"""Opening detectors on rectified façade images (see :mod:`facadex.detect.base`)."""
