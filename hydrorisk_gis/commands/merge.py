"""``hydrorisk merge``: the parts of a split run as one risk GeoPackage, tables and raster mosaics."""

from __future__ import annotations

import click

from hydrorisk_gis.commands import options


@click.command(name="merge")
@click.argument("region_dir", type=click.Path(file_okay=False))
@click.option("--plan", "plan_path", required=True, type=click.Path(dir_okay=False),
              help="The split plan (results/<region>/parts.json, hydrorisk split).")
@options.output("The merged risk GeoPackage (results/<region>/risk.gpkg).")
@click.option("--rasters-dir", default=None, type=click.Path(file_okay=False),
              help="Folder of the mosaics <name>.vrt (default rasters/ beside OUTPUT).")
@click.option("--tables-dir", default=None, type=click.Path(file_okay=False),
              help="Folder of segments.csv and hotspots.csv (default tables/ beside OUTPUT).")
@click.option("--rank-by", default="hr_film_p95", show_default=True, help="Segment column ranked (package.rank_by).")
@click.option("--hotspot-on", type=click.Choice(["film", "total"]), default="film", show_default=True,
              help="The part of H_R the hotspots are built and ranked on (package.hotspot_on).")
@click.option("--units", type=click.Choice(["si", "us"]), default="si", show_default=True,
              help="Units of the agency tables (package.units).")
@click.option("--gpkg-raster-max-cells", type=options.COUNT, default=100_000_000, show_default=True,
              help="Largest region grid (cells) whose rasters the GeoPackage stores as raster tables.")
@options.region
def command(region_dir, plan_path, output, rasters_dir, tables_dir, rank_by, hotspot_on, units,
            gpkg_raster_max_cells, region):
    """Merge REGION_DIR/parts/<part>/ (each packaged) into OUTPUT: segments and hotspots each
    part owns, ranked network-wide, a hotspot cut by a part border once; rasters/<name>.vrt
    mosaics of the parts' owned cells (docs/workflow.md, "Statewide").
    """
    from hydrorisk_gis.io.atomic import check_writable, read_json
    from hydrorisk_gis.ops.merge import merge_parts

    check_writable(output)
    plan = read_json(plan_path, "split plan")
    summary = merge_parts(region_dir, plan=plan, output=output, rasters_dir=rasters_dir, tables_dir=tables_dir,
                          rank_by=rank_by, hotspot_on=hotspot_on, units=units,
                          gpkg_raster_max_cells=gpkg_raster_max_cells, region=region)
    click.echo(f"merge: {summary['parts']} parts -> {summary['segments']} segments, {summary['hotspots']} hotspots, "
               f"{len(summary['rasters'])} mosaics ({summary['region_cells']} cells, {summary['gpkg_rasters']} raster "
               f"tables); {summary['seconds']:.1f} s -> {output}", err=True)
