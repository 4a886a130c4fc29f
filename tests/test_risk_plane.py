"""Potential and risk over cells: a uniform plane with known WFT classes, worked by hand.

The expected values re-derive every step from the published formulas written out
here (Gallaway's hydroplaning speed in US units, FHWA-RD-79-31; PIARC IFI speed
dependence, ASTM E1960; the peak friction and lift closure of DESIGN §5; DESIGN §3
signs; seed Eqs. 5, 8, 14), with the performance margin by brute-force sampling of
the ellipse — independent of the package's kernels.

Issue 8 changed the friction these bars encode: the seed defines effective friction
as the *maximum* ratio of tractive force to normal load, so a wet pass uses the peak
of the IFI curve, at the peak slip speed s*·V (s* = 0.15, the middle of the 10–20 %
critical slip of passenger tires; Hall et al. 2009, NCHRP Web-Only Document 108),
capped at μ_dry, instead of the locked-wheel value at S = V (DESIGN §5). Films above
the texture up to 0.5 mm are wet grip (no lift; the seed's wet-grip range), thicker
ones lift the tire, and H_R splits into its dry, wet-grip and film parts, which add
up to Eq. 14's total.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine

from conftest import write_geotiff
from hydrorisk_gis.cli import main

RES = 0.5
NROW, NCOL = 12, 16
X0, Y0 = 500000.0, 3000000.0
CRS_UTM = CRS.from_epsg(26917)
TRANSFORM = Affine(RES, 0.0, X0, 0.0, -RES, Y0)

GX, GY = -0.01, -0.03  # dz/d(east), dz/d(north)
SPEED_KMH = 90.0
F60, MU_DRY, MPD_MM = 0.35, 0.85, 0.8
WFT = {"light": 0.0, "heavy": 0.8}  # mm
RAIN_SPEED = {"light": 1.0, "heavy": 0.9}
P_W = {"dry": 0.9, "light": 0.08, "heavy": 0.02}
FLEET = [  # name, share, kPa, tread mm, speed factor, eta_x, eta_y, alpha, beta
    ("car", 0.9, 207.0, 7.0, 1.0, 1.0, 1.0, 0.2, -5.0),
    ("bald", 0.1, 207.0, 1.0, 1.0, 0.9, 0.8, 0.25, -4.0),
]
SCENARIOS = {"cornering": 0.0, "braking": 0.3}
PEAK_SLIP_RATIO, WET_GRIP_MAX_MM = 0.15, 0.5
MECHANISM = {"dry": "dry", "light": "wet_grip", "heavy": "film"}  # WFT 0 and 0.8 mm against the 0.5 mm limit


def _write(path, bands: dict, dtype="float32"):
    write_geotiff(path, bands, crs=CRS_UTM, transform=TRANSFORM, dtype=dtype)


def _site(tmp_path, *, heading=(1.0, 0.0), curvature=1 / 150, fleet=FLEET, p_w=P_W, classes=("light", "heavy"),
          nrow=NROW):
    """Write the plane's rasters; *curvature* is a number or one value per row (shape (nrow, 1))."""
    cols, rows = np.meshgrid(np.arange(NCOL), np.arange(nrow))
    x = (cols + 0.5) * RES
    y = -(rows + 0.5) * RES  # north-up: y decreases with the row
    _write(tmp_path / "surface.tif", {"z_m": 10.0 + GX * x + GY * y}, dtype="float64")
    full = lambda v: np.full((nrow, NCOL), v)  # noqa: E731
    _write(tmp_path / "operating.tif", {
        "heading_x": full(heading[0]), "heading_y": full(heading[1]), "curvature_1_m": full(curvature),
        "speed_kmh": full(SPEED_KMH), "lane_index": full(1), "direction": full(1), "segment_id": full(1),
        "surface_code": full(1), "station_m": x})
    _write(tmp_path / "mpd_mm.tif", {"mpd_mm": full(MPD_MM)})
    for k in classes:
        _write(tmp_path / f"wft_{k}.tif", {"wft_mm": full(WFT[k])})
    _write(tmp_path / "rain_classes.tif", {f"p_{k}": full(v) for k, v in p_w.items()})
    lines = ["class,share,tire_pressure_kpa,tread_depth_mm,speed_factor,eta_x,eta_y,alpha,beta"]
    lines += [",".join(str(v) for v in row) for row in fleet]
    (tmp_path / "fleet.csv").write_text("\n".join(lines) + "\n")


def _run(tmp_path, classes=("light", "heavy"), extra=(), risk_extra=()):
    assert main(["fleet", str(tmp_path / "fleet.csv"), "-o", str(tmp_path / "fleet.json")]) == 0
    args = ["potential", "--operating", str(tmp_path / "operating.tif"), "--surface", str(tmp_path / "surface.tif"),
            "--mpd", str(tmp_path / "mpd_mm.tif"), "--fleet", str(tmp_path / "fleet.json"),
            "--surface-type", f"1:{F60}:{MU_DRY}:DGAC", "--vp-model", "gallaway",
            "--scenario", "cornering:0", "--scenario", "braking:0.3", "-o", str(tmp_path / "potential.tif"),
            "--peak-slip-ratio", str(PEAK_SLIP_RATIO), "--wet-grip-max-mm", str(WET_GRIP_MAX_MM),
            "--speed-sd-kmh", "0", "--block-rows", "5", *extra]
    for k in classes:
        args += ["--wft", k, str(tmp_path / f"wft_{k}.tif"), str(RAIN_SPEED[k])]
    rc = main(args)
    if rc:
        return rc
    return main(["risk", "--potential", str(tmp_path / "potential.tif"), "--rain-classes",
                 str(tmp_path / "rain_classes.tif"), "-o", str(tmp_path / "risk.tif"),
                 "--json", str(tmp_path / "risk.json"), "--block-rows", "7", *risk_extra])


# --- hand formulas ------------------------------------------------------------------------

def gallaway_vp_kmh(wft_mm, p_kpa, tread_mm, txd_mm, sd=10.0):
    if wft_mm <= 0:
        return math.inf
    wd, txd = wft_mm / 25.4, txd_mm / 25.4
    p_psi = p_kpa / 6.894757
    td32 = tread_mm / 25.4 * 32
    a = max(10.409 / wd ** 0.06 + 3.507, (28.952 / wd ** 0.06 - 7.817) * txd ** 0.14)
    return sd ** 0.04 * p_psi ** 0.3 * (td32 + 1) ** 0.06 * a * 1.609344


def friction(v_kmh, wft_mm, vp_kmh, dry):
    """DESIGN §5: μ_dry; wet grip min(μ_dry, F(s*·V)); film: that × max(0, 1 − (V/V_p)²)."""
    if dry:
        return MU_DRY
    sp = 14.2 + 89.7 * MPD_MM
    peak = min(MU_DRY, F60 * math.exp((60 - PEAK_SLIP_RATIO * v_kmh) / sp))
    return peak * max(0.0, 1 - (v_kmh / vp_kmh) ** 2) if wft_mm > WET_GRIP_MAX_MM else peak


def brute_pm(x0, y0, a, b):
    """Signed distance from (x0, y0) to the ellipse (a, b) by sampling it: every 3e-4 rad round the
    whole ellipse, then every 6e-8 rad within two samples of the nearest one."""
    def nearest(t):
        d = np.hypot(a * np.cos(t) - abs(x0), b * np.sin(t) - abs(y0))
        return t[np.argmin(d)], d.min()

    t0, _ = nearest(np.linspace(0, 2 * np.pi, 20_001))
    _, d = nearest(np.linspace(t0 - 2 * np.pi / 10_000, t0 + 2 * np.pi / 10_000, 20_001))
    return d if (x0 / a) ** 2 + (y0 / b) ** 2 < 1 else -d


def h_p(pm, alpha, beta):
    return 1.0 if pm <= 0 else 1.0 / (1.0 + (pm / alpha) ** (-4 * alpha * beta))


def expected(tan_grade, tan_cross, curvature, fleet=FLEET, p_w=P_W):
    txd = 0.2 + 0.8 * MPD_MM
    out = {s: 0.0 for s in SCENARIOS}
    contrib = {s: {} for s in SCENARIOS}
    for name, share, p, tread, sf, ex, ey, alpha, beta in fleet:
        for w in p_w:
            dry = w == "dry"
            wft = 0.0 if dry else WFT[w]
            v = SPEED_KMH * sf * (1.0 if dry else RAIN_SPEED[w])
            mu = friction(v, wft, gallaway_vp_kmh(wft, p, tread, txd), dry)
            a_y = (v / 3.6) ** 2 * abs(curvature) / 9.80665
            for s, a_brk in SCENARIOS.items():
                pm = brute_pm(a_brk, a_y, ex * mu + tan_grade, ey * mu + tan_cross)
                term = h_p(pm, alpha, beta) * share * p_w[w]
                out[s] += term
                contrib[s][(name, w)] = term
    return out, contrib


@pytest.mark.parametrize("heading,curvature,tan_grade,tan_cross", [
    ((1.0, 0.0), 1 / 150, -0.01, 0.03),   # east, left turn, centre north, road falls north: banked
    ((1.0, 0.0), 0.0, -0.01, -0.03),      # tangent: adverse cross-slope
    ((-1.0, 0.0), 1 / 150, 0.01, -0.03),  # west, left turn, centre south, road falls north: adverse
])
def test_plane_hand_computed_risk(tmp_path, heading, curvature, tan_grade, tan_cross):
    _site(tmp_path, heading=heading, curvature=curvature)
    assert _run(tmp_path) == 0
    with rasterio.open(tmp_path / "risk.tif") as src:
        names = list(src.descriptions)
        bands = {n: src.read(i + 1).astype(float) for i, n in enumerate(names)}
    assert names == ["hydroplaning_risk", "hydroplaning_risk_dry", "hydroplaning_risk_wet_grip",
                     "hydroplaning_risk_film", "hydroplaning_risk_cornering", "hydroplaning_risk_braking",
                     "hydroplaning_risk_film_cornering", "hydroplaning_risk_film_braking", "min_pm_g",
                     "dominant_rain_class", "dominant_vehicle_class", "dominant_mechanism", "grade", "cross_slope"]
    np.testing.assert_allclose(bands["grade"], tan_grade, atol=1e-6)
    np.testing.assert_allclose(bands["cross_slope"], tan_cross, atol=1e-6)
    hr, contrib = expected(tan_grade, tan_cross, curvature)
    np.testing.assert_allclose(bands["hydroplaning_risk"], hr["cornering"], rtol=2e-5, atol=1e-9)
    np.testing.assert_allclose(bands["hydroplaning_risk_braking"], hr["braking"], rtol=2e-5, atol=1e-9)
    by_w = [sum(v for (n, w), v in contrib["cornering"].items() if w == k) for k in ("dry", "light", "heavy")]
    by_v = [sum(v for (n, w), v in contrib["cornering"].items() if n == k) for k in ("car", "bald")]
    assert np.all(bands["dominant_rain_class"] == int(np.argmax(by_w)))
    assert np.all(bands["dominant_vehicle_class"] == int(np.argmax(by_v)))
    # the three mechanisms: by hand, each part is the sum over the WFT classes of that mechanism
    parts = {m: sum(v for (n, w), v in contrib["cornering"].items() if MECHANISM[w] == m)
             for m in ("dry", "wet_grip", "film")}
    for m, value in parts.items():
        np.testing.assert_allclose(bands[f"hydroplaning_risk_{m}"], value, rtol=2e-5, atol=1e-9)
    film_braking = sum(v for (n, w), v in contrib["braking"].items() if MECHANISM[w] == "film")
    np.testing.assert_allclose(bands["hydroplaning_risk_film_braking"], film_braking, rtol=2e-5, atol=1e-9)
    np.testing.assert_array_equal(bands["hydroplaning_risk_film_cornering"], bands["hydroplaning_risk_film"])
    total = bands["hydroplaning_risk_dry"] + bands["hydroplaning_risk_wet_grip"] + bands["hydroplaning_risk_film"]
    np.testing.assert_allclose(total, bands["hydroplaning_risk"], rtol=3e-7, atol=1e-12)  # float32 file
    assert np.all(bands["dominant_mechanism"] == ["dry", "wet_grip", "film"].index(max(parts, key=parts.get)))
    summary = json.loads((tmp_path / "risk.json").read_text())
    assert summary["primary_scenario"] == "cornering"
    assert [v["alpha"] for v in summary["vehicle_classes"]] == [0.2, 0.25]
    for s in SCENARIOS:
        stats = summary["hydroplaning_risk"][s]
        assert set(stats) == {"mean", "max", "mean_dry", "mean_wet_grip", "mean_film", "max_film"}
        parts_sum = stats["mean_dry"] + stats["mean_wet_grip"] + stats["mean_film"]
        assert parts_sum == pytest.approx(stats["mean"], rel=1e-12)
    assert summary["hydroplaning_risk"]["cornering"]["mean_film"] == pytest.approx(parts["film"], rel=2e-5)
    assert summary["rank_worst_by"] == "film"
    worst = summary["worst_cells"][0]
    assert len(worst["classes"]) == 2 * 3 and worst["tan_cross"] == pytest.approx(tan_cross, abs=1e-9)
    assert worst["hydroplaning_risk_film"] == pytest.approx(parts["film"], rel=2e-5)
    heavy_bald = next(c for c in worst["classes"] if c["vehicle"] == "bald" and c["wft_class"] == "heavy")
    assert heavy_bald["mu_x"] == pytest.approx(0.9 * friction(81.0, 0.8, gallaway_vp_kmh(0.8, 207, 1.0, 0.84), False),
                                               rel=1e-6)
    assert heavy_bald["wft_mm"] == pytest.approx(0.8) and heavy_bald["mechanism"] == "film"
    assert next(c for c in worst["classes"] if c["wft_class"] == "light")["mechanism"] == "wet_grip"
    with rasterio.open(tmp_path / "potential.tif") as src:
        pnames = list(src.descriptions)
        for w, code in (("dry", 0), ("light", 1), ("heavy", 2)):
            assert np.all(src.read(pnames.index(f"mechanism__{w}") + 1) == code)


def test_one_class_one_wft_reduces_to_hp(tmp_path):
    fleet = [("car", 1.0, 207.0, 7.0, 1.0, 1.0, 1.0, 0.2, -5.0)]
    p_w = {"dry": 0.0, "light": 1.0, "heavy": 0.0}
    # R 150 m: with the peak wet friction (≈ 0.6 at 90 km/h, DESIGN §5) a 600 m curve leaves PM ≈ 0.5 g and
    # H_P ≈ 0.02, too close to 0 to exercise Eq. 8; at 150 m PM ≈ 0.2 g = alpha
    _site(tmp_path, fleet=fleet, p_w=p_w, curvature=1 / 150)
    assert _run(tmp_path) == 0
    with rasterio.open(tmp_path / "risk.tif") as src:
        hr = src.read(1).astype(float)
    with rasterio.open(tmp_path / "potential.tif") as src:
        names = list(src.descriptions)
        hp = src.read(names.index("hp__cornering__car__light") + 1).astype(float)
    np.testing.assert_allclose(hr, hp, rtol=1e-6)
    hand, _ = expected(-0.01, 0.03, 1 / 150, fleet=fleet, p_w=p_w)
    np.testing.assert_allclose(hr, hand["cornering"], rtol=2e-5)
    assert 0.05 < hand["cornering"] < 0.95  # a case that exercises Eq. 8, not a saturated one


def test_probabilities_that_do_not_sum_to_one_are_reported(tmp_path, capsys):
    _site(tmp_path, p_w={"dry": 0.9, "light": 0.08, "heavy": 0.05})
    assert _run(tmp_path) == 2
    err = capsys.readouterr().err
    assert "sum to 1.03" in err and "rain_classes.tif" in err
    assert not (tmp_path / "risk.tif").exists()


def test_unknown_surface_code_and_grid_mismatch(tmp_path, capsys):
    _site(tmp_path)
    assert main(["fleet", str(tmp_path / "fleet.csv"), "-o", str(tmp_path / "fleet.json")]) == 0
    base = ["potential", "--operating", str(tmp_path / "operating.tif"), "--surface", str(tmp_path / "surface.tif"),
            "--mpd", str(tmp_path / "mpd_mm.tif"), "--fleet", str(tmp_path / "fleet.json"),
            "--wft", "light", str(tmp_path / "wft_light.tif"), "1", "-o", str(tmp_path / "p.tif")]
    assert main(base + ["--surface-type", "2:0.35:0.85"]) == 2
    assert "surface_code(s) [1]" in capsys.readouterr().err
    with rasterio.open(tmp_path / "shifted.tif", "w", driver="GTiff", width=NCOL, height=NROW, count=1,
                       dtype="float32", crs=CRS_UTM, transform=Affine(RES, 0, X0 + 1, 0, -RES, Y0)) as dst:
        dst.write(np.zeros((1, NROW, NCOL), dtype="float32"))
    bad = [a if a != str(tmp_path / "wft_light.tif") else str(tmp_path / "shifted.tif") for a in base]
    assert main(bad + ["--surface-type", "1:0.35:0.85"]) == 2
    assert "another grid" in capsys.readouterr().err
    assert not (tmp_path / "p.tif").exists()


def test_workers_and_blocks_do_not_change_numbers(tmp_path):
    # 100 rows: potential and risk cut the grid into row blocks of a multiple of 16 rows (a strip of
    # potential.tif), so 16-row blocks are 7 blocks (the last of 4 rows), 48-row blocks 3 (the last of 4)
    # and 256 rows one block. The curvature changes with the row (R = 80 m .. 476 m), so a block read or
    # written at the wrong rows, a short last block dropped or a block out of order changes the numbers;
    # the rows on either side of each block edge are also checked against the hand formulas.
    nrow = 100
    radius_m = 80.0 + 4.0 * np.arange(nrow)
    _site(tmp_path, curvature=(1.0 / radius_m)[:, None], nrow=nrow)
    runs = {}
    for potential_rows, risk_rows, workers in [(256, 256, 1), (16, 16, 1), (48, 32, 2), (16, 48, 2)]:
        assert _run(tmp_path, extra=("--workers", str(workers), "--block-rows", str(potential_rows)),
                    risk_extra=("--block-rows", str(risk_rows))) == 0
        with rasterio.open(tmp_path / "potential.tif") as src:
            potential = src.read()
        with rasterio.open(tmp_path / "risk.tif") as src:
            risk = src.read()
        runs[(potential_rows, risk_rows, workers)] = potential, risk
    (one_potential, one_risk), *others = runs.values()
    hr = one_risk[0].astype(float)
    for row in (0, 15, 16, 47, 48, 96, nrow - 1):  # by hand; every other run must equal this one
        hand, _ = expected(-0.01, 0.03, 1.0 / radius_m[row])
        np.testing.assert_allclose(hr[row], hand["cornering"], rtol=2e-5, atol=1e-9, err_msg=f"row {row}")
    assert np.ptp(hr) > 0.01  # the rows really differ
    for potential, risk in others:
        np.testing.assert_array_equal(potential, one_potential)
        np.testing.assert_array_equal(risk, one_risk)


def test_a_class_with_a_friction_table_uses_it_without_eta(tmp_path):
    # DESIGN §5: a fleet class may name mu_x, mu_y(speed, WFT) from tests or FSI; the table
    # is the vehicle's friction as is, so the class's eta does not scale it. The table is
    # bilinear in (V, W), so bilinear interpolation reproduces it exactly at any point.
    def mu_x(v, w):
        return 0.95 - 0.003 * v - 0.1 * w + 0.0005 * v * w

    def mu_y(v, w):
        return 0.85 - 0.003 * v - 0.12 * w

    _site(tmp_path)
    lines = ["speed_kmh,wft_mm,mu_x,mu_y"] + [f"{v},{w},{mu_x(v, w)!r},{mu_y(v, w)!r}"
                                             for v in (40.0, 120.0) for w in (0.0, 2.0)]
    (tmp_path / "mu_table.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "fleet.csv").write_text(
        "class,share,tire_pressure_kpa,tread_depth_mm,eta_x,eta_y,alpha,beta,mu_table\n"
        "fsi,1,207,7,0.5,0.5,0.2,-5,mu_table.csv\n")
    assert _run(tmp_path) == 0
    with rasterio.open(tmp_path / "potential.tif") as src:
        names = list(src.descriptions)
        bands = {n: src.read(i + 1).astype(float) for i, n in enumerate(names)}
    tan_grade, tan_cross, a_y_per_v2 = -0.01, 0.03, (1 / 3.6) ** 2 / 150 / 9.80665
    for w in ("dry", "light", "heavy"):
        wft = 0.0 if w == "dry" else WFT[w]
        v = SPEED_KMH * (1.0 if w == "dry" else RAIN_SPEED[w])
        for scenario, a_brk in SCENARIOS.items():
            pm = brute_pm(a_brk, v * v * a_y_per_v2, mu_x(v, wft) + tan_grade, mu_y(v, wft) + tan_cross)
            np.testing.assert_allclose(bands[f"hp__{scenario}__fsi__{w}"], h_p(pm, 0.2, -5.0), rtol=2e-5, atol=1e-9)


def test_worst_cells_are_ranked_by_the_film_part(tmp_path):
    # West half: much light rain (wet grip), no heavy rain -> the largest total; east half: some heavy rain
    # (a film of 0.8 mm) -> the largest film part. Ranked by the film part (the default) the worst cells
    # are in the east; ranked by the total, in the west.
    _site(tmp_path)
    cols = np.meshgrid(np.arange(NCOL), np.arange(NROW))[0]
    west = cols < NCOL // 2
    _write(tmp_path / "rain_classes.tif", {"p_dry": np.where(west, 0.5, 0.9), "p_light": np.where(west, 0.5, 0.05),
                                           "p_heavy": np.where(west, 0.0, 0.05)})
    assert _run(tmp_path) == 0
    with rasterio.open(tmp_path / "risk.tif") as src:
        names = list(src.descriptions)
        film = src.read(names.index("hydroplaning_risk_film") + 1).astype(float)
        total = src.read(names.index("hydroplaning_risk") + 1).astype(float)
    by_film = json.loads((tmp_path / "risk.json").read_text())["worst_cells"]
    assert by_film[0]["hydroplaning_risk_film"] == pytest.approx(film.max(), rel=1e-6)
    assert [c["hydroplaning_risk_film"] for c in by_film] == sorted((c["hydroplaning_risk_film"] for c in by_film),
                                                                    reverse=True)
    assert main(["risk", "--potential", str(tmp_path / "potential.tif"), "--rain-classes",
                 str(tmp_path / "rain_classes.tif"), "-o", str(tmp_path / "risk.tif"), "--json",
                 str(tmp_path / "risk_total.json"), "--rank-worst-by", "total"]) == 0
    by_total = json.loads((tmp_path / "risk_total.json").read_text())["worst_cells"]
    assert by_total[0]["hydroplaning_risk"] == pytest.approx(total.max(), rel=1e-6)
    assert all(c["col"] >= NCOL // 2 for c in by_film) and all(c["col"] < NCOL // 2 for c in by_total)
    assert by_total[0]["hydroplaning_risk_film"] == 0.0 < by_film[0]["hydroplaning_risk_film"]


def test_a_potential_without_mechanism_bands_is_refused(tmp_path, capsys):
    _site(tmp_path)
    assert _run(tmp_path) == 0
    with rasterio.open(tmp_path / "potential.tif") as src:
        profile, tags = src.profile, src.tags()
        keep = [(i + 1, d) for i, d in enumerate(src.descriptions) if not d.startswith("mechanism__")]
        data = [src.read(i) for i, _ in keep]
    profile.update(count=len(keep))
    with rasterio.open(tmp_path / "old_potential.tif", "w", **profile) as dst:
        for j, ((_, d), arr) in enumerate(zip(keep, data), start=1):
            dst.write(arr, j)
            dst.set_band_description(j, d)
        dst.update_tags(**tags)
    assert main(["risk", "--potential", str(tmp_path / "old_potential.tif"), "--rain-classes",
                 str(tmp_path / "rain_classes.tif"), "-o", str(tmp_path / "r.tif"), "--json",
                 str(tmp_path / "r.json")]) == 2
    assert "friction-mechanism band" in capsys.readouterr().err and not (tmp_path / "r.tif").exists()
