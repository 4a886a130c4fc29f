"""The real client: Debian's QGIS (system Python) opens a copied risk.gpkg and renders it.

The checks live in ``tests/qgis_client/check_gpkg.py`` (run under ``/usr/bin/python3``
with ``QT_QPA_PLATFORM=offscreen``); ``qgis_client.runner.run_qgis_check`` is the
helper other tests (e.g. the end-to-end demo test) call on any GeoPackage.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio

from hydrorisk_gis.io.qgis_styles import ramp_for
from qgis_client.runner import qgis_unavailable_reason, run_qgis_check
from qgis_client.synthetic_work import make_work_folder

pytestmark = pytest.mark.qgis


@pytest.fixture(scope="module")
def qgis_ready():
    reason = qgis_unavailable_reason()
    if reason:
        pytest.skip(reason)


def test_copied_geopackage_opens_styled_and_renders_in_qgis(qgis_ready, tmp_path):
    from hydrorisk_gis.ops.package import build_package

    work = make_work_folder(tmp_path / "work")
    summary = build_package(work, output=tmp_path / "made" / "risk.gpkg", region="synth")
    # precondition of the render check below (>= 2 colours per layer): every raster of the
    # fixture spans at least two classes of its style, as on the demo
    for name in summary["rasters"]:
        with rasterio.open(tmp_path / "made" / "rasters" / f"{name}.tif") as src:
            values = src.read(1, masked=True).compressed()
        breaks = np.asarray(ramp_for(name).breaks[1:-1])
        assert np.unique(np.searchsorted(breaks, values, side="left")).size >= 2, f"{name} is one colour class"
    # copy to another folder (and remove the original) so only relative paths can work
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy2(tmp_path / "made" / "risk.gpkg", elsewhere / "risk.gpkg")
    shutil.copytree(tmp_path / "made" / "rasters", elsewhere / "rasters")
    shutil.rmtree(tmp_path / "made")
    report = run_qgis_check(elsewhere / "risk.gpkg", tmp_path / "png", rasters_dir=elsewhere / "rasters")
    assert report["ok"], report["failures"]
    assert report["returncode"] == 0
    # vector layers opened on their own come up with their layer_styles default: segments graduated
    # on the film part's p95 with units, hotspots categorized by mechanism
    segments = report["vector_layers"]["segments"]
    assert segments["valid"] and segments["renderer"] == "graduatedSymbol" and segments["classes"] >= 5
    assert segments["field"] == "hr_film_p95" and all("per pass" in label for label in segments["labels"])
    hotspots = report["vector_layers"]["hotspots"]
    assert hotspots["valid"] and hotspots["renderer"] == "categorizedSymbol" and hotspots["field"] == "mechanism"
    assert sorted(hotspots["values"]) == ["dry", "film", "wet_grip"]
    # field aliases with units come with the default style
    assert (report["vector_layers"]["segments"]["aliases"]["hr_cell_p95"]
            == "H_R p95 over the section's cells (probability per pass)")
    assert (report["vector_layers"]["segments"]["aliases"]["hr_film_p95"]
            == "H_R film part, p95 (probability per pass)")
    assert report["vector_layers"]["segments"]["aliases"]["wft_max_heavy_mm"] == "max WFT heavy (mm)"
    assert report["vector_layers"]["hotspots"]["aliases"]["area_m2"] == "area (m²)"
    # the stored project: every vector and raster layer valid, styled, from the copy, rendered non-blank
    layers = report["project"]["layers"]
    assert len(layers) == 2 + len(summary["rasters"])
    rasters = [v for v in layers.values() if v["renderer"] == "singlebandpseudocolor"]
    assert len(rasters) == len(summary["rasters"])
    assert "hydroplaning_risk_film" in summary["rasters"]
    assert any(info["source"].endswith(":hydroplaning_risk_film") for info in layers.values())
    for info in layers.values():
        assert info["valid"] and info["styled"] and info["resolves_to_this_file"]
        assert info["render"]["variance"] > 1.0 and info["render"]["distinct_colours_sampled"] >= 2
        assert Path(info["render"]["png"]).stat().st_size > 1000
    assert len(report["sidecars"]) == len(summary["rasters"])


def test_checker_rejects_a_geopackage_without_styles(qgis_ready, tmp_path):
    """Negative control: a plain GeoPackage (no layer_styles, no project) must fail the check."""
    import geopandas as gpd
    from shapely.geometry import LineString

    gdf = gpd.GeoDataFrame({"hr_cell_p95": [0.1, 0.2]}, geometry=[LineString([(0, 0), (10, 0)]),
                                                             LineString([(0, 5), (10, 5)])], crs=26917)
    gdf.to_file(tmp_path / "plain.gpkg", layer="segments", driver="GPKG")
    report = run_qgis_check(tmp_path / "plain.gpkg", tmp_path / "png")
    assert not report["ok"] and report["returncode"] == 1
    assert report["vector_layers"]["segments"]["renderer"] == "singleSymbol"
    assert any("default style from layer_styles" in f for f in report["failures"])
    assert any("QgsProject.read" in f for f in report["failures"])


if __name__ == "__main__":  # pragma: no cover - manual use: python tests/test_qgis_client.py risk.gpkg out/
    print(json.dumps(run_qgis_check(Path(sys.argv[1]), Path(sys.argv[2])), indent=2))
