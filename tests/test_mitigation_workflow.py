"""The workflow plans, for each mitigation scenario, only the stages its change touches.

A dry run of the `mitigation` and `uncertainty` targets on the demo's config with three
scenarios of different kinds: the job counts are those the change → stage table of
docs/mitigation.md says (speed: potential, risk; MPD: also the six WFT solves; ruts: also
the routing), beside one base run.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest
import yaml
from conftest import console_script, copy_workflow

REPO = Path(__file__).resolve().parents[1]


def _jobs(text: str) -> dict[str, int]:
    table = text[text.index("Job stats:"):]
    jobs = {}
    for line in table.splitlines()[3:]:
        m = re.match(r"^(\S+)\s+(\d+)$", line.strip())
        if not m or m.group(1) == "total":
            break
        jobs[m.group(1)] = int(m.group(2))
    return jobs


@pytest.mark.slow
def test_each_scenario_reruns_only_what_its_change_touches(tmp_path):
    copy_workflow(tmp_path)
    cfg = yaml.safe_load((REPO / "config" / "demo.yaml").read_text())
    road = {"road_id": "12099000", "station_from_m": 100, "station_to_m": 200}
    cfg["mitigation"] = {"scenarios": [
        {"name": "slower", "section": road, "speed_kmh": 60},
        {"name": "textured", "section": road, "mpd_mm": 1.4},
        {"name": "no_ruts", "section": road, "fill_ruts": True},
    ]}
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(cfg))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([console_script("snakemake"), "mitigation", "uncertainty", "-n", "--cores", "2", "--configfile", "mine.yaml"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=900, env=env)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    jobs = _jobs(out)
    n_rain = len(cfg["rain"]["classes"])
    assert jobs["wft"] == n_rain and jobs["route"] == 1 and jobs["potential"] == 1  # the base run, once
    assert jobs["mitigation_edit"] == 3  # operating, mpd_mm, surface: one copy per scenario
    assert jobs["mitigation_route"] == 1  # only the rut filling changes the surface
    assert jobs["mitigation_wft"] == 2 * n_rain  # MPD and ruts re-solve the films; the speed change does not
    assert jobs["mitigation_potential"] == 3 and jobs["mitigation_risk"] == 3 and jobs["mitigation_table"] == 1
    # the uncertainty target: the demo's stand-in bound grids, P(W|S) on each bound, the draws
    assert jobs["demo_rainfall_bounds"] == 1 and jobs["uncertainty_rain_classes"] == 2
    assert jobs["uncertainty_bands"] == 1
    for name in ("slower", "textured", "no_ruts"):
        assert f"results/demo/mitigation/{name}/risk.tif" in out
    assert "results/demo/mitigation/slower/wft/" not in out


@pytest.mark.slow
def test_a_bad_scenario_stops_the_workflow_with_one_line(tmp_path):
    copy_workflow(tmp_path)
    cfg = yaml.safe_load((REPO / "config" / "demo.yaml").read_text())
    cfg["mitigation"] = {"scenarios": [{"name": "x", "section": {"road_id": "1", "station_from_m": 5,
                                                                    "station_to_m": 1}, "speed_kmh": 60}]}
    (tmp_path / "mine.yaml").write_text(yaml.safe_dump(cfg))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([console_script("snakemake"), "mitigation", "-n", "--cores", "1", "--configfile", "mine.yaml"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=900, env=env)
    assert proc.returncode != 0
    assert "mitigation.scenarios 'x': a road section needs station_from_m < station_to_m" in proc.stdout + proc.stderr
