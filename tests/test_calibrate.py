"""Calibration of α, β of Eq. 8 from wet-weather crashes (issue 13, item 1).

Answers that do not come from the code under test:
- H_P from the package's Eq. 8 kernel summed sample by sample (the binned table must
  agree), and finite differences of it (the derivatives in ln PM);
- the scale's closed form against a numerical optimisation and statsmodels' GLM;
- the MLE against a brute-force grid of the likelihood and perturbed points;
- parameter recovery: crashes simulated from known (α, β, k), the 95 % intervals'
  coverage over repeated simulations with fixed seeds;
- a run built in tmp_path: the exposures recomputed from PM against the risk stage's
  own H_R bands (risk.tif), and the command end to end;
- the snapping against distances worked by hand.
"""

from __future__ import annotations

import json
import math

import geopandas as gpd
import numpy as np
import pandas as pd
import pytest
import rasterio
import shapely
from rasterio.crs import CRS
from rasterio.transform import Affine

from conftest import write_geotiff
from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import DataFileError
from hydrorisk_gis.kernels.potential import hydroplaning_potential
from hydrorisk_gis.ops import calibrate as cal


def _synthetic_table(seed=0, groups=200, samples=40, wet_passes=4000 * 365 * 10 * 0.05, medians_g=(0.04, 0.8),
                     log_sd=0.4):
    """Groups whose PM samples are log-normal (SD *log_sd* of ln PM) around medians spread over *medians_g*."""
    rng = np.random.default_rng(seed)
    median = np.exp(rng.uniform(math.log(medians_g[0]), math.log(medians_g[1]), groups))
    pm = median[:, None] * np.exp(log_sd * rng.standard_normal((groups, samples)))
    pm[:, 0] = -0.01 * rng.uniform(size=groups)  # a few passes beyond the envelope (H_P = 1)
    passes = np.full((groups, samples), wet_passes / samples) * rng.uniform(0.5, 2.0, (groups, 1))
    passes[:, 0] *= 0.01
    index = np.repeat(np.arange(groups), samples)
    table = cal.ExposureTable.from_samples(index, pm.ravel(), passes.ravel(), n_groups=groups)
    return table, index, pm.ravel(), passes.ravel()


# --- the exposure table and Eq. 8 -------------------------------------------------------------

@pytest.mark.parametrize("alpha,beta", [(0.2, -5.0), (0.3, -8.0), (0.05, -80.0), (1.5, -20.0), (0.01, -0.1)])
def test_binned_exposures_equal_the_sum_over_samples(alpha, beta):
    table, index, pm, passes = _synthetic_table()
    exact = np.bincount(index, passes * hydroplaning_potential(pm, alpha=alpha, beta=beta), minlength=table.n_groups)
    got = table.expected_exposures(alpha, beta)
    assert np.max(np.abs(got - exact) / exact) < 2e-4
    np.testing.assert_allclose(table.passes_weather, np.bincount(index, passes), rtol=1e-12)


def test_log_derivatives_of_eq8_match_finite_differences():
    u = np.linspace(math.log(0.02), math.log(2.0), 101)
    h, d1, d2 = cal.hydroplaning_potential_log_derivatives(u, alpha=0.25, beta=-6.0)
    step = 1e-4
    f = lambda x: hydroplaning_potential(np.exp(x), alpha=0.25, beta=-6.0)  # noqa: E731
    np.testing.assert_allclose(h, f(u), rtol=1e-14)
    np.testing.assert_allclose(d1, (f(u + step) - f(u - step)) / (2 * step), atol=1e-6)
    np.testing.assert_allclose(d2, (f(u + step) - 2 * f(u) + f(u - step)) / step**2, atol=1e-4)
    # the seed's definition: slope dH_P/dPM = beta at PM = alpha, i.e. dH_P/du = alpha * beta there
    _, slope, _ = cal.hydroplaning_potential_log_derivatives(np.array([math.log(0.25)]), alpha=0.25, beta=-6.0)
    assert slope[0] == pytest.approx(0.25 * -6.0, rel=1e-12)


# --- the likelihood ----------------------------------------------------------------------------

def test_scale_closed_form_against_numerical_optimum_and_statsmodels():
    import statsmodels.api as sm
    from scipy.optimize import minimize_scalar
    from scipy.stats import poisson

    table, *_ = _synthetic_table(seed=3)
    e = table.expected_exposures(0.3, -8.0)
    y = cal.simulate_counts(table, alpha=0.3, beta=-8.0, scale=400 / e.sum(), seed=11)
    k_closed = cal.scale_closed_form(y, e)
    res = minimize_scalar(lambda lk: -poisson.logpmf(y, math.exp(lk) * e).sum(), bounds=(-30, 0), method="bounded",
                          options={"xatol": 1e-10})
    assert math.exp(res.x) == pytest.approx(k_closed, rel=1e-6)
    glm = sm.GLM(y, np.ones((y.size, 1)), family=sm.families.Poisson(), offset=np.log(e)).fit()
    assert math.exp(glm.params[0]) == pytest.approx(k_closed, rel=1e-8)
    model = cal.PoissonCalibration(table, y)
    assert model.profile_loglik(0.3, -8.0) == pytest.approx(poisson.logpmf(y, k_closed * e).sum(), rel=1e-10)


def test_mle_is_at_least_as_likely_as_a_brute_force_grid_and_perturbed_points():
    from scipy.stats import poisson

    table, *_ = _synthetic_table(seed=5)
    e0 = table.expected_exposures(0.3, -8.0)
    y = cal.simulate_counts(table, alpha=0.3, beta=-8.0, scale=500 / e0.sum(), seed=2)
    result = cal.fit(table, y, intervals=False)

    def full(alpha, beta, k):  # the log-likelihood written out with scipy's Poisson pmf
        return poisson.logpmf(y, k * table.expected_exposures(alpha, beta)).sum()

    best = full(result.alpha, result.beta, result.scale)
    assert best == pytest.approx(result.loglik, rel=1e-10)
    for a in np.linspace(0.15, 0.5, 15):
        for b in -np.linspace(3.0, 20.0, 15):
            e = table.expected_exposures(a, b)
            assert full(a, b, y.sum() / e.sum()) <= best + 1e-9
    for da, db, dk in [(1.02, 1, 1), (0.98, 1, 1), (1, 1.03, 1), (1, 0.97, 1), (1, 1, 1.05), (1, 1, 0.95)]:
        assert full(result.alpha * da, result.beta * db, result.scale * dk) < best


def test_goodness_of_fit_against_statsmodels_and_definitions():
    table, *_ = _synthetic_table(seed=7)
    e = table.expected_exposures(0.2, -5.0)
    y = cal.simulate_counts(table, alpha=0.2, beta=-5.0, scale=300 / e.sum(), seed=4)
    mu = cal.scale_closed_form(y, e) * e
    stats = cal.goodness_of_fit(y, mu, n_params=1)
    import statsmodels.api as sm

    glm = sm.GLM(y, np.ones((y.size, 1)), family=sm.families.Poisson(), offset=np.log(e)).fit()
    assert stats["deviance"] == pytest.approx(glm.deviance, rel=1e-9)
    assert stats["pearson_chi2"] == pytest.approx(glm.pearson_chi2, rel=1e-9)
    # a Poisson sample from the model itself has dispersion near 1 (sd of chi2_n/n = sqrt(2/n) = 0.1)
    assert abs(stats["pearson_dispersion"] - 1) < 0.35


def test_baseline_share_is_recovered_on_a_mixture():
    table, *_ = _synthetic_table(seed=8, groups=300)
    e = table.expected_exposures(0.3, -8.0)
    a = table.passes_weather
    k, b = 300 / e.sum(), 300 / a.sum()  # half the crashes from the map, half from the baseline
    y = cal.simulate_counts(table, alpha=0.3, beta=-8.0, scale=k, baseline_rate=b, seed=9)
    result = cal.fit(table, y, baseline=True, intervals=False)
    model = cal.PoissonCalibration(table, y, baseline=True)
    # the profiled (b, k) is the optimum at the MLE's (alpha, beta): no better pair nearby
    best = result.loglik
    e_hat = table.expected_exposures(result.alpha, result.beta)
    for fb, fk in [(1.05, 1), (0.95, 1), (1, 1.05), (1, 0.95), (1.05, 0.95)]:
        assert cal.poisson_loglik(y, fb * result.baseline_rate * a + fk * result.scale * e_hat) < best
    assert model.profile_loglik(result.alpha, result.beta) == pytest.approx(best, rel=1e-12)
    share = result.baseline_rate * a.sum() / y.sum()
    assert 0.2 < share < 0.8


@pytest.mark.slow
def test_parameter_recovery_and_interval_coverage_over_replicates():
    """40 simulations from (0.3 g, -8 /g, k): the 95 % intervals must cover the truth ~95 % of the time.

    Binomial(40, 0.95): P(X <= 33) = 1.4 %, so at least 34 of 40 per parameter.
    """
    truth = {"alpha": 0.3, "beta": -8.0}
    # medians 0.1-0.6 g around alpha, a narrow spread within each section: the steepness is seen
    table, *_ = _synthetic_table(seed=21, groups=150, medians_g=(0.1, 0.6), log_sd=0.25)
    k = 400 / table.expected_exposures(truth["alpha"], truth["beta"]).sum()
    truth["scale"] = k
    covered = {name: 0 for name in truth}
    estimates = {name: [] for name in truth}
    replicates = 40
    for seed in range(replicates):
        y = cal.simulate_counts(table, alpha=truth["alpha"], beta=truth["beta"], scale=k, seed=1000 + seed)
        result = cal.fit(table, y, grid_points=25)
        for name, ci in (("alpha", result.alpha_ci95), ("beta", result.beta_ci95), ("scale", result.scale_ci95)):
            lo = -math.inf if ci[0] is None else ci[0]
            hi = math.inf if ci[1] is None else ci[1]
            covered[name] += lo <= truth[name] <= hi
            estimates[name].append(getattr(result, name))
    for name in truth:
        assert covered[name] >= 34, (name, covered[name])
        values = np.array(estimates[name])
        # the estimates centre on the truth within their own sampling error (and a 5 % small-sample bias)
        assert abs(np.median(values) - truth[name]) < 3 * values.std() / math.sqrt(replicates) + 0.05 * abs(truth[name])


def test_interval_endpoints_are_where_the_profile_drops_by_the_chi2_quantile():
    table, *_ = _synthetic_table(seed=13)
    e = table.expected_exposures(0.3, -8.0)
    y = cal.simulate_counts(table, alpha=0.3, beta=-8.0, scale=400 / e.sum(), seed=5)
    result = cal.fit(table, y)
    model = cal.PoissonCalibration(table, y)
    betas = -np.exp(np.linspace(math.log(0.05), math.log(100), 4001))
    for end in result.alpha_ci95:
        assert end is not None
        profile = max(model.profile_loglik(end, b) for b in betas)  # brute force over beta
        assert profile == pytest.approx(result.loglik - 3.841458820694124 / 2, abs=0.01)


# --- crash files and snapping ------------------------------------------------------------------

def _segments(crs="EPSG:26917"):
    lines = [shapely.LineString([(0, 0), (10, 0)]), shapely.LineString([(10, 3.6), (0, 3.6)]),
             shapely.LineString([(10, 0), (20, 0)])]
    return gpd.GeoDataFrame({"segment_id": [1, 2, 3]}, geometry=lines, crs=crs)


def test_snapping_against_a_hand_example():
    from hydrorisk_gis.io.crashes import snap_crashes

    pts = [(5, 1.0), (5, 3.0), (15, -0.2), (5, 50), (-3, -4), (21, 0)]
    crashes = gpd.GeoDataFrame({"wet": [True] * 6}, geometry=[shapely.Point(p) for p in pts], crs="EPSG:26917")
    out = snap_crashes(crashes, _segments(), tolerance_m=15.0)
    assert out["segment_id"].tolist() == [1, 2, 3, -1, 1, 3]
    # distances by hand: to y = 0, to y = 3.6, to y = 0, none, to the end (0, 0): 5, to the end (20, 0): 1
    np.testing.assert_allclose(out["snap_distance_m"].to_numpy()[[0, 1, 2, 4, 5]], [1.0, 0.6, 0.2, 5.0, 1.0])
    assert np.isnan(out["snap_distance_m"].iloc[3])
    tight = snap_crashes(crashes, _segments(), tolerance_m=0.9)
    assert tight["segment_id"].tolist() == [-1, 2, 3, -1, -1, -1]


def test_crash_csv_lon_lat_is_reprojected_and_flags_parsed(tmp_path):
    import pyproj

    from hydrorisk_gis.io.crashes import read_crashes

    lon, lat = -81.87, 26.64
    (tmp_path / "c.csv").write_text("id,lon,lat,date,wet\n1,-81.87,26.64,2019-06-03,Y\n2,-81.87,26.64,03/07/2020,dry\n")
    crashes = read_crashes(tmp_path / "c.csv", target_crs="EPSG:26917")
    x, y = pyproj.Transformer.from_crs(4326, 26917, always_xy=True).transform(lon, lat)
    assert crashes.geometry.iloc[0].x == pytest.approx(x, abs=1e-6)
    assert crashes.geometry.iloc[0].y == pytest.approx(y, abs=1e-6)
    assert crashes["wet"].tolist() == [True, False]
    assert str(crashes["date"].iloc[1].date()) == "2020-03-07"
    (tmp_path / "d.csv").write_text("x,y,date,surface\n1,2,2019-01-01,WET\n3,4,2019-01-02,ICE\n")
    crashes = read_crashes(tmp_path / "d.csv", target_crs="EPSG:26917", wet_column="surface", wet_values=["wet"])
    assert crashes["wet"].tolist() == [True, False]
    assert crashes.geometry.iloc[1].x == 3.0


@pytest.mark.parametrize("text,fragment", [
    ("x,y,date,wet\n1,2,2019-01-01,1\n1,2,not a date,1\n", "line 3: date 'not a date'"),
    ("x,y,date,wet\n1,2,2019-01-01,ice\n", "line 2: wet flag 'ice'"),
    ("x,y,when,wet\n1,2,2019-01-01,1\n", "no date column 'date'"),
    ("a,b,date,wet\n1,2,2019-01-01,1\n", "no coordinate columns"),
    ("x,y,date,wet\n1,abc,2019-01-01,1\n", "line 2: coordinate y = 'abc'"),
])
def test_bad_crash_files_give_one_clear_error(tmp_path, text, fragment):
    from hydrorisk_gis.io.crashes import read_crashes

    (tmp_path / "bad.csv").write_text(text)
    with pytest.raises(DataFileError, match=fragment.replace("(", r"\(")):
        read_crashes(tmp_path / "bad.csv", target_crs="EPSG:26917")


# --- a run in tmp_path ------------------------------------------------------------------------------

RES = 0.5
STRIPS, STRIP_ROWS, NCOL = 16, 2, 24
X0, Y0 = 500000.0, 3000000.0
LANE_AADT = 5000.0


def _write(path, bands: dict, dtype="float32"):
    assert all(np.shape(arr) == (STRIPS * STRIP_ROWS, NCOL) for arr in bands.values())
    write_geotiff(path, bands, crs=CRS.from_epsg(26917), transform=Affine(RES, 0, X0, 0, -RES, Y0), dtype=dtype)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """16 lane sections (2 rows x 24 columns each) whose curvature and film differ: a spread of PM."""
    work = tmp_path_factory.mktemp("run") / "results" / "tiny" / "work"
    work.mkdir(parents=True)
    nrow = STRIPS * STRIP_ROWS
    cols, rows = np.meshgrid(np.arange(NCOL), np.arange(nrow))
    strip = rows // STRIP_ROWS
    x = (cols + 0.5) * RES
    y = -(rows + 0.5) * RES
    full = lambda v: np.full((nrow, NCOL), v, dtype=float)  # noqa: E731
    _write(work / "surface.tif", {"z_m": 10.0 - 0.02 * y}, dtype="float64")
    _write(work / "operating.tif", {
        "heading_x": full(1.0), "heading_y": full(0.0), "curvature_1_m": (strip % 4) / 800.0,
        "speed_kmh": 70.0 + 5.0 * (strip // 4), "lane_index": full(1), "direction": full(1),
        "segment_id": strip + 1.0, "surface_code": full(1), "station_m": x})
    _write(work / "mpd_mm.tif", {"mpd_mm": full(0.8)})
    _write(work / "wft_light.tif", {"wft_mm": full(0.2)})
    _write(work / "wft_heavy.tif", {"wft_mm": 0.3 + 0.12 * strip + 0.05 * cols / NCOL})
    _write(work / "rain_classes.tif", {"p_dry": full(0.9), "p_light": full(0.07), "p_heavy": full(0.03)})
    (work / "fleet.csv").write_text("class,share,tire_pressure_kpa,tread_depth_mm\ncar,0.9,207,7\nbald,0.1,207,1.5\n")
    assert main(["fleet", str(work / "fleet.csv"), "-o", str(work / "fleet.json")]) == 0
    assert main(["potential", "--operating", str(work / "operating.tif"), "--surface", str(work / "surface.tif"),
                 "--mpd", str(work / "mpd_mm.tif"), "--fleet", str(work / "fleet.json"), "--surface-type",
                 "1:0.35:0.85:DGAC", "--vp-model", "gallaway", "--scenario", "cornering:0",
                 "--wft", "light", str(work / "wft_light.tif"), "1.0", "--wft", "heavy", str(work / "wft_heavy.tif"),
                 "0.9", "-o", str(work / "potential.tif")]) == 0
    assert main(["risk", "--potential", str(work / "potential.tif"), "--rain-classes", str(work / "rain_classes.tif"),
                 "-o", str(work / "risk.tif"), "--json", str(work / "risk.json")]) == 0
    centre_y = Y0 - (np.arange(STRIPS) * STRIP_ROWS + STRIP_ROWS / 2) * RES
    lines = [shapely.LineString([(X0, cy), (X0 + NCOL * RES, cy)]) for cy in centre_y]
    gpd.GeoDataFrame({"segment_id": np.arange(1, STRIPS + 1), "road_id": [f"R{i}" for i in range(STRIPS)],
                      "part": 0, "lane_index": 1, "direction": 1, "station_from_m": 0.0,
                      "station_to_m": NCOL * RES, "lane_aadt": LANE_AADT, "n_cells": STRIP_ROWS * NCOL},
                     geometry=lines, crs="EPSG:26917").to_file(work / "segments.gpkg", layer="segments")
    return work.parent


def test_recomputed_exposures_reproduce_the_risk_stage(tiny_run):
    from hydrorisk_gis.ops.calibrate_run import exposure_table_from_run

    with rasterio.open(tiny_run / "work" / "risk.tif") as src:
        names = list(src.descriptions)
        total = src.read(names.index("hydroplaning_risk") + 1).astype(float)
        dry = src.read(names.index("hydroplaning_risk_dry") + 1).astype(float)
    per_strip = (total - dry).reshape(STRIPS, -1).mean(axis=1)  # mean over each section's cells
    expected = LANE_AADT * 365 * 4 * per_strip
    table, segments = exposure_table_from_run(tiny_run, years=4, group_by="segment")
    got = table.expected_exposures(0.2, -5.0)  # the fleet's alpha, beta (the config defaults)
    np.testing.assert_allclose(got, expected, rtol=2e-5)
    assert table.meta["check_against_risk_tif"]["max_relative_difference"] < 2e-5
    assert np.ptp(got) / got.mean() > 0.5  # the sections differ: something to calibrate on


def _crash_csv(path, run, counts, *, shift=(0.0, 0.0), dry=0):
    segments = gpd.read_file(run / "work" / "segments.gpkg")
    rng = np.random.default_rng(0)
    rows = []
    for line, n in zip(segments.geometry, counts):
        for f in rng.uniform(0.05, 0.95, int(n)):
            p = line.interpolate(f, normalized=True)
            rows.append((p.x + shift[0], p.y + shift[1] + rng.uniform(-0.3, 0.3), "2020-05-01", 1))
    for _ in range(dry):
        rows.append((X0 + 3, Y0 - 1, "2021-01-01", 0))
    pd.DataFrame(rows, columns=["x", "y", "date", "wet"]).to_csv(path, index=False)


def test_calibrate_command_recovers_a_known_truth(tiny_run, tmp_path, capsys):
    from hydrorisk_gis.ops.calibrate_run import exposure_table_from_run

    table, _ = exposure_table_from_run(tiny_run, years=4, group_by="segment")
    k = 2000 / table.expected_exposures(0.25, -7.0).sum()
    counts = cal.simulate_counts(table, alpha=0.25, beta=-7.0, scale=k, seed=3)
    _crash_csv(tmp_path / "crashes.csv", tiny_run, counts, dry=5)
    out = tmp_path / "calibration.json"
    rc = main(["calibrate", str(tiny_run), "--crashes", str(tmp_path / "crashes.csv"), "--years", "4",
               "--group-by", "segment", "-o", str(out), "--plot", str(tmp_path / "cal.png"),
               "--config-out", str(tmp_path / "cal.yaml"), "--fleet-out", str(tmp_path / "fleet.csv"),
               "--groups-out", str(tmp_path / "groups.csv")])
    assert rc == 0, capsys.readouterr().err
    result = json.loads(out.read_text())
    assert result["crashes"]["wet_used"] == counts.sum() and result["crashes"]["dry"] == 5
    groups = pd.read_csv(tmp_path / "groups.csv")
    assert groups["wet_crashes"].tolist() == counts.tolist()  # every crash snapped back to its own section
    # the truth lies in the joint likelihood region: LR = 2 (l_max - l_truth) ~ chi2_2 (0.1 % point 13.8);
    # over 20 seeds of this fixture the LR averaged 2.0 with 1 of 20 above 5.99, as chi2_2 has it
    model = cal.PoissonCalibration(table, counts)
    lr = 2 * (result["loglik"] - model.profile_loglik(0.25, -7.0))
    assert 0 <= lr < 13.8
    assert abs(result["alpha"]["estimate"] - 0.25) < 4 * result["alpha"]["se"]
    assert abs(result["beta"]["estimate"] + 7.0) < 4 * result["beta"]["se"]
    assert result["fit"]["statsmodels_glm"]["scale"] == pytest.approx(result["scale"]["estimate"], rel=1e-8)
    import yaml

    overlay = yaml.safe_load((tmp_path / "cal.yaml").read_text())
    assert overlay["fleet"]["alpha"] == pytest.approx(result["alpha"]["estimate"], rel=1e-5)
    fleet = pd.read_csv(tmp_path / "fleet.csv")
    assert np.allclose(fleet["beta"], result["beta"]["estimate"], rtol=1e-5)
    assert main(["fleet", str(tmp_path / "fleet.csv"), "-o", str(tmp_path / "fleet.json")]) == 0
    assert (tmp_path / "cal.png").stat().st_size > 10_000


def test_a_crash_file_off_the_network_is_one_clear_error(tiny_run, tmp_path, capsys):
    _crash_csv(tmp_path / "far.csv", tiny_run, [3] * STRIPS, shift=(10_000.0, 0.0))
    out = tmp_path / "calibration.json"
    rc = main(["calibrate", str(tiny_run), "--crashes", str(tmp_path / "far.csv"), "--years", "4", "-o", str(out),
               "--plot", str(tmp_path / "cal.png")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "does not overlap the network" in err and "Traceback" not in err
    assert not out.exists() and not (tmp_path / "cal.png").exists()


def test_a_folder_that_is_not_a_run_is_one_clear_error(tmp_path, capsys):
    (tmp_path / "c.csv").write_text("x,y,date,wet\n1,2,2019-01-01,1\n")
    rc = main(["calibrate", str(tmp_path), "--crashes", str(tmp_path / "c.csv"), "--years", "4",
               "-o", str(tmp_path / "o.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "potential.tif" in err and len(err.splitlines()) == 1


def test_demo_crash_file_is_drawn_from_the_stated_truth_and_reproducible(tiny_run, tmp_path, monkeypatch):
    from hydrorisk_gis.demo import crashes as demo_crashes
    from hydrorisk_gis.demo.crashes import OFF_NETWORK_WET
    from hydrorisk_gis.io.crashes import read_crashes, snap_crashes

    # the tiny run's lane lines are 1 m apart (the demo's 3.6 m): keep the lateral error within 0.45 m
    monkeypatch.setattr(demo_crashes, "LATERAL_SD_M", 0.2)
    monkeypatch.setattr(demo_crashes, "LATERAL_MAX_M", 0.45)

    a, b = tmp_path / "a.gpkg", tmp_path / "b.gpkg"
    for path in (a, b):
        assert main(["demo-crashes", str(tiny_run), "-o", str(path), "--alpha", "0.25", "--beta", "-7",
                     "--scale", "1e-5", "--years", "4", "--seed", "5"]) == 0
    truth = json.loads(a.with_suffix(".json").read_text())
    frame_a, frame_b = gpd.read_file(a), gpd.read_file(b)
    assert frame_a.crs.to_epsg() == 4326
    pd.testing.assert_frame_equal(frame_a.drop(columns="geometry"), frame_b.drop(columns="geometry"))
    assert frame_a.geometry.geom_equals_exact(frame_b.geometry, tolerance=1e-12).all()
    # each wet crash on the road snaps back to the section it was drawn for; the far ones to none
    segments = gpd.read_file(tiny_run / "work" / "segments.gpkg")
    crashes = read_crashes(a, target_crs=segments.crs)
    snapped = snap_crashes(crashes, segments, tolerance_m=15.0)
    wet = crashes["wet"].to_numpy()
    per_segment = snapped["segment_id"][wet].value_counts()
    for seg, n in truth["wet_crashes_per_segment"].items():
        assert per_segment.get(int(seg), 0) == n
    assert (snapped["segment_id"][wet] == -1).sum() == OFF_NETWORK_WET
    assert (~wet).sum() == truth["dry_crashes"]
    # the expected total is the stated scale times the exposures at the stated alpha, beta
    from hydrorisk_gis.ops.calibrate_run import exposure_table_from_run

    table, _ = exposure_table_from_run(tiny_run, years=4, group_by="segment")
    assert truth["expected_wet_crashes"] == pytest.approx(1e-5 * table.expected_exposures(0.25, -7.0).sum(), rel=1e-9)
