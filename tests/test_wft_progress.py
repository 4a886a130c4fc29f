"""Progress of the dynamic and hybrid solves in the log, and the steady-state options of
``hydrorisk wft`` (issue 9 item 4): ``--max-simulated-s``, ``--steady-tol``, and the
"no steady state" advice naming them as the CLI and the config spell them."""

from __future__ import annotations

import json
import logging
import re

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from hydrorisk_gis.cli import main
from hydrorisk_gis.io.config import validate_config
from hydrorisk_gis.kernels.shallow_water import run_local_inertial
from hydrorisk_gis.ops.wft import progress as progress_mod
from hydrorisk_gis.ops.wft.progress import SolverProgress, not_steady_advice, steady_share

DX = 0.25


class FakeClock:
    """A wall clock that advances by *step_s* at every reading."""

    def __init__(self, step_s):
        self.t, self.step_s = 0.0, step_s

    def __call__(self):
        self.t += self.step_s
        return self.t


def _plane(tmp_path, crs, nr=20, nc=40):
    r, c = np.mgrid[0:nr, 0:nc]
    z = 10.0 - 0.02 * c * DX - 0.01 * r * DX
    path = tmp_path / "plane.tif"
    with rasterio.open(path, "w", driver="GTiff", width=nc, height=nr, count=1, dtype="float32", crs=crs,
                       transform=from_origin(500000.0, 3000000.0, DX, DX), nodata=-9999.0) as dst:
        dst.write(z.astype("float32"), 1)
    return path


def test_lines_come_at_most_every_interval_with_the_rates_counted_by_hand(caplog):
    clock = FakeClock(1.0)  # the kernel calls back about once a second
    prog = SolverProgress("dynamic", duration_s=None, max_simulated_s=3600.0, steady_tol=1e-3, every_s=9.0,
                          clock=clock)
    with caplog.at_level(logging.INFO, logger="hydrorisk_gis.ops.wft.progress"):
        for k in range(1, 36):  # 35 s of wall time, 100 steps and 2 s simulated per second
            prog(2.0 * k, 100 * k, 0.5)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == prog.lines == 3  # at 9, 18, 27 s: never more than 10 s apart
    # the first line: 9 s of wall time since the start, 900 steps -> 100 steps/s, 18 s simulated
    assert lines[0].startswith("dynamic: 18.0 s simulated, 900 steps (100 steps/s)")
    assert "outflow/rain 0.5000: 50.0 % of the way to steady state (within 0.001 of 1)" in lines[0]
    assert "0 % of the 3600 s cap" in lines[0]  # 18 / 3600 = 0.5 %
    fixed = SolverProgress("dynamic", duration_s=200.0, max_simulated_s=3600.0, steady_tol=1e-3, every_s=0.0,
                           clock=FakeClock(2.0))
    assert fixed.describe(50.0, 10, 0.9, 5.0) == "50.0 s simulated, 10 steps (5 steps/s), 25 % of --duration-s 200 s"


def test_the_share_of_steady_state():
    assert steady_share(1.0) == 100.0 and steady_share(0.25) == 25.0
    assert steady_share(1.1) == pytest.approx(90.0)  # draining back down counts as short of steady
    assert steady_share(2.5) == 0.0 and np.isnan(steady_share(float("nan")))


def test_the_kernel_loop_reports_progress_to_the_callback(caplog):
    z = 10.0 - 0.02 * np.arange(30)[None, :] * DX + np.zeros((10, 1))
    prog = SolverProgress("dynamic", duration_s=None, max_simulated_s=3600.0, steady_tol=1e-3, every_s=0.0)
    with caplog.at_level(logging.INFO, logger="hydrorisk_gis.ops.wft.progress"):
        res = run_local_inertial(z, dx_m=DX, rain_m_s=100 / 3.6e6, mannings_n=0.015, progress=prog)
    assert res.steady_state and prog.lines >= 1
    last = caplog.records[-1].getMessage()  # the kernel's final call: the end state
    assert f"{res.simulated_s:.1f} s simulated, {res.steps} steps" in last


@pytest.mark.parametrize("solver", ["dynamic", "hybrid"])
def test_the_command_logs_progress(tmp_path, utm_crs, caplog, monkeypatch, solver):
    monkeypatch.setattr(progress_mod, "PROGRESS_EVERY_S", 0.0)  # every callback: a line
    surf = _plane(tmp_path, utm_crs)
    extra = ["--hybrid-wft-mm", "0.5"] if solver == "hybrid" else []
    with caplog.at_level(logging.INFO, logger="hydrorisk_gis"):
        assert main(["wft", str(surf), "-o", str(tmp_path / "w.tif"), "--intensity", "150", "--solver", solver,
                     *extra]) == 0
    label = "dynamic" if solver == "dynamic" else r"hybrid window 1/\d+"
    pattern = re.compile(label + r": \d+\.\d s simulated, \d+ steps \(\d+ steps/s\), outflow/rain \d\.\d{4}: "
                                 r"\d+\.\d % of the way to steady state \(within 0.001 of 1\), \d+ % of the 3600 s cap")
    assert any(pattern.match(m) for m in caplog.messages), caplog.messages[-5:]


def test_tiled_runs_log_progress_too(tmp_path, utm_crs, caplog, monkeypatch):
    monkeypatch.setattr(progress_mod, "PROGRESS_EVERY_S", 0.0)
    surf = _plane(tmp_path, utm_crs, nr=20, nc=40)
    with caplog.at_level(logging.INFO, logger="hydrorisk_gis"):
        assert main(["wft", str(surf), "-o", str(tmp_path / "w.tif"), "--intensity", "150", "--solver", "dynamic",
                     "--tile-size", "16"]) == 0
    assert any(m.startswith("dynamic (tiled): ") and "steps/s" in m for m in caplog.messages)


def test_not_steady_names_the_options_as_spelled(tmp_path, utm_crs, caplog):
    surf = _plane(tmp_path, utm_crs)
    report = tmp_path / "r.json"
    with caplog.at_level(logging.WARNING, logger="hydrorisk_gis"):
        assert main(["wft", str(surf), "-o", str(tmp_path / "w.tif"), "--intensity", "150", "--solver", "dynamic",
                     "--max-simulated-s", "5", "--steady-tol", "0.0005", "--report", str(report)]) == 0
    rep = json.loads(report.read_text())
    assert rep["steady_state"] is False and rep["simulated_s"] == pytest.approx(5.0)
    assert rep["max_simulated_s"] == 5.0 and rep["steady_tol"] == 0.0005
    advice = rep["steady_state_advice"]
    assert advice == not_steady_advice(max_simulated_s=5.0, steady_tol=0.0005)
    for spelled in ("--max-simulated-s", "wft.max_simulated_s", "--steady-tol", "wft.steady_tol", "now 5 s",
                    "now 0.0005"):
        assert spelled in advice
    assert any(advice in m for m in caplog.messages)
    # and every spelling is real: the CLI takes the options, the config the keys
    cfg = validate_config({"wft": {"max_simulated_s": 7200, "steady_tol": 0.002}})
    assert cfg["wft"]["max_simulated_s"] == 7200 and cfg["wft"]["steady_tol"] == 0.002
    # a tighter tolerance takes longer to reach: the option reaches the solver
    steady = {}
    for tol in ("0.01", "0.0001"):
        out = tmp_path / f"r{tol}.json"
        assert main(["wft", str(surf), "-o", str(tmp_path / "w.tif"), "--intensity", "150", "--solver", "dynamic",
                     "--steady-tol", tol, "--report", str(out)]) == 0
        steady[tol] = json.loads(out.read_text())
    assert steady["0.01"]["steady_state"] and steady["0.0001"]["steady_state"]
    assert steady["0.01"]["simulated_s"] < steady["0.0001"]["simulated_s"]


@pytest.mark.parametrize("args, text", [
    (["--steady-tol", "0"], "--steady-tol"),
    (["--steady-tol", "1.5"], "--steady-tol"),
    (["--max-simulated-s", "-1"], "--max-simulated-s"),
    (["--solver", "hybrid", "--hybrid-max-window-cells", "100"], "--hybrid-max-window-cells must be at least"),
])
def test_bad_steady_options_are_one_line(tmp_path, utm_crs, capsys, args, text):
    surf = _plane(tmp_path, utm_crs)
    out = tmp_path / "w.tif"
    status = main(["wft", str(surf), "-o", str(out), "--intensity", "50", "--solver", "dynamic", *args])
    err = capsys.readouterr().err.strip()
    assert status == 2 and text in err and err.count("\n") == 0 and not out.exists()
