"""One recipe for running a stage over tiles: plan, skip, compute on Dask, write in order.

The per-cell stages (``potential``, ``risk``, ``rain-classes``) share this recipe
instead of each hand-writing a row-block loop:

1. :func:`plan_tiles` cuts the grid into row blocks of ``block_rows`` rows (the
   rows written to the output at once) and each row block into tiles of at most
   ``tile_cols`` columns (0 = the full width).
2. Tiles that hold no cell of interest (no travel lane, no potential) are skipped:
   :func:`occupied` reads one band of one file per tile and keeps the tiles where it
   is finite; a skipped tile is written as nodata, which is exactly what the stage
   writes for a cell it cannot evaluate (DESIGN §8: NaN outside the lanes).
3. Each kept tile is one Dask task: a module-level function (made picklable with
   :func:`functools.partial` over plain data, never an open file) that opens its
   inputs *by path* inside the task, reads its window (plus any halo it needs) and
   returns plain arrays. So a task runs as well on a thread, in a process of a
   ``dask.distributed`` ``LocalCluster`` or on a remote scheduler's worker.
4. :class:`TileRunner` computes the tasks with the chosen scheduler (``threads``,
   ``local-cluster`` or ``tcp://host:port``, :func:`parse_scheduler`) and hands the
   results back in row-major order, at most ``2 × workers`` tasks ahead, so the stage
   writes full-width row blocks in the same order whatever ran them: the GeoTIFF
   bytes are the same for every scheduler and every ``tile_cols``.

Why this and not ``xarray.DataArray.map_blocks`` / ``dask.array.map_overlap``: the
inputs are GeoTIFFs on disk and the halo a tile needs (the vehicle footprint of
``potential``, the bilinear source window of ``rain-classes``) is cheaper to *read*
with the tile than to exchange between chunks of an array held in memory; and the
outputs must be written in one file in a fixed order (a tiled-GeoTIFF store written
from the workers would put the strips in completion order, so the bytes would follow
the scheduler). A task over a window is what ``map_blocks`` would call per chunk; the
runner keeps the memory of the client at one row block of output and
``2 × workers`` tiles in flight (one with one worker). :func:`tile_dask_array` gives the same tasks as a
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


def run_row_blocks(func: Callable, blocks: list[list[Tile]], *, runner: TileRunner, label: str,
                   keep: list[bool] | None = None) -> Iterator[tuple[list[Tile], list]]:
    """Yield ``(tiles, results)`` per row block, in row order; a skipped tile's result is None.

    *func* is called as ``func(tile)`` for each kept tile (``keep`` in the flat
    row-major order of *blocks*; default: every tile). Progress is logged through
    :class:`Progress`.
    """
    flat = [t for row in blocks for t in row]
    keep = [True] * len(flat) if keep is None else list(keep)
    if len(keep) != len(flat):
        raise InvalidArgumentError(f"keep has {len(keep)} flags for {len(flat)} tiles")
    todo = [t for t, k in zip(flat, keep) if k]
    kept = {(t.r0, t.c0) for t in todo}
    with Progress(label, len(flat)) as progress:
        progress.advance(len(flat) - len(todo))
        results = runner.ordered(func, todo)
        for row in blocks:
            out = []
            for t in row:
                if (t.r0, t.c0) in kept:
                    out.append(next(results))
                    progress.advance()
                else:
                    out.append(None)
            yield row, out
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


def assemble(tiles: list[Tile], arrays: list, *, bands: int, width: int, dtype, fill=np.nan) -> np.ndarray:
    """One full-width row block (bands, nr, width) from its tiles' arrays (None: *fill*)."""
    nr = tiles[0].nr
    out = np.full((bands, nr, width), fill, dtype=dtype)
    for t, a in zip(tiles, arrays):
        if a is not None:
            out[:, :, t.c0:t.c0 + t.nc] = a
    return out


def halo_cells(reach_m: float, cell_m: float) -> int:
    """Cells of halo so that every point within *reach_m* of a cell centre is read (+1 for interpolation)."""
    return int(math.ceil(reach_m / abs(cell_m))) + 1
