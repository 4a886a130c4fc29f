"""The report module (hydrorisk_gis/report): parameters from the run's outputs, units, pooled maps.

Answers that do not come from the code under test: Eq. 8 evaluated by hand
(H_P = ½ at PM = α, slope β there; seed Eq. 8 and its worked example), the exact
inch / foot / mile (NIST SP 811), brute-force block maxima, pyproj for lon/lat.
"""

from __future__ import annotations

import json
import math
import sqlite3

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pyogrio  # noqa: E402
import pytest  # noqa: E402
import rasterio  # noqa: E402

from hydrorisk_gis.cli import main  # noqa: E402
from hydrorisk_gis.ops.package import build_package  # noqa: E402
from hydrorisk_gis.report.build import build_report  # noqa: E402
from qgis_client.synthetic_work import SHARES, VEHICLE_CLASSES, make_work_folder  # noqa: E402

ALPHA, BETA = 0.3, -8.0  # not the seed's 0.2 / -5, nor the config defaults
FLEET_CSV = "class,share,tire_pressure_kpa,tread_depth_mm,alpha,beta\n" + "".join(
    f"{name},{share},{kpa},{tread},,\n" for name, share, kpa, tread in
    zip(VEHICLE_CLASSES, SHARES, (207, 207, 690), (6, 1.6, 10)))


def _hp(pm, alpha, beta):
    """Seed Eq. 8 written out here: H_P = (1 + (PM/α)^(−4αβ))^(−1), PM > 0."""
    return 1.0 / (1.0 + (pm / alpha) ** (-4.0 * alpha * beta))


def _pm_brute(x, y, a, b):
    """Distance from (x, y) inside the ellipse to it, by 2e5 samples (≈ 1e-5 g)."""
    t = np.linspace(0, 2 * np.pi, 200_000, endpoint=False)
    return float(np.min(np.hypot(a * np.cos(t) - x, b * np.sin(t) - y)))


def _run(root, *, units="si", fleet_alpha=None):
    """A synthetic work folder whose fleet.json comes from `hydrorisk fleet` with --alpha/--beta."""
    work = make_work_folder(root / "work")
    if fleet_alpha is not None:
        (root / "fleet.csv").write_text(FLEET_CSV)
        assert main(["fleet", str(root / "fleet.csv"), "-o", str(work / "fleet.json"),
                     "--alpha", str(fleet_alpha[0]), "--beta", str(fleet_alpha[1])]) == 0
        # the worst cell leaves alpha, beta, pm_g and h_p to the report (the fleet's are used)
        worst = json.loads((work / "worst_cells.json").read_text())
        for cell in worst["cells"]:
            cell.pop("alpha"), cell.pop("beta")
        (work / "worst_cells.json").write_text(json.dumps(worst))
    build_package(work, output=root / "risk.gpkg", units=units)
    return work


@pytest.fixture(scope="module")
def alpha_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("alpha")
    work = _run(root, fleet_alpha=(ALPHA, BETA))
    return root, work, build_report(work, gpkg=root / "risk.gpkg", outdir=root / "report")


def test_fig2_draws_the_runs_alpha_and_beta(alpha_run):
    _, _, summary = alpha_run
    data = summary["data"]["fig2_hp_vs_pm"]
    assert [c["name"] for c in data["curves"]] == VEHICLE_CLASSES
    for curve in data["curves"]:
        assert (curve["alpha_g"], curve["beta_1_g"]) == (ALPHA, BETA)
        pm, hp = curve["pm_g"], curve["h_p"]
        np.testing.assert_allclose(hp, _hp(pm, ALPHA, BETA), rtol=1e-12)
        # the curve crosses ½ at PM = α with slope β (what α and β mean in Eq. 8)
        assert np.interp(ALPHA, pm, hp) == pytest.approx(0.5, abs=2e-3)
        i = int(np.argmin(abs(pm - ALPHA)))
        slope = (hp[i + 1] - hp[i - 1]) / (pm[i + 1] - pm[i - 1])
        assert slope == pytest.approx(BETA, rel=0.01)
    assert data["seed_reference"]  # no class has the seed's 0.2 / -5: its curve is drawn for reference


def test_fig5_computes_hp_with_the_fleets_alpha_and_beta(alpha_run):
    root, work, summary = alpha_run
    worst = json.loads((work / "worst_cells.json").read_text())["cells"][0]
    drawn = summary["data"]["fig5_pe_pm"]["cells"][0]["envelopes"]
    assert len(drawn) == len(worst["envelopes"])
    for env, out in zip(worst["envelopes"], drawn):
        pm = _pm_brute(0.0, env["required_a_y_g"], env["semi_axis_brk_g"], env["semi_axis_y_g"])
        assert out["pm_g"] == pytest.approx(pm, abs=1e-4)
        assert out["h_p"] == pytest.approx(_hp(pm, ALPHA, BETA), rel=1e-3)
        assert out["h_p"] != pytest.approx(_hp(pm, 0.2, -5.0), rel=1e-3)  # not the seed's curve


def test_run_parameters_csv_lists_alpha_beta_with_their_source(alpha_run):
    root, _, _ = alpha_run
    table = pd.read_csv(root / "report" / "run_parameters.csv")
    rows = dict(zip(table["parameter"], table["value"].astype(str)))
    for name in VEHICLE_CLASSES:
        assert float(rows[f"{name}.alpha_g"]) == ALPHA and float(rows[f"{name}.beta_1_g"]) == BETA
    assert rows["primary_scenario"] == "cornering"
    assert rows["table_units"] == "si"
    assert float(rows["heavy.representative_mm_h"]) == 75.0
    source = table.loc[table["parameter"] == "car.alpha_g", "source"].item()
    assert "fleet.json" in source and "default" in source  # the config's default, as `hydrorisk fleet` recorded


def _tag_potential_fleet(work, alphas):
    """Store in potential.tif the fleet record the potential stage keeps (hydrorisk_potential_inputs)."""
    fleet = json.loads((work / "fleet.json").read_text())
    for c, a in zip(fleet["classes"], alphas):
        c["alpha"] = a
    with rasterio.open(work / "potential.tif", "r+") as dst:
        dst.update_tags(hydrorisk_potential_inputs=json.dumps({
            "fleet": fleet, "surface_types": [{"code": 1, "f60": 0.31, "mu_dry": 0.86, "name": "DGAC"}]}))


def test_a_fleet_that_changed_after_the_potential_stage_is_one_line(tmp_path, capsys):
    work = _run(tmp_path, fleet_alpha=(ALPHA, BETA))
    _tag_potential_fleet(work, [ALPHA, ALPHA, ALPHA])  # the same fleet: fine
    out = tmp_path / "r1"
    assert main(["figures", "--work", str(work), "--gpkg", str(tmp_path / "risk.gpkg"), "-o", str(out)]) == 0
    rows = pd.read_csv(out / "run_parameters.csv").set_index("parameter")["value"]
    assert float(rows["DGAC.f60"]) == 0.31 and float(rows["DGAC.mu_dry"]) == 0.86  # the friction the run used
    _tag_potential_fleet(work, [ALPHA, 0.2, ALPHA])  # H_P of car_bald was computed with another alpha
    capsys.readouterr()
    status = main(["figures", "--work", str(work), "--gpkg", str(tmp_path / "risk.gpkg"), "-o",
                   str(tmp_path / "r2")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert "car_bald" in err[0] and "potential.tif" in err[0] and "alpha" in err[0]
    assert not (tmp_path / "r2").exists() or not list((tmp_path / "r2").iterdir())


@pytest.mark.parametrize("what", ["alpha", "table_units", "primary_scenario"])
def test_a_parameter_missing_from_the_outputs_is_one_line(tmp_path, capsys, what):
    work = _run(tmp_path)
    if what == "alpha":
        fleet = json.loads((work / "fleet.json").read_text())
        del fleet["classes"][1]["alpha"]
        (work / "fleet.json").write_text(json.dumps(fleet))
        expected = "alpha of class 'car_bald'"
    elif what == "table_units":
        with sqlite3.connect(tmp_path / "risk.gpkg") as db:
            db.execute("DELETE FROM run_metadata WHERE key = 'table_units'")
        expected = "table_units"
    else:
        with rasterio.open(work / "risk.tif", "r+") as dst:
            dst.update_tags(primary_scenario="")
        expected = "primary_scenario"
    status = main(["figures", "--work", str(work), "--gpkg", str(tmp_path / "risk.gpkg"), "-o", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and expected in err[0], err


def test_a_worst_cell_without_alpha_and_without_its_class_in_the_fleet_is_an_error():
    from hydrorisk_gis.errors import DataFileError
    from hydrorisk_gis.report.envelopes import envelope_margins

    cell = {"rank": 2, "vehicle_class": "moped", "required_a_y_g": 0.1,
            "envelopes": [{"semi_axis_brk_g": 0.5, "semi_axis_y_g": 0.5}]}
    with pytest.raises(DataFileError, match="moped"):
        envelope_margins(cell, [])


# --- units ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def si_us(tmp_path_factory):
    out = {}
    for units in ("si", "us"):
        root = tmp_path_factory.mktemp(units)
        work = _run(root, units=units)
        out[units] = (root, build_report(work, gpkg=root / "risk.gpkg", outdir=root / "report", region="synth"))
    return out


def test_us_hotspot_csv_is_in_feet(si_us):
    si = pd.read_csv(si_us["si"][0] / "report" / "hotspots.csv")
    us = pd.read_csv(si_us["us"][0] / "report" / "hotspots.csv")
    assert {"station_from_ft", "station_to_ft", "area_ft2"} <= set(us.columns)
    assert not {"station_from_m", "area_m2"} & set(us.columns)
    np.testing.assert_allclose(us["station_from_ft"], si["station_from_m"] / 0.3048, atol=1e-3)
    np.testing.assert_allclose(us["area_ft2"], si["area_m2"] / 0.3048 ** 2, atol=1e-3)
    np.testing.assert_allclose(us["peak_x"], si["peak_x"])  # CRS coordinates stay
    np.testing.assert_allclose(us["peak_hr"], si["peak_hr"])  # probabilities stay


def test_us_figures_label_inches_and_feet(si_us):
    si, us = si_us["si"][1]["data"], si_us["us"][1]["data"]
    assert si["fig4_wft_flow"]["colorbar_label"] == "WFT (mm)"
    assert us["fig4_wft_flow"]["colorbar_label"] == "WFT (in)"
    np.testing.assert_allclose(us["fig4_wft_flow"]["breaks"], np.array(si["fig4_wft_flow"]["breaks"]) / 25.4)
    assert "(75 mm/h)" in si["fig4_wft_flow"]["suptitle"]
    assert f"({75 / 25.4:.3g} in/h)" in us["fig4_wft_flow"]["suptitle"]
    si_labels = [e["label"] for e in si["fig5_pe_pm"]["cells"][0]["envelopes"]]
    us_labels = [e["label"] for e in us["fig5_pe_pm"]["cells"][0]["envelopes"]]
    assert "WFT 3.5 mm" in si_labels[-1] and f"WFT {3.5 / 25.4:.3f} in" in us_labels[-1]


def test_report_units_convert_with_the_exact_factors():
    from hydrorisk_gis.report.units import ReportUnits

    si, us = ReportUnits("si"), ReportUnits("us")
    assert (si.fmt_length(50.0), us.fmt_length(50.0)) == ("50 m", "164 ft")  # 50 / 0.3048 = 164.04
    assert float(us.speed(100.0)) == pytest.approx(62.137119, rel=1e-7)  # 100 / 1.609344
    assert float(us.depth(25.4)) == 1.0 and float(us.area(0.3048 ** 2)) == pytest.approx(1.0, rel=1e-12)
    assert float(si.depth(3.0)) == 3.0 and si.speed_unit == "km/h" and us.area_unit == "ft²"
    with pytest.raises(ValueError, match="si or us"):
        ReportUnits("imperial")


# --- the HTML map --------------------------------------------------------------------------------------


def _map_features(root):
    from hydrorisk_gis.report.html_map import geojson_in_html

    html = (root / "report" / "map.html").read_text()
    segments, hotspots = geojson_in_html(html)
    return html, segments["features"], hotspots["features"]


def test_html_map_has_every_segment_and_hotspot_with_popups_in_the_runs_units(si_us):
    from pyproj import Transformer

    from hydrorisk_gis.io.qgis_styles import risk_ramp

    for units in ("si", "us"):
        root, _ = si_us[units]
        html, segs, hots = _map_features(root)
        layer = pyogrio.read_dataframe(root / "risk.gpkg", layer="segments").set_index("segment_id")
        assert len(segs) == len(layer) == 8 and len(hots) == 1
        to_lonlat = Transformer.from_crs(layer.crs, "EPSG:4326", always_xy=True)
        ramp = risk_ramp()
        for f in segs:
            p = f["properties"]
            row = layer.loc[int(p["segment_id"])]
            assert p["road_id"] == row["road_id"] and int(p["lane_index"]) == row["lane_index"]
            assert int(p["direction"]) == row["direction"] and int(p["rank"]) == row["rank"]
            for key in ("hr_mean", "hr_dry_mean", "hr_wet_grip_mean", "hr_film_mean", "hr_film_p95"):
                assert float(p[key]) == pytest.approx(row[key], rel=1e-3)
            if units == "us":
                assert float(p["speed_mph"]) == pytest.approx(90 / 1.609344, rel=1e-3)
                assert float(p["wft_max_heavy_in"]) == pytest.approx(row["wft_max_heavy_mm"] / 25.4, rel=1e-3)
                assert float(p["station_to_ft"]) == pytest.approx(row["station_to_m"] / 0.3048, rel=1e-3)
                assert "speed_kmh" not in p and "wft_max_heavy_mm" not in p
            else:
                assert float(p["speed_kmh"]) == 90 and "speed_mph" not in p
            # colour: the QGIS class of the film part (breaks looked up by hand)
            k = max(i for i, b in enumerate(ramp.breaks[:-1]) if row["hr_film_p95"] >= b)
            assert p["_style"]["color"] == ramp.colors[k]
            lon, lat = to_lonlat.transform(*row.geometry.coords[0])
            assert f["geometry"]["coordinates"][0] == pytest.approx([lon, lat], abs=1e-9)
        assert hots[0]["properties"]["mechanism"] == "film" and hots[0]["properties"]["rank"] == "1"
        # the popup labels carry the units
        unit = "mph" if units == "us" else "km/h"
        assert f"speed ({unit})" in html
        # no base map needed: the OpenStreetMap layer is there but not shown at start
        assert "OpenStreetMap (optional" in html and "tile.openstreetmap.org" in html
        assert "hydrorisk-legend" in html


def test_html_map_is_reproducible_and_keeps_the_best_ranked_segments(si_us, tmp_path):
    from hydrorisk_gis.report.html_map import build_html_map
    from hydrorisk_gis.report.units import ReportUnits

    root, _ = si_us["si"]
    first, _ = build_html_map(root / "risk.gpkg", tmp_path / "a.html", units=ReportUnits("si"), region="synth")
    again, _ = build_html_map(root / "risk.gpkg", tmp_path / "b.html", units=ReportUnits("si"), region="synth")
    assert first.read_bytes() == again.read_bytes()
    _, data = build_html_map(root / "risk.gpkg", tmp_path / "c.html", units=ReportUnits("si"), max_segments=3)
    ranks = sorted(int(f["properties"]["rank"]) for f in data["segment_features"]["features"])
    assert ranks == [1, 2, 3] and "3 of 8 segments" in data["title"]


# --- pooled maps ---------------------------------------------------------------------------------------


def test_pooled_reads_against_brute_force(tmp_path):
    from hydrorisk_gis.io.rasters import GridSpec, write_raster
    from hydrorisk_gis.report.grids import BandReader
    from rasterio.transform import Affine
    from rasterio.crs import CRS

    rng = np.random.default_rng(7)
    values = rng.random((37, 53)).astype(np.float32).astype(np.float64)  # what a Float32 GeoTIFF holds
    values[rng.random(values.shape) < 0.3] = np.nan
    values[:5, :9] = np.nan  # a whole block without data
    grid = GridSpec(Affine(0.25, 0, 500000, 0, -0.25, 4000000), CRS.from_epsg(26917), 53, 37)
    write_raster(tmp_path / "g.tif", {"a": values, "b": values * 2}, grid, nodata=np.nan)
    reader = BandReader(tmp_path / "g.tif")
    for fr, fc, window in ((3, 4, None), (5, 9, None), (2, 3, (4, 30, 7, 50)), (1, 1, (3, 9, 2, 8))):
        r0, r1, c0, c1 = window or (0, 37, 0, 53)
        pooled = reader.pooled({"a": "max", "b": "centre"}, fr, fc, window=window).bands
        sub = values[r0:r1, c0:c1]
        n_r, n_c = math.ceil(sub.shape[0] / fr), math.ceil(sub.shape[1] / fc)
        assert pooled["a"].shape == (n_r, n_c)
        for i in range(n_r):
            for j in range(n_c):
                block = sub[i * fr:(i + 1) * fr, j * fc:(j + 1) * fc]
                finite = block[np.isfinite(block)]
                expected = finite.max() if finite.size else np.nan
                np.testing.assert_equal(pooled["a"][i, j], expected)
                ci, cj = min(i * fr + fr // 2, sub.shape[0] - 1), min(j * fc + fc // 2, sub.shape[1] - 1)
                np.testing.assert_equal(pooled["b"][i, j], 2 * sub[ci, cj])
    stats = reader.stats("a")
    assert stats["count"] == int(np.isfinite(values).sum())
    assert stats["mean"] == pytest.approx(float(np.nanmean(values)), rel=1e-12)
    assert stats["max"] == np.nanmax(values)
    assert stats["argmax"] == np.unravel_index(np.nanargmax(values), values.shape)
    rows, cols = np.flatnonzero(np.isfinite(values).any(axis=1)), np.flatnonzero(np.isfinite(values).any(axis=0))
    assert stats["bbox"] == (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1)


@pytest.mark.parametrize("tiled", [True, False])
def test_split_windows_cover_every_cell_once_and_give_the_same_split(tmp_path, tiled):
    from hydrorisk_gis.report.split import block_windows, wft_class_split_means

    work = make_work_folder(tmp_path / "work")
    from rasterio.transform import from_origin

    profile = {"driver": "GTiff", "width": 160, "height": 32, "count": 3, "dtype": "float32",
               "transform": from_origin(500000, 4000008, 0.25, 0.25), "crs": "EPSG:26917"}
    profile.update({"tiled": True, "blockxsize": 16, "blockysize": 16} if tiled else {"blockysize": 4})
    with rasterio.open(tmp_path / "layout.tif", "w", **profile) as src:
        for budget in (10, 700, 5000, 1 << 23):
            seen = np.zeros((32, 160), dtype=int)
            for w in block_windows(src, 3, budget):
                seen[w.row_off:w.row_off + w.height, w.col_off:w.col_off + w.width] += 1
            assert (seen == 1).all(), budget
    shares = dict(zip(VEHICLE_CLASSES, SHARES))
    one = wft_class_split_means(work / "potential.tif", work / "rain_classes.tif", shares, scenario="cornering")
    many = wft_class_split_means(work / "potential.tif", work / "rain_classes.tif", shares, scenario="cornering",
                                 block_values=500)
    assert one["cells"] == many["cells"]
    np.testing.assert_allclose(many["means"], one["means"], rtol=1e-12, atol=1e-18)


@pytest.mark.parametrize("shape", [(268, 2449), (268, 16196), (2000, 2200), (43, 100_000), (100_000, 43)])
def test_decimation_stays_within_the_cell_budget_and_keeps_narrow_axes(shape):
    from hydrorisk_gis.report.grids import MIN_AXIS_CELLS, decimation

    budget = 1 << 20
    fr, fc = decimation(*shape, budget)
    n_r, n_c = math.ceil(shape[0] / fr), math.ceil(shape[1] / fc)
    if shape[0] * shape[1] <= budget:
        assert (fr, fc) == (1, 1)
    else:
        assert n_r * n_c <= budget * 1.01
        assert min(n_r, n_c) >= min(min(shape), MIN_AXIS_CELLS)  # a 43-cell-wide road keeps its 43 cells


def test_maps_of_a_grid_over_the_budget_are_pooled_and_keep_the_peaks(tmp_path):
    work = _run(tmp_path)
    whole = build_report(work, gpkg=tmp_path / "risk.gpkg", outdir=tmp_path / "full", html_map=False)
    pooled = build_report(work, gpkg=tmp_path / "risk.gpkg", outdir=tmp_path / "pooled", map_max_cells=1024,
                          html_map=False)
    assert not whole["decimated"] and pooled["decimated"]
    with rasterio.open(work / "risk.tif") as src:
        names = list(src.descriptions)
        total, film = (src.read(names.index(n) + 1) for n in ("hydroplaning_risk", "hydroplaning_risk_film"))
    with rasterio.open(work / "wft" / "wft_heavy.tif") as src:
        wft = src.read(1)
    for key, truths in (("risk_map", (total, film)), ("fig4_wft_flow", (wft,))):
        panels = pooled["data"][key]["panels"]
        whole_grid = [p for p in panels if p.window == (0, 32, 0, 160)]
        assert len(whole_grid) == len(truths) and all(p.decimated for p in whole_grid)
        assert all(p.values.size <= 1024 for p in whole_grid)
        # the block maximum keeps the peak of the grid (the hotspot / the deepest film stays visible)
        for panel, truth in zip(whole_grid, truths):
            assert np.nanmax(panel.values) == pytest.approx(float(np.nanmax(truth)), rel=1e-6)
        # zoom panels stay at full resolution
        assert all(not p.decimated for p in panels if p.window != (0, 32, 0, 160))
    assert any("blocks" in t for t in pooled["data"]["risk_map"]["titles"])
    assert not any("blocks" in t for t in whole["data"]["risk_map"]["titles"])
