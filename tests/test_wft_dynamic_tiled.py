"""Tiled local-inertial solver (hydrorisk_gis.ops.wft.dynamic_tiled) against answers that do
not come from the tiling: the untiled solver on the whole grid (brute force, bit for
bit), the domain of dependence of one step checked by stepping windows of random
states, conservation of mass, and the analytic kinematic film at steady state,
h = (n·i·x/√S)^(3/5) (Manning; DESIGN §4.1)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.kernels import shallow_water as sw
from hydrorisk_gis.kernels.shallow_water import run_local_inertial
from hydrorisk_gis.ops.wft import dynamic_tiled
from hydrorisk_gis.ops.wft.dynamic_tiled import min_halo, run_local_inertial_tiled

DX = 0.25
N_ASPHALT = 0.015
I_100 = 100.0 / 3.6e6  # 100 mm/h in m/s


def crowned_road(nrows=70, ncols=96):
    """A tilted crowned plane: 2 % grade to the east, 2.5 % crown falling to both long
    edges, four 4 mm wheel-path ruts, a masked-out patch, a masked notch at the north
    edge and a NaN corner. Flow runs across ~96 columns and ~35 rows of tiles."""
    rows, cols = np.indices((nrows, ncols), dtype=np.float64)
    x = (cols + 0.5) * DX
    offset = (rows + 0.5) * DX - nrows * DX / 2
    z = 10.0 - 0.02 * x - 0.025 * np.abs(offset)
    for wheel in (-3.0, -1.0, 1.0, 3.0):
        z -= 0.004 * np.exp(-(((offset - wheel) / 0.3) ** 2))
    mask = np.ones(z.shape, bool)
    mask[30:36, 40:47] = False
    mask[:4, 80:] = False
    z[60:, :5] = np.nan
    return z, mask & np.isfinite(z)


def _fields(res):
    return (res.depth_m, res.velocity_x_m_s, res.velocity_y_m_s, res.max_depth_m)


def assert_bitwise(a, b):
    for x, y in zip(_fields(a), _fields(b)):
        assert np.array_equal(x, y, equal_nan=True), np.nanmax(np.abs(x - y))


def assert_scalars_close(a, b):
    assert a.steps == b.steps and a.simulated_s == b.simulated_s and a.steady_state == b.steady_state
    for name in ("rain_volume_m3", "outflow_volume_m3", "storage_m3", "rain_rate_m3_s", "outflow_rate_m3_s"):
        va, vb = getattr(a, name), getattr(b, name)
        assert abs(va - vb) <= 1e-12 * max(abs(vb), 1e-30), name


# --------------------------------------------------------------------------- domain of dependence
def _random_state(rng, shape, *, bumpy):
    nr, nc = shape
    active = rng.random(shape) > 0.05
    bed = rng.random(shape) * 3e-5 if bumpy else rng.random(shape) * 0.01 + 0.005 * np.arange(nc)[None, :]
    z = np.where(active, bed, 0.0)
    # thin films with large discharges of both signs: the limiter is active on most cells
    h = np.where(active & (rng.random(shape) > 0.2), rng.random(shape) * 2e-4, 0.0)
    qx = rng.normal(size=(nr, nc + 1)) * 3e-4
    qy = rng.normal(size=(nr + 1, nc)) * 3e-4
    return z, h, active, qx, qy


def _steps(kernel, z, h, active, qx, qy, k, dt=0.05):
    h, qx, qy = h.copy(), qx.copy(), qy.copy()
    h_max = h.copy()
    h_new, qx_new, qy_new = np.empty_like(h), np.empty_like(qx), np.empty_like(qy)
    n2, rain = np.full((1, 1), N_ASPHALT ** 2), np.full((1, 1), 3e-5)
    for _ in range(k):
        kernel(z, h, h_new, h_max, active, n2, 0, rain, 0, qx, qy, qx_new, qy_new, dt, DX, 0.8, sw.H_DRY_M,
               np.zeros((2, 2)), np.zeros(h.shape[0]))
        h, h_new = h_new, h
        qx, qx_new = qx_new, qx
        qy, qy_new = qy_new, qy
    return h, qx, qy


@pytest.mark.parametrize("bumpy", [False, True])
@pytest.mark.parametrize("k", [1, 2, 4])
def test_window_with_halo_2k_plus_1_steps_exactly(k, bumpy):
    """K steps of a window padded by 2K + 1 cells reproduce the whole-grid steps bit for
    bit in the window and the ring around it; without a halo they do not (so the
    comparison can fail)."""
    rng = np.random.default_rng(100 * k + bumpy)
    z, h, active, qx, qy = _random_state(rng, (60, 64), bumpy=bumpy)
    full = _steps(sw._step, z, h, active, qx, qy, k)
    r0, r1, c0, c1 = 22, 38, 24, 40

    def window(halo):
        R0, R1, C0, C1 = r0 - halo, r1 + halo, c0 - halo, c1 + halo
        loc = _steps(sw.step_serial, z[R0:R1, C0:C1], h[R0:R1, C0:C1], active[R0:R1, C0:C1],
                     qx[R0:R1, C0:C1 + 1], qy[R0:R1 + 1, C0:C1], k)
        a = halo - 1  # the ring of one cell around the window, needed for the wave speed
        return (np.array_equal(loc[0][a:a + r1 - r0 + 2, a:a + c1 - c0 + 2], full[0][r0 - 1:r1 + 1, c0 - 1:c1 + 1])
                and np.array_equal(loc[1][halo:halo + r1 - r0, halo:halo + c1 - c0 + 1], full[1][r0:r1, c0:c1 + 1])
                and np.array_equal(loc[2][halo:halo + r1 - r0 + 1, halo:halo + c1 - c0], full[2][r0:r1 + 1, c0:c1]))

    assert window(min_halo(k))
    assert not window(1)


def test_serial_kernel_is_the_parallel_kernel_bit_for_bit():
    rng = np.random.default_rng(7)
    z, h, active, qx, qy = _random_state(rng, (67, 53), bumpy=False)
    a = _steps(sw._step, z, h, active, qx, qy, 5)
    b = _steps(sw.step_serial, z, h, active, qx, qy, 5)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


# --------------------------------------------------------------------------- tiled == untiled
@pytest.mark.parametrize("tile_size, workers, k", [(16, 1, 3), (23, 2, 3), (40, 2, 3), (16, 2, 1), (32, 2, 5)])
def test_tiled_equals_untiled_bit_for_bit(tile_size, workers, k):
    z, mask = crowned_road()
    kw = dict(dx_m=DX, rain_m_s=I_100, mannings_n=N_ASPHALT, mask=mask, duration_s=20.0)
    ref = run_local_inertial(z, dt_update_steps=k, threads=1, **kw)
    res = run_local_inertial_tiled(z, tile_size=tile_size, workers=workers, steps_per_exchange=k, **kw)
    assert res.tiles == math.ceil(70 / tile_size) * math.ceil(96 / tile_size) > 1
    assert res.exchanges == math.ceil(ref.steps / k)
    # flow crosses the tiles: east down the grade and away from the crown (north of it
    # toward -row, i.e. +north velocity), the film 2.5x thicker at the edges than at the
    # crown 8 m away, water leaving over the edges
    assert np.nanmin(ref.velocity_x_m_s[5:25, 10:80]) > 0.02
    assert np.nanmedian(ref.velocity_y_m_s[5:30, 10:80]) > 0.01
    assert np.nanmedian(ref.velocity_y_m_s[40:65, 10:80]) < -0.01
    assert np.nanmean(ref.depth_m[5:7, 20:60]) > 2 * np.nanmean(ref.depth_m[34:36, 20:60])
    assert ref.outflow_volume_m3 > 0.05 * ref.rain_volume_m3
    assert_bitwise(res, ref)
    assert_scalars_close(res, ref)
    assert abs(res.mass_balance_error) < 1e-12


@pytest.mark.parametrize("tile_size, workers", [(8, 1), (12, 2), (16, 2)])
def test_tiles_off_a_diagonal_road_are_not_stepped_and_change_nothing(tile_size, workers):
    # a 45-degree road 3 m wide across an 80 x 80 grid, nothing else in the domain: most tiles hold no
    # domain cell, several hold none but touch the road's ring (their edge faces are outfalls)
    n = 80
    rows, cols = np.indices((n, n), dtype=np.float64)
    along = (rows + cols) * DX / math.sqrt(2.0)
    across = (cols - rows) * DX / math.sqrt(2.0)
    z = 10.0 - 0.02 * along - 0.02 * np.abs(across)
    mask = np.abs(across) <= 1.5
    kw = dict(dx_m=DX, rain_m_s=I_100, mannings_n=N_ASPHALT, mask=mask, duration_s=12.0)
    ref = run_local_inertial(z, dt_update_steps=3, threads=1, **kw)
    res = run_local_inertial_tiled(z, tile_size=tile_size, workers=workers, steps_per_exchange=3, **kw)
    # brute force: the tiles whose window grown by one cell holds a domain cell
    want = 0
    for r0 in range(0, n, tile_size):
        for c0 in range(0, n, tile_size):
            want += bool(mask[max(0, r0 - 1):r0 + tile_size + 1, max(0, c0 - 1):c0 + tile_size + 1].any())
    assert res.tiles_stepped == want < res.tiles
    assert ref.outflow_volume_m3 > 0.1 * ref.rain_volume_m3  # water already leaves over the road's edges (12 s)
    assert_bitwise(res, ref)
    assert_scalars_close(res, ref)
    assert abs(res.mass_balance_error) < 1e-12


def test_tiled_equals_untiled_with_raster_n_rain_and_initial_water():
    z, mask = crowned_road(48, 72)
    rng = np.random.default_rng(3)
    n = N_ASPHALT * (1 + 0.3 * rng.random(z.shape))
    rain = I_100 * (0.5 + rng.random(z.shape))
    h0 = np.where(rng.random(z.shape) > 0.5, 0.002, 0.0)
    kw = dict(dx_m=DX, rain_m_s=rain, mannings_n=n, mask=mask, duration_s=15.0, initial_depth_m=h0)
    ref = run_local_inertial(z, dt_update_steps=4, **kw)
    res = run_local_inertial_tiled(z, tile_size=20, workers=2, steps_per_exchange=4, **kw)
    assert_bitwise(res, ref)
    assert_scalars_close(res, ref)
    assert res.initial_storage_m3 == pytest.approx(np.sum(np.where(mask & np.isfinite(z), h0, 0)) * DX * DX,
                                                   rel=1e-12)


def test_worker_count_does_not_change_the_answer():
    z, mask = crowned_road(40, 64)
    kw = dict(dx_m=DX, rain_m_s=I_100, mannings_n=N_ASPHALT, mask=mask, duration_s=10.0, tile_size=16,
              steps_per_exchange=2)
    a = run_local_inertial_tiled(z, workers=1, **kw)
    b = run_local_inertial_tiled(z, workers=2, **kw)
    c = run_local_inertial_tiled(z, workers=2, halo=9, **kw)  # a wider halo than needed
    assert_bitwise(a, b)
    assert_bitwise(a, c)
    assert a.rain_volume_m3 == b.rain_volume_m3 and a.outflow_volume_m3 == b.outflow_volume_m3


# --------------------------------------------------------------------------- physics
def test_tiled_mass_balance_closed_basin_with_outlet():
    """Walls on all sides but a 3-cell outlet: rain in = outflow + storage to round-off,
    with storage recomputed from the depth field and rain from i·A·t."""
    nr, nc = 40, 56
    rows, cols = np.indices((nr, nc), dtype=np.float64)
    z = 1.0 + 0.01 * DX * (cols + rows) + 0.002 * np.sin(cols) * np.cos(rows)
    z[0, :] = z[-1, :] = z[:, 0] = z[:, -1] = 5.0  # walls (rain on them runs inward)
    z[-1, 1:4] = 0.5  # outlet cells, lower than the basin
    res = run_local_inertial_tiled(z, dx_m=DX, rain_m_s=I_100, mannings_n=N_ASPHALT, duration_s=40.0,
                                   tile_size=16, workers=2, steps_per_exchange=3)
    storage = math.fsum(np.nan_to_num(res.depth_m).ravel()) * DX * DX
    assert res.storage_m3 == pytest.approx(storage, rel=1e-12)
    assert res.rain_volume_m3 == pytest.approx(I_100 * nr * nc * DX * DX * 40.0, rel=1e-12)
    assert 0 < res.outflow_volume_m3 < res.rain_volume_m3
    balance = res.rain_volume_m3 - res.outflow_volume_m3 - storage
    assert abs(balance) < 1e-12 * res.rain_volume_m3
    assert np.nanmin(res.depth_m) >= 0


def test_tiled_steady_state_equals_untiled_and_the_kinematic_film():
    """Plane falling east, walls north, south and west: the tiled run stops at the
    same step as the untiled one with the same film, which is Manning's
    h = (n·i·x/√S)^(3/5) away from the divide (DESIGN §4.1)."""
    slope, length, width = 0.04, 60, 6
    x = (np.arange(length) + 0.5) * DX
    z = np.tile(slope * (length * DX - x), (width, 1))
    z = np.pad(z, ((1, 1), (1, 0)), constant_values=10.0)
    wall = np.zeros(z.shape, bool)
    wall[0, :] = wall[-1, :] = wall[:, 0] = True
    rain = np.where(wall, 0.0, I_100)
    kw = dict(dx_m=DX, rain_m_s=rain, mannings_n=N_ASPHALT, max_simulated_s=1200.0)
    ref = run_local_inertial(z, dt_update_steps=4, **kw)
    res = run_local_inertial_tiled(z, tile_size=16, workers=2, steps_per_exchange=4, **kw)
    assert ref.steady_state and res.steady_state
    assert ref.steps % 4 == 0  # a steady state inside a block ends the run at its end
    assert_bitwise(res, ref)
    assert_scalars_close(res, ref)
    centre = res.depth_m[4, 1:]
    away = x >= 3.0
    away[-1] = False
    expected = (N_ASPHALT * I_100 * x / math.sqrt(slope)) ** 0.6
    assert np.max(np.abs(centre[away] / expected[away] - 1)) < 0.03
    # fixing dt over blocks of K steps does not change the steady film of the default
    # (every-step dt) solver beyond the steady tolerance
    default = run_local_inertial(z, **kw)
    assert np.nanmax(np.abs(res.depth_m - default.depth_m) / np.nanmax(default.depth_m)) < 2e-3


# --------------------------------------------------------------------------- arguments
def test_bad_arguments():
    z, mask = crowned_road(20, 20)
    kw = dict(dx_m=DX, rain_m_s=I_100, mannings_n=N_ASPHALT, duration_s=1.0, tile_size=16)
    with pytest.raises(InvalidArgumentError, match="halo must be >= 2"):
        run_local_inertial_tiled(z, steps_per_exchange=4, halo=8, **kw)
    with pytest.raises(InvalidArgumentError, match="steps_per_exchange"):
        run_local_inertial_tiled(z, steps_per_exchange=0, **kw)
    with pytest.raises(InvalidArgumentError, match="workers"):
        run_local_inertial_tiled(z, workers=0, **kw)
    with pytest.raises(InvalidArgumentError, match="mannings_n must be > 0"):
        run_local_inertial_tiled(z, **dict(kw, mannings_n=np.where(np.arange(20) == 7, -1.0, 0.015)[None, :]
                                           * np.ones((20, 1))))
    with pytest.raises(InvalidArgumentError, match="no steady state"):
        run_local_inertial_tiled(z, **dict(kw, rain_m_s=0.0, duration_s=None))
    with pytest.raises(InvalidArgumentError, match="dt_update_steps"):
        run_local_inertial(z, dx_m=DX, rain_m_s=I_100, mannings_n=N_ASPHALT, duration_s=1.0, dt_update_steps=0)


# --------------------------------------------------------------------------- command
def test_command_routes_large_surfaces_to_the_tiled_solver(tmp_path, utm_crs):
    z, mask = crowned_road(40, 72)
    z = np.where(mask, z, np.nan)
    path = tmp_path / "road.tif"
    with rasterio.open(path, "w", driver="GTiff", width=72, height=40, count=1, dtype="float32", crs=utm_crs,
                       transform=from_origin(500000.0, 3000000.0, DX, DX), nodata=-9999.0) as dst:
        dst.write(np.where(np.isfinite(z), z, -9999.0).astype("float32"), 1)
    out, depth, report = tmp_path / "wft.tif", tmp_path / "depth.tif", tmp_path / "rep.json"
    assert main(["wft", str(path), "-o", str(out), "--intensity", "100", "--solver", "dynamic", "--duration-s", "15",
                 "--tile-size", "16", "--workers", "2", "--depth-out", str(depth), "--report", str(report),
                 "--mannings-n", str(N_ASPHALT)]) == 0
    rep = json.loads(report.read_text())
    assert rep["tiles"] == 15 and rep["steps_per_exchange"] == dynamic_tiled.DEFAULT_STEPS_PER_EXCHANGE
    assert abs(rep["mass_balance_error"]) < 1e-12
    with rasterio.open(path) as src:
        z_file = src.read(1, masked=True).astype(np.float64).filled(np.nan)
    ref = run_local_inertial(z_file, dx_m=DX, rain_m_s=100.0 / 3.6e6, mannings_n=N_ASPHALT, duration_s=15.0,
                             dt_update_steps=dynamic_tiled.DEFAULT_STEPS_PER_EXCHANGE)
    assert rep["steps"] == ref.steps
    with rasterio.open(depth) as src:
        d = src.read(1, masked=True).filled(np.nan)
    assert np.array_equal(d, ref.depth_m.astype(np.float32), equal_nan=True)
    with rasterio.open(out) as src:
        w = src.read(1, masked=True).filled(np.nan)
    assert np.array_equal(w, (1000.0 * ref.depth_m).astype(np.float32), equal_nan=True)


def test_command_tiled_bad_raster_leaves_no_output(tmp_path, utm_crs):
    """A Manning raster with nodata inside the domain fails in a tile: one error line,
    exit status 2, no WFT, depth or report file."""
    z, mask = crowned_road(40, 40)
    transform = from_origin(500000.0, 3000000.0, DX, DX)

    def write(path, values):
        with rasterio.open(path, "w", driver="GTiff", width=40, height=40, count=1, dtype="float32", crs=utm_crs,
                           transform=transform, nodata=-9999.0) as dst:
            dst.write(np.where(np.isfinite(values), values, -9999.0).astype("float32"), 1)
        return path

    surface = write(tmp_path / "road.tif", np.where(mask, z, np.nan))
    n = np.full(z.shape, N_ASPHALT)
    n[25, 30] = np.nan
    n_path = write(tmp_path / "n.tif", n)
    out, depth, report = tmp_path / "wft.tif", tmp_path / "depth.tif", tmp_path / "rep.json"
    status = main(["wft", str(surface), "-o", str(out), "--intensity", "50", "--solver", "dynamic", "--duration-s",
                   "5", "--tile-size", "16", "--mannings-n", str(n_path), "--depth-out", str(depth), "--report",
                   str(report)])
    assert status == 2
    assert not out.exists() and not depth.exists() and not report.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["n.tif", "road.tif"]
