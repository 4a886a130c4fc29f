"""rain-classes on the road footprint only (issue 11 item 2).

The stage computes the cells where band 1 of ``--like`` has a value. The oracle is the
whole grid at once: every frequency raster resampled onto the full grid in one call
(:func:`resample_onto`, fixed on the lattice) and one fit of every cell
(:func:`class_probabilities`), cast to float32 — no tiles, no footprint. A footprint
cell must get those values bit for bit, whatever the footprint, the tiles or the fit's
chunks; every other cell is NaN, and a tile without a footprint cell is not stored.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin

from conftest import write_geotiff
from test_parts_cells import RECURRENCE_YEARS, _frequency_rasters
from hydrorisk_gis.cli import main
from hydrorisk_gis.io.rasters import GridSpec
from hydrorisk_gis.kernels.rain_climate import exceedance_rates
from hydrorisk_gis.ops import rain
from hydrorisk_gis.ops.rain import RainClass, class_probabilities, lattice_corner, rain_tiles, resample_onto

#: Working grid: 0.25 m cells, 300 rows x 340 columns, corner on the lattice but not on a
#: 256-cell resampling block (tiles are cut by the grid's edges on every side).
RES_M = 0.25
ROWS, COLS = 300, 340
X0, Y0 = 500_000.0 + 100 * RES_M, 3_000_000.0 - 40 * RES_M
CLASSES = ["--class", "light:0:60", "--class", "heavy:60:inf:300"]
WET_HOURS, ANNUAL_MM = 700.0, 1458.0
SOURCE = ["--format", "geotiff", "--duration-min", "5", "--quantity", "intensity", "--units", "mm/h"]


def _transform(x0=X0, y0=Y0):
    return from_origin(x0, y0, RES_M, RES_M)


def _band_footprint(shape):
    """A diagonal band 40 cells wide: the footprint of a 45° road."""
    r, c = np.mgrid[0:shape[0], 0:shape[1]]
    return np.abs(r - 0.8 * c - 20) < 20


def _like(path, footprint, transform, crs, *, dtype="float32", nodata=-9999.0):
    z = np.where(footprint, 1.0, nodata)
    write_geotiff(path, z, transform=transform, crs=crs, dtype=dtype, nodata=nodata)
    return path


def _run(tmp_path, name, rasters, like, *extra):
    out, js = tmp_path / f"{name}.tif", tmp_path / f"{name}.json"
    rc = main(["rain-classes", *map(str, rasters), "--like", str(like), *CLASSES, "--wet-hours", f"{WET_HOURS:g}",
               "--annual-rainfall-mm", f"{ANNUAL_MM:g}", *SOURCE,
               "--recurrence-years", ",".join(f"{t:g}" for t in RECURRENCE_YEARS), "-o", str(out),
               "--json", str(js), *extra])
    assert rc == 0
    with rasterio.open(out) as src:
        return src.read(), json.loads(js.read_text()), out


def _oracle(rasters, transform, crs, shape):
    """Every cell of the grid at once: one resampling, one fit (float32 as written)."""
    grid = GridSpec(transform, crs, shape[1], shape[0])
    table = []
    for p in rasters:
        with rasterio.open(p) as src:
            table.append(resample_onto(src.read(1), src.transform, src.crs, grid))
    classes = [RainClass("light", 0.0, 60.0, 60.0), RainClass("heavy", 60.0, math.inf, 300.0)]
    probs = class_probabilities(classes, np.stack(table), exceedance_rates(list(RECURRENCE_YEARS), series="pds"),
                                duration_h=5 / 60, wet_hours=WET_HOURS, annual_rainfall_mm=ANNUAL_MM)
    return np.stack([probs[k] for k in ("p_dry", "p_light", "p_heavy")]).astype(np.float32)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    utm_crs = CRS.from_epsg(26917)
    root = tmp_path_factory.mktemp("rain_fp")
    shape = (ROWS, COLS)
    # the 0.004° NAD83 intensity grids (2, 10, 100 yr) with gradients of tests/test_parts_cells.py over the grid
    _like(root / "surface.tif", np.ones(shape, bool), _transform(), utm_crs)
    rasters = _frequency_rasters(root)
    return {"root": root, "rasters": rasters, "crs": utm_crs, "shape": shape,
            "oracle": _oracle(rasters, _transform(), utm_crs, shape)}


def _bits(a):
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


def test_tiles_are_the_lattice_blocks():
    grid = GridSpec(_transform(), CRS.from_epsg(26917), COLS, ROWS)
    assert lattice_corner(grid) == (round(-Y0 / RES_M), round(X0 / RES_M))
    blocks = rain_tiles(grid, layers=10)
    flat = [t for row in blocks for t in row]
    # every cell once
    cover = np.zeros((ROWS, COLS), dtype=int)
    for t in flat:
        cover[t.r0:t.r0 + t.nr, t.c0:t.c0 + t.nc] += 1
    assert np.all(cover == 1)
    row0, col0 = lattice_corner(grid)
    for t in flat:  # no tile straddles a 256-cell block of the lattice
        assert (row0 + t.r0) // 256 == (row0 + t.r0 + t.nr - 1) // 256
        assert (col0 + t.c0) // 256 == (col0 + t.c0 + t.nc - 1) // 256
    # cut where the lattice's 256-cell blocks start
    assert sorted({t.c0 for t in flat}) == [0, *range(256 - col0 % 256, COLS, 256)]
    assert sorted({t.r0 for t in flat}) == [0, *range(256 - row0 % 256, ROWS, 256)]
    # the corner at lattice column 228 and row 40 (mod 256): columns cut at 28 and 284, rows at 216
    assert len(flat) == 6 and {(t.nr, t.nc) for t in flat} == {(216, 28), (216, 256), (216, 56), (84, 28), (84, 256),
                                                               (84, 56)}


def test_every_cell_like_equals_the_whole_grid_at_once(site, tmp_path):
    like = _like(tmp_path / "like_all.tif", np.ones(site["shape"], bool), _transform(), site["crs"])
    values, summary, _ = _run(tmp_path, "all", site["rasters"], like)
    assert np.array_equal(_bits(values), _bits(site["oracle"]))
    assert summary["footprint_cells"] == summary["cells_with_data"] == ROWS * COLS


def test_footprint_cells_bit_identical_and_nan_elsewhere(site, tmp_path, monkeypatch):
    footprint = _band_footprint(site["shape"])
    like = _like(tmp_path / "like_road.tif", footprint, _transform(), site["crs"])
    values, summary, out = _run(tmp_path, "road", site["rasters"], like)
    oracle = site["oracle"]
    assert np.array_equal(_bits(values[:, footprint]), _bits(oracle[:, footprint]))
    assert np.all(np.isnan(values[:, ~footprint]))
    assert summary["footprint_cells"] == summary["cells_with_data"] == int(footprint.sum())
    assert summary["cells"] == ROWS * COLS
    # the statistics are the footprint's: the mean of the oracle's float64 probabilities there
    assert summary["dry"]["mean_probability"] == pytest.approx(float(np.mean(oracle[0][footprint], dtype=np.float64)),
                                                               rel=1e-6)
    assert summary["dry"]["min_probability"] == pytest.approx(float(oracle[0][footprint].min()), rel=1e-6)
    # chunks of a few cells in the fit give the same bits
    monkeypatch.setattr(rain, "FIT_VALUES", 997)
    small, _, _ = _run(tmp_path, "road_chunks", site["rasters"], like)
    assert np.array_equal(_bits(small), _bits(values))


def test_tiles_off_the_footprint_are_not_stored(site, tmp_path):
    # the footprint in the 256-cell block row of the lattice's second block column only
    footprint = np.zeros(site["shape"], bool)
    grid = GridSpec(_transform(), site["crs"], COLS, ROWS)
    row0, col0 = lattice_corner(grid)
    c_cut = 256 - col0 % 256
    footprint[10:30, c_cut + 5:c_cut + 40] = True
    like = _like(tmp_path / "like_patch.tif", footprint, _transform(), site["crs"])
    values, summary, out = _run(tmp_path, "patch", site["rasters"], like)
    assert np.array_equal(_bits(values[:, footprint]), _bits(site["oracle"][:, footprint]))
    assert np.all(np.isnan(values[:, ~footprint]))
    with rasterio.open(out) as src:
        assert src.nodata is not None and math.isnan(src.nodata)
        bx, by = src.block_shapes[0]
        stored = {(i, j) for i in range(math.ceil(ROWS / bx)) for j in range(math.ceil(COLS / by))
                  if int(src.get_tag_item(f"BLOCK_OFFSET_{j}_{i}", "TIFF", bidx=1) or 0) > 0}
    touched = {(r // bx, c // by) for r, c in zip(*np.nonzero(footprint))}
    assert stored == touched  # the GeoTIFF blocks holding a footprint cell, and no others


def test_off_the_lattice_footprint_cells_equal_every_cell(site, tmp_path):
    # half a cell off the lattice: row blocks as before; a footprint cell still gets the every-cell value
    t = _transform(X0 + RES_M / 2, Y0)
    rasters = site["rasters"]
    everywhere = _like(tmp_path / "like_all_off.tif", np.ones(site["shape"], bool), t, site["crs"])
    footprint = _band_footprint(site["shape"])
    road = _like(tmp_path / "like_road_off.tif", footprint, t, site["crs"], dtype="uint8", nodata=255)
    all_values, _, _ = _run(tmp_path, "all_off", rasters, everywhere)
    road_values, _, _ = _run(tmp_path, "road_off", rasters, road)
    assert np.array_equal(_bits(road_values[:, footprint]), _bits(all_values[:, footprint]))
    assert np.all(np.isnan(road_values[:, ~footprint]))


def test_hours_table_on_the_footprint(tmp_path, utm_crs):
    footprint = _band_footprint((ROWS, COLS))
    like = _like(tmp_path / "like_road.tif", footprint, _transform(), utm_crs, dtype="int16", nodata=-1)
    out, js = tmp_path / "h.tif", tmp_path / "h.json"
    assert main(["rain-classes", "--like", str(like), *CLASSES, "--hours-table", "light=600",
                 "--hours-table", "heavy=87.66", "-o", str(out), "--json", str(js)]) == 0
    with rasterio.open(out) as src:
        values = src.read().astype(float)
    np.testing.assert_allclose(values[2][footprint], 0.01, rtol=1e-6)  # 87.66 h of 8766
    np.testing.assert_allclose(values[1][footprint], 600 / 8766, rtol=1e-6)
    assert np.all(np.isnan(values[:, ~footprint]))
    assert json.loads(js.read_text())["footprint_cells"] == int(footprint.sum())


def test_coverage_and_bad_inputs_count_on_the_footprint_only(site, tmp_path, capsys):
    rows, cols = site["shape"]
    # rainfall only over the west half of the grid: 5 m cells in the grid's CRS over its first 170 columns
    west_only = []
    for t, value in zip(RECURRENCE_YEARS, (120.0, 180.0, 260.0)):
        west_only.append(write_geotiff(tmp_path / f"west_{t}yr.tif", np.full((16, 9), value), crs=site["crs"],
                                       transform=from_origin(X0 - 2.5, Y0 + 2.5, 5.0, 5.0), dtype="float64"))
    east = np.zeros((rows, cols), bool)
    east[:, -40:] = True
    west = np.zeros((rows, cols), bool)
    west[:, :40] = True
    out = tmp_path / "east.tif"
    rc = main(["rain-classes", *map(str, west_only), "--like", str(_like(tmp_path / "east_like.tif", east, _transform(),
                                                                        site["crs"])),
               *CLASSES, "--wet-hours", "700", "--annual-rainfall-mm", "1458", *SOURCE,
               "--recurrence-years", "2,10,100", "-o", str(out), "--json", str(tmp_path / "east.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "do not cover" in err[-1] and "footprint" in err[-1]
    assert not out.exists()
    values, summary, _ = _run(tmp_path, "west", west_only, _like(tmp_path / "west_like.tif", west, _transform(),
                                                                   site["crs"]))
    assert summary["cells_with_data"] == int(west.sum()) and np.all(np.isfinite(values[:, west]))
    # a bad annual rainfall (0 mm/yr) named at its working-grid row and column, in a tile whose first
    # column is not 0; the same value off the footprint is not evaluated
    grid = GridSpec(_transform(), site["crs"], cols, rows)
    c_cut = 256 - lattice_corner(grid)[1] % 256
    footprint = _band_footprint(site["shape"])
    bad_r, bad_c = next((r, c) for r, c in zip(*np.nonzero(footprint)) if c > c_cut + 3)
    off_r, off_c = next((r, c) for r, c in zip(*np.nonzero(~footprint)) if c > c_cut + 3 and r < bad_r)
    annual = np.full((rows, cols), 1458.0)
    annual[off_r, off_c] = 0.0
    only_off = write_geotiff(tmp_path / "annual_off.tif", annual, transform=_transform(), crs=site["crs"],
                             dtype="float64")
    like = _like(tmp_path / "like_road.tif", footprint, _transform(), site["crs"])
    base = ["rain-classes", *map(str, site["rasters"]), "--like", str(like), *CLASSES, "--wet-hours", "700",
            *SOURCE, "--recurrence-years", "2,10,100", "--json", str(tmp_path / "a.json")]
    assert main([*base, "--annual-rainfall-mm", str(only_off), "-o", str(tmp_path / "a_off.tif")]) == 0
    annual[bad_r, bad_c] = 0.0
    both = write_geotiff(tmp_path / "annual_bad.tif", annual, transform=_transform(), crs=site["crs"], dtype="float64")
    capsys.readouterr()
    assert main([*base, "--annual-rainfall-mm", str(both), "-o", str(tmp_path / "a_bad.tif")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"working-grid row {bad_r}, column {bad_c}" in err[0], err


def test_like_without_any_value_is_one_clear_line(site, tmp_path, capsys):
    like = _like(tmp_path / "like_empty.tif", np.zeros(site["shape"], bool), _transform(), site["crs"])
    out = tmp_path / "e.tif"
    rc = main(["rain-classes", *map(str, site["rasters"]), "--like", str(like), *CLASSES, "--wet-hours", "700",
               "--annual-rainfall-mm", "1458", *SOURCE, "--recurrence-years", "2,10,100",
               "-o", str(out), "--json", str(tmp_path / "e.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no cell with a value" in err[0]
    assert not out.exists()


def test_mem_mb_follows_the_footprint_cells():
    """rain_classes is sized on the footprint's cells with grid.footprint: road, on the grid's with bbox
    (the stage computes the surface's valid cells only)."""
    from hydrorisk_gis.io.job_resources import MARGIN, RULE_MEMORY, GridSize, mem_mb

    box = GridSize(11_400, 11_400)  # a 4 km 45-degree corridor at 0.25 m
    road = GridSize(11_400, 11_400, footprint_cells=3_200_000)
    model = RULE_MEMORY["rain_classes"]
    expected = math.ceil(MARGIN * (model.base_mb + model.grid_bytes * 3_200_000 / 1e6) / 100) * 100
    assert mem_mb("rain_classes", grid=road) == expected < mem_mb("rain_classes", grid=box) / 2
    assert mem_mb("rain_classes", grid=road, footprint="bbox") == mem_mb("rain_classes", grid=box)


def test_file_bytes_do_not_follow_the_cache(site, tmp_path, monkeypatch):
    """The lattice tiles straddle the file's blocks; written as whole blocks (ops.blocks.BlockWriter),
    column by column on this wide grid, the file is the same byte for byte under a 16 KiB cache
    (blocks evicted while the stage runs) as under the stage's own, and each block is stored once."""
    from hydrorisk_gis.ops import rain

    like = _like(tmp_path / "like_band.tif", _band_footprint(site["shape"]), _transform(), site["crs"])
    values, summary, out = _run(tmp_path, "cache_default", site["rasters"], like)
    monkeypatch.setattr(rain, "RAIN_CACHE_MB", 1 / 64)
    small, summary_small, out_small = _run(tmp_path, "cache_tiny", site["rasters"], like)
    assert out.read_bytes() == out_small.read_bytes()
    assert {k: v for k, v in summary.items() if k != "wall_s"} == \
        {k: v for k, v in summary_small.items() if k != "wall_s"}
    assert np.array_equal(_bits(small), _bits(values))
