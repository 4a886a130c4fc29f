"""``hydrorisk route`` and ``hydrorisk wft`` end to end, and their error cases."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin

from conftest import write_geotiff
from hydrorisk_gis.cli import main

DX = 0.25


def _write(path, z, crs, *, nodata=-9999.0, dtype="float32", transform=None):
    return write_geotiff(path, z, crs=crs, transform=transform or from_origin(500000.0, 3000000.0, DX, DX),
                         dtype=dtype, nodata=nodata, nonfinite_to_nodata=True)


def _lane(n=64, cross=0.02, grade=0.01):
    rows, cols = np.mgrid[0:n, 0:n]
    z = 30.0 - cross * rows * DX - grade * cols * DX
    z[0:2, 0:3] = np.nan  # nodata corner
    return z


@pytest.fixture
def lane(tmp_path, utm_crs):
    return _write(tmp_path / "lane.tif", _lane(), utm_crs)


def test_wft_kinematic_report_and_outputs(tmp_path, lane):
    out, depth, report = tmp_path / "wft.tif", tmp_path / "depth.tif", tmp_path / "report.json"
    status = main(["wft", str(lane), "-o", str(out), "--intensity", "60", "--mpd-mm", "0.5", "--depth-out",
                   str(depth), "--report", str(report), "--velocity", "--tile-size", "24", "--workers", "2"])
    assert status == 0
    rep = json.loads(report.read_text())
    for key in ("solver", "cells", "rain_rate_m3_s", "outflow_rate_m3_s", "rain_volume_m3", "outflow_volume_m3",
                "storage_m3", "mass_balance_error", "steady_state", "simulated_s", "wall_s", "min_slope_cells"):
        assert key in rep
    cells = 64 * 64 - 6
    assert rep["cells"] == cells
    assert rep["rain_rate_m3_s"] == pytest.approx(60 / 3.6e6 * cells * DX * DX)
    assert abs(rep["mass_balance_error"]) < 1e-12 and rep["steady_state"] is True
    with rasterio.open(out) as src, rasterio.open(lane) as surf:
        assert src.descriptions == ("wft_mm", "velocity_x_m_s", "velocity_y_m_s", "ponded_depth_mm", "ponded")
        assert src.crs == surf.crs and src.transform == surf.transform and src.nodata == surf.nodata
        wft = src.read(1, masked=True)
        vx, vy = src.read(2), src.read(3)
        assert wft.mask[0, 0] and not wft.mask[10, 10]
    with rasterio.open(depth) as src:
        h = src.read(1, masked=True).astype(float)
    # WFT = 1000 h - TXD with TXD = 0.2 + 0.8 MPD (ASTM E1845)
    txd = 0.2 + 0.8 * 0.5
    expect = np.maximum(0, 1000 * h - txd)
    assert np.allclose(wft.astype(float)[~wft.mask], expect[~wft.mask], atol=1e-3)
    # flow runs down the cross-slope and the grade: south-east, i.e. vx > 0 and vy < 0
    assert (vx[20:40, 20:40] > 0).all() and (vy[20:40, 20:40] < 0).all()
    # storage = sum of depth x cell area
    assert rep["storage_m3"] == pytest.approx(float(h.sum()) * DX * DX, rel=1e-5)


def test_routing_is_reused_and_gives_the_same_wft(tmp_path, lane):
    routing = tmp_path / "routing.tif"
    assert main(["route", str(lane), "-o", str(routing), "--tile-size", "16"]) == 0
    with rasterio.open(routing) as src:
        assert list(src.descriptions) == ["filled_z_m", "ponded_depth_m", "sca_m", "slope", "flow_dir_rad",
                                          "flowpath_length_m", "flowpath_mean_slope", "min_slope_flag"]
    for intensity in ("25", "100"):
        direct, reused = tmp_path / f"a{intensity}.tif", tmp_path / f"b{intensity}.tif"
        assert main(["wft", str(lane), "-o", str(direct), "--intensity", intensity]) == 0
        assert main(["wft", str(lane), "-o", str(reused), "--intensity", intensity, "--routing", str(routing)]) == 0
        with rasterio.open(direct) as a, rasterio.open(reused) as b:
            assert np.array_equal(a.read(1), b.read(1))


@pytest.mark.parametrize("solver", ["gallaway", "rrl", "pavdrn"])
def test_empirical_solvers_end_to_end(tmp_path, lane, solver):
    from hydrorisk_gis.kernels.empirical import empirical_wft

    out, report = tmp_path / "wft.tif", tmp_path / "r.json"
    assert main(["wft", str(lane), "-o", str(out), "--intensity", "80", "--solver", solver, "--mpd-mm", "0.4",
                 "--report", str(report)]) == 0
    assert json.loads(report.read_text())["solver"] == solver
    with rasterio.open(out) as src:
        wft = src.read(1, masked=True)
    # a cell in the middle of the lane: the flow path from the upslope (north) edge
    r, c = 40, 40
    s = math.hypot(0.02, 0.01)
    x_north = (r + 0.5) * DX * s / 0.02
    x_west = (c + 0.5) * DX * s / 0.01
    length = min(x_north, x_west)
    kw = {"mannings_n": 0.0327} if solver == "pavdrn" else {}  # the CLI's default n (FDOT DGAC)
    point = empirical_wft(solver, length_m=length, slope=s, intensity_mm_h=80.0, txd_mm=0.2 + 0.8 * 0.4, **kw)
    assert float(wft[r, c]) == pytest.approx(point, rel=0.03)


def test_dynamic_solver_end_to_end(tmp_path, utm_crs):
    n = 24
    rows, cols = np.mgrid[0:n, 0:n]
    z = 5.0 - 0.05 * DX * cols - 0.01 * DX * rows  # a steep plane: supercritical sheet flow
    surface = _write(tmp_path / "steep.tif", z, utm_crs)
    out, report = tmp_path / "dyn.tif", tmp_path / "dyn.json"
    assert main(["wft", str(surface), "-o", str(out), "--intensity", "100", "--solver", "dynamic", "--report",
                 str(report), "--duration-s", "20", "--velocity"]) == 0
    rep = json.loads(report.read_text())
    assert rep["solver"] == "dynamic" and rep["simulated_s"] == pytest.approx(20.0, rel=0.05)
    assert abs(rep["rain_volume_m3"] - rep["outflow_volume_m3"] - rep["storage_m3"]) < 1e-6 * rep["rain_volume_m3"]
    with rasterio.open(out) as src:
        assert src.count == 5  # wft_mm, the velocity, ponded_depth_mm, ponded
        assert np.nanmax(src.read(1, masked=True)) > 0


def _assert_fails(args, capsys, *, outputs, expect):
    status = main(args)
    err = capsys.readouterr().err.strip()
    assert status == 2
    assert len(err.splitlines()) == 1 and expect in err, err
    for path in outputs:
        assert not path.exists()
    leftovers = [p for p in outputs[0].parent.iterdir() if ".partial" in p.name]
    assert not leftovers


def test_error_missing_file(tmp_path, capsys):
    out = tmp_path / "w.tif"
    _assert_fails(["wft", str(tmp_path / "nope.tif"), "-o", str(out), "--intensity", "50"], capsys,
                  outputs=[out], expect="does not exist")


def test_error_not_a_raster(tmp_path, capsys):
    bad = tmp_path / "bad.tif"
    bad.write_text("not a raster")
    out = tmp_path / "w.tif"
    _assert_fails(["wft", str(bad), "-o", str(out), "--intensity", "50"], capsys, outputs=[out],
                  expect="not a raster")


def test_error_geographic_crs(tmp_path, capsys):
    geo = _write(tmp_path / "geo.tif", _lane(16), CRS.from_epsg(4326),
                 transform=from_origin(-81.0, 27.0, 1e-5, 1e-5))
    out, rep = tmp_path / "w.tif", tmp_path / "r.json"
    _assert_fails(["wft", str(geo), "-o", str(out), "--intensity", "50", "--report", str(rep)], capsys,
                  outputs=[out, rep], expect="reproject")
    _assert_fails(["route", str(geo), "-o", str(out)], capsys, outputs=[out], expect="reproject")


@pytest.mark.parametrize("lon,lat,hemisphere", [(-81.0, 27.0, 6), (2.35, 48.85, 6), (151.2, -33.9, 7)])
def test_geographic_crs_message_names_the_data_s_utm_zone(tmp_path, capsys, lon, lat, hemisphere):
    # the UTM zone by its definition (6-degree zones from 180 W; EPSG 326zz north, 327zz south),
    # not by the code's PROJ query
    zone = int((lon + 180.0) // 6) + 1
    code = f"EPSG:32{hemisphere}{zone:02d}"
    geo = _write(tmp_path / "geo.tif", _lane(16), CRS.from_epsg(4326), transform=from_origin(lon, lat, 1e-5, 1e-5))
    out = tmp_path / "w.tif"
    _assert_fails(["route", str(geo), "-o", str(out)], capsys, outputs=[out], expect=f"gdalwarp -t_srs {code}")


@pytest.mark.parametrize("value", ["0", "-5"])
def test_error_intensity_not_positive(tmp_path, lane, capsys, value):
    out = tmp_path / "w.tif"
    _assert_fails(["wft", str(lane), "-o", str(out), f"--intensity={value}"], capsys, outputs=[out],
                  expect="--intensity")


def test_error_negative_mannings_n(tmp_path, lane, capsys, utm_crs):
    out, rep = tmp_path / "w.tif", tmp_path / "r.json"
    _assert_fails(["wft", str(lane), "-o", str(out), "--intensity", "50", "--mannings-n=-0.01", "--report",
                   str(rep)], capsys, outputs=[out, rep], expect="--mannings-n")
    n_raster = np.full((64, 64), 0.015)
    n_raster[30, 30] = -0.02
    n_path = _write(tmp_path / "n.tif", n_raster, utm_crs)
    _assert_fails(["wft", str(lane), "-o", str(out), "--intensity", "50", "--mannings-n", str(n_path), "--report",
                   str(rep), "--tile-size", "16"], capsys, outputs=[out, rep], expect="--mannings-n")


def test_error_mask_on_another_grid(tmp_path, lane, capsys, utm_crs):
    mask = _write(tmp_path / "mask.tif", np.ones((32, 64)), utm_crs, dtype="uint8", nodata=0)
    out, depth = tmp_path / "w.tif", tmp_path / "d.tif"
    _assert_fails(["wft", str(lane), "-o", str(out), "--intensity", "50", "--mask", str(mask), "--depth-out",
                   str(depth)], capsys, outputs=[out, depth], expect="another grid")
    _assert_fails(["route", str(lane), "-o", str(out), "--mask", str(mask)], capsys, outputs=[out],
                  expect="another grid")


def test_mask_edge_is_free_outfall(tmp_path, lane, utm_crs):
    mask = np.zeros((64, 64))
    mask[8:56, 8:56] = 1
    mask_path = _write(tmp_path / "mask.tif", mask, utm_crs, dtype="uint8", nodata=255)
    out, report = tmp_path / "w.tif", tmp_path / "r.json"
    assert main(["wft", str(lane), "-o", str(out), "--intensity", "50", "--mask", str(mask_path), "--report",
                 str(report), "--tile-size", "20"]) == 0
    rep = json.loads(report.read_text())
    assert rep["cells"] == 48 * 48
    assert abs(rep["mass_balance_error"]) < 1e-12
    with rasterio.open(out) as src:
        wft = src.read(1, masked=True)
    assert wft.mask[:8].all() and not wft.mask[8:56, 8:56].any()


def test_laminar_option_and_nan_nodata(tmp_path, utm_crs):
    """--laminar gives h = (3 ν q / (g S))^(1/3) on a plane; a NaN-nodata surface keeps NaN."""
    n = 48
    rows, cols = np.mgrid[0:n, 0:n]
    slope = 0.03
    z = 12.0 - slope * (cols + 0.5) * DX  # drains east, divide at the west edge
    z[40:, 40:] = np.nan
    surface = _write(tmp_path / "plane.tif", z, utm_crs, nodata=float("nan"))
    out, depth = tmp_path / "lam.tif", tmp_path / "lam_depth.tif"
    assert main(["wft", str(surface), "-o", str(out), "--intensity", "40", "--laminar", "--depth-out",
                 str(depth)]) == 0
    with rasterio.open(depth) as src:
        h = src.read(1).astype(float)
        assert math.isnan(src.nodata)
    q = 40 / 3.6e6 * (cols + 0.5) * DX
    g, nu = 9.80665, 1.004e-6
    expected = (3 * nu * q / (g * slope)) ** (1 / 3)
    assert np.allclose(h[5:35, 5:35], expected[5:35, 5:35], rtol=2e-4)  # float32 surface and output
    assert np.isnan(h[45, 45])


def test_min_slope_cells_reported_with_and_without_routing(tmp_path, utm_crs):
    z = _lane(48)
    z[20:26, 20:30] -= 0.02  # a pond: flat after filling, the bound binds there
    surface = _write(tmp_path / "pond.tif", z, utm_crs)
    routing, r1, r2 = tmp_path / "routing.tif", tmp_path / "r1.json", tmp_path / "r2.json"
    assert main(["route", str(surface), "-o", str(routing)]) == 0
    with rasterio.open(routing) as src:
        flags = src.read(list(src.descriptions).index("min_slope_flag") + 1, masked=True)
        ponded = src.read(list(src.descriptions).index("ponded_depth_m") + 1, masked=True)
    n_flag = int((flags == 1).sum())
    assert n_flag >= int((ponded > 1e-6).sum()) > 0
    assert main(["wft", str(surface), "-o", str(tmp_path / "a.tif"), "--intensity", "50", "--report", str(r1)]) == 0
    assert main(["wft", str(surface), "-o", str(tmp_path / "b.tif"), "--intensity", "50", "--routing", str(routing),
                 "--report", str(r2)]) == 0
    assert json.loads(r1.read_text())["min_slope_cells"] == n_flag
    assert json.loads(r2.read_text())["min_slope_cells"] == n_flag
