"""Only road cells (issue 11 item 2): the stages compute the tiles of the road footprint only.

Brute force: the same stage with the footprint switched off (``footprint="bbox"``, the
whole-grid code that was the only one before) gives the reference; on every cell of the
footprint the road run must give the same bits, and nodata off it. The fixture is a
straight road at 45 degrees, the orientation whose bounding box is most wasteful.
"""

from __future__ import annotations

import json

import numpy as np
import pyproj
import pytest
import rasterio
from rasterio.transform import Affine

from conftest import write_geotiff
from hydrorisk_gis.demo.scan import write_points
from hydrorisk_gis.io.grid import Footprint, working_grid
from hydrorisk_gis.io.rasters import TileWriter

E0, N0 = 500_000.0, 3_000_000.0
LENGTH_M = 80.0  # along each axis: the road runs 113 m at 45 degrees


def plane_m(x, y):
    return 10.0 + 0.02 * (x - E0) - 0.015 * (y - N0)


@pytest.fixture
def diagonal_site(tmp_path):
    """DEM (1 m, with noise), a LAZ scan of a 6 m strip along a 45-degree centreline (a hole in it), the line."""
    import geopandas as gpd
    from shapely.geometry import LineString

    rng = np.random.default_rng(11)
    n_dem = int(LENGTH_M) + 40
    tr = Affine(1.0, 0.0, E0 - 20, 0.0, -1.0, N0 + LENGTH_M + 20)
    cols, rows = np.meshgrid(np.arange(n_dem) + 0.5, np.arange(n_dem) + 0.5)
    xs, ys = tr * (cols, rows)
    dem = write_geotiff(tmp_path / "dem.tif", plane_m(xs, ys) + 0.03 + rng.normal(0, 0.01, xs.shape),
                        transform=tr, dtype="float64")
    n = 120_000
    along = rng.uniform(0, LENGTH_M * np.sqrt(2), n)
    across = rng.uniform(-3.0, 3.0, n)
    keep = ~((np.abs(along - 60.0) < 0.6) & (np.abs(across) < 0.6))  # a small hole the fill closes
    along, across = along[keep], across[keep]
    x = E0 + along / np.sqrt(2) - across / np.sqrt(2)
    y = N0 + along / np.sqrt(2) + across / np.sqrt(2)
    z = plane_m(x, y) - 0.004 * np.exp(-((np.abs(across) - 0.9) / 0.3) ** 2) + rng.normal(0, 0.001, x.size)
    scan = write_points(tmp_path / "scan.laz", x, y, z, origin_xy=(E0, N0), crs=pyproj.CRS.from_epsg(26917))
    net = tmp_path / "centerlines.gpkg"
    gpd.GeoDataFrame({"ROADWAY_ID": ["10070000"], "SPEED_MPH": [45], "LANES": [2], "LANE_WIDTH_FT": [10.0],
                      "SHLD_WIDTH_FT": [3.0], "ONEWAY": ["N"], "AADT": [9000], "SURF_TYPE": ["DGAC"]},
                     geometry=[LineString([(E0, N0), (E0 + LENGTH_M, N0 + LENGTH_M)])],
                     crs="EPSG:26917").to_file(net)
    return dem, scan, net


def run_surface_both(site, tmp_path, **kw):
    from hydrorisk_gis.ops.surface_run import run_surface

    dem, scan, net = site
    args = dict(dem_paths=[dem], scan_paths=[scan], grid_crs="EPSG:26917", resolution_m=0.25, extent_from=net,
                network=net, buffer_m=3.0, footprint_half_width_m=2.0, rut_half_width_m=2.0, seam_cells=4)
    args.update(kw)
    out = {}
    for mode in ("bbox", "road"):
        out[mode] = run_surface(**args, footprint=mode, tile_cells=64, outdir=tmp_path / mode)
    return out


def read_all(path):
    with rasterio.open(path) as src:
        return {d: src.read(i + 1) for i, d in enumerate(src.descriptions)}, src.nodata


def test_footprint_tiles_follow_the_road_not_its_box():
    """A 45-degree road: the tiles kept are those a brute-force cell test finds, far fewer than the box's."""
    import shapely

    grid = working_grid((E0, N0, E0 + 400, N0 + 400), crs="EPSG:26917", resolution_m=0.25)
    line = shapely.LineString([(E0, N0), (E0 + 400, N0 + 400)])
    fp = Footprint(grid, [line], radius_m=5.0, tile_size=64)
    kept = fp.windows()
    # brute force: a tile is kept when any of its cell centres lies within 5 m of the line (+ the
    # tiles touched by the buffer without a cell centre in them, which may be kept too)
    centre_hits = set()
    for r0 in range(0, grid.height, 64):
        for c0 in range(0, grid.width, 64):
            xs = E0 + (c0 + np.arange(64) + 0.5) * 0.25
            ys = N0 + 400 - (r0 + np.arange(64) + 0.5) * 0.25
            X, Y = np.meshgrid(xs, ys)
            d = np.abs((X - E0) - (Y - N0)) / np.sqrt(2)  # distance to the line y - N0 = x - E0
            if (d <= 5.0).any():
                centre_hits.add((r0, c0))
    kept_set = {(r0, c0) for r0, c0, _, _ in kept}
    assert centre_hits <= kept_set
    assert len(kept_set - centre_hits) <= 2 * 25  # at most a corner tile beside each diagonal step
    assert len(kept) < 0.2 * (grid.height // 64) ** 2  # 25 x 25 tiles; the road's ~3 per tile row
    # the mask of a tile is the cell-centre rule
    r0, c0, nr, nc = kept[len(kept) // 2]
    xs = E0 + (c0 + np.arange(nc) + 0.5) * 0.25
    ys = N0 + 400 - (r0 + np.arange(nr) + 0.5) * 0.25
    X, Y = np.meshgrid(xs, ys)
    d = np.abs((X - E0) - (Y - N0)) / np.sqrt(2)
    m = fp.mask(r0, c0, nr, nc)
    clear = np.abs(d - 5.0) > 0.01  # away from the buffer's polygonal edge
    assert (m[clear] == (d[clear] <= 5.0)).all()


def test_tile_writer_sparse_blocks(tmp_path):
    """Blocks never written, and blocks of nodata only, take no disk and read as nodata."""
    grid = working_grid((E0, N0, E0 + 256, N0 + 256), crs="EPSG:26917", resolution_m=0.25)  # 1024^2, 16 blocks
    with TileWriter(tmp_path / "a.tif", ["v"], grid) as w:
        w.write(0, 0, {"v": np.ones((256, 256))})
        w.write(256, 256, {"v": np.full((256, 256), np.nan)})
    with rasterio.open(tmp_path / "a.tif") as src:
        v = src.read(1, masked=True)
        stored = [_block_stored(src, i, j) for i in range(4) for j in range(4)]
    assert v[:256, :256].filled(0).min() == 1 and v.mask[256:, :].all() and v.mask[:, 256:].all()
    assert stored[0] and sum(stored) == 1


def _block_stored(src, i, j) -> bool:
    """Whether block (i, j) of band 1 has bytes in the file (GDAL cannot size a sparse block)."""
    from rasterio.errors import RasterBlockError

    try:
        return src.block_size(1, i, j) > 0
    except RasterBlockError:
        return False


def test_surface_road_equals_bbox_on_the_footprint(diagonal_site, tmp_path):
    """Every band of every surface file: bit-identical to the whole-grid run on the footprint, nodata off it."""
    res = run_surface_both(diagonal_site, tmp_path)
    info = res["road"]["footprint"]
    assert info["mode"] == "road" and 0 < info["tiles"] < info["tiles_of_grid"]
    grid = working_grid(res["bbox"]["grid"]["bounds"], crs="EPSG:26917", resolution_m=0.25)
    fp = Footprint(grid, _lines(diagonal_site[2]), radius_m=info["radius_m"], tile_size=64)
    inside = np.zeros(grid.shape, dtype=bool)
    for r0, c0, nr, nc in fp.windows():
        inside[r0:r0 + nr, c0:c0 + nc] = fp.mask(r0, c0, nr, nc)
    assert inside.sum() == info["cells"] and 0.1 < inside.mean() < 0.25  # 113 m x 10 m of 86 m x 86 m
    for name in ("surface.tif", "mpd_mm.tif", "coverage.tif", "rut_depth_mm.tif"):
        full, nodata = read_all(tmp_path / "bbox" / name)
        road, nodata_road = read_all(tmp_path / "road" / name)
        assert nodata == nodata_road and list(full) == list(road)
        for band in full:
            a, b = full[band], road[band]
            assert np.array_equal(a[inside].view(np.uint8), b[inside].view(np.uint8)), (name, band)
            assert (b[~inside] == nodata).all(), (name, band)
    # the scan did its work on the footprint: fill, ruts, offset
    z, _ = read_all(tmp_path / "road" / "surface.tif")
    rut, _ = read_all(tmp_path / "road" / "rut_depth_mm.tif")
    cov, _ = read_all(tmp_path / "road" / "coverage.tif")
    assert (cov["scan_gap_filled"] == 1).sum() > 0 and (rut["rut_depth_mm"] > 0).sum() > 1000
    assert res["road"]["offset_dem_minus_scan"] == res["bbox"]["offset_dem_minus_scan"]  # all on the footprint
    assert res["road"]["mpd"]["cells_by_source"]["default"] == inside.sum()  # the counts are the footprint's
    assert res["road"]["scan"]["cells_measured"] == res["bbox"]["scan"]["cells_measured"]
    assert res["road"]["scan"]["cells_gap_filled"] == res["bbox"]["scan"]["cells_gap_filled"]
    assert res["road"]["rut_depth"]["max_mm"] == res["bbox"]["rut_depth"]["max_mm"]


def _lines(net):
    from hydrorisk_gis.io.network import read_centreline_geometries

    return read_centreline_geometries(net, working_crs="EPSG:26917")


def test_candidate_cells_are_the_whole_grid_rasterisation():
    """Tile-by-tile burning (all_touched or the centre rule, counts added) equals one whole-grid rasterize."""
    import shapely
    from rasterio.enums import MergeAlg
    from rasterio.features import rasterize

    from hydrorisk_gis.ops.operating import candidate_cells

    grid = working_grid((E0, N0, E0 + 150, N0 + 120), crs="EPSG:26917", resolution_m=0.25)
    lines = [shapely.LineString([(E0 + 5, N0 + 5), (E0 + 140, N0 + 110)]),
             shapely.LineString([(E0 + 10, N0 + 100), (E0 + 80, N0 + 20), (E0 + 145, N0 + 30)])]
    geoms = shapely.buffer(np.array(lines, dtype=object), 6.3, cap_style="flat")
    for touched in (True, False):
        whole = rasterize(((g, 1) for g in geoms), out_shape=grid.shape, transform=grid.transform, fill=0,
                          all_touched=touched, dtype="uint16", merge_alg=MergeAlg.add)
        rows, cols, counts = candidate_cells(geoms, grid, tile_size=64, all_touched=touched)
        tiled = np.zeros(grid.shape, np.uint16)
        tiled[rows, cols] = counts
        assert np.array_equal(np.lexsort((cols, rows)), np.arange(rows.size))  # row-major
        assert (counts >= 2).any()  # the crossing
        if touched:
            # GDAL's all-touched rule is not exact for a cell the polygon touches at one point (here a flat
            # cap's corner: the cell burns with one origin and not the other); the operating stage takes the
            # burnt cells as candidates only (each is then tested exactly), so a stray one changes nothing
            assert np.count_nonzero(tiled != whole) <= 2
        else:
            assert np.array_equal(tiled, whole)


def test_operating_tiles_equal_the_whole_grid_arrays(diagonal_site, tmp_path):
    """operating.tif and pavement_mask.tif of the tiled stage hold the whole-grid arrays' values; blocks
    with no surface height and no pavement are not stored (nodata), and hold no lane cell in the reference."""
    from hydrorisk_gis.io.network import read_network, resolve_network_options
    from hydrorisk_gis.io.rasters import read_band
    from hydrorisk_gis.ops.operating import operating_conditions
    from hydrorisk_gis.ops.operating_run import run_operating

    dem, scan, net = diagonal_site
    run_surface_both(diagonal_site, tmp_path)
    for mode in ("road", "bbox"):
        surface = tmp_path / mode / "surface.tif"
        out = tmp_path / f"op_{mode}"
        summary = run_operating(network=net, surface=surface, outdir=out)
        z, grid = read_band(surface)
        roads = read_network(net, working_crs=grid.crs, options=resolve_network_options({})).roads
        ref = operating_conditions(roads, grid, surface_valid=np.isfinite(z))
        bands, _ = read_all(out / "operating.tif")
        for name, values in ref.bands.items():
            assert np.array_equal(bands[name], values, equal_nan=True), (mode, name)
        with rasterio.open(out / "pavement_mask.tif") as src:
            mask = src.read(1)
            assert src.nodata == 255 and src.descriptions == (None,)
        stored = mask != 255
        assert np.array_equal(mask[stored], ref.pavement_mask[stored])
        assert (ref.pavement_mask[~stored] == 0).all() and not np.isfinite(z[~stored]).any()
        assert {k: v for k, v in summary["cells"].items() if k != "candidates"} == \
            {k: v for k, v in ref.summary["cells"].items() if k != "candidates"}
        assert summary["outside_surface"] == ref.summary["outside_surface"]
        if mode == "road":
            road_mask, road_bands = mask, bands
    # the lanes and the pavement are the same on both surfaces (inside the footprint)
    for name in road_bands:
        assert np.array_equal(road_bands[name], bands[name], equal_nan=True), name
    assert np.array_equal(road_mask == 1, mask == 1)


def test_surface_footprint_from_pavement_polygons_and_the_cli(diagonal_site, tmp_path):
    """Pavement polygons set the footprint (buffered by --buffer-m only); the CLI switch; a bad mode is one line."""
    import geopandas as gpd
    import shapely

    from hydrorisk_gis.cli import main

    dem, scan, net = diagonal_site
    polys = tmp_path / "pavement.gpkg"
    line = shapely.LineString([(E0, N0), (E0 + LENGTH_M, N0 + LENGTH_M)])
    gpd.GeoDataFrame({"ROADWAY_ID": ["10070000"]}, geometry=[line.buffer(4.0, cap_style="flat")],
                     crs="EPSG:26917").to_file(polys)
    out = {}
    for mode in ("bbox", "road"):
        rc = main(["surface", "--dem", str(dem), "--scan", str(scan), "--grid-crs", "EPSG:26917", "--resolution-m",
                   "0.25", "--extent-from", str(polys), "--pavement-polygons", str(polys), "--buffer-m", "2",
                   "--rut-half-width-m", "2", "--seam-cells", "4", "--footprint", mode, "-o", str(tmp_path / mode)])
        assert rc == 0
        out[mode] = json.loads((tmp_path / mode / "surface.json").read_text())
    assert out["road"]["footprint"]["radius_m"] == 2.0
    z_full, nodata = read_all(tmp_path / "bbox" / "surface.tif")
    z_road, _ = read_all(tmp_path / "road" / "surface.tif")
    grid = working_grid(out["bbox"]["grid"]["bounds"], crs="EPSG:26917", resolution_m=0.25)
    fp = Footprint(grid, [line.buffer(4.0, cap_style="flat")], radius_m=2.0)
    inside = np.zeros(grid.shape, dtype=bool)
    for r0, c0, nr, nc in fp.windows():
        inside[r0:r0 + nr, c0:c0 + nc] = fp.mask(r0, c0, nr, nc)
    assert inside.sum() == out["road"]["footprint"]["cells"]
    assert np.array_equal(z_full["z_m"][inside], z_road["z_m"][inside])
    assert (z_road["z_m"][~inside] == nodata).all()
    # the area of an 8 m x 113 m rectangle buffered by 2 m: L (8 + 2 x 2) + 2 (8 x 2) + pi 2^2
    # (GDAL's scan-line fill counts about 1 % fewer centres than the area on these 45-degree edges)
    assert inside.sum() * 0.0625 == pytest.approx(LENGTH_M * np.sqrt(2) * 12.0 + 32.0 + np.pi * 4.0, rel=0.02)
    assert main(["surface", "--dem", str(dem), "--grid-crs", "EPSG:26917", "--extent-from", str(polys),
                 "--footprint", "roads", "-o", str(tmp_path / "bad")]) == 2


def test_gdal_cache_is_set_in_mebibytes():
    # rasterio passes an integer GDAL_CACHEMAX to GDALSetCacheMax64, i.e. bytes: Env(GDAL_CACHEMAX=64) is
    # 64 bytes, which is what the stages had asked for before io.rasters.gdal_cache
    from rasterio.env import get_gdal_config

    from hydrorisk_gis.io.rasters import gdal_cache

    with rasterio.Env(GDAL_CACHEMAX=64):
        assert get_gdal_config("GDAL_CACHEMAX") == 64
    with gdal_cache(64):
        assert get_gdal_config("GDAL_CACHEMAX") == 64 * 2 ** 20
    with gdal_cache(0.5):
        assert get_gdal_config("GDAL_CACHEMAX") == 2 ** 19
