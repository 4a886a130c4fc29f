"""Raster reading and writing shared by every stage (rasterio).

Conventions: the working grid is north-up in a projected CRS in metres; arrays are
float64 in memory with NaN for nodata; files are tiled, compressed GeoTIFFs written
atomically (see :func:`hydrorisk_gis.io.atomic.atomic_output`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from rasterio.crs import CRS
from rasterio.errors import RasterioIOError
from rasterio.transform import Affine

from hydrorisk_gis.errors import CRSError, DataFileError, GridMismatchError
from hydrorisk_gis.io.atomic import atomic_output
from hydrorisk_gis.io.crs import require_projected_metres

#: Creation options of every GeoTIFF the package writes.
GTIFF_OPTIONS = {
    "driver": "GTiff",
    "tiled": True,
    "blockxsize": 256,
    "blockysize": 256,
    "compress": "deflate",
    "predictor": 3,
    "BIGTIFF": "IF_SAFER",
}


def gtiff_profile(grid: "GridSpec", count: int, *, dtype: str = "float32", nodata: float = -9999.0,
                  always_tiled: bool = False) -> dict:
    """rasterio creation profile of a package GeoTIFF on *grid* (:data:`GTIFF_OPTIONS`).

    Integer types get the horizontal predictor (2). Grids smaller than one 256 × 256
    tile in both directions are written striped instead of tiled, unless *always_tiled*;
    every other grid is tiled, GDAL padding the edge tiles. A long thin grid (a straight
    corridor's box, 120 rows by 64 000 columns at 16 km) must be tiled: its strips would
    span the whole width, and every window a stage reads or writes would decode and
    re-encode whole strips, so the cost of a pass would grow with the width squared.
    """
    options = dict(GTIFF_OPTIONS)
    if not np.issubdtype(np.dtype(dtype), np.floating):
        options["predictor"] = 2
    if not always_tiled and grid.width < 256 and grid.height < 256:
        options["tiled"] = False
        options.pop("blockxsize")
        options.pop("blockysize")
    return dict(options, width=grid.width, height=grid.height, count=count, dtype=dtype,
                crs=grid.crs, transform=grid.transform, nodata=nodata)


def gdal_cache(mb: float):
    """A :class:`rasterio.Env` with GDAL's block cache at *mb* MiB.

    rasterio hands an integer ``GDAL_CACHEMAX`` to ``GDALSetCacheMax64``, which takes
    bytes: ``rasterio.Env(GDAL_CACHEMAX=64)`` is a 64-byte cache (every block decoded
    again at each read, flushed at each write), not 64 MB.
    """
    return rasterio.Env(GDAL_CACHEMAX=int(mb * 2 ** 20))


@dataclass(frozen=True)
class GridSpec:
    """Georeferencing of a raster grid.

    Attributes
    ----------
    transform : Affine
        Pixel-to-map transform (north-up).
    crs : rasterio.crs.CRS or None
        Coordinate reference system.
    width, height : int
        Size in cells.
    """

    transform: Affine
    crs: CRS | None
    width: int
    height: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def resolution_m(self) -> float:
        """Cell size in CRS units (metres on the working grid)."""
        return float(abs(self.transform.a))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(west, south, east, north) in CRS units."""
        from rasterio.transform import array_bounds

        return tuple(float(v) for v in array_bounds(self.height, self.width, self.transform))

    def same_as(self, other: "GridSpec", *, tolerance: float = 1e-6) -> bool:
        """True when both grids have the same shape, transform and CRS."""
        return (
            self.shape == other.shape
            and self.transform.almost_equals(other.transform, precision=tolerance)
            and (self.crs == other.crs)
        )


#: GDAL threads decoding a read that spans several blocks (the ``NUM_THREADS`` open option):
#: besides the threads, GDAL then decodes a pixel-interleaved block straight into the
#: caller's array instead of through the block cache band by band, which is most of the
#: gain (a 4 km corridor's potential.tif, 67 bands, three 2048 x 81 windows: 1.1 -> 0.45 CPU s)
DECODE_THREADS = 2


def open_raster(path: str | os.PathLike, *, what: str = "raster", decode_threads: int | None = None):
    """Open *path* with rasterio, turning failures into one clear :class:`DataFileError`.

    *decode_threads* (e.g. :data:`DECODE_THREADS`) lets GDAL decode a read that spans
    several blocks on that many threads (the ``NUM_THREADS`` open option): the same values.
    """
    path = Path(path)
    if not path.exists():
        raise DataFileError(f"{what} '{path}' does not exist; check the path")
    try:
        return rasterio.open(path, **({"NUM_THREADS": int(decode_threads)} if decode_threads else {}))
    except RasterioIOError as exc:
        raise DataFileError(f"{what} '{path}' is not a raster GDAL can read ({exc}); give a GeoTIFF or another GDAL raster") from None


def read_band(path: str | os.PathLike, band: int = 1, *, what: str = "raster",
              require_metres: bool = True) -> tuple[np.ndarray, GridSpec]:
    """Read one band as float64 with NaN where nodata (or masked).

    Returns
    -------
    values : ndarray (height, width) float64
    grid : GridSpec
    """
    with open_raster(path, what=what) as src:
        if require_metres:
            require_projected_metres(src.crs, where=f"{what} '{path}'", bounds=src.bounds)
        if band < 1 or band > src.count:
            raise DataFileError(f"{what} '{path}' has {src.count} band(s); band {band} does not exist")
        data = src.read(band, masked=True).astype(np.float64)
        values = data.filled(np.nan)
        grid = GridSpec(src.transform, src.crs, src.width, src.height)
    return values, grid


def read_grid_spec(path: str | os.PathLike, *, what: str = "raster") -> GridSpec:
    """Georeferencing of the raster at *path* without reading its data."""
    with open_raster(path, what=what) as src:
        return GridSpec(src.transform, src.crs, src.width, src.height)


def band_names(path: str | os.PathLike) -> list[str]:
    """Band descriptions of the raster at *path* (empty strings where unset)."""
    with open_raster(path) as src:
        return [d or "" for d in src.descriptions]


def read_named_bands(path: str | os.PathLike, *, what: str = "raster", names: list[str] | None = None,
                     required: tuple[str, ...] = ()) -> tuple[dict[str, np.ndarray], GridSpec]:
    """Read the bands of a multi-band raster keyed by their band descriptions.

    Parameters
    ----------
    names : list of str, optional
        Read only these bands (those absent are left out); default every band.
        Bands without a description are named ``band_<i>`` (1-based).
    required : tuple of str
        Bands that must exist; otherwise :class:`DataFileError` names them and says
        to rerun the stage that writes the file.
    """
    with open_raster(path, what=what) as src:
        descriptions = [d or f"band_{i + 1}" for i, d in enumerate(src.descriptions)]
        missing = [n for n in required if n not in descriptions]
        if missing:
            raise DataFileError(f"{what} '{path}' has no band {', '.join(missing)} (bands: {', '.join(descriptions)}); "
                                "rerun the stage that writes it")
        wanted = descriptions if names is None else [n for n in names if n in descriptions]
        out = {n: src.read(descriptions.index(n) + 1, masked=True).astype(np.float64).filled(np.nan) for n in wanted}
        grid = GridSpec(src.transform, src.crs, src.width, src.height)
    return out, grid


def require_same_grid(a: GridSpec, b: GridSpec, *, name_a: str, name_b: str) -> None:
    """Raise :class:`GridMismatchError` unless grids *a* and *b* coincide."""
    if not a.same_as(b):
        if (b.crs is None) != (a.crs is None) and b.shape == a.shape and b.transform.almost_equals(a.transform):
            missing, other = (name_b, a) if b.crs is None else (name_a, b)
            raise CRSError(
                f"{missing} has no CRS (it is otherwise on the grid of the other input, in {other.crs}); "
                f"assign it with gdal_edit.py -a_srs {other.crs} and run again"
            )
        raise GridMismatchError(
            f"{name_b} is on another grid than {name_a} (shape {b.shape} vs {a.shape}, "
            f"origin ({b.transform.c:.3f}, {b.transform.f:.3f}) vs ({a.transform.c:.3f}, {a.transform.f:.3f}), "
            f"CRS {b.crs} vs {a.crs}); resample it onto {name_a}'s grid (gdalwarp -te/-tr or rio warp --like)"
        )


def write_raster(path: str | os.PathLike, bands: np.ndarray | dict[str, np.ndarray], grid: GridSpec, *,
                 nodata: float = -9999.0, dtype: str = "float32", units: str | None = None,
                 tags: dict[str, str] | None = None) -> Path:
    """Write one or more bands as a tiled, compressed GeoTIFF, atomically.

    Parameters
    ----------
    path : path-like
        Destination; its folder is created.
    bands : ndarray (H, W) or (B, H, W), or dict name -> (H, W)
        Values; NaN is written as *nodata*. Dict keys become band descriptions.
    grid : GridSpec
        Georeferencing.
    nodata : float
        Nodata value in the file.
    dtype : str
        Data type in the file (float32 by default; integer types get no predictor).
    units : str, optional
        Unit string stored on every band (e.g. ``"mm"``).
    tags : dict, optional
        Dataset-level metadata.
    """
    if isinstance(bands, dict):
        names = list(bands)
        stack = np.stack([np.asarray(bands[n]) for n in names])
    else:
        stack = np.asarray(bands)
        if stack.ndim == 2:
            stack = stack[None]
        names = [None] * stack.shape[0]
    if stack.shape[1:] != grid.shape:
        raise GridMismatchError(f"array shape {stack.shape[1:]} does not match grid shape {grid.shape} for '{path}'")
    profile = gtiff_profile(grid, stack.shape[0], dtype=dtype, nodata=nodata)
    out = np.where(np.isfinite(stack), stack, nodata) if np.issubdtype(stack.dtype, np.floating) else stack
    path = Path(path)
    with atomic_output(path) as tmp:
        with rasterio.open(tmp, "w", **profile) as dst:
            dst.write(out.astype(dtype))
            for i, name in enumerate(names, start=1):
                if name:
                    dst.set_band_description(i, name)
                if units:
                    dst.set_band_unit(i, units)
            if tags:
                dst.update_tags(**{k: str(v) for k, v in tags.items()})
    return path



class TileWriter:
    """A package GeoTIFF on *grid* written window by window, sparse, atomically.

    The file has the profile of :func:`write_raster` (:func:`gtiff_profile`).
    Bands are interleaved by band (``INTERLEAVE=BAND``, the default): with GDAL's pixel
    interleaving one block holds every band, and under a tiny block cache (the stages' caches
    were 64 bytes until :func:`gdal_cache`) a block flushed between writes came back with 0
    instead of nodata in cells off the footprint (tests/test_road_tiles.py fails that way
    with ``GDAL_CACHEMAX=1`` and pixel interleaving).

    GDAL's ``SPARSE_OK=TRUE``: a block never written (a tile off the road footprint,
    :class:`hydrorisk_gis.io.grid.Footprint`) takes no disk and reads as *nodata*, and
    GDAL leaves out a written block that holds only *nodata* as well. So a stage can
    write only the tiles it computed and hold one tile in memory, not the grid.

    Parameters
    ----------
    path : path-like
        Destination (committed on a clean exit of the ``with`` block).
    names : list of str
        Band descriptions, in file order (None: a band without one; still the key in :meth:`write`).
    grid : GridSpec
        Georeferencing.
    dtype, nodata, units, tags
        As :func:`write_raster` (one unit string for every band).
    """

    def __init__(self, path, names, grid: GridSpec, *, dtype: str = "float32", nodata: float = -9999.0,
                 units: str | None = None, tags: dict | None = None, interleave: str = "BAND"):
        self.path, self.names, self.grid = Path(path), list(names), grid
        self.dtype, self.nodata, self.units, self.tags = dtype, nodata, units, tags
        self.interleave = interleave
        self._ctx = self._dst = None

    @property
    def dataset(self):
        """The open rasterio dataset (for :class:`hydrorisk_gis.ops.blocks.BlockWriter`, which
        writes whole blocks and wants ``interleave="PIXEL"``)."""
        return self._dst

    def __enter__(self):
        profile = dict(gtiff_profile(self.grid, len(self.names), dtype=self.dtype, nodata=self.nodata),
                       SPARSE_OK="TRUE", INTERLEAVE=self.interleave)
        self._ctx = atomic_output(self.path)
        tmp = self._ctx.__enter__()
        try:
            self._dst = rasterio.open(tmp, "w", **profile)
            for i, name in enumerate(self.names, start=1):
                if name:
                    self._dst.set_band_description(i, name)
                if self.units:
                    self._dst.set_band_unit(i, self.units)
            if self.tags:
                self._dst.update_tags(**{k: str(v) for k, v in self.tags.items()})
        except BaseException as exc:
            self._ctx.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def write(self, r0: int, c0: int, bands: dict) -> None:
        """Write the arrays of *bands* (name -> (nr, nc)) with their top-left cell at row *r0*, column *c0*."""
        from rasterio.windows import Window

        stack = np.stack([np.asarray(bands[n]) for n in self.names])
        if np.issubdtype(stack.dtype, np.floating):
            stack = np.where(np.isfinite(stack), stack, self.nodata)
        self._dst.write(stack.astype(self.dtype), window=Window(c0, r0, stack.shape[2], stack.shape[1]))

    def __exit__(self, exc_type, exc, tb):
        try:
            self._dst.close()
        finally:
            return self._ctx.__exit__(exc_type, exc, tb)

#: Tile edge (cells) of the Cloud-Optimized GeoTIFFs and of the GeoPackage raster tiles.
COG_BLOCK = 256

#: Creation options of GDAL's COG driver for the package's GeoTIFFs: 256 × 256 tiles,
#: deflate with the floating-point predictor, overviews built afresh down to one tile
#: (:func:`overview_factors`), each level the average of the cells with data of the
#: 2 × 2 block below it (GDAL computes the levels in cascade; nodata is left out).
#: GDAL 3.10 has no MAX overview resampling, which would keep a small hotspot at full
#: strength at every zoom: zoomed out, the averaged risk of a block is shown.
COG_OPTIONS = {
    "BLOCKSIZE": COG_BLOCK,
    "COMPRESS": "DEFLATE",
    "PREDICTOR": "YES",
    "OVERVIEWS": "IGNORE_EXISTING",
    "OVERVIEW_RESAMPLING": "AVERAGE",
    "BIGTIFF": "IF_SAFER",
}


def overview_factors(width: int, height: int, *, block: int = COG_BLOCK) -> list[int]:
    """Decimation factors 2, 4, 8, … down to the level where the whole grid fits in one *block* tile.

    The pyramid GDAL's COG driver builds with ``OVERVIEWS=AUTO`` and the zoom levels a
    GeoPackage tile matrix set holds for a grid of *width* × *height* cells: factor
    2^k is included while the grid at factor 2^(k−1) is still wider or taller than one
    tile.  A grid that fits in one tile has none (``[]``).
    """
    factors = []
    factor = 1
    while max(width, height) / factor > block:
        factor *= 2
        factors.append(factor)
    return factors


def write_cog(path: str | os.PathLike, values: np.ndarray, grid: GridSpec, *, nodata: float = -9999.0,
              band_name: str | None = None, units: str | None = None, description: str | None = None,
              tags: dict[str, str] | None = None) -> Path:
    """Write one Float32 band as a Cloud-Optimized GeoTIFF with overviews, atomically.

    GDAL's COG driver (``rasterio.shutil.copy(..., driver="COG")``, :data:`COG_OPTIONS`)
    copies a temporary tiled GeoTIFF into the COG layout: the image file directory
    and the overviews first, then the tiles in order, 256 × 256, deflate, overviews
    averaged over the cells with data down to one tile (:func:`overview_factors`,
    :data:`COG_OPTIONS`).
    The band keeps its description (*band_name*), unit (*units*) and a
    ``description`` tag.

    Parameters
    ----------
    path : path-like
        Destination ``.tif``.
    values : ndarray (H, W)
        Values on *grid*; NaN is written as *nodata*.
    grid : GridSpec
        Georeferencing.
    nodata : float
        Nodata value in the file.
    band_name, units, description : str, optional
        Band description, unit string and one-line description tag.
    tags : dict, optional
        Dataset-level metadata.
    """
    import rasterio.shutil

    values = np.asarray(values)
    if values.shape != grid.shape:
        raise GridMismatchError(f"array shape {values.shape} does not match grid shape {grid.shape} for '{path}'")
    path = Path(path)
    data = np.where(np.isfinite(values), values, nodata).astype(np.float32)
    profile = gtiff_profile(grid, 1, dtype="float32", nodata=nodata, always_tiled=True)
    profile["compress"] = "none"  # the temporary source: written once, read once
    with atomic_output(path) as tmp:
        source = tmp.with_name(tmp.name + ".source.tif")
        try:
            with rasterio.open(source, "w", **profile) as dst:
                dst.write(data, 1)
                if band_name:
                    dst.set_band_description(1, band_name)
                if units:
                    dst.set_band_unit(1, units)
                if description:
                    dst.update_tags(1, description=description)
                if tags:
                    dst.update_tags(**{k: str(v) for k, v in tags.items()})
            rasterio.shutil.copy(source, tmp, driver="COG", **COG_OPTIONS)
        finally:
            source.unlink(missing_ok=True)
    return path
