"""Report figures (`hydrorisk figures`) and the geometry behind Fig. 5."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pyogrio  # noqa: E402
import pytest  # noqa: E402
from matplotlib.image import imread  # noqa: E402

from hydrorisk_gis.cli import main  # noqa: E402
from hydrorisk_gis.report.build import FIGURE_FILES, heaviest_class  # noqa: E402
from hydrorisk_gis.report.envelopes import closest_point_on_ellipse, envelope_margins  # noqa: E402
from hydrorisk_gis.ops.package import build_package  # noqa: E402
from qgis_client.synthetic_work import (MECHANISMS, P_W, SHARES, VEHICLE_CLASSES, WFT_CLASSES,  # noqa: E402
                                        make_work_folder, notch, potential_fields)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("figures")
    work = make_work_folder(root / "work")
    build_package(work, output=root / "risk.gpkg")
    status = main(["figures", "--work", str(work), "--gpkg", str(root / "risk.gpkg"), "-o", str(root / "report")])
    assert status == 0
    return root


def test_every_figure_is_a_drawn_png(report):
    for name in FIGURE_FILES:
        image = imread(report / "report" / name)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 400
        assert float(image[..., :3].std()) > 0.02, f"{name} looks blank"


def test_hotspot_csv_matches_the_hotspot_layer(report):
    table = pd.read_csv(report / "report" / "hotspots.csv")
    layer = pyogrio.read_dataframe(report / "risk.gpkg", layer="hotspots").sort_values("rank")
    assert list(table["rank"]) == list(layer["rank"])
    np.testing.assert_allclose(table["peak_hr"], layer["peak_hr"], rtol=1e-5)
    np.testing.assert_allclose(table["hr_film_peak"], layer["hr_film_peak"], rtol=1e-5)
    np.testing.assert_allclose(table["area_m2"], layer["area_m2"], rtol=1e-9)
    assert list(table["rain_class"]) == ["heavy"]
    assert list(table["mechanism"]) == ["film"]


def test_hr_split_is_the_eq14_terms_by_class_and_mechanism_and_adds_up_to_the_parts(tmp_path):
    from hydrorisk_gis.report.build import build_report as build_figures

    work = make_work_folder(tmp_path / "work")
    build_package(work, output=tmp_path / "risk.gpkg")
    summary = build_figures(work, gpkg=tmp_path / "risk.gpkg", outdir=tmp_path / "report")
    split = summary["split"]
    assert split["classes"] == WFT_CLASSES and split["scenario"] == "cornering"
    # brute force from the synthetic H_P, shares, P(W|S) and mechanisms (Eq. 14 term by term)
    hp, mechanism = potential_fields()
    on = ~notch()
    expected = np.zeros((len(WFT_CLASSES), 3))
    for iw, w in enumerate(WFT_CLASSES):
        term = sum(hp[("cornering", v, w)] * SHARES[iv] for iv, v in enumerate(VEHICLE_CLASSES)) * P_W[w]
        for code in range(3):
            expected[iw, code] = np.where(mechanism[w] == code, term, 0.0)[on].mean()
    np.testing.assert_allclose(split["means"], expected, rtol=1e-5, atol=1e-12)  # float32 files
    # the classes' bars of one mechanism add up to the risk stage's part of H_R
    for code, m in enumerate(MECHANISMS):
        assert split["means"][:, code].sum() == pytest.approx(summary["parts_mean"][m], rel=1e-5)
    assert split["means"][0, 1:].sum() == 0  # the dry class is all dry
    assert imread(tmp_path / "report" / "hr_split.png").shape[1] > 400


def test_hr_split_without_potential_says_so_and_the_other_figures_still_draw(tmp_path):
    from hydrorisk_gis.report.build import build_report as build_figures

    work = make_work_folder(tmp_path / "work")
    build_package(work, output=tmp_path / "risk.gpkg")
    (work / "potential.tif").unlink()
    summary = build_figures(work, gpkg=tmp_path / "risk.gpkg", outdir=tmp_path / "report")
    assert "potential.tif" in summary["split"]["missing"]
    for name in FIGURE_FILES:
        assert (tmp_path / "report" / name).is_file()


def test_figures_from_a_risk_raster_without_the_parts_is_a_one_line_error(tmp_path, capsys):
    work = make_work_folder(tmp_path / "work")
    build_package(work, output=tmp_path / "risk.gpkg")
    old = make_work_folder(tmp_path / "old", split=False)
    (old / "risk.tif").replace(work / "risk.tif")
    status = main(["figures", "--work", str(work), "--gpkg", str(tmp_path / "risk.gpkg"), "-o", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "rerun `hydrorisk risk`" in err[0]


def test_pm_of_a_circular_envelope_is_radius_minus_distance():
    # A circle of radius r: the distance from an inside point p to it is r − |p| (exact).
    cell = {"required_a_brk_g": 0.3, "required_a_y_g": 0.4, "alpha": 0.2, "beta": -5.0,
            "envelopes": [{"rain_class": "dry", "semi_axis_brk_g": 1.1, "semi_axis_y_g": 1.1},
                          {"rain_class": "w6", "semi_axis_brk_g": 0.6, "semi_axis_y_g": 0.6}]}
    out = envelope_margins(cell)
    assert out[0]["pm_g"] == pytest.approx(1.1 - 0.5, abs=1e-9)
    assert out[1]["pm_g"] == pytest.approx(0.6 - 0.5, abs=1e-9)
    # seed worked example (α = 0.2, β = −5): PM 0.6 -> H_P 0.01, PM 0.1 -> H_P 0.94
    assert out[0]["h_p"] == pytest.approx(0.01, abs=0.005)
    assert out[1]["h_p"] == pytest.approx(0.94, abs=0.005)


def test_each_envelope_uses_its_own_required_point():
    # heavy rain: drivers slow, lateral demand 0.3 g instead of 0.5 g; circle radius 0.6 -> PM 0.3
    cell = {"required_a_y_g": 0.5, "alpha": 0.2, "beta": -5.0, "envelopes": [
        {"rain_class": "dry", "semi_axis_brk_g": 1.0, "semi_axis_y_g": 1.0},
        {"rain_class": "heavy", "semi_axis_brk_g": 0.6, "semi_axis_y_g": 0.6, "required_a_y_g": 0.3}]}
    dry, heavy = envelope_margins(cell)
    assert dry["pm_g"] == pytest.approx(0.5, abs=1e-9) and dry["y_g"] == 0.5
    assert heavy["pm_g"] == pytest.approx(0.3, abs=1e-9) and heavy["y_g"] == 0.3


def test_pm_given_in_the_file_is_kept():
    cell = {"required_a_y_g": 0.1, "envelopes": [{"semi_axis_brk_g": 0.5, "semi_axis_y_g": 0.5, "pm_g": 0.123,
                                                  "h_p": 0.5}]}
    assert envelope_margins(cell)[0]["pm_g"] == 0.123 and envelope_margins(cell)[0]["h_p"] == 0.5


def test_closest_point_on_an_ellipse():
    # on a circle the closest point is along the ray through the point
    px, py = closest_point_on_ellipse(0.3, 0.4, 1.0, 1.0)
    assert (px, py) == pytest.approx((0.6, 0.8), abs=1e-3)
    # on an axis the closest point of an ellipse to a point near the centre is the nearer vertex
    px, py = closest_point_on_ellipse(0.0, 0.05, 0.9, 0.4)
    assert (px, py) == pytest.approx((0.0, 0.4), abs=1e-3)
    assert math.hypot(px, py - 0.05) == pytest.approx(0.35, abs=1e-3)


def test_heaviest_class_is_the_largest_representative_intensity():
    classes = [{"name": "a", "representative_mm_h": 50}, {"name": "b", "representative_mm_h": 90},
               {"name": "c", "representative_mm_h": 10}]
    assert heaviest_class(classes)["name"] == "b"


def test_figures_without_worst_cell_file_still_draw_and_explicit_missing_file_is_an_error(tmp_path, capsys):
    work = make_work_folder(tmp_path / "work")
    (work / "worst_cells.json").unlink()
    build_package(work, output=tmp_path / "risk.gpkg")
    assert main(["figures", "--work", str(work), "--gpkg", str(tmp_path / "risk.gpkg"), "-o",
                 str(tmp_path / "r")]) == 0
    assert (tmp_path / "r" / "fig5_pe_pm.png").is_file()
    capsys.readouterr()
    status = main(["figures", "--work", str(work), "--gpkg", str(tmp_path / "risk.gpkg"), "-o", str(tmp_path / "s"),
                   "--worst-cells", str(tmp_path / "nope.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "nope.json" in err[0]
    assert not (tmp_path / "s").exists() or not list((tmp_path / "s").iterdir())


def test_flow_vectors_fall_back_on_the_routing_direction():
    from hydrorisk_gis.report.maps import flow_vectors

    # D-infinity angle counter-clockwise from east (docs/architecture.md): 0 -> east, pi/2 -> north
    routing = {"flow_dir_rad": np.array([[0.0, np.pi / 2, np.pi]])}
    u, v, source = flow_vectors({"wft_mm": np.zeros((1, 3))}, routing)
    np.testing.assert_allclose(u, [[1.0, 0.0, -1.0]], atol=1e-12)
    np.testing.assert_allclose(v, [[0.0, 1.0, 0.0]], atol=1e-12)
    assert "D∞" in source
    bands = {"wft_mm": np.zeros((1, 1)), "velocity_x_m_s": np.ones((1, 1)), "velocity_y_m_s": np.zeros((1, 1))}
    assert flow_vectors(bands, routing)[2].startswith("depth-averaged velocity")
    assert flow_vectors({"wft_mm": np.zeros((1, 1))}, None) == (None, None, None)


def test_figures_with_no_hotspot(tmp_path):
    from hydrorisk_gis.report.build import build_report as build_figures

    work = make_work_folder(tmp_path / "work")
    build_package(work, output=tmp_path / "risk.gpkg", hotspot_threshold=0.99)
    summary = build_figures(work, gpkg=tmp_path / "risk.gpkg", outdir=tmp_path / "report")
    assert summary["hotspots"] == 0
    table = pd.read_csv(tmp_path / "report" / "hotspots.csv")
    assert len(table) == 0 and "peak_hr" in table.columns
    assert imread(tmp_path / "report" / "risk_map.png").shape[0] > 100
