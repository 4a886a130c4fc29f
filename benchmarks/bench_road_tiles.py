"""Only road cells (issue 11 item 2): the surface, operating and kinematic WFT commands on a
straight and a 45-degree corridor of the same length, with the road footprint (``--footprint
road``, the default) and with the whole bounding box (``--footprint bbox``).

Each command runs in a fresh process; its wall time, CPU time (user + system) and peak RSS
come from ``os.wait4`` (the child's own rusage). The site is synthetic and built in a
scratch folder (nothing is committed): a two-lane road (2 x 3.66 m lanes, 1.22 m
shoulders) along a centreline of LENGTH at ANGLE degrees, a 1 m DEM over its box (a 1 %
plane, 5 mm noise), a LAZ scan of the 10 m strip along the road (POINTS per m²).

    python benchmarks/bench_road_tiles.py                      # 1 and 4 km, 0 and 45 degrees, road and bbox
    python benchmarks/bench_road_tiles.py --lengths-km 1 --modes road
    python benchmarks/bench_road_tiles.py --skip-bbox-above-mcells 40   # the default: bbox runs of larger grids
                                                                          # would need more RAM than a 2-vCPU VM has
    PYTHONPATH=/path/to/old/checkout python benchmarks/bench_road_tiles.py --modes before   # the code before
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

E0, N0 = 500_000.0, 3_000_000.0
CRS = "EPSG:26917"


def build_site(folder: Path, length_m: float, angle_deg: float, points_per_m2: float, seed: int = 1):
    """Network GeoPackage, DEM GeoTIFF and LAZ scan of one corridor in *folder*."""
    import geopandas as gpd
    import pyproj
    import rasterio
    from rasterio.transform import Affine
    from shapely.geometry import LineString

    from hydrorisk_gis.demo.scan import write_points

    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    a = math.radians(angle_deg)
    ux, uy = math.cos(a), math.sin(a)
    x1, y1 = E0 + length_m * ux, N0 + length_m * uy
    net = folder / "network.gpkg"
    gpd.GeoDataFrame({"ROADWAY_ID": ["10070000"], "SPEED_MPH": [55], "LANES": [2], "LANE_WIDTH_FT": [12.0],
                      "SHLD_WIDTH_FT": [4.0], "ONEWAY": ["N"], "AADT": [12000], "SURF_TYPE": ["DGAC"]},
                     geometry=[LineString([(E0, N0), (x1, y1)])], crs=CRS).to_file(net, layer="centerlines")
    pad = 60.0
    w, e = min(E0, x1) - pad, max(E0, x1) + pad
    s, n = min(N0, y1) - pad, max(N0, y1) + pad
    width, height = int(math.ceil(e - w)), int(math.ceil(n - s))
    tr = Affine(1.0, 0.0, w, 0.0, -1.0, n)
    dem = folder / "dem.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=width, height=height, count=1, dtype="float32", crs=CRS,
                       transform=tr, nodata=-9999, tiled=True, compress="deflate") as dst:
        for r0 in range(0, height, 1024):
            nr = min(1024, height - r0)
            cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(r0, r0 + nr) + 0.5)
            xs, ys = tr * (cols, rows)
            z = 10.0 + 0.01 * (xs - E0) + 0.004 * (ys - N0) + rng.normal(0, 0.005, xs.shape)
            from rasterio.windows import Window

            dst.write(z.astype("float32"), 1, window=Window(0, r0, width, nr))
    npts = int(points_per_m2 * length_m * 10.0)
    along = rng.uniform(0, length_m, npts)
    across = rng.uniform(-5.0, 5.0, npts)
    px, py = E0 + along * ux - across * uy, N0 + along * uy + across * ux
    pz = 10.0 + 0.01 * (px - E0) + 0.004 * (py - N0) - 0.02 * np.abs(across) / 5 + rng.normal(0, 0.002, npts)
    scan = write_points(folder / "scan.laz", px, py, pz, origin_xy=(E0, N0), crs=pyproj.CRS.from_epsg(26917),
                        scale_m=0.001)
    return net, dem, scan


def run(cmd: list[str]) -> dict:
    """Run *cmd*; its wall s, CPU s (user + system) and peak RSS (MB) from the child's own rusage."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{err.decode(errors='replace')[-3000:]}")
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "rss_mb": usage.ru_maxrss / 1024.0}


def bench_one(root: Path, length_km: float, angle: float, mode: str, site, args) -> dict:
    net, dem, scan = site
    hr = shutil.which("hydrorisk") or "hydrorisk"
    out = root / f"{length_km:g}km_{angle:g}deg_{mode}"
    out.mkdir(parents=True, exist_ok=True)
    row = {"length_km": length_km, "angle_deg": angle, "mode": mode}
    row["surface"] = run([hr, "surface", "--dem", str(dem), "--scan", str(scan), "--grid-crs", CRS,
                          "--resolution-m", str(args.resolution_m), "--extent-from", str(net), "--network", str(net),
                          "--buffer-m", str(args.buffer_m)] + ([] if mode == "before" else ["--footprint", mode])
                         + ["-o", str(out)])
    row["operating"] = run([hr, "operating", str(net), "--surface", str(out / "surface.tif"), "-o", str(out)])
    row["wft"] = {"wall_s": float("nan"), "cpu_s": float("nan"), "rss_mb": float("nan")} if args.skip_wft else run([hr, "wft", str(out / "surface.tif"), "-o", str(out / "wft.tif"), "--intensity", "50",
                      "--solver", "kinematic", "--tile-size", str(args.tile_size), "--workers", "2"])
    s = json.loads((out / "surface.json").read_text())
    o = json.loads((out / "operating.json").read_text())
    row["grid_cells"] = s["grid"]["cells"]
    row["footprint_cells"] = s.get("footprint", s["grid"])["cells"]
    row["pavement_cells"] = o["cells"]["pavement"]
    row["surface_tif_mb"] = (out / "surface.tif").stat().st_size / 1e6
    shutil.rmtree(out)
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lengths-km", type=float, nargs="+", default=[1.0, 4.0])
    p.add_argument("--angles", type=float, nargs="+", default=[0.0, 45.0])
    p.add_argument("--modes", nargs="+", default=["bbox", "road"], choices=["bbox", "road", "before"],
                   help="before: the code before the footprint (no --footprint option; run it with PYTHONPATH at a "
                        "checkout of that code), counted as a bbox run")
    p.add_argument("--resolution-m", type=float, default=0.25)
    p.add_argument("--buffer-m", type=float, default=10.0)
    p.add_argument("--points-per-m2", type=float, default=16.0)
    p.add_argument("--tile-size", type=int, default=1024)
    p.add_argument("--skip-bbox-above-mcells", type=float, default=40.0,
                   help="skip bbox runs of grids larger than this (million cells): ~400 B/cell over the three commands")
    p.add_argument("--skip-wft", action="store_true", help="surface and operating only")
    p.add_argument("--workdir", default=None)
    args = p.parse_args(argv)
    root = Path(args.workdir or tempfile.mkdtemp(prefix="bench-road-tiles-"))
    rows = []
    try:
        for length_km in args.lengths_km:
            for angle in args.angles:
                site = build_site(root / f"site_{length_km:g}_{angle:g}", 1000.0 * length_km, angle,
                                  args.points_per_m2)
                for mode in args.modes:
                    if mode in ("bbox", "before"):
                        a = math.radians(angle)
                        box_m = ((1000 * length_km * abs(math.cos(a)) + 2 * args.buffer_m)
                                 * (1000 * length_km * abs(math.sin(a)) + 2 * args.buffer_m))
                        if box_m / args.resolution_m ** 2 / 1e6 > args.skip_bbox_above_mcells:
                            print(f"# skipped bbox {length_km:g} km at {angle:g} deg: "
                                  f"{box_m / args.resolution_m ** 2 / 1e6:.0f} M cells", file=sys.stderr)
                            continue
                    row = bench_one(root, length_km, angle, mode, site, args)
                    rows.append(row)
                    print(json.dumps(row), file=sys.stderr, flush=True)
    finally:
        if not args.workdir:
            shutil.rmtree(root, ignore_errors=True)
    load = os.getloadavg()
    print(f"# {os.cpu_count()} CPUs, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} at the end")
    print("| corridor | footprint | grid cells (M) | computed cells (M) | pavement cells (M) | surface wall / CPU s, "
          "peak MB | operating wall / CPU s, peak MB | wft kinematic wall / CPU s, peak MB | surface.tif MB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        cells = r["footprint_cells"]
        print(f"| {r['length_km']:g} km at {r['angle_deg']:g}° | {r['mode']} | {r['grid_cells'] / 1e6:.2f} | "
              f"{cells / 1e6:.2f} | {r['pavement_cells'] / 1e6:.3f} | "
              + " | ".join(f"{r[k]['wall_s']:.1f} / {r[k]['cpu_s']:.1f}, {r[k]['rss_mb']:.0f}"
                           for k in ("surface", "operating", "wft"))
              + f" | {r['surface_tif_mb']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
