# P(W|S): probabilities of the dry class and each rain class per cell, from the
# rainfall-frequency rasters (or a table of hours per year), on the working grid.
# The hours at each intensity are fitted to add up to rain.annual_rainfall_mm; the
# duration of the rasters is chosen by the pavement's time of concentration, which
# needs the routing (flow-path lengths and slopes) and Manning's n.

HOURS_TABLE = config["rain"]["hours_per_year"]
RAIN_CFG = config["rain"]

if not HOURS_TABLE and RAIN_CFG.get("annual_rainfall_mm") is None:
    raise WorkflowError(
        "config key rain.annual_rainfall_mm is required with rainfall-frequency rasters: the site's annual "
        "rainfall in mm/yr (e.g. a NOAA 1991-2020 climate normal) or a raster path"
    )


# Manning's n of the time of concentration: wft.mannings_n when it is a number, else the
# per-surface raster work/mannings_n.tif when a rule writes it, else 0.015.
_RAIN_N = config["wft"].get("mannings_n")
RAIN_N_RASTER, RAIN_N_VALUE = None, "0.015"
if isinstance(_RAIN_N, (int, float)) and not isinstance(_RAIN_N, bool):
    RAIN_N_VALUE = f"{_RAIN_N:g}"
elif any(os.path.basename(str(f)) == "mannings_n.tif" for r in workflow.rules for f in r.output):
    RAIN_N_RASTER = f"{WORK}/mannings_n.tif"


rule rain_classes:
    input:
        rasters=[] if HOURS_TABLE else RAINFALL,
        like=f"{WORK}/surface.tif",
        routing=[] if HOURS_TABLE else [f"{WORK}/routing.tif"],
        mask=[] if HOURS_TABLE else [f"{WORK}/pavement_mask.tif"],
        mannings_n=[RAIN_N_RASTER] if (RAIN_N_RASTER and not HOURS_TABLE) else [],
    output:
        raster=f"{WORK}/rain_classes.tif",
        summary=f"{WORK}/rain_classes.json",
    params:
        classes=repeat("--class", [f"{c.name}:{c.lower_mm_h:g}:{c.upper_mm_h:g}:{c.representative_mm_h:g}" for c in RAIN_CLASSES]),
        annual=opt("--annual-rainfall-mm", RAIN_CFG.get("annual_rainfall_mm")),
        tc=lambda wc, input: (
            ""
            if HOURS_TABLE
            else f"--routing {input.routing[0]} --mask {input.mask[0]}"
            f" --mannings-n {input.mannings_n[0] if input.mannings_n else RAIN_N_VALUE}"
            f" --tc-percentile {RAIN_CFG['tc_percentile']:g} --tc-recurrence-years {RAIN_CFG['tc_recurrence_years']:g}"
        ),
        source=(
            repeat("--hours-table", [f"{k}={v:g}" for k, v in HOURS_TABLE.items()])
            if HOURS_TABLE
            else " ".join(
                x
                for x in (
                    opt("--wet-hours", RAIN_CFG["wet_hours_per_year"]),
                    f"--format {RAIN_CFG['format']}",
                    opt(
                        "--recurrence-years",
                        ",".join(f"{t:g}" for t in RAIN_CFG["recurrence_years"]) if RAIN_CFG["recurrence_years"] else None,
                    ),
                    f"--duration-min {RAIN_CFG['duration_min'] if RAIN_CFG['duration_min'] is not None else 'auto'}",
                    f"--quantity {RAIN_CFG['quantity']}",
                    opt("--units", RAIN_CFG["units"]),
                    opt("--series", RAIN_CFG["series"]),
                    opt("--source-crs", RAIN_CFG["crs"]),
                )
                if x
            )
        ),
        dask=dask_options(tile_cols=False),
    threads: 1
    resources:
        mem_mb=MEM_MB["rain_classes"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        log_file("rain_classes"),
    benchmark:
        bench_file("rain_classes")
    shell:
        "hydrorisk rain-classes {input.rasters:q} --like {input.like:q} {params.classes} {params.source}"
        " {params.annual} {params.tc} --workers {threads} {params.dask} -o {output.raster:q} --json {output.summary:q}"
        " > {log:q} 2>&1"
