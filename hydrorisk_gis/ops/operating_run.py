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
from hydrorisk_gis.ops.operating import OPERATING_BANDS, BurntCells, operating_conditions, surface_code_table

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
        # the cells whose centre lies in a polygon (GDAL's rule), burnt tile by tile as the tiles are written
        mask = BurntCells(pavement.polygons.geometry, grid, all_touched=False, tile_size=TILE_CELLS)
        if not mask.any():
            raise InvalidArgumentError(f"no cell centre of surface '{surface}' falls in a pavement polygon of "
                                       f"'{pavement.source}'; check that the surface covers the polygons")
    if network is not None:
        net = read_network(network, working_crs=grid.crs, layer=layer, attribute_map=merged,
                           speed_units=speed_units, options=options, **widths)
    else:
        net = roads_from_polygons(pavement)
    # the whole table now (the tags of the rasters, opened before the cells are computed); given again as the
    # overrides it gives the same codes
    codes = surface_code_table(set(net.roads["surface_type"]), codes)
    surface_codes = {k: int(v) for k, v in sorted(codes.items(), key=lambda kv: kv[1])}
    outdir = Path(outdir)
    tags = {"stage": "operating", "traffic": traffic, "tangent_curvature_1_m": tangent_curvature_1_m,
            "surface_codes": json.dumps(surface_codes), "network": net.source}
    with output_set() as written:
        with _TileFiles(outdir, grid, surface, tags) as sink:
            result = operating_conditions(net.roads, grid, traffic=traffic, segment_length_m=segment_length_m,
                                          tangent_curvature_1_m=tangent_curvature_1_m,
                                          sample_spacing_m=sample_spacing_m, curvature_window_m=curvature_window_m,
                                          surface_codes=codes, network_name=f"network '{net.source}'",
                                          surface_name=f"surface '{surface}'", pavement_mask=mask,
                                          surface_valid=_valid_at(surface, grid), tile_size=TILE_CELLS,
                                          tile_sink=sink.write)
        written.extend(sink.paths)
        summary = _summary(result, net, pavement, surface, options, network, t0)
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


def _summary(result, net, pavement, surface, options, network, t0) -> dict:
    """The summary of ``operating.json``: the cells' counts and the inputs, options and outputs."""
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


class _TileFiles:
    """pavement_mask.tif and operating.tif written tile by tile as :func:`operating_conditions` hands the tiles
    on (its ``tile_sink``, row-major): every tile where the surface has a height or that holds a pavement or
    lane cell (0 / NaN off the pavement there); no other tile is stored (it reads as nodata)."""

    def __init__(self, outdir, grid, surface, tags):
        self.paths = [Path(outdir) / "pavement_mask.tif", Path(outdir) / "operating.tif"]
        self.grid, self.surface, self.tags = grid, surface, tags
        self._stack = None

    def __enter__(self):
        from contextlib import ExitStack

        mask_tags = {**self.tags, "values": "1 = pavement (lanes and paved shoulders)"}
        with ExitStack() as stack:
            # a small block cache: each surface block is read once (GDAL's default, 5 % of RAM, would keep them all)
            stack.enter_context(gdal_cache(GDAL_CACHE_MB))
            self._src = stack.enter_context(open_raster(self.surface, what="surface raster (--surface)"))
            self._mask = stack.enter_context(TileWriter(self.paths[0], [None], self.grid, dtype="uint8", nodata=255,
                                                        tags=mask_tags))
            self._op = stack.enter_context(TileWriter(self.paths[1], list(OPERATING_BANDS), self.grid,
                                                      dtype="float32", nodata=float("nan"), tags=self.tags))
            self._stack = stack.pop_all()
        return self

    def __exit__(self, exc_type, exc, tb):
        return self._stack.__exit__(exc_type, exc, tb)

    def write(self, r0, c0, nr, nc, pave, lane):
        """Store one tile: *pave* (rows, cols) of its pavement cells, *lane* (rows, cols, values) of its lane
        cells (grid rows and columns; values None or name -> float32)."""
        from rasterio.windows import Window

        (p_rows, p_cols), (rows, cols, values) = pave, lane
        if p_rows.size == 0 and rows.size == 0:
            z = self._src.read(1, window=Window(c0, r0, nc, nr), masked=True)
            if z.mask.all() or not np.isfinite(z.filled(np.nan).astype(np.float64)).any():
                return
        mask = np.zeros((nr, nc), dtype=np.uint8)
        mask[p_rows - r0, p_cols - c0] = 1
        self._mask.write(r0, c0, {None: mask})  # one unnamed band, as before
        bands = {}
        for name in OPERATING_BANDS:
            band = np.full((nr, nc), np.nan, dtype=np.float32)
            if rows.size:
                band[rows - r0, cols - c0] = values[name]
            bands[name] = band
        self._op.write(r0, c0, bands)
