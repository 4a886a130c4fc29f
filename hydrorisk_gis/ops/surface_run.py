"""The surface stage (``hydrorisk surface``): DEM tiles + 3-D pavement scans -> fused surface, MPD, coverage, ruts.

:func:`run_surface` builds the working grid (``io.grid``), reads the DEM (``io.dem``) and
the scans (``io.pointcloud``), fuses them (:mod:`hydrorisk_gis.ops.surface`), measures MPD
and rut depth (:mod:`hydrorisk_gis.ops.texture`) and writes the stage's files. It sits apart
from :mod:`hydrorisk_gis.ops.surface` because ``ops.texture`` imports that module (an
import circle otherwise).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import InvalidArgumentError, check_positive
from hydrorisk_gis.io.atomic import ensure_writable_dir, output_set, write_json
from hydrorisk_gis.io.dem import read_dem, read_raster_on_grid
from hydrorisk_gis.io.grid import Footprint, check_footprint_mode, grid_from_vector_extent, working_grid
from hydrorisk_gis.io.job_resources import require_grid_fits_memory
from hydrorisk_gis.io.pointcloud import ScanRead, iter_scan_chunks, read_scan_points
from hydrorisk_gis.io.rasters import write_raster
from hydrorisk_gis.ops.surface import fill_small_gaps, fuse, grid_points, measure_offset
from hydrorisk_gis.ops.texture import mpd_from_points, rut_depth_raster

# the stage's log lines keep the name they had when this code was in hydrorisk_gis.commands.surface
log = logging.getLogger("hydrorisk_gis.commands.surface")

POINT_CLOUD_SUFFIXES = (".las", ".laz")

#: Tile edge (cells) of the ``road`` footprint computation: two GeoTIFF blocks; the halo each
#: tile reads (:func:`tile_halo_cells`) adds about a quarter at 0.25 m.
TILE_CELLS = 512


def _read_scans(scan_paths, grid, scan_crs, scan_classes, scan_dimension, scan_statistic, scan_vertical_units,
                spill=None):
    """(gridded scan rasters, the summary's ``scan`` entry, the points of the LAS/LAZ scans or None).

    With *spill* (a :class:`SpilledPoints`) the points are binned into it chunk by chunk and
    None is returned for them: only one chunk is in memory at a time.
    """
    las_paths = [p for p in scan_paths if Path(p).suffix.lower() in POINT_CLOUD_SUFFIXES]
    raster_scans = [p for p in scan_paths if Path(p).suffix.lower() not in POINT_CLOUD_SUFFIXES]
    scan_info = {"files": [str(p) for p in scan_paths], "points_read": 0, "points_selected": 0,
                 "points_on_grid": 0, "statistic": scan_statistic}
    points = None
    if las_paths:
        kw = dict(crs=scan_crs, classes=scan_classes, dimension=scan_dimension, vertical_units=scan_vertical_units)
        if spill is None:
            read = points = read_scan_points(las_paths, grid, **kw)
        else:
            read = ScanRead()
            for x, y, z in iter_scan_chunks(las_paths, grid, read=read, **kw):
                spill.add(x, y, z)
        scan_info.update(points_read=read.points_read, points_selected=read.points_selected,
                         points_on_grid=read.points_on_grid, crs=read.crs, crs_source=read.crs_source,
                         vertical_unit=read.vertical_unit)
    return raster_scans, scan_info, points


def centrelines_for_ruts(grid, network=None, network_layer=None, polygons=None, polygons_layer=None):
    """Centrelines (shapely LineStrings in the grid CRS) that orient the rut profiles.

    The given network (read by :mod:`hydrorisk_gis.io.network`, OSM included), else the
    centrelines derived from the pavement polygons.
    """
    from hydrorisk_gis.io.network import read_centreline_geometries, read_pavement_polygons

    if network is not None:
        return read_centreline_geometries(network, working_crs=grid.crs, layer=network_layer)
    from hydrorisk_gis.ops.centrelines import derive_centrelines

    pavement = read_pavement_polygons(polygons, working_crs=grid.crs, layer=polygons_layer)
    return [line for poly in pavement.polygons.geometry for line in derive_centrelines(poly)[0]]


def run_surface(*, dem_paths, scan_paths=(), scan_crs=None, scan_classes=None, scan_dimension=None,
                scan_statistic="median", vertical_units=None, scan_vertical_units=None, grid_crs,
                resolution_m=0.25, extent_from=None, buffer_m=20.0, bounds=None, fill_max_cells=4,
                mpd_raster=None, default_mpd_mm=0.9, network=None, network_layer=None, pavement_polygons=None,
                pavement_polygons_layer=None, straightedge_m=1.8, rut_half_width_m=6.0, seam_cells=8,
                offset_warn_m=0.05, footprint="road", footprint_half_width_m=15.0, tile_cells=TILE_CELLS,
                outdir) -> dict:
    """Run the surface stage (``hydrorisk surface``): grid, DEM, scans, fusion, MPD, ruts, outputs.

    Parameters
    ----------
    dem_paths : list of path
        DEM rasters (any GDAL format and CRS; folders and globs expand), mosaicked first valid wins.
    scan_paths : list of path
        LAS/LAZ point clouds and/or GeoTIFFs of scan heights.
    scan_crs, scan_classes, scan_dimension, scan_statistic, scan_vertical_units
        How the point clouds are read and gridded (CRS for headers without one, ASPRS
        classes, extra-dimension filters ``NAME=VALUE[,VALUE...]``, ``median`` or ``pNN``,
        height unit ``m``/``ft``/``us-ft``).
    vertical_units : {"m", "ft", "us-ft"} or None
        Unit of the DEM heights (None: the CRS's vertical unit, else metres).
    grid_crs : CRS text
        Working CRS (projected, metres).
    resolution_m, buffer_m : float
        Cell size and the margin around ``extent_from`` (m).
    extent_from, bounds
        Exactly one: a vector file whose extent sets the grid, or (W, S, E, N) in ``grid_crs`` metres.
    fill_max_cells, seam_cells : int
        Scan-hole filling radius and DEM-scan blend width (cells).
    mpd_raster, default_mpd_mm
        Texture raster of MPD (mm) and the MPD where nothing else gives one (mm).
    network, network_layer, pavement_polygons, pavement_polygons_layer
        Centrelines, or pavement polygons whose derived centrelines, orient the rut profiles.
    straightedge_m, rut_half_width_m, offset_warn_m : float
        Straightedge length (m, ASTM E1703), transverse half-width of the rut profiles (m),
        |median(DEM - scan)| above which a warning is logged (m).
    footprint : {"road", "bbox"}
        ``road`` (default): only the tiles of *tile_cells* that meet the road footprint are read,
        computed and written (:func:`road_footprint`; cells outside it are nodata, tiles without
        any take no disk); ``bbox``: the whole rectangle of the grid, held in memory at once.
    footprint_half_width_m : float
        Paved half-width assumed around a centreline for the footprint (m; pavement polygons
        need none): the footprint is the centrelines buffered by this plus ``buffer_m``.
    tile_cells : int
        Tile edge of the ``road`` computation, cells.
    outdir : path
        Output folder (created): surface.tif, mpd_mm.tif, coverage.tif, rut_depth_mm.tif, surface.json.

    Returns
    -------
    dict
        The content of ``surface.json`` (``grid``, ``dem``, ``scan``, ``offset_dem_minus_scan``,
        ``surface``, ``mpd``, ``rut_depth``, ``warnings``, ``elapsed_s`` in s, ``outputs``).
    """
    ensure_writable_dir(outdir, what="output folder (-o)")
    t0 = time.perf_counter()
    warnings: list[str] = []
    check_positive("--default-mpd-mm", default_mpd_mm)
    check_positive("--offset-warn-m", offset_warn_m, allow_zero=True)
    check_positive("--seam-cells", seam_cells, allow_zero=True)
    check_positive("--fill-max-cells", fill_max_cells, allow_zero=True)
    if not dem_paths and not scan_paths:
        raise InvalidArgumentError("nothing to read: give at least one --dem or --scan")
    if (extent_from is None) == (not bounds):
        raise InvalidArgumentError("give exactly one of --extent-from VECTOR or --bounds W S E N for the grid extent")
    if extent_from is not None:
        from hydrorisk_gis.io.network import default_layer

        polygons = extent_from == pavement_polygons  # the network's or the polygons' layer (OSM: lines/multipolygons)
        layer = (pavement_polygons_layer if polygons else network_layer if extent_from == network else None)
        grid = grid_from_vector_extent(extent_from, crs=grid_crs, resolution_m=resolution_m, buffer_m=buffer_m,
                                       layer=layer or default_layer(extent_from, polygons=polygons))
    else:
        grid = working_grid(bounds, crs=grid_crs, resolution_m=resolution_m)
    log.info("working grid %d x %d cells at %g m in %s, bounds %s", grid.width, grid.height, grid.resolution_m,
             grid.crs.to_string(), tuple(round(b, 3) for b in grid.bounds))
    check_footprint_mode(footprint)
    fp = None
    if footprint == "road":
        fp = road_footprint(grid, buffer_m=buffer_m, half_width_m=footprint_half_width_m, network=network,
                            network_layer=network_layer, polygons=pavement_polygons,
                            polygons_layer=pavement_polygons_layer, tile_size=tile_cells)
    if fp is not None:
        # the scan points binned by tile on disk beside the outputs; removed at the end, also on an error
        # (and on SIGTERM: cli.main turns it into SystemExit); what a SIGKILLed run left is removed here
        from hydrorisk_gis.io.atomic import run_folder

        with run_folder(outdir, SPILL_PREFIX) as spill_dir:
            return _run_surface_tiles(
                fp, t0, spill_dir, dem_paths=dem_paths, scan_paths=scan_paths, scan_crs=scan_crs,
                scan_classes=scan_classes, scan_dimension=scan_dimension, scan_statistic=scan_statistic,
                vertical_units=vertical_units, scan_vertical_units=scan_vertical_units,
                fill_max_cells=fill_max_cells, mpd_raster=mpd_raster,
                default_mpd_mm=default_mpd_mm, network=network, network_layer=network_layer,
                pavement_polygons=pavement_polygons, pavement_polygons_layer=pavement_polygons_layer,
                straightedge_m=straightedge_m, rut_half_width_m=rut_half_width_m, seam_cells=seam_cells,
                offset_warn_m=offset_warn_m, tile_cells=tile_cells, outdir=outdir)
    require_grid_fits_memory(grid, rule="surface")  # an absurd grid is refused here, with the estimate

    if dem_paths:
        dem = read_dem(dem_paths, grid, vertical_units=vertical_units)
    else:
        from hydrorisk_gis.io.dem import RasterOnGrid

        dem = RasterOnGrid(np.full(grid.shape, np.nan), [])
        log.info("no --dem given: the surface is the scan alone")

    raster_scans, scan_info, points = _read_scans(scan_paths, grid, scan_crs, scan_classes, scan_dimension,
                                                  scan_statistic, scan_vertical_units)
    scan_z = np.full(grid.shape, np.nan)
    if points is not None:
        scan_z, count = grid_points(points.x_m, points.y_m, points.z_m, grid, statistic=scan_statistic)
        scan_info["points_per_covered_cell_median"] = float(np.median(count[count > 0]))
    if raster_scans:
        gridded = read_raster_on_grid(raster_scans, grid, vertical_units=scan_vertical_units, what="gridded scan",
                                      option="--scan-vertical-units")
        take = np.isnan(scan_z) & np.isfinite(gridded.z_m)
        scan_z[take] = gridded.z_m[take]
        scan_info["gridded_scans"] = [t.__dict__ for t in gridded.tiles]
    measured = np.isfinite(scan_z)
    scan_filled, gap_mask = fill_small_gaps(scan_z, max_cells=fill_max_cells)
    covered = np.isfinite(scan_filled)
    offset = measure_offset(dem.z_m, scan_z, measured, warn_m=offset_warn_m)
    if offset.exceeds:
        warnings.append(f"DEM - scan offset {offset.median_m:+.3f} m exceeds {offset_warn_m} m")
    fused = fuse(dem.z_m, scan_filled, seam_cells=seam_cells)
    scan_info.update(cells_measured=int(measured.sum()), cells_gap_filled=int(gap_mask.sum()),
                     coverage_percent=100.0 * float(covered.mean()))

    # texture: scan profiles (ISO 13473-1 spacing) > texture raster > default
    mpd = np.full(grid.shape, np.nan)
    source = np.full(grid.shape, np.nan)
    mpd_info = {"default_mpd_mm": default_mpd_mm, "raster": mpd_raster, "iso_max_spacing_mm": 1.0}
    if points is not None:
        mpd_pts, n_prof = mpd_from_points(points.x_m, points.y_m, points.z_m, grid)
        ok = np.isfinite(mpd_pts)
        mpd[ok], source[ok] = mpd_pts[ok], 1
        mpd_info["scan_profiles"] = n_prof
        if n_prof == 0:
            log.info("scan spacing is coarser than the 1 mm ISO 13473-1 needs along a profile; MPD from %s",
                     "--mpd-raster" if mpd_raster else "--default-mpd-mm")
    if mpd_raster:
        tex = read_raster_on_grid([mpd_raster], grid, what="texture raster", option="--mpd-raster",
                                  values_unit="mm (MPD)").z_m
        ok = np.isnan(mpd) & np.isfinite(tex)
        mpd[ok], source[ok] = tex[ok], 2
    ok = np.isnan(mpd)
    mpd[ok], source[ok] = default_mpd_mm, 3
    no_surface = ~np.isfinite(fused)
    mpd[no_surface] = np.nan
    source[no_surface] = np.nan
    mpd_info["cells_by_source"] = {name: int((source == code).sum())
                                   for code, name in ((1, "scan"), (2, "raster"), (3, "default"))}

    # rut depth on the scanned part of the surface, across the centrelines
    rut = np.full(grid.shape, np.nan)
    rut_info = {"straightedge_m": straightedge_m, "half_width_m": rut_half_width_m,
                "method": "ASTM E1703 straightedge on transverse profiles of the scan heights"}
    if network is None and pavement_polygons is None:
        rut_info["note"] = ("skipped: no --network or --pavement-polygons given (the transverse direction comes from "
                            "the centrelines)")
        log.info("rut depth skipped: no --network given")
    elif not covered.any():
        rut_info["note"] = "skipped: no scan coverage (a DEM does not resolve ruts)"
        log.info("rut depth skipped: no scan coverage")
    else:
        lines = centrelines_for_ruts(grid, network, network_layer, pavement_polygons, pavement_polygons_layer)
        # on the scan heights alone: the seam blend towards the DEM is not pavement shape
        rut, n_prof = rut_depth_raster(scan_filled, grid, lines, straightedge_m=straightedge_m,
                                       half_width_m=rut_half_width_m)
        rut_info["profiles"] = n_prof
        if np.isfinite(rut).any():
            rut_info["max_mm"] = float(np.nanmax(rut))
            rut_info["p95_mm"] = float(np.nanpercentile(rut, 95))
        else:
            rut_info["note"] = "no transverse profile crossed the scanned surface"

    elapsed = time.perf_counter() - t0
    out = Path(outdir)
    summary = {
        "grid": {"crs": grid.crs.to_string(), "resolution_m": grid.resolution_m, "width": grid.width,
                 "height": grid.height, "cells": grid.width * grid.height, "bounds": list(grid.bounds)},
        "dem": {"tiles": [t.__dict__ for t in dem.tiles],
                "tiles_used": [t.path for t in dem.tiles if t.cells_valid > 0],
                "valid_percent": 100.0 * dem.valid_fraction},
        "scan": scan_info,
        "offset_dem_minus_scan": offset.as_dict(),
        "surface": {"valid_percent": 100.0 * float(np.isfinite(fused).mean()), "seam_cells": seam_cells},
        "mpd": mpd_info,
        "rut_depth": rut_info,
        "footprint": {"mode": "bbox", "cells": grid.width * grid.height},
        "warnings": warnings,
        "elapsed_s": round(elapsed, 3),
        "outputs": {name: str(out / name) for name in
                    ("surface.tif", "mpd_mm.tif", "coverage.tif", "rut_depth_mm.tif", "surface.json")},
    }
    with output_set() as written:  # a failure part-way (disk full) leaves no mixed set of outputs
        written.append(write_raster(out / "surface.tif", {"z_m": fused}, grid, units="m", dtype="float64",
                                    tags={"stage": "surface"}))
        written.append(write_raster(out / "mpd_mm.tif", {"mpd_mm": mpd, "mpd_source": source}, grid, units=None))
        written.append(write_raster(out / "coverage.tif", {"scan_coverage": covered.astype(np.uint8),
                                                           "scan_gap_filled": gap_mask.astype(np.uint8)},
                                    grid, dtype="uint8", nodata=255))
        written.append(write_raster(out / "rut_depth_mm.tif", {"rut_depth_mm": rut}, grid, units="mm"))
        write_json(out / "surface.json", summary, default=float)
    return summary


# --- only road cells: the surface tile by tile over the road footprint (issue 11 item 2) ----------

#: Name prefix of the surface stage's spill folder: ``<prefix><host>_<pid>_<random>``.
SPILL_PREFIX = ".surface_spill_"


def road_footprint(grid, *, buffer_m, half_width_m=15.0, network=None, network_layer=None, polygons=None,
                   polygons_layer=None, tile_size=TILE_CELLS):
    """The road :class:`~hydrorisk_gis.io.grid.Footprint` of a surface run, or None (no road given).

    Pavement polygons buffered by *buffer_m* (m) when given, else the centrelines of
    *network* buffered by *buffer_m* + *half_width_m* (the paved half-width the lines do
    not carry); None when neither is given (a ``--bounds`` run computes its whole grid).
    """
    from hydrorisk_gis.io.network import read_centreline_geometries, read_pavement_polygons

    check_positive("--footprint-half-width-m", half_width_m, allow_zero=True)
    if polygons is not None:
        pavement = read_pavement_polygons(polygons, working_crs=grid.crs, layer=polygons_layer)
        return Footprint(grid, pavement.polygons.geometry, radius_m=float(buffer_m), tile_size=tile_size)
    if network is not None:
        lines = read_centreline_geometries(network, working_crs=grid.crs, layer=network_layer)
        return Footprint(grid, lines, radius_m=float(buffer_m) + float(half_width_m), tile_size=tile_size)
    log.info("road footprint: no --network or --pavement-polygons given; the whole grid is computed")
    return None


def tile_halo_cells(resolution_m, *, fill_max_cells, seam_cells, rut_half_width_m) -> int:
    """Cells of halo a surface tile reads so that its own cells are those of a whole-grid run.

    The scan-gap closing and fill reach 2·r + 1 cells (r = *fill_max_cells*); the seam
    weight is the distance to the scan edge clipped at *seam_cells* + 1, over filled
    scan cells; a rut profile centred up to half-width + 2 cells from the tile samples
    heights up to 2·half-width + 2 cells beyond it (+1 for the bilinear interpolation),
    over filled scan heights. +2 cells of margin.
    """
    fill_reach = 2 * int(fill_max_cells) + 2
    seam = int(seam_cells) + 1 + fill_reach
    rut = int(math.ceil((2.0 * rut_half_width_m) / resolution_m)) + 3 + fill_reach
    return max(seam, rut) + 2


def _sub_grid(grid, r0, c0, nr, nc):
    from hydrorisk_gis.io.rasters import GridSpec
    from rasterio.transform import Affine

    return GridSpec(grid.transform * Affine.translation(c0, r0), grid.crs, nc, nr)


def _read_on(paths, sub, reader, **kw):
    """(values, reports) of rasters on a tile's grid; a tile no raster covers is all NaN (no error)."""
    from hydrorisk_gis.errors import GridMismatchError

    try:
        got = reader(paths, sub, **kw)
        return got.z_m, got.tiles
    except GridMismatchError:
        return np.full(sub.shape, np.nan), []


def _merge_reports(total: dict, reports) -> None:
    for rep in reports:
        if rep.path in total:
            total[rep.path].cells_valid += rep.cells_valid
            total[rep.path].overlaps |= rep.overlaps
        else:
            total[rep.path] = rep


def footprint_tile_keys(windows, grid, tile: int, halo: int) -> np.ndarray:
    """Tile keys (``row // tile * tiles_per_row + col // tile``, sorted) that the windows
    ``(r0, c0, nr, nc)`` of *tile* cells touch with their *halo* (cells): the tiles whose
    points a footprint run reads (``halo`` <= ``tile``, so at most 3 x 3 around each window)."""
    ntc = -(-grid.width // tile)
    keys = set()
    for r0, c0, nr, nc in windows:
        hr0, hc0 = max(0, r0 - halo), max(0, c0 - halo)
        hr1, hc1 = min(grid.height, r0 + nr + halo), min(grid.width, c0 + nc + halo)
        for ti in range(hr0 // tile, (hr1 - 1) // tile + 1):
            keys.update(ti * ntc + tj for tj in range(hc0 // tile, (hc1 - 1) // tile + 1))
    return np.array(sorted(keys), dtype=np.int64)


class SpilledPoints:
    """Scan points binned by the tile of their cell into one raw file per tile in *folder*.

    :meth:`add` appends a chunk's points to the files of their tiles, as records of three
    float64 (x, y, z in m; 24 bytes a point, the values unchanged), keeping file order within
    a tile; points of tiles not in *keys* (a sorted array of tile keys, e.g.
    :func:`footprint_tile_keys`), or off the grid, are dropped. :meth:`take` reads back the
    files of the tiles a window touches, so memory follows a window, not the scan. The caller
    owns *folder* (and removes it).
    """

    RECORD = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8")])

    def __init__(self, folder, grid, tile: int, keys):
        self.folder, self.grid, self.tile = Path(folder), grid, int(tile)
        self.ntc = -(-grid.width // self.tile)
        self.keys = np.asarray(keys, dtype=np.int64)
        self.points = 0

    def _path(self, key) -> Path:
        return self.folder / f"{int(key)}.xyz"

    def add(self, x, y, z) -> None:
        """Append points (x, y, z in m, grid CRS) to their tiles' files, in the order given."""
        from hydrorisk_gis.ops.surface import cell_indices

        row, col, flat = cell_indices(x, y, self.grid)
        key = np.where(flat >= 0, (row // self.tile) * self.ntc + col // self.tile, -1)
        del row, col, flat
        pos = np.searchsorted(self.keys, key)
        kept = (key >= 0) & (pos < self.keys.size)
        kept[kept] = self.keys[pos[kept]] == key[kept]
        idx = np.flatnonzero(kept)
        idx = idx[np.argsort(key[idx], kind="stable")]  # by tile, file order within a tile
        if idx.size == 0:
            return
        key = key[idx]
        rec = np.empty(idx.size, dtype=self.RECORD)
        rec["x"], rec["y"], rec["z"] = np.asarray(x)[idx], np.asarray(y)[idx], np.asarray(z)[idx]
        cuts = np.flatnonzero(np.diff(key)) + 1
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, key.size]):
            with open(self._path(key[lo]), "ab") as f:
                rec[lo:hi].tofile(f)
        self.points += int(idx.size)

    def _read(self, key) -> np.ndarray:
        path = self._path(key)
        return np.fromfile(path, dtype=self.RECORD) if path.exists() else np.zeros(0, dtype=self.RECORD)

    def take(self, r0, c0, nr, nc):
        """x, y, z (m) of the points in rows r0..r0+nr, columns c0..c0+nc (any span of <= 3 x 3
        tiles): the tiles in key order, each in the order its points were added."""
        from hydrorisk_gis.ops.surface import cell_indices

        t = self.tile
        parts = [self._read(ti * self.ntc + tj)
                 for ti in range(max(r0, 0) // t, (r0 + nr - 1) // t + 1)
                 for tj in range(max(c0, 0) // t, (c0 + nc - 1) // t + 1)]
        rec = np.concatenate(parts) if parts else np.zeros(0, dtype=self.RECORD)
        x, y = rec["x"], rec["y"]
        row, col, _ = cell_indices(x, y, self.grid)
        sel = (row >= r0) & (row < r0 + nr) & (col >= c0) & (col < c0 + nc)
        return x[sel], y[sel], rec["z"][sel]


def _add_histogram(hist: np.ndarray, values) -> np.ndarray:
    """*hist* (hist[v] = how many of the values so far are v) with the non-negative integers *values* added."""
    add = np.bincount(np.asarray(values, dtype=np.int64), minlength=hist.size)
    add[:hist.size] += hist
    return add


def median_of_histogram(hist) -> float:
    """:func:`numpy.median` of the non-negative integers whose histogram is *hist* (hist[v] = how
    many are v), exactly: the middle value, or the mean of the two middle values, as float64."""
    cum = np.cumsum(hist)
    n = int(cum[-1])

    def kth(k):  # the k-th smallest (0-based): the first value whose cumulative count exceeds k
        return float(np.searchsorted(cum, k, side="right"))

    return kth(n // 2) if n % 2 else (kth(n // 2 - 1) + kth(n // 2)) / 2.0


class _ValueFile:
    """float64 values appended to a raw file (a statistic's input kept out of memory until it is needed)."""

    def __init__(self, path):
        self.path, self.size = Path(path), 0

    def add(self, values) -> None:
        values = np.asarray(values, dtype=np.float64)
        if values.size:
            with open(self.path, "ab") as f:
                values.tofile(f)
            self.size += values.size

    def read(self) -> np.ndarray:
        return np.fromfile(self.path, dtype=np.float64) if self.size else np.zeros(0)


class _RutStations:
    """Rut-profile stations of each centreline (every cell size, as :func:`rut_depth_raster`) and
    their centre points, to pick the profiles that reach a tile."""

    def __init__(self, lines, res):
        import shapely

        self.items = []
        for line in lines:
            length = float(line.length)
            if length <= 0:
                continue
            stations = np.arange(0.0, length + 1e-9, res)
            xy = shapely.get_coordinates(shapely.line_interpolate_point(line, stations))
            self.items.append((line, length, stations, xy))

    def profiles(self, sub, inner, filled, *, res, half_width_m, straightedge_m):
        """Rut depth (mm) on the cells of *sub* and the number of profiles centred in *inner*
        (W, S, E, N) that crossed the scan; profiles centred farther than half-width + 2 cells
        from *inner* are left out (they cannot reach it)."""
        from hydrorisk_gis.ops.texture import deepest_per_cell, rut_profiles

        offsets = np.arange(-half_width_m, half_width_m + 1e-9, res / 2.0)
        reach = half_width_m + 2.0 * res
        w, s, e, n = inner
        cells, vals = [], []
        counted = 0
        for line, length, stations, xy in self.items:
            x, y = xy[:, 0], xy[:, 1]
            near = (x >= w - reach) & (x <= e + reach) & (y >= s - reach) & (y <= n + reach)
            if not near.any():
                continue
            own = near & (x >= w) & (x < e) & (y > s) & (y <= n)
            if own.any():
                counted += rut_profiles(line, stations[own], length, res, offsets, filled, sub, straightedge_m,
                                         cells, vals)
            if (near & ~own).any():
                rut_profiles(line, stations[near & ~own], length, res, offsets, filled, sub, straightedge_m,
                              cells, vals)
        return deepest_per_cell(cells, vals, sub.shape), counted


def _run_surface_tiles(fp: Footprint, t0, spill_dir, *, dem_paths, scan_paths, scan_crs, scan_classes, scan_dimension,
                       scan_statistic, vertical_units, scan_vertical_units, fill_max_cells, mpd_raster,
                       default_mpd_mm, network, network_layer, pavement_polygons, pavement_polygons_layer,
                       straightedge_m, rut_half_width_m, seam_cells, offset_warn_m, tile_cells, outdir) -> dict:
    """The surface stage over the tiles of the road footprint: each tile reads its DEM window, its
    scan points and rasters with a halo (:func:`tile_halo_cells`), fuses, measures MPD and ruts,
    and writes its cells (those outside the footprint as nodata); tiles off the footprint are
    neither read nor written (sparse GeoTIFFs). On the footprint every value is the one of the
    whole-grid (``bbox``) run; the summary's statistics are over the footprint. The LAS/LAZ
    points are binned by tile into *spill_dir* (:class:`SpilledPoints`, the tiles a window's
    halo reaches only), so memory follows a tile and its halo, not the scan."""
    from hydrorisk_gis.io.rasters import TileWriter
    from hydrorisk_gis.ops.surface import measure_offset

    grid = fp.grid
    res = grid.resolution_m
    check_positive("--straightedge-m", straightedge_m)
    check_positive("--rut-half-width-m", rut_half_width_m)
    halo = tile_halo_cells(res, fill_max_cells=fill_max_cells, seam_cells=seam_cells,
                           rut_half_width_m=rut_half_width_m)
    if halo > fp.tile_size:  # a tile and its halo span at most 3 x 3 tiles
        fp = Footprint(grid, [fp.geometry], radius_m=0.0, tile_size=halo)
    windows = fp.windows()
    n_tiles = (-(-grid.height // fp.tile_size)) * (-(-grid.width // fp.tile_size))
    log.info("road footprint: %d of %d tiles of %d cells (radius %.1f m), halo %d cells", len(windows), n_tiles,
             fp.tile_size, fp.radius_m, halo)
    warnings: list[str] = []
    index = None
    if any(Path(p).suffix.lower() in POINT_CLOUD_SUFFIXES for p in scan_paths):
        index = SpilledPoints(spill_dir, grid, fp.tile_size, footprint_tile_keys(windows, grid, fp.tile_size, halo))
    raster_scans, scan_info, _ = _read_scans(scan_paths, grid, scan_crs, scan_classes, scan_dimension,
                                             scan_statistic, scan_vertical_units, spill=index)
    if index is not None:
        log.info("scan: %d points on the footprint's tiles binned by tile on disk", index.points)
    if not dem_paths:
        log.info("no --dem given: the surface is the scan alone")
    want_ruts = network is not None or pavement_polygons is not None
    ruts = None
    dem_reports: dict = {}
    gridded_reports: dict = {}
    # the summary's statistics over the footprint, in memory that grows slowly with it: points per
    # covered cell as a histogram, DEM - scan and rut depths as float64 files in the spill folder (read
    # back once at the end: about 30-40 bytes per measured cell then)
    count_hist = np.zeros(0, dtype=np.int64)
    offsets = _ValueFile(Path(spill_dir) / "dem_minus_scan_m.f64")
    rut_values = _ValueFile(Path(spill_dir) / "rut_depth_mm.f64")
    tally = {"measured": 0, "gap": 0, "covered": 0, "fused": 0, "profiles": 0, "rut_profiles": 0, "cells": 0,
             "scan_mpd": 0, "raster": 0, "default": 0}
    out = Path(outdir)
    tags = {"stage": "surface"}
    from contextlib import ExitStack

    with output_set() as written, ExitStack() as stack:
        w_surface = stack.enter_context(TileWriter(out / "surface.tif", ["z_m"], grid, dtype="float64", units="m",
                                                   tags=tags))
        w_mpd = stack.enter_context(TileWriter(out / "mpd_mm.tif", ["mpd_mm", "mpd_source"], grid))
        w_cov = stack.enter_context(TileWriter(out / "coverage.tif", ["scan_coverage", "scan_gap_filled"], grid,
                                               dtype="uint8", nodata=255))
        w_rut = stack.enter_context(TileWriter(out / "rut_depth_mm.tif", ["rut_depth_mm"], grid, units="mm"))
        for r0, c0, nr, nc in windows:
            inside = fp.mask(r0, c0, nr, nc)
            if not inside.any():
                continue
            tally["cells"] += int(inside.sum())
            hr0, hc0 = max(0, r0 - halo), max(0, c0 - halo)
            hr1, hc1 = min(grid.height, r0 + nr + halo), min(grid.width, c0 + nc + halo)
            sub = _sub_grid(grid, hr0, hc0, hr1 - hr0, hc1 - hc0)
            own = _sub_grid(grid, r0, c0, nr, nc)
            ir, ic = slice(r0 - hr0, r0 - hr0 + nr), slice(c0 - hc0, c0 - hc0 + nc)
            scan_z = np.full(sub.shape, np.nan)
            x = y = z = None
            if index is not None:
                x, y, z = index.take(hr0, hc0, hr1 - hr0, hc1 - hc0)
                scan_z, count = grid_points(x, y, z, sub, statistic=scan_statistic)
                c = count[ir, ic][inside]
                count_hist = _add_histogram(count_hist, c[c > 0])
            if raster_scans:
                gz, reps = _read_on(raster_scans, sub, read_raster_on_grid, vertical_units=scan_vertical_units,
                                    what="gridded scan", option="--scan-vertical-units")
                take = np.isnan(scan_z) & np.isfinite(gz)
                scan_z[take] = gz[take]
                _merge_reports(gridded_reports, reps)
            measured = np.isfinite(scan_z)
            scan_filled, gap_mask = fill_small_gaps(scan_z, max_cells=fill_max_cells)
            covered = np.isfinite(scan_filled)
            if dem_paths:
                dem_own, reps = _read_on(dem_paths, own, read_dem, vertical_units=vertical_units)
                _merge_reports(dem_reports, reps)
            else:
                dem_own = np.full(own.shape, np.nan)
            dem_z = np.full(sub.shape, np.nan)
            dem_z[ir, ic] = dem_own
            fused = fuse(dem_z, scan_filled, seam_cells=seam_cells)[ir, ic]
            m_own, s_own = measured[ir, ic] & inside, scan_z[ir, ic]
            both = m_own & np.isfinite(dem_own) & np.isfinite(s_own)
            offsets.add(dem_own[both] - s_own[both])

            mpd = np.full(own.shape, np.nan)
            source = np.full(own.shape, np.nan)
            if x is not None:
                keep = ((x >= own.bounds[0]) & (x < own.bounds[2]) & (y > own.bounds[1]) & (y <= own.bounds[3]))
                mpd_pts, n_prof = mpd_from_points(x[keep], y[keep], z[keep], own)
                ok = np.isfinite(mpd_pts)
                mpd[ok], source[ok] = mpd_pts[ok], 1
                tally["profiles"] += n_prof
            if mpd_raster:
                tex, _ = _read_on([mpd_raster], own, read_raster_on_grid, what="texture raster",
                                  option="--mpd-raster", values_unit="mm (MPD)")
                ok = np.isnan(mpd) & np.isfinite(tex)
                mpd[ok], source[ok] = tex[ok], 2
            ok = np.isnan(mpd)
            mpd[ok], source[ok] = default_mpd_mm, 3
            no_surface = ~np.isfinite(fused) | ~inside
            mpd[no_surface] = np.nan
            source[no_surface] = np.nan

            rut = np.full(own.shape, np.nan)
            if want_ruts and covered.any():
                if ruts is None:
                    lines = centrelines_for_ruts(grid, network, network_layer, pavement_polygons,
                                                 pavement_polygons_layer)
                    ruts = _RutStations(lines, res)
                sub_rut, n_rut = ruts.profiles(sub, own.bounds, scan_filled, res=res, half_width_m=rut_half_width_m,
                                               straightedge_m=straightedge_m)
                rut = sub_rut[ir, ic]
                tally["rut_profiles"] += n_rut
            fused = np.where(inside, fused, np.nan)
            rut = np.where(inside, rut, np.nan)
            rut_values.add(rut[np.isfinite(rut)])
            cov = np.where(inside, covered[ir, ic], 255).astype(np.uint8)
            gap = np.where(inside, gap_mask[ir, ic], 255).astype(np.uint8)
            tally["measured"] += int(m_own.sum())
            tally["gap"] += int((gap_mask[ir, ic] & inside).sum())
            tally["covered"] += int((covered[ir, ic] & inside).sum())
            tally["fused"] += int(np.isfinite(fused).sum())
            for code, name in ((1, "scan_mpd"), (2, "raster"), (3, "default")):
                tally[name] += int((source == code).sum())
            w_surface.write(r0, c0, {"z_m": fused})
            w_mpd.write(r0, c0, {"mpd_mm": mpd, "mpd_source": source})
            w_cov.write(r0, c0, {"scan_coverage": cov, "scan_gap_filled": gap})
            w_rut.write(r0, c0, {"rut_depth_mm": rut})
        if dem_paths and not any(r.cells_valid > 0 for r in dem_reports.values()):
            _no_dem_error(dem_paths, grid, vertical_units)
        written.extend([out / "surface.tif", out / "mpd_mm.tif", out / "coverage.tif", out / "rut_depth_mm.tif"])
        stack.close()  # commit the four rasters, then the summary

        cells = grid.width * grid.height
        if count_hist.any():
            scan_info["points_per_covered_cell_median"] = median_of_histogram(count_hist)
        if gridded_reports:
            scan_info["gridded_scans"] = [t.__dict__ for t in gridded_reports.values()]
        scan_info.update(cells_measured=tally["measured"], cells_gap_filled=tally["gap"],
                         coverage_percent=100.0 * tally["covered"] / cells)
        d = offsets.read()  # DEM - scan per cell, as measure_offset forms it (d - 0 is d, bit for bit)
        offset = measure_offset(d, np.float64(0.0), np.True_, warn_m=offset_warn_m)
        del d
        if offset.exceeds:
            warnings.append(f"DEM - scan offset {offset.median_m:+.3f} m exceeds {offset_warn_m} m")
        mpd_info = {"default_mpd_mm": default_mpd_mm, "raster": mpd_raster, "iso_max_spacing_mm": 1.0,
                    "cells_by_source": {"scan": tally["scan_mpd"], "raster": tally["raster"],
                                        "default": tally["default"]}}
        if index is not None:
            mpd_info["scan_profiles"] = tally["profiles"]
        rut_info = {"straightedge_m": straightedge_m, "half_width_m": rut_half_width_m,
                    "method": "ASTM E1703 straightedge on transverse profiles of the scan heights"}
        rv = rut_values.read()
        if not want_ruts:
            rut_info["note"] = ("skipped: no --network or --pavement-polygons given (the transverse direction comes "
                                "from the centrelines)")
        elif not tally["covered"]:
            rut_info["note"] = "skipped: no scan coverage (a DEM does not resolve ruts)"
        else:
            rut_info["profiles"] = tally["rut_profiles"]
            if rv.size:
                rut_info["max_mm"] = float(rv.max())
                rut_info["p95_mm"] = float(np.percentile(rv, 95))
            else:
                rut_info["note"] = "no transverse profile crossed the scanned surface"
        dem_tiles = list(dem_reports.values())
        summary = {
            "grid": {"crs": grid.crs.to_string(), "resolution_m": res, "width": grid.width, "height": grid.height,
                     "cells": cells, "bounds": list(grid.bounds)},
            "dem": {"tiles": [t.__dict__ for t in dem_tiles],
                    "tiles_used": [t.path for t in dem_tiles if t.cells_valid > 0],
                    "valid_percent": 100.0 * sum(t.cells_valid for t in dem_tiles) / cells},
            "scan": scan_info,
            "offset_dem_minus_scan": offset.as_dict(),
            "surface": {"valid_percent": 100.0 * tally["fused"] / cells, "seam_cells": seam_cells},
            "mpd": mpd_info,
            "rut_depth": rut_info,
            "footprint": {"mode": "road", "radius_m": fp.radius_m, "tile_cells": fp.tile_size, "halo_cells": halo,
                          "tiles": len(windows), "tiles_of_grid": n_tiles, "cells": tally["cells"]},
            "warnings": warnings,
            "elapsed_s": round(time.perf_counter() - t0, 3),
            "outputs": {name: str(out / name) for name in
                        ("surface.tif", "mpd_mm.tif", "coverage.tif", "rut_depth_mm.tif", "surface.json")},
        }
        write_json(out / "surface.json", summary, default=float)
    if not tally["cells"]:
        log.warning("road footprint holds no cell of the grid")
    return summary


def _no_dem_error(dem_paths, grid, vertical_units):
    """The whole-grid error of a DEM that covers none of the footprint (read on a coarse copy of the grid)."""
    from hydrorisk_gis.errors import GridMismatchError

    coarse = working_grid(grid.bounds, crs=grid.crs,
                          resolution_m=max(grid.resolution_m, max(grid.bounds[2] - grid.bounds[0],
                                                                  grid.bounds[3] - grid.bounds[1]) / 64.0))
    read_dem(dem_paths, coarse, vertical_units=vertical_units)  # raises when nothing overlaps the grid
    gw, gs, ge, gn = grid.bounds
    raise GridMismatchError(f"no DEM holds a height on the road footprint in ({gw:.1f}, {gs:.1f}, {ge:.1f}, {gn:.1f}) "
                            f"in {grid.crs.to_string()} (W S E N); give the DEM tiles of the road or set "
                            "grid.footprint: bbox")
