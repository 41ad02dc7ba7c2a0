"""Rotations between the panorama camera frame and the local world frame.

Frames (see docs/conventions.md):

* **local**: the city model's CRS minus a float64 origin; x east (grid), y north (grid),
  z up, metres.
* **cam**: the panorama's own frame; x right, y forward (the image's centre column at
  the horizon), z up (the image's top), before any rotation.

``R_local_from_cam = Rz(-heading) @ Rx(pitch) @ Ry(roll)``, applied once:

* heading: compass bearing of the forward axis, clockwise from grid north;
* pitch: positive when the forward axis tilts up;
* roll: positive when the right-hand side tilts down.
"""

from __future__ import annotations

import numpy as np


def rot_x(angle_rad: float) -> np.ndarray:
    """Right-handed rotation about x by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Right-handed rotation about y by ``angle_rad``."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Right-handed (counter-clockwise seen from above) rotation about z."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def R_local_from_cam(heading_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """Rotation taking camera-frame vectors to local-frame vectors.

    Parameters
    ----------
    heading_deg : float
        Grid bearing of the camera's forward axis, degrees clockwise from north.
    pitch_deg, roll_deg : float
        Nose-up pitch and right-side-down roll, degrees.

    Returns
    -------
    (3, 3) float64 orthonormal matrix with determinant +1.

    Examples
    --------
    >>> R = R_local_from_cam(90.0)
    >>> np.round(R @ [0.0, 1.0, 0.0], 12).tolist()   # forward points east
    [1.0, 0.0, 0.0]
    """
    h, p, r = np.radians([heading_deg, pitch_deg, roll_deg])
    return rot_z(-h) @ rot_x(p) @ rot_y(r)
