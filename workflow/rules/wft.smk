# Water film thickness: the rain-independent routing once, then one solve per rain
# class at its representative intensity (kinematic by default; dynamic optional).
# The fleet is validated first (ancient(): its changes never rerun these solves).

KINEMATIC = config["wft"]["solver"] == "kinematic"
USE_MASK = config["wft"]["use_mask"]


rule route:
    input:
        surface=f"{WORK}/surface.tif",
        mask=[f"{WORK}/pavement_mask.tif"] if USE_MASK else [],
        fleet_checked=ancient(f"{WORK}/fleet.json"),
    output:
        routing=f"{WORK}/routing.tif",
    params:
        mask=lambda wc, input: opt("--mask", input.mask[0] if input.mask else None),
        min_slope=config["wft"]["min_slope"],
        tile_size=config["wft"]["tile_size"],
    threads: THREADS_SOLVE
    resources:
        mem_mb=MEM_MB["route"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        log_file("route"),
    benchmark:
        bench_file("route")
    shell:
        "hydrorisk route {input.surface:q} -o {output.routing:q} {params.mask} --min-slope {params.min_slope}"
        " --tile-size {params.tile_size} --workers {threads} > {log:q} 2>&1"


rule mannings_n:
    # Manning n per cell from the surface codes (surface_types[].mannings_n, FDOT 2014
    # defaults; wft.mannings_n overrides); also read by the rain stage's time of concentration.
    input:
        operating=f"{WORK}/operating.tif",
    output:
        mannings_n=f"{WORK}/mannings_n.tif",
    params:
        types=repeat("--surface-type", [f"{code}:{n!r}" for code, n in sorted(DERIVED["mannings_n_by_code"].items())]),
        off_lane=repr(DERIVED["off_lane_mannings_n"]),
    threads: 1
    resources:
        mem_mb=MEM_MB["mannings_n"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        log_file("mannings_n"),
    benchmark:
        bench_file("mannings_n")
    shell:
        "hydrorisk mannings-n {input.operating:q} -o {output.mannings_n:q} {params.types}"
        " --off-lane-n {params.off_lane} > {log:q} 2>&1"


rule wft:
    input:
        surface=f"{WORK}/surface.tif",
        mannings_n=f"{WORK}/mannings_n.tif",
        mpd=f"{WORK}/mpd_mm.tif",
        mask=[f"{WORK}/pavement_mask.tif"] if USE_MASK else [],
        routing=f"{WORK}/routing.tif",  # kinematic and empirical solvers; the dynamic one reports its min-slope cells
        fleet_checked=ancient(f"{WORK}/fleet.json"),
    output:
        wft=f"{WORK}/wft/wft_{{rain_class}}.tif",
        depth=f"{WORK}/wft/depth_{{rain_class}}.tif",
        report=f"{WORK}/wft/report_{{rain_class}}.json",
    params:
        intensity=rain_intensity,
        solver=config["wft"]["solver"],
        routing=lambda wc, input: opt("--routing", input.routing),
        mask=lambda wc, input: opt("--mask", input.mask[0] if input.mask else None),
        min_slope=opt("--min-slope", config["wft"]["min_slope"] if KINEMATIC else None),
        duration=opt("--duration-s", config["wft"]["duration_s"]),
        tile_size=config["wft"]["tile_size"],
        velocity=opt("--velocity", config["wft"]["velocity"]),
        ponded=config["wft"]["ponded_min_mm"],
        hybrid=(f"--hybrid-wft-mm {config['wft']['hybrid_wft_mm']} --hybrid-pad-m {config['wft']['hybrid_pad_m']}"
                f" --hybrid-max-window-cells {config['wft']['hybrid_max_window_cells']}"
                if config["wft"]["solver"] == "hybrid" else ""),
        steady=(f"--max-simulated-s {config['wft']['max_simulated_s']} --steady-tol {config['wft']['steady_tol']}"
                if config["wft"]["solver"] in ("dynamic", "hybrid") else ""),
    threads: THREADS_SOLVE
    resources:
        mem_mb=MEM_MB["wft"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        log_file("wft_{rain_class}"),
    benchmark:
        bench_file("wft_{rain_class}")
    shell:
        "hydrorisk wft {input.surface:q} -o {output.wft:q} --intensity {params.intensity} --solver {params.solver}"
        " {params.routing} {params.mask} --mannings-n {input.mannings_n:q} --mpd-mm {input.mpd:q}"
        " {params.duration} --tile-size {params.tile_size} --workers {threads}"
        " {params.velocity} --ponded-min-mm {params.ponded} {params.hybrid} {params.steady} --depth-out {output.depth:q} --report {output.report:q} > {log:q} 2>&1"
