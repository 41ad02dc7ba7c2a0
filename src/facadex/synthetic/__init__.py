"""Ground-truth street scenes and the panorama renderer."""
