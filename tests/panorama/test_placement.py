from pathlib import Path

import numpy as np
import pyproj
import pytest

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.errors import CRSError, MetadataError
from facadex.geometry.geodesy import geoid_status, grid_bearing_of_true_north_deg, lonlat_to_crs
from facadex.panorama.placement import camera_height_for, local_ground_z, place_panoramas
from facadex.panorama.record import PanoramaRecord

LON0, LAT0 = 4.923131, 52.379205  # near the Kattenburg tower, Amsterdam
X0, Y0 = lonlat_to_crs(LON0, LAT0, "EPSG:28992")
ORIGIN = np.array([round(X0) - 100.0, round(Y0) - 50.0, 0.0])


def wall(x0, x1, y, z0, height, fid="b/0"):
    """A wall along x at local y, facing +y, from z0 up ``height`` metres."""
    seg = FacadeSegment(
        origin=np.array([x1, y, z0]),
        u_axis=np.array([-1.0, 0.0, 0.0]),
        v_axis=np.array([0.0, 0.0, 1.0]),
        normal=np.array([0.0, 1.0, 0.0]),
        u_start=0.0,
        u_end=x1 - x0,
    )
    poly = np.array([[0.0, 0.0], [x1 - x0, 0.0], [x1 - x0, height], [0.0, height]])
    return Facade(fid, "b", ("b",), "2.2", (seg,), poly)


def rec(i, lon=LON0, lat=LAT0, **kw):
    kw.setdefault("heading_deg", 0.0)
    return PanoramaRecord(f"p{i}", Path(f"p{i}.jpg"), lat, lon, **kw)


# The camera sits at local (100, 50); a wall 10 m north of it, base at z = 1.2 m.
FACADES = [wall(80.0, 120.0, 60.0, 1.2, 12.0), wall(80.0, 120.0, 300.0, -5.0, 12.0, "far/0")]


def test_position_and_grid_heading():
    (p,) = place_panoramas([rec(0, heading_deg=90.0, camera_z_m=3.7)], crs="EPSG:7415", origin=ORIGIN)
    assert p.position[:2] == pytest.approx([X0 - ORIGIN[0], Y0 - ORIGIN[1]], abs=1e-6)
    assert p.position[2] == pytest.approx(3.7)
    gamma = grid_bearing_of_true_north_deg(LON0, LAT0, "EPSG:28992")
    assert 0.3 < gamma < 0.5
    assert p.heading_grid_deg == pytest.approx(90.0 + gamma, abs=1e-9)
    assert p.z_source == "camera_z_m"
    # camera_z_m is in the world's vertical datum: the origin's z is subtracted.
    (q,) = place_panoramas([rec(0, camera_z_m=3.7)], crs="EPSG:7415", origin=ORIGIN + [0, 0, 2.0])
    assert q.position[2] == pytest.approx(1.7)


def test_ground_plus_per_source_heights():
    recs = [
        rec(0, source="amsterdam"),
        rec(1, source="mapillary"),
        rec(2, source="mapillary", camera_height_m=1.6),
        rec(3, source=None),
    ]
    placed = place_panoramas(recs, crs="EPSG:7415", origin=ORIGIN, facades=FACADES)
    assert [p.z_source for p in placed] == ["ground+height"] * 4
    # Only the near wall (10 m away) is within 30 m; its base is z = 1.2.
    assert [round(p.position[2], 6) for p in placed] == [3.7, 3.2, 2.8, 3.7]
    over = place_panoramas(recs, crs="EPSG:7415", origin=ORIGIN, facades=FACADES, default_camera_height_m=3.0,
                           camera_height_by_source={"Amsterdam": 2.2})
    assert [round(p.position[2], 6) for p in over] == [3.4, 4.2, 2.8, 4.2]


def test_local_ground_takes_lowest_base_of_nearby_facades():
    facades = FACADES + [wall(90.0, 95.0, 45.0, 0.4, 3.0, "low/0")]
    z, nearest = local_ground_z([[100.0, 50.0], [100.0, 200.0]], facades)
    assert z[0] == pytest.approx(0.4)
    assert np.isnan(z[1]) and nearest[1] == pytest.approx(100.0, abs=1.0)
    # A long wall counts by its outline, not its corner vertices (corners 20+ m away).
    z2, n2 = local_ground_z([[100.0, 75.0]], [wall(60.0, 140.0, 60.0, 1.2, 12.0)], radius_m=20.0)
    assert z2[0] == pytest.approx(1.2) and n2[0] == pytest.approx(15.0, abs=1e-9)


def test_geoid_used_where_the_crs_has_ellipsoidal_heights():
    rd3d = pyproj.CRS("EPSG:28992").to_3d()  # Bessel ellipsoidal heights: a real 3D transform
    (p,) = place_panoramas([rec(0, altitude_ellipsoidal_m=46.93)], crs=rd3d, origin=ORIGIN, facades=FACADES)
    assert p.z_source == "geoid"
    assert 0.0 < p.position[2] < 10.0


def test_nap_without_grid_falls_back_to_ground():
    (p,) = place_panoramas([rec(0, altitude_ellipsoidal_m=46.93, source="amsterdam")], crs="EPSG:7415",
                           origin=ORIGIN, facades=FACADES)
    if geoid_status("EPSG:7415").available:
        assert p.z_source == "geoid" and 2.0 < p.position[2] < 5.0
    else:
        assert p.z_source == "ground+height" and p.position[2] == pytest.approx(3.7)


def test_no_elevation_source_explains_options():
    with pytest.raises(MetadataError, match=r"camera_z_m.*geoid.*facades="):
        place_panoramas([rec(0, altitude_ellipsoidal_m=46.9)], crs="EPSG:7415", origin=ORIGIN)
    far = rec(1, lat=LAT0 + 0.004)  # ~445 m north: ~145 m beyond the far wall
    with pytest.raises(MetadataError, match=r"no façade within 30 m.*p1"):
        place_panoramas([rec(0), far], crs="EPSG:7415", origin=ORIGIN, facades=FACADES)
    placed = place_panoramas([rec(0), far], crs="EPSG:7415", origin=ORIGIN, facades=FACADES, skip_unplaceable=True)
    assert [p.image_id for p in placed] == ["p0"]


def test_crs_mismatch_refused():
    with pytest.raises(CRSError, match="km"):
        place_panoramas([rec(0, camera_z_m=1.0)], crs="EPSG:3857", origin=ORIGIN)
    with pytest.raises(CRSError, match="not projected"):
        place_panoramas([rec(0, camera_z_m=1.0)], crs="EPSG:4326", origin=ORIGIN)
    with pytest.raises(CRSError, match="no CRS"):
        place_panoramas([rec(0, camera_z_m=1.0)], crs=None, origin=ORIGIN)


def test_camera_height_precedence():
    r = rec(0, source="kartaview")
    assert camera_height_for(r) == 2.0
    assert camera_height_for(r, default_camera_height_m=1.5) == 1.5
    assert camera_height_for(r, default_camera_height_m=1.5, camera_height_by_source={"kartaview": 1.8}) == 1.8
    assert camera_height_for(rec(0, source="other")) == 2.5


def test_kattenburg_panorama_placed_beside_the_tower(shared_data):
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.reader import load_city_model
    from facadex.panorama.metadata import read_panorama_table

    amsterdam = shared_data / "amsterdam"
    model = load_city_model(amsterdam / "kattenburg_0363100012143961.city.json")
    facades = extract_facades(model)
    table = read_panorama_table(amsterdam / "panoramas.csv")
    recs = [r for r in table.records if r.image_id.endswith(("000063", "000149"))]
    placed = place_panoramas(recs, crs=model.crs, origin=model.origin, facades=facades)
    verts = model.vertices_local
    for p in placed:
        assert p.z_source == "ground+height"
        ground = min(f.to_local(f.polygon_uv)[:, 2].min() for f in facades)
        assert p.position[2] == pytest.approx(ground + 2.5)
        # DESIGN.md: seen from about 17 m.
        d = np.hypot(*(verts[:, :2] - p.position[:2]).T).min()
        assert 8.0 < d < 30.0
