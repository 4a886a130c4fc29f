"""``hydrorisk operating``: road network and/or pavement polygons + surface grid -> per-cell operating conditions."""

from __future__ import annotations

import json
import logging
import sys
import time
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
    import numpy as np

    from hydrorisk_gis.errors import ConfigError, DataFileError, InvalidArgumentError
    from hydrorisk_gis.io.atomic import atomic_output, ensure_writable_dir, output_set, write_json
    from hydrorisk_gis.io.network import (load_attribute_map, load_network_options, parse_map_options,
                                          read_network, read_pavement_polygons, resolve_network_options)
    from hydrorisk_gis.io.rasters import read_band, require_projected_metres, write_raster
    from hydrorisk_gis.ops.centrelines import pavement_mask_from_polygons, roads_from_polygons
    from hydrorisk_gis.ops.operating import operating_conditions

    logging.getLogger("pyogrio").setLevel(logging.WARNING)
    t0 = time.perf_counter()
    if network is None and polygons is None:
        raise InvalidArgumentError("give NETWORK (centrelines) or --pavement-polygons, or both")
    ensure_writable_dir(outdir, what="output folder (-o)")
    z, grid = read_band(surface, what="surface raster (--surface)", require_metres=False)
    require_projected_metres(grid.crs, where=f"surface raster '{surface}'")
    section = load_network_options(options_path) if options_path else {}
    overrides = [section.get("attribute_map") or {}]
    if attribute_map:
        overrides.append(load_attribute_map(attribute_map))
    overrides.append(parse_map_options(map_pairs))
    merged = {}
    for o in overrides:
        for key, value in o.items():
            if key == "oneway_values" and isinstance(value, dict):
                merged.setdefault("oneway_values", {}).update(value)
            else:
                merged[key] = value
    options = resolve_network_options(section, source=f"network options '{options_path}'" if options_path
                                      else "network options")
    codes = None
    if surface_codes_path:
        import yaml

        path = Path(surface_codes_path)
        if not path.is_file():
            raise DataFileError(f"surface codes '{path}' does not exist; give a JSON or YAML file of TYPE: code")
        try:
            codes = yaml.safe_load(path.read_text(encoding="utf-8"))
        except yaml.YAMLError as exc:
            raise ConfigError(f"surface codes '{path}' is not valid JSON/YAML ({str(exc).splitlines()[0]})") from None
        if isinstance(codes, dict) and "surface_codes" in codes:
            codes = codes["surface_codes"]
        if not isinstance(codes, dict):
            raise ConfigError(f"surface codes '{path}' must be a mapping TYPE: code, e.g. DGAC: 1")

    widths = {"default_lane_width_m": default_lane_width_m, "default_shoulder_width_m": default_shoulder_width_m}
    pavement = mask = None
    if polygons is not None:
        pavement = read_pavement_polygons(polygons, working_crs=grid.crs, layer=polygons_layer,
                                          attribute_map=merged if network is None else None,
                                          speed_units=speed_units, options=options, **widths)
        mask = pavement_mask_from_polygons(pavement.polygons, grid)
        if not mask.any():
            raise InvalidArgumentError(f"no cell centre of surface '{surface}' falls in a pavement polygon of "
                                       f"'{pavement.source}'; check that the surface covers the polygons")
    if network is not None:
        net = read_network(network, working_crs=grid.crs, layer=layer, attribute_map=merged,
                           speed_units=speed_units, options=options, **widths)
    else:
        net = roads_from_polygons(pavement)
    result = operating_conditions(net.roads, grid, traffic=traffic, segment_length_m=segment_length_m,
                                  tangent_curvature_1_m=tangent_curvature_1_m, sample_spacing_m=sample_spacing_m,
                                  curvature_window_m=curvature_window_m, surface_codes=codes,
                                  network_name=f"network '{net.source}'", surface_name=f"surface '{surface}'",
                                  pavement_mask=mask, surface_valid=np.isfinite(z))

    outdir = Path(outdir)
    summary = dict(result.summary)
    summary.update({
        "network": net.source, "network_crs": net.source_crs, "surface": str(surface),
        "pavement_polygons": pavement.source if pavement is not None else None,
        "centrelines": "given" if network is not None else "derived from the pavement polygons",
        "dropped_geometries": net.dropped, "attribute_map": net.attribute_map,
        "defaults_applied": net.defaults_applied, "left_out_by_class": net.filtered,
        "network_options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in options.items()},
        "outputs": {"pavement_mask": "pavement_mask.tif", "operating": "operating.tif", "segments": "segments.gpkg",
                    **({"centerlines": "centerlines.gpkg"} if network is None else {})},
        "time_s": round(time.perf_counter() - t0, 3),
    })
    tags = {"stage": "operating", "traffic": traffic, "tangent_curvature_1_m": tangent_curvature_1_m,
            "surface_codes": json.dumps(summary["surface_codes"]), "network": net.source}
    with output_set() as written:
        written.append(write_raster(outdir / "pavement_mask.tif", result.pavement_mask, grid, dtype="uint8",
                                    nodata=255, tags={**tags, "values": "1 = pavement (lanes and paved shoulders)"}))
        written.append(write_raster(outdir / "operating.tif", result.bands, grid, dtype="float32",
                                    nodata=float("nan"), tags=tags))
        vectors = [("segments.gpkg", "segments", result.segments)]
        if network is None:
            vectors.append(("centerlines.gpkg", "centerlines", net.roads))
        for name, layer_name, frame in vectors:
            path = outdir / name
            with atomic_output(path) as tmp:
                frame.to_file(tmp, layer=layer_name, driver="GPKG", engine="pyogrio")
            written.append(path)
        write_json(outdir / "operating.json", summary, default=str)
    cells = summary["cells"]
    click.echo(f"operating: {summary['roads']} roads, {summary['lanes']} lanes, {summary['segments']} segments, "
               f"{cells['travel_lanes']} lane cells ({cells['pavement']} paved) on {grid.height}x{grid.width} grid; "
               f"{summary['time_s']:.1f} s -> {outdir}", err=True)
    sys.stderr.flush()
