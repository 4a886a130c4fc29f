"""segments.csv / hotspots.csv and the GeoPackage's segments_table / hotspots_table (issue 9 item 5):
keyed by road, direction, lane and the network's own mileposts, WGS 84 ends, H_R and its parts, exposures,
rank, in SI or US customary units.

The end-to-end cases run the real operating stage (``hydrorisk operating``) on an agency centreline with a
``BEGIN_POST`` milepost column and the package on its outputs; the answers come from the network itself
(its mileposts, its speed in mph and lane width in ft coming back exactly), from the exact unit definitions
(NIST SP 811: 1 mi = 5280 ft, 1 in = 25.4 mm) and from the UTM projection's closed-form values.
"""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pandas as pd
import pyogrio
import pytest
import shapely
from pyproj import Transformer
from rasterio.crs import CRS
from rasterio.transform import Affine

from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.io.rasters import GridSpec, read_named_bands, write_raster
from hydrorisk_gis.ops.agency_tables import (UNIT_SYSTEMS, line_ends, segments_table, to_lonlat, to_unit_system,
                                             us_name)
from hydrorisk_gis.ops.package import build_package

X0, Y0 = 500000.0, 3000000.0
BEGIN_POST_MI = 12.345
ROAD_LENGTH_M = 100.0
LANE_WIDTH_M = 12 * 0.3048
#: The film patch: lane 1 (south of the eastward centreline), 30-40 m along the road.
PATCH_FROM_M, PATCH_TO_M = 30.0, 40.0
FILM_IN_PATCH = 0.02


def _network(path, *, begin_post=BEGIN_POST_MI):
    line = shapely.LineString([(X0 + 10.0, Y0), (X0 + 10.0 + ROAD_LENGTH_M, Y0)])
    gpd.GeoDataFrame({"ROADWAY_ID": ["10070000"], "SPEED_MPH": [45], "LANES": [2], "LANE_WIDTH_FT": [12.0],
                      "SHLD_WIDTH_FT": [4.0], "ONEWAY": ["N"], "AADT": [9000], "SURF_TYPE": ["DGAC"],
                      "BEGIN_POST": [begin_post]},
                     geometry=[line], crs="EPSG:26917").to_file(path, layer="centerlines", driver="GPKG")
    return path


def make_agency_work(tmp_path, *, maps=("begin_station=BEGIN_POST",)):
    """A work folder: the operating stage run on the agency centreline, then risk/WFT/classes on its grid.

    H_R per lane cell: dry 1e-4, wet grip 1e-3, film FILM_IN_PATCH on the patch (else 0).
    """
    network = _network(tmp_path / "centerlines.gpkg")
    grid = GridSpec(Affine(0.25, 0.0, X0, 0.0, -0.25, Y0 + 15.0), CRS.from_epsg(26917), 480, 120)
    surface = tmp_path / "surface.tif"
    write_raster(surface, np.zeros(grid.shape), grid, units="m")
    work = tmp_path / "work"
    args = ["operating", str(network), "--surface", str(surface), "-o", str(work), "--segment-length-m", "20"]
    for pair in maps:
        args += ["--map", pair]
    assert main(args) == 0
    operating, _ = read_named_bands(work / "operating.tif")
    lane = np.isfinite(operating["segment_id"])
    cols, rows = np.meshgrid(np.arange(grid.width), np.arange(grid.height))
    x = X0 + (cols + 0.5) * 0.25
    y = Y0 + 15.0 - (rows + 0.5) * 0.25
    along = x - (X0 + 10.0)
    patch = lane & (y < Y0) & (along >= PATCH_FROM_M) & (along <= PATCH_TO_M)

    def on_lanes(values):
        return np.where(lane, values, np.nan)

    parts = {"dry": on_lanes(np.full(grid.shape, 1e-4)), "wet_grip": on_lanes(np.full(grid.shape, 1e-3)),
             "film": on_lanes(np.where(patch, FILM_IN_PATCH, 0.0))}
    bands = {"hydroplaning_risk": parts["dry"] + parts["wet_grip"] + parts["film"]}
    bands.update({f"hydroplaning_risk_{m}": v for m, v in parts.items()})
    bands.update({"min_pm_g": on_lanes(np.where(patch, -0.1, 0.5)),
                  "dominant_rain_class": on_lanes(np.where(patch, 1.0, 0.0)),
                  "dominant_vehicle_class": on_lanes(np.zeros(grid.shape))})
    write_raster(work / "risk.tif", bands, grid, tags={"primary_scenario": "cornering"})
    (work / "wft").mkdir()
    write_raster(work / "wft" / "wft_heavy.tif", {"wft_mm": on_lanes(np.where(patch, 2.54, 0.254))}, grid)
    (work / "rain_classes.json").write_text(json.dumps({"classes": [{"name": "heavy"}]}))
    (work / "fleet.json").write_text(json.dumps({"classes": [{"name": "car", "share": 1.0}]}))
    return work, patch


def _read_csv(path):
    return pd.read_csv(path, dtype={"road_id": str})


@pytest.fixture(scope="module")
def us_package(tmp_path_factory):
    root = tmp_path_factory.mktemp("agency_us")
    work, patch = make_agency_work(root)
    out = root / "out"
    assert main(["package", "--work", str(work), "-o", str(out / "risk.gpkg"), "--units", "us"]) == 0
    return out, work, patch


def test_mileposts_come_back_in_the_networks_own_miles(us_package):
    out, _, _ = us_package
    table = _read_csv(out / "tables" / "segments.csv")
    assert list(table.columns[:8]) == ["segment_id", "road_id", "direction", "lane_index", "milepost_from_mi",
                                       "milepost_to_mi", "station_from_ft", "station_to_ft"]
    assert set(table["road_id"]) == {"10070000"} and len(table) == 10  # 5 sections of 20 m in each direction
    for direction, group in table.groupby("direction"):
        group = group.sort_values("milepost_from_mi")
        # the first section starts at the feature's BEGIN_POST, the last ends 100 m further on
        assert group["milepost_from_mi"].iloc[0] == BEGIN_POST_MI
        assert group["milepost_to_mi"].iloc[-1] == round(BEGIN_POST_MI + ROAD_LENGTH_M / 1609.344, 6)
        np.testing.assert_allclose(np.diff(group["milepost_from_mi"]), 20.0 / 1609.344, atol=2e-6)
        # the same stations in feet: 1 mi = 5280 ft exactly (milepost rounded to 1e-6 mi = 0.005 ft)
        np.testing.assert_allclose(group["station_from_ft"], group["milepost_from_mi"] * 5280.0, atol=6e-3)
        np.testing.assert_allclose(group["length_ft"], 20.0 / 0.3048, atol=5e-4)  # kept to 0.001 ft
    # sorted by road, the digitised direction first, lane, milepost
    assert list(table["direction"]) == [1] * 5 + [-1] * 5
    assert table.loc[table["direction"] == 1, "milepost_from_mi"].is_monotonic_increasing


def test_us_units_return_the_networks_own_speed_and_lane_width(us_package):
    out, _, _ = us_package
    table = _read_csv(out / "tables" / "segments.csv")
    # SPEED_MPH 45 and LANE_WIDTH_FT 12 went in as km/h and m and come back exactly
    np.testing.assert_allclose(table["speed_mph"], 45.0, rtol=1e-12)
    np.testing.assert_allclose(table["lane_width_ft"], 12.0, rtol=1e-12)
    assert not any(c.endswith(("_m", "_mm", "_kmh", "_m2")) for c in table.columns)
    # WFT 2.54 mm in the patch = 0.1 in (25.4 mm per inch)
    assert table["wft_max_heavy_in"].max() == pytest.approx(0.1, rel=1e-6)
    # H_R columns are probabilities, the same in both systems: the parts add up to the mean
    np.testing.assert_allclose(table["hr_dry_mean"] + table["hr_wet_grip_mean"] + table["hr_film_mean"],
                               table["hr_mean"], rtol=2e-6)
    # exposures: lane AADT (9000 / 2 lanes) x 365 x hr_mean
    np.testing.assert_allclose(table["exposures_per_year"], 4500.0 * 365.0 * table["hr_mean"], rtol=1e-6)
    assert table.loc[table["rank"] == 1, "hr_film_p95"].item() == pytest.approx(FILM_IN_PATCH, rel=1e-6)


def test_section_ends_are_in_wgs84_at_the_lane_centre(us_package):
    out, _, _ = us_package
    table = _read_csv(out / "tables" / "segments.csv")
    to_wgs84 = Transformer.from_crs("EPSG:26917", "EPSG:4326", always_xy=True)
    for row in table.itertuples():
        # lane 1 of each direction is its right-hand lane: south of the eastward centreline for +1
        y = Y0 - LANE_WIDTH_M / 2 if row.direction == 1 else Y0 + LANE_WIDTH_M / 2
        along_from = (row.station_from_ft - BEGIN_POST_MI * 5280.0) * 0.3048
        along_to = (row.station_to_ft - BEGIN_POST_MI * 5280.0) * 0.3048
        lon_from, lat_from = to_wgs84.transform(X0 + 10.0 + along_from, y)
        lon_to, lat_to = to_wgs84.transform(X0 + 10.0 + along_to, y)
        # the "from" end is at the lower milepost whatever the travel direction (1e-7 deg ~ 1 cm)
        assert (row.lon_from_deg, row.lat_from_deg) == pytest.approx((lon_from, lat_from), abs=1e-7)
        assert (row.lon_to_deg, row.lat_to_deg) == pytest.approx((lon_to, lat_to), abs=1e-7)


def test_hotspots_csv_has_road_milepost_and_lonlat(us_package):
    out, _, patch = us_package
    hotspots = _read_csv(out / "tables" / "hotspots.csv")
    assert len(hotspots) == 1
    row = hotspots.iloc[0]
    assert (row["road_id"], row["direction"], row["lane_index"], row["mechanism"]) == ("10070000", 1, 1, "film")
    # stations of the patch's cell centres: 30.125 ... 39.875 m along the road
    assert row["milepost_from_mi"] == pytest.approx(BEGIN_POST_MI + 30.125 / 1609.344, abs=2e-6)
    assert row["milepost_to_mi"] == pytest.approx(BEGIN_POST_MI + 39.875 / 1609.344, abs=2e-6)
    assert row["area_ft2"] == pytest.approx(patch.sum() * 0.0625 / 0.3048 ** 2, rel=1e-6)
    to_wgs84 = Transformer.from_crs("EPSG:26917", "EPSG:4326", always_xy=True)
    lon_w, lat_s = to_wgs84.transform(X0 + 10.0 + PATCH_FROM_M, Y0 - LANE_WIDTH_M)
    lon_e, lat_n = to_wgs84.transform(X0 + 10.0 + PATCH_TO_M, Y0)
    assert lon_w <= row["peak_lon_deg"] <= lon_e and lat_s <= row["peak_lat_deg"] <= lat_n
    assert "peak_x" not in hotspots.columns  # located in WGS 84, not in the grid's UTM


def test_geopackage_tables_hold_the_csv_columns(us_package):
    out, _, _ = us_package
    for name in ("segments", "hotspots"):
        csv = _read_csv(out / "tables" / f"{name}.csv")
        table = pyogrio.read_dataframe(out / "risk.gpkg", layer=f"{name}_table", read_geometry=False)
        assert list(table.columns) == list(csv.columns)
        for column in csv.columns:
            if pd.api.types.is_numeric_dtype(csv[column]):
                np.testing.assert_allclose(table[column].to_numpy(float), csv[column].to_numpy(float), rtol=1e-11)
            else:
                assert table[column].astype(str).tolist() == csv[column].astype(str).tolist()
    info = pyogrio.read_info(out / "risk.gpkg", layer="segments_table")
    assert info["geometry_type"] is None  # a non-spatial table (gpkg_contents data_type 'attributes')
    meta = pyogrio.read_dataframe(out / "risk.gpkg", layer="run_metadata")
    assert meta.loc[meta.key == "table_units", "value"].item() == "us"
    assert "BEGIN_POST (mi)" in meta.loc[meta.key == "milepost_reference", "value"].item()


def test_si_tables_and_kilometre_posts(tmp_path):
    work, _ = make_agency_work(tmp_path, maps=("begin_station=BEGIN_POST", "begin_station_units=km"))
    summary = build_package(work, output=tmp_path / "risk.gpkg")
    assert summary["units"] == "si" and summary["milepost_units"] == "km"
    table = _read_csv(tmp_path / "tables" / "segments.csv")
    assert "milepost_from_km" in table.columns and "milepost_from_mi" not in table.columns
    assert table["milepost_from_km"].min() == BEGIN_POST_MI  # 12.345 km
    np.testing.assert_allclose(table["station_from_m"], table["milepost_from_km"] * 1000.0, atol=1e-3)
    np.testing.assert_allclose(table["speed_kmh"], 45 * 1.609344, rtol=1e-12)
    assert "wft_max_heavy_mm" in table.columns and "length_m" in table.columns


def test_no_begin_station_gives_stations_from_the_feature_start(tmp_path):
    work, _ = make_agency_work(tmp_path, maps=())
    build_package(work, output=tmp_path / "risk.gpkg")
    table = _read_csv(tmp_path / "tables" / "segments.csv")
    assert not any(c.startswith("milepost_") for c in table.columns)
    assert table["station_from_m"].min() == 0.0 and table["station_to_m"].max() == pytest.approx(ROAD_LENGTH_M)


def test_columns_added_upstream_are_carried_and_converted(tmp_path):
    """A flag or an area the network stage adds (e.g. outside_surface, ponded_area_m2) reaches the CSV."""
    work, _ = make_agency_work(tmp_path)
    segments = gpd.read_file(work / "segments.gpkg", layer="segments")
    segments["outside_surface"] = segments["segment_id"] == segments["segment_id"].min()
    segments["ponded_area_m2"] = 1.0
    segments.to_file(work / "segments.gpkg", layer="segments", driver="GPKG")
    build_package(work, output=tmp_path / "risk.gpkg", units="us")
    table = _read_csv(tmp_path / "tables" / "segments.csv")
    assert table["outside_surface"].sum() == 1 and table["outside_surface"].dtype == bool
    np.testing.assert_allclose(table["ponded_area_ft2"], 1.0 / 0.3048 ** 2, rtol=1e-6)  # 10.7639 ft² per m²


def test_bad_units_are_one_line_and_write_nothing(tmp_path, capsys):
    work, _ = make_agency_work(tmp_path)
    with pytest.raises(InvalidArgumentError, match="si or us"):
        build_package(work, output=tmp_path / "out" / "risk.gpkg", units="metric")
    assert not (tmp_path / "out").exists()
    status = main(["package", "--work", str(work), "-o", str(tmp_path / "out" / "risk.gpkg"), "--units", "metric"])
    assert status == 2 and "metric" in capsys.readouterr().err
    assert not (tmp_path / "out" / "risk.gpkg").exists()


def test_unit_suffix_conversions_are_the_exact_definitions():
    frame = pd.DataFrame({"station_from_m": [1609.344], "wft_max_heavy_mm": [25.4], "speed_kmh": [100.0],
                          "curvature_1_m": [0.01], "pavement_area_m2": [1.0], "velocity_x_m_s": [0.3048],
                          "hr_mean": [0.5], "min_pm_g": [0.3], "aadt": [9000.0], "lon_from_deg": [-81.0],
                          "outside_surface": [True], "surface_type": ["DGAC"]})
    us = to_unit_system(frame, "us")
    assert us["station_from_ft"].item() == pytest.approx(5280.0, rel=1e-15)  # 1 mi
    assert us["wft_max_heavy_in"].item() == pytest.approx(1.0, rel=1e-15)
    assert us["speed_mph"].item() == pytest.approx(100.0 / 1.609344, rel=1e-15)
    assert us["curvature_1_ft"].item() == pytest.approx(0.003048, rel=1e-15)  # R = 100 m = 328.08 ft
    assert us["pavement_area_ft2"].item() == pytest.approx(10.763910416709722, rel=1e-15)
    assert us["velocity_x_ft_s"].item() == pytest.approx(1.0, rel=1e-15)
    for column in ("hr_mean", "min_pm_g", "aadt", "lon_from_deg", "outside_surface", "surface_type"):
        assert us[column].item() == frame[column].item()
    assert to_unit_system(frame, "si") is frame
    assert us_name("station_from_m") == ("station_from_ft", pytest.approx(1 / 0.3048))
    assert us_name("hr_cell_p95") is None and us_name("n_cells") is None
    assert UNIT_SYSTEMS == ("si", "us")
    from hydrorisk_gis.commands.package import _UNIT_SYSTEMS

    assert _UNIT_SYSTEMS == UNIT_SYSTEMS


def test_lonlat_on_the_utm_central_meridian():
    # UTM zone 17N (WGS 84): the central meridian is 81° W; northing = k0 · meridian arc, k0 = 0.9996, and the
    # WGS 84 meridian arc from the equator to 45° is 4 984 944.378 m, so 45° N is at 4 982 950.400 m
    lon, lat = to_lonlat([500000.0, 500000.0], [0.0, 0.9996 * 4984944.378], "EPSG:32617")
    assert lon == pytest.approx([-81.0, -81.0], abs=1e-12)
    assert lat == pytest.approx([0.0, 45.0], abs=1e-8)
    lon, lat = to_lonlat([np.nan], [0.0], CRS.from_epsg(32617))
    assert np.isnan(lon[0]) and np.isnan(lat[0])


def test_line_ends_put_the_lower_station_first():
    lines = [shapely.LineString([(0, 0), (5, 0), (10, 0)]), shapely.LineString([(10, 1), (0, 1)]), None]
    x0, y0, x1, y1 = line_ends(lines, [1, -1, 1])
    assert (x0[0], x1[0]) == (0, 10) and (x0[1], y0[1], x1[1], y1[1]) == (0, 1, 10, 1)  # drawn against: swapped
    assert np.isnan([x0[2], y0[2], x1[2], y1[2]]).all()


def test_segments_table_without_mileposts_keeps_the_key_first():
    segments = gpd.GeoDataFrame({"segment_id": [2, 1], "road_id": ["A", "A"], "direction": [1, 1],
                                 "lane_index": [1, 1], "station_from_m": [10.0, 0.0], "station_to_m": [20.0, 10.0],
                                 "part": [0, 0], "part_index": [0, 0], "surface_code": [1, 1], "hr_mean": [0.1, 0.2]},
                                geometry=[shapely.LineString([(500010, 0), (500020, 0)]),
                                          shapely.LineString([(500000, 0), (500010, 0)])], crs="EPSG:32617")
    table = segments_table(segments)
    assert list(table["segment_id"]) == [1, 2]  # by station
    assert {"part", "part_index", "surface_code", "geometry"}.isdisjoint(table.columns)
    assert list(table.columns[:6]) == ["segment_id", "road_id", "direction", "lane_index", "station_from_m",
                                       "station_to_m"]
    with pytest.raises(InvalidArgumentError, match="m, km, mi, ft"):
        segments_table(segments, milepost_units="furlong")
