"""The label scheme shared by every data set: one class per pixel, and a value for "unknown"."""

from __future__ import annotations

#: Class ``k`` of a label image is ``CLASS_NAMES[k]``.
CLASS_NAMES = ("background", "window", "door")
#: Label of a pixel whose truth is not visible (out of view, behind an occluder): the loss
#: neither rewards nor punishes a guess there.
IGNORE = 255
