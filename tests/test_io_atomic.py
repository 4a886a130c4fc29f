"""Shared file helpers of io.atomic: JSON in and out, checksums, all-or-nothing output sets."""

from __future__ import annotations

import hashlib
import json

import pytest

from hydrorisk_gis.errors import DataFileError
from hydrorisk_gis.io.atomic import output_set, read_json, sha256_of, write_json


def test_sha256_matches_hashlib_over_several_blocks(tmp_path):
    data = bytes(range(256)) * 9000  # 2.3 MB: more than two 1 MiB read blocks
    path = tmp_path / "blob.bin"
    path.write_bytes(data)
    assert sha256_of(path) == hashlib.sha256(data).hexdigest()
    # the empty file: the published SHA-256 of no bytes (FIPS 180-4 test vector)
    (tmp_path / "empty").write_bytes(b"")
    assert sha256_of(tmp_path / "empty") == "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"


def test_write_json_round_trips_and_leaves_no_temporary(tmp_path):
    data = {"b": [1, 2.5, None], "a": "x"}
    path = write_json(tmp_path / "sub" / "out.json", data, sort_keys=True)
    text = path.read_text(encoding="utf-8")
    assert text == '{\n  "a": "x",\n  "b": [\n    1,\n    2.5,\n    null\n  ]\n}\n'
    assert read_json(path) == data
    assert [p.name for p in path.parent.iterdir()] == ["out.json"]


def test_write_json_failure_keeps_the_old_file(tmp_path):
    path = tmp_path / "out.json"
    path.write_text('{"old": true}\n')
    with pytest.raises(TypeError):
        write_json(path, {"value": object()})
    assert json.loads(path.read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_read_json_errors_name_the_file(tmp_path):
    with pytest.raises(DataFileError, match=r"fleet file '.*nope\.json' does not exist"):
        read_json(tmp_path / "nope.json", "fleet file")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DataFileError, match=r"'.*bad\.json' is not valid JSON"):
        read_json(tmp_path / "bad.json", "summary")


def test_output_set_removes_every_output_when_a_later_one_fails(tmp_path):
    first, second = tmp_path / "a.txt", tmp_path / "b.txt"
    with pytest.raises(RuntimeError, match="disk full"):
        with output_set() as written:
            first.write_text("a")
            written.append(first)
            second.write_text("b")
            written.append(second)
            raise RuntimeError("disk full")
    assert not first.exists() and not second.exists()
    with output_set() as written:
        first.write_text("a")
        written.append(first)
    assert first.read_text() == "a"


def _big_surface(path, n: int = 512):
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin

    rows, cols = np.mgrid[0:n, 0:n]
    z = 10.0 - 0.005 * rows - 0.0025 * cols + 0.002 * np.sin(cols / 7.0)
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float64", crs="EPSG:26917",
                       transform=from_origin(500000.0, 3000000.0, 0.25, 0.25), nodata=-9999.0) as dst:
        dst.write(z, 1)
    return path


@pytest.mark.slow
def test_a_writer_killed_mid_write_leaves_nothing_that_looks_finished(tmp_path):
    """`hydrorisk wft` killed with SIGKILL while it writes its GeoTIFF tile by tile: the output
    name does not exist (only the writer's .partial temporary, which no reader takes for
    the output); the rerun removes that temporary and writes the complete file."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    import rasterio

    repo = Path(__file__).resolve().parents[1]
    surface = _big_surface(tmp_path / "surface.tif")
    out = tmp_path / "out"
    out.mkdir()
    argv = [sys.executable, "-m", "hydrorisk_gis.cli", "wft", str(surface), "--intensity", "40", "--tile-size", "32",
            "--workers", "1", "-o", str(out / "wft.tif"), "--depth-out", str(out / "depth.tif")]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(repo), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    partial = []
    while time.monotonic() < deadline and proc.poll() is None and not partial:
        partial = [p for p in out.iterdir() if ".partial" in p.name and p.stat().st_size > 0]
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert partial, "the writer ended before it could be killed mid-write"
    names = sorted(p.name for p in out.iterdir())
    assert "wft.tif" not in names and "depth.tif" not in names, names
    assert all(n.startswith(".") and ".partial" in n for n in names), names
    # the rerun: complete outputs, no temporary left
    subprocess.run(argv, env=env, check=True, capture_output=True, timeout=600)
    assert sorted(p.name for p in out.iterdir()) == ["depth.tif", "wft.tif"]
    with rasterio.open(out / "wft.tif") as src:
        assert src.shape == (512, 512) and (src.read(1, masked=True).count() > 0.9 * 512 * 512)
