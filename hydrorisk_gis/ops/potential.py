"""The potential stage: PM (Eq. 5) and H_P (Eq. 8) per cell, vehicle and WFT class.

For every travel-lane cell, vehicle/tire class v (the fleet) and WFT class w (dry plus
each rain class k), per operating scenario s:

- speed V = speed_kmh × speed_factor_v × speed_factor_k (drivers slow in heavy rain:
  FDOT hydroplaning guidance, 2014, 6–12 mph above 0.25 in/h; DESIGN §7.2);
- texture depth TXD = 0.2 + 0.8·MPD (ASTM E1845, ``kernels.texture_depth_mm``);
- operating-speed spread: V is the mean of a normal distribution (SD ``speed_sd_kmh``)
  integrated by Gauss–Hermite nodes (``kernels.speed_quadrature``); H_P of a
  (vehicle, WFT class) is the probability-weighted mean over the nodes;
- hydroplaning speed V_p(WFT_w, tire_v, TXD) (``kernels.hydroplaning_speed``; model
  per fleet class, or the global one);
- effective friction μ(V, WFT_w; F60, MPD, μ_dry of the cell's surface type, V_p)
  (``kernels.effective_friction``: peak friction of a rolling tire, DESIGN §5);
  μ_x = η_x μ, μ_y = η_y μ, or the class's own μ table;
- the mechanism of each (cell, WFT class): dry / wet grip / film
  (``kernels.friction_mechanism``, DESIGN §5);
- grade tan θs and cross-slope tan θb from the least-squares plane over the vehicle
  footprint (wheelbase × track, ``kernels.footprint_slopes``; DESIGN §5 "Operating
  geometry") and the travel direction (``kernels.grade_and_cross_slope``, DESIGN §3);
- A_y = V²|κ|/g (``kernels.lateral_acceleration_g``); A_brk from the scenario;
- PM (Eq. 5, ``kernels.performance_margin``) and H_P (Eq. 8,
  ``kernels.hydroplaning_potential``) with α, β of the class.

:func:`potential_raster` writes ``work/potential.tif`` (bands: ``io.contracts.POTENTIAL``)
tile by tile through the stage recipe of :mod:`hydrorisk_gis.ops.blocks`: each tile is a
picklable task (:func:`potential_tile`) that reads its window of every input by path,
with a halo of half the footprint's diagonal; tiles without a travel-lane cell are
skipped (written as nodata). The risk stage (:mod:`hydrorisk_gis.ops.risk`) combines
the stack with P(V) and P(W|S).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import rasterio
from rasterio.windows import Window

from hydrorisk_gis.errors import ConfigError, DataFileError, GridMismatchError, InvalidArgumentError
from hydrorisk_gis.io.atomic import atomic_output
from hydrorisk_gis.io.contracts import OPERATING, hp_band, mechanism_band, potential_band_names  # noqa: F401
from hydrorisk_gis.io.rasters import (DECODE_THREADS, GridSpec, gdal_cache, gtiff_profile, open_raster, read_grid_spec, require_projected_metres,
                                      require_same_grid)
from hydrorisk_gis.kernels.friction import MECHANISMS, PEAK_SLIP_RATIO, WET_GRIP_MAX_MM

log = logging.getLogger(__name__)

#: the bands of operating.tif this stage reads (a subset of its contract)
OPERATING_READS = OPERATING.reads("heading_x", "heading_y", "curvature_1_m", "speed_kmh", "surface_code")

#: vehicle footprint (wheelbase × track, m) over which grade and cross-slope are fitted:
#: a mid-size passenger car, DESIGN §5 "Operating geometry" (≈ 2.7 × 1.6 m)
DEFAULT_FOOTPRINT_LENGTH_M = 2.7
DEFAULT_FOOTPRINT_WIDTH_M = 1.6
#: standard deviation of free-flow speeds around the mapped speed (km/h) and the number of
#: Gauss–Hermite nodes that integrate over it. Operating speeds are normally distributed
#: (FHWA, Speed Concepts: Informational Guide, FHWA-SA-10-001, 2009, Ch. 5); 8 km/h
#: (5 mph) is an unsourced screening value between the guide's illustrative SDs (its
#: Fig. 6 draws 7 and 11 mph) and a 3 mph worked example (FHWA-HRT-05-042 App. F); no
#: measured table was found (docs/model.md §7.2): replace it with a local spot-speed study.
DEFAULT_SPEED_SD_KMH = 8.0
DEFAULT_SPEED_NODES = 7
#: scenario names that would collide with the mechanism bands of risk.tif
RESERVED_SCENARIO_NAMES = ("dry", "wet_grip", "film")


@dataclass(frozen=True)
class Scenario:
    """An operating scenario: a braking demand A_brk (g) on top of the cornering demand."""

    name: str
    a_brk_g: float


@dataclass(frozen=True)
class SurfaceType:
    """Friction properties of a surface type (keyed by the ``surface_code`` band)."""

    code: int
    f60: float
    mu_dry: float
    name: str = ""


@dataclass(frozen=True)
class WftClass:
    """A WFT class: ``dry`` (no file) or a rain class with its WFT raster and speed factor."""

    name: str
    path: Path | None
    speed_factor: float = 1.0


@dataclass
class PotentialInputs:
    """Everything :func:`evaluate_cells` needs besides per-cell arrays."""

    operating: Path
    surface: Path
    mpd: Path
    wft_classes: list[WftClass]
    fleet: dict
    surface_types: dict[int, SurfaceType]
    scenarios: list[Scenario]
    vp_model: str = "gallaway"
    tangent_curvature_1_m: float = 1e-4
    #: peak slip speed / vehicle speed (None: the friction kernel's cited default)
    peak_slip_ratio: float | None = None
    #: films above the texture up to this (mm) are wet grip, thicker ones lift the tire (None: kernel default)
    wet_grip_max_mm: float | None = None
    footprint_length_m: float = DEFAULT_FOOTPRINT_LENGTH_M
    footprint_width_m: float = DEFAULT_FOOTPRINT_WIDTH_M
    speed_sd_kmh: float = DEFAULT_SPEED_SD_KMH
    speed_quantiles: int = DEFAULT_SPEED_NODES
    friction_tables: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.friction_tables:
            from hydrorisk_gis.ops.fleet import load_friction_table

            self.friction_tables = {v["name"]: load_friction_table(v["mu_table"])
                                    for v in self.fleet["classes"] if v.get("mu_table")}

    def to_json(self) -> str:
        """Serialise (stored in potential.tif so the risk stage can recompute worst cells)."""
        return json.dumps({
            "operating": str(self.operating), "surface": str(self.surface), "mpd": str(self.mpd),
            "wft_classes": [{"name": w.name, "path": None if w.path is None else str(w.path),
                             "speed_factor": w.speed_factor} for w in self.wft_classes],
            "fleet": self.fleet,
            "surface_types": [{"code": t.code, "f60": t.f60, "mu_dry": t.mu_dry, "name": t.name}
                              for t in self.surface_types.values()],
            "scenarios": [{"name": sc.name, "a_brk_g": sc.a_brk_g} for sc in self.scenarios],
            "vp_model": self.vp_model, "tangent_curvature_1_m": self.tangent_curvature_1_m,
            "peak_slip_ratio": self.peak_slip_ratio, "wet_grip_max_mm": self.wet_grip_max_mm,
            "footprint_length_m": self.footprint_length_m, "footprint_width_m": self.footprint_width_m,
            "speed_sd_kmh": self.speed_sd_kmh, "speed_quantiles": self.speed_quantiles,
        })

    @classmethod
    def from_json(cls, text: str) -> "PotentialInputs":
        d = json.loads(text)
        return cls(operating=Path(d["operating"]), surface=Path(d["surface"]), mpd=Path(d["mpd"]),
                   wft_classes=[WftClass(w["name"], None if w["path"] is None else Path(w["path"]), w["speed_factor"])
                                for w in d["wft_classes"]],
                   fleet=d["fleet"], surface_types={t["code"]: SurfaceType(**t) for t in d["surface_types"]},
                   scenarios=[Scenario(**sc) for sc in d["scenarios"]], vp_model=d["vp_model"],
                   tangent_curvature_1_m=d["tangent_curvature_1_m"],
                   peak_slip_ratio=d.get("peak_slip_ratio"), wet_grip_max_mm=d.get("wet_grip_max_mm"),
                   # records written before the footprint and the speed spread: the cell gradient, one speed
                   footprint_length_m=d.get("footprint_length_m", 0.0),
                   footprint_width_m=d.get("footprint_width_m", 0.0),
                   speed_sd_kmh=d.get("speed_sd_kmh", 0.0), speed_quantiles=d.get("speed_quantiles", 1))

    def check(self) -> None:
        """Refuse out-of-range options with one line each (what, where, how to fix)."""
        lf, wf = self.footprint_length_m, self.footprint_width_m
        if not (0 <= lf <= 30 and 0 <= wf <= 5) or (lf == 0) != (wf == 0):
            raise InvalidArgumentError(
                f"vehicle footprint {lf} m x {wf} m: give a length (wheelbase) in (0, 30] m and a width (track) "
                "in (0, 5] m, e.g. 2.7 x 1.6, or 0 x 0 for the gradient of one cell")
        if not 0 <= self.speed_sd_kmh <= 40:
            raise InvalidArgumentError(f"speed SD {self.speed_sd_kmh} km/h is outside [0, 40]; e.g. 8, or 0 for none")
        if int(self.speed_quantiles) != self.speed_quantiles or not 1 <= self.speed_quantiles <= 15:
            raise InvalidArgumentError(f"speed quantiles {self.speed_quantiles!r} must be an integer in 1-15, e.g. 5")
        if self.peak_slip_ratio is not None and not 0 < self.peak_slip_ratio <= 1:
            raise InvalidArgumentError(f"peak slip ratio {self.peak_slip_ratio} is outside (0, 1]; e.g. 0.15")
        if self.wet_grip_max_mm is not None and not 0 <= self.wet_grip_max_mm <= 10:
            raise InvalidArgumentError(f"wet-grip film limit {self.wet_grip_max_mm} mm is outside [0, 10]; e.g. 0.5")


def parse_scenario(text: str) -> Scenario:
    """``NAME:A_BRK_G`` → :class:`Scenario`."""
    name, _, value = text.partition(":")
    try:
        a = float(value)
    except ValueError:
        raise InvalidArgumentError(f"scenario '{text}' must be NAME:A_BRK_G, e.g. braking:0.3") from None
    if not name or not all(ch.isalnum() or ch == "_" for ch in name):
        raise InvalidArgumentError(f"scenario name '{name}' must be letters, digits or _")
    if name in RESERVED_SCENARIO_NAMES or name.startswith("film_"):
        raise InvalidArgumentError(f"scenario name '{name}' is taken by the mechanism bands of risk.tif "
                                   f"({', '.join(RESERVED_SCENARIO_NAMES)}, film_*); choose another, "
                                   f"e.g. '{name}_case'")
    if not (0 <= a <= 2):
        raise InvalidArgumentError(f"scenario '{name}': braking demand must be in [0, 2] g, got {a}")
    return Scenario(name, a)


def parse_surface_type(text: str) -> SurfaceType:
    """``CODE:F60:MU_DRY[:NAME]`` → :class:`SurfaceType`."""
    parts = text.split(":")
    try:
        code, f60, mu_dry = int(parts[0]), float(parts[1]), float(parts[2])
    except (ValueError, IndexError):
        raise InvalidArgumentError(f"surface type '{text}' must be CODE:F60:MU_DRY[:NAME], e.g. 1:0.35:0.85:DGAC") from None
    if not (0 < f60 <= 1.5 and 0 < mu_dry <= 1.5):
        raise InvalidArgumentError(f"surface type '{text}': F60 and mu_dry must be in (0, 1.5]")
    return SurfaceType(code, f60, mu_dry, parts[3] if len(parts) > 3 else "")


# --- block reading ----------------------------------------------------------------------

def _band_index(src, name: str, path: Path) -> int:
    names = [d or "" for d in src.descriptions]
    if name not in names:
        raise DataFileError(f"'{path}' has no band '{name}' (bands: {names}); rerun the stage that writes it")
    return names.index(name) + 1


def _read_window(path: Path, r0: int, nr: int, c0: int, nc: int, band: int | str = 1) -> np.ndarray:
    with open_raster(path, decode_threads=DECODE_THREADS) as src:
        b = _band_index(src, band, path) if isinstance(band, str) else band
        return src.read(b, window=Window(c0, r0, nc, nr), masked=True).astype(np.float64).filled(np.nan)


def _cell_gradient(z: np.ndarray, first: int, nr: int, grid: GridSpec, first_col: int = 0,
                   nc: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """∂z/∂x (east) and ∂z/∂y (north) of one cell, on rows first..first+nr (columns
    first_col..first_col+nc) of the window *z*.

    Central differences where both neighbours exist, one-sided where one is missing
    (edges, nodata). The spacing and sign of each axis come from the grid's transform:
    ∂z/∂east = (∂z/∂col) / a and ∂z/∂north = (∂z/∂row) / e, so a north-up raster
    (e = −Δy < 0, rows run north to south) gives ∂z/∂north = −∂z/∂row / Δy, and a
    south-up or non-square grid is handled too (DESIGN §3 signs). A window read with
    one cell of halo on every side that is not a grid edge gives the same values as
    the whole grid.
    """
    t = grid.transform
    pad = np.full((z.shape[0] + 2, z.shape[1] + 2), np.nan)
    pad[1:-1, 1:-1] = z
    centre = pad[1:-1, 1:-1]

    def mean_of_finite(a, b):  # mean of the finite one-sided differences; NaN when neither exists
        fa, fb = np.isfinite(a), np.isfinite(b)
        n = fa.astype(np.int8) + fb
        total = np.where(fa, a, 0.0) + np.where(fb, b, 0.0)
        return np.divide(total, n, out=np.full(total.shape, np.nan), where=n > 0)

    dz_dcol = mean_of_finite(pad[1:-1, 2:] - centre, centre - pad[1:-1, :-2])
    dz_drow = mean_of_finite(pad[2:, 1:-1] - centre, centre - pad[:-2, 1:-1])
    s = (slice(first, first + nr), slice(first_col, None if nc is None else first_col + nc))
    return dz_dcol[s] / t.a, dz_drow[s] / t.e


def footprint_on(inputs: PotentialInputs) -> bool:
    """Whether grade and cross-slope come from the vehicle footprint (else from one cell)."""
    return inputs.footprint_length_m > 0 and inputs.footprint_width_m > 0


def _halo(inputs: PotentialInputs, cell_m: float) -> int:
    """Cells to read around a tile along an axis of cell size *cell_m*: half the footprint
    diagonal, plus one for the interpolation (one for the cell gradient without a footprint)."""
    from hydrorisk_gis.ops.blocks import halo_cells

    if not footprint_on(inputs):
        return 1
    return halo_cells(0.5 * math.hypot(inputs.footprint_length_m, inputs.footprint_width_m), cell_m)


def _footprint_gradient(z, rows_in_z, cols, heading_x, heading_y, inputs, grid):
    """The footprint plane's slopes written as a gradient (∂z/∂east, ∂z/∂north), NaN where no fit."""
    from hydrorisk_gis.kernels.operating import footprint_slopes

    along, left, _ = footprint_slopes(z, rows_in_z, cols, heading_x, heading_y,
                                      length_m=inputs.footprint_length_m, width_m=inputs.footprint_width_m,
                                      dx_m=grid.transform.a, dy_m=grid.transform.e)
    norm = np.hypot(heading_x, heading_y)
    tx, ty = heading_x / norm, heading_y / norm
    # ∇z = a·t̂ + b·n̂_left with n̂_left = (−t_y, t_x): grade_and_cross_slope then applies DESIGN §3
    return along * tx - left * ty, along * ty + left * tx


def load_block(inputs: PotentialInputs, grid: GridSpec, r0: int, nr: int, c0: int = 0,
               nc: int | None = None) -> dict:
    """Read rows r0..r0+nr (columns c0..c0+nc, default all) of every input; return flat
    arrays of the valid cells.

    The surface is read with a halo of half the footprint's diagonal on every side so
    that the footprint plane of every cell of the window sees its whole footprint:
    a cell's values do not depend on the window it is read in.

    Returns
    -------
    dict
        ``index`` (flat indices into the nr × nc window), ``rows``, ``cols`` (grid
        row and column) and per-cell ``heading_x``, ``heading_y``, ``curvature_1_m``,
        ``speed_kmh``, ``surface_code``, ``dz_dx``, ``dz_dy`` (the footprint plane's
        gradient, or the cell's own where the footprint has too little surface),
        ``mpd_mm``, ``wft_mm`` (W, N); ``footprint_fallback`` counts the cells that
        fell back.
    """
    nc = grid.width - c0 if nc is None else nc
    op = {}
    with open_raster(inputs.operating, what="operating raster", decode_threads=DECODE_THREADS) as src:
        for name in OPERATING_READS:
            b = _band_index(src, name, inputs.operating)
            op[name] = src.read(b, window=Window(c0, r0, nc, nr), masked=True).astype(np.float64).filled(np.nan)
    halo_r, halo_c = _halo(inputs, grid.transform.e), _halo(inputs, grid.transform.a)
    top, bottom = max(r0 - halo_r, 0), min(r0 + nr + halo_r, grid.height)
    left, right = max(c0 - halo_c, 0), min(c0 + nc + halo_c, grid.width)
    z = _read_window(inputs.surface, top, bottom - top, left, right - left)
    dz_dx, dz_dy = _cell_gradient(z, r0 - top, nr, grid, c0 - left, nc)
    mpd = _read_window(inputs.mpd, r0, nr, c0, nc)
    wft = []
    for wc in inputs.wft_classes:
        wft.append(np.zeros((nr, nc)) if wc.path is None else _read_window(wc.path, r0, nr, c0, nc, 1))
    wft = np.stack(wft)
    valid = (np.isfinite(op["speed_kmh"]) & (op["speed_kmh"] >= 0) & np.isfinite(op["heading_x"])
             & np.isfinite(op["heading_y"]) & np.isfinite(op["curvature_1_m"]) & np.isfinite(op["surface_code"])
             & np.isfinite(dz_dx) & np.isfinite(dz_dy) & np.isfinite(mpd) & np.all(np.isfinite(wft), axis=0))
    idx = np.flatnonzero(valid)
    out = {name: op[name].ravel()[idx] for name in OPERATING_READS}
    gx, gy = dz_dx.ravel()[idx], dz_dy.ravel()[idx]
    fallback = 0
    if footprint_on(inputs) and idx.size:
        fx, fy = _footprint_gradient(z, idx // nc + (r0 - top), idx % nc + (c0 - left), out["heading_x"],
                                     out["heading_y"], inputs, grid)
        fit = np.isfinite(fx) & np.isfinite(fy)
        fallback = int(idx.size - fit.sum())
        gx, gy = np.where(fit, fx, gx), np.where(fit, fy, gy)
    out.update(index=idx, rows=idx // nc + r0, cols=idx % nc + c0, dz_dx=gx, dz_dy=gy,
               mpd_mm=mpd.ravel()[idx], wft_mm=wft.reshape(len(wft), -1)[:, idx], footprint_fallback=fallback)
    return out


# --- the science per cell ---------------------------------------------------------------

def _surface_properties(codes: np.ndarray, types: dict[int, SurfaceType]) -> tuple[np.ndarray, np.ndarray]:
    f60 = np.full(codes.shape, np.nan)
    mu_dry = np.full(codes.shape, np.nan)
    for code, st in types.items():
        sel = codes == code
        f60[sel] = st.f60
        mu_dry[sel] = st.mu_dry
    unknown = ~np.isfinite(f60)
    if np.any(unknown):
        bad = sorted({int(c) for c in np.unique(codes[unknown])})
        raise ConfigError(
            f"operating raster has surface_code(s) {bad} that are not in surface_types (known: {sorted(types)}); "
            "add them to surface_types in the config"
        )
    return f60, mu_dry


def _wet_grip_max_mm(inputs: PotentialInputs) -> float:
    """The wet-grip film limit (mm): the input's, else the friction kernel's default (DESIGN §5)."""
    return WET_GRIP_MAX_MM if inputs.wet_grip_max_mm is None else float(inputs.wet_grip_max_mm)


def _peak_slip_ratio(inputs: PotentialInputs) -> float:
    """The peak slip ratio: the input's, else the friction kernel's cited default (DESIGN §5)."""
    return PEAK_SLIP_RATIO if inputs.peak_slip_ratio is None else float(inputs.peak_slip_ratio)


def evaluate_cells(cells: dict, inputs: PotentialInputs, *, detail: bool = False, pm_nodes: bool = False) -> dict:
    """PM and H_P for every scenario × vehicle × WFT class on a set of cells.

    H_P is the mean over the operating-speed distribution: the mapped speed (× the
    class's and the rain class's speed factors) is the mean of a normal distribution
    with SD ``inputs.speed_sd_kmh``, integrated by ``inputs.speed_quantiles``
    Gauss–Hermite nodes (:func:`hydrorisk_gis.kernels.operating.speed_quadrature`;
    speeds below 0 are taken as 0). PM is that of the mean speed.

    Parameters
    ----------
    cells : dict
        Per-cell arrays from :func:`load_block`.
    inputs : PotentialInputs
    detail : bool
        Also return the envelope inputs (μx, μy, tan θs, tan θb, A_y, V, V_p) at the
        mean speed.
    pm_nodes : bool
        Also return PM at every speed node (``pm_nodes_g``) and the node weights
        (``node_weights``), so that H_P can be recomputed for other α, β
        (``ops.calibrate``): ``h_p`` = Σ_j weight_j · Eq. 8(``pm_nodes_g[..., j, :]``).

    Returns
    -------
    dict
        ``h_p`` (S, V, W, N), ``pm_g`` (S, V, W, N), ``mechanism`` (W, N; 0 dry,
        1 wet grip, 2 film, DESIGN §5), ``tan_grade`` (N,), ``tan_cross`` (N,), and
        with ``detail`` also ``mu_x``, ``mu_y``, ``a_y_g``, ``speed_kmh``,
        ``v_p_kmh`` (V, W, N) and ``h_p_mean_speed`` (S, V, W, N); with ``pm_nodes``
        also ``pm_nodes_g`` (S, V, W, J, N) and ``node_weights`` (J,).
    """
    from hydrorisk_gis import kernels as k
    from hydrorisk_gis.kernels.operating import speed_quadrature
    from hydrorisk_gis.kernels.spread import potential_over_speeds

    n = cells["speed_kmh"].size
    vehicles = inputs.fleet["classes"]
    n_v, n_w, n_s = len(vehicles), len(inputs.wft_classes), len(inputs.scenarios)
    out = {"h_p": np.empty((n_s, n_v, n_w, n)), "pm_g": np.empty((n_s, n_v, n_w, n)),
           "mechanism": np.empty((n_w, n), dtype=np.int8)}
    tan_grade, tan_cross = k.grade_and_cross_slope(
        cells["dz_dx"], cells["dz_dy"], heading_x=cells["heading_x"], heading_y=cells["heading_y"],
        curvature_1_m=cells["curvature_1_m"], tangent_curvature_1_m=inputs.tangent_curvature_1_m)
    tan_grade = np.broadcast_to(np.asarray(tan_grade, dtype=float), (n,))
    tan_cross = np.broadcast_to(np.asarray(tan_cross, dtype=float), (n,))
    out["tan_grade"], out["tan_cross"] = tan_grade, tan_cross
    if n == 0:
        return out
    f60, mu_dry = _surface_properties(np.rint(cells["surface_code"]).astype(int), inputs.surface_types)
    mpd = np.maximum(cells["mpd_mm"], 0.0)
    txd = k.texture_depth_mm(mpd)
    offsets_kmh, weights = speed_quadrature(inputs.speed_sd_kmh, nodes=int(inputs.speed_quantiles))
    if not np.any(offsets_kmh == 0.0):  # an even rule has no node at the mean: add it with weight 0 (PM, detail)
        offsets_kmh, weights = np.append(offsets_kmh, 0.0), np.append(weights, 0.0)
    centre = int(np.flatnonzero(offsets_kmh == 0.0)[0])
    a_brk = np.array([sc.a_brk_g for sc in inputs.scenarios], dtype=float)
    if pm_nodes:
        out["pm_nodes_g"] = np.empty((n_s, n_v, n_w, offsets_kmh.size, n))
        out["node_weights"] = weights
    wet_grip_max = _wet_grip_max_mm(inputs)
    friction_options = {"wet_grip_max_mm": wet_grip_max, "peak_slip_ratio": _peak_slip_ratio(inputs)}
    for iw, wc in enumerate(inputs.wft_classes):
        wft = np.maximum(cells["wft_mm"][iw], 0.0)
        out["mechanism"][iw] = k.friction_mechanism(wft, raining=wc.path is not None, wet_grip_max_mm=wet_grip_max)
    if detail:
        for key in ("mu_x", "mu_y", "a_y_g", "speed_kmh", "v_p_kmh"):
            out[key] = np.empty((n_v, n_w, n))
        out["h_p_mean_speed"] = np.empty((n_s, n_v, n_w, n))
    for iv, veh in enumerate(vehicles):
        table = inputs.friction_tables.get(veh["name"])
        tire = {"tire_pressure_kpa": veh["tire_pressure_kpa"], "tread_depth_mm": veh["tread_depth_mm"],
                "spin_down_pct": veh.get("spin_down_pct", 10.0),
                "footprint_aspect_ratio": veh.get("footprint_aspect_ratio")}
        vp_model = veh.get("vp_model") or inputs.vp_model
        for iw, wc in enumerate(inputs.wft_classes):
            wft = np.maximum(cells["wft_mm"][iw], 0.0)
            mean_speed = cells["speed_kmh"] * veh["speed_factor"] * wc.speed_factor
            v_p = np.broadcast_to(np.asarray(k.hydroplaning_speed(wft, model=vp_model, txd_mm=txd, **tire),
                                             dtype=float), (n,))
            given = {}
            if table is not None:  # the class's own mu_x, mu_y (speed, WFT) at every speed node
                nodes = [table.evaluate(np.maximum(mean_speed + offset, 0.0), wft) for offset in offsets_kmh]
                given = {"mu_x_nodes": np.stack([np.broadcast_to(np.asarray(x, dtype=float), (n,)) for x, _ in nodes]),
                         "mu_y_nodes": np.stack([np.broadcast_to(np.asarray(y, dtype=float), (n,)) for _, y in nodes])}
            # every speed node and scenario of this (vehicle, WFT class) in one compiled pass (kernels.spread)
            res = potential_over_speeds(
                mean_speed, wft, curvature_1_m=cells["curvature_1_m"], tan_grade=tan_grade, tan_cross=tan_cross,
                offsets_kmh=offsets_kmh, weights=weights, a_brk_g=a_brk, alpha=veh["alpha"], beta=veh["beta"],
                f60=f60, mpd_mm=mpd, mu_dry=mu_dry, v_p_kmh=v_p, eta_x=veh.get("eta_x", 1.0), eta_y=veh.get("eta_y", 1.0),
                surface_wet=wc.path is not None, centre=centre, pm_nodes=pm_nodes, **friction_options, **given)
            out["h_p"][:, iv, iw] = res["h_p"]
            out["pm_g"][:, iv, iw] = res["pm_g"]
            if pm_nodes:
                out["pm_nodes_g"][:, iv, iw] = res["pm_nodes_g"]
            if detail:
                out["mu_x"][iv, iw], out["mu_y"][iv, iw] = res["mu_x"], res["mu_y"]
                out["a_y_g"][iv, iw] = res["a_y_g"]
                out["h_p_mean_speed"][:, iv, iw] = res["h_p_mean_speed"]
                out["speed_kmh"][iv, iw], out["v_p_kmh"][iv, iw] = mean_speed, v_p
    return out


# --- potential.tif ------------------------------------------------------------------------

def stage_profile(grid: GridSpec, count: int, *, fast: bool = False) -> dict:
    """GeoTIFF profile of potential.tif (*fast*: ZSTD level 1) and risk.tif (deflate level 1): float32, NaN
    nodata, 256 × 256 tiles (:func:`~hydrorisk_gis.io.rasters.gtiff_profile`), pixel-interleaved and
    sparse (a block off the lanes takes no disk).

    Both are written block by block (:class:`hydrorisk_gis.ops.blocks.BlockWriter`): each
    tile encoded once, and the bytes the same whatever the tiling, scheduler or cache.
    """
    profile = gtiff_profile(grid, count, dtype="float32", nodata=np.nan)
    profile.update(SPARSE_OK="TRUE", INTERLEAVE="PIXEL", ZLEVEL=1)  # level 1: twice as fast as 6, ~1 % larger
    if fast:  # work file with many bands: ZSTD level 1 writes ~2.5x faster than deflate at the same size
        profile.update(compress="zstd", zstd_level=1)
    return profile


def check_inputs(inputs: PotentialInputs) -> GridSpec:
    """Check every raster is on the surface's grid; return that grid."""
    grid = read_grid_spec(inputs.surface, what="surface raster")
    require_projected_metres(grid.crs, where=f"surface raster '{inputs.surface}'")
    if grid.transform.b != 0 or grid.transform.d != 0:
        raise GridMismatchError(
            f"surface raster '{inputs.surface}' is on a rotated grid ({grid.transform}); grade and cross-slope "
            "need an axis-aligned grid: warp it north-up first (gdalwarp -t_srs <its CRS>)")
    for name, path in [("operating raster", inputs.operating), ("MPD raster", inputs.mpd)] + [
            (f"WFT raster of class '{w.name}'", w.path) for w in inputs.wft_classes if w.path is not None]:
        require_same_grid(grid, read_grid_spec(path, what=name), name_a=f"surface '{inputs.surface}'",
                          name_b=f"{name} '{path}'")
    if not inputs.scenarios:
        raise ConfigError("no operating scenarios given; set scenarios in the config (e.g. cornering:0)")
    if inputs.wft_classes[0].name != "dry" or inputs.wft_classes[0].path is not None:
        raise InvalidArgumentError("the first WFT class must be the dry class (no file)")
    bad = [s.name for s in inputs.scenarios if s.name in RESERVED_SCENARIO_NAMES or s.name.startswith("film_")]
    if bad:
        raise ConfigError(f"scenario name(s) {bad} are taken by the mechanism bands of risk.tif "
                          f"({', '.join(RESERVED_SCENARIO_NAMES)}, film_*); rename them in risk.scenarios")
    inputs.check()
    return grid


def potential_tile(inputs: PotentialInputs, grid: GridSpec, n_bands: int, tile) -> tuple[np.ndarray, int, int]:
    """One tile of potential.tif: the task of the stage recipe (:mod:`hydrorisk_gis.ops.blocks`).

    Opens every input by path (nothing open is captured), so
    ``functools.partial(potential_tile, inputs, grid, n_bands)`` is picklable and runs on
    any Dask worker.

    Returns
    -------
    values : ndarray, float32, shape (n_bands, tile.nr, tile.nc)
        The bands of :func:`potential_band_names`, NaN where a cell cannot be evaluated.
    cells, fallback : int
        Cells evaluated; cells whose grade and cross-slope fell back to the cell gradient.
    """
    cells = load_block(inputs, grid, tile.r0, tile.nr, tile.c0, tile.nc)
    res = evaluate_cells(cells, inputs)
    stack = np.full((n_bands, tile.nr * tile.nc), np.nan, dtype=np.float32)
    idx = cells["index"]
    n_s, n_v, n_w = len(inputs.scenarios), len(inputs.fleet["classes"]), len(inputs.wft_classes)
    n_hp = n_s * n_v * n_w
    stack[:n_hp, idx] = res["h_p"].reshape(n_hp, -1)
    if idx.size:
        stack[n_hp: n_hp + n_s, idx] = res["pm_g"].reshape(n_s, n_v * n_w, -1).min(axis=1)
    stack[n_hp + n_s: n_hp + n_s + n_w, idx] = res["mechanism"]
    stack[-2, idx] = res["tan_grade"]
    stack[-1, idx] = res["tan_cross"]
    return stack.reshape(n_bands, tile.nr, tile.nc), int(idx.size), int(cells["footprint_fallback"])


def _absolute_paths(inputs: PotentialInputs) -> PotentialInputs:
    """A copy of *inputs* with every raster path made absolute."""
    from dataclasses import replace

    return replace(inputs, operating=inputs.operating.resolve(), surface=inputs.surface.resolve(),
                   mpd=inputs.mpd.resolve(),
                   wft_classes=[replace(w, path=None if w.path is None else w.path.resolve())
                                for w in inputs.wft_classes])


def stage_cache_mb(*paths, tiles_in_flight: int = 4) -> int:
    """GDAL block cache (MiB) for a per-cell stage reading *paths* tile by tile.

    Enough for *tiles_in_flight* tasks each holding one decoded block of every band of
    the widest of *paths* (a pixel-interleaved block of potential.tif's ~100 bands is
    25-30 MiB), at least 64 MiB and at most 1 GiB (a striped file written before the tiled
    layout has strips of the whole width). GDAL's default (5 % of the RAM, 1.2 GB here) would keep
    every block read, so a long corridor's stage would grow to it.
    """
    need = 0
    for path in paths:
        with open_raster(path) as src:
            bh, bw = src.block_shapes[0]
            need = max(need, bh * bw * src.count * np.dtype(src.dtypes[0]).itemsize)
    return min(1024, max(64, int(math.ceil(tiles_in_flight * need / 2 ** 20))))


#: default tile width (columns) of the per-cell stages: tiles off the road are skipped
DEFAULT_TILE_COLS = 512


def potential_raster(out_path: str | Path, inputs: PotentialInputs, *, block_rows: int = 256,
                     workers: int = 1, tile_cols: int = DEFAULT_TILE_COLS, scheduler=None,
                     min_tile_cells: int = 0) -> dict:
    """Write ``potential.tif``: H_P per scenario × vehicle × WFT class, min PM, grade, cross-slope.

    Bands (contract ``io.contracts.POTENTIAL``, :func:`potential_band_names`):
    ``hp__<scenario>__<vehicle>__<wft class>`` (WFT classes ``dry`` and each
    rain class; H_P averaged over the operating-speed spread), ``min_pm_g__<scenario>``
    (minimum PM over vehicles and WFT classes, at the mean speed),
    ``mechanism__<wft class>`` (0 dry, 1 wet grip, 2 film, DESIGN §5; the dry class is
    always 0), ``grade`` (tan θs) and ``cross_slope`` (tan θb), both from the vehicle
    footprint's plane. Metadata tag ``hydrorisk_potential`` holds the lists of
    scenarios, vehicles and WFT classes, the mechanism codes, the footprint and the
    speed spread.

    The grid is cut into row blocks of *block_rows* rows and tiles of *tile_cols*
    columns (0 = full width), each tile bounded to ~2²⁶ output values
    (:func:`~hydrorisk_gis.ops.blocks.stage_tiles`); tiles without a travel-lane cell
    (no finite ``speed_kmh``) are skipped, and the tiles are written block by block
    (:class:`~hydrorisk_gis.ops.blocks.BlockWriter`).
    *scheduler* (:class:`hydrorisk_gis.ops.blocks.Scheduler`, default threads with
    *workers* threads) runs the tiles; the file is the same byte for byte whatever
    the scheduler, *workers* and *tile_cols*. *min_tile_cells* widens the tiles of
    short row blocks to at least that many cells (:func:`hydrorisk_gis.ops.blocks.tile_columns`;
    the command passes :data:`~hydrorisk_gis.ops.blocks.MIN_TILE_CELLS`).
    """
    from hydrorisk_gis.kernels.operating import speed_quadrature
    from hydrorisk_gis.ops.blocks import BlockWriter, Scheduler, TileRunner, occupied, run_tiles, stage_tiles

    t0 = time.perf_counter()
    grid = check_inputs(inputs)
    vehicles = [v["name"] for v in inputs.fleet["classes"]]
    classes = [w.name for w in inputs.wft_classes]
    names = potential_band_names([s.name for s in inputs.scenarios], vehicles, classes)
    offsets, weights = speed_quadrature(inputs.speed_sd_kmh, nodes=int(inputs.speed_quantiles))
    meta = {"scenarios": [{"name": s.name, "a_brk_g": s.a_brk_g} for s in inputs.scenarios],
            "vehicles": vehicles, "wft_classes": classes, "vp_model": inputs.vp_model,
            "vp_models": {v["name"]: v.get("vp_model") or inputs.vp_model for v in inputs.fleet["classes"]},
            "mechanisms": list(MECHANISMS), "wet_grip_max_mm": _wet_grip_max_mm(inputs),
            "peak_slip_ratio": _peak_slip_ratio(inputs),
            "footprint": {"length_m": inputs.footprint_length_m, "width_m": inputs.footprint_width_m,
                          "on": footprint_on(inputs)},
            "speed_spread": {"sd_kmh": inputs.speed_sd_kmh, "nodes": int(inputs.speed_quantiles),
                             "offsets_kmh": offsets.tolist(), "weights": weights.tolist()}}
    n_cells = 0
    n_fallback = 0
    # a tile holds at most ~2**26 output values (256 MiB of float32) however wide the grid is
    blocks = stage_tiles(grid.height, grid.width, block_rows=block_rows, tile_cols=tile_cols,
                         values_per_cell=len(names), max_values=1 << 26, min_cells=min_tile_cells)
    keep = occupied(inputs.operating, "speed_kmh", [t for row in blocks for t in row])
    # absolute paths in the tasks: a worker of a remote scheduler need not share this process's folder
    # (the files must be on a file system it sees); the tag keeps the paths as given
    task = partial(potential_tile, _absolute_paths(inputs), grid, len(names))
    paths = [inputs.operating, inputs.surface, inputs.mpd] + [w.path for w in inputs.wft_classes if w.path is not None]
    with atomic_output(out_path) as tmp, gdal_cache(stage_cache_mb(*paths, tiles_in_flight=2 * max(1, int(workers)) + 1)):
        with rasterio.open(tmp, "w", **stage_profile(grid, len(names), fast=True)) as dst:
            for i, name in enumerate(names, start=1):
                dst.set_band_description(i, name)
            dst.update_tags(hydrorisk_potential=json.dumps(meta), hydrorisk_potential_inputs=inputs.to_json())
            out = BlockWriter(dst, dtype=np.float32)
            with TileRunner(scheduler or Scheduler(workers=workers)) as runner:
                for tile, res in run_tiles(task, blocks, runner=runner, label="potential", keep=keep):
                    if res is not None:
                        n_cells += res[1]
                        n_fallback += res[2]
                    out.put(tile, None if res is None else res[0])
            out.close()
    if n_fallback:
        log.warning("potential: %d of %d cells had less than half their footprint on the surface (edges, holes); "
                    "their grade and cross-slope are the cell's own gradient", n_fallback, n_cells)
    return {"cells": n_cells, "bands": len(names), "footprint_fallback_cells": n_fallback,
            "wall_s": time.perf_counter() - t0, **meta}


def read_potential_inputs(potential: str | Path) -> PotentialInputs:
    """The :class:`PotentialInputs` stored in a potential.tif."""
    with open_raster(potential, what="potential raster") as src:
        text = src.tags().get("hydrorisk_potential_inputs")
    if not text:
        raise DataFileError(f"'{potential}' was not written by `hydrorisk potential` (no input record); rerun it")
    return PotentialInputs.from_json(text)

