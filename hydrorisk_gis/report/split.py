"""The H_R split by mechanism and WFT class (Eq. 14 term by term) and its bar chart.

For each WFT class (dry and every rain class) the pavement mean of Σ_V H_P·P(V)·P(W|S),
split by the friction mechanism of that class at each cell (0 dry, 1 wet grip, 2 film;
DESIGN §5), read in row blocks from ``work/potential.tif`` and ``work/rain_classes.tif``
for the run's primary scenario (risk.tif's tag) and fleet shares (fleet.json).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hydrorisk_gis.report.common import MECHANISM_LABELS, mechanism_colours, new_figure, save_png

#: Values (of all bands) read per row block: 2**23 float64 values, 64 MiB, whatever the grid's width.
_BLOCK_VALUES = 1 << 23


def block_windows(src, n_bands: int, block_values: int = _BLOCK_VALUES):
    """Windows over *src* that follow its blocks and hold at most about *block_values* values of *n_bands* bands.

    Tiled files: rows of one block row, a whole number of tiles across; striped files:
    a whole number of strips, split across when one strip of *n_bands* bands is larger.
    Every cell is in exactly one window, and a block is decoded once however the bands
    are interleaved.
    """
    from rasterio.windows import Window

    bh, bw = src.block_shapes[0]
    height, width = src.height, src.width
    per_cell = max(1, int(n_bands))
    if bw < width:  # tiled
        rows, cols = bh, bw * max(1, block_values // (bh * bw * per_cell))
    else:
        rows = bh * max(1, block_values // (bh * width * per_cell))
        cols = width if bh * width * per_cell <= block_values else max(1, block_values // (bh * per_cell))
    for r0 in range(0, height, rows):
        for c0 in range(0, width, cols):
            yield Window(c0, r0, min(cols, width - c0), min(rows, height - r0))


def _cache_mb(driver, other, n_bands: int, block_values: int, *, direct: bool = False, floor_mb: int = 64) -> int:
    """GDAL cache (MiB, at least *floor_mb*) for :func:`block_windows` over *driver* while *other* is read on the same windows.

    It holds the blocks of *driver* one window touches (a strip of all its bands, or the
    tiles of the window) and those of *other*: for a tiled *other* the tiles one window
    meets (no two windows share them, so the cache follows the window, not the grid's
    width); for a striped one a block row, whose strips several windows share.
    *direct*: *driver* is read with GDAL's decoding threads, which decode a window of
    several blocks straight into the array (:func:`hydrorisk_gis.report.grids.open_for_read`):
    the cache then holds one block of all its bands (a window of one block still goes
    through it).
    """
    bh, bw = driver.block_shapes[0]
    size = np.dtype(driver.dtypes[0]).itemsize
    if direct:
        cols = min(driver.width, bw * max(1, block_values // (bh * bw * max(1, n_bands)))) if bw < driver.width \
            else driver.width
        need = bh * min(bw, driver.width) * driver.count * size
    elif bw < driver.width:
        cols = min(driver.width, bw * max(1, block_values // (bh * bw * max(1, n_bands))))
        need = bh * cols * driver.count * size
    else:
        cols = driver.width
        need = bh * driver.width * driver.count * size
    obh, obw = other.block_shapes[0]
    osize = other.count * np.dtype(other.dtypes[0]).itemsize
    if obw < other.width:  # tiled: the tiles of one window (one more each way when the tilings do not align)
        need += (math.ceil(min(bh, other.height) / obh) + 1) * obh * min(other.width, (math.ceil(cols / obw) + 1)
                                                                          * obw) * osize
    else:
        need += obh * other.width * osize
    return max(floor_mb, int(math.ceil(1.25 * need / 2 ** 20)))


def _narrowed(win, tiles):
    """*win* cut to the columns of the *tiles* it meets (None when it meets none): the same cells with data, in the
    same order, when every cell with data is in a tile."""
    from rasterio.windows import Window

    r0, r1, c0, c1 = win.row_off, win.row_off + win.height, win.col_off, win.col_off + win.width
    hit = [t for t in tiles if t.r0 < r1 and t.r0 + t.nr > r0 and t.c0 < c1 and t.c0 + t.nc > c0]
    if not hit:
        return None
    a, b = max(c0, min(t.c0 for t in hit)), min(c1, max(t.c0 + t.nc for t in hit))
    return Window(a, r0, b - a, r1 - r0)


def wft_class_split_means(potential: Path, rain_classes: Path, shares: dict[str, float], *, scenario: str,
                          block_values: int = _BLOCK_VALUES, tiles: list | None = None) -> dict:
    """Mean over the pavement of each WFT class's part of H_R, by mechanism (Eq. 14 terms).

    Reads, in windows along the file's blocks (:func:`block_windows`, about *block_values*
    values each), the H_P bands of *scenario* (``hp__<s>__<v>__<w>``) and the
    mechanism bands (``mechanism__<w>``, 0 dry / 1 wet grip / 2 film, DESIGN §5) of
    ``potential.tif``, P(W|S) (``p_<w>``) of ``rain_classes.tif`` and the fleet shares
    P(V) *shares* (``{class: share}``, the run's fleet.json), and sums H_P·P(V)·P(W|S)
    per class and mechanism with :func:`hydrorisk_gis.ops.aggregate.wft_class_split`.
    Cells count where every H_P and P(W|S) is finite (as in the risk stage).  *tiles*
    (:class:`hydrorisk_gis.ops.blocks.Tile`, optional): tiles holding every cell with a
    finite H_P (the lanes' footprint: H_P is evaluated where ``speed_kmh`` is finite);
    the windows are cut to the columns of the tiles they meet and those meeting none are
    not read, which leaves every sum the same, to the bit.

    Returns
    -------
    dict
        ``{"scenario", "classes": [w, ...], "means": ndarray (n_wft, 3)}`` (probability
        per pass; columns dry, wet grip, film), or ``{"missing": reason}`` when the
        files cannot give the split (e.g. a potential.tif without mechanism bands).
    """
    import json

    from hydrorisk_gis.io.rasters import gdal_cache, open_raster
    from hydrorisk_gis.ops.aggregate import wft_class_split
    from hydrorisk_gis.report.grids import open_for_read, pixel_interleaved

    for path, what in ((potential, "potential.tif"), (rain_classes, "rain_classes.tif")):
        if not Path(path).is_file():
            return {"missing": f"no {what} in the work folder"}
    with open_raster(potential, what="potential raster") as src:
        meta = json.loads(src.tags().get("hydrorisk_potential", "null") or "null")
        pnames = [d or "" for d in src.descriptions]
    if not meta:
        return {"missing": f"'{potential}' has no hydrorisk_potential metadata; rerun `hydrorisk potential`"}
    classes, vehicles = list(meta["wft_classes"]), list(meta["vehicles"])
    shares_by_name = {str(k): float(v) for k, v in shares.items()}
    if scenario not in [s["name"] for s in meta.get("scenarios", [])]:
        return {"missing": f"'{potential}' has no scenario '{scenario}' (the primary scenario of risk.tif); "
                           "rerun `hydrorisk potential` and `hydrorisk risk`"}
    if set(vehicles) - set(shares_by_name):
        return {"missing": f"fleet.json lacks the classes {sorted(set(vehicles) - set(shares_by_name))} of "
                           f"'{potential}'"}
    shares = np.array([shares_by_name[v] for v in vehicles])
    hp_bands = [f"hp__{scenario}__{v}__{w}" for v in vehicles for w in classes]
    mech_bands = [f"mechanism__{w}" for w in classes]
    # the dry class is dry by definition: its mechanism band may be absent
    absent = [b for b in hp_bands + mech_bands if b not in pnames and b != "mechanism__dry"]
    if absent:
        return {"missing": f"'{potential}' has no band {absent[0]}"
                           + ("; rerun `hydrorisk potential`" if absent[0].startswith("mechanism") else "")}
    with open_raster(rain_classes, what="rain-class raster") as src:
        rnames = [d or "" for d in src.descriptions]
    if any(f"p_{w}" not in rnames for w in classes):
        return {"missing": f"'{rain_classes}' lacks a band p_<class> for the WFT classes {classes}"}
    sums = np.zeros((len(classes), 3))
    n_cells = 0
    n_read = len(hp_bands) + len(mech_bands) + len(classes)
    # GDAL's decoding threads: a window of several blocks is decoded straight into the array (grids.open_for_read)
    with open_for_read(potential) as psrc, open_for_read(rain_classes) as rsrc, \
            gdal_cache(_cache_mb(psrc, rsrc, n_read, block_values, direct=pixel_interleaved(psrc), floor_mb=16)):
        present_mech = [b for b in mech_bands if b in pnames]
        for win in block_windows(psrc, n_read, block_values):
            if tiles is not None:
                win = _narrowed(win, tiles)
                if win is None:
                    continue
            # the H_P and mechanism bands in one read: a band read alone from the pixel-interleaved
            # strips decodes them again for each band (35 of 43 s on the 1 km diagonal demo)
            stack = psrc.read([pnames.index(b) + 1 for b in hp_bands + present_mech], window=win)
            hp = stack[:len(hp_bands)].astype(np.float64).reshape(len(vehicles), len(classes), -1)
            read_mech = dict(zip(present_mech, stack[len(hp_bands):]))
            mech = np.stack([read_mech[b].ravel() if b in read_mech else np.zeros(win.height * win.width)
                             for b in mech_bands]).astype(np.float64)
            p_w = rsrc.read([rnames.index(f"p_{w}") + 1 for w in classes], window=win).astype(np.float64)
            p_w = p_w.reshape(len(classes), -1)
            ok = np.all(np.isfinite(hp.reshape(-1, hp.shape[-1])), axis=0) & np.all(np.isfinite(p_w), axis=0)
            if not ok.any():
                continue
            p_ok = p_w[:, ok] / p_w[:, ok].sum(axis=0)  # as the risk stage: remove float32 round-off
            sums += wft_class_split(hp[:, :, ok], shares, p_ok, mech[:, ok])
            n_cells += int(ok.sum())
    if n_cells == 0:
        return {"missing": "no pavement cell has both potentials and rain-class probabilities"}
    return {"scenario": scenario, "classes": classes, "means": sums / n_cells, "cells": n_cells}


def figure_hr_split(split: dict, path: Path, *, parts_mean: dict[str, float] | None = None) -> Path:
    """H_R split by mechanism for each WFT class: bars dry / wet grip / film (log scale).

    *split* is :func:`wft_class_split_means`' result; *parts_mean* the pavement means
    of risk.tif's part bands, drawn as the last group ("all classes") so that the
    per-class bars can be checked against the risk stage (their sums must match).
    """
    from hydrorisk_gis.kernels.friction import MECHANISMS

    fig = new_figure(7.5, 4.2)
    ax = fig.add_subplot()
    if "missing" in split:
        ax.axis("off")
        ax.text(0.5, 0.5, f"H_R split by WFT class not available:\n{split['missing']}", ha="center", va="center",
                wrap=True)
        return save_png(fig, path)
    colours = mechanism_colours()
    means = np.asarray(split["means"])
    groups = list(split["classes"]) + ["all classes"]
    totals = means.sum(axis=0)
    rows = np.vstack([means, totals])
    width = 0.26
    x = np.arange(len(groups))
    overall = float(totals.sum())
    floor = None
    for j, m in enumerate(MECHANISMS):
        heights = rows[:, j]
        shown = np.where(heights > 0, heights, np.nan)
        bars = ax.bar(x + (j - 1) * width, shown, width, color=colours[m], label=MECHANISM_LABELS[m])
        for rect, h in zip(bars, heights):
            if h > 0:
                floor = h if floor is None else min(floor, h)
                ax.annotate(f"{100 * h / overall:.2g} %" if overall > 0 else "", (rect.get_x() + width / 2, h),
                            ha="center", va="bottom", fontsize=6.5, rotation=90, xytext=(0, 2),
                            textcoords="offset points")
    if floor is not None:
        ax.set_yscale("log")
        ax.set_ylim(floor / 3, max(rows.max(), floor) * 20)
    ax.set_xticks(x, groups)
    ax.set_xlabel("WFT class (dry + rain classes)")
    ax.set_ylabel("mean H_R part over the pavement (probability per pass)")
    ax.grid(axis="y", alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left")
    check = ""
    if parts_mean:
        check = ("\nrisk.tif's parts (pavement means): "
                 + ", ".join(f"{MECHANISM_LABELS[m]} {parts_mean[m]:.3g}" for m in MECHANISMS if m in parts_mean))
    ax.set_title(f"H_R split by mechanism, scenario {split['scenario']}: mean H_R {overall:.3g} per pass "
                 f"(bar labels: share of it){check}", fontsize=8.5)
    return save_png(fig, path)
