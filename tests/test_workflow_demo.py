"""The Snakemake workflow end to end on the embedded demo, and its reproducibility.

One real run of `snakemake --cores 2` in a copy of the repository (about a minute on
2 cores); the tests that change inputs work on copies of that run (mtimes and
Snakemake's metadata preserved), so they do not disturb each other.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import rasterio

from conftest import console_script, copy_workflow, planned_jobs

pytestmark = pytest.mark.slow

SOLVE_RULES = {"demo_data", "surface", "operating", "route", "wft", "rain_classes"}


def _snakemake(cwd: Path, *args: str, check: bool = True, timeout: int = 900) -> subprocess.CompletedProcess:
    proc = subprocess.run([console_script("snakemake"), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n"
                             f"{proc.stderr[-4000:]}")
    return proc


def _clone_run(run: Path, dest: Path) -> Path:
    shutil.copytree(run, dest, symlinks=True)
    return dest


def _planned_jobs(proc: subprocess.CompletedProcess) -> dict[str, int]:
    """Rule -> job count from the 'Job stats' table of a dry run."""
    return planned_jobs(proc.stdout + proc.stderr)


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory) -> Path:
    run = copy_workflow(tmp_path_factory.mktemp("workflow") / "repo")
    _snakemake(run, "--cores", "2")
    return run


def test_demo_end_to_end(demo_run):
    work = demo_run / "results" / "demo" / "work"
    with rasterio.open(work / "risk.tif") as src:
        names = list(src.descriptions)
        hr = src.read(names.index("hydroplaning_risk") + 1, masked=True)
        assert src.crs.to_epsg() == 26917
    assert {"hydroplaning_risk", "hydroplaning_risk_cornering", "hydroplaning_risk_braking", "min_pm_g",
            "dominant_rain_class", "dominant_vehicle_class", "grade", "cross_slope"} <= set(names)
    values = hr.compressed()
    assert values.size > 1000 and np.all((values >= 0) & (values <= 1))
    rain = json.loads((work / "rain_classes.json").read_text())
    assert [c["name"] for c in rain["classes"]] == ["light", "moderate", "heavy", "intense", "extreme", "cloudburst"]
    total = rain["dry"]["mean_probability"] + sum(c["mean_probability"] for c in rain["classes"])
    assert total == pytest.approx(1.0, abs=1e-9)
    for k in ("light", "extreme"):
        assert (work / "wft" / f"wft_{k}.tif").is_file()
    assert (demo_run / "results" / "demo" / "risk.gpkg").is_file()
    for rule in ("route", "potential", "risk"):
        assert (demo_run / "logs" / "demo" / f"{rule}.log").is_file()
        assert (demo_run / "results" / "demo" / "benchmarks" / f"{rule}.tsv").is_file()


def test_demo_meets_the_risk_model_targets(demo_run):
    """Issue 8's targets on the demo run (docs/validation.md §5)."""
    import geopandas as gpd

    work = demo_run / "results" / "demo" / "work"
    gpkg = demo_run / "results" / "demo" / "risk.gpkg"
    # the rain climate adds up: the Fort Myers 1991-2020 normal is 57.41 in = 1458.2 mm
    rain = json.loads((work / "rain_classes.json").read_text())
    annual = rain["annual_rainfall_mm"]
    assert annual == pytest.approx(1458.2, abs=0.1)
    lower_bound = sum(c["mean_hours_per_year"] * c["lower_mm_h"] for c in rain["classes"])
    assert lower_bound <= annual
    assert rain["implied_annual_rainfall_mm"] == pytest.approx(annual, rel=0.20)
    # hours at >= 0.25 in/h: tens of hours a year, not hundreds (Florida Climate Center: ~35 days
    # a year with >= 0.5 in at Fort Myers, mostly in short convective bursts)
    heavy_hours = sum(c["mean_hours_per_year"] for c in rain["classes"] if c["lower_mm_h"] >= 6.35)
    assert 10 <= heavy_hours <= 150
    # the duration is the published one nearest the pavement's time of concentration (minutes, not 60)
    assert rain["duration_min"] in (5.0, 10.0, 15.0)
    # every segment carries the film part; the parts add up to the total
    segments = gpd.read_file(gpkg, layer="segments")
    assert segments["hr_film_mean"].notna().all()
    parts = segments["hr_dry_mean"] + segments["hr_wet_grip_mean"] + segments["hr_film_mean"]
    np.testing.assert_allclose(parts, segments["hr_mean"], rtol=1e-5, atol=1e-9)
    # the top hotspots are film hotspots, at low cross-slope (the superelevation transitions)
    hotspots = gpd.read_file(gpkg, layer="hotspots").sort_values("rank")
    assert len(hotspots) >= 1
    assert (hotspots["mechanism"].head(3) == "film").all()
    with rasterio.open(work / "risk.tif") as src:
        names = list(src.descriptions)
        cross = src.read(names.index("cross_slope") + 1)
        row, col = src.index(float(hotspots["peak_x"].iloc[0]), float(hotspots["peak_y"].iloc[0]))
    assert abs(float(cross[row, col])) < 0.02  # the demo's crown is 2 %; a film hotspot sits flatter

def test_demo_geopackage_opens_styled_in_qgis(demo_run, tmp_path):
    """The real client: Debian's QGIS opens a copy of the demo's risk.gpkg elsewhere."""
    from qgis_client.runner import qgis_unavailable_reason, run_qgis_check

    reason = qgis_unavailable_reason()
    if reason:
        pytest.skip(reason)
    out = demo_run / "results" / "demo"
    elsewhere = tmp_path / "copied"
    elsewhere.mkdir()
    shutil.copy2(out / "risk.gpkg", elsewhere / "risk.gpkg")
    shutil.copytree(out / "rasters", elsewhere / "rasters")
    report = run_qgis_check(elsewhere / "risk.gpkg", tmp_path / "png", rasters_dir=elsewhere / "rasters")
    assert report["ok"], report["failures"]


def test_snakemake_report_has_the_figures(demo_run, tmp_path):
    run = _clone_run(demo_run, tmp_path / "run")
    _snakemake(run, "--report", "report.html")
    html = (run / "report.html").read_text(errors="replace")
    for name in ("fig2_hp_vs_pm", "fig4_wft_flow", "fig5_pe_pm", "risk_map", "hotspots"):
        assert name in html, name


def test_second_run_has_nothing_to_do(demo_run):
    proc = _snakemake(demo_run, "-n")
    assert "Nothing to be done" in proc.stdout + proc.stderr


def test_fleet_change_reruns_only_downstream_and_same_inputs_same_numbers(demo_run, tmp_path):
    run = _clone_run(demo_run, tmp_path / "run")
    work = run / "results" / "demo" / "work"
    with rasterio.open(work / "risk.tif") as src:
        before = src.read()
    fleet = run / "resources" / "demo" / "fleet.csv"
    original = fleet.read_text()
    # move 0.05 of traffic from treaded to bald passenger-car tires (shares still sum to 1)
    lines = original.splitlines()
    header = lines[0].split(",")
    share_col = header.index("share")

    def shift(line, delta):
        cells = next(csv.reader([line]))
        cells[share_col] = f"{float(cells[share_col]) + delta:.6g}"
        out = io.StringIO()
        csv.writer(out, lineterminator="").writerow(cells)
        return out.getvalue()

    lines[1], lines[2] = shift(lines[1], -0.05), shift(lines[2], +0.05)
    fleet.write_text("\n".join(lines) + "\n")
    planned = _planned_jobs(_snakemake(run, "-n"))
    assert {"fleet", "potential", "risk"} <= set(planned)
    assert {"package", "figures"} <= set(planned)
    assert not (set(planned) & SOLVE_RULES), planned
    wft_mtime = (work / "wft" / "wft_heavy.tif").stat().st_mtime_ns
    routing_mtime = (work / "routing.tif").stat().st_mtime_ns
    target = "results/demo/work/risk.tif"  # package and figures follow too, but are not what is tested here
    _snakemake(run, "--cores", "2", target)
    assert (work / "wft" / "wft_heavy.tif").stat().st_mtime_ns == wft_mtime
    assert (work / "routing.tif").stat().st_mtime_ns == routing_mtime
    with rasterio.open(work / "risk.tif") as src:
        changed = src.read()
    assert not np.array_equal(np.nan_to_num(changed[0]), np.nan_to_num(before[0]))
    # more bald tires -> more risk, cell by cell
    ok = np.isfinite(before[0])
    assert np.all(changed[0][ok] >= before[0][ok] - 1e-7) and np.mean(changed[0][ok] - before[0][ok]) > 0
    # back to the original table: the same numbers as the first run, bit for bit
    fleet.write_text(original)
    _snakemake(run, "--cores", "2", target)
    with rasterio.open(work / "risk.tif") as src:
        again = src.read()
    np.testing.assert_array_equal(again, before)


def test_lint_is_clean(demo_run):
    proc = _snakemake(demo_run, "--lint", check=False)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "Lints for" not in text, text[-3000:]


def test_bad_fleet_stops_before_any_job(demo_run, tmp_path):
    run = _clone_run(demo_run, tmp_path / "run")
    fleet = run / "resources" / "demo" / "fleet.csv"
    lines = fleet.read_text().splitlines()
    header = lines[0].split(",")
    cells = next(csv.reader([lines[2]]))  # the description may hold quoted commas
    assert cells[0] == "car_bald"
    cells[header.index("share")] = "-0.1"
    out = io.StringIO()
    csv.writer(out, lineterminator="").writerow(cells)
    lines[2] = out.getvalue()
    fleet.write_text("\n".join(lines) + "\n")
    os.utime(fleet)
    proc = _snakemake(run, "--cores", "2", check=False)
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "fleet.csv row 3 (car_bald), column share: -0.1 is negative" in text
    assert "Select jobs to execute" not in text  # stopped while parsing, before any job


def test_config_error_stops_with_one_message(demo_run, tmp_path):
    run = _clone_run(demo_run, tmp_path / "run")
    cfg = run / "config" / "demo.yaml"
    text = cfg.read_text().replace("upper_mm_h: 25,", "upper_mm_h: 20,", 1)
    assert text != cfg.read_text()
    cfg.write_text(text)
    proc = _snakemake(run, "-n", check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "rain.classes" in out and "gap or overlap" in out
    cfg.write_text(re.sub(r"resolution_m: [0-9.]+", "resolution_m: -1",
                          text.replace("upper_mm_h: 20,", "upper_mm_h: 25,", 1), count=1))
    proc = _snakemake(run, "-n", check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "config: config key grid.resolution_m: -1 is less than or equal to the minimum of 0.01" in out
