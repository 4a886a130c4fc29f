"""The parts of a split run merged (hydrorisk_gis.ops.merge): ownership, network-wide ranks,
hotspots across a cut, VRT mosaics.

Fixture: a straight road x = 0..200 m cut at x = 100 into parts A and B, each with the
other's centreline within a 50 m buffer (as hydrorisk_gis.ops.parts.part_network
writes them). Expected answers are brute force (a Python sort on the stated rank rule)
and the geometry of the fixture.
"""

from __future__ import annotations

import numpy as np
import pytest

CRS = "EPSG:26917"
X0, Y0 = 413000.0, 2946000.0


def _networks():
    import geopandas as gpd
    import shapely

    def net(own, piece, name, other):
        return gpd.GeoDataFrame({"hr_part": [name, other]},
                                geometry=[shapely.LineString([(X0 + own[0], Y0), (X0 + own[1], Y0)]),
                                          shapely.LineString([(X0 + piece[0], Y0), (X0 + piece[1], Y0)])], crs=CRS)

    return {"A": net((0, 100), (100, 150), "A", "B"), "B": net((100, 200), (50, 100), "B", "A")}


def _segments(x_from, x_to, rng):
    """10 m segments of one lane over [x_from, x_to) with random H_R statistics."""
    import geopandas as gpd
    import shapely

    xs = np.arange(x_from, x_to, 10.0)
    n = len(xs)
    film_p95 = rng.uniform(0, 1e-3, n)
    film_p95[rng.integers(0, n)] = np.nan  # a segment without cells: no rank
    return gpd.GeoDataFrame({
        "segment_id": np.arange(1, n + 1), "road_id": "R1", "direction": 1, "lane_index": 1,
        "station_from_m": xs, "station_to_m": xs + 10.0,
        "hr_film_p95": film_p95, "hr_film_max": rng.uniform(0, 2e-3, n),
        # ties on the key, broken by the max
        "hr_cell_p95": rng.uniform(0, 1e-3, n), "hr_max": rng.uniform(0, 2e-3, n),
    }, geometry=[shapely.LineString([(X0 + x, Y0 + 1.5), (X0 + x + 10, Y0 + 1.5)]) for x in xs], crs=CRS)


def _brute_force_ranks(frame, rank_by="hr_film_p95"):
    tie = "hr_film_max" if "film" in rank_by else "hr_max"
    rows = [(r[rank_by], r[tie], r["hr_cell_p95"], r["segment_id"]) for _, r in frame.iterrows()]
    ranked = sorted((row for row in rows if np.isfinite(row[0])), key=lambda t: (-t[0], -t[1], -t[2], t[3]))
    rank_of = {row[3]: k + 1 for k, row in enumerate(ranked)}
    return [rank_of.get(i) for i in frame["segment_id"]]


def test_rank_segments_is_the_single_run_rule():
    from hydrorisk_gis.ops.merge import rank_segments

    rng = np.random.default_rng(1)
    seg = _segments(0, 300, rng)
    seg.loc[3, "hr_film_p95"] = seg.loc[4, "hr_film_p95"]  # a tie on the key
    import pandas as pd

    got = [None if pd.isna(v) else int(v) for v in rank_segments(seg)]
    assert got == _brute_force_ranks(seg)


def test_merged_segments_are_owned_once_and_ranked_network_wide():
    from hydrorisk_gis.ops.merge import merge_segments

    rng = np.random.default_rng(2)
    nets = _networks()
    seg_a, seg_b = _segments(0, 150, rng), _segments(50, 200, rng)  # each computed its buffer too
    merged, id_map = merge_segments([("A", seg_a, nets["A"]), ("B", seg_b, nets["B"])])
    # every place of the road once: 20 segments, A's below the cut, B's above
    assert sorted(merged["station_from_m"]) == list(np.arange(0, 200, 10.0))
    assert set(merged.loc[merged["station_from_m"] < 100, "split_part"]) == {"A"}
    assert set(merged.loc[merged["station_from_m"] >= 100, "split_part"]) == {"B"}
    # the values are the owning part's
    a_owned = seg_a[seg_a["station_from_m"] < 100]
    np.testing.assert_array_equal(merged.loc[merged["split_part"] == "A", "hr_film_max"], a_owned["hr_film_max"])
    # ranks equal the ranks computed on the concatenated owned segments
    b_owned = seg_b[seg_b["station_from_m"] >= 100]
    import pandas as pd

    concat = pd.concat([a_owned, b_owned], ignore_index=True)
    concat["segment_id"] = np.arange(1, len(concat) + 1)
    got = [None if pd.isna(v) else int(v) for v in merged["rank"]]
    assert got == _brute_force_ranks(concat)
    assert list(merged["segment_id"]) == list(range(1, 21))
    assert id_map[("B", int(b_owned["segment_id"].iloc[0]))] == 11


def _hotspot(x0, x1, peak_x, peak, name_id=1):
    import shapely

    return {"hotspot_id": name_id, "rank": name_id, "area_m2": (x1 - x0) * 3.0, "n_cells": int((x1 - x0) * 48),
            "peak_hr": peak, "hr_film_peak": peak, "peak_x": X0 + peak_x, "peak_y": Y0 + 1.5, "segment_id": 1,
            "geometry": shapely.box(X0 + x0, Y0, X0 + x1, Y0 + 3.0)}


def test_a_hotspot_across_the_cut_appears_once():
    import geopandas as gpd

    from hydrorisk_gis.ops.merge import merge_hotspots

    nets = _networks()
    # seen by both parts; their peaks fall either side of the cut (values differ a little in the buffers)
    hot_a = gpd.GeoDataFrame([_hotspot(94, 106, 99.0, 0.020, 1), _hotspot(120, 126, 123.0, 0.050, 2),
                              _hotspot(20, 24, 22.0, 0.010, 3)], crs=CRS)
    hot_b = gpd.GeoDataFrame([_hotspot(95, 107, 101.0, 0.021, 1), _hotspot(120, 126, 123.0, 0.051, 2),
                              _hotspot(60, 62, 61.0, 0.030, 3)], crs=CRS)
    merged = merge_hotspots([("A", hot_a, nets["A"]), ("B", hot_b, nets["B"])])
    assert len(merged) == 3  # the one across the cut, B's at 120-126, A's at 20-24
    across = merged[merged.geometry.intersects(gpd.GeoSeries.from_xy([X0 + 100], [Y0 + 1.5], crs=CRS).iloc[0])]
    assert len(across) == 1
    # its geometry covers both parts' polygons; its values are those of the higher peak
    assert across.geometry.iloc[0].bounds == pytest.approx((X0 + 94, Y0, X0 + 107, Y0 + 3))
    assert across["hr_film_peak"].iloc[0] == pytest.approx(0.021)
    # the hotspot in A's buffer comes from B (it is B's pavement); the one in B's buffer from A
    assert merged.loc[merged["peak_x"] == X0 + 123.0, "hr_film_peak"].iloc[0] == pytest.approx(0.051)
    assert not (merged["peak_x"] == X0 + 61.0).any()
    # ranked network-wide by the peak, ids renumbered
    assert list(merged["hr_film_peak"]) == sorted(merged["hr_film_peak"], reverse=True)
    assert list(merged["rank"]) == [1, 2, 3] and list(merged["hotspot_id"]) == [1, 2, 3]


def test_owned_cells_split_at_the_cut():
    from rasterio.transform import from_origin

    from hydrorisk_gis.ops.merge import owned_cells

    nets = _networks()
    res = 0.5
    transform = from_origin(X0 - 10, Y0 + 20, res, res)
    shape = (80, 2 * 220)
    owned = owned_cells(shape, transform, nets["A"], "A")
    cols = np.arange(shape[1])
    x = (X0 - 10 + (cols + 0.5) * res) - X0
    # cells over the road, away from the cut by more than a cell: A below x = 100, not A above
    assert owned[:, x < 99].all() and not owned[:, x > 101].any()
    owned_b = owned_cells(shape, transform, nets["B"], "B")
    assert not (owned & owned_b).any()  # disjoint
    assert (owned | owned_b).all()  # and together everything


def test_vrt_mosaic_equals_the_arrays_placed_by_hand(tmp_path):
    import rasterio
    from rasterio.transform import from_origin

    from hydrorisk_gis.ops.merge import write_vrt

    res, nodata = 0.25, -9999.0
    rng = np.random.default_rng(5)
    a = rng.uniform(0, 1, (40, 60)).astype(np.float32)
    b = rng.uniform(0, 1, (30, 50)).astype(np.float32)
    a[:, 50:] = nodata  # a's right edge is nodata where b overlaps it
    b[:5, :5] = nodata
    origin_a = (X0, Y0)
    origin_b = (X0 + 50 * res, Y0 - 20 * res)  # 50 columns right, 20 rows down
    paths = []
    for name, arr, (x, y) in (("a", a, origin_a), ("b", b, origin_b)):
        path = tmp_path / "parts" / name / "x.tif"
        path.parent.mkdir(parents=True)
        with rasterio.open(path, "w", driver="GTiff", width=arr.shape[1], height=arr.shape[0], count=1,
                           dtype="float32", crs=CRS, transform=from_origin(x, y, res, res), nodata=nodata) as dst:
            dst.write(arr, 1)
        paths.append(path)
    vrt = write_vrt(tmp_path / "rasters" / "x.vrt", paths)
    expected = np.full((50, 100), nodata, dtype=np.float32)
    expected[:40, :60] = a
    window = expected[20:50, 50:100]
    expected[20:50, 50:100] = np.where(b != nodata, b, window)
    with rasterio.open(vrt) as src:
        assert (src.width, src.height) == (100, 50)
        assert src.transform == from_origin(X0, Y0, res, res)
        assert src.crs.to_epsg() == 26917
        np.testing.assert_array_equal(src.read(1), expected)


def test_merge_of_a_part_not_run_is_one_line(tmp_path, capsys):
    import json

    from hydrorisk_gis.cli import main

    plan = tmp_path / "parts.json"
    plan.write_text(json.dumps({"method": "max_km", "buffer_m": 50.0, "parts": [
        {"name": "p001", "features": [0], "length_m": 100.0, "bounds": [0, 0, 1, 1]}]}))
    out = tmp_path / "risk.gpkg"
    assert main(["merge", str(tmp_path), "--plan", str(plan), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "part p001 has no" in err[0] and "network.gpkg" in err[0]
    assert not out.exists()
