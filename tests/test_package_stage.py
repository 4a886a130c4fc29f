"""The package stage's staged layers (issue 11, speed): risk.tif and the WFT rasters decoded once.

A work folder on a grid of 3 × 5 tiles (256 cells; the last row and column of tiles partial) written
as the pipeline writes it: risk.tif pixel-interleaved, deflate, sparse (only the tiles the road
crosses are written: the others hold no block on disk), the lanes in two bands of rows, NaN off the
lanes inside the written tiles, the WFT film reaching a tile the lanes do not.  Reference answers:
the bands read whole with rasterio (brute force), and the package written by the per-layer reader
(:class:`~hydrorisk_gis.io.geopackage.BandSource` on risk.tif, read again for each layer and each
output), which the staging replaces.
"""

from __future__ import annotations

import json
import sqlite3

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine
from rasterio.windows import Window
from shapely.geometry import LineString

from hydrorisk_gis.io.geopackage import (BandSource, stage_layers, write_risk_geopackage, write_tiled_geotiff)
from hydrorisk_gis.io.rasters import GridSpec
from hydrorisk_gis.kernels.friction import MECHANISMS
from hydrorisk_gis.ops.aggregate import segment_statistics_from_cells
from hydrorisk_gis.ops.package import (band_sources, build_package, hotspot_cells, lane_tiles, packaged_tiles,
                                       part_band, raster_layers, read_package_inputs, segment_cell_batches,
                                       staged_inputs, staging_folder, tiled_hotspots)

HEIGHT, WIDTH, TILE = 700, 1100, 256
GRID = GridSpec(Affine(0.25, 0.0, 512345.5, 0.0, -0.25, 4012345.75), CRS.from_epsg(26917), WIDTH, HEIGHT)
RAIN = ["light", "heavy"]
RISK_BANDS = ["hydroplaning_risk", part_band("dry"), part_band("wet_grip"), part_band("film"),
              "hydroplaning_risk_cornering", "hydroplaning_risk_braking", "hydroplaning_risk_film_cornering",
              "hydroplaning_risk_film_braking", "min_pm_g", "dominant_rain_class", "dominant_vehicle_class",
              "dominant_mechanism", "grade", "cross_slope"]


def _lanes() -> np.ndarray:
    lanes = np.zeros((HEIGHT, WIDTH), dtype=bool)
    lanes[240:275, 0:WIDTH] = True   # across the border of the first two tile rows, the whole width
    lanes[600:640, 700:1100] = True  # the last (partial) tile row, the last three tile columns
    return lanes


def _write_sparse(path, bands: dict, *, nodata, interleave, keep) -> None:
    """A tiled, deflate, sparse GeoTIFF holding the tiles where *keep* (H, W) has a cell: the others never written."""
    profile = dict(driver="GTiff", width=WIDTH, height=HEIGHT, count=len(bands), dtype="float32", crs=GRID.crs,
                   transform=GRID.transform, nodata=nodata, tiled=True, blockxsize=TILE, blockysize=TILE,
                   compress="deflate", predictor=3, interleave=interleave, SPARSE_OK="TRUE")
    path.parent.mkdir(parents=True, exist_ok=True)
    stack = np.stack([np.where(np.isfinite(v), v, nodata) for v in bands.values()]).astype(np.float32)
    with rasterio.open(path, "w", **profile) as dst:
        for r0 in range(0, HEIGHT, TILE):
            for c0 in range(0, WIDTH, TILE):
                if keep[r0:r0 + TILE, c0:c0 + TILE].any():
                    nr, nc = min(TILE, HEIGHT - r0), min(TILE, WIDTH - c0)
                    dst.write(stack[:, r0:r0 + nr, c0:c0 + nc], window=Window(c0, r0, nc, nr))
        dst.descriptions = tuple(bands)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    work = tmp_path_factory.mktemp("stage") / "work"
    rng = np.random.default_rng(11)
    lanes = _lanes()
    on = lambda a: np.where(lanes, a, np.nan)  # noqa: E731
    film = rng.uniform(0, 0.009, lanes.shape)
    film[250:256, 300:330] = 0.02 + rng.uniform(0, 0.1, (6, 30))  # hotspots: one in the north lanes ...
    film[610:615, 900:960] = 0.015                                 # ... one in the south-east lanes
    risk = {name: on(rng.uniform(0, 0.01, lanes.shape)) for name in RISK_BANDS}
    risk[part_band("film")] = on(film)
    risk["hydroplaning_risk"] = risk[part_band("dry")] + risk[part_band("wet_grip")] + risk[part_band("film")]
    risk["min_pm_g"] = on(rng.uniform(-0.3, 0.4, lanes.shape))
    risk["dominant_rain_class"] = on(rng.integers(0, 3, lanes.shape).astype(float))
    risk["dominant_vehicle_class"] = on(rng.integers(0, 2, lanes.shape).astype(float))
    _write_sparse(work / "risk.tif", risk, nodata=np.nan, interleave="pixel", keep=lanes)
    with rasterio.open(work / "risk.tif", "r+") as dst:
        dst.update_tags(primary_scenario="cornering", dominant_rain_class=json.dumps({"0": "dry", "1": "light",
                                                                                        "2": "heavy"}),
                        dominant_vehicle_class=json.dumps({"0": "car", "1": "truck"}))
    rows, cols = np.indices(lanes.shape)
    segment_id = on(((rows >= 600) * 1000 + cols // 50).astype(float))
    _write_sparse(work / "operating.tif", {"speed_kmh": on(np.full(lanes.shape, 90.0)), "segment_id": segment_id,
                                           "station_m": on(cols * 0.25)}, nodata=np.nan, interleave="band",
                  keep=lanes)
    wet = lanes.copy()
    wet[275:290, 0:600] = True  # the film reaches past the lanes (the shoulder) ...
    wet[520:530, 50:100] = True  # ... and into a tile the lanes do not cross
    for k, name in enumerate(RAIN):
        wft = np.where(wet, rng.uniform(0, 1 + k, lanes.shape), np.nan)
        ponded = np.where(wet, (rng.random(lanes.shape) < 0.05).astype(float), np.nan)
        _write_sparse(work / "wft" / f"wft_{name}.tif", {"wft_mm": wft, "ponded": ponded}, nodata=-9999.0,
                      interleave="band", keep=wet)
    (work / "rain_classes.json").write_text(json.dumps({"classes": [{"name": n} for n in RAIN]}))
    (work / "fleet.json").write_text(json.dumps({"classes": [{"name": "car"}, {"name": "truck"}]}))
    ids = np.unique(segment_id[np.isfinite(segment_id)]).astype(int)
    segments = gpd.GeoDataFrame({"segment_id": ids, "road_id": "R", "lane_index": 1, "direction": 1,
                                 "lane_aadt": 1000.0},
                                geometry=[LineString([(0, i), (1, i)]) for i in range(len(ids))], crs=26917)
    segments.to_file(work / "segments.gpkg", layer="segments", driver="GPKG")
    return work


def _whole(path, band: int) -> np.ndarray:
    with rasterio.open(path) as src:
        return src.read(band, masked=True).astype(np.float64).filled(np.nan)


def _sources(work):
    data = read_package_inputs(work)
    tiles = packaged_tiles(data, lanes=lane_tiles(data))
    return data, tiles, raster_layers(*band_sources(data, tiles=tiles), data.wet_names)


def test_staged_layers_are_the_bands_of_their_sources_cell_for_cell(work, tmp_path):
    data, _, layers = _sources(work)
    staged = stage_layers(layers, GRID, tmp_path)
    assert len(staged) == 7 + len(RAIN)  # H_R, 3 parts, braking and its film, min_pm; no primary-scenario copy
    assert [s.name for s in staged] == [s.name for s in layers]
    for source, layer in zip(layers, staged):
        assert layer.values.staged and layer.values.windows == source.values.windows
        expected = _whole(source.values.path, source.values.band)
        got = _whole(layer.values.path, 1)
        assert np.isfinite(expected).sum() > 1000
        np.testing.assert_array_equal(got, np.float32(expected))
        with rasterio.open(layer.values.path) as src:
            assert src.count == 1 and src.dtypes == ("float32",) and src.nodata == -9999.0
            assert src.compression is None and src.block_shapes == [(TILE, TILE)]
            assert src.descriptions == (layer.name,) and src.units == (layer.units,)
            assert src.tags(1)["description"] == layer.description
            # sparse: a block of the file on disk only where the layer has windows
            written = {(int(w.row_off) // TILE, int(w.col_off) // TILE) for w in layer.values.windows}
            for by in range(-(-HEIGHT // TILE)):
                for bx in range(-(-WIDTH // TILE)):
                    on_disk = bool(src.get_tag_item(f"BLOCK_OFFSET_{bx}_{by}", "TIFF", bidx=1))
                    assert on_disk == ((by, bx) in written), (layer.name, by, bx)
    # the WFT windows reach a tile the lanes do not cross; risk.tif's are the lanes' tiles
    by_name = {layer.name: layer.values for layer in staged}
    lane_blocks = {(int(w.row_off) // TILE, int(w.col_off) // TILE) for w in by_name["hydroplaning_risk"].windows}
    assert (2, 0) in {(int(w.row_off) // TILE, int(w.col_off) // TILE) for w in by_name["wft_light"].windows}
    assert (2, 0) not in lane_blocks and len(lane_blocks) == 13  # of 15


def _raster_tables(path) -> dict:
    """{table: [(zoom, column, row, tile bytes)]} and the tile ancillary rows of a GeoPackage's raster tables."""
    with sqlite3.connect(path) as db:
        names = [n for (n,) in db.execute("SELECT table_name FROM gpkg_contents WHERE data_type = "
                                          "'2d-gridded-coverage' ORDER BY table_name")]
        out = {n: db.execute(f'SELECT zoom_level, tile_column, tile_row, tile_data FROM "{n}" ORDER BY 1, 2, 3')
               .fetchall() for n in names}
        # each tile's ancillary row keyed by the tile's place, not by its row id: the ids follow the order GDAL
        # flushed the tiles in, which its block cache decides (a test before this one may have resized it)
        out["ancillary"] = [row for n in names for row in db.execute(
            f'SELECT a.tpudt_name, t.zoom_level, t.tile_column, t.tile_row, a.scale, a.offset, a.min, a.max, a.mean, '
            f'a.std_dev FROM gpkg_2d_gridded_tile_ancillary a JOIN "{n}" t ON t.id = a.tpudt_id '
            f'WHERE a.tpudt_name = ? ORDER BY 2, 3, 4', (n,)).fetchall()]
        assert len(out["ancillary"]) == db.execute("SELECT COUNT(*) FROM gpkg_2d_gridded_tile_ancillary").fetchone()[0]
    db.close()
    return out


def test_package_rasters_equal_those_of_the_per_layer_reader(work, tmp_path):
    """build_package (staged) against the per-layer reader: every COG's bytes and pixels at every level, every
    raster table's tiles at every zoom level (blobs and pixels read back)."""
    out = tmp_path / "new"
    build_package(work, output=out / "risk.gpkg", region="t", timestamp="2024-01-01T00:00:00Z",
                  hotspot_threshold=0.01)
    assert not list(out.glob(".*.stage_*")) and not list(out.glob(".*partial*"))  # the staging folder removed
    data, _, layers = _sources(work)
    assert all(isinstance(layer.values, BandSource) and not layer.values.staged for layer in layers)
    ref = tmp_path / "ref"
    empty = gpd.GeoDataFrame({"segment_id": []}, geometry=gpd.GeoSeries([], crs=26917), crs=26917)
    write_risk_geopackage(ref / "risk.gpkg", segments=empty, hotspots=empty.copy(), rasters=layers, grid=GRID,
                          metadata={"run": {"k": "v"}})
    for layer in layers:
        write_tiled_geotiff(ref / f"{layer.name}.tif", layer, GRID)
        new, old = out / "rasters" / f"{layer.name}.tif", ref / f"{layer.name}.tif"
        assert new.read_bytes() == old.read_bytes()
        with rasterio.open(new) as a, rasterio.open(old) as b:
            assert a.overviews(1) == b.overviews(1) and len(a.overviews(1)) >= 2
            np.testing.assert_array_equal(a.read(1), b.read(1))
            np.testing.assert_array_equal(a.read(1, masked=True).filled(np.nan),
                                          np.float32(_whole(layer.values.path, layer.values.band)))
    got, expected = _raster_tables(out / "risk.gpkg"), _raster_tables(ref / "risk.gpkg")
    assert set(got) == {layer.name for layer in layers} | {"ancillary"}
    assert got == expected
    for layer in layers:
        with rasterio.open(f"GPKG:{out / 'risk.gpkg'}:{layer.name}") as a, \
                rasterio.open(f"GPKG:{ref / 'risk.gpkg'}:{layer.name}") as b:
            np.testing.assert_array_equal(a.read(1, masked=True).filled(np.nan), b.read(1, masked=True).filled(np.nan))
            for factor in (2, 4):
                shape = (HEIGHT // factor, WIDTH // factor)
                np.testing.assert_array_equal(a.read(1, out_shape=shape), b.read(1, out_shape=shape))


def test_statistics_and_hotspots_from_the_staged_copies_equal_those_of_the_sources(work, tmp_path):
    data, tiles, layers = _sources(work)
    staged = staged_inputs(data, layers, stage_layers(layers, GRID, tmp_path), tiles)
    moved = {k for k in data.bands if staged.bands[k] != data.bands[k]}
    assert moved == {"hydroplaning_risk", *(part_band(m) for m in MECHANISMS), "hydroplaning_risk_braking",
                     "hydroplaning_risk_film_braking", "min_pm_g", *(f"wft_{n}" for n in RAIN)}
    assert all(staged.bands[k][0].parent == tmp_path for k in moved)
    for rank_by in ("hr_film_p95", "exposures_per_year"):
        a = segment_statistics_from_cells(data.segments, segment_cell_batches(staged), cell_area_m2=0.0625,
                                          rank_by=rank_by)
        b = segment_statistics_from_cells(data.segments, segment_cell_batches(data), cell_area_m2=0.0625,
                                          rank_by=rank_by)
        pd.testing.assert_frame_equal(pd.DataFrame(a.drop(columns="geometry")),
                                      pd.DataFrame(b.drop(columns="geometry")), check_exact=True)
        assert a["n_cells"].sum() == np.isfinite(_whole(work / "operating.tif", 2)).sum()
    for on, key in (("film", part_band("film")), ("total", "hydroplaning_risk")):
        for quantile in (None, 0.99):
            used, largest, above = hotspot_cells(staged, key, threshold=0.01, quantile=quantile)
            assert (used, largest) == hotspot_cells(data, key, threshold=0.01, quantile=quantile)[:2]
            whole = _whole(work / "risk.tif", RISK_BANDS.index(key) + 1)
            np.testing.assert_array_equal(above, np.flatnonzero(np.isfinite(whole) & (whole >= used)))
        a = tiled_hotspots(staged, above=above, threshold=used, on=on, min_area_m2=0.5)
        b = tiled_hotspots(data, above=above, threshold=used, on=on, min_area_m2=0.5)
        assert len(a) >= 2
        pd.testing.assert_frame_equal(pd.DataFrame(a.drop(columns="geometry")),
                                      pd.DataFrame(b.drop(columns="geometry")), check_exact=True)
        assert list(a.geometry.to_wkb()) == list(b.geometry.to_wkb())


@pytest.mark.parametrize("stop", [RuntimeError("disk on fire"), SystemExit(143)])
def test_the_staging_folder_goes_whatever_ends_the_run(work, tmp_path, monkeypatch, stop):
    """An error or SIGTERM (the CLI's SystemExit(143)) while the GeoPackage is written: no staged file, no output
    left; a folder a killed run left is removed first."""
    import hydrorisk_gis.io.geopackage as geopackage

    import subprocess
    import sys

    from hydrorisk_gis.io.atomic import host_name

    out = tmp_path / "out"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True).stdout.strip()  # the pid of a process that has ended
    stale = out / f".risk.stage_{host_name()}_{dead}_x1"
    stale.mkdir(parents=True)
    (stale / "hydroplaning_risk.tif").write_bytes(b"left by SIGKILL")
    seen = []

    def failing(path, **kwargs):
        seen.extend(p for layer in kwargs["rasters"] for p in [layer.values.path] if layer.values.staged)
        raise stop

    monkeypatch.setattr(geopackage, "write_risk_geopackage", failing)
    with pytest.raises(type(stop)):
        build_package(work, output=out / "risk.gpkg", timestamp="2024-01-01T00:00:00Z")
    assert len(seen) == 7 + len(RAIN) and all(p.parent.parent == out for p in seen)
    assert not any(p.exists() for p in seen)
    assert sorted(p.name for p in out.iterdir()) == []


def test_staging_folder_beside_the_output(tmp_path):
    with staging_folder(tmp_path / "a" / "risk.gpkg") as folder:
        assert folder.parent == tmp_path / "a" and folder.name.startswith(".risk.stage_") and folder.is_dir()
        (folder / "x.tif").write_bytes(b"x")
    assert not folder.exists()


def test_a_full_disk_while_staging_is_one_line_and_leaves_nothing(work, tmp_path):
    """No file above 1 MB can be written (RLIMIT_FSIZE, the error a full disk gives takes the same path): a staged
    layer (13 tiles of 256 KB) cannot be; one line naming it, exit 2, no staging folder or output left."""
    import os
    import resource
    import signal
    import subprocess
    import sys
    from pathlib import Path

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, 1 << 20))

    out = tmp_path / "out"
    repo = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, "-m", "hydrorisk_gis.cli", "package", "--work", str(work), "-o",
                           str(out / "risk.gpkg"), "--timestamp", "2024-01-01T00:00:00Z"], env=env,
                          capture_output=True, text=True, timeout=300, preexec_fn=limit)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-1500:]
    line = [x for x in proc.stderr.splitlines() if "cannot write" in x]
    assert len(line) == 1 and ".stage" in line[0] and "free space" in line[0], proc.stderr[-1500:]
    assert list(out.iterdir()) == []
