# PM (Eq. 5) and H_P (Eq. 8) per scenario x vehicle class x WFT class per cell, averaged
# over the operating-speed spread; the friction mechanism (dry / wet grip / film) per WFT
# class; grade and cross-slope from the vehicle footprint's plane. Inputs are the WFT
# solves (not re-run when the fleet changes) and the fleet.


rule potential:
    input:
        operating=f"{WORK}/operating.tif",
        surface=f"{WORK}/surface.tif",
        mpd=f"{WORK}/mpd_mm.tif",
        wft=[wft_path(name) for name in RAIN_NAMES],
        fleet=f"{WORK}/fleet.json",
    output:
        f"{WORK}/potential.tif",
    params:
        # from the input list, so that the paths carry the job's wildcards (a part of a split run)
        wft=lambda wildcards, input: " ".join(
            f"--wft {n} {p} {RAIN_SPEED_FACTOR[n]:g}" for n, p in zip(RAIN_NAMES, input.wft)
        ),
        surface_types=repeat(
            "--surface-type", [f"{t['code']}:{t['f60']:g}:{t['mu_dry']:g}:{t['name']}" for t in config["surface_types"]]
        ),
        scenarios=repeat("--scenario", [f"{s['name']}:{s['a_brk_g']:g}" for s in config["risk"]["scenarios"]]),
        vp_model=config["risk"]["vp_model"],
        tangent=config["network"]["tangent_curvature_1_m"],
        block_rows=config["risk"]["block_rows"],
        # peak friction and the wet-grip film limit (config friction: ...); absent keys -> the kernel's defaults
        friction=" ".join(
            f"--{flag} {config.get('friction', {})[key]:g}"
            for key, flag in (("peak_slip_ratio", "peak-slip-ratio"), ("wet_grip_max_mm", "wet-grip-max-mm"))
            if config.get("friction", {}).get(key) is not None
        ),
        footprint=f"--footprint-length-m {config['risk']['footprint_length_m']:g}"
        f" --footprint-width-m {config['risk']['footprint_width_m']:g}",
        speed_spread=f"--speed-sd-kmh {config['risk']['speed_sd_kmh']:g}"
        f" --speed-quantiles {config['risk']['speed_quantiles']}",
        dask=dask_options(),
    threads: THREADS_POTENTIAL
    resources:
        mem_mb=MEM_MB["potential"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        log_file("potential"),
    benchmark:
        bench_file("potential")
    shell:
        "hydrorisk potential --operating {input.operating:q} --surface {input.surface:q} --mpd {input.mpd:q}"
        " --fleet {input.fleet:q} {params.wft} {params.surface_types} {params.scenarios}"
        " --vp-model {params.vp_model} --tangent-curvature {params.tangent} {params.friction} {params.footprint}"
        " {params.speed_spread} --block-rows {params.block_rows}"
        " --workers {threads} {params.dask} -o {output:q} > {log:q} 2>&1"
