"""Builds the truth JSON from the edges read by eye (kept with the README)."""
import json
import sys
from pathlib import Path


def rect(u0, v0, u1, v1, kind="window", **kw):
    return {"kind": kind, "polygon_uv": [[u0, v0], [u1, v0], [u1, v1], [u0, v1]], **kw}
def grid(cols, rows, kind="window", skip=()):
    return [rect(c0, r0, c1, r1, kind) for j, (r1, r0) in enumerate(rows) for i, (c0, c1) in enumerate(cols)
            if (i, j) not in skip]
K = "NL.IMBAG.Pand.0363100012143961"
south_cols = [(0.64, 1.58), (1.85, 2.78), (3.04, 3.96), (4.25, 5.15), (5.87, 6.75), (7.04, 7.92), (8.20, 9.10), (9.36, 10.24)]
south_rows = [(29.0, 26.65), (26.25, 23.55), (23.25, 20.6), (20.0, 17.6), (16.95, 14.85), (14.1, 12.0), (11.2, 9.1)]
south = grid(south_cols, south_rows) + [rect(0.0, 6.05, 1.98, 8.1), rect(3.65, 3.95, 5.30, 8.05), rect(5.55, 3.95, 8.9, 8.05)]
facades = [
    {"key": "kattenburg-south", "facade_id": f"{K}/3", "annotated_from": "TMX7316010203-000724_pano_0000_000149",
     "openings": south, "ignore_uv": [[[0, 0], [10.85, 0], [10.85, 3.3], [0, 3.3]]]},
]
west_rows = [(24.88, 22.54), (21.83, 19.96), (19.0, 17.0), (16.2, 14.0), (13.29, 11.08), (10.42, 8.23), (7.58, 5.29)]
west = grid([(11.02, 11.90)], west_rows) + [rect(10.75, 2.0, 12.83, 4.04)]
facades.append({"key": "kattenburg-west", "facade_id": f"{K}/2", "annotated_from": "TMX7316010203-000724_pano_0000_000063",
     "openings": west, "ignore_uv": [[[0, 0], [4.7, 0], [4.7, 26.2], [0, 26.2]]]})
pal_cols = [(2.16, 3.71), (5.54, 7.11), (8.91, 10.44), (12.29, 13.74), (15.66, 17.14), (19.01, 20.49), (22.36, 23.84)]
palace = grid(pal_cols, [(23.15, 21.5), (19.9, 16.7), (12.9, 11.25), (9.5, 6.3)]) + grid(pal_cols, [(4.45, 1.25)], kind="door")
facades.append({"key": "palace-stair-block", "facade_id": "paleis/0", "annotated_from": "TMX7316010203-000716_pano_0000_001622",
     "openings": palace, "ignore_uv": []})
exec(open(sys.argv[2]).read()) if len(sys.argv) > 2 else None
views = [
    {"facade": "kattenburg-south", "panorama_id": "TMX7316010203-000724_pano_0000_000149", "city_model": "kattenburg"},
    {"facade": "kattenburg-west", "panorama_id": "TMX7316010203-000724_pano_0000_000063", "city_model": "kattenburg"},
    {"facade": "kattenburg-west", "panorama_id": "TMX7316010203-000724_pano_0000_000215", "city_model": "kattenburg",
     "camera_z_from_ellipsoidal": True, "max_distance_m": 80.0},
    {"facade": "palace-stair-block", "panorama_id": "TMX7316010203-000716_pano_0000_001622", "city_model": "dam-blocks",
     "camera_z_from_ellipsoidal": True, "max_distance_m": 100.0},
]
for f in facades:
    f["building_id"] = f["facade_id"].rsplit("/", 1)[0]
    f["n_openings"] = len(f["openings"])
doc = {"name": "facadex real-façade truth, Amsterdam", "version": 1,
       "convention": "docs/conventions.md#openings: an opening is the hole in the wall (outer edge of its frame), "
                     "axis-aligned rectangles in the facade's wall frame (u, v metres)",
       "city_models": {"kattenburg": {"path": "amsterdam/kattenburg_0363100012143961.city.json"},
                       "dam-blocks": {"outlines": "amsterdam/facade_outlines.json", "ground_z": 1.0,
                                      "buildings": ["paleis", "tussauds"]}},
       "uncertainty_m": {"kattenburg-south": 0.1, "kattenburg-west": 0.1, "palace-stair-block": 0.15},
       "facades": facades, "views": views}
Path(sys.argv[1]).write_text(json.dumps(doc, indent=1) + "\n")
