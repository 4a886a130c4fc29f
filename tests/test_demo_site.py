"""The embedded demo site: reproducibility, formats, CRS and agreement with the design.

The expected values come from the design itself (site.json stations and the
AASHTO-style cross-section: −2 % crown, 0 at the ZCS, +e on the curve, −1 % grade),
from geometry (a circle of radius R about the curve centre) and from the NOAA Atlas 14
Fort Myers values listed in DESIGN §7.1 — not from the generator's functions.
"""

from __future__ import annotations

import hashlib
import json
import math
from decimal import Decimal
from pathlib import Path

import laspy
import numpy as np
import pyogrio
import pytest
import rasterio
from pyproj import Transformer
from scipy.ndimage import map_coordinates

from hydrorisk_gis.cli import main
from hydrorisk_gis.demo import write_demo_site

FORT_MYERS_60MIN_MM_H = {1: 54.4, 2: 60.5, 5: 70.9, 10: 79.5, 25: 91.9, 50: 101.6, 100: 111.3}  # DESIGN §7.1
# NOAA Atlas 14 Vol. 9 v2 PFDS point estimates (PDS, mean) at Fort Myers, lat 26.6 lon -81.9:
# depth (in) by duration (min) and recurrence interval (yr), 1..100 yr, as the PFDS table prints them.
PFDS_DEPTH_IN = {
    5: (0.553, 0.620, 0.731, 0.822, 0.950, 1.05, 1.15),
    10: (0.810, 0.908, 1.07, 1.20, 1.39, 1.54, 1.68),
    15: (0.988, 1.11, 1.30, 1.47, 1.70, 1.87, 2.05),
    30: (1.60, 1.79, 2.11, 2.37, 2.74, 3.02, 3.31),
    60: (2.14, 2.38, 2.79, 3.13, 3.62, 4.00, 4.38),
}
MM_PER_THOUSANDTH_INCH = 0.0254


def _hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The default demo (600 m, seed 1), written once for the module."""
    out = tmp_path_factory.mktemp("demo")
    summary = write_demo_site(out)
    meta = json.loads((out / "site.json").read_text())
    return out, meta, summary


# ---------------------------------------------------------------- reproducibility
def test_same_seed_gives_identical_bytes_and_other_seed_differs(tmp_path):
    a = _hashes(Path(write_demo_site(tmp_path / "a", length_m=300, seed=7).outdir))
    b = _hashes(Path(write_demo_site(tmp_path / "b", length_m=300, seed=7).outdir))
    c = _hashes(Path(write_demo_site(tmp_path / "c", length_m=300, seed=8).outdir))
    assert len(a) == 41  # DEM, MPD, LAZ, GPKG, 7 intervals x 5 durations of grids, fleet, site.json — nothing else
    assert a == b
    for name in ("dem/dem_1m.tif", "scan/mobile_scan.laz", "texture/mpd_mm.tif", "site.json"):
        assert a[name] != c[name], name
    # the design-only products do not depend on the seed
    for name in ("network/centerlines.gpkg", "fleet.csv", "rainfall/se10yr60ma.asc", "rainfall/se2yr05ma.asc"):
        assert a[name] == c[name], name


def test_rewrite_into_existing_folder_is_identical_and_leaves_no_partials(tmp_path):
    first = _hashes(Path(write_demo_site(tmp_path, length_m=200, seed=3).outdir))
    (tmp_path / "dem" / "dem_1m.tif").write_bytes(b"stale")
    second = _hashes(Path(write_demo_site(tmp_path, length_m=200, seed=3).outdir))
    assert first == second
    assert not [p for p in tmp_path.rglob("*") if "partial" in p.name]


def test_site_json_checksums_match_files(site):
    out, meta, _ = site
    for rel, entry in meta["files"].items():
        data = (out / rel).read_bytes()
        assert hashlib.sha256(data).hexdigest() == entry["sha256"], rel
        assert len(data) == entry["bytes"]


def test_default_size_budget(site):
    # its time (budget 60 s) is measured by benchmarks/bench_margin.py, not asserted here
    out, meta, summary = site
    total = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    assert total < 30e6
    assert 1_000_000 <= meta["scan"]["point_count"] <= 3_000_000
    assert "points" in summary.line() and str(out) in summary.line()


# ---------------------------------------------------------------- formats and CRS
def test_files_open_with_expected_crs_and_location(site):
    out, meta, _ = site
    for rel in ("dem/dem_1m.tif", "texture/mpd_mm.tif"):
        with rasterio.open(out / rel) as src:
            assert src.crs.to_epsg() == 26917
            assert src.nodata is not None and src.dtypes[0] == "float32"
            assert src.profile["tiled"]
            assert "TIFFTAG_DATETIME" not in src.tags()
            west, south, east, north = src.bounds
    with rasterio.open(out / "dem/dem_1m.tif") as src:
        assert src.res == (1.0, 1.0)
        lon, lat = Transformer.from_crs(26917, 4269, always_xy=True).transform(
            (src.bounds.left + src.bounds.right) / 2, (src.bounds.bottom + src.bounds.top) / 2)
        assert abs(lat - 26.64) < 0.01 and abs(lon + 81.87) < 0.01  # Fort Myers, FL
        assert src.width > 3 * src.height  # slim, east–west corridor
    with laspy.open(out / "scan/mobile_scan.laz") as f:
        h = f.header
        assert str(h.version) == "1.4" and h.point_format.id in (6, 7)
        assert h.parse_crs().to_epsg() == 26917
        assert h.global_encoding.wkt
        assert "label" in [d.name for d in h.point_format.extra_dimensions]
        assert h.point_count == meta["scan"]["point_count"]
    info = pyogrio.read_info(out / "network/centerlines.gpkg", layer="centerlines")
    assert info["crs"] == "EPSG:26917"
    assert info["geometry_type"] == "LineString"


def test_centrelines_attributes_and_vertices(site):
    out, meta, _ = site
    frame = pyogrio.read_dataframe(out / "network/centerlines.gpkg", layer="centerlines")
    for col in ("ROADWAY_ID", "SPEED_MPH", "LANES", "LANE_WIDTH_FT", "SHLD_WIDTH_FT", "ONEWAY", "AADT", "SURF_TYPE"):
        assert col in frame.columns
    assert frame["ROADWAY_ID"].map(type).eq(str).all()
    assert set(frame["SPEED_MPH"]) == {55, 45}
    assert (frame["LANES"] == 2).all() and (frame["ONEWAY"] == "N").all()
    assert frame["LANE_WIDTH_FT"].iloc[0] == pytest.approx(3.6 / 0.3048, abs=0.06)
    assert frame["SHLD_WIDTH_FT"].iloc[0] == pytest.approx(1.2 / 0.3048, abs=0.1)
    assert np.issubdtype(frame["SPEED_MPH"].dtype, np.integer) and np.issubdtype(frame["AADT"].dtype, np.integer)
    length = frame.geometry.length.sum()
    assert length == pytest.approx(meta["length_m"], rel=1e-4)
    # the 45 mph piece spans the curve (TS … ST of unit 0)
    stations = meta["alignment"]["units"][0]["stations_m"]
    curve = frame[frame["SPEED_MPH"] == 45].geometry.length.sum()
    assert curve > stations["ST"] - stations["TS"]
    for geom in frame.geometry:
        xy = np.asarray(geom.coords)
        step = np.hypot(*np.diff(xy, axis=0).T)
        assert step.max() <= 5.01 and len(xy) >= 3


# --------------------------------------------------- the scan lies on the design
def _scan(out):
    las = laspy.read(out / "scan/mobile_scan.laz")
    return np.asarray(las.x), np.asarray(las.y), np.asarray(las.z), np.asarray(las.classification), np.asarray(las.label)


def _tangent_frame(meta, x, y):
    """(station, left offset) on the first tangent from the start point and heading."""
    al = meta["alignment"]
    th = math.radians(al["start_heading_deg"])
    dx, dy = x - al["origin_x"], y - al["origin_y"]
    return dx * math.cos(th) + dy * math.sin(th), -dx * math.sin(th) + dy * math.cos(th)


def _centreline_z(meta, s):
    al = meta["alignment"]
    return al["start_elevation_m"] + al["grade"] * s


def test_scan_classes_and_labels(site):
    out, meta, _ = site
    x, y, z, cls, label = _scan(out)
    assert set(np.unique(cls)) == {2, 11}
    np.testing.assert_array_equal(label == 1, cls == 11)
    s, o = _tangent_frame(meta, x, y)
    near = (s > 50) & (s < 150)
    lane_w = meta["cross_section"]["lane_width_m"]
    assert np.all(np.abs(o[near & (cls == 11)]) <= lane_w + 0.03)
    assert np.all(np.abs(o[near & (cls == 2)]) >= lane_w - 0.03)
    # spacing: ~ 8 cm along, ~ 4 cm across → 250–400 points per m² on the pavement
    box = near & (np.abs(o) < 3.0)
    density = box.sum() / (100.0 * 6.0)
    assert 250 < density < 400


def test_scan_gps_time_and_intensity_are_plausible(site):
    out, meta, _ = site
    las = laspy.read(out / "scan/mobile_scan.laz")
    # adjusted standard GPS time: GPS seconds − 1e9; 2024-03-12 15:00:00 UTC + 18 leap seconds
    gps_epoch_to_start = (np.datetime64("2024-03-12T15:00:00") - np.datetime64("1980-01-06T00:00:00")) / np.timedelta64(1, "s")
    t0 = gps_epoch_to_start + 18 - 1e9
    t = np.asarray(las.gps_time)
    assert t.min() == pytest.approx(t0, abs=0.01)
    assert t.max() - t.min() == pytest.approx(meta["length_m"] / 20.0, rel=0.01)  # 72 km/h van
    x, y = np.asarray(las.x), np.asarray(las.y)
    s, o = _tangent_frame(meta, x, y)
    near = (s > 50) & (s < 150)
    intensity = np.asarray(las.intensity).astype(float)
    edge_line = np.median(intensity[near & (np.abs(np.abs(o) - 3.525) < 0.05)])
    asphalt = np.median(intensity[near & (np.abs(np.abs(o) - 1.8) < 0.2)])
    assert edge_line > 3 * asphalt


def test_scan_on_tangent_matches_normal_crown(site):
    out, meta, _ = site
    x, y, z, _, _ = _scan(out)
    s, o = _tangent_frame(meta, x, y)
    # between the wheel paths (lane centre ± 0.4 m): no rut
    sel = (np.abs(s - 100.0) < 1.0) & (np.abs(np.abs(o) - 1.8) < 0.4)
    expected = _centreline_z(meta, s[sel]) - 0.02 * np.abs(o[sel])
    resid = z[sel] - expected
    assert sel.sum() > 1000
    assert abs(resid.mean()) < 0.001
    assert 0.003 < resid.std() < 0.006  # σ ≈ 4 mm noise
    # wheel paths are rutted 4–8 mm
    for path in (-2.7, -0.9, 0.9, 2.7):
        rut = (np.abs(s - 100.0) < 1.0) & (np.abs(o - path) < 0.05)
        depth_mm = -1000 * (z[rut] - (_centreline_z(meta, s[rut]) - 0.02 * np.abs(o[rut]))).mean()
        assert 3.5 < depth_mm < 8.5, (path, depth_mm)


def test_scan_at_zcs_is_level_on_the_outer_half(site):
    out, meta, _ = site
    x, y, z, _, _ = _scan(out)
    ts = meta["alignment"]["units"][0]["stations_m"]["ZCS"]
    s, o = _tangent_frame(meta, x, y)
    for side, expected_slope in ((+1, 0.0), (-1, 0.02)):  # outer (left) half level; inner keeps the crown
        sel = (np.abs(s - ts) < 0.5) & (side * o > 0.2) & (side * o < 3.4) & (np.abs(np.abs(o) - 0.9) > 0.45) \
            & (np.abs(np.abs(o) - 2.7) > 0.45)
        coef = np.polyfit(o[sel], z[sel] - _centreline_z(meta, s[sel]), 1)
        assert coef[0] == pytest.approx(expected_slope, abs=0.001)
        assert coef[1] == pytest.approx(0.0, abs=0.002)


def test_scan_on_curve_lies_on_superelevated_plane_about_the_curve_centre(site):
    out, meta, _ = site
    x, y, z, _, _ = _scan(out)
    curve = meta["alignment"]["curves"][0]
    assert curve["turn"] == "right"
    radius = meta["alignment"]["radius_m"]
    e = meta["alignment"]["superelevation"]
    mc = meta["alignment"]["units"][0]["stations_m"]["MC"]
    th = math.radians(curve["mc_heading_deg"])
    ds = (x - curve["mc_x"]) * math.cos(th) + (y - curve["mc_y"]) * math.sin(th)
    # left offset from the circle: the centre is on the right, so o = distance − R
    o = np.hypot(x - curve["centre_x"], y - curve["centre_y"]) - radius
    sel = (np.abs(ds) < 1.0) & (np.abs(o) < 3.4) & (np.abs(np.abs(o) - 0.9) > 0.45) & (np.abs(np.abs(o) - 2.7) > 0.45)
    expected = _centreline_z(meta, mc + ds[sel]) + e * o[sel]  # falls toward the centre (right)
    resid = z[sel] - expected
    assert sel.sum() > 1000
    assert abs(resid.mean()) < 0.001 and resid.std() < 0.006


# --------------------------------------------------- DEM cross-slope vs the design
def _dem_profile(out, meta, centre_xy, heading_rad, offsets, along):
    """DEM (bilinear) at left offsets *offsets* of stations *along* about centre_xy."""
    with rasterio.open(out / "dem/dem_1m.tif") as src:
        z = src.read(1, masked=True).filled(np.nan).astype(float)
        t = src.transform
    ds, oo = np.meshgrid(along, offsets, indexing="ij")
    px = centre_xy[0] + ds * math.cos(heading_rad) - oo * math.sin(heading_rad)
    py = centre_xy[1] + ds * math.sin(heading_rad) + oo * math.cos(heading_rad)
    col, row = (px - t.c) / t.a, (py - t.f) / t.e
    return map_coordinates(z, [row - 0.5, col - 0.5], order=1), ds, oo


def _fit_half_slope(values, oo):
    return np.polyfit(oo.ravel(), values.ravel(), 1)[0]


@pytest.mark.parametrize("where", ["tangent", "zcs", "curve"])
def test_dem_cross_slope_matches_design(site, where):
    out, meta, _ = site
    al = meta["alignment"]
    stations = al["units"][0]["stations_m"]
    along = np.linspace(-10.0, 10.0, 21)  # ±10 m of stations: the DEM has σ = 3 mm cell noise
    if where == "curve":
        c = al["curves"][0]
        centre, th = (c["mc_x"], c["mc_y"]), math.radians(c["mc_heading_deg"])
        window = np.linspace(0.4, 2.4, 11)
        e = al["superelevation"]
        expected = {+1: e, -1: e}  # dz/do: the whole road falls toward the centre (right)
    else:
        s0 = 100.0 if where == "tangent" else stations["ZCS"]
        th = math.radians(al["start_heading_deg"])
        centre = (al["origin_x"] + s0 * math.cos(th), al["origin_y"] + s0 * math.sin(th))
        window = np.linspace(1.4, 2.6, 7)
        expected = {+1: -0.02, -1: 0.02} if where == "tangent" else {+1: 0.0, -1: 0.02}
    # tolerance 0.4 % (a fifth of the crown): the 1 m DEM blurs the crown and the lane/shoulder
    # breaks over about a metre, which biases half-lane fits by up to ~0.3 %
    for side in (+1, -1):
        values, _, oo = _dem_profile(out, meta, centre, th, side * window, along)
        assert np.all(np.isfinite(values))
        assert _fit_half_slope(values, oo) == pytest.approx(expected[side], abs=0.004), (where, side)
    if where == "curve":  # DESIGN §3: tan θb = −∇z·n̂ with n̂ toward the centre (right) is +e
        values, _, oo = _dem_profile(out, meta, centre, th, np.linspace(-2.6, 2.6, 14), along)
        grad_dot_n = -_fit_half_slope(values, oo)  # n̂ = right normal = −(left normal)
        assert -grad_dot_n == pytest.approx(e, abs=0.004)


def test_dem_grade_and_offset_to_scan(site):
    out, meta, _ = site
    al = meta["alignment"]
    th = math.radians(al["start_heading_deg"])
    along = np.linspace(40.0, 160.0, 61)
    values, ds, oo = _dem_profile(out, meta, (al["origin_x"], al["origin_y"]), th, np.array([1.8, -1.8]), along)
    grade = np.polyfit(ds.ravel(), values.ravel(), 1)[0]
    assert grade == pytest.approx(al["grade"], abs=0.0005)
    offset = values - (_centreline_z(meta, ds) - 0.02 * 1.8)
    assert offset.mean() == pytest.approx(meta["dem"]["vertical_offset_vs_scan_m"], abs=0.01)
    assert 0.02 <= offset.mean() <= 0.06  # "a few cm" above the scan


def test_texture_varies_along_the_road(site):
    out, meta, _ = site
    with rasterio.open(out / "texture/mpd_mm.tif") as src:
        assert src.res == (0.5, 0.5)
        mpd = src.read(1, masked=True).compressed()
    assert 0.3 < np.percentile(mpd, 1) < 0.55  # the worn stretch
    assert 1.0 < np.percentile(mpd, 99) < 1.4
    assert 0.75 < np.median(mpd) < 1.1


# ---------------------------------------------------------------- rainfall grids
def test_noaa_grids_parse_and_give_fort_myers_values(site):
    out, meta, _ = site
    lon, lat = meta["site"]["lon"], meta["site"]["lat"]
    by_duration = {}
    for minutes, depths_in in PFDS_DEPTH_IN.items():
        grids = {}
        for years, depth_in in zip(FORT_MYERS_60MIN_MM_H, depths_in):
            path = out / "rainfall" / f"se{years}yr{minutes:02d}ma.asc"
            assert not path.with_suffix(".prj").exists()
            head = path.read_text().splitlines()[:6]
            assert [line.split()[0] for line in head] == ["ncols", "nrows", "xllcorner", "yllcorner", "cellsize",
                                                          "NODATA_value"]
            with rasterio.open(path) as src:
                assert src.driver == "AAIGrid"
                assert src.crs is None  # published without .prj: NAD83 geographic by convention
                assert src.res[0] == pytest.approx(1 / 120, abs=1e-9)
                assert src.nodata == -9
                assert src.width >= 40 and src.height >= 40
                values = src.read(1)
                row, col = src.index(lon, lat)
            assert np.issubdtype(values.dtype, np.integer)
            grids[years] = values
            # the d-minute depth at the site is the published PFDS depth (1/1000 in)
            assert values[row, col] == round(1000 * depth_in)
            if minutes == 60:  # and the 60-min row is DESIGN §7.1's intensities (0.1 mm/h)
                intensity_mm_h = values[row, col] * MM_PER_THOUSANDTH_INCH
                assert intensity_mm_h == pytest.approx(FORT_MYERS_60MIN_MM_H[years], abs=0.05)
        stack = np.stack([grids[t] for t in sorted(grids)])
        missing = stack == -9
        assert missing.any() and (missing == missing[0]).all()
        rows, cols = np.nonzero(missing[0])
        assert np.min(np.hypot(rows - row, cols - col)) > 10  # missing cells are far from the site
        valid = ~missing[0]
        assert np.all(np.diff(stack[:, valid], axis=0) > 0)  # monotone in T at every cell
        field = grids[10][valid]
        assert field.max() / field.min() > 1.01  # a spatial gradient
        by_duration[minutes] = stack
    # depth grows with the duration at every cell and interval (intensity falls)
    durations = sorted(by_duration)
    for short, long in zip(durations[:-1], durations[1:]):
        valid = by_duration[short] != -9
        assert np.all(by_duration[long][valid] > by_duration[short][valid])
    assert meta["rainfall"]["durations_min"] == durations
    assert meta["rainfall"]["annual_rainfall_mm"] == pytest.approx(57.41 * 25.4, abs=0.05)  # 1991-2020 normal, 0.1 mm


# ---------------------------------------------------------------- fleet
def test_fleet_partition_and_defaults(site):
    out, _, _ = site
    import csv

    with open(out / "fleet.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["class"] for r in rows] == ["car_tread", "car_bald", "noncar_tread", "noncar_bald"]
    assert list(rows[0]) == ["class", "description", "share", "tire_pressure_kpa", "tread_depth_mm",
                             "speed_factor", "eta_x", "eta_y", "alpha", "beta", "tire_type", "vp_model",
                             "footprint_aspect_ratio"]
    # heavy vehicles run truck tires (Gallaway/PAVDRN are passenger-tire regressions, DESIGN §5)
    assert [r["tire_type"] for r in rows] == ["passenger", "passenger", "truck", "truck"]
    shares = {r["class"]: Decimal(r["share"]) for r in rows}
    assert sum(shares.values()) == 1
    car = shares["car_tread"] + shares["car_bald"]
    assert shares["car_bald"] / car == Decimal("0.09")  # NHTSA 2001
    assert Decimal("0.05") <= 1 - car <= Decimal("0.15")  # FHWA rural non-Interstate heavy share
    by = {r["class"]: r for r in rows}
    assert float(by["car_tread"]["tire_pressure_kpa"]) == pytest.approx(30 * 6.894757, abs=0.5)
    assert float(by["noncar_tread"]["tire_pressure_kpa"]) == pytest.approx(100 * 6.894757, abs=1.0)
    assert float(by["car_bald"]["tread_depth_mm"]) <= 1.6  # "bald" = 2/32 in (1.59 mm) or less
    assert 7.0 <= float(by["car_tread"]["tread_depth_mm"]) <= 8.0
    assert all(r["alpha"] == "" and r["beta"] == "" for r in rows)


# ---------------------------------------------------------------- command
def test_command_writes_and_summarises(tmp_path, capsys):
    assert main(["demo-data", str(tmp_path / "d"), "--length-m", "120", "--seed", "5"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scan points" in err[0] and str(tmp_path / "d") in err[0]
    assert json.loads((tmp_path / "d" / "site.json").read_text())["seed"] == 5


@pytest.mark.parametrize("args, word", [(["--length-m", "10"], "--length-m"), (["--seed", "-1"], "--seed")])
def test_command_rejects_bad_arguments(tmp_path, capsys, args, word):
    assert main(["demo-data", str(tmp_path / "d"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0]
    assert not (tmp_path / "d").exists()


# ---------------------------------------------------------------- longer corridors
@pytest.mark.slow
def test_longer_corridor_repeats_the_unit_mirrored(tmp_path):
    out = tmp_path / "long"
    write_demo_site(out, length_m=1300, seed=2)
    meta = json.loads((out / "site.json").read_text())
    al = meta["alignment"]
    assert [u["turn"] for u in al["units"]] == ["right", "left", "right"]
    assert [c["turn"] for c in al["curves"]] == ["right", "left"]
    frame = pyogrio.read_dataframe(out / "network/centerlines.gpkg", layer="centerlines")
    assert list(frame["SPEED_MPH"]) == [55, 45, 55, 45, 55]
    assert frame.geometry.length.sum() == pytest.approx(1300, rel=1e-4)
    # unit 1 turns left: its curve falls toward the left (dz/do = −e on both halves)
    c = al["curves"][1]
    th = math.radians(c["mc_heading_deg"])
    e = al["superelevation"]
    along = np.linspace(-10.0, 10.0, 21)
    for side in (+1, -1):
        values, _, oo = _dem_profile(out, meta, (c["mc_x"], c["mc_y"]), th, side * np.linspace(0.4, 2.4, 11), along)
        assert _fit_half_slope(values, oo) == pytest.approx(-e, abs=0.004)
    # the corridor stays slim: the DEM is far wider than tall
    with rasterio.open(out / "dem/dem_1m.tif") as src:
        assert src.width > 8 * src.height
