"""``hydrorisk rain-classes``: P(W|S) per cell from rainfall-frequency rasters."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click

from hydrorisk_gis.commands import options


@click.command(name="rain-classes")
@click.argument("rasters", nargs=-1, type=click.Path(dir_okay=False))
@click.option("--like", "like", required=True, type=click.Path(dir_okay=False),
              help="Raster on the working grid (e.g. work/surface.tif); the output takes its grid.")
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
    (DESIGN §7.1). Writes OUTPUT (bands p_dry, p_<class>) on the grid of --like and a
    JSON summary: hours and rain per class, the annual rainfall they add up to, the
    duration used and why, and the assumptions.
    """
    from hydrorisk_gis.errors import InvalidArgumentError
    from hydrorisk_gis.io.atomic import check_writable
    from hydrorisk_gis.io.noaa import NOAA_NAME, group_by_duration, read_frequency_set
    from hydrorisk_gis.io.rasters import read_grid_spec, require_projected_metres
    from hydrorisk_gis.ops.blocks import parse_scheduler
    from hydrorisk_gis.ops.rain import (ClimateValue, parse_class, pavement_tc_factor, rain_classes_raster,
                                        select_duration, site_intensity_mm_h)

    t0 = time.perf_counter()
    check_writable(output, json_path)
    runner = parse_scheduler(scheduler, workers=workers, memory_limit=memory_limit)
    grid = read_grid_spec(like, what="working-grid raster (--like)")
    require_projected_metres(grid.crs, where=f"working-grid raster '{like}'")
    classes = [parse_class(s) for s in class_specs]
    hours = None
    grids = meta = selection = None
    annual = None if annual_rainfall is None else ClimateValue(annual_rainfall, option="--annual-rainfall-mm")
    if hours_table:
        hours = {}
        for item in hours_table:
            name, _, value = item.partition("=")
            try:
                hours[name] = float(value)
            except ValueError:
                raise InvalidArgumentError(f"--hours-table '{item}' must be NAME=HOURS, e.g. light=600") from None
    else:
        if not rasters:
            raise InvalidArgumentError("give rainfall-frequency RASTERS or --hours-table")
        if wet_hours is None:
            raise InvalidArgumentError("--wet-hours is required with rainfall-frequency rasters (e.g. 700 h/yr)")
        if annual is None:
            raise InvalidArgumentError("--annual-rainfall-mm is required with rainfall-frequency rasters: the site's "
                                       "annual rainfall in mm/yr (e.g. a NOAA 1991-2020 climate normal) or a raster")
        ClimateValue(wet_hours, option="--wet-hours")  # a bad value or path fails before any file is read
        ts = None
        if recurrence:
            try:
                ts = [float(v) for v in recurrence.split(",")]
            except ValueError:
                raise InvalidArgumentError(f"--recurrence-years '{recurrence}' must be comma-separated numbers") from None
        if duration != "auto":
            try:
                float(duration)
            except ValueError:
                raise InvalidArgumentError(f"--duration-min must be 'auto' or minutes (e.g. 5), got '{duration}'") from None
        tc = None
        if routing is not None:
            tc = pavement_tc_factor(routing, grid=grid, mannings_n=mannings_n, mask_path=mask,
                                    percentile=tc_percentile)
        noaa = fmt in ("auto", "noaa_asc") and all(NOAA_NAME.match(Path(p).name) for p in rasters)
        if noaa or fmt == "noaa_asc":
            groups = group_by_duration(list(rasters))
            chosen, selection = select_duration(groups, mode=duration, grid=grid, tc=tc,
                                                recurrence_years=tc_recurrence_years, crs=source_crs)
            grids, meta = read_frequency_set(groups[chosen], fmt=fmt, recurrence_years=ts, duration_min=chosen,
                                             quantity=quantity, units=units, crs=source_crs, series=series)
        else:
            grids, meta = read_frequency_set(list(rasters), fmt=fmt, recurrence_years=ts,
                                             duration_min=None if duration == "auto" else float(duration),
                                             quantity=quantity, units=units, crs=source_crs, series=series)
            selection = {"mode": "fixed", "duration_min": meta["duration_min"],
                         "durations_available_min": [meta["duration_min"]],
                         "reason": f"the duration of the {fmt} rasters given (--duration-min {meta['duration_min']:g})"}
            if tc is not None:
                match = [g for g in grids if abs(g.recurrence_years - tc_recurrence_years) < 1e-9]
                if match:
                    intensity = site_intensity_mm_h(match[0], grid)
                    selection.update(tc_statistic=f"p{tc['percentile']:g} of the pavement cells' kinematic-wave t_c",
                                     tc=tc, tc_recurrence_years=tc_recurrence_years,
                                     candidates=[{"duration_min": meta["duration_min"], "intensity_mm_h": intensity,
                                                  "tc_min": tc["factor_min"] * intensity ** -0.4}])
    summary = rain_classes_raster(output, json_path, grid=grid, classes=classes, grids=grids, source_meta=meta,
                                  wet_hours=wet_hours, annual_rainfall_mm=annual, hours_per_year=hours,
                                  duration_selection=selection, block_rows=block_rows, scheduler=runner)
    means = ", ".join(f"{c['name']} {c['hours_per_year']:.3g} h" for c in summary["classes"])
    extra = ""
    if summary["method"] == "frequency":
        extra = (f"; {summary['duration_min']:g}-min rasters, rain {summary['implied_annual_rainfall_mm']:.0f} of "
                 f"{summary['annual_rainfall_mm']:.0f} mm/yr")
    click.echo(f"rain-classes: {summary['cells']} cells, p_dry {summary['dry']['mean_probability']:.4f}, {means}"
               f"{extra}; {time.perf_counter() - t0:.1f} s -> {output}", err=True)
    sys.stderr.flush()
