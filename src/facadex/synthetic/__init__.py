"""Ground-truth street scenes and the panorama renderer.

* :func:`facadex.synthetic.street.make_street` — a procedural street (canal, modern, mixed);
* :func:`facadex.synthetic.scene.scene_from_city_model` — true openings on a real model;
* :func:`facadex.synthetic.render.render_panorama` — exact equirectangular ray casting;
* :func:`facadex.synthetic.render.make_metadata_table` — the canonical panorama table.

See docs/synthetic.md.
"""
