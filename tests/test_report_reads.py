"""The report's reads of pixel-interleaved, tiled, sparse stage files: one read per window, one pass per scan.

Brute force: rasterio's own masked read, band by band (``read(i, masked=True)``, the
reads the report made before), numpy over the whole arrays (count, mean, first largest
in row-major order, bounding box; block maxima and block centre cells by a loop over the
blocks), and readers that each gather one statistic alone (the same floats). The files
are built here as the stages write risk.tif and potential.tif: tiled, pixel-interleaved,
deflate, sparse (the blocks off the road never written).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin
from rasterio.windows import Window

from hydrorisk_gis.ops.blocks import Tile

HEIGHT, WIDTH, BLOCK = 300, 1300, 64
NAMES = ["a", "b", "c", "d", "e"]


def _road(rng) -> np.ndarray:
    """A road across the grid: a band wandering over several tile rows, with gaps (whole empty blocks)."""
    road = np.zeros((HEIGHT, WIDTH), dtype=bool)
    for c in range(WIDTH):
        r = int(120 + 100 * math.sin(c / 170))
        road[max(0, r - 15): r + 15, c] = True
    road[:, 600:700] = False  # a bridge: blocks never written
    road[rng.random(road.shape) < 0.05] = False
    return road


def _write(path, values: np.ndarray, nodata: float, block: int = BLOCK) -> None:
    """A tiled, pixel-interleaved, sparse GeoTIFF: only the blocks holding a value are written."""
    profile = {"driver": "GTiff", "width": WIDTH, "height": HEIGHT, "count": values.shape[0], "dtype": "float32",
               "transform": from_origin(500000, 4000000, 0.25, 0.25), "crs": "EPSG:26917", "nodata": nodata,
               "tiled": True, "blockxsize": block, "blockysize": block, "interleave": "pixel",
               "compress": "deflate", "sparse_ok": True}
    data = np.where(np.isnan(values), nodata, values).astype(np.float32)
    with rasterio.open(path, "w", **profile) as dst:
        dst.descriptions = tuple(NAMES[:values.shape[0]])
        for r0 in range(0, HEIGHT, block):
            for c0 in range(0, WIDTH, block):
                sub = values[:, r0:r0 + block, c0:c0 + block]
                if np.isfinite(sub).any():
                    w = Window(c0, r0, sub.shape[2], sub.shape[1])
                    dst.write(data[:, r0:r0 + block, c0:c0 + block], window=w)


@pytest.fixture(scope="module", params=[float("nan"), -9999.0], ids=["nan-nodata", "nodata-9999"])
def stage_file(request, tmp_path_factory):
    """(path, values as float64 with NaN where nodata, road mask, nodata) of a 5-band stage file."""
    nodata = request.param
    rng = np.random.default_rng(11)
    road = _road(rng)
    values = np.full((len(NAMES), HEIGHT, WIDTH), np.nan)
    for k in range(len(NAMES)):
        values[k][road] = rng.uniform(0.0, 1.0, int(road.sum())).astype(np.float32)
    r, c = np.argwhere(road)[[10, 4000]].T
    values[0, r, c] = 7.0  # a tie of the largest value in two tiles: the first in row-major order counts
    if not math.isnan(nodata):
        # one value 1 ulp off the nodata (GDAL's mask flags it) and one 8 ulp off (a value)
        near = np.nextafter(np.float32(nodata), np.float32(0))
        far = np.float32(nodata) + 8 * (near - np.float32(nodata))
        rr, cc = np.argwhere(road)[[50, 60]].T
        values[1, rr[0], cc[0]], values[1, rr[1], cc[1]] = near, far
    path = tmp_path_factory.mktemp("reads") / "stage.tif"
    _write(path, values, nodata)
    with rasterio.open(path) as src:  # what the file holds, by rasterio's masked read of the whole grid
        held = np.stack([src.read(i + 1, masked=True).astype(np.float64).filled(np.nan) for i in range(src.count)])
    return path, held, road


def _footprint(road: np.ndarray, ts: int = 256) -> list[Tile]:
    """The ts × ts tiles holding a road cell (brute force), in a shuffled order."""
    tiles = [Tile(0, r0, min(ts, HEIGHT - r0), c0, min(ts, WIDTH - c0)) for r0 in range(0, HEIGHT, ts)
             for c0 in range(0, WIDTH, ts) if road[r0:r0 + ts, c0:c0 + ts].any()]
    np.random.default_rng(3).shuffle(tiles)
    return tiles


def test_one_read_of_every_band_equals_rasterios_masked_reads_band_by_band(stage_file):
    from hydrorisk_gis.report.grids import BandReader, open_for_read, read_float

    path, held, _ = stage_file
    rng = np.random.default_rng(5)
    with rasterio.open(path) as plain, open_for_read(path) as src:
        for _ in range(12):
            r0, c0 = int(rng.integers(0, HEIGHT - 1)), int(rng.integers(0, WIDTH - 1))
            win = Window(c0, r0, int(rng.integers(1, WIDTH - c0 + 1)), int(rng.integers(1, HEIGHT - r0 + 1)))
            bands = sorted(rng.choice(len(NAMES), size=int(rng.integers(1, len(NAMES) + 1)), replace=False) + 1)
            one = read_float(src, [int(b) for b in bands], win)
            for k, b in enumerate(bands):
                brute = plain.read(int(b), window=win, masked=True).astype(np.float64).filled(np.nan)
                np.testing.assert_array_equal(one[k], brute)
    # the reader's window is the same read
    got = BandReader(path).window(["b", "e"], 40, 260, 500, 1250)
    np.testing.assert_array_equal(got["b"], held[1, 40:260, 500:1250])
    np.testing.assert_array_equal(got["e"], held[4, 40:260, 500:1250])


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_values_near_the_nodata_are_masked_as_gdal_masks_them(tmp_path, dtype):
    from hydrorisk_gis.report.grids import nodata_cells

    nodata = -9999.0
    nd = np.dtype(dtype).type(nodata)
    ulps = [0, 1, 2, 3, 8, 40]
    steps = [nd]
    for _ in range(max(ulps)):
        steps.append(np.nextafter(steps[-1], np.dtype(dtype).type(0)))
    raw = np.array([[steps[u] for u in ulps] + [0.5, nd * 2]], dtype=dtype)
    profile = {"driver": "GTiff", "width": raw.shape[1], "height": 1, "count": 1, "dtype": dtype, "nodata": nodata,
               "transform": from_origin(500000, 4000000, 0.25, 0.25), "crs": "EPSG:26917"}
    with rasterio.open(tmp_path / "near.tif", "w", **profile) as dst:
        dst.write(raw, 1)
    with rasterio.open(tmp_path / "near.tif") as src:
        gdal_mask = np.ma.getmaskarray(src.read(1, masked=True))
    assert gdal_mask[0, 0] and not gdal_mask[0, -2]  # the nodata itself, and a value
    np.testing.assert_array_equal(nodata_cells(raw, nodata), gdal_mask)
    assert nodata_cells(raw, float("nan")) is None  # NaN nodata: the NaN cells, NaN already


def _brute_stats(v: np.ndarray) -> dict:
    rows, cols = np.nonzero(np.isfinite(v))
    return {"count": rows.size, "mean": float(np.nanmean(v)), "max": float(np.nanmax(v)),
            "argmax": tuple(int(i) for i in np.unravel_index(np.nanargmax(v), v.shape)),
            "bbox": (rows.min(), rows.max() + 1, cols.min(), cols.max() + 1)}


def _brute_pool(v: np.ndarray, how: str, fr: int, fc: int, window) -> np.ndarray:
    r0, r1, c0, c1 = window
    sub = v[r0:r1, c0:c1]
    n_r, n_c = math.ceil(sub.shape[0] / fr), math.ceil(sub.shape[1] / fc)
    out = np.full((n_r, n_c), np.nan)
    for i in range(n_r):
        for j in range(n_c):
            if how == "max":
                block = sub[i * fr:(i + 1) * fr, j * fc:(j + 1) * fc]
                finite = block[np.isfinite(block)]
                out[i, j] = finite.max() if finite.size else np.nan
            else:
                out[i, j] = sub[min(i * fr + fr // 2, sub.shape[0] - 1), min(j * fc + fc // 2, sub.shape[1] - 1)]
    return out


@pytest.mark.parametrize("footprint", [True, False], ids=["footprint-tiles", "whole-grid"])
@pytest.mark.parametrize("fr, fc, window", [(1, 1, None), (3, 7, None), (2, 2, (30, 290, 100, 1200)),
                                            (1, 1, (101, 190, 1010, 1230))])
def test_one_scan_gives_the_statistics_and_panels_of_separate_passes(stage_file, footprint, fr, fc, window):
    from hydrorisk_gis.report.grids import BandReader

    path, held, road = stage_file
    tiles = _footprint(road) if footprint else None
    reader = BandReader(path, tiles=tiles)
    how = {"a": "max", "d": "max", "e": "centre"}
    reader.scan(stats=["a", "b", "c"] if window is None else [], pooled=how, f_rows=fr, f_cols=fc, window=window)
    win = window or (0, HEIGHT, 0, WIDTH)
    pooled = reader.pooled(how, fr, fc, window=window)
    for name, h in how.items():
        np.testing.assert_array_equal(pooled.bands[name], _brute_pool(held[NAMES.index(name)], h, fr, fc, win))
    for k, name in enumerate(["a", "b", "c"]):
        got = reader.stats(name)
        alone = BandReader(path, tiles=tiles).stats(name)  # a reader that gathers this statistic alone
        assert got == alone  # the same floats
        brute = _brute_stats(held[k])
        assert {key: got[key] for key in ("count", "max", "argmax", "bbox")} == \
            {key: brute[key] for key in ("count", "max", "argmax", "bbox")}
        assert got["mean"] == pytest.approx(brute["mean"], rel=1e-12)
    assert reader.stats("a")["max"] == 7.0 and reader.stats("a")["argmax"] == tuple(np.argwhere(road)[10])


def test_a_scan_reads_each_footprint_cell_once_whatever_it_gathers(stage_file, monkeypatch):
    from hydrorisk_gis.report import grids

    path, held, road = stage_file
    tiles = _footprint(road)
    reads = []
    real = grids.read_float

    def counting(src, indexes, window):
        reads.append((tuple(indexes), window))
        return real(src, indexes, window)

    monkeypatch.setattr(grids, "read_float", counting)
    monkeypatch.setattr(grids, "READ_VALUES", 1 << 22)  # a tile row of the fixture in one read
    reader = grids.BandReader(path, tiles=tiles)
    # four statistics and two panels pooled by 2 x 4 blocks (which the 256-cell tiles hold whole): one pass
    reader.scan(stats=["a", "b", "c", "d"], pooled={"a": "max", "e": "centre"}, f_rows=2, f_cols=4)
    seen = np.zeros((HEIGHT, WIDTH), dtype=int)
    for indexes, w in reads:
        assert sorted(indexes) == [1, 2, 3, 4, 5]  # every band in one read
        seen[w.row_off:w.row_off + w.height, w.col_off:w.col_off + w.width] += 1
    in_tiles = np.zeros((HEIGHT, WIDTH), dtype=bool)
    for t in tiles:
        in_tiles[t.r0:t.r0 + t.nr, t.c0:t.c0 + t.nc] = True
    assert (seen[in_tiles] == 1).all() and (seen[~in_tiles] == 0).all()
    # neighbouring tiles of a tile row are one read (a window over several blocks)
    rows_of_tiles = {t.r0 for t in tiles}
    assert len(reads) == len(rows_of_tiles) < len(tiles)
    # what the pass gathered is kept: asking again reads nothing
    reads.clear()
    reader.stats("c")
    reader.pooled({"e": "centre", "a": "max"}, 2, 4)
    assert reads == []


def test_reads_are_cut_to_the_value_budget_and_give_the_same_floats(stage_file, monkeypatch):
    from hydrorisk_gis.report import grids

    path, held, road = stage_file
    budget = 3 * 256 * 256
    monkeypatch.setattr(grids, "READ_VALUES", budget)
    reader = grids.BandReader(path)
    runs = reader._runs((0, HEIGHT, 0, WIDTH), 1)
    assert all(sum(t[3] for t in run) * run[0][1] <= budget for run in runs)
    assert sum(t[1] * t[3] for run in runs for t in run) == HEIGHT * WIDTH  # every cell, once
    small = reader.stats("a")
    monkeypatch.setattr(grids, "READ_VALUES", 1 << 22)
    assert len(grids.BandReader(path)._runs((0, HEIGHT, 0, WIDTH), 1)) < len(runs)
    assert grids.BandReader(path).stats("a") == small
