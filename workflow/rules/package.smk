# Package stage: the styled risk GeoPackage (segments, hotspots, segments_table and
# hotspots_table, raster tables with every zoom level, run_metadata, layer_styles, stored
# QGIS project), Cloud-Optimized GeoTIFFs + .qml sidecars, and the agency tables
# tables/segments.csv and tables/hotspots.csv (road, direction, lane, milepost, WGS 84,
# in package.units). A thin call of `hydrorisk package` (hydrorisk_gis/ops/package.py;
# docs/outputs.md).
# The GeoTIFFs listed as outputs are hydroplaning_risk, its parts hydroplaning_risk_film,
# _wet_grip and _dry, min_pm and wft_<k>; the scenario rasters hydroplaning_risk_<scenario>
# and hydroplaning_risk_film_<scenario> are written beside them.
# package.hotspot_threshold (default 0.01 per pass, whichever part the hotspots are built
# on) is passed on when set; left out, the command's own default (the same 0.01) applies.
# The mileposts come from work/operating.json, written with segments.gpkg by the operating
# rule (the network's begin_station column and its begin_station_units).


rule package:
    input:
        risk=f"{OUT}/work/risk.tif",
        operating=f"{OUT}/work/operating.tif",
        segments=f"{OUT}/work/segments.gpkg",
        pavement=f"{OUT}/work/pavement_mask.tif",
        rain=f"{OUT}/work/rain_classes.json",
        fleet=f"{OUT}/work/fleet.json",
        wft=expand(
            f"{OUT_ESC}/work/wft/wft_{{k}}.tif",
            k=[c["name"] for c in config["rain"]["classes"]],
        ),
        config_files=workflow.configfiles,
    output:
        gpkg=f"{OUT}/risk.gpkg",
        tifs=expand(
            f"{OUT_ESC}/rasters/{{name}}.{{ext}}",
            name=[
                "hydroplaning_risk",
                "hydroplaning_risk_film",
                "hydroplaning_risk_wet_grip",
                "hydroplaning_risk_dry",
                "min_pm",
            ]
            + [f"wft_{c['name']}" for c in config["rain"]["classes"]],
            ext=["tif", "qml"],
        ),
        tables=expand(f"{OUT_ESC}/tables/{{name}}.csv", name=["segments", "hotspots"]),
    params:
        work=lambda wc: f"{out_dir(wc)}/work",
        rasters=lambda wc: f"{out_dir(wc)}/rasters",
        tables=lambda wc: f"{out_dir(wc)}/tables",
        configs=lambda wc, input: " ".join(f"--config {shlex.quote(str(f))}" for f in input.config_files),
        timestamp=opt("--timestamp", config.get("package", {}).get("timestamp")),
        threshold=(
            f"--hotspot-threshold {config['package']['hotspot_threshold']}"
            if config.get("package", {}).get("hotspot_threshold") is not None
            else ""
        ),
        hotspot_on=config.get("package", {}).get("hotspot_on", "film"),
        min_area=config.get("package", {}).get("hotspot_min_area_m2", 0.5),
        rank_by=config.get("package", {}).get("rank_by", "hr_film_p95"),
        units=config.get("package", {}).get("units", "si"),
        quantile=(
            f"--hotspot-quantile {config['package']['hotspot_quantile']}"
            if config.get("package", {}).get("hotspot_quantile") is not None
            else ""
        ),
    threads: 1
    resources:
        mem_mb=MEM_MB["package"],
    conda:
        "../envs/hydrorisk.yaml"
    log:
        f"{OUT_LOGS}/package.log",
    benchmark:
        f"{OUT}/benchmarks/package.tsv"
    shell:
        "hydrorisk package --work {params.work} -o {output.gpkg:q} --rasters-dir {params.rasters} "
        "--tables-dir {params.tables} {params.configs} --region {wildcards.region} "
        "--hotspot-on {params.hotspot_on} {params.threshold} --hotspot-min-area-m2 {params.min_area} "
        "{params.quantile} --rank-by {params.rank_by} --units {params.units} {params.timestamp} 2> {log:q}"
