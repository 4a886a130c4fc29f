"""Rain climate of a cell: hours per year at intensity ≥ I that add up (DESIGN §7.1).

Pure numpy/scipy on arrays of cells; no files. :mod:`hydrorisk_gis.ops.rain` maps it
over the working grid.

The curve
---------
``H(I)`` is the number of hours per year in which the average intensity over the
duration d of the frequency tables is at least ``I`` (mm/h); ``G(I) = H(I) / 8766``
is the fraction of the year.

- At and above the smallest tabulated intensity ``I_1`` (the frequency tail):
  ``H(I) = λ(I)·d`` — each of the λ(I) exceedances per year lasts d, intensities
  stationary over d. λ(I) is interpolated linearly in (ln I, ln λ) between the
  tabulated points (I_j, λ_j) and extrapolated with the end slopes.
- Below ``I_1`` (the link): ``H(I) = W·exp(−L·(I/I_1)^c)``, ``L = ln(W/H_1)``,
  ``H_1 = λ_1·d``. This stretched exponential (a Weibull survival function of the
  wet-hour intensity) has two free parameters, the scale fixed by ``H(I_1) = H_1`` and
  the shape ``c`` fitted so that the rain adds up:

  ``∫₀^∞ H(I) dI = R`` (annual rainfall, mm/yr).

  ``∫₀^∞ H dI`` is the annual depth: ``∫ I dt`` over the year equals ``∫₀^∞ H(I) dI``
  (the layer-cake identity), whatever the averaging duration. So the three facts
  are ``H(0⁺) = W`` (wet hours per year), ``H(I_1) = λ_1·d`` and the annual total. The
  slope at ``I_1`` is left free: imposed (the former C¹ link) it fixed the mean
  wet-hour intensity and made Fort Myers' 700 wet hours carry ≈ 4× its rainfall.

Closed forms used (derived here, checked against quadrature in the tests):

- link: with ``t = L·(I/I_1)^c``,
  ``∫₀^x W·e^{−L (I/I_1)^c} dI = W·I_1·L^{−1/c}·Γ(1 + 1/c)·P(1/c, L·(x/I_1)^c)``
  (``P`` the regularized lower incomplete gamma function). Its value at ``x = I_1``
  divided by ``W·I_1``, ``f(c) = L^{−1/c}·Γ(1+1/c)·P(1/c, L)``, increases
  monotonically from ``H_1/W`` (c → 0) to 1 (c → ∞): a solution exists iff
  ``H_1·I_1 < R − tail < W·I_1``;
- tail: on a segment λ = λ_j·(I/I_j)^s, ``∫ λ dI = λ_j·I_j·((u/I_j)^{s+1} − 1)/(s+1)``
  (``λ_j·I_j·ln(u/I_j)`` for s = −1); the top extrapolation is finite only for
  s < −1.

The rain a class [lo, hi) carries is ``∫ I·(−dH) = lo·H(lo) − hi·H(hi) + ∫_lo^hi H dI``
(integration by parts); summed over classes tiling (0, ∞) it is ``∫₀^∞ H dI = R``.

Time of concentration
---------------------
:func:`kinematic_tc_min` is the kinematic-wave travel time of sheet flow over a plane
(Ragan & Duru 1972; FHWA HEC-22, 3rd ed., 2009, eq. 3-4):
``t_c = K·(n·L)^0.6 / (I^0.4·S^0.3)`` minutes, L in m, I in mm/h, S in m/m, K = 6.92
(HEC-22's SI constant). From first principles: at equilibrium the outflow per unit
width is q = i·L = (√S/n)·h^{5/3}, and the kinematic wave from the top of the plane
reaches its foot after t_e = (n·L/√S)^0.6·i^−0.4 (SI units, i in m/s); with i in
mm/h and t in minutes the constant is (3.6e6)^0.4 / 60 = 6.99. HEC-22 prints 6.92
(1 % lower); the test checks both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import gammainc, gammaln

from hydrorisk_gis.errors import ConfigError, InvalidArgumentError

#: Hours in an average (Julian) year.
HOURS_PER_YEAR = 8766.0
#: Range of the link's shape exponent c searched by the fit. c well below 0.1 or above
#: 20 means the annual rainfall sits at the edge of what the wet hours and the tail
#: allow (all the link's rain near 0 or at I_1); the fit reports it as inconsistent.
SHAPE_RANGE = (0.05, 20.0)
#: HEC-22 (FHWA 2009) eq. 3-4 coefficient, SI units (minutes, m, mm/h).
HEC22_KINEMATIC_SI = 6.92

_TABLE_POINTS = 2049


def exceedance_rates(recurrence_years, *, series: str = "pds") -> np.ndarray:
    """Annual exceedance rate λ (1/yr) of a recurrence interval T (years).

    PDS (partial-duration series; T is the mean interval between exceedances):
    λ = 1/T. AMS (annual maxima; 1/T is an annual exceedance probability):
    λ = −ln(1 − 1/T) for Poisson arrivals, which requires T > 1.
    """
    t = np.asarray(recurrence_years, dtype=float)
    if np.any(~(t > 0)):
        raise InvalidArgumentError(f"recurrence intervals must be > 0 years, got {t.tolist()}")
    if series == "pds":
        return 1.0 / t
    if series == "ams":
        if np.any(t <= 1):
            raise InvalidArgumentError(f"annual-maximum recurrence intervals must be > 1 year, got {t.tolist()}")
        return -np.log1p(-1.0 / t)
    raise InvalidArgumentError(f"series must be 'pds' or 'ams', got {series!r}")


def _power_integral(rate, i0, slope, upper):
    """∫_{i0}^{upper} rate·(I/i0)^slope dI (vectorised; ``upper`` may be inf, then finite only for slope < −1)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        p = slope + 1.0
        near_log = np.abs(p) < 1e-12  # λ ∝ 1/I: the logarithm (expm1 keeps small p accurate)
        safe_p = np.where(near_log, 1.0, p)
        if np.all(np.isinf(upper)):
            return np.where(p < 0, -rate * i0 / np.where(near_log, -1.0, p), np.inf)
        log_ratio = np.log(upper / i0)
        return np.where(near_log, rate * i0 * log_ratio, rate * i0 * np.expm1(safe_p * log_ratio) / safe_p)


class FrequencyTail:
    """``λ(I)·d`` of a frequency table per cell, a piecewise power law in I, with its integrals.

    Parameters
    ----------
    table : ndarray (J, *cells)
        Tabulated intensities (mm/h), increasing along axis 0, J ≥ 2.
    lam : ndarray (J,)
        Exceedance rates (1/yr), decreasing.
    duration_h : float
        Duration d (hours).
    """

    def __init__(self, table: np.ndarray, lam: np.ndarray, duration_h: float):
        self.table = np.asarray(table, dtype=float)
        self.lam = np.asarray(lam, dtype=float)
        self.duration_h = float(duration_h)
        j_count = self.table.shape[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            self.log_table = np.log(self.table)
        self.log_rate = np.broadcast_to(np.log(self.lam * self.duration_h).reshape((-1,) + (1,) * (self.table.ndim - 1)),
                                        self.table.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            slopes = np.diff(self.log_rate, axis=0) / np.diff(self.log_table, axis=0)
        #: slope of the segment that starts at point j (the last point: the end slope, extrapolated)
        self.slope_from = np.concatenate([slopes, slopes[-1:]], axis=0)
        parts = [_power_integral(self.lam[j] * self.duration_h, self.table[j], self.slope_from[j], self.table[j + 1])
                 for j in range(j_count - 1)]
        #: ∫_{I_1}^{I_j} λ d dI (mm/yr)
        self.rain_to_point = np.concatenate([np.zeros((1,) + self.table.shape[1:]), np.cumsum(parts, axis=0)])
        top = _power_integral(self.lam[-1] * self.duration_h, self.table[-1], self.slope_from[-1], np.inf)
        #: ∫_{I_1}^∞ λ d dI (mm/yr); inf where the end slope is not below −1
        self.total_mm = self.rain_to_point[-1] + top

    def _segment(self, log_x: float) -> np.ndarray:
        return np.clip(np.sum(self.log_table <= log_x, axis=0) - 1, 0, self.table.shape[0] - 1)[None]

    def hours(self, intensity_mm_h: float) -> np.ndarray:
        """``λ(I)·d`` (hours per year at ≥ I), I > 0; the first segment's slope below I_1."""
        log_x = math.log(intensity_mm_h)
        seg = self._segment(log_x)
        seg = np.where(np.sum(self.log_table <= log_x, axis=0)[None] == 0, 0, seg)
        pick = lambda a: np.take_along_axis(a, seg, axis=0)[0]  # noqa: E731
        return np.exp(pick(self.log_rate) + (log_x - pick(self.log_table)) * pick(self.slope_from))

    def rain_from_i1_mm(self, upper_mm_h: float) -> np.ndarray:
        """``∫_{I_1}^{upper} λ(I)·d dI`` (mm/yr); 0 where upper ≤ I_1."""
        if math.isinf(upper_mm_h):
            return self.total_mm
        seg = self._segment(math.log(upper_mm_h))
        pick = lambda a: np.take_along_axis(a, seg, axis=0)[0]  # noqa: E731
        i0 = pick(self.table)
        part = _power_integral(np.exp(pick(self.log_rate)), i0, pick(self.slope_from), np.maximum(upper_mm_h, i0))
        return np.where(upper_mm_h > self.table[0], pick(self.rain_to_point) + part, 0.0)


def tail_hours(intensity_mm_h: float, table: np.ndarray, lam: np.ndarray, duration_h: float) -> np.ndarray:
    """``λ(I)·d``: hours per year at intensity ≥ I from the frequency table (any I > 0).

    Log–log interpolation between the tabulated points, the end slopes beyond them.
    """
    return FrequencyTail(table, lam, duration_h).hours(intensity_mm_h)


def tail_rainfall_mm(upper_mm_h: float, table: np.ndarray, lam: np.ndarray, duration_h: float) -> np.ndarray:
    """``∫_{I_1}^{upper} λ(I)·d dI`` (mm/yr) per cell; ``upper`` ≥ 0 or ``inf``.

    Exact for the piecewise power law of :func:`tail_hours`; ``inf`` when the top
    slope is not below −1 (the tail's rain would not be finite).
    """
    return FrequencyTail(table, lam, duration_h).rain_from_i1_mm(upper_mm_h)


def _link_fraction(log_ratio, shape_c, x_over_i1=None):
    """``L^{−1/c}·Γ(1+1/c)·P(1/c, L·x^c)``: ∫₀^{x·I_1} of the link divided by W·I_1 (x = 1 if None)."""
    a = 1.0 / shape_c
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        upper = log_ratio if x_over_i1 is None else log_ratio * np.power(x_over_i1, shape_c)
        return np.exp(gammaln(1.0 + a) - a * np.log(log_ratio)) * gammainc(a, upper)


class RainClimate:
    """Fitted hours-at-intensity curve H(I) of each cell (see the module notes).

    Made by :func:`fit_rain_climate`.

    Attributes
    ----------
    table_mm_h : ndarray (J, *cells)
        Tabulated intensities over the duration, increasing along axis 0.
    rate_per_yr : ndarray (J,)
        Exceedance rates λ_j (1/yr), decreasing.
    duration_h : float
        Duration d (hours).
    wet_hours : ndarray (*cells)
        H(0⁺), hours of rain per year.
    annual_rainfall_mm : ndarray (*cells)
        R, the annual total the curve integrates to (mm/yr).
    shape_c : ndarray (*cells)
        Fitted shape exponent of the link (NaN where a cell has no data).
    tail_mm : ndarray (*cells)
        Rain carried above I_1 by the frequency tail (mm/yr).
    """

    def __init__(self, *, table_mm_h, rate_per_yr, duration_h, wet_hours, annual_rainfall_mm, shape_c,
                 tail: FrequencyTail | None = None):
        self.table_mm_h = table_mm_h
        self.rate_per_yr = rate_per_yr
        self.duration_h = float(duration_h)
        self.wet_hours = wet_hours
        self.annual_rainfall_mm = annual_rainfall_mm
        self.shape_c = shape_c
        self._tail = tail if tail is not None else FrequencyTail(table_mm_h, rate_per_yr, duration_h)
        self.tail_mm = np.where(np.isfinite(shape_c), self._tail.total_mm, np.nan)
        self.log_ratio = np.log(wet_hours / self.h1_hours)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            self._a = 1.0 / shape_c
            # W·I_1·L^(−1/c)·Γ(1 + 1/c): the link's rain is this times P(1/c, L·(x/I_1)^c)
            self._link_scale = wet_hours * self.i1_mm_h * np.exp(gammaln(1.0 + self._a) - self._a * np.log(self.log_ratio))
            self._link_total = self._link_scale * gammainc(self._a, self.log_ratio)

    @property
    def i1_mm_h(self) -> np.ndarray:
        """Smallest tabulated intensity I_1 (mm/h)."""
        return self.table_mm_h[0]

    @property
    def h1_hours(self) -> float:
        """H(I_1) = λ_1·d (hours per year)."""
        return float(self.rate_per_yr[0] * self.duration_h)

    def hours_at_or_above(self, intensity_mm_h: float) -> np.ndarray:
        """H(I), hours per year with intensity ≥ I (I = 0 means 0⁺; inf gives 0)."""
        shape = self.table_mm_h.shape[1:]
        x = float(intensity_mm_h)
        if math.isinf(x):
            return np.zeros(shape)
        if x <= 0:
            return np.array(np.broadcast_to(self.wet_hours, shape), dtype=float)
        above = x >= self.i1_mm_h
        out = np.empty(shape)
        if np.any(above):
            out = np.where(above, self._tail.hours(x), out)
        if not np.all(above):
            with np.errstate(invalid="ignore", over="ignore"):
                link = self.wet_hours * np.exp(-self.log_ratio * np.power(x / self.i1_mm_h, self.shape_c))
            out = np.where(above, out, link)
        return out

    def rainfall_below_mm(self, intensity_mm_h: float) -> np.ndarray:
        """``∫₀^x H(I) dI`` (mm/yr) per cell, x = *intensity_mm_h* (inf: the annual total)."""
        x = float(intensity_mm_h)
        shape = self.table_mm_h.shape[1:]
        if x <= 0:
            return np.zeros(shape)
        i1 = self.i1_mm_h
        above = x >= i1
        out = np.empty(shape)
        if np.any(above):
            out = np.where(above, self._link_total + self._tail.rain_from_i1_mm(x), out)
        if not np.all(above):
            with np.errstate(invalid="ignore", over="ignore", under="ignore"):
                link = self._link_scale * gammainc(self._a, self.log_ratio * np.power(np.minimum(x / i1, 1.0), self.shape_c))
            out = np.where(above, out, link)
        return out

    def class_rainfall_mm(self, lower_mm_h: float, upper_mm_h: float) -> np.ndarray:
        """Rain of the hours with intensity in [lower, upper): ``∫ I·(−dH)`` (mm/yr)."""
        top = 0.0 if math.isinf(upper_mm_h) else upper_mm_h * self.hours_at_or_above(upper_mm_h)
        bottom = lower_mm_h * self.hours_at_or_above(lower_mm_h) if lower_mm_h > 0 else 0.0
        return bottom - top + self.rainfall_below_mm(upper_mm_h) - self.rainfall_below_mm(lower_mm_h)


def _cell_label(index, row_offset: int, col_offset: int = 0) -> str:
    if len(index) == 2:
        return f"working-grid row {index[0] + row_offset}, column {index[1] + col_offset}"
    if len(index) == 0:
        return "the cell"
    return f"cell {tuple(int(i) for i in index)}"


def _invert_link(log_ratio: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Shape c with f(c) = target per cell (f of :func:`_link_fraction` at x = I_1).

    A table of ln f over ln c (one row per distinct L, or rows on a fine L grid when L
    varies, e.g. a wet-hours raster) gives the first guess; Newton steps on the exact f
    (slope from the table; usually two) polish it until ln f is within 1e-12 of the
    target. Cells whose target lies outside the table's range get NaN.
    """
    v_grid = np.linspace(math.log(SHAPE_RANGE[0]), math.log(SHAPE_RANGE[1]), _TABLE_POINTS)
    log_target = np.log(target)
    l_min, l_max = float(np.min(log_ratio)), float(np.max(log_ratio))
    if l_max - l_min <= 1e-12 * max(1.0, l_max):
        l_grid = np.array([l_min])
    else:
        l_grid = np.linspace(l_min, l_max, int(min(257, max(2, math.ceil((l_max - l_min) / 0.01) + 1))))
    rows = np.log(_link_fraction(l_grid[:, None], np.exp(v_grid)[None, :]))  # (M, N), increasing in v
    if len(l_grid) == 1:
        idx = np.zeros(log_ratio.shape, dtype=np.intp)
        weight = np.zeros(log_ratio.shape)
    else:
        pos = (log_ratio - l_min) / (l_grid[1] - l_grid[0])
        idx = np.clip(np.floor(pos).astype(np.intp), 0, len(l_grid) - 2)
        weight = np.clip(pos - idx, 0.0, 1.0)
    guess = np.empty(log_ratio.shape)
    slope = np.empty(log_ratio.shape)
    lo_bound = np.empty(log_ratio.shape)
    hi_bound = np.empty(log_ratio.shape)
    for m in np.unique(idx):
        sel = idx == m
        parts = []
        for k, w in ((m, 1.0 - weight[sel]), (min(m + 1, len(l_grid) - 1), weight[sel])):
            row = rows[k]
            v = np.interp(log_target[sel], row, v_grid)
            dv = np.interp(log_target[sel], row[:-1] + np.diff(row) / 2, np.diff(v_grid) / np.diff(row))
            parts.append((w, v, dv, row[0], row[-1]))
        guess[sel] = sum(w * v for w, v, _, _, _ in parts)
        slope[sel] = sum(w * dv for w, _, dv, _, _ in parts)
        lo_bound[sel] = sum(w * r0 for w, _, _, r0, _ in parts)
        hi_bound[sel] = sum(w * r1 for w, _, _, _, r1 in parts)
    v = guess
    exact_l = l_grid[0] if len(l_grid) == 1 else log_ratio  # a scalar when L is uniform (scalar wet hours)
    for _ in range(8):  # the table's guess is good to ~1e-6 in ln f; each step gains ~3 orders
        residual = np.log(_link_fraction(exact_l, np.exp(v))) - log_target
        open_ = np.abs(residual) > 1e-12
        if not np.any(open_):
            break
        # a converged cell keeps its value: each cell's answer is its own, not that of the
        # slowest cell of its block (so a part of a split network gets the unsplit values)
        v = np.where(open_, np.clip(v - residual * slope, v_grid[0], v_grid[-1]), v)
    ok = (log_target > lo_bound) & (log_target < hi_bound) & (np.abs(residual) < 1e-9)
    return np.where(ok, np.exp(v), np.nan)


def fit_rain_climate(table_mm_h, rate_per_yr, *, duration_h: float, wet_hours, annual_rainfall_mm,
                     row_offset: int = 0, col_offset: int = 0) -> RainClimate:
    """Fit the link of every cell to H(0⁺) = W, H(I_1) = λ_1·d and ∫ H dI = R.

    Parameters
    ----------
    table_mm_h : ndarray (J, *cells)
        Tabulated intensities (mm/h) of the recurrence intervals, J ≥ 2, increasing.
        Cells where any value is missing (NaN, ≤ 0) or not increasing get NaN results.
    rate_per_yr : ndarray (J,)
        Exceedance rates λ_j (1/yr), strictly decreasing (:func:`exceedance_rates`).
    duration_h : float
        Duration d of the tabulated intensities (hours).
    wet_hours : float or ndarray (*cells)
        Hours of rain per year, W.
    annual_rainfall_mm : float or ndarray (*cells)
        Annual rainfall R (mm/yr), e.g. a 1991–2020 climate normal.
    row_offset, col_offset : int
        Added to the row and column in error messages (tiles of a working grid).

    Raises
    ------
    ConfigError
        One line naming the first offending cell and values: wet hours not above
        λ_1·d; a frequency tail whose rain is not finite (top slope ≥ −1); or an
        annual rainfall outside what the wet hours and the tail allow.
    """
    table = np.asarray(table_mm_h, dtype=float)
    lam = np.asarray(rate_per_yr, dtype=float)
    if table.ndim < 1 or table.shape[0] < 2 or table.shape[0] != lam.shape[0]:
        raise InvalidArgumentError(f"need >= 2 tabulated intensities matching the rates, got {table.shape[0]} and {lam.shape[0]}")
    if np.any(np.diff(lam) >= 0) or np.any(~(lam > 0)):
        raise InvalidArgumentError(f"exceedance rates must be > 0 and decrease with the recurrence interval, got {lam.tolist()}")
    if not duration_h > 0:
        raise InvalidArgumentError(f"duration must be > 0 hours, got {duration_h!r}")
    shape = table.shape[1:]
    wet = np.array(np.broadcast_to(np.asarray(wet_hours, dtype=float), shape), dtype=float)
    rain = np.array(np.broadcast_to(np.asarray(annual_rainfall_mm, dtype=float), shape), dtype=float)
    with np.errstate(invalid="ignore"):
        valid = np.all(np.isfinite(table) & (table > 0), axis=0) & np.all(np.diff(table, axis=0) > 0, axis=0)
        valid &= np.isfinite(wet) & np.isfinite(rain)
    safe = np.where(valid[None], table, np.arange(1.0, table.shape[0] + 1).reshape((-1,) + (1,) * len(shape)))
    h1 = float(lam[0] * duration_h)

    def first_bad(bad):
        return _cell_label(tuple(int(v[0]) for v in np.nonzero(bad)) if len(shape) else (), row_offset,
                           col_offset)

    bad = valid & ~(wet > h1)
    if np.any(bad):
        raise ConfigError(
            f"wet hours per year ({float(np.min(wet[bad])):g} at {first_bad(bad)}) must exceed the hours of the most "
            f"frequent tabulated event (rate {lam[0]:g}/yr x {duration_h:g} h = {h1:g} h); raise rain.wet_hours_per_year"
        )
    bad = valid & ~(wet <= HOURS_PER_YEAR)  # more would leave P(dry) < 0
    if np.any(bad):
        raise ConfigError(
            f"wet hours per year ({float(np.max(wet[bad])):g} at {first_bad(bad)}) exceed the {HOURS_PER_YEAR:g} "
            "hours of a year; give the hours with measurable rain (rain.wet_hours_per_year / --wet-hours)")
    bad = valid & ~(rain > 0)
    if np.any(bad):
        raise ConfigError(f"annual rainfall must be > 0 mm/yr, got {float(np.min(rain[bad])):g} at {first_bad(bad)}; "
                          "set rain.annual_rainfall_mm (--annual-rainfall-mm) to the site's climate normal")
    frequency_tail = FrequencyTail(safe, lam, duration_h)
    top_slope = frequency_tail.slope_from[-1]
    bad = valid & ~(top_slope < -1.0)
    if np.any(bad):
        raise ConfigError(
            f"the frequency tail's rain is not finite at {first_bad(bad)}: between the two rarest intervals the rate "
            f"falls as I^{float(top_slope[bad][0]):.2f} (needs a steeper fall than I^-1); check the rarest rainfall files"
        )
    tail = np.where(valid, frequency_tail.total_mm, np.nan)
    i1 = safe[0]
    lowest = tail + h1 * i1
    highest = tail + wet * i1
    bad = valid & ~((rain > lowest) & (rain < highest))
    if np.any(bad):
        k = tuple(int(v[0]) for v in np.nonzero(bad)) if len(shape) else ()
        raise ConfigError(
            f"annual rainfall {float(rain[k]):g} mm/yr at {_cell_label(k, row_offset, col_offset)} cannot be met with "
            f"{float(wet[k]):g} wet hours and the frequency tail: they allow {float(lowest[k]):.0f}-{float(highest[k]):.0f} "
            f"mm/yr ({h1:g} h/yr at >= {float(i1[k]):.1f} mm/h, the most frequent tabulated event, carrying "
            f"{float(tail[k]):.0f} mm above it); check rain.annual_rainfall_mm (mm per year, a climate normal) and "
            "rain.wet_hours_per_year"
        )
    shape_c = np.full(shape, np.nan)
    if np.any(valid):
        log_ratio = np.log(wet[valid] / h1)
        target = (rain[valid] - tail[valid]) / (wet[valid] * i1[valid])
        shape_c[valid] = _invert_link(log_ratio, target)
        bad = valid & ~np.isfinite(shape_c)
        if np.any(bad):
            k = tuple(int(v[0]) for v in np.nonzero(bad)) if len(shape) else ()
            raise ConfigError(
                f"annual rainfall {float(rain[k]):g} mm/yr at {_cell_label(k, row_offset, col_offset)} is too close to the limits "
                f"{float(lowest[k]):.0f}-{float(highest[k]):.0f} mm/yr that {float(wet[k]):g} wet hours and the frequency "
                f"tail allow (the link's shape would leave {SHAPE_RANGE[0]:g}-{SHAPE_RANGE[1]:g}); check "
                "rain.annual_rainfall_mm and rain.wet_hours_per_year"
            )
    return RainClimate(table_mm_h=safe, rate_per_yr=lam, duration_h=float(duration_h), wet_hours=np.where(valid, wet, np.nan),
                       annual_rainfall_mm=np.where(valid, rain, np.nan), shape_c=shape_c, tail=frequency_tail)


def kinematic_tc_min(length_m, intensity_mm_h, slope, mannings_n, *, coefficient: float = HEC22_KINEMATIC_SI):
    """Kinematic-wave time of concentration of sheet flow (minutes).

    ``t_c = K·(n·L)^0.6 / (I^0.4·S^0.3)`` — FHWA HEC-22 (Urban Drainage Design Manual,
    3rd ed., 2009) eq. 3-4 in SI units, from Ragan & Duru (1972): overland flow length
    L (m), rainfall intensity I (mm/h), slope S (m/m), Manning n; K = 6.92. It is the
    time for a plane to reach equilibrium under steady rain (the first-principles
    constant is 6.99, see the module notes).

    Parameters
    ----------
    length_m, intensity_mm_h, slope, mannings_n : float or ndarray
        Broadcast together; slope and n must be > 0.
    coefficient : float
        K (default HEC-22's 6.92).
    """
    length = np.asarray(length_m, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return coefficient * np.power(np.asarray(mannings_n, dtype=float) * length, 0.6) / (
            np.power(np.asarray(intensity_mm_h, dtype=float), 0.4) * np.power(np.asarray(slope, dtype=float), 0.3))


def nearest_duration(tc_by_duration_min: dict[float, float]) -> float:
    """The duration d whose t_c (at d's own intensity) is nearest d, in ratio.

    Parameters
    ----------
    tc_by_duration_min : dict
        ``{d: t_c(I_d)}``, minutes: for each available duration the pavement's time
        of concentration at the intensity of that duration.

    Returns
    -------
    float
        The d minimising |ln(t_c(d) / d)| (a duration is nearest in ratio: 5 and 10 min
        are as far apart as 30 and 60); ties go to the shorter duration.
    """
    if not tc_by_duration_min:
        raise InvalidArgumentError("no rainfall durations to choose from")
    for d, tc in tc_by_duration_min.items():
        if not (d > 0 and tc > 0 and math.isfinite(tc)):
            raise InvalidArgumentError(f"duration {d!r} min has time of concentration {tc!r} min; both must be > 0")
    return min(sorted(tc_by_duration_min), key=lambda d: abs(math.log(tc_by_duration_min[d] / d)))


# --- rain classes (the bins of P(W|S)) -----------------------------------------------------

@dataclass(frozen=True)
class RainClass:
    """A rain class [lower, upper) in mm/h solved at one representative intensity.

    Attributes
    ----------
    name : str
        Identifier used in file and band names (``wft_<name>.tif``, ``p_<name>``).
    lower_mm_h, upper_mm_h : float
        Bounds; ``upper_mm_h`` is ``inf`` for the open top class.
    representative_mm_h : float
        Intensity of the WFT solve for this class.
    """

    name: str
    lower_mm_h: float
    upper_mm_h: float
    representative_mm_h: float


def parse_class(text: str) -> RainClass:
    """Parse ``NAME:LOWER:UPPER[:REPRESENTATIVE]`` (mm/h; UPPER ``inf`` for the top class).

    Without REPRESENTATIVE the upper bound is used (conservative); the open top class
    must state it.
    """
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise InvalidArgumentError(f"rain class '{text}' must be NAME:LOWER:UPPER[:REPRESENTATIVE] in mm/h, e.g. heavy:25:50")
    name = parts[0]
    try:
        lower, upper = float(parts[1]), float(parts[2])
        rep = float(parts[3]) if len(parts) == 4 else upper
    except ValueError:
        raise InvalidArgumentError(f"rain class '{text}': bounds must be numbers (mm/h), e.g. heavy:25:50:50") from None
    if math.isinf(rep):
        raise InvalidArgumentError(
            f"rain class '{text}' is open at the top; state its representative intensity, e.g. {name}:{parts[1]}:inf:150"
        )
    return RainClass(name, lower, upper, rep)


def validate_classes(classes: list[RainClass]) -> None:
    """Raise :class:`ConfigError` unless the classes tile (0, ∞) in order.

    The first class starts at 0 (meaning 0⁺: any rain), each upper bound is the next
    lower bound, the last is open (∞), and each representative intensity lies in
    (lower, upper].
    """
    if not classes:
        raise ConfigError("no rain classes given; set rain.classes in the config")
    names = [c.name for c in classes]
    if len(set(names)) != len(names):
        raise ConfigError(f"rain class names repeat: {names}; give each class a distinct name")
    for c in classes:
        if not c.name or not all(ch.isalnum() or ch == "_" for ch in c.name) or c.name == "dry":
            raise ConfigError(f"rain class name '{c.name}' must be letters, digits or _ and not 'dry' (used in file names)")
        if not (c.upper_mm_h > c.lower_mm_h >= 0):
            raise ConfigError(f"rain class '{c.name}': bounds must satisfy 0 <= lower < upper, got [{c.lower_mm_h}, {c.upper_mm_h})")
        if not (c.lower_mm_h < c.representative_mm_h <= c.upper_mm_h) or math.isinf(c.representative_mm_h):
            raise ConfigError(
                f"rain class '{c.name}': representative intensity {c.representative_mm_h} mm/h must lie in "
                f"({c.lower_mm_h}, {c.upper_mm_h}] and be finite"
            )
    if classes[0].lower_mm_h != 0:
        raise ConfigError(f"the first rain class must start at 0 mm/h (any rain), got {classes[0].lower_mm_h}")
    for a, b in zip(classes[:-1], classes[1:]):
        if a.upper_mm_h != b.lower_mm_h:
            raise ConfigError(f"rain classes '{a.name}' and '{b.name}' leave a gap or overlap: {a.upper_mm_h} != {b.lower_mm_h}; "
                              "make each upper bound the next lower bound")
    if not math.isinf(classes[-1].upper_mm_h):
        raise ConfigError(f"the last rain class '{classes[-1].name}' must be open (upper bound inf)")
