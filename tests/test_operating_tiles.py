"""The tiled operating pass (``operating_conditions(tile_size=..., tile_sink=...)``) against the whole grid.

Reference: the same function's whole-grid arrays (one rasterisation of the candidate buffers and
of the given pavement mask, one batch of cells), i.e. brute force; the tiled pass visits a small
grid in many tiles (edges 7, 16, 33: tiles cut through lanes, crossings and line ends) and must
give the same bands, pavement mask, sections and counts. Also the invariant the writer relies
on: every tile of the grid is handed on once, in row-major order, with only its own cells.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from rasterio.features import rasterize

from hydrorisk_gis.ops.operating import OPERATING_BANDS, BurntCells, CellSet, operating_conditions
from test_operating_conditions import X0, Y0, arc, grid_for, roads_frame


def _network():
    """Two crossing roads (a curve and a diagonal) and a one-way spur ending inside the grid."""
    curve = shapely.LineString(arc(60.0, left=True, spacing_m=3.0, length_m=90.0))
    diagonal = shapely.LineString([(X0 + 5.0, Y0 + 40.0), (X0 + 70.0, Y0 - 10.0)])
    spur = shapely.LineString([(X0 + 20.0, Y0 - 15.0), (X0 + 45.0, Y0 - 12.0)])
    roads = roads_frame([curve, diagonal, spur], lanes_forward=[2, 1, 2], lanes_backward=[1, 1, 0],
                        oneway=["both", "both", "forward"])
    grid = grid_for(X0 - 3.0, Y0 - 22.0, X0 + 80.0, Y0 + 50.0, res=0.5)
    return roads, grid


def _tiled(roads, grid, tile, **kw):
    seen, calls = {}, []
    bands = {name: np.full(grid.shape, np.nan, dtype=np.float32) for name in OPERATING_BANDS}
    pave = np.zeros(grid.shape, dtype=np.uint8)

    def sink(r0, c0, nr, nc, pave_cells, lane_cells):
        calls.append((r0, c0, nr, nc))
        (pr, pc), (rows, cols, values) = pave_cells, lane_cells
        for r, c in ((pr, pc), (rows, cols)):  # only the tile's own cells
            assert ((r >= r0) & (r < r0 + nr) & (c >= c0) & (c < c0 + nc)).all()
        pave[pr, pc] += 1
        if values is not None:
            for name in OPERATING_BANDS:
                assert values[name].dtype == np.float32
                bands[name][rows, cols] = values[name]
            seen.update({(int(r), int(c)): 1 for r, c in zip(rows, cols)})

    result = operating_conditions(roads, grid, tile_size=tile, tile_sink=sink, **kw)
    want = [(r0, c0, min(tile, grid.height - r0), min(tile, grid.width - c0))
            for r0 in range(0, grid.height, tile) for c0 in range(0, grid.width, tile)]
    assert calls == want  # every tile once, row-major
    assert result.bands is None and result.cells is None and result.pavement_mask is None
    assert pave.max() <= 1  # no cell handed on twice
    return result, bands, pave


def _same(ref, result, bands, pave):
    for name in OPERATING_BANDS:
        assert np.array_equal(bands[name], ref.bands[name], equal_nan=True), name
    assert np.array_equal(pave, np.asarray(ref.pavement_mask, dtype=np.uint8))
    assert result.segments.drop(columns="geometry").equals(ref.segments.drop(columns="geometry"))
    assert all(a.equals_exact(b, 0.0) for a, b in zip(result.segments.geometry, ref.segments.geometry))
    skip = {"time_s", "cells"}
    assert {k: v for k, v in result.summary.items() if k not in skip} == \
        {k: v for k, v in ref.summary.items() if k not in skip}
    # candidates: GDAL's all-touched rule may burn a stray corner cell in one window and not the other
    # (tests/test_road_tiles.py); a candidate is tested exactly, so the other counts are equal
    assert {k: v for k, v in result.summary["cells"].items() if k != "candidates"} == \
        {k: v for k, v in ref.summary["cells"].items() if k != "candidates"}


@pytest.mark.parametrize("tile", [7, 16, 33])
def test_tiled_pass_equals_the_whole_grid(tile):
    roads, grid = _network()
    ref = operating_conditions(roads, grid)
    assert (ref.bands["lane_index"] == 2).any() and ref.summary["cells"]["travel_lanes"] > 5000
    result, bands, pave = _tiled(roads, grid, tile)
    _same(ref, result, bands, pave)


@pytest.mark.parametrize("tile", [7, 33])
def test_tiled_pass_with_a_given_pavement_mask(tile):
    """Polygons burnt tile by tile (BurntCells) stand for the whole-grid mask; lanes outside it are dropped."""
    roads, grid = _network()
    polygon = shapely.box(X0 + 10.0, Y0 - 20.0, X0 + 60.0, Y0 + 30.0).difference(
        shapely.Point(X0 + 35.0, Y0 + 5.0).buffer(6.0))
    whole = rasterize([(polygon, 1)], out_shape=grid.shape, transform=grid.transform, fill=0,
                      all_touched=False, dtype="uint8").astype(bool)
    ref = operating_conditions(roads, grid, pavement_mask=whole)
    burnt = BurntCells([polygon], grid, all_touched=False, tile_size=tile)
    result, bands, pave = _tiled(roads, grid, tile, pavement_mask=burnt)
    _same(ref, result, bands, pave)
    assert np.isnan(ref.bands["speed_kmh"][~whole]).all() and ref.summary["cells"]["shoulders"] > 0
    # a CellSet of the same cells, looked up window by window, gives the same again
    cells = CellSet.of(*np.nonzero(whole), grid.width)
    result, bands, pave = _tiled(roads, grid, tile, pavement_mask=cells)
    _same(ref, result, bands, pave)


def test_cellset_and_burnt_cells_in_a_window_are_brute_force():
    roads, grid = _network()
    rng = np.random.default_rng(3)
    mask = rng.random(grid.shape) < 0.3
    cells = CellSet.of(*np.nonzero(mask), grid.width)
    geoms = shapely.buffer(roads.geometry.to_numpy(), 4.0)
    whole = rasterize([(g, 1) for g in geoms], out_shape=grid.shape, transform=grid.transform, fill=0,
                      all_touched=False, dtype="uint16", merge_alg=__import__("rasterio").enums.MergeAlg.add)
    burnt = BurntCells(geoms, grid, all_touched=False, tile_size=16)
    for r0, c0, nr, nc in ((0, 0, 16, 16), (5, 17, 9, 40), (grid.height - 3, grid.width - 7, 3, 7)):
        rr, cc, _ = cells.in_tile(r0, c0, nr, nc)
        assert np.array_equal(np.c_[rr, cc], np.argwhere(mask[r0:r0 + nr, c0:c0 + nc]))
        rr, cc, n = burnt.in_tile(r0, c0, nr, nc)
        win = whole[r0:r0 + nr, c0:c0 + nc]
        assert np.array_equal(np.c_[rr, cc], np.argwhere(win)) and np.array_equal(n, win[win > 0])
    assert burnt.any() and not BurntCells([shapely.Point(X0 - 1e4, Y0).buffer(1.0)], grid).any()
