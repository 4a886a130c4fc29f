# Statewide runs (split: in the config; docs/workflow.md, "Statewide"). The network is
# cut into parts by the checkpoint split_plan (results/<region>/parts.json): the
# network may itself be a product of the workflow (the demo), so the parts are known
# only once it exists. Every stage then runs per part under
# results/<region>/parts/<part>/ on the grid of the part's own network file
# (rule part_network: its features and the other parts' pieces within split.buffer_m),
# and the merge writes results/<region>/risk.gpkg, tables/ and rasters/<name>.vrt.
# A part's jobs depend on its own network file, the rasters and the tables only: a
# change to one part's inputs reruns that part and the merge.

if SPLIT:
    _SPLIT = config["split"]
    _AMAP = config["network"]["attribute_map"]
    from hydrorisk_gis.io.network import DEFAULT_ATTRIBUTE_MAP

    _ROAD_COLUMN = _AMAP.get("road_id", DEFAULT_ATTRIBUTE_MAP["road_id"])
    _STATION_COLUMN = _AMAP.get("begin_station", DEFAULT_ATTRIBUTE_MAP["begin_station"])

    checkpoint split_plan:
        input:
            network=NETWORK,
            aoi=[_SPLIT["aoi"]] if _SPLIT.get("aoi") else [],
        output:
            PLAN_FILE,
        params:
            crs=config["grid"]["crs"],
            layer=opt("--layer", NETWORK_LAYER),
            method=" ".join(
                x
                for x in (
                    opt("--max-km", _SPLIT.get("max_km")),
                    opt("--attribute", _SPLIT.get("attribute")),
                    opt("--aoi", _SPLIT.get("aoi")),
                    opt("--aoi-layer", _SPLIT.get("aoi_layer")),
                    opt("--aoi-name-field", _SPLIT.get("aoi_name_field")),
                    opt("--road-column", _ROAD_COLUMN),
                    opt("--station-column", _STATION_COLUMN),
                )
                if x
            ),
            buffer_m=_SPLIT["buffer_m"],
        threads: 1
        resources:
            mem_mb=MEM_MB["split"],
        conda:
            "../envs/hydrorisk.yaml"
        log:
            f"logs/{REGION}/split_plan.log",
        shell:
            "hydrorisk split {input.network:q} --grid-crs {params.crs} {params.layer} {params.method}"
            " --buffer-m {params.buffer_m} -o {output:q} > {log:q} 2>&1"

    rule part_network:
        input:
            network=NETWORK,
            plan=PLAN_FILE,
        output:
            f"{RUN}/network.gpkg",
        params:
            crs=config["grid"]["crs"],
            layer=opt("--layer", NETWORK_LAYER),
        threads: 1
        resources:
            mem_mb=MEM_MB["split"],
        conda:
            "../envs/hydrorisk.yaml"
        log:
            log_file("part_network"),
        shell:
            "hydrorisk split {input.network:q} --grid-crs {params.crs} {params.layer} --from-plan {input.plan:q}"
            " --part {wildcards.part} -o {output:q} > {log:q} 2>&1"

    _RASTER_NAMES = [
        "hydroplaning_risk",
        "hydroplaning_risk_film",
        "hydroplaning_risk_wet_grip",
        "hydroplaning_risk_dry",
        "min_pm",
    ] + [f"wft_{c['name']}" for c in config["rain"]["classes"]]

    rule merge:
        input:
            plan=PLAN_FILE,
            packages=lambda wc: expand(f"{RESULTS}/parts/{{part}}/risk.gpkg", part=split_parts()),
            networks=lambda wc: expand(f"{RESULTS}/parts/{{part}}/network.gpkg", part=split_parts()),
        output:
            gpkg=f"{RESULTS}/risk.gpkg",
            vrts=expand(f"{RESULTS}/rasters/{{name}}.{{ext}}", name=_RASTER_NAMES, ext=["vrt", "qml"]),
            tables=expand(f"{RESULTS}/tables/{{name}}.csv", name=["segments", "hotspots"]),
        params:
            region_dir=lambda wc, output: os.path.dirname(output.gpkg),
            region=REGION,
            rank_by=config["package"]["rank_by"],
            hotspot_on=config["package"]["hotspot_on"],
            units=config["package"]["units"],
            max_cells=_SPLIT["gpkg_raster_max_cells"],
        threads: 1
        resources:
            mem_mb=MEM_MB["merge"],
        conda:
            "../envs/hydrorisk.yaml"
        log:
            f"logs/{REGION}/merge.log",
        benchmark:
            f"{RESULTS}/benchmarks/merge.tsv"
        shell:
            "hydrorisk merge {params.region_dir} --plan {input.plan:q} -o {output.gpkg:q} --rank-by {params.rank_by}"
            " --hotspot-on {params.hotspot_on} --units {params.units} --gpkg-raster-max-cells {params.max_cells}"
            " --region {params.region} > {log:q} 2>&1"
