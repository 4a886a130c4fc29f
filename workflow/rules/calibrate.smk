# Calibration of alpha and beta (seed Eq. 8) against wet-weather crashes: not part of
# `rule all`; ask for it with `snakemake --cores 2 calibration` (docs/calibration.md).
# The demo draws a synthetic crash file from its own model at a stated truth
# (`hydrorisk demo-crashes`, a self-consistency check, not a validation); your own
# data give calibration.crashes and calibration.years in the config.
# Outputs under results/<region>/calibration/: calibration.json, calibration.png, the
# config overlay calibrated_config.yaml (rerun: --configfile <your config> <overlay>),
# fleet_calibrated.csv and sections.csv.

from hydrorisk_gis.ops.calibrate_run import workflow_crash_file, workflow_options

CALIBRATION_DIR = "results/{region}/calibration"
RUN_FILES = dict(
    potential="results/{region}/work/potential.tif",
    rain="results/{region}/work/rain_classes.tif",
    operating="results/{region}/work/operating.tif",
    segments="results/{region}/work/segments.gpkg",
    risk="results/{region}/work/risk.tif",
)


rule demo_crashes:
    input:
        **RUN_FILES,
    output:
        crashes=f"{CALIBRATION_DIR}/demo_crashes.gpkg",
        truth=f"{CALIBRATION_DIR}/demo_crashes.json",
    conda:
        "../envs/hydrorisk.yaml"
    log:
        "logs/{region}/demo_crashes.log",
    threads: 1
    resources:
        mem_mb=MEM_MB["risk"],  # reads the run's rasters as the risk stage does (not measured apart)
    shell:
        "hydrorisk demo-crashes results/{wildcards.region} -o {output.crashes:q} 2> {log:q}"


rule calibrate:
    input:
        **RUN_FILES,
        crashes=lambda wc: workflow_crash_file(config, demo=DEMO_ON, region=wc.region),
    output:
        summary=f"{CALIBRATION_DIR}/calibration.json",
        plot=report(
            f"{CALIBRATION_DIR}/calibration.png",
            caption="../report/calibration.rst",
            category="Calibration, mitigation and uncertainty",
            labels={"figure": "calibration"},
        ),
        overlay=f"{CALIBRATION_DIR}/calibrated_config.yaml",
        fleet=f"{CALIBRATION_DIR}/fleet_calibrated.csv",
        sections=f"{CALIBRATION_DIR}/sections.csv",
    params:
        options=lambda wc: workflow_options(config, demo=DEMO_ON),
    conda:
        "../envs/hydrorisk.yaml"
    log:
        "logs/{region}/calibrate.log",
    benchmark:
        "results/{region}/benchmarks/calibrate.tsv"
    threads: 1
    resources:
        mem_mb=MEM_MB["risk"],  # reads the run's rasters as the risk stage does (not measured apart)
    shell:
        "hydrorisk calibrate results/{wildcards.region} --crashes {input.crashes:q} {params.options}"
        " -o {output.summary:q} --plot {output.plot:q} --config-out {output.overlay:q} --fleet-out {output.fleet:q}"
        " --groups-out {output.sections:q} 2> {log:q}"


rule calibration:
    input:
        expand(f"{CALIBRATION_DIR}/calibration.json", region=REGION),
