"""P(W|S) from rainfall-frequency tables and rasters (DESIGN §7.1).

Expected values come from outside the code under test: closed forms worked by hand
(see the comments), numerical quadrature and ODE integration with scipy, published
figures (cited where used).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from pyproj import Transformer
from rasterio.crs import CRS
from rasterio.transform import Affine
from scipy.integrate import quad, solve_ivp

from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import ConfigError, DataFileError
from hydrorisk_gis.io.noaa import check_noaa_file_names, group_by_duration, parse_noaa_name, read_frequency_set, read_noaa_asc
from hydrorisk_gis.io.rasters import GridSpec
from hydrorisk_gis.kernels.rain_climate import (fit_rain_climate, kinematic_tc_min, nearest_duration, tail_hours,
                                                tail_rainfall_mm)
from hydrorisk_gis.ops.rain import (  # noqa: I001
    RainClass,
    class_climate,
    class_probabilities,
    exceedance_rates,
    parse_class,
    pavement_tc_factor,
    resample_onto,
)


def from_origin(west, north, xres, yres):
    # rasterio.transform.from_origin warns under affine 3 (PendingDeprecationWarning)
    return Affine(xres, 0.0, west, 0.0, -yres, north)


CLASSES = [RainClass("light", 0, 10, 10), RainClass("moderate", 10, 50, 50),
           RainClass("heavy", 50, 75, 75), RainClass("extreme", 75, math.inf, 150)]
DEMO_CLASSES = [RainClass("light", 0, 6.35, 6.35), RainClass("moderate", 6.35, 25, 25), RainClass("heavy", 25, 50, 50),
                RainClass("intense", 50, 100, 100), RainClass("extreme", 100, math.inf, 150)]
# NOAA PFDS 60-min PDS intensities at Fort Myers, FL (mm/h, 1..100 yr), as DESIGN §7.1 copies them
FORT_MYERS_60 = np.array([54.4, 60.5, 70.9, 79.5, 91.9, 101.6, 111.3])
T_YEARS = [1, 2, 5, 10, 25, 50, 100]
# Fort Myers Page Field 1991-2020 normal, 57.41 in (NBC2 News, 3 Jan 2023)
FORT_MYERS_MM = 57.41 * 25.4


def _integral_of_h(climate, cell=0):
    """∫₀^∞ H(I) dI by adaptive quadrature, split at the tabulated intensities."""
    h = lambda i: float(climate.hours_at_or_above(i)[cell])  # noqa: E731
    pts = [0.0] + list(climate.table_mm_h[:, cell])
    total = sum(quad(h, a, b, limit=400, epsabs=1e-10, epsrel=1e-11)[0] for a, b in zip(pts[:-1], pts[1:]))
    return total + quad(h, pts[-1], np.inf, limit=400)[0]


# ----------------------------------------------------------------------- the fitted link

@pytest.mark.parametrize("duration_h, ratio", [(1.0, 1.0), (5 / 60, 0.29 * 12)])
def test_link_meets_the_three_facts_fort_myers(duration_h, ratio):
    # 60-min table as published, and a 5-min table from it with TP-40's 0.29 depth ratio.
    table = (FORT_MYERS_60 * ratio).reshape(7, 1)
    lam = exceedance_rates(T_YEARS)
    climate = fit_rain_climate(table, lam, duration_h=duration_h, wet_hours=700.0, annual_rainfall_mm=FORT_MYERS_MM)
    # fact 3: the hours at each intensity integrate to the annual rainfall (quadrature, not the code's gamma form)
    assert _integral_of_h(climate) == pytest.approx(FORT_MYERS_MM, rel=1e-7)
    # fact 1: H(0+) = the wet hours; the link starts there
    assert climate.hours_at_or_above(0.0)[0] == 700.0
    assert climate.hours_at_or_above(1e-30)[0] == pytest.approx(700.0, rel=1e-9)  # continuous at 0+
    # fact 2: H(I_1) = lambda_1 d from both sides, and the tail is the tabulated frequency at every I_j:
    # G(I_j) = lambda_j d / 8766
    i1 = table[0, 0]
    assert climate.hours_at_or_above(i1 * (1 - 1e-9))[0] == pytest.approx(duration_h, rel=1e-6)
    for ij, lj in zip(table[:, 0], lam):
        assert climate.hours_at_or_above(ij)[0] / 8766 == pytest.approx(lj * duration_h / 8766, rel=1e-12)
    # monotone decreasing
    grid = np.linspace(0.0, 3 * table[-1, 0], 601)
    vals = np.array([climate.hours_at_or_above(i)[0] for i in grid])
    assert np.all(np.diff(vals) < 0)


def test_exponential_case_worked_by_hand():
    # Two points: 50 mm/h at T = 1 yr, 100 mm/h at T = 10 yr, d = 1 h, W = 700 h.
    # Tail: slope s = ln 0.1 / ln 2 = -3.32193 on and beyond the table, so
    #   rain above 50 = lambda_1 I_1 / (-(s + 1)) = 50 / 2.32193 = 21.534 mm.
    # A link with c = 1 (exponential): H = W exp(-L I / I_1), L = ln 700, carries
    #   W I_1 (1 - e^-L) / L = 50 * 699 / ln 700 = 5335.0 mm below 50 mm/h.
    # With R = their sum the fit must return c = 1, and then
    #   H(10) = 700 exp(-L / 5) = 700^0.8, H(50) = 1, H(75) = 1.5^s.
    s = math.log(0.1) / math.log(2.0)
    tail = 50.0 / -(s + 1.0)
    link = 50.0 * 699.0 / math.log(700.0)
    table = np.array([50.0, 100.0]).reshape(2, 1)
    lam = exceedance_rates([1, 10])
    climate = fit_rain_climate(table, lam, duration_h=1.0, wet_hours=700.0, annual_rainfall_mm=tail + link)
    assert climate.shape_c[0] == pytest.approx(1.0, abs=1e-9)
    assert climate.tail_mm[0] == pytest.approx(tail, rel=1e-12)
    p = class_probabilities(CLASSES, table, lam, duration_h=1.0, wet_hours=700.0, annual_rainfall_mm=tail + link)
    h10, h75 = 700.0 ** 0.8, 1.5 ** s
    assert p["p_dry"][0] == pytest.approx(1 - 700 / 8766, rel=1e-12)
    assert p["p_light"][0] == pytest.approx((700 - h10) / 8766, rel=1e-8)
    assert p["p_moderate"][0] == pytest.approx((h10 - 1.0) / 8766, rel=1e-8)
    assert p["p_heavy"][0] == pytest.approx((1.0 - h75) / 8766, rel=1e-10)
    assert p["p_extreme"][0] == pytest.approx(h75 / 8766, rel=1e-10)
    assert sum(v[0] for v in p.values()) == pytest.approx(1.0, abs=1e-12)


def test_class_rain_adds_up_to_the_annual_total():
    table = FORT_MYERS_60.reshape(7, 1)
    climate = fit_rain_climate(table, exceedance_rates(T_YEARS), duration_h=1.0, wet_hours=700.0,
                               annual_rainfall_mm=FORT_MYERS_MM)
    detail = class_climate(DEMO_CLASSES, climate)
    rain = {c.name: detail[f"p_{c.name}"]["rainfall_mm"][0] for c in DEMO_CLASSES}
    hours = {c.name: detail[f"p_{c.name}"]["hours_per_year"][0] for c in DEMO_CLASSES}
    assert sum(rain.values()) == pytest.approx(FORT_MYERS_MM, rel=1e-9)
    lower_bound = sum(hours[c.name] * c.lower_mm_h for c in DEMO_CLASSES)
    assert lower_bound <= FORT_MYERS_MM
    for c in DEMO_CLASSES:
        h = lambda i: float(climate.hours_at_or_above(i)[0])  # noqa: E731
        # the class's rain by quadrature: ∫ I (-dH) = lo H(lo) - hi H(hi) + ∫_lo^hi H dI
        hi = c.upper_mm_h
        top = 0.0 if math.isinf(hi) else hi * h(hi)
        pts = sorted({c.lower_mm_h, *[v for v in table[:, 0] if c.lower_mm_h < v < hi]})
        pieces = [quad(h, a, b, limit=300)[0] for a, b in zip(pts, pts[1:] + [hi])]
        assert rain[c.name] == pytest.approx(c.lower_mm_h * h(c.lower_mm_h) - top + sum(pieces), rel=1e-7)
        # the class's mean intensity lies inside its bounds
        assert c.lower_mm_h <= rain[c.name] / hours[c.name] <= min(hi, 1e9)
    assert detail["p_dry"]["probability"][0] + sum(detail[f"p_{c.name}"]["probability"][0]
                                                   for c in DEMO_CLASSES) == pytest.approx(1.0, abs=1e-12)


def test_annual_rainfall_per_cell_and_sum_to_one():
    # A raster of annual rainfall: every cell integrates to its own total; AMS rates too.
    assert exceedance_rates([2.0], series="ams")[0] == pytest.approx(math.log(2.0))
    rng = np.random.default_rng(1)
    base = rng.uniform(30, 80, size=(5, 4))
    table = np.stack([base * f for f in (1.0, 1.12, 1.3, 1.45, 1.7)])
    rain = rng.uniform(800, 2000, size=(5, 4))
    for series in ("pds", "ams"):
        years = [1, 2, 5, 10, 25] if series == "pds" else [1.5, 2, 5, 10, 25]
        lam = exceedance_rates(years, series=series)
        climate = fit_rain_climate(table, lam, duration_h=1.0, wet_hours=650.0, annual_rainfall_mm=rain)
        flat = fit_rain_climate(table.reshape(5, -1), lam, duration_h=1.0, wet_hours=650.0,
                                annual_rainfall_mm=rain.ravel())
        for cell in (0, 7, 19):
            assert _integral_of_h(flat, cell) == pytest.approx(rain.ravel()[cell], rel=1e-7)
        p = class_probabilities(CLASSES, table, lam, duration_h=1.0, wet_hours=650.0, annual_rainfall_mm=rain)
        np.testing.assert_allclose(sum(p.values()), 1.0, atol=1e-12)
        assert all(np.all(v >= 0) for v in p.values())
        assert np.all(np.isfinite(climate.shape_c))


def test_wet_hours_raster_varies_the_link():
    table = np.stack([FORT_MYERS_60] * 3, axis=1)  # (7, 3)
    wet = np.array([450.0, 700.0, 900.0])
    climate = fit_rain_climate(table, exceedance_rates(T_YEARS), duration_h=1.0, wet_hours=wet,
                               annual_rainfall_mm=FORT_MYERS_MM)
    for cell in range(3):
        assert _integral_of_h(climate, cell) == pytest.approx(FORT_MYERS_MM, rel=1e-7)
        assert climate.hours_at_or_above(0.0)[cell] == wet[cell]
    # the same rain over more wet hours: more light rain, a smaller shape exponent
    assert climate.shape_c[0] > climate.shape_c[1] > climate.shape_c[2]


def test_missing_cells_are_nan_not_errors():
    table = np.stack([FORT_MYERS_60, FORT_MYERS_60]).T.copy()
    table[3, 1] = np.nan
    p = class_probabilities(CLASSES, table, exceedance_rates(T_YEARS), duration_h=1.0, wet_hours=700.0,
                            annual_rainfall_mm=FORT_MYERS_MM)
    assert all(np.isfinite(v[0]) and np.isnan(v[1]) for v in p.values())


def test_tail_closed_form_against_quadrature():
    # Three points with a slope of exactly -1 on the first segment (lambda 1 -> 0.5 over 10 -> 20 mm/h),
    # the log case of the power-law integral, then -5.64 beyond.
    table = np.array([10.0, 20.0, 40.0]).reshape(3, 1)
    lam = np.array([1.0, 0.5, 0.01])
    for upper in (15.0, 20.0, 33.0, 40.0, 95.0, math.inf):
        expected = quad(lambda i: tail_hours(i, table, lam, 0.25)[0], 10.0, upper, limit=300,
                        points=[20.0, 40.0] if math.isfinite(upper) and upper > 40 else None)[0]
        assert tail_rainfall_mm(upper, table, lam, 0.25)[0] == pytest.approx(expected, rel=1e-8)
    # hand: first segment lambda = 10 / I, so ∫_10^20 = 10 ln 2 (x d = 0.25 h)
    assert tail_rainfall_mm(20.0, table, lam, 0.25)[0] == pytest.approx(0.25 * 10 * math.log(2), rel=1e-12)


@pytest.mark.parametrize("case, words", [
    ("too_little", ["annual rainfall 20 mm/yr", "700 wet hours", "65-38090", "rain.annual_rainfall_mm"]),
    ("too_much", ["annual rainfall 50000 mm/yr", "rain.wet_hours_per_year"]),
    ("zero_rain", ["annual rainfall must be > 0"]),
    ("wet_hours", ["wet hours per year (0.5", "raise rain.wet_hours_per_year"]),
    ("flat_tail", ["not finite", "rarest"]),
])
def test_inconsistent_inputs_are_one_clear_line(case, words):
    # Fort Myers 60-min: tail 10.4 mm above 54.4 mm/h (1 h/yr); so R must lie in
    # (10.4 + 1 * 54.4, 10.4 + 700 * 54.4) = (64.8, 38090) mm/yr.
    table = FORT_MYERS_60.reshape(7, 1)
    lam = exceedance_rates(T_YEARS)
    kwargs = dict(duration_h=1.0, wet_hours=700.0, annual_rainfall_mm=FORT_MYERS_MM)
    if case == "too_little":
        kwargs["annual_rainfall_mm"] = 20.0
    if case == "too_much":
        kwargs["annual_rainfall_mm"] = 50000.0
    if case == "zero_rain":
        kwargs["annual_rainfall_mm"] = 0.0
    if case == "wet_hours":
        kwargs["wet_hours"] = 0.5
    if case == "flat_tail":  # the rate falls as I^-0.52 between the two intervals: infinite rain above
        table, lam = np.array([50.0, 60.0]).reshape(2, 1), exceedance_rates([1.0, 1.1])
    with pytest.raises(ConfigError) as info:
        fit_rain_climate(table, lam, **kwargs)
    msg = str(info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)


# ----------------------------------------------------------------------- time of concentration

def test_kinematic_tc_hand_example():
    # HEC-22 eq. 3-4 (SI): t = 6.92 (n L)^0.6 / (I^0.4 S^0.3). L = 10 m, n = 0.016, S = 0.02, I = 100 mm/h:
    # (0.16)^0.6 = 0.33302, 100^0.4 = 6.30957, 0.02^0.3 = 0.30924 -> 6.92 * 0.33302 / 1.95118 = 1.1811 min.
    assert kinematic_tc_min(10.0, 100.0, 0.02, 0.016) == pytest.approx(1.1811, abs=1e-4)
    # per cell, broadcast
    out = kinematic_tc_min(np.array([10.0, 40.0]), 100.0, 0.02, 0.016)
    assert out[1] / out[0] == pytest.approx(4 ** 0.6)


def test_kinematic_tc_against_the_kinematic_wave():
    # A characteristic leaving the top of a dry plane under steady rain i (m/s) carries h = i t and moves at
    # dx/dt = (5/3) (sqrt(S)/n) h^(2/3) (Manning, wide sheet). Integrated numerically, its arrival at x = L is
    # the equilibrium time. HEC-22's constant 6.92 is 1 % below the exact 6.99.
    n, slope, length, i_mm_h = 0.0327, 0.02, 7.3, 150.0
    i = i_mm_h / 3.6e6

    def rhs(t, x):
        return [(5 / 3) * math.sqrt(slope) / n * (i * t) ** (2 / 3)]

    hit = lambda t, x: x[0] - length  # noqa: E731
    hit.terminal = True
    sol = solve_ivp(rhs, (0.0, 3600.0), [0.0], events=hit, rtol=1e-10, atol=1e-12, max_step=1.0)
    t_e_min = sol.t_events[0][0] / 60.0
    assert kinematic_tc_min(length, i_mm_h, slope, n, coefficient=(3.6e6) ** 0.4 / 60) == pytest.approx(t_e_min, rel=1e-5)
    assert kinematic_tc_min(length, i_mm_h, slope, n) == pytest.approx(t_e_min, rel=0.015)


def _routing(path, length, slope, crs, *, x0=500000.0, y0=3000000.0, res=0.5, min_slope=0.001):
    """A routing.tif with the bands of 'hydrorisk route' (only the two flow-path bands matter here)."""
    from hydrorisk_gis.ops.wft import ROUTING_BANDS

    h, w = length.shape
    with rasterio.open(path, "w", driver="GTiff", width=w, height=h, count=len(ROUTING_BANDS), dtype="float32",
                       crs=crs, transform=from_origin(x0, y0, res, res), nodata=-9999.0) as dst:
        for k, name in enumerate(ROUTING_BANDS, start=1):
            band = {"flowpath_length_m": length, "flowpath_mean_slope": slope}.get(name, np.zeros((h, w)))
            dst.write(np.where(np.isfinite(band), band, -9999.0).astype("float32"), k)
            dst.set_band_description(k, name)
        dst.update_tags(min_slope=repr(min_slope), dx_m=repr(res))
    return path


def test_pavement_tc_factor_percentile(tmp_path, utm_crs):
    # 4 x 5 cells, L = 1..20 m, S = 0.02 (one cell below min_slope: taken at 0.001), two cells outside the mask,
    # one outside the routed domain.
    length = np.arange(1.0, 21.0).reshape(4, 5)
    slope = np.full((4, 5), 0.02)
    slope[0, 1] = 0.0002
    length[3, 4] = np.nan
    routing = _routing(tmp_path / "routing.tif", length, slope, utm_crs)
    mask = np.ones((4, 5))
    mask[0, 0] = mask[1, 0] = 0
    with rasterio.open(tmp_path / "mask.tif", "w", driver="GTiff", width=5, height=4, count=1, dtype="uint8",
                       crs=utm_crs, transform=from_origin(500000.0, 3000000.0, 0.5, 0.5)) as dst:
        dst.write(mask.astype("uint8"), 1)
    grid = GridSpec(from_origin(500000.0, 3000000.0, 0.5, 0.5), utm_crs, 5, 4)
    tc = pavement_tc_factor(routing, grid=grid, mannings_n=0.02, mask_path=tmp_path / "mask.tif", percentile=90)
    keep = np.isfinite(length) & (mask != 0)
    k = 6.92 * (0.02 * length[keep]) ** 0.6 / np.maximum(slope[keep], 0.001) ** 0.3
    assert tc["cells"] == 17
    assert tc["factor_min"] == pytest.approx(np.percentile(k, 90), rel=1e-6)
    # a Manning n raster on the grid: doubling n scales t_c by 2^0.6
    with rasterio.open(tmp_path / "n.tif", "w", driver="GTiff", width=5, height=4, count=1, dtype="float32",
                       crs=utm_crs, transform=from_origin(500000.0, 3000000.0, 0.5, 0.5)) as dst:
        dst.write(np.full((1, 4, 5), 0.04, dtype="float32"))
    tc2 = pavement_tc_factor(routing, grid=grid, mannings_n=str(tmp_path / "n.tif"), mask_path=tmp_path / "mask.tif")
    assert tc2["factor_min"] / tc["factor_min"] == pytest.approx(2 ** 0.6, rel=1e-6)
    assert tc2["mannings_n"].endswith("n.tif")


def test_nearest_duration_in_ratio():
    assert nearest_duration({5.0: 3.0, 10.0: 2.6, 15.0: 2.4, 30.0: 2.0, 60.0: 1.7}) == 5.0
    # 12.4 min is nearer 10 in minutes but nearer 15 in ratio (15 / 12.4 = 1.21 < 12.4 / 10 = 1.24)
    assert nearest_duration({10.0: 12.4, 15.0: 12.4}) == 15.0
    assert nearest_duration({30.0: 50.0, 60.0: 45.0}) == 60.0


# --- NOAA Atlas 14 reader -------------------------------------------------------------

def _write_asc(path, values, *, xll=-82.0, yll=26.5, cell=1 / 120, nodata_line=True):
    rows, cols = values.shape
    lines = [f"ncols {cols}", f"nrows {rows}", f"xllcorner {xll}", f"yllcorner {yll}", f"cellsize {cell!r}"]
    if nodata_line:
        lines.append("NODATA_value -9")
    lines += [" ".join(str(int(v)) for v in row) for row in values]
    path.write_text("\n".join(lines) + "\n")


def test_parse_noaa_names():
    n = parse_noaa_name("se10yr60ma.asc")
    assert (n.region, n.recurrence_years, n.duration_min, n.series, n.estimate) == ("se", 10, 60, "pds", "a")
    n = parse_noaa_name("orb100yr24ha_ams.asc")
    assert (n.region, n.recurrence_years, n.duration_min, n.series) == ("orb", 100, 1440, "ams")
    assert parse_noaa_name("sw2yr2da.asc").duration_min == 2 * 1440
    with pytest.raises(DataFileError, match="name pattern"):
        parse_noaa_name("rain_10yr.asc")


@pytest.mark.parametrize("nodata_line", [True, False])
def test_noaa_reader_hand_written_file(tmp_path, nodata_line):
    vals = np.array([[2100, 2200, -9], [2300, 2400, 2500]])
    p = tmp_path / "se10yr60ma.asc"
    _write_asc(p, vals, nodata_line=nodata_line)
    grid, name = read_noaa_asc(p)
    assert name.recurrence_years == 10 and name.duration_min == 60
    assert grid.crs == CRS.from_epsg(4269) and grid.crs_assumed
    # 2.100 in in 60 min = 53.34 mm/h
    assert grid.intensity_mm_h[0, 0] == pytest.approx(53.34)
    assert grid.intensity_mm_h[1, 2] == pytest.approx(2.5 * 25.4)
    assert np.isnan(grid.intensity_mm_h[0, 2])
    # upper-left corner: xll, yll + nrows * cell
    assert grid.transform.c == pytest.approx(-82.0)
    assert grid.transform.f == pytest.approx(26.5 + 2 / 120)


def test_noaa_set_monotonicity_error_names_files(tmp_path):
    _write_asc(tmp_path / "se2yr60ma.asc", np.array([[2000, 2100], [2200, 2300]]))
    _write_asc(tmp_path / "se5yr60ma.asc", np.array([[2500, 2600], [2000, 2800]]))  # row 1 col 0 drops
    with pytest.raises(ConfigError) as info:
        read_frequency_set(sorted(tmp_path.glob("*.asc")))
    msg = str(info.value)
    assert "se5yr60ma.asc" in msg and "se2yr60ma.asc" in msg and "row 1, column 0" in msg


def test_noaa_set_mixed_durations(tmp_path):
    _write_asc(tmp_path / "se2yr60ma.asc", np.array([[2000]]))
    _write_asc(tmp_path / "se5yr2ha.asc", np.array([[2500]]))
    with pytest.raises(ConfigError, match="mix durations"):
        read_frequency_set(sorted(tmp_path.glob("*.asc")))


def test_bilinear_onto_tiny_working_grid():
    # Source: 2 x 2 cells of 30" in NAD83; working grid: 10 m x 10 m at 0.25 m in UTM 17N,
    # far smaller than one source cell. Expected: bilinear interpolation between the four
    # source cell centres at each working cell centre (coordinates through pyproj).
    cell = 1 / 120
    src_t = from_origin(-81.9, 26.7, cell, cell)
    src = np.array([[10.0, 20.0], [30.0, 50.0]])
    to_utm = Transformer.from_crs(4269, 26917, always_xy=True)
    lon_c, lat_c = -81.9 + cell * 0.8, 26.7 - cell * 0.7  # inside the four centres
    x0, y0 = to_utm.transform(lon_c, lat_c)
    grid = GridSpec(from_origin(x0, y0, 0.25, 0.25), CRS.from_epsg(26917), 40, 40)
    out = resample_onto(src, src_t, CRS.from_epsg(4269), grid)
    to_geo = Transformer.from_crs(26917, 4269, always_xy=True)
    for r, c in [(0, 0), (39, 39), (20, 5)]:
        x, y = grid.transform @ (c + 0.5, r + 0.5)
        lon, lat = to_geo.transform(x, y)
        fx = (lon - (-81.9 + cell / 2)) / cell  # 0 at the centre of column 0, 1 at column 1
        fy = ((26.7 - cell / 2) - lat) / cell
        top = src[0, 0] * (1 - fx) + src[0, 1] * fx
        bottom = src[1, 0] * (1 - fx) + src[1, 1] * fx
        expected = top * (1 - fy) + bottom * fy
        assert out[r, c] == pytest.approx(expected, abs=0.05)
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("on_lattice", [True, False])
def test_a_stack_warps_as_its_bands_one_by_one(on_lattice):
    """Bands on one source grid warped together (one coordinate transformation) get the bits
    each gets alone, on and off the working lattice, in a window too (the rain_tile path)."""
    cell = 1 / 120
    src_t = from_origin(-81.95, 26.75, cell, cell)
    rng = np.random.default_rng(4)
    stack = rng.uniform(20, 120, (3, 12, 14))
    stack[1, 3:5, 6:9] = np.nan  # nodata in one band only
    to_utm = Transformer.from_crs(4269, 26917, always_xy=True)
    x0, y0 = to_utm.transform(-81.93, 26.73)
    if on_lattice:
        x0, y0 = math.floor(x0 / 0.25) * 0.25, math.floor(y0 / 0.25) * 0.25
    else:
        x0, y0 = x0 + 0.013, y0 - 0.071
    grid = GridSpec(from_origin(x0, y0, 0.25, 0.25), CRS.from_epsg(26917), 300, 700)
    window = dict(row_off=37, rows=150, col_off=410, cols=260)
    together = resample_onto(stack, src_t, CRS.from_epsg(4269), grid, **window)
    assert together.shape == (3, 150, 260)
    for band in range(3):
        alone = resample_onto(stack[band], src_t, CRS.from_epsg(4269), grid, **window)
        assert np.array_equal(together[band], alone, equal_nan=True)
    assert np.isfinite(together).mean() > 0.5


# --- the command ------------------------------------------------------------------------

def _like_raster(path, crs, x0, y0, n=8, res=0.5):
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs=crs,
                       transform=from_origin(x0, y0, res, res)) as dst:
        dst.write(np.zeros((1, n, n), dtype="float32"))


def test_command_uniform_noaa_grids(tmp_path, utm_crs, capsys):
    # Uniform NOAA grids: 1-yr 50 mm/h, 10-yr 100 mm/h (depth in 1/1000 in over 60 min):
    # 50 mm = 1968.5 -> write exact inches instead: 2.000 in and 4.000 in = 50.8 and 101.6 mm/h.
    # Hand: G(50.8) = lambda_1 d / 8766 = 1/8766; G(0+) = 700/8766; classes 0-50.8, 50.8-inf. The annual
    # rainfall (1400 mm) shapes the link inside the low class but not these two probabilities.
    rain = tmp_path / "rain"
    rain.mkdir()
    _write_asc(rain / "se1yr60ma.asc", np.full((4, 4), 2000), xll=-82.0, yll=26.5)
    # a NOAA download has every interval; 2 and 5 yr near the same log-log line (I = 2.0·2^log10(T) in);
    # the checks below depend only on the 1-yr intensity (G(50.8) = 1/8766) and the wet hours
    _write_asc(rain / "se2yr60ma.asc", np.full((4, 4), 2462), xll=-82.0, yll=26.5)
    _write_asc(rain / "se5yr60ma.asc", np.full((4, 4), 3249), xll=-82.0, yll=26.5)
    _write_asc(rain / "se10yr60ma.asc", np.full((4, 4), 4000), xll=-82.0, yll=26.5)
    x0, y0 = Transformer.from_crs(4269, 26917, always_xy=True).transform(-82.0 + 2 / 120, 26.5 + 2 / 120)
    like = tmp_path / "surface.tif"
    _like_raster(like, utm_crs, x0, y0)
    out, js = tmp_path / "rain_classes.tif", tmp_path / "rain_classes.json"
    rc = main(["rain-classes", *map(str, sorted(rain.glob("*.asc"))), "--like", str(like),
               "--class", "low:0:50.8", "--class", "high:50.8:inf:120", "--wet-hours", "700",
               "--annual-rainfall-mm", "1400", "-o", str(out), "--json", str(js)])
    assert rc == 0
    with rasterio.open(out) as src:
        assert list(src.descriptions) == ["p_dry", "p_low", "p_high"]
        data = src.read().astype(float)
        assert src.crs == utm_crs
    np.testing.assert_allclose(data.sum(axis=0), 1.0, atol=1e-6)
    np.testing.assert_allclose(data[0], 1 - 700 / 8766, rtol=1e-6)
    np.testing.assert_allclose(data[2], 1 / 8766, rtol=1e-5)
    summary = json.loads(js.read_text())
    assert [c["name"] for c in summary["classes"]] == ["low", "high"]
    assert summary["classes"][1]["representative_mm_h"] == 120
    assert any("EPSG:4269" in a for a in summary["assumptions"])
    assert any("stationary" in a for a in summary["assumptions"])
    assert summary["annual_rainfall_mm"] == pytest.approx(1400.0)
    assert summary["implied_annual_rainfall_mm"] == pytest.approx(1400.0, rel=1e-6)
    assert summary["lower_bound_rainfall_mm"] == pytest.approx(50.8 * 1.0, rel=1e-5)  # 1 h/yr at >= 50.8 mm/h
    assert summary["duration_min"] == 60 and summary["duration_selection"]["mode"] == "auto"
    assert "only duration" in summary["duration_selection"]["reason"]
    assert "rain-classes:" in capsys.readouterr().err


def test_command_hours_table(tmp_path, utm_crs):
    like = tmp_path / "surface.tif"
    _like_raster(like, utm_crs, 500000, 3000000)
    out, js = tmp_path / "rc.tif", tmp_path / "rc.json"
    rc = main(["rain-classes", "--like", str(like), "--class", "low:0:25", "--class", "high:25:inf:75",
               "--hours-table", "low=600", "--hours-table", "high=87.66", "--annual-rainfall-mm", "1000",
               "-o", str(out), "--json", str(js)])
    assert rc == 0
    with rasterio.open(out) as src:
        data = src.read().astype(float)
    np.testing.assert_allclose(data[2], 0.01, rtol=1e-6)
    np.testing.assert_allclose(data[1], 600 / 8766, rtol=1e-6)
    np.testing.assert_allclose(data.sum(axis=0), 1.0, atol=1e-6)
    summary = json.loads(js.read_text())
    # 87.66 h at >= 25 mm/h rain at least 2191.5 mm: more than the 1000 mm given, which the summary says
    assert summary["lower_bound_rainfall_mm"] == pytest.approx(87.66 * 25, rel=1e-6)
    assert "exceeds the annual rainfall" in summary["warnings"][0]


def test_command_no_coverage_leaves_no_output(tmp_path, utm_crs, capsys):
    rain = tmp_path / "rain"
    rain.mkdir()
    for years, depth in ((1, 2000), (2, 2462), (5, 3249), (10, 4000)):
        _write_asc(rain / f"se{years}yr60ma.asc", np.full((2, 2), depth))
    like = tmp_path / "surface.tif"
    _like_raster(like, utm_crs, 300000, 4000000)  # far from the rainfall grid
    out = tmp_path / "rc.tif"
    rc = main(["rain-classes", *map(str, sorted(rain.glob("*.asc"))), "--like", str(like), "--class", "a:0:inf:50",
               "--wet-hours", "700", "--annual-rainfall-mm", "1400", "-o", str(out), "--json", str(tmp_path / "rc.json")])
    assert rc == 2
    assert "do not cover" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".rc*"))


def test_geotiff_per_interval_and_multiband_in_another_crs(tmp_path):
    # Intensity in in/h on a Web Mercator grid: 2.0 and 4.0 in/h -> 50.8 and 101.6 mm/h.
    crs = CRS.from_epsg(3857)
    t = from_origin(-9_130_000.0, 3_100_000.0, 1000.0, 1000.0)
    paths = []
    for value in (2.0, 4.0):
        p = tmp_path / f"i{value:g}.tif"
        with rasterio.open(p, "w", driver="GTiff", width=3, height=3, count=1, dtype="float32", crs=crs,
                           transform=t) as dst:
            dst.write(np.full((1, 3, 3), value, dtype="float32"))
        paths.append(p)
    grids, meta = read_frequency_set(paths, fmt="geotiff", recurrence_years=[1, 10], duration_min=60,
                                     quantity="intensity", units="in/h")
    assert [g.recurrence_years for g in grids] == [1, 10]
    assert grids[1].intensity_mm_h[1, 1] == pytest.approx(101.6)
    assert meta["series"] == "pds" and grids[0].crs == crs
    multi = tmp_path / "multi.tif"
    with rasterio.open(multi, "w", driver="GTiff", width=3, height=3, count=2, dtype="float32", crs=crs,
                       transform=t) as dst:
        dst.write(np.stack([np.full((3, 3), 50.8), np.full((3, 3), 101.6)]).astype("float32"))
    grids, _ = read_frequency_set([multi], recurrence_years=[1, 10], duration_min=60, quantity="depth", units="mm")
    assert grids[0].intensity_mm_h[0, 0] == pytest.approx(50.8, rel=1e-6)  # depth over 60 min = mm/h
    with pytest.raises(ConfigError, match="one interval per band"):
        read_frequency_set([multi], recurrence_years=[1], duration_min=60, units="mm")


# --- duration by time of concentration ---------------------------------------------------

def _noaa_set(folder, minutes, depths, *, shape=(4, 4)):
    """Uniform NOAA-named grids (1/1000 in over *minutes*) around (-82 + 2/120, 26.5 + 2/120)."""
    folder.mkdir(exist_ok=True)
    for years, depth in depths.items():
        _write_asc(folder / f"se{years}yr{minutes:02d}ma.asc", np.full(shape, depth), xll=-82.0, yll=26.5)
    return sorted(folder.glob(f"*yr{minutes:02d}ma.asc"))


DEPTHS_60 = {1: 2000, 2: 2462, 5: 3249, 10: 4000}
DEPTHS_05 = {t: round(0.29 * d) for t, d in DEPTHS_60.items()}  # TP-40's 5/60-min depth ratio


@pytest.fixture
def two_durations(tmp_path, utm_crs):
    rain = tmp_path / "rain"
    files = _noaa_set(rain, 60, DEPTHS_60) + _noaa_set(rain, 5, DEPTHS_05)
    x0, y0 = Transformer.from_crs(4269, 26917, always_xy=True).transform(-82.0 + 2 / 120, 26.5 + 2 / 120)
    like = tmp_path / "surface.tif"
    _like_raster(like, utm_crs, x0, y0)
    return {"files": [str(p) for p in files], "like": like, "x0": x0, "y0": y0}


@pytest.mark.parametrize("length_m, slope, n, expected", [(3.0, 0.02, 0.015, 5), (300.0, 0.001, 0.05, 60)])
def test_command_auto_duration_from_routing(two_durations, tmp_path, utm_crs, length_m, slope, n, expected):
    # Hand: K = 6.92 (n L)^0.6 / S^0.3; t_c(d) = K I_2yr(d)^-0.4, I from the 2-yr depth over d.
    # Short lane flow path (3 m): K = 3.48, t_c = 0.40 min at 5 min (218 mm/h), 0.67 at 60 -> 5 min.
    # A 300 m path at S 0.001, n 0.05: K = 279, t_c = 53 min at 60 min, 32 at 5 -> 60 min.
    s = two_durations
    routing = _routing(tmp_path / "routing.tif", np.full((8, 8), length_m), np.full((8, 8), slope), utm_crs,
                       x0=s["x0"], y0=s["y0"])
    out, js = tmp_path / "rc.tif", tmp_path / "rc.json"
    rc = main(["rain-classes", *s["files"], "--like", str(s["like"]), *sum((["--class", c] for c in
               ("light:0:6.35", "moderate:6.35:25", "heavy:25:50", "intense:50:100", "extreme:100:inf:150")), []),
               "--wet-hours", "700", "--annual-rainfall-mm", "1458.2", "--routing", str(routing),
               "--mannings-n", str(n), "-o", str(out), "--json", str(js)])
    assert rc == 0
    summary = json.loads(js.read_text())
    sel = summary["duration_selection"]
    assert summary["duration_min"] == expected and sel["duration_min"] == expected and sel["mode"] == "auto"
    k = 6.92 * (n * length_m) ** 0.6 / slope ** 0.3
    for cand in sel["candidates"]:
        d = cand["duration_min"]
        i2 = (DEPTHS_60 if d == 60 else DEPTHS_05)[2] / 1000 * 25.4 * 60 / d
        assert cand["intensity_mm_h"] == pytest.approx(i2, rel=1e-6)
        assert cand["tc_min"] == pytest.approx(k * i2 ** -0.4, rel=1e-5)
    assert "time of concentration" in sel["reason"] and "p90" in sel["reason"]
    assert all(f"yr{expected:02d}ma" in src["path"] for src in summary["sources"])
    # the rain adds up
    assert summary["annual_rainfall_mm"] == pytest.approx(1458.2)
    assert summary["implied_annual_rainfall_mm"] == pytest.approx(1458.2, rel=1e-6)
    assert summary["lower_bound_rainfall_mm"] <= 1458.2
    hours = {c["name"]: c["hours_per_year"] for c in summary["classes"]}
    assert sum(hours.values()) == pytest.approx(700.0, rel=1e-9)


def test_command_duration_choices_and_errors(two_durations, tmp_path, capsys):
    s = two_durations
    base = ["rain-classes", *s["files"], "--like", str(s["like"]), "--class", "a:0:10", "--class", "b:10:inf:100",
            "--wet-hours", "700", "-o", str(tmp_path / "rc.tif"), "--json", str(tmp_path / "rc.json")]
    # a forced duration takes that set
    assert main([*base, "--annual-rainfall-mm", "1400", "--duration-min", "5"]) == 0
    summary = json.loads((tmp_path / "rc.json").read_text())
    assert summary["duration_min"] == 5 and summary["duration_selection"]["mode"] == "fixed"
    capsys.readouterr()
    for extra, words in (
        (["--annual-rainfall-mm", "1400", "--duration-min", "15"], ["no rainfall files of 15 min", "5, 60"]),
        (["--annual-rainfall-mm", "1400"], ["'auto'", "--routing", "--duration-min 5"]),
        ([], ["--annual-rainfall-mm is required"]),
        (["--annual-rainfall-mm", "30", "--duration-min", "60"], ["annual rainfall 30 mm/yr", "cannot be met"]),
        (["--annual-rainfall-mm", "nowhere.tif", "--duration-min", "60"], ["--annual-rainfall-mm 'nowhere.tif'"]),
    ):
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and all(w in err[0] for w in words), (words, err)


def test_command_annual_rainfall_raster(two_durations, tmp_path, utm_crs):
    # A raster of annual rainfall in another CRS (NAD83 lon/lat), 0.02 deg cells: 1200 mm/yr in the west
    # column, 1600 in the east; cell centres at lon -81.99 and -81.97. The site (lon -81.98333) is a third
    # of the way: bilinear 1200 + 400 / 3 = 1333 mm/yr.
    s = two_durations
    rfile = tmp_path / "annual.tif"
    with rasterio.open(rfile, "w", driver="GTiff", width=2, height=2, count=1, dtype="float32", crs="EPSG:4269",
                       transform=from_origin(-82.0, 26.54, 0.02, 0.02)) as dst:
        dst.write(np.array([[[1200.0, 1600.0], [1200.0, 1600.0]]], dtype="float32"))
    js = tmp_path / "rc.json"
    assert main(["rain-classes", *s["files"], "--like", str(s["like"]), "--class", "a:0:10", "--class",
                 "b:10:inf:100", "--wet-hours", "700", "--annual-rainfall-mm", str(rfile), "--duration-min", "60",
                 "-o", str(tmp_path / "rc.tif"), "--json", str(js)]) == 0
    summary = json.loads(js.read_text())
    low, high = summary["annual_rainfall_range_mm"]
    assert low == pytest.approx(1333.3, abs=2) and low < high < low + 2  # 4 m of the 2 km gradient
    assert summary["implied_annual_rainfall_mm"] == pytest.approx(summary["annual_rainfall_mm"], rel=1e-6)
    assert summary["max_abs_implied_error_mm"] < 1e-6
    assert summary["annual_rainfall_source"].endswith("annual.tif")


def test_noaa_groups_and_per_duration_interval_check(tmp_path):
    names = [tmp_path / f"se{t}yr{d:02d}ma.asc" for d in (5, 60) for t in (1, 2, 5, 10)]
    groups = group_by_duration(names)
    assert sorted(groups) == [5.0, 60.0] and all(len(v) == 4 for v in groups.values())
    check_noaa_file_names(names)  # each duration complete
    with pytest.raises(ConfigError, match=r"5-yr .*se5yr05ma\.asc"):
        check_noaa_file_names([p for p in names if p.name != "se5yr05ma.asc"])


def test_demo_rainfall_meets_the_targets(tmp_path, utm_crs):
    """The demo's grids (Fort Myers) on a lane-sized routing: 5 min chosen, the rain adds up, plausible hours.

    Plausibility: the Florida Climate Center's weather planner for Fort Myers (FSU, daily chances of
    >= 0.50 in and >= 1.0 in by week) gives about 35 days/yr with >= 0.50 in and 17 with >= 1.0 in; a
    convective day with half an inch or more carries one or two hours at >= 0.25 in/h (6.35 mm/h), so
    ~20-100 h/yr at >= 6.35 mm/h is plausible (the former link gave 330 h/yr, 2.7 m of rain at the class
    lower bounds alone).
    """
    from hydrorisk_gis.demo import rainfall

    site = (-81.8614, 26.5850)  # Fort Myers Page Field
    paths, _ = rainfall.write_rainfall(tmp_path / "rain", lon_lat_bounds=(site[0] - 0.01, site[1] - 0.01,
                                                                          site[0] + 0.01, site[1] + 0.01),
                                       site_lon_lat=site)
    x0, y0 = Transformer.from_crs(4269, 26917, always_xy=True).transform(*site)
    like = tmp_path / "surface.tif"
    _like_raster(like, utm_crs, x0, y0, n=16, res=0.5)
    # a 3.6 m lane at 2 % cross-slope and 1 % grade: flow paths up to ~8 m, slope ~0.022
    length = np.tile(np.linspace(0.25, 8.0, 16), (16, 1))
    routing = _routing(tmp_path / "routing.tif", length, np.full((16, 16), 0.0224), utm_crs, x0=x0, y0=y0)
    js = tmp_path / "rc.json"
    assert main(["rain-classes", *map(str, paths), "--like", str(like), *sum((["--class", c] for c in
                 ("light:0:6.35", "moderate:6.35:25", "heavy:25:50", "intense:50:100", "extreme:100:inf:150")), []),
                 "--wet-hours", "700", "--annual-rainfall-mm", str(rainfall.FORT_MYERS_ANNUAL_RAINFALL_MM),
                 "--routing", str(routing), "--mannings-n", "0.0327", "-o", str(tmp_path / "rc.tif"),
                 "--json", str(js)]) == 0
    summary = json.loads(js.read_text())
    assert summary["duration_min"] == 5
    r = summary["annual_rainfall_mm"]
    assert r == pytest.approx(57.41 * 25.4, rel=1e-4)
    assert summary["lower_bound_rainfall_mm"] <= r
    assert abs(summary["implied_annual_rainfall_mm"] / r - 1) < 0.01
    above = summary["classes"][1]["hours_per_year_at_or_above_lower"]
    assert 20 <= above <= 100
    assert sum(c["hours_per_year"] for c in summary["classes"][1:]) == pytest.approx(above, rel=1e-9)
