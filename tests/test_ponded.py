"""Ponds in the WFT rasters (issue 9 item 4): a filled depression deeper than
``ponded_min_mm`` is flagged (band ``ponded``), its whole depth is band
``ponded_depth_mm``, and it adds only ``ponded_min_mm`` to the film; a shallower one (a
bird bath) is film as before, bit for bit. Checked against the fill level worked out
by hand on a plane with a pit, and ``ponded_area_m2`` per segment against a count."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin
from shapely.geometry import LineString

from hydrorisk_gis.io import contracts
from hydrorisk_gis.io.contracts import check_file
from hydrorisk_gis.kernels.sheetflow import film_thickness_mm
from hydrorisk_gis.ops import wft as ops
from hydrorisk_gis.ops.aggregate import segment_statistics

DX = 0.25
GRADE = 0.02  # the plane falls east: 5 mm per cell
TXD_MM = 0.2 + 0.8 * 0.9  # ETD of MPD 0.9 mm (ASTM E1845)


def _write(path, z, crs):
    with rasterio.open(path, "w", driver="GTiff", width=z.shape[1], height=z.shape[0], count=1, dtype="float64",
                       crs=crs, transform=from_origin(500000.0, 3000000.0, DX, DX), nodata=-9999.0) as dst:
        dst.write(z, 1)
    return path


def _bands(path):
    with rasterio.open(path) as src:
        return {d: src.read(i + 1, masked=True).astype(np.float64).filled(np.nan)
                for i, d in enumerate(src.descriptions)}


def _pit_plane(nr=30, nc=60, *, pit_depth_m=2.5, pit=(slice(10, 20), slice(20, 30)), bath=(5, 40)):
    """A plane falling east with a box pit and a one-cell bird bath 8 mm deep at *bath*."""
    c = np.arange(nc)[None, :] + np.zeros((nr, 1))
    z = 10.0 - GRADE * DX * c
    z[pit] -= pit_depth_m
    z[bath] -= 0.008
    return z


def test_the_kernel_rule_caps_the_pond_and_keeps_shallow_ones_exact():
    h = np.array([0.0005, 0.0005, 0.0005, 0.0005])
    dp = np.array([0.0, 0.004, 0.010, 2.5])
    capped = film_thickness_mm(h, dp, 0.92, ponded_cap_mm=10.0)
    plain = film_thickness_mm(h, dp, 0.92)
    np.testing.assert_array_equal(capped[:3], plain[:3])  # at or below the cap: the same arithmetic
    assert capped[3] == pytest.approx(1000 * (0.0005 + 0.010) - 0.92)
    assert plain[3] == pytest.approx(1000 * (0.0005 + 2.5) - 0.92)  # what a 2.5 m sink used to read
    assert np.all(np.diff(film_thickness_mm(0.0005, np.linspace(0, 0.05, 51), 0.92, ponded_cap_mm=10.0)) >= 0)


def test_a_deep_pit_is_flagged_and_not_read_as_a_film(tmp_path, utm_crs):
    z = _pit_plane()
    surf = _write(tmp_path / "pit.tif", z, utm_crs)
    reports, bands = {}, {}
    for name, cap in (("capped", 10.0), ("uncapped", 1e9)):
        out = tmp_path / f"{name}.tif"
        reports[name] = ops.compute_wft(surf, out, ops.WftOptions(intensity_mm_h=100.0, mpd_mm=0.9,
                                                                  ponded_min_mm=cap))
        bands[name] = _bands(out)
    b, u = bands["capped"], bands["uncapped"]
    assert list(b) == ["wft_mm", "ponded_depth_mm", "ponded"]
    check_file(tmp_path / "capped.tif", contracts.WFT)  # the stage file's contract (io.contracts)
    # the pit fills to its spill level: the lowest cell on its rim, column 30 (hand-worked)
    cols = np.arange(z.shape[1])
    expected_pit_mm = 1000.0 * ((10.0 - GRADE * DX * 30) - (10.0 - GRADE * DX * cols[20:30] - 2.5))
    np.testing.assert_allclose(b["ponded_depth_mm"][10:20, 20:30], np.broadcast_to(expected_pit_mm, (10, 10)),
                               atol=1e-3)
    assert b["ponded_depth_mm"][5, 40] == pytest.approx(3.0, abs=1e-6)  # the bird bath: 8 mm - 5 mm of grade
    pond = b["ponded_depth_mm"] > 10.0
    np.testing.assert_array_equal(b["ponded"], pond.astype(float))
    assert pond.sum() == 100 and reports["capped"]["ponded_cells"] == 100
    assert reports["uncapped"]["ponded_cells"] == 0 and reports["capped"]["ponded_min_mm"] == 10.0
    # off the pond (bird bath included) the film is what it was, bit for bit
    np.testing.assert_array_equal(b["wft_mm"][~pond], u["wft_mm"][~pond])
    assert b["wft_mm"][5, 40] == pytest.approx(u["wft_mm"][5, 40]) and b["wft_mm"][5, 40] > 3.0 - TXD_MM
    # on it: the uncapped film less the pond below 10 mm, i.e. the sheet flow + 10 mm
    np.testing.assert_allclose(b["wft_mm"][pond], u["wft_mm"][pond] - (b["ponded_depth_mm"][pond] - 10.0), atol=2e-3)
    assert np.nanmax(u["wft_mm"]) > 2400 and np.nanmax(b["wft_mm"][pond]) < 20.0
    assert reports["capped"]["wft_max_mm"] < 20.0


def test_the_dynamic_film_is_capped_the_same_way(tmp_path, utm_crs):
    pit = (slice(8, 11), slice(15, 18))
    z = _pit_plane(nr=20, nc=30, pit_depth_m=0.03, pit=pit, bath=(4, 24))
    surf = _write(tmp_path / "pit.tif", z, utm_crs)
    out = {}
    for name, cap in (("capped", 10.0), ("uncapped", 1e9)):
        path = tmp_path / f"{name}.tif"
        rep = ops.compute_wft(surf, path, ops.WftOptions(intensity_mm_h=150.0, solver="dynamic", ponded_min_mm=cap))
        assert rep["steady_state"]
        out[name] = _bands(path)
    b, u = out["capped"], out["uncapped"]
    pond = b["ponded"] == 1
    assert pond.sum() > 0 and (b["ponded_depth_mm"][pond] > 10).all()
    np.testing.assert_array_equal(b["wft_mm"][~pond], u["wft_mm"][~pond])
    np.testing.assert_allclose(b["wft_mm"][pond], u["wft_mm"][pond] - (b["ponded_depth_mm"][pond] - 10.0), atol=1e-3)


def test_ponded_area_per_segment_counts_the_pond_cells(utm_crs):
    rng = np.random.default_rng(3)
    shape = (12, 20)
    seg = np.full(shape, np.nan)
    seg[2:6, :] = 1
    seg[6:10, :] = 2
    ponded = (rng.random(shape) < 0.2).astype(float)
    hr = rng.random(shape) * 1e-3
    segments = gpd.GeoDataFrame({"segment_id": [1, 2, 3]},
                                geometry=[LineString([(0, 0), (1, 0)])] * 3, crs=utm_crs)
    out = segment_statistics(segments, segment_id_grid=seg, hr=hr, cell_area_m2=DX * DX, rank_by="hr_cell_p95",
                             ponded=ponded)
    for sid, rows in ((1, slice(2, 6)), (2, slice(6, 10))):
        expected = ponded[rows, :].sum() * DX * DX
        assert out.loc[out.segment_id == sid, "ponded_area_m2"].item() == pytest.approx(expected)
    assert out.loc[out.segment_id == 3, "ponded_area_m2"].item() == 0.0  # no cells at all
    without = segment_statistics(segments, segment_id_grid=seg, hr=hr, cell_area_m2=DX * DX, rank_by="hr_cell_p95")
    assert "ponded_area_m2" not in without.columns


@pytest.mark.parametrize("model", ["gallaway", "pavdrn", "nasa"])
def test_a_capped_pond_is_a_film_with_a_finite_hydroplaning_speed(model):
    from hydrorisk_gis.kernels.tires import hydroplaning_speed

    pond_film_mm = 1000 * 0.0002 + 10.0 - TXD_MM  # 0.2 mm of sheet flow over a capped pond
    assert pond_film_mm > 0.5  # above the wet-grip threshold (DESIGN §5): the film mechanism
    kw = dict(model=model, tire_pressure_kpa=207.0, tread_depth_mm=4.8, txd_mm=TXD_MM)
    capped = float(hydroplaning_speed(pond_film_mm, **kw))
    assert np.isfinite(capped) and 0 < capped < 150
    # uncapped, a 2.5 m sink pushed the depth-dependent regressions 22 % lower still (docs/wft.md)
    deep = float(hydroplaning_speed(pond_film_mm + 2490.0, **kw))
    assert deep <= capped
    if model != "nasa":  # both scale with Gallaway's A (DESIGN §5), WD and TXD in inches

        def a_factor(wd_mm):
            wd, txd = wd_mm / 25.4, TXD_MM / 25.4
            return max(10.409 / wd ** 0.06 + 3.507, (28.952 / wd ** 0.06 - 7.817) * txd ** 0.14)

        assert deep / capped == pytest.approx(a_factor(pond_film_mm + 2490.0) / a_factor(pond_film_mm), rel=1e-9)


def test_ponded_area_reaches_the_agency_table_in_both_unit_systems(utm_crs):
    from hydrorisk_gis.ops.agency_tables import segments_table
    from hydrorisk_gis.kernels.units import M_PER_FT

    shape = (4, 10)
    seg = np.ones(shape)
    ponded = np.zeros(shape)
    ponded[1:3, 2:5] = 1  # 6 cells
    segments = gpd.GeoDataFrame({"segment_id": [1], "road_id": ["A"], "direction": [1], "lane_index": [1],
                                 "station_from_m": [0.0], "station_to_m": [10.0]},
                                geometry=[LineString([(500000, 3000000), (500010, 3000000)])], crs=utm_crs)
    stats = segment_statistics(segments, segment_id_grid=seg, hr=np.full(shape, 1e-4), cell_area_m2=DX * DX,
                               rank_by="hr_cell_p95", ponded=ponded)
    si = segments_table(stats, units="si")
    us = segments_table(stats, units="us")
    assert si["ponded_area_m2"].item() == pytest.approx(6 * DX * DX)
    assert us["ponded_area_ft2"].item() == pytest.approx(6 * DX * DX / M_PER_FT ** 2, rel=1e-6)
