"""The package stage: the styled risk GeoPackage, Cloud-Optimized GeoTIFFs and agency tables.

Reads the stage files of ``results/<region>/work/`` (docs/architecture.md):
``risk.tif`` (the total H_R and its dry, wet-grip and film parts), ``wft/wft_<k>.tif``,
``operating.tif``, ``segments.gpkg``, ``rain_classes.json``, ``fleet.json``,
``operating.json`` when present (the network's milepost reference) and
``pavement_mask.tif`` (for its checksum), and writes (docs/outputs.md)

* ``risk.gpkg`` (DESIGN §8): layers ``segments`` and ``hotspots``, the non-spatial
  ``segments_table`` and ``hotspots_table``, raster tables with every zoom level,
  ``run_metadata``, ``layer_styles``, a stored QGIS project;
* ``rasters/<name>.tif`` (Cloud-Optimized GeoTIFF with overviews) + ``<name>.qml``;
* ``tables/segments.csv`` and ``tables/hotspots.csv``: the agency tables of
  :mod:`hydrorisk_gis.ops.agency_tables` (road, direction, lane, mileposts in the
  network's own units, WGS 84 ends, H_R and its parts, exposures, rank), in SI or
  US customary units.

Every grid is read over the tiles holding its data; the packaged grids are first copied in
one pass (:func:`~hydrorisk_gis.io.geopackage.stage_layers`: each block of risk.tif and of
each WFT raster decoded once) to uncompressed files in a temporary folder beside the
output (:func:`staging_folder`), which the raster tables, the COGs, the segment
statistics and the hotspots then read (:func:`staged_inputs`).

``hydrorisk package`` (:mod:`hydrorisk_gis.commands.package`) is a thin call of
:func:`build_package`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.kernels.friction import MECHANISMS
from hydrorisk_gis.ops.aggregate import DEFAULT_HOTSPOT_THRESHOLD

log = logging.getLogger(__name__)

#: Unit of every H_R raster.
HR_UNIT = "probability per pass"

#: Descriptions of the agency tables in ``gpkg_contents``.
TABLE_DESCRIPTIONS = {
    "segments_table": "Road sections keyed by road, direction, lane and milepost, WGS 84 ends, H_R and its parts, "
                      "exposures, rank (the columns of tables/segments.csv)",
    "hotspots_table": "Hotspots with road, lane, milepost and WGS 84 peak, H_R and its parts (the columns of "
                      "tables/hotspots.csv)",
}


def package_versions() -> dict[str, str]:
    """Versions of the software that made the outputs."""
    from importlib import metadata

    import rasterio

    versions = {"python": platform.python_version(), "gdal (rasterio)": rasterio.__gdal_version__}
    for name in ("hydrorisk-gis", "numpy", "scipy", "numba", "rasterio", "pyogrio", "geopandas", "shapely",
                 "pyproj", "pandas", "xarray", "dask", "matplotlib", "snakemake"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def class_names(rain_json: dict, fleet_json: dict) -> tuple[list[str], list[str], list[str]]:
    """(wet rain class names, names of the dominant-rain-class indices, vehicle class names).

    ``dominant_rain_class`` in ``risk.tif`` indexes the WFT classes of Eq. 14 in the
    band order of ``rain_classes.tif``: 0 = dry, then the rain classes in order.
    ``dominant_vehicle_class`` indexes the classes of ``fleet.json`` in order.
    """
    try:
        wet = [str(c["name"]) for c in rain_json["classes"]]
        vehicles = [str(c["name"]) for c in fleet_json["classes"]]
    except (KeyError, TypeError) as exc:
        raise DataFileError(f"rain_classes.json / fleet.json lack the 'classes' list with 'name' entries ({exc}); "
                            "rerun `hydrorisk rain-classes` and `hydrorisk fleet`") from None
    return wet, ["dry"] + wet, vehicles


def risk_tags(path: Path) -> dict:
    """Class names of the dominant-class bands and the primary scenario, from risk.tif's tags.

    The risk stage stores ``dominant_rain_class`` / ``dominant_vehicle_class`` as JSON
    objects index -> name and ``primary_scenario``; returns ``{"dominant_rain_class":
    [names by index], "dominant_vehicle_class": [...], "primary_scenario": str}`` with
    only the keys present.
    """
    from hydrorisk_gis.io.rasters import open_raster

    with open_raster(path, what="risk raster") as src:
        tags = src.tags()
    out: dict = {}
    for key in ("dominant_rain_class", "dominant_vehicle_class"):
        if key in tags:
            try:
                mapping = {int(k): str(v) for k, v in json.loads(tags[key]).items()}
            except (ValueError, AttributeError, TypeError):
                continue
            out[key] = [mapping.get(i, f"class_{i}") for i in range(max(mapping) + 1)] if mapping else []
    if tags.get("primary_scenario"):
        out["primary_scenario"] = tags["primary_scenario"]
    return out


def effective_hotspot_threshold(hr, threshold: float, *, quantile: float | None = None) -> float:
    """The hotspot threshold: *threshold*, raised to the *quantile* of *hr* over the pavement when given.

    *hr* is the grid the hotspots are built on (the film part of H_R or the total).
    """
    if quantile is None:
        return float(threshold)
    if not 0.0 < float(quantile) < 1.0:
        raise InvalidArgumentError(f"--hotspot-quantile must be in (0, 1), e.g. 0.95; got {quantile!r}")
    values = np.asarray(hr, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return float(threshold)
    return max(float(threshold), float(np.quantile(values, float(quantile))))


def part_band(mechanism: str) -> str:
    """Band (and raster table) name of one part of H_R: ``hydroplaning_risk_<mechanism>``."""
    return f"hydroplaning_risk_{mechanism}"


def classify_risk_bands(names: list[str]) -> dict[str, list[str]]:
    """Sort the ``hydroplaning_risk*`` bands of risk.tif into total, parts, scenarios and scenario films.

    Returns ``{"total": [...], "parts": [...], "scenario": [...], "scenario_film": [...]}``
    (band names in file order): ``hydroplaning_risk``; ``hydroplaning_risk_<part>`` for
    the parts of :data:`~hydrorisk_gis.kernels.friction.MECHANISMS`;
    ``hydroplaning_risk_film_<scenario>``; every other ``hydroplaning_risk_<scenario>``.
    """
    parts = {part_band(m) for m in MECHANISMS}
    out: dict[str, list[str]] = {"total": [], "parts": [], "scenario": [], "scenario_film": []}
    for name in names:
        if name == "hydroplaning_risk":
            out["total"].append(name)
        elif name in parts:
            out["parts"].append(name)
        elif name.startswith("hydroplaning_risk_film_"):
            out["scenario_film"].append(name)
        elif name.startswith("hydroplaning_risk_"):
            out["scenario"].append(name)
    return out


def require_risk_parts(path, names: list[str]) -> None:
    """Raise a one-line :class:`DataFileError` if risk.tif lacks the dry, wet-grip or film part of H_R."""
    missing = [part_band(m) for m in MECHANISMS if part_band(m) not in names]
    if missing:
        raise DataFileError(f"risk raster '{path}' has no band {', '.join(missing)}: it was written before H_R was "
                            "split into dry, wet-grip and film parts; rerun `hydrorisk risk` (in the workflow: "
                            "snakemake --forcerun risk)")


def network_reference(work: str | os.PathLike) -> dict:
    """The network's milepost reference, from the operating stage's ``operating.json``.

    Returns ``{"column": name or None, "units": "mi" | "km" | "m" | "ft" | None}``:
    the ``begin_station`` column of the attribute map the operating stage used and its
    ``begin_station_units``; ``units`` is None when no begin_station was mapped (the
    stations then count from each feature's start) or when ``operating.json`` is absent.
    """
    from hydrorisk_gis.io.atomic import read_json
    from hydrorisk_gis.ops.agency_tables import check_milepost_units

    path = Path(work) / "operating.json"
    if not path.is_file():
        return {"column": None, "units": None}
    amap = read_json(path, "operating summary").get("attribute_map") or {}
    column = amap.get("begin_station")
    if not column:
        return {"column": None, "units": None}
    units = check_milepost_units(amap.get("begin_station_units") or "mi",
                                 where=f"begin_station_units in '{path}'")
    return {"column": str(column), "units": units}


#: GDAL block cache of the package stage (MiB): the blocks of the tile being read (risk.tif's
#: pixel-interleaved 256 x 256 blocks hold all 14 bands, 3.7 MB each).
GDAL_CACHE_MB = 64

#: Tile edge (cells) of the reads over the road's footprint: the block of the stage GeoTIFFs and of the COGs.
FOOTPRINT_TILE = 256


@dataclass
class PackageInputs:
    """The stage files the package reads, on the working grid (see :func:`read_package_inputs`).

    No grid is held: ``bands`` maps each quantity to its file and band, read window by
    window over the tiles that hold data (:class:`WindowedBands`, :func:`footprint`).
    Keys: the packaged bands of risk.tif by name (``hydroplaning_risk``, its parts,
    scenario bands, ``min_pm_g``, ``dominant_rain_class``, ``dominant_vehicle_class``),
    ``segment_id`` and ``station_m`` of operating.tif, ``wft_<k>`` (band ``wft_mm``) and
    ``ponded_<k>`` (band ``ponded``, when written) of each rain class's WFT raster.
    ``tiles`` maps a key to tiles known to hold every cell with data of its band (set by
    :func:`staged_inputs` for the bands read from the staged layers; the others are
    found by :func:`footprint` when needed).
    """

    grid: object
    bands: dict
    risk_names: list
    risk_path: Path
    operating_path: Path
    wft_paths: list
    segments: object
    segments_path: Path
    wet_names: list
    dominant_rain_names: list
    vehicle_names: list
    rain_json: dict
    fleet_json: dict
    tiles: dict = field(default_factory=dict)

    @property
    def ponded_keys(self) -> list[str]:
        """Keys of the ``ponded`` bands (one per WFT raster that has it; the union flags a pond)."""
        return [f"ponded_{n}" for n in self.wet_names if f"ponded_{n}" in self.bands]


def read_package_inputs(work: str | os.PathLike) -> PackageInputs:
    """Check the stage files of *work* (one clear error for a missing or mismatched file) and index their bands."""
    import pyogrio

    from hydrorisk_gis.io.atomic import read_json
    from hydrorisk_gis.io.rasters import band_names, read_grid_spec, require_projected_metres, require_same_grid

    work = Path(work)
    rain_json = read_json(work / "rain_classes.json", "rain classes summary")
    fleet_json = read_json(work / "fleet.json", "fleet file")
    wet_names, dominant_rain_names, vehicle_names = class_names(rain_json, fleet_json)

    def index(path, what, wanted, required=()):
        names = [d or f"band_{i + 1}" for i, d in enumerate(band_names(path))]
        missing = [n for n in required if n not in names]
        if missing:
            raise DataFileError(f"{what} '{path}' has no band {', '.join(missing)} (bands: {', '.join(names)}); "
                                "rerun the stage that writes it")
        return {n: (Path(path), names.index(n) + 1) for n in wanted if n in names}

    risk_path = work / "risk.tif"
    tags = risk_tags(risk_path)
    dominant_rain_names = tags.get("dominant_rain_class", dominant_rain_names)
    vehicle_names = tags.get("dominant_vehicle_class", vehicle_names)
    primary = tags.get("primary_scenario")
    names = band_names(risk_path)
    require_risk_parts(risk_path, names)
    # every band except grade / cross_slope / dominant_mechanism (not packaged) and the
    # primary scenario's own bands (hydroplaning_risk and hydroplaning_risk_film are that
    # scenario already)
    skipped = {"grade", "cross_slope", "dominant_mechanism"}
    if primary:
        skipped |= {f"hydroplaning_risk_{primary}", f"hydroplaning_risk_film_{primary}"}
    bands = index(risk_path, "risk raster", [n for n in names if n and n not in skipped], ("hydroplaning_risk",))
    risk_names = list(bands)
    grid = read_grid_spec(risk_path, what="risk raster")
    require_projected_metres(grid.crs, where=f"risk raster '{risk_path}'")
    operating_path = work / "operating.tif"
    bands.update(index(operating_path, "operating raster", ["segment_id", "station_m", "speed_kmh"], ("segment_id",)))
    require_same_grid(grid, read_grid_spec(operating_path, what="operating raster"), name_a=str(risk_path),
                      name_b=str(operating_path))
    wft_paths = []
    for name in wet_names:
        path = work / "wft" / f"wft_{name}.tif"
        what = f"WFT raster of rain class '{name}'"
        found = index(path, what, ["wft_mm", "ponded"], ("wft_mm",))
        require_same_grid(grid, read_grid_spec(path, what=what), name_a=str(risk_path), name_b=str(path))
        bands[f"wft_{name}"] = found["wft_mm"]
        if "ponded" in found:  # the same routing for every class: the union guards against mixed runs
            bands[f"ponded_{name}"] = found["ponded"]
        wft_paths.append(path)
    segments_path = work / "segments.gpkg"
    if not segments_path.is_file():
        raise DataFileError(f"segments file '{segments_path}' does not exist; run `hydrorisk operating` first")
    segments = pyogrio.read_dataframe(segments_path, layer="segments")
    if segments.crs is None:
        segments = segments.set_crs(grid.crs)
    elif segments.crs != grid.crs:
        segments = segments.to_crs(grid.crs)
    return PackageInputs(grid=grid, bands=bands, risk_names=risk_names, risk_path=risk_path,
                         operating_path=operating_path, wft_paths=wft_paths, segments=segments,
                         segments_path=segments_path, wet_names=wet_names, dominant_rain_names=dominant_rain_names,
                         vehicle_names=vehicle_names, rain_json=rain_json, fleet_json=fleet_json)


def footprint(path: str | os.PathLike, band: int, grid, *, tile: int = FOOTPRINT_TILE) -> list:
    """The *tile* × *tile* tiles of *grid* (:class:`hydrorisk_gis.ops.blocks.Tile`) where *band* of *path* has data.

    :func:`hydrorisk_gis.ops.blocks.occupied`, one tile read at a time (the stage files
    are sparse off the road: such a tile costs no decoding); every cell with data is in
    one of the tiles returned, in row-major order of the tiles.
    """
    from hydrorisk_gis.ops.blocks import occupied, plan_tiles

    tiles = [t for row in plan_tiles(grid.height, grid.width, block_rows=tile, tile_cols=tile) for t in row]
    return [t for t, keep in zip(tiles, occupied(path, band, tiles)) if keep]


def lane_tiles(data: PackageInputs) -> list | None:
    """The tiles holding a travel-lane cell (finite ``speed_kmh`` of operating.tif), or None without that band.

    Every band of risk.tif has data on lane cells only (H_P, hence H_R, its parts and
    the PM, is evaluated where the speed is finite: the potential stage's ``valid``), so
    these tiles cover them: one scan of the operating raster (sparse off the road)
    instead of one of each risk band.
    """
    if "speed_kmh" not in data.bands:
        return None
    path, band = data.bands["speed_kmh"]
    return footprint(path, band, data.grid)


def _risk_tiles(data: PackageInputs, key: str, lanes: list | None) -> list:
    if key in data.tiles:
        return data.tiles[key]
    path, band = data.bands[key]
    return lanes if lanes is not None and Path(path) == Path(data.risk_path) else footprint(path, band, data.grid)


class WindowedBands:
    """The bands of :attr:`PackageInputs.bands`, read by window (float64, NaN where nodata); files kept open."""

    def __init__(self, bands: dict):
        self.bands = dict(bands)
        self._open: dict = {}

    def __enter__(self):
        import rasterio

        try:
            for path in {p for p, _ in self.bands.values()}:
                self._open[path] = rasterio.open(path)
        except BaseException:
            self.__exit__(None, None, None)  # close what opened: __exit__ does not run when __enter__ raises
            raise
        return self

    def __exit__(self, *exc):
        for src in self._open.values():
            src.close()
        self._open = {}
        return False

    def read(self, key: str, window) -> np.ndarray:
        path, band = self.bands[key]
        return self._open[path].read(band, window=window, masked=True).astype(np.float64).filled(np.nan)


def _segment_columns(data: PackageInputs) -> tuple[dict, list]:
    """({column: band key} of the cells' quantities, the ``ponded`` band keys) of :func:`segment_cells`."""
    keys = {"hr": "hydroplaning_risk", **{f"hr_{m}": part_band(m) for m in MECHANISMS},
            **{f"wft_max_{n}_mm": f"wft_{n}" for n in data.wet_names}}
    if "min_pm_g" in data.bands:
        keys["min_pm_g"] = "min_pm_g"
    return keys, data.ponded_keys


def _tile_segment_cells(src, t, keys: dict, ponded: list, width: int) -> dict | None:
    """The cells of tile *t* with a segment: ``flat`` (row · width + col), ``segment_id``, the *keys* columns and
    ``ponded`` (when *ponded* names bands), tile-row-major; None when the tile has none."""
    seg = src.read("segment_id", t.window)
    inside = np.isfinite(seg) & (seg >= 0)
    if not inside.any():
        return None
    rows, cols = np.nonzero(inside)
    out = {"flat": (rows + t.r0).astype(np.int64) * width + (cols + t.c0), "segment_id": seg[inside].astype(np.int64)}
    for column, key in keys.items():
        out[column] = src.read(key, t.window)[inside]
    if ponded:
        flag = np.zeros(inside.shape, dtype=bool)
        for key in ponded:
            flag |= np.nan_to_num(src.read(key, t.window)) == 1
        out["ponded"] = flag[inside]
    return out


def _empty_cells(keys: dict, ponded: list) -> dict:
    cols = ("segment_id", *keys, *(["ponded"] if ponded else []))
    return {c: np.zeros(0, dtype=np.int64 if c == "segment_id" else bool if c == "ponded" else np.float64)
            for c in cols}


def segment_cells(data: PackageInputs) -> dict[str, np.ndarray]:
    """The cells with a segment (``segment_id`` >= 0), gathered tile by tile over the footprint of ``segment_id``.

    One 1-D array per quantity, in the row-major order of the grid (the input of
    :func:`hydrorisk_gis.ops.aggregate.segment_statistics_from_cells`): ``segment_id``,
    ``hr``, ``hr_<part>``, ``wft_max_<k>_mm``, ``min_pm_g`` when risk.tif has it and
    ``ponded`` (a pond in any class's WFT raster) when a WFT raster has the band.
    Memory: every pavement cell (:func:`segment_cell_batches` holds a few tiles' worth).
    """
    keys, ponded = _segment_columns(data)
    path, band = data.bands["segment_id"]
    with WindowedBands(data.bands) as src:
        pieces = [p for t in footprint(path, band, data.grid)
                  if (p := _tile_segment_cells(src, t, keys, ponded, data.grid.width)) is not None]
    if not pieces:
        return _empty_cells(keys, ponded)
    order = np.argsort(np.concatenate([p["flat"] for p in pieces]), kind="stable")
    return {c: np.concatenate([p[c] for p in pieces])[order] for c in pieces[0] if c != "flat"}


def segment_cell_batches(data: PackageInputs):
    """:func:`segment_cells` in batches: each holds every cell of its segments, in row-major order.

    The footprint tiles of ``segment_id`` are visited column by column on a grid wider
    than tall (row by row otherwise), so that a road's sections are finished a few tiles
    after they start: a first pass over ``segment_id`` finds the last tile of each
    section, and the cells of the sections finished at a tile are handed on then.
    Memory: the cells of the sections still open (those across the tiles in hand), not
    every pavement cell.  Yields at least one batch (empty when no cell has a segment).
    """
    keys, ponded = _segment_columns(data)
    path, band = data.bands["segment_id"]
    tiles = footprint(path, band, data.grid)
    wide = data.grid.width >= data.grid.height
    tiles.sort(key=(lambda t: (t.c0, t.r0)) if wide else (lambda t: (t.r0, t.c0)))
    seen, where = [], []
    with WindowedBands({"segment_id": data.bands["segment_id"]}) as src:
        for i, t in enumerate(tiles):
            seg = src.read("segment_id", t.window)
            ids = np.unique(seg[np.isfinite(seg) & (seg >= 0)]).astype(np.int64)
            seen.append(ids)
            where.append(np.full(ids.size, i, dtype=np.int64))
    ids = np.concatenate(seen) if seen else np.zeros(0, np.int64)
    known, inverse = np.unique(ids, return_inverse=True)
    last = np.full(known.size, -1, dtype=np.int64)
    np.maximum.at(last, inverse, np.concatenate(where) if where else np.zeros(0, np.int64))
    closing = np.bincount(last, minlength=len(tiles))  # sections whose last tile is each tile
    held, handed = [], False
    with WindowedBands(data.bands) as src:
        for i, t in enumerate(tiles):
            piece = _tile_segment_cells(src, t, keys, ponded, data.grid.width)
            if piece is not None:
                held.append(piece)
            if not closing[i] or not held:
                continue
            cells = {c: np.concatenate([p[c] for p in held]) for c in held[0]}
            done = last[np.searchsorted(known, cells["segment_id"])] <= i
            order = np.argsort(cells["flat"][done], kind="stable")
            yield {c: v[done][order] for c, v in cells.items() if c != "flat"}
            handed = True
            held = [{c: v[~done] for c, v in cells.items()}] if not done.all() else []
    if not handed:
        yield _empty_cells(keys, ponded)


def chosen_cells(data: PackageInputs, key: str, *, lanes: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(flat indices row · width + col, values) of the finite cells of band *key*, in row-major order.

    *lanes* (:func:`lane_tiles`): read over those tiles when *key* is a band of risk.tif.
    """
    flats, values = [], []
    with WindowedBands({key: data.bands[key]}) as src:
        for t in _risk_tiles(data, key, lanes):
            v = src.read(key, t.window)
            ok = np.isfinite(v)
            rows, cols = np.nonzero(ok)
            flats.append((rows + t.r0).astype(np.int64) * data.grid.width + (cols + t.c0))
            values.append(v[ok])
    if not flats:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    flat = np.concatenate(flats)
    order = np.argsort(flat, kind="stable")
    return flat[order], np.concatenate(values)[order]


def hotspot_cells(data: PackageInputs, key: str, *, threshold: float, quantile: float | None = None,
                  lanes: list | None = None) -> tuple[float, float, np.ndarray]:
    """(threshold used, largest finite value, sorted flat indices of the cells at or above the threshold) of
    band *key*, read tile by tile (over *lanes* when *key* is a band of risk.tif).

    The threshold is :func:`effective_hotspot_threshold` of the band's finite cells: *threshold*, or with a
    *quantile* the larger of it and that quantile (only then are the finite values gathered, 8 bytes a
    cell, for the quantile; otherwise memory is one tile and the cells above the threshold).
    """
    tiles = _risk_tiles(data, key, lanes)
    if quantile is None:
        used = effective_hotspot_threshold(np.zeros(0), threshold)
    else:
        values = []
        with WindowedBands({key: data.bands[key]}) as src:
            for t in tiles:
                v = src.read(key, t.window)
                values.append(v[np.isfinite(v)])
        used = effective_hotspot_threshold(np.concatenate(values) if values else np.zeros(0), threshold,
                                           quantile=quantile)
        del values
    largest, above = -np.inf, []
    with WindowedBands({key: data.bands[key]}) as src:
        for t in tiles:
            v = src.read(key, t.window)
            ok = np.isfinite(v)
            if not ok.any():
                continue
            largest = max(largest, float(v[ok].max()))
            rows, cols = np.nonzero(ok & (v >= used))
            above.append((rows + t.r0).astype(np.int64) * data.grid.width + (cols + t.c0))
    above = np.sort(np.concatenate(above)) if above else np.zeros(0, dtype=np.int64)
    return used, (largest if np.isfinite(largest) else float("nan")), above


def tiled_hotspots(data: PackageInputs, *, above: np.ndarray, threshold: float, on: str, min_area_m2: float,
                   largest: float = float("nan")):
    """:func:`hydrorisk_gis.ops.aggregate.find_hotspots` on the cells *above* the threshold, one window per hotspot.

    *above* holds the sorted flat indices (row · width + col) of the cells where the
    chosen part reaches *threshold*.  Their 4-connected components
    (:func:`~hydrorisk_gis.ops.aggregate.cell_components`) are the hotspots; each is
    found in the window of its bounding box (the other regions' cells masked out), and
    the hotspots are ranked together (:func:`~hydrorisk_gis.ops.aggregate.rank_hotspot_frame`):
    the same table and polygons as on the whole grid, with memory that follows the
    hotspots, not the grid's box. Without a hotspot the log says why (no cell at the
    threshold — *largest* is then the chosen part's largest value — or no group of them
    as large as *min_area_m2*).
    """
    import pandas as pd
    from rasterio.windows import Window

    from hydrorisk_gis.ops.aggregate import cell_components, find_hotspots, log_no_hotspot, rank_hotspot_frame

    grid = data.grid
    width = grid.width
    cell_area_m2 = abs(grid.transform.a * grid.transform.e - grid.transform.b * grid.transform.d)
    parts_keys = {m: part_band(m) for m in MECHANISMS}
    optional = {k: k for k in ("dominant_rain_class", "dominant_vehicle_class", "min_pm_g", "station_m")
                if k in data.bands}
    chosen_key = parts_keys["film"] if on == "film" else "hydroplaning_risk"

    def call(arrays, origin, quiet=False):
        return find_hotspots(arrays["hydroplaning_risk"], transform=grid.transform, crs=grid.crs, threshold=threshold,
                             hr_parts={m: arrays[k] for m, k in parts_keys.items()}, on=on, min_area_m2=min_area_m2,
                             dominant_rain_class=arrays.get("dominant_rain_class"),
                             dominant_vehicle_class=arrays.get("dominant_vehicle_class"),
                             rain_class_names=data.dominant_rain_names, vehicle_class_names=data.vehicle_names,
                             station_m=arrays.get("station_m"), segment_id_grid=arrays["segment_id"],
                             min_pm_g=arrays.get("min_pm_g"), segments=data.segments, origin=origin, quiet=quiet)

    labels = cell_components(above, width)
    frames = []
    largest_group = 0  # cells of the largest 4-connected group at or above the threshold
    if labels.size:
        rows, cols = above // width, above % width
        starts = np.flatnonzero(np.r_[True, np.diff(np.sort(labels)) != 0])
        by_label = np.argsort(labels, kind="stable")
        with WindowedBands(data.bands) as src:
            for k, s0 in enumerate(starts):
                s1 = starts[k + 1] if k + 1 < len(starts) else labels.size
                members = by_label[s0:s1]
                largest_group = max(largest_group, int(members.size))
                if members.size * cell_area_m2 < float(min_area_m2):
                    continue
                r0, r1 = int(rows[members].min()), int(rows[members].max()) + 1
                c0, c1 = int(cols[members].min()), int(cols[members].max()) + 1
                window = Window(c0, r0, c1 - c0, r1 - r0)
                keys = ["hydroplaning_risk", *parts_keys.values(), "segment_id", *optional]
                arrays = {key: src.read(key, window) for key in dict.fromkeys(keys)}
                own = np.zeros((r1 - r0, c1 - c0), dtype=bool)
                own[rows[members] - r0, cols[members] - c0] = True
                arrays[chosen_key] = np.where(own, arrays[chosen_key], np.nan)  # the other regions' cells out
                frames.append(call(arrays, (r0, c0)))
    frames = [f for f in frames if len(f)]
    if not frames:
        log_no_hotspot("the film part of H_R" if on == "film" else "H_R", threshold, n_above=int(above.size),
                       largest_group_m2=largest_group * cell_area_m2, min_area_m2=float(min_area_m2),
                       largest=largest)
        nothing = {key: np.full((1, 1), np.nan) for key in ["hydroplaning_risk", *parts_keys.values(), "segment_id",
                                                            *optional]}
        return call(nothing, (0, 0), quiet=True)
    merged = pd.concat(frames, ignore_index=True)
    for column in ("mechanism", "rain_class", "vehicle_class", "cause", "road_id"):
        # the dtype find_hotspots infers from the whole list (one frame of None alone would make it object)
        merged[column] = pd.Series([None if pd.isna(v) else v for v in merged[column]], index=merged.index)
    return rank_hotspot_frame(merged, on)


def _packaged_risk_names(data: PackageInputs) -> list[str]:
    return [name for name in data.risk_names if name.startswith("hydroplaning_risk") or name == "min_pm_g"]


def packaged_tiles(data: PackageInputs, *, lanes: list | None = None) -> dict[str, list]:
    """{band key: tiles} of the packaged grids: the risk bands' (*lanes*, :func:`lane_tiles`, when given) and
    each ``wft_<k>``'s, where its ``wft_mm`` has data (the film may reach past the lanes)."""
    keys = [*_packaged_risk_names(data), *(f"wft_{name}" for name in data.wet_names)]
    return {key: _risk_tiles(data, key, lanes) for key in keys}


def band_sources(data: PackageInputs, *, lanes: list | None = None, tiles: dict | None = None) -> tuple[dict, dict]:
    """({risk band: BandSource}, {rain class: BandSource of its wft_mm}): the packaged grids, read over their tiles.

    The tiles are those of *tiles* (:func:`packaged_tiles`) when given, else found here:
    the risk bands' are *lanes* (:func:`lane_tiles`) when given; each WFT raster's are
    those where its ``wft_mm`` has data (the film may reach past the lanes).
    """
    from hydrorisk_gis.io.geopackage import BandSource

    tiles = tiles if tiles is not None else packaged_tiles(data, lanes=lanes)

    def source(key):
        path, band = data.bands[key]
        return BandSource(path, band, data.grid.shape, tuple(t.window for t in tiles[key]))

    risk = {name: source(name) for name in _packaged_risk_names(data)}
    return risk, {name: source(f"wft_{name}") for name in data.wet_names}


@contextlib.contextmanager
def staging_folder(output: str | os.PathLike):
    """A temporary folder beside *output* (``.<stem>.stage_<host>_<pid>_<random>``) for the staged layers.

    :func:`hydrorisk_gis.io.atomic.run_folder`: removed whatever ends the block (an error,
    or SIGTERM, which the CLI turns into SystemExit); the folders killed runs on this host
    left (SIGKILL) are removed first, never a live run's.
    """
    from hydrorisk_gis.io.atomic import ensure_writable_dir, run_folder

    output = Path(output)
    ensure_writable_dir(output.parent, what=f"folder of output '{output.name}'")
    with run_folder(output.parent, f".{output.stem}.stage_") as folder:
        yield folder


def staged_inputs(data: PackageInputs, layers: list, staged: list, tiles: dict) -> PackageInputs:
    """*data* with the bands that *staged* copies (:func:`hydrorisk_gis.io.geopackage.stage_layers` of *layers*)
    read from the staged files, over their *tiles* (:func:`packaged_tiles`).

    The segment statistics and hotspots then read the uncompressed copies instead of
    inflating risk.tif and the WFT rasters again: the same values (a staged file holds
    the source's float32 values, nodata where the source has nodata; only a value of
    ±inf or of −9999 exactly, which no H_R, PM or WFT takes, would read as nodata).
    """
    from hydrorisk_gis.io.geopackage import BandSource

    moved = {(Path(a.values.path), a.values.band): Path(b.values.path) for a, b in zip(layers, staged)
             if isinstance(a.values, BandSource) and isinstance(b.values, BandSource) and b.values.staged
             and not a.values.staged}
    bands, known = {}, {}
    for key, (path, band) in data.bands.items():
        target = moved.get((Path(path), band))
        bands[key] = (target, 1) if target is not None else (path, band)
        if target is not None and key in tiles:
            known[key] = tiles[key]
    return dataclasses.replace(data, bands=bands, tiles={**data.tiles, **known})


def raster_layers(risk: dict, wft: dict, wet_names: list[str]) -> list:
    """The grids written as raster tables and GeoTIFFs, each with its unit, description and title.

    *risk* (band name of risk.tif -> grid) and *wft* (rain class -> grid) hold arrays or
    :class:`~hydrorisk_gis.io.geopackage.BandSource` (read window by window when written).
    """
    from hydrorisk_gis.io.geopackage import RasterLayer

    hr_parts = {m: risk[part_band(m)] for m in MECHANISMS}
    layers = [RasterLayer("hydroplaning_risk_film", hr_parts["film"], HR_UNIT,
                          "Film part of H_R, primary scenario: hydroplaning proper, the water film above the "
                          "wet-grip range lifting the tire (seed Eq. 14, DESIGN §5)",
                          "H_R film part — hydroplaning (probability per pass)", visible=True),
              RasterLayer("hydroplaning_risk", risk["hydroplaning_risk"], HR_UNIT,
                          "Hydroplaning risk H_R per cell, primary scenario, all mechanisms (seed Eq. 14)",
                          "H_R total (probability per pass)"),
              RasterLayer("hydroplaning_risk_wet_grip", hr_parts["wet_grip"], HR_UNIT,
                          "Wet-grip part of H_R, primary scenario: raining, film within the wet-grip range, "
                          "friction loss without lift (DESIGN §5)",
                          "H_R wet-grip part (probability per pass)"),
              RasterLayer("hydroplaning_risk_dry", hr_parts["dry"], HR_UNIT,
                          "Dry part of H_R, primary scenario: the dry class (not raining) of Eq. 14",
                          "H_R dry part (probability per pass)")]
    bands = classify_risk_bands(list(risk))
    for band in bands["scenario"]:
        scenario = band[len("hydroplaning_risk_"):]
        layers.append(RasterLayer(band, risk[band], HR_UNIT,
                                  f"Hydroplaning risk H_R per cell, scenario {scenario} (seed Eq. 14)",
                                  f"H_R {scenario} (probability per pass)"))
    for band in bands["scenario_film"]:
        scenario = band[len("hydroplaning_risk_film_"):]
        layers.append(RasterLayer(band, risk[band], HR_UNIT,
                                  f"Film part of H_R, scenario {scenario} (hydroplaning proper, DESIGN §5)",
                                  f"H_R film part {scenario} (probability per pass)"))
    for name in wet_names:
        layers.append(RasterLayer(f"wft_{name}", wft[name], "mm",
                                  f"Water film thickness above the texture, rain class {name}",
                                  f"WFT {name} (mm)"))
    if risk.get("min_pm_g") is not None:
        layers.append(RasterLayer("min_pm", risk["min_pm_g"], "g",
                                  "Minimum performance margin over the fleet and WFT classes (seed Eq. 5)",
                                  "Minimum PM (g)"))
    return layers


def config_metadata(config_path) -> tuple[dict[str, str], dict[str, str]]:
    """({path: text}, {path: sha256}) of the workflow config file(s), each checked to be a YAML mapping."""
    import yaml

    from hydrorisk_gis.io.atomic import sha256_of

    paths = [config_path] if isinstance(config_path, (str, os.PathLike)) else list(config_path)
    texts, sums = {}, {}
    for path in map(Path, paths):
        if not path.is_file():
            raise DataFileError(f"config file '{path}' does not exist; give the workflow config (--config)")
        try:
            text = path.read_text(encoding="utf-8")
            parsed = yaml.safe_load(text)
        except (UnicodeDecodeError, yaml.YAMLError) as exc:
            reason = str(exc).splitlines()[0]
            raise DataFileError(f"config file '{path}' (--config) is not YAML ({reason}); give the workflow "
                                "config, e.g. config/demo.yaml") from None
        if not isinstance(parsed, dict):
            raise DataFileError(f"config file '{path}' (--config) is not a YAML mapping of keys; give the "
                                "workflow config, e.g. config/demo.yaml")
        texts[str(path)] = text
        sums[str(path)] = sha256_of(path)
    return texts, sums


def write_csv(frame, path: Path) -> Path:
    """Write *frame* as UTF-8 CSV (no index, empty cells for missing values), atomically."""
    from hydrorisk_gis.io.atomic import atomic_output

    with atomic_output(path) as tmp:
        frame.to_csv(tmp, index=False, encoding="utf-8", lineterminator="\n")
    return path


def build_package(work: str | os.PathLike, *, output: str | os.PathLike, rasters_dir: str | os.PathLike | None = None,
                  tables_dir: str | os.PathLike | None = None, config_path=None,
                  hotspot_threshold: float | None = DEFAULT_HOTSPOT_THRESHOLD, hotspot_on: str = "film",
                  hotspot_min_area_m2: float = 0.5, hotspot_quantile: float | None = None,
                  rank_by: str = "hr_film_p95", units: str = "si", project_name: str = "risk",
                  region: str | None = None, timestamp: str | None = None) -> dict:
    """Build ``risk.gpkg``, ``rasters/`` and ``tables/`` from a work folder.

    Parameters
    ----------
    work : path-like
        ``results/<region>/work`` with the upstream stage files.
    output : path-like
        ``results/<region>/risk.gpkg``.
    rasters_dir : path-like, optional
        Folder of the Cloud-Optimized GeoTIFFs and .qml sidecars (default:
        ``rasters/`` beside *output*).
    tables_dir : path-like, optional
        Folder of ``segments.csv`` and ``hotspots.csv`` (default: ``tables/`` beside
        *output*).
    config_path : path-like or list of path-like, optional
        The workflow config file(s) (the default one and any ``--configfile``
        overrides, in order); stored verbatim in ``run_metadata`` and checksummed.
    hotspot_threshold : float, optional
        Value of the part chosen by *hotspot_on* (probability per pass) at or above
        which a cell is part of a hotspot; default 0.01
        (:data:`~hydrorisk_gis.ops.aggregate.DEFAULT_HOTSPOT_THRESHOLD`, one pass in a
        hundred, whichever part); None means that default too.
    hotspot_on : {"film", "total"}
        Build (and rank) the hotspots on the film part of H_R (hydroplaning proper)
        or on the total.
    hotspot_min_area_m2 : float
        Smallest hotspot kept (m²).
    hotspot_quantile : float, optional
        When given (in (0, 1)), the hotspot threshold is raised to this quantile of the
        chosen part over the pavement cells if that is larger: hotspots are then the
        worst (1 − q) share of the pavement, for regions where that part exceeds the
        absolute threshold almost everywhere.  The threshold used is stored in
        ``run_metadata``.
    rank_by : str
        Segment column ranked (see :func:`hydrorisk_gis.ops.aggregate.segment_statistics`).
    units : {"si", "us"}
        Units of the agency tables (CSV files and ``segments_table`` /
        ``hotspots_table``): SI (m, m², mm, km/h) or US customary (ft, ft², in, mph);
        the mileposts are in the network's own unit either way.
    project_name : str
        Name of the QGIS project stored in the GeoPackage.
    region : str, optional
        Region name for the project title and metadata.
    timestamp : str, optional
        ISO 8601 UTC time (or ``@<seconds>``) stamped in the GeoPackage and in
        run_metadata ``created_utc``; default ``SOURCE_DATE_EPOCH``, else the newest
        input file (:func:`hydrorisk_gis.io.geopackage.run_timestamp`).

    Returns
    -------
    dict
        Summary: counts, paths, the threshold used and the largest value of the chosen
        part, the milepost reference, and timing.
    """
    from hydrorisk_gis.io.rasters import gdal_cache

    # GDAL's block cache (default 5 % of the RAM) would keep every decoded block read or written: each
    # block is used once here (risk.tif's pixel-interleaved blocks hold all its bands: 14 per tile read).
    # The staged layers (stage_layers) go to a temporary folder beside the output, removed by *cleanup* at the end.
    with gdal_cache(GDAL_CACHE_MB), contextlib.ExitStack() as cleanup:
        return _build_package(work, cleanup=cleanup, output=output, rasters_dir=rasters_dir, tables_dir=tables_dir,
                              config_path=config_path, hotspot_threshold=hotspot_threshold, hotspot_on=hotspot_on,
                              hotspot_min_area_m2=hotspot_min_area_m2, hotspot_quantile=hotspot_quantile,
                              rank_by=rank_by, units=units, project_name=project_name, region=region,
                              timestamp=timestamp)


def _build_package(work, *, cleanup, output, rasters_dir, tables_dir, config_path, hotspot_threshold, hotspot_on,
                   hotspot_min_area_m2, hotspot_quantile, rank_by, units, project_name, region, timestamp) -> dict:
    from hydrorisk_gis.io.atomic import output_set, sha256_of
    from hydrorisk_gis.io.geopackage import (run_timestamp, stage_layers, write_qml_sidecar, write_risk_geopackage,
                                             write_tiled_geotiff)
    from hydrorisk_gis.ops.agency_tables import check_units, hotspots_table, segments_table
    from hydrorisk_gis.ops.aggregate import hotspot_threshold_for, segment_statistics_from_cells

    t0 = time.perf_counter()
    check_units(units)
    work = Path(work)
    output = Path(output)
    rasters_dir = Path(rasters_dir) if rasters_dir is not None else output.parent / "rasters"
    tables_dir = Path(tables_dir) if tables_dir is not None else output.parent / "tables"
    threshold_given = hotspot_threshold_for(hotspot_on, hotspot_threshold)
    data = read_package_inputs(work)
    reference = network_reference(work)
    grid = data.grid
    config_texts, config_sums = config_metadata(config_path) if config_path is not None else ({}, {})

    # every grid is read tile by tile over the tiles holding its data (the road's footprint), not the box;
    # the packaged grids are staged first (each block of risk.tif and of the WFT rasters decoded once) and
    # everything after reads the staged, uncompressed copies
    lanes = lane_tiles(data)
    tiles = packaged_tiles(data, lanes=lanes)
    stage = cleanup.enter_context(staging_folder(output))
    sources = raster_layers(*band_sources(data, tiles=tiles), data.wet_names)
    layers = stage_layers(sources, grid, stage)
    data = staged_inputs(data, sources, layers, tiles)  # the staged bands come with their tiles
    threshold_used, chosen_max, above = hotspot_cells(
        data, part_band("film") if hotspot_on == "film" else "hydroplaning_risk", threshold=threshold_given,
        quantile=hotspot_quantile, lanes=lanes)
    seg_stats = segment_statistics_from_cells(data.segments, segment_cell_batches(data),
                                              cell_area_m2=grid.resolution_m ** 2, rank_by=rank_by)
    hotspots = tiled_hotspots(data, above=above, threshold=threshold_used, on=hotspot_on,
                              min_area_m2=hotspot_min_area_m2, largest=chosen_max)
    del above
    part_text = "the film part of H_R" if hotspot_on == "film" else "H_R"
    if len(hotspots) == 0 and chosen_max < threshold_used:
        log.warning("no hotspot: %s is at most %.3g per pass, below the threshold %.3g; lower "
                    "package.hotspot_threshold (--hotspot-threshold) to map the worst cells anyway",
                    part_text, chosen_max, threshold_used)
    seg_table = segments_table(seg_stats, crs=grid.crs, units=units, milepost_units=reference["units"])
    hot_table = hotspots_table(hotspots, crs=grid.crs, units=units, milepost_units=reference["units"])

    inputs = [data.risk_path, data.operating_path, data.segments_path, work / "rain_classes.json", work / "fleet.json",
              *data.wft_paths]
    inputs += [p for p in (work / "pavement_mask.tif", work / "operating.json") if p.is_file()]
    milepost_text = (f"network column {reference['column']} ({reference['units']}); stations_m = milepost x "
                     "metres per unit + distance along the feature" if reference["units"]
                     else "none: no begin_station mapped, stations count from each feature's start")
    configs = [config_path] if isinstance(config_path, (str, os.PathLike)) else list(config_path or [])
    stamp, stamp_source = run_timestamp(timestamp, inputs=[*inputs, *configs])
    metadata: dict[str, dict[str, str]] = {
        "run": {"created_utc": stamp.isoformat(timespec="seconds"), "created_utc_source": stamp_source,
                "region": region or "", "command": " ".join(sys.argv),
                "hotspot_on": hotspot_on,
                "hotspot_threshold_hr": repr(threshold_given),
                "hotspot_quantile": "" if hotspot_quantile is None else repr(hotspot_quantile),
                "hotspot_threshold_used_hr": repr(threshold_used), "hotspot_part_max_hr": repr(chosen_max),
                "hotspot_min_area_m2": repr(hotspot_min_area_m2),
                "segment_rank_by": rank_by, "crs": grid.crs.to_string(), "resolution_m": repr(grid.resolution_m),
                "table_units": units, "milepost_reference": milepost_text,
                "h_r_meaning": "probability of hydroplaning per vehicle pass, over the fleet and all weather "
                               "(dry class included), seed Eq. 14",
                "h_r_parts": "H_R = dry + wet_grip + film: the Eq. 14 terms of the dry class (dry), of rain "
                             "classes whose film above the texture is within the wet-grip range (wet_grip: "
                             "friction loss without lift) and of thicker films (film: hydroplaning proper); "
                             "each a probability per pass over the year's weather",
                "exposures_definition": "exposures_per_year = lane_aadt * 365 * hr_mean (expected passes per "
                                        "year meeting the hydroplaning condition on the segment); "
                                        "film_exposures_per_year = lane_aadt * 365 * hr_film_mean"},
        "input_sha256": {str(p): sha256_of(p) for p in inputs},
        "version": package_versions(),
        "rain_classes": {c["name"]: json.dumps(c, sort_keys=True) for c in data.rain_json.get("classes", [])},
        "fleet": {c["name"]: json.dumps(c, sort_keys=True) for c in data.fleet_json.get("classes", [])},
    }
    if config_texts:
        metadata["config"] = config_texts
        metadata["input_sha256"].update(config_sums)

    title = f"hydrorisk-gis risk — {region}" if region else "hydrorisk-gis risk"
    tables = {"segments_table": (seg_table, TABLE_DESCRIPTIONS["segments_table"]),
              "hotspots_table": (hot_table, TABLE_DESCRIPTIONS["hotspots_table"])}
    csvs = {"segments": tables_dir / "segments.csv", "hotspots": tables_dir / "hotspots.csv"}
    with output_set() as written:
        written.append(write_risk_geopackage(output, segments=seg_stats, hotspots=hotspots, rasters=layers, grid=grid,
                                             metadata=metadata, tables=tables, project_name=project_name,
                                             project_title=title, timestamp=stamp))
        written.append(write_csv(seg_table, csvs["segments"]))
        written.append(write_csv(hot_table, csvs["hotspots"]))
        for layer in layers:
            tif = write_tiled_geotiff(rasters_dir / f"{layer.name}.tif", layer, grid)  # copied from the staged file
            written.append(tif)
            written.append(write_qml_sidecar(tif, layer.name))
    return {"cells": int(grid.width * grid.height), "segments": int(len(seg_stats)), "hotspots": int(len(hotspots)),
            "hotspot_on": hotspot_on, "hotspot_threshold_used": threshold_used, "hotspot_part_max": chosen_max,
            "rasters": [layer.name for layer in layers], "output": str(output), "rasters_dir": str(rasters_dir),
            "tables": {k: str(v) for k, v in csvs.items()}, "units": units,
            "milepost_units": reference["units"], "seconds": time.perf_counter() - t0}
