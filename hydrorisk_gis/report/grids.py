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
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hydrorisk_gis.ops.package import FOOTPRINT_TILE

#: Rows read at a time when streaming (times the grid width: about 4 M values at most).
_STREAM_VALUES = 1 << 22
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


class BandReader:
    """Named bands of one raster, read whole, pooled, by window or streamed.

    Parameters
    ----------
    path : path-like
        A GeoTIFF with band descriptions (the stage files of docs/architecture.md).
    what : str
        What the file is, for error messages.
    """

    def __init__(self, path: str | os.PathLike, *, what: str = "raster", tiles: list | None = None):
        from hydrorisk_gis.io.rasters import GridSpec, open_raster

        self.path, self.what = Path(path), what
        #: tiles (:class:`hydrorisk_gis.ops.blocks.Tile`) holding every cell with data; None: the whole grid
        self.tiles = None if tiles is None else list(tiles)
        with open_raster(self.path, what=what) as src:
            self.names = [d or f"band_{i + 1}" for i, d in enumerate(src.descriptions)]
            self.grid = GridSpec(src.transform, src.crs, src.width, src.height)

    def has(self, name: str) -> bool:
        return name in self.names

    def _open(self):
        import rasterio

        return rasterio.open(self.path)

    def _index(self, names) -> list[int]:
        from hydrorisk_gis.errors import DataFileError

        missing = [n for n in names if n not in self.names]
        if missing:
            raise DataFileError(f"{self.what} '{self.path}' has no band {', '.join(missing)} (bands: "
                                f"{', '.join(self.names)}); rerun the stage that writes it")
        return [self.names.index(n) + 1 for n in names]

    def window(self, names: list[str], r0: int, r1: int, c0: int, c1: int) -> dict[str, np.ndarray]:
        """Bands *names* on rows r0:r1, columns c0:c1 at full resolution (float64, NaN where nodata)."""
        from rasterio.windows import Window

        idx = self._index(names)
        win = Window(c0, r0, c1 - c0, r1 - r0)
        with self._open() as src:
            return {n: src.read(i, window=win, masked=True).astype(np.float64).filled(np.nan)
                    for n, i in zip(names, idx)}

    def pooled(self, how: dict[str, str], f_rows: int, f_cols: int,
               window: tuple[int, int, int, int] | None = None) -> Pooled:
        """Bands pooled into f_rows × f_cols blocks; *how* maps each band to ``"max"`` or ``"centre"``.

        ``"max"``: the largest finite value of the block (NaN when it has none);
        ``"centre"``: the value of the block's centre cell (clipped to the window).
        *window* (r0, r1, c0, c1) defaults to the whole grid; blocks start at its corner.
        With factors (1, 1) this is the window at full resolution.
        """
        names = list(how)
        r0w, r1w, c0w, c1w = window or (0, self.grid.height, 0, self.grid.width)
        if f_rows == 1 and f_cols == 1 and self.tiles is None:
            return Pooled(self.window(names, r0w, r1w, c0w, c1w), 1, 1)
        height, width = r1w - r0w, c1w - c0w
        n_r, n_c = math.ceil(height / f_rows), math.ceil(width / f_cols)
        out = {n: np.full((n_r, n_c), np.nan) for n in names}
        if self.tiles is not None:
            return self._pooled_tiles(how, f_rows, f_cols, (r0w, r1w, c0w, c1w), out)
        rows_per_read = max(f_rows, _STREAM_VALUES // max(1, width) // f_rows * f_rows)
        for r0 in range(0, height, rows_per_read):
            r1 = min(height, r0 + rows_per_read)
            block = self.window(names, r0w + r0, r0w + r1, c0w, c1w)
            br0 = r0 // f_rows
            for name in names:
                values = block[name]
                nb = math.ceil(values.shape[0] / f_rows)
                if how[name] == "max":
                    pad_r = nb * f_rows - values.shape[0]
                    pad_c = n_c * f_cols - values.shape[1]
                    values = np.pad(values, ((0, pad_r), (0, pad_c)), constant_values=np.nan)
                    values = np.where(np.isnan(values), -np.inf, values)
                    pooled = values.reshape(nb, f_rows, n_c, f_cols).max(axis=(1, 3))
                    pooled[np.isneginf(pooled)] = np.nan
                elif how[name] == "centre":
                    rows = np.minimum(np.arange(nb) * f_rows + f_rows // 2, values.shape[0] - 1)
                    cols = np.minimum(np.arange(n_c) * f_cols + f_cols // 2, width - 1)
                    pooled = values[np.ix_(rows, cols)]
                else:
                    raise ValueError(f"unknown pooling {how[name]!r}")
                out[name][br0: br0 + nb] = pooled
        return Pooled(out, f_rows, f_cols)

    def _pooled_tiles(self, how, f_rows, f_cols, window, out) -> Pooled:
        """:meth:`pooled` over the footprint tiles only: the pooling blocks they touch, read whole.

        A block's maximum is the largest over its cells, whichever tile they are in; a block's
        centre cell is read with the block.  Blocks without a footprint cell stay NaN, as the
        whole-grid read gives them (all their cells are nodata).
        """
        r0w, r1w, c0w, c1w = window
        names = list(how)
        for t in self.tiles:
            a0, a1 = max(t.r0, r0w), min(t.r0 + t.nr, r1w)
            b0, b1 = max(t.c0, c0w), min(t.c0 + t.nc, c1w)
            if a0 >= a1 or b0 >= b1:
                continue
            # the pooling blocks the tile touches, whole (clipped to the window)
            br0, br1 = (a0 - r0w) // f_rows, math.ceil((a1 - r0w) / f_rows)
            bc0, bc1 = (b0 - c0w) // f_cols, math.ceil((b1 - c0w) / f_cols)
            rr0, rr1 = r0w + br0 * f_rows, min(r1w, r0w + br1 * f_rows)
            cc0, cc1 = c0w + bc0 * f_cols, min(c1w, c0w + bc1 * f_cols)
            block = self.window(names, rr0, rr1, cc0, cc1)
            for name in names:
                values = block[name]
                nb_r, nb_c = br1 - br0, bc1 - bc0
                if how[name] == "max":
                    padded = np.pad(values, ((0, nb_r * f_rows - values.shape[0]), (0, nb_c * f_cols - values.shape[1])),
                                    constant_values=np.nan)
                    padded = np.where(np.isnan(padded), -np.inf, padded)
                    pooled = padded.reshape(nb_r, f_rows, nb_c, f_cols).max(axis=(1, 3))
                    target = out[name][br0:br1, bc0:bc1]
                    merged = np.fmax(target, np.where(np.isneginf(pooled), np.nan, pooled))
                    out[name][br0:br1, bc0:bc1] = merged
                elif how[name] == "centre":
                    rows = np.minimum(np.arange(nb_r) * f_rows + f_rows // 2, values.shape[0] - 1)
                    cols = np.minimum(np.arange(nb_c) * f_cols + f_cols // 2, values.shape[1] - 1)
                    out[name][br0:br1, bc0:bc1] = values[np.ix_(rows, cols)]
                else:
                    raise ValueError(f"unknown pooling {how[name]!r}")
        return Pooled(out, f_rows, f_cols)

    def stats(self, name: str) -> dict:
        """Statistics of one band, streamed tile by tile: finite ``count``, ``mean``, ``max``, the first cell of
        the maximum ``argmax`` (row, col; row-major, as ``numpy.nanargmax``) and ``bbox`` (r0, r1, c0, c1) of
        the finite cells (None when there is none).

        The tiles are the footprint's (``tiles``), else every :data:`STATS_TILE` tile of the grid, taken in
        row-major order of the tiles: the mean is the sum of the tiles' sums in that order, so a reader with
        the footprint and one without give the same floats (the tiles off the footprint hold no finite
        cell), and memory is one tile whatever the grid's size.
        """
        if self.tiles is not None:
            tiles = sorted(((t.r0, t.nr, t.c0, t.nc) for t in self.tiles), key=lambda t: (t[0], t[2]))
        else:
            ts, height, width = STATS_TILE, self.grid.height, self.grid.width
            tiles = [(r0, min(ts, height - r0), c0, min(ts, width - c0)) for r0 in range(0, height, ts)
                     for c0 in range(0, width, ts)]
        count, total, best, box = 0, 0.0, None, None  # best: (-value, row, col), the least is the first largest
        for r0, nr, c0, nc in tiles:
            v = self.window([name], r0, r0 + nr, c0, c0 + nc)[name]
            ok = np.isfinite(v)
            if not ok.any():
                continue
            vals = v[ok]
            count += int(vals.size)
            total += float(vals.sum())
            rr, cc = np.nonzero(ok)
            k = int(np.argmax(vals))  # the first of the tile's largest, row-major
            here = (-float(vals[k]), r0 + int(rr[k]), c0 + int(cc[k]))
            best = here if best is None or here < best else best
            tile_box = (r0 + int(rr.min()), r0 + int(rr.max()) + 1, c0 + int(cc.min()), c0 + int(cc.max()) + 1)
            box = tile_box if box is None else (min(box[0], tile_box[0]), max(box[1], tile_box[1]),
                                                min(box[2], tile_box[2]), max(box[3], tile_box[3]))
        if count == 0:
            return {"count": 0, "mean": float("nan"), "max": float("nan"), "argmax": None, "bbox": None}
        return {"count": count, "mean": total / count, "max": -best[0], "argmax": (best[1], best[2]), "bbox": box}
