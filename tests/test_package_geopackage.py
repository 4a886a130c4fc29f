"""risk.gpkg and rasters/ written by `hydrorisk package` from a synthetic work folder."""

from __future__ import annotations

import hashlib
import io
import shutil
import sqlite3
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pyogrio
import pytest
import rasterio

from hydrorisk_gis.cli import main
from hydrorisk_gis.ops.package import build_package
from hydrorisk_gis.io.qgis_project import read_stored_project
from hydrorisk_gis.io.rasters import read_named_bands
from hydrorisk_gis.kernels.friction import MECHANISMS
from qgis_client.synthetic_work import (F0, FILM_PEAK, G0, HEAVY_SCALE, P_W, RAIN_CLASSES, SHARES, make_work_folder,
                                        notch, risk_fields)


def _film_part_near_the_rut(r2_m2: float) -> float:
    """Closed form of the synthetic film part at r² (m²) from the rut's centre, inside the region where
    both rain classes are film: P(heavy)·Σ share·m·(F0 + (1 − F0)·exp(−r²/2σ²)) + P(light)·G0, σ = 1 m."""
    return (P_W["heavy"] * float(SHARES @ HEAVY_SCALE) * (F0 + (1 - F0) * np.exp(-r2_m2 / 2.0))
            + P_W["light"] * G0)

SYSTEM_GDAL = [shutil.which("ogrinfo"), shutil.which("gdalinfo")]


@pytest.fixture(scope="module")
def packaged(tmp_path_factory):
    root = tmp_path_factory.mktemp("package")
    work = make_work_folder(root / "work")
    config = root / "config.yaml"
    config.write_text("region: synth\npackage:\n  hotspot_threshold: 0.01\n")
    summary = build_package(work, output=root / "risk.gpkg", config_path=config, region="synth")
    return root, work, summary


def test_geopackage_is_version_1_3_with_every_layer(packaged):
    root, _, summary = packaged
    gpkg = root / "risk.gpkg"
    with sqlite3.connect(gpkg) as db:
        app_id = db.execute("PRAGMA application_id").fetchone()[0]
        version = db.execute("PRAGMA user_version").fetchone()[0]
        contents = dict(db.execute("SELECT table_name, data_type FROM gpkg_contents").fetchall())
        integrity = db.execute("PRAGMA integrity_check").fetchone()[0]
    db.close()
    assert app_id == 0x47504B47  # 'GPKG'
    assert version == 10300
    assert integrity == "ok"
    assert contents["segments"] == "features" and contents["hotspots"] == "features"
    assert contents["run_metadata"] == "attributes" and contents["layer_styles"] == "attributes"
    assert contents["segments_table"] == "attributes" and contents["hotspots_table"] == "attributes"
    expected_rasters = ({"hydroplaning_risk", "hydroplaning_risk_film", "hydroplaning_risk_wet_grip",
                         "hydroplaning_risk_dry", "hydroplaning_risk_braking", "hydroplaning_risk_film_braking",
                         "min_pm"} | {f"wft_{k}" for k in RAIN_CLASSES})
    assert {t for t, kind in contents.items() if kind == "2d-gridded-coverage"} == expected_rasters
    assert set(summary["rasters"]) == expected_rasters  # no duplicate table of the primary scenario
    assert not list(root.glob(".risk.*partial*")), "a temporary file was left behind"


@pytest.mark.skipif(not all(SYSTEM_GDAL), reason="GDAL command-line tools (gdal-bin) are not installed")
def test_system_gdal_reads_the_file_without_warnings(packaged):
    root, _, _ = packaged
    gpkg = root / "risk.gpkg"
    version = subprocess.run([SYSTEM_GDAL[1], "--version"], capture_output=True, text=True).stdout
    runs = [[SYSTEM_GDAL[0], "-al", "-so", str(gpkg)], [SYSTEM_GDAL[1], str(gpkg)]]
    runs += [[SYSTEM_GDAL[1], "-checksum", f"GPKG:{gpkg}:{t}"]
             for t in ("hydroplaning_risk", "hydroplaning_risk_film", "wft_heavy", "min_pm")]
    for cmd in runs:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, (cmd, done.stderr)
        assert "warning" not in done.stderr.lower() and "error" not in done.stderr.lower(), (version, cmd, done.stderr)
    for aux in root.glob("*.aux.xml"):
        aux.unlink()


def test_raster_tables_hold_the_input_grids(packaged):
    root, work, _ = packaged
    risk, grid = read_named_bands(work / "risk.tif")
    wft, _ = read_named_bands(work / "wft" / "wft_heavy.tif")
    for table, expected in (("hydroplaning_risk", risk["hydroplaning_risk"]), ("min_pm", risk["min_pm_g"]),
                            ("hydroplaning_risk_film", risk["hydroplaning_risk_film"]),
                            ("hydroplaning_risk_wet_grip", risk["hydroplaning_risk_wet_grip"]),
                            ("hydroplaning_risk_dry", risk["hydroplaning_risk_dry"]), ("wft_heavy", wft["wft_mm"])):
        with rasterio.open(f"GPKG:{root / 'risk.gpkg'}:{table}") as src:
            assert src.dtypes[0] == "float32"
            assert src.nodata == -9999.0  # cells off the pavement read back as missing
            assert src.transform.almost_equals(grid.transform)
            assert src.crs == grid.crs
            values = src.read(1, masked=True).filled(np.nan)
        np.testing.assert_allclose(values, expected.astype(np.float32), rtol=0, atol=0)


def _dominant_over(mask, weights, dominant_index):
    """Brute force: the class index with the largest sum of *weights* over the cells of *mask*."""
    sums = {}
    for w, d in zip(weights[mask], dominant_index[mask]):
        sums[int(d)] = sums.get(int(d), 0.0) + w
    return max(sums, key=sums.get)


def test_vector_layers_and_default_styles(packaged):
    root, _, _ = packaged
    gpkg = root / "risk.gpkg"
    segments = pyogrio.read_dataframe(gpkg, layer="segments")
    hotspots = pyogrio.read_dataframe(gpkg, layer="hotspots")
    assert len(segments) == 8 and len(hotspots) == 1  # the rut only: the polished patch has no film
    # the cells nearest the rut's centre are 0.125 m off in x and y (r² = 2·0.125² m²)
    assert hotspots.loc[0, "hr_film_peak"] == pytest.approx(_film_part_near_the_rut(2 * 0.125 ** 2), rel=1e-6)
    assert hotspots.loc[0, "mechanism"] == "film"
    # dominant classes: brute force over the hotspot's cells, weighted by the film part
    fields = risk_fields()
    film = np.where(notch(), np.nan, fields["film"])
    cells = film >= 0.01  # the default threshold, one pass in a hundred
    contrib = fields["contrib"]
    rain = ["dry", "light", "heavy"][_dominant_over(cells, film, contrib.sum(axis=0).argmax(axis=0))]
    vehicle = ["car", "car_bald", "truck"][_dominant_over(cells, film, contrib.sum(axis=1).argmax(axis=0))]
    assert hotspots.loc[0, "rain_class"] == rain == "heavy"
    assert hotspots.loc[0, "vehicle_class"] == vehicle
    assert hotspots.loc[0, "n_cells"] == cells.sum()
    # the segment parts add up to the total (float32 storage of the bands: relative 1e-6)
    parts = segments["hr_dry_mean"] + segments["hr_wet_grip_mean"] + segments["hr_film_mean"]
    np.testing.assert_allclose(parts, segments["hr_mean"], rtol=1e-6)
    # rank 1 is the lane section with the rut (lane 1, 20-30 m: segment 3), though the polished
    # patch's section (segment 5) has the largest total
    assert segments.loc[segments["rank"] == 1, "segment_id"].item() == 3
    assert segments.loc[segments["hr_cell_p95"].idxmax(), "segment_id"] == 5
    assert segments.loc[segments["segment_id"] == 5, "mechanism"].item() == "wet_grip"
    with sqlite3.connect(gpkg) as db:
        rows = db.execute("SELECT f_table_name, f_table_schema, f_geometry_column, useAsDefault, styleQML, styleSLD "
                          "FROM layer_styles").fetchall()
    db.close()
    assert sorted(r[0] for r in rows) == ["hotspots", "segments"]
    for name, schema, geom_column, default, qml, sld in rows:
        sld_rules = ET.fromstring(sld.encode()).findall(".//{http://www.opengis.net/se}Rule")
        assert schema == "" and geom_column == "geom" and default == 1  # the keys QGIS's OGR provider looks up
        renderer = ET.fromstring(qml.split("\n", 1)[1]).find("renderer-v2")
        if name == "segments":
            assert len(sld_rules) >= 5  # the SLD twin has one rule per class
            assert renderer.get("type") == "graduatedSymbol" and renderer.get("attr") == "hr_film_p95"
            labels = [r.get("label") for r in renderer.find("ranges")]
            assert len(labels) >= 5 and all("per pass" in label for label in labels)
        else:
            assert renderer.get("type") == "categorizedSymbol" and renderer.get("attr") == "mechanism"
            values = [c.get("value") for c in renderer.find("categories")]
            assert sorted(values) == sorted(MECHANISMS)
            assert len(sld_rules) == 3
            symbols = [sym.get("name") for sym in renderer.find("symbols")]
            assert sorted(c.get("symbol") for c in renderer.find("categories")) == sorted(symbols)
        assert renderer.get("attr") in segments.columns.tolist() + hotspots.columns.tolist()


def test_stored_project_uses_paths_relative_to_the_file(packaged):
    root, _, summary = packaged
    qgs = read_stored_project(root / "risk.gpkg", project_name="risk")
    doc = ET.fromstring(qgs.split("\n", 1)[1])
    sources = [e.text for e in doc.iter("datasource")]
    assert len(sources) == 2 + len(summary["rasters"])
    assert all(s.startswith("./risk.gpkg|layername=") or s.startswith("GPKG:./risk.gpkg:") for s in sources)
    assert str(root) not in qgs  # nothing absolute
    renderers = [e.get("type") for e in doc.iter("rasterrenderer")]
    assert renderers == ["singlebandpseudocolor"] * len(summary["rasters"])
    # QGIS's encoding: hex text of a zip archive holding one .qgs
    with sqlite3.connect(root / "risk.gpkg") as db:
        content, metadata = db.execute("SELECT content, metadata FROM qgis_projects WHERE name='risk'").fetchone()
    db.close()
    assert isinstance(content, str) and all(c in "0123456789abcdef" for c in content[:64])
    assert zipfile.ZipFile(io.BytesIO(bytes.fromhex(content))).namelist() == ["risk.qgs"]
    assert "last_modified_time" in metadata


def test_run_metadata_has_checksums_versions_and_config(packaged):
    root, work, _ = packaged
    meta = pyogrio.read_dataframe(root / "risk.gpkg", layer="run_metadata")
    sums = dict(zip(meta.loc[meta.kind == "input_sha256", "key"], meta.loc[meta.kind == "input_sha256", "value"]))
    risk_tif = str(work / "risk.tif")
    assert sums[risk_tif] == hashlib.sha256(Path(risk_tif).read_bytes()).hexdigest()
    assert len(sums) >= 8
    versions = set(meta.loc[meta.kind == "version", "key"])
    assert {"numpy", "rasterio", "python", "gdal (rasterio)"} <= versions
    config = meta.loc[meta.kind == "config", "value"].tolist()
    assert config and "hotspot_threshold" in config[0]


def test_geotiffs_are_cloud_optimized_with_qml_sidecars(packaged):
    from rio_cogeo.cogeo import cog_validate

    root, work, summary = packaged
    risk, _ = read_named_bands(work / "risk.tif")
    for name in summary["rasters"]:
        tif = root / "rasters" / f"{name}.tif"
        with rasterio.open(tif) as src:
            assert src.profile["tiled"] and src.block_shapes == [(256, 256)]
            assert src.dtypes[0] == "float32" and src.descriptions == (name,)
            assert src.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") == "COG"
        valid, errors, _ = cog_validate(str(tif), quiet=True)
        assert valid and errors == [], (name, errors)
        qml = ET.fromstring(tif.with_suffix(".qml").read_text().split("\n", 1)[1])
        assert qml.find("pipe/rasterrenderer").get("type") == "singlebandpseudocolor"
    with rasterio.open(root / "rasters" / "hydroplaning_risk.tif") as src:
        assert src.nodata == -9999.0
        np.testing.assert_array_equal(src.read(1, masked=True).filled(np.nan),
                                      risk["hydroplaning_risk"].astype(np.float32))


def test_package_command_errors_are_one_line_and_leave_no_output(tmp_path, capsys):
    work = make_work_folder(tmp_path / "work")
    (work / "wft" / "wft_heavy.tif").unlink()
    status = main(["package", "--work", str(work), "-o", str(tmp_path / "risk.gpkg")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and "wft_heavy.tif" in err[0] and "does not exist" in err[0]
    assert not (tmp_path / "risk.gpkg").exists()
    assert not list(tmp_path.glob(".risk*"))


def test_package_command_runs_end_to_end(tmp_path, capsys):
    # risk.tif without the risk stage's tags: class names come from rain_classes.json / fleet.json
    work = make_work_folder(tmp_path / "work", risk_tags=False)
    status = main(["package", "--work", str(work), "-o", str(tmp_path / "out" / "risk.gpkg"),
                   "--hotspot-on", "total", "--hotspot-threshold", "0.03", "--rank-by", "hr_max"])
    assert status == 0
    assert "package:" in capsys.readouterr().err
    hotspots = pyogrio.read_dataframe(tmp_path / "out" / "risk.gpkg", layer="hotspots")
    # on the total the hotspot is the polished patch, a wet-grip hotspot; the cells at or above 0.03
    total = np.where(notch(), np.nan, risk_fields()["total"])
    assert len(hotspots) == 1 and hotspots.loc[0, "n_cells"] == (total >= 0.03).sum()
    assert hotspots.loc[0, "mechanism"] == "wet_grip" and hotspots.loc[0, "rain_class"] == "light"
    assert (tmp_path / "out" / "rasters" / "hydroplaning_risk.qml").is_file()
    assert (tmp_path / "out" / "rasters" / "hydroplaning_risk_film.qml").is_file()
    meta = pyogrio.read_dataframe(tmp_path / "out" / "risk.gpkg", layer="run_metadata")
    assert meta.loc[meta.key == "hotspot_on", "value"].item() == "total"


def test_risk_raster_without_the_parts_is_a_one_line_error(tmp_path, capsys):
    work = make_work_folder(tmp_path / "work", split=False)
    status = main(["package", "--work", str(work), "-o", str(tmp_path / "risk.gpkg")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert "hydroplaning_risk_film" in err[0] and "rerun `hydrorisk risk`" in err[0]
    assert not (tmp_path / "risk.gpkg").exists()


def test_no_film_hotspot_when_the_threshold_is_above_the_film_part(tmp_path, caplog):
    # 0.05 per pass is above the film part everywhere (at most FILM_PEAK ≈ 0.016): no hotspot, and
    # the log says how large the film part gets
    work = make_work_folder(tmp_path / "work")
    summary = build_package(work, output=tmp_path / "risk.gpkg", hotspot_threshold=0.05)
    assert summary["hotspots"] == 0 and FILM_PEAK < 0.05
    largest = _film_part_near_the_rut(2 * 0.125 ** 2)
    assert summary["hotspot_part_max"] == pytest.approx(largest, rel=1e-6)
    message = next(r.getMessage() for r in caplog.records if "below the threshold" in r.getMessage())
    assert f"at most {largest:.3g} per pass" in message and "0.05" in message


def test_hotspots_on_the_total_use_the_same_default_threshold(tmp_path):
    # one threshold, 0.01 per pass, whichever part: on the total both the polished patch (wet grip)
    # and the rut (film part ≈ 0.016) reach it
    work = make_work_folder(tmp_path / "work")
    summary = build_package(work, output=tmp_path / "risk.gpkg", hotspot_on="total")
    assert summary["hotspot_threshold_used"] == 0.01
    hotspots = pyogrio.read_dataframe(tmp_path / "risk.gpkg", layer="hotspots")
    total = np.where(notch(), np.nan, risk_fields()["total"])
    assert sorted(hotspots["mechanism"]) == ["film", "wet_grip"]
    assert hotspots["n_cells"].sum() == (total >= 0.01).sum()
    assert hotspots.loc[hotspots["rank"] == 1, "mechanism"].item() == "wet_grip"  # the larger total


def test_cli_rank_choices_are_the_aggregate_rank_fields():
    from hydrorisk_gis.commands.package import _RANK_FIELDS
    from hydrorisk_gis.ops.aggregate import RANK_FIELDS

    assert _RANK_FIELDS == RANK_FIELDS


def test_class_names_come_from_the_risk_stage_tags(tmp_path):
    from hydrorisk_gis.ops.package import risk_tags

    work = make_work_folder(tmp_path / "tagged")
    tags = risk_tags(work / "risk.tif")
    assert tags["dominant_rain_class"] == ["dry", "light", "heavy"]
    assert tags["dominant_vehicle_class"] == ["car", "car_bald", "truck"]
    assert tags["primary_scenario"] == "cornering"
    assert risk_tags(make_work_folder(tmp_path / "plain", risk_tags=False) / "risk.tif") == {}


def test_hotspot_quantile_raises_the_threshold_to_the_worst_share(tmp_path):
    from hydrorisk_gis.ops.package import effective_hotspot_threshold
    from hydrorisk_gis.errors import InvalidArgumentError

    hr = np.arange(1, 101, dtype=float) / 100.0  # 0.01 ... 1.00
    hr_grid = np.append(hr, np.nan).reshape(1, -1)
    assert effective_hotspot_threshold(hr_grid, 0.01) == 0.01
    assert effective_hotspot_threshold(hr_grid, 0.01, quantile=0.9) == pytest.approx(np.quantile(hr, 0.9))
    assert effective_hotspot_threshold(hr_grid, 0.99, quantile=0.5) == 0.99  # never below the absolute value
    with pytest.raises(InvalidArgumentError, match="quantile"):
        effective_hotspot_threshold(hr_grid, 0.01, quantile=1.5)
    work = make_work_folder(tmp_path / "work")
    summary = build_package(work, output=tmp_path / "risk.gpkg", hotspot_quantile=0.99)
    risk, _ = read_named_bands(work / "risk.tif")
    film = risk["hydroplaning_risk_film"]  # the hotspots are built on the film part
    assert summary["hotspot_threshold_used"] == pytest.approx(max(0.01, np.nanquantile(film, 0.99)))
    hotspots = pyogrio.read_dataframe(tmp_path / "risk.gpkg", layer="hotspots")
    used = summary["hotspot_threshold_used"]
    assert hotspots["n_cells"].sum() == (film >= used).sum()  # one hotspot holds every cell at or above it
    assert (film > used).sum() <= 0.01 * np.isfinite(film).sum()  # the worst 1 % (ties at the quantile aside)
