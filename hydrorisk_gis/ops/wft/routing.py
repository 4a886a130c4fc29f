"""The rain-independent kinematic routing (DESIGN §4.1), tiled, exact for any tiling.

:func:`compute_routing` fills the surface with flat resolution (priority-flood,
Barnes et al. 2014), takes D∞ directions (Tarboton 1997, with the width and
direction corrections of DESIGN §4.1), the specific contributing area, the
longest flow-path length and its mean slope, tile by tile with Dask, exactly
equal to the untiled answer. It runs once per surface (``hydrorisk route``);
every rain class reuses it (:func:`load_routing`), since a is independent of I.

Passes (``T`` = tile size; memory is O(T²) per worker plus O(cells / T) for the
tile perimeters):

0. copy the surface (mask applied) into a scratch file, tile by tile;
1. priority-flood fill, relaxed over the tiles to the global fixed point;
2. flat distances, relaxed likewise;
3. D∞ facets, slope and direction (local, one pass), and the tile-to-tile flow graph;
4. accumulation in the topological order of that graph (Barnes 2017);
5. (:func:`write_routing`) the bands written to ``routing.tif``.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.io.contracts import ROUTING
from hydrorisk_gis.io.rasters import GridSpec, gdal_cache, open_raster, require_same_grid
from hydrorisk_gis.io.windows import WindowWriter, read_window_bands
from hydrorisk_gis.kernels import dinf, fill, sheetflow
from hydrorisk_gis.kernels.sums import ExactSum
from hydrorisk_gis.ops.tiling import (DEFAULT_TILE_SIZE, PerimeterStore, Scratch, Tile, TileGrid, map_tiles,
                                      relax_to_fixed_point, run_tile_dag)
from hydrorisk_gis.ops.wft.options import GDAL_CACHE_MB, SurfaceInput, WftJob

log = logging.getLogger(__name__)

#: Bands of ``routing.tif`` (docs/architecture.md), in file order.
ROUTING_BANDS = ROUTING.names  # the file's contract (io.contracts), in band order


class RowBands:
    """Bands of rows of one tile run side by side, for the per-cell passes of a lone tile.

    With fewer tiles than workers the Dask pool leaves cores idle; the per-cell kernels
    (``dinf.facets_rows``, ``dinf.routing_bands_rows``, the sheet-flow depth) then cut a
    tile into *threads* bands of rows, each written to its own rows of the outputs, so
    the arrays are the same as from one call (the priority flood and the accumulation
    stay sequential).  Numba kernels release the GIL (``nogil``).
    """

    #: Fewest rows per band (a thread for fewer costs more than it saves).
    MIN_ROWS = 64

    def __init__(self, threads: int):
        self.threads = max(1, int(threads))
        self._pool = ThreadPoolExecutor(self.threads - 1) if self.threads > 1 else None

    def spans(self, n_rows: int) -> list[tuple[int, int]]:
        """(start, stop) of near-equal bands covering ``range(n_rows)``."""
        parts = max(1, min(self.threads, n_rows // self.MIN_ROWS))
        cuts = [n_rows * k // parts for k in range(parts + 1)]
        return list(zip(cuts[:-1], cuts[1:]))

    def run(self, func, n_rows: int) -> list:
        """``[func(start, stop) for each band]``, the first band here, the others on the pool."""
        spans = self.spans(n_rows)
        if self._pool is None or len(spans) == 1:
            return [func(a, b) for a, b in spans]
        futures = [self._pool.submit(func, a, b) for a, b in spans[1:]]
        try:
            first = func(*spans[0])
        finally:
            results = [f.result() for f in futures]
        return [first] + results

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class Routing:
    """Result of :func:`compute_routing`: band source plus summary figures."""

    grid: GridSpec
    dx_m: float
    min_slope: float
    cells: int
    domain_area_m2: float
    outflow_area_m2: float
    sink_area_m2: float
    min_slope_cells: int
    tile_size: int
    n_tiles: int
    tile_solves: dict = field(default_factory=dict)
    wall_s: float = 0.0
    scratch: Scratch | None = None
    path: Path | None = None

    def read(self, tile: Tile, names=ROUTING_BANDS) -> dict[str, np.ndarray]:
        """Routing bands of one tile as float64 (float32 precision, as in the file)."""
        if self.scratch is not None:
            return {n: self.scratch[n].read(tile.r0, tile.r1, tile.c0, tile.c1).astype(np.float64)
                    for n in names}
        return read_window_bands(self.path, list(names), tile.window, what="--routing")

    def tags(self) -> dict[str, str]:
        return {"min_slope": repr(self.min_slope), "dx_m": repr(self.dx_m), "cells": str(self.cells),
                "domain_area_m2": repr(self.domain_area_m2), "outflow_area_m2": repr(self.outflow_area_m2),
                "sink_area_m2": repr(self.sink_area_m2), "min_slope_cells": str(self.min_slope_cells),
                "tile_size": str(self.tile_size), "generator": "hydrorisk route (D-infinity, DESIGN 4.1)"}

    def close(self):
        if self.scratch is not None:
            self.scratch.close()
            self.scratch = None


def load_routing(path, *, surface: SurfaceInput | None = None) -> Routing:
    """Open a ``routing.tif`` written by ``hydrorisk route``; check its grid and bands."""
    path = Path(path)
    with open_raster(path, what="--routing") as src:
        grid = GridSpec(src.transform, src.crs, src.width, src.height)
        names = list(src.descriptions)
        tags = src.tags()
    missing = [n for n in ROUTING_BANDS if n not in names]
    if missing:
        raise DataFileError(f"--routing '{path}' lacks band(s) {', '.join(missing)}; write it with 'hydrorisk route'")
    if surface is not None:
        require_same_grid(surface.grid, grid, name_a=f"SURFACE '{surface.path}'", name_b=f"--routing '{path}'")
    try:
        return Routing(grid=grid, dx_m=float(tags["dx_m"]), min_slope=float(tags["min_slope"]),
                       cells=int(tags["cells"]), domain_area_m2=float(tags["domain_area_m2"]),
                       outflow_area_m2=float(tags["outflow_area_m2"]), sink_area_m2=float(tags["sink_area_m2"]),
                       min_slope_cells=int(tags["min_slope_cells"]), tile_size=int(tags["tile_size"]),
                       n_tiles=0, path=path)
    except KeyError as exc:
        raise DataFileError(f"--routing '{path}' lacks the tag {exc}; write it with 'hydrorisk route'") from None


def compute_routing(surface: SurfaceInput, *, tile_size: int = DEFAULT_TILE_SIZE, workers: int = 1,
                    min_slope: float = sheetflow.DEFAULT_MIN_SLOPE, scratch_dir=None) -> Routing:
    """Rain-independent kinematic routing of a surface, tiled, exact for any tiling.

    Parameters
    ----------
    surface : SurfaceInput
        From :func:`open_surface`.
    tile_size : int
        Tile edge in cells (memory per worker ≈ 200 bytes × tile_size²).
    workers : int
        Dask threads.
    min_slope : float
        Lower bound of the slope (m/m); where it binds the cell is flagged.
    scratch_dir : path-like, optional
        Folder for the scratch files (default: the system temporary folder).

    Returns
    -------
    Routing
        With the bands in scratch files; call :meth:`Routing.close` when done (or
        :func:`write_routing`).
    """
    if not min_slope > 0:
        raise InvalidArgumentError(f"--min-slope must be > 0, got {min_slope!r}; use e.g. 0.001")
    start = time.perf_counter()
    grid = TileGrid(surface.grid.height, surface.grid.width, int(tile_size))
    dx = float(surface.dx_m)
    shape = surface.grid.shape
    scratch = Scratch(shape, directory=scratch_dir)
    try:
        with gdal_cache(GDAL_CACHE_MB):
            routing = _route(surface, grid, dx, scratch, workers=workers, min_slope=min_slope)
    except BaseException:
        scratch.close()
        raise
    routing.wall_s = time.perf_counter() - start
    log.info("routing: %d cells in %d tiles, %.2f s", routing.cells, grid.n_tiles, routing.wall_s)
    return routing


def _route(surface: SurfaceInput, grid: TileGrid, dx: float, scratch: Scratch, *, workers: int,
           min_slope: float) -> Routing:
    with RowBands(max(1, workers // grid.n_tiles)) as bands:
        return _route_passes(surface, grid, dx, scratch, bands, workers=workers, min_slope=min_slope)


def _route_passes(surface: SurfaceInput, grid: TileGrid, dx: float, scratch: Scratch, bands: RowBands, *,
                  workers: int, min_slope: float) -> Routing:
    clock = time.perf_counter()

    def lap(what):
        nonlocal clock
        now = time.perf_counter()
        log.info("routing: %s %.2f s", what, now - clock)
        clock = now

    z_arr = scratch.create("z", np.float64, np.nan)
    z_store = PerimeterStore(grid, np.float64, unknown=np.nan, outside=np.nan)

    # pass 0: surface (mask applied) into scratch
    def load(t: Tile):
        z, domain = surface.read(t.window)
        bad = np.isinf(z) & surface.mask_domain(t.window)
        if bad.any():  # not nodata: a damaged or mis-exported surface
            i, j = (int(v[0]) for v in np.nonzero(bad))
            raise DataFileError(f"SURFACE '{surface.path}' holds infinite heights (the first at row {t.r0 + i}, "
                                f"column {t.c0 + j}); mark them as nodata or rebuild it with hydrorisk surface")
        z[~domain] = np.nan
        n = int(np.isfinite(z).sum())
        if n:  # a tile without a domain cell is declared blank below (Scratch.set_blank): its reads give NaN
            z_arr.write(t.r0, t.c0, z)
        return PerimeterStore.perimeter_of(z), n

    loaded = map_tiles(load, grid.tiles(), workers=workers)
    cells = 0
    blank = np.zeros((grid.n_tile_rows, grid.n_tile_cols), dtype=bool)
    for t, (perim, n) in zip(grid.tiles(), loaded):
        z_store.update(t, perim)
        cells += n
        blank[t.i, t.j] = n == 0
    if cells == 0:
        raise InvalidArgumentError(f"SURFACE '{surface.path}' has no valid cells inside the domain (all nodata"
                                   f"{' or outside --mask' if surface.mask_path else ''}); check the inputs")
    # Tiles with no domain cell (off the road footprint, outside --mask) are not solved:
    # every pass would give them its outside value (NaN heights, unreached flats, the
    # OUTSIDE facet, no area), which is what their scratch windows now read as
    # (Scratch.set_blank) and what their perimeters hold — the same bits as solving them.
    scratch.set_blank(grid.tile_size, blank)
    n_blank = int(blank.sum())
    log.info("routing: %d domain cells, %d tiles of %d cells (%d without a domain cell, skipped)", cells,
             grid.n_tiles, grid.tile_size, n_blank)
    lap("read")

    def is_blank(t: Tile) -> bool:
        return bool(blank[t.i, t.j])

    def ext_read(arr, t: Tile, outside):
        return arr.read(t.r0 - 1, t.r1 + 1, t.c0 - 1, t.c1 + 1, outside=outside)

    # pass 1: fill
    f_arr = scratch.create("filled", np.float64, np.nan)
    f_store = PerimeterStore(grid, np.float64, unknown=np.inf, outside=np.nan)

    def solve_fill(t: Tile):
        if is_blank(t):
            return PerimeterStore.perimeter_of(np.full(t.shape, np.nan))
        z_ext = ext_read(z_arr, t, np.nan)
        filled = fill.fill_tile(z_ext, f_store.halo_ext(t))
        f_arr.write(t.r0, t.c0, filled)
        return PerimeterStore.perimeter_of(filled)

    def fill_needs(t: Tile):
        return bool(fill.fill_ring_can_lower(f_store.halo_ext(t), z_store.halo_ext(t)))

    solves = {"fill": relax_to_fixed_point(grid, solve_fill, f_store, needs_update=fill_needs, workers=workers,
                                           what="fill")}

    lap("fill")
    # pass 2: flat distances
    d_arr = scratch.create("flat_distance", np.int32, fill.UNREACHED)
    d_store = PerimeterStore(grid, np.int32, unknown=fill.UNREACHED, outside=fill.UNREACHED)

    def solve_flats(t: Tile):
        if is_blank(t):
            return PerimeterStore.perimeter_of(np.full(t.shape, fill.UNREACHED, dtype=np.int32))
        dist = fill.flat_distance_tile(ext_read(f_arr, t, np.nan), d_store.halo_ext(t))
        d_arr.write(t.r0, t.c0, dist)
        return PerimeterStore.perimeter_of(dist)

    def flat_needs(t: Tile):
        return bool(fill.flat_ring_can_lower(f_store.halo_ext(t), d_store.halo_ext(t)))

    solves["flats"] = relax_to_fixed_point(grid, solve_flats, d_store, needs_update=flat_needs, workers=workers,
                                           what="flats")

    lap("flats")
    # pass 3: directions
    facet_arr = scratch.create("facet", np.int8, dinf.OUTSIDE)
    pdiag_arr = scratch.create("p_diag", np.float64, 0.0)
    slope_arr = scratch.create("slope_raw", np.float64, 0.0)
    out = {n: scratch.create(n, np.float32, np.nan) for n in ROUTING_BANDS}

    def directions(t: Tile):
        if is_blank(t):
            return np.zeros((3, 3), dtype=bool)
        f_ext = ext_read(f_arr, t, np.nan)
        d_ext = ext_read(d_arr, t, fill.UNREACHED)
        h, w = t.shape
        facet = np.empty((h, w), dtype=np.int8)
        p_diag, slope, angle = np.empty((h, w)), np.empty((h, w)), np.empty((h, w))

        def rows(a: int, b: int):  # per cell: bands of rows side by side give the same arrays
            dinf.facets_rows(f_ext, d_ext, dx, a, b, facet, p_diag, slope, angle)
            r0 = t.r0 + a
            filled = f_ext[1 + a:1 + b, 1:-1]
            facet_arr.write(r0, t.c0, facet[a:b])
            pdiag_arr.write(r0, t.c0, p_diag[a:b])
            slope_arr.write(r0, t.c0, slope[a:b])
            out["filled_z_m"].write(r0, t.c0, filled)
            out["ponded_depth_m"].write(r0, t.c0, filled - z_arr.read(r0, t.r0 + b, t.c0, t.c1))
            out["flow_dir_rad"].write(r0, t.c0, angle[a:b])

        bands.run(rows, h)
        return dinf.outgoing_tiles(facet, p_diag, f_ext)

    dir_results = map_tiles(directions, grid.tiles(), workers=workers)
    edges = []
    for t, outgoing in zip(grid.tiles(), dir_results):
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if outgoing[di + 1, dj + 1]:
                    edges.append((grid.index(t), grid.index(grid.tile(t.i + di, t.j + dj))))

    lap("directions")
    # pass 4: accumulation over the tile DAG
    stores = {k: PerimeterStore(grid, np.float64, unknown=0.0, outside=0.0) for k in ("U", "L", "P", "D")}
    tile_outflow: dict[int, tuple[ExactSum, ExactSum, int]] = {}

    def solve_acc(t: Tile) -> bool:
        if is_blank(t):
            return False
        facet_ext = ext_read(facet_arr, t, dinf.OUTSIDE)
        p_ext = ext_read(pdiag_arr, t, 0.0)
        s_ext = ext_read(slope_arr, t, 0.0)
        f_ext = ext_read(f_arr, t, np.nan)
        area, length, path, drop, outflow, sink, outfall_slope = dinf.accumulate_tile(
            facet_ext, p_ext, s_ext, f_ext, stores["U"].halo_ext(t), stores["L"].halo_ext(t),
            stores["P"].halo_ext(t), stores["D"].halo_ext(t), dx)
        # the local slope (the inflow slope on outfall cells) bounded and flagged, the
        # specific area and the mean path slope, in one pass (float32, the bands' type)
        h, w = t.shape
        names = ("slope", "min_slope_flag", "sca_m", "flowpath_mean_slope", "flowpath_length_m")
        bands32 = [np.empty((h, w), dtype=np.float32) for _ in names]
        facet, p_diag, slope_raw = facet_ext[1:-1, 1:-1], p_ext[1:-1, 1:-1], s_ext[1:-1, 1:-1]

        def rows(a: int, b: int) -> int:
            n = dinf.routing_bands_rows(area, length, path, drop, outfall_slope, facet, p_diag, slope_raw, dx,
                                        min_slope, a, b, *bands32)
            for name, band in zip(names, bands32):
                out[name].write(t.r0 + a, t.c0, band[a:b])
            return n

        n_bound = sum(bands.run(rows, h))
        # exact sums of the non-zero cells only (zeros add nothing to an exact sum; most
        # cells send nothing out of the domain and none ends in a sink)
        tile_outflow[grid.index(t)] = (ExactSum().add(outflow[outflow != 0.0]), ExactSum().add(sink[sink != 0.0]),
                                       int(n_bound))
        changed = False
        for key, vals in (("U", area), ("L", length), ("P", path), ("D", drop)):
            changed |= stores[key].update(t, PerimeterStore.perimeter_of(vals))
        return changed

    solves["accumulation"] = run_tile_dag(grid, edges, solve_acc, workers=workers)
    lap("accumulation")
    # exact sums of the per-cell areas: the totals do not follow --tile-size (kernels.sums)
    outflow_sum, sink_sum = ExactSum(), ExactSum()
    for k in sorted(tile_outflow):
        outflow_sum += tile_outflow[k][0]
        sink_sum += tile_outflow[k][1]
    outflow, sink = outflow_sum.value, sink_sum.value
    flagged = sum(tile_outflow[k][2] for k in tile_outflow)
    return Routing(grid=surface.grid, dx_m=dx, min_slope=float(min_slope), cells=cells,
                   domain_area_m2=cells * dx * dx, outflow_area_m2=outflow, sink_area_m2=sink,
                   min_slope_cells=flagged, tile_size=grid.tile_size, n_tiles=grid.n_tiles, tile_solves=solves,
                   scratch=scratch)


def write_routing(routing: Routing, path, *, workers: int = 1, nodata: float = -9999.0) -> Path:
    """Write the routing bands (docs/architecture.md) to a tiled GeoTIFF, atomically."""
    grid = TileGrid(routing.grid.height, routing.grid.width, routing.tile_size)
    units = {"filled_z_m": "m", "ponded_depth_m": "m", "sca_m": "m", "slope": "m/m", "flow_dir_rad": "rad",
             "flowpath_length_m": "m", "flowpath_mean_slope": "m/m", "min_slope_flag": "1"}
    with gdal_cache(GDAL_CACHE_MB):
        with WindowWriter(path, routing.grid, ROUTING_BANDS, nodata=nodata, tile_size=routing.tile_size,
                          units=units, tags=routing.tags()) as writer:
            tiles = grid.tiles()
            blank = getattr(routing.scratch, "blank", None)
            if blank is not None and blank[0] == routing.tile_size:  # tiles with no domain cell: left out of the
                tiles = [t for t in tiles if not blank[1][t.i, t.j]]  # sparse file, where they read as nodata
            map_tiles(lambda t: writer.write(t.window, routing.read(t)), tiles, workers=workers)
    return Path(path)


def job_min_slope(job: WftJob) -> float:
    """The slope bound (m/m) a solve asks for: ``--min-slope`` or the default 0.001."""
    return sheetflow.DEFAULT_MIN_SLOPE if job.options.min_slope is None else float(job.options.min_slope)


def route_job(job: WftJob) -> tuple[Routing, float]:
    """(routing, slope bound) for a steady solve: the job's ``routing.tif`` when it has
    one (its bound, or a larger ``--min-slope``), else routed now, tile by tile.

    Raises
    ------
    InvalidArgumentError
        When ``--min-slope`` is below the bound the routing file was made with.
    """
    options = job.options
    if job.routing_path is not None:
        routing = load_routing(job.routing_path, surface=job.surface)
        min_slope = routing.min_slope if options.min_slope is None else float(options.min_slope)
        if min_slope < routing.min_slope:
            raise InvalidArgumentError(
                f"--min-slope {min_slope} is below the bound {routing.min_slope} used for --routing "
                f"'{job.routing_path}'; recompute it with 'hydrorisk route --min-slope {min_slope}'")
        return routing, min_slope
    min_slope = job_min_slope(job)
    return compute_routing(job.surface, tile_size=options.tile_size, workers=options.workers, min_slope=min_slope,
                           scratch_dir=job.scratch_dir), min_slope


def dynamic_routing(job: WftJob) -> tuple[Routing, float, int]:
    """(routing, min_slope, cells a kinematic solve would bound there) for a dynamic run:
    the routing gives the ponded depth of the pond bands and the report's min-slope
    count; the job's routing when there is one (no second routing pass) and its bound
    is the one asked for, else routed tile by tile. The caller closes the routing."""
    options = job.options
    min_slope = job_min_slope(job)
    if job.routing_path is not None:
        routing = load_routing(job.routing_path, surface=job.surface)
        if options.min_slope is None or abs(routing.min_slope - min_slope) < 1e-12:
            return routing, routing.min_slope, int(routing.min_slope_cells)
    routing = compute_routing(job.surface, tile_size=options.tile_size, workers=options.workers, min_slope=min_slope,
                              scratch_dir=job.scratch_dir)
    return routing, min_slope, int(routing.min_slope_cells)
