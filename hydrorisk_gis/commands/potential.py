"""``hydrorisk potential``: PM and H_P per scenario × vehicle × WFT class per cell."""

from __future__ import annotations

import time

import click

from hydrorisk_gis.commands import options
from hydrorisk_gis.ops.potential import (DEFAULT_FOOTPRINT_LENGTH_M, DEFAULT_FOOTPRINT_WIDTH_M, DEFAULT_SPEED_NODES,
                                         DEFAULT_SPEED_SD_KMH)

@click.command(name="potential")
@click.option("--operating", required=True, type=click.Path(dir_okay=False),
              help="operating.tif (heading_x, heading_y, curvature_1_m, speed_kmh, surface_code, ...).")
@click.option("--surface", required=True, type=click.Path(dir_okay=False),
              help="surface.tif (z m); grade and cross-slope come from its gradient.")
@click.option("--mpd", "mpd", required=True, type=click.Path(dir_okay=False), help="mpd_mm.tif (mean profile depth, mm).")
@click.option("--wft", "wft", multiple=True, required=True, nargs=3, type=(str, click.Path(dir_okay=False), float),
              metavar="NAME PATH SPEED_FACTOR",
              help="A rain class: its WFT raster (band 1 wft_mm) and the factor drivers apply to their speed in it. "
                   "Repeat per class, lightest first; the dry class is implicit.")
@click.option("--fleet", "fleet_path", required=True, type=click.Path(dir_okay=False), help="fleet.json from `hydrorisk fleet`.")
@click.option("--surface-type", "surface_types", multiple=True, required=True, metavar="CODE:F60:MU_DRY[:NAME]",
              help="Friction of a surface type keyed by the surface_code band.")
@click.option("--scenario", "scenarios", multiple=True, default=("cornering:0",), show_default=True,
              metavar="NAME:A_BRK_G", help="Operating scenario: a braking demand in g (the first is primary).")
@options.vp_model("gallaway",
                  "Hydroplaning-speed model (pavdrn: FDOT practice, but its standard tire ignores the fleet's pressure and tread).")
@options.tangent_curvature("tangent")
@click.option("--peak-slip-ratio", type=float, default=None,
              help="Peak slip speed / vehicle speed of the wet peak friction (default: the friction kernel's, "
                   "docs/model.md).")
@click.option("--wet-grip-max-mm", type=float, default=None,
              help="Films above the texture up to this (mm) are wet grip (no lift); thicker ones are hydroplaning "
                   "films (default: the friction kernel's, 0.5 mm after the seed).")
@click.option("--footprint-length-m", type=float, default=DEFAULT_FOOTPRINT_LENGTH_M, show_default=True,
              help="Vehicle footprint along the heading (wheelbase, m) over which grade and cross-slope are fitted; "
                   "0 with --footprint-width-m 0 uses the gradient of one cell.")
@click.option("--footprint-width-m", type=float, default=DEFAULT_FOOTPRINT_WIDTH_M, show_default=True,
              help="Vehicle footprint across the heading (track, m).")
@click.option("--speed-sd-kmh", type=float, default=DEFAULT_SPEED_SD_KMH, show_default=True,
              help="Standard deviation (km/h) of the operating speed around the mapped speed; 0 = one speed.")
@click.option("--speed-quantiles", type=int, default=DEFAULT_SPEED_NODES, show_default=True,
              help="Speed points (Gauss-Hermite nodes) over which H_P is averaged.")
@options.output("potential.tif")
@options.block_rows(256)
@options.workers
@options.tile_cols
@options.scheduler
@options.memory_limit
def command(operating, surface, mpd, wft, fleet_path, surface_types, scenarios, vp_model, tangent, peak_slip_ratio,
            wet_grip_max_mm, footprint_length_m, footprint_width_m, speed_sd_kmh, speed_quantiles, output,
            block_rows, workers, tile_cols, scheduler, memory_limit):
    """Hydroplaning potential H_P (Eq. 8) of every vehicle class in every WFT class.

    Writes OUTPUT with bands hp__<scenario>__<vehicle>__<wft class> (wft class 'dry'
    or a rain class; H_P averaged over the speed spread), min_pm_g__<scenario>,
    mechanism__<wft class> (0 dry, 1 wet grip, 2 film), grade and cross_slope (the
    plane over the vehicle footprint), on the grid of --surface. The WFT solves are
    inputs, so a fleet change reruns only this stage and what follows.
    """
    from pathlib import Path

    from hydrorisk_gis.errors import InvalidArgumentError
    from hydrorisk_gis.ops.fleet import load_fleet_json
    from hydrorisk_gis.ops.blocks import MIN_TILE_CELLS, parse_scheduler
    from hydrorisk_gis.ops.potential import (PotentialInputs, WftClass, parse_scenario, parse_surface_type,
                                             potential_raster)

    t0 = time.perf_counter()
    from hydrorisk_gis.io.atomic import check_writable

    check_writable(output)
    classes = [WftClass("dry", None, 1.0)]
    for name, path, factor in wft:
        if not 0 < factor <= 1.5:
            raise InvalidArgumentError(f"--wft {name}: speed factor must be in (0, 1.5], got {factor}")
        classes.append(WftClass(name, Path(path), factor))
    names = [c.name for c in classes]
    if len(set(names)) != len(names):
        raise InvalidArgumentError(f"--wft class names repeat or use 'dry': {names}")
    scen = [parse_scenario(s) for s in scenarios]
    if len({s.name for s in scen}) != len(scen):
        raise InvalidArgumentError(f"--scenario names repeat: {[s.name for s in scen]}")
    types = {}
    for text in surface_types:
        st = parse_surface_type(text)
        types[st.code] = st
    inputs = PotentialInputs(operating=Path(operating), surface=Path(surface), mpd=Path(mpd), wft_classes=classes,
                             fleet=load_fleet_json(fleet_path), surface_types=types, scenarios=scen,
                             vp_model=vp_model, tangent_curvature_1_m=tangent, peak_slip_ratio=peak_slip_ratio,
                             wet_grip_max_mm=wet_grip_max_mm, footprint_length_m=footprint_length_m,
                             footprint_width_m=footprint_width_m, speed_sd_kmh=speed_sd_kmh,
                             speed_quantiles=speed_quantiles)
    inputs.check()
    runner = parse_scheduler(scheduler, workers=workers, memory_limit=memory_limit)
    summary = potential_raster(output, inputs, block_rows=block_rows, tile_cols=tile_cols, scheduler=runner,
                               min_tile_cells=MIN_TILE_CELLS)
    click.echo(f"potential: {summary['cells']} pavement cells x {len(summary['vehicles'])} vehicle classes x "
               f"{len(classes)} WFT classes x {len(scen)} scenarios; {time.perf_counter() - t0:.1f} s -> {output}",
               err=True)
