"""Calibration of a finished run against a crash file (issue 13, item 1): the data side.

:func:`exposure_table_from_run` recomputes the run's performance margins at every speed
node (``ops.potential.evaluate_cells`` on the inputs stored in potential.tif) and bins them
into an :class:`~hydrorisk_gis.ops.calibrate.ExposureTable` per road section;
:func:`count_crashes` snaps the crashes (``io.crashes``) and counts the wet ones per
section; :func:`calibrate_run` fits (``ops.calibrate.fit``) and writes calibration.json,
the calibration plot, a config overlay and a calibrated fleet table. The statistics are
in :mod:`hydrorisk_gis.ops.calibrate`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.ops.calibrate import (CHI2_2_95, GROUP_BY, SEED_ALPHA_G, SEED_BETA, CalibrationResult,
                                         ExposureTable, MomentAccumulator, calibration_bins, check_part, fit,
                                         likelihood_surface, require_groups)

log = logging.getLogger(__name__)


# --- the run's exposures ----------------------------------------------------------------------

def run_paths(run_dir) -> dict:
    """The files of a finished run that the calibration reads (``results/<region>`` or its ``work``)."""
    from pathlib import Path

    run_dir = Path(run_dir)
    work = run_dir / "work" if (run_dir / "work").is_dir() else run_dir
    paths = {"work": work, "potential": work / "potential.tif", "rain_classes": work / "rain_classes.tif",
             "operating": work / "operating.tif", "segments": work / "segments.gpkg", "risk": work / "risk.tif"}
    missing = [p.name for key, p in paths.items() if key not in ("work", "risk") and not p.exists()]
    if missing:
        raise DataFileError(f"run folder '{run_dir}' has no {', '.join(missing)} under '{work}'; give the results "
                            "folder of a finished run (results/<region>, after `snakemake --cores 2`)")
    return paths


def resolve_stored(path, work):
    """A path stored in potential.tif (relative to the run's working folder) found from here."""
    from pathlib import Path

    path = Path(path)
    if path.exists():
        return path
    parts = path.parts
    if "work" in parts:
        candidate = Path(work).joinpath(*parts[len(parts) - parts[::-1].index("work"):])
        if candidate.exists():
            return candidate
    raise DataFileError(f"input '{path}' recorded in potential.tif is not found (nor under '{work}'); run the "
                        "calibration from the folder the workflow ran in, or rerun `hydrorisk potential`")


def stored_inputs(inputs, work, *, scenarios):
    """*inputs* (read from potential.tif) with every recorded file found from here and only *scenarios*."""
    return dataclasses.replace(
        inputs, operating=resolve_stored(inputs.operating, work), surface=resolve_stored(inputs.surface, work),
        mpd=resolve_stored(inputs.mpd, work),
        wft_classes=[dataclasses.replace(w, path=None if w.path is None else resolve_stored(w.path, work))
                     for w in inputs.wft_classes],
        scenarios=list(scenarios))


def pavement_blocks(inputs, grid, block_rows: int):
    """The row blocks of *grid* that hold lane cells: ``(first row, rows, cells)`` with *cells*
    the potential stage's :func:`~hydrorisk_gis.ops.potential.load_block` (``cells["index"]``:
    the lane cells' flat indices in the block), top to bottom."""
    from hydrorisk_gis.ops.potential import load_block

    for r0 in range(0, grid.height, block_rows):
        nr = min(block_rows, grid.height - r0)
        cells = load_block(inputs, grid, r0, nr)
        if cells["index"].size:
            yield r0, nr, cells


def band_rows(src, name: str, r0: int, nr: int, path) -> np.ndarray:
    """Rows r0 .. r0 + nr of the band *name* of an open raster, float64, flattened; NaN where masked."""
    from rasterio.windows import Window

    names = [d or "" for d in src.descriptions]
    if name not in names:
        raise DataFileError(f"'{path}' has no band '{name}' (bands: {names}); rerun the stage that writes it")
    return src.read(names.index(name) + 1, window=Window(0, r0, src.width, nr), masked=True).astype(
        np.float64).filled(np.nan).ravel()


def exposure_table_from_run(run_dir, *, years: float, part: str = "wet", scenario: str | None = None,
                            group_by: str = "section", block_rows: int = 64):
    """The run's expected passes by PM per group (:class:`ExposureTable`) and its segments.

    PM is recomputed at every speed node with ``ops.potential.evaluate_cells`` from the
    inputs stored in potential.tif (the file keeps H_P, not PM per class), for one
    scenario (default: the primary, the first).

    Parameters
    ----------
    run_dir : path
        ``results/<region>`` of a finished run (or its ``work`` folder).
    years : float
        Length of the crash record (years): passes = lane_aadt · 365 · years.
    part : {"wet", "film", "total"}
        Which WFT classes count as exposure (module docstring).
    group_by : {"section", "segment"}
        ``section``: all lanes and directions of a road at one station range (crash
        reports rarely know the lane); ``segment``: each lane section.

    Returns
    -------
    table : ExposureTable
        ``table.groups`` has ``group``, ``road_id``, ``part``, ``station_from_m``,
        ``station_to_m``, ``segment_ids``, ``lane_aadt`` (sum over lanes), ``cells``.
    segments : geopandas.GeoDataFrame
        The run's segments with ``group`` (−1: no traffic or no cell, not calibrated).
    """

    import geopandas as gpd
    import pandas as pd
    import rasterio
    from scipy import sparse

    from hydrorisk_gis.ops.aggregate import DAYS_PER_YEAR
    from hydrorisk_gis.ops.potential import evaluate_cells, read_potential_inputs

    check_part(part)
    if group_by not in GROUP_BY:
        raise InvalidArgumentError(f"group_by '{group_by}' must be one of {GROUP_BY}")
    if not (isinstance(years, (int, float)) and math.isfinite(years) and 0 < years <= 100):
        raise InvalidArgumentError(f"--years must be the length of the crash record in years, in (0, 100]; got {years!r}")
    t0 = time.perf_counter()
    paths = run_paths(run_dir)
    work = paths["work"]
    inputs = read_potential_inputs(paths["potential"])
    names = [sc.name for sc in inputs.scenarios]
    scenario = scenario or names[0]
    if scenario not in names:
        raise InvalidArgumentError(f"scenario '{scenario}' is not one of the run's {names}")
    inputs = stored_inputs(inputs, work, scenarios=[sc for sc in inputs.scenarios if sc.name == scenario])
    from hydrorisk_gis.io.rasters import read_grid_spec, require_same_grid

    grid = read_grid_spec(inputs.surface, what="surface raster")
    for key in ("rain_classes", "operating"):
        require_same_grid(grid, read_grid_spec(paths[key]), name_a=f"surface '{inputs.surface}'",
                          name_b=f"{key} '{paths[key]}'")

    segments = gpd.read_file(paths["segments"])
    if "lane_aadt" not in segments.columns:
        raise DataFileError(f"'{paths['segments']}' has no lane_aadt column; the network needs AADT to calibrate")
    lane_aadt = pd.to_numeric(segments["lane_aadt"], errors="coerce").to_numpy(float)
    seg_ids = segments["segment_id"].to_numpy(np.int64)
    usable = np.isfinite(lane_aadt) & (lane_aadt > 0)
    if "n_cells" in segments.columns:
        usable &= segments["n_cells"].to_numpy(float) > 0
    row_of_id = np.full(int(seg_ids.max()) + 2 if seg_ids.size else 1, -1, dtype=np.int64)
    row_of_id[seg_ids[usable]] = np.flatnonzero(usable)

    vehicles = inputs.fleet["classes"]
    p_vehicle = np.array([v["share"] for v in vehicles], dtype=float)
    classes = [w.name for w in inputs.wft_classes]
    n_w = len(classes)
    acc = MomentAccumulator(len(segments))
    cells_per_row = np.zeros(len(segments))
    risk_sums = np.zeros((4, len(segments)))  # H_R total, dry, wet grip, film (check against risk.tif)
    have_risk = paths["risk"].exists()
    with rasterio.open(paths["operating"]) as op, rasterio.open(paths["rain_classes"]) as rain, \
            (rasterio.open(paths["risk"]) if have_risk else _null()) as risk:
        for r0, nr, cells in pavement_blocks(inputs, grid, block_rows):
            idx = cells["index"]
            sid = band_rows(op, "segment_id", r0, nr, paths["operating"])[idx]
            pw = np.stack([band_rows(rain, f"p_{c}", r0, nr, paths["rain_classes"])[idx] for c in classes])
            known = np.isfinite(sid) & (sid >= 0) & (sid < row_of_id.size)
            rows = np.full(sid.shape, -1, dtype=np.int64)
            rows[known] = row_of_id[sid[known].astype(np.int64)]
            keep = (rows >= 0) & np.all(np.isfinite(pw), axis=0)
            if not keep.any():
                continue
            sub = {key: (val[..., keep] if isinstance(val, np.ndarray) and val.shape[-1:] == idx.shape else val)
                   for key, val in cells.items()}
            res = evaluate_cells(sub, inputs, pm_nodes=True)
            rows, pw = rows[keep], pw[:, keep] / pw[:, keep].sum(axis=0)
            pm = res["pm_nodes_g"][0]  # (V, W, J, N)
            node_w = res["node_weights"]
            if part == "wet":
                select = np.broadcast_to((np.arange(n_w) > 0)[:, None], pw.shape)
            elif part == "film":
                select = res["mechanism"] == 2
            else:
                select = np.ones(pw.shape, dtype=bool)
            weight = (p_vehicle[:, None, None, None] * np.where(select, pw, 0.0)[None, :, None, :]
                      * node_w[None, None, :, None])
            acc.add(np.broadcast_to(rows, pm.shape), pm, weight)
            cells_per_row += np.bincount(rows, minlength=len(segments))
            if have_risk:
                for i, band in enumerate(("hydroplaning_risk", "hydroplaning_risk_dry", "hydroplaning_risk_wet_grip",
                                          "hydroplaning_risk_film")):
                    values = band_rows(risk, band, r0, nr, paths["risk"])[idx][keep]
                    risk_sums[i] += np.bincount(rows, np.nan_to_num(values), minlength=len(segments))
    per_segment = acc.table()
    with_cells = cells_per_row > 0
    if not with_cells.any():
        require_groups(ExposureTable(None, per_segment.log_pm_centres, per_segment.moments, np.zeros(0), np.zeros(0)))

    # groups of segments, and the passes of each segment spread over its cells
    used = np.flatnonzero(with_cells)
    seg = segments.iloc[used]
    if group_by == "segment":
        keys = list(zip(seg["segment_id"].astype(int)))
    else:
        keys = list(zip(seg["road_id"].astype(str), seg["part"].astype(int), seg["station_from_m"].round(3),
                        seg["station_to_m"].round(3)))
    unique_keys = sorted(set(keys))
    group_of_key = {k: i for i, k in enumerate(unique_keys)}
    group_of_used = np.array([group_of_key[k] for k in keys], dtype=np.int64)
    passes_seg = lane_aadt[used] * DAYS_PER_YEAR * years
    scale = sparse.csr_matrix((passes_seg / cells_per_row[used], (group_of_used, used)),
                              shape=(len(unique_keys), len(segments)))
    moments = tuple(sparse.csr_matrix(scale @ m) for m in per_segment.moments)
    nonpositive = scale @ per_segment.passes_nonpositive
    passes_total = np.bincount(group_of_used, passes_seg, minlength=len(unique_keys))
    group_rows = []
    for g in range(len(unique_keys)):
        members = seg.iloc[np.flatnonzero(group_of_used == g)]
        group_rows.append({"group": g, "road_id": str(members["road_id"].iloc[0]),
                           "part": int(members["part"].iloc[0]),
                           "station_from_m": float(members["station_from_m"].min()),
                           "station_to_m": float(members["station_to_m"].max()),
                           "segment_ids": ",".join(str(int(s)) for s in members["segment_id"]),
                           "lanes": int(len(members)), "lane_aadt": float(members["lane_aadt"].sum()),
                           "cells": int(cells_per_row[members.index.to_numpy()].sum())})
    groups = pd.DataFrame(group_rows)
    segments = segments.copy()
    segments["group"] = -1
    segments.loc[segments.index[used], "group"] = group_of_used
    fleet_ab = {(v["alpha"], v["beta"]) for v in vehicles}
    meta = {"part": part, "scenario": scenario, "years": float(years), "group_by": group_by,
            "segments_used": int(used.size), "segments_skipped": int(len(segments) - used.size),
            "cells": int(cells_per_row.sum()), "wft_classes": classes, "vehicles": [v["name"] for v in vehicles],
            "speed_nodes": int(len(node_w)) if cells_per_row.sum() else 0,
            "run_alpha_beta": [list(ab) for ab in sorted(fleet_ab)], "seconds": time.perf_counter() - t0}
    table = ExposureTable(groups=groups, log_pm_centres=per_segment.log_pm_centres, moments=moments,
                          passes_nonpositive=np.asarray(nonpositive).ravel(), passes_total=passes_total, meta=meta)
    if have_risk and len(fleet_ab) == 1 and scenario == names[0]:
        meta["check_against_risk_tif"] = _risk_check(table, risk_sums[:, used], cells_per_row[used], group_of_used,
                                                     passes_seg, part, *fleet_ab.pop())
    return table, segments


class _null:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _risk_check(table, sums, cells, group_of_used, passes_seg, part, alpha, beta) -> dict:
    """E_g at the run's own (α, β) against the same sum built from risk.tif's H_R bands.

    risk.tif holds Σ_V Σ_W H_P·P(V)·P(W|S) per cell (float32) for the primary scenario;
    wet = total − dry, film = film, total = total. The largest relative difference over
    the groups says whether the recomputed PMs reproduce the run.
    """
    total, dry, _, film = sums
    per_cell = {"wet": total - dry, "film": film, "total": total}[part] / cells
    expected = np.bincount(group_of_used, per_cell * passes_seg, minlength=table.n_groups)
    mine = table.expected_exposures(alpha, beta)
    ok = expected > 0
    rel = np.abs(mine[ok] - expected[ok]) / expected[ok]
    return {"alpha": alpha, "beta": beta, "max_relative_difference": float(rel.max()) if rel.size else None,
            "median_relative_difference": float(np.median(rel)) if rel.size else None,
            "exposures_from_risk_tif": float(expected.sum()), "exposures_recomputed": float(mine.sum())}


# --- the whole calibration of a run -------------------------------------------------------------

def count_crashes(table: ExposureTable, segments, crashes, *, tolerance_m: float, crash_path="crash file") -> dict:
    """Snap the crashes to the segments and count the wet ones per group.

    Returns ``counts`` (G,) and a summary: crashes read, wet, dry, matched, beyond the
    tolerance, on segments without exposure, the snapping distances and the record's
    date span.
    """
    from hydrorisk_gis.io.crashes import snap_crashes

    snapped = snap_crashes(crashes, segments, tolerance_m=tolerance_m)
    group_of_segment = dict(zip(segments["segment_id"].astype(int), segments["group"].astype(int)))
    seg = snapped["segment_id"].to_numpy()
    group = np.array([group_of_segment.get(int(s), -1) if s >= 0 else -1 for s in seg], dtype=np.int64)
    wet = crashes["wet"].to_numpy(bool)
    near = seg >= 0
    used = wet & (group >= 0)
    n_wet = int(wet.sum())
    if n_wet == 0:
        raise DataFileError(f"'{crash_path}' has no wet crash ({len(crashes)} crashes, all dry); check the wet flag "
                            "column (--wet-column) and its values (--wet-values)")
    if not used.any():
        raise _no_overlap(crashes, segments, n_wet, tolerance_m, crash_path)
    counts = np.bincount(group[used], minlength=table.n_groups)
    dist = snapped["snap_distance_m"].to_numpy(float)[used]
    dates = crashes["date"]
    span_years = float((dates.max() - dates.min()).days / 365.25)
    summary = {"crashes": int(len(crashes)), "wet": n_wet, "dry": int((~wet).sum()), "wet_used": int(used.sum()),
               "wet_beyond_tolerance": int((wet & ~near).sum()),
               "wet_on_sections_without_exposure": int((wet & near & (group < 0)).sum()),
               "snap_tolerance_m": float(tolerance_m),
               "snap_distance_m": {"median": float(np.median(dist)), "p95": float(np.percentile(dist, 95)),
                                   "max": float(dist.max())},
               "first_date": str(dates.min().date()), "last_date": str(dates.max().date()),
               "date_span_years": span_years}
    return {"counts": counts, "summary": summary, "group_of_crash": group}


def _no_overlap(crashes, segments, n_wet, tolerance_m, crash_path) -> DataFileError:
    bx, sx = crashes.total_bounds, segments.total_bounds
    return DataFileError(
        f"none of the {n_wet} wet crashes in '{crash_path}' lies within {tolerance_m:g} m of a road section of "
        f"the run with traffic (crashes span x {bx[0]:.0f}..{bx[2]:.0f}, y {bx[1]:.0f}..{bx[3]:.0f}; the network "
        f"x {sx[0]:.0f}..{sx[2]:.0f}, y {sx[1]:.0f}..{sx[3]:.0f} in {segments.crs}); the crash file does not "
        "overlap the network: check its CRS (x/y in the run's CRS or --xy-crs, or lon/lat) or --snap-tolerance-m")


def _precheck_overlap(crashes, segments_path, tolerance_m, crash_path) -> None:
    """Fail fast (before the PM recomputation) when no wet crash is near a section with traffic."""
    import geopandas as gpd
    import pandas as pd

    from hydrorisk_gis.io.crashes import snap_crashes

    segments = gpd.read_file(segments_path)
    if "lane_aadt" in segments.columns:
        segments = segments[pd.to_numeric(segments["lane_aadt"], errors="coerce").fillna(0).to_numpy() > 0]
    wet = crashes[crashes["wet"].to_numpy(bool)]
    if len(wet) == 0 or len(segments) == 0:
        return  # count_crashes / exposure_table_from_run say what is missing
    if (snap_crashes(wet, segments, tolerance_m=tolerance_m)["segment_id"] < 0).all():
        raise _no_overlap(wet, segments, len(wet), tolerance_m, crash_path)


def calibrate_run(run_dir, crash_path, *, years: float, output, part: str = "wet", scenario: str | None = None,
                  group_by: str = "section", baseline: bool = False, tolerance_m: float = 15.0,
                  layer: str | None = None, xy_crs=None, date_column: str = "date", wet_column: str = "wet",
                  wet_values: list[str] | None = None, plot=None, config_out=None, fleet_out=None,
                  groups_out=None) -> dict:
    """Calibrate α, β (and the scale) of a finished run against a crash file; write the outputs.

    Writes *output* (calibration.json: ``alpha``, ``beta``, ``scale`` each with
    ``estimate``, ``ci95``, ``se``; the fit, the seed's values, the data), and
    optionally the calibration plot (*plot*, PNG), a config overlay with the calibrated
    ``fleet.alpha`` / ``fleet.beta`` (*config_out*, YAML), the run's fleet table with
    the calibrated α, β in every row (*fleet_out*, CSV) and the per-group table
    (*groups_out*, CSV). Every output is written atomically, and only after the fit.
    """
    from pathlib import Path

    from hydrorisk_gis.io.atomic import output_set, write_json
    from hydrorisk_gis.io.crashes import read_crashes

    t0 = time.perf_counter()
    paths = run_paths(run_dir)
    import geopandas as gpd

    run_crs = gpd.read_file(paths["segments"], rows=1).crs
    crashes = read_crashes(crash_path, target_crs=run_crs, layer=layer, xy_crs=xy_crs, date_column=date_column,
                           wet_column=wet_column, wet_values=wet_values)
    _precheck_overlap(crashes, paths["segments"], tolerance_m, crash_path)
    table, segments = exposure_table_from_run(run_dir, years=years, part=part, scenario=scenario, group_by=group_by)
    counted = count_crashes(table, segments, crashes, tolerance_m=tolerance_m, crash_path=crash_path)
    notes = []
    span = counted["summary"]["date_span_years"]
    if span > years + 0.1:
        notes.append(f"the crash dates span {span:.1f} years but --years is {years:g}: the scale is per "
                     f"{years:g} years of traffic")
    result = fit(table, counted["counts"], baseline=baseline)
    bins = calibration_bins(counted["counts"], result.mean)
    out = {"run": str(Path(run_dir)), "crash_file": str(crash_path), "years": float(years),
           **result.to_dict(), "calibration_bins": bins, "crashes": counted["summary"],
           "exposure": {k: v for k, v in table.meta.items()},
           "data": {"groups": table.n_groups, "passes": float(table.passes_total.sum()),
                    "passes_in_weather": float(table.passes_weather.sum()),
                    "expected_exposures_at_mle": float(result.exposures.sum()),
                    "expected_exposures_at_seed": float(table.expected_exposures(SEED_ALPHA_G, SEED_BETA).sum())},
           "notes": notes + ["wet crashes of all causes are modelled as hydroplaning exposures times a scale"
                             + (" plus a baseline per wet pass" if baseline else
                                " (no baseline: --baseline adds one)")]}
    for note in notes:
        log.warning("calibrate: %s", note)
    with output_set() as written:
        if plot is not None:
            surface = likelihood_surface(table, counted["counts"], result)
            calibration_figure(result, bins, plot, surface=surface)
            written.append(plot)
        if config_out is not None:
            write_config_overlay(config_out, result)
            written.append(config_out)
        if fleet_out is not None:
            write_calibrated_fleet(fleet_out, paths["potential"], result)
            written.append(fleet_out)
        if groups_out is not None:
            write_groups(groups_out, table, counted["counts"], result)
            written.append(groups_out)
        out["seconds_total"] = time.perf_counter() - t0
        write_json(output, _jsonable(out))
        written.append(output)
    return out


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_config_overlay(path, result: CalibrationResult) -> None:
    """A config file with only ``fleet: {alpha, beta}``: give it after the run's config."""
    import yaml

    from hydrorisk_gis.io.atomic import atomic_output

    text = ("# Calibrated Eq. 8 parameters (hydrorisk calibrate). Rerun with the run's config first:\n"
            "#   snakemake --cores 2 --configfile config/demo.yaml <this file>\n"
            "# They apply to the fleet classes whose alpha / beta columns are empty.\n"
            + yaml.safe_dump({"fleet": {"alpha": round(result.alpha, 6), "beta": round(result.beta, 6)}},
                             sort_keys=False))
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_calibrated_fleet(path, potential, result: CalibrationResult) -> None:
    """The run's fleet table (CSV) with the calibrated α, β in every row."""
    import pandas as pd

    from hydrorisk_gis.io.atomic import atomic_output
    from hydrorisk_gis.ops.potential import read_potential_inputs

    fleet = read_potential_inputs(potential).fleet
    source = fleet.get("source")
    from pathlib import Path

    if source and Path(source).is_file():
        frame = pd.read_csv(source, dtype=str, keep_default_na=False)
    else:
        frame = pd.DataFrame([{k: v for k, v in c.items() if not k.endswith("_from")} for c in fleet["classes"]])
        frame = frame.rename(columns={"name": "class"})
    frame["alpha"] = f"{result.alpha:.6g}"
    frame["beta"] = f"{result.beta:.6g}"
    with atomic_output(path) as tmp:
        frame.to_csv(tmp, index=False)


def write_groups(path, table: ExposureTable, counts, result: CalibrationResult) -> None:
    """Per group: wet crashes, fitted mean, hydroplaning exposures at the MLE and the seed, passes."""
    from hydrorisk_gis.io.atomic import atomic_output

    frame = table.groups.copy()
    frame["wet_crashes"] = np.asarray(counts, dtype=int)
    frame["fitted_crashes"] = result.mean
    frame["exposures_mle"] = result.exposures
    frame["exposures_seed"] = table.expected_exposures(SEED_ALPHA_G, SEED_BETA)
    frame["passes_in_weather"] = table.passes_weather
    frame["passes"] = table.passes_total
    with atomic_output(path) as tmp:
        frame.to_csv(tmp, index=False)


def calibration_figure(result: CalibrationResult, bins: list[dict], path, *, surface: dict | None = None):
    """Two panels: observed vs expected wet crashes by bin (with exact 95 % intervals), and
    the profile log-likelihood over (α, β) (*surface*, default the fit's starting grid) with
    the 95 % joint region, the MLE, its profile intervals and the seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hydrorisk_gis.io.atomic import atomic_output

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.6))
    exp_ = np.array([b["expected"] for b in bins])
    obs = np.array([b["observed"] for b in bins])
    lo = np.array([b["observed_ci95"][0] for b in bins])
    hi = np.array([b["observed_ci95"][1] for b in bins])
    ax1.errorbar(exp_, obs, yerr=[obs - lo, hi - obs], fmt="o", capsize=3, label="observed (exact 95 % CI)")
    top = max(float(hi.max()), float(exp_.max())) * 1.1
    ax1.plot([0, top], [0, top], "k--", lw=1, label="observed = expected")
    ax1.set_xlim(0, top)
    ax1.set_ylim(0, top)
    ax1.set_xlabel("expected wet crashes in the bin (fitted model)")
    ax1.set_ylabel("observed wet crashes in the bin")
    ax1.set_title(f"Calibration: {len(bins)} bins of road sections by expected crashes")
    ax1.legend(loc="upper left", fontsize=8)
    s = surface or result.surface
    alpha_grid, beta_grid = np.exp(s["ln_alpha"]), -np.exp(s["ln_minus_beta"])
    z = s["profile_loglik"] - result.loglik
    z = np.where(np.isfinite(z), z, -1e3)
    levels = [-20, -10, -5, -CHI2_2_95 / 2]
    cs = ax2.contour(alpha_grid, -beta_grid, z.T, levels=levels, colors=["0.75", "0.6", "0.45", "C3"])
    ax2.clabel(cs, fmt={lv: ("95 %" if abs(lv + CHI2_2_95 / 2) < 1e-9 else f"{lv:g}") for lv in levels}, fontsize=7)
    ax2.plot(result.alpha, -result.beta, "C3*", ms=12, label=f"MLE ({result.alpha:.3g} g, {result.beta:.3g} /g)")
    ax2.plot(SEED_ALPHA_G, -SEED_BETA, "ks", ms=7, label="seed (0.2 g, -5 /g)")
    for ci, horizontal in ((result.alpha_ci95, True), (result.beta_ci95, False)):
        ends = [e for e in ci if e is not None]
        if horizontal and ends:
            ax2.plot(ends, [-result.beta] * len(ends), "C3|", ms=14)
        elif ends:
            ax2.plot([result.alpha] * len(ends), [-e for e in ends], "C3_", ms=14)
    ax2.set_xscale("log")
    ax2.set_yscale("log")
    from matplotlib.ticker import FormatStrFormatter

    for axis in (ax2.xaxis, ax2.yaxis):
        axis.set_major_formatter(FormatStrFormatter("%g"))
        axis.set_minor_formatter(FormatStrFormatter("%g"))
    ax2.tick_params(which="minor", labelsize=7)
    ax2.set_xlabel("alpha (g): PM at H_P = 1/2")
    ax2.set_ylabel("-beta (1/g): slope of H_P at PM = alpha")
    ax2.set_title("Profile log-likelihood minus its maximum; red: joint 95 %")
    ax2.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


# --- the workflow's calibration rule (workflow/rules/calibrate.smk) ---------------------------

#: the demo's record (hydrorisk demo-crashes' default)
DEMO_RECORD_YEARS = 10


def workflow_crash_file(config: dict, *, demo: bool, region: str) -> str:
    """The crash file of the calibrate rule: the demo's synthetic one, or ``calibration.crashes``."""
    from hydrorisk_gis.errors import ConfigError

    if demo:
        return f"results/{region}/calibration/demo_crashes.gpkg"
    crashes = (config.get("calibration") or {}).get("crashes")
    if not crashes:
        raise ConfigError("config key calibration.crashes is not set: give the crash file (and calibration.years) "
                          "to calibrate")
    return crashes


def workflow_options(config: dict, *, demo: bool) -> str:
    """The options of `hydrorisk calibrate` from the config's ``calibration`` block."""
    import shlex

    from hydrorisk_gis.errors import ConfigError

    cal = config.get("calibration") or {}
    years = DEMO_RECORD_YEARS if demo else cal.get("years")
    if not years:
        raise ConfigError("config key calibration.years is not set: give the length of the crash record in years")
    options = [f"--years {years:g}", f"--snap-tolerance-m {cal.get('snap_tolerance_m', 15):g}",
               f"--group-by {cal.get('group_by', 'section')}", f"--exposure {cal.get('exposure', 'wet')}"]
    if cal.get("baseline"):
        options.append("--baseline")
    if not demo:
        if cal.get("layer"):
            options.append(f"--layer {shlex.quote(cal['layer'])}")
        options.append(f"--date-column {shlex.quote(cal.get('date_column', 'date'))}")
        options.append(f"--wet-column {shlex.quote(cal.get('wet_column', 'wet'))}")
        if cal.get("wet_values"):
            options.append(f"--wet-values {shlex.quote(','.join(cal['wet_values']))}")
    return " ".join(options)
