"""A network cut into parts (hydrorisk_gis.ops.parts, `hydrorisk split`): lengths, buffers, ownership.

The answers come from the fixtures' own geometry (shapely lengths and distances of
lines built here), brute-force enumeration, and the rule stated in the docstrings.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hydrorisk_gis.errors import ConfigError

CRS = "EPSG:26917"


def _diagonal_network(n=12, seed=3):
    """A diagonal road of n features (lengths 40-160 m, jittered vertices) and a crossing road."""
    import geopandas as gpd
    import shapely

    rng = np.random.default_rng(seed)
    x0, y0 = 413000.0, 2946000.0
    rows, station = [], 0.0
    heading = math.radians(35.0)
    x, y = x0, y0
    for i in range(n):
        length = float(rng.uniform(40, 160))
        k = 5
        pts = [(x, y)]
        for j in range(1, k + 1):
            pts.append((x + math.cos(heading) * length * j / k + rng.normal(0, 0.3),
                        y + math.sin(heading) * length * j / k + rng.normal(0, 0.3)))
        line = shapely.LineString(pts)
        rows.append({"ROADWAY_ID": "R1", "BEGIN_POST": station / 1609.344, "COUNTY": "Lee" if i < n // 2 else "Collier",
                     "geometry": line})
        station += line.length
        x, y = pts[-1]
    # a second road crossing the first near its middle
    cx, cy = rows[n // 2]["geometry"].coords[0]
    rows.append({"ROADWAY_ID": "R2", "BEGIN_POST": 0.0, "COUNTY": "Lee",
                 "geometry": shapely.LineString([(cx - 80, cy + 80), (cx + 80, cy - 80)])})
    return gpd.GeoDataFrame(rows, crs=CRS)


@pytest.fixture
def network_file(tmp_path):
    path = tmp_path / "roads.gpkg"
    _diagonal_network().to_file(path, layer="roads", driver="GPKG")
    return path


def test_group_by_length_sums_and_bounds():
    from hydrorisk_gis.ops.parts import group_by_length

    rng = np.random.default_rng(0)
    for _ in range(50):
        lengths = rng.uniform(1, 500, size=rng.integers(1, 40))
        max_m = float(rng.uniform(100, 2000))
        order = rng.permutation(len(lengths))
        parts = group_by_length(lengths, max_m, order=order)
        # every feature once, in the given order
        assert [i for p in parts for i in p] == list(order)
        for k, p in enumerate(parts):
            total = lengths[p].sum()
            # at most max_m, or one feature alone that is longer (max_m + one feature)
            assert total <= max_m + 1e-9 or len(p) == 1
            assert total <= max_m + lengths[p].max() + 1e-9
            # greedy: the next feature would not have fitted
            if k + 1 < len(parts):
                assert total + lengths[parts[k + 1][0]] > max_m


def test_group_by_length_closes_at_a_change_of_road():
    from hydrorisk_gis.ops.parts import group_by_length

    parts = group_by_length([10, 10, 10, 10], 1000.0, groups=np.array(["A", "A", "B", "B"]))
    assert parts == [[0, 1], [2, 3]]


def test_split_by_max_km_on_a_network_file(network_file):
    import shapely

    from hydrorisk_gis.ops.parts import plan_from_config, read_lines

    frame = read_lines(network_file, working_crs=CRS)
    lengths = np.array([g.length for g in frame.geometry])
    plan = plan_from_config(network_file, split={"max_km": 0.3, "buffer_m": 50}, working_crs=CRS,
                            road_column="ROADWAY_ID", station_column="BEGIN_POST")
    parts = plan["parts"]
    assert len(parts) > 2
    # lengths add up to the network's; each part <= max_km + one feature
    assert sum(p["length_m"] for p in parts) == pytest.approx(lengths.sum(), rel=1e-12)
    assert plan["network_length_m"] == pytest.approx(lengths.sum(), rel=1e-12)
    for p in parts:
        own = lengths[p["features"]]
        assert p["length_m"] == pytest.approx(own.sum())
        assert p["length_m"] <= 300.0 + 1e-9 or len(p["features"]) == 1
        # one road per part, consecutive stations
        roads = set(frame["ROADWAY_ID"].iloc[p["features"]])
        assert len(roads) == 1
        bounds = shapely.union_all(frame.geometry.iloc[p["features"]].to_numpy()).bounds
        assert p["bounds"] == pytest.approx(list(bounds))
    assert sorted(i for p in parts for i in p["features"]) == list(range(len(frame)))
    assert [p["name"] for p in parts] == [f"p{k:03d}" for k in range(1, len(parts) + 1)]


def test_split_by_attribute_and_aoi(network_file, tmp_path):
    import geopandas as gpd
    import shapely

    from hydrorisk_gis.ops.parts import plan_from_config, read_lines

    frame = read_lines(network_file, working_crs=CRS)
    plan = plan_from_config(network_file, split={"attribute": "COUNTY"}, working_crs=CRS)
    by = {p["name"]: set(p["features"]) for p in plan["parts"]}
    assert set(by) == {"Collier", "Lee"}
    assert by["Lee"] == set(np.flatnonzero(frame["COUNTY"].to_numpy() == "Lee"))

    # AOI: two half-planes (boxes) split at x = the first road's midpoint
    xmin, ymin, xmax, ymax = frame.total_bounds
    xcut = 0.5 * (xmin + xmax)
    boxes = gpd.GeoDataFrame({"NAME": ["West side", "East side"]},
                             geometry=[shapely.box(xmin - 1, ymin - 1, xcut, ymax + 1),
                                       shapely.box(xcut, ymin - 1, xmax + 1, ymax + 1)], crs=CRS)
    aoi = tmp_path / "aoi.gpkg"
    boxes.to_file(aoi, driver="GPKG")
    plan = plan_from_config(network_file, split={"aoi": str(aoi), "aoi_name_field": "NAME"}, working_crs=CRS)
    by = {p["name"]: set(p["features"]) for p in plan["parts"]}
    mids_x = np.array([g.interpolate(0.5, normalized=True).x for g in frame.geometry])
    assert by["West_side"] == set(np.flatnonzero(mids_x < xcut))
    assert by["East_side"] == set(np.flatnonzero(mids_x >= xcut))


def test_part_network_holds_the_others_pieces_within_the_buffer(network_file):
    import shapely

    from hydrorisk_gis.ops.parts import OWNER_COLUMN, ownership, part_network, parts_from_plan, plan_from_config, read_lines

    frame = read_lines(network_file, working_crs=CRS)
    plan = plan_from_config(network_file, split={"max_km": 0.3, "buffer_m": 40}, working_crs=CRS,
                            road_column="ROADWAY_ID", station_column="BEGIN_POST")
    parts = parts_from_plan(plan)
    name = parts[1].name
    net = part_network(frame, parts, name, buffer_m=40.0)
    mine = net[OWNER_COLUMN].to_numpy() == name
    # own features unchanged
    assert mine.sum() == len(parts[1].features)
    for g, i in zip(net.geometry[mine], parts[1].features):
        assert g.equals(frame.geometry.iloc[i])
    own = shapely.union_all(net.geometry[mine].to_numpy())
    # pieces: within the buffer, and all of every other line that lies within it is there
    assert (~mine).sum() >= 1
    for g in net.geometry[~mine]:
        assert shapely.hausdorff_distance(g, shapely.intersection(g, own.buffer(40.0 + 1e-6))) < 1e-6
    zone = own.buffer(40.0)
    others = [frame.geometry.iloc[i] for i in range(len(frame)) if i not in parts[1].features]
    expected = sum(shapely.intersection(g, zone).length for g in others)
    # equal but for the buffer's polygon (8 segments a quarter circle: arcs within
    # r (1 - cos(pi/32)) = 0.19 m at 40 m; two constructions of the union vertex it differently)
    assert net.geometry[~mine].length.sum() == pytest.approx(expected, abs=0.5)
    # owners of the pieces are the parts that own the clipped features
    for owner in set(net[OWNER_COLUMN][~mine]):
        assert owner in {p.name for p in parts} and owner != name
    # ownership: points on the own lines belong, points on the others' lines (away from the cut) do not
    pts_own = [g.interpolate(0.5, normalized=True) for g in net.geometry[mine]]
    assert ownership(pts_own, net, name).all()
    far = [g.interpolate(0.9, normalized=True) for g in net.geometry[~mine] if g.length > 10]
    far = [p for p in far if p.distance(own) > 1.0]
    assert not ownership(far, net, name).any()


def test_split_method_refuses_two_methods():
    from hydrorisk_gis.ops.parts import split_method

    assert split_method({}) is None
    assert split_method({"max_km": None, "buffer_m": 50}) is None
    assert split_method({"attribute": "COUNTY"}) == "attribute"
    with pytest.raises(ConfigError, match="not max_km and attribute"):
        split_method({"max_km": 1.0, "attribute": "COUNTY"})


def test_split_command(network_file, tmp_path):
    from click.testing import CliRunner

    from hydrorisk_gis.cli import cli, main

    plan = tmp_path / "parts.json"
    result = CliRunner().invoke(cli, ["split", str(network_file), "--grid-crs", CRS, "--max-km", "0.4",
                                      "--road-column", "ROADWAY_ID", "--station-column", "BEGIN_POST", "-o", str(plan)])
    assert result.exit_code == 0, result.output
    names = [p["name"] for p in json.loads(plan.read_text())["parts"]]
    out = tmp_path / "p.gpkg"
    result = CliRunner().invoke(cli, ["split", str(network_file), "--grid-crs", CRS, "--from-plan", str(plan),
                                      "--part", names[0], "-o", str(out)])
    assert result.exit_code == 0, result.output
    import pyogrio

    assert "hr_part" in pyogrio.read_dataframe(out).columns
    # a bad column: one line, exit 2, nothing written
    bad = tmp_path / "bad.json"
    assert main(["split", str(network_file), "--grid-crs", CRS, "--attribute", "NOPE", "-o", str(bad)]) == 2
    assert not bad.exists()


def test_a_part_reads_only_the_dem_tiles_over_its_grid(tmp_path):
    import rasterio
    from rasterio.transform import from_origin

    from hydrorisk_gis.ops.parts import rasters_touching

    tiles = []
    for k in range(3):  # 100 m tiles side by side, x = 413000 + 100 k
        path = tmp_path / f"dem_{k}.tif"
        with rasterio.open(path, "w", driver="GTiff", width=100, height=100, count=1, dtype="float32", crs=CRS,
                           transform=from_origin(413000 + 100 * k, 2946100, 1.0, 1.0)) as dst:
            dst.write(np.zeros((1, 100, 100), dtype=np.float32))
        tiles.append(path)
    missing = tmp_path / "not_yet.tif"
    part = (413020.0, 2946040.0, 413080.0, 2946060.0)  # inside tile 0
    assert rasters_touching(tiles, part, crs=CRS, pad_m=10) == [tiles[0]]
    assert rasters_touching(tiles, part, crs=CRS, pad_m=30) == tiles[:2]  # reaches x = 413110
    assert rasters_touching(tiles + [missing], part, crs=CRS, pad_m=0) == [tiles[0], missing]
    assert rasters_touching(tiles, (414000.0, 2946040.0, 414010.0, 2946060.0), crs=CRS, pad_m=10) == []


def test_a_diagonal_road_in_parts_costs_its_pavement_not_its_bounding_box():
    """Issue 11 item 3: each part's grid is its own network's extent, not the network's.

    A straight road at 45 degrees, L = 4 km in 40 features of 100 m, parts of 0.5 km:
    an interior part's network runs l + 2b along the road (its 500 m and the pieces of
    its neighbours within b = 50 m), so its grid is ((l + 2b)/sqrt 2 + 2g)^2 (g =
    grid.buffer_m = 10 m), the end parts' ((l + b)/sqrt 2 + 2g)^2; the whole road's grid
    is (L/sqrt 2 + 2g)^2. Within one cell per side.
    """
    import geopandas as gpd
    import shapely

    from hydrorisk_gis.io.grid import working_grid
    from hydrorisk_gis.ops.parts import part_network, plan_parts

    res, g, b, step = 0.25, 10.0, 50.0, 100.0
    c = math.sqrt(0.5)
    x0, y0 = 413000.0, 2946000.0
    rows = [{"ROADWAY_ID": "R", "BEGIN_POST": i * step / 1609.344,
             "geometry": shapely.LineString([(x0 + c * step * i, y0 + c * step * i),
                                             (x0 + c * step * (i + 1), y0 + c * step * (i + 1))])} for i in range(40)]
    frame = gpd.GeoDataFrame(rows, crs=CRS)
    parts = plan_parts(frame, max_km=0.5 + 1e-9, road_column="ROADWAY_ID", station_column="BEGIN_POST")
    assert len(parts) == 8 and all(len(p.features) == 5 for p in parts)

    def cells(bounds):
        grid = working_grid(np.asarray(bounds) + [-g, -g, g, g], crs=CRS, resolution_m=res)
        return grid.width, grid.height

    for k, p in enumerate(parts):
        w, h = cells(part_network(frame, parts, p.name, buffer_m=b).total_bounds)
        along = 500.0 + (2 * b if 0 < k < len(parts) - 1 else b)
        side = (along * c + 2 * g) / res
        assert abs(w - side) <= 1.01 and abs(h - side) <= 1.01
    w, h = cells(frame.total_bounds)
    assert abs(w - (4000 * c + 2 * g) / res) <= 1.01
    whole = w * h
    in_parts = sum(np.prod(cells(part_network(frame, parts, p.name, buffer_m=b).total_bounds)) for p in parts)
    # (2828 + 20)^2 m^2 against 6 x (424 + 20)^2 + 2 x (389 + 20)^2: 5.3 times fewer cells (and the
    # ratio grows with L: the whole road's grid goes as L^2, the parts' as L)
    assert whole / in_parts == pytest.approx((4000 * c + 20) ** 2 / (6 * (600 * c + 20) ** 2 + 2 * (550 * c + 20) ** 2),
                                             rel=0.01)
