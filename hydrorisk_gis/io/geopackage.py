"""The risk GeoPackage (``results/<region>/risk.gpkg``, DESIGN §8) and its GeoTIFF twins.

Contents of the file written by :func:`write_risk_geopackage`:

* vector layers ``segments`` (LineString) and ``hotspots`` (Polygon), via pyogrio;
* raster tables (GeoPackage tiled gridded coverage, Float32 TIFF tiles, nodata
  −9999): ``hydroplaning_risk`` and its parts ``hydroplaning_risk_film``,
  ``hydroplaning_risk_wet_grip``, ``hydroplaning_risk_dry``, one ``wft_<k>`` per rain
  class, ``min_pm`` and any other grids given, via rasterio's GDAL GPKG raster driver
  (``RASTER_TABLE``, ``APPEND_SUBDATASET=YES``, ``TILE_FORMAT=TIFF``), with the unit,
  field name and quantity of each grid in ``gpkg_2d_gridded_coverage_ancillary``
  (``UOM``, ``FIELD_NAME``, ``QUANTITY_DEFINITION``; cells as areas,
  ``GRID_CELL_ENCODING=grid-value-is-area``) and every zoom level of the tile matrix
  set filled: overviews at factors 2, 4, … down to one 256 × 256 tile, averaged over
  the cells with data (:func:`hydrorisk_gis.io.rasters.overview_factors`);
* non-spatial attribute tables given by the caller (``segments_table``,
  ``hotspots_table``: the agency tables, :mod:`hydrorisk_gis.ops.agency_tables`);
* the attribute table ``run_metadata`` (``key``, ``value``, ``kind``: the config,
  sha256 of every input, package versions, creation time);
* ``layer_styles`` with one default QGIS style (``useAsDefault`` = 1) per vector
  layer (segments graduated on ``hr_film_p95``, hotspots categorized by
  ``mechanism``), in the layout QGIS's OGR provider creates and queries
  (``f_table_schema`` = '' and ``f_geometry_column`` = 'geom' are part of its look-up);
* ``qgis_projects`` with a project showing every layer styled
  (:mod:`hydrorisk_gis.io.qgis_project`).

Every time stamp in the file — ``gpkg_contents.last_change`` (GDAL's
``OGR_CURRENT_DATE``), ``layer_styles.update_time``, the stored project's
``last_modified_time`` and ``saveDateTime`` — is the one *timestamp* given to
:func:`write_risk_geopackage` (see :func:`run_timestamp`: ``--timestamp`` /
``package.timestamp``, else ``SOURCE_DATE_EPOCH``, else the newest input), so the same
inputs give the same contents (docs/reliability.md §4).

The file is GeoPackage 1.3 (``VERSION=1.3``): the GDAL bundled with rasterio writes
1.4 by default, which GDAL 3.6 (Debian's, used by QGIS 3.22) opens with the warning
"may only be partially supported".  The whole file is built under a temporary name
beside the target and moved into place only when complete.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sqlite3
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import ConfigError, DataFileError, GridMismatchError
from hydrorisk_gis.io.atomic import DISK_FULL_ERRNOS, atomic_output, disk_full_message
from hydrorisk_gis.io.qgis_project import ProjectLayer, project_qgs_xml, project_qgz_bytes, store_project
from hydrorisk_gis.io.qgis_styles import (VECTOR_STYLES, pseudocolor_raster_qml, ramp_for, vector_style,
                                          vector_style_sld)
from hydrorisk_gis.io.rasters import COG_BLOCK, COG_OPTIONS, GridSpec, gtiff_profile, overview_factors

log = logging.getLogger(__name__)

#: GeoPackage version written (GDAL 3.6 warns on 1.4).
GPKG_VERSION = "1.3"
#: Nodata of the raster tables and GeoTIFFs.
NODATA = -9999.0
#: Name of the project stored in the GeoPackage.
DEFAULT_PROJECT_NAME = "risk"
#: GDAL configuration while the raster tables are written; neither changes a byte of the tables.
#: ``GDAL_VALIDATE_CREATION_OPTIONS=NO``: the GPKG driver encodes every tile as a small TIFF
#: through GDAL's GTiff driver, which otherwise parses its creation-option list (XML) again for
#: each tile (about 15 % of the raster tables' time; the options here are fixed, tested ones).
#: ``OGR_SQLITE_SYNCHRONOUS=OFF``: SQLite does not wait for each commit to reach the disk; safe
#: because the GeoPackage is built under a temporary name and moved into place when complete.
RASTER_TABLE_GDAL_CONFIG = {"GDAL_VALIDATE_CREATION_OPTIONS": "NO", "OGR_SQLITE_SYNCHRONOUS": "OFF"}


def _parse_time(text: str, what: str) -> datetime:
    """An ISO 8601 time (``2024-03-12T00:00:00Z``; no zone = UTC) or ``@<seconds since 1970>``, in UTC."""
    text = str(text).strip()
    try:
        if text.startswith("@"):
            return datetime.fromtimestamp(int(text[1:]), tz=timezone.utc)
        when = datetime.fromisoformat(text)
    except (ValueError, OverflowError, OSError):
        raise ConfigError(f"{what} {text!r} is not a time; give an ISO 8601 UTC time such as 2024-03-12T00:00:00Z "
                          "or @<seconds since 1970-01-01>") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return when.astimezone(timezone.utc)


def run_timestamp(given: str | None = None, *, inputs=()) -> tuple[datetime, str]:
    """The time stamped in a GeoPackage, and where it came from.

    In order: *given* (``hydrorisk package --timestamp``, config ``package.timestamp``);
    the ``SOURCE_DATE_EPOCH`` environment variable (seconds since 1970, the
    reproducible-builds convention, https://reproducible-builds.org/specs/source-date-epoch/);
    else the newest modification time of the existing files in *inputs* (the data the
    file is made from: rerunning only the packaging gives the same stamps); else the
    wall clock.  Whole seconds, UTC.

    Returns
    -------
    (datetime, str)
        The time (UTC, microseconds 0) and its source: ``"--timestamp"``,
        ``"SOURCE_DATE_EPOCH"``, ``"newest input"`` or ``"wall clock"``.
    """
    if given is not None and str(given).strip():
        when, source = _parse_time(given, "package timestamp (--timestamp / package.timestamp)"), "--timestamp"
    elif os.environ.get("SOURCE_DATE_EPOCH", "").strip():
        epoch = os.environ["SOURCE_DATE_EPOCH"].strip()
        if not epoch.isdigit():
            raise ConfigError(f"environment variable SOURCE_DATE_EPOCH={epoch!r} is not a whole number of seconds "
                              "since 1970-01-01; set it to e.g. $(date +%s) or unset it")
        when, source = _parse_time(f"@{epoch}", "SOURCE_DATE_EPOCH"), "SOURCE_DATE_EPOCH"
    else:
        times = [Path(p).stat().st_mtime for p in inputs if Path(p).is_file()]
        if times:
            when, source = datetime.fromtimestamp(int(max(times)), tz=timezone.utc), "newest input"
        else:
            when, source = datetime.now(timezone.utc), "wall clock"
    return when.replace(microsecond=0), source


def _gdal_time(when: datetime) -> str:
    """``OGR_CURRENT_DATE`` text: the GeoPackage's ``last_change`` format (``%Y-%m-%dT%H:%M:%S.000Z``)."""
    return when.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.000Z")


@contextlib.contextmanager
def _gdal_current_date(when: datetime):
    """Make GDAL (rasterio's and pyogrio's, which may be two libraries) stamp *when* as the current date.

    pyogrio's GDAL also gets ``OGR_SQLITE_SYNCHRONOUS=OFF`` meanwhile (see
    :data:`RASTER_TABLE_GDAL_CONFIG`: the file is a temporary until complete).
    """
    import pyogrio
    import rasterio

    text = _gdal_time(when)
    keys = ("OGR_CURRENT_DATE", "OGR_SQLITE_SYNCHRONOUS")
    before = {key: pyogrio.get_gdal_config_option(key) for key in keys}
    pyogrio.set_gdal_config_options({"OGR_CURRENT_DATE": text, "OGR_SQLITE_SYNCHRONOUS": "OFF"})
    try:
        with rasterio.Env(OGR_CURRENT_DATE=text):
            yield
    finally:
        pyogrio.set_gdal_config_options(before)


@dataclass(frozen=True)
class BandSource:
    """One band of a GeoTIFF on the working grid, read window by window when it is written.

    Attributes
    ----------
    path : Path
        The file (e.g. ``work/risk.tif``).
    band : int
        Band index (1-based).
    shape : (int, int)
        Shape of the grid (rows, columns).
    windows : tuple of rasterio.windows.Window
        Windows that hold every cell with data (the tiles of the road's footprint,
        :func:`hydrorisk_gis.ops.package.footprint`); the cells outside them are nodata
        and are not read or written (the written files leave those blocks out, sparse).
    staged : bool
        The file is the layer's own COG source written by :func:`stage_layers` (one
        uncompressed Float32 band, :data:`NODATA`, the layer's name, unit and
        description): :func:`write_tiled_geotiff` copies it as it is.
    """

    path: Path
    band: int
    shape: tuple[int, int]
    windows: tuple
    staged: bool = False

    def blocks(self):
        """Yield ``(window, values)``: float64, NaN where nodata, over :attr:`windows` in order."""
        import rasterio

        with rasterio.open(self.path) as src:
            for window in self.windows:
                yield window, src.read(self.band, window=window, masked=True).astype(np.float64).filled(np.nan)


def _layer_shape(layer) -> tuple:
    return tuple(layer.values.shape) if isinstance(layer.values, BandSource) else np.shape(layer.values)


def _layer_blocks(layer):
    """``(window, float32 values with NODATA)`` of a layer: its source's windows, or one window of the whole array."""
    from rasterio.windows import Window

    if isinstance(layer.values, BandSource):
        pieces = layer.values.blocks()
    else:
        values = np.asarray(layer.values)
        pieces = [(Window(0, 0, values.shape[1], values.shape[0]), values)]
    for window, values in pieces:
        yield window, np.where(np.isfinite(values), values, NODATA).astype(np.float32)


@dataclass(frozen=True)
class RasterLayer:
    """One grid written as a raster table and as a GeoTIFF.

    Attributes
    ----------
    name : str
        Table / file name (``hydroplaning_risk``, ``hydroplaning_risk_film``, ``wft_<k>``, ``min_pm``).
    values : ndarray (H, W) or BandSource
        Values, NaN where there is no data; or the band of a file they are read from,
        window by window (:class:`BandSource`: memory of one tile, not of the grid).
    units : str
        Unit of the values (``"probability per pass"``, ``"mm"``, ``"g"``).
    description : str
        One line for ``gpkg_contents.description`` / the band description.
    title : str
        Layer name in the stored QGIS project (with the unit).
    visible : bool
        Checked when the project opens.
    """

    name: str
    values: np.ndarray
    units: str
    description: str
    title: str
    visible: bool = False


def _geometry_type(gdf, single: str) -> str:
    """OGR geometry type of a layer: *single* (e.g. ``"LineString"``), or its Multi form if any feature is multi."""
    kinds = set(gdf.geom_type.dropna().unique()) if len(gdf) else set()
    return f"Multi{single}" if any(k.startswith("Multi") for k in kinds) else single


def _write_vector(path: Path, gdf, layer: str, *, geometry_type: str, first: bool) -> None:
    import pyogrio

    options = {"dataset_options": {"VERSION": GPKG_VERSION}} if first else {"append": False}
    pyogrio.write_dataframe(gdf, path, layer=layer, driver="GPKG", geometry_type=geometry_type,
                            promote_to_multi=False, **options)


def _write_table(path: Path, frame, layer: str, *, fid: str = "fid", description: str | None = None) -> None:
    import pyogrio

    options = {"FID": fid}
    if description:
        options["DESCRIPTION"] = description
    pyogrio.write_dataframe(frame, path, layer=layer, driver="GPKG", layer_options=options)


def _write_raster_table(path: Path, layer: RasterLayer, grid: GridSpec) -> None:
    """Append *layer* as a gridded-coverage raster table with its unit and every zoom level filled."""
    import rasterio
    from rasterio.enums import Resampling

    with rasterio.Env(**RASTER_TABLE_GDAL_CONFIG), \
            rasterio.open(path, "w", driver="GPKG", width=grid.width, height=grid.height, count=1, dtype="float32",
                       crs=grid.crs, transform=grid.transform, nodata=NODATA, RASTER_TABLE=layer.name,
                       RASTER_IDENTIFIER=layer.name, RASTER_DESCRIPTION=f"{layer.description} ({layer.units})",
                       APPEND_SUBDATASET="YES", TILE_FORMAT="TIFF", BLOCKSIZE=COG_BLOCK, UOM=layer.units,
                       FIELD_NAME=layer.name, QUANTITY_DEFINITION=layer.description,
                       GRID_CELL_ENCODING="grid-value-is-area") as dst:
        for window, data in _layer_blocks(layer):  # tiles never written are not stored: nodata
            dst.write(data, 1, window=window)
        # The tile matrix set lists the coarser zoom levels (GDAL registers them at
        # creation) but holds tiles only at the finest: fill them, averaging the cells
        # with data (the open dataset knows the nodata value given at creation).
        factors = overview_factors(grid.width, grid.height)
        if factors:
            dst.build_overviews(factors, Resampling.average)
    # GDAL's GPKG driver does not store the nodata value set at creation (the coverage's
    # ancillary row does not exist yet), so record it where the gridded-coverage extension
    # keeps it: gpkg_2d_gridded_coverage_ancillary.data_null (GDAL reads it back as nodata).
    with sqlite3.connect(path) as db:
        db.execute("PRAGMA synchronous = OFF")  # as OGR_SQLITE_SYNCHRONOUS: the file is a temporary until complete
        db.execute("UPDATE gpkg_2d_gridded_coverage_ancillary SET data_null = ? WHERE tile_matrix_set_name = ?",
                   (NODATA, layer.name))
    db.close()


def _cog_source_profile(grid: GridSpec) -> dict:
    """rasterio profile of a COG's source: one Float32 band, :data:`NODATA`, tiled 256 × 256, uncompressed, sparse."""
    return dict(gtiff_profile(grid, 1, dtype="float32", nodata=NODATA, always_tiled=True), compress="none",
                SPARSE_OK="TRUE")  # written once, read once or twice: no inflate


def _describe_cog_source(dst, layer: RasterLayer) -> None:
    """The band's name, unit and ``description`` tag, which the COG copies."""
    dst.set_band_description(1, layer.name)
    dst.set_band_unit(1, layer.units)
    dst.update_tags(1, description=layer.description)


def _stage_group(path: Path, windows: tuple, layers: list[RasterLayer], targets: list[Path], profile: dict) -> None:
    """Stage *layers* (bands of *path* over *windows*) into *targets*: each window read once for all the bands."""
    from contextlib import ExitStack

    import rasterio

    bands = [layer.values.band for layer in layers]
    read = list(dict.fromkeys(bands))  # each band once, in the order first asked
    with ExitStack() as files:
        src = files.enter_context(rasterio.open(path))
        dsts = [files.enter_context(rasterio.open(target, "w", **profile)) for target in targets]
        for window in windows:
            block = src.read(read, window=window, masked=True).astype(np.float64).filled(np.nan)
            for dst, band in zip(dsts, bands):
                values = block[read.index(band)]
                dst.write(np.where(np.isfinite(values), values, NODATA).astype(np.float32), 1, window=window)
        for dst, layer in zip(dsts, layers):
            _describe_cog_source(dst, layer)


def stage_layers(layers: list[RasterLayer], grid: GridSpec, folder: str | os.PathLike) -> list[RasterLayer]:
    """The *layers* with each :class:`BandSource` copied to ``<folder>/<name>.tif``, every source block decoded once.

    The layers read from one file over the same windows (the bands of risk.tif over the
    lane tiles) are staged together: each window is read once for all their bands (a
    pixel-interleaved block holds every band, and reading the bands one layer at a time
    decodes it once per layer), and written into one uncompressed, sparse, 256 × 256
    tiled Float32 GeoTIFF per layer (:func:`_cog_source_profile`: NaN, infinities and
    the source's nodata become :data:`NODATA`, as :func:`write_tiled_geotiff` writes
    them) carrying the layer's name, unit and description.  The layers returned read
    those files (``BandSource.staged``): the raster table reads them without inflating,
    and the COG is copied from them directly.  Layers holding arrays, or already staged,
    are returned as they are.  Memory: one window of the staged bands; disk: the windows
    of every layer, uncompressed (4 bytes a cell).  The caller removes *folder*.
    """
    import dataclasses

    folder = Path(folder)
    groups: dict[tuple, list[int]] = {}
    for i, layer in enumerate(layers):
        values = layer.values
        if isinstance(values, BandSource) and not values.staged:
            if tuple(values.shape) != grid.shape:
                raise GridMismatchError(f"raster '{layer.name}' has shape {tuple(values.shape)}, grid is {grid.shape}")
            groups.setdefault((Path(values.path), tuple(values.windows)), []).append(i)
    out = list(layers)
    profile = _cog_source_profile(grid)
    for (path, windows), members in groups.items():
        targets = [folder / f"{layers[i].name}.tif" for i in members]
        try:
            _stage_group(path, windows, [layers[i] for i in members], targets, profile)
        except OSError as exc:  # a full disk: one line (the caller removes the folder), as atomic_output says it
            if exc.errno in DISK_FULL_ERRNOS:
                raise DataFileError(disk_full_message(exc, targets[0])) from None
            if exc.errno is None and "write failed" in str(exc).lower():  # GDAL's (rasterio's) write error
                raise DataFileError(disk_full_message(OSError(None, f"GDAL's write failed ({exc})"), targets[0],
                                                      certain=False)) from None
            raise
        for i, target in zip(members, targets):
            out[i] = dataclasses.replace(layers[i], values=BandSource(target, 1, grid.shape, windows, staged=True))
    return out


def write_tiled_geotiff(path: str | os.PathLike, layer: RasterLayer, grid: GridSpec) -> Path:
    """Write *layer* as a Cloud-Optimized GeoTIFF (Float32, 256 × 256 tiles, deflate, overviews), atomically.

    As :func:`hydrorisk_gis.io.rasters.write_cog` (tiled whatever the grid size,
    averaged overviews down to one tile, the band's name, unit and description), but
    written window by window (:class:`BandSource`): the source GeoTIFF is sparse
    (``SPARSE_OK``: the blocks off the road's footprint are never written and read as
    nodata) and GDAL's COG driver copies it block by block, leaving the empty tiles out
    of the COG too (``SPARSE_OK=TRUE``; readers see nodata there).  The source is the
    layer's staged file when it has one (:func:`stage_layers`), else a temporary written
    here from the layer's windows.  Memory: one window of the layer and GDAL's block
    cache, whatever the grid's size.
    """
    import rasterio
    import rasterio.shutil

    path = Path(path)
    if _layer_shape(layer) != grid.shape:
        raise GridMismatchError(f"raster '{layer.name}' has shape {_layer_shape(layer)}, grid is {grid.shape}")
    staged = isinstance(layer.values, BandSource) and layer.values.staged
    with atomic_output(path) as tmp:
        source = Path(layer.values.path) if staged else tmp.with_name(tmp.name + ".source.tif")
        try:
            if not staged:
                with rasterio.open(source, "w", **_cog_source_profile(grid)) as dst:
                    for window, data in _layer_blocks(layer):
                        dst.write(data, 1, window=window)
                    _describe_cog_source(dst, layer)
            rasterio.shutil.copy(source, tmp, driver="COG", **COG_OPTIONS, SPARSE_OK="TRUE")
        finally:
            if not staged:
                source.unlink(missing_ok=True)
    return path


def write_qml_sidecar(tif_path: str | os.PathLike, layer_name: str) -> Path:
    """Write ``<name>.qml`` beside a GeoTIFF (QGIS loads it as the default style)."""
    qml_path = Path(tif_path).with_suffix(".qml")
    with atomic_output(qml_path) as tmp:
        tmp.write_text(pseudocolor_raster_qml(ramp_for(layer_name)), encoding="utf-8")
    return qml_path


def layer_styles_frame(layer_names: list[str], fields: dict[str, list[str]] | None = None,
                       timestamp: datetime | None = None):
    """The ``layer_styles`` rows (one default style per vector layer), as QGIS writes them.

    *fields* maps a layer to its attribute names (for the aliases with units);
    *timestamp* is their ``update_time`` (default: now).
    """
    import pandas as pd

    when = timestamp if timestamp is not None else datetime.now(timezone.utc)
    now = pd.Timestamp(when.astimezone(timezone.utc).replace(microsecond=0, tzinfo=None))
    rows = []
    for name in layer_names:
        _, qml = vector_style(name, (fields or {}).get(name))
        rows.append({
            "f_table_catalog": "", "f_table_schema": "", "f_table_name": name, "f_geometry_column": "geom",
            "styleName": f"{name}_default", "styleQML": qml, "styleSLD": vector_style_sld(name),
            "useAsDefault": True,
            "description": f"hydrorisk-gis default style of {name}: {VECTOR_STYLES[name].describe()}",
            "owner": "", "ui": "", "update_time": now,
        })
    frame = pd.DataFrame(rows)
    frame["useAsDefault"] = frame["useAsDefault"].astype(bool)
    frame["update_time"] = pd.to_datetime(frame["update_time"])
    return frame


def metadata_frame(metadata: dict[str, dict[str, str]]):
    """``run_metadata`` rows from ``{kind: {key: value}}`` (kinds e.g. config, input_sha256, version, run)."""
    import pandas as pd

    rows = [{"kind": kind, "key": key, "value": str(value)}
            for kind, entries in metadata.items() for key, value in entries.items()]
    return pd.DataFrame(rows, columns=["kind", "key", "value"])


def write_risk_geopackage(path: str | os.PathLike, *, segments, hotspots, rasters: list[RasterLayer],
                          grid: GridSpec, metadata: dict[str, dict[str, str]],
                          tables: dict[str, tuple[object, str]] | None = None,
                          project_name: str = DEFAULT_PROJECT_NAME, project_title: str = "hydrorisk-gis risk",
                          timestamp: datetime | None = None) -> Path:
    """Write the complete risk GeoPackage atomically.

    Parameters
    ----------
    path : path-like
        Destination (``results/<region>/risk.gpkg``).  The stored project refers to
        the layers as ``./<file name>``, so keep the file name when copying it.
    segments, hotspots : geopandas.GeoDataFrame
        Output of :func:`hydrorisk_gis.ops.aggregate.segment_statistics` and
        :func:`~hydrorisk_gis.ops.aggregate.find_hotspots`, in the grid's CRS.
    rasters : list of RasterLayer
        Grids to store as raster tables (all on *grid*).
    grid : GridSpec
        Working grid.
    metadata : dict
        ``{kind: {key: value}}`` rows of ``run_metadata``.
    tables : dict, optional
        Non-spatial attribute tables, ``{name: (pandas.DataFrame, description)}``
        (e.g. ``segments_table``); the description goes to ``gpkg_contents``.
    project_name : str
        Name of the project in ``qgis_projects``.
    project_title : str
        Title of the project.
    timestamp : datetime, optional
        The time stamped everywhere in the file (``gpkg_contents.last_change``,
        ``layer_styles.update_time``, the project's ``last_modified_time`` and
        ``saveDateTime``); default: :func:`run_timestamp` without inputs.
    """
    path = Path(path)
    for layer in rasters:
        if _layer_shape(layer) != grid.shape:
            raise GridMismatchError(f"raster '{layer.name}' has shape {_layer_shape(layer)}, grid is {grid.shape}")
    if grid.crs is None:
        raise DataFileError(f"cannot write '{path}': the working grid has no CRS")
    vectors = [("segments", segments, _geometry_type(segments, "LineString")),
               ("hotspots", hotspots, _geometry_type(hotspots, "Polygon"))]
    if timestamp is None:
        timestamp, _ = run_timestamp()
    with atomic_output(path) as tmp, _gdal_current_date(timestamp):
        for i, (name, gdf, geometry_type) in enumerate(vectors):
            if gdf.crs is None:
                gdf = gdf.set_crs(grid.crs)
            _write_vector(tmp, gdf, name, geometry_type=geometry_type, first=i == 0)
        for layer in rasters:
            _write_raster_table(tmp, layer, grid)
        for name, (frame, description) in (tables or {}).items():
            _write_table(tmp, frame, name, description=description)
        _write_table(tmp, metadata_frame(metadata), "run_metadata")
        fields = {name: [c for c in gdf.columns if c != gdf.geometry.name] for name, gdf, _ in vectors}
        _write_table(tmp, layer_styles_frame([name for name, _, _ in vectors], fields, timestamp), "layer_styles",
                     fid="id")
        project_layers = [
            ProjectLayer("hotspots", "Hotspots — mechanism (film / wet grip / dry)", "vector",
                         vector_style("hotspots", fields["hotspots"])[1], geometry="Polygon"),
            ProjectLayer("segments", "Segments — H_R film part p95 (probability per pass)", "vector",
                         vector_style("segments", fields["segments"])[1], geometry="Line"),
        ] + [ProjectLayer(layer.name, layer.title, "raster", pseudocolor_raster_qml(ramp_for(layer.name)),
                          visible=layer.visible) for layer in rasters]
        qgs = project_qgs_xml(project_layers, gpkg_filename=path.name, crs_wkt=grid.crs.to_wkt(),
                              authid=grid.crs.to_string(), extent=grid.bounds, title=project_title,
                              save_time=timestamp)
        store_project(tmp, project_qgz_bytes(qgs, name=project_name), project_name=project_name,
                      modified=timestamp)
    log.info("wrote %s: %d segments, %d hotspots, %d raster tables", path, len(segments), len(hotspots), len(rasters))
    return path
