"""``hydrorisk rain-classes``: P(W|S) per cell from rainfall-frequency rasters."""

from __future__ import annotations

import sys
import time

import click

from hydrorisk_gis.commands import options


@click.command(name="rain-classes")
@click.argument("rasters", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--like", "like", required=True, type=click.Path(dir_okay=False),
              help="Raster on the working grid (e.g. work/surface.tif); the output takes its grid, and only the "
                   "cells where its band 1 has a value (the road footprint) are computed, the others are nodata.")
@click.option("--class", "class_specs", multiple=True, required=True, metavar="NAME:LOWER:UPPER[:REP]",
              help="Rain class in mm/h, lowest first; UPPER 'inf' for the top class (then REP is required). "
                   "REP (representative intensity) defaults to UPPER.")
@click.option("--wet-hours", type=str, default=None, metavar="HOURS|RASTER",
              help="Hours of rain per year, H(0+) (e.g. 700), or a raster of them in any CRS.")
@click.option("--annual-rainfall-mm", "annual_rainfall", type=str, default=None, metavar="MM|RASTER",
              help="Annual rainfall (mm/yr; e.g. a NOAA 1991-2020 climate normal), or a raster of it in any CRS: "
                   "the hours at each intensity are fitted to add up to it. Required with RASTERS.")
@click.option("--hours-table", "hours_table", multiple=True, metavar="NAME=HOURS",
              help="Instead of rasters: hours of rain per year in each class (uniform in space).")
@click.option("--format", "fmt", type=click.Choice(["auto", "noaa_asc", "geotiff", "multiband"]), default="auto",
              show_default=True, help="How to read RASTERS (auto: NOAA names -> noaa_asc).")
@click.option("--recurrence-years", "recurrence", type=str, default=None,
              help="Comma-separated T (years) per file or band (GeoTIFF sources; NOAA names carry T).")
@click.option("--duration-min", "duration", type=str, default="auto", show_default=True, metavar="auto|MIN",
              help="Duration of the values used. NOAA sets may hold several durations (se{T}yr{DD}ma.asc): 'auto' "
                   "takes the one nearest the pavement's time of concentration (needs --routing), a number forces "
                   "one. GeoTIFF sources need the number.")
@click.option("--routing", type=click.Path(dir_okay=False), default=None,
              help="routing.tif of 'hydrorisk route' (flow-path length and mean slope): the pavement's kinematic-wave "
                   "time of concentration chooses the duration.")
@click.option("--mannings-n", "mannings_n", type=str, default="0.015", show_default=True, metavar="N|RASTER",
              help="Manning's n for the time of concentration: a number or a raster on the working grid "
                   "(work/mannings_n.tif).")
@click.option("--mask", type=click.Path(dir_okay=False), default=None,
              help="Pavement mask on the working grid: the cells whose time of concentration counts.")
@click.option("--tc-percentile", type=float, default=90.0, show_default=True,
              help="Percentile of the pavement cells' time of concentration compared with the durations.")
@click.option("--tc-recurrence-years", type=float, default=2.0, show_default=True,
              help="Recurrence interval (years) of the intensity the time of concentration is evaluated at.")
@click.option("--quantity", type=click.Choice(["depth", "intensity"]), default="depth", show_default=True,
              help="The rasters hold depth over the duration (mm, in, ...) or average intensity (mm/h, in/h).")
@click.option("--units", type=str, default=None, help="Depth (mm, in, in/1000, cm) or intensity (mm/h, in/h) unit.")
@click.option("--series", type=click.Choice(["pds", "ams"]), default=None,
              help="Partial-duration or annual-maximum series (NOAA: from the name; else pds).")
@options.crs("--source-crs",
             help="CRS for rasters without one (NOAA .asc without .prj: EPSG:4269, NAD83 geographic).")
@options.output("rain_classes.tif")
@options.json_summary("rain_classes.json")
@options.block_rows(512)
@options.workers
@options.scheduler
@options.memory_limit
def command(rasters, like, class_specs, wet_hours, annual_rainfall, hours_table, fmt, recurrence, duration, routing,
            mannings_n, mask, tc_percentile, tc_recurrence_years, quantity, units, series, source_crs, output,
            json_path, block_rows, workers, scheduler, memory_limit):
    """Probabilities of the dry class and each rain class per cell, P(W|S).

    RASTERS: rainfall-frequency rasters of several recurrence intervals — NOAA Atlas
    14 .asc grids as published (one or more durations), a GeoTIFF per interval, or one
    multi-band file — in any CRS. Below the most frequent tabulated event the hours
    per year at each intensity are fitted to the wet hours and the annual rainfall
    (DESIGN §7.1). Writes OUTPUT (bands p_dry, p_<class>) on the grid of --like, on
    the cells where --like has a value (NaN elsewhere), and a JSON summary over those
    cells (the road's climate): hours and rain per class, the annual rainfall they add
    up to, the duration used and why, and the assumptions.
    """
    from hydrorisk_gis.ops.rain import run_rain_classes

    t0 = time.perf_counter()
    summary = run_rain_classes(rasters=rasters, like=like, class_specs=class_specs, output=output, json_path=json_path,
                               wet_hours=wet_hours, annual_rainfall_mm=annual_rainfall, hours_table=hours_table,
                               fmt=fmt, recurrence=recurrence, duration=duration, routing=routing,
                               mannings_n=mannings_n, mask=mask, tc_percentile=tc_percentile,
                               tc_recurrence_years=tc_recurrence_years, quantity=quantity, units=units, series=series,
                               source_crs=source_crs, block_rows=block_rows, workers=workers, scheduler=scheduler,
                               memory_limit=memory_limit)
    means = ", ".join(f"{c['name']} {c['hours_per_year']:.3g} h" for c in summary["classes"])
    extra = ""
    if summary["method"] == "frequency":
        extra = (f"; {summary['duration_min']:g}-min rasters, rain {summary['implied_annual_rainfall_mm']:.0f} of "
                 f"{summary['annual_rainfall_mm']:.0f} mm/yr")
    click.echo(f"rain-classes: {summary['cells']} cells ({summary['footprint_cells']} computed: the footprint of "
               f"--like), p_dry {summary['dry']['mean_probability']:.4f}, {means}"
               f"{extra}; {time.perf_counter() - t0:.1f} s -> {output}", err=True)
    sys.stderr.flush()
