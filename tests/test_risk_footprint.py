"""Grade and cross-slope from the least-squares plane over a vehicle footprint (DESIGN §5).

Reference answers come from outside the kernel:

- a plane at any orientation to the grid: bilinear interpolation reproduces a plane
  exactly, so the fit must return the analytic grade ∇z·t̂ and cross-slope (DESIGN §3);
- a plane with two wheel-path ruts (V grooves 0.6 m wide, narrower than the 1.6 m
  track) parallel to the heading: the grooves are constant along t̂ and symmetric about
  the lane centre, so the plane over a footprint centred in the lane has exactly the
  plane's slopes, while the gradient of one 0.25 m cell on a rut wall is the rut wall;
- random rough surfaces with holes: the kernel against ``numpy.linalg.lstsq`` on the
  same sample points, interpolated here with ``scipy.interpolate.RegularGridInterpolator``;
- through ``hydrorisk potential``: the grade and cross_slope bands on a rutted plane.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine
from scipy.interpolate import RegularGridInterpolator

from hydrorisk_gis import grade_and_cross_slope
from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.io.rasters import GridSpec, write_raster
from hydrorisk_gis.kernels.operating import footprint_offsets_m, footprint_slopes

RES = 0.25
LENGTH_M, WIDTH_M = 2.7, 1.6


def _grid_xy(n_rows, n_cols, *, res=RES, north_up=True):
    """Cell-centre eastings/northings (m, local origin) of an axis-aligned grid."""
    rows, cols = np.indices((n_rows, n_cols))
    east = (cols + 0.5) * res
    north = -(rows + 0.5) * res if north_up else (rows + 0.5) * res
    return east, north, (res, -res if north_up else res)


def test_offsets_are_a_symmetric_lattice_about_one_cell_apart():
    s, u = footprint_offsets_m(LENGTH_M, WIDTH_M, spacing_m=RES)
    assert s[0] == -LENGTH_M / 2 and s[-1] == LENGTH_M / 2 and u[0] == -WIDTH_M / 2 and u[-1] == WIDTH_M / 2
    np.testing.assert_array_equal(s, -s[::-1])
    np.testing.assert_array_equal(u, -u[::-1])
    assert np.all(np.diff(s) <= RES + 1e-12) and np.all(np.diff(u) <= RES + 1e-12)
    assert np.diff(s)[0] > 0.8 * RES and np.diff(u)[0] > 0.8 * RES
    s0, u0 = footprint_offsets_m(0.0, WIDTH_M, spacing_m=RES)
    np.testing.assert_array_equal(s0, [0.0])


@pytest.mark.parametrize("heading_deg", [0.0, 17.0, 45.0, 90.0, 133.0, 200.0, 301.0])
@pytest.mark.parametrize("north_up", [True, False])
def test_plane_at_any_orientation_gives_the_analytic_grade_and_cross_slope(heading_deg, north_up):
    gx, gy = 0.031, -0.047  # dz/d(east), dz/d(north)
    east, north, (dx, dy) = _grid_xy(40, 44, north_up=north_up)
    z = 12.0 + gx * east + gy * north
    h = math.radians(heading_deg)
    tx, ty = math.cos(h), math.sin(h)
    rows = np.array([19.0, 20.0, 21.3])
    cols = np.array([21.0, 22.0, 20.6])
    along, left, frac = footprint_slopes(z, rows, cols, np.full(3, tx), np.full(3, ty), length_m=LENGTH_M,
                                         width_m=WIDTH_M, dx_m=dx, dy_m=dy)
    np.testing.assert_allclose(along, gx * tx + gy * ty, atol=1e-12)     # ∇z · t̂
    np.testing.assert_allclose(left, -gx * ty + gy * tx, atol=1e-12)     # ∇z · n̂_left
    np.testing.assert_array_equal(frac, 1.0)
    # and through the DESIGN §3 sign rule: a left curve (kappa > 0) -> tan θb = −∇z·n̂_left
    grade, cross = grade_and_cross_slope(along * tx - left * ty, along * ty + left * tx, tx, ty, 1 / 300)
    np.testing.assert_allclose(grade, gx * tx + gy * ty, atol=1e-12)
    np.testing.assert_allclose(cross, -(-gx * ty + gy * tx), atol=1e-12)


def _rutted_plane(n_rows=40, n_cols=60, *, crossfall=0.02, grade=0.01, depth_m=0.015, rut_half_width_m=0.3):
    """Plane falling to the south (cross-slope for eastbound travel) with two V ruts along x.

    The lane centre is the centre line of row 20 (north −5.125 m); the ruts are centred
    0.8 m either side of it (the wheel paths of a 1.6 m track).
    """
    east, north, (dx, dy) = _grid_xy(n_rows, n_cols)
    lane_centre = -(20 + 0.5) * RES
    offset = north - lane_centre
    rut = np.zeros_like(north)
    for centre in (-0.8, 0.8):
        rut -= depth_m * np.clip(1.0 - np.abs(offset - centre) / rut_half_width_m, 0.0, None)
    z = 10.0 + grade * east + crossfall * north + rut
    return z, offset, (dx, dy), (grade, crossfall)


def test_ruts_narrower_than_the_track_do_not_tilt_the_footprint_plane():
    z, offset, (dx, dy), (grade, crossfall) = _rutted_plane()
    cols = np.arange(15.0, 45.0)
    rows = np.full(cols.shape, 20.0)  # footprints centred in the lane, between the wheel paths
    along, left, frac = footprint_slopes(z, rows, cols, np.ones(cols.size), np.zeros(cols.size),
                                         length_m=LENGTH_M, width_m=WIDTH_M, dx_m=dx, dy_m=dy)
    np.testing.assert_array_equal(frac, 1.0)
    np.testing.assert_allclose(along, grade, atol=1e-12)
    np.testing.assert_allclose(left, crossfall, atol=1e-12)  # n̂_left of eastbound travel is north
    # elsewhere the grooves are still constant along t̂: the grade is exact for every footprint
    rows_any = np.full(cols.size, 17.0)
    along_any, left_any, _ = footprint_slopes(z, rows_any, cols, np.ones(cols.size), np.zeros(cols.size),
                                              length_m=LENGTH_M, width_m=WIDTH_M, dx_m=dx, dy_m=dy)
    np.testing.assert_allclose(along_any, grade, atol=1e-12)
    assert np.all(np.abs(left_any - crossfall) < 0.01)  # off-centre, the ruts tilt it a little, not like a wall
    # the 0.25 m cell gradient on the rut wall is the wall's slope, not the road's
    wall_row = 20 - int(round(0.8 / RES)) + 1  # a row on the inner wall of the north rut
    dz_dnorth = (z[wall_row - 1, 30] - z[wall_row + 1, 30]) / (2 * RES)
    assert abs(dz_dnorth - crossfall) > 0.02  # wall slope 0.05 (15 mm over 0.3 m)


def test_least_squares_against_numpy_lstsq_on_a_rough_surface_with_holes():
    rng = np.random.default_rng(7)
    n_rows, n_cols = 36, 41
    east, north, (dx, dy) = _grid_xy(n_rows, n_cols)
    z = 5.0 + 0.03 * east - 0.02 * north + 0.01 * rng.standard_normal((n_rows, n_cols))
    z[10:13, 14:19] = np.nan  # a hole in the surface
    rows = rng.uniform(6, n_rows - 7, 25)
    cols = rng.uniform(6, n_cols - 7, 25)
    heading = rng.uniform(0, 2 * np.pi, 25)
    hx, hy = 2.0 * np.cos(heading), 2.0 * np.sin(heading)  # not unit length: normalised by the kernel
    along, left, frac = footprint_slopes(z, rows, cols, hx, hy, length_m=LENGTH_M, width_m=WIDTH_M, dx_m=dx, dy_m=dy)
    # reference: the same lattice (kernel-independent construction), sampled by scipy's bilinear interpolator
    n_s = math.ceil(LENGTH_M / RES) + 1
    n_u = math.ceil(WIDTH_M / RES) + 1
    s_ref = np.linspace(-LENGTH_M / 2, LENGTH_M / 2, n_s)
    u_ref = np.linspace(-WIDTH_M / 2, WIDTH_M / 2, n_u)
    interp = RegularGridInterpolator((np.arange(n_rows), np.arange(n_cols)), z, method="linear", bounds_error=False,
                                     fill_value=np.nan)
    checked_holes = 0
    for i in range(rows.size):
        tx, ty = np.cos(heading[i]), np.sin(heading[i])
        ss, uu = (a.ravel() for a in np.meshgrid(s_ref, u_ref, indexing="ij"))
        e = ss * tx - uu * ty
        nn = ss * ty + uu * tx
        zz = interp(np.column_stack([rows[i] + nn / dy, cols[i] + e / dx]))
        ok = np.isfinite(zz)
        assert frac[i] == pytest.approx(ok.mean(), abs=1e-12)
        checked_holes += int(not ok.all())
        coef, *_ = np.linalg.lstsq(np.column_stack([np.ones(ok.sum()), ss[ok], uu[ok]]), zz[ok], rcond=None)
        assert along[i] == pytest.approx(coef[1], abs=1e-10)
        assert left[i] == pytest.approx(coef[2], abs=1e-10)
    assert checked_holes >= 1  # the hole case was exercised


def test_footprint_off_the_surface_gives_nan():
    east, north, (dx, dy) = _grid_xy(20, 20)
    z = 1.0 + 0.0 * east
    along, left, frac = footprint_slopes(z, np.array([0.0, 10.0]), np.array([0.0, 10.0]), np.ones(2), np.zeros(2),
                                         length_m=LENGTH_M, width_m=WIDTH_M, dx_m=dx, dy_m=dy)
    assert np.isnan(along[0]) and np.isnan(left[0]) and frac[0] < 0.5
    assert along[1] == pytest.approx(0.0, abs=1e-12) and frac[1] == 1.0
    with pytest.raises(InvalidArgumentError, match="2-D"):
        footprint_slopes(np.zeros(5), [0.0], [0.0], [1.0], [0.0], length_m=1, width_m=1, dx_m=dx, dy_m=dy)


# --- through `hydrorisk potential` -----------------------------------------------------

X0, Y0 = 500000.0, 3000000.0


def _potential(tmp_path, z, grid, *, extra=()):
    full = lambda v: np.full(grid.shape, float(v))  # noqa: E731
    bands = {"heading_x": full(1), "heading_y": full(0), "curvature_1_m": full(0), "speed_kmh": full(80),
             "surface_code": full(1)}
    write_raster(tmp_path / "operating.tif", bands, grid, nodata=np.nan)
    write_raster(tmp_path / "surface.tif", {"z_m": z}, grid, dtype="float64", nodata=np.nan)
    write_raster(tmp_path / "mpd.tif", {"mpd_mm": full(0.8)}, grid, nodata=np.nan)
    write_raster(tmp_path / "wft_a.tif", {"wft_mm": full(0.2)}, grid, nodata=np.nan)
    (tmp_path / "fleet.csv").write_text("class,share,tire_pressure_kpa,tread_depth_mm\ncar,1,207,7\n")
    assert main(["fleet", str(tmp_path / "fleet.csv"), "-o", str(tmp_path / "fleet.json")]) == 0
    assert main(["potential", "--operating", str(tmp_path / "operating.tif"),
                 "--surface", str(tmp_path / "surface.tif"),
                 "--mpd", str(tmp_path / "mpd.tif"), "--fleet", str(tmp_path / "fleet.json"),
                 "--surface-type", "1:0.35:0.85", "--wft", "a", str(tmp_path / "wft_a.tif"), "1",
                 "--speed-sd-kmh", "0", "--block-rows", "16", "-o", str(tmp_path / "p.tif"), *extra]) == 0
    with rasterio.open(tmp_path / "p.tif") as src:
        names = list(src.descriptions)
        return src.read(names.index("grade") + 1).astype(float), src.read(names.index("cross_slope") + 1).astype(float)


def test_potential_stage_fits_the_footprint_not_the_rut_wall(tmp_path):
    z, offset, _, (grade, crossfall) = _rutted_plane(n_rows=48, n_cols=60)
    grid = GridSpec(Affine(RES, 0.0, X0, 0.0, -RES, Y0), CRS.from_epsg(26917), z.shape[1], z.shape[0])
    tan_grade, tan_cross = _potential(tmp_path, z, grid)
    inner = (slice(10, 38), slice(8, 52))  # footprints wholly on the raster, across block boundaries (16 rows)
    np.testing.assert_allclose(tan_grade[inner], grade, atol=1e-6)  # float32 band
    np.testing.assert_allclose(tan_cross[20, 8:52], -crossfall, atol=1e-6)  # tangent: adverse, −|crossfall|
    assert np.all(np.abs(tan_cross[inner] + crossfall) < 0.01)
    # the old cell gradient (footprint 0 x 0) sees the rut walls
    cell_grade, cell_cross = _potential(tmp_path, z, grid, extra=("--footprint-length-m", "0",
                                                                   "--footprint-width-m", "0"))
    assert np.max(np.abs(cell_cross[inner] + crossfall)) > 0.02
    np.testing.assert_allclose(cell_grade[inner], grade, atol=1e-6)


def test_bad_footprint_is_refused(tmp_path, capsys):
    z, *_ = _rutted_plane(n_rows=16, n_cols=16)
    grid = GridSpec(Affine(RES, 0.0, X0, 0.0, -RES, Y0), CRS.from_epsg(26917), 16, 16)
    with pytest.raises(AssertionError):
        _potential(tmp_path, z, grid, extra=("--footprint-length-m", "2.7", "--footprint-width-m", "0"))
    assert "vehicle footprint" in capsys.readouterr().err


def test_slopes_do_not_depend_on_where_the_window_starts():
    """The same cells read in windows that start at different rows and columns (a tile's halo read,
    as the potential stage does) give the same slopes to the bit: the bilinear weights of every
    sample come from its offset alone, not from the cell's index in the window."""
    rng = np.random.default_rng(8)
    z = 10.0 + 0.02 * np.arange(700)[None, :] * 0.25 + rng.normal(0, 0.002, (300, 700))
    rows = rng.integers(40, 260, 400)
    cols = rng.integers(40, 660, 400)
    ang = rng.uniform(0, 2 * np.pi, 400)
    hx, hy = np.cos(ang), np.sin(ang)
    kw = dict(length_m=LENGTH_M, width_m=WIDTH_M, dx_m=0.25, dy_m=-0.25)
    whole = footprint_slopes(z, rows, cols, hx, hy, **kw)
    for r0, c0 in ((17, 3), (23, 29), (1, 25)):  # every footprint (half-diagonal < 8 cells) inside the window
        part = footprint_slopes(z[r0:, c0:], rows - r0, cols - c0, hx, hy, **kw)
        for a, b in zip(whole, part):
            assert a.tobytes() == b.tobytes()
    assert np.isfinite(whole[0]).all()
