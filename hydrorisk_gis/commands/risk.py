"""``hydrorisk risk``: hydroplaning risk H_R per cell (Eq. 14)."""

from __future__ import annotations

import time

import click

from hydrorisk_gis.commands import options


@click.command(name="risk")
@click.option("--potential", required=True, type=click.Path(dir_okay=False), help="potential.tif from `hydrorisk potential`.")
@click.option("--rain-classes", "rain_classes", required=True, type=click.Path(dir_okay=False),
              help="rain_classes.tif (p_dry, p_<class>) from `hydrorisk rain-classes`.")
@click.option("--primary", type=str, default=None, help="Scenario of the hydroplaning_risk band (default: the first).")
@click.option("--worst-cells", type=options.COUNT, default=5, show_default=True,
              help="How many worst cells to describe in the JSON (envelope inputs, seed Fig. 5), >= 0.")
@click.option("--rank-worst-by", type=click.Choice(["film", "total"]), default="film", show_default=True,
              help="Rank the worst cells by the film (hydroplaning) part of H_R or by the total.")
@options.output("risk.tif")
@options.json_summary("risk.json")
@click.option("--worst-cells-json", "worst_json", type=click.Path(dir_okay=False), default=None,
              help="Also write the worst cells in the report's PE/PM form (work/worst_cells.json).")
@options.block_rows(256)
@options.workers
@options.tile_cols
@options.scheduler
@options.memory_limit
@click.option("--operating", type=click.Path(dir_okay=False), default=None,
              help="operating.tif that potential.tif was computed from (checked against its record; the worst cells "
                   "are recomputed from it).")
@click.option("--surface", type=click.Path(dir_okay=False), default=None,
              help="surface.tif that potential.tif was computed from (checked against its record).")
@click.option("--mpd", type=click.Path(dir_okay=False), default=None,
              help="mpd_mm.tif that potential.tif was computed from (checked against its record).")
@click.option("--wft", "wft", multiple=True, nargs=2, type=(str, click.Path(dir_okay=False)), metavar="NAME PATH",
              help="WFT raster of each rain class that potential.tif was computed from (checked against its record).")
def command(potential, rain_classes, primary, worst_cells, rank_worst_by, output, json_path, worst_json, block_rows,
            workers, tile_cols, scheduler, memory_limit, operating, surface, mpd, wft):
    """H_R = sum over vehicles and WFT classes of H_P * P(V) * P(W|S), per cell and scenario.

    Writes OUTPUT with bands hydroplaning_risk (primary scenario) and its parts
    hydroplaning_risk_dry, hydroplaning_risk_wet_grip, hydroplaning_risk_film (they
    add up to it), hydroplaning_risk_<scenario>, hydroplaning_risk_film_<scenario>,
    min_pm_g, dominant_rain_class (0 = dry), dominant_vehicle_class (fleet order),
    dominant_mechanism (0 dry, 1 wet grip, 2 film), grade, cross_slope; and a JSON
    with the class names, the fleet's alpha and beta, statistics per scenario and
    mechanism, and the worst cells.
    """
    from hydrorisk_gis.ops.blocks import MIN_TILE_CELLS, parse_scheduler
    from hydrorisk_gis.ops.potential import read_potential_inputs
    from hydrorisk_gis.ops.risk import check_recorded_inputs, risk_raster

    t0 = time.perf_counter()
    from hydrorisk_gis.io.atomic import check_writable

    check_writable(output, json_path, worst_json)
    runner = parse_scheduler(scheduler, workers=workers, memory_limit=memory_limit)
    inputs = read_potential_inputs(potential)
    check_recorded_inputs(inputs, potential=potential, operating=operating, surface=surface, mpd=mpd,
                          wft=dict(wft) if wft else None)
    summary = risk_raster(output, json_path, potential=potential, rain_classes=rain_classes, inputs=inputs,
                          primary=primary, worst_cells=worst_cells, block_rows=block_rows, worst_json_path=worst_json,
                          rank_worst_by=rank_worst_by, tile_cols=tile_cols, scheduler=runner,
                          min_tile_cells=MIN_TILE_CELLS)
    p = summary["primary_scenario"]
    hr = summary["hydroplaning_risk"][p]
    click.echo(f"risk: {summary['cells']} pavement cells, H_R ({p}) mean {hr['mean']:.3g} (film {hr['mean_film']:.3g}, "
               f"wet grip {hr['mean_wet_grip']:.3g}, dry {hr['mean_dry']:.3g}) max {hr['max']:.3g}; "
               f"{time.perf_counter() - t0:.1f} s -> {output}", err=True)
