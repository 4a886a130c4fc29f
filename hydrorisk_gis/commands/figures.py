"""``hydrorisk figures``: the report of a run (figures, hotspot table, run parameters, HTML map).

The figures are built by :mod:`hydrorisk_gis.report` (:func:`~hydrorisk_gis.report.build.build_report`,
which lists the files); this command parses the options and calls it.
"""

from __future__ import annotations

import click

from hydrorisk_gis.commands import options


@click.command(name="figures")
@click.option("--work", "work", required=True, type=click.Path(file_okay=False),
              help="Work folder (risk.tif, potential.tif, rain_classes.tif/.json, wft/, fleet.json, worst_cells.json).")
@click.option("--gpkg", required=True, type=click.Path(dir_okay=False),
              help="risk.gpkg written by `hydrorisk package`.")
@click.option("-o", "--outdir", required=True, type=click.Path(file_okay=False), help="Report folder.")
@click.option("--worst-cells", type=click.Path(dir_okay=False), default=None,
              help="Worst-cell JSON for Fig. 5 (default: WORK/worst_cells.json).")
@click.option("--map-max-cells", type=options.Number(int, low=1024, what="cells", example="1048576"),
              default=1_048_576, show_default=True,
              help="Whole-grid map panels with more cells are drawn from pooled blocks (block maximum).")
@click.option("--map-max-segments", type=options.Number(int, low=1, what="segments", example="20000"),
              default=20_000, show_default=True, help="The HTML map keeps this many best-ranked segments at most.")
@click.option("--region", default="", help="Region name for the HTML map's title.")
def command(work, gpkg, outdir, worst_cells, map_max_cells, map_max_segments, region):
    """Draw the report figures (H_P vs PM, WFT map with flow vectors, PE/PM at the worst
    cells, risk map with the film part, H_R split by mechanism, ranked hotspots) and
    write hotspots.csv, run_parameters.csv and the interactive map.html."""
    import matplotlib

    matplotlib.use("Agg")
    from hydrorisk_gis.io.atomic import ensure_writable_dir
    from hydrorisk_gis.report.build import build_report

    ensure_writable_dir(outdir, what="report folder (-o)")
    summary = build_report(work, gpkg=gpkg, outdir=outdir, worst_cells=worst_cells, map_max_cells=map_max_cells,
                           map_max_segments=map_max_segments, region=region)
    click.echo(f"figures: {len(summary['files'])} files, {summary['hotspots']} hotspots, units {summary['units']}"
               f"{', maps pooled' if summary['decimated'] else ''}; {summary['seconds']:.1f} s -> "
               f"{summary['outdir']}", err=True)
