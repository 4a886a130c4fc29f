"""``hydrorisk design-check``: FDOT's Gallaway + PAVDRN check per road section.

A thin call of :func:`hydrorisk_gis.ops.design_check.design_check`; the practice, its
parameters and their sources are in that module's docstring (docs/validation.md
puts the table beside the project's H_R).
"""

from __future__ import annotations

import click

from hydrorisk_gis.commands import options


@click.command(name="design-check")
@click.argument("work", type=click.Path(file_okay=False))
@options.output("design_check.csv to write (one row per road section).")
@click.option("--intensity-mm-h", type=float, default=101.6, show_default=True,
              help="Design rainfall intensity (mm/h); default 4 in/h, the top of FDOT's 0-4 in/h range.")
@click.option("--design-speed-margin-kmh", type=float, default=0.0, show_default=True,
              help="Design speed = posted speed (operating.tif speed_kmh) + this (km/h).")
@click.option("--wet-speed-reduction-kmh", type=float, default=0.0, show_default=True,
              help="Drivers' slow-down at >= 0.25 in/h (km/h); FDOT's guidance gives 6-12 mph (9.7-19.3).")
@click.option("--texture", type=click.Choice(["fdot", "measured"]), default="fdot", show_default=True,
              help="fdot: FDOT's MTD for PCC/DGAC/OGAC sections, measured ETD otherwise; measured: ETD everywhere.")
@click.option("--include-ponding/--no-ponding", default=False, show_default=True,
              help="Add the routing's depression depth (ruts) to Gallaway's film (not FDOT practice).")
@options.vp_model("pavdrn", "Hydroplaning-speed model (FDOT: pavdrn, PAVDRN's 24 psi standard tire).")
@click.option("--risk", "risk_path", type=click.Path(dir_okay=False), default=None,
              help="risk.tif to put beside the check (default WORK/risk.tif when it exists).")
def command(work, output, intensity_mm_h, design_speed_margin_kmh, wet_speed_reduction_kmh, texture,
            include_ponding, vp_model, risk_path):
    """FDOT's hydroplaning check (Gallaway film, PAVDRN speed vs design speed) on every section of WORK."""
    import time

    from hydrorisk_gis.io.atomic import atomic_output, check_writable
    from hydrorisk_gis.ops.design_check import design_check

    t0 = time.perf_counter()
    check_writable(output)
    table = design_check(work, intensity_mm_h=intensity_mm_h, design_speed_margin_kmh=design_speed_margin_kmh,
                         wet_speed_reduction_kmh=wet_speed_reduction_kmh, texture=texture,
                         include_ponding=include_ponding, vp_model=vp_model, risk_path=risk_path)
    with atomic_output(output) as tmp:
        table.to_csv(tmp, index=False)
    flagged = int(table["flag"].fillna(False).astype(bool).sum())
    worst = table.loc[table["margin_kmh"].idxmin()] if table["margin_kmh"].notna().any() else None
    where = "" if worst is None else (f"; min V_p - V {worst['margin_kmh']:.1f} km/h at section "
                                      f"{int(worst['segment_id'])}")
    click.echo(f"hydrorisk design-check: {len(table)} sections at {intensity_mm_h:g} mm/h, {flagged} flagged"
               f"{where}; {time.perf_counter() - t0:.2f} s -> {output}", err=True)
