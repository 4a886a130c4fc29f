"""Operating-speed spread (issue 8 item 4): H_P averaged over a normal speed distribution.

References from outside the code:

- the moments of the normal distribution (E[x] = 0, E[x²] = σ², E[x⁴] = 3σ⁴, E[x⁶] = 15σ⁶),
  which a Gauss–Hermite rule of n nodes reproduces exactly up to degree 2n − 1;
- a brute-force integral of H_P(V) over the normal density on a fine grid (±7σ, 1401
  points) built from single-speed evaluations, on cells chosen so that H_P changes
  across the speed range (sharp curves, films near the hydroplaning speed, braking);
- SD 0: the single-speed answer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.kernels.operating import speed_quadrature
from hydrorisk_gis.ops.potential import PotentialInputs, Scenario, SurfaceType, WftClass, evaluate_cells

FLEET = {"classes": [
    {"name": "car", "share": 0.9, "tire_pressure_kpa": 207.0, "tread_depth_mm": 7.0, "speed_factor": 1.0,
     "eta_x": 1.0, "eta_y": 1.0, "alpha": 0.2, "beta": -5.0, "spin_down_pct": 10.0, "mu_table": None},
    {"name": "bald", "share": 0.1, "tire_pressure_kpa": 207.0, "tread_depth_mm": 1.0, "speed_factor": 1.05,
     "eta_x": 0.9, "eta_y": 0.85, "alpha": 0.25, "beta": -4.0, "spin_down_pct": 10.0, "mu_table": None},
]}
N = 8
SPEEDS = np.array([60.0, 80.0, 100.0, 110.0, 90.0, 70.0, 100.0, 120.0])
CURVATURE = np.array([1 / 150, 1 / 250, 1 / 437, 1 / 600, 0.0, 1 / 100, 1 / 300, 1 / 1000])
CELLS = {"speed_kmh": SPEEDS, "heading_x": np.ones(N), "heading_y": np.zeros(N), "curvature_1_m": CURVATURE,
         "surface_code": np.ones(N), "dz_dx": np.zeros(N), "dz_dy": np.full(N, -0.02), "mpd_mm": np.full(N, 0.9),
         "wft_mm": np.stack([np.zeros(N), np.full(N, 0.3), np.array([1.0, 2.0, 3.0, 4.0, 1.5, 2.5, 6.0, 0.8])])}


def _inputs(sd_kmh, nodes):
    return PotentialInputs(
        operating=Path("op.tif"), surface=Path("z.tif"), mpd=Path("mpd.tif"),
        wft_classes=[WftClass("dry", None), WftClass("thin", Path("a.tif"), 1.0),
                     WftClass("thick", Path("b.tif"), 0.9)],
        fleet=FLEET, surface_types={1: SurfaceType(1, 0.30, 0.85)},
        scenarios=[Scenario("cornering", 0.0), Scenario("braking", 0.35)], vp_model="gallaway",
        footprint_length_m=0.0, footprint_width_m=0.0, speed_sd_kmh=sd_kmh, speed_quantiles=nodes)


@pytest.mark.parametrize("nodes", [2, 3, 5, 7, 9])
def test_weights_sum_to_one_and_reproduce_the_normal_moments(nodes):
    sd = 8.0
    x, w = speed_quadrature(sd, nodes=nodes)
    assert w.sum() == pytest.approx(1.0, abs=1e-15) and np.all(w > 0)
    assert x.size == nodes and np.all(np.diff(x) > 0)
    assert np.sum(w * x) == pytest.approx(0.0, abs=1e-12)
    assert np.sum(w * x ** 2) == pytest.approx(sd ** 2, rel=1e-12)
    if nodes >= 3:
        assert np.sum(w * x ** 4) == pytest.approx(3 * sd ** 4, rel=1e-12)
    if nodes >= 4:
        assert np.sum(w * x ** 6) == pytest.approx(15 * sd ** 6, rel=1e-12)
    if nodes % 2:
        assert x[nodes // 2] == 0.0  # the mean speed itself is a node


def test_no_spread_is_one_speed_and_bad_options_are_refused():
    for sd, nodes in ((0.0, 7), (8.0, 1)):
        x, w = speed_quadrature(sd, nodes=nodes)
        np.testing.assert_array_equal(x, [0.0])
        np.testing.assert_array_equal(w, [1.0])
    with pytest.raises(InvalidArgumentError, match="sd_kmh"):
        speed_quadrature(-1.0)
    with pytest.raises(InvalidArgumentError, match="integer in 1-15"):
        speed_quadrature(8.0, nodes=0)


def _single_speed(cells, offset_kmh):
    shifted = dict(cells, speed_kmh=np.maximum(cells["speed_kmh"] + offset_kmh, 0.0))
    return evaluate_cells(shifted, _inputs(0.0, 1))


def _fine_grid_integral(cells, sd_kmh, inputs, *, half_width_sd=7.0, points=1401):
    """E[H_P] over V ~ N(mean speed of the class and rain class, sd), on a fine grid.

    The SD is in km/h of the speed actually driven (the mapped speed times the
    vehicle's and the rain class's speed factors), so the mapped speed is shifted by
    offset / (factor_v · factor_w) for each (vehicle, WFT class) pair. All grid
    speeds of all cells go through one single-speed evaluation per pair.
    """
    x = np.linspace(-half_width_sd, half_width_sd, points)
    pdf = np.exp(-0.5 * x ** 2)
    pdf /= pdf.sum()
    n = cells["speed_kmh"].size
    many = {key: (np.repeat(val, points, axis=-1) if isinstance(val, np.ndarray) else val)
            for key, val in cells.items()}
    n_s, n_v, n_w = len(inputs.scenarios), len(inputs.fleet["classes"]), len(inputs.wft_classes)
    out = np.empty((n_s, n_v, n_w, n))
    for iv, veh in enumerate(inputs.fleet["classes"]):
        for iw, wc in enumerate(inputs.wft_classes):
            factor = veh["speed_factor"] * wc.speed_factor
            hp = _single_speed(many, np.tile(sd_kmh * x / factor, n))["h_p"][:, iv, iw]
            out[:, iv, iw] = (hp.reshape(n_s, n, points) * pdf).sum(axis=-1)
    return out


def test_sd_zero_is_the_single_speed_answer():
    one = evaluate_cells(CELLS, _inputs(0.0, 7))
    also = evaluate_cells(CELLS, _inputs(8.0, 1))
    np.testing.assert_array_equal(one["h_p"], also["h_p"])
    np.testing.assert_array_equal(one["pm_g"], also["pm_g"])
    # the PM band stays that of the mean speed when the spread is on
    spread = evaluate_cells(CELLS, _inputs(8.0, 7))
    np.testing.assert_array_equal(spread["pm_g"], one["pm_g"])
    assert np.max(np.abs(spread["h_p"] - one["h_p"])) > 0.05  # the spread matters on these cells


def test_quadrature_matches_a_fine_grid_integral_over_the_normal():
    sd = 8.0
    reference = _fine_grid_integral(CELLS, sd, _inputs(sd, 7))
    errors, hr_errors = {}, {}
    p_v, p_w = np.array([0.9, 0.1]), np.array([0.9, 0.08, 0.02])  # shares; a plausible dry / thin / thick split
    for nodes in (3, 7, 15):
        diff = evaluate_cells(CELLS, _inputs(sd, nodes))["h_p"] - reference
        errors[nodes] = np.max(np.abs(diff))
        hr_errors[nodes] = np.max(np.abs(np.einsum("svwn,v,w->sn", diff, p_v, p_w)))  # Eq. 14
    # the default rule (7 nodes): H_P within 3e-3 on these cells chosen to be hard (H_P saturating at 1
    # inside the speed range), H_R within 1e-3; the rule converges with the number of nodes
    assert errors[7] < 3e-3 and hr_errors[7] < 1e-3
    assert errors[15] < 5e-4 < errors[7] < errors[3]
    # even rules have no node at the mean: PM is still that of the mean speed
    even = evaluate_cells(CELLS, _inputs(sd, 6))
    np.testing.assert_array_equal(even["pm_g"], _single_speed(CELLS, 0.0)["pm_g"])
    assert np.max(np.abs(even["h_p"] - reference)) < 5e-3


def test_monte_carlo_agrees_with_the_quadrature():
    # an independent estimator: 4000 normal speed draws, mean H_P; its standard error
    # is below 0.008 for H_P in [0, 1], so a 4-sigma bar of 0.03 cannot be met by chance
    rng = np.random.default_rng(20260101)
    sd = 8.0
    cells = {key: (val[..., 1:2] if isinstance(val, np.ndarray) else val) for key, val in CELLS.items()}
    draws = rng.standard_normal(4000) * sd
    many = {key: (np.repeat(val, draws.size, axis=-1) if isinstance(val, np.ndarray) else val)
            for key, val in cells.items()}
    many["speed_kmh"] = np.maximum(many["speed_kmh"] + draws, 0.0)
    # only the pairs whose speed factors are 1 (car; dry and thin), so a draw added to the mapped speed is
    # a draw of the speed driven
    mc = evaluate_cells(many, _inputs(0.0, 1))["h_p"][:, 0, :2].mean(axis=-1)
    quad = evaluate_cells(cells, _inputs(sd, 7))["h_p"][:, 0, :2, 0]
    assert np.max(quad) > 0.05  # not a case where both are ~0
    np.testing.assert_allclose(quad, mc, atol=0.03)
