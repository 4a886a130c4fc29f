"""Validation: the kinematic D-infinity film on planes with FDOT's Manning n, against the
analytic Manning plane and against Gallaway's regression (issue 8, item 5; docs/validation.md).

Sources of the numbers in this file:
- Gallaway et al. (1979), FHWA-RD-79-31, US units:
  WD [in] = 0.00338·TXD^0.11·L^0.43·I^0.59·S^−0.42 − TXD (TXD in, L ft, I in/h, S ft/ft);
  its worked values as quoted in DESIGN §4.3: TXD 0.5 mm, L 3.65 m, S 0.02 → 0.33 mm at
  25 mm/h and 0.75 mm at 50 mm/h;
- FDOT Roadway Design Office, *Design Guidance: Hydroplaning Risk Analysis* (2014), the
  PAVDRN pavement table: DGAC (dense-graded asphalt) MTD 0.91 mm, Manning n 0.0327;
- the kinematic plane (DESIGN §4.1): h = (n·i·x/√S)^(3/5), WFT = 1000·h − TXD, with
  TXD = ETD = 0.2 + 0.8·MPD (ASTM E1845), MPD 0.9 mm → 0.92 mm.

Measured (kinematic / Gallaway, S 0.02, MPD 0.9 mm, n 0.0327; "depth" = water over the
bottom of the texture, Gallaway's first term; WFT = above the texture):

=======  ========  ===========  =========  ==========
L (m)    I (mm/h)  depth ratio  WFT kin.   WFT Gall.
=======  ========  ===========  =========  ==========
3.65     12.5      0.812        0          0
3.65     25        0.817        0          0
3.65     50        0.823        0.180      0.417
3.65     100       0.829        0.747      1.092
7.3      12.5      0.913        0          0
7.3      25        0.920        0.180      0.276
7.3      50        0.926        0.747      0.881
7.3      100       0.932        1.607      1.791
=======  ========  ===========  =========  ==========

The band is wide on purpose: Gallaway's formula is an empirical regression fitted to
water depths measured on textured test surfaces under simulated rain; the kinematic
film is Manning's law with one n.  The exponents differ (depth ∝ L^0.43·S^−0.42·TXD^0.11
for Gallaway, ∝ L^0.6·S^−0.3 for Manning), so the ratio drifts with L (0.81 → 0.93 from
3.65 to 7.3 m) and the films above the texture, small differences of larger depths,
differ more (WFT ratio 0.43–0.90 where Gallaway's film exceeds 0.25 mm).  With the former
n 0.015 the depth ratio is 0.51–0.58 and the film above the texture is 0–0.37 of
Gallaway's (0 at 3.65 m / 50 mm/h, where Gallaway gives 0.42 mm).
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

SLOPE = 0.02
MPD_MM = 0.9
TXD_MM = 0.2 + 0.8 * MPD_MM  # ASTM E1845 ETD: 0.92 mm
N_DGAC = 0.0327  # FDOT 2014, DGAC
N_SMOOTH = 0.015  # the former single default (smooth asphalt without macrotexture)
INTENSITIES_MM_H = (12.5, 25.0, 50.0, 100.0)
#: flow-path length (m) -> cell size (m) such that cell 36's centre is at L: (36 + 0.5)·dx = L
PLANES = {3.65: 0.1, 7.3: 0.2}
COLUMN = 36
MM_PER_IN, M_PER_FT = 25.4, 0.3048


def gallaway_depth_mm(*, txd_mm, length_m, intensity_mm_h, slope):
    """Gallaway's water depth over the bottom of the texture (mm): the first term of
    FHWA-RD-79-31's equation, evaluated in its US units."""
    depth_in = (0.00338 * (txd_mm / MM_PER_IN) ** 0.11 * (length_m / M_PER_FT) ** 0.43
                * (intensity_mm_h / MM_PER_IN) ** 0.59 * slope ** -0.42)
    return depth_in * MM_PER_IN


def manning_depth_mm(*, n, length_m, intensity_mm_h, slope):
    """Kinematic Manning depth on a plane x = L from the divide (mm)."""
    return 1000.0 * (n * intensity_mm_h / 3.6e6 * length_m / math.sqrt(slope)) ** 0.6


def _write(path, bands, crs, dx, *, dtype="float32", nodata=-9999.0):
    return write_geotiff(path, bands, crs=crs, transform=from_origin(500000.0, 3000000.0, dx, dx), dtype=dtype,
                         nodata=nodata, nonfinite_to_nodata=True)


@pytest.fixture(scope="module")
def films(tmp_path_factory):
    """WFT (mm) at x = L on each plane and intensity, from ``hydrorisk route`` +
    ``hydrorisk mannings-n`` (all DGAC) + ``hydrorisk wft`` (kinematic; and gallaway)."""
    from rasterio.crs import CRS

    crs = CRS.from_epsg(26917)
    tmp = tmp_path_factory.mktemp("film")
    out = {}
    for length_m, dx in PLANES.items():
        rows, cols = np.mgrid[0:5, 0:40]
        z = 5.0 - SLOPE * cols * dx  # falls east; the divide is the west edge
        surface = _write(tmp / f"plane_{length_m}.tif", {"z": z}, crs, dx, dtype="float64")
        operating = _write(tmp / f"operating_{length_m}.tif", {"surface_code": np.ones(z.shape)}, crs, dx,
                           nodata=float("nan"))
        n_path, routing = tmp / f"n_{length_m}.tif", tmp / f"routing_{length_m}.tif"
        assert main(["mannings-n", str(operating), "-o", str(n_path), "--surface-type", "1:default:DGAC"]) == 0
        assert main(["route", str(surface), "-o", str(routing)]) == 0
        for intensity in INTENSITIES_MM_H:
            for solver, n_arg in (("kinematic", n_path), ("kinematic_smooth", N_SMOOTH), ("gallaway", n_path)):
                wft, report = tmp / f"{solver}_{length_m}_{intensity}.tif", tmp / "report.json"
                assert main(["wft", str(surface), "-o", str(wft), "--intensity", str(intensity), "--solver",
                             solver.split("_")[0], "--routing", str(routing), "--mannings-n", str(n_arg),
                             "--mpd-mm", str(MPD_MM), "--report", str(report)]) == 0
                with rasterio.open(wft) as src:
                    out[solver, length_m, intensity] = float(src.read(1)[2, COLUMN])
                rep = json.loads(report.read_text())
                assert rep["mass_balance_error"] == pytest.approx(0.0, abs=1e-12)
    return out


def test_gallaway_formula_reproduces_the_published_worked_values():
    """DESIGN §4.3 (Gallaway's 0.00338 form): 0.33 mm at 25 mm/h, 0.75 mm at 50 mm/h."""
    for intensity, published_mm in ((25.0, 0.33), (50.0, 0.75)):
        wft = gallaway_depth_mm(txd_mm=0.5, length_m=3.65, intensity_mm_h=intensity, slope=SLOPE) - 0.5
        assert round(wft, 2) == published_mm


def test_planes_sit_where_the_flow_path_is_l():
    for length_m, dx in PLANES.items():
        assert (COLUMN + 0.5) * dx == pytest.approx(length_m, abs=1e-12)


@pytest.mark.parametrize("length_m", list(PLANES))
@pytest.mark.parametrize("intensity", INTENSITIES_MM_H)
def test_kinematic_film_is_the_analytic_manning_plane(films, length_m, intensity):
    for key, n in (("kinematic", N_DGAC), ("kinematic_smooth", N_SMOOTH)):
        expected = max(0.0, manning_depth_mm(n=n, length_m=length_m, intensity_mm_h=intensity, slope=SLOPE) - TXD_MM)
        assert films[key, length_m, intensity] == pytest.approx(expected, abs=2e-5), key


@pytest.mark.parametrize("length_m", list(PLANES))
@pytest.mark.parametrize("intensity", INTENSITIES_MM_H)
def test_package_gallaway_on_the_plane_is_the_published_formula(films, length_m, intensity):
    expected = max(0.0, gallaway_depth_mm(txd_mm=TXD_MM, length_m=length_m, intensity_mm_h=intensity,
                                          slope=SLOPE) - TXD_MM)
    assert films["gallaway", length_m, intensity] == pytest.approx(expected, abs=1e-5)


def test_kinematic_against_gallaway_band(films):
    """Documented band (module docstring): depth ratio 0.80-0.95, WFT ratio 0.40-0.95 where
    Gallaway's film exceeds 0.25 mm, both with FDOT's DGAC n; n 0.015 falls far below."""
    depth_ratios, wft_ratios, smooth_depth, smooth_wft = [], [], [], []
    for length_m in PLANES:
        for intensity in INTENSITIES_MM_H:
            gal_depth = gallaway_depth_mm(txd_mm=TXD_MM, length_m=length_m, intensity_mm_h=intensity, slope=SLOPE)
            gal_wft = gal_depth - TXD_MM
            # the kinematic depth over the bottom of the texture, from the film the solver wrote
            # where it is above the texture, else the analytic one (its match is tested above)
            for key, ratios, wfts, n in (("kinematic", depth_ratios, wft_ratios, N_DGAC),
                                         ("kinematic_smooth", smooth_depth, smooth_wft, N_SMOOTH)):
                film = films[key, length_m, intensity]
                depth = film + TXD_MM if film > 0 else manning_depth_mm(n=n, length_m=length_m,
                                                                        intensity_mm_h=intensity, slope=SLOPE)
                ratios.append(depth / gal_depth)
                if gal_wft > 0.25:
                    wfts.append(film / gal_wft)
    assert 0.80 <= min(depth_ratios) and max(depth_ratios) <= 0.95, depth_ratios
    assert len(wft_ratios) == 5 and 0.40 <= min(wft_ratios) and max(wft_ratios) <= 0.95, wft_ratios
    # the ratio grows with L (Manning's L^0.6 against Gallaway's L^0.43) and with I (I^0.6 vs I^0.59)
    assert depth_ratios[:4] == sorted(depth_ratios[:4]) and min(depth_ratios[4:]) > max(depth_ratios[:4])
    # the former n: depths about half of Gallaway's, films above the texture at most 0.37 of his
    assert max(smooth_depth) < 0.6 and max(smooth_wft) < 0.4
