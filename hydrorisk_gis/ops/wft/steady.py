"""Steady solvers on the routing: kinematic sheet flow and the empirical WFT models.

``kinematic`` (DESIGN §4.1): unit discharge q = i·a from the routing's specific
contributing area, Manning (or laminar) depth over the filled surface
(``kernels.sheetflow``), WFT = max(0, 1000·(h + min(d_p, d_c)) − TXD) with the pond
cap d_c = ``ponded_min_mm`` (docs/wft.md "Ponds"; bands ``ponded_depth_mm``, ``ponded``). ``gallaway``, ``rrl``,
``pavdrn`` (DESIGN §4.3): the empirical formulas of ``kernels.empirical`` on the
routing's flow-path length and mean slope, plus the ponded depth. Tile by tile;
the report's volumes are the steady rates over ``--duration-s`` (default 3600 s).
"""

from __future__ import annotations

import threading

import numpy as np

from hydrorisk_gis.io.rasters import gdal_cache
from hydrorisk_gis.io.windows import WindowWriter
from hydrorisk_gis.kernels import sheetflow
from hydrorisk_gis.kernels.empirical import empirical_wft
from hydrorisk_gis.kernels.sums import ExactSum
from hydrorisk_gis.ops.tiling import Tile, TileGrid, map_tiles
from hydrorisk_gis.ops.wft.options import BAND_UNITS, GDAL_CACHE_MB, REFERENCE_DURATION_S, WftJob, ponded_bands
from hydrorisk_gis.ops.wft.routing import Routing, route_job

EMPIRICAL_SOLVERS = ("gallaway", "rrl", "pavdrn")


#: Rows of the bands a tile is cut into when workers outnumber tiles (a multiple of
#: the GeoTIFF block edge, 16 and 256).
BAND_ROWS_STEP = 256


def work_windows(grid: TileGrid, workers: int) -> list[Tile]:
    """The windows the steady pass runs on: the tiles, or, with fewer tiles than
    *workers*, each tile cut into about ``workers // tiles`` bands of whole multiples of
    :data:`BAND_ROWS_STEP` rows so that every worker has one. Every step is per cell
    and the report's sums are exact, so the files and the report do not follow the cut."""
    tiles = grid.tiles()
    if len(tiles) >= workers:
        return tiles
    parts = workers // len(tiles)
    windows = []
    for t in tiles:
        step = -(-(t.r1 - t.r0) // parts)
        step = BAND_ROWS_STEP * max(1, -(-step // BAND_ROWS_STEP))
        windows += [Tile(t.i, t.j, r, min(r + step, t.r1), t.c0, t.c1) for r in range(t.r0, t.r1, step)]
    return windows


def solve_steady(job: WftJob) -> dict:
    """Kinematic or empirical WFT of *job* (routing reused or computed); writes its
    rasters and returns the report (docs/wft.md)."""
    routing, min_slope = route_job(job)
    try:
        return _steady_pass(job, routing, min_slope=min_slope)
    finally:
        routing.close()


def _steady_pass(job: WftJob, routing: Routing, *, min_slope: float) -> dict:
    surface, options = job.surface, job.options
    grid = TileGrid(surface.grid.height, surface.grid.width, options.tile_size)
    dx = routing.dx_m
    cell_area = dx * dx
    i_m_s = options.rain_m_s
    lock = threading.Lock()
    sums = {"cells": 0, "water_m": ExactSum(), "flag": 0, "wft_max": 0.0, "ponded": 0}  # exact: not following tiles
    cap_mm = options.ponded_min_mm

    empirical = options.solver in EMPIRICAL_SOLVERS
    needed = ["ponded_depth_m", "sca_m", "slope", "flow_dir_rad", "min_slope_flag"]
    if empirical:
        needed += ["flowpath_length_m", "flowpath_mean_slope"]

    def solve(t: Tile, writer, depth_writer):
        b = routing.read(t, needed)
        domain = np.isfinite(b["ponded_depth_m"])
        if routing.path is not None:  # a routing computed here has the mask applied already
            domain &= surface.mask_domain(t.window)
        if not domain.any():  # a tile off the road: what the solve below writes there, without solving
            nan = np.full(domain.shape, np.nan)
            bands = {"wft_mm": nan}
            if options.velocity:
                bands["velocity_x_m_s"] = bands["velocity_y_m_s"] = nan
            bands.update(ponded_bands(b["ponded_depth_m"], domain, cap_mm))
            writer.write(t.window, bands)
            if depth_writer is not None:
                depth_writer.write(t.window, {"water_depth_m": nan})
            with lock:
                sums["ponded"] += int(np.count_nonzero(bands["ponded"] == 1))
            return None
        n = job.mannings_n.read(t.window, domain)
        txd = job.texture_depth_mm(t.window, domain)
        res = sheetflow.sheet_flow(b["sca_m"], b["slope"], b["ponded_depth_m"], b["flow_dir_rad"],
                                   intensity_mm_h=options.intensity_mm_h, mannings_n=n, txd_mm=txd,
                                   min_slope=min_slope, regime=options.regime,
                                   velocity=options.velocity or empirical, ponded_cap_mm=cap_mm)
        wft = res["wft_mm"]
        water = res["water_depth_m"]
        if empirical:
            mean_slope = np.maximum(np.where(domain, b["flowpath_mean_slope"], min_slope), min_slope)
            length = np.where(domain, b["flowpath_length_m"], 0.0)
            film = empirical_wft(options.solver, length_m=length, slope=mean_slope,
                                 intensity_mm_h=options.intensity_mm_h,
                                 txd_mm=np.broadcast_to(txd, domain.shape) if np.ndim(txd) else txd,
                                 mannings_n=n if options.solver == "pavdrn" else None)
            film = np.asarray(film, dtype=np.float64)
            wft = film + 1000.0 * sheetflow.capped_ponded_depth_m(b["ponded_depth_m"], cap_mm)
            txd_arr = np.broadcast_to(np.asarray(txd, dtype=np.float64), domain.shape)
            water = b["ponded_depth_m"] + np.where(film > 0, (film + txd_arr) / 1000.0, 0.0)
            q = i_m_s * b["sca_m"]
            with np.errstate(invalid="ignore", divide="ignore"):
                speed = np.where(water > 0, q / np.where(water > 0, water, 1.0), 0.0)
            res["velocity_x_m_s"] = speed * np.cos(b["flow_dir_rad"])
            res["velocity_y_m_s"] = speed * np.sin(b["flow_dir_rad"])
        wft = np.where(domain, wft, np.nan)
        water = np.where(domain, water, np.nan)
        bands = {"wft_mm": wft}
        if options.velocity:
            bands["velocity_x_m_s"] = np.where(domain, res["velocity_x_m_s"], np.nan)
            bands["velocity_y_m_s"] = np.where(domain, res["velocity_y_m_s"], np.nan)
        bands.update(ponded_bands(b["ponded_depth_m"], domain, cap_mm))
        writer.write(t.window, bands)
        if depth_writer is not None:
            depth_writer.write(t.window, {"water_depth_m": water})
        with lock:
            sums["cells"] += int(domain.sum())
            sums["water_m"].add(water)
            # the routing's flag (its slope is stored already bounded) or a larger --min-slope
            flagged = (b["min_slope_flag"] == 1) | res["min_slope_flag"]
            sums["flag"] += int(np.count_nonzero(flagged & domain))
            sums["ponded"] += int(np.count_nonzero(bands["ponded"] == 1))
            if domain.any():
                sums["wft_max"] = max(sums["wft_max"], float(np.nanmax(wft)))
        return None

    tags = {"solver": options.solver, "intensity_mm_h": repr(options.intensity_mm_h), "min_slope": repr(min_slope)}
    windows = work_windows(grid, options.workers)
    with gdal_cache(GDAL_CACHE_MB):
        with WindowWriter(job.out_path, surface.grid, job.band_names, nodata=job.nodata, tile_size=options.tile_size,
                          units=BAND_UNITS, tags=tags) as writer:
            if job.depth_out is not None:
                with WindowWriter(job.depth_out, surface.grid, ["water_depth_m"], nodata=job.nodata,
                                  tile_size=options.tile_size, units=BAND_UNITS, tags=tags) as dw:
                    map_tiles(lambda t: solve(t, writer, dw), windows, workers=options.workers)
            else:
                map_tiles(lambda t: solve(t, writer, None), windows, workers=options.workers)
    rain_rate = i_m_s * sums["cells"] * cell_area
    outflow_rate = i_m_s * routing.outflow_area_m2 * (sums["cells"] / routing.cells if routing.cells else 0.0)
    duration = options.duration_s or REFERENCE_DURATION_S
    return {
        "solver": options.solver,
        "regime": options.regime if options.solver == "kinematic" else None,
        "cells": sums["cells"],
        "cell_size_m": dx,
        "rain_rate_m3_s": rain_rate,
        "outflow_rate_m3_s": outflow_rate,
        "rain_volume_m3": rain_rate * duration,
        "outflow_volume_m3": outflow_rate * duration,
        "storage_m3": sums["water_m"].value * cell_area,
        "volume_basis": f"steady rates over {duration:g} s",
        "mass_balance_error": (rain_rate - outflow_rate) / rain_rate if rain_rate > 0 else 0.0,
        "steady_state": True,
        "simulated_s": None,
        "steps": None,
        "min_slope": min_slope,
        "min_slope_cells": sums["flag"],
        "wft_max_mm": sums["wft_max"],
        "tile_size": options.tile_size,
        "tiles": grid.n_tiles,
        "workers": options.workers,
        "routing": str(routing.path) if routing.path is not None else None,
        "routing_wall_s": routing.wall_s,
        "sink_area_m2": routing.sink_area_m2,
        "ponded_min_mm": cap_mm,
        "ponded_cells": sums["ponded"],
    }
