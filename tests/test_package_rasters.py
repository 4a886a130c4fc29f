"""The package's rasters: Cloud-Optimized GeoTIFFs with overviews, GeoPackage raster tables with every
zoom level filled and their unit, field name and quantity set (issue 9 item 5).

Checked against what does not come from the writer: rio-cogeo's validator (an independent reading of
the COG layout: IFDs first, tiles in order, overviews), brute-force block means of the grid for the
overview values, and the tiles a 256-cell tile grid must hold at each zoom level, counted from the data.
"""

from __future__ import annotations

import sqlite3

import geopandas as gpd
import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine
from rio_cogeo.cogeo import cog_validate
from shapely.geometry import LineString, box

from hydrorisk_gis.io.geopackage import RasterLayer, write_qml_sidecar, write_risk_geopackage, write_tiled_geotiff
from hydrorisk_gis.io.rasters import GridSpec, overview_factors, write_cog, write_raster

#: 1088 × 640 cells: overviews at 2, 4, 8 (1088 / 4 = 272 > 256 tile cells, 1088 / 8 = 136), and both
#: sizes divisible by 8, so every overview cell is exactly one block of the grid.
WIDTH, HEIGHT = 1088, 640
CELL_M = 0.25


def _grid(width=WIDTH, height=HEIGHT) -> GridSpec:
    return GridSpec(Affine(CELL_M, 0.0, 500000.0, 0.0, -CELL_M, 4000000.0), CRS.from_epsg(26917), width, height)


def _values(width=WIDTH, height=HEIGHT) -> np.ndarray:
    """Random values with nodata: a corner block three tiles wide (whole tiles off the pavement) and a
    scattered 10 % of cells (blocks with some cells missing, which the average must leave out)."""
    rng = np.random.default_rng(9)
    values = rng.random((height, width))
    values[:300, :600] = np.nan
    values[rng.random((height, width)) < 0.1] = np.nan
    return values


def _block_mean(values: np.ndarray, factor: int) -> np.ndarray:
    """Brute force: mean of the cells with data in each factor × factor block (NaN where none)."""
    h, w = values.shape[0] // factor, values.shape[1] // factor
    blocks = values[: h * factor, : w * factor].reshape(h, factor, w, factor).transpose(0, 2, 1, 3).reshape(h, w, -1)
    counts = np.isfinite(blocks).sum(axis=2)
    sums = np.nansum(blocks, axis=2)
    return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


def _pyramid(values: np.ndarray, factors: list[int]) -> dict[int, np.ndarray]:
    """Brute force of GDAL's averaged pyramid: each level is the 2 × 2 block mean (over the cells with
    data) of the level below it, starting from the grid (GDAL computes the levels in cascade)."""
    out, below = {}, np.asarray(values, dtype=np.float64)
    for factor in factors:
        below = out[factor] = _block_mean(below, 2)
    return out


def _tiles_with_data(valid: np.ndarray, factor: int, tile: int = 256) -> int:
    """Brute force: 256 × 256 tiles of the grid decimated by *factor* that hold at least one cell with data."""
    h, w = -(-valid.shape[0] // factor), -(-valid.shape[1] // factor)
    padded = np.zeros((h * factor, w * factor), dtype=bool)
    padded[: valid.shape[0], : valid.shape[1]] = valid
    level = padded.reshape(h, factor, w, factor).any(axis=(1, 3))
    th, tw = -(-h // tile), -(-w // tile)
    tiles = np.zeros((th * tile, tw * tile), dtype=bool)
    tiles[:h, :w] = level
    return int(tiles.reshape(th, tile, tw, tile).any(axis=(1, 3)).sum())


def test_overview_factors_go_down_to_one_tile():
    assert overview_factors(256, 256) == []
    assert overview_factors(257, 10) == [2]
    assert overview_factors(1088, 640) == [2, 4, 8]
    assert overview_factors(2449, 268) == [2, 4, 8, 16]  # the demo's grid: 2449 / 16 = 153 cells
    for width in (300, 1000, 5000, 70000):
        factors = overview_factors(width, 50)
        assert width / factors[-1] <= 256 < width / (factors[-1] / 2)


def test_cog_is_valid_with_averaged_overviews(tmp_path):
    values = _values()
    grid = _grid()
    path = write_cog(tmp_path / "wft.tif", values, grid, band_name="wft_heavy", units="mm",
                     description="Water film thickness above the texture, rain class heavy")
    valid, errors, warnings = cog_validate(str(path), quiet=True)
    assert valid and errors == [] and warnings == []
    with rasterio.open(path) as src:
        assert src.tags(ns="IMAGE_STRUCTURE")["LAYOUT"] == "COG"
        assert src.block_shapes == [(256, 256)] and src.dtypes[0] == "float32"
        assert src.overviews(1) == overview_factors(WIDTH, HEIGHT) == [2, 4, 8]
        assert src.descriptions == ("wft_heavy",) and src.units == ("mm",)
        assert src.tags(1)["description"].startswith("Water film thickness")
        assert src.nodata == -9999.0 and src.transform == grid.transform and src.crs == grid.crs
        np.testing.assert_array_equal(src.read(1, masked=True).filled(np.nan), values.astype(np.float32))
        pyramid = _pyramid(values.astype(np.float32), src.overviews(1))
        for factor in src.overviews(1):
            shape = (HEIGHT // factor, WIDTH // factor)
            level = src.read(1, out_shape=shape, masked=True).filled(np.nan)
            assert np.array_equal(np.isfinite(level), np.isfinite(pyramid[factor]))  # nodata only where no data
            np.testing.assert_allclose(level, pyramid[factor], rtol=1e-5, equal_nan=True)
        # the first level is the plain mean of each 2 × 2 block's cells with data
        np.testing.assert_allclose(pyramid[2], _block_mean(values, 2), rtol=1e-6, equal_nan=True)


def test_the_validator_flags_a_geotiff_without_overviews(tmp_path):
    """Negative control: a stage file as write_raster makes it (tiled, no overviews) draws rio-cogeo's
    warning that a grid over 512 cells needs internal overviews; the package's COGs draw none."""
    path = write_raster(tmp_path / "plain.tif", _values(), _grid(), units="mm")
    with rasterio.open(path) as src:
        assert src.overviews(1) == []
    _, _, warnings = cog_validate(str(path), quiet=True)
    assert any("overviews" in w for w in warnings)


def test_small_grid_cog_is_valid_without_overviews(tmp_path):
    values = _values(160, 32)
    path = write_tiled_geotiff(tmp_path / "hr.tif", RasterLayer("hydroplaning_risk", values, "probability per pass",
                                                               "H_R", "H_R"), _grid(160, 32))
    valid, errors, _ = cog_validate(str(path), quiet=True)
    assert valid and errors == []
    with rasterio.open(path) as src:
        assert src.overviews(1) == [] and src.block_shapes == [(256, 256)]
        assert src.units == ("probability per pass",)


def _vectors(grid: GridSpec):
    x0, y0 = grid.transform.c, grid.transform.f
    segments = gpd.GeoDataFrame({"segment_id": [1, 2], "road_id": ["SR-1", "SR-1"], "lane_index": [1, 1],
                                 "direction": [1, 1], "hr_cell_p95": [0.001, 0.02], "hr_film_p95": [1e-4, 0.01]},
                                geometry=[LineString([(x0 + 10, y0 - 80), (x0 + 100, y0 - 100)]),
                                          LineString([(x0 + 100, y0 - 100), (x0 + 200, y0 - 140)])], crs=grid.crs)
    hotspots = gpd.GeoDataFrame({"hotspot_id": [1], "rank": [1], "mechanism": ["film"], "area_m2": [25.0],
                                 "hr_film_peak": [0.02], "peak_hr": [0.03]},
                                geometry=[box(x0 + 120, y0 - 90, x0 + 125, y0 - 85)], crs=grid.crs)
    return segments, hotspots


@pytest.fixture(scope="module")
def big_gpkg(tmp_path_factory):
    root = tmp_path_factory.mktemp("gpkg_overviews")
    grid = _grid()
    values = _values()
    segments, hotspots = _vectors(grid)
    layers = [RasterLayer("hydroplaning_risk", values * 0.05, "probability per pass",
                          "Hydroplaning risk H_R per cell (seed Eq. 14)", "H_R (probability per pass)", visible=True),
              RasterLayer("wft_heavy", values * 6.0, "mm", "Water film thickness above the texture, rain class heavy",
                          "WFT heavy (mm)")]
    path = write_risk_geopackage(root / "risk.gpkg", segments=segments, hotspots=hotspots, rasters=layers, grid=grid,
                                 metadata={"run": {"region": "big"}})
    for layer in layers:
        write_qml_sidecar(write_tiled_geotiff(root / "rasters" / f"{layer.name}.tif", layer, grid), layer.name)
    return path, layers, values


def test_geopackage_raster_tables_have_every_zoom_level_filled(big_gpkg):
    path, layers, values = big_gpkg
    valid = np.isfinite(values)
    with sqlite3.connect(path) as db:
        for layer in layers:
            zooms = dict(db.execute(f'SELECT zoom_level, COUNT(*) FROM "{layer.name}" GROUP BY zoom_level'))
            registered = [r[0] for r in db.execute("SELECT zoom_level FROM gpkg_tile_matrix WHERE table_name = ? "
                                                   "ORDER BY zoom_level", (layer.name,))]
            finest = max(registered)
            assert sorted(zooms) == registered == list(range(finest + 1))  # no registered level left empty
            assert 2 ** finest == overview_factors(WIDTH, HEIGHT)[-1]  # down to one tile
            for zoom, count in zooms.items():
                assert count == _tiles_with_data(valid, 2 ** (finest - zoom)), (layer.name, zoom)
    db.close()


def test_geopackage_overviews_are_block_means_and_the_unit_is_set(big_gpkg):
    path, layers, values = big_gpkg
    with sqlite3.connect(path) as db:
        rows = {r[0]: r[1:] for r in db.execute(
            "SELECT tile_matrix_set_name, uom, field_name, quantity_definition, grid_cell_encoding, data_null "
            "FROM gpkg_2d_gridded_coverage_ancillary")}
    db.close()
    for layer in layers:
        uom, field_name, quantity, encoding, data_null = rows[layer.name]
        assert (uom, field_name, quantity) == (layer.units, layer.name, layer.description)
        assert encoding == "grid-value-is-area" and data_null == -9999.0
        with rasterio.open(f"GPKG:{path}:{layer.name}") as src:
            assert src.units == (layer.units,) and src.descriptions == (layer.name,)
            assert src.transform.almost_equals(_grid().transform) and src.nodata == -9999.0
            assert src.overviews(1) == [2, 4, 8]
            np.testing.assert_array_equal(src.read(1, masked=True).filled(np.nan), layer.values.astype(np.float32))
            pyramid = _pyramid(layer.values.astype(np.float32), src.overviews(1))
            for factor in src.overviews(1):
                level = src.read(1, out_shape=(HEIGHT // factor, WIDTH // factor), masked=True).filled(np.nan)
                np.testing.assert_allclose(level, pyramid[factor], rtol=1e-5, equal_nan=True)


@pytest.mark.qgis
def test_qgis_sees_the_overviews_of_tables_and_geotiffs(big_gpkg, tmp_path):
    from qgis_client.runner import qgis_unavailable_reason, run_qgis_check

    reason = qgis_unavailable_reason()
    if reason:
        pytest.skip(reason)
    path, layers, _ = big_gpkg
    report = run_qgis_check(path, tmp_path / "png", rasters_dir=path.parent / "rasters")
    assert report["ok"], report["failures"]
    expected = [WIDTH // f for f in (2, 4, 8)]
    rasters = {name: info for name, info in report["project"]["layers"].items() if "overviews" in info}
    assert len(rasters) == len(layers)
    for name, info in rasters.items():
        assert info["overviews"] == expected, name  # QGIS's pyramid list: every level exists
    assert len(report["sidecars"]) == len(layers)
    for name, info in report["sidecars"].items():
        assert info["overviews"] == expected, name
