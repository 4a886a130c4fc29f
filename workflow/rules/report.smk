# Report stage: the figures that explain a result, the ranked hotspots, the parameters the
# run used and the interactive map (map.html), shown by `snakemake --report report.html`
# with the captions in workflow/report/*.rst. A thin call of `hydrorisk figures`
# (hydrorisk_gis/commands/figures.py -> hydrorisk_gis/report/; docs/outputs.md). Every
# parameter comes from the run's own outputs (fleet.json, potential.tif, risk.tif/.json,
# rain_classes.json, risk.gpkg's run_metadata: package.units among them).


rule figures:
    input:
        gpkg=f"{OUT}/risk.gpkg",
        risk=f"{OUT}/work/risk.tif",
        rain=f"{OUT}/work/rain_classes.json",
        fleet=f"{OUT}/work/fleet.json",
        worst=f"{OUT}/work/worst_cells.json",
        potential=f"{OUT}/work/potential.tif",
        rain_grid=f"{OUT}/work/rain_classes.tif",
        wft=expand(f"{OUT_ESC}/work/wft/wft_{{k}}.tif", k=[c["name"] for c in config["rain"]["classes"]]),
    output:
        fig2=report(
            f"{OUT}/report/fig2_hp_vs_pm.png",
            caption="../report/fig2_hp_vs_pm.rst",
            category="Figures",
            labels={"figure": "H_P vs PM (Fig. 2)"},
        ),
        fig4=report(
            f"{OUT}/report/fig4_wft_flow.png",
            caption="../report/fig4_wft_flow.rst",
            category="Figures",
            labels={"figure": "WFT and flow vectors (Fig. 4)"},
        ),
        fig5=report(
            f"{OUT}/report/fig5_pe_pm.png",
            caption="../report/fig5_pe_pm.rst",
            category="Figures",
            labels={"figure": "PE and PM at the worst cells (Fig. 5)"},
        ),
        risk_map=report(
            f"{OUT}/report/risk_map.png",
            caption="../report/risk_map.rst",
            category="Risk",
            labels={"figure": "risk map"},
        ),
        split=report(
            f"{OUT}/report/hr_split.png",
            caption="../report/hr_split.rst",
            category="Risk",
            labels={"figure": "H_R split by mechanism"},
        ),
        table=report(
            f"{OUT}/report/hotspots_table.png",
            caption="../report/hotspots_table.rst",
            category="Risk",
            labels={"figure": "ranked hotspots"},
        ),
        csv=report(
            f"{OUT}/report/hotspots.csv",
            caption="../report/hotspots_csv.rst",
            category="Risk",
            labels={"figure": "hotspot table (CSV)"},
        ),
        parameters=report(
            f"{OUT}/report/run_parameters.csv",
            caption="../report/run_parameters.rst",
            category="Run",
            labels={"figure": "parameters the run used"},
        ),
        html_map=report(
            f"{OUT}/report/map.html",
            caption="../report/map.rst",
            category="Risk",
            labels={"figure": "interactive map"},
        ),
    params:
        work=lambda wc: f"{out_dir(wc)}/work",
        outdir=lambda wc: f"{out_dir(wc)}/report",
        max_cells=config.get("report", {}).get("map_max_cells", 1048576),
        max_segments=config.get("report", {}).get("map_max_segments", 20000),
    threads: 1
    resources:
        mem_mb=MEM_MB["figures"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        f"{OUT_LOGS}/figures.log",
    benchmark:
        f"{OUT}/benchmarks/figures.tsv"
    shell:
        "hydrorisk figures --work {params.work} --gpkg {input.gpkg:q} --worst-cells {input.worst:q} "
        "--map-max-cells {params.max_cells} --map-max-segments {params.max_segments} "
        "--region {wildcards.region} -o {params.outdir} 2> {log:q}"
