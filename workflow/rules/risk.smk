# H_R per cell and scenario (Eq. 14) with its dry / wet-grip / film parts, the dominant
# classes and mechanism, and the worst cells' envelope inputs for the PE/PM figure
# (ranked by the film part by default).


rule risk:
    input:
        potential=f"{WORK}/potential.tif",
        rain=f"{WORK}/rain_classes.tif",
        # the worst cells are recomputed from the files potential.tif was made of (the command checks they match)
        operating=f"{WORK}/operating.tif",
        surface=f"{WORK}/surface.tif",
        mpd=f"{WORK}/mpd_mm.tif",
        wft=[wft_path(name) for name in RAIN_NAMES],
    output:
        risk=f"{WORK}/risk.tif",
        summary=f"{WORK}/risk.json",
        worst=f"{WORK}/worst_cells.json",
    params:
        primary=PRIMARY_SCENARIO,
        worst_cells=config["risk"]["worst_cells"],
        rank_worst_by=config["risk"]["rank_worst_by"],
        block_rows=config["risk"]["block_rows"],
        # from the input list, so that the paths carry the job's wildcards (a part of a split run)
        wft=lambda wildcards, input: " ".join(f"--wft {n} {p}" for n, p in zip(RAIN_NAMES, input.wft)),
        dask=dask_options(),
    threads: 1
    resources:
        mem_mb=MEM_MB["risk"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        log_file("risk"),
    benchmark:
        bench_file("risk")
    shell:
        "hydrorisk risk --potential {input.potential:q} --rain-classes {input.rain:q} --primary {params.primary}"
        " --worst-cells {params.worst_cells} --rank-worst-by {params.rank_worst_by} --block-rows {params.block_rows}"
        " --operating {input.operating:q} --surface {input.surface:q} --mpd {input.mpd:q} {params.wft}"
        " --workers {threads} {params.dask} -o {output.risk:q}"
        " --json {output.summary:q} --worst-cells-json {output.worst:q} > {log:q} 2>&1"
