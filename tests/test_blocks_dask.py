"""The stage recipe (ops.blocks): numpy == dask across chunkings, skipped tiles, schedulers.

In the spirit of xarray-spatial's tests: the reference is the stage evaluated on the
whole grid as one numpy block (one call of the tile task over the full window, no
Dask); every chunking (row blocks × tile columns), thread count and scheduler must
give the same bits — the same pixels, and the same GeoTIFF bytes. The fixture is a
diagonal road on a 150 × 170 grid, so most tiles of a small tiling hold no lane cell
and are skipped; those must be nodata, which the untiled reference says independently.
"""

from __future__ import annotations

import hashlib
import json
import logging
import pickle
import threading
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine

from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.io.contracts import POTENTIAL, RISK, check_file, potential_band_names
from hydrorisk_gis.ops import blocks
from hydrorisk_gis.ops.blocks import Scheduler, Tile, TileRunner, parse_scheduler, plan_tiles
from hydrorisk_gis.ops.fleet import load_fleet_json
from hydrorisk_gis.ops.potential import (PotentialInputs, Scenario, SurfaceType, WftClass, check_inputs,
                                         potential_raster, potential_tile)
from hydrorisk_gis.ops.risk import risk_raster

RES = 0.25
NROW, NCOL = 150, 170
CRS_UTM = CRS.from_epsg(26917)
TRANSFORM = Affine(RES, 0.0, 430000.0, 0.0, -RES, 2950000.0)


def _write(path, bands: dict, dtype="float32", nodata=np.nan):
    with rasterio.open(path, "w", driver="GTiff", width=NCOL, height=NROW, count=len(bands), dtype=dtype,
                       crs=CRS_UTM, transform=TRANSFORM, nodata=nodata) as dst:
        for i, (name, arr) in enumerate(bands.items(), start=1):
            dst.write(np.asarray(arr, dtype=dtype), i)
            dst.set_band_description(i, name)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """A two-lane road on a diagonal (30° to the rows), crowned, with ruts and a film per rain class."""
    d = tmp_path_factory.mktemp("blocks_site")
    rows, cols = np.mgrid[0:NROW, 0:NCOL].astype(float)
    x, y = (cols + 0.5) * RES, -(rows + 0.5) * RES
    ang = np.radians(30.0)
    tx, ty = np.cos(ang), -np.sin(ang)  # heading: east-south-east, across rows and columns
    u = -(x - 5.0) * ty + (y + 3.0) * tx  # offset to the left of the centreline (m)
    s = (x - 5.0) * tx + (y + 3.0) * ty
    z = 10.0 - 0.02 * np.abs(u) + 0.01 * s - 0.005 * np.exp(-((np.abs(u) - 0.9) / 0.2) ** 2)
    z[60:64, 70:75] = np.nan  # a hole in the surface
    _write(d / "surface.tif", {"z_m": z}, dtype="float64", nodata=-9999.0)
    lane = np.abs(u) < 3.6
    nan = np.where(lane, 1.0, np.nan)
    heading = np.where(u >= 0, 1.0, -1.0)
    _write(d / "operating.tif", {
        "heading_x": nan * tx * heading, "heading_y": nan * ty * heading,
        "curvature_1_m": nan * np.where(u >= 0, 1 / 300.0, -1 / 300.0), "speed_kmh": nan * 95.0,
        "lane_index": nan, "direction": nan * heading, "segment_id": nan, "surface_code": nan, "station_m": nan * s})
    _write(d / "mpd_mm.tif", {"mpd_mm": 0.6 + 0.2 * np.sin(x / 3.0)}, nodata=-9999.0)
    for name, scale in (("light", 0.4), ("heavy", 2.5)):
        _write(d / f"wft_{name}.tif", {"wft_mm": scale * (1.0 + 0.5 * np.cos(y / 2.0)) * (np.abs(u) / 3.6)},
               nodata=-9999.0)
    p_heavy = 0.004 + 0.002 * np.cos(y / 9.0)
    _write(d / "rain_classes.tif", {"p_dry": 0.9 - p_heavy, "p_light": np.full((NROW, NCOL), 0.1),
                                    "p_heavy": p_heavy})
    (d / "fleet.csv").write_text(
        "class,share,tire_pressure_kpa,tread_depth_mm,speed_factor,eta_x,eta_y,alpha,beta\n"
        "car,0.85,207,7.0,1.0,1.0,1.0,0.2,-5\nbald,0.15,180,1.2,1.05,0.9,0.85,0.2,-5\n")
    assert main(["fleet", str(d / "fleet.csv"), "-o", str(d / "fleet.json")]) == 0
    return d


def _inputs(site: Path) -> PotentialInputs:
    return PotentialInputs(
        operating=site / "operating.tif", surface=site / "surface.tif", mpd=site / "mpd_mm.tif",
        wft_classes=[WftClass("dry", None), WftClass("light", site / "wft_light.tif", 1.0),
                     WftClass("heavy", site / "wft_heavy.tif", 0.9)],
        fleet=load_fleet_json(site / "fleet.json"), surface_types={1: SurfaceType(1, 0.35, 0.85, "DGAC")},
        scenarios=[Scenario("cornering", 0.0), Scenario("braking", 0.3)], speed_quantiles=3)


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _pixels(path: Path) -> np.ndarray:
    with rasterio.open(path) as src:
        return src.read()


@pytest.fixture(scope="module")
def reference(site):
    """potential.tif's bands on the whole grid as one numpy block: no tiles, no Dask."""
    inputs = _inputs(site)
    grid = check_inputs(inputs)
    n = len(potential_band_names(["cornering", "braking"], ["car", "bald"], ["dry", "light", "heavy"]))
    values, cells, _ = potential_tile(inputs, grid, n, Tile(0, 0, NROW, 0, NCOL))
    assert cells > 3000  # the road holds a good share of the grid
    return values


def test_plan_tiles_cover_the_grid_exactly_once():
    count = np.zeros((37, 53), dtype=int)
    for row in plan_tiles(37, 53, block_rows=16, tile_cols=10):
        assert len({t.r0 for t in row}) == 1 and sum(t.nc for t in row) == 53
        for t in row:
            count[t.r0:t.r0 + t.nr, t.c0:t.c0 + t.nc] += 1
    assert np.all(count == 1)
    assert [len(r) for r in plan_tiles(37, 53, block_rows=16, tile_cols=0)] == [1, 1, 1]
    with pytest.raises(InvalidArgumentError):
        plan_tiles(37, 53, block_rows=0)


def test_tile_columns_widen_short_blocks_to_whole_multiples():
    # brute force: the smallest multiple of tile_cols holding min_cells cells, or 0 (full width)
    for tile_cols, rows, width, cells in [(512, 16, 64000, 1 << 17), (512, 256, 2449, 1 << 17), (10, 3, 200, 95),
                                          (7, 16, 53, 1), (512, 16, 4000, 1 << 17), (0, 16, 64000, 1 << 17)]:
        want = 0
        if tile_cols:
            want = next(k * tile_cols for k in range(1, 10 ** 6) if k * tile_cols * rows >= cells)
            want = 0 if want >= width else want
        assert blocks.tile_columns(tile_cols, rows, width, min_cells=cells) == want
    assert blocks.tile_columns(512, 16, 64000) == 8192  # the 16 km straight corridor's potential blocks
    assert blocks.tile_columns(512, 256, 2449) == 512  # the demo's: unchanged


CHUNKINGS = [(16, 0, 1), (16, 32, 1), (32, 50, 2), (48, 17, 2), (256, 0, 2)]  # block rows, tile columns, threads


@pytest.mark.parametrize("block_rows,tile_cols,workers", CHUNKINGS)
def test_potential_tiles_equal_the_untiled_numpy_block(site, reference, tmp_path, block_rows, tile_cols, workers):
    out = tmp_path / "potential.tif"
    potential_raster(out, _inputs(site), block_rows=block_rows, tile_cols=tile_cols, workers=workers)
    got = _pixels(out)
    assert got.dtype == np.float32 and got.shape == reference.shape
    assert got.tobytes() == reference.tobytes()  # bit-identical, NaN included
    check_file(out, POTENTIAL)


def test_potential_file_bytes_do_not_follow_the_tiles_or_threads(site, tmp_path):
    digests = set()
    for i, (block_rows, tile_cols, workers, widen) in enumerate([(32, 0, 1, 0), (32, 24, 2, 0), (32, 100, 1, 0),
                                                                  (16, 8, 2, 16 * 40)]):
        out = tmp_path / f"p{i}.tif"
        potential_raster(out, _inputs(site), block_rows=block_rows, tile_cols=tile_cols, workers=workers,
                         min_tile_cells=widen)  # the last: tiles of 8 columns widened to 40
        digests.add(_sha(out))
    assert len(digests) == 1


def test_skipped_tiles_are_exactly_the_tiles_without_a_lane_cell(site, reference, caplog):
    tiles = [t for row in plan_tiles(NROW, NCOL, block_rows=16, tile_cols=16) for t in row]
    keep = blocks.occupied(site / "operating.tif", "speed_kmh", tiles)
    with rasterio.open(site / "operating.tif") as src:
        speed = src.read(4)
    assert 0 < sum(keep) < len(tiles)  # the diagonal leaves whole tiles off the road
    for t, k in zip(tiles, keep):
        window = (slice(t.r0, t.r0 + t.nr), slice(t.c0, t.c0 + t.nc))
        assert k == bool(np.isfinite(speed[window]).any())
        if not k:  # the untiled reference has nothing there either
            assert np.isnan(reference[(slice(None),) + window]).all()


def test_dask_array_of_the_tiles_equals_the_numpy_block(site, reference):
    inputs = _inputs(site)
    grid = check_inputs(inputs)
    n = reference.shape[0]
    task = partial(potential_tile, inputs, grid, n)
    arr = blocks.tile_dask_array(lambda t: task(t)[0], plan_tiles(NROW, NCOL, block_rows=40, tile_cols=33),
                                 bands=n, dtype=np.float32)
    assert arr.chunks[1] == (40, 40, 40, 30) and arr.chunks[2] == (33, 33, 33, 33, 33, 5)
    assert arr.compute(scheduler="threads").tobytes() == reference.tobytes()


def test_tile_tasks_are_picklable_and_open_their_files_by_path(site, reference):
    inputs = _inputs(site)
    grid = check_inputs(inputs)
    task = partial(potential_tile, inputs, grid, reference.shape[0])
    again = pickle.loads(pickle.dumps(task))
    tile = Tile(0, 32, 16, 48, 40)
    values, _, _ = again(tile)
    assert values.tobytes() == reference[:, 32:48, 48:88].tobytes()


def _risk(site, potential, out_dir: Path, **kw) -> dict:
    return risk_raster(out_dir / "risk.tif", out_dir / "risk.json", potential=potential,
                       rain_classes=site / "rain_classes.tif", worst_cells=4, **kw)


def test_risk_bytes_and_summary_do_not_follow_the_tiles(site, tmp_path):
    potential = tmp_path / "potential.tif"
    potential_raster(potential, _inputs(site), block_rows=16, tile_cols=0)
    runs = []
    for i, (block_rows, tile_cols, workers) in enumerate([(256, 0, 1), (16, 24, 2), (48, 50, 1)]):
        d = tmp_path / f"r{i}"
        d.mkdir()
        summary = _risk(site, potential, d, block_rows=block_rows, tile_cols=tile_cols, workers=workers)
        runs.append((_sha(d / "risk.tif"), {k: v for k, v in summary.items() if k != "wall_s"}))
        check_file(d / "risk.tif", RISK)
    assert len({r[0] for r in runs}) == 1
    # exact sums and (row, col)-ordered ties: the JSON does not follow the tiles either
    assert runs[0][1] == runs[1][1] == runs[2][1]
    # and the H_R band is Eq. 14 by brute force over the untiled stacks
    hp, pw = _pixels(potential).astype(np.float64), _pixels(site / "rain_classes.tif").astype(np.float64)
    with rasterio.open(potential) as src:
        names = list(src.descriptions)
    share = {"car": 0.85, "bald": 0.15}
    expected = sum(hp[names.index(f"hp__cornering__{v}__{w}")] * share[v] * (pw[k] / pw.sum(axis=0))
                   for v in share for k, w in enumerate(("dry", "light", "heavy")))
    got = _pixels(tmp_path / "r0" / "risk.tif")[0]
    assert np.array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got[np.isfinite(got)], expected[np.isfinite(expected)], rtol=2e-6, atol=1e-9)


@pytest.mark.slow  # each process worker imports and compiles the numba kernels (~1 min on 2 loaded cores)
def test_a_local_cluster_of_two_processes_writes_the_same_bytes_as_threads(site, tmp_path):
    """The potential and risk stages through a real dask.distributed LocalCluster (2 process workers)."""
    pytest.importorskip("distributed")
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    potential_raster(a / "potential.tif", _inputs(site), block_rows=32, tile_cols=40, workers=2)
    cluster = Scheduler("local-cluster", workers=2, memory_limit="1GB")
    potential_raster(b / "potential.tif", _inputs(site), block_rows=32, tile_cols=40, scheduler=cluster)
    assert _sha(a / "potential.tif") == _sha(b / "potential.tif")
    sa = _risk(site, a / "potential.tif", a, block_rows=32, tile_cols=40, workers=2)
    sb = _risk(site, b / "potential.tif", b, block_rows=32, tile_cols=40, scheduler=cluster)
    assert _sha(a / "risk.tif") == _sha(b / "risk.tif")
    assert sa["hydroplaning_risk"] == sb["hydroplaning_risk"] and sa["worst_cells"] == sb["worst_cells"]


def test_parse_scheduler():
    assert parse_scheduler(None) == Scheduler("threads", 1, "auto")
    assert parse_scheduler("local-cluster", workers=3, memory_limit="2GB") == Scheduler("local-cluster", 3, "2GB")
    assert parse_scheduler("tcp://10.0.0.5:8786").address == "tcp://10.0.0.5:8786"
    for bad in ("thread", "tcp://", "local_cluster"):
        with pytest.raises(InvalidArgumentError, match="scheduler"):
            parse_scheduler(bad)
    for bad in ("lots", "-1GB", "0"):
        with pytest.raises(InvalidArgumentError, match="memory-limit"):
            parse_scheduler("local-cluster", memory_limit=bad)


def test_progress_is_logged_while_a_tile_runs(caplog):
    """A tile that does not finish until a progress line has been logged: the line comes from the timer."""
    seen = threading.Event()

    class Flag(logging.Handler):
        def emit(self, record):
            if "tiles" in record.getMessage():
                seen.set()

    handler = Flag()
    blocks.log.addHandler(handler)
    try:
        def slow(tile):
            assert seen.wait(30), "no progress line while the tile ran"
            return tile.r0

        with caplog.at_level(logging.INFO, logger=blocks.log.name), TileRunner() as runner:
            with blocks.Progress("test", 2, interval_s=0.01) as progress:
                for r in runner.ordered(slow, [Tile(0, 0, 1, 0, 1), Tile(1, 1, 1, 0, 1)]):
                    progress.advance()
        lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("test:")]
        assert len(lines) >= 2  # one from the timer at least, and the closing line
        assert lines[-1].startswith("test: 2/2 tiles (100 %)") and lines[-1].endswith("done")
    finally:
        blocks.log.removeHandler(handler)


def test_progress_line_gives_an_eta_from_the_rate():
    p = blocks.Progress("x", 10)
    p._t0 -= 20.0  # 20 s elapsed
    p.advance(4)
    line = p.line()
    assert line.startswith("x: 4/10 tiles (40 %)") and "ETA 30 s" in line  # 20 s per 4 tiles -> 6 more take 30 s


def test_cli_refuses_an_unknown_scheduler_in_one_line(site, tmp_path, capfd):
    code = main(["risk", "--potential", str(tmp_path / "none.tif"), "--rain-classes", str(site / "rain_classes.tif"),
                 "-o", str(tmp_path / "r.tif"), "--json", str(tmp_path / "r.json"), "--scheduler", "threadz"])
    err = capfd.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--scheduler 'threadz'" in err[0]
    assert not (tmp_path / "r.tif").exists()


def test_risk_refuses_inputs_other_than_those_potential_recorded(site, tmp_path, capfd):
    potential = tmp_path / "potential.tif"
    potential_raster(potential, _inputs(site), block_rows=64, tile_cols=0)
    other = tmp_path / "operating_other.tif"
    other.write_bytes((site / "operating.tif").read_bytes())
    base = ["risk", "--potential", str(potential), "--rain-classes", str(site / "rain_classes.tif"),
            "-o", str(tmp_path / "r.tif"), "--json", str(tmp_path / "r.json")]
    assert main(base + ["--operating", str(other)]) == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "operating raster" in err[0] and "operating_other.tif" in err[0]
    assert not (tmp_path / "r.tif").exists()
    assert main(base + ["--wft", "light", str(site / "wft_light.tif")]) == 2  # a class left out
    assert "--wft" in capfd.readouterr().err
    ok = base + ["--operating", str(site / "operating.tif"), "--surface", str(site / "surface.tif"), "--mpd",
                 str(site / "mpd_mm.tif"), "--wft", "light", str(site / "wft_light.tif"), "--wft", "heavy",
                 str(site / "wft_heavy.tif")]
    assert main(ok) == 0
    assert json.loads((tmp_path / "r.json").read_text())["cells"] > 0


# --- BlockWriter: whole blocks, once each, bytes independent of the tiling and the cache ---------

BW_ROWS, BW_COLS, BW_BANDS = 300, 700, 5


def _block_writer_file(path, blocks_plan, keep, data, cache_bytes, order="C"):
    """Write *data* through a BlockWriter over *blocks_plan* (tiles not kept are put as None); with
    *order* "F" the tiles are put column by column."""
    from hydrorisk_gis.io.rasters import GridSpec
    from hydrorisk_gis.ops.potential import stage_profile

    grid = GridSpec(transform=TRANSFORM, crs=CRS_UTM, width=BW_COLS, height=BW_ROWS)
    with rasterio.Env(GDAL_CACHEMAX=cache_bytes):
        with rasterio.open(path, "w", **stage_profile(grid, BW_BANDS)) as dst:
            assert dst.block_shapes[0] == (256, 256)  # tiled: a block row spans the rows of several row blocks
            out = blocks.BlockWriter(dst, dtype=np.float32, order=order)
            flat = list(zip([t for row in blocks_plan for t in row], keep))
            if order == "F":
                flat.sort(key=lambda tk: (tk[0].c0, tk[0].r0))
            for t, k in flat:
                out.put(t, data[:, t.r0:t.r0 + t.nr, t.c0:t.c0 + t.nc] if k else None)
            out.close()
    return out.written


def test_block_writer_bytes_follow_neither_tiles_nor_cache(tmp_path):
    rng = np.random.default_rng(7)
    data = rng.random((BW_BANDS, BW_ROWS, BW_COLS), dtype=np.float32)
    data[:, :, 256:512] = np.nan  # one column of blocks with no value: left out of the file (sparse)
    # the whole array in one write, the cache large enough for everything: the plain GDAL reference
    from hydrorisk_gis.io.rasters import GridSpec
    from hydrorisk_gis.ops.potential import stage_profile

    ref = tmp_path / "ref.tif"
    grid = GridSpec(transform=TRANSFORM, crs=CRS_UTM, width=BW_COLS, height=BW_ROWS)
    with rasterio.Env(GDAL_CACHEMAX=1 << 30), rasterio.open(ref, "w", **stage_profile(grid, BW_BANDS)) as dst:
        dst.write(data)
    shas = set()
    for i, (block_rows, tile_cols, cache) in enumerate([(256, 256, 1 << 30), (256, 0, 1 << 14), (48, 50, 1 << 14),
                                                        (16, 512, 1 << 30), (300, 77, 1 << 14)]):
        plan = plan_tiles(BW_ROWS, BW_COLS, block_rows=block_rows, tile_cols=tile_cols)
        flat = [t for row in plan for t in row]
        # skip the tiles that hold no value, as the stages do
        keep = [bool(np.isfinite(data[:, t.r0:t.r0 + t.nr, t.c0:t.c0 + t.nc]).any()) for t in flat]
        path = tmp_path / f"bw{i}.tif"
        written = _block_writer_file(path, plan, keep, data, cache)
        assert written <= 6  # 2 block rows × 3 block columns; the all-NaN column may be put as values
        got = _pixels(path)
        assert got.tobytes() == data.tobytes()  # every cell once, NaN included
        shas.add(_sha(path))
    assert shas == {_sha(ref)}  # same bytes for every tiling and a 16 KiB cache (blocks evicted while written)
    with rasterio.open(ref) as src:  # the NaN block column takes no disk
        offsets = [src.get_tag_item(f"BLOCK_OFFSET_{x}_0", "TIFF", bidx=1) for x in range(3)]
    assert offsets[0] and offsets[2] and not offsets[1]


def test_block_writer_refuses_a_wrong_shape_and_an_unfinished_file(tmp_path):
    from hydrorisk_gis.io.rasters import GridSpec
    from hydrorisk_gis.ops.potential import stage_profile

    grid = GridSpec(transform=TRANSFORM, crs=CRS_UTM, width=BW_COLS, height=BW_ROWS)
    with rasterio.open(tmp_path / "x.tif", "w", **stage_profile(grid, 2)) as dst:
        out = blocks.BlockWriter(dst, dtype=np.float32)
        with pytest.raises(InvalidArgumentError, match="shape"):
            out.put(Tile(0, 0, 10, 0, 10), np.zeros((2, 10, 11), np.float32))
        out.put(Tile(0, 0, 256, 0, 256), np.zeros((2, 256, 256), np.float32))
        with pytest.raises(RuntimeError, match="never completed"):
            out.close()


def test_stage_tiles_bound_the_tile_not_the_row_block():
    # brute force over the rule: rows as asked (at most a block row and the height); columns the widened multiple, cut
    # to the largest multiple of the unit within the budget, never below one unit
    for height, width, block_rows, tile_cols, per_cell, budget, min_cells in [
            (120, 64000, 256, 512, 98, 1 << 24, 1 << 17), (1000, 3000, 256, 0, 120, 1 << 26, 0),
            (1000, 3000, 256, 0, 4000, 1 << 20, 0), (50, 400, 16, 24, 3, 10 ** 9, 0), (50, 400, 16, 24, 3, 1000, 0),
            (2000, 900, 512, 512, 10, 1 << 24, 0)]:
        rows = min(block_rows, 256, height)  # at most one 256-row block row of the output
        cols = blocks.tile_columns(tile_cols, rows, width, min_cells=min_cells) or width
        unit = tile_cols or 256
        while cols * rows * per_cell > budget and cols > unit:
            cols = (cols - 1) // unit * unit
        plan = blocks.stage_tiles(height, width, block_rows=block_rows, tile_cols=tile_cols,
                                  values_per_cell=per_cell, max_values=budget, min_cells=min_cells)
        assert {t.nr for row in plan for t in row[:1]} <= {rows, height % rows}
        assert plan[0][0].nc == min(cols, width)
        assert sum(t.nr * t.nc for row in plan for t in row) == height * width


def test_with_blocks_finds_the_tiles_meeting_a_block_with_a_value(tmp_path):
    rng = np.random.default_rng(3)
    data = np.full((BW_BANDS, BW_ROWS, BW_COLS), np.nan, dtype=np.float32)
    data[:, 10:20, 600:610] = rng.random((BW_BANDS, 10, 10))  # one value patch: block (0, 2) only
    data[:, 290:295, 5:9] = 1.0  # and block (1, 0)
    plan = plan_tiles(BW_ROWS, BW_COLS, block_rows=100, tile_cols=130)
    flat = [t for row in plan for t in row]
    path = tmp_path / "sparse.tif"
    _block_writer_file(path, plan, [True] * len(flat), data, 1 << 30)
    got = blocks.with_blocks(path, flat)
    # brute force: a tile is kept iff one of the 256-cell blocks it overlaps holds a finite value
    finite_blocks = {(by, bx) for by in range(2) for bx in range(3)
                     if np.isfinite(data[:, by * 256:(by + 1) * 256, bx * 256:(bx + 1) * 256]).any()}
    want = [any((by, bx) in finite_blocks for by in range(t.r0 // 256, (t.r0 + t.nr - 1) // 256 + 1)
                for bx in range(t.c0 // 256, (t.c0 + t.nc - 1) // 256 + 1)) for t in flat]
    assert finite_blocks == {(0, 2), (1, 0)}
    assert got == want and any(want) and not all(want)


def test_hr_split_narrowed_to_lane_tiles_equals_the_whole_grid(site, tmp_path):
    """report.split reads only the windows' columns that meet a lane tile: on the diagonal road, with
    16-cell tiles, most windows are cut and some are skipped, and every sum is the same to the bit."""
    from hydrorisk_gis.report.split import block_windows, wft_class_split_means

    potential = tmp_path / "potential.tif"
    potential_raster(potential, _inputs(site), block_rows=32, tile_cols=0)
    with rasterio.open(site / "operating.tif") as src:
        speed = src.read(4)
    lanes = [t for row in plan_tiles(NROW, NCOL, block_rows=16, tile_cols=16) for t in row
             if np.isfinite(speed[t.r0:t.r0 + t.nr, t.c0:t.c0 + t.nc]).any()]
    assert 0 < len(lanes) < 0.8 * (-(-NROW // 16)) * (-(-NCOL // 16))  # the diagonal leaves tiles out
    shares = {"car": 0.85, "bald": 0.15}
    kw = dict(shares=shares, scenario="cornering", block_values=3000)
    whole = wft_class_split_means(potential, site / "rain_classes.tif", **kw)
    tiled = wft_class_split_means(potential, site / "rain_classes.tif", tiles=lanes, **kw)
    with rasterio.open(potential) as src:
        windows = list(block_windows(src, 3 * 2 + 3 + 3, 3000))
    assert len(windows) > 4  # several windows, so the narrowing is exercised
    assert tiled["cells"] == whole["cells"] > 1000
    np.testing.assert_array_equal(tiled["means"], whole["means"])
    # and the means are Eq. 14's terms by brute force: their sum over classes and mechanisms is the mean H_R
    hr = _risk(site, potential, tmp_path, block_rows=256, tile_cols=0)["hydroplaning_risk"]["cornering"]["mean"]
    assert float(np.sum(whole["means"])) == pytest.approx(hr, rel=1e-9)


def test_block_writer_column_major_bytes_follow_neither_tiles_nor_cache(tmp_path):
    rng = np.random.default_rng(11)
    data = rng.random((BW_BANDS, BW_ROWS, BW_COLS), dtype=np.float32)
    shas = set()
    for i, (block_rows, tile_cols, cache) in enumerate([(256, 256, 1 << 30), (48, 50, 1 << 14), (100, 700, 1 << 14)]):
        plan = plan_tiles(BW_ROWS, BW_COLS, block_rows=block_rows, tile_cols=tile_cols)
        path = tmp_path / f"f{i}.tif"
        _block_writer_file(path, plan, [True] * sum(map(len, plan)), data, cache, order="F")
        assert _pixels(path).tobytes() == data.tobytes()
        shas.add(_sha(path))
    assert len(shas) == 1
