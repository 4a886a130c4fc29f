"""Hydroplaning speed V_p of a tire as a function of water film thickness.

Three published models (DESIGN §5), each evaluated in the units its source uses and
converted at the boundary (inputs mm / kPa, output km/h):

``"gallaway"``
    Gallaway et al. (1979), FHWA-RD-79-31, US units::

        V_p [mph] = SD^0.04 · P^0.3 · (TD + 1)^0.06 · A
        A = max(10.409 / WD^0.06 + 3.507,  (28.952 / WD^0.06 − 7.817) · TXD^0.14)

    SD spin-down (%), P inflation pressure (psi), TD tread depth (1/32 in), WD water
    film thickness and TXD texture depth (in).  The "metric" versions in print are
    about 9 % high (DESIGN §5), hence the US-unit evaluation.

``"pavdrn"``
    PAVDRN (NCHRP 1-29; Anderson et al. 1998, NCHRP Web Doc 16), for PAVDRN's
    standard tire (24 psi, 3/32 in tread, 10 % spin-down)::

        WD >= 2.4 mm:  V_p [mph] = 3.09 · A          (A as above)
        WD <  2.4 mm:  V_p [mph] = 26.04 · WD^−0.259  (WD in in)

    3.09 = 10^0.04 · 24^0.3 · 4^0.06 is Gallaway's tire factor at the standard
    tire; the tire arguments are therefore validated but not used.  At 2.4 mm and
    TXD = 0.91 mm the two branches give 48.0 and 49.5 mph (DESIGN §5).

``"pavdrn_tire"``
    PAVDRN's two branches scaled from its standard tire to the actual tire by the
    ratio of Gallaway's tire factors, ``SD^0.04 · P^0.3 · (TD+1)^0.06 / 3.09``.  This
    is a project extension, not a published model: above 2.4 mm it *is* Gallaway's
    equation for that tire, and below it keeps PAVDRN's thin-film power law (which
    Gallaway's A, fitted on deeper films, extrapolates badly — it predicts lift at a
    0.1 mm film), so a fleet's pressure and tread still matter.  FDOT's guidance
    pairs Gallaway's film thickness with PAVDRN's speed, which matched Florida
    wet-weather crashes best (DESIGN §9).

``"nasa"``
    Horne & Dreher (1963), NASA TN D-2056, full dynamic hydroplaning::

        V_p [knots] = 9 · sqrt(p [psi])  (= 10.36 · sqrt(p) mph ≈ 6.35 · sqrt(p) km/h, kPa)

    (the onset variant 8.6·sqrt(p) knots is not used).

``"horne_far"``
    Horne's footprint-aspect-ratio form of the NASA equation for truck tires
    (Horne, Yager & Ivey 1986, "Recent studies to investigate effects of tire
    footprint aspect ratio on dynamic hydroplaning speed", ASTM STP 929; applied to
    heavy trucks by Ivey, Horne & Tonda 1986, TRR 1084, which found truck tires
    hydroplaning at 50–70 mph, unloaded tractor-semitrailers over-represented in
    wet-weather crashes)::

        V_p [knots] = 7.95 · sqrt(p [psi] · 1.4 / FAR)

    FAR = footprint width / footprint length.  A lightly loaded truck tire has a
    short, wide footprint (large FAR) and hydroplanes at a lower speed than the
    inflation pressure alone suggests.  Default FAR (``footprint_aspect_ratio=None``)
    = :data:`TRUCK_FOOTPRINT_ASPECT_RATIO` = 1.0, a loaded dual-position truck tire:
    an 11R22.5 at its rated single load (about 6,175 lb at 105 psi) has a contact
    area of load / pressure ≈ 59 in² over a tread about 8 in wide, i.e. a footprint
    7.4 in (rectangle) to 9.4 in (ellipse) long, FAR 0.85–1.1 (a project estimate, not
    a published footprint).  Give the class's FAR for unloaded trucks (≈ 2 and more).
    **Verification status:** the form and the constants 7.95 and 1.4 are those quoted
    for Horne's equation in the secondary literature; the printed STP 929 page could
    not be read here (the search tool found the TRR 1084 and SAE 950138 abstracts,
    which name Horne's footprint modification, but not the equation; a second search
    for issue 8's source check found Maleska et al. 2021, Vehicle System Dynamics 59(3),
    which applies "the empirical equation, developed by Horne" for truck tires to car
    tires, but again not its printed form).  The unit (knots, as for every NASA constant
    7.7, 8.6, 9) is likewise unverified: read as mph the same constants give V_p 13 %
    lower (x 0.869; 151.4 instead of 174.3 km/h at 690 kPa and FAR 1.0).  FAR as width /
    length is at least consistent with the finding the form was made for: a lightly
    loaded truck tire's short, wide footprint (large FAR) gives the lower V_p.

Minimum film for the NASA forms.  Horne & Dreher's speeds are for *full dynamic*
hydroplaning, which needs a fluid layer deeper than the tire's tread grooves can
drain (their tests: fluid depth exceeding the tread groove depth), and at least
about 2.5 mm (0.1 in) of standing water even for worn or smooth tires (the depth
FAA pilot guidance gives for dynamic hydroplaning; Gengenbach, as summarised in
Gallaway et al. 1979, saw no hydroplaning of treaded car tires below 0.08 in =
2 mm).  The NASA forms do not depend on the film otherwise.  Rule used here for
``"nasa"`` and ``"horne_far"``: V_p as above where the film above the texture is
deeper than ``max(tread_depth_mm, NASA_MIN_FILM_MM)``, V_p = inf (no dynamic
hydroplaning; the wet-grip friction still applies) where it is not.

For every model a film thickness <= 0 (no water above the texture) gives
``V_p = inf`` (no hydroplaning); NaN gives NaN.
"""

from __future__ import annotations

import numpy as np

from hydrorisk_gis.errors import InvalidArgumentError, check_range
from hydrorisk_gis.kernels import units

__all__ = ["hydroplaning_speed", "gallaway_a_factor", "HYDROPLANING_SPEED_MODELS",
           "TRUCK_FOOTPRINT_ASPECT_RATIO", "NASA_MIN_FILM_MM"]

HYDROPLANING_SPEED_MODELS = ("gallaway", "pavdrn", "pavdrn_tire", "nasa", "horne_far")

#: PAVDRN's standard-tire factor 10^0.04 · 24^0.3 · 4^0.06 as printed (NCHRP RRD 243).
PAVDRN_TIRE_FACTOR = 3.09
#: Film thickness (mm) at which PAVDRN switches from the power law to 3.09·A.
PAVDRN_SWITCH_WFT_MM = 2.4
#: NASA full dynamic hydroplaning coefficient, knots per sqrt(psi) (Horne & Dreher 1963).
NASA_KNOTS_PER_SQRT_PSI = 9.0
#: Horne's footprint-aspect-ratio form: knots per sqrt(psi) at FAR = 1.4 (Horne et al. 1986).
HORNE_KNOTS_PER_SQRT_PSI = 7.95
#: Reference footprint aspect ratio (width / length) of Horne's form.
HORNE_REFERENCE_FAR = 1.4
#: Default footprint aspect ratio (width / length) of a loaded truck tire (estimate, see above).
TRUCK_FOOTPRINT_ASPECT_RATIO = 1.0
#: Smallest film (mm) above the texture for which the NASA forms predict dynamic
#: hydroplaning, whatever the tread: 0.1 in (FAA pilot guidance; see the module docstring).
NASA_MIN_FILM_MM = 2.54


def gallaway_a_factor(wd_in, txd_in):
    """Gallaway's A factor (FHWA-RD-79-31), US units.

    ``A = max(10.409 / WD^0.06 + 3.507, (28.952 / WD^0.06 − 7.817) · TXD^0.14)``

    Parameters
    ----------
    wd_in : array_like
        Water film thickness above the texture (in), > 0.
    txd_in : array_like
        Texture depth (in), >= 0.
    """
    wd_in = np.asarray(wd_in, dtype=float)
    txd_in = np.asarray(txd_in, dtype=float)
    w06 = wd_in ** 0.06
    return np.maximum(10.409 / w06 + 3.507, (28.952 / w06 - 7.817) * txd_in ** 0.14)


def hydroplaning_speed(wft_mm, *, model, tire_pressure_kpa, tread_depth_mm, txd_mm,
                       spin_down_pct=10.0, footprint_aspect_ratio=None):
    """Hydroplaning speed V_p (km/h) for a water film thickness and a tire.

    See the module docstring for the models, their sources, units and ranges.

    Parameters
    ----------
    wft_mm : float or array_like
        Water film thickness above the top of the texture (mm).  <= 0 gives inf.
    model : {"gallaway", "pavdrn", "pavdrn_tire", "nasa", "horne_far"}, keyword-only
        Which published model (passenger tires: the first four; truck tires:
        "horne_far").
    tire_pressure_kpa : float or array_like, keyword-only
        Inflation pressure (kPa), > 0 (used by all but "pavdrn").
    tread_depth_mm : float or array_like, keyword-only
        Tread depth (mm), >= 0 (used by "gallaway", "pavdrn_tire" (1/32 in) and, as the
        smallest film they apply to, by "nasa" and "horne_far").
    txd_mm : float or array_like, keyword-only
        Pavement texture depth (mm), >= 0 (used by "gallaway" and "pavdrn"),
        e.g. :func:`texture_depth_mm` of the MPD.
    spin_down_pct : float or array_like, keyword-only
        Wheel spin-down defining hydroplaning onset (%), > 0; default 10 (Gallaway).
    footprint_aspect_ratio : float or array_like or None, keyword-only
        Footprint width / length (-), > 0, used by "horne_far" only (ignored by the
        other models); None = :data:`TRUCK_FOOTPRINT_ASPECT_RATIO` (1.0, loaded truck).

    Returns
    -------
    ndarray or float
        V_p (km/h), broadcast shape of the inputs.

    Raises
    ------
    InvalidArgumentError
        Unknown model, or a tire / texture parameter out of range.
    """
    if model not in HYDROPLANING_SPEED_MODELS:
        raise InvalidArgumentError(
            f"model must be one of {', '.join(repr(m) for m in HYDROPLANING_SPEED_MODELS)}, "
            f"got {model!r}; pick one of those hydroplaning-speed models")
    wft = check_range("wft_mm", wft_mm, allow_nan=True,
                       hint="water film thickness above the texture in mm")
    pressure = check_range("tire_pressure_kpa", tire_pressure_kpa, lower=0.0,
                            lower_inclusive=False,
                            hint="inflation pressure in kPa, e.g. 207 for a car (30 psi)")
    tread = check_range("tread_depth_mm", tread_depth_mm, lower=0.0,
                         hint="tread depth in mm, e.g. 1.6 for a bald tire, 8 new")
    txd = check_range("txd_mm", txd_mm, lower=0.0, allow_nan=True,
                       hint="texture depth in mm (ETD = 0.2 + 0.8·MPD)")
    spin = check_range("spin_down_pct", spin_down_pct, lower=0.0, lower_inclusive=False,
                        upper=100.0, hint="spin-down in percent, Gallaway used 10")
    if footprint_aspect_ratio is None:
        far = np.asarray(TRUCK_FOOTPRINT_ASPECT_RATIO)
    else:
        far = check_range("footprint_aspect_ratio", footprint_aspect_ratio, lower=0.0,
                           lower_inclusive=False, hint="footprint width / length, about 1 "
                           "for a loaded truck tire, 2 or more unloaded")

    wet = wft > 0
    wd_mm = np.where(wet, wft, 1.0)  # placeholder where dry, masked below
    wd_in = units.mm_to_in(wd_mm)
    txd_in = units.mm_to_in(txd)

    if model in ("gallaway", "pavdrn_tire"):
        tire_factor = (spin ** 0.04 * units.kpa_to_psi(pressure) ** 0.3
                       * (units.mm_to_32nds_in(tread) + 1.0) ** 0.06)
    if model == "gallaway":
        speed_mph = tire_factor * gallaway_a_factor(wd_in, txd_in)
    elif model in ("pavdrn", "pavdrn_tire"):
        speed_mph = np.where(wd_mm >= PAVDRN_SWITCH_WFT_MM,
                             PAVDRN_TIRE_FACTOR * gallaway_a_factor(wd_in, txd_in),
                             26.04 * wd_in ** -0.259)
        if model == "pavdrn_tire":
            speed_mph = speed_mph * (tire_factor / PAVDRN_TIRE_FACTOR)
        else:
            # tire arguments are PAVDRN's standard tire by construction; broadcast only
            speed_mph = speed_mph + 0.0 * (pressure + tread + spin)
    else:  # nasa, horne_far: full dynamic hydroplaning, no film dependence above the minimum
        psi = units.kpa_to_psi(pressure)
        if model == "nasa":
            speed_knots = NASA_KNOTS_PER_SQRT_PSI * np.sqrt(psi)
        else:
            speed_knots = HORNE_KNOTS_PER_SQRT_PSI * np.sqrt(psi * HORNE_REFERENCE_FAR / far)
        speed_mph = units.knots_to_kmh(speed_knots) / units.KM_PER_MILE
        speed_mph = speed_mph + 0.0 * (wd_in + txd_in + tread + spin)
        with np.errstate(invalid="ignore"):
            wet = wet & (wft > np.maximum(tread, NASA_MIN_FILM_MM))
    speed_kmh = units.mph_to_kmh(speed_mph)
    speed_kmh = np.where(wet, speed_kmh, np.inf)
    speed_kmh = np.where(np.isnan(wft), np.nan, speed_kmh)
    if speed_kmh.ndim == 0:
        return float(speed_kmh)
    return speed_kmh
