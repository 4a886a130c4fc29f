"""``hydrorisk calibrate``: fit α, β of Eq. 8 (and a scale) to wet-weather crashes."""

from __future__ import annotations

import time

import click

from hydrorisk_gis.commands import options


@click.command(name="calibrate")
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--crashes", "crash_path", required=True, type=click.Path(dir_okay=False),
              help="Crash points: GeoPackage/Shapefile/GeoJSON (any CRS), or CSV with x,y (run CRS) or lon,lat.")
@options.record_years("Length of the crash record (years).")
@options.output("calibration.json")
@click.option("--layer", default=None, help="Layer of the crash file (default: its only/first layer).")
@options.crs("--xy-crs", help="CRS of a CSV's x/y columns (default: the run's).")
@click.option("--date-column", default="date", show_default=True, help="Column with the crash date.")
@click.option("--wet-column", default="wet", show_default=True,
              help="Column with the wet flag (1/0, true/false, yes/no, wet/dry).")
@click.option("--wet-values", default=None, metavar="V1,V2,...",
              help="Values of --wet-column that mean a wet road (every other value: not wet).")
@click.option("--snap-tolerance-m", type=float, default=15.0, show_default=True,
              help="Crashes farther than this from every lane line are not used (reported).")
@click.option("--group-by", type=click.Choice(["section", "segment"]), default="section", show_default=True,
              help="section: all lanes of a road at one station range (crash reports rarely know the lane); "
                   "segment: each lane section.")
@click.option("--exposure", "part", type=click.Choice(["wet", "film", "total"]), default="wet", show_default=True,
              help="Which WFT classes make the exposure: every rain class, film classes only, or all (dry too).")
@click.option("--scenario", default=None, help="Operating scenario of the run (default: the primary, the first).")
@click.option("--baseline", is_flag=True, help="Add a baseline rate of wet crashes per wet pass.")
@click.option("--plot", type=click.Path(dir_okay=False), default=None, help="Calibration plot (PNG).")
@click.option("--config-out", type=click.Path(dir_okay=False), default=None,
              help="Config overlay with the calibrated fleet.alpha / fleet.beta (YAML) to rerun the workflow with.")
@click.option("--fleet-out", type=click.Path(dir_okay=False), default=None,
              help="The run's fleet table with the calibrated alpha, beta in every row (CSV).")
@click.option("--groups-out", type=click.Path(dir_okay=False), default=None,
              help="Per road section: wet crashes, fitted crashes, exposures (CSV).")
def command(run_dir, crash_path, years, output, layer, xy_crs, date_column, wet_column, wet_values,
            snap_tolerance_m, group_by, part, scenario, baseline, plot, config_out, fleet_out, groups_out):
    """Calibrate alpha and beta of Eq. 8 on RUN_DIR (results/<region>) against wet-weather crashes.

    Wet crashes per road section ~ Poisson(k * E(alpha, beta)), E the expected
    hydroplaning exposures over the record (lane AADT x 365 x years x the mean over the
    section's cells of the sum of H_P P(V) P(W|S) over the rain classes), fitted by
    maximum likelihood with k profiled out. Writes OUTPUT with alpha, beta and scale
    (estimate, 95 % profile-likelihood interval ci95, Wald se), the deviance, the
    Pearson dispersion and the seed's (0.2, -5) beside them (docs/calibration.md).
    """
    from hydrorisk_gis.io.atomic import check_writable
    from hydrorisk_gis.ops.calibrate_run import calibrate_run

    t0 = time.perf_counter()
    check_writable(output, plot, config_out, fleet_out, groups_out)
    values = [v.strip() for v in wet_values.split(",") if v.strip()] if wet_values else None
    out = calibrate_run(run_dir, crash_path, years=years, output=output, part=part, scenario=scenario,
                        group_by=group_by, baseline=baseline, tolerance_m=snap_tolerance_m, layer=layer,
                        xy_crs=xy_crs, date_column=date_column, wet_column=wet_column, wet_values=values, plot=plot,
                        config_out=config_out, fleet_out=fleet_out, groups_out=groups_out)

    def ci(block):
        lo, hi = (("open" if v is None else f"{v:.3g}") for v in block["ci95"])
        return f"{block['estimate']:.3g} [{lo}, {hi}]"

    c = out["crashes"]
    click.echo(f"calibrate: {c['wet_used']} wet crashes on {out['fit']['groups']} sections "
               f"({c['wet_beyond_tolerance']} beyond {c['snap_tolerance_m']:g} m, {c['dry']} dry left out); "
               f"alpha {ci(out['alpha'])} g, beta {ci(out['beta'])} /g, scale {ci(out['scale'])}; "
               f"Pearson dispersion {out['fit']['pearson_dispersion']:.2f}; seed (0.2, -5) LR "
               f"{out['seed']['lr_statistic']:.1f} (p {out['seed']['lr_p_value']:.2g}); "
               f"{time.perf_counter() - t0:.1f} s -> {output}", err=True)
