# Mitigation what-ifs (config mitigation.scenarios; docs/mitigation.md): not part of
# `rule all`; ask for them with `snakemake --cores 2 mitigation`.
# A scenario edits copies of the run's working rasters on its section
# (`hydrorisk mitigation edit`), and the run's own rules rerun on them (`use rule ... with:`)
# under results/<region>/mitigation/<scenario>/ — only those the change touches:
#   speed, F60          -> operating.tif            -> potential -> risk
#   MPD, Manning n      -> mpd_mm / mannings_n.tif  -> wft (every rain class) -> potential -> risk
#   geometry, ruts      -> surface.tif              -> route -> wft -> potential -> risk
# P(W|S) (rain_classes.tif) is the base run's: the climate does not change with the road.
# `hydrorisk mitigation table` compares each scenario's risk.tif with the base run's per
# road section: results/<region>/mitigation.gpkg (layers mitigation, mitigation_summary),
# beside risk.gpkg so that the base package never waits on the scenarios' WFT re-solves.

from hydrorisk_gis.errors import HydroriskError as _MitigationError
from hydrorisk_gis.ops.mitigation import DEMO_SCENARIOS, f60_surface_types, parse_scenarios

# the demo's what-ifs live in hydrorisk_gis/ops/mitigation.py (DEMO_SCENARIOS) when the config gives none
_MIT_SPECS = config["mitigation"]["scenarios"] or (list(DEMO_SCENARIOS) if DEMO_ON else [])
try:
    MITIGATION = {s.name: s for s in parse_scenarios(_MIT_SPECS)}
except _MitigationError as exc:
    raise WorkflowError(f"config: {exc}") from None

MIT_DIR = f"{RESULTS}/mitigation/{{scenario}}"
MIT_LOGS = f"{LOGS}/mitigation/{{scenario}}"


if MITIGATION:

    wildcard_constraints:
        scenario="|".join(MITIGATION),

    rule mitigation_edit:
        input:
            base=f"{WORK}/{{layer}}.tif",
            operating=f"{WORK}/operating.tif",
            segments=f"{WORK}/segments.gpkg",
            rut=f"{WORK}/rut_depth_mm.tif",
        output:
            f"{MIT_DIR}/{{layer}}.tif",
        wildcard_constraints:
            layer="surface|mpd_mm|mannings_n|operating",
        params:
            scenario=lambda wc: shlex.quote(MITIGATION[wc.scenario].to_json()),
        threads: 1
        resources:
            mem_mb=MEM_MB["surface"],
        conda:
            "../envs/hydrorisk.yaml"
        log:
            f"{MIT_LOGS}/edit_{{layer}}.log",
        shell:
            "hydrorisk mitigation edit --scenario {params.scenario} --layer {wildcards.layer} --base {input.base:q}"
            " --operating {input.operating:q} --segments {input.segments:q} --rut-depth {input.rut:q} -o {output:q}"
            " > {log:q} 2>&1"

    use rule route as mitigation_route with:
        input:
            surface=f"{MIT_DIR}/surface.tif",
            mask=[f"{WORK}/pavement_mask.tif"] if USE_MASK else [],
            fleet_checked=ancient(f"{WORK}/fleet.json"),
        output:
            routing=f"{MIT_DIR}/routing.tif",
        log:
            f"{MIT_LOGS}/route.log",
        benchmark:
            f"{BENCH}/mitigation/{{scenario}}/route.tsv"

    use rule wft as mitigation_wft with:
        input:
            surface=mit_file("surface"),
            mannings_n=mit_file("mannings_n"),
            mpd=mit_file("mpd_mm"),
            mask=[f"{WORK}/pavement_mask.tif"] if USE_MASK else [],
            routing=mit_routing,
            fleet_checked=ancient(f"{WORK}/fleet.json"),
        output:
            wft=f"{MIT_DIR}/wft/wft_{{rain_class}}.tif",
            depth=f"{MIT_DIR}/wft/depth_{{rain_class}}.tif",
            report=f"{MIT_DIR}/wft/report_{{rain_class}}.json",
        log:
            f"{MIT_LOGS}/wft_{{rain_class}}.log",
        benchmark:
            f"{BENCH}/mitigation/{{scenario}}/wft_{{rain_class}}.tsv"

    use rule potential as mitigation_potential with:
        input:
            operating=mit_file("operating"),
            surface=mit_file("surface"),
            mpd=mit_file("mpd_mm"),
            wft=mit_wft,
            fleet=f"{WORK}/fleet.json",
        output:
            f"{MIT_DIR}/potential.tif",
        params:
            # the section's cells carry code + F60_CODE_OFFSET when the scenario changes F60
            surface_types=lambda wc: repeat(
                "--surface-type",
                [
                    f"{t['code']}:{t['f60']:g}:{t['mu_dry']:g}:{t['name']}"
                    for t in config["surface_types"] + f60_surface_types(MITIGATION[wc.scenario], config["surface_types"])
                ],
            ),
        log:
            f"{MIT_LOGS}/potential.log",
        benchmark:
            f"{BENCH}/mitigation/{{scenario}}/potential.tsv"

    use rule risk as mitigation_risk with:
        input:
            potential=f"{MIT_DIR}/potential.tif",
            rain=f"{WORK}/rain_classes.tif",
            operating=mit_file("operating"),
            surface=mit_file("surface"),
            mpd=mit_file("mpd_mm"),
            wft=mit_wft,
        output:
            risk=f"{MIT_DIR}/risk.tif",
            summary=f"{MIT_DIR}/risk.json",
            worst=f"{MIT_DIR}/worst_cells.json",
        log:
            f"{MIT_LOGS}/risk.log",
        benchmark:
            f"{BENCH}/mitigation/{{scenario}}/risk.tsv"

    rule mitigation_table:
        input:
            base=f"{WORK}/risk.tif",
            scenarios=expand(f"{RESULTS}/mitigation/{{scenario}}/risk.tif", scenario=list(MITIGATION)),
            operating=f"{WORK}/operating.tif",
            segments=f"{WORK}/segments.gpkg",
        output:
            gpkg=f"{RESULTS}/mitigation.gpkg",
            csv=f"{RESULTS}/tables/mitigation.csv",
            figure=report(
                f"{RESULTS}/report/mitigation.png",
                caption="../report/mitigation.rst",
                category="Calibration, mitigation and uncertainty",
                labels={"figure": "mitigation what-ifs"},
            ),
        params:
            rank_on=config["mitigation"]["rank_on"],
            scenarios=lambda wc, input: " ".join(
                f"--scenario {shlex.quote(MITIGATION[name].to_json())} {path}"
                for name, path in zip(MITIGATION, input.scenarios)
            ),
        threads: 1
        resources:
            mem_mb=MEM_MB["package"],
        conda:
            "../envs/hydrorisk.yaml"
        log:
            f"{LOGS}/mitigation_table.log",
        benchmark:
            f"{BENCH}/mitigation_table.tsv"
        shell:
            "hydrorisk mitigation table --base-risk {input.base:q} {params.scenarios} --operating {input.operating:q}"
            " --segments {input.segments:q} --rank-on {params.rank_on} -o {output.gpkg:q} --csv {output.csv:q}"
            " --figure {output.figure:q} > {log:q} 2>&1"


rule mitigation:
    input:
        [f"{RESULTS}/mitigation.gpkg"] if MITIGATION else [],
