"""The package read tile by tile over the road's footprint equals the whole-grid computation (issue 11 item 2).

A synthetic work folder on a grid of 3 × 4 tiles (256 cells) whose road is in two distant corners (a
diagonal: the tiles between them hold no cell), with a cell size and origin that are not binary
fractions (0.3 m; any rounding of the window's origin would show in the coordinates).  Brute force:
the whole arrays read at once and given to :func:`segment_statistics` / :func:`find_hotspots`, and
``scipy.ndimage.label`` for the connected regions.
"""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine
from rio_cogeo.cogeo import cog_validate
from scipy import ndimage
from shapely.geometry import LineString

from hydrorisk_gis.io.geopackage import BandSource, RasterLayer, write_risk_geopackage, write_tiled_geotiff
from hydrorisk_gis.io.rasters import GridSpec, read_named_bands, write_cog, write_raster
from hydrorisk_gis.kernels.friction import MECHANISMS
from hydrorisk_gis.ops.aggregate import (cell_components, find_hotspots, segment_statistics,
                                         segment_statistics_from_cells)
from hydrorisk_gis.ops.package import (chosen_cells, footprint, part_band, read_package_inputs, segment_cells,
                                       tiled_hotspots)

HEIGHT, WIDTH = 600, 800
GRID = GridSpec(Affine(0.3, 0.0, 431234.7, 0.0, -0.3, 3841001.1), CRS.from_epsg(26917), WIDTH, HEIGHT)
RAIN = ["light", "heavy"]


def _road() -> np.ndarray:
    road = np.zeros((HEIGHT, WIDTH), dtype=bool)
    road[0:300, 0:300] = True      # north-west corner: across the tile borders at row and column 256
    road[450:600, 600:800] = True  # south-east corner
    return road


def _film(road) -> np.ndarray:
    """Film part: low everywhere on the road, with regions above 0.01 — one across both tile borders,
    an L whose bounding box holds another region, single cells, one touching another only at a corner."""
    rng = np.random.default_rng(4)
    film = rng.uniform(0.0, 0.009, road.shape)
    hot = np.zeros(road.shape, dtype=bool)
    hot[240:270, 245:262] = True             # across row 256 and column 256
    hot[20:60, 20:24] = True                 # the L: down, then east
    hot[56:60, 20:70] = True
    hot[30:40, 40:50] = True                 # inside the L's bounding box, not touching it
    hot[100, 100] = hot[101, 101] = True     # corner neighbours: two regions
    hot[500:503, 700:740] = True             # south-east
    hot[599, 790:800] = True                 # along the grid's last row
    film[hot] = 0.01 + rng.uniform(0.0, 0.2, hot.sum())
    film[hot & (rng.random(road.shape) < 0.1)] = 0.01  # some cells at the threshold exactly
    return np.where(road, film, np.nan)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiled")
    work = root / "work"
    rng = np.random.default_rng(7)
    road = _road()
    on = lambda a: np.where(road, a, np.nan)  # noqa: E731
    film = _film(road)
    dry, wet = on(rng.uniform(0, 1e-3, road.shape)), on(rng.uniform(0, 5e-3, road.shape))
    rows, cols = np.indices(road.shape)
    segment_id = on((rows // 40) * 100 + cols // 40).astype(np.float64)
    segment_id[road & (rows == 10)] = -1  # cells without a segment
    write_raster(work / "risk.tif", {
        "hydroplaning_risk": dry + wet + film, part_band("dry"): dry, part_band("wet_grip"): wet,
        part_band("film"): film, "min_pm_g": on(rng.uniform(-0.2, 0.3, road.shape)),
        "dominant_rain_class": on(rng.integers(0, 3, road.shape).astype(float)),
        "dominant_vehicle_class": on(rng.integers(0, 2, road.shape).astype(float)),
        "grade": on(np.full(road.shape, 0.01))}, GRID)
    write_raster(work / "operating.tif", {"segment_id": segment_id, "station_m": on(rows * 0.3 + cols * 0.1)}, GRID)
    for k, name in enumerate(RAIN):
        ponded = on((rng.random(road.shape) < 0.02).astype(float))
        write_raster(work / "wft" / f"wft_{name}.tif", {"wft_mm": on(rng.uniform(0, 1 + k, road.shape)),
                                                        "ponded": ponded}, GRID)
    (work / "rain_classes.json").write_text(json.dumps({"classes": [{"name": n} for n in RAIN]}))
    (work / "fleet.json").write_text(json.dumps({"classes": [{"name": "car"}, {"name": "truck"}]}))
    ids = np.unique(segment_id[np.isfinite(segment_id) & (segment_id >= 0)]).astype(int)
    segments = gpd.GeoDataFrame({"segment_id": np.r_[ids, 999_999], "road_id": "R", "lane_index": 1, "direction": 1,
                                 "lane_aadt": 1000.0},
                                geometry=[LineString([(0, i), (1, i)]) for i in range(len(ids) + 1)], crs=26917)
    segments.to_file(work / "segments.gpkg", layer="segments", driver="GPKG")
    return work


def _whole(work):
    """Brute force: every band read whole."""
    risk, _ = read_named_bands(work / "risk.tif")
    operating, _ = read_named_bands(work / "operating.tif")
    wft = {n: read_named_bands(work / "wft" / f"wft_{n}.tif")[0] for n in RAIN}
    return risk, operating, wft


def test_footprint_leaves_out_the_tiles_between_the_corners(work):
    tiles = footprint(work / "operating.tif", 1, GRID)
    assert {(t.r0 // 256, t.c0 // 256) for t in tiles} == {(0, 0), (0, 1), (1, 0), (1, 1), (1, 2), (1, 3),
                                                         (2, 2), (2, 3)}
    road = _road()
    covered = np.zeros(road.shape, dtype=bool)
    for t in tiles:
        covered[t.r0:t.r0 + t.nr, t.c0:t.c0 + t.nc] = True
    assert covered[road].all() and covered.sum() < road.size


def test_segment_statistics_gathered_by_tile_equal_the_whole_grid(work):
    risk, operating, wft = _whole(work)
    ponded = np.zeros(GRID.shape)
    for n in RAIN:
        ponded = np.maximum(ponded, np.nan_to_num(wft[n]["ponded"]) == 1)
    data = read_package_inputs(work)
    for rank_by in ("hr_film_p95", "exposures_per_year"):
        expected = segment_statistics(data.segments, segment_id_grid=operating["segment_id"],
                                      hr=risk["hydroplaning_risk"], hr_parts={m: risk[part_band(m)] for m in MECHANISMS},
                                      wft_mm_by_class={n: wft[n]["wft_mm"] for n in RAIN}, min_pm_g=risk["min_pm_g"],
                                      cell_area_m2=0.09, rank_by=rank_by, ponded=ponded)
        got = segment_statistics_from_cells(data.segments, segment_cells(data), cell_area_m2=0.09, rank_by=rank_by)
        pd.testing.assert_frame_equal(pd.DataFrame(got.drop(columns="geometry")),
                                      pd.DataFrame(expected.drop(columns="geometry")), check_exact=True)
        assert got["ponded_area_m2"].sum() > 0 and got["n_cells"].iloc[-1] == 0  # the section without cells


def test_components_of_sparse_cells_are_those_of_ndimage_label():
    rng = np.random.default_rng(1)
    for shape, p in (((50, 70), 0.45), ((1, 30), 0.5), ((30, 1), 0.5), ((40, 40), 0.6)):
        mask = rng.random(shape) < p
        labels, n = ndimage.label(mask, structure=ndimage.generate_binary_structure(2, 1))
        got = cell_components(np.flatnonzero(mask), shape[1])
        np.testing.assert_array_equal(got + 1, labels[mask])  # the same regions, numbered in the same order
        assert got.max() + 1 == n
    assert cell_components(np.zeros(0, dtype=np.int64), 5).size == 0


@pytest.mark.parametrize("on,min_area", [("film", 0.0), ("film", 2.0), ("total", 0.5)])
def test_hotspots_found_window_by_window_equal_the_whole_grid(work, on, min_area):
    risk, operating, _ = _whole(work)
    data = read_package_inputs(work)
    key = part_band("film") if on == "film" else "hydroplaning_risk"
    flat, values = chosen_cells(data, key)
    whole = risk[key]
    np.testing.assert_array_equal(values, whole[np.isfinite(whole)])
    np.testing.assert_array_equal(flat, np.flatnonzero(np.isfinite(whole)))
    expected = find_hotspots(risk["hydroplaning_risk"], transform=GRID.transform, crs=GRID.crs, threshold=0.01,
                             hr_parts={m: risk[part_band(m)] for m in MECHANISMS}, on=on, min_area_m2=min_area,
                             dominant_rain_class=risk["dominant_rain_class"],
                             dominant_vehicle_class=risk["dominant_vehicle_class"],
                             rain_class_names=["dry", *RAIN], vehicle_class_names=["car", "truck"],
                             station_m=operating["station_m"], segment_id_grid=operating["segment_id"],
                             min_pm_g=risk["min_pm_g"], segments=data.segments)
    got = tiled_hotspots(data, above=flat[values >= 0.01], threshold=0.01, on=on, min_area_m2=min_area)
    assert len(expected) >= (6 if min_area == 0.0 else 3)
    pd.testing.assert_frame_equal(pd.DataFrame(got.drop(columns="geometry")),
                                  pd.DataFrame(expected.drop(columns="geometry")), check_exact=True)
    assert list(got.geometry.to_wkb()) == list(expected.geometry.to_wkb())  # the same vertices, to the bit


def test_no_hotspot_gives_the_empty_layer(work):
    data = read_package_inputs(work)
    got = tiled_hotspots(data, above=np.zeros(0, dtype=np.int64), threshold=0.5, on="film", min_area_m2=0.5)
    expected = find_hotspots(np.full((2, 2), np.nan), transform=GRID.transform, crs=GRID.crs, threshold=0.5,
                             hr_parts={m: np.full((2, 2), np.nan) for m in MECHANISMS})
    assert len(got) == 0 and list(got.columns) == list(expected.columns)
    assert dict(got.dtypes.astype(str)) == dict(expected.dtypes.astype(str))


def test_rasters_written_by_window_equal_the_whole_array(work, tmp_path):
    values, _ = read_named_bands(work / "risk.tif", names=["hydroplaning_risk"])
    values = values["hydroplaning_risk"]
    windows = tuple(t.window for t in footprint(work / "risk.tif", 1, GRID))
    tiled = RasterLayer("hydroplaning_risk", BandSource(work / "risk.tif", 1, GRID.shape, windows), "probability",
                        "H_R", "H_R")
    whole = RasterLayer("hydroplaning_risk", values, "probability", "H_R", "H_R")
    write_tiled_geotiff(tmp_path / "tiled.tif", tiled, GRID)
    write_cog(tmp_path / "whole.tif", values, GRID, nodata=-9999.0)  # the whole-array writer
    for name, layer in (("tiled", tiled), ("whole", whole)):
        empty = gpd.GeoDataFrame({"segment_id": []}, geometry=gpd.GeoSeries([], crs=26917), crs=26917)
        write_risk_geopackage(tmp_path / f"{name}.gpkg", segments=empty, hotspots=empty.copy(), rasters=[layer],
                              grid=GRID, metadata={"run": {"k": "v"}})
    for ext in ("tif", "gpkg"):
        with rasterio.open(tmp_path / f"tiled.{ext}") as a, rasterio.open(tmp_path / f"whole.{ext}") as b:
            assert a.overviews(1) == b.overviews(1) and len(a.overviews(1)) >= 1
            np.testing.assert_array_equal(a.read(1, masked=True).filled(np.nan), b.read(1, masked=True).filled(np.nan))
            np.testing.assert_array_equal(a.read(1, masked=True).filled(np.nan), np.float32(values))
        for factor in (2, 4):
            shape = (HEIGHT // factor, WIDTH // factor)
            with rasterio.open(tmp_path / f"tiled.{ext}") as a, rasterio.open(tmp_path / f"whole.{ext}") as b:
                np.testing.assert_array_equal(a.read(1, out_shape=shape, masked=True).filled(np.nan),
                                              b.read(1, out_shape=shape, masked=True).filled(np.nan))
    valid, errors, _ = cog_validate(str(tmp_path / "tiled.tif"))
    assert valid, errors
    with rasterio.open(tmp_path / "tiled.tif") as src:
        assert src.descriptions == ("hydroplaning_risk",) and src.units == ("probability",)
        assert src.tags(1)["description"] == "H_R"


def test_report_reads_over_the_footprint_equal_the_whole_grid(work, monkeypatch):
    from hydrorisk_gis.report import grids
    from hydrorisk_gis.report.grids import BandReader

    monkeypatch.setattr(grids, "READ_VALUES", WIDTH * 37)  # several reads in the whole-grid scan
    tiles = footprint(work / "risk.tif", 1, GRID)
    whole, tiled = BandReader(work / "risk.tif"), BandReader(work / "risk.tif", tiles=tiles)
    for name in ("hydroplaning_risk", part_band("film")):
        assert tiled.stats(name) == whole.stats(name)  # the same floats: the mean summed in the same order
        for factors in ((1, 1), (3, 3), (7, 5), (1, 4)):
            for window in (None, (100, 580, 50, 790)):
                how = {name: "max", "min_pm_g": "centre"}
                a, b = tiled.pooled(how, *factors, window=window), whole.pooled(how, *factors, window=window)
                for key in how:
                    np.testing.assert_array_equal(a.bands[key], b.bands[key])
    assert np.isfinite(whole.pooled({"hydroplaning_risk": "max"}, 7, 5).bands["hydroplaning_risk"]).any()


def test_hr_split_over_the_lanes_tiles_equals_the_whole_grid(tmp_path):
    from qgis_client.synthetic_work import SHARES, make_work_folder

    from hydrorisk_gis.report.build import lane_tiles
    from hydrorisk_gis.report.split import wft_class_split_means

    folder = make_work_folder(tmp_path / "work")
    tiles = lane_tiles(folder)
    assert tiles
    shares = dict(zip([c["name"] for c in json.loads((folder / "fleet.json").read_text())["classes"]], SHARES))
    with rasterio.open(folder / "risk.tif") as src:
        scenario = src.tags()["primary_scenario"]
    whole = wft_class_split_means(folder / "potential.tif", folder / "rain_classes.tif", shares, scenario=scenario,
                                  block_values=5000)
    tiled = wft_class_split_means(folder / "potential.tif", folder / "rain_classes.tif", shares, scenario=scenario,
                                  block_values=5000, tiles=tiles)
    assert whole["cells"] == tiled["cells"] > 0
    np.testing.assert_array_equal(tiled["means"], whole["means"])


def test_segment_cell_batches_hold_whole_sections_and_give_the_same_statistics(work):
    """Batches of finished sections (tiles column by column) give the frame of all the cells at once."""
    from hydrorisk_gis.ops.package import segment_cell_batches

    data = read_package_inputs(work)
    whole = segment_cells(data)
    batches = list(segment_cell_batches(data))
    assert len(batches) > 3
    seen = set()
    for batch in batches:
        ids = set(np.unique(batch["segment_id"]).tolist())
        assert not ids & seen  # every section in one batch only
        seen |= ids
        for column in whole:
            assert batch[column].dtype == whole[column].dtype
    assert seen == set(np.unique(whole["segment_id"]).tolist())
    # each section's cells in row-major order: those of the whole gather, picked out
    for batch in batches[:3]:
        for sid in np.unique(batch["segment_id"])[:5]:
            np.testing.assert_array_equal(batch["hr"][batch["segment_id"] == sid], whole["hr"][whole["segment_id"] == sid])
    for rank_by in ("hr_film_p95", "exposures_per_year"):
        expected = segment_statistics_from_cells(data.segments, whole, cell_area_m2=0.09, rank_by=rank_by)
        got = segment_statistics_from_cells(data.segments, iter(batches), cell_area_m2=0.09, rank_by=rank_by)
        pd.testing.assert_frame_equal(pd.DataFrame(got.drop(columns="geometry")),
                                      pd.DataFrame(expected.drop(columns="geometry")), check_exact=True)


@pytest.mark.parametrize("on", ["film", "total"])
@pytest.mark.parametrize("quantile", [None, 0.9])
def test_hotspot_cells_are_brute_force(work, on, quantile):
    from hydrorisk_gis.ops.package import effective_hotspot_threshold, hotspot_cells

    risk, _, _ = _whole(work)
    data = read_package_inputs(work)
    key = part_band("film") if on == "film" else "hydroplaning_risk"
    whole = risk[key]
    finite = whole[np.isfinite(whole)]
    used, largest, above = hotspot_cells(data, key, threshold=0.01, quantile=quantile)
    assert used == effective_hotspot_threshold(finite, 0.01, quantile=quantile)
    assert (used > 0.01) == (quantile is not None and on == "total")  # the film's 0.9 quantile is below 0.01
    assert largest == finite.max()
    np.testing.assert_array_equal(above, np.flatnonzero(np.isfinite(whole) & (whole >= used)))
