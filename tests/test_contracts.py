"""Stage-file contracts (io.contracts): every file a stage writes holds its declared contract.

The parametrised test runs the workflow on a 50 m demo in tmp_path up to risk.tif (the
real stages, through Snakemake) and checks each stage file against its contract:
bands (names, order, families), dtype, nodata and, where a file states them, units.
The fast tests check the checker itself on hand-made files (it must catch a wrong dtype,
nodata, band order, a missing or extra band, a wrong unit) and that the stages' own band
lists are the contracts' (one definition).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.io import contracts
from hydrorisk_gis.io.contracts import CONTRACTS, check_file


def _write(path, names, dtype="float32", nodata=math.nan, units=None):
    with rasterio.open(path, "w", driver="GTiff", width=4, height=3, count=len(names), dtype=dtype,
                       crs=CRS.from_epsg(26917), transform=Affine(0.25, 0, 0, 0, -0.25, 0), nodata=nodata) as dst:
        for i, name in enumerate(names, start=1):
            dst.write(np.zeros((3, 4), dtype=dtype), i)
            if name:
                dst.set_band_description(i, name)
            if units:
                dst.set_band_unit(i, units[i - 1])
    return path


def test_the_checker_accepts_a_file_that_holds_the_contract(tmp_path):
    names = contracts.risk_band_names(["cornering", "braking"])
    check_file(_write(tmp_path / "risk.tif", names), contracts.RISK)
    check_file(_write(tmp_path / "wft.tif", ["wft_mm"], nodata=-9999.0), contracts.WFT)  # velocities optional
    check_file(_write(tmp_path / "rain.tif", ["p_dry", "p_light", "p_heavy"], units=["probability"] * 3),
               contracts.RAIN_CLASSES)
    check_file(_write(tmp_path / "mask.tif", [None], dtype="uint8", nodata=255), contracts.PAVEMENT_MASK)


@pytest.mark.parametrize("names,dtype,nodata,units,words", [
    (["p_dry", "p_light"], "float64", math.nan, None, ["dtype", "float32"]),
    (["p_dry", "p_light"], "float32", -9999.0, None, ["nodata"]),
    (["p_light", "p_dry"], "float32", math.nan, None, ["p_dry"]),  # order
    (["p_dry"], "float32", math.nan, None, ["p_<class>"]),  # the family is empty
    (["p_dry", "p_light"], "float32", math.nan, ["probability", "mm"], ["unit", "mm"]),
])
def test_the_checker_names_what_breaks_the_contract(tmp_path, names, dtype, nodata, units, words):
    path = _write(tmp_path / "rain.tif", names, dtype=dtype, nodata=nodata, units=units)
    with pytest.raises(DataFileError) as err:
        check_file(path, contracts.RAIN_CLASSES)
    assert all(w in str(err.value) for w in words) and "rain-classes" in str(err.value)


def test_a_band_left_out_or_added_is_caught(tmp_path):
    names = contracts.risk_band_names(["cornering"])
    with pytest.raises(DataFileError, match="cross_slope"):
        check_file(_write(tmp_path / "a.tif", names[:-1]), contracts.RISK)
    with pytest.raises(DataFileError, match="not in the contract"):
        check_file(_write(tmp_path / "b.tif", names + ["extra"]), contracts.RISK)


def test_a_reading_stage_can_only_name_bands_of_the_contract():
    assert contracts.OPERATING.reads("speed_kmh", "heading_x") == ("speed_kmh", "heading_x")
    with pytest.raises(InvalidArgumentError, match="speed_mph"):
        contracts.OPERATING.reads("speed_mph")


def test_the_stages_band_lists_are_the_contracts():
    from hydrorisk_gis.ops import wft
    from hydrorisk_gis.ops.operating import OPERATING_BANDS
    from hydrorisk_gis.ops.potential import OPERATING_READS

    assert OPERATING_BANDS == contracts.OPERATING.names
    assert set(OPERATING_READS) < set(OPERATING_BANDS)
    assert tuple(wft.ROUTING_BANDS) == contracts.ROUTING.names
    from hydrorisk_gis.ops.wft.options import PONDED_BANDS

    assert contracts.WFT.names[-len(PONDED_BANDS):] == PONDED_BANDS
    names = contracts.potential_band_names(["c"], ["car"], ["dry", "light"])
    assert contracts.POTENTIAL.problems(names, ["float32"] * len(names), math.nan) == []


# ----------------------------------------------------------------------------- the demo's files

#: the files of a run up to risk.tif, by contract name (wft_<k> and depth_<k> per rain class)
DEMO_EPOCH = "1710201600"


@pytest.fixture(scope="module")
def demo_work(tmp_path_factory) -> Path:
    """The workflow on a 50 m demo, up to risk.tif, in a copy of the repository."""
    root = Path(__file__).resolve().parents[1]
    dest = tmp_path_factory.mktemp("contracts") / "repo"
    shutil.copytree(root, dest, ignore=shutil.ignore_patterns(".git", "results", "logs", ".snakemake", "resources",
                                                              "__pycache__", "*.egg-info", ".hypothesis"))
    (dest / "short.yaml").write_text("demo: {length_m: 50}\n")
    env = {**os.environ, "SOURCE_DATE_EPOCH": DEMO_EPOCH}
    proc = subprocess.run([sys.executable, "-m", "snakemake", "results/demo/work/risk.tif",
                           "results/demo/work/mannings_n.tif", "--cores", "2", "--configfile", "config/demo.yaml",
                           "short.yaml"],
                          cwd=dest, capture_output=True, text=True, timeout=3600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return dest / "results" / "demo" / "work"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONTRACTS))
def test_every_stage_file_of_a_run_holds_its_contract(demo_work, name):
    contract = CONTRACTS[name]
    pattern = contract.file.removeprefix("work/").replace("<k>", "*")
    files = sorted(demo_work.glob(pattern))
    assert files, f"the run wrote no {contract.file}"
    for path in files:
        check_file(path, contract)
