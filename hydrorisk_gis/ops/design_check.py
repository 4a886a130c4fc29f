"""The FDOT hydroplaning design check per road section, beside the project's H_R.

What a DOT drainage engineer would run on the same cross-sections, so that the
probabilistic H_R (seed Eq. 14) can be read against the go/no-go practice it
replaces.  The practice is FDOT's *Design Guidance: Hydroplaning Risk Analysis*
with the HP program (FDOT and University of South Florida, released May 2014):

1. the water film thickness from **Gallaway's equation** (FHWA-RD-79-31; here
   :func:`hydrorisk_gis.kernels.empirical_wft` ``"gallaway"``) along the flow path
   across the pavement, at a rainfall intensity;
2. the hydroplaning speed from the **PAVDRN** equations (NCHRP 1-29, Anderson et
   al. 1998; :func:`hydrorisk_gis.kernels.hydroplaning_speed` ``"pavdrn"``) at that
   film.  FDOT recommends this pair of the HP program's four film and three speed
   formulas as the best predictor of Florida's wet-weather crash data (the 2014
   guidance, citing TRB paper 14-5288, 2013, published as TRR 2457, 2014);
3. the hydroplaning speed compared with the speed drivers are expected to keep:
   hydroplaning is predicted where V_p < V.

Here the flow path is not drawn by hand: each pavement cell has the length and
mean slope of its longest upslope path from the 2-D routing (``routing.tif``
bands ``flowpath_length_m``, ``flowpath_mean_slope``; DESIGN §4.3), so a section's
thickest film is Gallaway's film at the downstream end of its longest path — the
cross-section check of the HP program, made on every 10 m section of every lane.

Parameters and their sources (what could and could not be verified)
--------------------------------------------------------------------
- Tire: PAVDRN's standard tire, **24 psi**, **3/32 in** (2.38 mm) tread (NCHRP
  Research Results Digest 243, 1999, states both as PAVDRN's assumptions; FDOT's
  guidance states PAVDRN's 24 psi; FDOT's HP presentation by Earp & Renna lists
  the ASTM E-524 standard tire at 24 psi, 4800 N wheel load, 3/32 in tread).
  Spin-down **10 %**: Gallaway's hydroplaning criterion (FHWA-RD-79-31), which
  PAVDRN's constant 3.09 = 10^0.04·24^0.3·4^0.06 contains (DESIGN §5; not checked
  against NCHRP Web Document 16 itself).  With ``vp_model="pavdrn"`` the tire
  enters only through that constant.
- Texture: FDOT's pavement table in the same guidance, mean texture depth (MTD)
  **PCC 0.91 mm, DGAC 0.91 mm, OGAC 1.5 mm** (:data:`FDOT_MTD_MM`); other surface
  types take the measured texture, ETD = 0.2 + 0.8·MPD (ASTM E1845).  FDOT's
  Manning n (0.031 / 0.0327 / 0.0355) belongs to PAVDRN's film equation, which this
  check does not use.
- Rainfall: FDOT's procedure (Step 1 of the 2014 guidance) evaluates rainfall
  events from 0 to 4 in/h; it does not fix one design storm in what could be read
  here.  The default design intensity is therefore the top of that range,
  **4 in/h = 101.6 mm/h** (:data:`FDOT_MAX_INTENSITY_MM_H`), and every
  section also gets the smallest intensity in (0, 4 in/h] at which it fails
  (``critical_intensity_mm_h``) — the crossing FDOT's sweep looks for.
- Speed: in the guidance the expected driver speed falls in rain: drivers keep
  their speed in light rain (0.01–0.24 in/h) and slow by 6–12 mph above 0.25 in/h
  (Florida Gulf Coast University driving-simulator and field study, 2012, as
  summarised there).  The check compares with the **design speed** (posted speed
  + an optional margin) by default, i.e. no slow-down (conservative);
  ``wet_speed_reduction_kmh`` (e.g. 9.7–19.3 km/h = 6–12 mph) applies FDOT's
  slow-down at ≥ 0.25 in/h.  The rest of the guidance's steps (how the reduction
  is tabulated by intensity, the acceptance rule) could not be read here and is
  not reproduced.

The film is Gallaway's on the routing's flow paths only: ruts and bird baths
(the routing's ``ponded_depth_m``), which the project's H_R sees, are not part of
FDOT's cross-section practice; ``include_ponding=True`` adds them as the
project's ``wft --solver gallaway`` does.  On a scanned surface the rut ridges are
local divides that restart the sheet flow, so the routing's paths across a lane
are shorter than the drawn design section's (on the demo, a median 2.3 m against
4.0 m) and Gallaway's film on them is thinner: the water the ruts gather is in the
contributing area and the ponding, which Gallaway's L does not see.

The whole grid is read at once (as the package stage does); the check is for a
corridor, not a state network.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.kernels import units
from hydrorisk_gis.kernels.empirical import empirical_wft
from hydrorisk_gis.kernels.operating import texture_depth_mm
from hydrorisk_gis.kernels.roughness import FDOT_MTD_MM  # FDOT (2014): mean texture depth (mm) by pavement
from hydrorisk_gis.kernels.tires import HYDROPLANING_SPEED_MODELS, hydroplaning_speed

log = logging.getLogger(__name__)

__all__ = ["FDOT_MTD_MM", "FDOT_TIRE", "FDOT_MAX_INTENSITY_MM_H", "FDOT_HEAVY_RAIN_MM_H",
           "section_design_check", "design_check"]

#: PAVDRN's standard tire (NCHRP RRD 243; FDOT 2014): 24 psi, 3/32 in tread; Gallaway's 10 % spin-down.
FDOT_TIRE = {"tire_pressure_kpa": units.psi_to_kpa(24.0), "tread_depth_mm": units.in32nds_to_mm(3.0),
             "spin_down_pct": 10.0}
#: Top of FDOT's analysis range of rainfall intensity, 4 in/h (mm/h).
FDOT_MAX_INTENSITY_MM_H = units.in_h_to_mm_h(4.0)
#: Intensity from which FDOT's guidance has drivers slow down, 0.25 in/h (mm/h).
FDOT_HEAVY_RAIN_MM_H = units.in_h_to_mm_h(0.25)
#: Step (mm/h) of the intensity scan before the bisection of ``critical_intensity_mm_h``.
SCAN_STEP_MM_H = 0.5
TEXTURES = ("fdot", "measured")


def _driver_speed_kmh(intensity_mm_h, design_speed_kmh, reduction_kmh):
    """Expected driver speed: the design speed, less the slow-down in heavy rain (FDOT 2014)."""
    heavy = np.asarray(intensity_mm_h) >= FDOT_HEAVY_RAIN_MM_H
    return np.asarray(design_speed_kmh, dtype=np.float64) - np.where(heavy, reduction_kmh, 0.0)


def section_design_check(segment_id_grid, *, flowpath_length_m, flowpath_mean_slope, speed_kmh, txd_mm,
                         intensity_mm_h=FDOT_MAX_INTENSITY_MM_H, design_speed_margin_kmh=0.0,
                         wet_speed_reduction_kmh=0.0, ponded_depth_m=None, vp_model="pavdrn",
                         tire=None, max_intensity_mm_h=None, extra_cells=None):
    """Gallaway film, PAVDRN speed and the flag per road section (arrays in, table out).

    Parameters
    ----------
    segment_id_grid : ndarray (H, W)
        Section id per cell (band ``segment_id`` of operating.tif; NaN or < 0 off the
        travel lanes).
    flowpath_length_m, flowpath_mean_slope : ndarray (H, W), keyword-only
        Longest upslope flow-path length L (m) and the mean slope along it (m/m) per
        cell (routing.tif).  Cells where either is NaN or the slope is not > 0 are
        left out of the section.
    speed_kmh : ndarray (H, W), keyword-only
        Posted (or mapped) speed per cell (km/h, band ``speed_kmh`` of operating.tif);
        the section's is the median over its cells.
    txd_mm : dict {segment_id: float} or float, keyword-only
        Texture depth (mm) of each section (FDOT MTD or ETD), one value per section
        as in FDOT's cross-section check; used by Gallaway and by PAVDRN's A factor.
    intensity_mm_h : float, keyword-only
        Design rainfall intensity (mm/h), > 0; default 4 in/h (see module docstring).
    design_speed_margin_kmh : float, keyword-only
        Added to the posted speed to give the design speed (km/h), >= 0.
    wet_speed_reduction_kmh : float, keyword-only
        Drivers' slow-down at >= 0.25 in/h (km/h), >= 0; FDOT's range is 6-12 mph.
        0 compares V_p with the design speed itself.
    ponded_depth_m : ndarray (H, W), optional, keyword-only
        Depression depth of the filled surface (routing.tif); added to the film when
        given (not FDOT practice; see module docstring).
    vp_model : str, keyword-only
        Hydroplaning-speed model of :func:`hydroplaning_speed`; FDOT's is "pavdrn".
    tire : dict, optional, keyword-only
        ``tire_pressure_kpa``, ``tread_depth_mm``, ``spin_down_pct``; default
        :data:`FDOT_TIRE`.
    max_intensity_mm_h : float, optional, keyword-only
        Top of the range searched for ``critical_intensity_mm_h`` (mm/h); default the
        larger of 4 in/h and *intensity_mm_h*.
    extra_cells : dict name -> ndarray (H, W), optional, keyword-only
        Per-cell values summarised as ``<name>_mean``, ``<name>_max``, ``<name>_p95``
        over the same cells (the project's H_R bands, for the side-by-side table).

    Returns
    -------
    pandas.DataFrame
        One row per section with cells, sorted by ``segment_id``: ``n_cells``,
        ``txd_mm``, ``wft_max_mm`` / ``wft_p95_mm`` (Gallaway film above the texture
        at *intensity_mm_h*, max and linear 95th percentile over the section),
        ``flowpath_length_at_max_m`` / ``flowpath_slope_at_max`` (L and S of the
        thickest-film cell), ``vp_max_film_kmh`` / ``vp_p95_film_kmh`` (V_p at those
        films; inf where the film is 0), ``posted_speed_kmh``, ``design_speed_kmh``,
        ``driver_speed_kmh`` (the speed compared with), ``margin_kmh`` = V_p(max film)
        − driver speed and ``margin_p95_kmh``, ``flag`` (``margin_kmh`` < 0: FDOT's
        practice predicts hydroplaning), ``flag_p95``, ``critical_intensity_mm_h``
        (smallest intensity in (0, max_intensity_mm_h] at which the max-film check
        fails, to 1e-6 mm/h; 0 where it fails at any rain, i.e. standing water with
        *ponded_depth_m*; NaN where it passes over the whole range) and the
        *extra_cells* summaries.

    Raises
    ------
    InvalidArgumentError
        A parameter out of range, arrays of different shapes, or no section cells.
    """
    seg = np.asarray(segment_id_grid, dtype=np.float64)
    shape = seg.shape
    length = np.asarray(flowpath_length_m, dtype=np.float64)
    slope = np.asarray(flowpath_mean_slope, dtype=np.float64)
    speed = np.asarray(speed_kmh, dtype=np.float64)
    ponded = None if ponded_depth_m is None else np.asarray(ponded_depth_m, dtype=np.float64)
    extra_cells = dict(extra_cells or {})
    for name, arr in [("flowpath_length_m", length), ("flowpath_mean_slope", slope), ("speed_kmh", speed),
                      ("ponded_depth_m", ponded)] + [(f"extra_cells['{k}']", v) for k, v in extra_cells.items()]:
        if arr is not None and np.shape(arr) != shape:
            raise InvalidArgumentError(f"{name} has shape {np.shape(arr)} but segment_id_grid has shape {shape}; "
                                       "all inputs must be on the working grid")
    if not (np.isfinite(intensity_mm_h) and intensity_mm_h > 0):
        raise InvalidArgumentError(f"intensity_mm_h must be > 0 mm/h, got {intensity_mm_h!r}; "
                                   f"FDOT analyses 0-4 in/h (0-{FDOT_MAX_INTENSITY_MM_H:.1f} mm/h)")
    for name, value in (("design_speed_margin_kmh", design_speed_margin_kmh),
                        ("wet_speed_reduction_kmh", wet_speed_reduction_kmh)):
        if not (np.isfinite(value) and value >= 0):
            raise InvalidArgumentError(f"{name} must be >= 0 km/h, got {value!r}")
    if vp_model not in HYDROPLANING_SPEED_MODELS:
        raise InvalidArgumentError(f"vp_model must be one of {', '.join(HYDROPLANING_SPEED_MODELS)}, got "
                                   f"{vp_model!r}; FDOT's practice is 'pavdrn'")
    tire = dict(FDOT_TIRE, **(tire or {}))
    top = max(FDOT_MAX_INTENSITY_MM_H, float(intensity_mm_h)) if max_intensity_mm_h is None \
        else float(max_intensity_mm_h)
    if not (np.isfinite(top) and top > 0):
        raise InvalidArgumentError(f"max_intensity_mm_h must be > 0 mm/h, got {max_intensity_mm_h!r}")

    inside = np.isfinite(seg) & (seg >= 0) & np.isfinite(length) & np.isfinite(slope) & (slope > 0)
    if not inside.any():
        raise InvalidArgumentError("no section cell has a flow-path length and slope; check that segment_id "
                                   "(operating.tif) and routing.tif cover the same pavement")
    ids = seg[inside].astype(np.int64)
    order = np.argsort(ids, kind="stable")
    ids = ids[order]
    cell = {"length": length[inside][order], "slope": slope[inside][order], "speed": speed[inside][order],
            "ponded_mm": (np.zeros(ids.size) if ponded is None
                          else 1000.0 * np.nan_to_num(ponded[inside][order], nan=0.0))}
    sections, starts, counts = np.unique(ids, return_index=True, return_counts=True)
    n_sec = sections.size
    sec_of_cell = np.repeat(np.arange(n_sec), counts)

    if np.isscalar(txd_mm):
        txd_sec = np.full(n_sec, float(txd_mm))
    else:
        missing = [int(s) for s in sections if int(s) not in txd_mm]
        if missing:
            raise InvalidArgumentError(f"txd_mm has no texture depth for section(s) {missing[:5]}; give one per "
                                       "section that has cells")
        txd_sec = np.array([float(txd_mm[int(s)]) for s in sections])
    if not np.all(np.isfinite(txd_sec) & (txd_sec >= 0)):
        raise InvalidArgumentError("txd_mm must be >= 0 mm for every section; give the MTD (FDOT table) or the "
                                   "measured ETD = 0.2 + 0.8 MPD")
    txd_cell = txd_sec[sec_of_cell]

    def film(intensity_cell, which=slice(None)):
        wft = empirical_wft("gallaway", length_m=cell["length"][which], slope=cell["slope"][which],
                            intensity_mm_h=intensity_cell, txd_mm=txd_cell[which])
        return np.asarray(wft, dtype=np.float64) + cell["ponded_mm"][which]

    def speed_at(wft_mm, txd):
        return np.asarray(hydroplaning_speed(wft_mm, model=vp_model, txd_mm=txd, **tire), dtype=np.float64)

    wft = film(np.full(ids.size, float(intensity_mm_h)))
    wft_max = np.maximum.reduceat(wft, starts)
    first_max = _first_max_per_section(wft, wft_max, sec_of_cell, n_sec)
    frame = pd.DataFrame({"segment_id": sections, "n_cells": counts})
    frame["intensity_mm_h"] = float(intensity_mm_h)
    frame["txd_mm"] = txd_sec
    frame["wft_max_mm"] = wft_max
    frame["wft_p95_mm"] = pd.Series(wft).groupby(sec_of_cell).quantile(0.95).to_numpy()
    frame["flowpath_length_at_max_m"] = cell["length"][first_max]
    frame["flowpath_slope_at_max"] = cell["slope"][first_max]
    frame["vp_max_film_kmh"] = speed_at(frame["wft_max_mm"].to_numpy(), txd_sec)
    frame["vp_p95_film_kmh"] = speed_at(frame["wft_p95_mm"].to_numpy(), txd_sec)
    posted = pd.Series(cell["speed"]).groupby(sec_of_cell).median().to_numpy()
    frame["posted_speed_kmh"] = posted
    frame["design_speed_kmh"] = posted + float(design_speed_margin_kmh)
    driver = _driver_speed_kmh(float(intensity_mm_h), frame["design_speed_kmh"].to_numpy(),
                               float(wet_speed_reduction_kmh))
    frame["driver_speed_kmh"] = driver
    frame["margin_kmh"] = frame["vp_max_film_kmh"] - driver
    frame["margin_p95_kmh"] = frame["vp_p95_film_kmh"] - driver
    frame["flag"] = frame["margin_kmh"] < 0
    frame["flag_p95"] = frame["margin_p95_kmh"] < 0
    if ponded is None:
        # Gallaway's film is K·I^0.59 − TXD with K fixed per cell (one TXD per section), so the
        # thickest-film cell at the top of the range is the thickest at every intensity
        at_top = film(np.full(ids.size, top))
        candidate = _first_max_per_section(at_top, np.maximum.reduceat(at_top, starts), sec_of_cell, n_sec)

        def max_film(intensity_sec):
            return film(intensity_sec, which=candidate)
    else:
        def max_film(intensity_sec):
            return np.maximum.reduceat(film(intensity_sec[sec_of_cell]), starts)

    frame["critical_intensity_mm_h"] = _critical_intensity(
        max_film, lambda w: speed_at(w, txd_sec), frame["design_speed_kmh"].to_numpy(),
        float(wet_speed_reduction_kmh), top)
    for name, values in extra_cells.items():
        v = pd.Series(np.asarray(values, dtype=np.float64)[inside][order]).groupby(sec_of_cell)
        frame[f"{name}_mean"] = v.mean().to_numpy()
        frame[f"{name}_max"] = v.max().to_numpy()
        frame[f"{name}_p95"] = v.quantile(0.95).to_numpy()
    return frame


def _first_max_per_section(values, section_max, sec_of_cell, n_sec):
    """Index of the first cell of each section (cells sorted by section) holding its maximum."""
    pos = np.flatnonzero(values == section_max[sec_of_cell])
    return pos[np.searchsorted(sec_of_cell[pos], np.arange(n_sec))]


def _critical_intensity(max_film, speed_of_film, design_speed_kmh, reduction_kmh, top_mm_h, *, iterations=32):
    """Smallest intensity in (0, top] at which V_p(max film) < the driver speed, per section.

    A scan in steps of :data:`SCAN_STEP_MM_H` finds the first failing step (V_p is not
    monotone in the film: PAVDRN's branches jump by ≈ 1.5 mph at 2.4 mm, so a plain
    bisection over the whole range could miss the first crossing), then a bisection
    inside that step.  NaN where the check passes over the whole range.
    """
    n = design_speed_kmh.size

    def fails(intensity_sec):
        vp = speed_of_film(max_film(intensity_sec))
        return vp < _driver_speed_kmh(intensity_sec, design_speed_kmh, reduction_kmh)

    steps = np.arange(SCAN_STEP_MM_H, top_mm_h, SCAN_STEP_MM_H)
    steps = np.append(steps[steps < top_mm_h - 1e-9], top_mm_h)
    hi = np.full(n, np.nan)
    lo = np.zeros(n)
    previous = 0.0
    for intensity in steps:
        open_ = np.isnan(hi)
        if not open_.any():
            break
        f = fails(np.full(n, intensity)) & open_
        hi[f] = intensity
        lo[f] = previous
        previous = intensity
    found = np.isfinite(hi)
    if found.any():
        lo_f, hi_f = lo[found], hi[found]
        for _ in range(iterations):
            mid = 0.5 * (lo_f + hi_f)
            probe = np.full(n, top_mm_h)
            probe[found] = mid
            f = fails(probe)[found]
            hi_f = np.where(f, mid, hi_f)
            lo_f = np.where(f, lo_f, mid)
        # a film at vanishing rain is standing water (a full rut): the check fails at any rain
        hi[found] = np.where(hi_f < 1e-6, 0.0, hi_f)
    return hi


def _section_median(segment_id_grid, values):
    """Median of *values* over each section's cells (NaN left out): {segment_id: median}."""
    seg = np.asarray(segment_id_grid, dtype=np.float64)
    ok = np.isfinite(seg) & (seg >= 0) & np.isfinite(values)
    series = pd.Series(np.asarray(values, dtype=np.float64)[ok]).groupby(seg[ok].astype(np.int64)).median()
    return {int(k): float(v) for k, v in series.items()}


def design_check(work_dir, *, intensity_mm_h=FDOT_MAX_INTENSITY_MM_H, design_speed_margin_kmh=0.0,
                 wet_speed_reduction_kmh=0.0, texture="fdot", include_ponding=False, vp_model="pavdrn",
                 risk_path=None, max_intensity_mm_h=None):
    """FDOT's Gallaway + PAVDRN check on every road section of a work folder.

    Reads ``routing.tif`` (``hydrorisk route``), ``operating.tif`` and ``segments.gpkg``
    (``hydrorisk operating``), ``mpd_mm.tif`` (``hydrorisk surface``) where the
    texture must be measured, and, when present, ``risk.tif`` (``hydrorisk risk``)
    for the project's H_R beside the check.  See the module docstring for the
    practice, its parameters and their sources.

    Parameters
    ----------
    work_dir : path-like
        The workflow's work folder (``results/<region>/work``).
    intensity_mm_h : float, keyword-only
        Design rainfall intensity (mm/h); default 4 in/h = 101.6 mm/h.
    design_speed_margin_kmh : float, keyword-only
        Design speed = posted speed + this (km/h), >= 0.
    wet_speed_reduction_kmh : float, keyword-only
        Drivers' slow-down at >= 0.25 in/h (km/h), >= 0 (FDOT: 6-12 mph); default 0.
    texture : {"fdot", "measured"}, keyword-only
        "fdot": FDOT's MTD for PCC / DGAC / OGAC sections (:data:`FDOT_MTD_MM`), the
        measured ETD for other surface types; "measured": the measured ETD
        (0.2 + 0.8·MPD, median over the section) everywhere.
    include_ponding : bool, keyword-only
        Add the routing's depression depth (ruts) to Gallaway's film.
    vp_model : str, keyword-only
        Hydroplaning-speed model; FDOT's practice is "pavdrn".
    risk_path : path-like, optional, keyword-only
        risk.tif to put beside the check (default ``work_dir/risk.tif``, skipped when
        it does not exist).  Bands ``hydroplaning_risk`` and, when present,
        ``hydroplaning_risk_film`` give ``hr_mean/max/p95`` and
        ``hr_film_mean/max/p95``.
    max_intensity_mm_h : float, optional, keyword-only
        Top of the search of ``critical_intensity_mm_h`` (default max(4 in/h,
        intensity_mm_h)).

    Returns
    -------
    pandas.DataFrame
        One row per section of ``segments.gpkg`` (its order), with ``segment_id``,
        ``road_id``, ``lane_index``, ``direction``, ``station_from_m``,
        ``station_to_m``, ``surface_type`` where present, ``txd_source``, the columns
        of :func:`section_design_check`, the H_R columns, and ``rank`` (1 = smallest
        ``margin_kmh``; ties by thicker film, then ``segment_id``).  ``attrs`` holds
        the parameters used.

    Raises
    ------
    DataFileError
        A required file or band is missing.
    InvalidArgumentError
        A parameter out of range, or a texture that cannot be had.
    GridMismatchError
        The rasters are not on one grid.
    """
    import pyogrio

    from hydrorisk_gis.io.rasters import read_named_bands, require_same_grid

    work = Path(work_dir)
    if not work.is_dir():
        raise DataFileError(f"work folder '{work}' does not exist; give the workflow's work folder "
                            "(results/<region>/work)")
    if texture not in TEXTURES:
        raise InvalidArgumentError(f"texture must be one of {', '.join(TEXTURES)}, got {texture!r}")
    routing_path = work / "routing.tif"
    operating_path = work / "operating.tif"
    segments_path = work / "segments.gpkg"
    names = ["flowpath_length_m", "flowpath_mean_slope"] + (["ponded_depth_m"] if include_ponding else [])
    routing, grid = read_named_bands(routing_path, what="routing raster (hydrorisk route)", names=names,
                                     required=tuple(names))
    operating, op_grid = read_named_bands(operating_path, what="operating raster (hydrorisk operating)",
                                          names=["segment_id", "speed_kmh"], required=("segment_id", "speed_kmh"))
    require_same_grid(grid, op_grid, name_a=str(routing_path), name_b=str(operating_path))
    if not segments_path.is_file():
        raise DataFileError(f"segments file '{segments_path}' does not exist; run `hydrorisk operating` first")
    segments = pyogrio.read_dataframe(segments_path, layer="segments", read_geometry=False)
    if "segment_id" not in segments.columns:
        raise DataFileError(f"segments file '{segments_path}' has no segment_id column; write it with "
                            "`hydrorisk operating`")
    seg_grid = operating["segment_id"]

    # texture per section
    surface_type = {}
    if "surface_type" in segments.columns:
        surface_type = {int(k): str(v).upper() for k, v in zip(segments["segment_id"], segments["surface_type"])}
    measured = None
    mpd_path = work / "mpd_mm.tif"
    txd, source = {}, {}
    for sid in np.unique(seg_grid[np.isfinite(seg_grid) & (seg_grid >= 0)]).astype(np.int64):
        sid = int(sid)
        kind = surface_type.get(sid, "")
        if texture == "fdot" and kind in FDOT_MTD_MM:
            txd[sid], source[sid] = FDOT_MTD_MM[kind], "fdot_table"
            continue
        if measured is None:
            if not mpd_path.is_file():
                raise InvalidArgumentError(
                    f"section {sid} ({kind or 'no surface type'}) needs the measured texture, but '{mpd_path}' "
                    "does not exist; run `hydrorisk surface`, or use texture 'fdot' on PCC/DGAC/OGAC sections")
            mpd, mpd_grid = read_named_bands(mpd_path, what="texture raster (hydrorisk surface)", names=["mpd_mm"],
                                             required=("mpd_mm",))
            require_same_grid(grid, mpd_grid, name_a=str(routing_path), name_b=str(mpd_path))
            measured = _section_median(seg_grid, texture_depth_mm(mpd["mpd_mm"]))
        if sid not in measured:
            raise InvalidArgumentError(f"section {sid} has no measured texture in '{mpd_path}'; give mpd_mm there "
                                       "or a surface type of FDOT's table (PCC, DGAC, OGAC)")
        txd[sid], source[sid] = measured[sid], "measured_etd"

    extra = {}
    risk_path = work / "risk.tif" if risk_path is None else Path(risk_path)
    if risk_path.is_file():
        risk, risk_grid = read_named_bands(risk_path, what="risk raster (hydrorisk risk)",
                                           names=["hydroplaning_risk", "hydroplaning_risk_film"],
                                           required=("hydroplaning_risk",))
        require_same_grid(grid, risk_grid, name_a=str(routing_path), name_b=str(risk_path))
        extra["hr"] = risk["hydroplaning_risk"]
        if "hydroplaning_risk_film" in risk:
            extra["hr_film"] = risk["hydroplaning_risk_film"]
        else:
            log.info("%s has no band hydroplaning_risk_film; the film part of H_R is left out", risk_path)
    else:
        log.info("no risk raster at %s; the table has no H_R columns", risk_path)

    table = section_design_check(
        seg_grid, flowpath_length_m=routing["flowpath_length_m"],
        flowpath_mean_slope=routing["flowpath_mean_slope"], speed_kmh=operating["speed_kmh"], txd_mm=txd,
        intensity_mm_h=intensity_mm_h, design_speed_margin_kmh=design_speed_margin_kmh,
        wet_speed_reduction_kmh=wet_speed_reduction_kmh,
        ponded_depth_m=routing.get("ponded_depth_m") if include_ponding else None, vp_model=vp_model,
        max_intensity_mm_h=max_intensity_mm_h, extra_cells=extra)
    table.insert(2, "txd_source", [source[int(s)] for s in table["segment_id"]])

    keep = [c for c in ("segment_id", "road_id", "lane_index", "direction", "station_from_m", "station_to_m",
                        "surface_type") if c in segments.columns]
    out = segments[keep].copy()
    out["segment_id"] = out["segment_id"].astype(np.int64)
    out = out.merge(table, on="segment_id", how="left")
    with_cells = out["n_cells"].notna()
    ranked = out.loc[with_cells].sort_values(["margin_kmh", "wft_max_mm", "segment_id"],
                                             ascending=[True, False, True])
    out["rank"] = pd.Series(np.arange(1, len(ranked) + 1), index=ranked.index).astype("Int64")
    out["n_cells"] = out["n_cells"].astype("Int64")
    out.attrs = {"practice": "FDOT Design Guidance: Hydroplaning Risk Analysis (2014): Gallaway WFT "
                             "(FHWA-RD-79-31) + PAVDRN hydroplaning speed (NCHRP 1-29)",
                 "intensity_mm_h": float(intensity_mm_h), "vp_model": vp_model, "texture": texture,
                 "include_ponding": bool(include_ponding),
                 "design_speed_margin_kmh": float(design_speed_margin_kmh),
                 "wet_speed_reduction_kmh": float(wet_speed_reduction_kmh),
                 "tire": dict(FDOT_TIRE), "risk_raster": str(risk_path) if extra else ""}
    return out
