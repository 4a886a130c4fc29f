"""Reading the stage rasters for the report without holding whole grids.

A statewide grid does not fit a figure (a 10-inch panel at 110 dpi is about 1100
pixels wide) nor, band after band as float64, the memory of a report job: the maps
are drawn from the grid **pooled** into f_r × f_c blocks when it has more than
``max_cells`` cells (``report.map_max_cells``), and the zoom panels from a window at
full resolution.  Pooling keeps the **largest** value of each block for the mapped
quantity (WFT, H_R: a thin rut or a small hotspot stays visible, the map errs on the
side of risk) and the block's centre cell for flow directions.  Grids within the
budget are read whole, as before (the demo's figures are unchanged).

Means and maxima over the whole grid are streamed in 256-cell tiles.  A reader given the
**footprint** of its file (``tiles``: the 256-cell tiles that hold every cell with
data, :func:`hydrorisk_gis.ops.package.footprint` of the lanes' ``speed_kmh`` for the
stage rasters computed on the lanes only) reads those tiles alone: the maps, maxima and
means are the same (the cells off the footprint are nodata) and the work follows the
pavement, not the grid's bounding box.

**Each block is decoded once per pass.** risk.tif, potential.tif and rain_classes.tif are
tiled and pixel-interleaved: a block holds every band, so reading one band decodes them
all. A pass (:meth:`BandReader.scan`) reads all the bands it needs for a window in one
call and gathers every statistic and pooled panel asked of it at once (risk.tif: the
pavement means of H_R's parts, the maximum and bounding box of H_R and both whole-grid
panels of the risk map, one pass where there were six), and keeps what it found, so that
a figure asking for it again reads nothing. Its windows are runs of footprint tiles
along a block row (at most :data:`READ_VALUES` values): GDAL, given decoding threads
(:data:`DECODE_THREADS`), decodes a read over more than one block straight into the
array instead of through its block cache, which copies every band of a pixel-interleaved
block into the cache first (one pass over the 35 bands the H_R split reads of the 4 km
corridor's potential.tif, 67 bands: 4.9 CPU s through the cache, 1.2 s direct; risk.tif's
14 bands: 1.1 s, 0.46 s). Memory is one window, whatever the corridor's length.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hydrorisk_gis.io.rasters import DECODE_THREADS  # noqa: F401 (GDAL's decoding threads of one read)
from hydrorisk_gis.ops.package import FOOTPRINT_TILE

#: Values (cells × bands) one read holds at most: 2**20, 8 MiB as float64, whatever the grid's size.
READ_VALUES = 1 << 20
#: Bytes of decoded blocks (every band of a pixel-interleaved block) one read meets at most: 8 MiB, a
#: quarter of the report's GDAL cache (report.build.GDAL_CACHE_MB), so that a read GDAL makes band after
#: band through its cache (no decoding threads) finds each block there after decoding it once.
READ_BLOCK_BYTES = 8 << 20
#: An axis with fewer cells than this is not pooled (a long, narrow grid keeps its width).
MIN_AXIS_CELLS = 512
#: Tile edge (cells) of :meth:`BandReader.stats` over a whole grid: the footprint's tile, so that both
#: give the same sums.
STATS_TILE = FOOTPRINT_TILE


def decimation(height: int, width: int, max_cells: int | None) -> tuple[int, int]:
    """Pooling factors (f_rows, f_cols) that bring a height × width grid within *max_cells* cells.

    (1, 1) when the grid is within the budget (or *max_cells* is None).  Otherwise both
    axes get the same factor ⌈√(cells / max_cells)⌉, except that a short axis that would
    fall below :data:`MIN_AXIS_CELLS` gets ``max(1, ⌊n / MIN_AXIS_CELLS⌋)`` and the long
    axis the rest of the reduction.  The pooled grid then has about *max_cells* cells
    (the blocks at the far edges may be partial).
    """
    cells = int(height) * int(width)
    if max_cells is None or cells <= int(max_cells):
        return 1, 1
    budget = int(max_cells)
    f = math.ceil(math.sqrt(cells / budget))
    if height <= width and height // f < MIN_AXIS_CELLS:
        fr = max(1, min(f, height // MIN_AXIS_CELLS))
        return fr, max(1, math.ceil(width * math.ceil(height / fr) / budget))
    if width < height and width // f < MIN_AXIS_CELLS:
        fc = max(1, min(f, width // MIN_AXIS_CELLS))
        return max(1, math.ceil(height * math.ceil(width / fc) / budget)), fc
    return f, f


@dataclass(frozen=True)
class Pooled:
    """A pooled (or whole) read: arrays of ⌈H/f_r⌉ × ⌈W/f_c⌉ blocks and the factors."""

    bands: dict[str, np.ndarray]
    f_rows: int
    f_cols: int

    @property
    def decimated(self) -> bool:
        return self.f_rows > 1 or self.f_cols > 1


def pixel_interleaved(src) -> bool:
    """Whether the open *src* has several bands in each block (pixel interleaving): reading one decodes them all."""
    from rasterio.enums import Interleaving

    return src.count > 1 and src.interleaving == Interleaving.pixel


def open_for_read(path: str | os.PathLike):
    """*path* opened with rasterio for the report's reads; a pixel-interleaved file with :data:`DECODE_THREADS`.

    The threads spare such a file the block cache's copy of every band (a band-interleaved
    file has none to spare, and there they only held memory: about 50 MB more at the peak
    on the 16 km corridor).
    """
    import rasterio

    with rasterio.open(path) as src:
        pixel = pixel_interleaved(src)
    return rasterio.open(path, NUM_THREADS=DECODE_THREADS) if pixel else rasterio.open(path)


def nodata_cells(raw: np.ndarray, nodata: float | None) -> np.ndarray | None:
    """Cells of *raw* that GDAL's nodata mask flags for *nodata* (None when it flags none).

    The rule of GDAL's ``GDALNoDataMaskBand``, so that one unmasked read gives what
    rasterio's ``masked=True`` read does: integers equal to *nodata*; floats equal to it
    or within ``2 · FLT_EPSILON · |v + nodata|`` of it (GDAL's ``ARE_REAL_EQUAL``), in the
    band's own type. A NaN *nodata* flags the NaN cells, NaN already.
    """
    if nodata is None or (math.isnan(nodata) and raw.dtype.kind == "f"):
        return None
    if raw.dtype.kind != "f":
        return raw == nodata
    nd = raw.dtype.type(nodata)
    with np.errstate(over="ignore", invalid="ignore"):
        near = np.abs(raw - nd) < raw.dtype.type(np.finfo(np.float32).eps) * np.abs(raw + nd) * raw.dtype.type(2)
    return (raw == nd) | near


def read_float(src, indexes: list[int], window) -> np.ndarray:
    """Bands *indexes* (1-based) of the open *src* on *window*, (bands, rows, cols) float64, NaN where nodata.

    One read for all the bands (a pixel-interleaved block decoded once), masked as
    rasterio's ``masked=True`` read masks them when the bands' masks are their nodata
    values (:func:`nodata_cells`); any other mask (a mask band, alpha) is read as rasterio reads it.
    """
    from rasterio.enums import MaskFlags

    flags = src.mask_flag_enums
    plain = all(list(flags[i - 1]) in ([MaskFlags.nodata], [MaskFlags.all_valid]) for i in indexes)
    if not plain:
        return src.read(indexes, window=window, masked=True).astype(np.float64).filled(np.nan)
    raw = src.read(indexes, window=window)
    out = raw.astype(np.float64)
    for k, i in enumerate(indexes):
        if MaskFlags.nodata in flags[i - 1]:
            cells = nodata_cells(raw[k], src.nodatavals[i - 1])
            if cells is not None:
                out[k][cells] = np.nan
    return out


def _max_pool(values: np.ndarray, f_rows: int, f_cols: int, nb_r: int, nb_c: int) -> np.ndarray:
    """The largest finite value of each f_rows × f_cols block of *values* (NaN when none), nb_r × nb_c blocks."""
    padded = np.pad(values, ((0, nb_r * f_rows - values.shape[0]), (0, nb_c * f_cols - values.shape[1])),
                    constant_values=np.nan)
    padded = np.where(np.isnan(padded), -np.inf, padded)
    pooled = padded.reshape(nb_r, f_rows, nb_c, f_cols).max(axis=(1, 3))
    pooled[np.isneginf(pooled)] = np.nan
    return pooled


class _Stats:
    """Running statistics of one band over tiles taken in row-major order (see :meth:`BandReader.stats`)."""

    def __init__(self):
        self.count, self.total, self.best, self.box = 0, 0.0, None, None  # best: (-value, row, col)

    def add(self, v: np.ndarray, r0: int, c0: int) -> None:
        ok = np.isfinite(v)
        if not ok.any():
            return
        vals = v[ok]
        self.count += int(vals.size)
        self.total += float(vals.sum())
        rr, cc = np.nonzero(ok)
        k = int(np.argmax(vals))  # the first of the tile's largest, row-major
        here = (-float(vals[k]), r0 + int(rr[k]), c0 + int(cc[k]))
        self.best = here if self.best is None or here < self.best else self.best
        box = (r0 + int(rr.min()), r0 + int(rr.max()) + 1, c0 + int(cc.min()), c0 + int(cc.max()) + 1)
        self.box = box if self.box is None else (min(self.box[0], box[0]), max(self.box[1], box[1]),
                                                 min(self.box[2], box[2]), max(self.box[3], box[3]))

    def result(self) -> dict:
        if self.count == 0:
            return {"count": 0, "mean": float("nan"), "max": float("nan"), "argmax": None, "bbox": None}
        return {"count": self.count, "mean": self.total / self.count, "max": -self.best[0],
                "argmax": (self.best[1], self.best[2]), "bbox": self.box}


class BandReader:
    """Named bands of one raster, read by window, pooled or streamed, each block decoded once per pass.

    Parameters
    ----------
    path : path-like
        A GeoTIFF with band descriptions (the stage files of docs/architecture.md).
    what : str
        What the file is, for error messages.
    tiles : list of Tile, optional
        Tiles (:class:`hydrorisk_gis.ops.blocks.Tile`) holding every cell with data; None:
        the whole grid.

    What :meth:`scan` finds (the whole-grid statistics, the pooled panels) is kept:
    :meth:`stats` and :meth:`pooled` return it without reading again.
    """

    def __init__(self, path: str | os.PathLike, *, what: str = "raster", tiles: list | None = None):
        from hydrorisk_gis.io.rasters import GridSpec, open_raster

        self.path, self.what = Path(path), what
        #: tiles (:class:`hydrorisk_gis.ops.blocks.Tile`) holding every cell with data; None: the whole grid
        self.tiles = None if tiles is None else list(tiles)
        with open_raster(self.path, what=what) as src:
            self.names = [d or f"band_{i + 1}" for i, d in enumerate(src.descriptions)]
            self.grid = GridSpec(src.transform, src.crs, src.width, src.height)
            bh, bw = src.block_shapes[0]
            pixel = pixel_interleaved(src)
            #: block rows, columns, bytes of one band's block, whether a block holds every band
            self._blocks = (bh, bw, bh * bw * np.dtype(src.dtypes[0]).itemsize, pixel, src.count)
        self._stats: dict[str, dict] = {}
        self._pooled: dict[tuple, np.ndarray] = {}

    def has(self, name: str) -> bool:
        return name in self.names

    def _open(self):
        import rasterio

        return rasterio.open(self.path, **({"NUM_THREADS": DECODE_THREADS} if self._blocks[3] else {}))

    def _index(self, names) -> list[int]:
        from hydrorisk_gis.errors import DataFileError

        missing = [n for n in names if n not in self.names]
        if missing:
            raise DataFileError(f"{self.what} '{self.path}' has no band {', '.join(missing)} (bands: "
                                f"{', '.join(self.names)}); rerun the stage that writes it")
        return [self.names.index(n) + 1 for n in names]

    def window(self, names: list[str], r0: int, r1: int, c0: int, c1: int) -> dict[str, np.ndarray]:
        """Bands *names* on rows r0:r1, columns c0:c1 at full resolution (float64, NaN where nodata), one read."""
        from rasterio.windows import Window

        idx = self._index(names)
        with self._open() as src:
            stack = read_float(src, idx, Window(c0, r0, c1 - c0, r1 - r0))
        return dict(zip(names, stack))

    def _runs(self, window: tuple[int, int, int, int], n_bands: int) -> list[list[tuple[int, int, int, int]]]:
        """The tiles (r0, nr, c0, nc) meeting *window*, row-major, in runs of neighbours along a tile row.

        The tiles are the footprint's, else every :data:`STATS_TILE` tile of the grid. A run
        is one read: tiles of one tile row, each starting where the last ended, at most
        :data:`READ_VALUES` values of *n_bands* bands and :data:`READ_BLOCK_BYTES` of the
        file's decoded blocks (all its bands when pixel-interleaved).
        """
        bh, bw, band_bytes, pixel, count = self._blocks
        per_block = band_bytes * (count if pixel else max(1, n_bands))

        def fits(r0, nr, c0, c1):
            blocks = ((r0 + nr - 1) // bh - r0 // bh + 1) * ((c1 - 1) // bw - c0 // bw + 1)
            return (c1 - c0) * nr * max(1, n_bands) <= READ_VALUES and blocks * per_block <= READ_BLOCK_BYTES

        r0w, r1w, c0w, c1w = window
        if self.tiles is not None:
            tiles = sorted(((t.r0, t.nr, t.c0, t.nc) for t in self.tiles), key=lambda t: (t[0], t[2]))
        else:
            ts, height, width = STATS_TILE, self.grid.height, self.grid.width
            tiles = [(r0, min(ts, height - r0), c0, min(ts, width - c0)) for r0 in range(0, height, ts)
                     for c0 in range(0, width, ts)]
        tiles = [t for t in tiles if t[0] < r1w and t[0] + t[1] > r0w and t[2] < c1w and t[2] + t[3] > c0w]
        runs: list[list[tuple[int, int, int, int]]] = []
        for t in tiles:
            last = runs[-1][-1] if runs else None
            if last is not None and (last[0], last[1]) == (t[0], t[1]) and last[2] + last[3] == t[2] \
                    and fits(t[0], t[1], runs[-1][0][2], t[2] + t[3]):
                runs[-1].append(t)
            else:
                runs.append([t])
        return runs

    def scan(self, stats: list[str] = (), pooled: dict[str, str] | None = None, f_rows: int = 1, f_cols: int = 1,
             window: tuple[int, int, int, int] | None = None) -> None:
        """One pass over the tiles: the statistics of the bands *stats* and the bands of *pooled* pooled, kept.

        Parameters
        ----------
        stats : list of str
            Bands whose whole-grid statistics (:meth:`stats`) to gather (*window* must
            then be None).
        pooled : dict, optional
            ``{band: "max" | "centre"}`` to pool into f_rows × f_cols blocks of *window*
            (:meth:`pooled`).
        window : (r0, r1, c0, c1), optional
            Rows and columns of the pooled panels; default the whole grid.

        Each run of tiles (:meth:`_runs`) is read once with every band asked for; the
        statistics are summed tile by tile in row-major order of the tiles (the floats of
        :meth:`stats` whichever tiles the reader has), the pooling blocks a run meets are
        read whole (their maximum over every cell, their centre cell where it is).
        Results already kept are not gathered again; a pass with nothing new reads nothing.
        """
        from rasterio.windows import Window

        from hydrorisk_gis.io.rasters import gdal_cache

        whole = (0, self.grid.height, 0, self.grid.width)
        if stats and window not in (None, whole):
            raise ValueError("statistics are over the whole grid: give no window with them")
        window = tuple(window or whole)
        how = {n: h for n, h in (pooled or {}).items() if (n, h, f_rows, f_cols, window) not in self._pooled}
        for h in how.values():
            if h not in ("max", "centre"):
                raise ValueError(f"unknown pooling {h!r}")
        todo = [n for n in dict.fromkeys(stats) if n not in self._stats]
        names = list(dict.fromkeys(todo + list(how)))
        if not names:
            return
        idx = self._index(names)
        r0w, r1w, c0w, c1w = window
        n_r, n_c = math.ceil((r1w - r0w) / f_rows), math.ceil((c1w - c0w) / f_cols)
        out = {n: np.full((n_r, n_c), np.nan) for n in how}
        acc = {n: _Stats() for n in todo}
        # a cache of two reads' blocks: every block is read once, so a larger one only holds blocks done with
        with gdal_cache(2 * READ_BLOCK_BYTES / 2 ** 20), self._open() as src:
            for run in self._runs(window, len(names)):
                a0, a1 = max(run[0][0], r0w), min(run[0][0] + run[0][1], r1w)
                b0, b1 = max(run[0][2], c0w), min(run[-1][2] + run[-1][3], c1w)
                # the pooling blocks the run meets, whole (clipped to the window)
                br0, br1 = (a0 - r0w) // f_rows, math.ceil((a1 - r0w) / f_rows)
                bc0, bc1 = (b0 - c0w) // f_cols, math.ceil((b1 - c0w) / f_cols)
                rr0, rr1 = (r0w + br0 * f_rows, min(r1w, r0w + br1 * f_rows)) if how else (a0, a1)
                cc0, cc1 = (c0w + bc0 * f_cols, min(c1w, c0w + bc1 * f_cols)) if how else (b0, b1)
                stack = dict(zip(names, read_float(src, idx, Window(cc0, rr0, cc1 - cc0, rr1 - rr0))))
                for name in todo:
                    for t_r0, t_nr, t_c0, t_nc in run:
                        acc[name].add(stack[name][t_r0 - rr0: t_r0 + t_nr - rr0, t_c0 - cc0: t_c0 + t_nc - cc0],
                                      t_r0, t_c0)
                for name, h in how.items():
                    values = stack[name]
                    if h == "max":
                        merged = np.fmax(out[name][br0:br1, bc0:bc1],
                                         _max_pool(values, f_rows, f_cols, br1 - br0, bc1 - bc0))
                        out[name][br0:br1, bc0:bc1] = merged
                    else:
                        rows = np.minimum(np.arange(br1 - br0) * f_rows + f_rows // 2, values.shape[0] - 1)
                        cols = np.minimum(np.arange(bc1 - bc0) * f_cols + f_cols // 2, values.shape[1] - 1)
                        out[name][br0:br1, bc0:bc1] = values[np.ix_(rows, cols)]
        for name in todo:
            self._stats[name] = acc[name].result()
        for name, h in how.items():
            self._pooled[(name, h, f_rows, f_cols, window)] = out[name]

    def pooled(self, how: dict[str, str], f_rows: int, f_cols: int,
               window: tuple[int, int, int, int] | None = None) -> Pooled:
        """Bands pooled into f_rows × f_cols blocks; *how* maps each band to ``"max"`` or ``"centre"``.

        ``"max"``: the largest finite value of the block (NaN when it has none);
        ``"centre"``: the value of the block's centre cell (clipped to the window).
        *window* (r0, r1, c0, c1) defaults to the whole grid; blocks start at its corner.
        With factors (1, 1) this is the window at full resolution. One :meth:`scan` for
        every band not already kept.
        """
        window = tuple(window or (0, self.grid.height, 0, self.grid.width))
        self.scan(pooled=how, f_rows=f_rows, f_cols=f_cols, window=window)
        return Pooled({n: self._pooled[(n, h, f_rows, f_cols, window)] for n, h in how.items()}, f_rows, f_cols)

    def stats(self, name: str) -> dict:
        """Statistics of one band, streamed tile by tile: finite ``count``, ``mean``, ``max``, the first cell of
        the maximum ``argmax`` (row, col; row-major, as ``numpy.nanargmax``) and ``bbox`` (r0, r1, c0, c1) of
        the finite cells (None when there is none).

        The tiles are the footprint's (``tiles``), else every :data:`STATS_TILE` tile of the grid, taken in
        row-major order of the tiles: the mean is the sum of the tiles' sums in that order, so a reader with
        the footprint and one without give the same floats (the tiles off the footprint hold no finite
        cell), and memory is one read window whatever the grid's size. Kept from an earlier :meth:`scan`.
        """
        self.scan(stats=[name])
        return dict(self._stats[name])
