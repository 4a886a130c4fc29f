"""Throughput of the performance margin (seed Eq. 5) and of the demo-site writer.

Not a timed test: run it by hand and read the figures. The tests check the answers
(tests/test_physics_margin.py against brute-force sampling, tests/test_demo_site.py
for the demo's files); this script says how fast they come.

    python benchmarks/bench_margin.py                  # 4 M points, 5 repeats, then the demo site
    python benchmarks/bench_margin.py --points 1000000 --repeat 3 --skip-demo

Performance margin: ``performance_margin`` on ``--points`` random required points
(A_brk, A_y uniform in [-1, 1] g) and friction (mu_x, mu_y uniform in [0.1, 1]), grade
and cross-slope 0.02, after a warm-up call on 10 points (numba compiles on first use).
Printed: points per wall-clock second and per CPU second of the process (all its
threads) of each repeat (minimum, median, maximum), the numba threads, and the 1-minute
load average before and after. On a shared machine the wall-clock rate falls with the
load; the rate per CPU second much less.

Demo site: ``hydrorisk_gis.demo.site.write_demo_site`` at its default length into a
temporary folder, ``--repeat`` times: seconds per run (minimum, median, maximum) and
the bytes written, wall-clock and CPU. The demo site's own budget is under 60 s and
30 MB.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _spread(values: list[float]) -> str:
    return f"min {min(values):.3g}, median {statistics.median(values):.3g}, max {max(values):.3g}"


def bench_margin(points: int, repeat: int) -> tuple[list[float], list[float]]:
    """Points per wall-clock second and per CPU second of :func:`performance_margin`, one pair per repeat."""
    from hydrorisk_gis import performance_margin

    rng = np.random.default_rng(0)
    a_brk, a_y = rng.uniform(-1.0, 1.0, (2, points))
    mu_x, mu_y = rng.uniform(0.1, 1.0, (2, points))
    performance_margin(a_brk[:10], a_y[:10], mu_x=mu_x[:10], mu_y=mu_y[:10], tan_grade=0.0, tan_cross=0.0)
    wall, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        performance_margin(a_brk, a_y, mu_x=mu_x, mu_y=mu_y, tan_grade=0.02, tan_cross=0.02)
        wall.append(points / (time.perf_counter() - start))
        cpu.append(points / (time.process_time() - start_cpu))
    return wall, cpu


def bench_demo_site(repeat: int) -> tuple[list[float], list[float], int]:
    """Wall-clock and CPU seconds per :func:`write_demo_site` at its default length, and the bytes it wrote."""
    from hydrorisk_gis.demo.site import write_demo_site

    wall, cpu, size = [], [], 0
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="bench_demo_site_") as tmp:
            start, start_cpu = time.perf_counter(), time.process_time()
            write_demo_site(Path(tmp) / "site")
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
            size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
    return wall, cpu, size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=4_000_000, help="points per margin call (default 4 M)")
    parser.add_argument("--repeat", type=int, default=5, help="timed repeats of each (default 5)")
    parser.add_argument("--demo-repeat", type=int, default=3, help="timed demo-site runs (default 3)")
    parser.add_argument("--skip-demo", action="store_true", help="only the performance margin")
    args = parser.parse_args(argv)

    import numba

    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
          f"numba {numba.__version__}, numba threads {numba.get_num_threads()}")
    load0 = os.getloadavg()[0]
    wall, cpu = bench_margin(args.points, args.repeat)
    print(f"performance_margin, {args.points:,} points, million points per wall-clock s: "
          f"{_spread([r / 1e6 for r in wall])}; per CPU s: {_spread([r / 1e6 for r in cpu])} "
          f"(load {load0:.1f} -> {os.getloadavg()[0]:.1f})")
    if not args.skip_demo:
        load0 = os.getloadavg()[0]
        wall, cpu, size = bench_demo_site(args.demo_repeat)
        print(f"write_demo_site, default length, {size / 1e6:.1f} MB: wall-clock s per run {_spread(wall)}; "
              f"CPU s {_spread(cpu)} (load {load0:.1f} -> {os.getloadavg()[0]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
