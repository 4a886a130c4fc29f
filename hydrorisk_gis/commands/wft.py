"""``hydrorisk wft``: water film thickness on a gridded surface for one rain intensity.

Solvers (docs/wft.md): ``kinematic`` (steady D∞ sheet flow, default), ``dynamic``
(local-inertial shallow water), and the empirical ``gallaway``, ``rrl``, ``pavdrn``
on the 2-D flow paths; ``hybrid`` (kinematic, then dynamic in hot-spot windows).
"""

from __future__ import annotations

import logging
import time

import click

from hydrorisk_gis.commands import options
from hydrorisk_gis.ops.wft.options import (DEFAULT_HYBRID_MAX_WINDOW_CELLS, DEFAULT_HYBRID_PAD_M,
                                           DEFAULT_HYBRID_WFT_MM, DEFAULT_MANNINGS_N, DEFAULT_MAX_SIMULATED_S,
                                           DEFAULT_PONDED_MIN_MM, DEFAULT_STEADY_TOL, SOLVERS)

log = logging.getLogger(__name__)


@click.command(name="wft")
@click.argument("surface", type=click.Path(dir_okay=False))
@options.output("WFT.tif to write: band 1 wft_mm (mm above the texture), then velocity_x_m_s, velocity_y_m_s "
                "(--velocity), ponded_depth_mm and ponded; same grid and nodata as SURFACE.")
@click.option("--intensity", "intensity_mm_h", required=True, type=float, help="Rain intensity (mm/h), > 0.")
@click.option("--solver", type=click.Choice(SOLVERS), default="kinematic", show_default=True,
              help="Water film solver (docs/wft.md).")
@click.option("--mannings-n", "mannings_n", default=str(DEFAULT_MANNINGS_N), show_default=True,
              help="Manning's roughness n (s/m^(1/3)): a number or a raster on the SURFACE grid "
                   "(default: dense-graded asphalt, FDOT hydroplaning guidance 2014; "
                   "`hydrorisk mannings-n` writes one per surface type).")
@click.option("--mpd-mm", "mpd_mm", default=None,
              help="Mean profile depth (mm): a number or a raster; TXD = 0.2 + 0.8 MPD is subtracted "
                   "(default: none, WFT = total depth).")
@options.domain_mask
@click.option("--routing", "routing", type=click.Path(dir_okay=False), default=None,
              help="routing.tif from 'hydrorisk route' (reused for every rain class).")
@click.option("--duration-s", type=float, default=None,
              help="Dynamic: run this long from a dry start (default: until steady). Steady solvers: "
                   "the duration the report's volumes refer to (default 3600 s).")
@options.tile_size()
@options.workers
@click.option("--min-slope", type=float, default=None,
              help="Lower bound of the slope (m/m), default 0.001 or the routing's bound.")
@click.option("--depth-out", type=click.Path(dir_okay=False), default=None,
              help="Also write the water depth above the bed (m).")
@click.option("--velocity", is_flag=True, default=False,
              help="Add bands velocity_x_m_s, velocity_y_m_s (east, north) to WFT.tif.")
@click.option("--laminar", is_flag=True, default=False, help="Kinematic: laminar instead of Manning depth.")
@click.option("--hybrid-wft-mm", type=float, default=DEFAULT_HYBRID_WFT_MM, show_default=True,
              help="Hybrid: kinematic WFT (mm) above which a cell gets a dynamic window.")
@click.option("--hybrid-pad-m", type=float, default=DEFAULT_HYBRID_PAD_M, show_default=True,
              help="Hybrid: padding (m) of each dynamic window beyond its hot cells (>= 1.5 m).")
@click.option("--hybrid-max-window-cells", type=options.Number(int, low=1, what="cells", example="40000"),
              default=DEFAULT_HYBRID_MAX_WINDOW_CELLS, show_default=True,
              help="Hybrid: most cells (padding included) of one dynamic window; a larger one is split.")
@click.option("--max-simulated-s", type=options.POSITIVE, default=DEFAULT_MAX_SIMULATED_S, show_default=True,
              help="Dynamic, hybrid: cap (s) on the simulated time of a run to steady state.")
@click.option("--steady-tol", type=options.Number(float, low=0.0, low_open=True, high=1.0, high_open=True,
                                                 example="0.001"),
              default=DEFAULT_STEADY_TOL, show_default=True,
              help="Dynamic, hybrid: steady when |outflow - rain| / rain stays below this.")
@click.option("--ponded-min-mm", type=options.NON_NEGATIVE, default=DEFAULT_PONDED_MIN_MM, show_default=True,
              help="Depth (mm) of a filled depression from which it is a pond: band 'ponded' = 1 there, and the "
                   "film counts the pond up to this depth only (its whole depth is band 'ponded_depth_mm'; "
                   "docs/wft.md, Ponds).")
@click.option("--report", "report", type=click.Path(dir_okay=False), default=None, help="REPORT.json to write.")
def command(surface, output, intensity_mm_h, solver, mannings_n, mpd_mm, mask, routing, duration_s, tile_size,
            workers, min_slope, depth_out, velocity, laminar, hybrid_wft_mm, hybrid_pad_m, hybrid_max_window_cells,
            max_simulated_s, steady_tol, ponded_min_mm, report):
    """Water film thickness on SURFACE (a GDAL raster in a projected CRS in metres) for one intensity."""
    from hydrorisk_gis.io.atomic import atomic_output, check_writable
    from hydrorisk_gis.ops import wft as ops

    check_writable(output, depth_out, report)
    start = time.perf_counter()
    options = ops.WftOptions(intensity_mm_h=intensity_mm_h, solver=solver, mannings_n=mannings_n, mpd_mm=mpd_mm,
                             duration_s=duration_s, tile_size=tile_size, workers=workers, min_slope=min_slope,
                             velocity=velocity, regime="laminar" if laminar else "manning",
                             hybrid_wft_mm=hybrid_wft_mm, hybrid_pad_m=hybrid_pad_m,
                             hybrid_max_window_cells=hybrid_max_window_cells, max_simulated_s=max_simulated_s,
                             steady_tol=steady_tol, ponded_min_mm=ponded_min_mm)
    if report is not None:
        # the report is written only when the rasters are: one failure, no output at all
        with atomic_output(report) as tmp_report:
            result = ops.compute_wft(surface, output, options, mask_path=mask, routing_path=routing,
                                     depth_out=depth_out)
            ops.write_report(result, tmp_report)
    else:
        result = ops.compute_wft(surface, output, options, mask_path=mask, routing_path=routing,
                                 depth_out=depth_out)
    click.echo(f"hydrorisk wft: {solver}, {result['cells']} cells, {result['tiles']} tile(s), "
               f"max {result['wft_max_mm']:.2f} mm, mass balance {result['mass_balance_error']:.2e}, "
               f"{time.perf_counter() - start:.2f} s -> {output}", err=True)
