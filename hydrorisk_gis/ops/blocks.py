"""One recipe for running a stage over tiles: plan, skip, compute on Dask, write in order.

The per-cell stages (``potential``, ``risk``, ``rain-classes``) share this recipe
instead of each hand-writing a row-block loop:

1. :func:`stage_tiles` (on :func:`plan_tiles`) cuts the grid into row blocks of one
   GeoTIFF block row (256 rows) and each row block into tiles of ``tile_cols`` columns
   (0 = the full width), bounded by the values a tile holds.
2. Tiles that hold no cell of interest (no travel lane, no potential) are skipped:
   :func:`occupied` reads one band of one file per tile and keeps the tiles where it
   is finite (potential: ``speed_kmh``), :func:`with_blocks` keeps those meeting a
   block a sparse file holds (risk: potential.tif); a skipped tile is nodata, which is
   exactly what the stage writes for a cell it cannot evaluate (DESIGN §8: NaN outside
   the lanes).
3. Each kept tile is one Dask task: a module-level function (made picklable with
   :func:`functools.partial` over plain data, never an open file) that opens its
   inputs *by path* inside the task, reads its window (plus any halo it needs) and
   returns plain arrays. So a task runs as well on a thread, in a process of a
   ``dask.distributed`` ``LocalCluster`` or on a remote scheduler's worker.
4. :class:`TileRunner` computes the tasks with the chosen scheduler (``threads``,
   ``local-cluster`` or ``tcp://host:port``, :func:`parse_scheduler`) and hands the
   results back in row-major order (:func:`run_tiles`), at most ``2 × workers`` tasks
   ahead.
5. :class:`BlockWriter` puts each result into the output GeoTIFF's blocks and writes a
   block once, whole, when every tile over it has arrived, in row-major block order.
   So each block is encoded once whatever the width of the grid (no partly written
   block is evicted from GDAL's cache, read back and rewritten), and with pixel
   interleaving the file's bytes are the same for every scheduler, ``tile_cols``,
   ``block_rows`` and cache size (GDAL writes a pixel-interleaved block to disk in the
   order its bands were last touched, and every block is touched once).

Why this and not ``xarray.DataArray.map_blocks`` / ``dask.array.map_overlap``: the
inputs are GeoTIFFs on disk and the halo a tile needs (the vehicle footprint of
``potential``, the bilinear source window of ``rain-classes``) is cheaper to *read*
with the tile than to exchange between chunks of an array held in memory; and the
outputs must be written in one file in a fixed order (a tiled-GeoTIFF store written
from the workers would put the blocks in completion order, so the bytes would follow
the scheduler). A task over a window is what ``map_blocks`` would call per chunk; the
runner keeps the memory of the client at the blocks not yet complete (none carried
over when the row blocks are whole GeoTIFF block rows) and ``2 × workers`` tiles in
flight (one with one worker). :func:`tile_dask_array` gives the same tasks as a
chunked ``dask.array`` for callers that want one (the numpy == dask tests).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from hydrorisk_gis.errors import InvalidArgumentError

log = logging.getLogger(__name__)

#: scheduler names other than an address
SCHEDULERS = ("threads", "local-cluster")
#: seconds between progress lines of a long stage (issue 11: at least every 10 s)
PROGRESS_INTERVAL_S = 10.0


@dataclass(frozen=True)
class Tile:
    """A window of the grid: rows r0..r0+nr, columns c0..c0+nc, in row block *block*."""

    block: int
    r0: int
    nr: int
    c0: int
    nc: int

    @property
    def window(self):
        """The :class:`rasterio.windows.Window` of the tile."""
        from rasterio.windows import Window

        return Window(self.c0, self.r0, self.nc, self.nr)


#: Fewest cells per tile task: short row blocks of a wide grid are cut into wider tiles.
MIN_TILE_CELLS = 1 << 17


def tile_columns(tile_cols: int, block_rows: int, width: int, *, min_cells: int = MIN_TILE_CELLS) -> int:
    """Columns per tile for row blocks of *block_rows* rows: *tile_cols*, widened to a
    multiple of it holding at least *min_cells* cells (0 when that reaches *width*: one
    tile per row block; 0 stays 0).

    A row block's height is bounded by the grid's width (its buffer holds the whole
    width), so a long straight corridor's box (64 000 columns at 16 km) gets blocks of
    16 rows; cut into tiles of 512 columns those are 8 192 cells, too few for the
    vectorised per-tile kernels to outweigh their per-call overhead (argument checks,
    window reads, small numpy passes). Each cell's value does not depend on the tiles.
    """
    if tile_cols <= 0:
        return 0
    need = -(-int(min_cells) // max(1, int(block_rows)))
    cols = -(-max(int(tile_cols), need) // int(tile_cols)) * int(tile_cols)
    return 0 if cols >= width else cols


def plan_tiles(height: int, width: int, *, block_rows: int, tile_cols: int = 0) -> list[list[Tile]]:
    """Row blocks of *block_rows* rows, each cut into tiles of at most *tile_cols* columns.

    Parameters
    ----------
    height, width : int
        Grid shape (cells).
    block_rows : int
        Rows per row block (>= 1); the last block takes the remainder.
    tile_cols : int
        Columns per tile (>= 1), or 0 for one tile per row block (the full width).

    Returns
    -------
    list of list of Tile
        One list per row block, tiles west to east; together they cover the grid once.
    """
    if block_rows < 1 or tile_cols < 0:
        raise InvalidArgumentError(f"block rows must be >= 1 and tile columns >= 0 (0 = full width), got "
                                   f"{block_rows} and {tile_cols}")
    cols = width if tile_cols == 0 else tile_cols
    blocks = []
    for b, r0 in enumerate(range(0, height, block_rows)):
        nr = min(block_rows, height - r0)
        blocks.append([Tile(b, r0, nr, c0, min(cols, width - c0)) for c0 in range(0, width, cols)])
    return blocks


def occupied(path: str | Path, band: str | int, tiles: list[Tile]) -> list[bool]:
    """Whether each tile has at least one finite value of *band* of *path* (read per tile).

    Used to skip the tiles off the road: the ``speed_kmh`` band of ``operating.tif``
    (finite on travel lanes only) for ``potential``, the first H_P band of
    ``potential.tif`` for ``risk``.
    """
    from hydrorisk_gis.io.rasters import open_raster

    out = []
    with open_raster(path) as src:
        index = band if isinstance(band, int) else [d or "" for d in src.descriptions].index(band) + 1
        for t in tiles:
            values = src.read(index, window=t.window, masked=True)
            out.append(bool(np.any(np.isfinite(values.filled(np.nan).astype(np.float64)))))
    return out


def with_blocks(path: str | Path, tiles: list[Tile]) -> list[bool]:
    """Whether each tile meets a block that *path* holds on disk (read from the TIFF's block offsets).

    A sparse GeoTIFF (``SPARSE_OK``, as potential.tif) leaves out the blocks never
    written and those holding only nodata, so a tile meeting none of its blocks has no
    value; nothing is decoded to find out. A file that is not sparse holds every block:
    every tile is True. A kept tile may still hold no value (a block partly in it).
    """
    from hydrorisk_gis.io.rasters import open_raster

    with open_raster(path) as src:
        bh, bw = src.block_shapes[0]
        present = {}

        def has(by, bx):
            if (by, bx) not in present:
                present[(by, bx)] = bool(src.get_tag_item(f"BLOCK_OFFSET_{bx}_{by}", "TIFF", bidx=1))
            return present[(by, bx)]

        return [any(has(by, bx) for by in range(t.r0 // bh, (t.r0 + t.nr - 1) // bh + 1)
                    for bx in range(t.c0 // bw, (t.c0 + t.nc - 1) // bw + 1)) for t in tiles]


# --- schedulers ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Scheduler:
    """Where the tile tasks run.

    ``kind`` is ``threads`` (Dask's threaded scheduler in this process, the default),
    ``local-cluster`` (a ``dask.distributed.LocalCluster`` of *workers* process
    workers, one thread each, each limited to *memory_limit*) or ``address`` (an
    existing ``dask.distributed`` scheduler at *address*, e.g. ``tcp://10.0.0.5:8786``).
    """

    kind: str = "threads"
    workers: int = 1
    memory_limit: str = "auto"
    address: str | None = None


def parse_scheduler(text: str | None, *, workers: int = 1, memory_limit: str | None = "auto") -> Scheduler:
    """``threads`` | ``local-cluster`` | ``tcp://host:port`` (config ``dask.scheduler``) → :class:`Scheduler`."""
    text = (text or "threads").strip()
    if int(workers) != workers or workers < 1:
        raise InvalidArgumentError(f"--workers must be an integer >= 1, got {workers!r}")
    memory_limit = "auto" if memory_limit in (None, "") else str(memory_limit).strip()
    if memory_limit != "auto":
        from dask.utils import parse_bytes

        try:
            if parse_bytes(memory_limit) <= 0:
                raise ValueError(memory_limit)
        except (ValueError, TypeError):
            raise InvalidArgumentError(f"--memory-limit '{memory_limit}' is not a size; give e.g. 2GB or 512MiB, or "
                                       "auto (dask.memory_limit in the config)") from None
    if text in SCHEDULERS:
        return Scheduler(text, int(workers), memory_limit)
    if "://" in text and text.split("://", 1)[1]:
        return Scheduler("address", int(workers), memory_limit, text)
    raise InvalidArgumentError(f"--scheduler '{text}' is not one of {', '.join(SCHEDULERS)} or an address such as "
                               "tcp://host:8786 (dask.scheduler in the config)")


class Progress:
    """Log ``<label>: done/total tiles (pct), elapsed, ETA`` at least every *interval_s*.

    A daemon thread writes the line while tiles are running, so a slow tile does not
    silence the log; :meth:`advance` counts finished (or skipped) tiles.
    """

    def __init__(self, label: str, total: int, *, interval_s: float = PROGRESS_INTERVAL_S):
        self.label, self.total, self.interval_s = label, int(total), float(interval_s)
        self.done = 0
        self._t0 = time.perf_counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"progress-{label}", daemon=True)

    def line(self) -> str:
        """The progress line now."""
        elapsed = time.perf_counter() - self._t0
        pct = 100.0 * self.done / self.total if self.total else 100.0
        if 0 < self.done < self.total:
            eta = f"ETA {elapsed / self.done * (self.total - self.done):.0f} s"
        else:
            eta = "ETA -" if self.done < self.total else "done"
        return f"{self.label}: {self.done}/{self.total} tiles ({pct:.0f} %), {elapsed:.0f} s elapsed, {eta}"

    def _run(self):
        while not self._stop.wait(self.interval_s):
            log.info(self.line())

    def advance(self, n: int = 1) -> None:
        self.done += n

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        log.info(self.line())
        return False


class TileRunner:
    """Run tile tasks on a :class:`Scheduler`; results come back in submission order.

    Use as a context manager (a ``local-cluster`` is started on entry and closed on
    exit; an address is connected to and left running).
    """

    def __init__(self, scheduler: Scheduler | None = None):
        self.scheduler = scheduler or Scheduler()
        self.client = None
        self._cluster = None

    def __enter__(self):
        s = self.scheduler
        if s.kind == "local-cluster":
            from distributed import Client, LocalCluster

            self._cluster = LocalCluster(n_workers=s.workers, threads_per_worker=1, processes=True,
                                         memory_limit=s.memory_limit, dashboard_address=None,
                                         silence_logs=logging.WARNING)
            self.client = Client(self._cluster, set_as_default=False)
        elif s.kind == "address":
            from distributed import Client

            try:
                self.client = Client(s.address, set_as_default=False, timeout="20s")
            except OSError as exc:
                from hydrorisk_gis.errors import DataFileError

                raise DataFileError(f"cannot reach the Dask scheduler at {s.address} ({exc}); start it "
                                    "(dask scheduler) or set dask.scheduler: threads") from None
        return self

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
        self.client = self._cluster = None
        return False

    @property
    def slots(self) -> int:
        """How many tasks can run at once."""
        if self.client is not None:
            return max(1, sum(self.client.nthreads().values()))
        return self.scheduler.workers

    def ordered(self, func: Callable, items: list) -> Iterator:
        """``func(item)`` for each item, in order: one at a time on one slot, else at most
        ``2 × slots`` tasks ahead (the memory of the row-block loops this replaced)."""
        ahead = 1 if self.slots == 1 else 2 * self.slots
        if self.client is None:
            import dask

            for i in range(0, len(items), ahead):
                batch = items[i:i + ahead]
                tasks = [dask.delayed(func, pure=False)(item) for item in batch]
                if self.scheduler.workers <= 1:
                    yield from dask.compute(*tasks, scheduler="synchronous")
                else:
                    yield from dask.compute(*tasks, scheduler="threads", num_workers=self.scheduler.workers)
            return
        pending = deque()
        for item in items:
            pending.append(self.client.submit(func, item, pure=False))
            if len(pending) >= ahead:
                fut = pending.popleft()
                yield fut.result()
                fut.release()
        while pending:
            fut = pending.popleft()
            yield fut.result()
            fut.release()


def run_tiles(func: Callable, blocks: list[list[Tile]], *, runner: TileRunner, label: str,
              keep: list[bool] | None = None) -> Iterator[tuple[Tile, object]]:
    """Yield ``(tile, result)`` for every tile of *blocks*, row-major; a skipped tile's result is None.

    *func* is called as ``func(tile)`` for each kept tile (``keep`` in the flat
    row-major order of *blocks*; default: every tile). Progress is logged through
    :class:`Progress`. Only the tasks in flight are held, not a row block.
    """
    flat = [t for row in blocks for t in row]
    keep = [True] * len(flat) if keep is None else list(keep)
    if len(keep) != len(flat):
        raise InvalidArgumentError(f"keep has {len(keep)} flags for {len(flat)} tiles")
    todo = [t for t, k in zip(flat, keep) if k]
    with Progress(label, len(flat)) as progress:
        progress.advance(len(flat) - len(todo))
        results = runner.ordered(func, todo)
        for t, k in zip(flat, keep):
            if k:
                res = next(results)
                progress.advance()
                yield t, res
            else:
                yield t, None
    if len(flat) != len(todo):
        log.info("%s: %d of %d tiles skipped (no cell to evaluate)", label, len(flat) - len(todo), len(flat))


def tile_dask_array(func: Callable, blocks: list[list[Tile]], *, bands: int, dtype, fill=np.nan):
    """The tiles as one chunked ``dask.array`` of shape (bands, height, width).

    ``func(tile)`` must return an array of shape (bands, nr, nc) (or None: *fill*).
    Chunks follow the tiles, so each chunk is one task and nothing else is computed.
    """
    import dask
    import dask.array as da

    rows = []
    for row in blocks:
        cols = []
        for t in row:
            def one(tile=t):
                res = func(tile)
                return np.full((bands, tile.nr, tile.nc), fill, dtype=dtype) if res is None else res
            cols.append(da.from_delayed(dask.delayed(one, pure=False)(), shape=(bands, t.nr, t.nc), dtype=dtype))
        rows.append(da.concatenate(cols, axis=2))
    return da.concatenate(rows, axis=1)


class BlockWriter:
    """Tiles of a stage written into an open GeoTIFF as whole blocks, each once, in a fixed block order.

    :meth:`put` copies a tile's values (bands, nr, nc) into the blocks it overlaps
    (``None``: a tile not computed, nodata); a block is written with one
    ``dst.write`` when every cell of it has been put, and only after every block
    before it in *order* (``"C"`` row-major, ``"F"`` column-major: put the tiles in
    the same order, so that blocks complete as they come; tiles that straddle the
    file's blocks then hold one block row, or column, of the grid). A block that got only ``None`` tiles is not written
    at all (with ``SPARSE_OK=TRUE`` it reads as nodata and takes no disk; GDAL also
    leaves out a written block holding only nodata, so the file does not depend on
    which tiles were skipped). Memory: the blocks not yet written — those not complete
    and the complete ones waiting for an earlier block. With tiles one block row tall,
    put in row-major order (:func:`stage_tiles`), that is the blocks of the tile in
    hand; row blocks that are not whole block rows hold one block row of the grid.

    The output should be pixel-interleaved (GDAL's default): GDAL then writes a block's
    bytes when it leaves the cache or at close, in either case in the order the blocks
    were written here, so the file's bytes do not depend on the cache size or on what
    other threads read meanwhile. (A band-interleaved file's blocks still in the cache at
    close are written band by band, so its layout would follow the cache.)
    """

    def __init__(self, dst, *, dtype, fill=np.nan, order: str = "C"):
        if order not in ("C", "F"):
            raise InvalidArgumentError(f"block order must be 'C' (row-major) or 'F' (column-major), got {order!r}")
        if np.issubdtype(np.dtype(dtype), np.integer) and not np.isfinite(fill):
            raise InvalidArgumentError(f"an integer output ({np.dtype(dtype)}) needs a finite fill, got {fill!r}")
        self.dst, self.dtype, self.fill, self.order = dst, np.dtype(dtype), fill, order
        self.bh, self.bw = dst.block_shapes[0]
        self.height, self.width, self.bands = dst.height, dst.width, dst.count
        self.nby, self.nbx = -(-self.height // self.bh), -(-self.width // self.bw)
        self._pending: dict[int, list] = {}  # flat block index -> [array or None, cells put]
        self._complete: set[int] = set()
        self._next = 0  # the next block to write, in *order*
        self.written = 0  # blocks written (not all nodata)

    def _index(self, by: int, bx: int) -> int:
        return by * self.nbx + bx if self.order == "C" else bx * self.nby + by

    def _shape(self, k: int) -> tuple[int, int, int, int]:
        by, bx = divmod(k, self.nbx) if self.order == "C" else divmod(k, self.nby)[::-1]
        r0, c0 = by * self.bh, bx * self.bw
        return r0, c0, min(self.bh, self.height - r0), min(self.bw, self.width - c0)

    def put(self, tile: Tile, values) -> None:
        """Put *values* (shape (bands, tile.nr, tile.nc), or None for nodata) at *tile*'s window."""
        if values is not None and np.shape(values) != (self.bands, tile.nr, tile.nc):
            raise InvalidArgumentError(f"tile at row {tile.r0}, column {tile.c0} has shape {np.shape(values)}, "
                                       f"expected {(self.bands, tile.nr, tile.nc)}")
        for by in range(tile.r0 // self.bh, (tile.r0 + tile.nr - 1) // self.bh + 1):
            for bx in range(tile.c0 // self.bw, (tile.c0 + tile.nc - 1) // self.bw + 1):
                k = self._index(by, bx)
                r0, c0, nr, nc = self._shape(k)
                a0, a1 = max(r0, tile.r0), min(r0 + nr, tile.r0 + tile.nr)
                b0, b1 = max(c0, tile.c0), min(c0 + nc, tile.c0 + tile.nc)
                entry = self._pending.setdefault(k, [None, 0])
                if values is not None:
                    if entry[0] is None:
                        entry[0] = np.full((self.bands, nr, nc), self.fill, dtype=self.dtype)
                    entry[0][:, a0 - r0:a1 - r0, b0 - c0:b1 - c0] = \
                        values[:, a0 - tile.r0:a1 - tile.r0, b0 - tile.c0:b1 - tile.c0]
                entry[1] += (a1 - a0) * (b1 - b0)
                if entry[1] == nr * nc:
                    self._complete.add(k)
        self._flush()

    def _flush(self) -> None:
        from rasterio.windows import Window

        while self._next in self._complete:
            k = self._next
            array = self._pending.pop(k)[0]
            self._complete.discard(k)
            if array is not None:
                r0, c0, nr, nc = self._shape(k)
                self.dst.write(array, window=Window(c0, r0, nc, nr))
                self.written += 1
            self._next += 1

    def close(self) -> None:
        """Check every block was put whole (a programming error otherwise)."""
        if self._next != self.nby * self.nbx:
            raise RuntimeError(f"BlockWriter: {self.nby * self.nbx - self._next} block(s) never completed")


#: Block edge (cells) of the stages' GeoTIFFs (``io.rasters.GTIFF_OPTIONS``).
BLOCK_EDGE = 256


def stage_tiles(height: int, width: int, *, block_rows: int, tile_cols: int, values_per_cell: int,
                max_values: int, min_cells: int = 0) -> list[list[Tile]]:
    """The tiles of a per-cell stage: row blocks of *block_rows* rows, at most one block
    row of the output (:data:`BLOCK_EDGE`, so that a :class:`BlockWriter` completes the
    blocks tile by tile; more rows are cut to it) and at most the grid's height, tiles of *tile_cols* columns widened to *min_cells* cells
    (:func:`tile_columns`), then narrowed so that one tile holds at most about
    *max_values* values (*values_per_cell* per cell): to a multiple of *tile_cols*, or of
    256 columns for a full-width request, never below one such unit.

    The bound is on the tile, not on the row block: a tile's arrays, not the grid's
    width, set the memory of a task and of the :class:`BlockWriter`.
    """
    if block_rows < 1 or tile_cols < 0:
        raise InvalidArgumentError(f"block rows must be >= 1 and tile columns >= 0 (0 = full width), got "
                                   f"{block_rows} and {tile_cols}")
    rows = max(1, min(int(block_rows), BLOCK_EDGE, int(height)))
    cols = tile_columns(tile_cols, rows, width, min_cells=min_cells) or int(width)
    cap = int(max_values) // (rows * max(1, int(values_per_cell)))
    if cols > cap:
        unit = int(tile_cols) if tile_cols > 0 else BLOCK_EDGE
        cols = max(unit, cap // unit * unit)
    return plan_tiles(height, width, block_rows=rows, tile_cols=0 if cols >= width else cols)


def halo_cells(reach_m: float, cell_m: float) -> int:
    """Cells of halo so that every point within *reach_m* of a cell centre is read (+1 for interpolation)."""
    return int(math.ceil(reach_m / abs(cell_m))) + 1
