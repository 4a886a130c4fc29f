"""Build the whole report of a run: the figures, the hotspot table, the run's parameters and the HTML map.

Writes into ``results/<region>/report/`` (matplotlib, Agg backend, no display):

* ``fig2_hp_vs_pm.png`` — H_P against PM for every fleet class with its α and β
  (seed Eq. 8 and Fig. 2; :mod:`~hydrorisk_gis.report.envelopes`);
* ``fig4_wft_flow.png`` — WFT of the heaviest rain class with flow vectors (seed
  Fig. 4): overview of the whole grid and a zoom on the deepest film
  (:mod:`~hydrorisk_gis.report.maps`);
* ``fig5_pe_pm.png`` — performance envelopes per WFT class and the PM of the
  required point at the worst cells (seed Fig. 5), from ``work/worst_cells.json``;
* ``risk_map.png`` — H_R per cell and its film part in the classes of the QGIS
  style, hotspots outlined in the colour of their mechanism;
* ``hr_split.png`` — H_R split by mechanism (dry / wet grip / film) for each WFT
  class (:mod:`~hydrorisk_gis.report.split`);
* ``hotspots_table.png`` and ``hotspots.csv`` — the hotspots ranked by the film part
  (or by H_R when they were built on the total), in the run's units
  (:mod:`~hydrorisk_gis.report.hotspots`);
* ``run_parameters.csv`` — every parameter the figures were drawn with and the file
  it was read from (:mod:`~hydrorisk_gis.report.params`);
* ``map.html`` — the interactive map of segments and hotspots
  (:mod:`~hydrorisk_gis.report.html_map`).

Every parameter comes from the run's own outputs (:func:`~hydrorisk_gis.report.params.read_run_parameters`);
a missing one is a one-line error, never a default of the report's.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

#: The figure files, in the order they are drawn.
FIGURE_FILES = ("fig2_hp_vs_pm.png", "fig4_wft_flow.png", "fig5_pe_pm.png", "risk_map.png", "hr_split.png",
                "hotspots_table.png")
#: The other files of the report.
TABLE_FILES = ("hotspots.csv", "run_parameters.csv")
MAP_FILE = "map.html"
#: Defaults of ``report.map_max_cells`` and ``report.map_max_segments`` (workflow/schemas/config.schema.yaml).
DEFAULT_MAP_MAX_CELLS = 1_048_576
DEFAULT_MAP_MAX_SEGMENTS = 20_000
#: GDAL block cache while the report reads (MiB): the blocks of the window being read (every band of a
#: window is one read, report.grids.READ_BLOCK_BYTES of blocks at most; a larger cache kept blocks that are
#: not read again: 64 MiB held 80 MB more at the peak on the 16 km corridor). The split sizes its own.
GDAL_CACHE_MB = 32


def heaviest_class(rain_classes: list[dict]) -> dict:
    """The rain class with the largest representative intensity (the last one when equal)."""
    best = rain_classes[-1]
    for c in rain_classes:
        if float(c.get("representative_mm_h") or 0) > float(best.get("representative_mm_h") or 0):
            best = c
    return best


def write_run_parameters(params, path: Path) -> Path:
    """``run_parameters.csv``: group, parameter, value, source (the file it was read from)."""
    import pandas as pd

    from hydrorisk_gis.io.atomic import atomic_output

    table = pd.DataFrame(params.rows(), columns=["group", "parameter", "value", "source"])
    with atomic_output(path) as tmp:
        table.to_csv(tmp, index=False)
    return path


def build_report(work: str | os.PathLike, *, gpkg: str | os.PathLike, outdir: str | os.PathLike,
                 worst_cells: str | os.PathLike | None = None, map_max_cells: int | None = DEFAULT_MAP_MAX_CELLS,
                 map_max_segments: int | None = DEFAULT_MAP_MAX_SEGMENTS, region: str = "",
                 html_map: bool = True) -> dict:
    """Draw every report figure and write ``hotspots.csv``, ``run_parameters.csv`` and ``map.html``.

    Parameters
    ----------
    work : path-like
        ``results/<region>/work`` (risk.tif with the parts of H_R, wft/, fleet.json,
        rain_classes.json; potential.tif and rain_classes.tif for the H_R split;
        risk.json is cross-checked when present).
    gpkg : path-like
        ``results/<region>/risk.gpkg`` (segments, hotspots, their agency tables and
        ``run_metadata``).
    outdir : path-like
        ``results/<region>/report``.
    worst_cells : path-like, optional
        Worst-cell JSON (default ``work/worst_cells.json``; Fig. 5 says so when absent).
    map_max_cells : int, optional
        Whole-grid map panels with more cells are drawn from pooled blocks (block
        maximum); None: never pool.
    map_max_segments : int, optional
        The HTML map keeps the best-ranked sections only when there are more.
    region : str
        Region name (HTML map title).
    html_map : bool
        Write ``map.html``.

    Returns
    -------
    dict
        ``files``, ``hotspots`` (count), ``seconds``, ``outdir``, ``split``,
        ``parts_mean``, ``parameters`` (:class:`~hydrorisk_gis.report.params.RunParameters`)
        and ``data`` (per figure, the data drawn).
    """
    from hydrorisk_gis.io.rasters import gdal_cache

    # GDAL's block cache (default 5 % of the RAM) would keep every decoded block of the stage
    # rasters: about 1.2 GB of potential.tif at 4.3 M cells; the report reads each block once
    with gdal_cache(GDAL_CACHE_MB):
        return _build_report(work, gpkg=gpkg, outdir=outdir, worst_cells=worst_cells, map_max_cells=map_max_cells,
                             map_max_segments=map_max_segments, region=region, html_map=html_map)


def lane_tiles(work: Path) -> list | None:
    """The 256-cell tiles holding a travel-lane cell (finite ``speed_kmh`` of ``work/operating.tif``), or None.

    H_P, H_R and their parts are evaluated on lane cells only (the potential stage's
    ``valid`` needs a finite speed), so these tiles hold every cell with data of
    potential.tif and risk.tif: the report reads them alone.  None (read the whole grid)
    when operating.tif or its band is absent.
    """
    from hydrorisk_gis.io.rasters import band_names, read_grid_spec
    from hydrorisk_gis.ops.package import footprint

    path = work / "operating.tif"
    if not path.is_file() or "speed_kmh" not in band_names(path):
        return None
    return footprint(path, band_names(path).index("speed_kmh") + 1, read_grid_spec(path))  # as ops.package.lane_tiles


def _build_report(work, *, gpkg, outdir, worst_cells, map_max_cells, map_max_segments, region, html_map) -> dict:
    from hydrorisk_gis.errors import DataFileError
    from hydrorisk_gis.io.atomic import read_json
    from hydrorisk_gis.io.rasters import band_names
    from hydrorisk_gis.kernels.friction import MECHANISMS
    from hydrorisk_gis.ops.package import part_band, require_risk_parts
    from hydrorisk_gis.report.envelopes import figure_hp_vs_pm, figure_pe_pm
    from hydrorisk_gis.report.grids import BandReader, decimation
    from hydrorisk_gis.report.hotspots import figure_hotspot_table, hotspot_table, write_hotspot_csv
    from hydrorisk_gis.report.html_map import build_html_map
    from hydrorisk_gis.report.maps import figure_risk_map, figure_wft_flow
    from hydrorisk_gis.report.params import read_gpkg_layer, read_run_parameters
    from hydrorisk_gis.report.split import figure_hr_split, wft_class_split_means
    from hydrorisk_gis.report.units import ReportUnits

    t0 = time.perf_counter()
    work, outdir, gpkg = Path(work), Path(outdir), Path(gpkg)
    if not gpkg.is_file():
        raise DataFileError(f"risk GeoPackage '{gpkg}' does not exist; run `hydrorisk package` first")
    explicit = worst_cells is not None
    worst_path = Path(worst_cells) if explicit else work / "worst_cells.json"
    if explicit and not worst_path.is_file():
        raise DataFileError(f"worst-cell file '{worst_path}' does not exist; give the file the risk stage wrote")
    hotspots = read_gpkg_layer(gpkg, "hotspots")
    params = read_run_parameters(work, gpkg)
    units = ReportUnits(params.units)
    worst = read_json(worst_path, "worst-cell file") if worst_path.is_file() else None
    risk_path = work / "risk.tif"
    require_risk_parts(risk_path, band_names(risk_path))
    heavy = heaviest_class(params.rain_classes)
    wft_path = work / "wft" / f"wft_{heavy['name']}.tif"
    routing_path = work / "routing.tif" if (work / "routing.tif").is_file() else None
    lanes = lane_tiles(work)
    split = wft_class_split_means(work / "potential.tif", work / "rain_classes.tif",
                                  {v.name: v.share for v in params.vehicles}, scenario=params.primary_scenario,
                                  tiles=lanes)

    data: dict = {}
    written = []
    path, data["fig2_hp_vs_pm"] = figure_hp_vs_pm(params.vehicles, outdir / "fig2_hp_vs_pm.png")
    written.append(path)
    path, data["fig4_wft_flow"] = figure_wft_flow(wft_path, heavy, outdir / "fig4_wft_flow.png",
                                                  routing_path=routing_path, units=units, max_cells=map_max_cells,
                                                  footprint=True)
    written.append(path)
    path, data["fig5_pe_pm"] = figure_pe_pm(worst, outdir / "fig5_pe_pm.png", vehicles=params.vehicles, units=units)
    written.append(path)
    # (read here, after the other maps: its panels are not held while they draw)
    risk = BandReader(risk_path, what="risk raster", tiles=lanes)
    # one pass over risk.tif (pixel-interleaved: a block decodes every band) for the parts' means and
    # what the risk map draws from the whole grid (its extent and both whole-grid panels)
    film = part_band("film")
    fr, fc = decimation(risk.grid.height, risk.grid.width, map_max_cells)
    risk.scan(stats=["hydroplaning_risk"] + [part_band(m) for m in MECHANISMS],
              pooled={b: "max" for b in ("hydroplaning_risk", film) if risk.has(b)}, f_rows=fr, f_cols=fc)
    parts_mean = {m: risk.stats(part_band(m))["mean"] for m in MECHANISMS}
    path, data["risk_map"] = figure_risk_map(risk, hotspots, outdir / "risk_map.png", units=units,
                                             max_cells=map_max_cells)
    written.append(path)
    written.append(figure_hr_split(split, outdir / "hr_split.png", parts_mean=parts_mean))
    table = hotspot_table(hotspots, units)
    written.append(figure_hotspot_table(table, outdir / "hotspots_table.png", on=params.hotspot_on, units=units))
    written.append(write_hotspot_csv(table, outdir / "hotspots.csv"))
    written.append(write_run_parameters(params, outdir / "run_parameters.csv"))
    if html_map:
        path, data["map"] = build_html_map(gpkg, outdir / MAP_FILE, units=units, region=region,
                                           max_segments=map_max_segments)
        written.append(path)
    data["hotspots_table"] = table
    return {"files": [str(p) for p in written], "hotspots": int(len(table)), "seconds": time.perf_counter() - t0,
            "outdir": str(outdir), "split": split, "parts_mean": {m: float(v) for m, v in parts_mean.items()},
            "parameters": params, "units": units.system, "data": data,
            "decimated": any(p.decimated for key in ("fig4_wft_flow", "risk_map") for p in data[key]["panels"])}
