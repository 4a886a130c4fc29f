"""The Slurm profile (workflow/profiles/slurm/, issue 11 item 5), checked by dry runs.

``snakemake -n --profile workflow/profiles/slurm`` plans the workflow with the executor
plugin loaded and the profile's keys applied, but submits nothing (no ``sbatch`` needed).
Every job that runs a command must reach Slurm with its own ``threads`` and its own
``resources: mem_mb`` (the rules', from :mod:`hydrorisk_gis.io.job_resources`): a rule
that set none would show Snakemake's default (``mem_mb=<TBD>`` while its inputs do not
exist, 1000 MB after), which says nothing about the job. The profile's ``set-threads``
must reach both the job and the command (``--workers``), and the memory must follow the
threads, as the memory model says it does for the tiled rules.

A dry run caps ``threads`` at ``--cores`` (1 when not given); a real run with a
non-local executor does not, so the dry runs here pass ``--cores 64``.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
import yaml

from conftest import console_script, copy_workflow

pytestmark = pytest.mark.slow  # a few Snakemake parses, ~15-30 s each on 2 cores

PROFILE = Path("workflow") / "profiles" / "slurm"

#: Rules that run no command (targets gathering other rules' outputs): Snakemake
#: finishes them itself, they never reach Slurm.
AGGREGATE_RULES = {"all", "calibration", "mitigation", "uncertainty"}


@pytest.fixture(scope="module")
def plugin():
    try:
        import snakemake_executor_plugin_slurm  # noqa: F401
    except ImportError as exc:  # pragma: no cover - CI installs the test extra
        pytest.skip(f"snakemake-executor-plugin-slurm cannot import ({exc}); pip install -e '.[test]'")


def _jobs(text: str) -> list[dict]:
    """The jobs of a dry run's printout: rule, threads, resources (str -> str), shell command."""
    jobs = []
    job = None
    for line in text.splitlines():
        m = re.match(r"^(?:local)?(?:rule|checkpoint) (\w+):$", line)
        if m:
            job = {"rule": m.group(1), "threads": 1, "resources": {}, "shell": None}
            jobs.append(job)
            continue
        if job is None:
            continue
        m = re.match(r"^    threads: (\d+)$", line)
        if m:
            job["threads"] = int(m.group(1))
        m = re.match(r"^    resources: (.*)$", line)
        if m:
            job["resources"] = dict(kv.split("=", 1) for kv in m.group(1).split(", "))
        if line.startswith("Shell command: "):
            cmd = line[len("Shell command: "):]
            job["shell"] = None if cmd == "None" else cmd  # Snakemake prints None for a rule without one
    return jobs


def _dry_run(repo: Path, config: Path, *targets: str) -> list[dict]:
    """Dry run of *targets* (rules, files, or options placed before ``-n``) with the Slurm profile."""
    proc = subprocess.run(
        [console_script("snakemake"), *targets, "-n", "--profile", str(PROFILE), "--cores", "64",
         "--configfile", str(config)],
        cwd=repo, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, f"dry run failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    assert "Using profile workflow/profiles/slurm" in proc.stdout + proc.stderr
    jobs = _jobs(proc.stdout)
    assert jobs, f"no job planned:\n{proc.stdout[-2000:]}"
    return jobs


def _config(repo: Path, name: str, **changes) -> Path:
    config = yaml.safe_load((repo / "config" / "demo.yaml").read_text())
    config.update(changes)
    path = repo / f"{name}.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def _profile() -> dict:
    from conftest import REPO_ROOT

    return yaml.safe_load((REPO_ROOT / PROFILE / "config.yaml").read_text())


def _check_every_job(jobs: list[dict]) -> None:
    profile = _profile()
    set_threads = profile["set-threads"]
    for job in jobs:
        rule = job["rule"]
        if rule in AGGREGATE_RULES:
            assert job["shell"] is None, f"{rule} runs a command: it needs threads and mem_mb"
            continue
        assert job["shell"], f"{rule}: no shell command in the dry run"
        res = job["resources"]
        assert re.fullmatch(r"\d+", res.get("mem_mb", "")), f"{rule}: no mem_mb of its own ({res.get('mem_mb')})"
        assert int(res["mem_mb"]) >= 100 and int(res["mem_mb"]) % 100 == 0, (rule, res["mem_mb"])
        assert job["threads"] == set_threads.get(rule, job["threads"]), (rule, job["threads"])
        # the Slurm placement keys of the profile reach every job
        assert res["slurm_partition"] == profile["default-resources"]["slurm_partition"], rule
        want_runtime = profile.get("set-resources", {}).get(rule, {}).get("runtime",
                                                                          profile["default-resources"]["runtime"])
        assert int(res["runtime"]) == want_runtime, (rule, res["runtime"])
        # the threads a job gets are the workers its command starts
        m = re.search(r"--workers (\d+)", job["shell"])
        if m:
            assert int(m.group(1)) == job["threads"], (rule, job["shell"])


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    return copy_workflow(tmp_path_factory.mktemp("profile") / "repo")


def test_demo_every_job_has_threads_and_mem_mb(plugin, repo):
    config = _config(repo, "demo_slurm")
    jobs = _dry_run(repo, config, "all", "calibration", "mitigation", "uncertainty")
    rules = {j["rule"] for j in jobs}
    # the whole demo, and the calibration, mitigation and uncertainty stages
    assert {"surface", "route", "wft", "potential", "risk", "package", "calibrate", "mitigation_wft",
            "uncertainty_bands"} <= rules, rules
    _check_every_job(jobs)
    heavy = {j["rule"]: j["threads"] for j in jobs if j["rule"] in {"route", "wft", "potential"}}
    assert heavy == _profile()["set-threads"], heavy


def test_tiled_jobs_ask_for_the_memory_of_the_threads_they_get(plugin, repo):
    """The same grid at 1 and 8 threads for the WFT: mem_mb follows tile_bytes × tile cells × threads."""
    from hydrorisk_gis.io.job_resources import RULE_MEMORY

    config = _config(repo, "demo_threads")
    one = _dry_run(repo, config, "--set-threads", "wft=1", "route=1")
    eight = _dry_run(repo, config, "--set-threads", "wft=8", "route=8")
    for rule in ("wft", "route"):
        (m1,) = {int(j["resources"]["mem_mb"]) for j in one if j["rule"] == rule}
        (m8,) = {int(j["resources"]["mem_mb"]) for j in eight if j["rule"] == rule}
        model = RULE_MEMORY["wft_hybrid" if rule == "wft" else rule]
        if model.tile_bytes:
            assert m8 > m1, (rule, m1, m8)
        else:
            assert m8 == m1, (rule, m1, m8)


def test_split_run_every_job_has_threads_and_mem_mb(plugin, repo):
    """A split: run plans the checkpoint split_plan first; its jobs and the merge get Slurm resources."""
    config = _config(repo, "split_slurm", region="state", split={"max_km": 0.45})
    jobs = _dry_run(repo, config)
    rules = {j["rule"] for j in jobs}
    assert "split_plan" in rules, rules
    _check_every_job(jobs)
