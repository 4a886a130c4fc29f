"""Rasters read and written window by window, for the tiled solves (rasterio).

A tiled stage (``hydrorisk route``, ``hydrorisk wft``) never holds a whole raster:
each tile reads its window (:func:`read_window`, :func:`read_window_bands`,
:class:`RasterOrScalar`) and writes it into a GeoTIFF that is moved into place only
when every tile has succeeded (:class:`WindowWriter`). Windows are
:class:`rasterio.windows.Window` objects (``ops.tiling.Tile.window``); values are
float64 in memory with NaN for nodata, float32 in the files.
"""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import rasterio
from rasterio.errors import RasterioIOError

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.io.atomic import atomic_output
from hydrorisk_gis.io.rasters import GTIFF_OPTIONS, GridSpec, read_grid_spec, require_same_grid

#: Largest GeoTIFF block edge (cells) of a :class:`WindowWriter` file.
MAX_BLOCK = 1024


def read_window(path, window=None, *, band: int = 1) -> np.ndarray:
    """One band of *window* (default: the whole raster) as float64 with NaN for nodata.

    Opens its own handle, so tiles may read the same file from several threads.
    """
    with _readable(path):
        with rasterio.open(path) as src:
            return src.read(band, window=window, masked=True).astype(np.float64).filled(np.nan)


@contextmanager
def _readable(path, what: str = "raster"):
    """Turn GDAL's read failure (truncated or corrupt blocks) into one clear DataFileError."""
    try:
        yield
    except RasterioIOError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise DataFileError(f"cannot read {what} '{path}': {first}; the file is damaged or incomplete — "
                            "rewrite it (rerun the stage that writes it)") from None


def read_window_bands(path, names, window=None, *, what: str = "raster") -> dict[str, np.ndarray]:
    """The bands named *names* (band descriptions) of *window*, as :func:`read_window` reads them.

    Raises
    ------
    DataFileError
        When a band is missing (the message names the bands the file has).
    """
    with _readable(path, what), rasterio.open(path) as src:
        descriptions = list(src.descriptions)
        missing = [n for n in names if n not in descriptions]
        if missing:
            raise DataFileError(f"{what} '{path}' has no band {', '.join(missing)} (bands: "
                                f"{', '.join(d or '?' for d in descriptions)}); rerun the stage that writes it")
        return {n: src.read(descriptions.index(n) + 1, window=window, masked=True).astype(np.float64).filled(np.nan)
                for n in names}


class RasterOrScalar:
    """A per-cell parameter given as a number or as a raster on the grid of a stage.

    Values must be > 0 (or >= 0 with ``allow_zero``); a raster is checked in full when
    it is opened (so a bad value fails before any output is written), and its nodata
    cells inside the domain are an error when a window reads them.

    Parameters
    ----------
    value : float, str or path
        A number, or the path of a raster on *grid*.
    name : str
        The option that gave it (``--mannings-n``), for messages.
    grid : GridSpec
        The grid the raster must be on.
    grid_name : str
        That grid, for messages (``SURFACE 'surface.tif'``).
    allow_zero : bool
        Accept 0 (a texture depth), not only > 0 (Manning's n).
    """

    def __init__(self, value, *, name: str, grid: GridSpec, grid_name: str, allow_zero: bool = False):
        self.name = name
        self.allow_zero = allow_zero
        self.path = None
        self.value = None
        try:
            self.value = float(value)
        except (TypeError, ValueError):
            self.path = Path(str(value))
            if not self.path.exists():
                raise DataFileError(f"{name} '{value}' is neither a number nor an existing raster; give a number "
                                    f"or a raster on the {grid_name} grid") from None
            require_same_grid(grid, read_grid_spec(self.path, what=name), name_a=grid_name, name_b=f"{name} '{value}'")
            self._check_raster()
        else:
            if not (math.isfinite(self.value) and self._valid(np.array([self.value]))[0]):
                raise InvalidArgumentError(f"{name} must be {self._bound}, got {self.value!r}; give a valid number "
                                           "or a raster")

    @property
    def _bound(self) -> str:
        return ">= 0" if self.allow_zero else "> 0"

    def _valid(self, values):
        return values >= 0 if self.allow_zero else values > 0

    def _check_raster(self):
        with rasterio.open(self.path) as src:
            for _, window in src.block_windows(1):
                vals = src.read(1, window=window, masked=True).astype(np.float64).filled(np.nan)
                finite = np.isfinite(vals)
                bad = finite & ~self._valid(np.where(finite, vals, 1.0))
                if bad.any():
                    r, c = np.argwhere(bad)[0]
                    raise InvalidArgumentError(
                        f"{self.name} must be {self._bound}, got {vals[r, c]!r} in '{self.path}' at row "
                        f"{window.row_off + r}, column {window.col_off + c}; fix the raster or give a number")

    def read(self, window, domain: np.ndarray) -> np.ndarray | float:
        """The values on *window* (a float for a number); NaN outside *domain* (bool, the window's shape)."""
        if self.path is None:
            return self.value
        vals = read_window(self.path, window)
        missing = domain & ~np.isfinite(vals)
        if missing.any():
            r, c = np.argwhere(missing)[0]
            raise InvalidArgumentError(f"{self.name} '{self.path}' has nodata at row {int(window.row_off) + r}, "
                                       f"column {int(window.col_off) + c} inside the domain; fill it or give a number")
        return np.where(domain, vals, np.nan)

    def describe(self):
        """The number, or the raster's path as a string (for reports)."""
        return self.value if self.path is None else str(self.path)


class WindowWriter:
    """A float32 GeoTIFF written window by window (thread-safe), moved into place only on success.

    Use as a context manager; on an exception the partial file is removed.

    Parameters
    ----------
    path : path-like
        Destination.
    grid : GridSpec
        Its grid.
    names : sequence of str
        Band descriptions, in file order.
    nodata : float
        Written where a value is not finite.
    tile_size : int
        Tile edge of the solve (cells): the GeoTIFF blocks follow it (256, or the tile
        size when it is a multiple of 16, at most :data:`MAX_BLOCK`).
    units : dict, optional
        Band name -> unit string.
    tags : dict, optional
        Dataset-level metadata.
    """

    def __init__(self, path, grid: GridSpec, names, *, nodata: float, tile_size: int, units=None, tags=None):
        self.path = Path(path)
        self.grid = grid
        self.names = list(names)
        self.nodata = nodata
        self.tile_size = tile_size
        self.units = units or {}
        self.tags = tags or {}
        self.lock = threading.Lock()
        self._ctx = None
        self._dst = None

    def __enter__(self):
        self._ctx = atomic_output(self.path)
        tmp = self._ctx.__enter__()
        # fast deflate (level 1: twice as fast as the default 6, files ~1 % larger),
        # compressed on all cores; band-interleaved so that bands are written one by one
        options = dict(GTIFF_OPTIONS, NUM_THREADS="ALL_CPUS", ZLEVEL=1, INTERLEAVE="BAND", SPARSE_OK="TRUE")
        block = 256 if self.tile_size % 256 == 0 else (self.tile_size if self.tile_size % 16 == 0 else 256)
        block = min(block, MAX_BLOCK)
        if self.grid.width < block and self.grid.height < block:  # else tiled: strips of a long thin
            # grid span its width, and each window would decode whole strips (rasters.gtiff_profile)
            options["tiled"] = False
            options.pop("blockxsize")
            options.pop("blockysize")
        else:
            options["blockxsize"] = options["blockysize"] = block
        profile = dict(options, width=self.grid.width, height=self.grid.height, count=len(self.names),
                       dtype="float32", crs=self.grid.crs, transform=self.grid.transform, nodata=self.nodata)
        self._dst = rasterio.open(tmp, "w", **profile)
        for i, name in enumerate(self.names, start=1):
            self._dst.set_band_description(i, name)
            if name in self.units:
                self._dst.set_band_unit(i, self.units[name])
        if self.tags:
            self._dst.update_tags(**{k: str(v) for k, v in self.tags.items()})
        return self

    def write(self, window, bands: dict[str, np.ndarray]):
        """Write the bands (name -> array of the window's shape) of one window."""
        out = []
        for name in self.names:
            band = np.asarray(bands[name], dtype=np.float32)
            out.append(np.where(np.isfinite(band), band, np.float32(self.nodata)))
        with self.lock:
            for i, band in enumerate(out, start=1):
                self._dst.write(band, i, window=window)

    def __exit__(self, exc_type, exc, tb):
        try:
            self._dst.close()
        finally:
            return self._ctx.__exit__(exc_type, exc, tb)
