"""Scan point selection with several values and repeated flags (issue 9 item 4):
``--scan-classes 2,11`` / repeated ``--scan-classes``, ``--scan-dimension label=1,9`` /
repeated ``--scan-dimension`` (OR within a dimension, AND across), on laspy-written
LAS files in tmp_path; the counts are checked against numpy on the written arrays."""

from __future__ import annotations

import json

import laspy
import numpy as np
import pyproj
import pytest

from hydrorisk_gis.cli import main
from hydrorisk_gis.errors import ConfigError, InvalidArgumentError
from hydrorisk_gis.io.config import validate_config
from hydrorisk_gis.io.grid import working_grid
from hydrorisk_gis.io.pointcloud import parse_classes, parse_dimension_filters, read_scan_points

E0, N0 = 500_000.0, 3_000_000.0
WIDTH_M, HEIGHT_M = 20.0, 10.0


@pytest.fixture()
def scan(tmp_path):
    """A LAS 1.4 file of 6000 points on a plane with classification, ``label`` and ``lane``
    drawn at random; returns (path, the written attributes)."""
    rng = np.random.default_rng(11)
    n = 6000
    x = E0 + rng.uniform(0.05, WIDTH_M - 0.05, n)
    y = N0 + rng.uniform(0.05, HEIGHT_M - 0.05, n)
    z = 3.0 + 0.01 * (x - E0)
    cls = rng.choice(np.array([2, 5, 9, 11], np.uint8), n)
    label = rng.integers(0, 12, n).astype(np.uint8)
    lane = rng.integers(1, 4, n).astype(np.uint8)
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [E0, N0, 0.0]
    header.add_crs(pyproj.CRS.from_epsg(26917))
    header.add_extra_dim(laspy.ExtraBytesParams(name="label", type=np.uint8))
    header.add_extra_dim(laspy.ExtraBytesParams(name="lane", type=np.uint8))
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.classification = cls
    las.label = label
    las.lane = lane
    path = tmp_path / "scan.las"
    las.write(path)
    return path, {"classification": cls, "label": label, "lane": lane}


def _grid():
    return working_grid((E0, N0, E0 + WIDTH_M, N0 + HEIGHT_M), crs="EPSG:26917", resolution_m=1)


def test_parsers_join_values_and_repeated_flags():
    assert parse_classes("2,11") == (2, 11)
    assert parse_classes(["2", "11"]) == parse_classes(["2,11"]) == parse_classes([2, 11]) == (2, 11)
    assert parse_classes(["2,11", "11"]) == (2, 11)  # a repeat is not a second copy
    assert parse_classes([]) is None and parse_classes(None) is None and parse_classes("") is None
    assert parse_dimension_filters("label=1,9") == {"label": (1.0, 9.0)}
    assert parse_dimension_filters(["label=1", "label=9"]) == {"label": (1.0, 9.0)}
    assert parse_dimension_filters(["label=1,9", "lane=2"]) == {"label": (1.0, 9.0), "lane": (2.0,)}
    assert parse_dimension_filters([]) is None
    with pytest.raises(InvalidArgumentError, match=r"NAME=VALUE\[,VALUE...\]"):
        parse_dimension_filters(["label=1", "lane"])
    with pytest.raises(InvalidArgumentError, match="value 'x' is not a number"):
        parse_dimension_filters("label=1,x")
    with pytest.raises(InvalidArgumentError, match="outside 0–255"):
        parse_classes(["2", "300"])


def test_several_values_are_or_within_a_dimension_and_and_across(scan):
    path, attrs = scan
    grid = _grid()
    label, lane, cls = attrs["label"], attrs["lane"], attrs["classification"]
    cases = [
        ({"dimension": "label=1,9"}, np.isin(label, [1, 9])),
        ({"dimension": ["label=1", "label=9"]}, np.isin(label, [1, 9])),
        ({"dimension": ["label=1,9", "lane=2"]}, np.isin(label, [1, 9]) & (lane == 2)),
        ({"dimension": {"lane": [1, 3]}}, np.isin(lane, [1, 3])),
        ({"classes": "2,11"}, np.isin(cls, [2, 11])),
        ({"classes": ["2", "11"]}, np.isin(cls, [2, 11])),
        ({"classes": ["11"], "dimension": ["lane=3"]}, (cls == 11) & (lane == 3)),
    ]
    for kwargs, expected in cases:
        pts = read_scan_points([path], grid, **kwargs)
        assert pts.points_selected == int(expected.sum()), kwargs
        assert pts.points_on_grid == int(expected.sum()), kwargs  # all points lie inside the grid


def test_an_empty_selection_names_every_dimension_and_its_values(scan):
    path, _ = scan
    with pytest.raises(InvalidArgumentError, match=r"label in \{1, 9\} \(values of label present: 0, 1, .*\) "
                                                    r"and lane in \{7\} \(values of lane present: 1, 2, 3\)"):
        read_scan_points([path], _grid(), dimension=["label=1,9", "lane=7"])
    with pytest.raises(InvalidArgumentError, match="has no dimension 'kerb'"):
        read_scan_points([path], _grid(), dimension=["label=1", "kerb=1"])


def test_repeated_flags_through_the_command_keep_every_value(scan, tmp_path, capsys):
    path, attrs = scan
    common = ["surface", "--scan", str(path), "--grid-crs", "EPSG:26917", "--resolution-m", "1",
              "--bounds", str(E0), str(N0), str(E0 + WIDTH_M), str(N0 + HEIGHT_M), "--fill-max-cells", "0"]
    expected = np.isin(attrs["classification"], [2, 11]) & np.isin(attrs["label"], [1, 9]) & (attrs["lane"] == 2)
    rc = main(common + ["--scan-classes", "2", "--scan-classes", "11", "--scan-dimension", "label=1,9",
                        "--scan-dimension", "lane=2", "-o", str(tmp_path / "a")])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "a" / "surface.json").read_text())
    assert summary["scan"]["points_selected"] == int(expected.sum())
    # the last flag alone (what a repeated flag used to keep) selects fewer points
    rc = main(common + ["--scan-classes", "11", "--scan-dimension", "lane=2", "-o", str(tmp_path / "b")])
    assert rc == 0
    last_only = json.loads((tmp_path / "b" / "surface.json").read_text())["scan"]["points_selected"]
    assert last_only == int(((attrs["classification"] == 11) & (attrs["lane"] == 2)).sum()) != int(expected.sum())
    rc = main(common + ["--scan-dimension", "label=1,x", "-o", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 2 and "value 'x' is not a number" in err and "Traceback" not in err


def test_the_config_takes_lists_and_single_strings():
    for classes, dims in (([11, 2], ["label=1,9", "lane=2"]), ("11,2", "label=1"), (None, None)):
        cfg = validate_config({"surface": {"scan_classes": classes, "scan_dimension": dims}})
        assert cfg["surface"]["scan_classes"] == classes and cfg["surface"]["scan_dimension"] == dims
    with pytest.raises(ConfigError, match="surface.scan_classes.1"):
        validate_config({"surface": {"scan_classes": [11, 300]}})
    with pytest.raises(ConfigError, match="surface.scan_dimension.0"):
        validate_config({"surface": {"scan_dimension": [7]}})
