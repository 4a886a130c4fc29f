"""Memory (``mem_mb``) of the workflow's jobs, from the working grid and the tile size.

Snakemake schedules each job by its ``threads`` and ``resources: mem_mb`` (with
``--resources mem_mb=N`` locally, and on a cluster through the executor). The
Snakefile estimates both while it parses, before any job runs:

- **grid cells** G: the working grid ``hydrorisk surface --extent-from NETWORK`` will
  build — the network's extent reprojected to ``grid.crs``, plus ``grid.buffer_m`` on
  every side, at ``grid.resolution_m`` (:func:`hydrorisk_gis.io.grid.grid_from_vector_extent`,
  the same function). For the demo before its files exist, the extent of the demo's
  centreline for ``demo.length_m`` (:func:`hydrorisk_gis.demo.network.centreline_frame`).
- **tile cells** T: ``min(wft.tile_size, rows) × min(wft.tile_size, cols)``, the cells
  of one tile of the tiled solves (route, WFT).
- per rule, :data:`RULE_MEMORY` (``base_mb``, ``grid_bytes`` per grid cell,
  ``tile_bytes`` per tile cell and thread)::

      mem_mb = round up to 100 MB of  MARGIN × (base_mb + (grid_bytes·G + tile_bytes·T·threads) / 1e6)

The coefficients are upper envelopes of the peak RSS measured per rule on the demo at
600 and 2400 m (0.66 and 4.34 M grid cells, the code after issue 8) and at 4800 and
9600 m (8.64, 17.2 M cells, the code of 14 Dec 2026) with ``benchmarks/bench_pipeline.py``
(``benchmarks/README.md``), and of ``hydrorisk wft`` at 1024²–4096² cells with 512-cell
tiles (``benchmarks/bench_wft.py``, ``bench_dynamic.py --memory``): ``base_mb`` is the interpreter with numpy, numba,
rasterio and dask (≈ 230–300 MB), ``grid_bytes`` what a rule holds per cell of the
bounding-box grid (the stages that read or write whole bands), ``tile_bytes`` what a
worker holds per cell of its tile. The whole-grid stages scale with the bounding box,
not the pavement: a long diagonal corridor costs far more than its lane-km — except
``surface``, ``operating``, ``rain_classes`` and ``package`` (:data:`FOOTPRINT_RULES`), which with
``grid.footprint: road`` (the default) work tile by tile over the road footprint
(docs/workflow.md "Only road cells"; ``rain_classes`` computes the cells where the
surface has a value): for them G
is the footprint's cells F (:func:`footprint_cells`: the centrelines' length × twice
``grid.buffer_m + grid.footprint_half_width_m``, or the pavement polygons' area plus
perimeter × ``grid.buffer_m``), when F is known and smaller than the grid. Measured
with ``benchmarks/bench_road_tiles.py`` (17 Dec 2026): 390 / 423 MB (``surface``) and
386 / 637 MB (``operating``) on 45° corridors of 1 / 4 km (0.8 / 3.2 M footprint cells,
130 M grid cells at 4 km), and 227 / 226 MB (``rain_classes``), under the
``grid_bytes`` envelopes below applied to F.
:data:`MARGIN` covers what the benchmarks did not vary (more vehicle classes, rain
classes or scenarios than the demo's 4 × 6 × 2; other DEM and scan sizes).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hydrorisk_gis.errors import InvalidArgumentError

if TYPE_CHECKING:
    from hydrorisk_gis.io.rasters import GridSpec

#: Safety factor over the measured envelope.
MARGIN = 1.25


@dataclass(frozen=True)
class RuleMemory:
    """Memory model of one rule: ``base_mb + (grid_bytes·G + tile_bytes·T·threads) / 1e6`` MB."""

    base_mb: float
    grid_bytes: float = 0.0
    tile_bytes: float = 0.0
    source: str = ""


#: Per-rule coefficients (MB, bytes per grid cell, bytes per tile cell and thread).
RULE_MEMORY: dict[str, RuleMemory] = {
    # peak RSS (MB) at 0.66 / 4.34 M grid cells: the demo at 600 / 2400 m after issue 8
    # (17 Dec 2026); "14 Dec" figures at 8.64 / 17.2 M cells from benchmarks/README.md.
    "demo_data": RuleMemory(300, 4, 0, "294 / 310 MB; 320, 348 MB at 8.64, 17.2 M (14 Dec)"),
    # 17 Dec evening, straight layout 1 / 4 / 16 km (0.33 / 1.30 / 5.19 M cells): surface 524 / 1030 / 2066 MB
    # (the scan's points are held whole: 3 262 a metre on the demo), potential 500 / 930 / 1554, figures
    # 391 / 624 / 1680 (the H_R split's GDAL cache holds a strip of potential.tif's 44 bands: 180 MB at 64 000
    # columns), risk 428 / 728 / 1875
    # 18 Dec, after the tile-by-tile fixes (time -v of each stage alone, straight 4 / 16 / 64 km: 1.30 / 5.19 /
    # 20.7 M grid cells): the road-mode surface bins the scan's points by tile on disk, 449 / 460 MB, plus
    # about 40 bytes per measured cell at the end; with grid.footprint: bbox it still holds them whole
    "surface": RuleMemory(450, 20, 0, "449 / 460 MB at 1.30 / 5.19 M (18 Dec, road mode, points spilled by tile)"),
    "surface_bbox": RuleMemory(450, 300, 0, "441 / 979 MB; 1745, 2423 MB at 8.64, 17.2 M (14 Dec); 524 / 1030 / "
                                            "2066 MB at 0.33 / 1.30 / 5.19 M (17 Dec, points held whole)"),
    "surface_codes": RuleMemory(50, 0, 0, "printf of a small JSON"),
    "operating": RuleMemory(280, 3, 0, "270 / 284 / 308 MB at 1.30 / 5.19 / 20.7 M (18 Dec, tile by tile; "
                                       "627 / 1065 / 2887 MB before)"),
    "fleet": RuleMemory(100, 0, 0, "34 / 9 MB"),
    "route": RuleMemory(250, 5, 80, "262 / 326 MB (1024-cell tiles, 2 workers); 341 MB at 17.2 M (14 Dec)"),
    "mannings_n": RuleMemory(200, 1, 0, "185 MB at 5.19 M (18 Dec, windows of 4 M cells; 955 MB at 20.7 M before); "
                                        "300 MB at 130 M (a 4 km 45° road's box, 64 MiB cache; 739 MB without)"),
    # kinematic and dynamic WFT are tiled: flat in the grid (286-291 MB kinematic, 310-316 MB
    # dynamic at 1-16.8 M cells, 512-cell tiles, 2 workers; one 2048-cell tile ~ 1.15 GB)
    # ... but not flat in a very large box: 1083 MB on the unsplit 4 km 45° road (130 M box cells, 1024-cell tiles,
    # 18 Dec 2026), the routing's per-grid bookkeeping (scratch windows, tile perimeters): 5 bytes a box cell
    "wft": RuleMemory(250, 5, 220, "bench_wft.py, bench_dynamic.py --memory (14 Dec); 1083 MB at 130 M (18 Dec)"),
    # hybrid (and the empirical solvers, not measured) also grow with the grid
    "wft_hybrid": RuleMemory(250, 170, 220, "hybrid: 356 / 1032 MB; 1609, 2391 MB at 8.64, 17.2 M (14 Dec)"),
    # rain_classes computes the road footprint's cells only (the --like surface's valid cells), tile by tile:
    # 227 / 226 MB at 0.80 / 3.24 M footprint cells of 8.46 / 133 M (1 / 4 km 45° roads, 17 Dec 2026; 463 MB at
    # 1 km before, whole grid): flat, so 60 bytes per footprint cell is an upper envelope
    "rain_classes": RuleMemory(380, 6, 0, "227 / 226 MB at 0.80 / 3.24 M footprint cells (17 Dec, footprint "
                                          "tiles); 398 MB at 5.19 M (18 Dec, whole blocks; 1253 MB at 20.7 M before); "
                                          "1062 MB at 130 M box cells (the unsplit 4 km 45° road, 18 Dec)"),
    "potential": RuleMemory(580, 6, 0, "594 / 597 / 701 MB at 1.30 / 5.19 / 20.7 M (18 Dec, Snakemake benchmark; "
                                       "tiles written block by block; 930 / 1554 MB at 1.30 / 5.19 M before)"),
    "risk": RuleMemory(420, 0, 0, "398 MB at 5.19 M (time -v), 400 MB at 20.7 M (18 Dec, tiles and a cache of "
                                  "a few blocks; 1875 MB at 5.19 M before)"),
    # package reads the lanes' tiles only (ops.package.lane_tiles) and caps GDAL's cache (64 MiB): 269 MB
    # on the 1 km diagonal demo (8.46 M box cells; 1623 MB before, whole grids), 17 Dec 2026
    "package": RuleMemory(330, 9, 0, "311-318 / 372 MB at 1.30 / 5.19 M (18 Dec, layers staged once); "
                                     "321 / 354 / 385 MB at 1.30 / 5.19 / 20.7 M before; 269 MB on the 1 km diagonal"),
    "figures": RuleMemory(365, 17, 0, "384 / 449 MB at 1.30 / 5.19 M (18 Dec, blocks read once, GDAL's decoding "
                                      "threads; 358 / 388 / 477 MB at 1.30 / 5.19 / 20.7 M before them)"),
    # split runs (split:): the plan and a part's network read the network's lines only; the
    # merge holds the region's grid only for the GeoPackage's raster tables (as the package)
    "split": RuleMemory(300, 0, 0, "reads the network's lines only"),
    "merge": RuleMemory(300, 185, 0, "242 MB on the demo in 2 parts at 0.5 m (0.16 M region cells, 17 Dec 2026); "
                                     "grid_bytes as package, not measured larger"),
}

#: WFT solvers whose memory is flat in the grid (tiled end to end).
TILED_WFT_SOLVERS = ("kinematic", "dynamic")
#: Rules that, with ``grid.footprint: road``, hold the road footprint's cells, not the grid's.
FOOTPRINT_RULES = ("surface", "operating", "rain_classes", "package")


@dataclass(frozen=True)
class GridSize:
    """Rows and columns of the working grid."""

    rows: int
    cols: int
    #: cells of the road footprint (None: not estimated, take the grid)
    footprint_cells: int | None = None

    @property
    def cells(self) -> int:
        return self.rows * self.cols

    def cells_for(self, rule: str, footprint: str = "road") -> int:
        """Cells *rule* holds: the footprint's for :data:`FOOTPRINT_RULES` with ``footprint: road``
        (at most the grid's), else the grid's."""
        if footprint == "road" and rule in FOOTPRINT_RULES and self.footprint_cells is not None:
            return min(self.cells, int(self.footprint_cells))
        return self.cells

    def tile_cells(self, tile_size: int) -> int:
        """Cells of one tile: ``min(tile_size, rows) × min(tile_size, cols)``."""
        return min(int(tile_size), self.rows) * min(int(tile_size), self.cols)


def mem_mb(rule: str, *, grid: GridSize, tile_size: int = 1024, threads: int = 1, solver: str = "kinematic",
           footprint: str = "road") -> int:
    """``resources: mem_mb`` of a job of *rule* on *grid* (MB, rounded up to 100).

    Parameters
    ----------
    rule : str
        Rule name (a key of :data:`RULE_MEMORY`; ``wft`` picks ``wft_hybrid`` unless
        *solver* is tiled end to end).
    grid : GridSize
        The working grid.
    tile_size : int
        ``wft.tile_size`` (cells), for the tiled rules.
    threads : int
        Threads of the job (its Dask workers).
    solver : str
        ``wft.solver``.
    footprint : {"road", "bbox"}
        ``grid.footprint``: with ``road``, :data:`FOOTPRINT_RULES` are sized on the
        footprint's cells (``grid.footprint_cells``) when known.
    """
    key = rule
    if rule == "wft" and solver not in TILED_WFT_SOLVERS:
        key = "wft_hybrid"
    if footprint == "bbox" and f"{rule}_bbox" in RULE_MEMORY:
        key = f"{rule}_bbox"
    model = RULE_MEMORY[key]
    mb = model.base_mb + (model.grid_bytes * grid.cells_for(rule, footprint)
                          + model.tile_bytes * grid.tile_cells(tile_size) * max(1, int(threads))) / 1e6
    return int(math.ceil(MARGIN * mb / 100.0) * 100)


def footprint_cells(config: dict, *, length_m: float = 0.0, area_m2: float = 0.0, perimeter_m: float = 0.0) -> int:
    """Cells of the road footprint (an upper estimate, overlaps counted twice).

    Centrelines of total *length_m* (m) are buffered by ``grid.buffer_m +
    grid.footprint_half_width_m`` on each side; pavement polygons of *area_m2* (m²) and
    *perimeter_m* (m) by ``grid.buffer_m`` (as :func:`hydrorisk_gis.io.grid.Footprint`
    builds the footprint). The line ends' round caps are left out (under 1 % of a
    corridor of a few hundred metres).
    """
    grid_cfg = config["grid"]
    res = float(grid_cfg["resolution_m"])
    buffer_m = float(grid_cfg["buffer_m"])
    half = buffer_m + float(grid_cfg.get("footprint_half_width_m", 15.0))
    area = float(length_m) * 2.0 * half + float(area_m2) + float(perimeter_m) * buffer_m
    return int(math.ceil(area / (res * res)))


def _network_footprint_cells(config: dict, network, layer) -> int | None:
    """Footprint cells of a network file's geometries in ``grid.crs`` (None if unreadable:
    the surface stage reports that file itself)."""
    try:
        import pyogrio
        import shapely

        frame = pyogrio.read_dataframe(network, layer=layer, columns=[])
        if frame.crs is None or frame.empty:
            return None
        geoms = frame.to_crs(config["grid"]["crs"]).geometry.values
        kinds = shapely.get_type_id(geoms)
        lines = geoms[(kinds == 1) | (kinds == 5)]
        polys = geoms[(kinds == 3) | (kinds == 6)]
        return footprint_cells(config, length_m=float(shapely.length(lines).sum()),
                               area_m2=float(shapely.area(polys).sum()),
                               perimeter_m=float(shapely.length(polys).sum()))
    except Exception:  # the surface stage names a bad network itself; size on the grid here
        return None


def working_grid_size(config: dict, *, network: str | os.PathLike | None, layer: str | None = None,
                      demo_bounds: tuple | None = None, demo_length_m: float | None = None) -> GridSize:
    """The working grid the surface stage will build, estimated before any job runs.

    From the network's extent when the file exists (own data; the demo after its first
    run), else, for the demo, from *demo_bounds* — ``(left, bottom, right, top, crs)`` of
    its centreline for ``demo.length_m``, which the workflow takes from
    :func:`hydrorisk_gis.demo.site.centreline_bounds` (io does not import the demo).
    Reading the extent needs only the file's header (``pyogrio.read_info``); with
    ``grid.footprint: road`` the geometries are read too, for the footprint's cells
    (:func:`footprint_cells`; the demo's from *demo_length_m*, its centrelines' length).

    Raises
    ------
    hydrorisk_gis.errors.HydroriskError
        An unreadable network or a bad ``grid.crs`` (the same messages as the surface
        stage would give).
    """
    from hydrorisk_gis.io.grid import grid_from_bounds_in, grid_from_vector_extent

    grid_cfg = config["grid"]
    road = grid_cfg.get("footprint", "road") == "road"
    if network and os.path.exists(network):
        spec = grid_from_vector_extent(network, crs=grid_cfg["crs"], resolution_m=grid_cfg["resolution_m"],
                                       buffer_m=grid_cfg["buffer_m"], layer=layer)
        fp_cells = _network_footprint_cells(config, network, layer) if road else None
    elif config["demo"]["enabled"] and demo_bounds is not None:
        *bounds, bounds_crs = demo_bounds
        spec = grid_from_bounds_in(tuple(bounds), bounds_crs=bounds_crs, crs=grid_cfg["crs"],
                                   resolution_m=grid_cfg["resolution_m"], buffer_m=grid_cfg["buffer_m"])
        fp_cells = footprint_cells(config, length_m=demo_length_m) if road and demo_length_m else None
    else:
        raise FileNotFoundError(f"network '{network}' does not exist")
    return GridSize(rows=int(spec.height), cols=int(spec.width), footprint_cells=fp_cells)


def part_grid_size(config: dict, bounds, length_m: float | None = None) -> GridSize:
    """The working grid of one part of a split run (``split:``), estimated from the split plan.

    A part's grid covers its own centrelines (*bounds*, ``(left, bottom, right, top)`` in
    ``grid.crs``, from ``results/<region>/parts.json``) plus the other parts' pieces
    within ``split.buffer_m`` of them, plus ``grid.buffer_m``: at most the bounds widened
    by ``split.buffer_m + grid.buffer_m`` on every side (:mod:`hydrorisk_gis.ops.parts`).
    So a part's memory follows its own extent, not the network's. With *length_m* (the
    part's own centreline length, from the plan) and ``grid.footprint: road`` the
    footprint's cells are estimated too (:func:`footprint_cells`; the neighbours' pieces
    within the buffer add at most ``2 × split.buffer_m`` of length per cut, left out).
    """
    res = float(config["grid"]["resolution_m"])
    pad = float(config["grid"]["buffer_m"]) + float(config.get("split", {}).get("buffer_m", 50.0))
    left, bottom, right, top = (float(b) for b in bounds)
    road = config["grid"].get("footprint", "road") == "road"
    return GridSize(rows=int(math.ceil((top - bottom + 2 * pad) / res)),
                    cols=int(math.ceil((right - left + 2 * pad) / res)),
                    footprint_cells=footprint_cells(config, length_m=length_m) if road and length_m else None)


def workflow_mem_mb(config: dict, grid: GridSize, *, grid_for=None) -> dict[str, "callable"]:
    """Per rule, a function ``(wildcards, threads) -> mem_mb`` for ``resources: mem_mb``.

    Snakemake calls it with the job's threads after capping them at ``--cores``, so the
    tiled rules ask for the memory of the workers they really get. *grid_for*, when
    given, maps a job's wildcards to its own grid (a part of a split run:
    :func:`part_grid_size`) or None for *grid*.
    """
    tile_size = int(config["wft"]["tile_size"])
    solver = config["wft"]["solver"]
    footprint = config["grid"].get("footprint", "road")

    def for_rule(rule):
        def job_mem_mb(wildcards, threads):
            job_grid = (grid_for(wildcards) if grid_for is not None else None) or grid
            return mem_mb(rule, grid=job_grid, tile_size=tile_size, threads=threads, solver=solver,
                          footprint=footprint)

        return job_mem_mb

    return {rule: for_rule(rule) for rule in RULE_MEMORY if rule != "wft_hybrid"}


# --- the grid a stage is about to allocate -------------------------------------------------

def physical_memory_mb() -> float | None:
    """This machine's physical memory (MB, from ``sysconf``), or None where it cannot be read."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (AttributeError, ValueError, OSError):
        return None


def _human_mb(mb: float) -> str:
    for unit, size in (("PB", 1e9), ("TB", 1e6), ("GB", 1e3)):
        if mb >= size:
            return f"{mb / size:.3g} {unit}"
    return f"{mb:.0f} MB"


def require_grid_fits_memory(grid: GridSpec, *, rule: str = "surface", memory_mb: float | None = None) -> int:
    """Refuse, before any work, a grid whose *rule* would need more memory than the machine has.

    The estimate is the workflow's own memory model (:func:`mem_mb`:
    the peak RSS measured per grid cell, with its margin); *memory_mb* defaults to the
    physical memory (:func:`physical_memory_mb`).  Returns the estimate (MB).

    Raises
    ------
    InvalidArgumentError
        The estimate exceeds the memory: the message gives the grid, the estimate, the
        memory and what to change.
    """
    need = mem_mb(rule, grid=GridSize(grid.height, grid.width))
    have = physical_memory_mb() if memory_mb is None else memory_mb
    if have is not None and need > have:
        raise InvalidArgumentError(
            f"the working grid of {grid.width} x {grid.height} = {grid.width * grid.height:.3g} cells at "
            f"{grid.resolution_m:g} m would need about {_human_mb(need)} of memory for the {rule} stage, more than "
            f"this machine's {_human_mb(have)}; use a coarser --resolution-m (grid.resolution_m), a smaller "
            "--bounds / network extent, or split the region (config split)")
    return need
