"""The report's statistics over the footprint tiles are streamed one tile at a time, and equal brute force.

Brute force: numpy over the whole array (``nanmax``, the first of the largest in row-major order as
``nanargmax``, the bounding box of the finite cells, the mean) and the same reader over every tile of
the grid (the mean summed in the same order: the same floats, whatever order the tiles come in). The
H_R split's GDAL cache: for a tiled second file it is the tiles of one window, the same for any
width of grid (what keeps the report's memory off the corridor's length).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from rasterio.crs import CRS
from rasterio.transform import Affine

from hydrorisk_gis.io.rasters import GridSpec, write_raster
from hydrorisk_gis.ops.blocks import Tile


@pytest.mark.parametrize("seed", [0, 1])
def test_tile_stats_are_brute_force_with_ties_across_tiles(tmp_path, seed):
    from hydrorisk_gis.report.grids import BandReader

    height, width, ts = 530, 900, 256
    grid = GridSpec(Affine(0.25, 0.0, 500000.0, 0.0, -0.25, 3000000.0), CRS.from_epsg(26917), width, height)
    rng = np.random.default_rng(7)
    values = np.full((height, width), np.nan)
    road = np.zeros((height, width), dtype=bool)
    for k in range(0, width, 3):  # a diagonal band through several tiles of each tile row
        r = int(k * (height - 40) / width)
        road[r:r + 40, k:k + 3] = True
    values[road] = rng.uniform(0.0, 1.0, road.sum())
    peak = 2.5
    ties = [(300, 600), (40, 700), (300, 520)]  # the first in row-major order: (40, 700)
    for r, c in ties:
        road[r, c] = True
        values[r, c] = peak
    write_raster(tmp_path / "r.tif", {"hr": values.astype(np.float32)}, grid, nodata=float("nan"))
    tiles = [Tile(0, r0, min(ts, height - r0), c0, min(ts, width - c0)) for r0 in range(0, height, ts)
             for c0 in range(0, width, ts) if road[r0:r0 + ts, c0:c0 + ts].any()]
    np.random.default_rng(seed).shuffle(tiles)  # any order of the tiles
    whole = BandReader(tmp_path / "r.tif").stats("hr")
    tiled = BandReader(tmp_path / "r.tif", tiles=tiles).stats("hr")
    assert tiled == whole  # the same floats
    v = values.astype(np.float32).astype(np.float64)
    rows, cols = np.nonzero(np.isfinite(v))
    assert tiled["count"] == rows.size and tiled["max"] == peak
    assert tiled["argmax"] == np.unravel_index(np.nanargmax(v), v.shape) == (40, 700)
    assert tiled["bbox"] == (rows.min(), rows.max() + 1, cols.min(), cols.max() + 1)
    assert math.isclose(tiled["mean"], float(np.nanmean(v)), rel_tol=1e-12)


def _file(width, height=120, block=(256, 256), count=7):
    return SimpleNamespace(block_shapes=[block], width=width, height=height, count=count, dtypes=["float32"])


def test_split_cache_follows_the_window_not_the_width():
    from hydrorisk_gis.report.split import _cache_mb

    # potential.tif (67 bands, pixel-interleaved tiles) with rain_classes.tif (7 bands, tiled)
    small = _cache_mb(_file(16_081, count=67), _file(16_081), 35, 1 << 23)
    for width in (64_000, 256_000):
        assert _cache_mb(_file(width, count=67), _file(width), 35, 1 << 23) == small
    # the need: 3 tiles of 67 bands of the first file and 2 block rows x 4 tiles of 7 bands of the second
    assert small == math.ceil(1.25 * (256 * 768 * 67 * 4 + 2 * 256 * 1024 * 7 * 4) / 2 ** 20)
    # a striped second file: its strips are the grid's width, shared by the windows
    striped = _cache_mb(_file(64_000, count=67), _file(64_000, block=(16, 64_000)), 35, 1 << 23)
    assert striped == math.ceil(1.25 * (256 * 768 * 67 * 4 + 16 * 64_000 * 7 * 4) / 2 ** 20)


def test_split_cache_with_decoding_threads_holds_one_block_of_the_first_file():
    from hydrorisk_gis.report.split import _cache_mb

    # potential.tif read with GDAL's threads (a window of several tiles bypasses the cache): one tile of
    # 67 bands stays (a window of one tile goes through the cache), with the second file's tiles of a window
    direct = _cache_mb(_file(16_081, count=67), _file(16_081), 35, 1 << 23, direct=True, floor_mb=16)
    assert direct == math.ceil(1.25 * (256 * 256 * 67 * 4 + 2 * 256 * 1024 * 7 * 4) / 2 ** 20)
    assert direct < _cache_mb(_file(16_081, count=67), _file(16_081), 35, 1 << 23)
    for width in (64_000, 256_000):
        assert _cache_mb(_file(width, count=67), _file(width), 35, 1 << 23, direct=True, floor_mb=16) == direct
