"""``hydrorisk route``: the rain-independent kinematic routing of a surface, once.

Fill with flat resolution, D∞ directions, specific contributing area, flow-path
length and mean slope (DESIGN §4.1), tiled with Dask and exactly equal to the
untiled answer.  ``hydrorisk wft --routing`` reuses the file for every rain class.
"""

from __future__ import annotations

import logging
import time

import click

from hydrorisk_gis.commands import options
from hydrorisk_gis.kernels.sheetflow import DEFAULT_MIN_SLOPE

log = logging.getLogger(__name__)


@click.command(name="route")
@click.argument("surface", type=click.Path(dir_okay=False))
@options.output("routing.tif to write (bands: filled_z_m, ponded_depth_m, sca_m, slope, flow_dir_rad, "
                "flowpath_length_m, flowpath_mean_slope, min_slope_flag).")
@options.domain_mask
@options.tile_size()
@options.workers
@click.option("--min-slope", type=float, default=DEFAULT_MIN_SLOPE, show_default=True,
              help="Lower bound of the slope (m/m); cells where it binds are flagged.")
def command(surface, output, mask, tile_size, workers, min_slope):
    """Route SURFACE (a GDAL raster in a projected CRS in metres) and write ROUTING.tif."""
    from hydrorisk_gis.io.atomic import check_writable
    from hydrorisk_gis.ops import wft as ops

    check_writable(output)
    start = time.perf_counter()
    surf = ops.open_surface(surface, mask_path=mask)
    routing = ops.compute_routing(surf, tile_size=tile_size, workers=workers, min_slope=min_slope)
    try:
        ops.write_routing(routing, output, workers=workers)
    finally:
        routing.close()
    click.echo(f"hydrorisk route: {routing.cells} cells, {routing.n_tiles} tiles of {tile_size}, "
               f"{routing.min_slope_cells} at min slope, {time.perf_counter() - start:.2f} s -> {output}", err=True)
