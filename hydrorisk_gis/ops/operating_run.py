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
from hydrorisk_gis.io.rasters import TileWriter, gdal_cache, open_raster, read_grid_spec, require_projected_metres
from hydrorisk_gis.ops.centrelines import roads_from_polygons
from hydrorisk_gis.ops.operating import OPERATING_BANDS, CellSet, candidate_cells, operating_conditions

#: GDAL block cache of the stage's reads and writes, MB
GDAL_CACHE_MB = 64

#: Tile edge (cells) of the operating stage: the GeoTIFF block; a block without a surface
#: height, a pavement or a lane cell is not written (it reads as nodata).
TILE_CELLS = 256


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
    grid = read_grid_spec(surface, what="surface raster (--surface)")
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
        # the cells whose centre lies in a polygon (GDAL's rule), tile by tile
        rows, cols, _ = candidate_cells(pavement.polygons.geometry, grid, tile_size=TILE_CELLS, all_touched=False)
        mask = CellSet.of(rows, cols, grid.width)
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
                                  pavement_mask=mask, surface_valid=_valid_at(surface, grid),
                                  tile_size=TILE_CELLS)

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
        written.extend(_write_tiles(outdir, result, grid, surface, tags))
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


def _valid_at(surface, grid):
    """Function (x, y) -> bool array: the point lies over a cell of *surface* with a height (read by block)."""
    t = grid.transform

    def on_valid(x, y):
        col = np.floor((np.asarray(x) - t.c) / t.a).astype(np.int64)
        row = np.floor((np.asarray(y) - t.f) / t.e).astype(np.int64)
        out = np.zeros(col.shape, dtype=bool)
        inside = (row >= 0) & (row < grid.height) & (col >= 0) & (col < grid.width)
        idx = np.flatnonzero(inside)
        if idx.size == 0:
            return out
        block = (row[idx] // TILE_CELLS) * (-(-grid.width // TILE_CELLS)) + col[idx] // TILE_CELLS
        order = np.argsort(block, kind="stable")
        idx, block = idx[order], block[order]
        starts = np.flatnonzero(np.r_[True, block[1:] != block[:-1]])
        from rasterio.windows import Window

        with gdal_cache(GDAL_CACHE_MB), open_raster(surface, what="surface raster (--surface)") as src:
            for a, b in zip(starts, np.r_[starts[1:], block.size]):
                pick = idx[a:b]
                r0, c0 = (row[pick[0]] // TILE_CELLS) * TILE_CELLS, (col[pick[0]] // TILE_CELLS) * TILE_CELLS
                nr, nc = min(TILE_CELLS, grid.height - r0), min(TILE_CELLS, grid.width - c0)
                z = src.read(1, window=Window(c0, r0, nc, nr), masked=True).astype(np.float64).filled(np.nan)
                out[pick] = np.isfinite(z[row[pick] - r0, col[pick] - c0])
        return out

    return on_valid


def _write_tiles(outdir, result, grid, surface, tags) -> list:
    """pavement_mask.tif and operating.tif, block by block: every block where the surface has a height or
    that holds a pavement or lane cell (0 / NaN off the pavement there); no other block is stored."""
    from rasterio.windows import Window

    rows, cols, values = result.cells
    nbc = -(-grid.width // TILE_CELLS)
    lane_block = (rows // TILE_CELLS) * nbc + cols // TILE_CELLS  # row-major cells: blocks sorted per block row
    order = np.argsort(lane_block, kind="stable")
    lane_block, rows, cols = lane_block[order], rows[order], cols[order]
    values = {k: v[order] for k, v in values.items()}
    pave = result.pavement_mask.flat
    p_rows, p_cols = pave // grid.width, pave % grid.width
    pave_block = (p_rows // TILE_CELLS) * nbc + p_cols // TILE_CELLS
    order = np.argsort(pave_block, kind="stable")
    pave_block, p_rows, p_cols = pave_block[order], p_rows[order], p_cols[order]
    mask_tags = {**tags, "values": "1 = pavement (lanes and paved shoulders)"}
    paths = [Path(outdir) / "pavement_mask.tif", Path(outdir) / "operating.tif"]
    # a small block cache: each surface block is read once (GDAL's default, 5 % of RAM, would keep them all)
    with gdal_cache(GDAL_CACHE_MB), open_raster(surface, what="surface raster (--surface)") as src, \
            TileWriter(paths[0], [None], grid, dtype="uint8", nodata=255, tags=mask_tags) as w_mask, \
            TileWriter(paths[1], list(OPERATING_BANDS), grid, dtype="float32", nodata=float("nan"),
                       tags=tags) as w_op:
        for r0 in range(0, grid.height, TILE_CELLS):
            nr = min(TILE_CELLS, grid.height - r0)
            for c0 in range(0, grid.width, TILE_CELLS):
                nc = min(TILE_CELLS, grid.width - c0)
                key = (r0 // TILE_CELLS) * nbc + c0 // TILE_CELLS
                la, lb = np.searchsorted(lane_block, [key, key + 1])
                pa, pb = np.searchsorted(pave_block, [key, key + 1])
                if la == lb and pa == pb:
                    z = src.read(1, window=Window(c0, r0, nc, nr), masked=True)
                    if z.mask.all() or not np.isfinite(z.filled(np.nan).astype(np.float64)).any():
                        continue
                mask = np.zeros((nr, nc), dtype=np.uint8)
                mask[p_rows[pa:pb] - r0, p_cols[pa:pb] - c0] = 1
                w_mask.write(r0, c0, {None: mask})  # one unnamed band, as before
                bands = {}
                for name in OPERATING_BANDS:
                    band = np.full((nr, nc), np.nan, dtype=np.float32)
                    band[rows[la:lb] - r0, cols[la:lb] - c0] = values[name][la:lb]
                    bands[name] = band
                w_op.write(r0, c0, bands)
    return paths
