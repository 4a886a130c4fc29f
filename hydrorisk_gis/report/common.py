"""Pieces every report figure shares: the figure, the atomic PNG write, windows and colours."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Labels of the friction mechanisms (DESIGN §5) in the figures and the HTML map.
MECHANISM_LABELS = {"dry": "dry", "wet_grip": "wet grip", "film": "film (hydroplaning)"}


def new_figure(width_in: float, height_in: float):
    """A matplotlib Figure (Agg, no pyplot state) at the report's 110 dpi, constrained layout."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=110, layout="constrained")


def save_png(fig, path: Path) -> Path:
    """Write *fig* as PNG to *path* atomically (a failed draw leaves no half-written file)."""
    from hydrorisk_gis.io.atomic import atomic_output

    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def window_extent(grid, r0, r1, c0, c1) -> tuple[float, float, float, float]:
    """imshow extent (left, right, bottom, top) in map units of rows r0:r1, columns c0:c1."""
    west = grid.transform.c + c0 * grid.transform.a
    north = grid.transform.f + r0 * grid.transform.e
    return west, west + (c1 - c0) * grid.transform.a, north + (r1 - r0) * grid.transform.e, north


def valid_window(mask: np.ndarray, centre: tuple[int, int], half_cells: int, *, origin: tuple[int, int] = (0, 0),
                 shape: tuple[int, int] | None = None):
    """Rows/columns (r0, r1, c0, c1) of the cells of *mask* within *half_cells* of *centre* that hold data.

    *mask* covers the grid from *origin* (row, col) on, within a grid of *shape* (default
    the mask's own); indices in and out are those of the whole grid.  When the window
    holds no data it is returned whole.
    """
    shape = mask.shape if shape is None else shape
    r, c = centre
    r0, r1 = max(0, r - half_cells), min(shape[0], r + half_cells + 1)
    c0, c1 = max(0, c - half_cells), min(shape[1], c + half_cells + 1)
    sub = mask[r0 - origin[0]: r1 - origin[0], c0 - origin[1]: c1 - origin[1]]
    rows = np.flatnonzero(sub.any(axis=1))
    cols = np.flatnonzero(sub.any(axis=0))
    if rows.size == 0:
        return r0, r1, c0, c1
    return r0 + rows[0], r0 + rows[-1] + 1, c0 + cols[0], c0 + cols[-1] + 1


def zoom_window(grid, centre: tuple[int, int], half_cells: int) -> tuple[int, int, int, int]:
    """The window of *half_cells* around *centre*, clipped to the grid (before trimming to data)."""
    r, c = centre
    return (max(0, r - half_cells), min(grid.height, r + half_cells + 1),
            max(0, c - half_cells), min(grid.width, c + half_cells + 1))


def aspect_for(grid, r0, r1, c0, c1) -> tuple[str | float, str]:
    """("equal", "") for a window near square; ("auto", note) when one side is over 6× the other."""
    height, width = (r1 - r0) * abs(grid.transform.e), (c1 - c0) * abs(grid.transform.a)
    ratio = max(height, width) / max(min(height, width), 1e-9)
    if ratio > 6:
        return "auto", " (not to scale: cross-road direction stretched)"
    return "equal", ""


def mechanism_colours() -> dict[str, str]:
    """``{mechanism: #rrggbb}``: the colours of the QGIS hotspot style (io.qgis_styles)."""
    from hydrorisk_gis.io.qgis_styles import mechanism_categories

    cats = mechanism_categories()
    return dict(zip(cats.values, cats.colors))
