"""Unit conversions used by the physics kernels.

The empirical hydroplaning formulas (Gallaway 1979, PAVDRN, NASA) are published in
US customary units; the kernels evaluate them in those units and convert at the
boundary with the functions here.  All factors are exact by definition (inch =
25.4 mm, foot = 0.3048 m, mile = 1609.344 m, nautical mile = 1852 m, pound-force per
square inch = 6.894757293168 kPa, NIST SP 811), so round trips are exact up to
floating-point rounding.

Every function accepts scalars or numpy arrays and returns ``float`` / ``ndarray``.
"""

from __future__ import annotations

import numpy as np

#: millimetres per inch (exact).
MM_PER_IN = 25.4
#: metres per foot (exact).
M_PER_FT = 0.3048
#: kilometres per mile (exact).
KM_PER_MILE = 1.609344
#: kilometres per nautical mile (exact).
KM_PER_NMI = 1.852
#: kilopascals per psi (lbf/in², from lbf = 4.4482216152605 N).
KPA_PER_PSI = 6.894757293168
#: standard gravity, m/s² (exact, CGPM 1901).
STANDARD_GRAVITY_M_S2 = 9.80665
#: millimetres per hour in one metre per second.
MM_H_PER_M_S = 3.6e6


def _f(value):
    return np.asarray(value, dtype=float)


def mm_to_in(length_mm):
    """Millimetres to inches."""
    return _f(length_mm) / MM_PER_IN


def in_to_mm(length_in):
    """Inches to millimetres."""
    return _f(length_in) * MM_PER_IN


def m_to_ft(length_m):
    """Metres to feet."""
    return _f(length_m) / M_PER_FT


def ft_to_m(length_ft):
    """Feet to metres."""
    return _f(length_ft) * M_PER_FT


def kmh_to_mph(speed_kmh):
    """Kilometres per hour to miles per hour."""
    return _f(speed_kmh) / KM_PER_MILE


def mph_to_kmh(speed_mph):
    """Miles per hour to kilometres per hour."""
    return _f(speed_mph) * KM_PER_MILE


def knots_to_kmh(speed_knots):
    """Knots (nautical miles per hour) to kilometres per hour."""
    return _f(speed_knots) * KM_PER_NMI


def kmh_to_m_s(speed_kmh):
    """Kilometres per hour to metres per second."""
    return _f(speed_kmh) / 3.6


def kpa_to_psi(pressure_kpa):
    """Kilopascals to pounds-force per square inch."""
    return _f(pressure_kpa) / KPA_PER_PSI


def psi_to_kpa(pressure_psi):
    """Pounds-force per square inch to kilopascals."""
    return _f(pressure_psi) * KPA_PER_PSI


def mm_h_to_in_h(intensity_mm_h):
    """Rain intensity, millimetres per hour to inches per hour."""
    return _f(intensity_mm_h) / MM_PER_IN


def in_h_to_mm_h(intensity_in_h):
    """Rain intensity, inches per hour to millimetres per hour."""
    return _f(intensity_in_h) * MM_PER_IN


def mm_h_to_m_s(intensity_mm_h):
    """Rain intensity, millimetres per hour to metres per second (i = I / 3.6e6)."""
    return _f(intensity_mm_h) / MM_H_PER_M_S


def m_s_to_mm_h(intensity_m_s):
    """Rain intensity, metres per second to millimetres per hour."""
    return _f(intensity_m_s) * MM_H_PER_M_S


def mm_to_32nds_in(length_mm):
    """Millimetres to 32nds of an inch (the unit of tire tread depth in US practice)."""
    return _f(length_mm) * 32.0 / MM_PER_IN


def in32nds_to_mm(depth_32nds):
    """32nds of an inch to millimetres."""
    return _f(depth_32nds) * MM_PER_IN / 32.0
