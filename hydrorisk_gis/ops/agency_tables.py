"""Tables for the systems road agencies run: ``segments.csv`` and ``hotspots.csv``.

Asset-management, pavement-management and safety systems take plain tables keyed by
route and milepost, in geographic coordinates, in the agency's units.  This module
turns the ``segments`` and ``hotspots`` layers of ``risk.gpkg``
(:func:`hydrorisk_gis.ops.aggregate.segment_statistics`,
:func:`~hydrorisk_gis.ops.aggregate.find_hotspots`) into such tables:

* keyed by ``road_id``, ``direction``, ``lane_index`` and the begin / end
  **milepost in the network's own units and reference** — the network's
  ``begin_station`` attribute (``network.attribute_map.begin_station``) in its
  ``begin_station_units`` (``mi``, ``km``, ``m`` or ``ft``), carried through the
  operating stage as metres (``station_from_m`` = begin_station × metres per unit +
  distance along the feature) and converted back here, so the first section of a
  feature starts exactly at its ``BEGIN_POST``;
* with the WGS 84 longitude / latitude (EPSG:4326, degrees) of both ends of each
  section (``*_from_*`` at the lower station, ``*_to_*`` at the higher, whatever the
  travel direction) and of each hotspot's peak cell;
* with H_R and its parts, the expected exposures and the rank;
* in SI or US customary units (``units="si"`` / ``"us"``): every column with a unit
  carries it as a suffix, and :func:`to_unit_system` converts by that suffix (m → ft,
  m² → ft², mm → in, km/h → mph, 1/m → 1/ft), with the exact factors of
  :mod:`hydrorisk_gis.kernels.units` (NIST SP 811).  Probabilities, exposures (passes
  per year), AADT and g are the same in both.  The mileposts stay in the network's
  own unit in both systems.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.kernels.units import KM_PER_MILE, M_PER_FT, MM_PER_IN

#: Unit systems of the tables.
UNIT_SYSTEMS = ("si", "us")

#: Metres per unit of a milepost / station (the units ``begin_station_units`` accepts).
METRES_PER_MILEPOST_UNIT = {"m": 1.0, "km": 1000.0, "mi": KM_PER_MILE * 1000.0, "ft": M_PER_FT}

#: US customary conversions by the unit suffix of a column name: (SI suffix, US suffix,
#: factor SI value → US value).  Checked in order: ``_1_m`` and ``_m2`` before ``_m``.
US_SUFFIXES = (
    ("_1_m", "_1_ft", M_PER_FT),
    ("_m2", "_ft2", 1.0 / M_PER_FT ** 2),
    ("_m_s", "_ft_s", 1.0 / M_PER_FT),
    ("_mm", "_in", 1.0 / MM_PER_IN),
    ("_kmh", "_mph", 1.0 / KM_PER_MILE),
    ("_m", "_ft", 1.0 / M_PER_FT),
)

#: Decimals kept: longitude / latitude (1e-8° ≈ 1 mm), mileposts (1e-6 of a mile ≈ 1.6 mm),
#: stations and lengths (1 mm, or 0.001 ft); every other number keeps 7 significant digits, the
#: precision of the Float32 rasters it comes from.
LONLAT_DECIMALS = 8
MILEPOST_DECIMALS = 6
STATION_DECIMALS = 3
SIGNIFICANT_DIGITS = 7

#: Columns of the segments layer that are the package's own bookkeeping, not for an agency.
_SEGMENT_INTERNAL = ("part", "part_index", "surface_code")

#: Leading columns of the segments table, in order (the rest follow in layer order).
_SEGMENT_LEAD = ("segment_id", "road_id", "direction", "lane_index", "station_from_m", "station_to_m", "length_m",
                 "lon_from_deg", "lat_from_deg", "lon_to_deg", "lat_to_deg", "rank", "hr_mean", "hr_dry_mean",
                 "hr_wet_grip_mean", "hr_film_mean", "hr_film_p95", "hr_film_max", "hr_cell_p95", "hr_max", "mechanism",
                 "exposures_per_year", "film_exposures_per_year", "min_pm_g")

#: Leading columns of the hotspots table, in order.
_HOTSPOT_LEAD = ("hotspot_id", "rank", "road_id", "direction", "lane_index", "station_from_m", "station_to_m",
                 "peak_lon_deg", "peak_lat_deg", "mechanism", "hr_film_peak", "hr_film_mean", "peak_hr", "mean_hr",
                 "hr_wet_grip_mean", "hr_dry_mean", "area_m2", "n_cells", "rain_class", "vehicle_class", "cause",
                 "segment_id", "min_pm_g")


def check_units(units: str) -> str:
    """*units* if it is one of :data:`UNIT_SYSTEMS`, else a one-line :class:`InvalidArgumentError`."""
    if units not in UNIT_SYSTEMS:
        raise InvalidArgumentError(f"table units must be {' or '.join(UNIT_SYSTEMS)} (package.units, --units); "
                                   f"got {units!r}")
    return units


def check_milepost_units(milepost_units: str | None, *, where: str = "milepost units") -> str | None:
    """*milepost_units* if None or one of :data:`METRES_PER_MILEPOST_UNIT`, else a one-line error."""
    if milepost_units is not None and milepost_units not in METRES_PER_MILEPOST_UNIT:
        raise InvalidArgumentError(f"{where} must be one of {', '.join(METRES_PER_MILEPOST_UNIT)} "
                                   f"(network.attribute_map.begin_station_units); got {milepost_units!r}")
    return milepost_units


def us_name(column: str) -> tuple[str, float] | None:
    """(US customary name, factor) of an SI column by its unit suffix, or None if it has no length unit."""
    for si, us, factor in US_SUFFIXES:
        if column.endswith(si):
            return column[: -len(si)] + us, factor
    return None


def to_unit_system(frame: pd.DataFrame, units: str, *, keep: tuple[str, ...] = ()) -> pd.DataFrame:
    """*frame* in *units*: unchanged for ``"si"``; for ``"us"`` every numeric column with an SI suffix
    (:data:`US_SUFFIXES`) multiplied by its factor and renamed (``station_from_m`` → ``station_from_ft``,
    ``wft_max_heavy_mm`` → ``wft_max_heavy_in``, ``speed_kmh`` → ``speed_mph``), except the columns in *keep*.
    """
    check_units(units)
    if units == "si":
        return frame
    out = frame.copy()
    renames = {}
    for column in frame.columns:
        if column in keep or not pd.api.types.is_numeric_dtype(frame[column]) \
                or pd.api.types.is_bool_dtype(frame[column]):
            continue
        converted = us_name(str(column))
        if converted is None:
            continue
        name, factor = converted
        out[column] = frame[column].astype(np.float64) * factor
        renames[column] = name
    return out.rename(columns=renames)


def to_lonlat(x, y, crs) -> tuple[np.ndarray, np.ndarray]:
    """WGS 84 longitude and latitude (EPSG:4326, degrees) of points (*x*, *y*) in *crs*.

    *crs* is anything pyproj reads (a rasterio CRS is passed as WKT).  NaN stays NaN.
    """
    from pyproj import CRS, Transformer

    source = CRS.from_user_input(crs.to_wkt() if hasattr(crs, "to_wkt") else crs)
    transformer = Transformer.from_crs(source, CRS.from_epsg(4326), always_xy=True)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    lon, lat = transformer.transform(x, y)
    lon, lat = np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)
    bad = ~(np.isfinite(x) & np.isfinite(y))
    lon[bad] = np.nan
    lat[bad] = np.nan
    return lon, lat


def line_ends(geometries, direction=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x_from, y_from, x_to, y_to) of lines: the end at the lower station first.

    The sections of ``segments.gpkg`` are drawn in the travel direction, so a section
    against the digitised direction (``direction`` −1) starts at its higher station;
    its ends are swapped so that ``*_from`` is always at ``station_from_m``.  Missing
    or empty geometries give NaN.
    """
    import shapely

    geoms = np.asarray(geometries, dtype=object)
    n = geoms.size
    ends = np.full((4, n), np.nan)
    if n:
        coords, index = shapely.get_coordinates(geoms, return_index=True)
        if index.size:
            first = np.searchsorted(index, np.arange(n), side="left")
            last = np.searchsorted(index, np.arange(n), side="right") - 1
            has = last >= first
            ends[0, has], ends[1, has] = coords[first[has], 0], coords[first[has], 1]
            ends[2, has], ends[3, has] = coords[last[has], 0], coords[last[has], 1]
    if direction is not None:
        against = np.nan_to_num(np.asarray(direction, dtype=np.float64), nan=1.0) < 0
        ends[:, against] = ends[[2, 3, 0, 1]][:, against]
    return ends[0], ends[1], ends[2], ends[3]


def _add_mileposts(table: pd.DataFrame, stations_m: tuple[pd.Series, pd.Series], milepost_units: str | None,
                   *, after: str) -> pd.DataFrame:
    if milepost_units is None:
        return table
    factor = METRES_PER_MILEPOST_UNIT[milepost_units]
    at = table.columns.get_loc(after) + 1
    for i, (end, station) in enumerate(zip(("from", "to"), stations_m)):
        values = (pd.to_numeric(station, errors="coerce").to_numpy(dtype=np.float64) / factor).round(MILEPOST_DECIMALS)
        table.insert(at + i, f"milepost_{end}_{milepost_units}", values)
    return table


def _round_significant(values: np.ndarray, digits: int) -> np.ndarray:
    """*values* rounded to *digits* significant digits (0, NaN and inf unchanged)."""
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values) & (values != 0)
    out = values.copy()
    magnitude = np.floor(np.log10(np.abs(values[finite])))
    scale = 10.0 ** (digits - 1 - magnitude)
    out[finite] = np.round(values[finite] * scale) / scale
    return out + 0.0  # -0.0 (a negative zero from the float32 rasters) as 0.0


def tidy_numbers(table: pd.DataFrame) -> pd.DataFrame:
    """Round the float columns of an agency table (:data:`LONLAT_DECIMALS` and the rest, above)."""
    for column in table.columns:
        if not pd.api.types.is_float_dtype(table[column]):
            continue
        name = str(column)
        if name.startswith(("lon_", "lat_", "peak_lon", "peak_lat")):
            table[column] = table[column].round(LONLAT_DECIMALS)
        elif name.startswith("milepost_"):
            table[column] = table[column].round(MILEPOST_DECIMALS)
        elif name.startswith(("station_", "length_")):
            table[column] = table[column].round(STATION_DECIMALS)
        else:
            table[column] = _round_significant(table[column].to_numpy(dtype=np.float64), SIGNIFICANT_DIGITS)
    return table


def _in_units_with_mileposts(table: pd.DataFrame, units: str, milepost_units: str | None, *,
                             anchors: tuple[str, ...]) -> pd.DataFrame:
    """*table* in *units* (:func:`to_unit_system`), with the mileposts in *milepost_units* (from its
    ``station_from_m`` / ``station_to_m``, when it has both) after the first of *anchors* it has, or
    after its first column; its numbers tidied (:func:`tidy_numbers`)."""
    stations = (table.get("station_from_m"), table.get("station_to_m"))
    table = to_unit_system(table, units)
    if stations[0] is not None and stations[1] is not None:
        anchor = next(c for c in (*anchors, table.columns[0]) if c in table.columns)
        table = _add_mileposts(table, stations, milepost_units, after=anchor)
    return tidy_numbers(table)


def _ordered(frame: pd.DataFrame, lead: tuple[str, ...]) -> pd.DataFrame:
    first = [c for c in lead if c in frame.columns]
    return frame[first + [c for c in frame.columns if c not in first]]


def segments_table(segments, *, crs=None, units: str = "si", milepost_units: str | None = None) -> pd.DataFrame:
    """The agency table of the road sections (``segments.csv``, ``segments_table``).

    Parameters
    ----------
    segments : geopandas.GeoDataFrame
        The ``segments`` layer (:func:`hydrorisk_gis.ops.aggregate.segment_statistics`):
        ``segment_id``, ``road_id``, ``direction``, ``lane_index``, ``station_from_m``,
        ``station_to_m`` (route stations, m), the H_R columns, exposures, rank and any
        other column (e.g. ``outside_surface``, carried over as it is, converted by its
        unit suffix).
    crs : optional
        CRS of the geometries (default: the frame's).
    units : {"si", "us"}
        Unit system of the columns with units (:func:`to_unit_system`).
    milepost_units : {"mi", "km", "m", "ft"}, optional
        Unit of the network's own mileposts (its ``begin_station`` attribute).  When
        given, ``milepost_from_<unit>`` / ``milepost_to_<unit>`` = station / metres per
        unit follow ``lane_index``; None (no route reference in the network) leaves
        them out, and the stations count from each feature's start.

    Returns
    -------
    pandas.DataFrame
        One row per section sorted by road, direction (+1 first), lane and station, with the
        key columns first, then ``station_*``, ``length_*``, ``lon_from_deg``,
        ``lat_from_deg``, ``lon_to_deg``, ``lat_to_deg``, the rank, H_R and its parts,
        the exposures, then the rest of the layer's columns (without the geometry and
        the package's bookkeeping ``part``, ``part_index``, ``surface_code``).
    """
    check_units(units)
    check_milepost_units(milepost_units)
    crs = crs if crs is not None else getattr(segments, "crs", None)
    geometry = segments.geometry if hasattr(segments, "geometry") else None
    table = pd.DataFrame(segments.drop(columns=[segments.geometry.name] if geometry is not None else [],
                                       errors="ignore"))
    table = table.drop(columns=[c for c in _SEGMENT_INTERNAL if c in table.columns])
    if geometry is not None and crs is not None:
        x0, y0, x1, y1 = line_ends(geometry.values, table.get("direction"))
        lon0, lat0 = to_lonlat(x0, y0, crs)
        lon1, lat1 = to_lonlat(x1, y1, crs)
        for name, values in (("lon_from_deg", lon0), ("lat_from_deg", lat0), ("lon_to_deg", lon1),
                             ("lat_to_deg", lat1)):
            table[name] = values.round(LONLAT_DECIMALS)
    table = _ordered(table, _SEGMENT_LEAD)
    # by road, the digitised direction (+1) before the other, lane, station
    order = {"road_id": True, "direction": False, "lane_index": True, "station_from_m": True, "segment_id": True}
    sort = [c for c in order if c in table.columns]
    table = table.sort_values(sort, ascending=[order[c] for c in sort], kind="stable").reset_index(drop=True)
    return _in_units_with_mileposts(table, units, milepost_units,
                                    anchors=("lane_index", "direction", "road_id", "segment_id"))


def hotspots_table(hotspots, *, crs=None, units: str = "si", milepost_units: str | None = None) -> pd.DataFrame:
    """The agency table of the hotspots (``hotspots.csv``, ``hotspots_table``).

    Parameters
    ----------
    hotspots : geopandas.GeoDataFrame
        The ``hotspots`` layer (:func:`hydrorisk_gis.ops.aggregate.find_hotspots`),
        with ``peak_x``, ``peak_y`` (centre of the peak cell, grid CRS).
    crs : optional
        CRS of ``peak_x`` / ``peak_y`` (default: the frame's).
    units, milepost_units
        As in :func:`segments_table`.

    Returns
    -------
    pandas.DataFrame
        One row per hotspot in rank order: ``hotspot_id``, ``rank``, ``road_id``,
        ``direction``, ``lane_index`` (of the peak cell's section), the mileposts when
        *milepost_units* is given, ``station_*``, ``peak_lon_deg``, ``peak_lat_deg``
        (WGS 84), the mechanism and H_R columns, ``area_*``, ``n_cells``, the classes,
        ``cause``, ``segment_id``, ``min_pm_g``, then any other column (not the
        polygon, nor ``peak_x`` / ``peak_y`` in the grid CRS).
    """
    check_units(units)
    check_milepost_units(milepost_units)
    crs = crs if crs is not None else getattr(hotspots, "crs", None)
    geometry_name = hotspots.geometry.name if hasattr(hotspots, "geometry") else None
    table = pd.DataFrame(hotspots.drop(columns=[geometry_name] if geometry_name else [], errors="ignore"))
    if {"peak_x", "peak_y"} <= set(table.columns) and crs is not None:
        lon, lat = to_lonlat(table["peak_x"].to_numpy(dtype=np.float64), table["peak_y"].to_numpy(dtype=np.float64),
                             crs)
        table["peak_lon_deg"] = lon.round(LONLAT_DECIMALS)
        table["peak_lat_deg"] = lat.round(LONLAT_DECIMALS)
    table = table.drop(columns=[c for c in ("peak_x", "peak_y") if c in table.columns])
    table = _ordered(table, _HOTSPOT_LEAD)
    if "rank" in table.columns:
        table = table.sort_values("rank", kind="stable").reset_index(drop=True)
    return _in_units_with_mileposts(table, units, milepost_units, anchors=("lane_index", "direction", "road_id", "rank"))
