"""The ``operating`` stage (``hydrorisk operating``): read the inputs, grid them, write the outputs.

:func:`run_operating` reads the centrelines and/or pavement polygons (``io.network``) and
the surface grid, merges the attribute-map overrides, builds the pavement mask from the
polygons (``ops.centrelines``), computes the per-cell operating conditions
(:func:`hydrorisk_gis.ops.operating.operating_conditions`) and writes the stage's files.
It sits apart from :mod:`hydrorisk_gis.ops.operating` because ``ops.centrelines`` imports
that module (an import circle otherwise).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import ConfigError, DataFileError, InvalidArgumentError
from hydrorisk_gis.io.atomic import atomic_output, ensure_writable_dir, output_set, write_json
from hydrorisk_gis.io.network import (load_attribute_map, load_network_options, parse_map_options, read_network,
                                      read_pavement_polygons, resolve_network_options)
from hydrorisk_gis.io.rasters import read_band, require_projected_metres, write_raster
from hydrorisk_gis.ops.centrelines import pavement_mask_from_polygons, roads_from_polygons
from hydrorisk_gis.ops.operating import operating_conditions


def load_surface_codes(path_text) -> dict:
    """Read a surface-code override file (JSON or YAML mapping SURFACE_TYPE -> integer code).

    A top-level ``surface_codes`` key is unwrapped.  Raises :class:`~hydrorisk_gis.errors.DataFileError`
    when the file does not exist and :class:`~hydrorisk_gis.errors.ConfigError` when it is not a mapping.
    """
    import yaml

    path = Path(path_text)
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
    return codes


def run_operating(*, network, surface, outdir, layer=None, polygons=None, polygons_layer=None, options_path=None,
                  attribute_map=None, map_pairs=(), speed_units=None, traffic: str = "right",
                  segment_length_m: float = 10.0, default_lane_width_m=None, default_shoulder_width_m=None,
                  tangent_curvature_1_m: float = 1e-4, curvature_window_m: float = 30.0,
                  sample_spacing_m: float = 1.0, surface_codes_path=None) -> dict:
    """The ``operating`` stage: read the network and/or pavement polygons, grid them, write the outputs.

    Parameters
    ----------
    network : path or None
        Centrelines (GeoPackage, Shapefile, GeoJSON, OSM extract); None derives them from ``polygons``.
    surface : path
        Raster on the working grid (projected CRS in metres); the outputs take its grid.
    outdir : path
        Folder for ``pavement_mask.tif``, ``operating.tif``, ``segments.gpkg``, ``operating.json``
        (and ``centerlines.gpkg`` when ``network`` is None).
    layer, polygons, polygons_layer, options_path, attribute_map, map_pairs, speed_units
        Network and polygon inputs and the attribute-map overrides (``docs/network.md``);
        ``map_pairs`` are ``FIELD=COLUMN`` strings.
    traffic : {"right", "left"}
        Right- or left-hand traffic.
    segment_length_m, default_lane_width_m, default_shoulder_width_m, sample_spacing_m, curvature_window_m : float
        Section length, default widths, resampling step and curvature window (m).
    tangent_curvature_1_m : float
        |curvature| (1/m) below which a centreline counts as a tangent.
    surface_codes_path : path or None
        JSON/YAML of SURFACE_TYPE -> code overriding the defaults.

    Returns
    -------
    dict
        The summary written to ``operating.json`` (counts, defaults applied, parameters,
        ``grid`` with ``shape`` = [rows, cols], ``time_s`` in s).
    """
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
    codes = load_surface_codes(surface_codes_path) if surface_codes_path else None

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
    return summary
