"""Effective tire–pavement friction at the operating condition (DESIGN §5).

The seed defines effective friction as the *maximum* ratio of tractive force to normal
load at the operating condition: the peak a rolling tire (and an ABS-braked car) can
use, not the locked-wheel skid number.  Two routes:

1. :func:`effective_friction` — a closed-form default with three mechanisms, kept
   apart (:data:`MECHANISMS`, :func:`friction_mechanism`):

   * ``"dry"`` (0) — not raining: ``mu = eta · mu_dry``, independent of speed (the
     IFI speed gradient describes water being expelled from the contact; dry peak
     friction changes only a few percent between 40 and 120 km/h, inside the
     uncertainty of a per-surface default).
   * ``"wet_grip"`` (1) — raining, film above the texture at most ``wet_grip_max_mm``
     (default 0.5 mm, the seed's wet-grip range "very small WFT (up to 0.5 mm)"): the
     **peak** wet friction of a rolling tire, no lift::

         mu = eta · min(mu_dry, F(s* · V)),   F(S) = F60 · exp((60 − S) / Sp),
         Sp = 14.2 + 89.7 · MPD

     F is the PIARC International Friction Index curve (Wambold et al. 1995, PIARC
     report 01.04.T; ASTM E1960), S the slip speed (km/h), MPD in mm.  The peak of
     the friction–slip curve of a braked tire lies at the *critical slip*, 10–20 % of
     the vehicle speed for passenger tires (Hall et al. 2009, NCHRP Web-Only Document
     108, "Guide for Pavement Friction", ch. 2; Henry 2000, NCHRP Synthesis 291), and
     ABS holds the wheels near it; s* = ``peak_slip_ratio`` defaults to 0.15, the
     middle of that range.  Evaluated at S = V (``peak_slip_ratio=1``, or
     :func:`ifi_friction` at the vehicle speed) the same curve is the locked-wheel
     skid value, which is what this function returned before issue 8.
   * ``"film"`` (2) — raining, film thicker than ``wet_grip_max_mm``: hydroplaning;
     the film's hydrodynamic lift grows with V² and carries the whole load at V_p::

         mu = eta · min(mu_dry, F(s* · V)) · max(0, 1 − (V / V_p)²)

     This lift closure is the project's documented default (DESIGN §5), not a
     published law.  **V_p is taken as the speed of full loss of contact** (mu = 0
     there).  The NASA/Horne speeds (``"nasa"``, ``"horne_far"``) are full dynamic
     hydroplaning speeds, so for them this reading is the published one; Gallaway's
     and PAVDRN's speeds are defined at 10 % wheel spin-down, i.e. the *onset* of
     hydroplaning (Gallaway et al. 1979 report that control deteriorates gradually
     over about 20 mph above it), so with those models the closure removes the
     friction earlier than full loss would — it is conservative.

   The old locked-wheel value stays available as :func:`ifi_friction` evaluated at
   the vehicle speed; the peak on its own as :func:`wet_peak_friction`.

2. :class:`FrictionTable` — mu_x, mu_y tabulated against speed and WFT (tests or FSI
   simulations, as in the seed), interpolated bilinearly; asking outside the table
   raises :class:`~hydrorisk_gis.errors.OutOfTableRangeError`.  This is how a fleet
   class names its own friction.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import ConfigError, DataFileError, InvalidArgumentError, OutOfTableRangeError, check_range

__all__ = ["effective_friction", "wet_peak_friction", "friction_mechanism", "MECHANISMS",
           "ifi_speed_constant_kmh", "ifi_friction", "FrictionTable",
           "PEAK_SLIP_RATIO", "WET_GRIP_MAX_MM"]

#: Friction mechanisms (DESIGN §5), index = integer code used in rasters and tables:
#: 0 dry, 1 wet grip (no lift), 2 film (hydroplaning, lift applies).  -1 = no data.
MECHANISMS = ("dry", "wet_grip", "film")

#: Default peak slip ratio s* (slip speed / vehicle speed at peak friction): the middle
#: of the 10–20 % critical slip of passenger tires (Hall et al. 2009, NCHRP Web-Only
#: Document 108, ch. 2; Henry 2000, NCHRP Synthesis 291).
PEAK_SLIP_RATIO = 0.15

#: Default largest film above the texture (mm) that is still wet grip: the seed's
#: "very small WFT (up to 0.5 mm)".
WET_GRIP_MAX_MM = 0.5


def ifi_speed_constant_kmh(mpd_mm):
    """IFI speed constant Sp = 14.2 + 89.7 · MPD (km/h; MPD in mm), ASTM E1960 / PIARC."""
    mpd = check_range("mpd_mm", mpd_mm, lower=0.0, allow_nan=True,
                       hint="mean profile depth (ISO 13473-1) in mm, e.g. 0.5-1.5")
    return 14.2 + 89.7 * mpd


def ifi_friction(speed_kmh, *, f60, mpd_mm):
    """Wet friction at slip speed S from the IFI: F(S) = F60 · exp((60 − S)/Sp).

    Source: PIARC International Experiment (Wambold et al. 1995); ASTM E1960.
    Evaluated at the vehicle speed (S = V) this is the **locked-wheel skid value**
    (ASTM E274-type measurement); at the peak slip speed S = s*·V it is the peak
    friction of a rolling tire (:func:`wet_peak_friction`).

    Parameters
    ----------
    speed_kmh : array_like
        Slip speed (km/h), >= 0.
    f60 : array_like, keyword-only
        IFI friction number F60 (-), >= 0.
    mpd_mm : array_like, keyword-only
        Mean profile depth (mm), >= 0.
    """
    speed = check_range("speed_kmh", speed_kmh, lower=0.0, allow_nan=True,
                         hint="vehicle speed in km/h")
    f60 = check_range("f60", f60, lower=0.0, allow_nan=True,
                       hint="IFI friction number F60, typically 0.1-0.5")
    sp = ifi_speed_constant_kmh(mpd_mm)
    return f60 * np.exp((60.0 - speed) / sp)


def _check_slip(peak_slip_ratio):
    return check_range("peak_slip_ratio", peak_slip_ratio, lower=0.0, lower_inclusive=False,
                        upper=1.0, hint="slip speed / vehicle speed at peak friction, "
                        "0.1-0.2 for passenger tires (default 0.15); 1 = locked wheel")


def _check_wet_grip_max(wet_grip_max_mm):
    return check_range("wet_grip_max_mm", wet_grip_max_mm, lower=0.0,
                        hint="largest film above the texture (mm) treated as wet grip, "
                        "default 0.5 (the seed's wet-grip range)")


def _scalar_or_array(value):
    return float(value) if np.ndim(value) == 0 else value


def wet_peak_friction(speed_kmh, *, f60, mpd_mm, mu_dry, peak_slip_ratio=PEAK_SLIP_RATIO):
    """Peak wet friction of a rolling tire: min(mu_dry, F60 · exp((60 − s*·V)/Sp)).

    The IFI curve (PIARC; ASTM E1960) evaluated at the peak slip speed s*·V, capped
    at the dry friction (a wet road never grips better than the dry one).  No film
    lift: this is the wet-grip mechanism of :func:`effective_friction`.

    Parameters
    ----------
    speed_kmh : float or array_like
        Vehicle speed V (km/h), >= 0.
    f60 : float or array_like, keyword-only
        IFI friction number F60 (-), >= 0.
    mpd_mm : float or array_like, keyword-only
        Mean profile depth (mm), >= 0.
    mu_dry : float or array_like, keyword-only
        Dry friction (-), >= 0: the cap.
    peak_slip_ratio : float or array_like, keyword-only
        s*, slip speed / vehicle speed at the friction peak, in (0, 1]; default 0.15
        (critical slip 10–20 %, Hall et al. 2009, NCHRP Web-Only Document 108).
        1 gives the locked-wheel value (still capped at ``mu_dry``).

    Returns
    -------
    ndarray or float
        Peak wet friction (-), broadcast shape of the inputs.
    """
    speed = check_range("speed_kmh", speed_kmh, lower=0.0, allow_nan=True,
                         hint="vehicle speed in km/h")
    mu_dry = check_range("mu_dry", mu_dry, lower=0.0, allow_nan=True,
                          hint="dry friction, typically 0.7-0.9")
    slip = _check_slip(peak_slip_ratio)
    mu = np.minimum(mu_dry, ifi_friction(slip * speed, f60=f60, mpd_mm=mpd_mm))
    return _scalar_or_array(mu)


def friction_mechanism(wft_mm, *, raining, wet_grip_max_mm=WET_GRIP_MAX_MM):
    """Mechanism code per cell: 0 dry, 1 wet grip, 2 film (:data:`MECHANISMS`); −1 no data.

    0 where not raining; 1 where raining and ``wft_mm <= wet_grip_max_mm``; 2 where
    raining and ``wft_mm > wet_grip_max_mm``; −1 where ``wft_mm`` is NaN.  The seed
    tells hydroplaning (lift of the film) apart from wet grip, "the effect of wetness
    for very small WFT (up to 0.5 mm)".

    Parameters
    ----------
    wft_mm : float or array_like
        Water film thickness above the texture (mm), >= 0 or NaN.
    raining : bool or array_like of bool, keyword-only
        Whether the surface is wet (a rain class) — broadcast against ``wft_mm``.
    wet_grip_max_mm : float, keyword-only
        Largest film (mm) that is still wet grip, >= 0; default 0.5.

    Returns
    -------
    ndarray of int8, or int
        The codes, broadcast shape of the inputs (a Python int for scalar inputs).
    """
    wft = check_range("wft_mm", wft_mm, lower=0.0, allow_nan=True,
                       hint="water film thickness above the texture in mm (0 = no film)")
    limit = _check_wet_grip_max(wet_grip_max_mm)
    wet = np.asarray(raining, dtype=bool)
    with np.errstate(invalid="ignore"):
        code = np.where(wet, np.where(wft > limit, 2, 1), 0)
    code = np.where(np.isnan(wft), -1, code).astype(np.int8)
    if code.ndim == 0:
        return int(code)
    return code


def effective_friction(speed_kmh, wft_mm, *, f60, mpd_mm, mu_dry, v_p_kmh, eta=1.0,
                       surface_wet=False, peak_slip_ratio=PEAK_SLIP_RATIO,
                       wet_grip_max_mm=WET_GRIP_MAX_MM):
    """Effective (peak) friction mu at speed V and water film thickness W (DESIGN §5).

    Mechanism by :func:`friction_mechanism` with ``raining = surface_wet or W > 0``:

    * dry: ``mu = eta · mu_dry``;
    * wet grip (W <= ``wet_grip_max_mm``): ``mu = eta · min(mu_dry, F(s*·V))``, no lift;
    * film (W > ``wet_grip_max_mm``): ``mu = eta · min(mu_dry, F(s*·V)) · max(0, 1 − (V/V_p)²)``;

    with F(S) = F60 · exp((60 − S)/Sp), Sp = 14.2 + 89.7 · MPD (PIARC IFI, ASTM E1960)
    and s* = ``peak_slip_ratio``.  V_p is read as the speed of full loss of contact
    (conservative for the 10 %-spin-down models; module docstring).  For the
    locked-wheel value use :func:`ifi_friction` at the vehicle speed.

    Parameters
    ----------
    speed_kmh : float or array_like
        Vehicle speed (km/h), >= 0.
    wft_mm : float or array_like
        Water film thickness above the texture (mm), >= 0; 0 means no film.
    f60 : float or array_like, keyword-only
        IFI friction number F60 of the surface (-), >= 0.
    mpd_mm : float or array_like, keyword-only
        Mean profile depth (mm), >= 0.
    mu_dry : float or array_like, keyword-only
        Dry-pavement friction (-), >= 0 (default per surface type in the config); also
        the cap of the wet friction.
    v_p_kmh : float or array_like, keyword-only
        Hydroplaning speed (km/h), > 0 (``inf`` = no lift loss), e.g. from
        :func:`hydroplaning_speed`; used only where the mechanism is ``"film"``.
    eta : float or array_like, keyword-only
        Vehicle factor (brake proportioning, understeer), >= 0; default 1.
    surface_wet : bool or array_like of bool, keyword-only
        The surface is wet (a rain class) even where W = 0 (water within the texture):
        wet grip instead of dry.  Default False (W = 0 is then dry pavement).
    peak_slip_ratio : float or array_like, keyword-only
        s*, slip speed / vehicle speed at peak friction, in (0, 1]; default 0.15
        (:data:`PEAK_SLIP_RATIO`; 10–20 % critical slip, Hall et al. 2009).
    wet_grip_max_mm : float, keyword-only
        Largest film (mm) treated as wet grip (no lift), >= 0; default 0.5 (seed).

    Returns
    -------
    ndarray or float
        Effective friction (-), broadcast shape of the inputs.
    """
    speed = check_range("speed_kmh", speed_kmh, lower=0.0, allow_nan=True,
                         hint="vehicle speed in km/h")
    wft = check_range("wft_mm", wft_mm, lower=0.0, allow_nan=True,
                       hint="water film thickness above the texture in mm (0 = no film)")
    mu_dry = check_range("mu_dry", mu_dry, lower=0.0, allow_nan=True,
                          hint="dry friction, typically 0.7-0.9")
    v_p = check_range("v_p_kmh", v_p_kmh, lower=0.0, lower_inclusive=False, upper=np.inf,
                       allow_nan=True, hint="hydroplaning speed in km/h (inf for none)")
    eta = check_range("eta", eta, lower=0.0, hint="vehicle factor, 1 = tire friction as is")
    with np.errstate(invalid="ignore"):
        raining = np.asarray(surface_wet, dtype=bool) | (wft > 0)
    mechanism = friction_mechanism(wft, raining=raining, wet_grip_max_mm=wet_grip_max_mm)
    wet_peak = np.asarray(wet_peak_friction(speed, f60=f60, mpd_mm=mpd_mm, mu_dry=mu_dry,
                                            peak_slip_ratio=peak_slip_ratio), dtype=float)
    lift = np.maximum(0.0, 1.0 - (speed / v_p) ** 2)
    mu = np.where(mechanism == 2, wet_peak * lift, np.where(mechanism == 1, wet_peak, mu_dry))
    mu = eta * mu
    mu = np.where(np.isnan(wft), np.nan, mu)
    return _scalar_or_array(mu)


class FrictionTable:
    """Effective friction mu_x, mu_y tabulated against speed and water film thickness.

    Bilinear interpolation on the rectangular (speed, WFT) grid (DESIGN §5, "a fleet
    class may name a table mu_x, mu_y (speed, WFT) from tests or FSI simulations").
    Asking outside the grid raises :class:`OutOfTableRangeError` (no extrapolation);
    NaN queries give NaN.

    Parameters
    ----------
    speeds_kmh : array_like, shape (S,)
        Strictly increasing speeds (km/h), S >= 2.
    wfts_mm : array_like, shape (N,)
        Strictly increasing water film thicknesses (mm), N >= 2.
    mu_x, mu_y : array_like, shape (S, N)
        Friction along the braking and lateral axes (-), >= 0.
    name : str, optional, keyword-only
        Label used in messages (e.g. the CSV path).
    """

    def __init__(self, speeds_kmh, wfts_mm, mu_x, mu_y, *, name="friction table"):
        self.name = str(name)
        self.speeds_kmh = self._axis("speeds_kmh", speeds_kmh)
        self.wfts_mm = self._axis("wfts_mm", wfts_mm)
        shape = (self.speeds_kmh.size, self.wfts_mm.size)
        self.mu_x_table = self._values("mu_x", mu_x, shape)
        self.mu_y_table = self._values("mu_y", mu_y, shape)

    def _axis(self, label, values):
        arr = check_range(label, values, hint=f"{self.name}: give finite grid values")
        if arr.ndim != 1 or arr.size < 2:
            raise InvalidArgumentError(
                f"{self.name}: {label} must be a 1-D list of at least 2 values, got shape "
                f"{arr.shape}; tabulate at least two {label.split('_')[0]}")
        if np.any(np.diff(arr) <= 0):
            k = int(np.flatnonzero(np.diff(arr) <= 0)[0])
            raise InvalidArgumentError(
                f"{self.name}: {label} must be strictly increasing, but value {float(arr[k + 1])!r} "
                f"follows {float(arr[k])!r}; sort the grid and remove duplicates")
        return arr

    def _values(self, label, values, shape):
        arr = check_range(label, values, lower=0.0,
                           hint=f"{self.name}: friction values must be finite and >= 0")
        if arr.shape != shape:
            raise InvalidArgumentError(
                f"{self.name}: {label} must have shape (len(speeds_kmh), len(wfts_mm)) = "
                f"{shape}, got {arr.shape}")
        return arr

    # --- evaluation -------------------------------------------------------------------
    def _interpolate(self, table, speed_kmh, wft_mm):
        speed = np.asarray(speed_kmh, dtype=float)
        wft = np.asarray(wft_mm, dtype=float)
        speed, wft = np.broadcast_arrays(speed, wft)
        s_lo, s_hi = float(self.speeds_kmh[0]), float(self.speeds_kmh[-1])
        w_lo, w_hi = float(self.wfts_mm[0]), float(self.wfts_mm[-1])
        with np.errstate(invalid="ignore"):
            bad_speed = (speed < s_lo) | (speed > s_hi) | np.isinf(speed)
            bad_wft = (wft < w_lo) | (wft > w_hi) | np.isinf(wft)
        if np.any(bad_speed):
            value = float(speed[bad_speed].flat[0])
            raise OutOfTableRangeError(
                f"speed_kmh = {value!r} is outside {self.name}'s speed range "
                f"[{s_lo!r}, {s_hi!r}] km/h; extend the table or clip the operating speed")
        if np.any(bad_wft):
            value = float(wft[bad_wft].flat[0])
            raise OutOfTableRangeError(
                f"wft_mm = {value!r} is outside {self.name}'s WFT range "
                f"[{w_lo!r}, {w_hi!r}] mm; extend the table (e.g. add rows at the largest "
                f"film thickness) or cap the WFT classes")
        nan = np.isnan(speed) | np.isnan(wft)
        s = np.where(nan, s_lo, speed)
        w = np.where(nan, w_lo, wft)
        i = np.clip(np.searchsorted(self.speeds_kmh, s, side="right") - 1, 0,
                    self.speeds_kmh.size - 2)
        j = np.clip(np.searchsorted(self.wfts_mm, w, side="right") - 1, 0,
                    self.wfts_mm.size - 2)
        s0, s1 = self.speeds_kmh[i], self.speeds_kmh[i + 1]
        w0, w1 = self.wfts_mm[j], self.wfts_mm[j + 1]
        ts = (s - s0) / (s1 - s0)
        tw = (w - w0) / (w1 - w0)
        value = ((1 - ts) * (1 - tw) * table[i, j] + ts * (1 - tw) * table[i + 1, j]
                 + (1 - ts) * tw * table[i, j + 1] + ts * tw * table[i + 1, j + 1])
        value = np.where(nan, np.nan, value)
        if value.ndim == 0:
            return float(value)
        return value

    def mu_x(self, speed_kmh, wft_mm):
        """Braking-axis friction mu_x at (speed_kmh, wft_mm), bilinear; arrays broadcast."""
        return self._interpolate(self.mu_x_table, speed_kmh, wft_mm)

    def mu_y(self, speed_kmh, wft_mm):
        """Lateral-axis friction mu_y at (speed_kmh, wft_mm), bilinear; arrays broadcast."""
        return self._interpolate(self.mu_y_table, speed_kmh, wft_mm)

    def evaluate(self, speed_kmh, wft_mm):
        """Both axes: ``(mu_x, mu_y)`` at (speed_kmh, wft_mm)."""
        return self.mu_x(speed_kmh, wft_mm), self.mu_y(speed_kmh, wft_mm)

    def __repr__(self):
        return (f"FrictionTable({self.name!r}, speeds {self.speeds_kmh[0]}–"
                f"{self.speeds_kmh[-1]} km/h × {self.speeds_kmh.size}, WFT "
                f"{self.wfts_mm[0]}–{self.wfts_mm[-1]} mm × {self.wfts_mm.size})")

    # --- construction from a file ----------------------------------------------------
    COLUMNS = ("speed_kmh", "wft_mm", "mu_x", "mu_y")

    @classmethod
    def from_csv(cls, path):
        """Read a long-format CSV with columns ``speed_kmh, wft_mm, mu_x, mu_y``.

        One row per (speed, WFT) grid point; every combination of the distinct
        speeds and WFTs must appear exactly once.  Extra columns are ignored.

        Raises
        ------
        DataFileError
            The file is missing or unreadable.
        ConfigError
            A column is missing, a value is not a number (row and column named), a
            grid point is duplicated or missing, or a friction value is negative.
        """
        path = Path(path)
        try:
            with path.open(newline="", encoding="utf-8-sig") as handle:
                reader = csv.DictReader(handle)
                header = [h.strip() for h in (reader.fieldnames or [])]
                missing = [c for c in cls.COLUMNS if c not in header]
                if missing:
                    raise ConfigError(
                        f"{path}: friction table lacks column(s) {', '.join(missing)} "
                        f"(found {', '.join(header) or 'no header'}); the header must be "
                        f"{','.join(cls.COLUMNS)}")
                rows = []
                for line_no, raw in enumerate(reader, start=2):
                    row = {k.strip(): v for k, v in raw.items() if k is not None}
                    if all((row.get(c) or "").strip() == "" for c in cls.COLUMNS):
                        continue  # blank line
                    values = []
                    for column in cls.COLUMNS:
                        text = (row.get(column) or "").strip()
                        try:
                            value = float(text)
                        except ValueError:
                            raise ConfigError(
                                f"{path}, line {line_no}, column {column}: {text!r} is not "
                                f"a number; write a decimal number") from None
                        if not np.isfinite(value):
                            raise ConfigError(
                                f"{path}, line {line_no}, column {column}: {text!r} is not "
                                f"finite; write a finite number")
                        values.append(value)
                    if values[2] < 0 or values[3] < 0:
                        raise ConfigError(
                            f"{path}, line {line_no}: friction must be >= 0, got mu_x = "
                            f"{values[2]!r}, mu_y = {values[3]!r}")
                    rows.append((line_no, *values))
        except OSError as exc:
            raise DataFileError(
                f"cannot read friction table {path}: {exc.strerror or exc}; check the path "
                f"named by the fleet class") from None
        except UnicodeDecodeError:
            raise DataFileError(f"{path} is not a UTF-8 text CSV file; save the friction "
                                f"table as CSV") from None
        if not rows:
            raise ConfigError(f"{path}: friction table has no data rows; add rows "
                              f"{','.join(cls.COLUMNS)}")
        data = np.array([r[1:] for r in rows], dtype=float)
        speeds = np.unique(data[:, 0])
        wfts = np.unique(data[:, 1])
        grid_x = np.full((speeds.size, wfts.size), np.nan)
        grid_y = np.full((speeds.size, wfts.size), np.nan)
        seen = {}
        for (line_no, speed, wft, mux, muy) in rows:
            i = int(np.searchsorted(speeds, speed))
            j = int(np.searchsorted(wfts, wft))
            if (i, j) in seen:
                raise ConfigError(
                    f"{path}, line {line_no}: grid point speed_kmh = {speed!r}, wft_mm = "
                    f"{wft!r} repeats line {seen[(i, j)]}; keep one row per grid point")
            seen[(i, j)] = line_no
            grid_x[i, j] = mux
            grid_y[i, j] = muy
        if np.isnan(grid_x).any():
            i, j = (int(v) for v in np.argwhere(np.isnan(grid_x))[0])
            raise ConfigError(
                f"{path}: friction table is not a full grid: no row for speed_kmh = "
                f"{float(speeds[i])!r}, wft_mm = {float(wfts[j])!r}; add it (every speed needs every WFT)")
        if speeds.size < 2 or wfts.size < 2:
            raise ConfigError(
                f"{path}: friction table needs at least 2 distinct speeds and 2 distinct "
                f"WFTs, got {speeds.size} and {wfts.size}; add grid rows")
        return cls(speeds, wfts, grid_x, grid_y, name=str(path))
