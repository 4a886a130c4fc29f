"""``hydrorisk wft --solver hybrid``: kinematic everywhere, local-inertial in hot-spot windows."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from conftest import write_geotiff
from hydrorisk_gis.cli import main
from hydrorisk_gis.ops.wft import compute_routing, open_surface
from hydrorisk_gis.ops.wft.hybrid import edge_inflow_m3_s, hot_windows, solve_hybrid

DX = 0.25
I_MM_H = 150.0


def _write(path, z, crs):
    return write_geotiff(path, z, crs=crs, transform=from_origin(500000.0, 3000000.0, DX, DX), nodata=-9999.0,
                         nonfinite_to_nodata=True)


def _read(path, band=1):
    with rasterio.open(path) as src:
        return src.read(band, masked=True).astype(np.float64).filled(np.nan)


def _rutted(nr=40, nc=120, grade=0.02, cross=0.02, rut_row=22, rut_mm=8.0):
    """Plane falling east (grade) and south (cross-slope) with a Gaussian rut along the grade."""
    r, c = np.mgrid[0:nr, 0:nc]
    z = 10.0 - grade * c * DX - cross * r * DX
    return z - rut_mm / 1000.0 * np.exp(-(((r - rut_row) * DX) / 0.3) ** 2)


def _wft(tmp_path, surface, solver, *extra, intensity_mm_h=I_MM_H):
    out, report = tmp_path / f"wft_{solver}.tif", tmp_path / f"report_{solver}.json"
    status = main(["wft", str(surface), "-o", str(out), "--intensity", str(intensity_mm_h), "--solver", solver,
                   "--report", str(report), *extra])
    assert status == 0
    return _read(out), json.loads(report.read_text()), out


# --------------------------------------------------------------------------- windows
def test_hot_windows_group_merge_clip_and_cover():
    hot = np.zeros((60, 80), bool)
    hot[10:12, 10:14] = True      # blob A
    hot[10:12, 20:22] = True      # blob B: 8 cells from A -> one group with pad 4
    hot[40:45, 70:80] = True      # blob C at the east edge
    hot[0, 40] = True             # blob D at the north edge
    pad = 4
    wins = hot_windows(hot, pad_cells=pad)
    assert len(wins) == 3
    boxes = {(w.r0, w.r1, w.c0, w.c1) for w in wins}
    assert (6, 16, 6, 26) in boxes            # A+B, padded by 4 on every side
    assert (36, 49, 66, 80) in boxes          # C clipped at the east edge
    assert (0, 5, 36, 45) in boxes            # D clipped at the north edge
    for w in wins:
        # interior = window minus the padding, except on the grid edge
        assert w.ir0 == (w.r0 if w.r0 == 0 else w.r0 + pad) and w.ic1 == (w.c1 if w.c1 == 80 else w.c1 - pad)
    # every hot cell is in an interior; windows do not overlap
    covered = np.zeros_like(hot, dtype=int)
    inner = np.zeros_like(hot)
    for w in wins:
        covered[w.r0:w.r1, w.c0:w.c1] += 1
        inner[w.ir0:w.ir1, w.ic0:w.ic1] = True
    assert covered.max() == 1
    assert inner[hot].all()


def test_hot_windows_overlapping_boxes_are_merged():
    # an L of hot cells and a blob inside its bounding box but far from its cells:
    # the padded boxes overlap, so they become one rectangle
    hot = np.zeros((50, 50), bool)
    hot[5, 5:45] = True
    hot[5:45, 44] = True
    hot[40, 8] = True
    wins = hot_windows(hot, pad_cells=2)
    assert len(wins) == 1
    w = wins[0]
    assert (w.r0, w.r1, w.c0, w.c1) == (3, 47, 3, 47)
    assert hot_windows(np.zeros((5, 5), bool), pad_cells=3) == []


def test_edge_inflow_is_the_rain_upstream_of_the_window(tmp_path, utm_crs):
    # plane falling east only: every row's inflow through the window's west edge is the
    # rain on the c0 cells upstream of it (conservation), none elsewhere
    nr, nc = 20, 60
    z = 10.0 - 0.03 * np.mgrid[0:nr, 0:nc][1] * DX
    surf = _write(tmp_path / "plane.tif", z, utm_crs)
    routing = compute_routing(open_surface(surf))
    try:
        from hydrorisk_gis.ops.tiling import Tile

        bands = routing.read(Tile(0, 0, 0, nr, 0, nc), ["sca_m", "flow_dir_rad"])
    finally:
        routing.close()
    from hydrorisk_gis.ops.wft.hybrid import Window

    win = Window(5, 15, 20, 40, 5, 15, 20, 40)
    i = I_MM_H / 3.6e6
    inflow = edge_inflow_m3_s(win, np.ones((nr, nc), bool), bands["sca_m"], bands["flow_dir_rad"], rain_m_s=i,
                              dx_m=DX, inset_cells=2)
    assert inflow[:, 2] == pytest.approx(np.full(10, i * 20 * DX * DX), rel=1e-6)
    inflow[:, 2] = 0.0
    assert np.abs(inflow).max() < 1e-12 * i


# --------------------------------------------------------------------------- solver
def test_steep_plane_hybrid_equals_kinematic(tmp_path, utm_crs):
    r, c = np.mgrid[0:30, 0:50]
    surf = _write(tmp_path / "steep.tif", 10.0 - 0.05 * c * DX - 0.03 * r * DX, utm_crs)
    kin, kin_rep, _ = _wft(tmp_path, surf, "kinematic", "--velocity", intensity_mm_h=60.0)
    hyb, hyb_rep, hyb_path = _wft(tmp_path, surf, "hybrid", "--velocity", intensity_mm_h=60.0)
    assert kin_rep["min_slope_cells"] == 0 and np.nanmax(kin) < 2.0   # no hot spot at all
    assert hyb_rep["hybrid_windows"] == 0 and hyb_rep["hybrid_cells"] == 0
    np.testing.assert_array_equal(hyb, kin)
    for band in (2, 3):
        np.testing.assert_array_equal(_read(hyb_path, band), _read(tmp_path / "wft_kinematic.tif", band))
    assert hyb_rep["mass_balance_error"] == kin_rep["mass_balance_error"]


def test_rut_hybrid_matches_dynamic_and_leaves_the_rest_kinematic(tmp_path, utm_crs):
    surf = _write(tmp_path / "rut.tif", _rutted(), utm_crs)
    depth = tmp_path / "depth.tif"
    kin, kin_rep, _ = _wft(tmp_path, surf, "kinematic")
    dyn, _, _ = _wft(tmp_path, surf, "dynamic")
    hyb, rep, _ = _wft(tmp_path, surf, "hybrid", "--velocity", "--depth-out", str(depth))
    # the rut line, away from the divide (west) and the outfall (east)
    rut = (slice(21, 24), slice(40, 110))
    k, d, h = (np.nanmax(a[rut], axis=0) for a in (kin, dyn, hyb))
    assert np.all(k > 1.3 * d)                       # the kinematic one-cell concentration
    assert np.all(np.abs(h - d) <= 0.15 * d)         # hybrid ≈ full dynamic in the rut
    assert np.all(h < 0.85 * k)
    # the windows: cells outside every padded box of the hot cells are kinematic, bit for bit
    hot = kin > 2.0
    assert kin_rep["min_slope_cells"] == 0
    pad = 12  # 3 m / 0.25 m
    rows, cols = np.nonzero(hot)
    near = np.zeros_like(hot)
    near[max(0, rows.min() - pad):rows.max() + 1 + pad, max(0, cols.min() - pad):cols.max() + 1 + pad] = True
    np.testing.assert_array_equal(hyb[~near], kin[~near])
    # hot cells were replaced (a dynamic value can coincide with the kinematic one in float32)
    assert np.mean(hyb[hot] != kin[hot]) > 0.99
    assert rep["hybrid_windows"] >= 1 and rep["hybrid_cells"] >= hot.sum()
    # report: the kinematic balance, and every field the other solvers give
    for key in ("solver", "cells", "rain_rate_m3_s", "outflow_rate_m3_s", "rain_volume_m3", "outflow_volume_m3",
                "storage_m3", "mass_balance_error", "steady_state", "wall_s", "min_slope_cells", "volume_basis",
                "hybrid_windows", "hybrid_cells", "hybrid_dynamic_wall_s", "wft_max_mm"):
        assert key in rep, key
    assert rep["solver"] == "hybrid" and "kinematic" in rep["volume_basis"]
    assert rep["rain_rate_m3_s"] == pytest.approx(I_MM_H / 3.6e6 * 40 * 120 * DX * DX)
    assert abs(rep["mass_balance_error"]) < 1e-12
    assert rep["hybrid_window_mass_balance_max"] < 1e-10 and rep["hybrid_windows_not_steady"] == 0
    water = _read(depth)
    assert rep["storage_m3"] == pytest.approx(np.nansum(water) * DX * DX, rel=1e-6)
    assert rep["wft_max_mm"] == pytest.approx(np.nanmax(hyb), rel=1e-6)


def test_hybrid_upstream_inflow_matters(tmp_path, utm_crs):
    # the window edge is upstream of the rut: without the kinematic inflow the rut film
    # is too thin (the water from above the window is missing)
    from hydrorisk_gis.ops import wft as ops

    surf = _write(tmp_path / "rut.tif", _rutted(), utm_crs)
    dyn, _, _ = _wft(tmp_path, surf, "dynamic", "--mannings-n", "0.015")  # the same n as the hybrid runs below
    films = {}
    for flow in (True, False):
        options = ops.WftOptions(intensity_mm_h=I_MM_H, solver="hybrid", mannings_n=0.015)
        out = tmp_path / f"h{flow}.tif"
        solve_hybrid(ops.prepare_job(surf, out, options), inflow=flow)
        films[flow] = _read(out)
    rut = (slice(21, 24), slice(40, 110))
    d = np.nanmax(dyn[rut], axis=0)
    err_with = np.abs(np.nanmax(films[True][rut], axis=0) / d - 1).max()
    err_without = np.abs(np.nanmax(films[False][rut], axis=0) / d - 1).max()
    assert err_with < 0.05 < err_without


def test_hybrid_cli_errors(tmp_path, utm_crs, capsys):
    surf = _write(tmp_path / "rut.tif", _rutted(nr=20, nc=30, rut_row=10), utm_crs)
    for args in (["--hybrid-pad-m", "-1"], ["--hybrid-wft-mm", "nan"], ["--laminar"]):
        out = tmp_path / "x.tif"
        status = main(["wft", str(surf), "-o", str(out), "--intensity", "50", "--solver", "hybrid", *args])
        assert status == 2
        assert not out.exists()
        assert capsys.readouterr().err.strip().count("\n") == 0
