"""``--solver dynamic``: the local-inertial solver (DESIGN §4.2) on a surface raster.

A surface that fits in one tile runs in memory
(:func:`hydrorisk_gis.kernels.shallow_water.run_local_inertial`, numba threads); a
larger one runs tile by tile (:mod:`hydrorisk_gis.ops.wft.dynamic_tiled`, memory set
by ``--tile-size``). Both fix Δt for blocks of
:data:`~hydrorisk_gis.ops.wft.dynamic_tiled.DEFAULT_STEPS_PER_EXCHANGE` steps (the
tiled solve's exchange interval) and add rain, outflow and storage exactly, so their
rasters are the same bit for bit and their reports the same floats, whatever
``--tile-size`` and ``--workers`` (``tests/test_determinism.py``). Both write the film above the texture from the final depth
(:func:`~hydrorisk_gis.ops.wft.options.film_mm`) and report through
:func:`dynamic_report`; the kinematic ``min_slope_flag`` count is added so that a
dynamic run says where a kinematic one would have been bounded.
"""

from __future__ import annotations

import contextlib
import logging
import threading

import numpy as np

from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.io.rasters import gdal_cache, write_raster
from hydrorisk_gis.io.windows import WindowWriter
from hydrorisk_gis.kernels.shallow_water import LocalInertialResult, run_local_inertial
from hydrorisk_gis.ops.tiling import Tile
from hydrorisk_gis.ops.wft.dynamic_tiled import DEFAULT_STEPS_PER_EXCHANGE, RasterSource, run_local_inertial_tiled
from hydrorisk_gis.ops.wft.options import BAND_UNITS, GDAL_CACHE_MB, WftJob, film_mm, ponded_bands
from hydrorisk_gis.ops.wft.progress import SolverProgress, not_steady_advice
from hydrorisk_gis.ops.wft.routing import dynamic_routing

log = logging.getLogger(__name__)


def solve_dynamic(job: WftJob) -> dict:
    """Dynamic WFT of *job*, to steady state or for ``--duration-s``; writes its rasters
    and returns the report (docs/wft.md)."""
    surface, options = job.surface, job.options
    if max(surface.grid.height, surface.grid.width) > options.tile_size:
        return _solve_tiled(job)
    z, domain = surface.read()
    if not domain.any():
        raise InvalidArgumentError(f"SURFACE '{surface.path}' has no valid cells inside the domain; check the inputs")
    z = np.where(domain, z, np.nan)
    whole = Tile(0, 0, 0, z.shape[0], 0, z.shape[1]).window
    n = job.mannings_n.read(whole, domain)
    txd = job.texture_depth_mm(whole, domain)
    routing, min_slope, flagged = dynamic_routing(job)
    try:
        pond = routing.read(Tile(0, 0, 0, z.shape[0], 0, z.shape[1]), ["ponded_depth_m"])["ponded_depth_m"]
    finally:
        routing.close()
    log.info("dynamic: %d cells, %s", int(domain.sum()),
             f"{options.duration_s} s from dry" if options.duration_s else "to steady state")
    res = run_local_inertial(z, dx_m=surface.dx_m, rain_m_s=options.rain_m_s,
                             mannings_n=np.where(domain, n, 1.0) if np.ndim(n) else n, mask=domain,
                             duration_s=options.duration_s, threads=options.workers,
                             steady_tol=options.steady_tol, max_simulated_s=options.max_simulated_s,
                             dt_update_steps=DEFAULT_STEPS_PER_EXCHANGE, progress=solver_progress("dynamic", job))
    bands = _wft_bands(job, res.depth_m, res.velocity_x_m_s, res.velocity_y_m_s, txd, domain, pond)
    tags = _tags(job)
    write_raster(job.out_path, bands, surface.grid, nodata=job.nodata, tags=tags)
    if job.depth_out is not None:
        write_raster(job.depth_out, {"water_depth_m": np.where(domain, res.depth_m, np.nan)}, surface.grid,
                     nodata=job.nodata, units="m", tags=tags)
    return dynamic_report(res, job, cells=int(domain.sum()), min_slope=min_slope, flagged=flagged,
                          wft_max_mm=float(np.nanmax(bands["wft_mm"])), tile_size=None, tiles=1, halo=None,
                          steps_per_exchange=DEFAULT_STEPS_PER_EXCHANGE,
                          ponded_cells=int(np.count_nonzero(bands["ponded"] == 1)))


def _solve_tiled(job: WftJob) -> dict:
    """The dynamic solver tile by tile: for a surface larger than one tile."""
    surface, options = job.surface, job.options
    routing, min_slope, flagged = dynamic_routing(job)
    source = RasterSource(surface, mannings_n=job.mannings_n, rain_m_s=options.rain_m_s)
    lock = threading.Lock()
    wft_max = {"mm": float("-inf"), "ponded": 0}
    tags = _tags(job)
    log.info("dynamic: %s, tiles of %d cells", f"{options.duration_s} s from dry" if options.duration_s
             else "to steady state", options.tile_size)
    with contextlib.ExitStack() as stack:
        stack.callback(routing.close)
        stack.enter_context(gdal_cache(GDAL_CACHE_MB))
        writer = stack.enter_context(WindowWriter(job.out_path, surface.grid, job.band_names, nodata=job.nodata,
                                                  tile_size=options.tile_size, units=BAND_UNITS, tags=tags))
        depth_writer = None
        if job.depth_out is not None:
            depth_writer = stack.enter_context(WindowWriter(job.depth_out, surface.grid, ["water_depth_m"],
                                                            nodata=job.nodata, tile_size=options.tile_size,
                                                            units=BAND_UNITS, tags=tags))

        def write_tile(t: Tile, fields: dict):
            domain = fields["domain"]
            txd = job.texture_depth_mm(t.window, domain)
            pond = routing.read(t, ["ponded_depth_m"])["ponded_depth_m"]
            bands = _wft_bands(job, fields["depth_m"], fields["velocity_x_m_s"], fields["velocity_y_m_s"], txd, domain,
                               pond)
            writer.write(t.window, bands)
            if depth_writer is not None:
                depth_writer.write(t.window, {"water_depth_m": fields["depth_m"]})
            if domain.any():
                with lock:
                    wft_max["mm"] = max(wft_max["mm"], float(np.nanmax(bands["wft_mm"])))
                    wft_max["ponded"] += int(np.count_nonzero(bands["ponded"] == 1))

        res = run_local_inertial_tiled(source, dx_m=surface.dx_m, tile_size=options.tile_size,
                                       workers=options.workers, duration_s=options.duration_s,
                                       steady_tol=options.steady_tol, max_simulated_s=options.max_simulated_s,
                                       scratch_dir=job.scratch_dir, write_tile=write_tile,
                                       progress=solver_progress("dynamic (tiled)", job))
    return dynamic_report(res, job, cells=res.cells, min_slope=min_slope, flagged=flagged, wft_max_mm=wft_max["mm"],
                          tile_size=options.tile_size, tiles=res.tiles, halo=res.halo,
                          steps_per_exchange=res.steps_per_exchange, ponded_cells=wft_max["ponded"])


def solver_progress(label: str, job: WftJob) -> SolverProgress:
    """The progress callback of a dynamic run of *job* (a log line about every 10 s)."""
    options = job.options
    return SolverProgress(label, duration_s=options.duration_s, max_simulated_s=options.max_simulated_s,
                          steady_tol=options.steady_tol)


def _tags(job: WftJob) -> dict[str, str]:
    return {"solver": "dynamic", "intensity_mm_h": repr(job.options.intensity_mm_h)}


def _wft_bands(job: WftJob, depth_m, velocity_x_m_s, velocity_y_m_s, txd_mm, domain,
               ponded_depth_m) -> dict[str, np.ndarray]:
    """The bands of WFT.tif from the final depth (m) and velocity (m/s) of a window, its
    texture depth (mm) and the routing's ponded depth (m; pond cap ``ponded_min_mm``);
    NaN outside *domain*."""
    cap_mm = job.options.ponded_min_mm
    bands = {"wft_mm": film_mm(depth_m, txd_mm, domain, ponded_depth_m=ponded_depth_m, ponded_min_mm=cap_mm)}
    if job.options.velocity:
        bands["velocity_x_m_s"] = np.where(domain, velocity_x_m_s, np.nan)
        bands["velocity_y_m_s"] = np.where(domain, velocity_y_m_s, np.nan)
    bands.update(ponded_bands(ponded_depth_m, domain, cap_mm))
    return bands


def dynamic_report(res: LocalInertialResult, job: WftJob, *, cells: int, min_slope: float, flagged: int,
                   wft_max_mm: float, tile_size: int | None, tiles: int, **extra) -> dict:
    """REPORT.json fields of a dynamic run (untiled or tiled) from its result (docs/wft.md)."""
    report = {
        "solver": "dynamic",
        "cells": cells,
        "cell_size_m": job.surface.dx_m,
        "rain_rate_m3_s": res.rain_rate_m3_s,
        "outflow_rate_m3_s": res.outflow_rate_m3_s,
        "rain_volume_m3": res.rain_volume_m3,
        "outflow_volume_m3": res.outflow_volume_m3,
        "storage_m3": res.storage_m3,
        "volume_basis": "simulated from a dry start",
        "mass_balance_error": res.mass_balance_error,
        "steady_state": bool(res.steady_state),
        "simulated_s": res.simulated_s,
        "steps": res.steps,
        "cell_updates_per_s": res.steps * cells / res.stepping_wall_s if res.stepping_wall_s > 0 else None,
        "solver_wall_s": res.wall_s,
        "min_slope": min_slope,
        "min_slope_cells": flagged,
        "wft_max_mm": wft_max_mm,
        "tile_size": tile_size,
        "tiles": tiles,
        "workers": job.options.workers,
        "ponded_min_mm": job.options.ponded_min_mm,
        "max_simulated_s": job.options.max_simulated_s if job.options.duration_s is None else None,
        "steady_tol": job.options.steady_tol if job.options.duration_s is None else None,
    }
    if job.options.duration_s is None and not res.steady_state:
        report["steady_state_advice"] = not_steady_advice(max_simulated_s=job.options.max_simulated_s,
                                                          steady_tol=job.options.steady_tol)
        log.warning("dynamic: no steady state within %g s simulated; %s", res.simulated_s,
                    report["steady_state_advice"])
    report.update(extra)
    report["routing"] = None
    return report
