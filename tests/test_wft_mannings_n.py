"""Manning n per surface type: the ``hydrorisk mannings-n`` raster, the config defaults,
and every WFT solver fed the raster.

Answers from outside the code:
- the FDOT table (FDOT Roadway Design Office, *Design Guidance: Hydroplaning Risk
  Analysis*, 2014, the PAVDRN pavement table: PCC 0.031, DGAC 0.0327, OGAC 0.0355);
- the kinematic plane h = (n·i·x/√S)^(3/5) with the *local* n (DESIGN §4.1; on a plane
  draining along the grid rows each flow line keeps its own n, so each strip of
  surface type follows its own analytic film);
- PAVDRN's point formula WFT = (n·L·I/(36.1·√S))^0.6 − MTD (NCHRP Web Doc 16);
- tiled == untiled (kinematic: bit for bit; dynamic: the same steady state);
- a uniform raster n gives the scalar-n answer.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from conftest import write_geotiff
from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import ConfigError
from hydrorisk_gis.io.config import check_config, validate_config

DX = 0.25
SLOPE = 0.02
#: FDOT 2014 hydroplaning guidance, pavement table (Manning n).
FDOT_PCC, FDOT_DGAC, FDOT_OGAC = 0.031, 0.0327, 0.0355
NR, NC = 24, 64
#: strips of surface code: rows 0-9 OGAC (2), rows 10-19 PCC (3), rows 20-23 no code (shoulder)
OGAC_ROWS, PCC_ROWS, SHOULDER_ROWS = slice(0, 10), slice(10, 20), slice(20, 24)


def _write(path, bands, crs, *, nodata=-9999.0, dtype="float32"):
    bands = bands if isinstance(bands, dict) else {"band_1": bands}
    return write_geotiff(path, bands, crs=crs, transform=from_origin(500000.0, 3000000.0, DX, DX), dtype=dtype,
                         nodata=nodata, nonfinite_to_nodata=True)


def _read(path, band=1):
    with rasterio.open(path) as src:
        return src.read(band, masked=True).astype(np.float64).filled(np.nan)


def _plane_east(nr=NR, nc=NC, slope=SLOPE):
    """A plane falling east: flow along the rows, divide at the west edge, x = (col + 0.5)·DX."""
    _, c = np.mgrid[0:nr, 0:nc]
    return 10.0 - slope * c * DX, (c + 0.5) * DX


def _operating(tmp_path, crs, nr=NR, nc=NC, *, ogac_rows=OGAC_ROWS, pcc_rows=PCC_ROWS):
    code = np.full((nr, nc), np.nan)
    code[ogac_rows] = 2
    code[pcc_rows] = 3
    speed = np.where(np.isfinite(code), 100.0, np.nan)
    return _write(tmp_path / "operating.tif", {"speed_kmh": speed, "surface_code": code}, crs, nodata=float("nan"))


def _n_raster(tmp_path, operating, *extra):
    out = tmp_path / "mannings_n.tif"
    assert main(["mannings-n", str(operating), "-o", str(out), "--surface-type", "0:default:UNKNOWN",
                 "--surface-type", "2:default:OGAC", "--surface-type", f"3:{FDOT_PCC}:PCC", *extra]) == 0
    return out


def _wft(tmp_path, surface, solver, n_arg, *extra, intensity_mm_h=100.0, tag=""):
    out, report = tmp_path / f"wft_{solver}{tag}.tif", tmp_path / f"rep_{solver}{tag}.json"
    assert main(["wft", str(surface), "-o", str(out), "--intensity", str(intensity_mm_h), "--solver", solver,
                 "--mannings-n", str(n_arg), "--report", str(report), *extra]) == 0
    return _read(out), json.loads(report.read_text())


def _expected_depth_mm(n, x_m, intensity_mm_h, slope=SLOPE):
    return 1000.0 * (n * intensity_mm_h / 3.6e6 * x_m / math.sqrt(slope)) ** 0.6


# --------------------------------------------------------------------------- the raster
def test_raster_takes_each_codes_n_and_the_off_lane_n(tmp_path, utm_crs):
    n_path = _n_raster(tmp_path, _operating(tmp_path, utm_crs))
    with rasterio.open(n_path) as src:
        assert src.descriptions == ("mannings_n",) and src.dtypes == ("float32",)
        assert src.shape == (NR, NC) and src.crs == utm_crs
    n = _read(n_path)
    assert np.all(n[OGAC_ROWS] == np.float32(FDOT_OGAC))
    assert np.all(n[PCC_ROWS] == np.float32(FDOT_PCC))
    assert np.all(n[SHOULDER_ROWS] == np.float32(FDOT_DGAC))  # UNKNOWN = DGAC on cells without a code
    # an explicit off-lane n wins
    out = tmp_path / "n2.tif"
    assert main(["mannings-n", str(tmp_path / "operating.tif"), "-o", str(out), "--surface-type", "2:0.04",
                 "--surface-type", "3:0.02", "--off-lane-n", "0.05"]) == 0
    n2 = _read(out)
    assert np.all(n2[OGAC_ROWS] == np.float32(0.04)) and np.all(n2[SHOULDER_ROWS] == np.float32(0.05))


@pytest.mark.parametrize("args, expect", [
    (["--surface-type", "2:0.0355"], "surface_code(s) [3] with no Manning n"),
    (["--surface-type", "2:0.0355", "--surface-type", "3:0"], "Manning n must be in (0, 0.1]"),
    (["--surface-type", "2:0.0355", "--surface-type", "3:default:ASPHALTX"], "no default n for 'ASPHALTX'"),
    (["--surface-type", "2:0.0355", "--surface-type", "2:0.031"], "code 2 is given twice"),
    (["--surface-type", "two:0.0355"], "CODE must be an integer"),
])
def test_raster_errors_are_one_line_and_leave_no_file(tmp_path, utm_crs, capsys, args, expect):
    operating = _operating(tmp_path, utm_crs)
    out = tmp_path / "n.tif"
    assert main(["mannings-n", str(operating), "-o", str(out), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err, err
    assert not out.exists()


def test_operating_without_surface_code_is_an_error(tmp_path, utm_crs, capsys):
    other = _write(tmp_path / "op.tif", {"speed_kmh": np.full((4, 4), 90.0)}, utm_crs)
    assert main(["mannings-n", str(other), "-o", str(tmp_path / "n.tif"), "--surface-type", "1:0.03"]) == 2
    assert "has no band surface_code" in capsys.readouterr().err


# --------------------------------------------------------------------------- the config
def test_config_defaults_per_surface_name_and_override():
    demo = {"demo": {"enabled": True}}  # a config needs its inputs or the demo; n does not depend on them
    cfg = validate_config(demo)
    derived = check_config(cfg)
    names = {t["code"]: t["name"] for t in cfg["surface_types"]}
    by_name = {names[c]: n for c, n in derived["mannings_n_by_code"].items()}
    assert by_name["PCC"] == FDOT_PCC and by_name["DGAC"] == FDOT_DGAC and by_name["OGAC"] == FDOT_OGAC
    assert by_name["UNKNOWN"] == FDOT_DGAC and derived["off_lane_mannings_n"] == FDOT_DGAC
    # derived values stay inside FDOT's asphalt range (they are not extrapolated)
    assert FDOT_DGAC <= by_name["SMA"] <= FDOT_OGAC and FDOT_DGAC <= by_name["CHIPSEAL"] <= FDOT_OGAC
    # absent mannings_n -> the name's default (case-insensitive), filled in place; a given one wins
    cfg = validate_config({**demo, "surface_types": [
        {"code": 0, "name": "unknown", "f60": 0.3, "mu_dry": 0.8},
        {"code": 1, "name": "ogac", "f60": 0.35, "mu_dry": 0.8},
        {"code": 7, "name": "GROOVED", "f60": 0.4, "mu_dry": 0.9, "mannings_n": 0.04}]})
    derived = check_config(cfg)
    assert derived["mannings_n_by_code"] == {0: FDOT_DGAC, 1: FDOT_OGAC, 7: 0.04}
    assert cfg["surface_types"][1]["mannings_n"] == FDOT_OGAC
    # the override replaces every cell's n
    cfg = validate_config({**demo, "wft": {"mannings_n": 0.015}})
    derived = check_config(cfg)
    assert set(derived["mannings_n_by_code"].values()) == {0.015} and derived["off_lane_mannings_n"] == 0.015


def test_config_unknown_name_without_n_is_an_error():
    cfg = validate_config({"surface_types": [{"code": 1, "name": "GROOVED", "f60": 0.4, "mu_dry": 0.9}]})
    with pytest.raises(ConfigError, match=r"surface_types\.0 \(GROOVED\): no mannings_n"):
        check_config(cfg)
    with pytest.raises(ConfigError, match=r"surface_types\.0\.mannings_n"):
        validate_config({"surface_types": [{"code": 1, "name": "DGAC", "f60": 0.4, "mu_dry": 0.9,
                                            "mannings_n": 0.5}]})


# --------------------------------------------------------------------------- the solvers
def test_kinematic_follows_each_strips_n_and_tiling_does_not_matter(tmp_path, utm_crs):
    z, x = _plane_east()
    surface = _write(tmp_path / "plane.tif", z, utm_crs, dtype="float64")  # exact slope
    n_path = _n_raster(tmp_path, _operating(tmp_path, utm_crs))
    untiled, rep = _wft(tmp_path, surface, "kinematic", n_path, "--tile-size", "1024")
    tiled, _ = _wft(tmp_path, surface, "kinematic", n_path, "--tile-size", "16", "--workers", "2", tag="_tiled")
    assert np.array_equal(untiled, tiled, equal_nan=True)
    assert rep["mannings_n"] == str(n_path)
    for rows, n in ((OGAC_ROWS, FDOT_OGAC), (PCC_ROWS, FDOT_PCC), (SHOULDER_ROWS, FDOT_DGAC)):
        expected = _expected_depth_mm(n, x[rows], 100.0)
        assert np.abs(untiled[rows] / expected - 1).max() < 1e-5  # float32 output
    # the rougher strip carries the thicker film: (0.0355 / 0.031)^0.6 = 1.085
    assert untiled[5, 40] / untiled[15, 40] == pytest.approx((FDOT_OGAC / FDOT_PCC) ** 0.6, rel=1e-5)


def test_pavdrn_uses_the_raster_n(tmp_path, utm_crs):
    z, x = _plane_east()
    surface = _write(tmp_path / "plane.tif", z, utm_crs, dtype="float64")  # exact slope
    n_path = _n_raster(tmp_path, _operating(tmp_path, utm_crs))
    wft, _ = _wft(tmp_path, surface, "pavdrn", n_path, "--mpd-mm", "0.5", intensity_mm_h=80.0)
    txd = 0.2 + 0.8 * 0.5
    for rows, n in ((OGAC_ROWS, FDOT_OGAC), (PCC_ROWS, FDOT_PCC)):
        expected = np.maximum((n * x[rows] * 80.0 / (36.1 * math.sqrt(SLOPE))) ** 0.6 - txd, 0.0)
        np.testing.assert_allclose(wft[rows], expected, rtol=1e-5, atol=1e-5)


def test_dynamic_with_raster_n_reaches_each_strips_film_tiled_or_not(tmp_path, utm_crs):
    nr, nc = 44, 40
    ogac, pcc = slice(0, 18), slice(18, 36)  # rows 36-43: shoulder (no code)
    z, x = _plane_east(nr, nc, slope=0.05)  # steep: the local-inertial film is the kinematic one
    surface = _write(tmp_path / "plane.tif", z, utm_crs, dtype="float64")  # exact slope
    n_path = _n_raster(tmp_path, _operating(tmp_path, utm_crs, nr, nc, ogac_rows=ogac, pcc_rows=pcc))
    untiled, rep = _wft(tmp_path, surface, "dynamic", n_path, "--tile-size", "1024")
    tiled, rep_t = _wft(tmp_path, surface, "dynamic", n_path, "--tile-size", "16", "--workers", "2", tag="_tiled")
    assert rep["steady_state"] and rep_t["steady_state"] and rep_t["tiles"] == 9
    # the same steady state: the runs step differently (dt every step vs per exchange) and
    # stop at different steps, so they agree to the steady tolerance, not bit for bit (the
    # kernels' tiled == untiled with a raster n, bit for bit: test_wft_dynamic_tiled.py);
    # measured 3.8e-5 of the peak film
    diff = np.nanmax(np.abs(tiled - untiled)) / np.nanmax(untiled)
    assert diff < 1e-3, diff
    # the middle rows of each strip, away from the divide (x >= 3 m): each strip's own
    # analytic film (the free-outfall grid edges and the strip edges bend the rows near
    # them); measured 0.981-0.998 (OGAC rows), 0.992-0.998 (PCC rows)
    for rows, n in ((slice(6, 12), FDOT_OGAC), (slice(24, 30), FDOT_PCC)):
        cells = (rows, slice(12, nc - 1))
        ratio = untiled[cells] / _expected_depth_mm(n, x[cells], 100.0, slope=0.05)
        assert np.abs(ratio - 1).max() < 0.03, ratio
    # a uniform raster n gives the scalar-n run
    n_uniform = _write(tmp_path / "n_uniform.tif", np.full((nr, nc), 0.03125), utm_crs)  # exact in float32
    from_raster, _ = _wft(tmp_path, surface, "dynamic", n_uniform, tag="_uniform")
    from_scalar, _ = _wft(tmp_path, surface, "dynamic", "0.03125", tag="_scalar")
    np.testing.assert_allclose(from_raster, from_scalar, rtol=1e-9, atol=1e-9)


def test_hybrid_with_raster_n(tmp_path, utm_crs):
    """A rutted plane: the hot-spot windows read the raster n; uniform raster == scalar."""
    nr, nc = 32, 80
    r, c = np.mgrid[0:nr, 0:nc]
    z = 10.0 - 0.02 * c * DX - 0.02 * r * DX - 0.008 * np.exp(-(((r - 18) * DX) / 0.3) ** 2)
    surface = _write(tmp_path / "rut.tif", z, utm_crs)
    n_uniform = _write(tmp_path / "n_uniform.tif", np.full((nr, nc), 0.03125), utm_crs)
    from_raster, rep = _wft(tmp_path, surface, "hybrid", n_uniform, intensity_mm_h=150.0, tag="_r")
    from_scalar, _ = _wft(tmp_path, surface, "hybrid", "0.03125", intensity_mm_h=150.0, tag="_s")
    assert rep["hybrid_windows"] >= 1
    np.testing.assert_allclose(from_raster, from_scalar, rtol=1e-9, atol=1e-9)
    # the rougher surface: a thicker film in the rut and on the plane
    rough = _write(tmp_path / "n_rough.tif", np.full((nr, nc), 0.0625), utm_crs)
    from_rough, _ = _wft(tmp_path, surface, "hybrid", rough, intensity_mm_h=150.0, tag="_rough")
    rut = (slice(16, 21), slice(30, 70))
    assert np.nanmax(from_rough[rut]) > np.nanmax(from_scalar[rut])
    plane = (slice(2, 8), slice(30, 70))
    assert np.nanmedian(from_rough[plane] / from_scalar[plane]) == pytest.approx(2 ** 0.6, rel=0.02)
