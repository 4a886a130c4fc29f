"""The surface stage (``hydrorisk surface``): DEM tiles + 3-D pavement scans -> fused surface, MPD, coverage, ruts.

:func:`run_surface` builds the working grid (``io.grid``), reads the DEM (``io.dem``) and
the scans (``io.pointcloud``), fuses them (:mod:`hydrorisk_gis.ops.surface`), measures MPD
and rut depth (:mod:`hydrorisk_gis.ops.texture`) and writes the stage's files. It sits apart
from :mod:`hydrorisk_gis.ops.surface` because ``ops.texture`` imports that module (an
import circle otherwise).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import InvalidArgumentError, check_positive
from hydrorisk_gis.io.atomic import ensure_writable_dir, output_set, write_json
from hydrorisk_gis.io.dem import read_dem, read_raster_on_grid
from hydrorisk_gis.io.grid import grid_from_vector_extent, working_grid
from hydrorisk_gis.io.job_resources import require_grid_fits_memory
from hydrorisk_gis.io.pointcloud import read_scan_points
from hydrorisk_gis.io.rasters import write_raster
from hydrorisk_gis.ops.surface import fill_small_gaps, fuse, grid_points, measure_offset
from hydrorisk_gis.ops.texture import mpd_from_points, rut_depth_raster

# the stage's log lines keep the name they had when this code was in hydrorisk_gis.commands.surface
log = logging.getLogger("hydrorisk_gis.commands.surface")

POINT_CLOUD_SUFFIXES = (".las", ".laz")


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
                offset_warn_m=0.05, outdir) -> dict:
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
    require_grid_fits_memory(grid, rule="surface")  # an absurd grid is refused here, with the estimate

    if dem_paths:
        dem = read_dem(dem_paths, grid, vertical_units=vertical_units)
    else:
        from hydrorisk_gis.io.dem import RasterOnGrid

        dem = RasterOnGrid(np.full(grid.shape, np.nan), [])
        log.info("no --dem given: the surface is the scan alone")

    las_paths = [p for p in scan_paths if Path(p).suffix.lower() in POINT_CLOUD_SUFFIXES]
    raster_scans = [p for p in scan_paths if Path(p).suffix.lower() not in POINT_CLOUD_SUFFIXES]
    scan_z = np.full(grid.shape, np.nan)
    scan_info = {"files": [str(p) for p in scan_paths], "points_read": 0, "points_selected": 0,
                 "points_on_grid": 0, "statistic": scan_statistic}
    points = None
    if las_paths:
        points = read_scan_points(las_paths, grid, crs=scan_crs, classes=scan_classes, dimension=scan_dimension,
                                  vertical_units=scan_vertical_units)
        scan_z, count = grid_points(points.x_m, points.y_m, points.z_m, grid, statistic=scan_statistic)
        scan_info.update(points_read=points.points_read, points_selected=points.points_selected,
                         points_on_grid=points.points_on_grid, crs=points.crs, crs_source=points.crs_source,
                         vertical_unit=points.vertical_unit,
                         points_per_covered_cell_median=float(np.median(count[count > 0])))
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
