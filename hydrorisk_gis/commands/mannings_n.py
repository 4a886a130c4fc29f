"""``hydrorisk mannings-n``: the Manning n raster of the WFT solves from operating.tif's surface codes."""

from __future__ import annotations

import click

from hydrorisk_gis.commands import options


@click.command(name="mannings-n")
@click.argument("operating", type=click.Path(dir_okay=False))
@options.output("mannings_n.tif to write (Float32, band mannings_n, s/m^(1/3)), on OPERATING's grid.")
@click.option("--surface-type", "surface_types", multiple=True, metavar="CODE:N[:NAME]",
              help="Manning n of a surface code, e.g. 1:0.0327:DGAC. Repeatable. N may be 'default' to take "
                   "the FDOT default of NAME (PCC 0.031, DGAC 0.0327, OGAC 0.0355; SMA 0.0341 and CHIPSEAL "
                   "0.0355 derived; UNKNOWN = DGAC).")
@click.option("--off-lane-n", "off_lane_n", type=float, default=None,
              help="n of the cells without a surface code (shoulders, off the pavement); default: code 0's "
                   "(UNKNOWN), else DGAC's 0.0327.")
def command(operating, output, surface_types, off_lane_n):
    """Manning n per cell from the surface_code band of OPERATING (work/operating.tif).

    Lane cells take the n of their surface code; every other cell takes --off-lane-n,
    so the WFT solvers find a finite n on shoulders and, unmasked, off the pavement.
    A lane code without an n is an error. Sources: docs/model.md (FDOT 2014).
    """
    from hydrorisk_gis.errors import InvalidArgumentError
    from hydrorisk_gis.io.atomic import check_writable
    from hydrorisk_gis.ops.mannings_n import (DEFAULT_MANNINGS_N, check_mannings_n, default_mannings_n,
                                              write_mannings_n_raster)

    check_writable(output)
    table: dict[int, float] = {}
    for text in surface_types:
        parts = text.split(":")
        if len(parts) not in (2, 3):
            raise InvalidArgumentError(f"--surface-type '{text}' must be CODE:N[:NAME], e.g. 1:0.0327:DGAC")
        try:
            code = int(parts[0])
        except ValueError:
            raise InvalidArgumentError(
                f"--surface-type '{text}': CODE must be an integer, e.g. 1:0.0327:DGAC") from None
        if parts[1].strip().lower() == "default":
            name = parts[2] if len(parts) == 3 else ""
            value = default_mannings_n(name)
            if value is None:
                raise InvalidArgumentError(
                    f"--surface-type '{text}': no default n for '{name}' (defaults: "
                    f"{', '.join(f'{k} {v:g}' for k, v in DEFAULT_MANNINGS_N.items())}); give the number")
        else:
            value = parts[1]
        if code in table:
            raise InvalidArgumentError(f"--surface-type '{text}': code {code} is given twice; give each code once")
        table[code] = check_mannings_n(value, where=f"--surface-type '{text}'")
    if off_lane_n is None:
        off_lane_n = table.get(0, DEFAULT_MANNINGS_N["UNKNOWN"])
    summary = write_mannings_n_raster(operating, output, mannings_n_by_code=table, off_lane_mannings_n=off_lane_n)
    lanes = sum(v for k, v in summary["cells"].items() if k != "off_lane")
    click.echo(f"hydrorisk mannings-n: {lanes} lane cells over {len(summary['cells']) - 1} code(s), "
               f"{summary['cells'].get('off_lane', 0)} other cells at n {summary['off_lane_mannings_n']:g} -> {output}",
               err=True)
