"""``hydrorisk mitigation``: edit a run's working rasters for a what-if, and compare the risk."""

from __future__ import annotations

import json

import click

from hydrorisk_gis.commands import options


def _scenario(text: str):
    from hydrorisk_gis.errors import InvalidArgumentError
    from hydrorisk_gis.ops.mitigation import parse_scenario

    try:
        spec = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidArgumentError(f"--scenario is not JSON ({exc.msg} at character {exc.pos}); give one "
                                   "mitigation.scenarios entry as JSON") from None
    return parse_scenario(spec, where="--scenario")


@click.group(name="mitigation")
def command():
    """Mitigation what-ifs (docs/mitigation.md): `edit` one working raster, `table` the comparison."""


@command.command(name="edit")
@click.option("--scenario", "scenario_json", required=True, help="One mitigation.scenarios entry as JSON.")
@click.option("--layer", required=True, type=click.Choice(["surface", "mpd_mm", "mannings_n", "operating"]),
              help="Which working raster to rewrite.")
@click.option("--base", required=True, type=click.Path(dir_okay=False, exists=True), help="The run's raster.")
@click.option("--operating", required=True, type=click.Path(dir_okay=False, exists=True),
              help="The run's operating.tif (segment_id, station_m, headings).")
@click.option("--segments", required=True, type=click.Path(dir_okay=False, exists=True),
              help="The run's segments.gpkg (road_id, direction, lane_index per segment_id).")
@click.option("--rut-depth", type=click.Path(dir_okay=False, exists=True), default=None,
              help="rut_depth_mm.tif (fill_ruts).")
@options.output("The scenario's copy.")
def edit(scenario_json, layer, base, operating, segments, rut_depth, output):
    """Write the scenario's copy of LAYER with its changes on the section."""
    from hydrorisk_gis.io.atomic import check_writable
    from hydrorisk_gis.ops.mitigation import edit_layer

    check_writable(output)
    summary = edit_layer(_scenario(scenario_json), layer, base=base, out=output, operating=operating,
                         segments=segments, rut_depth=rut_depth)
    click.echo(f"mitigation {summary['scenario']}: {layer} edited on {summary['cells']} cells -> {output}", err=True)


@command.command(name="table")
@click.option("--base-risk", required=True, type=click.Path(dir_okay=False, exists=True), help="The run's risk.tif.")
@click.option("--scenario", "scenarios", multiple=True, required=True, nargs=2, metavar="JSON RISK_TIF",
              help="A scenario (JSON) and its risk.tif; repeat per scenario.")
@click.option("--operating", required=True, type=click.Path(dir_okay=False, exists=True))
@click.option("--segments", required=True, type=click.Path(dir_okay=False, exists=True))
@options.output("mitigation.gpkg")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None, help="The table as CSV.")
@click.option("--figure", type=click.Path(dir_okay=False), default=None, help="The report figure (PNG).")
@click.option("--rank-on", type=click.Choice(["film", "total"]), default="film", show_default=True,
              help="Rank the scenarios by the film part of H_R removed (hydroplaning proper) or by the total.")
def table(base_risk, scenarios, operating, segments, output, csv_path, figure, rank_on):
    """One row per scenario x road section: hr_mean before / after, delta_hr_mean, risk removed, rank."""
    from pathlib import Path

    from hydrorisk_gis.errors import InvalidArgumentError
    from hydrorisk_gis.io.atomic import check_writable
    from hydrorisk_gis.ops.mitigation import mitigation_figure, mitigation_table, write_mitigation

    check_writable(output, csv_path, figure)
    parsed = [_scenario(text) for text, _ in scenarios]
    names = [s.name for s in parsed]
    if len(set(names)) != len(names):
        raise InvalidArgumentError(f"--scenario names repeat: {names}")
    for (_, path), name in zip(scenarios, names):
        if not Path(path).exists():
            raise InvalidArgumentError(f"--scenario {name}: risk raster '{path}' does not exist; run the scenario first")
    rows, summary = mitigation_table(base_risk, {s.name: p for s, (_, p) in zip(parsed, scenarios)},
                                     operating=operating, segments=segments, scenarios=parsed, rank_on=rank_on)
    write_mitigation(rows, summary, gpkg=output, csv=csv_path)
    if figure:
        mitigation_figure(summary, rows, figure)
    for _, r in summary.iterrows():
        click.echo(f"mitigation {r['scenario']}: rank {r['rank']} (by the {rank_on} part), H_R removed per treated "
                   f"lane-km {r['film_risk_removed_per_lane_km']:.4g} (film part), {r['risk_removed_per_lane_km']:.4g} "
                   f"(total); {r['treated_lane_km']:.3f} lane-km treated", err=True)
