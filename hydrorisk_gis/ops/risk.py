"""The risk stage: hydroplaning risk H_R per cell (Eq. 14) from the potential stack.

H_R = Σ_v Σ_w H_P·P(V)·P(W|S) (seed Eq. 14, ``kernels.hydroplaning_risk``) per cell and
operating scenario, with its dry, wet-grip and film parts (:func:`risk_by_mechanism`),
which add up to it; H_P comes from ``potential.tif`` (:mod:`hydrorisk_gis.ops.potential`),
P(V) from the fleet, P(W|S) from ``rain_classes.tif``.

:func:`risk_raster` writes ``work/risk.tif`` (bands: ``io.contracts.RISK``) tile by tile
through the stage recipe of :mod:`hydrorisk_gis.ops.blocks` (:func:`risk_tile` is the
picklable task; tiles without a potential are skipped) and a JSON (``work/risk.json``)
with the worst cells' envelope inputs (seed Fig. 5) and the fleet's α, β (seed Fig. 2).
The worst cells are recomputed from the inputs potential.tif records; the command
checks them against the files its rule declares (:func:`check_recorded_inputs`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import rasterio

from hydrorisk_gis.errors import ConfigError, DataFileError, GridMismatchError, InvalidArgumentError
from hydrorisk_gis.io.atomic import atomic_output, write_json
from hydrorisk_gis.io.contracts import hp_band, mechanism_band, risk_band_names
from hydrorisk_gis.io.rasters import (DECODE_THREADS, GridSpec, gdal_cache, open_raster, read_grid_spec,
                                      require_same_grid)
from hydrorisk_gis.kernels.friction import MECHANISMS
from hydrorisk_gis.kernels.sums import ExactSum
from hydrorisk_gis.ops.potential import (DEFAULT_TILE_COLS, PotentialInputs, evaluate_cells, load_block,
                                         read_potential_inputs, stage_cache_mb, stage_profile)

log = logging.getLogger(__name__)

__all__ = ["risk_by_mechanism", "risk_band_names", "risk_raster", "risk_tile", "RiskTileSpec",
           "check_recorded_inputs", "figure_worst_cells", "worst_cell_details", "RANK_WORST_BY",
           # the potential stage's names, imported here by older callers
           "PotentialInputs", "evaluate_cells", "load_block", "read_potential_inputs"]


def check_recorded_inputs(inputs: PotentialInputs, *, potential: str | Path, operating=None, surface=None, mpd=None,
                          wft: dict | None = None) -> None:
    """Refuse a potential.tif whose recorded inputs are not the files given.

    The risk stage recomputes its worst cells from the operating, surface, MPD and WFT
    rasters that potential.tif records (tag ``hydrorisk_potential_inputs``). The
    Snakemake rule declares those files; this check makes sure they are the ones the
    stack was computed from (paths compared after resolving), so a rule can never read
    a file it did not declare. ``None`` skips a check.
    """
    def same(a, b):
        return Path(a).resolve() == Path(b).resolve()

    given = [("operating raster (--operating)", inputs.operating, operating),
             ("surface raster (--surface)", inputs.surface, surface), ("MPD raster (--mpd)", inputs.mpd, mpd)]
    recorded_wft = {w.name: w.path for w in inputs.wft_classes if w.path is not None}
    if wft is not None:
        if set(wft) != set(recorded_wft):
            raise InvalidArgumentError(f"--wft classes {sorted(wft)} are not those of '{potential}' "
                                       f"({sorted(recorded_wft)}); pass one --wft NAME PATH per rain class it used")
        given += [(f"WFT raster of class '{n}' (--wft)", recorded_wft[n], wft[n]) for n in sorted(wft)]
    for what, recorded, path in given:
        if path is not None and not same(recorded, path):
            raise InvalidArgumentError(f"'{potential}' was computed from the {what.split(' (')[0]} '{recorded}', not "
                                       f"'{path}' ({what.split('(')[1][:-1]}); rerun `hydrorisk potential` with it or "
                                       "pass the file the stack used")


def risk_by_mechanism(h_p, p_vehicle, p_wft, mechanism) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 14 and its split into the three friction mechanisms (DESIGN §5).

    H_R = Σ_V Σ_W H_P·P(V)·P(W|S) (seed Eq. 14, ``kernels.hydroplaning_risk``, which
    checks the probabilities); part m is the same sum over the WFT classes whose
    mechanism in that cell is m (0 dry, 1 wet grip, 2 film). The mechanisms partition
    the WFT classes of each cell, so the three parts add up to H_R.

    Parameters
    ----------
    h_p : ndarray, shape (V, W, N)
    p_vehicle : ndarray, shape (V,)
    p_wft : ndarray, shape (W, N)
    mechanism : ndarray of int, shape (W, N)
        Codes 0, 1, 2 per WFT class and cell.

    Returns
    -------
    total : ndarray, shape (N,)
    parts : ndarray, shape (3, N)
        Dry, wet-grip and film parts of H_R.
    """
    from hydrorisk_gis import kernels as k

    h_p = np.asarray(h_p, dtype=float)
    mechanism = np.asarray(mechanism)
    total = np.asarray(k.hydroplaning_risk(h_p, p_vehicle, p_wft), dtype=float)
    by_class = np.einsum("vwn,v->wn", h_p, np.asarray(p_vehicle, dtype=float)) * np.asarray(p_wft, dtype=float)
    parts = np.stack([np.where(mechanism == m, by_class, 0.0).sum(axis=0) for m in range(len(MECHANISMS))])
    return total, parts


RANK_WORST_BY = ("film", "total")


@dataclass(frozen=True)
class RiskTileSpec:
    """What :func:`risk_tile` needs besides the tile: paths, band indices and the fleet (plain data)."""

    potential: Path
    rain_classes: Path
    hp_index: tuple[int, ...]  # 1-based bands of potential.tif, order (scenario, vehicle, class)
    mech_index: tuple[int, ...]  # 1-based mechanism bands, per class
    p_index: tuple[int, ...]  # 1-based p_<class> bands of rain_classes.tif
    extra_index: tuple[int, ...]  # 1-based min_pm_g__<primary>, grade, cross_slope of potential.tif
    scenarios: tuple[str, ...]
    n_vehicles: int
    p_vehicle: tuple[float, ...]
    i_primary: int
    out_names: tuple[str, ...]
    worst_cells: int
    rank_worst_by: str


def risk_tile(spec: RiskTileSpec, tile) -> dict:
    """One tile of risk.tif: the task of the stage recipe (:mod:`hydrorisk_gis.ops.blocks`).

    Opens potential.tif and rain_classes.tif by path inside the task (picklable with
    :func:`functools.partial`). Returns ``values`` (float32, (bands, nr, nc)), ``cells``,
    per-scenario ``stats`` (exact sums :class:`~hydrorisk_gis.kernels.sums.ExactSum`,
    maxima) and ``best`` (the tile's worst cells, grid row and column).
    """
    out_names = spec.out_names
    band = {name: i for i, name in enumerate(out_names)}
    n_s, n_v, n_w = len(spec.scenarios), spec.n_vehicles, len(spec.mech_index)
    p_vehicle = np.asarray(spec.p_vehicle)
    win = tile.window
    ncell = tile.nr * tile.nc
    with open_raster(spec.potential, decode_threads=DECODE_THREADS) as psrc, \
            open_raster(spec.rain_classes, decode_threads=DECODE_THREADS) as rsrc:
        # every band in one read: a pixel-interleaved block is decoded once, not once per band
        stack = psrc.read(list(spec.hp_index + spec.mech_index + spec.extra_index), window=win)
        pw = rsrc.read(list(spec.p_index), window=win).astype(np.float64).reshape(n_w, -1)
    n_hp = len(spec.hp_index)
    hp = stack[:n_hp].astype(np.float64).reshape(n_s, n_v, n_w, -1)
    mech = stack[n_hp:n_hp + n_w].astype(np.float64).reshape(n_w, -1)
    extra = [b.ravel() for b in stack[n_hp + n_w:]]
    valid = (np.all(np.isfinite(hp.reshape(-1, hp.shape[-1])), axis=0) & np.all(np.isfinite(pw), axis=0)
             & np.all(np.isin(mech, (0, 1, 2)), axis=0))
    idx = np.flatnonzero(valid)
    block = np.full((len(out_names), ncell), np.nan, dtype=np.float32)
    stats = {s: {"sum": ExactSum(), "max": 0.0, "sum_parts": [ExactSum() for _ in MECHANISMS], "max_film": 0.0}
             for s in spec.scenarios}
    best = []
    if idx.size:
        pw_v = pw[:, idx]
        sums = pw_v.sum(axis=0)
        if np.any(np.abs(sums - 1) > 1e-6):
            j = int(np.argmax(np.abs(sums - 1)))
            raise DataFileError(
                f"'{spec.rain_classes}': the class probabilities at row {tile.r0 + idx[j] // tile.nc}, column "
                f"{tile.c0 + idx[j] % tile.nc} sum to {sums[j]:.6f}, not 1 — the rain-class raster does not "
                "cover exactly the WFT classes (dry + rain classes); rerun rain-classes")
        pw_v = pw_v / sums  # remove float32 round-off so Eq. 14's check is exact
        mech_v = mech[:, idx].astype(np.int8)
        parts_primary = None
        for i_s, s in enumerate(spec.scenarios):
            h_r, parts = risk_by_mechanism(hp[i_s][:, :, idx], p_vehicle, pw_v, mech_v)
            block[band[f"hydroplaning_risk_{s}"], idx] = h_r
            block[band[f"hydroplaning_risk_film_{s}"], idx] = parts[2]
            st = stats[s]
            st["sum"].add(h_r)
            st["max"] = max(st["max"], float(h_r.max()))
            for i_m, part_sum in enumerate(st["sum_parts"]):
                part_sum.add(parts[i_m])
            st["max_film"] = max(st["max_film"], float(parts[2].max()))
            if i_s == spec.i_primary:
                total_primary, parts_primary = h_r, parts
        contrib = hp[spec.i_primary][:, :, idx] * p_vehicle[:, None, None] * pw_v[None]
        block[band["hydroplaning_risk"], idx] = total_primary
        for m, name in enumerate(MECHANISMS):
            block[band[f"hydroplaning_risk_{name}"], idx] = parts_primary[m]
        dominant_mech = np.argmax(parts_primary, axis=0)
        block[band["dominant_mechanism"], idx] = dominant_mech
        dominant_w = np.argmax(contrib.sum(axis=0), axis=0)
        dominant_v = np.argmax(contrib.sum(axis=1), axis=0)
        block[band["dominant_rain_class"], idx] = dominant_w
        block[band["dominant_vehicle_class"], idx] = dominant_v
        for name, values in zip(("min_pm_g", "grade", "cross_slope"), extra):
            block[band[name], idx] = values[idx]
        key = parts_primary[2] if spec.rank_worst_by == "film" else total_primary
        # ties keep the tile's row-major order, which is the grid's (row, col) order within the tile
        order = np.lexsort((-total_primary, -key))[:spec.worst_cells]
        best = [{"key": float(key[j]), "row": tile.r0 + int(idx[j] // tile.nc), "col": tile.c0 + int(idx[j] % tile.nc),
                 "total": float(total_primary[j]), "parts": [float(v) for v in parts_primary[:, j]],
                 "dominant_mechanism": int(dominant_mech[j]), "dominant_vehicle": int(dominant_v[j]),
                 "dominant_wft": int(dominant_w[j])} for j in order]
    return {"values": block.reshape(len(out_names), tile.nr, tile.nc), "cells": int(idx.size), "stats": stats,
            "best": best}


def risk_raster(out_path: str | Path, json_path: str | Path, *, potential: str | Path, rain_classes: str | Path,
                inputs: PotentialInputs | None = None, primary: str | None = None, worst_cells: int = 5,
                block_rows: int = 256, worst_json_path: str | Path | None = None,
                rank_worst_by: str = "film", workers: int = 1, tile_cols: int = DEFAULT_TILE_COLS,
                scheduler=None, min_tile_cells: int = 0) -> dict:
    """Write ``risk.tif`` (Eq. 14 per scenario, split into mechanisms) and ``risk.json``.

    Bands (:func:`risk_band_names`): ``hydroplaning_risk`` (total, primary scenario);
    ``hydroplaning_risk_dry``, ``hydroplaning_risk_wet_grip``,
    ``hydroplaning_risk_film`` (its three parts, which add up to it);
    ``hydroplaning_risk_<scenario>`` and ``hydroplaning_risk_film_<scenario>`` for
    each scenario; ``min_pm_g`` (primary); ``dominant_rain_class`` (index into the WFT
    classes, 0 = dry); ``dominant_vehicle_class`` (index into the fleet);
    ``dominant_mechanism`` (0 dry, 1 wet grip, 2 film: the largest part); ``grade``,
    ``cross_slope``. The JSON lists the classes, fleet α/β, per scenario ``mean``,
    ``max``, ``mean_dry``, ``mean_wet_grip``, ``mean_film``, ``max_film`` and, for the
    worst cells (ranked by the film part of the primary scenario, or by the total with
    ``rank_worst_by="total"``), every input of the envelope (seed Fig. 5).
    *worst_json_path* also writes the worst cells in the form the report's PE/PM figure
    reads (``{"scenario", "cells": [{"vehicle_class", "alpha", "beta",
    "required_a_brk_g", "required_a_y_g", "envelopes": [...]}]}``).

    The grid is cut into row blocks of *block_rows* rows and tiles of *tile_cols*
    columns (0 = full width), each bounded to ~2²⁴ H_P values
    (:func:`~hydrorisk_gis.ops.blocks.stage_tiles`), run by *scheduler*
    (:class:`hydrorisk_gis.ops.blocks.Scheduler`, default threads with *workers*
    threads); tiles where potential.tif has no block (sparse) are skipped, and the tiles are written block by
    block (:class:`~hydrorisk_gis.ops.blocks.BlockWriter`). risk.tif is the same byte for
    byte, and risk.json's sums (exact, ``kernels.sums``) the same, whatever the
    scheduler, *workers* and *tile_cols*. *min_tile_cells* widens the tiles of short
    row blocks (:func:`hydrorisk_gis.ops.blocks.tile_columns`; the command passes
    :data:`~hydrorisk_gis.ops.blocks.MIN_TILE_CELLS`).
    """
    from hydrorisk_gis.ops.blocks import BlockWriter, Scheduler, TileRunner, run_tiles, stage_tiles, with_blocks

    t0 = time.perf_counter()
    if rank_worst_by not in RANK_WORST_BY:
        raise InvalidArgumentError(f"rank_worst_by must be one of {RANK_WORST_BY}, got {rank_worst_by!r}")
    potential, rain_classes = Path(potential), Path(rain_classes)
    if inputs is None:
        inputs = read_potential_inputs(potential)
    grid = read_grid_spec(potential, what="potential raster")
    require_same_grid(grid, read_grid_spec(rain_classes, what="rain-class raster"), name_a=f"potential '{potential}'",
                      name_b=f"rain-class raster '{rain_classes}'")
    with open_raster(potential) as src:
        meta = json.loads(src.tags().get("hydrorisk_potential", "null") or "null")
        pnames = [d or "" for d in src.descriptions]
    if meta is None:
        raise DataFileError(f"'{potential}' has no hydrorisk_potential metadata; rerun `hydrorisk potential`")
    vehicles = [v["name"] for v in inputs.fleet["classes"]]
    if vehicles != meta["vehicles"]:
        raise GridMismatchError(f"fleet classes {vehicles} differ from those of '{potential}' ({meta['vehicles']}); "
                                "rerun `hydrorisk potential` with this fleet")
    classes = meta["wft_classes"]
    missing = [mechanism_band(c) for c in classes if mechanism_band(c) not in pnames]
    if missing:
        raise DataFileError(f"'{potential}' has no friction-mechanism band(s) {missing} (written before the "
                            "dry / wet-grip / film split); rerun `hydrorisk potential`")
    scenarios = [s["name"] for s in meta["scenarios"]]
    primary = primary or scenarios[0]
    if primary not in scenarios:
        raise ConfigError(f"primary scenario '{primary}' is not one of {scenarios}")
    with open_raster(rain_classes) as src:
        rnames = [d or "" for d in src.descriptions]
    p_bands = [f"p_{c}" for c in classes]
    missing = [b for b in p_bands if b not in rnames]
    if missing:
        raise GridMismatchError(f"rain-class raster '{rain_classes}' lacks band(s) {missing} for WFT classes {classes}; "
                                "make rain.classes and the WFT solves agree")
    p_vehicle = [float(v["share"]) for v in inputs.fleet["classes"]]
    out_names = risk_band_names(scenarios)
    n_s, n_v, n_w = len(scenarios), len(vehicles), len(classes)
    spec = RiskTileSpec(
        potential=potential.resolve(), rain_classes=rain_classes.resolve(),  # absolute: any worker can open them
        hp_index=tuple(pnames.index(hp_band(s, v, w)) + 1 for s in scenarios for v in vehicles for w in classes),
        mech_index=tuple(pnames.index(mechanism_band(w)) + 1 for w in classes),
        p_index=tuple(rnames.index(b) + 1 for b in p_bands),
        extra_index=tuple(pnames.index(b) + 1 for b in (f"min_pm_g__{primary}", "grade", "cross_slope")),
        scenarios=tuple(scenarios), n_vehicles=n_v, p_vehicle=tuple(p_vehicle), i_primary=scenarios.index(primary),
        out_names=tuple(out_names), worst_cells=worst_cells, rank_worst_by=rank_worst_by)
    # tiles of at most ~8 M H_P values (64 MiB as float64; a task holds a few arrays that size)
    blocks = stage_tiles(grid.height, grid.width, block_rows=block_rows, tile_cols=tile_cols,
                         values_per_cell=n_s * n_v * n_w, max_values=1 << 23, min_cells=min_tile_cells)
    # a tile is computed where potential.tif has a block (it is sparse off the lanes): no block is
    # decoded to decide, and a tile whose blocks hold no potential gives nodata and adds nothing
    keep = with_blocks(potential, [t for row in blocks for t in row])
    best: list[dict] = []  # the worst cells so far
    # exact sums: the means in risk.json do not follow the blocks, tiles or scheduler (kernels.sums)
    stats = {s: {"sum": ExactSum(), "max": 0.0, "sum_parts": [ExactSum() for _ in MECHANISMS], "max_film": 0.0}
             for s in scenarios}
    n_cells = 0
    with atomic_output(out_path) as tmp, gdal_cache(stage_cache_mb(potential, tiles_in_flight=2 * max(1, int(workers)) + 1)):
        with rasterio.open(tmp, "w", **stage_profile(grid, len(out_names))) as dst:
            for i, name in enumerate(out_names, start=1):
                dst.set_band_description(i, name)
            dst.update_tags(dominant_rain_class=json.dumps(dict(enumerate(classes))),
                            dominant_vehicle_class=json.dumps(dict(enumerate(vehicles))),
                            dominant_mechanism=json.dumps(dict(enumerate(MECHANISMS))), primary_scenario=primary)
            out = BlockWriter(dst, dtype=np.float32)
            with TileRunner(scheduler or Scheduler(workers=workers)) as runner:
                for tile, res in run_tiles(partial(risk_tile, spec), blocks, runner=runner, label="risk", keep=keep):
                    out.put(tile, None if res is None else res["values"])
                    if res is None:
                        continue
                    n_cells += res["cells"]
                    for s, part in res["stats"].items():
                        st = stats[s]
                        st["sum"] += part["sum"]
                        st["max"] = max(st["max"], part["max"])
                        for total, add in zip(st["sum_parts"], part["sum_parts"]):
                            total += add
                        st["max_film"] = max(st["max_film"], part["max_film"])
                    best = sorted(best + res["best"],
                                  key=lambda c: (-c["key"], -c["total"], c["row"], c["col"]))[:worst_cells]
            out.close()
        if n_cells == 0:
            raise DataFileError("no pavement cell has both potentials and rain-class probabilities; check the inputs")
    summary = {
        "primary_scenario": primary,
        "scenarios": meta["scenarios"],
        "wft_classes": classes,
        "mechanisms": list(MECHANISMS),
        "vehicle_classes": [{"name": v["name"], "share": v["share"], "alpha": v["alpha"], "beta": v["beta"],
                             "tire_pressure_kpa": v["tire_pressure_kpa"], "tread_depth_mm": v["tread_depth_mm"],
                             "vp_model": v.get("vp_model") or meta.get("vp_model")}
                            for v in inputs.fleet["classes"]],
        "vp_model": meta.get("vp_model"),
        "wet_grip_max_mm": meta.get("wet_grip_max_mm"),
        "footprint": meta.get("footprint"),
        "speed_spread": meta.get("speed_spread"),
        "cells": n_cells,
        "hydroplaning_risk": {s: {"mean": st["sum"].value / n_cells, "max": st["max"],
                                  **{f"mean_{m}": st["sum_parts"][i].value / n_cells
                                     for i, m in enumerate(MECHANISMS)},
                                  "max_film": st["max_film"]} for s, st in stats.items()},
        "bands": out_names,
        "rank_worst_by": rank_worst_by,
        "worst_cells": worst_cell_details(best, inputs, grid, classes),
        "wall_s": time.perf_counter() - t0,
    }
    write_json(json_path, summary)
    if worst_json_path is not None:
        write_json(worst_json_path, figure_worst_cells(summary, inputs))
    return summary


def figure_worst_cells(summary: dict, inputs: PotentialInputs) -> dict:
    """The worst cells for the PE/PM figure: the dominant vehicle's envelope per WFT class."""
    primary = summary["primary_scenario"]
    a_brk = next(s["a_brk_g"] for s in summary["scenarios"] if s["name"] == primary)
    vehicles = {v["name"]: v for v in inputs.fleet["classes"]}
    cells = []
    for rank, cell in enumerate(summary["worst_cells"], start=1):
        veh = cell["dominant_vehicle_class"]
        envelopes = []
        for c in cell["classes"]:
            if c["vehicle"] != veh:
                continue
            sc = next(s for s in c["scenarios"] if s["name"] == primary)
            envelopes.append({"rain_class": c["wft_class"], "wft_mm": c["wft_mm"], "speed_kmh": c["speed_kmh"],
                              "mechanism": c["mechanism"],
                              "semi_axis_brk_g": c["mu_x"] + cell["tan_grade"],
                              "semi_axis_y_g": c["mu_y"] + cell["tan_cross"],
                              "mu_x": c["mu_x"], "mu_y": c["mu_y"], "required_a_y_g": c["a_y_g"],
                              "pm_g": sc["pm_g"], "h_p": sc["h_p"], "h_p_mean_speed": sc["h_p_mean_speed"]})
        dominant = next((e for e in envelopes if e["rain_class"] == cell["dominant_rain_class"]), envelopes[-1])
        cells.append({"rank": rank, "x": cell["x"], "y": cell["y"], "row": cell["row"], "col": cell["col"],
                      "hydroplaning_risk": cell["hydroplaning_risk"],
                      "hydroplaning_risk_film": cell["hydroplaning_risk_film"],
                      "dominant_mechanism": cell["dominant_mechanism"], "vehicle_class": veh,
                      "alpha": vehicles[veh]["alpha"], "beta": vehicles[veh]["beta"],
                      "tan_grade": cell["tan_grade"], "tan_cross": cell["tan_cross"],
                      "required_a_brk_g": a_brk, "required_a_y_g": dominant["required_a_y_g"],
                      "dominant_rain_class": cell["dominant_rain_class"], "envelopes": envelopes})
    return {"scenario": primary, "ranked_by": summary.get("rank_worst_by", "film"), "cells": cells}


def worst_cell_details(best: list[dict], inputs: PotentialInputs, grid: GridSpec,
                       classes: list[str]) -> list[dict]:
    """Envelope inputs at the worst cells (recomputed with :func:`evaluate_cells`)."""
    out = []
    for cand in best:
        row, col = cand["row"], cand["col"]
        cells = load_block(inputs, grid, row, 1, col, 1)  # a cell's values do not follow its window
        j = np.flatnonzero(cells["cols"] == col)
        if j.size == 0:
            continue
        one = {key: (val[..., j] if isinstance(val, np.ndarray) else val) for key, val in cells.items()}
        res = evaluate_cells(one, inputs, detail=True)
        x, y = grid.transform @ (col + 0.5, row + 0.5)
        cell = {"row": row, "col": col, "x": x, "y": y, "hydroplaning_risk": cand["total"],
                **{f"hydroplaning_risk_{m}": cand["parts"][i] for i, m in enumerate(MECHANISMS)},
                "dominant_mechanism": MECHANISMS[cand["dominant_mechanism"]],
                "speed_kmh": float(one["speed_kmh"][0]), "curvature_1_m": float(one["curvature_1_m"][0]),
                "tan_grade": float(res["tan_grade"][0]), "tan_cross": float(res["tan_cross"][0]),
                "mpd_mm": float(one["mpd_mm"][0]),
                "dominant_vehicle_class": inputs.fleet["classes"][cand["dominant_vehicle"]]["name"],
                "dominant_rain_class": classes[cand["dominant_wft"]], "classes": []}
        for iv, veh in enumerate(inputs.fleet["classes"]):
            for iw, w in enumerate(classes):
                cell["classes"].append({
                    "vehicle": veh["name"], "wft_class": w, "wft_mm": float(one["wft_mm"][iw][0]),
                    "mechanism": MECHANISMS[int(res["mechanism"][iw, 0])],
                    "speed_kmh": float(res["speed_kmh"][iv, iw, 0]), "v_p_kmh": _num(res["v_p_kmh"][iv, iw, 0]),
                    "mu_x": float(res["mu_x"][iv, iw, 0]), "mu_y": float(res["mu_y"][iv, iw, 0]),
                    "a_y_g": float(res["a_y_g"][iv, iw, 0]),
                    "scenarios": [{"name": s.name, "a_brk_g": s.a_brk_g, "pm_g": float(res["pm_g"][i_s, iv, iw, 0]),
                                   "h_p": float(res["h_p"][i_s, iv, iw, 0]),
                                   "h_p_mean_speed": float(res["h_p_mean_speed"][i_s, iv, iw, 0])}
                                  for i_s, s in enumerate(inputs.scenarios)],
                })
        out.append(cell)
    return out


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None
