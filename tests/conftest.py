"""Shared fixtures and helpers. Tests build their own data in tmp_path; real LiDAR tiles
come from ../shared/data/real and the tests that use them skip when it is absent.

The helpers are plain functions (a test module imports them: ``from conftest import
write_geotiff``): :func:`write_geotiff` writes a synthetic raster, :func:`console_script`
finds an installed command, :func:`copy_workflow` copies the workflow into a folder of its
own for a Snakemake run, :func:`planned_jobs` reads the jobs a Snakemake run plans.
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_REAL = REPO_ROOT.parent / "shared" / "data" / "real"


@pytest.fixture
def shared_real_data() -> Path:
    """Folder of the real LiDAR tiles (../shared/data/real); skips the test when absent."""
    if not SHARED_REAL.is_dir():
        pytest.skip("../shared/data/real is not present (real-data tests run only beside the shared folder)")
    return SHARED_REAL


@pytest.fixture
def utm_crs():
    """A projected CRS in metres (NAD83 / UTM zone 17N) for synthetic fixtures."""
    from rasterio.crs import CRS

    return CRS.from_epsg(26917)


def write_geotiff(path, bands, *, transform, crs=None, dtype: str = "float32", nodata=np.nan,
                  nonfinite_to_nodata: bool = False) -> Path:
    """Write a GeoTIFF of one or more bands; returns *path*.

    Parameters
    ----------
    path : path-like
        File to write.
    bands : 2-D array or dict
        One band (no band description), or ``{description: 2-D array}``, all of one shape.
    transform : affine.Affine
        Pixel-to-CRS transform (metres for a projected CRS).
    crs : optional
        CRS of the raster; default NAD83 / UTM zone 17N (EPSG:26917).
    dtype : str
        Band data type.
    nodata : float or None
        The nodata value written in the file's metadata.
    nonfinite_to_nodata : bool
        Write NaN and infinite values as *nodata*.
    """
    import rasterio
    from rasterio.crs import CRS

    named = isinstance(bands, dict)
    arrays = list(bands.values()) if named else [bands]
    nrow, ncol = np.shape(arrays[0])
    with rasterio.open(path, "w", driver="GTiff", width=ncol, height=nrow, count=len(arrays), dtype=dtype,
                       crs=CRS.from_epsg(26917) if crs is None else crs, transform=transform, nodata=nodata) as dst:
        for i, values in enumerate(arrays, start=1):
            values = np.asarray(values)
            if nonfinite_to_nodata:
                values = np.where(np.isfinite(values), values, nodata)
            dst.write(values.astype(dtype), i)
            if named:
                dst.set_band_description(i, list(bands)[i - 1])
    return Path(path)


def console_script(name: str) -> str:
    """Path of an installed console script (``snakemake``, ``hydrorisk``): on PATH, else beside Python."""
    return shutil.which(name) or str(Path(sys.executable).with_name(name))


def copy_workflow(dest: Path) -> Path:
    """Copy the workflow (``Snakefile``, ``config/``, ``workflow/``) into *dest* (created); returns *dest*."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("Snakefile", "config", "workflow"):
        src = REPO_ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, dest / name)
    return dest


def planned_jobs(text: str) -> dict[str, int]:
    """Rule -> job count from the ``Job stats`` table Snakemake prints (``{}`` for "Nothing to be done")."""
    if "Nothing to be done" in text:
        return {}
    jobs = {}
    for line in text[text.index("Job stats:"):].splitlines()[3:]:
        m = re.match(r"^(\S+)\s+(\d+)$", line.strip())
        if not m or m.group(1) == "total":
            break
        jobs[m.group(1)] = int(m.group(2))
    return jobs
