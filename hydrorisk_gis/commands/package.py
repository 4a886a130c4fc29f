"""``hydrorisk package``: the styled risk GeoPackage, Cloud-Optimized GeoTIFFs, agency tables.

A thin call of :func:`hydrorisk_gis.ops.package.build_package` (what it reads and
writes is described there and in docs/outputs.md).
"""

from __future__ import annotations

import click

from hydrorisk_gis.commands import options

#: Segment columns --rank-by accepts (kept in step with hydrorisk_gis.ops.aggregate.RANK_FIELDS by a test;
#: listed here so that the CLI does not import numpy and pandas at start-up).
_RANK_FIELDS = ("hr_film_p95", "hr_film_max", "hr_film_mean", "film_exposures_per_year",
                "hr_cell_p95", "hr_max", "hr_mean", "exposures_per_year")

#: Default hotspot threshold (probability per pass, either part): one pass in a hundred.  Kept
#: equal to hydrorisk_gis.ops.aggregate.DEFAULT_HOTSPOT_THRESHOLD by a test (not imported, as above).
_HOTSPOT_THRESHOLD = 0.01

#: Unit systems of the agency tables (hydrorisk_gis.ops.agency_tables.UNIT_SYSTEMS, kept in step by a test).
_UNIT_SYSTEMS = ("si", "us")


def __getattr__(name):
    """The package stage's helpers, formerly defined here (``risk_tags``, ``part_band``, …): from ops.package."""
    if name in ("build_package", "risk_tags", "part_band", "require_risk_parts", "classify_risk_bands",
                "effective_hotspot_threshold", "class_names", "package_versions"):
        from hydrorisk_gis.ops import package

        return getattr(package, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@click.command(name="package")
@click.option("--work", "work", required=True, type=click.Path(file_okay=False),
              help="Work folder with risk.tif, wft/, operating.tif, segments.gpkg, rain_classes.json, fleet.json.")
@options.output("risk.gpkg to write.")
@click.option("--rasters-dir", type=click.Path(file_okay=False), default=None,
              help="Folder of the Cloud-Optimized GeoTIFFs + .qml (default: rasters/ beside the output).")
@click.option("--tables-dir", type=click.Path(file_okay=False), default=None,
              help="Folder of segments.csv and hotspots.csv (default: tables/ beside the output).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), multiple=True,
              help="Workflow config file, stored in run_metadata (repeat for --configfile overrides).")
@click.option("--hotspot-threshold", type=float, default=_HOTSPOT_THRESHOLD, show_default=True,
              help="Value of the part chosen by --hotspot-on (probability per pass) at or above which a cell "
                   "belongs to a hotspot (the same default for film and total: one pass in a hundred).")
@click.option("--hotspot-on", type=click.Choice(["film", "total"]), default="film", show_default=True,
              help="Build and rank the hotspots on the film part of H_R (hydroplaning proper) or on the total.")
@click.option("--hotspot-min-area-m2", type=float, default=0.5, show_default=True,
              help="Smallest hotspot kept (m²).")
@click.option("--hotspot-quantile", type=float, default=None,
              help="Raise the threshold to this quantile of the chosen part over the pavement (e.g. 0.95: the worst "
                   "5 %).")
@click.option("--rank-by", type=click.Choice(list(_RANK_FIELDS)), default="hr_film_p95", show_default=True,
              help="Segment column the rank is taken from.")
@click.option("--units", type=click.Choice(list(_UNIT_SYSTEMS)), default="si", show_default=True,
              help="Units of segments.csv / hotspots.csv and the GeoPackage's segments_table / hotspots_table: "
                   "si (m, m², mm, km/h) or us (ft, ft², in, mph); mileposts stay in the network's own unit.")
@click.option("--project-name", default="risk", show_default=True, help="Name of the QGIS project in the GeoPackage.")
@options.region
@click.option("--timestamp", default=None,
              help="Time stamped in the GeoPackage (last_change, style and project times, created_utc): ISO 8601 UTC "
                   "such as 2024-03-12T00:00:00Z, or @<seconds>. Default: $SOURCE_DATE_EPOCH, else the newest input "
                   "file, so the same inputs give the same file contents.")
def command(work, output, rasters_dir, tables_dir, config_path, hotspot_threshold, hotspot_on, hotspot_min_area_m2,
            hotspot_quantile, rank_by, units, project_name, region, timestamp):
    """Write the styled risk GeoPackage (segments, hotspots, agency tables, raster tables with
    overviews, run_metadata, layer_styles, stored QGIS project), Cloud-Optimized GeoTIFFs with
    .qml sidecars, and segments.csv / hotspots.csv keyed by road, lane and milepost."""
    from hydrorisk_gis.io.atomic import check_writable, ensure_writable_dir
    from hydrorisk_gis.ops.package import build_package

    check_writable(output)
    if rasters_dir:
        ensure_writable_dir(rasters_dir, what="raster folder (--rasters-dir)")
    if tables_dir:
        ensure_writable_dir(tables_dir, what="table folder (--tables-dir)")
    summary = build_package(work, output=output, rasters_dir=rasters_dir, tables_dir=tables_dir,
                            config_path=list(config_path) or None, hotspot_threshold=hotspot_threshold,
                            hotspot_on=hotspot_on, hotspot_min_area_m2=hotspot_min_area_m2,
                            hotspot_quantile=hotspot_quantile, rank_by=rank_by, units=units,
                            project_name=project_name, region=region, timestamp=timestamp)
    part = "film part of H_R" if summary["hotspot_on"] == "film" else "H_R"
    click.echo(f"package: {summary['cells']} cells, {summary['segments']} segments, {summary['hotspots']} hotspots "
               f"({part} >= {summary['hotspot_threshold_used']:.3g}; its largest value {summary['hotspot_part_max']:.3g}), "
               f"{len(summary['rasters'])} raster tables; tables in {summary['units']} units; {summary['seconds']:.1f} s "
               f"-> {summary['output']}", err=True)
