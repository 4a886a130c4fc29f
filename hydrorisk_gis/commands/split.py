"""``hydrorisk split``: cut a road network into parts (the plan), or write one part's network."""

from __future__ import annotations

import time

import click

from hydrorisk_gis.commands import options


@click.command(name="split")
@click.argument("network", type=click.Path(dir_okay=False))
@options.output("The plan (JSON: parts, their features, lengths and bounds) or, with --part, the part's "
                "network GeoPackage.")
@options.crs("--grid-crs", required=True, help="Working CRS (projected, metres) in which lengths and buffers are measured.")
@click.option("--layer", default=None, help="Layer of the network file (default: its first).")
@click.option("--max-km", type=options.POSITIVE, default=None, help="Largest part, km of centreline.")
@click.option("--attribute", default=None, help="Column whose values name the parts (county, district, route).")
@click.option("--aoi", type=click.Path(dir_okay=False), default=None, help="Polygon layer: one part per polygon.")
@click.option("--aoi-layer", default=None, help="Layer of the AOI file.")
@click.option("--aoi-name-field", default=None, help="Column of the AOI polygons that names the parts.")
@click.option("--buffer-m", type=options.NON_NEGATIVE, default=50.0, show_default=True,
              help="Other parts' centrelines kept within this distance of a part's own (m).")
@click.option("--road-column", default=None, help="The network's road id column (route order for --max-km).")
@click.option("--station-column", default=None, help="The network's begin-station column (route order).")
@click.option("--from-plan", type=click.Path(dir_okay=False), default=None,
              help="A plan written by this command: write the network of --part from it.")
@click.option("--part", default=None, help="With --from-plan: the part whose network to write.")
def command(network, output, grid_crs, layer, max_km, attribute, aoi, aoi_layer, aoi_name_field, buffer_m,
            road_column, station_column, from_plan, part):
    """Cut NETWORK into parts (docs/workflow.md, "Statewide"): write the plan to OUTPUT, or
    with --from-plan PLAN --part NAME the part's own features plus the other parts' pieces
    within its buffer (column hr_part names each row's owner) to OUTPUT.
    """
    from hydrorisk_gis.errors import ConfigError
    from hydrorisk_gis.io.atomic import atomic_output, check_writable, read_json, write_json
    from hydrorisk_gis.ops import parts as ops_parts

    t0 = time.perf_counter()
    check_writable(output)
    if from_plan is not None:
        if not part:
            raise ConfigError("hydrorisk split: --from-plan needs --part NAME (one of the plan's parts)")
        plan = read_json(from_plan, "split plan")
        frame = ops_parts.read_lines(network, working_crs=grid_crs, layer=layer)
        piece = ops_parts.part_network(frame, ops_parts.parts_from_plan(plan), part, buffer_m=plan["buffer_m"])
        import pyogrio

        with atomic_output(output, suffix=".gpkg") as tmp:
            pyogrio.write_dataframe(piece, tmp, layer="network", driver="GPKG")
        own = int((piece[ops_parts.OWNER_COLUMN] == part).sum())
        click.echo(f"split: part {part}: {own} own feature(s), {len(piece) - own} piece(s) of other parts within "
                   f"{plan['buffer_m']:g} m; {time.perf_counter() - t0:.2f} s -> {output}", err=True)
        return
    split = {"max_km": max_km, "attribute": attribute, "aoi": aoi, "aoi_layer": aoi_layer,
             "aoi_name_field": aoi_name_field, "buffer_m": buffer_m}
    plan = ops_parts.plan_from_config(network, split=split, working_crs=grid_crs, layer=layer,
                                      road_column=road_column, station_column=station_column)
    write_json(output, plan)
    lengths = ", ".join(f"{p['name']} {p['length_m'] / 1000:.3f} km" for p in plan["parts"])
    click.echo(f"split: {len(plan['parts'])} part(s) by {plan['method']} ({lengths}); "
               f"{time.perf_counter() - t0:.2f} s -> {output}", err=True)
