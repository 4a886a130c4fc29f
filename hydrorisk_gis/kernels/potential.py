"""Hydroplaning potential H_P as a function of the performance margin (seed Eq. 8)."""

from __future__ import annotations

import numpy as np

from hydrorisk_gis.errors import check_range

__all__ = ["hydroplaning_potential"]


def hydroplaning_potential(pm, *, alpha=0.2, beta=-5.0):
    """Hydroplaning potential H_P from the performance margin (seed Eq. 8).

    .. math::

        H_P = \\left(1 + (PM/\\alpha)^{-4\\alpha\\beta}\\right)^{-1}
        \\quad (PM > 0), \\qquad H_P = 1 \\quad (PM \\le 0)

    Source: "A Probabilistic Approach to Hydroplaning Potential and Risk" (seed
    paper), Eq. 8.  ``alpha`` is the PM at which H_P = 1/2 and ``beta`` the slope
    dH_P/dPM there (per g); the paper's example uses alpha = 0.2 g, beta = -5 /g.

    The logistic form is evaluated as ``exp(-logaddexp(0, k·(ln PM - ln alpha)))``
    with ``k = -4·alpha·beta``, so huge margins give exactly 0, margins near 0 give
    values near 1 and nothing overflows.

    Parameters
    ----------
    pm : float or array_like
        Performance margin (g).  NaN (e.g. cells outside the pavement) gives NaN.
    alpha : float or array_like, keyword-only
        PM at which H_P = 1/2 (g); must be > 0.  Broadcasts with ``pm``.
    beta : float or array_like, keyword-only
        Slope of H_P at PM = alpha (1/g); must be < 0.  Broadcasts with ``pm``.

    Returns
    -------
    ndarray or float
        H_P in [0, 1], the broadcast shape of the inputs (a 0-d result is returned
        as a Python float).

    Raises
    ------
    InvalidArgumentError
        ``alpha <= 0``, ``beta >= 0`` or either not finite.
    """
    alpha_arr = check_range("alpha", alpha, lower=0.0, lower_inclusive=False,
                             hint="alpha is the PM (g) at which H_P = 1/2, e.g. 0.2")
    beta_arr = check_range("beta", beta, upper=0.0, upper_inclusive=False,
                            hint="beta is the (negative) slope of H_P at PM = alpha, e.g. -5")
    try:
        pm_arr = np.asarray(pm, dtype=float)
    except (TypeError, ValueError):
        from hydrorisk_gis.errors import InvalidArgumentError

        raise InvalidArgumentError(f"pm must be numeric (g), got {pm!r}") from None
    exponent = -4.0 * alpha_arr * beta_arr  # > 0
    positive = pm_arr > 0
    safe_pm = np.where(positive, pm_arr, 1.0)
    with np.errstate(invalid="ignore"):  # inf - inf cannot occur; NaN passes silently
        t = exponent * (np.log(safe_pm) - np.log(alpha_arr))
    h_p = np.where(positive, np.exp(-np.logaddexp(0.0, t)), 1.0)
    h_p = np.where(np.isnan(pm_arr), np.nan, h_p)
    if h_p.ndim == 0:
        return float(h_p)
    return h_p
