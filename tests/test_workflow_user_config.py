"""A user's config stands alone: never merged over the demo's, validated on its own with the schema's defaults.

The fixture corridor is the demo site written by ``hydrorisk demo-data`` (100 m) into
``data/sr82/`` of a copy of the repository, with its NOAA grids moved to ``data/noaa/``:
exactly the names ``config/example_own_data.yaml`` lists, so that file runs as copied.
"""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import rasterio
import yaml

from hydrorisk_gis.errors import ConfigError
from hydrorisk_gis.io.config import check_config, load_config, validate_config
from conftest import console_script, copy_workflow
from hydrorisk_gis.io.job_resources import GridSize, mem_mb, working_grid_size

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "config" / "example_own_data.yaml"
REGION = "sr82_lee_county"  # the example's region


def _snakemake(cwd: Path, *args: str, timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run([console_script("snakemake"), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def _own_inputs() -> dict:
    return {"dem": ["data/sr82/dem/*.tif"], "network": "data/sr82/network/centerlines.gpkg",
            "fleet": "data/sr82/fleet.csv", "rainfall": ["data/noaa/se*yr05ma.asc"]}


# --- the checks, without Snakemake ------------------------------------------------------------

def test_inputs_with_the_demo_enabled_is_one_error_naming_both():
    cfg = validate_config({"demo": {"enabled": True}, "inputs": _own_inputs()})
    with pytest.raises(ConfigError) as info:
        check_config(cfg)
    message = str(info.value)
    assert "\n" not in message
    assert "demo.enabled: true" in message and "inputs.dem" in message and "inputs.network" in message


def test_a_user_config_takes_the_schema_defaults_not_the_demos():
    """Keys the user leaves out are the schema's defaults; the demo's values (config/demo.yaml) never appear."""
    demo = yaml.safe_load((REPO / "config" / "demo.yaml").read_text())
    cfg = validate_config({"region": "mine", "inputs": _own_inputs(), "rain": {"annual_rainfall_mm": 1200}})
    assert cfg["demo"]["enabled"] is False
    # the demo sets these; a user config that says nothing about them gets the schema's defaults
    assert demo["wft"]["solver"] == "hybrid" and cfg["wft"]["solver"] == "kinematic"
    assert demo["grid"]["resolution_m"] == 0.25 and cfg["grid"]["resolution_m"] == 0.5
    assert demo["network"]["attribute_map"] == {"begin_station": "BEGIN_POST"}
    assert "begin_station" not in cfg["network"]["attribute_map"]


def test_shipped_example_validates_on_its_own():
    cfg = load_config(EXAMPLE)
    assert cfg["demo"]["enabled"] is False and cfg["region"] == REGION


def test_memory_model_is_monotone_and_rounded():
    """mem_mb grows with the grid, with the tile for tiled rules, and is a multiple of 100 MB."""
    small, large = GridSize(300, 2400), GridSize(450, 38000)
    for rule in ("surface", "operating", "potential", "package", "figures"):
        a, b = mem_mb(rule, grid=small), mem_mb(rule, grid=large)
        assert a % 100 == 0 and b % 100 == 0 and b > a, rule
    # risk holds bounded tiles and a cache of a few blocks: flat in the grid (400 MB at 5.19 and 20.7 M cells)
    assert mem_mb("risk", grid=small) == mem_mb("risk", grid=large)
    # the tiled kinematic solve grows little with the grid (5 bytes a cell of bookkeeping: 1083 MB on a 130 M-cell
    # box, 18 Dec), mostly with the tile and the workers
    square = GridSize(4096, 4096)
    assert 0 <= mem_mb("wft", grid=square, tile_size=512, threads=2) - mem_mb("wft", grid=GridSize(2048, 2048),
                                                                               tile_size=512, threads=2) <= 100
    assert mem_mb("wft", grid=GridSize(11400, 11400), tile_size=1024, threads=1) >= 1083
    assert mem_mb("wft", grid=square, tile_size=2048, threads=2) > mem_mb("wft", grid=square, tile_size=512, threads=2)
    assert mem_mb("wft", grid=square, tile_size=512, threads=4) > mem_mb("wft", grid=square, tile_size=512, threads=2)
    assert mem_mb("wft", grid=large, solver="hybrid") > mem_mb("wft", grid=large, solver="kinematic")


def test_footprint_cells_estimate_bounds_the_footprint_mask(tmp_path):
    """The parse-time footprint estimate (length × twice the buffer + half-width, cell area)
    against the cells io.grid.Footprint marks on a 45-degree line and an L-shaped pair: within
    a few per cent above (round caps left out, overlaps counted twice), never far below."""
    import numpy as np
    import shapely
    from rasterio.transform import from_origin

    from hydrorisk_gis.io.grid import Footprint
    from hydrorisk_gis.io.job_resources import footprint_cells
    from hydrorisk_gis.io.rasters import GridSpec

    cfg = {"grid": {"resolution_m": 0.5, "buffer_m": 10.0, "footprint_half_width_m": 5.0}}
    grid = GridSpec(crs="EPSG:26917", transform=from_origin(0.0, 1000.0, 0.5, 0.5), width=2000, height=2000)
    cases = {
        "diagonal": [shapely.LineString([(100, 100), (800, 800)])],
        "L": [shapely.LineString([(100, 900), (100, 300)]), shapely.LineString([(100, 300), (900, 300)])],
    }
    for name, lines in cases.items():
        fp = Footprint(grid, lines, radius_m=15.0, tile_size=256)
        marked = 0
        for r0, c0, nr, nc in fp.windows():
            marked += int(np.count_nonzero(fp.mask(r0, c0, nr, nc)))
        length = sum(line.length for line in lines)
        estimate = footprint_cells(cfg, length_m=length)
        assert 0.97 * marked <= estimate <= 1.05 * marked, (name, estimate, marked)
    # polygons: area + perimeter × buffer (a 100 m x 20 m slab: the buffered rectangle without its corners)
    assert footprint_cells(cfg, area_m2=2000.0, perimeter_m=240.0) == int((2000 + 240 * 10) / 0.25)


def test_footprint_rules_are_sized_on_the_footprint():
    """surface and operating follow the footprint's cells with grid.footprint: road, every other
    rule the grid's; bbox mode or an unknown footprint takes the grid."""
    box = GridSize(11_400, 11_400)  # a 4 km 45-degree corridor at 0.25 m
    road = GridSize(11_400, 11_400, footprint_cells=3_200_000)
    as_footprint = GridSize(1, 3_200_000)  # a grid of the footprint's cells
    for rule in ("surface", "operating", "package"):
        assert mem_mb(rule, grid=road) == mem_mb(rule, grid=as_footprint) < mem_mb(rule, grid=box)
        assert mem_mb(rule, grid=road, footprint="bbox") == mem_mb(rule, grid=box, footprint="bbox") >= \
            mem_mb(rule, grid=box)
    # the bbox surface holds the scan's points whole: far more than the road mode's tiles
    assert mem_mb("surface", grid=box, footprint="bbox") > 5 * mem_mb("surface", grid=road)
    for rule in ("potential", "risk"):
        assert mem_mb(rule, grid=road) == mem_mb(rule, grid=box)
    assert GridSize(10, 10, footprint_cells=10 ** 6).cells_for("surface") == 100


def test_documented_memory_table_is_the_model():
    """docs/workflow.md's table of coefficients is the one the Snakefile uses (no drift)."""
    from hydrorisk_gis.io.job_resources import MARGIN, RULE_MEMORY

    doc = (REPO / "docs" / "workflow.md").read_text()
    section = doc[doc.index("## Threads and memory"):]
    section = section[:section.index("\n## ", 5)]
    assert f"mem_mb = {MARGIN:g} × (base_mb" in section
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0].startswith("`") and cells[1][:1].isdigit():
            rows[cells[0]] = cells[1:4]

    def number(text):
        return 0.0 if text == "—" else float(text)

    names = {"`wft`, kinematic or dynamic": "wft", "`wft`, hybrid or empirical": "wft_hybrid",
             "`surface`, `grid.footprint: bbox`": "surface_bbox"}
    for label, (base, grid_b, tile_b) in rows.items():
        if label == "`fleet`, `surface_codes`":
            assert [number(v) for v in base.split(",")] == [RULE_MEMORY["fleet"].base_mb,
                                                            RULE_MEMORY["surface_codes"].base_mb]
            continue
        model = RULE_MEMORY[names.get(label, label.strip("`"))]
        assert (number(base), number(grid_b), number(tile_b)) == (model.base_mb, model.grid_bytes,
                                                                  model.tile_bytes), label
    assert len(rows) == len(RULE_MEMORY) - 1  # fleet and surface_codes share a row


# --- the workflow on a fixture corridor ---------------------------------------------------------

@pytest.fixture(scope="module")
def corridor(tmp_path_factory) -> Path:
    """A copy of the repository with a 100 m corridor at the example's paths."""
    repo = copy_workflow(tmp_path_factory.mktemp("user_config") / "repo")
    site = repo / "data" / "sr82"
    proc = subprocess.run([console_script("hydrorisk"), "demo-data", str(site), "--length-m", "100"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    (site / "rainfall").rename(repo / "data" / "noaa")
    shutil.copy2(EXAMPLE, repo / "own.yaml")  # as copied, not a byte changed
    return repo


def _write(repo: Path, name: str, cfg: dict) -> str:
    (repo / name).write_text(yaml.safe_dump(cfg, sort_keys=False))
    return name


def _planned_rules(text: str) -> set[str]:
    return set(re.findall(r"^rule (\w+):", text, flags=re.M)) | set(re.findall(r"^localrule (\w+):", text, flags=re.M))


@pytest.mark.slow
def test_no_configfile_still_runs_the_demo(corridor):
    proc = _snakemake(corridor, "-n")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "demo_data" in _planned_rules(out) and "results/demo/work/risk.tif" in out
    assert "data/sr82" not in out


@pytest.mark.slow
def test_the_example_plans_every_stage_on_its_files_and_nothing_of_the_demo(corridor):
    proc = _snakemake(corridor, "-n", "-p", "--configfile", "own.yaml")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    rules = _planned_rules(out)
    assert {"surface", "operating", "route", "mannings_n", "wft", "rain_classes", "fleet", "potential", "risk",
            "package", "figures"} <= rules
    assert "demo_data" not in rules and "resources/demo" not in out and "results/demo/" not in out
    assert f"results/{REGION}/risk.gpkg" in out
    assert "--solver hybrid" in out and "BEGIN_POST" in out  # the example's own settings reach the commands


@pytest.mark.slow
def test_a_user_config_is_not_merged_over_the_demos(corridor):
    """The issue's two leaks: the demo's BEGIN_POST map stopped a network without that column, and the
    demo's settings (hybrid solver, 0.25 m cells) ran in place of the schema's defaults."""
    import geopandas as gpd

    frame = gpd.read_file(corridor / "data" / "sr82" / "network" / "centerlines.gpkg")
    frame.drop(columns=["BEGIN_POST", "END_POST"]).to_file(corridor / "data" / "no_posts.gpkg", driver="GPKG")
    inputs = _own_inputs() | {"network": "data/no_posts.gpkg"}
    name = _write(corridor, "minimal.yaml", {"region": "minimal", "inputs": inputs,
                                              "rain": {"annual_rainfall_mm": 1400}})
    proc = _snakemake(corridor, "-n", "-p", "--configfile", name)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "BEGIN_POST" not in out
    wft_lines = [line for line in out.splitlines() if "hydrorisk wft " in line]
    assert wft_lines and all("--solver kinematic" in line for line in wft_lines)  # schema default
    surface_lines = [line for line in out.splitlines() if "hydrorisk surface " in line]
    assert len(surface_lines) == 1 and "--resolution-m 0.5 " in surface_lines[0]
    assert "demo_data" not in _planned_rules(out)


@pytest.mark.slow
def test_inputs_and_the_demo_together_stop_with_one_line(corridor):
    cfg = yaml.safe_load((corridor / "own.yaml").read_text()) | {"demo": {"enabled": True}}
    proc = _snakemake(corridor, "-n", "--configfile", _write(corridor, "both.yaml", cfg))
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    lines = [line for line in out.splitlines() if "demo.enabled: true are given together" in line]
    assert len(lines) == 1 and "inputs.dem" in lines[0]
    assert "Select jobs to execute" not in out and "rule " not in out


@pytest.mark.slow
def test_the_example_runs_as_copied_and_each_job_fits_its_memory(corridor):
    """A real run of config/example_own_data.yaml, unchanged, on the fixture corridor; then every job's
    peak RSS (its Snakemake benchmark) against the mem_mb it declared, and the grid estimated at parse
    time against the grid the surface stage built."""
    proc = _snakemake(corridor, "--cores", "2", "--configfile", "own.yaml", timeout=1500)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    results = corridor / "results" / REGION
    assert (results / "risk.gpkg").is_file() and (results / "report" / "hotspots.csv").is_file()
    with rasterio.open(results / "work" / "risk.tif") as src:
        band = src.read(list(src.descriptions).index("hydroplaning_risk") + 1, masked=True)
        built = GridSize(rows=src.height, cols=src.width)
    assert band.count() > 1000 and 0.0 <= float(band.min()) and float(band.max()) <= 1.0
    assert not (corridor / "resources" / "demo").exists()

    cfg = load_config(corridor / "own.yaml")
    estimated = working_grid_size(cfg, network=str(corridor / cfg["inputs"]["network"]))
    assert (estimated.rows, estimated.cols) == (built.rows, built.cols)
    assert estimated.footprint_cells is not None and 0 < estimated.footprint_cells  # grid.footprint: road

    threads = {"route": 2, "wft": 2, "potential": 2}  # min(threads.solve / potential = 8, --cores 2)
    checked = 0
    for tsv in sorted((results / "benchmarks").glob("*.tsv")):
        rule = "wft" if tsv.stem.startswith("wft_") else tsv.stem
        with tsv.open() as fh:
            row = list(csv.DictReader(fh, delimiter="\t"))[-1]
        rss_mb = float(row["max_rss"]) if row["max_rss"] not in ("", "NA", "-") else 0.0
        declared = mem_mb(rule, grid=estimated, tile_size=cfg["wft"]["tile_size"], threads=threads.get(rule, 1),
                          solver=cfg["wft"]["solver"], footprint=cfg["grid"]["footprint"])
        assert rss_mb <= declared, f"{tsv.stem}: peak RSS {rss_mb:.0f} MB > mem_mb {declared}"
        checked += 1
    assert checked >= 10


@pytest.mark.slow
def test_without_the_package_the_snakefile_says_how_to_install_it(corridor):
    """The Snakefile needs hydrorisk-gis while it parses; a Python without it gets one line, not a traceback."""
    code = (
        "import sys, importlib.abc\n"
        "class Hide(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name.split('.')[0] == 'hydrorisk_gis':\n"
        "            raise ModuleNotFoundError(f'No module named {name!r}')\n"
        "sys.meta_path.insert(0, Hide())\n"
        "from snakemake.cli import main\n"
        "sys.argv = ['snakemake', '-n']\n"
        "main()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=corridor, capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0
    assert "hydrorisk-gis cannot be imported by the Python that runs snakemake" in out
    assert "pip install -e ." in out and "workflow/envs/hydrorisk.yaml" in out
