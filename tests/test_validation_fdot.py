"""Validation: FDOT's hydroplaning check (Gallaway film + PAVDRN speed vs design speed).

FDOT's *Design Guidance: Hydroplaning Risk Analysis* (HP program, May 2014) pairs
Gallaway's water film thickness (FHWA-RD-79-31) with PAVDRN's hydroplaning speed
(NCHRP 1-29) and compares it with the expected driver speed.  No published worked
example of that pair on one cross-section could be found with the search tool, so
the published numbers used here are:

- Gallaway's film, TXD 0.5 mm, L 3.65 m, S 0.02: 0.33 mm at 25 mm/h and 0.75 mm at
  50 mm/h (the secondary worked values quoted in DESIGN §4.3, two decimals);
- PAVDRN's two branches at 2.4 mm (TXD 0.91 mm, FDOT's DGAC/PCC MTD): ≈ 48.0 mph
  (thin-film power law) and ≈ 49.5 mph (3.09·A) (DESIGN §5);
- FDOT's MTD of DGAC, 0.91 mm, and PAVDRN's standard tire, 24 psi and 3/32 in
  (FDOT 2014 guidance; NCHRP Research Results Digest 243).

Everything else is hand computation in this file: Gallaway's and PAVDRN's equations
written out in US units as printed, evaluated on the cross-section's geometry, and
compared with what the package gives after routing a synthetic plane (GeoTIFFs with
an explicit CRS and transform, in tmp_path) and running the check.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import rasterio
from rasterio.transform import from_origin

from conftest import write_geotiff
from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.ops.design_check import FDOT_MTD_MM, design_check, section_design_check

DX = 0.1           # m; the plane's divide is the west edge, so column j has L = (j + 0.5)·DX
NCOL = 37          # last column centre at 3.65 m from the divide: DESIGN §4.3's L
NROW = 90
SX = 0.02          # cross-slope draining east, no grade
ORIGIN = (500000.0, 3000000.0)
CRS = "EPSG:26917"
MM_PER_IN, M_PER_FT, KMH_PER_MPH = 25.4, 0.3048, 1.609344
#: (segment id, rows, last column, posted speed km/h); section 4 is in the table but has no cells
SECTIONS = [(1, range(0, 30), NCOL - 1, 110.0), (2, range(30, 60), NCOL - 1, 90.0), (3, range(60, 90), 17, 110.0)]


# --------------------------------------------------------------------------- hand formulas
def gallaway_mm(txd_mm, length_m, slope, intensity_mm_h):
    """Gallaway et al. (1979), FHWA-RD-79-31, as printed in US units (in, in, ft, in/h, ft/ft)."""
    txd = txd_mm / MM_PER_IN
    wd = (0.00338 * txd ** 0.11 * (length_m / M_PER_FT) ** 0.43 * (intensity_mm_h / MM_PER_IN) ** 0.59
          * slope ** -0.42 - txd)
    return max(wd, 0.0) * MM_PER_IN


def gallaway_intensity_mm_h(wft_mm, txd_mm, length_m, slope):
    """Gallaway's equation solved for the intensity that gives *wft_mm*."""
    txd = txd_mm / MM_PER_IN
    k = 0.00338 * txd ** 0.11 * (length_m / M_PER_FT) ** 0.43 * slope ** -0.42
    return ((wft_mm / MM_PER_IN + txd) / k) ** (1 / 0.59) * MM_PER_IN


def pavdrn_mph(wft_mm, txd_mm):
    """PAVDRN's hydroplaning speed (NCHRP 1-29), WD and TXD in inches, as in DESIGN §5."""
    wd, txd = wft_mm / MM_PER_IN, txd_mm / MM_PER_IN
    if wft_mm <= 0:
        return math.inf  # no water above the texture: no hydroplaning
    if wft_mm >= 2.4:
        a = max(10.409 / wd ** 0.06 + 3.507, (28.952 / wd ** 0.06 - 7.817) * txd ** 0.14)
        return 3.09 * a
    return 26.04 * wd ** -0.259


def pavdrn_film_at_mm(speed_mph):
    """Film (mm) at which PAVDRN's thin-film branch gives *speed_mph*."""
    return (speed_mph / 26.04) ** (-1 / 0.259) * MM_PER_IN


# --------------------------------------------------------------------------- fixture
def _write(path, bands: dict, *, nodata=None):
    write_geotiff(path, bands, crs=CRS, transform=from_origin(ORIGIN[0], ORIGIN[1], DX, DX), nodata=nodata)


def _build_work(work, *, risk_film=False):
    import geopandas as gpd
    import pyogrio
    from shapely.geometry import LineString

    from hydrorisk_gis.ops import wft as wft_ops

    work.mkdir(parents=True, exist_ok=True)
    x = (np.arange(NCOL) + 0.5) * DX
    z = np.tile(10.0 - SX * x, (NROW, 1))
    _write(work / "surface.tif", {"z_m": z}, nodata=-9999.0)
    surface = wft_ops.open_surface(work / "surface.tif")
    routing = wft_ops.compute_routing(surface, tile_size=64, min_slope=0.001)
    try:
        wft_ops.write_routing(routing, work / "routing.tif")
    finally:
        routing.close()

    nan = np.full((NROW, NCOL), np.nan)
    seg, speed, station = nan.copy(), nan.copy(), nan.copy()
    for sid, rows, last_col, v in SECTIONS:
        seg[rows.start:rows.stop, :last_col + 1] = sid
        speed[rows.start:rows.stop, :last_col + 1] = v
        station[rows.start:rows.stop, :last_col + 1] = (NROW - np.arange(rows.start, rows.stop)[:, None]) * DX
    on = np.isfinite(seg)
    _write(work / "operating.tif", {
        "heading_x": np.where(on, 0.0, np.nan), "heading_y": np.where(on, 1.0, np.nan),
        "curvature_1_m": np.where(on, 0.0, np.nan), "speed_kmh": speed, "lane_index": np.where(on, 1.0, np.nan),
        "direction": np.where(on, 1.0, np.nan), "segment_id": seg, "surface_code": np.where(on, 1.0, np.nan),
        "station_m": station}, nodata=np.nan)
    # MPD 0.375 mm -> ETD = 0.2 + 0.8·0.375 = 0.5 mm, DESIGN §4.3's TXD
    _write(work / "mpd_mm.tif", {"mpd_mm": np.full((NROW, NCOL), 0.375)}, nodata=-9999.0)
    rows = []
    for sid in (1, 2, 3, 4):
        y0 = ORIGIN[1] - 30 * DX * (sid - 1)
        rows.append({"segment_id": sid, "road_id": 7, "lane_index": 1, "direction": 1,
                     "station_from_m": 3.0 * (sid - 1), "station_to_m": 3.0 * sid, "surface_type": "DGAC",
                     "geometry": LineString([(ORIGIN[0] + 1.8, y0), (ORIGIN[0] + 1.8, y0 - 3.0)])})
    pyogrio.write_dataframe(gpd.GeoDataFrame(rows, crs=CRS), work / "segments.gpkg", layer="segments")
    rng = np.random.default_rng(8)
    risk = {"hydroplaning_risk": rng.uniform(0.0, 0.2, (NROW, NCOL))}
    if risk_film:
        risk["hydroplaning_risk_film"] = risk["hydroplaning_risk"] * rng.uniform(0.0, 1.0, (NROW, NCOL))
    _write(work / "risk.tif", risk, nodata=np.nan)
    return work


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return _build_work(tmp_path_factory.mktemp("fdot") / "work")


def _row(table, sid):
    return table.loc[table["segment_id"] == sid].iloc[0]


# --------------------------------------------------------------------------- tests
def test_routing_gives_the_cross_section_flow_path(work):
    """The check's L and S at the thickest film are the plane's: 3.65 m from the divide, S = 0.02."""
    table = design_check(work, intensity_mm_h=50.0, texture="measured")
    r1 = _row(table, 1)
    assert r1["flowpath_length_at_max_m"] == pytest.approx(3.65, abs=1e-4)
    assert r1["flowpath_slope_at_max"] == pytest.approx(SX, rel=1e-4)
    assert _row(table, 3)["flowpath_length_at_max_m"] == pytest.approx(1.75, abs=1e-4)
    assert r1["txd_mm"] == pytest.approx(0.5, abs=1e-6) and r1["txd_source"] == "measured_etd"


@pytest.mark.parametrize("intensity_mm_h, published_mm", [(25.0, 0.33), (50.0, 0.75)])
def test_gallaway_worked_values_on_the_plane(work, intensity_mm_h, published_mm):
    """DESIGN §4.3: TXD 0.5 mm, L 3.65 m, S 0.02 -> 0.33 mm at 25 mm/h, 0.75 mm at 50 mm/h."""
    table = design_check(work, intensity_mm_h=intensity_mm_h, texture="measured")
    # two printed decimals (±0.005) and the float32 geometry
    assert _row(table, 1)["wft_max_mm"] == pytest.approx(published_mm, abs=0.006)
    assert _row(table, 1)["wft_max_mm"] == pytest.approx(gallaway_mm(0.5, 3.65, SX, intensity_mm_h), rel=1e-4)


def test_pavdrn_branches_at_2_4_mm_and_on_the_plane(work):
    """DESIGN §5: at 2.4 mm (TXD 0.91) PAVDRN's branches give ≈ 48.0 and 49.5 mph; the plane's
    films just below and above the switch give the hand PAVDRN speeds on either side."""
    assert 26.04 * (2.4 / MM_PER_IN) ** -0.259 == pytest.approx(48.0, abs=0.05)
    assert pavdrn_mph(2.4, 0.91) == pytest.approx(49.5, abs=0.05)
    assert FDOT_MTD_MM["DGAC"] == 0.91
    for film in (2.3, 2.5):
        intensity = gallaway_intensity_mm_h(film, 0.91, 3.65, SX)
        table = design_check(work, intensity_mm_h=intensity, texture="fdot")
        r1 = _row(table, 1)
        assert r1["txd_source"] == "fdot_table" and r1["txd_mm"] == 0.91
        assert r1["wft_max_mm"] == pytest.approx(film, abs=0.002)
        speed_mph = r1["vp_max_film_kmh"] / KMH_PER_MPH
        assert speed_mph == pytest.approx(pavdrn_mph(r1["wft_max_mm"], 0.91), rel=1e-9)
        if film < 2.4:   # the power law on its way down to 48.0 at the switch
            assert 48.0 < speed_mph < 48.0 * (2.3 / 2.4) ** -0.259 + 0.05
        else:            # the 3.09·A branch below its 49.5 at the switch
            assert 48.0 < speed_mph < 49.5


def test_flags_and_margins_match_hand_computation(work):
    """Per section: V_p at the max and p95 film, V_p − V and the flag, all by hand."""
    intensity = 50.0
    table = design_check(work, intensity_mm_h=intensity, texture="measured")
    for sid, rows, last_col, posted in SECTIONS:
        films = [gallaway_mm(0.5, (j + 0.5) * DX, SX, intensity) for j in range(last_col + 1)]
        cells = np.repeat(np.array(films)[None, :], len(rows), axis=0).ravel()
        wmax, w95 = max(films), float(np.percentile(cells, 95))
        vp = pavdrn_mph(wmax, 0.5) * KMH_PER_MPH
        vp95 = pavdrn_mph(w95, 0.5) * KMH_PER_MPH
        r = _row(table, sid)
        assert r["n_cells"] == len(rows) * (last_col + 1)
        assert r["wft_max_mm"] == pytest.approx(wmax, rel=1e-4)
        assert r["wft_p95_mm"] == pytest.approx(w95, rel=1e-4)
        assert r["vp_max_film_kmh"] == pytest.approx(vp, rel=1e-4)
        assert r["design_speed_kmh"] == r["driver_speed_kmh"] == pytest.approx(posted)
        assert r["margin_kmh"] == pytest.approx(vp - posted, abs=0.02)
        assert r["margin_p95_kmh"] == pytest.approx(vp95 - posted, abs=0.02)
        assert bool(r["flag"]) is (vp < posted)
        assert bool(r["flag_p95"]) is (vp95 < posted)
    # the three cases differ: the full-width lane at 110 km/h fails (V_p ≈ 104 km/h), the
    # same lane at 90 km/h passes, and a 1.75 m path at 110 km/h passes
    assert [bool(_row(table, s)["flag"]) for s in (1, 2, 3)] == [True, False, False]
    assert _row(table, 1)["rank"] == 1
    empty = _row(table, 4)
    assert all(pd.isna(empty[c]) for c in ("wft_max_mm", "n_cells", "rank", "flag"))


def test_design_speed_margin_and_drivers_slow_down(work):
    """Design speed = posted + margin; FDOT's slow-down applies from 0.25 in/h (6.35 mm/h) only."""
    for intensity, slows in ((50.0, True), (7.0, True), (6.0, False)):
        table = design_check(work, intensity_mm_h=intensity, texture="measured", design_speed_margin_kmh=8.0,
                             wet_speed_reduction_kmh=10.0)
        for sid, _, last_col, posted in SECTIONS:
            r = _row(table, sid)
            driver = posted + 8.0 - (10.0 if slows else 0.0)
            vp = pavdrn_mph(gallaway_mm(0.5, (last_col + 0.5) * DX, SX, intensity), 0.5) * KMH_PER_MPH
            assert r["design_speed_kmh"] == pytest.approx(posted + 8.0)
            assert r["driver_speed_kmh"] == pytest.approx(driver)
            assert bool(r["flag"]) is (vp < driver)
            if math.isfinite(vp):
                assert r["margin_kmh"] == pytest.approx(vp - driver, abs=0.02)


def test_critical_intensity_by_hand(work):
    """The smallest intensity at which the max-film check fails: PAVDRN inverted at the design
    speed, then Gallaway inverted for that film (both films below PAVDRN's 2.4 mm switch)."""
    table = design_check(work, texture="measured")
    for sid, _, last_col, posted in SECTIONS:
        film = pavdrn_film_at_mm(posted / KMH_PER_MPH)
        assert film < 2.4
        expected = gallaway_intensity_mm_h(film, 0.5, (last_col + 0.5) * DX, SX)
        got = _row(table, sid)["critical_intensity_mm_h"]
        if expected <= 101.6:
            assert got == pytest.approx(expected, rel=2e-4)
        else:
            assert np.isnan(got)
    # at the default 4 in/h every section with a critical intensity below it is flagged
    for sid, *_ in SECTIONS:
        r = _row(table, sid)
        assert bool(r["flag"]) is bool(np.isfinite(r["critical_intensity_mm_h"]))


def test_hr_columns_beside_the_check(tmp_path, work):
    """H_R per section is the brute-force mean / max / p95 of risk.tif over the section's cells;
    the film part is there only when risk.tif has the band."""
    with rasterio.open(work / "risk.tif") as src:
        hr = src.read(1).astype(np.float64)
    with rasterio.open(work / "operating.tif") as src:
        seg = src.read(list(src.descriptions).index("segment_id") + 1).astype(np.float64)
    table = design_check(work, intensity_mm_h=50.0, texture="measured")
    assert "hr_film_mean" not in table.columns
    for sid, *_ in SECTIONS:
        values = hr[seg == sid]
        r = _row(table, sid)
        assert r["hr_mean"] == pytest.approx(values.mean(), rel=1e-9)
        assert r["hr_max"] == pytest.approx(values.max(), rel=1e-9)
        assert r["hr_p95"] == pytest.approx(np.percentile(values, 95), rel=1e-9)

    with_film = _build_work(tmp_path / "work", risk_film=True)
    with rasterio.open(with_film / "risk.tif") as src:
        film = src.read(2).astype(np.float64)
    table = design_check(with_film, intensity_mm_h=50.0, texture="measured")
    for sid, *_ in SECTIONS:
        assert _row(table, sid)["hr_film_max"] == pytest.approx(film[seg == sid].max(), rel=1e-9)


def test_ponding_adds_standing_water(tmp_path):
    """With the routing's depression depth, a 3 mm bird bath adds 3 mm to Gallaway's film and the
    section fails at any rain (standing water)."""
    seg = np.array([[1.0, 1.0, 2.0, 2.0]])
    length = np.array([[1.0, 3.65, 1.0, 3.65]])
    slope = np.full((1, 4), SX)
    ponded = np.array([[0.0, 0.003, 0.0, 0.0]])
    table = section_design_check(seg, flowpath_length_m=length, flowpath_mean_slope=slope,
                                 speed_kmh=np.full((1, 4), 90.0), txd_mm=0.5, intensity_mm_h=25.0,
                                 ponded_depth_m=ponded)
    r1, r2 = table.iloc[0], table.iloc[1]
    assert r1["wft_max_mm"] == pytest.approx(gallaway_mm(0.5, 3.65, SX, 25.0) + 3.0, rel=1e-9)
    assert r2["wft_max_mm"] == pytest.approx(gallaway_mm(0.5, 3.65, SX, 25.0), rel=1e-9)
    assert bool(r1["flag"]) and r1["critical_intensity_mm_h"] == 0.0
    assert not bool(r2["flag"])


def test_bad_input_is_one_clear_error(tmp_path, work):
    with pytest.raises(InvalidArgumentError, match="intensity_mm_h must be > 0"):
        design_check(work, intensity_mm_h=0.0)
    with pytest.raises(InvalidArgumentError, match="texture must be one of"):
        design_check(work, texture="sand_patch")
    with pytest.raises(DataFileError, match="work folder"):
        design_check(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataFileError, match="routing raster"):
        design_check(tmp_path / "empty")


def test_command_writes_the_table(tmp_path, work, capsys):
    from hydrorisk_gis.cli import main

    out = tmp_path / "design_check.csv"
    assert main(["design-check", str(work), "-o", str(out), "--intensity-mm-h", "50",
                 "--texture", "measured"]) == 0
    table = pd.read_csv(out)
    flags = table.set_index("segment_id")["flag"]
    assert [str(flags[s]) for s in (1, 2, 3)] == ["True", "False", "False"] and pd.isna(flags[4])
    assert "1 flagged" in capsys.readouterr().err
    assert main(["design-check", str(tmp_path / "nowhere"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "work folder" in err[0]
