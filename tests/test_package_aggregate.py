"""Segments and hotspots (hydrorisk_gis.ops.aggregate) against brute force and closed forms."""

from __future__ import annotations

import math

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
from rasterio.transform import Affine
from shapely.geometry import LineString

from hydrorisk_gis.errors import GridMismatchError, InvalidArgumentError
from hydrorisk_gis.kernels.friction import MECHANISMS
from hydrorisk_gis.ops.aggregate import (DEFAULT_HOTSPOT_THRESHOLD, RANK_FIELDS, find_hotspots, segment_statistics,
                                         wft_class_split)

CELL = 0.25
TRANSFORM = Affine(CELL, 0.0, 500000.0, 0.0, -CELL, 4000010.0)


def _segments(ids, lane_aadt=None):
    rows = []
    for i, sid in enumerate(ids):
        rows.append({"segment_id": sid, "road_id": "R", "lane_index": 1, "direction": 1,
                     "lane_aadt": np.nan if lane_aadt is None else lane_aadt[i],
                     "geometry": LineString([(i * 10.0, 0.0), (i * 10.0 + 10.0, 0.0)])})
    return gpd.GeoDataFrame(rows, crs=26917)


def test_segment_statistics_match_brute_force_per_segment():
    rng = np.random.default_rng(5)
    shape = (30, 50)
    seg = rng.integers(1, 6, size=shape).astype(float)
    seg[rng.random(shape) < 0.1] = np.nan  # off the pavement
    hr = rng.random(shape) ** 3
    wft_a = rng.random(shape) * 4
    wft_b = rng.random(shape) * 8
    pm = rng.normal(0.5, 0.2, shape)
    segments = _segments([1, 2, 3, 4, 5, 99], lane_aadt=[1000, 2000, np.nan, 500, 800, 100])
    out = segment_statistics(segments, segment_id_grid=seg, hr=hr, wft_mm_by_class={"light": wft_a, "heavy": wft_b},
                             min_pm_g=pm, cell_area_m2=CELL ** 2, rank_by="hr_cell_p95")
    for _, row in out.iterrows():
        cells = seg == row["segment_id"]
        if not cells.any():
            assert row["n_cells"] == 0 and np.isnan(row["hr_mean"]) and pd.isna(row["rank"])
            continue
        assert row["n_cells"] == cells.sum()
        assert row["pavement_area_m2"] == pytest.approx(cells.sum() * CELL ** 2)
        assert row["hr_mean"] == pytest.approx(hr[cells].mean(), rel=1e-12)
        assert row["hr_max"] == pytest.approx(hr[cells].max(), rel=1e-12)
        assert row["hr_cell_p95"] == pytest.approx(np.percentile(hr[cells], 95), rel=1e-12)
        assert row["wft_max_light_mm"] == pytest.approx(wft_a[cells].max())
        assert row["wft_max_heavy_mm"] == pytest.approx(wft_b[cells].max())
        assert row["min_pm_g"] == pytest.approx(pm[cells].min())
    # rank: 1 = largest p95, a permutation of 1..n over the segments that have cells
    ranked = out.dropna(subset=["rank"]).sort_values("rank")
    assert list(ranked["rank"]) == list(range(1, 6))
    assert np.all(np.diff(ranked["hr_cell_p95"].to_numpy()) <= 0)


def test_exposures_are_lane_aadt_times_days_times_mean_risk():
    # uniform H_R = 0.001 per pass, 1000 vehicles a day in the lane: 365 passes/yr meet the condition
    seg = np.ones((4, 8))
    seg[:, 4:] = 2
    hr = np.full((4, 8), 0.001)
    out = segment_statistics(_segments([1, 2], lane_aadt=[1000.0, np.nan]), segment_id_grid=seg, hr=hr,
                             rank_by="hr_mean")
    assert out.loc[0, "exposures_per_year"] == pytest.approx(365.0)
    assert np.isnan(out.loc[1, "exposures_per_year"])  # traffic unknown: no exposure claimed


def test_rank_by_max_and_ties():
    seg = np.array([[1, 1, 2, 2, 3, 3]], dtype=float)
    hr = np.array([[0.1, 0.1, 0.05, 0.3, 0.1, 0.1]])
    out = segment_statistics(_segments([1, 2, 3]), segment_id_grid=seg, hr=hr, rank_by="hr_max")
    assert list(out["rank"]) == [2, 1, 3]  # 1 and 3 tie on max and p95: the lower segment_id first
    with pytest.raises(InvalidArgumentError, match="rank_by"):
        segment_statistics(_segments([1]), segment_id_grid=seg, hr=hr, rank_by="nonsense")
    with pytest.raises(GridMismatchError):
        segment_statistics(_segments([1]), segment_id_grid=seg[:, :3], hr=hr, rank_by="hr_max")
    # the default rank key is the film part: without the parts it cannot be computed
    with pytest.raises(InvalidArgumentError, match="film part"):
        segment_statistics(_segments([1, 2, 3]), segment_id_grid=seg, hr=hr)


def _bump(shape=(80, 160), centre=(20.0, 5.0), sigma=1.0, peak=0.2, base=0.002):
    rows, cols = np.indices(shape)
    x = (cols + 0.5) * CELL
    y = (rows + 0.5) * CELL
    return base + peak * np.exp(-((x - centre[0]) ** 2 + (y - centre[1]) ** 2) / (2 * sigma ** 2)), x


def test_hotspot_of_a_gaussian_bump_has_the_closed_form_area():
    base, peak, sigma, thr = 0.002, 0.2, 1.0, 0.01
    hr, x = _bump(sigma=sigma, peak=peak, base=base)
    out = find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=thr, station_m=x, on="total")
    assert len(out) == 1
    radius = sigma * math.sqrt(2 * math.log(peak / (thr - base)))  # H_R(r) = thr
    circle = math.pi * radius ** 2
    perimeter_band = 2 * math.pi * radius * CELL  # the discretisation can only err within one cell of the rim
    assert abs(out.loc[0, "area_m2"] - circle) < perimeter_band
    # the polygon is the union of the cells: its own area equals the cell count times the cell area
    geom = out.geometry.iloc[0]
    assert geom.is_valid
    assert geom.area == pytest.approx(out.loc[0, "area_m2"], rel=1e-9)
    assert out.loc[0, "peak_hr"] == pytest.approx(hr.max())
    inside = hr >= thr
    assert out.loc[0, "mean_hr"] == pytest.approx(hr[inside].mean())
    # stations: the bump spans x = 20 ± radius (cell centres)
    assert out.loc[0, "station_from_m"] == pytest.approx(20.0 - radius, abs=CELL)
    assert out.loc[0, "station_to_m"] == pytest.approx(20.0 + radius, abs=CELL)
    # peak location in map coordinates: centre (20, 5) m from the grid's north-west corner
    assert out.loc[0, "peak_x"] == pytest.approx(500000.0 + 20.0, abs=CELL)
    assert out.loc[0, "peak_y"] == pytest.approx(4000010.0 - 5.0, abs=CELL)


def test_hotspots_are_four_connected_ranked_and_filtered():
    hr = np.zeros((6, 6))
    hr[1, 1] = 0.5          # touches the next one only at a corner: a separate hotspot
    hr[2, 2] = 0.3
    hr[4, 3:6] = 0.05       # three cells in a row
    out = find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.01, on="total")
    assert len(out) == 3
    assert list(out["rank"]) == [1, 2, 3]
    assert list(out["peak_hr"]) == [0.5, 0.3, 0.05]
    assert list(out["n_cells"]) == [1, 1, 3]
    assert all(out.geometry.is_valid)
    big = find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.01, min_area_m2=2 * CELL ** 2, on="total")
    assert len(big) == 1 and big.loc[0, "n_cells"] == 3
    none = find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.9, on="total")
    assert len(none) == 0 and {"peak_hr", "mechanism", "hr_film_peak"} <= set(none.columns)
    with pytest.raises(InvalidArgumentError, match="threshold"):
        find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.0, on="total")
    with pytest.raises(InvalidArgumentError, match="film"):  # the default builds on the film part: parts needed
        find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.01)


def test_no_hotspot_says_why(caplog):
    """No cell at the threshold, or cells at it in groups all smaller than the least area: two different lines."""
    hr = np.zeros((6, 6))
    hr[1, 1] = hr[4, 3] = hr[4, 4] = 0.05  # a single cell and a pair
    with caplog.at_level("INFO", logger="hydrorisk_gis.ops.aggregate"):
        none = find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.01, min_area_m2=3 * CELL ** 2,
                             on="total")
    assert len(none) == 0
    assert "3 cells have H_R >= 0.01, but no 4-connected group of them covers" in caplog.text
    assert f"the largest covers {2 * CELL ** 2:.3g} m2" in caplog.text
    caplog.clear()
    with caplog.at_level("INFO", logger="hydrorisk_gis.ops.aggregate"):
        find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.9, on="total")
    assert "no cell has H_R >= 0.9 (its largest value is 0.05)" in caplog.text
    caplog.clear()
    with caplog.at_level("INFO", logger="hydrorisk_gis.ops.aggregate"):
        find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.9, on="total", quiet=True)
    assert "no hotspot" not in caplog.text


def test_hotspot_cause_is_the_class_carrying_most_risk():
    hr = np.zeros((3, 5))
    hr[1, :] = [0.02, 0.02, 0.02, 0.5, 0.0]
    rain = np.zeros((3, 5))
    rain[1, :] = [1, 1, 1, 2, 0]      # 3 cells 'light' (sum 0.06) vs 1 cell 'heavy' (0.5): heavy dominates
    vehicle = np.zeros((3, 5))
    vehicle[1, :] = [0, 0, 0, 1, 0]
    out = find_hotspots(hr, transform=TRANSFORM, crs=26917, threshold=0.01, dominant_rain_class=rain,
                        dominant_vehicle_class=vehicle, rain_class_names=["dry", "light", "heavy"],
                        vehicle_class_names=["car", "truck"], on="total")
    assert len(out) == 1
    assert out.loc[0, "rain_class"] == "heavy"
    assert out.loc[0, "vehicle_class"] == "truck"
    assert "heavy" in out.loc[0, "cause"] and "truck" in out.loc[0, "cause"]


def _random_parts(rng, shape):
    """Three non-negative parts whose sum is a valid H_R in [0, 1]."""
    parts = {m: rng.random(shape) ** (2 + i) / 3.0 for i, m in enumerate(MECHANISMS)}
    return parts, sum(parts.values())


def test_segment_parts_add_up_to_the_total_and_match_brute_force():
    rng = np.random.default_rng(11)
    shape = (24, 40)
    seg = rng.integers(1, 5, size=shape).astype(float)
    seg[rng.random(shape) < 0.1] = np.nan
    parts, hr = _random_parts(rng, shape)
    aadt = [1000.0, 2500.0, np.nan, 400.0]
    out = segment_statistics(_segments([1, 2, 3, 4], lane_aadt=aadt), segment_id_grid=seg, hr=hr, hr_parts=parts)
    for i, row in out.iterrows():
        cells = seg == row["segment_id"]
        # conservation: the means of the parts add up to the mean of the total (means are linear)
        assert row["hr_dry_mean"] + row["hr_wet_grip_mean"] + row["hr_film_mean"] == pytest.approx(row["hr_mean"],
                                                                                                    rel=1e-12)
        for m in MECHANISMS:
            assert row[f"hr_{m}_mean"] == pytest.approx(parts[m][cells].mean(), rel=1e-12)
        assert row["hr_film_max"] == pytest.approx(parts["film"][cells].max(), rel=1e-12)
        assert row["hr_film_p95"] == pytest.approx(np.percentile(parts["film"][cells], 95), rel=1e-12)
        largest = max(MECHANISMS, key=lambda m: parts[m][cells].sum())
        assert row["mechanism"] == largest
        if np.isfinite(aadt[i]):
            assert row["film_exposures_per_year"] == pytest.approx(aadt[i] * 365.0 * parts["film"][cells].mean())
            assert row["exposures_per_year"] == pytest.approx(
                row["film_exposures_per_year"] + aadt[i] * 365.0 * (row["hr_dry_mean"] + row["hr_wet_grip_mean"]))
        else:
            assert np.isnan(row["film_exposures_per_year"])
    # the default rank is by the film part's p95, descending
    ranked = out.sort_values("rank")
    assert np.all(np.diff(ranked["hr_film_p95"].to_numpy()) <= 0)


def test_default_rank_follows_the_film_part_not_the_total():
    # segment 1: large total, all wet grip; segment 2: small total, all film
    seg = np.array([[1, 1, 1, 2, 2, 2]], dtype=float)
    wet = np.array([[0.05, 0.05, 0.05, 0.0, 0.0, 0.0]])
    film = np.array([[0.0, 0.0, 0.0, 0.001, 0.002, 0.001]])
    parts = {"dry": np.zeros_like(wet), "wet_grip": wet, "film": film}
    out = segment_statistics(_segments([1, 2]), segment_id_grid=seg, hr=wet + film, hr_parts=parts)
    assert list(out["rank"]) == [2, 1]
    assert list(out["mechanism"]) == ["wet_grip", "film"]
    by_total = segment_statistics(_segments([1, 2]), segment_id_grid=seg, hr=wet + film, hr_parts=parts,
                                  rank_by="hr_cell_p95")
    assert list(by_total["rank"]) == [1, 2]
    assert set(RANK_FIELDS) >= {"hr_film_p95", "hr_film_max", "hr_film_mean", "film_exposures_per_year"}


def test_segment_without_any_risk_has_no_mechanism():
    seg = np.array([[1, 1, 2, 2]], dtype=float)
    zero = np.zeros((1, 4))
    film = np.array([[0.0, 0.0, 0.01, 0.0]])
    parts = {"dry": zero, "wet_grip": zero, "film": film}
    out = segment_statistics(_segments([1, 2]), segment_id_grid=seg, hr=film, hr_parts=parts)
    assert pd.isna(out.loc[0, "mechanism"]) and out.loc[1, "mechanism"] == "film"


def _two_bumps():
    """A rut (film part 0.04 at its peak) and a polished patch (wet grip, total 0.05 at its peak)."""
    shape = (40, 160)
    rows, cols = np.indices(shape)
    x, y = (cols + 0.5) * CELL, (rows + 0.5) * CELL

    def bump(cx, cy):
        return np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / 2.0)

    parts = {"dry": np.full(shape, 1e-5), "wet_grip": 2e-4 + 0.05 * bump(10.0, 5.0),
             "film": 0.04 * bump(30.0, 5.0)}
    return parts, sum(parts.values()), x


def _disc_area_check(area_m2, radius_m):
    """A rasterised disc of *radius_m*: its area within one cell's width of the perimeter."""
    assert abs(area_m2 - math.pi * radius_m ** 2) < 2 * math.pi * radius_m * CELL


def test_the_default_hotspot_threshold_is_one_pass_in_a_hundred_for_either_part():
    # the project lead's choice (issue 8): one threshold, 0.01 per pass, film or total
    from hydrorisk_gis.commands.package import _HOTSPOT_THRESHOLD
    from hydrorisk_gis.ops.aggregate import hotspot_threshold_for

    assert DEFAULT_HOTSPOT_THRESHOLD == _HOTSPOT_THRESHOLD == 0.01
    assert hotspot_threshold_for("film", None) == hotspot_threshold_for("total", None) == 0.01
    assert hotspot_threshold_for("film", 0.003) == 0.003
    with pytest.raises(InvalidArgumentError, match="film or total"):
        hotspot_threshold_for("wet_grip", None)


def test_hotspots_on_the_film_part_find_the_rut_and_on_the_total_both_bumps():
    parts, hr, x = _two_bumps()
    film = find_hotspots(hr, transform=TRANSFORM, crs=26917, hr_parts=parts)  # defaults: film, 0.01
    assert len(film) == 1 and film.loc[0, "mechanism"] == "film"
    # closed form: film part 0.04·exp(−r²/2) ≥ 0.01 inside r = sqrt(2 ln 4) around x = 30 m
    _disc_area_check(film.loc[0, "area_m2"], math.sqrt(2 * math.log(0.04 / 0.01)))
    assert film.loc[0, "peak_x"] == pytest.approx(500000.0 + 30.0, abs=CELL)
    inside = parts["film"] >= 0.01
    assert film.loc[0, "hr_film_peak"] == pytest.approx(parts["film"].max())
    assert film.loc[0, "hr_film_mean"] == pytest.approx(parts["film"][inside].mean())
    assert film.loc[0, "mean_hr"] == pytest.approx(hr[inside].mean())
    assert (film.loc[0, "hr_dry_mean"] + film.loc[0, "hr_wet_grip_mean"] + film.loc[0, "hr_film_mean"]
            == pytest.approx(film.loc[0, "mean_hr"], rel=1e-12))
    assert "hydroplaning" in film.loc[0, "cause"]
    # the same threshold on the total: the patch (wet grip, total 0.05 peak) ranks first, the rut second
    total = find_hotspots(hr, transform=TRANSFORM, crs=26917, hr_parts=parts, on="total")  # default 0.01
    assert list(total["mechanism"]) == ["wet_grip", "film"]
    assert list(total["peak_x"]) == pytest.approx([500000.0 + 10.0, 500000.0 + 30.0], abs=CELL)
    # closed forms: 2.1e-4 + 0.05·exp(−r²/2) ≥ 0.01 (patch), 2.1e-4 + 0.04·exp(−r²/2) ≥ 0.01 (rut)
    _disc_area_check(total.loc[0, "area_m2"], math.sqrt(2 * math.log(0.05 / (0.01 - 2.1e-4))))
    _disc_area_check(total.loc[1, "area_m2"], math.sqrt(2 * math.log(0.04 / (0.01 - 2.1e-4))))


def test_film_hotspots_are_ranked_by_the_film_peak_and_labelled_by_the_summed_part():
    hr_shape = (3, 9)
    wet = np.zeros(hr_shape)
    film = np.zeros(hr_shape)
    # hotspot A (columns 0-1): film 2e-4 and 3e-4 under wet grip 0.04 each -> larger total, mechanism wet_grip
    film[1, 0:2] = [2e-4, 3e-4]
    wet[1, 0:2] = 0.04
    # hotspot B (columns 5-7): film 5e-4 peak, little wet grip -> ranked first, mechanism film
    film[1, 5:8] = [2e-4, 5e-4, 2e-4]
    wet[1, 5:8] = 1e-5
    parts = {"dry": np.zeros(hr_shape), "wet_grip": wet, "film": film}
    out = find_hotspots(wet + film, transform=TRANSFORM, crs=26917, threshold=1e-4, hr_parts=parts)
    assert len(out) == 2
    assert list(out["hr_film_peak"]) == [5e-4, 3e-4]
    assert list(out["mechanism"]) == ["film", "wet_grip"]
    assert out.loc[1, "peak_hr"] > out.loc[0, "peak_hr"]  # the total would have ranked them the other way


def test_wft_class_split_matches_the_terms_of_eq14():
    rng = np.random.default_rng(3)
    n_v, n_w, n = 3, 4, 50
    hp = rng.random((n_v, n_w, n))
    shares = np.array([0.6, 0.3, 0.1])
    p_w = rng.random((n_w, n))
    p_w /= p_w.sum(axis=0)
    mechanism = rng.integers(1, 3, size=(n_w, n)).astype(float)
    mechanism[0] = 0  # the dry class
    mechanism[2, :5] = np.nan  # unknown WFT: left out
    out = wft_class_split(hp, shares, p_w, mechanism)
    brute = np.zeros((n_w, 3))
    for w in range(n_w):
        for c in range(n):
            if not np.isfinite(mechanism[w, c]):
                continue
            brute[w, int(mechanism[w, c])] += sum(hp[v, w, c] * shares[v] for v in range(n_v)) * p_w[w, c]
    np.testing.assert_allclose(out, brute, rtol=1e-12)
    # Eq. 14 summed over every class and mechanism, with nothing left out, is Σ_cells H_R
    full = wft_class_split(hp, shares, p_w, np.nan_to_num(mechanism, nan=1.0))
    assert full.sum() == pytest.approx(np.einsum("v,vwn,wn->", shares, hp, p_w), rel=1e-12)
    assert np.all(out[0, 1:] == 0)  # the dry class has only a dry part
    with pytest.raises(InvalidArgumentError, match="shapes"):
        wft_class_split(hp, shares[:2], p_w, mechanism)
