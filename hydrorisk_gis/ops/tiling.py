"""Tiles, scratch arrays, perimeter exchange and Dask scheduling for tiled solves.

A raster larger than memory is processed tile by tile.  Three pieces make a tiled
global solve (depression filling, flat resolution, flow accumulation) give exactly
the untiled answer while the memory stays set by the tile size:

- :class:`TileGrid` — the partition of the grid into tiles of ``tile_size`` cells.
- :class:`ScratchArray` — a raw on-disk array read and written by window with
  ``os.pread``/``os.pwrite`` (no memory map, so the pages it touches stay in the page
  cache and never count in the process's resident memory).
- :class:`PerimeterStore` — the values on every tile's outer rows and columns
  (O(cells / tile_size) memory).  A tile's one-cell halo ring is assembled from its
  neighbours' perimeters, which is all a tile kernel needs.

Two schedules run the tile kernels through Dask's threaded scheduler (the numba
kernels release the GIL):

- :func:`relax_to_fixed_point` — Jacobi rounds over the tiles whose halo changed, for
  monotone fixed points (filling, flat distances); the answer is the unique fixed
  point of the cell equations, whatever the tiling.
- :func:`run_tile_dag` — tiles in the topological order of the tile-to-tile flow
  graph (strongly connected groups of tiles iterated until their perimeters stop
  changing), for flow accumulation: the tile-perimeter graph idea of Barnes (2017),
  "Parallel non-divergent flow accumulation for trillion cell digital elevation
  models on desktops or clusters", Environmental Modelling & Software 92, 202-212.
"""

from __future__ import annotations

import heapq
import logging
import os
import shutil
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import dask
import numpy as np

log = logging.getLogger(__name__)

#: Default tile edge (cells): a 2048 x 2048 surface is one tile.
DEFAULT_TILE_SIZE = 2048


@dataclass(frozen=True)
class Tile:
    """One tile: index (i, j) in the tile grid and its cell window [r0, r1) x [c0, c1)."""

    i: int
    j: int
    r0: int
    r1: int
    c0: int
    c1: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.r1 - self.r0, self.c1 - self.c0)

    @property
    def window(self):
        """The tile as a :class:`rasterio.windows.Window`."""
        from rasterio.windows import Window

        return Window(self.c0, self.r0, self.c1 - self.c0, self.r1 - self.r0)


@dataclass(frozen=True)
class TileGrid:
    """Partition of an (height, width) grid into square tiles of ``tile_size`` cells."""

    height: int
    width: int
    tile_size: int

    def __post_init__(self):
        if self.tile_size < 1:
            from hydrorisk_gis.errors import InvalidArgumentError

            raise InvalidArgumentError(f"tile size must be >= 1 cell, got {self.tile_size}")

    @property
    def n_tile_rows(self) -> int:
        return -(-self.height // self.tile_size)

    @property
    def n_tile_cols(self) -> int:
        return -(-self.width // self.tile_size)

    @property
    def n_tiles(self) -> int:
        return self.n_tile_rows * self.n_tile_cols

    def tile(self, i: int, j: int) -> Tile:
        t = self.tile_size
        return Tile(i, j, i * t, min((i + 1) * t, self.height), j * t, min((j + 1) * t, self.width))

    def tiles(self) -> list[Tile]:
        """All tiles, row-major."""
        return [self.tile(i, j) for i in range(self.n_tile_rows) for j in range(self.n_tile_cols)]

    def index(self, tile: Tile) -> int:
        return tile.i * self.n_tile_cols + tile.j

    def neighbours(self, tile: Tile) -> list[Tile]:
        """The (up to 8) tiles around *tile*."""
        out = []
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if di == 0 and dj == 0:
                    continue
                i, j = tile.i + di, tile.j + dj
                if 0 <= i < self.n_tile_rows and 0 <= j < self.n_tile_cols:
                    out.append(self.tile(i, j))
        return out


class ScratchArray:
    """A raw (height, width) array in a file, read and written by window.

    Parameters
    ----------
    path : path-like
        File to create (overwritten).
    shape : (int, int)
        Grid shape.
    dtype : numpy dtype
        Element type.
    fill : scalar
        Value of reads beyond the grid (the file starts as zeros: write every
        window before reading it).
    """

    def __init__(self, path, shape, dtype, fill):
        self.path = Path(path)
        self.shape = tuple(shape)
        self.dtype = np.dtype(dtype)
        self.fill = fill
        # a sparse file: every tile writes its whole window before anyone reads it;
        # *fill* is what reads beyond the grid return
        try:
            with open(self.path, "wb") as fh:
                fh.truncate(self.shape[0] * self.shape[1] * self.dtype.itemsize)
        except OSError as exc:  # name the file (a full disk's error carries none)
            raise OSError(exc.errno, f"{exc.strerror} (scratch file of the tiled solve)", str(self.path)) from None
        self._fd = os.open(self.path, os.O_RDWR)
        self._blank = None  # (tile size, bool array per tile) of tiles never written: reads give *fill*

    def set_blank(self, tile_size: int, blank: np.ndarray) -> None:
        """Declare tiles (of *tile_size* cells, ``blank[i, j]`` True) that are never written:
        reads of their cells return *fill*, as if each had been written with *fill* (the
        tiles of a tiled solve with no domain cell, which the solve skips)."""
        blank = np.asarray(blank, dtype=bool)
        self._blank = (int(tile_size), blank) if blank.any() else None

    def _fill_blank(self, out: np.ndarray, r0: int, c0: int, rr0: int, rr1: int, cc0: int, cc1: int) -> None:
        size, blank = self._blank
        for i in range(rr0 // size, (rr1 - 1) // size + 1):
            for j in range(cc0 // size, (cc1 - 1) // size + 1):
                if blank[i, j]:
                    a, b = max(rr0, i * size), min(rr1, (i + 1) * size)
                    c, d = max(cc0, j * size), min(cc1, (j + 1) * size)
                    out[a - r0:b - r0, c - c0:d - c0] = self.fill

    def close(self):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def read(self, r0: int, r1: int, c0: int, c1: int, *, outside=None, out: np.ndarray | None = None) -> np.ndarray:
        """Window [r0, r1) x [c0, c1); parts beyond the grid get *outside* (default: fill).

        *out*, when given, is an array of the window's shape and dtype whose rows are
        contiguous (a C array, or a block of columns of one) that the rows are read
        straight into (no intermediate copy); it is returned.
        """
        h, w = self.shape
        if out is None:
            out = np.empty((r1 - r0, c1 - c0), dtype=self.dtype)
        elif out.shape != (r1 - r0, c1 - c0) or out.dtype != self.dtype or not _rows_contiguous(out):
            raise ValueError(f"out must be a {self.dtype} array of shape {(r1 - r0, c1 - c0)} whose rows are "
                             "C-contiguous")
        rr0, rr1, cc0, cc1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
        if rr0 >= rr1 or cc0 >= cc1:
            out[...] = self.fill if outside is None else outside
            return out
        if rr0 > r0 or rr1 < r1 or cc0 > c0 or cc1 < c1:
            value = self.fill if outside is None else outside
            out[:rr0 - r0] = value
            out[rr1 - r0:] = value
            out[:, :cc0 - c0] = value
            out[:, cc1 - c0:] = value
        item = self.dtype.itemsize
        for r in range(rr0, rr1):  # one preadv per row, straight into the output row
            os.preadv(self._fd, [out[r - r0, cc0 - c0:cc1 - c0]], (r * w + cc0) * item)
        if self._blank is not None:
            self._fill_blank(out, r0, c0, rr0, rr1, cc0, cc1)
        return out

    def write(self, r0: int, c0: int, values: np.ndarray) -> None:
        """Write *values* with its top-left corner at (r0, c0) (must lie inside the grid).

        Rows are written straight from the array's memory when they are contiguous (a
        block of columns of a C array, e.g. a tile's interior), else from a copy.
        """
        values = np.asarray(values, dtype=self.dtype)
        if values.ndim != 2 or not _rows_contiguous(values):
            values = np.ascontiguousarray(values)
        w = self.shape[1]
        item = self.dtype.itemsize
        for k in range(values.shape[0]):  # one pwritev per row, from the array's memory
            os.pwritev(self._fd, [values[k]], ((r0 + k) * w + c0) * item)


def _rows_contiguous(arr: np.ndarray) -> bool:
    """True when every row of the 2-D *arr* is one contiguous run of memory."""
    return arr.ndim == 2 and (arr.shape[1] <= 1 or arr.strides[1] == arr.itemsize)


class Scratch:
    """A temporary folder of :class:`ScratchArray` files, removed on close."""

    def __init__(self, shape, *, directory=None):
        self.shape = tuple(shape)
        self.dir = Path(tempfile.mkdtemp(prefix="hydrorisk-tiles-", dir=directory))
        self.arrays: dict[str, ScratchArray] = {}
        self.blank = None

    def create(self, name: str, dtype, fill, *, shape=None) -> ScratchArray:
        """A new :class:`ScratchArray` *name* of the folder's shape (or *shape*, e.g. the
        (height, width + 1) faces of a staggered grid)."""
        arr = ScratchArray(self.dir / f"{name}.raw", self.shape if shape is None else shape, dtype, fill)
        if self.blank is not None and shape is None:
            arr.set_blank(*self.blank)
        self.arrays[name] = arr
        return arr

    def set_blank(self, tile_size: int, blank: np.ndarray) -> None:
        """Tiles never written, for every array of the folder's shape, present and to come
        (:meth:`ScratchArray.set_blank`)."""
        self.blank = (int(tile_size), np.asarray(blank, dtype=bool))
        for arr in self.arrays.values():
            if arr.shape == self.shape:
                arr.set_blank(*self.blank)

    def __getitem__(self, name: str) -> ScratchArray:
        return self.arrays[name]

    def close(self):
        for arr in self.arrays.values():
            arr.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class PerimeterStore:
    """Values on the outer rows and columns of every tile, for one field.

    Parameters
    ----------
    grid : TileGrid
    dtype : numpy dtype
    unknown : scalar
        Value before a tile has written its perimeter.
    outside : scalar
        Value returned beyond the edge of the grid.
    """

    def __init__(self, grid: TileGrid, dtype, *, unknown, outside):
        self.grid = grid
        self.dtype = np.dtype(dtype)
        self.outside = outside
        rows, cols = set(), set()
        for i in range(grid.n_tile_rows):
            t = grid.tile(i, 0)
            rows.update((t.r0, t.r1 - 1))
        for j in range(grid.n_tile_cols):
            t = grid.tile(0, j)
            cols.update((t.c0, t.c1 - 1))
        self.rows = {r: np.full(grid.width, unknown, dtype=self.dtype) for r in sorted(rows)}
        self.cols = {c: np.full(grid.height, unknown, dtype=self.dtype) for c in sorted(cols)}

    def _row(self, r: int, c0: int, c1: int) -> np.ndarray:
        out = np.full(c1 - c0, self.outside, dtype=self.dtype)
        if 0 <= r < self.grid.height:
            a, b = max(c0, 0), min(c1, self.grid.width)
            out[a - c0:b - c0] = self.rows[r][a:b]
        return out

    def _col(self, c: int, r0: int, r1: int) -> np.ndarray:
        out = np.full(r1 - r0, self.outside, dtype=self.dtype)
        if 0 <= c < self.grid.width:
            out[:] = self.cols[c][r0:r1]
        return out

    def halo_ext(self, tile: Tile, *, interior=None) -> np.ndarray:
        """Array (h + 2, w + 2): the halo ring from the neighbours, *interior* inside
        (default: the tile's own perimeter values and *outside* elsewhere)."""
        h, w = tile.shape
        ext = np.full((h + 2, w + 2), self.outside, dtype=self.dtype)
        ext[0, :] = self._row(tile.r0 - 1, tile.c0 - 1, tile.c1 + 1)
        ext[-1, :] = self._row(tile.r1, tile.c0 - 1, tile.c1 + 1)
        ext[1:-1, 0] = self._col(tile.c0 - 1, tile.r0, tile.r1)
        ext[1:-1, -1] = self._col(tile.c1, tile.r0, tile.r1)
        if interior is not None:
            ext[1:-1, 1:-1] = interior
        else:
            ext[1, 1:-1] = self.rows[tile.r0][tile.c0:tile.c1]
            ext[-2, 1:-1] = self.rows[tile.r1 - 1][tile.c0:tile.c1]
            ext[1:-1, 1] = self.cols[tile.c0][tile.r0:tile.r1]
            ext[1:-1, -2] = self.cols[tile.c1 - 1][tile.r0:tile.r1]
        return ext

    @staticmethod
    def perimeter_of(values: np.ndarray) -> tuple[np.ndarray, ...]:
        """(top row, bottom row, left column, right column) copies of a tile array."""
        return (values[0].copy(), values[-1].copy(), values[:, 0].copy(), values[:, -1].copy())

    def update(self, tile: Tile, perimeter: tuple[np.ndarray, ...]) -> bool:
        """Store a tile's perimeter; True when any stored value changed (bitwise)."""
        top, bottom, left, right = perimeter
        changed = False
        for store, key, lo, hi, vals in (
            (self.rows, tile.r0, tile.c0, tile.c1, top),
            (self.rows, tile.r1 - 1, tile.c0, tile.c1, bottom),
            (self.cols, tile.c0, tile.r0, tile.r1, left),
            (self.cols, tile.c1 - 1, tile.r0, tile.r1, right),
        ):
            old = store[key][lo:hi]
            if not changed and not _same_bits(old, vals):
                changed = True
            old[:] = vals
        return changed


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.tobytes() == np.ascontiguousarray(b, dtype=a.dtype).tobytes()


def compute_tasks(tasks: list, *, workers: int) -> list:
    """Run a list of ``dask.delayed`` objects on the threaded scheduler."""
    if not tasks:
        return []
    import dask.threaded

    # a callable scheduler skips dask's probe for a distributed client (an import of
    # ``distributed`` that costs a second)
    return list(dask.compute(*tasks, scheduler=dask.threaded.get, num_workers=max(1, int(workers))))


def map_tiles(func: Callable[[Tile], object], tiles: Iterable[Tile], *, workers: int) -> list:
    """``[func(t) for t in tiles]`` in parallel with Dask (threads)."""
    return compute_tasks([dask.delayed(func, pure=False)(t) for t in tiles], workers=workers)


def relax_to_fixed_point(grid: TileGrid, solve: Callable[[Tile], tuple], store: PerimeterStore, *,
                         needs_update: Callable[[Tile], bool] | None = None, workers: int = 1,
                         what: str = "relaxation", max_rounds: int | None = None) -> int:
    """Jacobi rounds of tile solves until no tile perimeter changes.

    Parameters
    ----------
    grid : TileGrid
    solve : callable(tile) -> perimeter tuple
        Solves one tile from its halo (read from *store*), writes its interior result
        wherever it keeps it, and returns the new perimeter
        (:meth:`PerimeterStore.perimeter_of`).  Must be a pure function of the tile
        data and the halo.
    store : PerimeterStore
        Holds the perimeters; updated between rounds, so a round is deterministic.
    needs_update : callable(tile) -> bool, optional
        Cheap test (on stored values only) whether a neighbour of a changed tile can
        change at all; default: always re-solve.
    workers : int
        Dask threads.

    Returns
    -------
    int
        Number of tile solves.
    """
    dirty = grid.tiles()
    rounds = 0
    solves = 0
    limit = max_rounds if max_rounds is not None else 4 * grid.n_tiles + 8
    while dirty:
        rounds += 1
        if rounds > limit:  # pragma: no cover - a monotone fixed point always converges
            raise RuntimeError(f"{what}: no fixed point after {limit} rounds")
        results = map_tiles(solve, dirty, workers=workers)
        solves += len(dirty)
        changed = [t for t, perim in zip(dirty, results) if store.update(t, perim)]
        candidates = {}
        for t in changed:
            for nbr in grid.neighbours(t):
                candidates[grid.index(nbr)] = nbr
        dirty = [candidates[k] for k in sorted(candidates)]
        if needs_update is not None:
            dirty = [t for t in dirty if needs_update(t)]
        log.debug("%s: round %d, %d tiles changed, %d to redo", what, rounds, len(changed), len(dirty))
    log.info("%s: %d tile solves in %d rounds over %d tiles", what, solves, rounds, grid.n_tiles)
    return solves


def run_tile_dag(grid: TileGrid, edges: Iterable[tuple[int, int]], solve: Callable[[Tile], bool], *,
                 workers: int = 1, what: str = "accumulation") -> int:
    """Solve tiles in the topological order of a tile-to-tile flow graph.

    Parameters
    ----------
    grid : TileGrid
    edges : iterable of (upstream tile index, downstream tile index)
        Flow from one tile into another.
    solve : callable(tile) -> bool
        Solves one tile from its halo, stores its results and perimeter, and returns
        True when its perimeter changed.  Every tile outside a strongly connected
        group is solved once, after all its upstream tiles.  In a strongly connected
        group (flow crossing back and forth between tiles) each tile is solved once and
        then again only when a tile that sends it flow changed its perimeter (a work
        list in tile-index order), until none changes; the cells' flow graph is acyclic,
        so the converged values are the same bits in any order of solves.
    workers : int
        Dask threads.

    Returns
    -------
    int
        Number of tile solves.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = grid.n_tiles
    edges = sorted(set((int(a), int(b)) for a, b in edges if a != b))
    if edges:
        src, dst = np.array(edges).T
        adj = coo_matrix((np.ones(len(edges)), (src, dst)), shape=(n, n)).tocsr()
    else:
        adj = coo_matrix((n, n)).tocsr()
    n_groups, label = connected_components(adj, directed=True, connection="strong")
    members: dict[int, list[int]] = {}
    for idx in range(n):
        members.setdefault(int(label[idx]), []).append(idx)
    upstream: dict[int, set[int]] = {g: set() for g in members}
    for a, b in edges:
        ga, gb = int(label[a]), int(label[b])
        if ga != gb:
            upstream[gb].add(ga)
    order = _topological(upstream)
    tiles = grid.tiles()
    counter = {"solves": 0}
    lock = threading.Lock()

    receivers: dict[int, list[int]] = {}
    for a, b in edges:
        if label[a] == label[b]:
            receivers.setdefault(a, []).append(b)

    def run_group(group: int, *_deps):
        idxs = members[group]
        # a work list: a tile is solved again only after a tile sending it flow changed (a
        # lone tile has no receiver in its group: one solve); a sweep of the whole group
        # per change re-solved tiles whose inflow had not changed
        heap = sorted(idxs)
        queued = set(idxs)
        limit = 4 * len(idxs) * grid.tile_size * len(idxs) + 8
        solves = 0
        while heap:
            idx = heapq.heappop(heap)
            queued.discard(idx)
            solves += 1
            if solve(tiles[idx]):
                for nxt in receivers.get(idx, ()):
                    if nxt not in queued:
                        queued.add(nxt)
                        heapq.heappush(heap, nxt)
            if solves > limit:  # pragma: no cover - the cells' flow graph is acyclic
                raise RuntimeError(f"{what}: tiles {idxs} did not converge")
        with lock:
            counter["solves"] += solves
        return group

    delayed = {}
    for g in order:
        delayed[g] = dask.delayed(run_group, pure=False)(g, *[delayed[u] for u in sorted(upstream[g])])
    sinks = [delayed[g] for g in order]
    compute_tasks(sinks, workers=workers)
    big = max(len(m) for m in members.values())
    log.info("%s: %d tile solves over %d tiles (%d groups, largest %d tiles)", what, counter["solves"], n,
             n_groups, big)
    return counter["solves"]


def _topological(upstream: dict[int, set[int]]) -> list[int]:
    """Kahn's order of a DAG given each node's upstream set."""
    downstream: dict[int, list[int]] = {g: [] for g in upstream}
    indeg = {g: len(u) for g, u in upstream.items()}
    for g, ups in upstream.items():
        for u in ups:
            downstream[u].append(g)
    ready = sorted(g for g, d in indeg.items() if d == 0)
    order = []
    while ready:
        g = ready.pop(0)
        order.append(g)
        for d in sorted(downstream[g]):
            indeg[d] -= 1
            if indeg[d] == 0:
                ready.append(d)
    return order
