"""Pure geometry: the spherical camera, rotations, wall frames and CRS helpers."""
