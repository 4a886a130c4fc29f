"""P(W|S): probabilities of the rain classes per cell from rainfall-frequency rasters.

Method (DESIGN §7.1; the curve itself is :mod:`hydrorisk_gis.kernels.rain_climate`):

1. For one duration d, the average intensity I_j of the T_j-year event at the cell.
   Annual exceedance rate λ_j = 1/T_j for a partial-duration series (PDS: T is the
   mean interval between exceedances), λ_j = −ln(1 − 1/T_j) for an annual-maximum
   series (AMS: 1/T is an annual exceedance *probability*; Poisson arrivals).
2. Hours per year at intensity ≥ I: H(I) = λ(I)·d at and above the smallest tabulated
   intensity I_1 (λ interpolated log–log, end slopes beyond the table); below I_1 a
   stretched-exponential link H(I) = W·exp(−L·(I/I_1)^c), L = ln(W / λ_1·d), whose
   shape c is fitted per cell so that ∫₀^∞ H(I) dI equals the annual rainfall R.
   Three facts: H(0⁺) = the wet hours W, H(I_1) = the tail's λ_1·d, and the rain adds
   up to R. (The former link matched the log–log slope at I_1 instead; at Fort Myers
   that made the classes carry ≈ 4× the annual rainfall.)
3. Rain class k with bounds [I_k, I_k+1): P_k = (H(I_k) − H(I_k+1)) / 8766 h; the dry
   class P_0 = 1 − W / 8766. They sum to 1 per cell.

The duration d: a lane's sheet flow reaches equilibrium in the kinematic-wave time of
concentration t_c, minutes on a pavement, so the published duration nearest the
pavement's t_c is used (:func:`select_duration`; NOAA Atlas 14 publishes 5, 10, 15,
30 and 60 min among others). t_c comes from the routing (longest upslope flow path
and its mean slope per cell) and Manning's n, at the intensity of a chosen
recurrence interval (default the 2-year event) of each candidate duration.

Alternative: a table of hours per year per rain class (spatially uniform),
P_k = hours_k / 8766, P_0 = 1 − Σ P_k.

Assumptions (also written to ``rain_classes.json``): intensities are stationary over
the duration d; traffic is uniform in time (so the fraction of *time* in a class is
the fraction of *vehicles* that meet it); rain is uniform over the working grid cell;
the wet hours of an hourly record stand for H(0⁺) at every duration.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import Affine
from rasterio.warp import Resampling, reproject

from hydrorisk_gis.errors import ConfigError, DataFileError, InvalidArgumentError
from hydrorisk_gis.io.atomic import write_json
from hydrorisk_gis.io.noaa import FrequencyGrid
from hydrorisk_gis.io.rasters import GridSpec, TileWriter, gdal_cache, open_raster, read_grid_spec, require_same_grid
from hydrorisk_gis.kernels.rain_climate import (HEC22_KINEMATIC_SI, HOURS_PER_YEAR, RainClass, RainClimate,  # noqa: F401
                                                exceedance_rates, fit_rain_climate, kinematic_tc_min, nearest_duration,
                                                parse_class, validate_classes)
from hydrorisk_gis.ops.blocks import BlockWriter, Scheduler, Tile, TileRunner, plan_tiles, run_tiles

log = logging.getLogger(__name__)

__all__ = ["HOURS_PER_YEAR", "RainClass", "parse_class", "validate_classes", "exceedance_rates", "fit_rain_climate",
           "class_probabilities", "class_climate", "hours_table_probabilities", "resample_onto", "ClimateValue",
           "pavement_tc_factor", "select_duration", "rain_classes_raster", "run_rain_classes", "lattice_corner",
           "rain_tiles", "footprint_window"]

#: Published NOAA Atlas 14 durations a pavement's t_c is compared with (minutes).
NOAA_SHORT_DURATIONS_MIN = (5.0, 10.0, 15.0, 30.0, 60.0)


def class_climate(classes: list[RainClass], climate: RainClimate) -> dict[str, dict[str, np.ndarray]]:
    """Hours, probability and rain of each class per cell from a fitted climate.

    Returns
    -------
    dict
        ``{"p_dry": {...}, "p_<name>": {"probability", "hours_per_year", "rainfall_mm"}}``
        — for the dry class only ``probability`` and ``hours_per_year``. Rain is
        ``∫ I·(−dH)`` over the class (mm/yr); summed over the classes it is the annual
        rainfall the climate was fitted to.
    """
    validate_classes(classes)
    valid = np.isfinite(climate.shape_c)
    edges = [c.lower_mm_h for c in classes] + [math.inf]
    hours = [np.where(valid, climate.hours_at_or_above(e), np.nan) for e in edges]
    below = [climate.rainfall_below_mm(e) for e in edges]  # ∫₀^edge H dI
    wet = hours[0]
    out = {"p_dry": {"probability": 1.0 - wet / HOURS_PER_YEAR, "hours_per_year": HOURS_PER_YEAR - wet}}
    for k, c in enumerate(classes):
        h = hours[k] - hours[k + 1]
        # ∫ I (−dH) over [lo, hi) = lo·H(lo) − hi·H(hi) + ∫_lo^hi H dI  (hi·H(hi) → 0 at ∞)
        top = 0.0 if math.isinf(edges[k + 1]) else edges[k + 1] * hours[k + 1]
        rain = np.where(valid, edges[k] * hours[k] - top + below[k + 1] - below[k], np.nan)
        out[f"p_{c.name}"] = {"probability": h / HOURS_PER_YEAR, "hours_per_year": h, "rainfall_mm": rain}
    return out


def class_probabilities(classes: list[RainClass], table_mm_h: np.ndarray, rate_per_yr: np.ndarray, *,
                        duration_h: float, wet_hours, annual_rainfall_mm) -> dict[str, np.ndarray]:
    """P(W|S) per cell: ``{"p_dry": ..., "p_<name>": ...}`` (sum to 1 per cell).

    Parameters
    ----------
    classes : list of RainClass
    table_mm_h : ndarray (J, *cells)
        Tabulated intensities (mm/h), increasing along axis 0; cells with a missing
        value get NaN.
    rate_per_yr : ndarray (J,)
        Exceedance rates λ_j (1/yr), decreasing.
    duration_h : float
        Duration d of the intensities (hours).
    wet_hours : float or ndarray (*cells)
        Hours of rain per year.
    annual_rainfall_mm : float or ndarray (*cells)
        Annual rainfall (mm/yr) the hours must integrate to.

    Raises
    ------
    ConfigError
        Inconsistent inputs (see :func:`~hydrorisk_gis.kernels.rain_climate.fit_rain_climate`).
    """
    validate_classes(classes)
    climate = fit_rain_climate(table_mm_h, rate_per_yr, duration_h=duration_h, wet_hours=wet_hours,
                               annual_rainfall_mm=annual_rainfall_mm)
    return {k: v["probability"] for k, v in class_climate(classes, climate).items()}


def hours_table_probabilities(classes: list[RainClass], hours_per_year: dict[str, float], shape) -> dict[str, np.ndarray]:
    """P(W|S) from a table of rain hours per year per class (uniform in space)."""
    validate_classes(classes)
    missing = [c.name for c in classes if c.name not in hours_per_year]
    if missing:
        raise ConfigError(f"rain.hours_per_year has no entry for class(es) {missing}; give hours per year for every class")
    total = 0.0
    out = {}
    for c in classes:
        h = float(hours_per_year[c.name])
        if not h >= 0:
            raise ConfigError(f"rain.hours_per_year[{c.name}] must be >= 0 hours, got {h}")
        total += h
        out[f"p_{c.name}"] = np.full(shape, h / HOURS_PER_YEAR)
    if total > HOURS_PER_YEAR:
        raise ConfigError(f"rain.hours_per_year sums to {total:g} h, more than a year ({HOURS_PER_YEAR:g} h)")
    return {"p_dry": np.full(shape, 1.0 - total / HOURS_PER_YEAR), **out}


#: Edge (cells) of the lattice blocks :func:`resample_onto` warps one at a time.
RESAMPLE_BLOCK_CELLS = 256


def lattice_corner(grid: GridSpec) -> tuple[int, int] | None:
    """Lattice indices (row, column) of the grid's top-left cell, or None off the lattice.

    The lattice is that of the cell size from the CRS origin (x = column × res,
    y = −row × res); a grid of :func:`hydrorisk_gis.io.grid.working_grid` is on it.
    """
    t = grid.transform
    res_x, res_y = t.a, -t.e
    if not (t.b == 0 and t.d == 0 and res_x > 0 and res_y > 0):
        return None
    col0, row0 = round(t.c / res_x), round(-t.f / res_y)
    if abs(t.c - col0 * res_x) <= 1e-9 * res_x and abs(-t.f - row0 * res_y) <= 1e-9 * res_y:
        return row0, col0
    return None


def resample_onto(values: np.ndarray, src_transform, src_crs, grid: GridSpec, *, row_off: int = 0,
                  rows: int | None = None, col_off: int = 0, cols: int | None = None) -> np.ndarray:
    """Bilinear resampling of a source array onto (a window of) the working grid.

    The window is rows [row_off, row_off + rows) and columns [col_off, col_off + cols)
    (default: to the grid's last row / column); the result has its shape. *values* may
    be a stack (bands, rows, cols) of arrays on the same source grid (e.g. the
    recurrence intervals of one frequency atlas): one warp then resamples every band,
    the coordinate transformation computed once, each band the values it gets alone.

    Works when the working grid is far smaller than one source cell (GDAL samples the
    source at each destination cell centre). NaN is nodata on both sides.

    GDAL's warper samples the coordinate transformation at points that depend on the
    destination's extent, so one cell warped as part of two different grids gets values
    that differ in the last bits (up to 1e-6 relative from a geographic source). A grid
    on the lattice of its cell size (:func:`hydrorisk_gis.io.grid.working_grid`) is
    therefore warped in blocks of :data:`RESAMPLE_BLOCK_CELLS`² cells fixed on that
    lattice (multiples of the block from the CRS origin), one warp each: a cell's
    value then depends on its place on the lattice only, not on the grid's extent or
    the window — the parts of a split network get the unsplit run's values bit for bit,
    and so does a tile of the road footprint. (Off the lattice a window is warped whole,
    so its values follow the window.)
    """
    rows = grid.height - row_off if rows is None else rows
    cols = grid.width - col_off if cols is None else cols
    source = np.ascontiguousarray(values, dtype=np.float64)
    lead = source.shape[:-2]  # () for one array, (bands,) for a stack
    out = np.full(lead + (rows, cols), np.nan, dtype=np.float64)

    def warp(dst, dst_transform):
        reproject(source=source, destination=dst, src_transform=src_transform, src_crs=src_crs, src_nodata=np.nan,
                  dst_transform=dst_transform, dst_crs=grid.crs, dst_nodata=np.nan,
                  resampling=Resampling.bilinear)

    t = grid.transform
    res_x, res_y = t.a, -t.e
    corner = lattice_corner(grid)
    if corner is None:
        warp(out, t @ Affine.translation(col_off, row_off))
        return out
    row0, col0 = corner
    size = RESAMPLE_BLOCK_CELLS
    row0 += row_off
    col0 += col_off
    block = np.empty(lead + (size, size), dtype=np.float64)
    for br in range(row0 // size, (row0 + rows - 1) // size + 1):
        for bc in range(col0 // size, (col0 + cols - 1) // size + 1):
            block.fill(np.nan)
            warp(block, Affine(res_x, 0.0, bc * size * res_x, 0.0, -res_y, -(br * size) * res_y))
            r_lo, r_hi = max(br * size, row0), min((br + 1) * size, row0 + rows)
            c_lo, c_hi = max(bc * size, col0), min((bc + 1) * size, col0 + cols)
            out[..., r_lo - row0:r_hi - row0, c_lo - col0:c_hi - col0] = \
                block[..., r_lo - br * size:r_hi - br * size, c_lo - bc * size:c_hi - bc * size]
    return out


class ClimateValue:
    """A climate input per cell — a number, or a raster in any CRS resampled bilinearly.

    Used for the annual rainfall (mm/yr, e.g. a gridded 1991–2020 normal) and the
    wet hours per year. Values are checked where they are used (the fit names the
    first bad cell).

    Parameters
    ----------
    value : float, str or path
        A number, or the path of a GDAL raster with a CRS.
    option : str
        The option / config key, for messages (e.g. ``--annual-rainfall-mm``).
    """

    def __init__(self, value, *, option: str):
        self.option = option
        self.value: float | None = None
        self.path: Path | None = None
        self._data = None
        if isinstance(value, ClimateValue):
            self.value, self.path, self._data = value.value, value.path, value._data
            return
        try:
            self.value = float(value)
        except (TypeError, ValueError):
            self.path = Path(str(value))
            if not self.path.exists():
                raise DataFileError(f"{option} '{value}' is neither a number nor an existing raster; give a number "
                                    "(e.g. 1458) or a raster path") from None
            with open_raster(self.path, what=option) as src:
                if src.crs is None:
                    raise DataFileError(f"{option} raster '{self.path}' has no CRS; assign one (gdal_edit.py -a_srs ...)")
        else:
            if not math.isfinite(self.value):
                raise InvalidArgumentError(f"{option} must be a finite number or a raster, got {value!r}")

    def describe(self):
        """The number, or the raster path as a string (for the JSON summary)."""
        return self.value if self.path is None else str(self.path)

    def block(self, grid: GridSpec, *, row_off: int = 0, rows: int | None = None, col_off: int = 0,
              cols: int | None = None):
        """The value (float) or the raster resampled onto a window of *grid* (:func:`resample_onto`)."""
        if self.path is None:
            return self.value
        if self._data is None:
            with open_raster(self.path, what=self.option) as src:
                self._data = (src.read(1, masked=True).astype(np.float64).filled(np.nan), src.transform, src.crs)
        values, transform, crs = self._data
        return resample_onto(values, transform, crs, grid, row_off=row_off, rows=rows, col_off=col_off, cols=cols)


def pavement_tc_factor(routing_path, *, grid: GridSpec, mannings_n=0.015, mask_path=None, percentile: float = 90.0,
                       coefficient: float = HEC22_KINEMATIC_SI, block_rows: int = 512) -> dict:
    """The pavement's kinematic-wave t_c factor: ``t_c = K·I^−0.4`` with K at a percentile.

    Per cell ``K = coefficient·(n·L)^0.6 / S^0.3`` (HEC-22 eq. 3-4, see
    :func:`~hydrorisk_gis.kernels.rain_climate.kinematic_tc_min`), L =
    ``flowpath_length_m`` (the longest upslope flow path to the cell) and S =
    ``flowpath_mean_slope`` (its mean slope, at least the routing's ``min_slope``) from
    ``routing.tif``. Since the intensity is one number for the site, the percentile
    of t_c at intensity I is exactly ``K_p·I^−0.4``.

    Parameters
    ----------
    routing_path : path
        ``routing.tif`` of ``hydrorisk route`` on the working grid.
    grid : GridSpec
        The working grid (the routing must be on it).
    mannings_n : float or path
        Manning's n, a number or a raster on the working grid (``work/mannings_n.tif``).
    mask_path : path, optional
        Pavement mask on the working grid (cells != 0 count); default every routed cell.
    percentile : float
        Percentile of t_c over the pavement cells (default the 90th: the lane edges and
        rut lines that collect the longest flow paths set the films that matter).

    Returns
    -------
    dict
        ``factor_min`` (K_p, min·(mm/h)^0.4), ``percentile``, ``cells``, ``coefficient``,
        ``mannings_n`` (number or path), ``min_slope``, ``flowpath_length_m`` and
        ``flowpath_mean_slope`` percentiles (50, 90, max) of the pavement cells.
    """
    from hydrorisk_gis.io.windows import RasterOrScalar

    if not 0 < percentile <= 100:
        raise InvalidArgumentError(f"t_c percentile must be in (0, 100], got {percentile!r}")
    with open_raster(routing_path, what="--routing") as src:
        names = list(src.descriptions)
        rgrid = GridSpec(src.transform, src.crs, src.width, src.height)
        tags = src.tags()
    missing = [n for n in ("flowpath_length_m", "flowpath_mean_slope") if n not in names]
    if missing:
        raise DataFileError(f"--routing '{routing_path}' lacks band(s) {', '.join(missing)}; write it with 'hydrorisk route'")
    require_same_grid(grid, rgrid, name_a="the working grid (--like)", name_b=f"--routing '{routing_path}'")
    if mask_path is not None:
        require_same_grid(grid, read_grid_spec(mask_path, what="--mask"), name_a="the working grid (--like)",
                          name_b=f"--mask '{mask_path}'")
    min_slope = float(tags.get("min_slope", 1e-3))
    n_param = RasterOrScalar(mannings_n, name="--mannings-n", grid=grid, grid_name="working-grid")
    factors, lengths, slopes = [], [], []
    # each block is read once: GDAL's default cache (5 % of RAM) would keep them all (1 GB at 64 km)
    with gdal_cache(RAIN_CACHE_MB), rasterio.open(routing_path) as src:
        mask_src = rasterio.open(mask_path) if mask_path is not None else None
        try:
            # tiles, the pavement mask first: a tile off the pavement reads one uint8 window only
            for tile in (t for row in plan_tiles(grid.height, grid.width, block_rows=block_rows, tile_cols=1024)
                         for t in row):
                window = tile.window
                domain = np.ones((tile.nr, tile.nc), dtype=bool)
                if mask_src is not None:
                    m = mask_src.read(1, window=window, masked=True).astype(np.float64).filled(np.nan)
                    domain &= np.isfinite(m) & (m != 0)
                    if not domain.any():
                        continue
                length = src.read(names.index("flowpath_length_m") + 1, window=window, masked=True).astype(
                    np.float64).filled(np.nan)
                slope = src.read(names.index("flowpath_mean_slope") + 1, window=window, masked=True).astype(
                    np.float64).filled(np.nan)
                domain &= np.isfinite(length) & np.isfinite(slope)
                if not domain.any():
                    continue
                n = n_param.read(window, domain)
                n = n[domain] if np.ndim(n) else n
                s = np.maximum(slope[domain], min_slope)
                factors.append(kinematic_tc_min(length[domain], 1.0, s, n, coefficient=coefficient))
                lengths.append(length[domain])
                slopes.append(s)
        finally:
            if mask_src is not None:
                mask_src.close()
    if not factors:
        raise DataFileError(f"--routing '{routing_path}' has no routed pavement cell"
                            + (f" inside --mask '{mask_path}'" if mask_path is not None else "")
                            + "; check that the routing and the mask belong to this working grid")
    # one float64 per pavement cell and quantity: each list joined and freed in turn, the percentiles taken
    # in place (np.percentile's partition, no copy): about 32 bytes a pavement cell at the peak, not 70
    def pcts(parts):
        v = np.concatenate(parts)
        parts.clear()
        mx = float(v.max())
        p50, p90 = np.percentile(v, [50, 90], overwrite_input=True)
        return {"p50": float(p50), "p90": float(p90), "max": mx}

    length_stats, slope_stats = pcts(lengths), pcts(slopes)
    k = np.concatenate(factors)
    factors.clear()
    cells = int(k.size)
    factor_min = float(np.percentile(k, percentile, overwrite_input=True))
    return {"factor_min": factor_min, "percentile": float(percentile), "cells": cells,
            "coefficient": coefficient, "mannings_n": n_param.value if n_param.path is None else str(n_param.path),
            "min_slope": min_slope, "flowpath_length_m": length_stats, "flowpath_mean_slope": slope_stats,
            "formula": "t_c = K (n L)^0.6 / (I^0.4 S^0.3) min, L m, I mm/h, S m/m (FHWA HEC-22 eq. 3-4)"}


def site_intensity_mm_h(frequency_grid: FrequencyGrid, grid: GridSpec) -> float:
    """Median intensity (mm/h) of a frequency raster over the working grid's extent (3 × 3 samples)."""
    west, south, east, north = grid.bounds
    sample = GridSpec(Affine((east - west) / 3, 0.0, west, 0.0, -(north - south) / 3, north), grid.crs, 3, 3)
    values = resample_onto(frequency_grid.intensity_mm_h, frequency_grid.transform, frequency_grid.crs, sample)
    values = values[np.isfinite(values)]
    if values.size == 0:
        raise ConfigError(f"rainfall file '{frequency_grid.path.name}' does not cover the working grid; check its extent "
                          "and CRS (NOAA grids without .prj are read as NAD83 geographic)")
    return float(np.median(values))


def select_duration(groups: dict[float, list[Path]], *, mode, grid: GridSpec, tc: dict | None,
                    recurrence_years: float = 2.0, crs: str | None = None) -> tuple[float, dict]:
    """Choose the duration of the rainfall-frequency files (DESIGN §7.1).

    Parameters
    ----------
    groups : dict
        ``{duration_min: [NOAA files of that duration]}``.
    mode : "auto" or float
        ``auto``: the available duration d nearest (in ratio) the pavement's t_c at the
        T-year d-minute intensity of the site; a number forces that duration.
    grid : GridSpec
        Working grid (the site is its extent).
    tc : dict or None
        :func:`pavement_tc_factor` output; None when no routing is given.
    recurrence_years : float
        T of the intensity t_c is evaluated at (default 2 yr, a frequent intense rain).
    crs : str, optional
        CRS of NOAA files without one.

    Returns
    -------
    duration_min : float
    selection : dict
        For ``rain_classes.json``: ``mode``, ``durations_available_min``, ``duration_min``,
        ``reason`` and, with a t_c, ``candidates`` (``duration_min``, ``intensity_mm_h``,
        ``tc_min`` per duration), ``tc_statistic`` and the t_c inputs.
    """
    from hydrorisk_gis.io.noaa import parse_noaa_name, read_noaa_asc

    durations = sorted(groups)
    if not durations:
        raise ConfigError("no rainfall-frequency rasters given; list them as RASTERS (config inputs.rainfall)")
    selection: dict = {"mode": "auto" if mode == "auto" else "fixed",
                       "durations_available_min": durations, "tc_recurrence_years": recurrence_years}
    candidates = {}
    if tc is not None:
        selection["tc_statistic"] = f"p{tc['percentile']:g} of the pavement cells' kinematic-wave t_c"
        selection["tc"] = tc
        for d in durations:
            match = [p for p in groups[d] if math.isclose(parse_noaa_name(p).recurrence_years, recurrence_years)]
            if not match:
                raise ConfigError(
                    f"no {recurrence_years:g}-yr file among the {d:g}-min rainfall files ("
                    + ", ".join(p.name for p in groups[d]) + f"); the time of concentration is evaluated at the "
                    f"{recurrence_years:g}-yr intensity (rain.tc_recurrence_years): add that file or change the key"
                )
            g, _ = read_noaa_asc(match[0], crs=crs)
            intensity = site_intensity_mm_h(g, grid)
            candidates[d] = {"duration_min": d, "intensity_mm_h": intensity,
                             "tc_min": tc["factor_min"] * intensity ** -0.4}
        selection["candidates"] = list(candidates.values())
    if mode == "auto":
        if tc is None:
            if len(durations) > 1:
                raise ConfigError(
                    "rain.duration_min 'auto' chooses among the rainfall durations given (" + ", ".join(
                        f"{d:g}" for d in durations) + " min) by the pavement's time of concentration, which needs "
                    "the routing: pass --routing work/routing.tif, or force a duration (--duration-min 5)")
            chosen = durations[0]
            selection["reason"] = f"the only duration given ({chosen:g} min); no routing to compute t_c"
        else:
            chosen = nearest_duration({d: c["tc_min"] for d, c in candidates.items()})
            c = candidates[chosen]
            selection["reason"] = (
                f"published duration nearest the pavement's time of concentration: p{tc['percentile']:g} t_c "
                f"{c['tc_min']:.2f} min at the {recurrence_years:g}-yr {chosen:g}-min intensity "
                f"{c['intensity_mm_h']:.0f} mm/h (HEC-22 kinematic wave, n {tc['mannings_n']}, "
                f"p{tc['percentile']:g} flow path {tc['flowpath_length_m']['p90']:.1f} m)")
            if len(durations) == 1:
                selection["reason"] += "; the only duration given"
    else:
        try:
            wanted = float(mode)
        except (TypeError, ValueError):
            raise InvalidArgumentError(f"--duration-min must be 'auto' or minutes, got {mode!r}") from None
        match = [d for d in durations if math.isclose(d, wanted)]
        if not match:
            raise ConfigError(f"no rainfall files of {wanted:g} min among the files given (durations: "
                              + ", ".join(f"{d:g}" for d in durations) + " min); give them or set rain.duration_min "
                              "to one of these (or auto)")
        chosen = match[0]
        selection["reason"] = f"set by rain.duration_min ({chosen:g} min)"
    selection["duration_min"] = chosen
    return chosen, selection


@dataclass(frozen=True)
class RainTileSpec:
    """What :func:`rain_tile` needs besides the tile (plain data: picklable)."""

    grid: GridSpec
    classes: tuple
    band_names: tuple
    method: str
    hours_per_year: dict | None
    annual: "ClimateValue | None"
    wet: "ClimateValue | None"
    grids: tuple
    rates_per_yr: np.ndarray | None
    duration_h: float | None
    #: the ``--like`` raster (absolute path): cells where its band 1 has a value are computed; None: every cell
    like: str | None = None
    #: cells fitted at once (the fit holds about ``layers`` arrays of this many values)
    fit_cells: int = 1 << 16


#: Values (cells × layers) one fit holds at once — about 32 MB of float64 (the bound of
#: the row blocks this stage ran in before it computed the road footprint only).
FIT_VALUES = 1 << 22


def footprint_window(like, tile, *, src=None) -> np.ndarray:
    """Cells of *tile* where band 1 of the raster *like* has a value (not nodata, finite); bool (nr, nc).

    ``like`` None: every cell. Read per tile, never whole (*src*: *like* already open).
    """
    if like is None:
        return np.ones((tile.nr, tile.nc), dtype=bool)
    if src is None:
        with rasterio.open(like) as opened:
            return footprint_window(like, tile, src=opened)
    values = src.read(1, window=tile.window, masked=True)
    ok = ~np.ma.getmaskarray(values)
    if np.issubdtype(values.dtype, np.floating):
        ok &= np.isfinite(values.data)
    return ok


def rain_tiles(grid: GridSpec, *, layers: int, block_rows: int = 512) -> list[list]:
    """The tiles of ``rain-classes``: row blocks of :class:`~hydrorisk_gis.ops.blocks.Tile`.

    On the cell-size lattice (:func:`lattice_corner`) a tile is one resampling block of
    :data:`RESAMPLE_BLOCK_CELLS`² cells fixed on the lattice (cut by the grid's edges,
    and into at most *block_rows* rows), so each source is warped once per tile and a
    cell's values do not depend on the tiles (with a wet-hours raster, up to the last bits of
    the fit: :func:`_fit_cells`). Off the lattice a tile is a full-width row
    block of at most :data:`FIT_VALUES` / *layers* cells, as before (its warp follows the
    block).
    """
    corner = lattice_corner(grid)
    if corner is None:
        rows = max(1, min(block_rows, FIT_VALUES // (layers * grid.width)))
        return plan_tiles(grid.height, grid.width, block_rows=rows, tile_cols=0)
    size = RESAMPLE_BLOCK_CELLS
    row0, col0 = corner

    def edges(first, count):  # grid indices where a lattice block starts, and the end
        return [0] + list(range((first // size + 1) * size - first, count, size)) + [count]

    col_edges = edges(col0, grid.width)
    blocks = []
    for lo, hi in zip(edges(row0, grid.height)[:-1], edges(row0, grid.height)[1:]):
        step = max(1, min(block_rows, hi - lo))
        for r0 in range(lo, hi, step):
            nr = min(step, hi - r0)
            blocks.append([Tile(len(blocks), r0, nr, c0, c1 - c0) for c0, c1 in zip(col_edges[:-1], col_edges[1:])])
    return blocks


#: GDAL's block cache (MiB) of ``rain-classes``: its writes are whole blocks (:class:`~hydrorisk_gis.ops.blocks.BlockWriter`)
#: and each tile reads its own windows, so nothing needs to stay cached long.
RAIN_CACHE_MB = 64


def _on_cells(value, footprint):
    """A climate value on the footprint's cells: a scalar stays one, an array (nr, nc) is compressed."""
    return value if np.ndim(value) == 0 else np.asarray(value)[footprint]


def _fit_cells(spec: RainTileSpec, table, wet, rain, *, tile, footprint, table_tile) -> tuple[dict, dict]:
    """Fit the climate of the footprint's cells, :attr:`RainTileSpec.fit_cells` at a time.

    Returns the class detail of :func:`class_climate` and the climate arrays the summary
    needs, each 1-D over the cells. With one wet-hours value for every cell a cell's values
    are its own and do not depend on which other cells share a chunk; with a wet-hours
    raster the fit's first guess spans the cells of the chunk, so a cell's shape c may
    move in its last bits with the chunking (about 1e-12 relative; docs/reliability.md).
    A bad input is named at its
    working-grid row and column: the fit is redone on the tile (cells off the footprint
    left out) to raise the error there.
    """
    n = table.shape[1]
    classes = list(spec.classes)
    parts, clim = [], []
    for s in range(0, n, spec.fit_cells):
        sl = slice(s, min(n, s + spec.fit_cells))
        try:
            climate = fit_rain_climate(table[:, sl], spec.rates_per_yr, duration_h=spec.duration_h,
                                       wet_hours=wet if np.ndim(wet) == 0 else wet[sl],
                                       annual_rainfall_mm=rain if np.ndim(rain) == 0 else rain[sl])
        except ConfigError:
            def on_tile(v):
                if np.ndim(v) == 0:
                    return v
                out = np.full(footprint.shape, np.nan)
                out[footprint] = v
                return out

            fit_rain_climate(np.where(footprint[None], table_tile, np.nan), spec.rates_per_yr,
                             duration_h=spec.duration_h, wet_hours=on_tile(wet), annual_rainfall_mm=on_tile(rain),
                             row_offset=tile.r0, col_offset=tile.c0)
            raise
        parts.append(class_climate(classes, climate))
        clim.append({"shape_c": climate.shape_c, "tail_mm": climate.tail_mm, "wet_hours": climate.wet_hours,
                     "annual_rainfall_mm": climate.annual_rainfall_mm})
    detail = {k: {q: np.concatenate([p[k][q] for p in parts]) for q in parts[0][k]} for k in parts[0]}
    return detail, {q: np.concatenate([c[q] for c in clim]) for q in clim[0]}


def _resample_grids(grids, grid: GridSpec, window: dict) -> np.ndarray:
    """The intensities of *grids* on a window of *grid*, (len(grids), rows, cols): the grids
    on the same source grid (transform, CRS, shape) warped together, one warp a group."""
    out = [None] * len(grids)
    groups: dict = {}
    for i, g in enumerate(grids):
        groups.setdefault((tuple(g.transform), str(g.crs), g.intensity_mm_h.shape), []).append(i)
    for members in groups.values():
        first = grids[members[0]]
        stack = np.stack([grids[i].intensity_mm_h for i in members])
        warped = resample_onto(stack, first.transform, first.crs, grid, **window)
        for k, i in enumerate(members):
            out[i] = warped[k]
    return np.stack(out)


def rain_tile(spec: RainTileSpec, tile) -> dict:
    """One tile of rain_classes.tif and its partial statistics (a task of ``ops.blocks``).

    Only the cells of the road footprint (:func:`footprint_window` of ``spec.like``)
    are computed; the others are NaN. Returns ``values`` (float32, (bands, nr, nc)) and
    the footprint cells' counts, sums, minima, maxima and table range, which
    :func:`rain_classes_raster` adds up tile by tile in row-major order.
    """
    grid, classes, band_names, annual = spec.grid, list(spec.classes), list(spec.band_names), spec.annual
    window = dict(row_off=tile.r0, rows=tile.nr, col_off=tile.c0, cols=tile.nc)
    footprint = footprint_window(spec.like, tile)
    n = int(footprint.sum())
    part = {"footprint_cells": n, "n_valid": 0, "table_range": None, "sums": {}, "mins": {}, "maxs": {},
            "rain_sums": {}, "cell_sums": {}, "extremes": {}, "sum_error": 0.0}
    values = np.full((len(band_names), tile.nr, tile.nc), np.nan, dtype=np.float32)
    part["values"] = values
    if n == 0:
        return part
    if spec.method == "hours_table":
        probs = hours_table_probabilities(classes, spec.hours_per_year, (n,))
        if annual is not None:
            r_cells = np.broadcast_to(_on_cells(annual.block(grid, **window), footprint), (n,))
    else:
        grids = spec.grids
        table_tile = _resample_grids(grids, grid, window)
        table = table_tile[:, footprint]
        with np.errstate(invalid="ignore"):
            nonmono = np.all(np.isfinite(table), axis=0) & np.any(np.diff(table, axis=0) <= 0, axis=0)
        if np.any(nonmono):
            k = int(np.flatnonzero(nonmono)[0])
            r, c = divmod(int(np.flatnonzero(footprint)[k]), tile.nc)
            raise ConfigError(
                f"after resampling, rainfall does not increase with recurrence interval at working-grid row "
                f"{tile.r0 + r}, column {tile.c0 + c} ({[round(float(v), 3) for v in table[:, k]]} mm/h for "
                f"{[g.recurrence_years for g in grids]} yr); check the rainfall files ("
                + ", ".join(g.path.name for g in grids) + ")"
            )
        detail, climate = _fit_cells(spec, table, _on_cells(spec.wet.block(grid, **window), footprint),
                                     _on_cells(annual.block(grid, **window), footprint), tile=tile,
                                     footprint=footprint, table_tile=table_tile)
        probs = {k: v["probability"] for k, v in detail.items()}
        finite = np.all(np.isfinite(table), axis=0)
        if np.any(finite):
            part["table_range"] = (np.nanmin(table[:, finite], axis=1), np.nanmax(table[:, finite], axis=1))
    stack = np.stack([probs[b] for b in band_names])  # (bands, n)
    values[:, footprint] = stack
    ok = np.all(np.isfinite(stack), axis=0)
    part["n_valid"] = int(ok.sum())
    if np.any(ok):
        part["sum_error"] = float(np.max(np.abs(stack[:, ok].sum(axis=0) - 1.0)))
        for name, band in zip(band_names, stack):
            part["sums"][name] = float(band[ok].sum())
            part["mins"][name] = float(band[ok].min())
            part["maxs"][name] = float(band[ok].max())
        hours = {name: stack[i][ok] * HOURS_PER_YEAR for i, name in enumerate(band_names)}
        lower = sum(hours[f"p_{c.name}"] * c.lower_mm_h for c in classes)
        cs, ex = part["cell_sums"], part["extremes"]
        cs["lower"] = float(lower.sum())
        r_ok = None
        if spec.method == "frequency":
            implied = sum(detail[name]["rainfall_mm"][ok] for name in band_names[1:])
            r_ok = climate["annual_rainfall_mm"][ok]
            for name in band_names[1:]:
                part["rain_sums"][name] = float(detail[name]["rainfall_mm"][ok].sum())
            cs["implied"] = float(implied.sum())
            cs["shape_c"] = float(climate["shape_c"][ok].sum())
            cs["tail"] = float(climate["tail_mm"][ok].sum())
            cs["wet"] = float(climate["wet_hours"][ok].sum())
            ex["shape_c_min"] = float(climate["shape_c"][ok].min())
            ex["shape_c_max"] = float(climate["shape_c"][ok].max())
            ex["implied_error_max"] = float(np.max(np.abs(implied - r_ok)))
        elif annual is not None:
            r_ok = r_cells[ok]
        if r_ok is not None:
            cs["annual"] = float(r_ok.sum())
            ex["annual_min"] = float(r_ok.min())
            ex["annual_max"] = float(r_ok.max())
            ex["lower_minus_annual_max"] = float(np.max(lower - r_ok))
    return part


def rain_classes_raster(out_path: str | Path, json_path: str | Path, *, grid: GridSpec, classes: list[RainClass],
                        grids: list[FrequencyGrid] | None = None, source_meta: dict | None = None,
                        wet_hours=None, annual_rainfall_mm=None, hours_per_year: dict[str, float] | None = None,
                        duration_selection: dict | None = None, block_rows: int = 512, scheduler=None,
                        like=None) -> dict:
    """Write ``rain_classes.tif`` (bands ``p_dry``, ``p_<k>``) and ``rain_classes.json``.

    Computes the cells of the road footprint only: those where band 1 of *like* (the
    ``--like`` raster, ``work/surface.tif``: nodata off the footprint with
    ``grid.footprint: road``) has a value; every cell when *like* is None or valid
    everywhere. The grid is cut into tiles (:func:`rain_tiles`: the 256² resampling
    blocks of the lattice); a tile without a footprint cell is not computed and not
    written (a sparse GeoTIFF block, nodata NaN), and in a computed tile the cells off
    the footprint are NaN. Each source is resampled per tile and the fit runs on the
    footprint's cells only, at most :data:`FIT_VALUES` values at once, so time and
    memory follow the pavement, not the bounding box. A footprint cell's values do not
    depend on the footprint or the tiles (the warp is fixed on the lattice, the fit is
    per cell). The tiles are the tasks (:func:`rain_tile`) of the stage recipe
    :mod:`hydrorisk_gis.ops.blocks`, run by *scheduler*
    (:class:`~hydrorisk_gis.ops.blocks.Scheduler`, default threads).

    Parameters
    ----------
    like : path, optional
        Raster on *grid* whose valid cells (band 1 not nodata, finite) are computed.
    grids, source_meta : from :func:`~hydrorisk_gis.io.noaa.read_frequency_set`
        The frequency rasters of one duration (method ``frequency``).
    wet_hours, annual_rainfall_mm : float, path or ClimateValue
        Hours of rain per year and annual rainfall (mm/yr), numbers or rasters.
    hours_per_year : dict, optional
        Instead of rasters: hours per year per class (method ``hours_table``).
    duration_selection : dict, optional
        :func:`select_duration`'s record, copied to the JSON.

    Returns
    -------
    dict
        The JSON summary, over the footprint's cells (the road's climate; ``footprint_cells``,
        ``cells_with_data`` of them with every interval): per class ``hours_per_year``, ``rainfall_mm``,
        ``mean_intensity_mm_h``, probabilities; ``annual_rainfall_mm``,
        ``implied_annual_rainfall_mm`` (Σ_k ∫ I dH over the classes),
        ``lower_bound_rainfall_mm`` (Σ_k hours_k × lower_k), ``duration_min`` and why.
    """
    t0 = time.perf_counter()
    validate_classes(classes)
    band_names = ["p_dry"] + [f"p_{c.name}" for c in classes]
    annual = None if annual_rainfall_mm is None else ClimateValue(annual_rainfall_mm, option="--annual-rainfall-mm")
    if hours_per_year is not None:
        method = "hours_table"
        lam = None
    else:
        if not grids:
            raise ConfigError("no rainfall-frequency rasters given and no rain.hours_per_year table; give one of them")
        if wet_hours is None:
            raise ConfigError("rain.wet_hours_per_year (--wet-hours) is required with rainfall-frequency rasters")
        if annual is None:
            raise ConfigError("rain.annual_rainfall_mm (--annual-rainfall-mm) is required with rainfall-frequency "
                              "rasters: the site's annual rainfall (mm/yr), e.g. a NOAA 1991-2020 climate normal")
        wet = ClimateValue(wet_hours, option="--wet-hours")
        if wet.path is None and not wet.value > 0:
            raise ConfigError(f"rain.wet_hours_per_year must be > 0, got {wet.value!r}")
        method = "frequency"
        lam = exceedance_rates([g.recurrence_years for g in grids], series=source_meta.get("series", "pds"))
        duration_h = source_meta["duration_min"] / 60.0
    sums = {n: 0.0 for n in band_names}
    mins = {n: math.inf for n in band_names}
    maxs = {n: -math.inf for n in band_names}
    rain_sums = {n: 0.0 for n in band_names[1:]}
    cell_sums = {"annual": 0.0, "implied": 0.0, "lower": 0.0, "shape_c": 0.0, "tail": 0.0, "wet": 0.0}
    extremes = {"shape_c_min": math.inf, "shape_c_max": -math.inf, "annual_min": math.inf, "annual_max": -math.inf,
                "lower_minus_annual_max": -math.inf, "implied_error_max": 0.0}
    table_ranges = None
    n_valid = n_footprint = 0
    worst_sum_error = 0.0
    # at most ~4 M values per layer stack in a fit (it holds about six arrays the size of the frequency table)
    layers = len(band_names) + (6 * len(grids) if grids else 0)
    like = None if like is None else str(Path(like).resolve())  # absolute: any worker can open it
    spec = RainTileSpec(grid=grid, classes=tuple(classes), band_names=tuple(band_names), method=method,
                        hours_per_year=hours_per_year, annual=annual, wet=wet if method == "frequency" else None,
                        grids=tuple(grids or ()), rates_per_yr=lam,
                        duration_h=duration_h if method == "frequency" else None, like=like,
                        fit_cells=max(1, FIT_VALUES // layers))
    # the summary sums below are added tile by tile in row-major order (the JSON's last bits follow the
    # tiles, docs/reliability.md); a tile with no cell of the footprint is neither computed nor written
    blocks = rain_tiles(grid, layers=layers, block_rows=block_rows)
    flat = [t for row in blocks for t in row]
    keep = None
    if like is not None:
        with rasterio.open(like) as src:
            keep = [bool(footprint_window(like, t, src=src).any()) for t in flat]
    if keep is not None and not any(keep):
        raise DataFileError(f"the working-grid raster (--like) '{like}' has no cell with a value (band 1 is nodata "
                            "everywhere): rain classes are computed where it has one; give the surface of the road "
                            "(work/surface.tif) or a raster valid on the cells to evaluate")
    # The lattice tiles straddle the file's 256-cell blocks, so a block is complete only once the tiles on
    # both sides of it are: taken along the grid's shorter side (column by column on a wide grid), the
    # blocks not yet complete are one block column (row) of the grid, not a block row across a long
    # corridor's width (1.8 GB at 64 km). The summary is reduced afterwards in row-major tile order.
    # (off the lattice the tiles are full-width row blocks: row-major)
    order = "F" if lattice_corner(grid) is not None and grid.width > grid.height else "C"
    index = {(t.r0, t.c0): i for i, t in enumerate(flat)}
    run = sorted(flat, key=(lambda t: (t.c0, t.r0)) if order == "F" else (lambda t: (t.r0, t.c0)))
    run_keep = None if keep is None else [keep[index[(t.r0, t.c0)]] for t in run]
    parts: dict[int, dict] = {}
    with gdal_cache(RAIN_CACHE_MB), \
            TileWriter(out_path, band_names, grid, dtype="float32", nodata=float("nan"), units="probability",
                       interleave="PIXEL") as writer:
        out = BlockWriter(writer.dataset, dtype=np.float32, order=order)
        with TileRunner(scheduler or Scheduler()) as runner:
            for tile, part in run_tiles(partial(rain_tile, spec), [[t] for t in run], runner=runner,
                                        label="rain classes", keep=run_keep):
                if part is None or part["footprint_cells"] == 0:
                    out.put(tile, None)
                    continue
                out.put(tile, np.asarray(part.pop("values"), dtype=np.float32))
                parts[index[(tile.r0, tile.c0)]] = part
        out.close()
        for i in sorted(parts):  # row-major: the JSON's sums in the order they always had
            part = parts.pop(i)
            n_footprint += part["footprint_cells"]
            n_valid += part["n_valid"]
            if part["n_valid"]:
                worst_sum_error = max(worst_sum_error, part["sum_error"])
                for n in band_names:
                    sums[n] += part["sums"][n]
                    mins[n] = min(mins[n], part["mins"][n])
                    maxs[n] = max(maxs[n], part["maxs"][n])
                for n in rain_sums:
                    rain_sums[n] += part["rain_sums"].get(n, 0.0)
                for k, v in part["cell_sums"].items():
                    cell_sums[k] += v
                for k, v in part["extremes"].items():
                    extremes[k] = (min if k.endswith("_min") else max)(extremes[k], v)
            if part["table_range"] is not None:
                lo, hi = part["table_range"]
                table_ranges = (lo, hi) if table_ranges is None else (np.minimum(table_ranges[0], lo),
                                                                       np.maximum(table_ranges[1], hi))
        if n_valid == 0:
            raise ConfigError(
                "the rainfall-frequency rasters do not cover the working grid (no cell of the road footprint has "
                "every interval); check their extent and CRS (NOAA grids without .prj are read as NAD83 geographic)"
            )
    mean = {k: v / n_valid for k, v in cell_sums.items()}
    class_rows = []
    above = 0.0
    hours_above = {}
    for c in reversed(classes):
        above += sums[f"p_{c.name}"] / n_valid * HOURS_PER_YEAR
        hours_above[c.lower_mm_h] = above
    for c in classes:
        n = f"p_{c.name}"
        hours = sums[n] / n_valid * HOURS_PER_YEAR
        row = dict(asdict(c), upper_mm_h=None if math.isinf(c.upper_mm_h) else c.upper_mm_h, band=n,
                   mean_probability=sums[n] / n_valid, min_probability=mins[n], max_probability=maxs[n],
                   hours_per_year=hours, mean_hours_per_year=hours,
                   hours_per_year_at_or_above_lower=hours_above[c.lower_mm_h])
        if method == "frequency":
            rain = rain_sums[n] / n_valid
            row.update(rainfall_mm=rain, mean_intensity_mm_h=rain / hours if hours > 0 else None)
        class_rows.append(row)
    summary = {
        "method": method,
        "classes": class_rows,
        "dry": {"band": "p_dry", "mean_probability": sums["p_dry"] / n_valid,
                "min_probability": mins["p_dry"], "max_probability": maxs["p_dry"],
                "hours_per_year": sums["p_dry"] / n_valid * HOURS_PER_YEAR},
        "representative_intensity_rule": "upper bound of each class (conservative); the open top class uses the "
                                         "representative intensity stated in the config",
        "lower_bound_rainfall_mm": mean["lower"],
        "lower_bound_rule": "sum over classes of hours_per_year x lower_mm_h (mean over cells)",
        "cells": grid.width * grid.height,
        "footprint_cells": n_footprint,
        "cells_with_data": n_valid,
        "statistics_over": "the road's climate: the cells of the road footprint (where the --like raster has a "
                           "value) with every interval; the last bits of the sums follow the tiles",
        "max_abs_sum_error": worst_sum_error,
        "hours_per_year": HOURS_PER_YEAR,
        "assumptions": [
            "rain intensity is stationary over the duration d of the frequency rasters",
            "traffic is uniform in time: the fraction of time in a rain class is the fraction of vehicles meeting it",
            "the working grid cell sees the rainfall of the bilinear interpolation of the frequency rasters",
        ],
    }
    if method == "frequency" or annual is not None:
        summary.update({
            "annual_rainfall_mm": mean["annual"],
            "annual_rainfall_range_mm": [extremes["annual_min"], extremes["annual_max"]],
            "annual_rainfall_source": annual.describe(),
            "max_lower_bound_minus_annual_mm": extremes["lower_minus_annual_max"],
        })
    if method == "frequency":
        summary.update({
            "implied_annual_rainfall_mm": mean["implied"],
            "implied_rule": "sum over classes of the integral of I dH over the class (mean over cells)",
            "max_abs_implied_error_mm": extremes["implied_error_max"],
            "wet_hours_per_year": mean["wet"],
            "wet_hours_source": wet.describe(),
            "duration_min": source_meta["duration_min"],
            "duration_selection": duration_selection or {"mode": "fixed", "duration_min": source_meta["duration_min"],
                                                         "reason": "the duration of the rainfall files given"},
            "series": source_meta.get("series"),
            "recurrence_years": [g.recurrence_years for g in grids],
            "exceedance_rate_per_yr": lam.tolist(),
            "intensity_range_mm_h": None if table_ranges is None else
            [[float(a), float(b)] for a, b in zip(*table_ranges)],
            "link": {"form": "H(I) = W exp(-ln(W / (lambda_1 d)) (I / I_1)^c) below the smallest tabulated intensity "
                             "I_1, c fitted per cell so that the integral of H(I) dI equals the annual rainfall",
                     "shape_c_mean": mean["shape_c"], "shape_c_range": [extremes["shape_c_min"], extremes["shape_c_max"]],
                     "tail_rainfall_mm": mean["tail"]},
            "sources": source_meta.get("files", []),
        })
        summary["assumptions"] += [
            "annual exceedance rate lambda = 1/T (PDS) or -ln(1 - 1/T) (AMS), log-log interpolated between intervals "
            "and extrapolated with the end slopes",
            "hours per year with intensity >= I: H(I) = lambda(I) d at or above the smallest tabulated intensity I_1; "
            "below it a stretched exponential from H(0+) = wet hours to H(I_1), its shape fitted so that the hours "
            "at each intensity integrate to the annual rainfall",
            "the wet hours per year of an hourly record stand for H(0+) at the duration d",
        ] + list(source_meta.get("assumptions", []))
        top = classes[-1]
        if table_ranges is not None and float(table_ranges[1][-1]) > top.representative_mm_h:
            summary["warnings"] = [
                f"the largest tabulated intensity ({float(table_ranges[1][-1]):.1f} mm/h) exceeds the representative "
                f"intensity of the open top class '{top.name}' ({top.representative_mm_h} mm/h)"
            ]
    else:
        summary["hours_table"] = dict(hours_per_year)
        if annual is not None and extremes["lower_minus_annual_max"] > 0:
            summary["warnings"] = [
                f"rain.hours_per_year x the class lower bounds ({mean['lower']:.0f} mm/yr) exceeds the annual rainfall "
                f"({mean['annual']:.0f} mm/yr): the table's hours cannot all rain at their class's intensities"
            ]
    summary["wall_s"] = time.perf_counter() - t0
    write_json(json_path, summary)
    return summary


def run_rain_classes(*, rasters=(), like, class_specs, output, json_path, wet_hours=None, annual_rainfall_mm=None,
                     hours_table=(), fmt: str = "auto", recurrence=None, duration="auto", routing=None,
                     mannings_n="0.015", mask=None, tc_percentile: float = 90.0, tc_recurrence_years: float = 2.0,
                     quantity: str = "depth", units=None, series=None, source_crs=None, block_rows: int = 512,
                     workers=None, scheduler=None, memory_limit=None) -> dict:
    """The ``rain-classes`` stage: P(W|S) per cell from rainfall-frequency rasters or an hours table.

    Parameters
    ----------
    rasters : sequence of paths
        Rainfall-frequency rasters (NOAA Atlas 14 .asc, one GeoTIFF per interval, or one
        multi-band file); empty with ``hours_table``.
    like : path
        Raster on the working grid (projected, metres); the output takes its grid, and
        only its valid cells (band 1 not nodata: the road footprint of ``work/surface.tif``)
        are computed.
    class_specs : sequence of str
        ``NAME:LOWER:UPPER[:REP]`` rain classes in mm/h, lowest first (:func:`parse_class`).
    output, json_path : path
        The probability raster (bands p_dry, p_<class>) and its JSON summary.
    wet_hours, annual_rainfall_mm : str or None
        Hours of rain per year H(0+) (h/yr) and annual rainfall (mm/yr): numbers or rasters.
    hours_table : sequence of str
        ``NAME=HOURS`` (h/yr per class) instead of rasters.
    fmt, recurrence, duration, quantity, units, series, source_crs
        How to read the rasters: format, comma-separated recurrence intervals (years),
        ``"auto"`` or a duration (min), depth/intensity, their unit, pds/ams, CRS of files without one.
    routing, mannings_n, mask, tc_percentile, tc_recurrence_years
        Time-of-concentration inputs for ``duration="auto"`` (routing.tif, Manning's n
        (s/m^(1/3)), pavement mask, percentile (%), recurrence interval (years)).
    block_rows, workers, scheduler, memory_limit
        Block size (rows) and the scheduler options (:func:`hydrorisk_gis.ops.blocks.parse_scheduler`).

    Returns
    -------
    dict
        The summary of :func:`rain_classes_raster` (also written to ``json_path``).
    """
    from hydrorisk_gis.io.atomic import check_writable
    from hydrorisk_gis.io.noaa import NOAA_NAME, group_by_duration, read_frequency_set
    from hydrorisk_gis.io.rasters import require_projected_metres
    from hydrorisk_gis.ops.blocks import parse_scheduler

    check_writable(output, json_path)
    runner = parse_scheduler(scheduler, workers=workers, memory_limit=memory_limit)
    grid = read_grid_spec(like, what="working-grid raster (--like)")
    require_projected_metres(grid.crs, where=f"working-grid raster '{like}'")
    classes = [parse_class(s) for s in class_specs]
    hours = None
    grids = meta = selection = None
    annual = None if annual_rainfall_mm is None else ClimateValue(annual_rainfall_mm, option="--annual-rainfall-mm")
    if hours_table:
        hours = {}
        for item in hours_table:
            name, _, value = item.partition("=")
            try:
                hours[name] = float(value)
            except ValueError:
                raise InvalidArgumentError(f"--hours-table '{item}' must be NAME=HOURS, e.g. light=600") from None
    else:
        if not rasters:
            raise InvalidArgumentError("give rainfall-frequency RASTERS or --hours-table")
        if wet_hours is None:
            raise InvalidArgumentError("--wet-hours is required with rainfall-frequency rasters (e.g. 700 h/yr)")
        if annual is None:
            raise InvalidArgumentError("--annual-rainfall-mm is required with rainfall-frequency rasters: the site's "
                                       "annual rainfall in mm/yr (e.g. a NOAA 1991-2020 climate normal) or a raster")
        ClimateValue(wet_hours, option="--wet-hours")  # a bad value or path fails before any file is read
        ts = None
        if recurrence:
            try:
                ts = [float(v) for v in recurrence.split(",")]
            except ValueError:
                raise InvalidArgumentError(f"--recurrence-years '{recurrence}' must be comma-separated numbers") from None
        if duration != "auto":
            try:
                float(duration)
            except ValueError:
                raise InvalidArgumentError(f"--duration-min must be 'auto' or minutes (e.g. 5), got '{duration}'") from None
        tc = None
        if routing is not None:
            tc = pavement_tc_factor(routing, grid=grid, mannings_n=mannings_n, mask_path=mask,
                                    percentile=tc_percentile)
        noaa = fmt in ("auto", "noaa_asc") and all(NOAA_NAME.match(Path(p).name) for p in rasters)
        if noaa or fmt == "noaa_asc":
            groups = group_by_duration(list(rasters))
            chosen, selection = select_duration(groups, mode=duration, grid=grid, tc=tc,
                                                recurrence_years=tc_recurrence_years, crs=source_crs)
            grids, meta = read_frequency_set(groups[chosen], fmt=fmt, recurrence_years=ts, duration_min=chosen,
                                             quantity=quantity, units=units, crs=source_crs, series=series)
        else:
            grids, meta = read_frequency_set(list(rasters), fmt=fmt, recurrence_years=ts,
                                             duration_min=None if duration == "auto" else float(duration),
                                             quantity=quantity, units=units, crs=source_crs, series=series)
            selection = {"mode": "fixed", "duration_min": meta["duration_min"],
                         "durations_available_min": [meta["duration_min"]],
                         "reason": f"the duration of the {fmt} rasters given (--duration-min {meta['duration_min']:g})"}
            if tc is not None:
                match = [g for g in grids if abs(g.recurrence_years - tc_recurrence_years) < 1e-9]
                if match:
                    intensity = site_intensity_mm_h(match[0], grid)
                    selection.update(tc_statistic=f"p{tc['percentile']:g} of the pavement cells' kinematic-wave t_c",
                                     tc=tc, tc_recurrence_years=tc_recurrence_years,
                                     candidates=[{"duration_min": meta["duration_min"], "intensity_mm_h": intensity,
                                                  "tc_min": tc["factor_min"] * intensity ** -0.4}])
    return rain_classes_raster(output, json_path, grid=grid, classes=classes, grids=grids, source_meta=meta,
                               wet_hours=wet_hours, annual_rainfall_mm=annual, hours_per_year=hours,
                               duration_selection=selection, block_rows=block_rows, scheduler=runner, like=like)
