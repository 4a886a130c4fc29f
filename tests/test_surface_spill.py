"""The surface stage bins the scan points by tile on disk (issue 11: memory follows a tile, not the scan).

References that do not come from the spill code: a brute-force selection over all the points
(cells of the window, tiles kept, file order within a tile, tiles in key order), the stage run
with that brute-force take held in memory, and the same stage reading the LAZ in one chunk.
"""

from __future__ import annotations

import json
import os

import laspy
import numpy as np
import pyproj
import pytest

from conftest import write_geotiff
from hydrorisk_gis.demo.scan import write_points
from hydrorisk_gis.io.atomic import host_name
from hydrorisk_gis.io.grid import working_grid
from hydrorisk_gis.ops import surface_run
from hydrorisk_gis.ops.surface_run import SpilledPoints, footprint_tile_keys, median_of_histogram, run_surface

E0, N0 = 500_000.0, 3_000_000.0
LENGTH_M = 40.0
OUTPUTS = ("surface.tif", "mpd_mm.tif", "coverage.tif", "rut_depth_mm.tif")


def _tile_of(x, y, grid, tile):
    """(row, col, tile key) of points by the grid's affine rule, written out (key -1 off the grid)."""
    t = grid.transform
    col = np.floor((x - t.c) / t.a).astype(np.int64)
    row = np.floor((y - t.f) / t.e).astype(np.int64)
    on = (col >= 0) & (col < grid.width) & (row >= 0) & (row < grid.height)
    ntc = -(-grid.width // tile)
    return row, col, np.where(on, (row // tile) * ntc + col // tile, -1)


def _brute_take(x, y, z, grid, tile, keys, r0, c0, nr, nc):
    """Points of the window whose tile is kept (all with *keys* None): tiles in key order, file
    order within a tile."""
    row, col, key = _tile_of(x, y, grid, tile)
    sel = (row >= r0) & (row < r0 + nr) & (col >= c0) & (col < c0 + nc)
    sel = np.flatnonzero(sel if keys is None else sel & np.isin(key, keys))
    sel = sel[np.argsort(key[sel], kind="stable")]
    return x[sel], y[sel], z[sel]


def test_spilled_take_equals_brute_force(tmp_path):
    """Random points (some off the grid, some on cell edges, in random chunks) and random windows."""
    rng = np.random.default_rng(5)
    grid = working_grid((E0, N0, E0 + 50, N0 + 40), crs="EPSG:26917", resolution_m=0.25)  # 200 x 160 cells
    tile = 32  # 7 x 5 tiles, the last ones partial
    n = 60_000
    x = rng.uniform(E0 - 2, E0 + 52, n)
    y = rng.uniform(N0 - 2, N0 + 42, n)
    x[:500] = E0 + 0.25 * rng.integers(0, 200, 500)  # exactly on cell edges
    y[500:1000] = N0 + 0.25 * rng.integers(0, 160, 500)
    z = rng.normal(10.0, 0.5, n)
    ntc, ntr = -(-grid.width // tile), -(-grid.height // tile)
    keys = np.sort(rng.choice(ntc * ntr, size=20, replace=False))  # 20 of the 35 tiles kept
    spill = SpilledPoints(tmp_path, grid, tile, keys)
    cuts = np.sort(rng.choice(n, size=7, replace=False))
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, n]):
        spill.add(x[a:b], y[a:b], z[a:b])
    _, _, key = _tile_of(x, y, grid, tile)
    kept = np.isin(key, keys)
    assert spill.points == kept.sum() > 0
    files = sorted(tmp_path.iterdir())
    assert {int(f.stem) for f in files} <= set(keys.tolist())
    assert sum(f.stat().st_size for f in files) == 24 * kept.sum()  # three float64 a point, nothing else
    for _ in range(40):
        nr, nc = rng.integers(1, 3 * tile + 1, 2)
        r0, c0 = rng.integers(0, grid.height - min(nr, grid.height) + 1), rng.integers(0, grid.width - nc + 1)
        nr = min(nr, grid.height - r0)
        got = spill.take(r0, c0, nr, nc)
        want = _brute_take(x, y, z, grid, tile, keys, r0, c0, nr, nc)
        for g, w in zip(got, want):
            assert g.dtype == np.float64 and np.array_equal(g.view(np.uint64), w.view(np.uint64))


def test_footprint_tile_keys_are_the_tiles_the_halos_touch():
    """Brute force: mark every cell of every window grown by the halo, list the tiles marked."""
    grid = working_grid((E0, N0, E0 + 50, N0 + 40), crs="EPSG:26917", resolution_m=0.25)
    tile, halo = 32, 20
    windows = [(0, 0, 32, 32), (64, 96, 32, 32), (128, 192, 32, 8), (32, 160, 32, 32)]
    marked = np.zeros(grid.shape, dtype=bool)
    for r0, c0, nr, nc in windows:
        marked[max(0, r0 - halo):r0 + nr + halo, max(0, c0 - halo):c0 + nc + halo] = True
    rows, cols = np.nonzero(marked)
    want = np.unique((rows // tile) * (-(-grid.width // tile)) + cols // tile)
    assert np.array_equal(footprint_tile_keys(windows, grid, tile, halo), want)


def test_median_of_histogram_equals_numpy_median():
    """Points per cell kept as a histogram: the median is numpy's, odd and even counts, ties, one value."""
    from hydrorisk_gis.ops.surface_run import _add_histogram

    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 4, 7, 10, 1001, 5000):
        values = rng.integers(1, rng.integers(2, 60), n)
        hist = np.zeros(0, dtype=np.int64)
        for part in np.array_split(values, 3):
            hist = _add_histogram(hist, part)
        assert np.array_equal(hist, np.bincount(values))
        assert median_of_histogram(hist) == float(np.median(values))
    assert median_of_histogram(_add_histogram(np.zeros(0, dtype=np.int64), [3, 4])) == 3.5


def test_offset_from_differences_equals_offset_from_heights():
    """The stage keeps DEM - scan per cell; the offset's median and MAD are those of the heights."""
    from hydrorisk_gis.ops.surface import measure_offset

    rng = np.random.default_rng(4)
    dem = rng.normal(12.0, 3.0, 10_001)
    scan = dem - rng.normal(0.03, 0.01, dem.size)
    dem[::97] = np.nan
    scan[::89] = np.nan
    sel = np.isfinite(dem) & np.isfinite(scan)
    want = measure_offset(dem, scan, np.ones(dem.size, dtype=bool), warn_m=0.02).as_dict()
    got = measure_offset((dem - scan)[sel], np.float64(0.0), np.True_, warn_m=0.02).as_dict()
    assert got == want and want["exceeds_threshold"]


@pytest.fixture
def site(tmp_path):
    """DEM, a 45-degree centreline, a LAZ of a 6 m strip along it with a dense patch that meets the
    1 mm ISO 13473-1 spacing (MPD from the points, bins holding several points) across a tile edge,
    and points far off the road."""
    import geopandas as gpd
    from rasterio.transform import Affine
    from shapely.geometry import LineString

    rng = np.random.default_rng(23)
    tr = Affine(1.0, 0.0, E0 - 20, 0.0, -1.0, N0 + LENGTH_M + 20)
    cols, rows = np.meshgrid(np.arange(LENGTH_M + 40) + 0.5, np.arange(LENGTH_M + 40) + 0.5)
    xs, ys = tr * (cols, rows)
    dem = write_geotiff(tmp_path / "dem.tif", 10.0 + 0.02 * (xs - E0) + rng.normal(0, 0.01, xs.shape),
                        transform=tr, dtype="float64")
    n = 40_000
    along = rng.uniform(0, LENGTH_M * np.sqrt(2), n)
    across = rng.uniform(-3.0, 3.0, n)
    x = E0 + (along - across) / np.sqrt(2)
    y = N0 + (along + across) / np.sqrt(2)
    # dense profiles: 0.3 mm apart with jitter (3 or 4 points a 1 mm bin, whose mean then depends on
    # their order), 8 lines per cell row, 1 m x 0.5 m at the centre of the road, across the edge of
    # the 8 m tiles at x = E0 + 24 - 3 m (grid west edge E0 - 3)
    px = np.arange(E0 + 20.5, E0 + 21.5, 0.0003)
    lines_y = N0 + 20.75 + np.arange(16) * 0.031
    dx = np.concatenate([px + rng.uniform(0, 0.0002, px.size) for _ in lines_y])
    dy = np.repeat(lines_y, px.size)
    far_x, far_y = rng.uniform(E0 + 30, E0 + 48, 3000), rng.uniform(N0 - 2, N0 + 8, 3000)  # off the footprint
    x, y = np.concatenate([x, dx, far_x]), np.concatenate([y, dy, far_y])
    z = 10.0 + 0.02 * (x - E0) + 0.0008 * np.sin(x * 9000.0) + rng.normal(0, 0.0005, x.size)
    order = rng.permutation(x.size)  # file order mixes the tiles
    scan = write_points(tmp_path / "scan.laz", x[order], y[order], z[order], origin_xy=(E0, N0),
                        crs=pyproj.CRS.from_epsg(26917), scale_m=0.0001)
    net = tmp_path / "line.gpkg"
    gpd.GeoDataFrame({"ROADWAY_ID": ["1"], "SPEED_MPH": [45], "LANES": [2], "LANE_WIDTH_FT": [10.0],
                      "SHLD_WIDTH_FT": [3.0], "ONEWAY": ["N"], "AADT": [9000], "SURF_TYPE": ["DGAC"]},
                     geometry=[LineString([(E0, N0), (E0 + LENGTH_M, N0 + LENGTH_M)])],
                     crs="EPSG:26917").to_file(net)
    return dem, scan, net


def _run(site, out, **kw):
    """The road run: footprint 1.5 m around the line, 8 m tiles whose corners lie 1.77 m off the
    line (50.5 m = 6 x 8 m + 2.5 m from the west edge to the north edge), so that a tile off the
    footprint holds scan points (3 m across) that the rut profiles (2 m across) of its neighbours read."""
    dem, scan, net = site
    args = dict(dem_paths=[dem], scan_paths=[scan], grid_crs="EPSG:26917", resolution_m=0.25,
                bounds=(E0 - 5.0, N0 - 5.0, E0 + 45.0, N0 + 45.5), network=net, buffer_m=1.5, footprint_half_width_m=0.0, rut_half_width_m=2.0, seam_cells=4,
                footprint="road", tile_cells=32, outdir=out)
    args.update(kw)
    return run_surface(**args)


def _same_outputs(a, b):
    for name in OUTPUTS:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ja, jb = (json.loads((d / "surface.json").read_text()) for d in (a, b))
    for j in (ja, jb):
        j.pop("elapsed_s")
        j.pop("outputs")
    assert ja == jb


class _InMemory:
    """The simple way: every point on the grid held, a window's points picked by :func:`_brute_take`."""

    def __init__(self, folder, grid, tile, keys):
        self.grid, self.tile, self.keys, self.points = grid, tile, None, 0
        self.parts = []

    def add(self, x, y, z):
        self.parts.append((np.array(x), np.array(y), np.array(z)))

    def take(self, r0, c0, nr, nc):
        x, y, z = (np.concatenate([p[i] for p in self.parts]) for i in range(3))
        return _brute_take(x, y, z, self.grid, self.tile, self.keys, r0, c0, nr, nc)


def test_stage_with_spill_equals_the_in_memory_take(site, tmp_path, monkeypatch):
    """All four rasters byte-identical, the summary equal; MPD does come from the dense patch's profiles."""
    spilled = _run(site, tmp_path / "spill")
    assert spilled["mpd"]["scan_profiles"] > 0 and spilled["mpd"]["cells_by_source"]["scan"] > 4
    las = laspy.read(site[1])
    w, s, e, n = spilled["grid"]["bounds"]
    x, y = np.asarray(las.x), np.asarray(las.y)
    assert spilled["scan"]["points_read"] == spilled["scan"]["points_selected"] == len(las)
    assert spilled["scan"]["points_on_grid"] == ((x >= w) & (x < e) & (y > s) & (y <= n)).sum() < len(las)
    monkeypatch.setattr(surface_run, "SpilledPoints", _InMemory)
    _run(site, tmp_path / "memory")
    _same_outputs(tmp_path / "spill", tmp_path / "memory")


def test_laz_in_many_chunks_equals_one_chunk(site, tmp_path, monkeypatch):
    """The LAZ read 3 000 points at a time (tens of chunks, each spread over many tiles) gives the same bytes."""
    from hydrorisk_gis.io import pointcloud

    calls = []
    add = SpilledPoints.add
    monkeypatch.setattr(SpilledPoints, "add", lambda self, x, y, z: (calls.append(x.size), add(self, x, y, z)))
    _run(site, tmp_path / "one")
    assert len(calls) == 1
    monkeypatch.setattr(pointcloud, "CHUNK_POINTS", 3_000)
    calls.clear()
    _run(site, tmp_path / "many")
    assert len(calls) > 20
    _same_outputs(tmp_path / "one", tmp_path / "many")


def test_spill_folder_removed_on_success_and_on_error(site, tmp_path, monkeypatch):
    """The folder of the spill files is gone after a run, after an error past the binning and after
    one during it; an error leaves no output either."""
    from rasterio.transform import from_origin

    from hydrorisk_gis.errors import GridMismatchError

    seen = []
    add = SpilledPoints.add

    def watch(self, x, y, z):
        seen.append(self.folder)
        add(self, x, y, z)

    monkeypatch.setattr(SpilledPoints, "add", watch)
    out = tmp_path / "ok"
    _run(site, out)
    assert seen and seen[0].parent == out and not seen[0].exists()
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS + ("surface.json",))

    # a DEM that holds no height on the footprint: the error comes after the tiles were computed
    far = write_geotiff(tmp_path / "far.tif", np.ones((10, 10)), transform=from_origin(E0 + 1000, N0 + 1000, 1, 1))
    out = tmp_path / "no_dem"
    seen.clear()
    with pytest.raises(GridMismatchError):
        _run(site, out, dem_paths=[far])
    assert seen and not seen[0].exists() and list(out.iterdir()) == []

    # a failure while the points are being binned (disk full)
    def full(self, x, y, z):
        seen.append(self.folder)
        add(self, x, y, z)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(SpilledPoints, "add", full)
    out = tmp_path / "full"
    seen.clear()
    with pytest.raises(OSError):
        _run(site, out)
    assert seen and not seen[0].exists() and list(out.iterdir()) == []


def test_a_killed_runs_spill_folder_is_removed_by_the_next_run(site, tmp_path):
    """A SIGKILLed run cannot clean up: the next run in the folder removes its spill folder."""
    import subprocess
    import sys

    from hydrorisk_gis.ops import surface_run

    out = tmp_path / "rerun"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()  # a pid that no longer runs
    stale = out / f"{surface_run.SPILL_PREFIX}{host_name()}_{dead}_x1"
    live = out / f"{surface_run.SPILL_PREFIX}{host_name()}_{os.getpid()}_x2"  # a run still going
    other = out / f"{surface_run.SPILL_PREFIX}otherhost_{dead}_x3"  # another node's: its pid means nothing here
    for folder in (stale, live, other):
        (folder / "deep").mkdir(parents=True)
        (folder / "deep" / "0.xyz").write_bytes(b"\0" * 48)
    _run(site, out)
    assert not stale.exists() and live.exists() and other.exists()
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(surface_run.SPILL_PREFIX)) == \
        sorted(OUTPUTS + ("surface.json",))
