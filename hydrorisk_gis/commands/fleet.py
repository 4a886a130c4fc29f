"""``hydrorisk fleet``: validate a fleet table and write its normalised JSON."""

from __future__ import annotations

import time

import click

from hydrorisk_gis.commands import options


@click.command(name="fleet")
@click.argument("table", type=click.Path(dir_okay=False))
@options.output("fleet.json")
@options.alpha_g(0.2, "H_P's alpha (PM in g at H_P = 1/2, > 0) for classes without one.")
@options.beta_1_g(-5.0, "H_P's beta (slope dH_P/dPM at PM = alpha, 1/g, < 0) for classes without one.")
def command(table, output, alpha, beta):
    """Validate the fleet TABLE (CSV of vehicle/tire classes) and write OUTPUT.

    Columns: class, share, tire_pressure_kpa, tread_depth_mm (required); description,
    speed_factor, eta_x, eta_y, alpha, beta, spin_down_pct, mu_table, tire_type
    (passenger|truck; empty = truck above 450 kPa), vp_model (empty = the workflow's
    risk.vp_model for passenger tires, horne_far for truck tires) and
    footprint_aspect_ratio (width/length, horne_far only) (optional).
    Shares must sum to 1. Errors name the row, class and column.
    """
    from hydrorisk_gis.ops.fleet import read_fleet, write_fleet_json

    t0 = time.perf_counter()
    from hydrorisk_gis.io.atomic import check_writable

    check_writable(output)
    fleet = read_fleet(table, default_alpha=alpha, default_beta=beta)
    write_fleet_json(fleet, output)
    names = ", ".join(f"{c['name']} {c['share']:.3g} ({c['tire_type']})" for c in fleet["classes"])
    click.echo(f"fleet: {len(fleet['classes'])} classes ({names}); {time.perf_counter() - t0:.2f} s -> {output}",
               err=True)
