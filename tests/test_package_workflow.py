"""The package and report rules (workflow/rules/{package,report}.smk) under real Snakemake,
on a synthetic work folder: outputs, a second run with nothing to do, and the HTML report."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from qgis_client.synthetic_work import make_work_folder

RULES = Path(__file__).resolve().parents[1] / "workflow" / "rules"

CONFIG = """\
region: synth
rain:
  classes:
    - {name: light, lower_mm_h: 0, upper_mm_h: 25}
    - {name: heavy, lower_mm_h: 25, upper_mm_h: null, representative_mm_h: 75}
package:
  hotspot_on: total
  hotspot_threshold: 0.02
  hotspot_min_area_m2: 0.5
  rank_by: hr_max
  units: us
"""


def _snakemake(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "snakemake", "--cores", "1", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_package_and_report_rules_run_and_are_reproducible(tmp_path):
    make_work_folder(tmp_path / "results" / "synth" / "work")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "config.yaml").write_text(CONFIG)
    (tmp_path / "Snakefile").write_text(
        'configfile: "config/config.yaml"\n'
        # the job memory that workflow/rules/common.smk derives from the grid (not included here)
        'MEM_MB = {"package": 1024, "figures": 1024}\n'
        # the path patterns common.smk defines for the package and report rules (an unsplit run)
        'OUT = "results/{region}"\nOUT_LOGS = "logs/{region}"\nOUT_ESC = "results/{{region}}"\n'
        "def out_dir(wildcards):\n    return OUT.format(**dict(wildcards.items()))\n"
        # and common.smk's quoting of an option value for the shell
        "import shlex\n"
        "def opt(flag, value):\n    return '' if value in (None, '') else f'{flag} {shlex.quote(str(value))}'\n"
        f'include: "{RULES / "package.smk"}"\n'
        f'include: "{RULES / "report.smk"}"\n'
        "rule all:\n"
        '    input: "results/synth/risk.gpkg", "results/synth/report/hotspots.csv"\n'
    )
    first = _snakemake(tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    out = tmp_path / "results" / "synth"
    for name in ("hydroplaning_risk", "hydroplaning_risk_film", "hydroplaning_risk_wet_grip", "hydroplaning_risk_dry",
                 "min_pm", "wft_light", "wft_heavy"):
        assert (out / "rasters" / f"{name}.tif").is_file() and (out / "rasters" / f"{name}.qml").is_file()
    for name in ("fig2_hp_vs_pm.png", "fig4_wft_flow.png", "fig5_pe_pm.png", "risk_map.png", "hr_split.png",
                 "hotspots_table.png"):
        assert (out / "report" / name).stat().st_size > 5000
    assert (tmp_path / "logs" / "synth" / "package.log").is_file()
    # the agency tables, in the US customary units the config asked for
    import pandas as pd

    segments_csv = pd.read_csv(out / "tables" / "segments.csv")
    assert len(segments_csv) == 8 and {"station_from_ft", "speed_mph", "lon_from_deg"} <= set(segments_csv.columns)
    assert "station_from_m" not in segments_csv.columns
    assert (out / "tables" / "hotspots.csv").is_file()
    assert (out / "benchmarks" / "figures.tsv").is_file()
    # the config's package options reached the command (threshold 0.02 -> stored in run_metadata)
    import pyogrio

    meta = pyogrio.read_dataframe(out / "risk.gpkg", layer="run_metadata")
    assert meta.loc[meta.key == "hotspot_threshold_hr", "value"].item() == "0.02"
    assert meta.loc[meta.key == "segment_rank_by", "value"].item() == "hr_max"
    assert meta.loc[meta.key == "hotspot_on", "value"].item() == "total"
    hotspots = pyogrio.read_dataframe(out / "risk.gpkg", layer="hotspots")
    assert list(hotspots["mechanism"]) == ["wet_grip"]  # on the total, the synthetic polished patch
    # a second run has nothing to do
    again = _snakemake(tmp_path, "-n")
    assert again.returncode == 0
    assert "Nothing to be done" in again.stdout + again.stderr
    # the HTML report embeds the figures with their captions
    report = _snakemake(tmp_path, "--report", "report.html")
    assert report.returncode == 0, report.stderr[-3000:]
    html = (tmp_path / "report.html").read_text()
    assert "Hydroplaning potential against performance margin" in html
    assert "Hydroplaning risk split by mechanism" in html
    assert "threshold, 0.02 per pass" in html  # the caption's template saw the config
