"""Segments and hotspots: the per-cell risk grid summarised for a road agency.

Two summaries of the per-cell hydroplaning risk H_R (seed Eq. 14) feed the
``segments`` and ``hotspots`` layers of ``risk.gpkg`` (DESIGN §8):

* :func:`segment_statistics` — for every road section of ``segments.gpkg``
  (default 10 m per lane and direction) the H_R mean / max / 95th percentile over
  the section's cells, the same for its film part and the means of its dry and
  wet-grip parts, the mechanism that carries most of it, the maximum WFT per rain
  class, the minimum performance margin, a rank, and the expected annual
  hydroplaning exposures where traffic is known.
* :func:`find_hotspots` — polygons of 4-connected cells where the film part of H_R
  (or, on request, the total) is at or above a threshold, with area, peak and mean
  of the total and of the film part, the mechanism, the rain and vehicle classes
  that dominate there, and the station range.
* :func:`wft_class_split` — the contribution of each WFT class to H_R, split by
  mechanism (the report's H_R-split figure).

What H_R and its parts mean here
--------------------------------
H_R of a cell is the estimated conditional probability that a vehicle passing over
that cell hydroplanes, P(H | S) (seed Eq. 9), aggregated over the whole fleet
(P(V)) *and over all weather* (P(W|S) includes the dry class, so H_R is already a
per-pass probability averaged over the year, not a per-wet-pass probability).

The risk stage splits Eq. 14's double sum by the friction mechanism of each WFT
class at the cell (DESIGN §5; codes of :data:`hydrorisk_gis.kernels.friction.MECHANISMS`):

    H_R = H_R,dry + H_R,wet_grip + H_R,film

* dry — the terms of the dry class (not raining): friction μ_dry, no water;
* wet grip — raining, film above the texture at most ``friction.wet_grip_max_mm``
  (default 0.5 mm, the seed's wet-grip range): friction loss without lift;
* film — raining, thicker film: the lift of the water film reduces the friction
  (hydroplaning proper, the seed's subject).

Each part is itself a probability per vehicle pass over the year's weather.  Every
summary that is linear in H_R (means, sums, exposures) splits exactly the same way;
maxima and percentiles do not add up and are given for the total and the film part.

Expected annual hydroplaning exposures of a segment are defined as

    E = lane_aadt · 365 · mean(H_R over the segment's cells)          [passes / year]

i.e. the expected number of vehicle passes per year on that lane section during
which the hydroplaning condition (PM at or beyond the envelope, Eq. 8) is met,
treating the segment's mean per-cell H_R as the probability per pass over the
section; ``film_exposures_per_year`` is the same with the film part.  It is a
screening index: cells along one wheel path are not independent trials (using the
maximum instead would be an upper bound), and traffic is taken as uniform in time
(the same assumption as P(W|S), DESIGN §7.1).  It is not a crash prediction.
"""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd

from hydrorisk_gis.errors import GridMismatchError, InvalidArgumentError
from hydrorisk_gis.kernels.friction import MECHANISMS

log = logging.getLogger(__name__)

#: Days per year used for the exposures (AADT is vehicles per *average* day).
DAYS_PER_YEAR = 365.0

#: Columns that rank_by may name (the film part first: the default ranks by hydroplaning proper).
RANK_FIELDS = ("hr_film_p95", "hr_film_max", "hr_film_mean", "film_exposures_per_year",
               "hr_cell_p95", "hr_max", "hr_mean", "exposures_per_year")

#: What hotspots may be built on: the film part of H_R or the total.
HOTSPOT_PARTS = ("film", "total")

#: Default hotspot threshold (probability per pass), whichever part the hotspots are
#: built on (:data:`HOTSPOT_PARTS`): at least one pass in a hundred over the year's
#: weather meets the hydroplaning condition (Eq. 8).  A screening value chosen by the
#: project lead, not calibrated; on the demo it picks the rutted sections at zero
#: cross-slope (docs/outputs.md).
DEFAULT_HOTSPOT_THRESHOLD = 0.01

#: Text of each mechanism in the hotspots' ``cause``.
MECHANISM_TEXT = {"dry": "dry road", "wet_grip": "wet grip (thin film, friction loss without lift)",
                  "film": "water film (hydroplaning)"}


def hotspot_threshold_for(on: str, threshold: float | None) -> float:
    """The hotspot threshold: *threshold*, or :data:`DEFAULT_HOTSPOT_THRESHOLD` when None.

    *on* (the part the hotspots are built on) is checked against :data:`HOTSPOT_PARTS`;
    the default is the same for both.
    """
    if on not in HOTSPOT_PARTS:
        raise InvalidArgumentError(f"hotspots can be built on {' or '.join(HOTSPOT_PARTS)}; got {on!r}")
    return DEFAULT_HOTSPOT_THRESHOLD if threshold is None else float(threshold)


def _check_parts(hr_parts, shape: tuple[int, int]) -> dict[str, np.ndarray] | None:
    if hr_parts is None:
        return None
    missing = [m for m in MECHANISMS if m not in hr_parts]
    if missing:
        raise InvalidArgumentError(f"hr_parts lacks the part(s) {', '.join(missing)}; give all of "
                                   f"{', '.join(MECHANISMS)} (bands hydroplaning_risk_<part> of risk.tif)")
    out = {}
    for m in MECHANISMS:
        _require_shape(f"H_R part {m}", hr_parts[m], shape)
        out[m] = np.asarray(hr_parts[m], dtype=np.float64)
    return out


def _largest_part(means: np.ndarray) -> list[str | None]:
    """Per row of (n, 3) part sums or means (order of MECHANISMS), the name of the largest; None if all 0/NaN."""
    means = np.asarray(means, dtype=np.float64)
    filled = np.nan_to_num(means, nan=-np.inf)
    best = filled.argmax(axis=1) if len(means) else np.zeros(0, dtype=np.int64)
    has = np.isfinite(filled).any(axis=1) & (np.nan_to_num(means, nan=0.0).max(axis=1, initial=0.0) > 0)
    return [MECHANISMS[int(b)] if ok else None for b, ok in zip(best, has)]


def _require_shape(name: str, array: np.ndarray | None, shape: tuple[int, int]) -> None:
    if array is not None and np.shape(array) != shape:
        raise GridMismatchError(
            f"{name} has shape {np.shape(array)} but the risk grid has shape {shape}; "
            "all inputs of the package stage must be on the working grid"
        )


def _check_request(segments, rank_by: str, *, has_parts: bool = True) -> None:
    """One clear error for an unknown *rank_by*, a segments table without ``segment_id``, or a film rank without parts."""
    if rank_by not in RANK_FIELDS:
        raise InvalidArgumentError(f"rank_by must be one of {', '.join(RANK_FIELDS)}; got {rank_by!r}")
    if "segment_id" not in segments.columns:
        raise InvalidArgumentError(
            f"segments table has no 'segment_id' column (columns: {', '.join(map(str, segments.columns))}); "
            "it must be the segments layer written by `hydrorisk operating`"
        )
    if not has_parts and "film" in rank_by:
        raise InvalidArgumentError(f"rank_by {rank_by!r} needs the film part of H_R (hr_parts), which was not given; "
                                   "rank by hr_cell_p95, hr_max, hr_mean or exposures_per_year instead")


def segment_statistics(segments, *, segment_id_grid: np.ndarray, hr: np.ndarray,
                       hr_parts: dict[str, np.ndarray] | None = None,
                       wft_mm_by_class: dict[str, np.ndarray] | None = None,
                       min_pm_g: np.ndarray | None = None, cell_area_m2: float = 1.0,
                       rank_by: str = "hr_film_p95", ponded: np.ndarray | None = None):
    """Summarise per-cell H_R, its parts, WFT and PM over the road sections.

    Parameters
    ----------
    segments : geopandas.GeoDataFrame
        Road sections (layer ``segments`` of ``work/segments.gpkg``) with at least
        ``segment_id``; other columns (``road_id``, ``lane_index``, ``direction``,
        ``station_from_m``, ``station_to_m``, ``speed_kmh``, ``curvature_1_m``,
        ``aadt``, ``lane_aadt``, ``surface_type``) are carried over when present.
    segment_id_grid : ndarray (H, W)
        Band ``segment_id`` of ``operating.tif`` (NaN or < 0 outside the pavement).
    hr : ndarray (H, W)
        Hydroplaning risk H_R per cell (probability per pass, Eq. 14), the total.
    hr_parts : dict {"dry", "wet_grip", "film"} -> ndarray (H, W), optional
        The parts of *hr* by friction mechanism (bands ``hydroplaning_risk_<part>``
        of risk.tif; probability per pass; they add up to *hr*).  Gives
        ``hr_<part>_mean``, ``hr_film_max``, ``hr_film_p95``, ``mechanism`` and
        ``film_exposures_per_year``; needed when *rank_by* is a film column.
    wft_mm_by_class : dict name -> ndarray (H, W), optional
        Water film thickness (mm) of each rain class; gives ``wft_max_<name>_mm``.
    min_pm_g : ndarray (H, W), optional
        Minimum performance margin over the fleet and WFT classes (g); gives
        ``min_pm_g`` (the minimum over the section).
    cell_area_m2 : float
        Area of one cell (m²), for ``pavement_area_m2`` and ``ponded_area_m2``.
    ponded : ndarray (H, W), optional
        1 on ponds (band ``ponded`` of the WFT rasters: filled depressions deeper than
        ``wft.ponded_min_mm``), else 0; gives ``ponded_area_m2``, the area of the
        section's cells on a pond (m²; docs/wft.md "Ponds").
    rank_by : str
        One of :data:`RANK_FIELDS`: the column the rank is taken from (descending;
        rank 1 = worst).  Ties are broken by the maximum of the same quantity
        (``hr_film_max`` for film columns, ``hr_max`` otherwise), then by ``hr_cell_p95``,
        then by ``segment_id``.  Sections without cells get no rank.

    Returns
    -------
    geopandas.GeoDataFrame
        One row per section, in the input order, with the added columns
        ``n_cells``, ``pavement_area_m2``, ``hr_mean``, ``hr_max``, ``hr_cell_p95``
        (linear-interpolated 95th percentile, as ``numpy.percentile``), with
        *hr_parts* ``hr_dry_mean``, ``hr_wet_grip_mean``, ``hr_film_mean`` (they add
        up to ``hr_mean``), ``hr_film_max``, ``hr_film_p95`` and ``mechanism``
        (``dry`` / ``wet_grip`` / ``film``: the largest of the three means; empty when
        they are all zero), ``wft_max_<k>_mm``, ``min_pm_g``, ``ponded_area_m2`` (with
        *ponded*), ``exposures_per_year``
        and ``film_exposures_per_year`` (see the module docstring; NaN where
        ``lane_aadt`` is unknown) and ``rank``.
    """
    _check_request(segments, rank_by)
    hr = np.asarray(hr, dtype=np.float64)
    shape = hr.shape
    _require_shape("segment_id grid", segment_id_grid, shape)
    _require_shape("min_pm_g", min_pm_g, shape)
    _require_shape("ponded", ponded, shape)
    parts = _check_parts(hr_parts, shape)
    _check_request(segments, rank_by, has_parts=parts is not None)
    wft_mm_by_class = dict(wft_mm_by_class or {})
    for name, grid in wft_mm_by_class.items():
        _require_shape(f"wft_{name}", grid, shape)

    seg = np.asarray(segment_id_grid, dtype=np.float64)
    inside = np.isfinite(seg) & (seg >= 0)
    columns = {"segment_id": seg[inside].astype(np.int64), "hr": hr[inside]}
    for m, grid in (parts or {}).items():
        columns[f"hr_{m}"] = grid[inside]
    for name, grid in wft_mm_by_class.items():
        columns[f"wft_max_{name}_mm"] = np.asarray(grid, dtype=np.float64)[inside]
    if min_pm_g is not None:
        columns["min_pm_g"] = np.asarray(min_pm_g, dtype=np.float64)[inside]
    if ponded is not None:
        columns["ponded"] = (np.nan_to_num(np.asarray(ponded, dtype=np.float64)) == 1)[inside]
    return segment_statistics_from_cells(segments, columns, cell_area_m2=cell_area_m2, rank_by=rank_by)


def segment_statistics_from_cells(segments, columns: dict[str, np.ndarray], *, cell_area_m2: float = 1.0,
                                  rank_by: str = "hr_film_p95"):
    """:func:`segment_statistics` from the pavement cells alone, gathered in row-major order.

    *columns* holds one 1-D array per quantity over the cells with a segment
    (``segment_id`` >= 0), in the row-major order of the grid (the order of
    ``grid[inside]``; the means and percentiles are then the same to the bit whichever
    way the cells were gathered, e.g. tile by tile over the road's footprint only):
    ``segment_id`` and ``hr`` always; ``hr_dry``, ``hr_wet_grip``, ``hr_film`` (the
    parts, all or none), ``wft_max_<k>_mm``, ``min_pm_g`` and ``ponded`` (bool) when
    known.  The result is that of :func:`segment_statistics`.  *columns* may also be an
    iterable of such dicts (the same keys), each holding every cell of its segments: the
    statistics are per segment, so batches give the same as one dict (memory: one batch).
    """
    batches = iter([columns] if isinstance(columns, dict) else columns)
    columns = next(batches)
    _check_request(segments, rank_by)
    has_parts = all(f"hr_{m}" in columns for m in MECHANISMS)
    _check_request(segments, rank_by, has_parts=has_parts)
    has_ponded = "ponded" in columns
    frames = [_cell_statistics(columns, has_parts)] + [_cell_statistics(c, has_parts) for c in batches]
    stats = pd.concat(frames) if len(frames) > 1 else frames[0]
    return _ranked(segments, stats, cell_area_m2=cell_area_m2, rank_by=rank_by, has_parts=has_parts,
                   has_ponded=has_ponded)


def _cell_statistics(columns: dict, has_parts: bool):
    """Per-segment statistics (index ``segment_id``) of cells as :func:`segment_statistics_from_cells` takes them."""
    wft_columns = [c for c in columns if c.startswith("wft_max_") and c.endswith("_mm")]
    has_pm, has_ponded = "min_pm_g" in columns, "ponded" in columns
    cells = pd.DataFrame(columns)
    grouped = cells.groupby("segment_id", sort=True)
    stats = pd.DataFrame({
        "n_cells": grouped["hr"].size(),
        "hr_mean": grouped["hr"].mean(),
        "hr_max": grouped["hr"].max(),
        "hr_cell_p95": grouped["hr"].quantile(0.95, interpolation="linear"),
    })
    if has_parts:
        for m in MECHANISMS:
            stats[f"hr_{m}_mean"] = grouped[f"hr_{m}"].mean()
        stats["hr_film_max"] = grouped["hr_film"].max()
        stats["hr_film_p95"] = grouped["hr_film"].quantile(0.95, interpolation="linear")
    for column in wft_columns:
        stats[column] = grouped[column].max()
    if has_pm:
        stats["min_pm_g"] = grouped["min_pm_g"].min()
    if has_ponded:
        stats["ponded_cells"] = grouped["ponded"].sum()
    return stats


def _ranked(segments, stats, *, cell_area_m2, rank_by, has_parts, has_ponded):
    """The segments with their statistics *stats* (index ``segment_id``), areas, exposures and rank."""
    out = segments.copy()
    ids = out["segment_id"].astype(np.int64)
    joined = stats.reindex(ids.to_numpy())
    for column in joined.columns:
        out[column] = joined[column].to_numpy()
    out["n_cells"] = out["n_cells"].fillna(0).astype(np.int64)
    out["pavement_area_m2"] = out["n_cells"] * float(cell_area_m2)
    if has_ponded:
        out["ponded_area_m2"] = out.pop("ponded_cells").fillna(0).astype(np.int64) * float(cell_area_m2)
    if has_parts:
        means = out[[f"hr_{m}_mean" for m in MECHANISMS]].to_numpy(dtype=np.float64)
        out["mechanism"] = pd.array(_largest_part(means), dtype=object)
    if "lane_aadt" in out.columns:
        lane_aadt = pd.to_numeric(out["lane_aadt"], errors="coerce").to_numpy(dtype=np.float64)
    else:
        lane_aadt = np.full(len(out), np.nan)
    out["exposures_per_year"] = lane_aadt * DAYS_PER_YEAR * out["hr_mean"].to_numpy(dtype=np.float64)
    if has_parts:
        out["film_exposures_per_year"] = lane_aadt * DAYS_PER_YEAR * out["hr_film_mean"].to_numpy(dtype=np.float64)

    key = out[rank_by].to_numpy(dtype=np.float64)
    tie = out["hr_film_max" if "film" in rank_by else "hr_max"].to_numpy(dtype=np.float64)
    tie2 = out["hr_cell_p95"].to_numpy(dtype=np.float64)
    has = np.isfinite(key)
    order = np.lexsort((ids.to_numpy()[has], -np.nan_to_num(tie2[has], nan=-np.inf),
                        -np.nan_to_num(tie[has], nan=-np.inf), -key[has]))
    rank = np.full(len(out), np.nan)
    rank[np.flatnonzero(has)[order]] = np.arange(1, has.sum() + 1)
    out["rank"] = pd.array(np.where(has, rank, 0).astype(np.int64), dtype="Int64")
    out.loc[~has, "rank"] = pd.NA
    log.info("summarised %d cells over %d segments (%d with cells), ranked by %s", int(stats["n_cells"].sum()),
             len(out), int(has.sum()), rank_by)
    return out


def _dominant_names(dominant: np.ndarray | None, labels: np.ndarray, n_labels: int, weights: np.ndarray,
                    names: list[str]) -> list[str | None]:
    """Per label, the class whose cells carry the largest share of the risk (H_R-weighted mode)."""
    if dominant is None or n_labels == 0:
        return [None] * n_labels
    dom = np.asarray(dominant, dtype=np.float64)
    ok = (labels > 0) & np.isfinite(dom) & (dom >= 0)
    codes = dom[ok].astype(np.int64)
    n_classes = int(codes.max()) + 1 if codes.size else 1
    table = np.bincount((labels[ok] - 1) * n_classes + codes, weights=weights[ok],
                        minlength=n_labels * n_classes).reshape(n_labels, n_classes)
    present = np.bincount((labels[ok] - 1) * n_classes + codes,
                          minlength=n_labels * n_classes).reshape(n_labels, n_classes) > 0
    table = np.where(present, table, -1.0)
    best = table.argmax(axis=1)
    out: list[str | None] = []
    for i in range(n_labels):
        if not present[i].any():
            out.append(None)
        else:
            code = int(best[i])
            out.append(names[code] if code < len(names) else f"class_{code}")
    return out


def log_no_hotspot(what: str, threshold: float, *, n_above: int, largest_group_m2: float, min_area_m2: float,
                   largest: float) -> None:
    """Say why there is no hotspot: no cell reaches the threshold, or no group of those that do is large enough."""
    if n_above:
        log.info("no hotspot: %d cells have %s >= %g, but no 4-connected group of them covers %g m2 (the largest "
                 "covers %.3g m2); lower package.hotspot_min_area_m2 to map them", n_above, what, threshold,
                 min_area_m2, largest_group_m2)
    else:
        log.info("no hotspot: no cell has %s >= %g (its largest value is %.3g)", what, threshold, largest)


def find_hotspots(hr: np.ndarray, *, transform, crs, threshold: float | None = None,
                  hr_parts: dict[str, np.ndarray] | None = None, on: str = "film", min_area_m2: float = 0.0,
                  dominant_rain_class: np.ndarray | None = None,
                  dominant_vehicle_class: np.ndarray | None = None,
                  rain_class_names: list[str] | None = None,
                  vehicle_class_names: list[str] | None = None,
                  station_m: np.ndarray | None = None, segment_id_grid: np.ndarray | None = None,
                  min_pm_g: np.ndarray | None = None, segments=None, origin: tuple[int, int] = (0, 0),
                  quiet: bool = False):
    """Polygons of contiguous cells where the film part of H_R (or the total) reaches a threshold.

    Cells are grouped by 4-connectivity (edge neighbours; cells touching only at a
    corner are separate hotspots, which keeps every polygon valid).

    Parameters
    ----------
    hr : ndarray (H, W)
        Hydroplaning risk per cell, the total (probability per pass, Eq. 14); NaN
        outside the pavement.
    transform : affine.Affine
        North-up transform of the grid (metres).
    crs : rasterio CRS or str
        CRS of the polygons.
    threshold : float, optional
        Value of the part chosen by *on* (probability per pass) at or above which a
        cell belongs to a hotspot, in (0, 1]; default
        :data:`DEFAULT_HOTSPOT_THRESHOLD` (0.01, for either part).
    hr_parts : dict {"dry", "wet_grip", "film"} -> ndarray (H, W), optional
        The parts of *hr* by friction mechanism (they add up to *hr*).  Needed for
        ``on="film"``; gives ``mechanism``, ``hr_film_peak`` and the part means.
    on : {"film", "total"}
        What the hotspots are built on and ranked by: the film part of H_R
        (hydroplaning proper, the default) or the total.
    min_area_m2 : float
        Hotspots smaller than this (m²) are dropped.
    dominant_rain_class, dominant_vehicle_class : ndarray (H, W), optional
        Index per cell of the rain / vehicle class that contributes most to H_R
        (bands of ``risk.tif``); the hotspot's ``rain_class`` / ``vehicle_class`` is
        the class whose cells carry the largest sum of the chosen part over the
        hotspot.
    rain_class_names, vehicle_class_names : list of str, optional
        Names of the class indices (index i -> names[i]).
    station_m : ndarray (H, W), optional
        Station along the centreline (m): gives ``station_from_m`` / ``station_to_m``.
    segment_id_grid : ndarray (H, W), optional
        Segment of each cell: gives ``segment_id`` of the peak cell and, with
        *segments*, its ``road_id``, ``lane_index`` and ``direction``.
    min_pm_g : ndarray (H, W), optional
        Minimum performance margin (g): gives the hotspot's ``min_pm_g``.
    segments : DataFrame, optional
        The sections table (for road_id / lane_index / direction of the peak cell).
    origin : (int, int)
        Row and column in the grid of *transform* of the arrays' top-left cell: the
        arrays may be a window of the grid (:func:`hydrorisk_gis.ops.package.tiled_hotspots`
        reads one window per connected region); the polygons and peaks are placed with
        the grid's own transform and integer cell offsets, so a hotspot found in a window
        has the same coordinates, to the bit, as found in the whole grid.

    quiet : bool
        Do not log why there is no hotspot (the caller says it: tiled_hotspots).
    Returns
    -------
    geopandas.GeoDataFrame
        Polygon layer with ``hotspot_id``, ``rank`` (1 = highest peak of the chosen
        part: ``hr_film_peak`` or ``peak_hr``; ties by area), ``area_m2``,
        ``n_cells``, ``mechanism`` (``film`` / ``wet_grip`` / ``dry``: the part with
        the largest sum over the hotspot's cells), ``peak_hr``, ``mean_hr`` (total),
        ``hr_film_peak``, ``hr_film_mean``, ``hr_wet_grip_mean``, ``hr_dry_mean``
        (the three means add up to ``mean_hr``), ``rain_class``, ``vehicle_class``,
        ``cause`` (text), ``station_from_m``, ``station_to_m``, ``segment_id``,
        ``road_id``, ``lane_index``, ``direction``, ``min_pm_g``, ``peak_x``,
        ``peak_y`` (centre of the chosen part's peak cell).
    """
    import geopandas as gpd
    import rasterio.features
    from scipy import ndimage
    from shapely.geometry import shape as to_shape
    from shapely.ops import unary_union

    threshold = hotspot_threshold_for(on, threshold)
    if not (0.0 < threshold <= 1.0):
        raise InvalidArgumentError(f"hotspot threshold must be in (0, 1] (a probability per pass); got {threshold!r}")
    if not float(min_area_m2) >= 0.0:
        raise InvalidArgumentError(f"hotspot min_area_m2 must be >= 0; got {min_area_m2!r}")
    hr = np.asarray(hr, dtype=np.float64)
    parts = _check_parts(hr_parts, hr.shape)
    if on == "film" and parts is None:
        raise InvalidArgumentError("hotspots on the film part need the parts of H_R (hr_parts); give them, or "
                                   "build the hotspots on the total (on='total')")
    for name, arr in (("dominant_rain_class", dominant_rain_class), ("dominant_vehicle_class", dominant_vehicle_class),
                      ("station_m", station_m), ("segment_id", segment_id_grid), ("min_pm_g", min_pm_g)):
        _require_shape(name, arr, hr.shape)
    chosen = parts["film"] if on == "film" else hr
    cell_area_m2 = abs(transform.a * transform.e - transform.b * transform.d)
    mask = np.isfinite(chosen) & (chosen >= threshold)
    four = ndimage.generate_binary_structure(2, 1)
    labels, n = ndimage.label(mask, structure=four)
    largest_group_m2 = 0.0
    if n:
        index = np.arange(1, n + 1)
        counts = np.bincount(labels.ravel(), minlength=n + 1)[1:]
        largest_group_m2 = float(counts.max()) * cell_area_m2
        keep = counts * cell_area_m2 >= float(min_area_m2)
        if not keep.all():
            relabel = np.zeros(n + 1, dtype=np.int32)
            relabel[index[keep]] = np.arange(1, keep.sum() + 1)
            labels = relabel[labels]
            n = int(keep.sum())
    what = "the film part of H_R" if on == "film" else "H_R"
    text_columns = ("mechanism", "rain_class", "vehicle_class", "cause", "road_id")
    columns = ["hotspot_id", "rank", "area_m2", "n_cells", "mechanism", "peak_hr", "mean_hr", "hr_film_peak",
               "hr_film_mean", "hr_wet_grip_mean", "hr_dry_mean", "rain_class", "vehicle_class", "cause",
               "station_from_m", "station_to_m", "segment_id", "road_id", "lane_index", "direction", "min_pm_g",
               "peak_x", "peak_y"]
    if n == 0:
        if not quiet:
            log_no_hotspot(what, threshold, n_above=int(mask.sum()), largest_group_m2=largest_group_m2,
                           min_area_m2=float(min_area_m2),
                           largest=float(np.nanmax(chosen)) if np.isfinite(chosen).any() else float("nan"))
        empty = gpd.GeoDataFrame({c: pd.Series([], dtype=object if c in text_columns else float) for c in columns},
                                 geometry=gpd.GeoSeries([], crs=crs), crs=crs)
        return empty
    index = np.arange(1, n + 1)
    inside = labels > 0
    counts = np.bincount(labels.ravel(), minlength=n + 1)[1:]

    def label_sum(values):
        return np.asarray(ndimage.sum(np.where(inside, values, 0.0), labels, index), dtype=np.float64)

    weights = np.where(mask, chosen, 0.0)
    total = np.where(inside, hr, 0.0)
    peak_pos = ndimage.maximum_position(weights, labels, index)
    geoms: dict[int, list] = {i: [] for i in index}
    for geom, value in rasterio.features.shapes(labels.astype(np.int32), mask=inside, connectivity=4):
        geoms[int(value)].append(_to_grid(to_shape(geom), transform, origin))
    polygons = [g[0] if len(g) == 1 else unary_union(g) for g in (geoms[i] for i in index)]

    rain_names = _dominant_names(dominant_rain_class, labels, n, weights, list(rain_class_names or []))
    vehicle_names = _dominant_names(dominant_vehicle_class, labels, n, weights, list(vehicle_class_names or []))
    data = {
        "area_m2": counts * cell_area_m2,
        "n_cells": counts.astype(np.int64),
        "peak_hr": np.asarray(ndimage.maximum(total, labels, index), dtype=np.float64),
        "mean_hr": label_sum(hr) / counts,
    }
    if parts is not None:
        sums = np.column_stack([label_sum(parts[m]) for m in MECHANISMS])
        mechanism = _largest_part(sums)
        data["mechanism"] = mechanism
        data["hr_film_peak"] = np.asarray(ndimage.maximum(np.where(inside, parts["film"], 0.0), labels, index),
                                          dtype=np.float64)
        data["hr_film_mean"] = sums[:, MECHANISMS.index("film")] / counts
        data["hr_wet_grip_mean"] = sums[:, MECHANISMS.index("wet_grip")] / counts
        data["hr_dry_mean"] = sums[:, MECHANISMS.index("dry")] / counts
    else:
        mechanism = [None] * n
        data["mechanism"] = mechanism
        for key in ("hr_film_peak", "hr_film_mean", "hr_wet_grip_mean", "hr_dry_mean"):
            data[key] = np.full(n, np.nan)
    data["rain_class"] = rain_names
    data["vehicle_class"] = vehicle_names
    data["cause"] = [
        "; ".join(part for part in (MECHANISM_TEXT.get(m, "") if m else "", f"rain class {r}" if r else "",
                                    f"vehicle class {v}" if v else "") if part) or None
        for m, r, v in zip(mechanism, rain_names, vehicle_names)
    ]
    if station_m is not None:
        st = np.where(inside, np.asarray(station_m, dtype=np.float64), np.nan)
        finite = np.isfinite(st)
        data["station_from_m"] = np.asarray(ndimage.minimum(np.where(finite, st, np.inf), labels, index))
        data["station_to_m"] = np.asarray(ndimage.maximum(np.where(finite, st, -np.inf), labels, index))
        for key in ("station_from_m", "station_to_m"):
            data[key] = np.where(np.isfinite(data[key]), data[key], np.nan)
    else:
        data["station_from_m"] = np.full(n, np.nan)
        data["station_to_m"] = np.full(n, np.nan)
    rows, cols = np.array(peak_pos, dtype=np.int64).reshape(n, 2).T
    grid_rows, grid_cols = rows + int(origin[0]), cols + int(origin[1])
    data["peak_x"] = transform.a * (grid_cols + 0.5) + transform.b * (grid_rows + 0.5) + transform.c
    data["peak_y"] = transform.d * (grid_cols + 0.5) + transform.e * (grid_rows + 0.5) + transform.f
    seg_ids = np.full(n, np.nan)
    if segment_id_grid is not None:
        seg_ids = np.asarray(segment_id_grid, dtype=np.float64)[rows, cols]
    data["segment_id"] = pd.array([int(s) if np.isfinite(s) else None for s in seg_ids], dtype="Int64")
    road, lane, direction = [None] * n, [None] * n, [None] * n
    if segments is not None and "segment_id" in segments.columns:
        table = pd.DataFrame(segments.drop(columns="geometry", errors="ignore"))
        table = table.drop_duplicates("segment_id").set_index("segment_id")
        found = pd.Series(seg_ids).where(np.isfinite(seg_ids)).astype("Int64")
        rows_found = table.reindex(found.to_numpy(dtype=np.float64))
        if "road_id" in table.columns:
            road = [None if pd.isna(v) else str(v) for v in rows_found["road_id"]]
        if "lane_index" in table.columns:
            lane = [None if pd.isna(v) else int(v) for v in rows_found["lane_index"]]
        if "direction" in table.columns:
            direction = [None if pd.isna(v) else int(v) for v in rows_found["direction"]]
    data["road_id"] = road
    data["lane_index"] = pd.array(lane, dtype="Int64")
    data["direction"] = pd.array(direction, dtype="Int64")
    if min_pm_g is not None:
        pm = np.where(inside, np.asarray(min_pm_g, dtype=np.float64), np.nan)
        pm_min = np.asarray(ndimage.minimum(np.where(np.isfinite(pm), pm, np.inf), labels, index))
        data["min_pm_g"] = np.where(np.isfinite(pm_min), pm_min, np.nan)
    else:
        data["min_pm_g"] = np.full(n, np.nan)
    out = rank_hotspot_frame(gpd.GeoDataFrame({c: data[c] for c in columns[2:]}, geometry=polygons, crs=crs), on)
    log.info("found %d hotspots with %s >= %g (%.1f m² in all)", n, what, threshold, float(out["area_m2"].sum()))
    return out


def rank_hotspot_frame(hotspots, on: str = "film"):
    """Hotspots (in the row-major order of their first cell) ranked as :func:`find_hotspots` ranks them.

    Rank 1 is the highest peak of the chosen part (``hr_film_peak`` or ``peak_hr``),
    ties by the larger area, then by the order given (a stable sort);
    ``hotspot_id`` and ``rank`` (replaced when present) are 1..n in that order.
    """
    out = hotspots.drop(columns=[c for c in ("hotspot_id", "rank") if c in hotspots.columns])
    key = out["hr_film_peak" if on == "film" else "peak_hr"].to_numpy()
    order = np.lexsort((-out["area_m2"].to_numpy(), -key))
    out = out.iloc[order].reset_index(drop=True)
    out.insert(0, "hotspot_id", np.arange(1, len(out) + 1, dtype=np.int64))
    out.insert(1, "rank", np.arange(1, len(out) + 1, dtype=np.int64))
    return out


def _to_grid(geom, transform, origin: tuple[int, int]):
    """*geom* in cell units of a window at *origin* (row, col) placed on the grid of the north-up *transform*.

    x = c + (col0 + u)·a, y = f + (row0 + v)·e: GDAL's own formula (``rasterio.features.shapes``
    with the transform) for whole cells, so the coordinates do not depend on the window.
    """
    import shapely

    if transform.b != 0 or transform.d != 0:
        raise InvalidArgumentError(f"hotspots need a north-up grid; the transform {tuple(transform)[:6]} is rotated")
    r0, c0 = int(origin[0]), int(origin[1])

    def place(xy):
        return np.column_stack([transform.c + (xy[:, 0] + c0) * transform.a,
                                transform.f + (xy[:, 1] + r0) * transform.e])

    return shapely.transform(geom, place)


def cell_components(flat: np.ndarray, width: int) -> np.ndarray:
    """4-connected components of a sparse set of cells given by sorted flat indices (row · width + col).

    Returns the component of each cell, numbered 0.. in the row-major order of each
    component's first cell (the order in which ``scipy.ndimage.label`` numbers them on
    the whole grid).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    flat = np.asarray(flat, dtype=np.int64)
    n = flat.size
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    width = int(width)
    edges_a, edges_b = [], []
    for step, same_row in ((1, True), (width, False)):
        target = flat + step
        pos = np.minimum(np.searchsorted(flat, target), n - 1)
        hit = flat[pos] == target
        if same_row:
            hit &= (flat % width) != width - 1
        edges_a.append(np.flatnonzero(hit))
        edges_b.append(pos[hit])
    a, b = np.concatenate(edges_a), np.concatenate(edges_b)
    graph = coo_matrix((np.ones(a.size, dtype=np.int8), (a, b)), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    # renumber by first cell: the cells are sorted, so the first occurrence of a label is its first cell
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(first, kind="stable")
    renumber = np.empty_like(order)
    renumber[np.unique(labels)[order]] = np.arange(order.size)
    return renumber[labels].astype(np.int64)


def wft_class_split(hp: np.ndarray, shares: np.ndarray, p_w: np.ndarray, mechanism: np.ndarray) -> np.ndarray:
    """Each WFT class's contribution to H_R summed over cells, split by mechanism.

    The terms of Eq. 14, H_P·P(V)·P(W|S), grouped by WFT class w and by the friction
    mechanism of w at the cell (DESIGN §5).  Summed over w and the mechanisms this is
    Σ_cells H_R; over w for one mechanism, Σ_cells of that part of H_R.

    Parameters
    ----------
    hp : ndarray (n_vehicles, n_wft, n_cells)
        H_P (Eq. 8) of each vehicle class and WFT class (one scenario).
    shares : ndarray (n_vehicles,)
        P(V), the fleet shares (sum to 1).
    p_w : ndarray (n_wft, n_cells)
        P(W|S) of each WFT class at each cell (sum to 1 over w).
    mechanism : ndarray (n_wft, n_cells)
        Mechanism code of each WFT class at each cell (index into
        :data:`~hydrorisk_gis.kernels.friction.MECHANISMS`; other codes, e.g. −1
        where the WFT is unknown, are left out).

    Returns
    -------
    ndarray (n_wft, 3)
        Σ over cells of the contributions (probability per pass × cells), columns in
        the order of MECHANISMS.  Divide by the number of cells for pavement means.
    """
    hp = np.asarray(hp, dtype=np.float64)
    shares = np.asarray(shares, dtype=np.float64)
    p_w = np.asarray(p_w, dtype=np.float64)
    code = np.nan_to_num(np.asarray(mechanism, dtype=np.float64), nan=-1.0)
    if hp.ndim != 3 or hp.shape[0] != shares.shape[0] or p_w.shape != hp.shape[1:] or code.shape != p_w.shape:
        raise InvalidArgumentError(f"shapes do not agree: H_P {hp.shape}, shares {shares.shape}, P(W|S) {p_w.shape}, "
                                   f"mechanism {code.shape} (expected (V, W, N), (V,), (W, N), (W, N))")
    contrib = np.einsum("v,vwn->wn", shares, hp) * p_w
    return np.stack([np.where(code == m, contrib, 0.0).sum(axis=1) for m in range(len(MECHANISMS))], axis=1)
