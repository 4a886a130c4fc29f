"""Resume after SIGKILL (issue 12, item 3): a workflow killed in the middle of the WFT stage
and of the packaging stage, rerun with ``--rerun-incomplete``, ends with the same outputs
as a run that was never interrupted.

The demo, shortened to 100 m (``demo.length_m``), built up to ``results/demo/risk.gpkg``
and its tables and rasters (the package stage; the report figures are left out to keep
the test light):

1. run A, uninterrupted;
2. run B in another copy: started, and its whole process group killed with SIGKILL one
   second after Snakemake starts the first ``wft`` job; what is on disk then holds no
   file that looks finished but is not (every GeoTIFF under ``results/`` opens and
   reads in full; no ``risk.gpkg``); ``--unlock`` (a killed Snakemake leaves its lock on
   the folder), then rerun with ``--rerun-incomplete`` to the end;
3. in B again, the package job forced (``--forcerun package``) and killed the same way
   as soon as its GeoPackage temporary exists (mid-write); no ``risk.gpkg`` remains; ``--unlock``, rerun with ``--rerun-incomplete``.

Then B's outputs equal A's: the work rasters by content (pixels bit for bit, grid,
bands, tags), the delivered Cloud-Optimized GeoTIFFs and the CSV tables byte for byte,
``risk.gpkg`` table by table (both runs stamp the same ``SOURCE_DATE_EPOCH``; only
provenance rows — the command line, config paths, work-file checksums — are left out,
as in :mod:`tests.test_determinism`).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rasterio

from conftest import copy_workflow
from test_determinism import DEMO_EPOCH, digest, gpkg_tables, raster_content, volatile_values

pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]  # three demo runs: minutes each on loaded cores

REPO = Path(__file__).resolve().parents[1]
TARGET = "results/demo/risk.gpkg"
LIGHT = "demo: {enabled: true, length_m: 100}\n"


def _env() -> dict:
    return {**os.environ, "SOURCE_DATE_EPOCH": DEMO_EPOCH,
            "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}


def _args(*extra: str) -> list[str]:
    # the target first: --configfile and --forcerun take every word after them
    return [sys.executable, "-m", "snakemake", TARGET, "--cores", "2", *extra, "--configfile", "config/demo.yaml",
            "light.yaml"]


def _run(cwd: Path, *extra: str) -> str:
    proc = subprocess.run(_args(*extra), cwd=cwd, capture_output=True, text=True, timeout=3600, env=_env())
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout + proc.stderr


def _run_and_kill(cwd: Path, rule: str, *extra: str, delay_s: float = 1.0, partial: str | None = None) -> str:
    """Start the workflow, SIGKILL its process group *delay_s* after Snakemake starts a *rule* job
    (or, with *partial*, as soon as a file matching that glob under *cwd* exists: mid-write).

    Snakemake's log is drained by a thread, so the file system is polled every 5 ms whatever
    the log does (a short write must not slip between two polls)."""
    proc = subprocess.Popen(_args(*extra), cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=_env(), start_new_session=True)
    seen: list[str] = []
    started = threading.Event()

    def drain():
        for line in proc.stderr:
            seen.append(line)
            if line.strip() in (f"rule {rule}:", f"localrule {rule}:"):
                started.set()

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    deadline = time.monotonic() + 3600
    try:
        while time.monotonic() < deadline and proc.poll() is None and not started.is_set():
            time.sleep(0.005)
        t_start = time.monotonic()
        while time.monotonic() < deadline and proc.poll() is None:
            if partial is None and time.monotonic() - t_start >= delay_s:
                break
            if partial is not None and started.is_set() and next(cwd.glob(partial), None) is not None:
                break
            time.sleep(0.005)
        ended = proc.poll() is not None
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the group started here: Snakemake and its job shells
        proc.wait(timeout=60)
        reader.join(timeout=60)
        proc.stderr.close()
    assert started.is_set(), "".join(seen)[-3000:]
    return "".join(seen) if not ended else ""


def _assert_nothing_looks_finished_but_is_not(run: Path) -> None:
    for path in sorted((run / "results").rglob("*.tif")):
        if path.name.startswith("."):  # a writer's temporary (.<stem>.<random>.partial.tif): not an output
            continue
        with rasterio.open(path) as src:
            for band in src.indexes:
                src.read(band)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("resume")
    a = copy_workflow(base / "a")
    (a / "light.yaml").write_text(LIGHT)
    _run(a)
    b = copy_workflow(base / "b")
    (b / "light.yaml").write_text(LIGHT)

    assert _run_and_kill(b, "wft"), "the workflow ended before the wft job could be killed"
    _assert_nothing_looks_finished_but_is_not(b)
    assert not (b / TARGET).exists()
    _run(b, "--unlock")  # a killed Snakemake leaves its lock on the folder (what a user does too)
    log = _run(b, "--rerun-incomplete")
    assert "rule wft:" in log or "localrule wft:" in log

    # killed while its GeoPackage temporary exists; a job on fast cores may finish between two
    # polls, so up to five tries (each forces the package job again)
    for _attempt in range(5):
        if _run_and_kill(b, "package", "--forcerun", "package", partial="results/demo/.risk.*.partial.gpkg"):
            break
        _run(b, "--unlock")
    else:
        pytest.fail("the package job finished before the kill in five tries")
    assert not (b / TARGET).exists(), "a killed package job left risk.gpkg"
    _assert_nothing_looks_finished_but_is_not(b)
    _run(b, "--unlock")
    log = _run(b, "--rerun-incomplete")
    assert "rule package:" in log or "localrule package:" in log
    return a / "results" / "demo", b / "results" / "demo"


def _content(path: Path, run_root: Path) -> dict:
    """raster_content with the run's own folder written as <run>: the two runs sit in two
    folders, and fleet.json's ``source`` (copied into potential.tif's tags) is absolute
    (docs/reliability.md §4, provenance)."""
    content = raster_content(path)
    content["tags"] = {k: v.replace(str(run_root), "<run>") for k, v in content["tags"].items()}
    return content


def test_work_rasters_after_resume_equal_the_uninterrupted_run(runs):
    ra, rb = runs
    work = sorted(p.relative_to(ra) for p in (ra / "work").rglob("*.tif"))
    assert len(work) > 10 and work == sorted(p.relative_to(rb) for p in (rb / "work").rglob("*.tif"))
    root_a, root_b = ra.parents[1], rb.parents[1]
    assert [str(p) for p in work if _content(ra / p, root_a) != _content(rb / p, root_b)] == []


def test_delivered_files_after_resume_are_the_same_bytes(runs):
    ra, rb = runs
    files = sorted(p.relative_to(ra) for d in ("rasters", "tables") for p in (ra / d).rglob("*") if p.is_file())
    assert files and files == sorted(p.relative_to(rb) for d in ("rasters", "tables")
                                     for p in (rb / d).rglob("*") if p.is_file())
    assert [str(p) for p in files if digest(ra / p) != digest(rb / p)] == []


def test_geopackage_after_resume_equals_the_uninterrupted_run(runs):
    ra, rb = runs
    ta, tb = gpkg_tables(ra / "risk.gpkg"), gpkg_tables(rb / "risk.gpkg")
    assert ta.keys() == tb.keys() and ta["segments"]  # (the 100 m corridor may hold no hotspot)
    assert [n for n in ta if ta[n] != tb[n]] == []
    assert volatile_values(ra / "risk.gpkg") == volatile_values(rb / "risk.gpkg")


def test_no_temporary_is_left_after_the_resumed_run(runs):
    _, rb = runs
    assert sorted(str(p) for p in rb.rglob("*partial*")) == []
