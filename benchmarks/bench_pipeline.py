#!/usr/bin/env python3
"""Whole-workflow benchmark: the embedded demo at several corridor lengths and layouts.

For each corridor length (``demo.length_m``) and the chosen ``--layout``
(``demo.layout``: ``curves`` repeats the 600 m tangent-spiral-curve-spiral-tangent
unit; ``straight`` is one tangent due east; ``diagonal`` the same tangent at 45° to the
grid; ``network`` a 4-lane divided arterial of that length with a 2-lane road crossing
it and one joining it — ``hydrorisk demo-data --layout``) this script copies the
repository's ``Snakefile``, ``config/`` and ``workflow/`` into a fresh temporary
folder (outside the repository), sets ``demo.length_m``, ``demo.layout`` and, when
given, ``wft.solver`` and ``split.max_km`` in the copied ``config/demo.yaml`` (every
other key as in the repository), runs ``snakemake --cores N`` there and collects

* per job: wall ``s``, CPU ``cpu_time`` and peak ``max_rss`` (MB) from the Snakemake
  benchmark TSVs (``results/<region>/benchmarks/`` and, split, every
  ``results/<region>/parts/<part>/benchmarks/``); per stage (rule) the sums of wall and
  CPU over its jobs (the ``wft_<class>`` jobs and the parts' jobs of one rule are one
  stage) and the largest peak RSS of any one job;
* grid cells (width x height of each ``work/surface.tif``, summed over the parts) and
  pavement cells: the cells equal to 1 in ``work/pavement_mask.tif``, counted once
  where parts overlap (their cells put on one grid of the common cell size); the sum
  over the parts is reported beside it;
* the total wall of the ``snakemake`` process, the CPU seconds of all its children
  (``RUSAGE_CHILDREN``, so Snakemake itself and every job), and the load average before
  and after (the machine may be shared: compare CPU seconds).

It prints a table per run and the scaling: pavement cells per second end to end (wall
and CPU), the exponent ``b`` of a least-squares fit ``wall = a * cells**b`` on log-log
axes over the completed runs (the issue's target: b <= 1.1), and the peak-RSS ratio of
every run to the 4 km run (or the first run when no 4 km run). With ``--out`` it writes
``<out>.json`` and ``<out>.md``; ``--summarise A.json B.json ...`` re-prints the scaling
over runs of earlier invocations (one benchmark at a time on a small machine).

Examples
--------
::

    python benchmarks/bench_pipeline.py                                   # curves, 600 2400 9600 m
    python benchmarks/bench_pipeline.py --layout straight --lengths 1km 4km 16km --solver kinematic \
        --out /tmp/straight
    python benchmarks/bench_pipeline.py --layout diagonal --lengths 4km --split-max-km 1 --out /tmp/diag4
    python benchmarks/bench_pipeline.py --summarise /tmp/straight.json /tmp/diag4.json
    python benchmarks/bench_pipeline.py --lengths 600 --keep              # keep the temp folder

A run that exceeds ``--timeout-s`` is stopped (its process group is terminated) and
reported as timed out; longer lengths are then skipped.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
import yaml

REPO = Path(__file__).resolve().parents[1]


def parse_length_m(text: str) -> float:
    """A corridor length from ``"4km"``, ``"600m"`` or a bare number (metres)."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*(km|m)?\s*", str(text))
    if not m:
        raise argparse.ArgumentTypeError(f"length {text!r}: give metres (600, 600m) or kilometres (4km)")
    value = float(m.group(1))
    return value * 1000.0 if m.group(2) == "km" else value


def _read_benchmarks(bench_dirs: list[tuple[str, Path]]) -> dict[str, dict]:
    """Per-job figures from Snakemake benchmark TSVs (the last row of each file).

    *bench_dirs*: ``(part, folder)`` pairs, part ``""`` for the run's own folder. Keys are
    ``<part>/<job>`` (``<job>`` alone outside a part); every value carries its ``rule``
    (``wft_<class>`` -> ``wft``) and its ``part``.
    """
    jobs: dict[str, dict] = {}
    for part, bench_dir in bench_dirs:
        for tsv in sorted(bench_dir.rglob("*.tsv")):
            with tsv.open(newline="") as fh:
                rows = list(csv.DictReader(fh, delimiter="\t"))
            if not rows:
                continue
            row = rows[-1]

            def num(key: str) -> float:
                try:
                    return float(row.get(key, "nan"))
                except ValueError:
                    return float("nan")

            name = tsv.relative_to(bench_dir).with_suffix("").as_posix()
            rule = "wft" if tsv.stem.startswith("wft_") else tsv.stem
            key = f"{part}/{name}" if part else name
            jobs[key] = {"rule": rule, "part": part, "s": num("s"), "cpu_time_s": num("cpu_time"),
                         "max_rss_mb": num("max_rss")}
    return jobs


def _per_rule(jobs: dict[str, dict]) -> dict[str, dict[str, float]]:
    """Jobs grouped by stage (rule): wall and CPU summed over the jobs, RSS the largest job's."""
    rules: dict[str, dict[str, float]] = {}
    for fig in jobs.values():
        agg = rules.setdefault(fig["rule"], {"s": 0.0, "cpu_time_s": 0.0, "max_rss_mb": 0.0, "jobs": 0})
        agg["s"] += fig["s"]
        agg["cpu_time_s"] += fig["cpu_time_s"]
        agg["max_rss_mb"] = max(agg["max_rss_mb"], fig["max_rss_mb"])
        agg["jobs"] += 1
    return rules


def _pavement_keys(src) -> np.ndarray:
    """Global cell keys (row * 2**31 + col on the grid of the file's cell size, origin 0, 0) of its pavement cells."""
    t = src.transform
    col0 = int(round(t.c / t.a))
    row0 = int(round(t.f / t.e))
    keys = []
    for _, window in src.block_windows(1):
        band = src.read(1, window=window, masked=True)
        r, c = np.nonzero(band.filled(0) == 1)
        keys.append((r + window.row_off + row0).astype(np.int64) * (1 << 31) + (c + window.col_off + col0))
    return np.concatenate(keys) if keys else np.zeros(0, np.int64)


def _cells(works: list[Path]) -> dict[str, int]:
    """Grid, valid-surface and pavement cell counts over the run's work folders (one, or one per part)."""
    out = {"grid_cells": 0, "surface_valid_cells": 0, "pavement_cells_summed": 0, "parts": len(works),
           "largest_part_grid_cells": 0}
    keys = []
    for work in works:
        with rasterio.open(work / "surface.tif") as src:
            cells = int(src.width) * int(src.height)
            out["grid_cells"] += cells
            out["largest_part_grid_cells"] = max(out["largest_part_grid_cells"], cells)
            if len(works) == 1:
                out["grid_width"], out["grid_height"] = int(src.width), int(src.height)
            for _, window in src.block_windows(1):
                out["surface_valid_cells"] += int(np.count_nonzero(src.read_masks(1, window=window)))
        with rasterio.open(work / "pavement_mask.tif") as src:
            k = _pavement_keys(src)
            out["pavement_cells_summed"] += int(k.size)
            keys.append(k)
    out["pavement_cells"] = int(np.unique(np.concatenate(keys)).size) if keys else 0
    return out


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_length(length_m: float, *, cores: int, timeout_s: float, keep: bool, layout: str = "curves",
               solver: str | None = None, split_max_km: float | None = None) -> dict:
    """Run the workflow once in a temporary copy with ``demo.length_m = length_m`` and *layout*."""
    tmp = Path(tempfile.mkdtemp(prefix=f"hydrorisk-bench-{layout}-{int(length_m)}m-"))
    try:
        shutil.copy2(REPO / "Snakefile", tmp / "Snakefile")
        shutil.copytree(REPO / "config", tmp / "config")
        shutil.copytree(REPO / "workflow", tmp / "workflow", ignore=shutil.ignore_patterns("__pycache__"))
        cfg_path = tmp / "config" / "demo.yaml"
        cfg = yaml.safe_load(cfg_path.read_text())
        cfg.setdefault("demo", {})["length_m"] = float(length_m)
        cfg["demo"]["layout"] = layout
        if solver:
            cfg.setdefault("wft", {})["solver"] = solver
        if split_max_km:
            cfg.setdefault("split", {})["max_km"] = float(split_max_km)
        cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
        region = cfg.get("region", "demo")

        load_before = os.getloadavg()
        cpu0 = _children_cpu_s()
        t0 = time.perf_counter()
        with (tmp / "snakemake.log").open("w") as log:
            proc = subprocess.Popen(
                ["snakemake", "--cores", str(cores)],
                cwd=tmp,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            timed_out = False
            try:
                rc = proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                timed_out = True
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    rc = proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    rc = proc.wait()
        wall_s = time.perf_counter() - t0
        cpu_s = _children_cpu_s() - cpu0
        load_after = os.getloadavg()

        result: dict = {
            "length_m": float(length_m),
            "layout": layout,
            "solver": cfg.get("wft", {}).get("solver"),
            "split_max_km": split_max_km,
            "returncode": rc,
            "timed_out": timed_out,
            "wall_s": wall_s,
            "cpu_s": cpu_s,
            "loadavg_before": list(load_before),
            "loadavg_after": list(load_after),
            "folder": str(tmp) if keep else None,
        }
        results = tmp / "results" / region
        part_dirs = sorted(p for p in (results / "parts").glob("*") if p.is_dir()) if split_max_km else []
        bench_dirs = [("", results / "benchmarks")] + [(p.name, p / "benchmarks") for p in part_dirs]
        jobs = _read_benchmarks([(part, d) for part, d in bench_dirs if d.is_dir()])
        # Snakemake also writes the benchmark of a job it stopped: count the jobs the
        # log says finished, and flag rules with fewer finished jobs than TSVs.
        log_text = (tmp / "snakemake.log").read_text()
        finished = re.findall(r"Finished jobid: \d+ \(Rule: (\w+)\)", log_text)
        result["jobs"] = jobs
        result["rules"] = _per_rule(jobs)
        for name, agg in result["rules"].items():
            agg["complete"] = sum(f == name or (name == "wft" and f.startswith("wft")) for f in finished) >= agg["jobs"]
        works = [p / "work" for p in part_dirs] if split_max_km else [results / "work"]
        works = [w for w in works if (w / "surface.tif").exists() and (w / "pavement_mask.tif").exists()]
        if works:
            result.update(_cells(works))
        if rc != 0 and not timed_out:
            tail = (tmp / "snakemake.log").read_text().splitlines()[-25:]
            result["log_tail"] = tail
        return result
    finally:
        if not keep:
            shutil.rmtree(tmp, ignore_errors=True)


def _label(res: dict) -> str:
    split = f", split.max_km {res['split_max_km']:g}" if res.get("split_max_km") else ""
    return f"{res.get('layout', 'curves')} {res['length_m'] / 1000:g} km ({res.get('solver') or 'config'} WFT{split})"


def _fmt_table(res: dict) -> str:
    pave = res.get("pavement_cells", 0)
    lines = [
        f"### {_label(res)}: total wall {res['wall_s']:.1f} s, CPU {res.get('cpu_s', float('nan')):.1f} s, "
        f"rc {res['returncode']}{', TIMED OUT' if res['timed_out'] else ''}; load avg before "
        f"{res['loadavg_before'][0]:.2f}, after {res['loadavg_after'][0]:.2f}",
        "",
        f"grid {res.get('grid_cells', 0):,} cells over {res.get('parts', 1)} part(s) (largest "
        f"{res.get('largest_part_grid_cells', 0):,}), valid surface {res.get('surface_valid_cells', 0):,}, "
        f"pavement {pave:,} (summed over parts {res.get('pavement_cells_summed', pave):,})",
        "",
        "| stage | jobs | wall s | CPU s | peak RSS of a job MB | share of summed wall | pavement cells / wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    total = sum(r["s"] for r in res["rules"].values()) or float("nan")
    for name, r in sorted(res["rules"].items(), key=lambda kv: -kv[1]["s"]):
        flag = "" if r.get("complete", True) else " (stopped, incomplete)"
        rate = f"{pave / r['s']:,.0f}" if pave and r["s"] > 0 else "—"
        lines.append(
            f"| {name}{flag} | {r['jobs']} | {r['s']:.1f} | {r['cpu_time_s']:.1f} | {r['max_rss_mb']:.0f} | "
            f"{100 * r['s'] / total:.0f} % | {rate} |"
        )
    lines.append(f"| **sum of jobs** | | **{total:.1f}** | {sum(r['cpu_time_s'] for r in res['rules'].values()):.1f} | | | |")
    if pave:
        lines.append("")
        lines.append(f"End to end: {pave / res['wall_s']:,.0f} pavement cells per wall second, "
                     f"{pave / res['cpu_s']:,.0f} per CPU second (all jobs and Snakemake).")
        demo = res["rules"].get("demo_data")
        if demo and demo["s"] < res["wall_s"]:
            # demo_data writes the synthetic inputs (DEM, scan, network, rainfall): an agency's run starts from its own
            lines.append(f"Without the synthetic inputs (`demo_data`, {demo['s']:.1f} s): "
                         f"{pave / (res['wall_s'] - demo['s']):,.0f} pavement cells per wall second.")
    return "\n".join(lines)


def scaling_exponent(cells, wall_s) -> float:
    """Least-squares slope b of ``log(wall) = log(a) + b log(cells)`` (nan with fewer than two distinct sizes)."""
    x = np.log(np.asarray(cells, dtype=float))
    y = np.log(np.asarray(wall_s, dtype=float))
    if x.size < 2 or np.ptp(x) == 0:
        return float("nan")
    return float(np.polyfit(x, y, 1)[0])


def _peak_rss(res: dict) -> float:
    return max((x["max_rss_mb"] for x in res["rules"].values()), default=float("nan"))


def _fmt_scaling(results: list[dict]) -> str:
    ok = [r for r in results if r.get("pavement_cells") and r["returncode"] == 0 and not r["timed_out"]]
    if not ok:
        return "(no completed run)"
    rules = sorted({name for r in ok for name in r["rules"]})
    head = "| | " + " | ".join(_label(r) for r in ok) + " |"
    sep = "|---|" + "---|" * len(ok)
    lines = ["Scaling", "", head, sep]

    def row(label: str, values: list[str]) -> None:
        lines.append(f"| {label} | " + " | ".join(values) + " |")

    row("load average before / after", [f"{r['loadavg_before'][0]:.1f} / {r['loadavg_after'][0]:.1f}" for r in ok])
    row("parts", [str(r.get("parts", 1)) for r in ok])
    row("grid cells (M, summed over parts)", [f"{r['grid_cells'] / 1e6:.2f}" for r in ok])
    row("pavement cells (M)", [f"{r['pavement_cells'] / 1e6:.3f}" for r in ok])
    row("total wall s (snakemake)", [f"{r['wall_s']:.1f}" for r in ok])
    row("total CPU s (snakemake + jobs)", [f"{r.get('cpu_s', float('nan')):.1f}" for r in ok])
    row("**pavement cells / wall s**", [f"**{r['pavement_cells'] / r['wall_s']:,.0f}**" for r in ok])
    row("pavement cells / CPU s", [f"{r['pavement_cells'] / r['cpu_s']:,.0f}" for r in ok])
    row("wall s per km of corridor", [f"{r['wall_s'] / (r['length_m'] / 1000):.1f}" for r in ok])
    for name in rules:
        row(f"{name}: wall s / CPU s / peak RSS MB",
            [(f"{r['rules'][name]['s']:.1f} / {r['rules'][name]['cpu_time_s']:.1f} / {r['rules'][name]['max_rss_mb']:.0f}"
              + ("" if r["rules"][name].get("complete", True) else " (incomplete)")) if name in r["rules"] else "—"
             for r in ok])
    row("peak RSS of any job MB", [f"{_peak_rss(r):.0f}" for r in ok])
    lines.append("")
    groups: dict[tuple, list[dict]] = {}
    for r in ok:
        groups.setdefault((r.get("layout", "curves"), r.get("solver"), r.get("split_max_km")), []).append(r)
    for (layout, solver, split), runs in groups.items():
        name = f"{layout}, {solver or 'config'} WFT" + (f", split.max_km {split:g}" if split else "")
        b = scaling_exponent([r["pavement_cells"] for r in runs], [r["wall_s"] for r in runs])
        bc = scaling_exponent([r["pavement_cells"] for r in runs], [r["cpu_s"] for r in runs])
        ref = next((r for r in runs if abs(r["length_m"] - 4000.0) < 1.0), runs[0])
        ratios = ", ".join(f"{r['length_m'] / 1000:g} km {_peak_rss(r) / _peak_rss(ref):.2f}x" for r in runs)
        lines.append(f"- {name}: exponent b (wall ~ pavement cells^b, {len(runs)} runs) = {b:.3f} wall, {bc:.3f} CPU; "
                     f"peak RSS of any job relative to {ref['length_m'] / 1000:g} km: {ratios}")
        if len(runs) > 1:
            per_stage = []
            for stage in sorted({s for r in runs for s in r["rules"]}):
                have = [r for r in runs if stage in r["rules"] and r["rules"][stage]["cpu_time_s"] > 0]
                if len(have) == len(runs):
                    bs = scaling_exponent([r["pavement_cells"] for r in have], [r["rules"][stage]["cpu_time_s"] for r in have])
                    per_stage.append(f"{stage} {bs:.2f}")
            lines.append(f"  - per stage, CPU s ~ pavement cells^b: {', '.join(per_stage)}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--lengths", type=parse_length_m, nargs="+", default=[600.0, 2400.0, 9600.0],
                    help="corridor lengths: metres (600, 600m) or kilometres (4km) (default: 600 2400 9600)")
    ap.add_argument("--layout", choices=["curves", "straight", "diagonal", "network"], default="curves",
                    help="demo.layout (hydrorisk demo-data --layout; default curves, the demo's own)")
    ap.add_argument("--solver", choices=["kinematic", "hybrid", "dynamic"], default=None,
                    help="wft.solver (default: config/demo.yaml's)")
    ap.add_argument("--split-max-km", type=float, default=None,
                    help="split.max_km: run the network in parts of at most this many km (default: one run)")
    ap.add_argument("--cores", type=int, default=2, help="snakemake --cores (default 2)")
    ap.add_argument("--timeout-s", type=float, default=900.0,
                    help="stop a length's run after this many seconds; longer lengths are skipped (default 900)")
    ap.add_argument("--out", type=Path, default=None,
                    help="write <OUT>.json and <OUT>.md (e.g. benchmarks/out/pipeline)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folders (paths are printed)")
    ap.add_argument("--summarise", type=Path, nargs="+", default=None, metavar="JSON",
                    help="print the scaling over the runs of earlier --out JSON files and exit")
    args = ap.parse_args(argv)

    if args.summarise:
        runs = [run for path in args.summarise for run in json.loads(path.read_text())["runs"]]
        print(_fmt_scaling(runs))
        return 0

    results = []
    for length in args.lengths:
        print(f"running {_label({'length_m': length, 'layout': args.layout, 'solver': args.solver, 'split_max_km': args.split_max_km})} ...",
              file=sys.stderr, flush=True)
        res = run_length(length, cores=args.cores, timeout_s=args.timeout_s, keep=args.keep, layout=args.layout,
                         solver=args.solver, split_max_km=args.split_max_km)
        results.append(res)
        print(_fmt_table(res), flush=True)
        if res.get("log_tail"):
            print("snakemake failed; last lines:\n" + "\n".join(res["log_tail"]), file=sys.stderr)
        if res.get("folder"):
            print(f"kept: {res['folder']}", file=sys.stderr)
        print(flush=True)
        if args.out is not None:  # after every run: a later run may be stopped
            _write_out(args.out, args.cores, results)
        if res["timed_out"] or res["returncode"] != 0:
            print(f"stopping: {length:.0f} m did not complete", file=sys.stderr)
            break
    print(_fmt_scaling(results))
    return 0 if all(r["returncode"] == 0 for r in results) else 1


def _write_out(out: Path, cores: int, results: list[dict]) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"cores": cores, "cpu_count": os.cpu_count(), "python": sys.version.split()[0],
            "date_utc": time.strftime("%Y-%m-%d %H:%M", time.gmtime()), "machine": os.uname().machine}
    Path(f"{out}.json").write_text(json.dumps({"meta": meta, "runs": results}, indent=2))
    Path(f"{out}.md").write_text("\n\n".join([_fmt_table(r) for r in results] + [_fmt_scaling(results)]) + "\n")
    print(f"wrote {out}.json and {out}.md", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
