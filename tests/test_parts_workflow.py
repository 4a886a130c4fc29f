"""The demo split into 2 parts, end to end, against the unsplit run (split:, issue 11 items 1-2).

A small config (the demo's 600 m, 0.5 m cells, the kinematic solver) runs twice in one
copy of the workflow: as one part (region ``whole``) and with ``split.max_km: 0.45``
(region ``parts``: features 1-2 in p001, feature 3 in p002, cut at station 433.6 m).
The merged GeoPackage must hold the single run's layers, one row per segment, and
segment H_R equal to the unsplit run's within the edge effects of the cut (see
:data:`HR_REL_TOL`); a change to one part's network file plans that part and the
merge only.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import console_script, copy_workflow

pytestmark = pytest.mark.slow

KEY = ["road_id", "direction", "lane_index", "station_from_m"]

#: Relative tolerance on a segment's hr_mean (and a cell's H_R), split against unsplit.
#: With the 50 m buffer every owned pavement cell has its whole upslope area in its
#: part's grid (it lies within the cell's longest flow path, at most 8.3 m on the demo's
#: pavement), and the grids are snapped to one lattice, so the routing, WFT and
#: operating conditions of an owned cell are the unsplit run's; what is left is the
#: order of float32 sums (measured 17 Dec 2026: 5.7e-10 on hr_mean, 6.9e-8 on hr_max,
#: 8.1e-8 per cell). Real edge effects would be larger: a part whose time of
#: concentration (a percentile over its own pavement) picks another rainfall duration
#: for P(W|S) than the whole network's (here both 5 min), or a depression cut by a grid
#: edge (none within 50 m of pavement here) — this tolerance would catch them.
HR_REL_TOL = 1e-6


def _snakemake(cwd: Path, *args: str, timeout: int = 1800) -> subprocess.CompletedProcess:
    proc = subprocess.run([console_script("snakemake"), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)
    if proc.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n"
                             f"{proc.stderr[-4000:]}")
    return proc


def _config(repo: Path, region: str, split: dict | None) -> Path:
    config = yaml.safe_load((repo / "config" / "demo.yaml").read_text())
    config["region"] = region
    config["demo"]["length_m"] = 600
    config["grid"]["resolution_m"] = 0.5
    config["wft"]["solver"] = "kinematic"
    if split:
        config["split"] = split
    path = repo / f"{region}.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    repo = copy_workflow(tmp_path_factory.mktemp("split") / "repo")
    whole = _config(repo, "whole", None)
    parts = _config(repo, "parts", {"max_km": 0.45})
    _snakemake(repo, "--cores", "2", "--configfile", str(whole))
    _snakemake(repo, "--cores", "2", "--configfile", str(parts))
    return repo, parts


def test_merged_geopackage_matches_the_unsplit_run(runs):
    import pyogrio

    repo, _ = runs
    whole_gpkg = repo / "results" / "whole" / "risk.gpkg"
    merged_gpkg = repo / "results" / "parts" / "risk.gpkg"
    layers = lambda p: {name for name, _ in pyogrio.list_layers(p)}  # noqa: E731
    assert layers(merged_gpkg) == layers(whole_gpkg)
    whole = pyogrio.read_dataframe(whole_gpkg, layer="segments")
    merged = pyogrio.read_dataframe(merged_gpkg, layer="segments")
    # one row per place of the network, the same places
    assert not merged.duplicated(KEY).any()
    assert len(merged) == len(whole)
    joined = whole.merge(merged, on=KEY, suffixes=("_whole", "_parts"))
    assert len(joined) == len(whole)
    a, b = joined["hr_mean_whole"].to_numpy(), joined["hr_mean_parts"].to_numpy()
    rel = np.abs(b - a) / np.maximum(np.abs(a), 1e-12)
    assert rel.max() <= HR_REL_TOL, (f"segment hr_mean split vs unsplit: max relative difference {rel.max():.3g} "
                                     f"(median {np.median(rel):.3g}) at station "
                                     f"{joined['station_from_m'].iloc[int(np.argmax(rel))]:.0f} m")
    # ranks are network-wide: 1..n once each over the merged segments
    ranks = merged["rank"].dropna().astype(int).sort_values().to_numpy()
    assert list(ranks) == list(range(1, len(ranks) + 1))
    # the hotspots: no two overlap
    hot = pyogrio.read_dataframe(merged_gpkg, layer="hotspots")
    if len(hot) > 1:
        import shapely

        geoms = hot.geometry.to_numpy()
        tree = shapely.STRtree(geoms)
        left, right = tree.query(geoms, predicate="overlaps")
        assert (left == right).all()


def test_mosaic_covers_the_unsplit_raster(runs):
    import rasterio

    repo, _ = runs
    with rasterio.open(repo / "results" / "whole" / "rasters" / "hydroplaning_risk.tif") as src:
        whole = src.read(1, masked=True)
        transform = src.transform
    with rasterio.open(repo / "results" / "parts" / "rasters" / "hydroplaning_risk.vrt") as src:
        assert src.res == (0.5, 0.5)
        window = rasterio.windows.from_bounds(*rasterio.transform.array_bounds(whole.shape[0], whole.shape[1],
                                                                                transform), src.transform)
        mosaic = src.read(1, window=window, boundless=True, masked=True)
    assert mosaic.shape == whole.shape
    both = ~whole.mask & ~mosaic.mask
    # the pavement cells of the unsplit run are there, and agree but for the cut's edge effects
    assert both.sum() >= 0.99 * (~whole.mask).sum()
    a, b = whole.data[both], mosaic.data[both]
    assert np.median(np.abs(b - a) / np.maximum(a, 1e-12)) <= HR_REL_TOL


def test_a_change_to_one_part_reruns_that_part_and_the_merge(runs):
    import pyogrio

    repo, config = runs
    network = repo / "results" / "parts" / "parts" / "p002" / "network.gpkg"
    # a new speed on part p002's own feature (a touch alone is no change: Snakemake
    # compares the checksum of a file a job wrote)
    frame = pyogrio.read_dataframe(network)
    frame.loc[frame["hr_part"] == "p002", "SPEED_MPH"] = 50
    pyogrio.write_dataframe(frame, network, layer="network", driver="GPKG")
    proc = _snakemake(repo, "-n", "--cores", "2", "--configfile", str(config))
    text = proc.stdout + proc.stderr
    parts = set(re.findall(r"part=(p\d+)", text))
    assert parts == {"p002"}, text[-3000:]
    assert "rule merge" in text or "localrule merge" in text
    assert "checkpoint split_plan" not in text and "rule demo_data" not in text
