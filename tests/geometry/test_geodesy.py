import numpy as np
import pyproj
import pytest

from facadex.errors import CRSError
from facadex.geometry.geodesy import (
    ellipsoidal_to_model_height,
    geoid_status,
    get_transformer,
    grid_bearing_of_true_north_deg,
    horizontal_crs,
    lonlat_to_crs,
)

# Amersfoort, Onze Lieve Vrouwetoren: the origin of RD, (155000, 463000) by definition.
AMERSFOORT = (5.387206, 52.155174)


@pytest.mark.parametrize("crs", ["EPSG:28992", "EPSG:7415", 28992, pyproj.CRS("EPSG:7415")])
def test_amersfoort_lands_on_rd_origin(crs):
    x, y = lonlat_to_crs(*AMERSFOORT, crs)
    assert abs(x - 155000.0) < 1.0 and abs(y - 463000.0) < 1.0


def test_vectorised_matches_scalar_and_axis_order_is_lon_lat():
    lon = np.array([4.893055, 4.923131, 5.387206])
    lat = np.array([52.372893, 52.379205, 52.155174])
    x, y = lonlat_to_crs(lon, lat, "EPSG:28992")
    assert x.shape == (3,)
    for i in range(3):
        xi, yi = lonlat_to_crs(lon[i], lat[i], "EPSG:28992")
        assert (xi, yi) == pytest.approx((x[i], y[i]), abs=1e-6)
    # Amsterdam is north-west of Amersfoort: smaller x, larger y.
    assert 115000 < x[0] < 130000 and 480000 < y[0] < 495000


def test_compound_crs_uses_its_horizontal_part():
    assert horizontal_crs("EPSG:7415").to_epsg() == 28992
    assert horizontal_crs("EPSG:28992").to_epsg() == 28992
    assert get_transformer("EPSG:4326", "EPSG:28992") is get_transformer("EPSG:4326", "EPSG:28992")


def test_unknown_crs_and_missing_crs_refused():
    with pytest.raises(CRSError, match="unknown CRS"):
        lonlat_to_crs(4.9, 52.4, "EPSG:999999")
    with pytest.raises(CRSError, match="no CRS"):
        lonlat_to_crs(4.9, 52.4, None)


def test_grid_bearing_of_true_north_sign_and_size_in_amsterdam():
    # RD's central meridian is 5.3876° E; Amsterdam (4.9° E) lies west of it, where true
    # north leans east (clockwise) of grid north: gamma ≈ (lon - lon0) * sin(lat) * -1.
    g = grid_bearing_of_true_north_deg(4.9, 52.37, "EPSG:7415")
    expected = -(4.9 - 5.38764) * np.sin(np.radians(52.37))
    assert 0.3 < g < 0.5
    assert g == pytest.approx(expected, abs=0.02)
    # East of the central meridian the sign flips; on it, it vanishes.
    assert -0.9 < grid_bearing_of_true_north_deg(6.5, 52.37, "EPSG:28992") < -0.8
    assert abs(grid_bearing_of_true_north_deg(5.38764, 52.0, "EPSG:28992")) < 0.01


def test_grid_bearing_checked_by_projection():
    # A point 100 m to true north, projected, lies at grid bearing = gamma.
    lon, lat = 4.9, 52.37
    g = grid_bearing_of_true_north_deg(lon, lat, "EPSG:28992")
    x0, y0 = lonlat_to_crs(lon, lat, "EPSG:28992")
    x1, y1 = lonlat_to_crs(lon, lat + 100 / 111_200, "EPSG:28992")
    assert np.degrees(np.arctan2(x1 - x0, y1 - y0)) == pytest.approx(g, abs=1e-3)


def test_nap_height_needs_a_grid_and_says_so():
    status = geoid_status("EPSG:7415")
    if status.available:  # a machine with the NLGEO2018 grid installed
        z = ellipsoidal_to_model_height(4.893, 52.373, 47.0, "EPSG:7415")
        assert 2.0 < z < 5.0  # geoid height in Amsterdam ≈ 43.3 m
    else:
        assert "nlgeo2018" in status.reason.lower()
        assert ellipsoidal_to_model_height(4.893, 52.373, 47.0, "EPSG:7415") is None


def test_crs_without_vertical_datum_gives_none():
    status = geoid_status("EPSG:28992")
    assert not status.available and "no vertical datum" in status.reason
    assert ellipsoidal_to_model_height(4.9, 52.37, 47.0, "EPSG:28992") is None


def test_ellipsoidal_targets_pass_heights_through_real_transformations():
    assert ellipsoidal_to_model_height(4.9, 52.37, 47.0, "EPSG:4979") == pytest.approx(47.0, abs=1e-6)
    # RD New with Bessel ellipsoidal heights: a 3D Helmert, not the ballpark copy.
    rd3d = pyproj.CRS("EPSG:28992").to_3d()
    z = ellipsoidal_to_model_height(4.9, 52.37, 47.0, rd3d)
    assert z is not None and 0.0 < z < 10.0
