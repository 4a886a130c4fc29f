"""H_P over the operating-speed spread: the per-cell chain of the potential stage in one compiled pass.

For one vehicle class and one WFT class, every cell n, every Gauss–Hermite speed node j
(:func:`hydrorisk_gis.kernels.operating.speed_quadrature`) and every scenario s:

1. speed V_j = max(V̄_n + offset_j, 0) (km/h);
2. effective (peak) friction μ(V_j, W_n) of :func:`hydrorisk_gis.kernels.friction.effective_friction`
   (DESIGN §5): dry μ_dry; wet grip min(μ_dry, F60·exp((60 − s*·V)/Sp)), Sp = 14.2 + 89.7·MPD
   (PIARC IFI, ASTM E1960); film, the same times max(0, 1 − (V/V_p)²); then μ_x = η_x μ, μ_y = η_y μ
   — or μ_x, μ_y given per node (a fleet class's friction table);
3. A_y = (V/3.6)²·|κ| / g (:func:`hydrorisk_gis.kernels.operating.lateral_acceleration_g`);
4. PM, the exact signed distance from (A_brk,s, A_y) to the ellipse of semi-axes μ_x + tan θs and
   μ_y + tan θb (seed Eq. 5; the same compiled distance as
   :func:`hydrorisk_gis.kernels.margin.performance_margin`);
5. H_P = 1/(1 + (PM/α)^k), k = −4αβ, for PM > 0, 1 otherwise (seed Eq. 8; a whole k — 4 for
   the paper's α = 0.2 g, β = −5 /g — by repeated products, else through e^(k·ln(PM/α)));

and H_P of the cell is Σ_j w_j H_P,j (nodes of zero weight skipped), capped at 1.

The vectorised kernels named above are the reference (each tested against the paper
and the standards); this module evaluates the same formulas per cell inside one numba
loop instead of ~400 numpy passes over the tile — friction, A_y and PM in the same order
of operations (the same bits), Eq. 8 in the form above, which needs no logarithm for a
whole k (``tests/test_spread_kernel.py`` holds it to them within a few ulp). It releases the GIL,
so tiles run side by side on the threaded scheduler.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from hydrorisk_gis.errors import InvalidArgumentError, check_range

__all__ = ["potential_over_speeds"]

_G_M_S2 = 9.80665  # = kernels.units.STANDARD_GRAVITY_M_S2 (asserted in the tests)
_COMPILED = {}
_LOCK = threading.Lock()
_signed_distance = None  # the compiled scalar distance of kernels.margin, bound on first use
#: Eq. 8's exponent k = −4αβ is applied by repeated products when it is a whole number up to this
MAX_PRODUCT_EXPONENT = 16


def _spread_sum(mean_speed, wft, f60, mpd, mu_dry, v_p, curvature, tan_grade, tan_cross,
                offsets, weights, a_brk, eta_x, eta_y, exponent, int_exponent, alpha, log_alpha, surface_wet, slip,
                wet_grip_max,
                use_table, mu_x_nodes, mu_y_nodes, centre, keep_nodes,
                h_p, pm_nodes, pm_centre, hp_centre, mu_x_centre, mu_y_centre, a_y_centre):
    n_cells = mean_speed.shape[0]
    n_nodes = offsets.shape[0]
    n_scen = a_brk.shape[0]
    for i in range(n_cells):
        w = wft[i]
        raining = surface_wet or w > 0.0
        sp = 14.2 + 89.7 * mpd[i]
        for s in range(n_scen):
            h_p[s, i] = 0.0
        for j in range(n_nodes):
            speed = mean_speed[i] + offsets[j]
            if speed < 0.0:
                speed = 0.0
            if use_table:
                mu_x = mu_x_nodes[j, i]
                mu_y = mu_y_nodes[j, i]
            else:
                if math.isnan(w):
                    mu = math.nan
                elif not raining:
                    mu = mu_dry[i]
                else:
                    wet = f60[i] * math.exp((60.0 - slip * speed) / sp)
                    if math.isnan(mu_dry[i]):
                        wet = math.nan
                    elif mu_dry[i] < wet:
                        wet = mu_dry[i]
                    if w > wet_grip_max:
                        r = speed / v_p[i]
                        lift = 1.0 - r * r
                        if lift < 0.0:
                            lift = 0.0
                        mu = wet * lift
                    else:
                        mu = wet
                mu_x = eta_x * mu
                mu_y = eta_y * mu
            v_m_s = speed / 3.6
            a_y = v_m_s * v_m_s * abs(curvature[i]) / _G_M_S2
            semi_brk = mu_x + tan_grade[i]
            semi_lat = mu_y + tan_cross[i]
            for s in range(n_scen):
                pm = _signed_distance(a_brk[s], a_y, semi_brk, semi_lat)
                if math.isnan(pm):
                    hp = math.nan
                elif pm > 0.0:
                    # Eq. 8, 1 / (1 + (PM/α)^k): an integer k (4 for α = 0.2 g, β = −5 /g) by products, no
                    # logarithm; else (PM/α)^k = e^(k·(ln PM − ln α)), which may overflow to inf: H_P = 0
                    if int_exponent > 0:
                        r = pm / alpha
                        power = 1.0
                        for _ in range(int_exponent):
                            power *= r
                        hp = 1.0 / (1.0 + power)
                    else:
                        hp = 1.0 / (1.0 + math.exp(exponent * (math.log(pm) - log_alpha)))
                else:
                    hp = 1.0
                if weights[j] != 0.0:
                    h_p[s, i] += weights[j] * hp
                if keep_nodes:
                    pm_nodes[s, j, i] = pm
                if j == centre:
                    pm_centre[s, i] = pm
                    hp_centre[s, i] = hp
            if j == centre:
                mu_x_centre[i] = mu_x
                mu_y_centre[i] = mu_y
                a_y_centre[i] = a_y
        for s in range(n_scen):
            if h_p[s, i] > 1.0:  # the weights sum to 1 within an ulp
                h_p[s, i] = 1.0


def _kernel():
    """The compiled loop (numba's cache on disk; compiled on first use, not at import)."""
    if not _COMPILED:
        with _LOCK:
            if not _COMPILED:
                from numba import njit

                from hydrorisk_gis.kernels.margin import compiled_signed_distance

                global _signed_distance
                _signed_distance = compiled_signed_distance()
                _COMPILED["sum"] = njit(cache=True, nogil=True)(_spread_sum)
    return _COMPILED["sum"]


def _cells(name, value, n, **bounds):
    """*value* checked and broadcast to (n,): contiguous, writable float64 (one compiled signature for all)."""
    return np.require(np.broadcast_to(check_range(name, value, allow_nan=True, **bounds), (n,)), dtype=np.float64,
                      requirements=["C", "W"])


def potential_over_speeds(mean_speed_kmh, wft_mm, *, curvature_1_m, tan_grade, tan_cross, offsets_kmh, weights,
                          a_brk_g, alpha, beta, f60=None, mpd_mm=None, mu_dry=None, v_p_kmh=None, eta_x=1.0,
                          eta_y=1.0, surface_wet=False, peak_slip_ratio=0.15, wet_grip_max_mm=0.5,
                          mu_x_nodes=None, mu_y_nodes=None, centre=None, pm_nodes=False) -> dict:
    """H_P averaged over the speed nodes, and PM at each node, for one vehicle and one WFT class.

    Parameters
    ----------
    mean_speed_kmh : array_like, shape (N,)
        Mean operating speed of each cell (km/h), >= 0 (× the class's and the rain class's factors).
    wft_mm : array_like, shape (N,)
        Water film thickness above the texture (mm), >= 0; NaN gives NaN.
    curvature_1_m, tan_grade, tan_cross : array_like, shape (N,), keyword-only
        Curvature κ (1/m; only |κ| matters), tan θs and tan θb (DESIGN §3).
    offsets_kmh, weights : array_like, shape (J,), keyword-only
        Speed offsets from the mean (km/h) and their weights (sum 1), from
        :func:`~hydrorisk_gis.kernels.operating.speed_quadrature`.
    a_brk_g : array_like, shape (S,), keyword-only
        Braking demand of each scenario (g).
    alpha, beta : float, keyword-only
        Eq. 8's PM at H_P = 1/2 (g, > 0) and slope there (1/g, < 0).
    f60, mpd_mm, mu_dry, v_p_kmh : array_like, shape (N,), keyword-only
        IFI F60 (-), mean profile depth (mm), dry friction (-) and hydroplaning speed
        (km/h, > 0, inf for none) of each cell; needed unless the friction is given per node.
    eta_x, eta_y : float, keyword-only
        The class's braking and cornering factors on μ (-).
    surface_wet : bool, keyword-only
        A rain class: WFT 0 is wet grip (water in the texture), not dry.
    peak_slip_ratio, wet_grip_max_mm : float, keyword-only
        s* (slip speed / vehicle speed at peak friction, in (0, 1]) and the largest film
        above the texture treated as wet grip (mm) — DESIGN §5.
    mu_x_nodes, mu_y_nodes : array_like, shape (J, N), keyword-only
        μ_x, μ_y at every node from a friction table (then the friction inputs are unused).
    centre : int, keyword-only
        Index of the node at the mean speed (offset 0); default the first zero offset.
    pm_nodes : bool, keyword-only
        Also return PM at every node (``pm_nodes_g``).

    Returns
    -------
    dict
        ``h_p`` (S, N): Σ_j w_j H_P,j capped at 1; at the centre node ``pm_g`` and
        ``h_p_mean_speed`` (S, N), ``mu_x``, ``mu_y``, ``a_y_g`` (N,) (NaN without a centre node);
        with *pm_nodes* also ``pm_nodes_g`` (S, J, N).
    """
    offsets = np.ascontiguousarray(check_range("offsets_kmh", offsets_kmh, hint="speed offsets in km/h"),
                                   dtype=np.float64).ravel()
    weights = np.ascontiguousarray(check_range("weights", weights, lower=0.0, upper=1.0,
                                               hint="quadrature weights in [0, 1]"), dtype=np.float64).ravel()
    if weights.shape != offsets.shape:
        raise InvalidArgumentError(f"{offsets.size} speed offsets but {weights.size} weights; give one weight a node")
    if not abs(weights.sum() - 1.0) <= 1e-9:
        raise InvalidArgumentError(f"the speed weights sum to {weights.sum()!r}, not 1; give probabilities "
                                   "(kernels.operating.speed_quadrature)")
    a_brk = np.ascontiguousarray(check_range("a_brk_g", a_brk_g, hint="braking demand in g"),
                                 dtype=np.float64).ravel()
    alpha = float(check_range("alpha", alpha, lower=0.0, lower_inclusive=False,
                              hint="alpha is the PM (g) at which H_P = 1/2, e.g. 0.2"))
    beta = float(check_range("beta", beta, upper=0.0, upper_inclusive=False,
                             hint="beta is the (negative) slope of H_P at PM = alpha, e.g. -5"))
    speed = np.asarray(check_range("mean_speed_kmh", mean_speed_kmh, allow_nan=True, hint="speed in km/h"),
                       dtype=np.float64).ravel()
    n, n_j, n_s = speed.size, offsets.size, a_brk.size
    speed = np.ascontiguousarray(speed)
    wft = _cells("wft_mm", wft_mm, n, lower=0.0, hint="water film thickness above the texture in mm")
    kappa = _cells("curvature_1_m", curvature_1_m, n, hint="signed curvature 1/R in 1/m (0 on a tangent)")
    grade = _cells("tan_grade", tan_grade, n, hint="pass the grade as a finite tangent (rise/run)")
    cross = _cells("tan_cross", tan_cross, n, hint="pass the cross-slope as a finite tangent (rise/run)")
    use_table = mu_x_nodes is not None
    if use_table:
        mu_x_n = np.ascontiguousarray(np.broadcast_to(check_range("mu_x", mu_x_nodes, lower=0.0, allow_nan=True,
                                                                  hint="effective friction is a non-negative ratio"),
                                                      (n_j, n)), dtype=np.float64)
        mu_y_n = np.ascontiguousarray(np.broadcast_to(check_range("mu_y", mu_y_nodes, lower=0.0, allow_nan=True,
                                                                  hint="effective friction is a non-negative ratio"),
                                                      (n_j, n)), dtype=np.float64)
        f60_c = mpd_c = mu_dry_c = v_p_c = np.zeros(n)
    else:
        mu_x_n = mu_y_n = np.zeros((1, 1))
        f60_c = _cells("f60", f60, n, lower=0.0, hint="IFI friction number F60, typically 0.1-0.5")
        mpd_c = _cells("mpd_mm", mpd_mm, n, lower=0.0, hint="mean profile depth (ISO 13473-1) in mm")
        mu_dry_c = _cells("mu_dry", mu_dry, n, lower=0.0, hint="dry friction, typically 0.7-0.9")
        v_p_c = _cells("v_p_kmh", v_p_kmh, n, lower=0.0, lower_inclusive=False, upper=np.inf,
                       hint="hydroplaning speed in km/h (inf for none)")
    slip = float(check_range("peak_slip_ratio", peak_slip_ratio, lower=0.0, lower_inclusive=False, upper=1.0,
                             hint="slip speed / vehicle speed at peak friction, default 0.15"))
    limit = float(check_range("wet_grip_max_mm", wet_grip_max_mm, lower=0.0,
                              hint="largest film above the texture (mm) treated as wet grip, default 0.5"))
    eta_x = float(check_range("eta_x", eta_x, lower=0.0, hint="vehicle factor, 1 = tire friction as is"))
    eta_y = float(check_range("eta_y", eta_y, lower=0.0, hint="vehicle factor, 1 = tire friction as is"))
    k = -4.0 * alpha * beta  # Eq. 8's exponent, > 0
    k_int = int(k) if k == math.floor(k) and k <= MAX_PRODUCT_EXPONENT else 0
    if centre is None:
        zero = np.flatnonzero(offsets == 0.0)
        centre = int(zero[0]) if zero.size else -1
    if not -1 <= int(centre) < n_j:
        raise InvalidArgumentError(f"centre node {centre} is not one of the {n_j} speed nodes (0-{n_j - 1}, or -1)")
    out = {"h_p": np.empty((n_s, n)), "pm_g": np.full((n_s, n), np.nan), "h_p_mean_speed": np.full((n_s, n), np.nan),
           "mu_x": np.full(n, np.nan), "mu_y": np.full(n, np.nan), "a_y_g": np.full(n, np.nan)}
    # PM at every node only when asked (S x J x N doubles: 128 MB for a tile of a million cells)
    nodes_out = np.empty((n_s, n_j, n)) if pm_nodes else np.empty((1, 1, 1))
    if n:
        _kernel()(speed, wft, f60_c, mpd_c, mu_dry_c, v_p_c, kappa, grade, cross, offsets, weights, a_brk,
                  eta_x, eta_y, k, k_int, alpha, math.log(alpha), bool(surface_wet), slip, limit,
                  use_table, mu_x_n, mu_y_n, int(centre), bool(pm_nodes),
                  out["h_p"], nodes_out, out["pm_g"], out["h_p_mean_speed"], out["mu_x"], out["mu_y"], out["a_y_g"])
    if pm_nodes:
        out["pm_nodes_g"] = nodes_out
    return out
