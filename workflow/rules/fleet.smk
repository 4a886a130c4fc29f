# The fleet table, validated (row-and-column messages) and normalised to JSON. The
# routing waits for it, so a bad table stops the run before any solve; the message is
# also shown on the console.


rule fleet:
    input:
        table=FLEET_TABLE,
    output:
        f"{WORK}/fleet.json",
    params:
        alpha=config["fleet"]["alpha"],
        beta=config["fleet"]["beta"],
    threads: 1
    resources:
        mem_mb=MEM_MB["fleet"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        log_file("fleet"),
    benchmark:
        bench_file("fleet")
    shell:
        "hydrorisk fleet {input.table:q} -o {output:q} --alpha {params.alpha} --beta {params.beta} 2>&1 | tee {log:q} >&2"
