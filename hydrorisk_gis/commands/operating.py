"""``hydrorisk operating``: road network and/or pavement polygons + surface grid -> per-cell operating conditions."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from hydrorisk_gis.commands import options


@click.command(name="operating")
@click.argument("network", type=click.Path(dir_okay=False), required=False)
@click.option("--surface", "surface", required=True, type=click.Path(dir_okay=False),
              help="Raster on the working grid (work/surface.tif); the outputs take its grid and CRS, and network "
                   "parts over its nodata cells are flagged outside_surface.")
@click.option("-o", "--output-dir", "outdir", required=True, type=click.Path(file_okay=False),
              help="Folder for pavement_mask.tif, operating.tif, segments.gpkg and operating.json.")
@click.option("--layer", default=None, help="Layer of NETWORK (needed when it holds several line layers).")
@click.option("--pavement-polygons", "polygons", type=click.Path(dir_okay=False), default=None,
              help="Carriageway polygons (GeoPackage, Shapefile, GeoJSON, SpatiaLite, OSM area:highway): the pavement "
                   "footprint; without NETWORK the centrelines are derived from them.")
@click.option("--pavement-polygons-layer", "polygons_layer", default=None,
              help="Layer of --pavement-polygons (needed when it holds several polygon layers).")
@click.option("--network-options", "options_path", type=click.Path(dir_okay=False), default=None,
              help="YAML/JSON of the config's network section: attribute_map, defaults, class_defaults, speed_zones, "
                   "multiple_values, osm_highways (docs/network.md).")
@click.option("--attribute-map", "attribute_map", type=click.Path(dir_okay=False), default=None,
              help="JSON or YAML file of canonical field -> column overrides (see docs/network.md).")
@click.option("--map", "map_pairs", multiple=True, metavar="FIELD=COLUMN",
              help="Override one attribute-map key, e.g. --map speed=SPD_LIMIT (null: not in the data). Repeatable.")
@click.option("--speed-units", type=click.Choice(["mph", "kmh"]), default=None,
              help="Units of speeds written as bare numbers (overrides the attribute map; demo map: mph, OSM: km/h).")
@click.option("--traffic", type=click.Choice(["right", "left"]), default="right", show_default=True,
              help="Right- or left-hand traffic (right: the +1 direction drives right of the centreline).")
@click.option("--segment-length-m", type=float, default=10.0, show_default=True,
              help="Length of the sections per lane and direction (m).")
@click.option("--default-lane-width-m", type=float, default=None,
              help="Lane width where the data has none (m); overrides defaults.lane_width_m (3.6).")
@click.option("--default-shoulder-width-m", type=float, default=None,
              help="Paved shoulder width where the data has none (m); overrides defaults.shoulder_width_m (1.2).")
@options.tangent_curvature("tangent_curvature_1_m")
@click.option("--curvature-window-m", type=float, default=30.0, show_default=True,
              help="Smoothing window of the curvature estimate along the centreline (m).")
@click.option("--sample-spacing-m", type=float, default=1.0, show_default=True,
              help="Centreline resampling step (m).")
@click.option("--surface-codes", "surface_codes_path", type=click.Path(dir_okay=False), default=None,
              help="JSON or YAML mapping SURFACE_TYPE: code overriding the defaults (DGAC=1, OGAC=2, PCC=3, ...).")
def command(network, surface, outdir, layer, polygons, polygons_layer, options_path, attribute_map, map_pairs,
            speed_units, traffic, segment_length_m, default_lane_width_m, default_shoulder_width_m,
            tangent_curvature_1_m, curvature_window_m, sample_spacing_m, surface_codes_path):
    """Per-cell travel direction, lane, curvature, speed and surface from centrelines or pavement polygons.

    NETWORK: centrelines (GeoPackage, Shapefile, GeoJSON, an OpenStreetMap .osm /
    .osm.pbf extract) in any CRS; attributes are read through the attribute map
    (default: the demo's ROADWAY_ID, SPEED_MPH, LANES, LANE_WIDTH_FT, SHLD_WIDTH_FT,
    ONEWAY, AADT, SURF_TYPE; OSM: osm_id, highway, maxspeed, lanes, oneway); NULL or
    unreadable values take the defaults (counted in the log and operating.json).
    With --pavement-polygons the footprint is the polygons; without NETWORK the
    centrelines are derived from them. Writes, on the grid of --surface:

    \b
    pavement_mask.tif  uint8, 1 on lanes and paved shoulders (or the polygons), 0 elsewhere
    operating.tif      float32 bands heading_x, heading_y, curvature_1_m (> 0 left
                       turn in the travel direction), speed_kmh, lane_index (1 =
                       outermost), direction (+1 along digitised, -1 against),
                       segment_id, surface_code, station_m; NaN off the travel lanes
    segments.gpkg      layer "segments": one lane-centre LineString per section,
                       lane and direction (outside_surface flags sections that
                       leave the surface)
    centerlines.gpkg   layer "centerlines": the derived centrelines (no NETWORK only)
    operating.json     counts, defaults applied, surface codes, parameters, time
    """
    from hydrorisk_gis.ops.operating_run import run_operating

    summary = run_operating(network=network, surface=surface, outdir=outdir, layer=layer, polygons=polygons,
                            polygons_layer=polygons_layer, options_path=options_path, attribute_map=attribute_map,
                            map_pairs=map_pairs, speed_units=speed_units, traffic=traffic,
                            segment_length_m=segment_length_m, default_lane_width_m=default_lane_width_m,
                            default_shoulder_width_m=default_shoulder_width_m,
                            tangent_curvature_1_m=tangent_curvature_1_m, curvature_window_m=curvature_window_m,
                            sample_spacing_m=sample_spacing_m, surface_codes_path=surface_codes_path)
    height, width = summary["grid"]["shape"]
    cells = summary["cells"]
    click.echo(f"operating: {summary['roads']} roads, {summary['lanes']} lanes, {summary['segments']} segments, "
               f"{cells['travel_lanes']} lane cells ({cells['pavement']} paved) on {height}x{width} grid; "
               f"{summary['time_s']:.1f} s -> {Path(outdir)}", err=True)
    sys.stderr.flush()
