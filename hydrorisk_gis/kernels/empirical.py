"""Empirical water film thickness along a flow path (DESIGN §4.3).

The formulas that DOT tools use, evaluated per cell with the flow-path length L and
slope S from the 2-D routing (as Bentley's and CatchmentSIM's aquaplaning tools do).
Each is evaluated in its source's units and converted at the boundary; the result is
clipped at 0 where the formula gives a negative film (water within the texture).

``"gallaway"`` — Gallaway et al. (1979), FHWA-RD-79-31, US units::

    WD [in] = 0.00338 · TXD^0.11 · L^0.43 · I^0.59 · S^−0.42 − TXD
    (TXD in, L ft, I in/h, S ft/ft)

  The coefficient 0.00338 (SI 0.014868 with mm, m, mm/h, m/m) reproduces the worked
  values quoted in DESIGN §4.3 (TXD 0.5 mm, L 3.65 m, S 0.02 → 0.33 mm at 25 mm/h and
  0.75 mm at 50 mm/h); the alternative 0.003726 does not (0.42 / 0.88 mm).  It is
  also the coefficient of the metric form used in Australian practice,
  0.103 · T^0.11 · L^0.43 · I^0.59 / S%^0.42 (S in percent): 0.014868 · 100^0.42 =
  0.1029.  See docs/model.md for the status of the check against the report itself.

``"rrl"`` — Ross & Russam (1968), RRL Report LR 236::

    d [mm] = 0.017 · (L · I)^0.47 · S^−0.2      (L m, I mm/h, S m/m)

  d is the depth above the top of the texture (the texture depth is not
  subtracted).  The unit of S could not be checked against LR 236 here; S is taken
  as a fraction, which gives the larger (conservative) depth — S in percent would
  divide d by 100^0.2 = 2.51.

``"pavdrn"`` — PAVDRN (NCHRP 1-29; Anderson et al. 1998, NCHRP Web Doc 16), the
kinematic-wave / Manning depth along the path::

    WFT [mm] = (n · L · I / (36.1 · S^0.5))^0.6 − MTD   (L m, I mm/h)

  36.1 is PAVDRN's printed constant (Manning with q = I·L/3.6e6 m²/s gives 36.0).
  PAVDRN's rain-dependent Manning n (NCHRP Web Doc 16, App. C) is not reproduced:
  pass ``mannings_n`` for the surface (e.g. FDOT 0.031–0.036; dense asphalt 0.015).
"""

from __future__ import annotations

import numpy as np

from hydrorisk_gis.errors import InvalidArgumentError, check_range
from hydrorisk_gis.kernels import units

__all__ = ["empirical_wft", "EMPIRICAL_WFT_MODELS"]

EMPIRICAL_WFT_MODELS = ("gallaway", "rrl", "pavdrn")

#: Gallaway (FHWA-RD-79-31) coefficient, US units.
GALLAWAY_COEFFICIENT_US = 0.00338
#: RRL (Ross & Russam 1968) coefficient, mm with L in m and I in mm/h.
RRL_COEFFICIENT = 0.017
#: PAVDRN constant in WFT = (n·L·I / (36.1·√S))^0.6 − MTD (mm, m, mm/h).
PAVDRN_CONSTANT = 36.1


def empirical_wft(model, *, length_m, slope, intensity_mm_h, txd_mm, mannings_n=None):
    """Water film thickness above the texture (mm) from an empirical model.

    See the module docstring for the formulas, their units and sources.

    Parameters
    ----------
    model : {"gallaway", "rrl", "pavdrn"}
        Which published model.
    length_m : float or array_like, keyword-only
        Flow-path (drainage) length L (m), >= 0.
    slope : float or array_like, keyword-only
        Flow-path slope S (m/m, a fraction — 0.02 for 2 %), > 0.
    intensity_mm_h : float or array_like, keyword-only
        Rain intensity I (mm/h), >= 0.
    txd_mm : float or array_like, keyword-only
        Texture depth (mm), >= 0 (MTD for PAVDRN; not used by "rrl").
    mannings_n : float or array_like, optional, keyword-only
        Manning roughness n (s·m^(−1/3)), > 0; required by "pavdrn".

    Returns
    -------
    ndarray or float
        WFT (mm), >= 0, broadcast shape of the inputs; NaN where an input is NaN.

    Raises
    ------
    InvalidArgumentError
        Unknown model, a value out of range, or ``mannings_n`` missing for "pavdrn".
    """
    if model not in EMPIRICAL_WFT_MODELS:
        raise InvalidArgumentError(
            f"model must be one of {', '.join(repr(m) for m in EMPIRICAL_WFT_MODELS)}, got "
            f"{model!r}; pick one of those empirical WFT models")
    length = check_range("length_m", length_m, lower=0.0, allow_nan=True,
                          hint="flow-path length in metres")
    slope_arr = check_range("slope", slope, lower=0.0, lower_inclusive=False, allow_nan=True,
                             hint="flow-path slope as a fraction (0.02 = 2 %); bound it "
                                  "below by min_slope")
    intensity = check_range("intensity_mm_h", intensity_mm_h, lower=0.0, allow_nan=True,
                             hint="rain intensity in mm/h")
    txd = check_range("txd_mm", txd_mm, lower=0.0, allow_nan=True,
                       hint="texture depth in mm (ETD = 0.2 + 0.8·MPD)")

    if model == "gallaway":
        txd_in = units.mm_to_in(txd)
        depth_in = (GALLAWAY_COEFFICIENT_US * txd_in ** 0.11 * units.m_to_ft(length) ** 0.43
                    * units.mm_h_to_in_h(intensity) ** 0.59 * slope_arr ** -0.42)
        wft = units.in_to_mm(depth_in - txd_in)
    elif model == "rrl":
        wft = RRL_COEFFICIENT * (length * intensity) ** 0.47 * slope_arr ** -0.2
        wft = wft + 0.0 * txd  # broadcast / NaN propagation only
    else:
        if mannings_n is None:
            raise InvalidArgumentError(
                "mannings_n is required for model 'pavdrn'; pass the surface's Manning n "
                "(e.g. 0.015 dense asphalt, FDOT 0.031-0.036)")
        n = check_range("mannings_n", mannings_n, lower=0.0, lower_inclusive=False,
                         allow_nan=True, hint="Manning n of the pavement, e.g. 0.015")
        wft = (n * length * intensity / (PAVDRN_CONSTANT * np.sqrt(slope_arr))) ** 0.6 - txd
    wft = np.where(np.isnan(wft), np.nan, np.maximum(wft, 0.0))
    if wft.ndim == 0:
        return float(wft)
    return wft
