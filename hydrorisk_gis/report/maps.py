"""Map figures: WFT with flow vectors (seed Fig. 4) and the risk map with its film part.

Both read their rasters through :class:`~hydrorisk_gis.report.grids.BandReader`: the
whole-grid panels pooled to at most ``max_cells`` cells (``report.map_max_cells``;
the block maximum of WFT and H_R, the title says so when it applies) and the 50 m zoom
panels at full resolution from a window, so the memory of the figures does not grow
with the grid.  Lengths, depths and intensities are labelled in the run's units
(:class:`~hydrorisk_gis.report.units.ReportUnits`); map coordinates stay in the CRS's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydrorisk_gis.report.common import (MECHANISM_LABELS, aspect_for, mechanism_colours, new_figure, save_png,
                                         valid_window, window_extent, zoom_window)
from hydrorisk_gis.report.grids import BandReader, decimation
from hydrorisk_gis.report.units import ReportUnits

#: Half width of the zoom panels (m): a 50 m window around the deepest film / hotspot 1.
ZOOM_HALF_M = 25.0


@dataclass
class Panel:
    """One map panel: *values* over the grid window (r0, r1, c0, c1), pooled by (f_rows, f_cols).

    ``u``, ``v`` are flow-direction components on the same cells (or None).
    """

    values: np.ndarray
    window: tuple[int, int, int, int]
    title: str
    f_rows: int = 1
    f_cols: int = 1
    u: np.ndarray | None = None
    v: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    @property
    def decimated(self) -> bool:
        return self.f_rows > 1 or self.f_cols > 1

    def extent(self, grid) -> tuple[float, float, float, float]:
        """imshow extent of the pooled cells (the last block may reach past the window)."""
        r0, _, c0, _ = self.window
        n_r, n_c = self.values.shape
        return window_extent(grid, r0, r0 + n_r * self.f_rows, c0, c0 + n_c * self.f_cols)

    def cell_rows_cols(self, pr: np.ndarray, pc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid row / column of the cell each pooled cell (pr, pc) samples (its block's centre cell)."""
        r0, r1, c0, c1 = self.window
        return (np.minimum(r0 + pr * self.f_rows + self.f_rows // 2, r1 - 1),
                np.minimum(c0 + pc * self.f_cols + self.f_cols // 2, c1 - 1))


def pooling_note(panel: Panel) -> str:
    """The title note of a pooled panel ("" at full resolution)."""
    if not panel.decimated:
        return ""
    return f" [drawn from {panel.f_rows} × {panel.f_cols}-cell blocks, block maximum]"


def flow_vectors(bands: dict[str, np.ndarray], routing: dict[str, np.ndarray] | None):
    """(u, v, source) flow direction components for the map: velocity bands, else the D∞ angle."""
    if "velocity_x_m_s" in bands and "velocity_y_m_s" in bands:
        return bands["velocity_x_m_s"], bands["velocity_y_m_s"], "depth-averaged velocity (m/s)"
    if routing is not None and "flow_dir_rad" in routing:
        angle = routing["flow_dir_rad"]  # counter-clockwise from east (docs/architecture.md)
        return np.cos(angle), np.sin(angle), "D∞ flow direction (unit vectors)"
    return None, None, None


def read_panel(reader: BandReader, band: str, window, title: str, *, max_cells: int | None,
               flow: tuple[BandReader | None, list[str]] | None = None) -> tuple[Panel, str | None]:
    """A panel of *band* over *window*, pooled to *max_cells*, with the flow bands of *flow* when given.

    *flow* = (reader, band names): the velocity bands of the WFT raster or
    ``flow_dir_rad`` of routing.tif, sampled at the blocks' centre cells.
    """
    r0, r1, c0, c1 = window
    fr, fc = decimation(r1 - r0, c1 - c0, max_cells)
    how = {band: "max"}
    if flow is not None and flow[0] is reader:  # the velocity bands of the same file: one read with the WFT
        how.update({n: "centre" for n in flow[1]})
    values = reader.pooled(how, fr, fc, window=window).bands[band]
    panel = Panel(values, (r0, r1, c0, c1), title, fr, fc)
    source = None
    if flow is not None and flow[0] is not None and flow[1]:
        flow_reader, names = flow
        bands = flow_reader.pooled({n: "centre" for n in names}, fr, fc, window=window).bands
        if "flow_dir_rad" in bands:
            panel.u, panel.v, source = flow_vectors({}, bands)
        else:
            panel.u, panel.v, source = flow_vectors(bands, None)
    return panel, source


def _flow_source(wft: BandReader, routing: BandReader | None) -> tuple[BandReader | None, list[str]]:
    if wft.has("velocity_x_m_s") and wft.has("velocity_y_m_s"):
        return wft, ["velocity_x_m_s", "velocity_y_m_s"]
    if routing is not None and routing.has("flow_dir_rad"):
        return routing, ["flow_dir_rad"]
    return None, []


def figure_wft_flow(wft_path: Path, class_info: dict, path: Path, *, routing_path: Path | None = None,
                    units: ReportUnits | None = None, max_cells: int | None = None,
                    arrows_per_axis: int = 24, footprint: bool = False) -> tuple[Path, dict]:
    """Seed Fig. 4: WFT of the heaviest rain class with flow vectors (overview and zoom on the deepest film).

    Parameters
    ----------
    wft_path : Path
        ``work/wft/wft_<class>.tif`` (band ``wft_mm``, else its first band; velocity
        bands when the solver wrote them).
    class_info : dict
        The rain class (``name``, ``representative_mm_h``) from rain_classes.json.
    routing_path : Path, optional
        routing.tif, whose D∞ direction gives the arrows when the WFT has no velocity.
    units : ReportUnits
        Units of the WFT (mm or in), the intensity and the window length.
    max_cells : int, optional
        Pool a panel with more cells than this (None: never).
    footprint : bool
        Find the 256-cell tiles where the WFT has a value first (one read of the band, tile
        by tile) and read only those afterwards (the statistics, the map and its arrows);
        the figure is the same.

    Returns
    -------
    path, data
        *data*: ``{"deepest_mm", "peak_cell", "panels": [Panel], "colorbar_label", "breaks"
        (the WFT classes in the units drawn), "suptitle", "titles"}``.
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap

    from hydrorisk_gis.io.qgis_styles import wft_ramp

    units = units or ReportUnits("si")
    reader = BandReader(wft_path, what="WFT raster")
    grid = reader.grid
    band = "wft_mm" if reader.has("wft_mm") else reader.names[0]
    tiles = None
    if footprint:
        from hydrorisk_gis.ops.package import footprint as tiles_with_data

        tiles = tiles_with_data(wft_path, reader.names.index(band) + 1, grid)
        reader = BandReader(wft_path, what="WFT raster", tiles=tiles)
    routing = BandReader(routing_path, what="routing raster", tiles=tiles) if routing_path is not None else None
    flow = _flow_source(reader, routing)
    whole = (0, grid.height, 0, grid.width)
    # one pass: the statistics (deepest film, extent) with the whole-grid panel and its arrows of the same file
    fr, fc = decimation(grid.height, grid.width, max_cells)
    reader.scan(stats=[band], pooled={band: "max", **({n: "centre" for n in flow[1]} if flow[0] is reader else {})},
                f_rows=fr, f_cols=fc)
    stats = reader.stats(band)
    peak = stats["argmax"] if stats["argmax"] is not None else (grid.height // 2, grid.width // 2)
    half = int(round(ZOOM_HALF_M / grid.resolution_m))
    candidate = zoom_window(grid, peak, half)
    near = reader.window([band], *candidate)[band]
    zoom = tuple(int(v) for v in valid_window(np.isfinite(near), peak, half, origin=candidate[::2],
                                              shape=grid.shape))
    bbox = stats["bbox"] or whole
    deepest_mm = stats["max"]
    if units.us:
        deepest = f"deepest film {float(units.depth(deepest_mm)):.3f} in"
    else:
        deepest = f"deepest film {deepest_mm:.2f} mm"
    if zoom == tuple(bbox):
        specs = [(zoom, f"whole grid; {deepest}")]
        fig = new_figure(10.0, 4.5)
        axes = [fig.add_subplot()]
    else:
        specs = [(whole, "whole grid"), (zoom, f"zoom on the {deepest} ({units.fmt_length(2 * ZOOM_HALF_M)} window)")]
        fig = new_figure(10.0, 7.0)
        axes = fig.subplots(2, 1, height_ratios=[1, 2])
    ramp = wft_ramp()
    breaks = [float(units.depth(b)) for b in ramp.breaks]
    cmap = ListedColormap(ramp.colors).with_extremes(over=ramp.colors[-1])
    norm = BoundaryNorm(breaks, cmap.N)
    panels, source, image = [], None, None
    for ax, (window, title) in zip(axes, specs):
        panel, src = read_panel(reader, band, window, title, max_cells=max_cells, flow=flow)
        source = source or src
        panels.append(panel)
        r0, r1, c0, c1 = window
        extent = panel.extent(grid)
        aspect, note = aspect_for(grid, r0, r1, c0, c1)
        shown = units.depth(panel.values) if units.us else panel.values
        image = ax.imshow(np.ma.masked_invalid(shown), cmap=cmap, norm=norm, extent=extent,
                          interpolation="nearest", aspect=aspect)
        if panel.u is not None:
            _draw_arrows(ax, panel, grid, aspect, arrows_per_axis)
        ax.set_title(f"{title}{note}{pooling_note(panel)}", fontsize=9)
        ax.set_xlabel("easting (m)")
        ax.set_ylabel("northing (m)")
        ax.ticklabel_format(useOffset=False, style="plain")
    name = class_info.get("name", "?")
    rep = class_info.get("representative_mm_h")
    if rep is None:
        rep_text = ""
    elif units.us:
        rep_text = f" ({float(units.intensity(rep)):.3g} in/h)"
    else:
        rep_text = f" ({float(rep):g} mm/h)"
    fig.suptitle(f"WFT for rain class '{name}'" + rep_text
                 + (f"; arrows: {source}, direction only" if source else "; no flow vectors available"))
    label = f"WFT ({units.depth_unit})"
    fig.colorbar(image, ax=axes, label=label, extend="max", shrink=0.8)
    return save_png(fig, path), {"deepest_mm": deepest_mm, "peak_cell": peak, "panels": panels,
                                 "colorbar_label": label, "breaks": breaks, "suptitle": fig.get_suptitle(),
                                 "titles": [ax.get_title() for ax in axes]}


def _draw_arrows(ax, panel: Panel, grid, aspect, arrows_per_axis: int) -> None:
    """Unit flow arrows subsampled over the panel (the colours show the depth)."""
    n_r, n_c = panel.values.shape
    res = grid.resolution_m
    if aspect == "equal":  # isotropic spacing, arrows in map units (true directions)
        step_r = step_c = max(1, int(round(max(n_r, n_c) / arrows_per_axis)))
    else:
        step_r, step_c = max(1, n_r // 6), max(1, n_c // (2 * arrows_per_axis))
    pr, pc = np.mgrid[step_r // 2:n_r:step_r, step_c // 2:n_c:step_c]
    uu, vv = panel.u[pr, pc], panel.v[pr, pc]
    ok = np.isfinite(uu) & np.isfinite(vv) & np.isfinite(panel.values[pr, pc]) & ((uu != 0) | (vv != 0))
    rr, cc = panel.cell_rows_cols(pr, pc)
    xs = grid.transform.c + (cc + 0.5) * grid.transform.a
    ys = grid.transform.f + (rr + 0.5) * grid.transform.e
    speed = np.hypot(uu, vv)
    with np.errstate(invalid="ignore", divide="ignore"):
        ux, uy = uu / speed, vv / speed
    if aspect == "equal":
        ax.quiver(xs[ok], ys[ok], ux[ok], uy[ok], angles="xy", scale_units="xy",
                  scale=1.0 / (0.8 * step_c * panel.f_cols * res), pivot="middle", color="k", width=0.002,
                  headwidth=4)
    else:
        ax.quiver(xs[ok], ys[ok], ux[ok], uy[ok], angles="uv", scale_units="width",
                  scale=2.5 * arrows_per_axis, pivot="middle", color="k", width=0.0015, headwidth=4)


def figure_risk_map(risk_path: Path | BandReader, hotspots, path: Path, *, units: ReportUnits | None = None,
                    max_cells: int | None = None, tiles: list | None = None) -> tuple[Path, dict]:
    """H_R per cell and its film part in the classes of the QGIS style, hotspots outlined (and a zoom on hotspot 1).

    Panels: the total H_R over the whole grid, the film part (hydroplaning proper)
    over the whole grid, and the film part in a 50 m window around hotspot 1.  The
    same classes colour both quantities, so a cell is never redder in the film panel
    than in the total.  Hotspot outlines take the colour of their mechanism.

    Parameters
    ----------
    risk_path : Path or BandReader
        risk.tif (bands ``hydroplaning_risk`` and ``hydroplaning_risk_film``), or a reader
        of it (whose kept statistics and panels are not read again; *tiles* is then its own).
    hotspots : GeoDataFrame or None
        The ``hotspots`` layer of risk.gpkg.
    units : ReportUnits
        Unit of the zoom window's length in its title.
    max_cells : int, optional
        Pool a whole-grid panel with more cells than this (block maximum).
    tiles : list of Tile, optional
        Tiles holding every cell of risk.tif with a value (the lanes' footprint,
        :func:`hydrorisk_gis.report.build.lane_tiles`): only they are read; the figure is
        the same.

    Returns
    -------
    path, data
        *data*: ``{"panels": [Panel], "titles": [panel titles]}``.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D

    from hydrorisk_gis.io.qgis_styles import risk_ramp

    units = units or ReportUnits("si")
    reader = risk_path if isinstance(risk_path, BandReader) else BandReader(risk_path, what="risk raster", tiles=tiles)
    grid = reader.grid
    film = "hydroplaning_risk_film" if reader.has("hydroplaning_risk_film") else None
    ramp = risk_ramp()
    cmap = ListedColormap(ramp.colors)
    norm = BoundaryNorm(ramp.breaks, cmap.N)
    whole = (0, grid.height, 0, grid.width)
    # one pass for the extent of H_R and both whole-grid panels (kept by the reader)
    fr, fc = decimation(grid.height, grid.width, max_cells)
    reader.scan(stats=["hydroplaning_risk"], pooled={b: "max" for b in ("hydroplaning_risk", film) if b},
                f_rows=fr, f_cols=fc)
    specs = [("hydroplaning_risk", whole, "H_R, all mechanisms — whole grid")]
    focus = film or "hydroplaning_risk"
    if film:
        specs.append((film, whole, "film part of H_R (hydroplaning) — whole grid"))
    if hotspots is not None and len(hotspots):
        top = hotspots.sort_values("rank").iloc[0]
        col = (float(top["peak_x"]) - grid.transform.c) / grid.transform.a
        row = (float(top["peak_y"]) - grid.transform.f) / grid.transform.e
        centre = (int(row), int(col))
        half = int(round(ZOOM_HALF_M / grid.resolution_m))
        candidate = zoom_window(grid, centre, half)
        near = reader.window(["hydroplaning_risk"], *candidate)["hydroplaning_risk"]
        zoom = tuple(int(v) for v in valid_window(np.isfinite(near), centre, half, origin=candidate[::2],
                                                  shape=grid.shape))
        bbox = reader.stats("hydroplaning_risk")["bbox"] or whole
        if zoom != tuple(bbox):
            what = "film part" if film else "H_R"
            specs.append((focus, zoom, f"{what}: zoom on hotspot 1 ({units.fmt_length(2 * ZOOM_HALF_M)} window)"))
    fig = new_figure(10.0, 1.0 + 3.3 * len(specs))
    axes = [fig.add_subplot()] if len(specs) == 1 else list(fig.subplots(len(specs), 1))
    colours = mechanism_colours()
    rings, ring_colours = [], []
    if hotspots is not None and len(hotspots):
        mechanisms = hotspots["mechanism"] if "mechanism" in hotspots.columns else [None] * len(hotspots)
        for geom, mech in zip(hotspots.geometry, mechanisms):
            for poly in getattr(geom, "geoms", [geom]):
                rings.append(np.asarray(poly.exterior.coords))
                ring_colours.append(colours.get(mech, "k") if isinstance(mech, str) else "k")
    image = None
    panels = []
    for ax, (band, window, title) in zip(axes, specs):
        panel, _ = read_panel(reader, band, window, title, max_cells=max_cells)
        panels.append(panel)
        r0, r1, c0, c1 = window
        extent = panel.extent(grid)
        aspect, note = aspect_for(grid, r0, r1, c0, c1)
        image = ax.imshow(np.ma.masked_invalid(panel.values), cmap=cmap, norm=norm, extent=extent,
                          interpolation="nearest", aspect=aspect)
        if rings:
            ax.add_collection(LineCollection(rings, colors=ring_colours, linewidths=1.1))
            for rank, geom in zip(hotspots["rank"], hotspots.geometry):
                c = geom.representative_point()
                inside = extent[0] <= c.x <= extent[1] and extent[2] <= c.y <= extent[3]
                if int(rank) <= 10 and inside:
                    ax.annotate(str(int(rank)), (c.x, c.y), fontsize=8, ha="center", va="center", color="k",
                                bbox={"boxstyle": "circle,pad=0.15", "fc": "white", "ec": "k", "lw": 0.5})
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_xlabel("easting (m)")
        ax.set_ylabel("northing (m)")
        ax.ticklabel_format(useOffset=False, style="plain")
        ax.set_title(f"{title}{note}{pooling_note(panel)}", fontsize=9)
    if rings:
        shown = [m for m in ("film", "wet_grip", "dry") if colours[m] in ring_colours]
        axes[0].legend([Line2D([], [], color=colours[m], lw=2) for m in shown],
                       [f"hotspot: {MECHANISM_LABELS[m]}" for m in shown], fontsize=7, loc="upper right")
    fig.suptitle("Hydroplaning risk H_R per cell (probability per pass); hotspots outlined by mechanism, "
                 "top 10 numbered by rank", fontsize=10)
    cbar = fig.colorbar(image, ax=axes, label=ramp.quantity, spacing="uniform", shrink=0.9)
    cbar.set_ticks(ramp.breaks)
    cbar.set_ticklabels([f"{b:g}" for b in ramp.breaks])
    return save_png(fig, path), {"panels": panels, "titles": [ax.get_title() for ax in axes]}
