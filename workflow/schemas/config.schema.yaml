$schema: "https://json-schema.org/draft/2020-12/schema"
title: hydrorisk-gis workflow configuration
description: >
  Configuration of the hydrorisk-gis Snakemake workflow: the file given with
  --configfile, or config/demo.yaml (the embedded demo) when none is given; one file
  stands alone, never merged over another. Every key has a type, bounds, a description
  and a default; the Snakefile validates the config against this schema at start and
  fills in the defaults (listed in config/README.md, generated from this file).
type: object
additionalProperties: false
properties:
  region:
    type: string
    pattern: "^[A-Za-z0-9_-]+$"
    default: demo
    description: Name of the region; outputs go to results/<region>/, logs to logs/<region>/.

  demo:
    type: object
    default: {}
    additionalProperties: false
    description: The embedded demo site (hydrorisk demo-data), written into resources/demo/.
    properties:
      enabled:
        type: boolean
        default: false
        description: >
          Generate and use the demo site instead of `inputs` (config/demo.yaml sets it true).
          Default false: a config of your own runs on the files under `inputs`; giving
          `inputs` with enabled true is an error.
      length_m:
        type: number
        minimum: 50
        maximum: 100000
        default: 300
        description: >
          Corridor length of the demo (m); the 600 m alignment unit repeats beyond 600 m.
          With layout network, the arterial's length.
      layout:
        type: string
        enum: [curves, straight, diagonal, network]
        default: curves
        description: >
          Road layout of the demo (hydrorisk demo-data --layout): curves (the 600 m
          tangent-spiral-curve unit repeated, mirrored), straight (one tangent due east,
          constant crown and grade), diagonal (that tangent at 45 degrees to the grid: the
          bounding box holds ~length^2/2 cells), or network (a 4-lane divided arterial of
          length_m with a 2-lane road crossing it and one joining it); for benchmarks.
      seed:
        type: integer
        minimum: 0
        default: 1
        description: Seed of the demo's terrain, ruts, texture and noise (same seed = same files).

  inputs:
    type: object
    default: {}
    additionalProperties: false
    description: >
      Your own data (demo.enabled false, the default); dem, network or pavement_polygons,
      and fleet are required, and rainfall unless rain.hours_per_year is given. Paths are relative to
      the working directory (the repository root); globs allowed.
    properties:
      dem:
        type: array
        items: {type: string}
        default: []
        description: DEM rasters or globs (any GDAL raster, any CRS; tiles are mosaicked).
      scans:
        type: array
        items: {type: string}
        default: []
        description: 3-D pavement scans (LAS/LAZ point clouds or GeoTIFFs of heights), optional.
      texture_raster:
        type: [string, "null"]
        default: null
        description: Raster of mean profile depth (mm), optional; else surface.default_mpd_mm.
      network:
        type: [string, "null"]
        default: null
        description: >-
          Road centrelines (GeoPackage, Shapefile, GeoJSON, any OGR vector) or an
          OpenStreetMap extract (.osm.pbf or .osm, read with GDAL's OSM driver, layer
          lines); optional when pavement_polygons is given (docs/network.md).
      network_layer:
        type: [string, "null"]
        default: null
        description: Layer of the network file, when it holds several (OSM default lines).
      pavement_polygons:
        type: [string, "null"]
        default: null
        description: >-
          Carriageway polygons (GeoPackage, Shapefile, GeoJSON, SpatiaLite; or OSM
          area:highway): the pavement footprint. With network, the centrelines give the
          operating conditions and the polygons the footprint; without it, centrelines
          are derived from the polygons (lanes from their width, docs/network.md).
      pavement_polygons_layer:
        type: [string, "null"]
        default: null
        description: Layer of the pavement polygon file, when it holds several (OSM default multipolygons).
      rainfall:
        type: array
        items: {type: string}
        default: []
        description: Rainfall-frequency rasters of one duration (NOAA Atlas 14 .asc, a GeoTIFF per interval, or one multi-band file).
      fleet:
        type: [string, "null"]
        default: null
        description: Fleet CSV of vehicle/tire classes (see docs/workflow.md).

  grid:
    type: object
    default: {}
    additionalProperties: false
    description: The working grid.
    properties:
      crs:
        type: string
        default: "EPSG:26917"
        description: Working CRS, projected in metres (e.g. the UTM zone of the region).
      resolution_m:
        type: number
        exclusiveMinimum: 0.01
        maximum: 10
        default: 0.5
        description: Cell size of the working grid (m). 0.25 m resolves ruts; 0.5 m is the fast demo default.
      buffer_m:
        type: number
        minimum: 0
        maximum: 1000
        default: 10
        description: Margin around the network's extent (m).
      footprint:
        type: string
        enum: [road, bbox]
        default: road
        description: Cells the surface and operating stages compute. road reads, computes and writes only the 512-cell tiles that meet the road footprint (the pavement polygons, or the centrelines buffered by footprint_half_width_m, plus buffer_m), nodata elsewhere and no disk for empty tiles; bbox computes the whole rectangle of the grid in memory (the behaviour before issue 11). On the footprint both give the same values (docs/workflow.md "Only road cells").
      footprint_half_width_m:
        type: number
        minimum: 0
        maximum: 100
        default: 15
        description: Paved half-width taken around a centreline for the road footprint (m; pavement polygons need none). 15 m holds three 3.66 m lanes and a 3.66 m shoulder each side.

  surface:
    type: object
    default: {}
    additionalProperties: false
    description: Options of `hydrorisk surface` (DEM + scan fusion, texture).
    properties:
      scan_crs:
        type: [string, "null"]
        default: null
        description: CRS of LAS/LAZ scans whose header has none.
      scan_classes:
        type: [string, integer, array, "null"]
        minimum: 0
        maximum: 255
        items: {type: integer, minimum: 0, maximum: 255}
        default: null
        description: Keep only these ASPRS classification codes, comma-separated ("11,2") or a list ([11, 2]).
      scan_dimension:
        type: [string, array, "null"]
        items: {type: string}
        default: null
        description: Keep only points whose extra dimension NAME has one of the VALUEs ("label=1,9"); a list such as ["label=1,9", "lane=2"] filters on several dimensions (a point must pass every one).
      scan_statistic:
        type: string
        pattern: "^(median|p[0-9]{1,2})$"
        default: median
        description: Per-cell height statistic of the scan points (median or pNN).
      vertical_units:
        type: [string, "null"]
        enum: [m, ft, us-ft, null]
        default: null
        description: Unit of DEM heights when the CRS does not say (m, ft, us-ft).
      scan_vertical_units:
        type: [string, "null"]
        enum: [m, ft, us-ft, null]
        default: null
        description: Unit of scan heights when the CRS does not say.
      default_mpd_mm:
        type: number
        exclusiveMinimum: 0
        maximum: 5
        default: 0.9
        description: MPD (mm) where neither scan profiles nor the texture raster give one (FDOT DGAC MTD 0.91 mm).
      fill_max_cells:
        type: integer
        minimum: 0
        maximum: 50
        default: 4
        description: Fill holes in the gridded scan up to this radius (cells).
      seam_cells:
        type: integer
        minimum: 0
        maximum: 100
        default: 8
        description: Width of the DEM-scan blend inside the scan edge (cells).

  network:
    type: object
    default: {}
    additionalProperties: false
    description: Options of `hydrorisk operating` (road network to per-cell conditions).
    properties:
      attribute_map:
        type: object
        default: {}
        properties:
          oneway_values:
            type: object
            default: {}
            additionalProperties: {enum: [both, forward, backward]}
            description: One-way code -> both | forward | backward, merged over the built-in codes (yes/no/-1/1/true/false, Y/N/FT/TF, ...).
        additionalProperties: {type: [string, "null"]}
        description: >-
          Canonical field -> column (e.g. speed -> SPD_LIMIT, road_class -> FUNC_CLASS;
          null = not in the data), over the base map of the source: the demo's names for
          vector files, osm_id / highway / maxspeed / lanes / oneway for OSM, nothing for
          pavement polygons (docs/network.md).
      speed_units:
        type: [string, "null"]
        enum: [mph, kmh, null]
        default: null
        description: Unit of speeds written as bare numbers (default from the base map, demo mph, OSM km/h); "50 mph" keeps its own.
      defaults:
        type: object
        default: {}
        additionalProperties: false
        description: >-
          Values for what the data leaves out, is NULL or cannot be read (after
          class_defaults); every default applied is counted per attribute in the log and
          operating.json, never fatal.
        properties:
          speed_kmh:
            type: number
            exclusiveMinimum: 0
            maximum: 300
            default: 50
            description: Speed (km/h); 50 = the urban limit of most countries (OSM wiki, Default speed limits).
          lanes:
            type: integer
            minimum: 1
            maximum: 20
            default: 2
            description: Lanes of the feature (both directions of a two-way road together; 1 = one shared lane).
          lane_width_m:
            type: number
            exclusiveMinimum: 0
            maximum: 10
            default: 3.6
            description: Lane width (m).
          shoulder_width_m:
            type: number
            minimum: 0
            maximum: 10
            default: 1.2
            description: Paved shoulder width on each outer edge (m).
      class_defaults:
        type: object
        default: {motorway: {speed_kmh: 130.0, lanes: 2, oneway: forward}, motorway_link: {lanes: 1, oneway: forward}, trunk: {speed_kmh: 110.0}, primary: {speed_kmh: 90.0}, secondary: {speed_kmh: 90.0}, tertiary: {speed_kmh: 90.0}, unclassified: {speed_kmh: 90.0}, residential: {speed_kmh: 50.0}, living_street: {speed_kmh: 20.0, lanes: 1}, service: {lanes: 1}}
        additionalProperties:
          type: object
          additionalProperties: false
          properties:
            speed_kmh: {type: number, exclusiveMinimum: 0, maximum: 300}
            lanes: {type: integer, minimum: 1, maximum: 20}
            lane_width_m: {type: number, exclusiveMinimum: 0, maximum: 10}
            shoulder_width_m: {type: number, minimum: 0, maximum: 10}
            oneway: {enum: [both, forward, backward]}
        description: >-
          Defaults per road class (the road_class column: OSM highway=*, or your
          functional class), before defaults; given, it replaces this table. Speeds are
          the OSM wiki's context limits (motorway 130, trunk 110, rural 90, urban 50
          km/h) -- starting values: CHANGE to your country's. OSM motorways are one-way.
      speed_zones:
        type: object
        default: {urban: 50.0, rural: 90.0, trunk: 110.0, motorway: 130.0, none: 130.0, walk: 7.0, 'AT:rural': 100.0, 'AT:trunk': 100.0, 'BE:motorway': 120.0, 'CH:rural': 80.0, 'CH:trunk': 100.0, 'CH:motorway': 120.0, 'DE:living_street': 7.0, 'DE:rural': 100.0, 'DK:rural': 80.0, 'FI:rural': 80.0, 'FR:rural': 80.0, 'GB:nsl_single': 60 mph, 'GB:nsl_dual': 70 mph, 'GB:motorway': 70 mph, 'NL:rural': 80.0, 'NL:trunk': 100.0, 'NO:rural': 80.0, 'NO:motorway': 110.0, 'PL:rural': 100.0, 'PL:motorway': 140.0, 'RU:urban': 60.0, 'RU:motorway': 110.0}
        additionalProperties: {type: [number, string]}
        description: >-
          maxspeed zone codes -> km/h (or "60 mph"), merged over this table: a code
          CC:context is looked up whole, then by its context (urban, rural, trunk,
          motorway); CC:zoneNN is NN km/h. OSM wiki Default speed limits, as tabulated
          in OSRM's car profile; none = 130 (German Autobahn advisory speed).
      multiple_values:
        type: string
        enum: [higher, lower, first]
        default: higher
        description: >-
          How a value with several parts ("40;50", "2;3") is read; higher is the
          conservative choice for a risk screen (faster, more lanes).
      osm_highways:
        type: array
        items: {type: string}
        default: [motorway, motorway_link, trunk, trunk_link, primary, primary_link, secondary, secondary_link, tertiary, tertiary_link, unclassified, residential, living_street, service, road, busway]
        description: OSM highway=* values kept as motor roads; other ways (footway, cycleway, path, ...) are left out and counted.
      traffic:
        type: string
        enum: [right, left]
        default: right
        description: Right- or left-hand traffic.
      segment_length_m:
        type: number
        exclusiveMinimum: 0
        maximum: 1000
        default: 10
        description: Length of the road sections per lane and direction (m).
      tangent_curvature_1_m:
        type: number
        minimum: 0
        maximum: 0.01
        default: 0.0001
        description: "|curvature| (1/m) below which a cell is on a tangent (adverse cross-slope rule, DESIGN §3)."
      curvature_window_m:
        type: number
        exclusiveMinimum: 0
        maximum: 500
        default: 30
        description: Smoothing window of the curvature estimate along the centreline (m).

  surface_types:
    type: array
    minItems: 1
    description: >
      Friction and hydraulic roughness of each surface type, keyed by the surface_code
      of operating.tif; `name` is matched to the network's surface-type column. F60:
      IFI friction number (ASTM E1960); mu_dry: dry-pavement friction; mannings_n:
      Manning n of rain-impacted sheet flow (work/mannings_n.tif, the WFT solves).
      Without mannings_n a known name takes its default: FDOT hydroplaning guidance
      (2014) PCC 0.031, DGAC 0.0327, OGAC 0.0355; derived (no published value) SMA
      0.0341, CHIPSEAL 0.0355; UNKNOWN = DGAC (docs/model.md). Code 0's n also serves
      the cells without a code (shoulders, off the pavement).
    items:
      type: object
      additionalProperties: false
      required: [code, name, f60, mu_dry]
      properties:
        code: {type: integer, minimum: 0, maximum: 255, description: surface_code value in operating.tif}
        name: {type: string, description: surface type as written in the network (e.g. DGAC)}
        f60: {type: number, exclusiveMinimum: 0, maximum: 1.5, description: IFI F60}
        mu_dry: {type: number, exclusiveMinimum: 0, maximum: 1.5, description: dry friction}
        mannings_n:
          type: [number, "null"]
          exclusiveMinimum: 0
          maximum: 0.1
          description: "Manning n (s/m^(1/3)) of the sheet flow; null or absent = the default of the name (FDOT 2014 for PCC, DGAC, OGAC)"
    default:
      - {code: 0, name: UNKNOWN, f60: 0.30, mu_dry: 0.80, mannings_n: 0.0327}
      - {code: 1, name: DGAC, f60: 0.30, mu_dry: 0.85, mannings_n: 0.0327}
      - {code: 2, name: OGAC, f60: 0.35, mu_dry: 0.80, mannings_n: 0.0355}
      - {code: 3, name: PCC, f60: 0.32, mu_dry: 0.90, mannings_n: 0.031}
      - {code: 4, name: SMA, f60: 0.33, mu_dry: 0.85, mannings_n: 0.0341}
      - {code: 5, name: CHIPSEAL, f60: 0.40, mu_dry: 0.85, mannings_n: 0.0355}

  friction:
    type: object
    default: {}
    additionalProperties: false
    description: >
      Closed-form effective friction (kernels.effective_friction, DESIGN §5; docs/model.md
      §5): the peak friction of a rolling tire, the IFI curve F60·exp((60 − S)/Sp) at
      the peak slip speed S = peak_slip_ratio·V, capped at mu_dry; dry, wet-grip and
      film (lift) mechanisms kept apart.
    properties:
      peak_slip_ratio:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        default: 0.15
        description: >
          Slip speed / vehicle speed at the friction peak (critical slip): 10-20 % for
          passenger tires (Hall et al. 2009, NCHRP Web-Only Document 108; Henry 2000,
          NCHRP Synthesis 291), default the middle, 0.15. 1 = the locked-wheel skid
          value (the pre-issue-8 model; about 0.20 instead of 0.48 at 100 km/h on
          F60 0.30, MPD 0.9 mm).
      wet_grip_max_mm:
        type: number
        minimum: 0
        maximum: 5
        default: 0.5
        description: >
          Largest water film above the texture (mm) treated as wet grip (peak friction,
          no lift); thicker films are hydroplaning and lose friction as 1 − (V/V_p)².
          Default 0.5 mm, the seed's wet-grip range ("very small WFT (up to 0.5 mm)").

  wft:
    type: object
    default: {}
    additionalProperties: false
    description: Water film thickness solves (one per rain class; routing computed once).
    properties:
      solver:
        type: string
        enum: [kinematic, dynamic, gallaway, rrl, pavdrn, hybrid]
        default: kinematic
        description: kinematic (steady D-infinity sheet flow, default), dynamic (local-inertial), hybrid (kinematic, then local-inertial in hot-spot windows), or an empirical model on the 2-D flow paths.
      mannings_n:
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 0.1
        default: null
        description: >
          Override of Manning's n (s/m^(1/3)) for every cell; null (default) = per surface
          type (surface_types[].mannings_n, FDOT 2014 defaults), written to work/mannings_n.tif.
          0.015 is smooth asphalt without macrotexture: films about 5x thinner than Gallaway's.
      min_slope:
        type: number
        exclusiveMinimum: 0
        maximum: 0.1
        default: 0.001
        description: Lower bound of the local slope in the kinematic solver (cells where it binds are flagged).
      tile_size:
        type: integer
        minimum: 64
        maximum: 16384
        default: 1024
        description: Tile size (cells) of the Dask-tiled solves.
      duration_s:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
        description: Dynamic solver only; simulate this long from a dry start (null = to steady state).
      velocity:
        type: boolean
        default: true
        description: Write the depth-averaged velocity bands (for the WFT map with flow vectors).
      hybrid_wft_mm:
        type: number
        exclusiveMinimum: 0
        default: 2.0
        description: Hybrid solver - kinematic WFT (mm) above which a cell is a hot spot solved again with the local-inertial solver (cells at the min_slope bound always are).
      hybrid_pad_m:
        type: number
        minimum: 1.5
        default: 3.0
        description: Hybrid solver - padding (m) around each hot-spot window, dropped from the result (its cut edge drains freely).
      hybrid_max_window_cells:
        type: integer
        minimum: 1
        default: 40000
        description: Hybrid solver - most cells (padding included) of one dynamic window; a larger window is split into pieces with their own padding (at least (2 x padding + 1)^2 cells; docs/wft.md).
      ponded_min_mm:
        type: number
        minimum: 0
        default: 10.0
        description: >
          Depth (mm) of a filled depression from which it is a pond - band 'ponded' = 1 in the WFT
          rasters, ponded_area_m2 per segment - and from which it adds no more to the film (a
          2.5 m sink of a DEM is not a 2500 mm film; the whole depth is band ponded_depth_mm;
          docs/wft.md, Ponds). 10 mm: about a new tire's tread depth plus the texture, the top of
          the water depths of Gallaway et al. (1979).
      max_simulated_s:
        type: number
        exclusiveMinimum: 0
        default: 3600.0
        description: Dynamic and hybrid solvers - cap (s) on the simulated time of a run to steady state (hydrorisk wft --max-simulated-s).
      steady_tol:
        type: number
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        default: 0.001
        description: Dynamic and hybrid solvers - steady state when |outflow - rain| / rain stays below this (hydrorisk wft --steady-tol).
      use_mask:
        type: boolean
        default: true
        description: Solve on the pavement mask only (free outfall at its edge); false = the whole grid.

  rain:
    type: object
    default: {}
    additionalProperties: false
    description: P(W|S), the probabilities of the rain classes (DESIGN §7.1).
    properties:
      format:
        type: string
        enum: [auto, noaa_asc, geotiff, multiband]
        default: auto
        description: How the rainfall rasters are read (auto = NOAA Atlas 14 names -> noaa_asc).
      recurrence_years:
        type: [array, "null"]
        items: {type: number, exclusiveMinimum: 0}
        default: null
        description: Recurrence interval (years) of each GeoTIFF file or band (NOAA names carry it).
      duration_min:
        type: [number, string, "null"]
        exclusiveMinimum: 0
        maximum: 86400
        pattern: "^(auto|[0-9]+([.][0-9]*)?)$"
        default: auto
        description: >
          Duration (minutes) of the rainfall values used. NOAA Atlas 14 sets may hold several
          durations (se{T}yr{DD}ma.asc; the demo: 5, 10, 15, 30, 60 min): auto (default) takes the
          published duration nearest the pavement's kinematic-wave time of concentration
          (HEC-22 eq. 3-4 on the routing's flow paths, DESIGN 7.1); a number forces one (and is
          required for GeoTIFF sources). rain_classes.json says which was used and why.
      tc_percentile:
        type: number
        exclusiveMinimum: 0
        maximum: 100
        default: 90
        description: Percentile of the pavement cells' time of concentration compared with the durations (the long flow paths at lane edges and in ruts set the films that matter).
      tc_recurrence_years:
        type: number
        exclusiveMinimum: 0
        default: 2
        description: Recurrence interval (years) of the intensity the time of concentration is evaluated at (a frequent intense rain; that file must be among the rainfall files).
      quantity:
        type: string
        enum: [depth, intensity]
        default: depth
        description: The rasters hold depth over the duration or average intensity.
      units:
        type: [string, "null"]
        enum: [mm, in, in/1000, cm, mm/h, in/h, in/1000/h, cm/h, null]
        default: null
        description: "Unit of the values (NOAA: in/1000 depth, implied)."
      series:
        type: [string, "null"]
        enum: [pds, ams, null]
        default: null
        description: Partial-duration (pds) or annual-maximum (ams) series (NOAA names carry it; else pds).
      crs:
        type: [string, "null"]
        default: null
        description: CRS of rasters without one (NOAA .asc without .prj are read as NAD83 geographic, EPSG:4269).
      wet_hours_per_year:
        type: [number, string]
        exclusiveMinimum: 0
        maximum: 8766
        default: 700
        description: Hours of rain per year, H(0+) (about 8 % of the time over land, Trenberth & Zhang 2018); override with local records. A number or a raster path (any CRS).
      annual_rainfall_mm:
        type: [number, string, "null"]
        exclusiveMinimum: 0
        maximum: 15000
        default: null
        description: >
          Annual rainfall (mm/yr) the hours at each intensity must add up to (DESIGN 7.1), e.g.
          a NOAA 1991-2020 climate normal; a number or a raster path (any CRS, e.g. a gridded
          normal). Required with rainfall-frequency rasters. The demo: 1458.2 mm, Fort Myers
          Page Field (57.41 in).
      hours_per_year:
        type: [object, "null"]
        additionalProperties: {type: number, minimum: 0}
        default: null
        description: Instead of rasters, hours of rain per year in each rain class (uniform in space).
      classes:
        type: array
        minItems: 1
        description: >
          Rain classes in mm/h, lowest first, tiling (0, inf): each upper bound is the next
          lower bound, the last upper bound is null (open). The WFT is solved at the
          representative intensity (default the upper bound, conservative; the open top
          class must state it). speed_factor multiplies the operating speed in that class
          (drivers slow 6-12 mph in rain above 0.25 in/h, FDOT 2014).
        items:
          type: object
          additionalProperties: false
          required: [name, lower_mm_h, upper_mm_h]
          properties:
            name: {type: string, pattern: "^[A-Za-z0-9_]+$", description: class name used in file and band names}
            lower_mm_h: {type: number, minimum: 0, description: lower bound (mm/h)}
            upper_mm_h: {type: [number, "null"], exclusiveMinimum: 0, description: upper bound (mm/h); null for the top class}
            representative_mm_h: {type: [number, "null"], exclusiveMinimum: 0, description: intensity of the WFT solve (mm/h)}
            speed_factor: {type: number, exclusiveMinimum: 0, maximum: 1.5, default: 1.0, description: operating speed factor in this class}
        default:
          - {name: light, lower_mm_h: 0, upper_mm_h: 6.35, speed_factor: 1.0}
          - {name: moderate, lower_mm_h: 6.35, upper_mm_h: 25, speed_factor: 0.9}
          - {name: heavy, lower_mm_h: 25, upper_mm_h: 50, speed_factor: 0.85}
          - {name: intense, lower_mm_h: 50, upper_mm_h: 100, speed_factor: 0.85}
          - {name: extreme, lower_mm_h: 100, upper_mm_h: 200, speed_factor: 0.8}
          - {name: cloudburst, lower_mm_h: 200, upper_mm_h: null, representative_mm_h: 400, speed_factor: 0.8}

  fleet:
    type: object
    default: {}
    additionalProperties: false
    description: Defaults for fleet classes that leave alpha / beta empty (seed Eq. 8).
    properties:
      alpha:
        type: number
        exclusiveMinimum: 0
        maximum: 2
        default: 0.2
        description: PM (g) at which H_P = 1/2 (seed example 0.2).
      beta:
        type: number
        exclusiveMaximum: 0
        minimum: -100
        default: -5.0
        description: Slope of H_P at PM = alpha (1/g; seed example -5).

  risk:
    type: object
    default: {}
    additionalProperties: false
    description: Potential (PM, H_P) and risk (H_R) per cell.
    properties:
      vp_model:
        type: string
        enum: [gallaway, pavdrn, pavdrn_tire, nasa, horne_far]
        default: pavdrn_tire
        description: >
          Hydroplaning-speed model. gallaway uses the fleet's tire pressure and tread
          but extrapolates badly to thin films; pavdrn (FDOT practice) is PAVDRN's
          standard tire and ignores them; pavdrn_tire (default) is PAVDRN scaled to
          each class's tire by Gallaway's tire factor (docs/model.md). nasa and
          horne_far (Horne's footprint-aspect-ratio form, made for truck tires) are
          NASA forms. A fleet class's vp_model overrides this; truck-tire classes
          default to horne_far.
      scenarios:
        type: array
        minItems: 1
        description: Operating scenarios; the braking demand A_brk (g) adds to the cornering demand. The first is primary unless primary_scenario says otherwise.
        items:
          type: object
          additionalProperties: false
          required: [name, a_brk_g]
          properties:
            name: {type: string, pattern: "^[A-Za-z0-9_]+$", description: scenario name used in band names}
            a_brk_g: {type: number, minimum: 0, maximum: 2, description: required deceleration (g) on top of the cornering demand}
        default:
          - {name: cornering, a_brk_g: 0.0}
          - {name: braking, a_brk_g: 0.3}
      primary_scenario:
        type: [string, "null"]
        default: null
        description: Scenario of the hydroplaning_risk band (null = the first).
      worst_cells:
        type: integer
        minimum: 0
        maximum: 100
        default: 5
        description: How many worst cells to describe for the PE/PM figure.
      block_rows:
        type: integer
        minimum: 1
        maximum: 65536
        default: 256
        description: Rows per processing block (bounds the memory of the potential and risk stages).
      rank_worst_by:
        type: string
        enum: [film, total]
        default: film
        description: >
          Rank the worst cells of risk.json / worst_cells.json (the report's PE/PM figure) by
          the film (hydroplaning) part of H_R, or by the total (dry + wet grip + film).
      footprint_length_m:
        type: number
        minimum: 0
        maximum: 30
        default: 2.7
        description: >
          Vehicle footprint along the heading (wheelbase, m). Grade and cross-slope are the
          slopes of the least-squares plane over this footprint, oriented along the travel
          direction (DESIGN 5, operating geometry), not the gradient of one cell (rut walls are
          as steep as the crown). 0 (with footprint_width_m 0) uses the cell gradient.
      footprint_width_m:
        type: number
        minimum: 0
        maximum: 5
        default: 1.6
        description: Vehicle footprint across the heading (track, m); 0 with footprint_length_m 0 uses the cell gradient.
      speed_sd_kmh:
        type: number
        minimum: 0
        maximum: 40
        default: 8.0
        description: >
          Standard deviation (km/h) of the speeds driven around the mapped speed (times the
          class's and the rain class's speed factors). Operating speeds are normally
          distributed (FHWA Speed Concepts, FHWA-SA-10-001, 2009, ch. 5); 8 km/h is a
          screening value, not checked against a primary table: use the SD of a local
          spot-speed study. 0 = one speed.
      speed_quantiles:
        type: integer
        minimum: 1
        maximum: 15
        default: 7
        description: >
          Speed points (Gauss-Hermite nodes) over which H_P is averaged; 7 keeps H_P within
          about 2.5e-3 and H_R within about 1e-4 of the exact normal average (docs/model.md 7.2).

  package:
    type: object
    default: {}
    additionalProperties: false
    description: Options of `hydrorisk package` (risk GeoPackage).
    properties:
      hotspot_on:
        type: string
        enum: [film, total]
        default: film
        description: >-
          What the hotspots are built on and ranked by: the film part of H_R (hydroplaning
          proper, films thicker than friction.wet_grip_max_mm; DESIGN §5) or the total H_R
          (film + wet grip + dry).
      hotspot_threshold:
        type: number
        exclusiveMinimum: 0
        maximum: 1
        default: 0.01
        description: >-
          Value of the part chosen by hotspot_on (probability per vehicle pass) at or above
          which a cell belongs to a hotspot, the same for film and total: 0.01 = at least one
          pass in a hundred over the year's weather meets the hydroplaning condition (a
          screening value, not calibrated). If no cell reaches it, the package log gives the
          part's largest value.
      hotspot_quantile:
        type: [number, "null"]
        exclusiveMinimum: 0
        exclusiveMaximum: 1
        default: null
        description: >-
          When set (e.g. 0.99), the hotspot threshold is raised to this quantile of the chosen
          part over the pavement if that is larger: the hotspots are then the worst (1 - q)
          share of the pavement.
      hotspot_min_area_m2:
        type: number
        minimum: 0
        default: 0.5
        description: Smallest hotspot kept (m2).
      timestamp:
        type: [string, "null"]
        pattern: "^(@[0-9]+|[0-9]{4}-[0-9]{2}-[0-9]{2}T[0-9]{2}:[0-9]{2}:[0-9]{2}Z)$"
        default: null
        description: >-
          Time stamped in risk.gpkg (gpkg_contents.last_change, style and project times,
          created_utc): ISO 8601 UTC such as 2024-03-12T00:00:00Z, or @<seconds since 1970>.
          null = $SOURCE_DATE_EPOCH when set, else the newest input file's time. Set it for
          GeoPackages that are identical byte for byte across reruns of the stages.
      rank_by:
        type: string
        enum: [hr_film_p95, hr_film_max, hr_film_mean, film_exposures_per_year, hr_cell_p95, hr_max, hr_mean,
               exposures_per_year]
        default: hr_film_p95
        description: >-
          Segment column the rank is taken from (descending); the hr_film_* columns and
          film_exposures_per_year rank by the film part of H_R.
      units:
        type: string
        enum: [si, us]
        default: si
        description: >-
          Units of the agency tables tables/segments.csv and tables/hotspots.csv (and the
          GeoPackage's segments_table / hotspots_table): si (m, m2, mm, km/h, 1/m) or us
          (US customary: ft, ft2, in, mph, 1/ft), each column named with its unit suffix.
          The mileposts are in the network's own unit either way
          (network.attribute_map.begin_station_units, with begin_station mapped).

  report:
    type: object
    default: {}
    additionalProperties: false
    description: >-
      Options of `hydrorisk figures` (the report: figures, hotspot table, run parameters and
      the interactive map.html). Every parameter the figures are drawn with (alpha, beta,
      scenarios, rain classes, units) comes from the run's own outputs, not from here.
    properties:
      map_max_cells:
        type: integer
        minimum: 1024
        maximum: 1000000000
        default: 1048576
        description: >-
          Largest number of grid cells a whole-grid map panel (WFT, risk map) is drawn from;
          a larger grid is pooled into blocks (the block maximum of WFT and H_R, the block's
          centre cell for flow arrows), said in the panel title, so the report's memory stays
          bounded whatever the grid. The zoom panels are always at full resolution.
      map_max_segments:
        type: integer
        minimum: 1
        maximum: 10000000
        default: 20000
        description: >-
          Most road sections shown in report/map.html: when the network has more, the
          best-ranked ones (rank 1 = highest risk) are kept and the map title says how many
          of how many (a browser slows past a few tens of thousands of lines).

  calibration:
    type: object
    default: {}
    additionalProperties: false
    description: >-
      Calibration of alpha and beta (seed Eq. 8) against wet-weather crashes, run only when
      asked for (`snakemake --cores 2 calibration`; docs/calibration.md). The demo uses the
      synthetic crash file `hydrorisk demo-crashes` draws from its own model.
    properties:
      crashes:
        type: [string, "null"]
        default: null
        description: >-
          Crash points (GeoPackage, Shapefile, GeoJSON in any CRS, or CSV with x/y in the
          run's CRS or lon/lat) with a date and a wet/dry flag. Needed for your own data;
          ignored by the demo.
      years:
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 100
        default: null
        description: Length of the crash record (years); the demo's is 10.
      layer:
        type: [string, "null"]
        default: null
        description: Layer of the crash file (default its first).
      date_column:
        type: string
        default: date
        description: Column with the crash date.
      wet_column:
        type: string
        default: wet
        description: Column with the wet flag (1/0, true/false, yes/no, wet/dry).
      wet_values:
        type: [array, "null"]
        items: {type: string}
        default: null
        description: Values of wet_column that mean a wet road (every other value is not wet).
      snap_tolerance_m:
        type: number
        exclusiveMinimum: 0
        maximum: 1000
        default: 15
        description: Crashes farther than this (m) from every lane line are not used (reported).
      group_by:
        type: string
        enum: [section, segment]
        default: section
        description: >-
          section: all lanes and directions of a road at one station range (crash reports
          rarely know the lane); segment: each lane section.
      exposure:
        type: string
        enum: [wet, film, total]
        default: wet
        description: >-
          Which WFT classes make the hydroplaning exposure: every rain class, the film
          classes only, or all classes (the dry one too).
      baseline:
        type: boolean
        default: false
        description: Add a baseline rate of wet crashes per wet pass that the map does not explain.

  mitigation:
    type: object
    default: {}
    additionalProperties: false
    description: >-
      Mitigation what-ifs (docs/mitigation.md), run only when asked for (`snakemake --cores 2
      mitigation`): each scenario edits the run's working rasters on a section and reruns
      only the stages the change touches (speed, F60: potential and risk; MPD, Manning n:
      also the WFT solves; geometry: also the routing), under results/<region>/mitigation/<name>/;
      results/<region>/mitigation.gpkg compares them with the base run per road section.
    properties:
      scenarios:
        type: array
        default: []
        description: >-
          The scenarios: name (letters, digits, _ or -); section, either {road_id,
          station_from_m, station_to_m, and optionally direction, lane_index} (stations in m
          as in segments.gpkg) or {polygon_wkt} in the grid CRS; and one or more changes:
          mpd_mm (0-5 mm), mannings_n (0.005-0.1), f60 (0.01-1), cross_slope_change and
          grade_change (m/m, -0.1-0.1; a positive cross_slope_change steepens the existing
          crossfall), fill_ruts (true: the straight-edge rut depth filled), speed_kmh
          (1-200) or speed_change_kmh (-150-150). Empty with the demo on: the demo's four
          scenarios (hydrorisk_gis/ops/mitigation.py, DEMO_SCENARIOS).
        items:
          type: object
          required: [name, section]
          additionalProperties: false
          properties:
            name: {type: string, pattern: "^[A-Za-z][A-Za-z0-9_-]{0,63}$", description: "Scenario name (a folder and a wildcard)."}
            section:
              type: object
              additionalProperties: false
              properties:
                road_id: {type: [string, integer], description: "Road of the section (road_id of segments.gpkg)."}
                station_from_m: {type: number, description: "Start station (m, as in segments.gpkg)."}
                station_to_m: {type: number, description: "End station (m)."}
                direction: {type: integer, enum: [-1, 1], description: "Only this direction (+1 along the line, -1 against)."}
                lane_index: {type: integer, minimum: 1, description: "Only this lane (1 = outermost)."}
                polygon_wkt: {type: string, description: "A polygon in the grid CRS (WKT) instead of a road range; every cell inside."}
            mpd_mm: {type: number, minimum: 0, maximum: 5, description: "New mean profile depth (mm): WFT and friction."}
            mannings_n: {type: number, minimum: 0.005, maximum: 0.1, description: "New Manning n of the sheet flow (s/m^(1/3))."}
            f60: {type: number, minimum: 0.01, maximum: 1, description: "New IFI friction number F60 (ASTM E1960)."}
            cross_slope_change: {type: number, minimum: -0.1, maximum: 0.1, description: "Crossfall added (m/m), steepening the existing one."}
            grade_change: {type: number, minimum: -0.1, maximum: 0.1, description: "Grade added along the mean heading (m/m)."}
            fill_ruts: {type: boolean, description: "Fill the ruts to the straight edge (rut_depth_mm.tif)."}
            speed_kmh: {type: number, minimum: 1, maximum: 200, description: "New mapped speed (km/h) on the section."}
            speed_change_kmh: {type: number, minimum: -150, maximum: 150, description: "Change of the mapped speed (km/h)."}
      rank_on:
        type: string
        enum: [film, total]
        default: film
        description: >-
          Which part of H_R ranks the scenarios: film (hydroplaning proper, as risk.gpkg's
          ranks and hotspots) or total. Both are reported.

  uncertainty:
    type: object
    default: {}
    additionalProperties: false
    description: >-
      Monte Carlo bands of H_R per road section (docs/uncertainty.md), run only when asked
      for (`snakemake --cores 2 uncertainty`): alpha and beta, the fleet shares and the
      rainfall-frequency bounds are drawn; PM is computed once and Eq. 8 re-evaluated per
      draw. Writes results/<region>/uncertainty/uncertainty.gpkg (hr_p5, hr_p50, hr_p95,
      top_share per section).
    properties:
      draws:
        type: integer
        minimum: 10
        maximum: 100000
        default: 500
        description: Number of Monte Carlo draws.
      seed:
        type: integer
        minimum: 0
        default: 1
        description: Seed of the draws (the same seed gives the same bands).
      calibration:
        type: [string, "null"]
        default: null
        description: >-
          A calibration.json (`hydrorisk calibrate`) whose 95 % intervals set the spreads of
          ln alpha and ln(-beta); use it with a run made with its calibrated alpha and beta.
          null = alpha_log_sd and beta_log_sd.
      alpha_log_sd:
        type: number
        minimum: 0
        maximum: 2
        default: 0.15
        description: >-
          SD of ln alpha without a calibration (0.15: alpha within about x/1.34 at 95 %; a
          judgment, not a measurement).
      beta_log_sd:
        type: number
        minimum: 0
        maximum: 2
        default: 0.25
        description: SD of ln(-beta) without a calibration (a judgment, not a measurement).
      fleet_concentration:
        type: [number, "null"]
        minimum: 1
        maximum: 1000000
        default: 100
        description: >-
          Dirichlet concentration c of the fleet shares (share SD = sqrt(p(1-p)/(c+1)): 100
          gives 0.029 for a share of 0.1); null = shares fixed.
      rainfall_upper:
        type: array
        items: {type: string}
        default: []
        description: >-
          NOAA Atlas 14 upper 90 % bound grids ({region}{T}yr{DD}mu.asc), the same
          intervals and durations as inputs.rainfall; with rainfall_lower, P(W|S) is drawn
          between the bounds. Empty = not sampled (the demo writes stand-ins, see
          demo_rainfall_bound).
      rainfall_lower:
        type: array
        items: {type: string}
        default: []
        description: NOAA Atlas 14 lower 90 % bound grids ({region}{T}yr{DD}ml.asc).
      demo_rainfall_bound:
        type: number
        exclusiveMinimum: 0
        maximum: 0.9
        default: 0.2
        description: >-
          Demo only: its bound grids are the mean grids x (1 +/- this), a stand-in for
          NOAA's u/l grids (not published values).
      rain_t_max:
        type: number
        minimum: 0
        maximum: 5
        default: 1.5
        description: >-
          The rainfall draw t = z/1.645 (t = 1 at a 90 % bound) is clipped to +/- this.
      top_n:
        type: integer
        minimum: 1
        default: 10
        description: Size of the hotspot list whose rank stability is reported.
      mannings_n_log_sd:
        type: number
        minimum: 0
        maximum: 0.5
        default: 0.15
        description: >-
          SD of ln of a network-wide multiplier of Manning n (the films are rescaled as
          n^(3/5), no WFT re-solve; docs/uncertainty.md). 0.15: n within x/1.28 at 90 %,
          a judgment from the spread of published sheet-flow n on pavement; 0 = not sampled.
      mpd_log_sd:
        type: number
        minimum: 0
        maximum: 0.5
        default: 0.1
        description: >-
          SD of ln of a network-wide multiplier of the mean profile depth (friction and
          film; docs/uncertainty.md): a systematic error of the texture survey. 0 = not
          sampled.
      surface_nodes:
        type: integer
        minimum: 3
        maximum: 15
        default: 5
        description: >-
          Nodes per sampled axis of Manning n and MPD, equally spaced in z over +/-2.5 (odd):
          PM is evaluated at every node of the grid (5 x 5 = 25 evaluations with both on),
          each draw interpolates between them.

  split:
    type: object
    default: {}
    additionalProperties: false
    description: >-
      Statewide runs (docs/workflow.md, "Statewide"): cut the network into parts, each run on
      the grid of its own pavement plus buffer_m under results/<region>/parts/<part>/, then
      merged into results/<region>/risk.gpkg and raster mosaics. Give at most one of max_km,
      attribute, aoi; none = one run on the whole network (the layout of results/<region>/ as
      without split).
    properties:
      max_km:
        type: [number, "null"]
        exclusiveMinimum: 0
        maximum: 100000
        default: null
        description: >-
          Largest part (km of centreline): whole features in route order (road_id, then
          begin_station), a new part at a change of road; a feature longer than max_km is a
          part alone.
      attribute:
        type: [string, "null"]
        default: null
        description: A column of the network whose values name the parts (county, district, route).
      aoi:
        type: [string, "null"]
        default: null
        description: A polygon layer (GeoPackage, Shapefile); one part per polygon, a feature to the polygon holding its midpoint.
      aoi_layer:
        type: [string, "null"]
        default: null
        description: Layer of the AOI file (default its first).
      aoi_name_field:
        type: [string, "null"]
        default: null
        description: Column of the AOI polygons naming the parts (default aoi1, aoi2, ...).
      buffer_m:
        type: number
        minimum: 0
        maximum: 5000
        default: 50
        description: >-
          Other parts' centrelines within this distance of a part's own are run with it, so that
          the water reaching its pavement from theirs is there (a part's grid adds grid.buffer_m
          beyond them). 50 m covers the longest sheet-flow path on pavement, W x G/C along the
          road for 11 m of lanes, a 6 % grade and a 1.5 % cross-slope (44 m); the merge keeps of
          each part only what lies nearer its own centrelines.
      gpkg_raster_max_cells:
        type: integer
        minimum: 0
        default: 100000000
        description: >-
          The merged risk.gpkg stores its raster tables when the region's grid has at most
          this many cells; above it only the mosaics rasters/<name>.vrt hold the rasters.

  threads:
    type: object
    default: {}
    additionalProperties: false
    description: Threads per heavy rule (passed to the commands as --workers; Snakemake caps them at --cores).
    properties:
      solve:
        type: integer
        minimum: 1
        maximum: 256
        default: 2
        description: Threads of the routing and WFT solves.
      potential:
        type: integer
        minimum: 1
        maximum: 256
        default: 2
        description: Threads of the potential stage.

  dask:
    type: object
    default: {}
    additionalProperties: false
    description: >-
      How the per-cell stages (potential, risk, rain-classes) run their tiles (docs/architecture.md,
      "One recipe for a stage over tiles"). The outputs are the same byte for byte whatever is chosen.
    properties:
      scheduler:
        type: string
        pattern: "^(threads|local-cluster|[a-z]+://.+)$"
        default: threads
        description: >-
          threads (Dask's threaded scheduler inside the rule's job, the rule's threads), local-cluster
          (a dask.distributed LocalCluster of that many process workers, each limited to memory_limit)
          or the address of a running dask scheduler (tcp://host:8786), e.g. one started by dask-jobqueue.
      memory_limit:
        type: string
        pattern: "^(auto|[0-9.]+ *([kKMGT]i?B)?)$"
        default: auto
        description: Memory per process worker of local-cluster (e.g. 2GB; auto = the machine's memory / workers).
      tile_cols:
        type: integer
        minimum: 0
        maximum: 1048576
        default: 512
        description: >-
          Columns per tile of the potential and risk stages (0 = the full width of the grid; the rows
          per tile are risk.block_rows), widened to a multiple holding at least 131072 cells where the row
          blocks are short (a very wide grid, e.g. a long straight corridor). Tiles without a travel-lane cell are
          skipped and written as nodata.
