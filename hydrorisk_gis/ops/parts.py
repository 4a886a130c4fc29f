"""A road network cut into parts, each run on its own grid (``split:`` in the config).

A statewide network does not fit one working grid: the stages hold rasters of the
grid's bounding box. ``split:`` cuts the network into parts; each part is run on the
grid of its own pavement plus a buffer (``results/<region>/parts/<part>/``), and
:mod:`hydrorisk_gis.ops.merge` puts the parts back together.

Three ways to cut (exactly one per config):

- ``max_km``: whole features in route order (``road_id`` then ``begin_station`` when the
  attribute map names them, else the Hilbert order of the features' midpoints), a new
  part starting before a feature that would take the part past ``max_km`` of
  centreline, or at a change of ``road_id``. A feature longer than ``max_km`` is a part
  of its own, so a part is at most ``max_km`` plus one feature.
- ``attribute``: one part per value of a column (county, district, route).
- ``aoi``: one part per polygon of a layer (a feature goes to the polygon that holds
  its midpoint, else to the nearest polygon).

The buffer (``split.buffer_m``). The water on a pavement cell comes from the cells
upslope of it, and every one of them lies within the cell's longest upslope flow path
L of it: a part's grid holds all the water reaching its pavement when it reaches at
least max L beyond the part's own pavement. On a road, sheet flow runs diagonally
across the lanes: for a pavement width W, cross-slope C and grade G the path runs
W·√(1 + (G/C)²) and reaches W·G/C along the road; 3 lanes (11 m), the 1.5 % least
cross-slope and a 6 % grade give 44 m (a superelevation transition, where C passes
through 0, reaches further, over the length of the flat section). The default 50 m
covers that; check it with the ``flowpath_length_m`` band of ``work/routing.tif`` of a
pilot part (the demo: at most 8.3 m over its pavement). Off the pavement, the grid keeps
``grid.buffer_m`` beyond the part's network, as an unsplit run does. The part's network
file holds its own features and the pieces of the other parts' features within the
buffer (their pavement drains onto the part's); every row names the part that owns it (:data:`OWNER_COLUMN`), and the
merge keeps only what each part owns.
"""

from __future__ import annotations

import logging
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import ConfigError, DataFileError

log = logging.getLogger(__name__)

#: Column of a part's network file naming the part that owns each row.
OWNER_COLUMN = "hr_part"
#: Default buffer around a part's own centrelines (m); see the module docstring.
DEFAULT_BUFFER_M = 50.0
#: Split methods, in the order a config is checked for them.
METHODS = ("max_km", "attribute", "aoi")


@dataclass
class Part:
    """One part of a network.

    Attributes
    ----------
    name : str
        Part name (the ``{part}`` wildcard: letters, digits, ``_`` and ``-``).
    features : list of int
        Row numbers of the part's own features in the network file (0-based, file order).
    length_m : float
        Centreline length of those features in the working CRS (m).
    bounds : tuple of float
        ``(left, bottom, right, top)`` of those features in the working CRS (m).
    """

    name: str
    features: list[int] = field(default_factory=list)
    length_m: float = 0.0
    bounds: tuple[float, float, float, float] = (math.nan,) * 4

    def as_dict(self) -> dict:
        return {"name": self.name, "features": [int(i) for i in self.features], "length_m": float(self.length_m),
                "bounds": [float(b) for b in self.bounds]}


def split_method(split: dict | None) -> str | None:
    """The split method a ``split:`` config section names (None when it names none: no split).

    Raises
    ------
    ConfigError
        More than one method in a ``split:`` section.
    """
    if not split:
        return None
    given = [m for m in METHODS if split.get(m) not in (None, "")]
    if not given:
        return None
    if len(given) > 1:
        raise ConfigError(
            f"config key split: give one of split.max_km, split.attribute or split.aoi, not {' and '.join(given)}")
    return given[0]


def group_by_length(lengths_m, max_m: float, *, order=None, groups=None) -> list[list[int]]:
    """Consecutive features (in *order*) gathered into parts of at most *max_m* of centreline.

    A part closes before a feature that would take it past *max_m* and at a change of
    *groups* (the road); a feature longer than *max_m* is a part alone. So each part is
    at most *max_m* plus one feature, and the parts' lengths add up to the network's.

    Parameters
    ----------
    lengths_m : array-like of float
        Length of each feature (m).
    max_m : float
        Largest part (m), > 0.
    order : array-like of int, optional
        Feature indices in route order (default: file order).
    groups : array-like, optional
        Per feature, a key (road id) whose change closes a part.

    Returns
    -------
    list of list of int
        Feature indices per part, in *order*.
    """
    lengths = np.asarray(lengths_m, dtype=np.float64)
    if not max_m > 0:
        raise ConfigError(f"config key split.max_km must be > 0; got {max_m / 1000.0!r}")
    order = np.arange(len(lengths)) if order is None else np.asarray(order, dtype=np.int64)
    parts: list[list[int]] = []
    current: list[int] = []
    total = 0.0
    previous_group = None
    for i in order:
        group = None if groups is None else groups[i]
        new_road = current and groups is not None and group != previous_group
        if current and (new_road or total + lengths[i] > max_m):
            parts.append(current)
            current, total = [], 0.0
        current.append(int(i))
        total += float(lengths[i])
        previous_group = group
    if current:
        parts.append(current)
    return parts


def part_name(value) -> str:
    """A wildcard-safe part name from an attribute value (``Lee County`` -> ``Lee_County``)."""
    text = re.sub(r"[^A-Za-z0-9_-]+", "_", str(value)).strip("_")
    return text or "none"


def _unique_names(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for name in names:
        n = seen.get(name, 0)
        seen[name] = n + 1
        out.append(name if n == 0 else f"{name}_{n + 1}")
    return out


def read_lines(path: str | os.PathLike, *, working_crs, layer: str | None = None):
    """The network's features (all columns) in *working_crs*, in file order.

    Raises
    ------
    DataFileError
        Missing, unreadable or empty file, no CRS, or an OSM extract (convert it first).
    """
    import pyogrio

    path = Path(path)
    if not path.exists():
        raise DataFileError(f"network '{path}' does not exist; check inputs.network")
    if path.suffix.lower() in (".pbf", ".osm"):
        raise DataFileError(f"split: cannot split the OSM extract '{path}' directly; convert its lines to a "
                            f"GeoPackage first (ogr2ogr -f GPKG roads.gpkg {path.name} lines) and give that as "
                            "inputs.network")
    try:
        frame = pyogrio.read_dataframe(path, layer=layer)
    except Exception as exc:
        raise DataFileError(f"network '{path}' cannot be read ({exc}); give a GeoPackage, Shapefile or GeoJSON") from None
    if len(frame) == 0:
        raise DataFileError(f"network '{path}' has no features; nothing to split")
    if frame.crs is None:
        raise DataFileError(f"network '{path}' has no CRS; assign one (ogr2ogr -a_srs EPSG:XXXX)")
    frame = frame.to_crs(working_crs)
    frame = frame.reset_index(drop=True)
    return frame


def _route_order(frame, road_column: str | None, station_column: str | None):
    """Feature indices in route order, and the road key per feature (or None)."""
    import pandas as pd

    if road_column and road_column in frame.columns:
        roads = frame[road_column].astype(str).to_numpy()
        if station_column and station_column in frame.columns:
            station = pd.to_numeric(frame[station_column], errors="coerce").to_numpy(dtype=np.float64)
        else:
            station = np.arange(len(frame), dtype=np.float64)
        station = np.where(np.isfinite(station), station, np.inf)
        order = np.lexsort((np.arange(len(frame)), station, roads))
        return order, roads
    mid = frame.geometry.interpolate(0.5, normalized=True)
    import geopandas as gpd

    hilbert = gpd.GeoSeries(mid, crs=frame.crs).hilbert_distance()
    order = np.lexsort((np.arange(len(frame)), hilbert.to_numpy()))
    return order, None


def plan_parts(frame, *, max_km: float | None = None, attribute: str | None = None, aoi=None,
               aoi_names=None, road_column: str | None = None, station_column: str | None = None) -> list[Part]:
    """Cut a network (a GeoDataFrame in a metric CRS) into :class:`Part` s.

    Parameters
    ----------
    frame : geopandas.GeoDataFrame
        The network's lines, in the working CRS (metres).
    max_km : float, optional
        Largest part (km of centreline): :func:`group_by_length` in route order.
    attribute : str, optional
        Column whose values name the parts.
    aoi : geopandas.GeoSeries, optional
        Polygons (same CRS) whose parts are the features with their midpoint inside
        (else the nearest polygon); *aoi_names* names them (default ``aoi1``, ...).
    road_column, station_column : str, optional
        The network's road id and begin-station columns (route order for *max_km*).

    Returns
    -------
    list of Part
        Parts with at least one feature, named ``p001``… (max_km, aoi without names)
        or after the attribute / AOI names.
    """
    lengths = frame.geometry.length.to_numpy(dtype=np.float64)
    if max_km is not None:
        order, roads = _route_order(frame, road_column, station_column)
        groups = group_by_length(lengths, float(max_km) * 1000.0, order=order, groups=roads)
        width = max(3, len(str(len(groups))))
        named = [(f"p{k + 1:0{width}d}", g) for k, g in enumerate(groups)]
    elif attribute is not None:
        if attribute not in frame.columns:
            raise ConfigError(f"config key split.attribute: the network has no column '{attribute}' "
                              f"(columns: {', '.join(c for c in frame.columns if c != 'geometry')})")
        values = frame[attribute].astype(str).where(frame[attribute].notna(), "none").to_numpy()
        uniq = list(dict.fromkeys(sorted(values)))
        names = _unique_names([part_name(v) for v in uniq])
        named = [(n, [int(i) for i in np.flatnonzero(values == v)]) for n, v in zip(names, uniq)]
    elif aoi is not None:
        import shapely

        polys = list(aoi)
        if not polys:
            raise ConfigError("config key split.aoi: the AOI layer has no polygon")
        names = _unique_names([part_name(n) for n in aoi_names]) if aoi_names is not None else [
            f"aoi{k + 1}" for k in range(len(polys))]
        mids = frame.geometry.interpolate(0.5, normalized=True).to_numpy()
        tree = shapely.STRtree(polys)
        owner = np.full(len(frame), -1, dtype=np.int64)
        inside = tree.query(mids, predicate="within")
        for feat, poly in zip(*inside):
            if owner[feat] < 0:
                owner[feat] = poly
        missing = np.flatnonzero(owner < 0)
        if missing.size:
            owner[missing] = tree.query_nearest(mids[missing], all_matches=False)[1]
            log.warning("split.aoi: %d feature(s) outside every AOI polygon go to the nearest one", missing.size)
        named = [(names[k], [int(i) for i in np.flatnonzero(owner == k)]) for k in range(len(polys))]
    else:
        raise ConfigError("config key split: give split.max_km, split.attribute or split.aoi")
    parts = []
    for name, feats in named:
        if not feats:
            continue
        sub = frame.geometry.iloc[feats]
        parts.append(Part(name=name, features=sorted(feats), length_m=float(lengths[feats].sum()),
                          bounds=tuple(float(b) for b in sub.total_bounds)))
    return parts


def part_network(frame, parts: list[Part], name: str, *, buffer_m: float = DEFAULT_BUFFER_M):
    """The network file of part *name*: its own features and the others' pieces within *buffer_m*.

    The other parts' features are clipped to the buffer of the part's own centrelines
    (their pavement drains onto the part's; see the module docstring). Column
    :data:`OWNER_COLUMN` names the part each row belongs to.

    Returns
    -------
    geopandas.GeoDataFrame
        In the frame's CRS; own features first (file order), then the pieces.
    """
    import pandas as pd
    import shapely

    by_name = {p.name: p for p in parts}
    if name not in by_name:
        raise ConfigError(f"part '{name}' is not one of the split's parts ({', '.join(by_name)})")
    owner = np.empty(len(frame), dtype=object)
    for p in parts:
        owner[p.features] = p.name
    own = frame.iloc[by_name[name].features].copy()
    own[OWNER_COLUMN] = name
    if buffer_m <= 0:
        return own.reset_index(drop=True)
    zone = shapely.buffer(shapely.union_all(own.geometry.to_numpy()), float(buffer_m))
    others = np.setdiff1d(np.arange(len(frame)), by_name[name].features)
    if others.size:
        near = others[shapely.intersects(frame.geometry.to_numpy()[others], zone)]
    else:
        near = others
    pieces = frame.iloc[near].copy()
    if len(pieces):
        pieces["geometry"] = shapely.intersection(pieces.geometry.to_numpy(), zone)
        pieces = pieces[~pieces.geometry.is_empty & (pieces.geometry.length > 0)]
        pieces[OWNER_COLUMN] = owner[pieces.index.to_numpy()]
    out = pd.concat([own, pieces]) if len(pieces) else own
    return out.reset_index(drop=True)


def ownership(points, network, name: str) -> np.ndarray:
    """Whether each point belongs to part *name*: nearer its own lines than any other part's.

    Parameters
    ----------
    points : array of shapely Point (or geometries; their representative point is used)
        In the network's CRS.
    network : geopandas.GeoDataFrame
        The part's network file (:func:`part_network`), with :data:`OWNER_COLUMN`.
    name : str
        The part.

    Returns
    -------
    ndarray of bool
        True where the nearest own line is at most as far as the nearest other line
        (a point exactly on the cut goes to the part).
    """
    import shapely

    points = np.asarray(points, dtype=object)
    if points.size == 0:
        return np.zeros(0, dtype=bool)
    mine = network[OWNER_COLUMN].to_numpy() == name
    lines = network.geometry.to_numpy()
    if not mine.any():
        return np.zeros(points.size, dtype=bool)
    own = shapely.union_all(lines[mine])
    d_own = shapely.distance(points, own)
    if mine.all():
        return np.ones(points.size, dtype=bool)
    other = shapely.union_all(lines[~mine])
    return d_own <= shapely.distance(points, other)


def read_aoi(path: str | os.PathLike, *, working_crs, layer: str | None = None, name_field: str | None = None):
    """AOI polygons and their names (or None) in *working_crs*.

    Raises
    ------
    DataFileError
        Missing or unreadable file, no polygon, no CRS.
    ConfigError
        *name_field* is not a column.
    """
    import pyogrio

    path = Path(path)
    if not path.exists():
        raise DataFileError(f"config key split.aoi: '{path}' does not exist; fix the path")
    try:
        frame = pyogrio.read_dataframe(path, layer=layer)
    except Exception as exc:
        raise DataFileError(f"config key split.aoi: '{path}' cannot be read ({exc})") from None
    frame = frame[frame.geometry.notna() & frame.geometry.geom_type.isin(["Polygon", "MultiPolygon"])]
    if len(frame) == 0:
        raise DataFileError(f"config key split.aoi: '{path}' holds no polygon")
    if frame.crs is None:
        raise DataFileError(f"config key split.aoi: '{path}' has no CRS; assign one (ogr2ogr -a_srs EPSG:XXXX)")
    frame = frame.to_crs(working_crs)
    names = None
    if name_field:
        if name_field not in frame.columns:
            raise ConfigError(f"config key split.aoi_name_field: '{path}' has no column '{name_field}'")
        names = frame[name_field].astype(str).tolist()
    return frame.geometry.reset_index(drop=True), names


def plan_from_config(network: str | os.PathLike, *, split: dict, working_crs, layer: str | None = None,
                     road_column: str | None = None, station_column: str | None = None) -> dict:
    """The split plan of a config's network: ``{"method", "buffer_m", "parts": [...]}`` (JSON-able).

    *split* is the config's ``split:`` section (schema defaults filled).
    """
    method = split_method(split)
    frame = read_lines(network, working_crs=working_crs, layer=layer)
    kwargs: dict = {"road_column": road_column, "station_column": station_column}
    if method == "max_km":
        kwargs["max_km"] = float(split["max_km"])
    elif method == "attribute":
        kwargs["attribute"] = split["attribute"]
    else:
        aoi, names = read_aoi(split["aoi"], working_crs=working_crs, layer=split.get("aoi_layer"),
                              name_field=split.get("aoi_name_field"))
        kwargs.update(aoi=aoi, aoi_names=names)
    parts = plan_parts(frame, **kwargs)
    return {"method": method, "buffer_m": float(split.get("buffer_m", DEFAULT_BUFFER_M)),
            "network_length_m": float(frame.geometry.length.sum()), "crs": str(working_crs),
            "parts": [p.as_dict() for p in parts]}


def parts_from_plan(plan: dict) -> list[Part]:
    """The :class:`Part` s of a plan written by :func:`plan_from_config`."""
    return [Part(name=p["name"], features=list(p["features"]), length_m=p["length_m"], bounds=tuple(p["bounds"]))
            for p in plan["parts"]]


def rasters_touching(paths, bounds, *, crs, pad_m: float = 0.0, _cache: dict | None = None) -> list:
    """The rasters (DEM tiles) whose extent meets *bounds* widened by *pad_m* (in *crs*).

    A part's surface reads only the DEM tiles over its own grid, so a change to one
    tile reruns only the parts it covers. A file that does not exist yet, or whose
    extent cannot be read, is kept (the surface stage reports it). Bounds are compared
    after :func:`rasterio.warp.transform_bounds` into *crs* (densified edges).

    Parameters
    ----------
    paths : list of path-like
    bounds : (left, bottom, right, top)
        The part's own extent in *crs* (the plan's ``bounds``).
    crs : str
        The working CRS.
    pad_m : float
        Margin (m): ``split.buffer_m + grid.buffer_m``.
    """
    import rasterio
    from rasterio.warp import transform_bounds

    cache = {} if _cache is None else _cache
    left, bottom, right, top = (float(b) for b in bounds)
    left, bottom, right, top = left - pad_m, bottom - pad_m, right + pad_m, top + pad_m
    keep = []
    for path in paths:
        key = (str(path), crs)
        if key not in cache:
            try:
                with rasterio.open(path) as src:
                    cache[key] = transform_bounds(src.crs, crs, *src.bounds, densify_pts=21) if src.crs else None
            except Exception:  # noqa: BLE001 - missing or unreadable: keep it, the surface stage says why
                cache[key] = None
        b = cache[key]
        if b is None or not (b[2] < left or b[0] > right or b[3] < bottom or b[1] > top):
            keep.append(path)
    return keep
