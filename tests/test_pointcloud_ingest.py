"""LAS/LAZ ingest and gridding: CRS from header or given, feet, selections, a noisy
plane gridded back to the plane, and the real tiles in ../shared/data/real."""

from __future__ import annotations

import logging

import laspy
import numpy as np
import pyproj
import pytest

from hydrorisk_gis.errors import CRSError, DataFileError, GridMismatchError, InvalidArgumentError
from hydrorisk_gis.io.pointcloud import read_scan_points
from hydrorisk_gis.io.grid import working_grid
from hydrorisk_gis.ops.surface import fill_small_gaps, grid_points

E0, N0 = 500_000.0, 3_000_000.0


def plane_m(e, n):
    return 5.0 + 0.02 * (np.asarray(e) - E0) + 0.03 * (np.asarray(n) - N0)


def write_laz(path, x, y, z, *, crs=None, classification=None, label=None, scale=0.0005):
    """A LAS 1.4 / point format 6 file written with laspy (header CRS only when *crs* is given)."""
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [scale, scale, scale]
    header.offsets = [float(np.floor(np.min(x))), float(np.floor(np.min(y))), 0.0]
    if crs is not None:
        header.add_crs(pyproj.CRS.from_user_input(crs))
    if label is not None:
        header.add_extra_dim(laspy.ExtraBytesParams(name="label", type=np.uint8))
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.classification = np.full(len(x), 2, np.uint8) if classification is None else classification
    if label is not None:
        las.label = label
    las.write(path)
    return path


def noisy_plane_points(rng, *, n=60_000, width_m=20.0, height_m=10.0, noise_m=0.005, outlier_fraction=0.02):
    e = E0 + rng.uniform(0.01, width_m - 0.01, n)  # off the grid edges even after quantisation
    nn = N0 + rng.uniform(0.01, height_m - 0.01, n)
    z = plane_m(e, nn) + rng.normal(0, noise_m, n)
    outliers = rng.random(n) < outlier_fraction
    z[outliers] += 0.5  # spray / vehicle returns the selection missed
    return e, nn, z


def cell_centres(grid):
    cols, rows = np.meshgrid(np.arange(grid.width) + 0.5, np.arange(grid.height) + 0.5)
    return grid.transform @ (cols, rows)


def test_laz_without_crs_asks_for_it_and_works_when_given(tmp_path):
    rng = np.random.default_rng(1)
    e, n, z = noisy_plane_points(rng, n=5000)
    path = write_laz(tmp_path / "x.laz", e, n, z)
    grid = working_grid((E0, N0, E0 + 20, N0 + 10), crs="EPSG:26917", resolution_m=0.5)
    with pytest.raises(CRSError, match=r"scan 'x.laz' has no CRS in its header; pass --scan-crs EPSG:XXXX"):
        read_scan_points([path], grid)
    pts = read_scan_points([path], grid, crs="EPSG:26917")
    assert pts.points_read == 5000 and pts.points_on_grid == 5000 and pts.crs_source == "given"


def test_noisy_plane_grids_to_the_plane_with_the_median(tmp_path):
    rng = np.random.default_rng(2)
    e, n, z = noisy_plane_points(rng)
    path = write_laz(tmp_path / "plane.laz", e, n, z, crs="EPSG:26917")
    grid = working_grid((E0, N0, E0 + 20, N0 + 10), crs="EPSG:26917", resolution_m=0.25)
    pts = read_scan_points([path], grid, chunk_size=7_000)  # several chunks
    assert pts.points_on_grid == e.size
    zc, count = grid_points(pts.x_m, pts.y_m, pts.z_m, grid)
    xs, ys = cell_centres(grid)
    err = zc - plane_m(xs, ys)
    assert np.isfinite(zc).all() and count.sum() == e.size
    # 37 points per cell on average: the median sits on the plane at the cell centre
    # (uniform points on a plane are symmetric about it) to about 1.25 * 5 mm / sqrt(37)
    assert abs(np.mean(err)) < 0.5e-3
    assert np.percentile(np.abs(err), 95) < 5e-3
    # the mean would be pulled up by the 2 % outliers of +0.5 m: ~10 mm
    sums = np.bincount(((N0 + 10 - n) // 0.25 * grid.width + (e - E0) // 0.25).astype(int), weights=z,
                       minlength=grid.width * grid.height).reshape(grid.shape)
    assert np.mean(sums / count - plane_m(xs, ys)) > 0.007
    # a low percentile sits below the plane by about 1.28 sigma of the noise (plus the in-cell slope spread)
    zp10, _ = grid_points(pts.x_m, pts.y_m, pts.z_m, grid, statistic="p10")
    assert np.mean(zp10 - plane_m(xs, ys)) < -0.005


def test_grid_points_median_and_percentile_match_numpy():
    rng = np.random.default_rng(3)
    grid = working_grid((0, 0, 2, 2), crs="EPSG:26917", resolution_m=1)
    x, y, z = rng.uniform(0, 2, 101), rng.uniform(0, 2, 101), rng.normal(size=101)
    med, count = grid_points(x, y, z, grid)
    p30, _ = grid_points(x, y, z, grid, statistic="p30")
    for r in range(2):
        for c in range(2):
            sel = (np.floor(x) == c) & (np.floor(2 - y) == r)
            assert count[r, c] == sel.sum()
            assert med[r, c] == pytest.approx(np.median(z[sel]))
            assert p30[r, c] == pytest.approx(np.percentile(z[sel], 30))


def test_scan_in_us_feet_needs_the_vertical_unit(tmp_path):
    rng = np.random.default_rng(4)
    e, n, z = noisy_plane_points(rng, n=20_000, noise_m=0.0, outlier_fraction=0.0)
    us_ft = 1200.0 / 3937.0
    fx, fy = pyproj.Transformer.from_crs(26917, 2236, always_xy=True).transform(e, n)
    path = write_laz(tmp_path / "ft.laz", fx, fy, z / us_ft, crs="EPSG:2236", scale=0.001)
    grid = working_grid((E0, N0, E0 + 20, N0 + 10), crs="EPSG:26917", resolution_m=0.5)
    with pytest.raises(CRSError, match="pass --scan-vertical-units ft"):
        read_scan_points([path], grid)
    pts = read_scan_points([path], grid, vertical_units="us-ft")
    # each point back where it was (feet CRS -> UTM metres) and at its height in metres
    from scipy.spatial import cKDTree

    assert pts.points_on_grid == e.size
    dist, idx = cKDTree(np.column_stack([e, n])).query(np.column_stack([pts.x_m, pts.y_m]))
    assert dist.max() < 1e-3  # 0.001 ft quantisation
    assert np.abs(pts.z_m - z[idx]).max() < 1e-3


def test_selection_by_class_and_by_dimension(tmp_path):
    rng = np.random.default_rng(5)
    e, n, z = noisy_plane_points(rng, n=10_000, noise_m=0.0, outlier_fraction=0.0)
    road = rng.random(e.size) < 0.6
    z = np.where(road, z, z + 2.0)  # non-road points (cars, vegetation) 2 m up
    cls = np.where(road, 11, 5).astype(np.uint8)
    label = road.astype(np.uint8)
    path = write_laz(tmp_path / "sel.laz", e, n, z, crs="EPSG:26917", classification=cls, label=label)
    grid = working_grid((E0, N0, E0 + 20, N0 + 10), crs="EPSG:26917", resolution_m=1)
    by_class = read_scan_points([path], grid, classes="11,2")
    by_label = read_scan_points([path], grid, dimension="label=1")
    for pts in (by_class, by_label):
        assert pts.points_selected == road.sum()
        assert np.allclose(pts.z_m, plane_m(pts.x_m, pts.y_m), atol=1e-3)
    with pytest.raises(InvalidArgumentError, match=r"classification in \{9\} \(classes present: 5, 11\)"):
        read_scan_points([path], grid, classes="9")
    with pytest.raises(InvalidArgumentError, match=r"label in \{7\} \(values of label present: 0, 1\)"):
        read_scan_points([path], grid, dimension="label=7")
    with pytest.raises(InvalidArgumentError, match="has no dimension 'lane'; it has X, Y, Z"):
        read_scan_points([path], grid, dimension="lane=1")
    with pytest.raises(InvalidArgumentError, match="NAME=VALUE"):
        read_scan_points([path], grid, dimension="label")


def test_header_crs_wins_over_a_different_given_crs(tmp_path, caplog):
    rng = np.random.default_rng(6)
    e, n, z = noisy_plane_points(rng, n=1000)
    path = write_laz(tmp_path / "h.laz", e, n, z, crs="EPSG:26917")
    grid = working_grid((E0, N0, E0 + 20, N0 + 10), crs="EPSG:26917", resolution_m=1)
    with caplog.at_level(logging.WARNING):
        pts = read_scan_points([path], grid, crs="EPSG:32618")
    assert pts.crs_source == "header" and pts.points_on_grid == 1000
    assert "is ignored" in caplog.text


def test_scan_bad_input(tmp_path):
    grid = working_grid((E0, N0, E0 + 20, N0 + 10), crs="EPSG:26917", resolution_m=1)
    with pytest.raises(DataFileError, match="does not exist"):
        read_scan_points([tmp_path / "none.laz"], grid, crs="EPSG:26917")
    (tmp_path / "junk.laz").write_bytes(b"not a point cloud at all")
    with pytest.raises(DataFileError, match="junk.laz' is not a LAS/LAZ file"):
        read_scan_points([tmp_path / "junk.laz"], grid, crs="EPSG:26917")
    far = write_laz(tmp_path / "far.laz", np.array([E0 + 9000.0, E0 + 9001.0]), np.array([N0, N0 + 1.0]),
                    np.zeros(2), crs="EPSG:26917")
    with pytest.raises(GridMismatchError, match=r"'far.laz' covers \(509000.0"):
        read_scan_points([far], grid)


def test_fill_small_gaps_fills_holes_but_not_beyond_the_edge():
    grid = working_grid((0, 0, 10, 10), crs="EPSG:26917", resolution_m=0.25)
    xs, ys = cell_centres(grid)
    z = np.where((xs > 2) & (xs < 8), 1.0 + 0.01 * xs, np.nan)  # a strip 6 m wide
    hole = (xs > 4) & (xs < 4.5) & (ys > 5) & (ys < 5.5)  # 2 x 2 cells
    z[hole] = np.nan
    filled, gaps = fill_small_gaps(z, max_cells=3)
    assert (gaps == hole).all()
    assert np.allclose(filled[hole], 1.0 + 0.01 * xs[hole], atol=0.01 * 0.5)
    assert np.isnan(filled[xs < 2]).all() and np.isnan(filled[xs > 8]).all()


# --- the real tiles -----------------------------------------------------------------------

def test_real_mobile_mapping_tile(shared_real_data):
    path = shared_real_data / "mobile_mapping_2292_9700.laz"
    grid = working_grid((114_600, 485_000, 114_651, 485_050), crs="EPSG:28992", resolution_m=0.25)
    with pytest.raises(CRSError, match="has no CRS in its header; pass --scan-crs"):
        read_scan_points([path], grid)
    pts = read_scan_points([path], grid, crs="EPSG:28992")
    assert pts.points_read == 33_984 and pts.points_on_grid == 33_984
    zc, _ = grid_points(pts.x_m, pts.y_m, pts.z_m, grid)
    filled, _ = fill_small_gaps(zc, max_cells=4)
    ok = np.isfinite(filled)
    assert ok.sum() > 5000
    # README: NAP heights about -1.07 m to -0.34 m
    assert filled[ok].min() >= -1.07 and filled[ok].max() <= -0.34


def test_real_autzen_in_feet(shared_real_data):
    path = shared_real_data / "autzen_trim.laz"
    with laspy.open(path) as reader:
        las = reader.read()
    ground = np.asarray(las.classification) == 2
    raw_x, raw_y, raw_z = np.asarray(las.x)[ground], np.asarray(las.y)[ground], np.asarray(las.z)[ground]
    grid = working_grid((494_000, 4_877_300, 494_600, 4_877_700), crs="EPSG:26910", resolution_m=1.0)
    with pytest.raises(CRSError, match="--scan-vertical-units ft"):
        read_scan_points([path], grid, classes="2")
    pts = read_scan_points([path], grid, classes="2", vertical_units="ft")
    assert pts.points_selected == 26_107 == ground.sum() and pts.points_on_grid == 26_107
    assert np.allclose(np.sort(pts.z_m), np.sort(raw_z) * 0.3048)
    # horizontal: the distance between the two most distant ground points, in feet x 0.3048,
    # equals the metric distance after reprojection (both projections' scale error < 1e-3 here)
    i, j = np.argmin(raw_x + raw_y), np.argmax(raw_x + raw_y)
    feet = np.hypot(raw_x[j] - raw_x[i], raw_y[j] - raw_y[i])
    tr = pyproj.Transformer.from_crs(reader.header.parse_crs(), "EPSG:26910", always_xy=True)
    (xi, xj), (yi, yj) = tr.transform([raw_x[i], raw_x[j]], [raw_y[i], raw_y[j]])
    assert np.hypot(xj - xi, yj - yi) == pytest.approx(feet * 0.3048, rel=1e-3)
    zc, _ = grid_points(pts.x_m, pts.y_m, pts.z_m, grid)
    ok = np.isfinite(zc)
    assert zc[ok].min() >= raw_z.min() * 0.3048 - 1e-9 and zc[ok].max() <= raw_z.max() * 0.3048 + 1e-9


def test_real_ign_ground_selection(shared_real_data):
    path = shared_real_data / "ign_lidarhd_77055_627755.laz"
    grid = working_grid((770_550, 6_277_500, 770_600, 6_277_550), crs="EPSG:2154", resolution_m=0.5)
    pts = read_scan_points([path], grid, classes="2")
    assert pts.points_read == 72_770
    assert pts.points_selected == 39_468  # README: ground, 39,468
    assert pts.crs_source == "header"
