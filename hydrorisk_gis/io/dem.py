"""DEM ingest: GDAL rasters (one or many tiles, any CRS) onto the working grid.

Each tile is opened with rasterio and wrapped in a GDAL warped VRT
(:class:`rasterio.vrt.WarpedVRT`) that has the working grid's CRS, transform and
size. Only the window of the working grid that the tile's footprint covers is read,
block by block, so GDAL reads just the source blocks it needs — a statewide DEM is
never read into memory. Heights are resampled bilinearly (GDAL's warp kernel, which
widens with the scale ratio when downsampling); source nodata stays nodata (NaN).
Tiles are mosaicked in the order given: the first tile with a valid value wins,
as with ``rasterio.merge`` ``method="first"``, which cannot itself merge tiles in
different CRSs.

Vertical units: see :func:`hydrorisk_gis.io.crs.vertical_unit_factor`; a DEM whose
CRS is in feet needs the vertical unit stated. No vertical datum transformation is
done (heights keep their datum; the DEM–scan offset in ``surface.json`` shows a
datum mismatch).
"""

from __future__ import annotations

import glob
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import CRSError, DataFileError, GridMismatchError
from hydrorisk_gis.io.rasters import GridSpec, open_raster
from hydrorisk_gis.io.crs import vertical_unit_factor

log = logging.getLogger(__name__)

#: file endings taken from a folder given as a DEM path
RASTER_SUFFIXES = (".tif", ".tiff", ".vrt", ".img", ".asc", ".bil", ".flt", ".dem", ".nc", ".jp2")

#: cells per side of the blocks read from a warped VRT
READ_BLOCK_CELLS = 2048

#: GDAL warp approximation error allowed, source pixels (GDAL's default 0.125 px would
#: shift a 0.25 m cell by up to 3 cm, i.e. 0.6 mm of height on a 2 % slope)
WARP_TOLERANCE_PX = 0.01


@dataclass
class TileReport:
    """What happened to one input raster."""

    path: str
    crs: str | None
    vertical_unit: str
    overlaps: bool
    cells_valid: int = 0


@dataclass
class RasterOnGrid:
    """Heights of one or more rasters on the working grid.

    Attributes
    ----------
    z_m : ndarray (H, W) float64
        Heights in metres, NaN where no tile has data.
    tiles : list of TileReport
        One entry per input file, in mosaic order.
    """

    z_m: np.ndarray
    tiles: list[TileReport] = field(default_factory=list)

    @property
    def valid_fraction(self) -> float:
        return float(np.isfinite(self.z_m).mean()) if self.z_m.size else 0.0


def expand_raster_paths(paths, *, what: str = "DEM") -> list[Path]:
    """Expand folders (their GDAL rasters, sorted) and glob patterns; keep the order given.

    Raises
    ------
    DataFileError
        A path that does not exist, a pattern that matches nothing, an empty folder.
    """
    out: list[Path] = []
    for raw in paths:
        text = str(raw)
        if any(ch in text for ch in "*?[") and not Path(text).exists():
            hits = sorted(glob.glob(text))
            if not hits:
                raise DataFileError(f"{what} pattern '{text}' matches no file; check the path")
            out.extend(Path(h) for h in hits)
            continue
        p = Path(text)
        if p.is_dir():
            hits = sorted(q for q in p.iterdir() if q.suffix.lower() in RASTER_SUFFIXES)
            if not hits:
                raise DataFileError(f"{what} folder '{p}' holds no raster ({', '.join(RASTER_SUFFIXES)})")
            out.extend(hits)
        elif not p.exists():
            raise DataFileError(f"{what} '{p}' does not exist; check the path")
        else:
            out.append(p)
    return out


def _grid_window_of(src, grid: GridSpec):
    """Window (row_off, col_off, height, width) of *grid* covered by the footprint of *src*, or None."""
    from rasterio.warp import transform_bounds

    west, south, east, north = transform_bounds(src.crs, grid.crs, *src.bounds, densify_pts=21)
    gw, gs, ge, gn = grid.bounds
    w, s, e, n = max(west, gw), max(south, gs), min(east, ge), min(north, gn)
    if not (e > w and n > s):
        return None, (west, south, east, north)
    res = grid.resolution_m
    col0 = max(0, int(math.floor((w - gw) / res)) - 1)
    col1 = min(grid.width, int(math.ceil((e - gw) / res)) + 1)
    row0 = max(0, int(math.floor((gn - n) / res)) - 1)
    row1 = min(grid.height, int(math.ceil((gn - s) / res)) + 1)
    return (row0, col0, row1 - row0, col1 - col0), (west, south, east, north)


def read_raster_on_grid(paths, grid: GridSpec, *, vertical_units: str | None = None, what: str = "DEM",
                        option: str = "--vertical-units", resampling: str = "bilinear",
                        src_crs=None, values_unit: str | None = None) -> RasterOnGrid:
    """Mosaic and warp GDAL rasters of heights onto *grid*, window by window.

    Parameters
    ----------
    paths : path-like or sequence of path-like
        Raster files, folders of rasters or glob patterns, in mosaic priority order.
    grid : GridSpec
        Working grid (projected, metres).
    vertical_units : {"m", "ft", "us-ft"}, optional
        Unit of the stored heights; required when a raster's CRS is in feet.
    what, option : str
        Dataset kind and the option that sets its vertical unit (for messages).
    resampling : str
        GDAL resampling name (``bilinear`` for heights; ``average`` for texture).
    src_crs : CRS, optional
        CRS to assume for rasters that carry none.
    values_unit : str, optional
        For rasters that are not heights (e.g. MPD in mm): the values are taken as
        they are, no vertical unit factor, and this text is logged as their unit.

    Returns
    -------
    RasterOnGrid

    Raises
    ------
    DataFileError
        Missing or unreadable file.
    CRSError
        A raster without CRS (and no *src_crs*), or one in feet without a vertical unit.
    GridMismatchError
        No raster overlaps the grid (each raster's extent and the grid's are named).
    """
    from rasterio.enums import Resampling
    from rasterio.vrt import WarpedVRT

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    files = expand_raster_paths(paths, what=what)
    try:
        kernel = Resampling[resampling]
    except KeyError:
        raise DataFileError(f"unknown resampling '{resampling}'") from None
    z = np.full(grid.shape, np.nan)
    reports: list[TileReport] = []
    misses: list[str] = []
    for path in files:
        with open_raster(path, what=what) as src:
            crs = src.crs or src_crs
            if crs is None:
                raise CRSError(
                    f"{what} '{path}' has no CRS; assign one (gdal_edit.py -a_srs EPSG:XXXX '{path}') and run again"
                )
            if values_unit is not None:
                factor, unit_source = 1.0, values_unit
            else:
                factor, unit_source = vertical_unit_factor(crs, vertical_units, what=f"{what} '{path}'",
                                                           option=option)
            window, extent = _grid_window_of(_CrsOverride(src, crs), grid)
            report = TileReport(str(path), crs.to_string() if hasattr(crs, "to_string") else str(crs), unit_source,
                                window is not None)
            reports.append(report)
            if window is None:
                misses.append(f"'{path}' covers ({extent[0]:.1f}, {extent[1]:.1f}, {extent[2]:.1f}, {extent[3]:.1f})")
                log.info("%s '%s' does not overlap the working grid; skipped", what, path)
                continue
            log.info("%s '%s' (%s, values in %s): warping %d x %d cells", what, path, report.crs, unit_source,
                     window[3], window[2])
            vrt_options = dict(crs=grid.crs, transform=grid.transform, width=grid.width, height=grid.height,
                               resampling=kernel, nodata=np.nan, dtype="float64",
                               tolerance=WARP_TOLERANCE_PX)
            if src.crs is None:
                vrt_options["src_crs"] = crs
            if src.nodata is not None:
                vrt_options["src_nodata"] = src.nodata
            with WarpedVRT(src, **vrt_options) as vrt:
                from rasterio.windows import Window

                row0, col0, nrows, ncols = window
                for r in range(row0, row0 + nrows, READ_BLOCK_CELLS):
                    for c in range(col0, col0 + ncols, READ_BLOCK_CELLS):
                        h = min(READ_BLOCK_CELLS, row0 + nrows - r)
                        w = min(READ_BLOCK_CELLS, col0 + ncols - c)
                        block = vrt.read(1, window=Window(c, r, w, h)).astype(np.float64)
                        if src.nodata is not None and not math.isnan(src.nodata):
                            block[block == src.nodata] = np.nan
                        if np.isinf(block).any():  # not nodata: a damaged or mis-exported file
                            i, j = (int(v[0]) for v in np.nonzero(np.isinf(block)))
                            x, y = grid.transform * (c + j + 0.5, r + i + 0.5)
                            raise DataFileError(
                                f"{what} '{path}' holds infinite values (the first near x={x:.1f}, y={y:.1f} in "
                                f"{grid.crs.to_string()}); mark them as nodata (e.g. gdal_calc.py -A '{path}' "
                                "--calc 'where(isinf(A), -9999, A)' --NoDataValue -9999) or re-export the file")
                        target = z[r:r + h, c:c + w]
                        take = np.isnan(target) & np.isfinite(block)
                        target[take] = block[take] * factor
                        report.cells_valid += int(take.sum())
    if not any(rep.overlaps and rep.cells_valid > 0 for rep in reports):
        gw, gs, ge, gn = grid.bounds
        raise GridMismatchError(
            f"no {what} overlaps the working grid ({gw:.1f}, {gs:.1f}, {ge:.1f}, {gn:.1f}) in {grid.crs.to_string()}: "
            + ("; ".join(misses) if misses else "the overlapping tiles hold only nodata there")
            + " (extents in the grid CRS, W S E N); give the DEM tiles of this area or fix --bounds/--extent-from"
        )
    return RasterOnGrid(z, reports)


class _CrsOverride:
    """A dataset proxy with a given CRS (for rasters without one)."""

    def __init__(self, src, crs):
        self.crs = crs
        self.bounds = src.bounds


def read_dem(paths, grid: GridSpec, *, vertical_units: str | None = None) -> RasterOnGrid:
    """Read DEM tiles onto the working grid (bilinear heights in metres); see :func:`read_raster_on_grid`."""
    return read_raster_on_grid(paths, grid, vertical_units=vertical_units, what="DEM", option="--vertical-units")
