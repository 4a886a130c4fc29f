"""``hydrorisk demo-rainfall-bounds``: stand-in NOAA bound grids for the demo's uncertainty run."""

from __future__ import annotations

import click


@click.command(name="demo-rainfall-bounds")
@click.argument("grids", nargs=-1, required=True, type=click.Path(dir_okay=False, exists=True))
@click.option("--bound", type=float, default=0.2, show_default=True,
              help="Relative half-width: upper = mean x (1 + bound), lower = mean x (1 - bound).")
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False), help="Folder of the u/l grids.")
def command(grids, bound, outdir):
    """Write {region}{T}yr{DD}mu.asc / ml.asc beside the mean grids GRIDS (a stated assumption, not NOAA's)."""
    from hydrorisk_gis.ops.uncertainty import write_scaled_bound_grids

    written = write_scaled_bound_grids(grids, outdir, bound=bound)
    click.echo(f"demo-rainfall-bounds: {len(written)} grids (x {1 + bound:g} and x {1 - bound:g}) -> {outdir}", err=True)
