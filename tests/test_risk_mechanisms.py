"""H_R split into its dry, wet-grip and film parts (issue 8 item 2; DESIGN §5).

The seed tells hydroplaning (the lift of a water film) apart from wet grip (films up
to ≈ 0.5 mm); the dry class is a third mechanism. Checks:

- conservation: the three parts add up to Eq. 14's total to 1e-12 in float64, on random
  potentials, fleets and class probabilities; each part equals a brute-force triple loop;
- the mechanism of each (cell, WFT class): the dry class is always dry; a rain class is
  wet grip up to the film limit (inclusive) and film above it; the limit is an option;
- scenario names that would collide with the mechanism bands are refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.kernels.friction import MECHANISMS
from hydrorisk_gis.ops.potential import PotentialInputs, Scenario, SurfaceType, WftClass, evaluate_cells, parse_scenario
from hydrorisk_gis.ops.risk import risk_band_names, risk_by_mechanism


def test_mechanism_codes_are_the_agreed_ones():
    assert MECHANISMS == ("dry", "wet_grip", "film")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_parts_add_up_to_eq14_and_match_a_brute_force_loop(seed):
    rng = np.random.default_rng(seed)
    n_v, n_w, n = 3, 5, 400
    h_p = rng.uniform(0, 1, (n_v, n_w, n)) ** 3
    p_v = rng.dirichlet(np.ones(n_v))
    p_w = rng.dirichlet(np.ones(n_w), size=n).T  # (W, N), each cell sums to 1
    mechanism = np.vstack([np.zeros((1, n), dtype=np.int8), rng.integers(1, 3, (n_w - 1, n)).astype(np.int8)])
    total, parts = risk_by_mechanism(h_p, p_v, p_w, mechanism)
    np.testing.assert_allclose(parts.sum(axis=0), total, rtol=0, atol=1e-12)
    brute = np.zeros((3, n))
    for c in range(n):
        for v in range(n_v):
            for w in range(n_w):
                brute[mechanism[w, c], c] += h_p[v, w, c] * p_v[v] * p_w[w, c]
    np.testing.assert_allclose(parts, brute, rtol=1e-13, atol=1e-15)
    # the dry part is the dry class alone
    np.testing.assert_allclose(parts[0], (h_p[:, 0] * p_v[:, None]).sum(axis=0) * p_w[0], rtol=1e-13)


def test_a_cell_with_only_film_classes_has_no_wet_grip_part():
    h_p = np.array([[[0.3], [0.9]]])
    total, parts = risk_by_mechanism(h_p, np.array([1.0]), np.array([[0.6], [0.4]]), np.array([[0], [2]]))
    assert total[0] == pytest.approx(0.3 * 0.6 + 0.9 * 0.4)
    np.testing.assert_allclose(parts[:, 0], [0.18, 0.0, 0.36], atol=1e-15)


FLEET = {"classes": [{"name": "car", "share": 1.0, "tire_pressure_kpa": 207.0, "tread_depth_mm": 7.0,
                      "speed_factor": 1.0, "eta_x": 1.0, "eta_y": 1.0, "alpha": 0.2, "beta": -5.0,
                      "spin_down_pct": 10.0, "mu_table": None}]}


def _cells(wft_mm):
    wft = np.asarray(wft_mm, dtype=float)
    n = wft.size
    return {"speed_kmh": np.full(n, 90.0), "heading_x": np.ones(n), "heading_y": np.zeros(n),
            "curvature_1_m": np.full(n, 1 / 300), "surface_code": np.ones(n), "dz_dx": np.zeros(n),
            "dz_dy": np.full(n, -0.02), "mpd_mm": np.full(n, 0.9), "wft_mm": np.stack([np.zeros(n), wft])}


def _inputs(**options):
    return PotentialInputs(operating=Path("op.tif"), surface=Path("z.tif"), mpd=Path("mpd.tif"),
                           wft_classes=[WftClass("dry", None), WftClass("rain", Path("w.tif"))], fleet=FLEET,
                           surface_types={1: SurfaceType(1, 0.30, 0.85)}, scenarios=[Scenario("cornering", 0.0)],
                           footprint_length_m=0.0, footprint_width_m=0.0, speed_sd_kmh=0.0, **options)


def test_mechanism_of_each_wft_class_follows_the_film_limit():
    wft = [0.0, 0.2, 0.5, 0.5001, 0.8, 3.0]
    res = evaluate_cells(_cells(wft), _inputs(wet_grip_max_mm=0.5))
    np.testing.assert_array_equal(res["mechanism"][0], 0)  # the dry class
    np.testing.assert_array_equal(res["mechanism"][1], [1, 1, 1, 2, 2, 2])
    res = evaluate_cells(_cells(wft), _inputs(wet_grip_max_mm=1.0))
    np.testing.assert_array_equal(res["mechanism"][1], [1, 1, 1, 1, 1, 2])


def test_wet_grip_has_no_lift_and_a_film_does():
    # Below the limit the friction does not depend on the film (no lift, DESIGN §5): same H_P for 0 and
    # 0.4 mm; above it, lift lowers the margin.
    res = evaluate_cells(_cells([0.0, 0.4, 2.0]), _inputs(wet_grip_max_mm=0.5))
    pm = res["pm_g"][0, 0, 1]
    assert pm[0] == pytest.approx(pm[1], abs=1e-12)
    assert pm[2] < pm[1] - 0.05


def test_reserved_scenario_names_are_refused():
    for name in ("dry", "wet_grip", "film", "film_x"):
        with pytest.raises(InvalidArgumentError, match="taken by the mechanism bands"):
            parse_scenario(f"{name}:0.3")
    names = risk_band_names(["cornering", "braking"])
    assert len(names) == len(set(names))
    assert {"hydroplaning_risk", "hydroplaning_risk_dry", "hydroplaning_risk_wet_grip", "hydroplaning_risk_film",
            "hydroplaning_risk_film_braking", "dominant_mechanism"} <= set(names)
