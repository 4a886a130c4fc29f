"""``hydrorisk demo-crashes``: the demo's synthetic wet-weather crash file."""

from __future__ import annotations

import click

from hydrorisk_gis.commands import options

from hydrorisk_gis.demo.crashes import RECORD_YEARS, SEED, TRUE_ALPHA_G, TRUE_BETA, TRUE_SCALE


@click.command(name="demo-crashes")
@click.argument("run_dir", type=click.Path(file_okay=False))
@options.output("crashes.gpkg (+ .json truth)")
@options.alpha_g(TRUE_ALPHA_G, "True alpha (g).")
@options.beta_1_g(TRUE_BETA, "True beta (1/g).")
@click.option("--scale", type=options.POSITIVE, default=TRUE_SCALE, show_default=True,
              help="True crashes per hydroplaning exposure (> 0).")
@options.record_years("Length of the record (years).", default=RECORD_YEARS)
@options.seed(SEED, "Random seed.")
def command(run_dir, output, alpha, beta, scale, years, seed):
    """Draw synthetic wet crashes on RUN_DIR's sections from the model at a stated truth.

    A self-consistency check for `hydrorisk calibrate`, not a validation: the crashes
    come from Eq. 8 itself (docs/calibration.md).
    """
    from hydrorisk_gis.demo.crashes import write_demo_crashes
    from hydrorisk_gis.io.atomic import check_writable

    check_writable(output)
    truth = write_demo_crashes(run_dir, output, alpha=alpha, beta=beta, scale=scale, years=years, seed=seed)
    click.echo(f"demo-crashes: {truth['wet_crashes_on_road']} wet crashes on the road (expected "
               f"{truth['expected_wet_crashes']:.0f}), {truth['wet_crashes_off_network']} off it, "
               f"{truth['dry_crashes']} dry, from alpha {alpha:g}, beta {beta:g}, scale {scale:g} -> {output}",
               err=True)
