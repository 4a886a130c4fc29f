# hydrorisk-gis: where, and how likely, vehicles hydroplane on a road network.
#
#   snakemake --cores 2                      # the embedded demo (config/demo.yaml)
#   snakemake --cores 2 --configfile config/example_own_data.yaml
#
# Stages (docs/workflow.md): demo data -> surface -> network/operating -> routing (once)
# -> WFT per rain class -> P(W|S) -> fleet -> potential -> risk -> package -> report.
# Every rule is a thin call of the `hydrorisk` command; the package owns the science.

from snakemake.utils import min_version

min_version("8.0")


# One config stands alone: the file(s) given with --configfile, or else the demo's
# config/demo.yaml; never one merged over the other (a `configfile:` directive that
# always ran would lay the demo's keys under every user's config). Keys a config leaves
# out take the schema's defaults (config/README.md). `--config KEY=VALUE` applies over
# whichever file is used.
if not workflow.overwrite_configfiles:

    configfile: "config/demo.yaml"


include: "workflow/rules/common.smk"


if REPORT_CAPTION:

    report: REPORT_CAPTION


include: "workflow/rules/demo.smk"
include: "workflow/rules/parts.smk"
include: "workflow/rules/inputs.smk"
include: "workflow/rules/wft.smk"
include: "workflow/rules/rain.smk"
include: "workflow/rules/fleet.smk"
include: "workflow/rules/potential.smk"
include: "workflow/rules/risk.smk"
include: "workflow/rules/package.smk"
include: "workflow/rules/report.smk"


rule all:
    default_target: True
    input:
        final_targets(),


include: "workflow/rules/calibrate.smk"
# Mitigation scenarios and the uncertainty bands rerun stages of one run's work/; with
# split: (a work/ per part) not yet.
if not SPLIT:

    include: "workflow/rules/mitigation.smk"
    include: "workflow/rules/uncertainty.smk"
