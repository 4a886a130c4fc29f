"""SIGTERM (a cancelled Snakemake job, Slurm's time limit) leaves nothing half-written.

A real process gets a real SIGTERM while it holds an atomic output's temporary file:
it must exit with 143 (128 + SIGTERM), the temporary must be gone and the output never
have appeared.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import os, signal, sys, time
    from pathlib import Path
    from hydrorisk_gis.cli import terminate_as_exit
    from hydrorisk_gis.io.atomic import atomic_output

    out = Path(sys.argv[1])
    with terminate_as_exit():
        with atomic_output(out) as tmp:
            tmp.write_text("half of it")
            Path(sys.argv[2]).write_text(str(tmp))
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(60)  # the signal interrupts the sleep
    print("not reached")
""")


def test_sigterm_exits_143_and_removes_the_temporary(tmp_path):
    out, record = tmp_path / "risk.tif", tmp_path / "tmp_name.txt"
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(out), str(record)], capture_output=True, text=True,
                          timeout=50)
    assert proc.returncode == 128 + signal.SIGTERM, proc.stderr
    assert "not reached" not in proc.stdout and "Traceback" not in proc.stderr
    tmp = record.read_text()
    assert tmp and not (tmp_path / tmp).exists()
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tmp_name.txt"]


def test_the_previous_handler_is_restored():
    from hydrorisk_gis.cli import terminate_as_exit

    before = signal.getsignal(signal.SIGTERM)
    with terminate_as_exit():
        assert signal.getsignal(signal.SIGTERM) is not before
    assert signal.getsignal(signal.SIGTERM) is before


def test_main_runs_every_command_under_the_handler(monkeypatch):
    from hydrorisk_gis import cli

    seen = []

    def command(*args, **kwargs):  # stands for any subcommand: what handler is installed while it runs
        seen.append(signal.getsignal(signal.SIGTERM))
        return 0

    monkeypatch.setattr(cli.cli, "main", command)
    before = signal.getsignal(signal.SIGTERM)
    assert cli.main(["anything"]) == 0
    assert seen == [cli._terminated] and signal.getsignal(signal.SIGTERM) is before
