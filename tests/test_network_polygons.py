"""Pavement polygons as input: derived centrelines, lanes from the width, the polygon footprint.

Answers from geometry: a buffered arc of radius R has its centreline on the circle
(curvature 1/R, radius R); a rectangle's centreline is the straight line midway
between its long sides; a strip of width W has area / length = W; a cell is pavement
when its centre lies in the polygon (counted here with numpy, not the rasteriser).
"""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
import rasterio
import shapely
from rasterio.crs import CRS
from rasterio.transform import Affine

from hydrorisk_gis.cli import main
from hydrorisk_gis.io.network import read_pavement_polygons
from hydrorisk_gis.io.rasters import GridSpec, write_raster
from hydrorisk_gis.ops.centrelines import derive_centrelines, roads_from_polygons
from hydrorisk_gis.ops.operating import centreline_samples

UTM = "EPSG:26917"
X0, Y0 = 500000.0, 3000000.0


def arc_polygon(radius_m, width_m, length_m=150.0, turn=+1):
    theta = np.linspace(0.0, length_m / radius_m, 600)
    centre = np.column_stack([radius_m * np.sin(theta), turn * radius_m * (1.0 - np.cos(theta))])
    return shapely.LineString(centre).buffer(width_m / 2.0, cap_style="flat"), (0.0, turn * radius_m)


@pytest.mark.parametrize("radius_m, width_m, turn", [(60.0, 7.2, +1), (250.0, 7.2, -1), (800.0, 11.0, +1),
                                                     (120.0, 3.6, -1)])
def test_derived_centreline_of_a_buffered_arc_has_curvature_one_over_r(radius_m, width_m, turn):
    polygon, centre = arc_polygon(radius_m, width_m, turn=turn)
    parts, width = derive_centrelines(polygon)
    assert len(parts) == 1
    line = parts[0]
    xy = shapely.get_coordinates(line)
    assert xy[0, 0] < xy[-1, 0]  # oriented west to east
    r = np.hypot(xy[:, 0] - centre[0], xy[:, 1] - centre[1])
    assert np.abs(r[1:-1] - radius_m).max() < 0.02  # on the circle within 2 cm
    assert width == pytest.approx(width_m, rel=0.02)
    assert line.length == pytest.approx(150.0, abs=0.5 * width_m)
    s = centreline_samples(xy, spacing_m=1.0, window_m=30.0)
    body = (s["station_m"] > 20.0) & (s["station_m"] < s["length_m"] - 20.0)
    # travelling west to east the arc turns left for turn=+1 (centre to the north)
    assert s["curvature_1_m"][body] == pytest.approx(np.full(body.sum(), turn / radius_m), rel=0.005)


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0, 71.0])
def test_derived_centreline_ends_continue_straight_to_the_flat_end(angle_deg):
    """A straight strip at any angle: the whole derived line is its axis, ends included (no bend to a corner)."""
    a = np.radians(angle_deg)
    axis = shapely.LineString([(X0, Y0), (X0 + 90.0 * np.cos(a), Y0 + 90.0 * np.sin(a))])
    parts, width = derive_centrelines(axis.buffer(4.8, cap_style="flat"))
    assert len(parts) == 1
    xy = shapely.get_coordinates(parts[0])
    offset = (xy[:, 0] - X0) * -np.sin(a) + (xy[:, 1] - Y0) * np.cos(a)
    along = (xy[:, 0] - X0) * np.cos(a) + (xy[:, 1] - Y0) * np.sin(a)
    assert np.abs(offset).max() < 0.01
    assert along.min() == pytest.approx(0.0, abs=0.01) and along.max() == pytest.approx(90.0, abs=0.01)
    assert width == pytest.approx(9.6, rel=1e-3)


def test_derived_centreline_of_a_rectangle_is_straight_in_the_middle():
    polygon = shapely.box(X0, Y0, X0 + 100.0, Y0 + 7.0)
    parts, width = derive_centrelines(polygon)
    assert len(parts) == 1
    xy = shapely.get_coordinates(parts[0])
    assert np.abs(xy[:, 1] - (Y0 + 3.5)).max() < 1e-3
    assert xy[:, 0].min() == pytest.approx(X0, abs=0.01) and xy[:, 0].max() == pytest.approx(X0 + 100.0, abs=0.01)
    assert width == pytest.approx(7.0, rel=1e-3)


def write_polygons(tmp_path, polygons, **columns):
    path = tmp_path / "pavement.gpkg"
    gpd.GeoDataFrame(columns or {"id": list(range(len(polygons)))}, geometry=polygons, crs=UTM).to_file(
        path, layer="carriageway", driver="GPKG")
    return path


def test_lanes_come_from_the_width_or_the_attribute(tmp_path):
    polygons = [shapely.box(X0, Y0, X0 + 80, Y0 + 7.2), shapely.box(X0, Y0 + 50, X0 + 80, Y0 + 54.5),
                shapely.box(X0, Y0 + 100, X0 + 80, Y0 + 114.4), shapely.box(X0, Y0 + 150, X0 + 80, Y0 + 159.7536)]
    path = write_polygons(tmp_path, polygons, LANES=[None, None, 3, None], NAME=["a", "b", "c", "d"])
    pavement = read_pavement_polygons(path, working_crs=UTM, attribute_map={"lanes": "LANES", "road_id": "NAME"},
                                      options={"defaults": {"lane_width_m": 3.6}})
    roads = roads_from_polygons(pavement).roads.set_index("road_id")
    # 7.2 m / 3.6 m -> 2 lanes of 3.6 m; 4.5 m -> 1 lane (two-way: shared); 14.4 m with lanes = 3 -> 3.6 m lanes
    assert (roads.loc["a", "lanes_forward"], roads.loc["a", "lanes_backward"]) == (1, 1)
    assert roads.loc["a", "lane_width_m"] == pytest.approx(3.6, rel=1e-3)
    assert bool(roads.loc["b", "shared_lane"]) and roads.loc["b", "lane_width_m"] == pytest.approx(3.6)
    assert (roads.loc["c", "lanes_forward"], roads.loc["c", "lanes_backward"]) == (2, 1)
    assert roads.loc["c", "lane_width_m"] == pytest.approx(3.6)
    # 2 x 12 ft lanes + 2 x 4 ft shoulders = 9.7536 m: 2 lanes (the 2.55 m left over is under 3/4 of a lane)
    assert (roads.loc["d", "lanes_forward"], roads.loc["d", "lanes_backward"]) == (1, 1)
    assert roads.loc["d", "lane_width_m"] == pytest.approx(3.6)
    assert roads["derived_width_m"].to_numpy() == pytest.approx([7.2, 4.5, 14.4, 9.7536], rel=1e-3)
    assert pavement.defaults_applied["lanes"]["null"] == 3


def grid_and_surface(tmp_path, *, width=480, height=160, nan_cols=None):
    grid = GridSpec(Affine(0.25, 0.0, X0 - 10.0, 0.0, -0.25, Y0 + 20.0), CRS.from_epsg(26917), width, height)
    z = np.zeros(grid.shape)
    if nan_cols is not None:
        z[:, nan_cols] = np.nan
    surface = tmp_path / "surface.tif"
    write_raster(surface, z, grid, units="m")
    return grid, surface


def cell_centres(grid):
    cols, rows = np.meshgrid(np.arange(grid.width), np.arange(grid.height))
    return X0 - 10.0 + (cols + 0.5) * 0.25, Y0 + 20.0 - (rows + 0.5) * 0.25


def test_operating_from_polygons_alone(tmp_path):
    # a 7.2 m carriageway from x0 to x0 + 100 m: two lanes of 3.6 m, eastbound on the south half
    polygon = shapely.box(X0, Y0 + 0.1, X0 + 100.0, Y0 + 7.3)
    path = write_polygons(tmp_path, [polygon], SPEED=[60])
    grid, surface = grid_and_surface(tmp_path)
    options = tmp_path / "network.yaml"
    options.write_text("network:\n  attribute_map: {speed: SPEED}\n", encoding="utf-8")
    out = tmp_path / "work"
    status = main(["operating", "--pavement-polygons", str(path), "--surface", str(surface), "-o", str(out),
                   "--network-options", str(options)])
    assert status == 0
    with rasterio.open(out / "pavement_mask.tif") as src:
        mask = src.read(1)
    with rasterio.open(out / "operating.tif") as src:
        bands = {name: src.read(i + 1) for i, name in enumerate(src.descriptions)}
    x, y = cell_centres(grid)
    inside = (x > X0) & (x < X0 + 100.0) & (y > Y0 + 0.1) & (y < Y0 + 7.3)
    assert np.array_equal(mask == 1, inside)
    lane = np.isfinite(bands["direction"])
    assert np.all(inside[lane])
    column = np.argmin(np.abs(x[0] - (X0 + 50.0)))
    ys = y[:, column]
    d = bands["direction"][:, column]
    # right-hand traffic: +1 (eastbound, the digitised west-to-east direction) south of the middle line
    middle = Y0 + 3.7
    assert np.all(d[(ys > Y0 + 0.1) & (ys < middle)] == 1) and np.all(d[(ys > middle) & (ys < Y0 + 7.3)] == -1)
    assert np.nanmax(bands["speed_kmh"]) == np.nanmin(bands["speed_kmh"]) == 60.0
    summary = json.loads((out / "operating.json").read_text())
    assert summary["centrelines"] == "derived from the pavement polygons"
    derived = gpd.read_file(out / "centerlines.gpkg", layer="centerlines")
    assert len(derived) == 1 and derived.geometry.iat[0].length == pytest.approx(100.0, abs=0.05)


def test_polygons_with_centrelines_give_the_footprint_only(tmp_path):
    # centrelines with 2 x 3.6 m lanes and 1.2 m shoulders; the polygon is 6 m wide: lanes are cut to it
    line = shapely.LineString([(X0, Y0 + 5.0), (X0 + 100.0, Y0 + 5.0)])
    network = tmp_path / "centerlines.gpkg"
    gpd.GeoDataFrame({"ROADWAY_ID": ["1"], "SPEED_MPH": [45], "LANES": [2], "LANE_WIDTH_FT": [None],
                      "SHLD_WIDTH_FT": [None], "ONEWAY": ["N"], "AADT": [1000], "SURF_TYPE": ["DGAC"]},
                     geometry=[line], crs=UTM).to_file(network, layer="centerlines", driver="GPKG")
    polygon = shapely.box(X0 + 20.0, Y0 + 2.0, X0 + 80.0, Y0 + 8.0)
    path = write_polygons(tmp_path, [polygon])
    grid, surface = grid_and_surface(tmp_path)
    out = tmp_path / "work"
    assert main(["operating", str(network), "--pavement-polygons", str(path), "--surface", str(surface),
                 "-o", str(out)]) == 0
    with rasterio.open(out / "pavement_mask.tif") as src:
        mask = src.read(1)
    with rasterio.open(out / "operating.tif") as src:
        lane = np.isfinite(src.read(src.descriptions.index("direction") + 1))
    x, y = cell_centres(grid)
    inside = (x > X0 + 20.0) & (x < X0 + 80.0) & (y > Y0 + 2.0) & (y < Y0 + 8.0)
    assert np.array_equal(mask == 1, inside)
    assert np.array_equal(lane, inside)  # the 7.2 m of lanes cover the whole 6 m polygon, nothing outside it
    assert not (out / "centerlines.gpkg").exists()


def test_rut_profiles_follow_the_derived_centrelines(tmp_path):
    from hydrorisk_gis.ops.surface_run import centrelines_for_ruts as _centrelines_for_ruts

    grid, _ = grid_and_surface(tmp_path)
    path = write_polygons(tmp_path, [shapely.box(X0, Y0 + 0.1, X0 + 100.0, Y0 + 7.3)])
    lines = _centrelines_for_ruts(grid, polygons=str(path))
    assert len(lines) == 1
    xy = shapely.get_coordinates(lines[0])
    assert np.abs(xy[:, 1] - (Y0 + 3.7)).max() < 1e-3


def test_operating_needs_centrelines_or_polygons(tmp_path, capsys):
    _, surface = grid_and_surface(tmp_path)
    status = main(["operating", "--surface", str(surface), "-o", str(tmp_path / "work")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "--pavement-polygons" in err[0]
    assert not (tmp_path / "work" / "operating.tif").exists()


def test_openstreetmap_area_highway_polygons(tmp_path):
    """Closed ways tagged area:highway (OSM wiki Key:area:highway) are carriageway polygons."""
    from pyproj import Transformer

    corners = [(-81.8000, 26.6000), (-81.7990, 26.6000), (-81.7990, 26.60007), (-81.8000, 26.60007)]
    nodes = "".join(f'<node id="{i + 1}" version="1" lat="{lat}" lon="{lon}"/>' for i, (lon, lat) in enumerate(corners))
    path = tmp_path / "areas.osm"
    path.write_text('<?xml version="1.0" encoding="UTF-8"?><osm version="0.6" generator="t">' + nodes
                    + '<way id="50" version="1"><nd ref="1"/><nd ref="2"/><nd ref="3"/><nd ref="4"/><nd ref="1"/>'
                    + '<tag k="area:highway" v="primary"/></way>'
                    + '<way id="51" version="1"><nd ref="1"/><nd ref="2"/><tag k="highway" v="primary"/></way></osm>',
                    encoding="utf-8")
    pavement = read_pavement_polygons(path, working_crs=UTM, options={"class_defaults": {"primary": {"speed_kmh": 70}}})
    assert len(pavement.polygons) == 1
    to_utm = Transformer.from_crs("EPSG:4326", UTM, always_xy=True)
    expected = shapely.Polygon([to_utm.transform(lon, lat) for lon, lat in corners]).area
    assert pavement.polygons.geometry.area.iat[0] == pytest.approx(expected, rel=1e-4)
    assert pavement.polygons["road_class"].iat[0] == "primary" and pavement.polygons["speed_kmh"].iat[0] == 70.0
    assert pavement.polygons["road_id"].iat[0] == "50"
