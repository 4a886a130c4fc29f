"""Fusion of scan and DEM (offset measurement, seam blending) and the `hydrorisk surface`
command end to end on a synthetic rutted road."""

from __future__ import annotations

import json
import logging

import numpy as np
import pyproj
import pytest
import rasterio
from rasterio.transform import Affine

from hydrorisk_gis.demo.scan import write_points
from hydrorisk_gis.cli import main
from hydrorisk_gis.ops.surface import blend_weights, fuse, measure_offset

E0, N0 = 500_000.0, 3_000_000.0
OFFSET_M = 0.03  # DEM above the scan


def plane_m(e, n):
    return 12.0 - 0.01 * (np.asarray(e) - E0) + 0.02 * (np.asarray(n) - N0)


def rut_m(n):
    """Two wheel-path ruts 6 mm deep, 0.7 m wide, at 0.9 m either side of the centreline y = N0 + 10."""
    out = np.zeros_like(np.asarray(n, dtype=float))
    for centre in (N0 + 9.1, N0 + 10.9):
        u = (np.asarray(n) - centre) / 0.35
        out -= np.where(np.abs(u) < 1, 0.006 * (1 - u * u), 0.0)
    return out


def test_offset_measurement_recovers_a_known_offset(caplog):
    rng = np.random.default_rng(7)
    truth = rng.uniform(0, 5, (80, 80))
    scan = truth + rng.normal(0, 0.003, truth.shape)
    dem = truth + 0.12
    overlap = np.zeros(truth.shape, bool)
    overlap[10:70, 20:60] = True
    with caplog.at_level(logging.WARNING):
        stats = measure_offset(dem, scan, overlap, warn_m=0.05)
    assert stats.n_cells == 2400
    assert stats.median_m == pytest.approx(0.12, abs=3 * 1.25 * 0.003 / np.sqrt(2400) + 1e-4)
    # MAD of a normal sample = 0.6745 sigma
    assert stats.mad_m == pytest.approx(0.6745 * 0.003, rel=0.1)
    assert stats.exceeds and "differ by +0.120 m" in caplog.text
    small = measure_offset(truth + 0.01, scan, overlap, warn_m=0.05)
    assert not small.exceeds and small.median_m == pytest.approx(0.01, abs=1e-3)
    none = measure_offset(dem, np.full(truth.shape, np.nan), overlap)
    assert none.n_cells == 0 and none.median_m is None


def test_seam_blend_is_linear_in_distance_from_the_scan_edge():
    shape = (20, 40)
    scan_mask = np.zeros(shape, bool)
    scan_mask[:, 10:] = True  # scan on the east, edge between columns 9 and 10
    w = blend_weights(scan_mask, seam_cells=4)
    # column 10 + j is j + 1 cells from the nearest DEM-only cell -> weight (j + 1) / 5, capped at 1
    expected = np.minimum((np.arange(30) + 1) / 5.0, 1.0)
    assert np.allclose(w[:, 10:], expected[None, :])
    assert (w[:, :10] == 0).all()
    fused = fuse(np.zeros(shape), np.where(scan_mask, 1.0, np.nan), seam_cells=4)
    assert np.allclose(fused, w)  # DEM 0, scan 1: the fused height is the scan weight
    dem_gap = np.zeros(shape)
    dem_gap[:, 30:] = np.nan  # DEM missing: scan alone, no blend there
    assert np.allclose(fuse(dem_gap, np.where(scan_mask, 1.0, np.nan), seam_cells=4)[:, 30:], 1.0)


# --- the command ---------------------------------------------------------------------------------

def write_site(tmp_path, *, scan_crs_in_header=True):
    rng = np.random.default_rng(8)
    dem = tmp_path / "dem.tif"
    cols, rows = np.meshgrid(np.arange(50) + 0.5, np.arange(30) + 0.5)
    tr = Affine(1.0, 0.0, E0 - 5, 0.0, -1.0, N0 + 25)
    xs, ys = tr @ (cols, rows)
    with rasterio.open(dem, "w", driver="GTiff", width=50, height=30, count=1, dtype="float64", crs="EPSG:26917",
                       transform=tr, nodata=-9999) as dst:
        dst.write(plane_m(xs, ys) + OFFSET_M, 1)
    n = 150_000
    e = E0 + rng.uniform(5, 35, n)
    nn = N0 + rng.uniform(6, 14, n)
    z = plane_m(e, nn) + rut_m(nn) + rng.normal(0, 0.002, n)
    scan = write_points(tmp_path / "scan.laz", e, nn, z, origin_xy=(E0, N0),
                        crs=pyproj.CRS.from_epsg(26917) if scan_crs_in_header else None)
    import geopandas as gpd
    from shapely.geometry import LineString

    net = tmp_path / "centerlines.gpkg"
    gpd.GeoDataFrame({"speed_kmh": [80]}, geometry=[LineString([(E0 + 2, N0 + 10), (E0 + 38, N0 + 10)])],
                     crs="EPSG:26917").to_file(net)
    return dem, scan, net


def test_surface_command_end_to_end(tmp_path, capsys):
    dem, scan, net = write_site(tmp_path)
    out = tmp_path / "work"
    rc = main(["surface", "--dem", str(dem), "--scan", str(scan), "--scan-classes", "11",
               "--grid-crs", "EPSG:26917", "--resolution-m", "0.25", "--bounds", str(E0), str(N0), str(E0 + 40),
               str(N0 + 20), "--network", str(net), "--seam-cells", "4", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    summary_line = [line for line in err.splitlines() if line.startswith("hydrorisk surface: ") and "cells" in line]
    assert summary_line and "12800 cells" in summary_line[-1] and str(out) in summary_line[-1]
    for name in ("surface.tif", "mpd_mm.tif", "coverage.tif", "rut_depth_mm.tif", "surface.json"):
        assert (out / name).is_file()
    info = json.loads((out / "surface.json").read_text())
    assert info["grid"]["cells"] == 160 * 80
    assert info["scan"]["points_read"] == 150_000 and info["scan"]["points_selected"] == 150_000
    assert info["offset_dem_minus_scan"]["median_m"] == pytest.approx(OFFSET_M, abs=1e-3)
    assert not info["offset_dem_minus_scan"]["exceeds_threshold"]
    # scan strip 30 m x 8 m of a 40 m x 20 m grid: 30 %
    assert info["scan"]["coverage_percent"] == pytest.approx(30.0, abs=0.5)

    with rasterio.open(out / "surface.tif") as src:
        z = src.read(1)
        assert src.descriptions == ("z_m",) and src.crs.to_epsg() == 26917
        cols, rows = np.meshgrid(np.arange(src.width) + 0.5, np.arange(src.height) + 0.5)
        xs, ys = src.transform @ (cols, rows)
    with rasterio.open(out / "coverage.tif") as src:
        cov = src.read(1)
    deep = (xs > E0 + 7) & (xs < E0 + 33) & (ys > N0 + 8) & (ys < N0 + 12)
    dem_only = (xs < E0 + 4) | (ys > N0 + 15) | (ys < N0 + 5)
    assert (cov[deep] == 1).all() and (cov[dem_only] == 0).all()
    # scan heights inside (median of ~37 points per cell, noise 2 mm; ruts resolved at 0.25 m)
    truth_scan = plane_m(xs, ys) + rut_m(ys)
    assert np.percentile(np.abs(z - truth_scan)[deep], 95) < 1.5e-3
    assert np.allclose(z[dem_only], plane_m(xs, ys)[dem_only] + OFFSET_M, atol=1e-4)
    with rasterio.open(out / "rut_depth_mm.tif") as src:
        rut = src.read(1, masked=True).filled(np.nan)
    # cells centred 25 mm from a rut's axis: their median height is the median of the rut profile
    # over the cell's 0.25 m (computed here by sampling), and the edge rests on the flat either side
    in_rut = deep & (np.abs(np.abs(ys - (N0 + 10)) - 0.9) < 0.13)
    cell_y = N0 + 9.0 + np.linspace(0, 0.25, 100_001)
    expected_mm = -1000.0 * np.median(rut_m(cell_y))
    assert np.nanmedian(rut[in_rut]) == pytest.approx(expected_mm, abs=0.6)
    # elsewhere only the noise of the cell medians (1.25 * 2 mm / sqrt(37) = 0.4 mm) shows, the
    # largest of ~15 samples under an edge reaching ~3 sigma; no rut is read into the DEM seam
    between = deep & (np.abs(ys - (N0 + 10)) < 0.3)
    outer = (xs > E0 + 7) & (xs < E0 + 33) & (np.abs(ys - (N0 + 10)) > 2.0)
    assert np.nanmax(rut[between]) < 2.0 and np.nanmax(rut[outer]) < 2.0
    with rasterio.open(out / "mpd_mm.tif") as src:
        mpd = src.read(1)
        source = src.read(2)
    assert np.allclose(mpd, 0.9) and (source == 3).all()  # 1.5 cm spacing: default MPD


def test_surface_command_errors_leave_no_output(tmp_path, capsys):
    dem, _, _ = write_site(tmp_path)
    (tmp_path / "b").mkdir()
    _, scan_nocrs, _ = write_site(tmp_path / "b", scan_crs_in_header=False)
    out = tmp_path / "work"
    common = ["--grid-crs", "EPSG:26917", "--bounds", str(E0), str(N0), str(E0 + 40), str(N0 + 20), "-o", str(out)]
    rc = main(["surface", "--dem", str(dem), "--scan", str(scan_nocrs)] + common)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert err[-1] == ("hydrorisk: error: scan 'scan.laz' has no CRS in its header; pass --scan-crs EPSG:XXXX "
                       "(the CRS its coordinates are in)")
    assert not out.exists() or not any(out.iterdir())
    rc = main(["surface", "--dem", str(dem), "--scan", str(scan_nocrs), "--scan-crs", "EPSG:26917"] + common)
    assert rc == 0
    far = ["--grid-crs", "EPSG:26917", "--bounds", str(E0 + 1e4), str(N0), str(E0 + 1e4 + 10), str(N0 + 10),
           "-o", str(tmp_path / "far")]
    rc = main(["surface", "--dem", str(dem)] + far)
    err = capsys.readouterr().err
    assert rc == 2 and "no DEM overlaps the working grid" in err and "dem.tif' covers" in err
    assert not (tmp_path / "far").exists() or not any((tmp_path / "far").iterdir())
    rc = main(["surface", "--dem", str(tmp_path / "missing.tif")] + common)
    assert rc == 2 and "missing.tif' does not exist" in capsys.readouterr().err
    rc = main(["surface", "--dem", str(dem), "--grid-crs", "EPSG:4326", "--bounds", "0", "0", "1", "1",
               "-o", str(out)])
    assert rc == 2 and "pick" in capsys.readouterr().err


def test_surface_help_documents_every_option(capsys):
    from hydrorisk_gis.commands.surface import command

    rc = main(["surface", "--help"])
    text = capsys.readouterr().out
    assert rc == 0
    for param in command.params:
        for opt in param.opts:
            if opt.startswith("--"):
                assert opt in text, opt
        assert param.help, param.name
    for unit_word in ("m", "mm", "cells"):
        assert unit_word in text


def test_gridded_scan_mpd_raster_and_extent_from(tmp_path, capsys):
    """An LCMS-type GeoTIFF of heights (in WGS 84 / UTM 17N) as the scan, a texture raster with a
    nodata half, and the grid taken from the network's extent."""
    dem, _, net = write_site(tmp_path)
    # gridded scan: 0.1 m heights of the plane - 0.02 m over E0+10..30, N0+7..13
    tr = Affine(0.1, 0.0, E0 + 10, 0.0, -0.1, N0 + 13)
    cols, rows = np.meshgrid(np.arange(200) + 0.5, np.arange(60) + 0.5)
    xs, ys = tr @ (cols, rows)
    with rasterio.open(tmp_path / "lcms.tif", "w", driver="GTiff", width=200, height=60, count=1,
                       dtype="float64", crs="EPSG:32617", transform=tr, nodata=-9999) as dst:
        dst.write(plane_m(xs, ys) - 0.02, 1)
    # texture raster: 1.4 mm on the west half, nodata on the east half (-> default there)
    mpd = np.full((20, 40), 1.4, dtype="float32")
    mpd[:, 20:] = -1
    with rasterio.open(tmp_path / "mpd.tif", "w", driver="GTiff", width=40, height=20, count=1, dtype="float32",
                       crs="EPSG:26917", transform=Affine(1.0, 0.0, E0, 0.0, -1.0, N0 + 20), nodata=-1) as dst:
        dst.write(mpd, 1)
    out = tmp_path / "w2"
    rc = main(["surface", "--dem", str(dem), "--scan", str(tmp_path / "lcms.tif"), "--grid-crs", "EPSG:26917",
               "--resolution-m", "0.5", "--extent-from", str(net), "--buffer-m", "2", "--mpd-raster",
               str(tmp_path / "mpd.tif"), "--default-mpd-mm", "0.7", "--offset-warn-m", "0.04", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 0, err
    info = json.loads((out / "surface.json").read_text())
    # network from E0+2..38 at N0+10, +2 m: grid E0..E0+40, N0+8..N0+12
    assert info["grid"]["bounds"] == [E0, N0 + 8, E0 + 40, N0 + 12]
    assert info["offset_dem_minus_scan"]["median_m"] == pytest.approx(OFFSET_M + 0.02, abs=1e-4)
    assert info["offset_dem_minus_scan"]["exceeds_threshold"] and info["warnings"]
    assert "exceeds 0.04" in info["warnings"][0]
    with rasterio.open(out / "surface.tif") as src:
        z = src.read(1)
        cols, rows = np.meshgrid(np.arange(src.width) + 0.5, np.arange(src.height) + 0.5)
        gx, gy = src.transform @ (cols, rows)
    with rasterio.open(out / "mpd_mm.tif") as src:
        m, source = src.read(1), src.read(2)
    inner = (gx > E0 + 16) & (gx < E0 + 24)
    assert np.allclose(z[inner], plane_m(gx, gy)[inner] - 0.02, atol=1e-6)
    assert np.allclose(m[gx < E0 + 19], 1.4) and (source[gx < E0 + 19] == 2).all()
    assert np.allclose(m[gx > E0 + 21], 0.7) and (source[gx > E0 + 21] == 3).all()


def test_scan_feet_and_empty_selection_through_the_command(tmp_path, capsys):
    dem, scan, _ = write_site(tmp_path)
    common = ["--grid-crs", "EPSG:26917", "--bounds", str(E0), str(N0), str(E0 + 40), str(N0 + 20),
              "-o", str(tmp_path / "o")]
    rc = main(["surface", "--dem", str(dem), "--scan", str(scan), "--scan-classes", "2,9"] + common)
    err = capsys.readouterr().err
    assert rc == 2 and "classification in {2, 9} (classes present: 11)" in err
    # a DEM in Florida East US feet (EPSG:2236) without --vertical-units
    with rasterio.open(dem) as src:
        values = src.read(1)
    tr = pyproj.Transformer.from_crs(26917, 2236, always_xy=True)
    x0, y1 = tr.transform(E0 - 5, N0 + 25)
    with rasterio.open(tmp_path / "ft.tif", "w", driver="GTiff", width=50, height=30, count=1, dtype="float64",
                       crs="EPSG:2236", transform=Affine(3.28, 0.0, x0, 0.0, -3.28, y1)) as dst:
        dst.write(values / 0.3048, 1)
    rc = main(["surface", "--dem", str(tmp_path / "ft.tif")] + common)
    assert rc == 2 and "pass --vertical-units ft" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_real_mobile_mapping_through_the_command(shared_real_data, tmp_path, capsys):
    path = shared_real_data / "mobile_mapping_2292_9700.laz"
    common = ["--scan", str(path), "--grid-crs", "EPSG:28992", "--bounds", "114600", "485000", "114651", "485050",
              "-o", str(tmp_path / "mm")]
    rc = main(["surface"] + common)
    assert rc == 2 and "pass --scan-crs EPSG:XXXX" in capsys.readouterr().err
    rc = main(["surface", "--scan-crs", "EPSG:28992"] + common)
    assert rc == 0
    with rasterio.open(tmp_path / "mm" / "surface.tif") as src:
        z = src.read(1, masked=True).compressed()
    assert z.size > 5000
    assert z.min() >= -1.07 and z.max() <= -0.34  # README: NAP heights about -1.07 m to -0.34 m
