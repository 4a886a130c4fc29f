"""Manning's n per surface type, and the n raster of the WFT solves (DESIGN §4.1, §7.2).

The roughness of rain-impacted sheet flow belongs to the surface type, not to the
network: FDOT's hydroplaning guidance (FDOT Roadway Design Office, *Design Guidance:
Hydroplaning Risk Analysis*, 2014, the guidance of the HP program) tabulates the
pavements PAVDRN's calculations rest on:

=========  ===========  ===========
type       MTD (mm)     Manning n
=========  ===========  ===========
PCC        0.91         0.031
DGAC       0.91         0.0327
OGAC       1.5          0.0355
=========  ===========  ===========

(PCC Portland-cement concrete, DGAC dense-graded and OGAC open-graded asphalt
concrete.)  No published n was found for stone-matrix asphalt or chip seal; the
defaults below are *derived*, not sourced:

- SMA 0.0341: linear in MTD between FDOT's two asphalts (0.0327 at 0.91 mm, 0.0355 at
  1.5 mm) at MTD 1.2 mm, the middle of that range — SMA's coarse, gap-graded
  macrotexture lies between DGAC's and OGAC's;
- CHIPSEAL 0.0355: OGAC's, the roughest FDOT value (a chip seal's macrotexture is at
  least OGAC's; the table is not extrapolated beyond its range).

``UNKNOWN`` gets DGAC's value (the commonest FDOT surface, and the middle of the
table).  Measured values always win: give ``mannings_n`` per surface type in the
config.  0.015, the former single default, is the value commonly used for smooth
asphalt without macrotexture (not re-checked against a table here); with it kinematic
films on textured pavement come out several times thinner than Gallaway's
(docs/model.md, tests/test_validation_film.py).

:func:`write_mannings_n_raster` maps the ``surface_code`` band of ``operating.tif``
(lane cells) through the table; every other cell (paved shoulders, and the ground
when the WFT solve is not masked) gets ``off_lane_mannings_n`` — the solvers need a
finite n on every cell of their domain, which is the pavement mask (lanes and
shoulders) or the whole grid.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import rasterio
from rasterio.windows import Window

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.io.atomic import atomic_output
from hydrorisk_gis.io.rasters import GridSpec, gdal_cache, gtiff_profile, open_raster
from hydrorisk_gis.kernels.roughness import (DEFAULT_MANNINGS_N, DERIVED_MANNINGS_N, FDOT_MANNINGS_N,  # noqa: F401
                                             FDOT_MTD_MM, default_mannings_n)

log = logging.getLogger(__name__)

#: Band name of ``mannings_n.tif``.
MANNINGS_N_BAND = "mannings_n"
#: Upper bound accepted for n (s·m^(−1/3)); sheet flow on any pavement is well below.
MAX_MANNINGS_N = 0.1


def check_mannings_n(value, *, where: str) -> float:
    """*value* as a float in (0, :data:`MAX_MANNINGS_N`]; else one clear error naming *where*."""
    try:
        n = float(value)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{where}: Manning n must be a number, got {value!r}; e.g. 0.0327 "
                                   "(FDOT DGAC)") from None
    if not (math.isfinite(n) and 0.0 < n <= MAX_MANNINGS_N):
        raise InvalidArgumentError(f"{where}: Manning n must be in (0, {MAX_MANNINGS_N}] s/m^(1/3), got {value!r}; "
                                   "FDOT lists 0.031-0.0355 for textured pavements")
    return n


#: Most cells read and written at once.
WINDOW_CELLS = 1 << 22


def write_mannings_n_raster(operating_path, out_path, *, mannings_n_by_code: dict[int, float],
                            off_lane_mannings_n: float, block_rows: int = 512) -> dict:
    """Write ``mannings_n.tif`` (Float32, band ``mannings_n``) from ``operating.tif``.

    Parameters
    ----------
    operating_path : path-like
        ``operating.tif`` from ``hydrorisk operating``, with band ``surface_code``
        (integer codes on lane cells, NaN elsewhere).
    out_path : path-like
        GeoTIFF to write, on the grid of *operating_path* (= ``surface.tif``'s grid).
    mannings_n_by_code : dict int -> float, keyword-only
        Manning n (s·m^(−1/3)) of each surface code.
    off_lane_mannings_n : float, keyword-only
        n of every cell without a surface code (shoulders, off the pavement).
    block_rows : int, keyword-only
        Rows read and written at a time (memory ≈ 12 bytes × width × block_rows).

    Returns
    -------
    dict
        ``cells`` per code and off lane, ``mannings_n`` per code, ``off_lane_mannings_n``.

    Raises
    ------
    InvalidArgumentError
        A value out of range, or a lane cell whose code has no n.
    DataFileError
        *operating_path* has no ``surface_code`` band.
    """
    table = {int(code): check_mannings_n(n, where=f"surface code {code}") for code, n in mannings_n_by_code.items()}
    off_lane = check_mannings_n(off_lane_mannings_n, where="off-lane n")
    if int(block_rows) < 1:
        raise InvalidArgumentError(f"block_rows must be >= 1, got {block_rows!r}")
    codes_sorted = np.array(sorted(table), dtype=np.int64)
    n_sorted = np.array([table[c] for c in codes_sorted], dtype=np.float64)
    counts: dict[str, int] = {}
    out_path = Path(out_path)
    with open_raster(operating_path, what="operating raster") as src:
        names = list(src.descriptions)
        if "surface_code" not in names:
            raise DataFileError(f"operating raster '{operating_path}' has no band surface_code (bands: "
                                f"{', '.join(n or '?' for n in names)}); write it with 'hydrorisk operating'")
        band = names.index("surface_code") + 1
        grid = GridSpec(src.transform, src.crs, src.width, src.height)
        profile = gtiff_profile(grid, 1, dtype="float32", nodata=float("nan"))
        # GDAL's default cache (5 % of the RAM) would keep the written blocks of a wide grid: 690 MB on a
        # 4 km 45° road's 130 M-cell box (18 Dec 2026); a window's blocks are written once, in order
        with atomic_output(out_path) as tmp, gdal_cache(64), rasterio.open(tmp, "w", **profile) as dst:
            dst.set_band_description(1, MANNINGS_N_BAND)
            dst.set_band_unit(1, "s/m^(1/3)")
            rows = min(int(block_rows), max(1, WINDOW_CELLS // min(grid.width, 256)))
            # windows of at most ~4 M cells, a whole number of 256-cell blocks across: a long corridor's
            # full-width row blocks held the whole grid (955 MB at 64 km)
            cols = grid.width if rows * grid.width <= WINDOW_CELLS else max(256, WINDOW_CELLS // rows // 256 * 256)
            for window in (Window(c0, r0, min(cols, grid.width - c0), min(rows, grid.height - r0))
                           for r0 in range(0, grid.height, rows) for c0 in range(0, grid.width, cols)):
                code = src.read(band, window=window, masked=True).astype(np.float64).filled(np.nan)
                lane = np.isfinite(code)
                lane_codes = np.rint(code[lane]).astype(np.int64)
                pos = np.clip(np.searchsorted(codes_sorted, lane_codes), 0, max(len(codes_sorted) - 1, 0))
                known = (codes_sorted[pos] == lane_codes) if len(codes_sorted) else np.zeros(lane_codes.shape, bool)
                if not known.all():
                    bad = sorted(set(lane_codes[~known].tolist()))
                    raise InvalidArgumentError(
                        f"operating raster '{operating_path}' has surface_code(s) {bad} with no Manning n "
                        f"(known codes: {sorted(table)}); add them to surface_types in the config (with "
                        "mannings_n) or pass --surface-type CODE:N")
                n = np.full(code.shape, off_lane, dtype=np.float64)
                n[lane] = n_sorted[pos]
                dst.write(n.astype(np.float32), 1, window=window)
                for c, k in zip(*np.unique(lane_codes, return_counts=True)):
                    counts[str(int(c))] = counts.get(str(int(c)), 0) + int(k)
                counts["off_lane"] = counts.get("off_lane", 0) + int(np.count_nonzero(~lane))
            dst.update_tags(stage="mannings_n", off_lane_mannings_n=repr(off_lane),
                            mannings_n_by_code=",".join(f"{c}:{table[c]!r}" for c in sorted(table)),
                            source="surface_types (FDOT hydroplaning guidance 2014 defaults; docs/model.md)")
    log.info("mannings_n: %s -> %s", counts, out_path)
    return {"cells": counts, "mannings_n": {str(c): table[c] for c in sorted(table)},
            "off_lane_mannings_n": off_lane, "output": str(out_path)}
