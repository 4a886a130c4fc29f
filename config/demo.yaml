# hydrorisk-gis: the embedded demo's configuration, the default job.
#
#   snakemake --cores 2          # no --configfile: this file is the config
#
# It stands alone, and so does yours: with --configfile YOUR.yaml this file is not read
# at all. Either is validated on its own against workflow/schemas/config.schema.yaml,
# whose defaults fill the keys a file leaves out (config/README.md lists every key, its
# default and what the demo sets). For your own data start from
# config/example_own_data.yaml (snakemake --cores 2 --configfile config/example_own_data.yaml).

region: demo

demo:
  enabled: true      # generate resources/demo/ with `hydrorisk demo-data` and run on it
  length_m: 600      # tangent - spiral - 350 m curve - spiral - tangent, with the superelevation transitions
  seed: 1

grid:
  crs: "EPSG:26917"  # NAD83 / UTM zone 17N (the demo site is near Fort Myers, FL)
  resolution_m: 0.25 # DESIGN §3 default on pavement; resolves the wheel-path ruts
  buffer_m: 10

surface:
  default_mpd_mm: 0.9

network:
  traffic: right
  attribute_map:
    begin_station: BEGIN_POST   # route milepost at each feature's start: continuous stations
  segment_length_m: 10

# Friction and roughness per surface type (surface_code of operating.tif; names as in
# the network's SURF_TYPE column). F60: IFI friction number (ASTM E1960); mu_dry: dry
# friction; mannings_n: Manning n of the sheet flow (s/m^(1/3)) - FDOT hydroplaning
# guidance 2014 for PCC, DGAC, OGAC; SMA and CHIPSEAL derived (no published value;
# docs/model.md); UNKNOWN = DGAC, also used on shoulders (cells without a code).
surface_types:
  - {code: 0, name: UNKNOWN, f60: 0.30, mu_dry: 0.80, mannings_n: 0.0327}
  - {code: 1, name: DGAC, f60: 0.30, mu_dry: 0.85, mannings_n: 0.0327}
  - {code: 2, name: OGAC, f60: 0.35, mu_dry: 0.80, mannings_n: 0.0355}
  - {code: 3, name: PCC, f60: 0.32, mu_dry: 0.90, mannings_n: 0.031}
  - {code: 4, name: SMA, f60: 0.33, mu_dry: 0.85, mannings_n: 0.0341}
  - {code: 5, name: CHIPSEAL, f60: 0.40, mu_dry: 0.85, mannings_n: 0.0355}

# Effective friction (docs/model.md §5): the IFI curve at the peak slip speed
# peak_slip_ratio x V (critical slip 10-20 %, NCHRP Web-Only Doc. 108), capped at mu_dry;
# films up to wet_grip_max_mm above the texture are wet grip (no lift; the seed's 0.5 mm).
friction:
  peak_slip_ratio: 0.15
  wet_grip_max_mm: 0.5

wft:
  solver: hybrid      # kinematic everywhere (routing once), local-inertial on the hot spots: ruts, flat zones
                      # (kinematic alone overstates films in rut lines 2-4x; "kinematic" is the cheapest screen)
  mannings_n: null    # null = per surface type (work/mannings_n.tif); a number overrides every cell
  min_slope: 0.001
  tile_size: 1024
  hybrid_max_window_cells: 1000000   # the demo's windows whole (its largest, at 400 mm/h, is ~560 000 cells),
                                     # so its films stay those published; own data keeps the 40 000 default

rain:
  format: auto                 # the demo's NOAA Atlas 14 grids: se{T}yr{05,10,15,30,60}ma.asc
  duration_min: auto           # the duration nearest the pavement's time of concentration (HEC-22)
  wet_hours_per_year: 700      # ~8 % of the year (Trenberth & Zhang 2018); use local records
  annual_rainfall_mm: 1458.2   # Fort Myers Page Field 1991-2020 normal, 57.41 in (docs/demo.md)
  # Rain classes (mm/h). 6.35 mm/h = 0.25 in/h, above which drivers slow 6-12 mph (FDOT 2014).
  classes:
    - {name: light,    lower_mm_h: 0,    upper_mm_h: 6.35, speed_factor: 1.0}
    - {name: moderate, lower_mm_h: 6.35, upper_mm_h: 25,   speed_factor: 0.9}
    - {name: heavy,    lower_mm_h: 25,   upper_mm_h: 50,   speed_factor: 0.85}
    - {name: intense,  lower_mm_h: 50,   upper_mm_h: 100,  speed_factor: 0.85}
    - {name: extreme,  lower_mm_h: 100,  upper_mm_h: 200,  speed_factor: 0.8}
    # open top class: solved above the largest tabulated 5-min intensity (100-yr, 387 mm/h at Fort Myers)
    - {name: cloudburst, lower_mm_h: 200, upper_mm_h: null, representative_mm_h: 400, speed_factor: 0.8}

fleet:
  # Eq. 8 parameters for classes that leave alpha/beta empty: the seed's example
  # (H_P = 1/2 at PM = 0.2 g, slope -5 there), not a calibration.
  alpha: 0.2
  beta: -5.0

risk:
  vp_model: pavdrn_tire   # PAVDRN speed (FDOT practice) scaled to each tire
  scenarios:
    - {name: cornering, a_brk_g: 0.0}
    - {name: braking, a_brk_g: 0.3}
  worst_cells: 5
  rank_worst_by: film        # worst cells (report Fig. 5) ranked by the film part of H_R
  footprint_length_m: 2.7    # grade and cross-slope: plane over wheelbase x track (DESIGN 5), not one cell
  footprint_width_m: 1.6
  speed_sd_kmh: 8.0          # normal spread of the speeds driven around the mapped speed (docs/model.md)
  speed_quantiles: 7         # Gauss-Hermite speed points per H_P
  block_rows: 256

package:
  hotspot_on: film             # hotspots on the film part of H_R (hydroplaning proper); or total
  hotspot_threshold: 0.01      # per pass, on the part above (film or total): one pass in a hundred
  hotspot_min_area_m2: 0.5
  rank_by: hr_film_p95         # segments ranked by the film part's 95th percentile

threads:
  solve: 2
  potential: 2
