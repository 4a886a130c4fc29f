"""kernels.spread: the compiled per-cell chain against the vectorised kernels, node by node.

The reference is built here from the public kernels (effective friction, A_y, PM, Eq. 8),
each tested on its own against the seed paper and the standards; the compiled loop must
give the same numbers (within a few ulp) on every branch: dry, wet grip, film, speeds
clipped at 0, degenerate envelopes, curves, NaN films, and a friction table.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from hydrorisk_gis import kernels as k
from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.kernels import spread
from hydrorisk_gis.kernels.operating import speed_quadrature
from hydrorisk_gis.kernels.spread import potential_over_speeds
from hydrorisk_gis.kernels.units import STANDARD_GRAVITY_M_S2


def _cells(n, seed=1):
    rng = np.random.default_rng(seed)
    wft = rng.choice([0.0, 0.2, 0.5, 0.9, 3.0, 8.0], n) * rng.uniform(0.5, 1.5, n)
    wft[::37] = 0.5  # the wet-grip limit itself
    wft[5::41] = np.nan
    return {
        "speed": np.concatenate([rng.uniform(0, 130, n - 3), [0.0, 3.0, 160.0]]),  # low speeds clip at 0 on a node
        "wft": wft,
        "curvature": rng.choice([0.0, 1e-3, -4e-3, 2e-2], n),
        "tan_grade": rng.normal(0, 0.03, n),
        "tan_cross": rng.normal(0.01, 0.03, n),
        "f60": rng.uniform(0.1, 0.45, n),
        "mpd": rng.uniform(0.0, 2.0, n),
        "mu_dry": rng.uniform(0.6, 0.95, n),
        "v_p": np.where(rng.random(n) < 0.1, np.inf, rng.uniform(40, 140, n)),
    }


def _reference(c, offsets, weights, a_brk, *, alpha, beta, eta_x, eta_y, surface_wet, slip, limit, table=None):
    """Σ_j w_j Eq.8(PM_j) from the vectorised kernels, and PM at every node."""
    h_p = np.zeros((len(a_brk), c["speed"].size))
    pm_nodes = np.empty((len(a_brk), len(offsets), c["speed"].size))
    for j, (offset, weight) in enumerate(zip(offsets, weights)):
        speed = np.maximum(c["speed"] + offset, 0.0)
        if table is None:
            mu = k.effective_friction(speed, c["wft"], f60=c["f60"], mpd_mm=c["mpd"], mu_dry=c["mu_dry"],
                                      v_p_kmh=c["v_p"], surface_wet=surface_wet, peak_slip_ratio=slip,
                                      wet_grip_max_mm=limit)
            mu_x, mu_y = eta_x * mu, eta_y * mu
        else:
            mu_x, mu_y = table.evaluate(speed, c["wft"])
        a_y = k.lateral_acceleration_g(speed, c["curvature"])
        for s, a in enumerate(a_brk):
            pm = k.performance_margin(a, a_y, mu_x=mu_x, mu_y=mu_y, tan_grade=c["tan_grade"],
                                      tan_cross=c["tan_cross"])
            pm_nodes[s, j] = pm
            if weight:
                h_p[s] += weight * k.hydroplaning_potential(pm, alpha=alpha, beta=beta)
    return np.minimum(h_p, 1.0), pm_nodes


@pytest.mark.parametrize("alpha, beta", [(0.2, -5.0), (0.3, -4.1), (0.5, -10.0)])  # k = 4, 4.92, 20 (e^(k ln r))
@pytest.mark.parametrize("surface_wet", [False, True])
@pytest.mark.parametrize("nodes", [1, 4, 7])
def test_compiled_chain_equals_the_vectorised_kernels(surface_wet, nodes, alpha, beta):
    c = _cells(3000)
    offsets, weights = speed_quadrature(8.0, nodes=nodes)
    if not np.any(offsets == 0.0):  # as evaluate_cells: an even rule gets the mean with weight 0
        offsets, weights = np.append(offsets, 0.0), np.append(weights, 0.0)
    a_brk = np.array([0.0, 0.3, 0.8])
    opts = {"alpha": alpha, "beta": beta, "eta_x": 0.9, "eta_y": 0.75, "surface_wet": surface_wet, "slip": 0.15,
            "limit": 0.5}
    want_hp, want_pm = _reference(c, offsets, weights, a_brk, **opts)
    got = potential_over_speeds(c["speed"], c["wft"], curvature_1_m=c["curvature"], tan_grade=c["tan_grade"],
                                tan_cross=c["tan_cross"], offsets_kmh=offsets, weights=weights, a_brk_g=a_brk,
                                alpha=alpha, beta=beta, f60=c["f60"], mpd_mm=c["mpd"], mu_dry=c["mu_dry"],
                                v_p_kmh=c["v_p"], eta_x=0.9, eta_y=0.75, surface_wet=surface_wet,
                                peak_slip_ratio=0.15, wet_grip_max_mm=0.5, pm_nodes=True)
    np.testing.assert_allclose(got["pm_nodes_g"], want_pm, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(got["h_p"], want_hp, rtol=1e-13, atol=1e-15)
    assert np.array_equal(np.isnan(got["h_p"]), np.isnan(c["wft"])[None].repeat(3, 0))
    centre = int(np.flatnonzero(offsets == 0.0)[0])
    np.testing.assert_allclose(got["pm_g"], want_pm[:, centre], rtol=1e-13, atol=1e-15)
    speed = c["speed"]
    np.testing.assert_allclose(got["a_y_g"], (speed / 3.6) ** 2 * np.abs(c["curvature"]) / STANDARD_GRAVITY_M_S2,
                               rtol=1e-14)
    mu = k.effective_friction(speed, c["wft"], f60=c["f60"], mpd_mm=c["mpd"], mu_dry=c["mu_dry"], v_p_kmh=c["v_p"],
                              surface_wet=surface_wet)
    np.testing.assert_allclose(got["mu_x"], 0.9 * mu, rtol=1e-14)
    np.testing.assert_allclose(got["mu_y"], 0.75 * mu, rtol=1e-14)
    np.testing.assert_allclose(got["h_p_mean_speed"],
                               k.hydroplaning_potential(want_pm[:, centre], alpha=alpha, beta=beta), rtol=1e-13,
                               atol=1e-15)
    # the mechanisms are all there: dry or wet grip, film with lift, a degenerate envelope (H_P = 1)
    assert np.nanmin(got["pm_nodes_g"]) <= 0 and np.nanmax(got["h_p"]) == 1.0 and np.nanmin(got["h_p"]) < 0.05


def test_friction_table_per_node():
    c = _cells(800, seed=3)
    c["wft"] = np.where(np.isnan(c["wft"]), 1.0, np.minimum(c["wft"], 9.0))
    table = k.FrictionTable([0.0, 60.0, 250.0], [0.0, 2.0, 10.0], [[0.9, 0.7, 0.5], [0.7, 0.5, 0.2], [0.5, 0.2, 0.0]],
                            [[0.8, 0.6, 0.4], [0.6, 0.4, 0.1], [0.4, 0.1, 0.0]])
    offsets, weights = speed_quadrature(10.0, nodes=5)
    a_brk = np.array([0.0, 0.4])
    want_hp, want_pm = _reference(c, offsets, weights, a_brk, alpha=0.25, beta=-3.0, eta_x=1, eta_y=1,
                                  surface_wet=True, slip=0.15, limit=0.5, table=table)
    nodes = [table.evaluate(np.maximum(c["speed"] + o, 0.0), c["wft"]) for o in offsets]
    got = potential_over_speeds(c["speed"], c["wft"], curvature_1_m=c["curvature"], tan_grade=c["tan_grade"],
                                tan_cross=c["tan_cross"], offsets_kmh=offsets, weights=weights, a_brk_g=a_brk,
                                alpha=0.25, beta=-3.0, mu_x_nodes=np.stack([x for x, _ in nodes]),
                                mu_y_nodes=np.stack([y for _, y in nodes]), pm_nodes=True)
    np.testing.assert_allclose(got["h_p"], want_hp, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(got["pm_nodes_g"], want_pm, rtol=1e-13, atol=1e-15)


def test_h_p_of_a_flat_dry_tangent_by_hand():
    """Dry, flat, straight, no braking: PM = min(μx, μy) = 0.5 g; Eq. 8 at α = 0.2, β = −5 is
    1/(1 + 2.5⁴) whatever the speed, so the average over the nodes is that value too."""
    offsets, weights = speed_quadrature(8.0, nodes=7)
    got = potential_over_speeds([90.0], [0.0], curvature_1_m=[0.0], tan_grade=[0.0], tan_cross=[0.0],
                                offsets_kmh=offsets, weights=weights, a_brk_g=[0.0], alpha=0.2, beta=-5.0,
                                f60=[0.3], mpd_mm=[1.0], mu_dry=[0.5], v_p_kmh=[80.0], eta_x=1.0, eta_y=1.2)
    assert got["pm_g"][0, 0] == pytest.approx(0.5, rel=1e-15)
    assert got["h_p"][0, 0] == pytest.approx(1.0 / (1.0 + 2.5 ** 4), rel=1e-14)


def test_gravity_constant_is_the_package_one():
    assert spread._G_M_S2 == STANDARD_GRAVITY_M_S2


def test_threads_give_the_same_numbers():
    """The loop releases the GIL: two threads at once give the results of one."""
    c = _cells(20000, seed=7)
    offsets, weights = speed_quadrature(8.0, nodes=7)
    kw = dict(curvature_1_m=c["curvature"], tan_grade=c["tan_grade"], tan_cross=c["tan_cross"], offsets_kmh=offsets,
              weights=weights, a_brk_g=[0.0, 0.3], alpha=0.2, beta=-5.0, f60=c["f60"], mpd_mm=c["mpd"],
              mu_dry=c["mu_dry"], v_p_kmh=c["v_p"], surface_wet=True)
    one = potential_over_speeds(c["speed"], c["wft"], **kw)["h_p"]
    out = [None, None]

    def run(i):
        out[i] = potential_over_speeds(c["speed"], c["wft"], **kw)["h_p"]

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for h in out:
        assert np.array_equal(h, one, equal_nan=True)


@pytest.mark.parametrize("change, message", [
    ({"alpha": 0.0}, "alpha"), ({"beta": 1.0}, "beta"), ({"weights": [0.5, 0.6]}, "weights"),
    ({"v_p_kmh": [0.0]}, "v_p_kmh"), ({"mpd_mm": [-1.0]}, "mpd_mm"), ({"peak_slip_ratio": 0.0}, "peak_slip_ratio"),
    ({"offsets_kmh": [0.0, 1.0, 2.0]}, "weights"), ({"centre": 2}, "centre node"),
])
def test_bad_arguments_say_which(change, message):
    kw = dict(curvature_1_m=[0.0], tan_grade=[0.0], tan_cross=[0.0], offsets_kmh=[-5.0, 5.0], weights=[0.5, 0.5],
              a_brk_g=[0.0], alpha=0.2, beta=-5.0, f60=[0.3], mpd_mm=[1.0], mu_dry=[0.8], v_p_kmh=[90.0])
    kw.update(change)
    with pytest.raises(InvalidArgumentError, match=message):
        potential_over_speeds([80.0], [1.0], **kw)
