"""Performance margin, hydroplaning potential and risk over the cells of a region.

For every pavement cell, vehicle/tire class v (the fleet) and WFT class w (dry plus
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
  (``kernels.friction_mechanism``, DESIGN §5), so H_R splits into three parts;
- grade tan θs and cross-slope tan θb from the least-squares plane over the vehicle
  footprint (wheelbase × track, ``kernels.footprint_slopes``; DESIGN §5 "Operating
  geometry") and the travel direction (``kernels.grade_and_cross_slope``, DESIGN §3);
- A_y = V²|κ|/g (``kernels.lateral_acceleration_g``); A_brk from the scenario;
- PM (Eq. 5, ``kernels.performance_margin``) and H_P (Eq. 8,
  ``kernels.hydroplaning_potential``) with α, β of the class;
- H_R = Σ_v Σ_w H_P·P(V)·P(W|S) (Eq. 14, ``kernels.hydroplaning_risk``), and its
  dry, wet-grip and film parts (:func:`risk_by_mechanism`), which add up to it.

Cells are processed in row blocks so memory is bounded by the block size, not the
region. :func:`potential_raster` writes the H_P stack (``work/potential.tif``);
:func:`risk_raster` combines it with P(V) and P(W|S) into ``work/risk.tif`` and a
JSON (``work/risk.json``) with the worst cells' envelope inputs (seed Fig. 5) and the
fleet's α, β (seed Fig. 2).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rasterio
from rasterio.windows import Window

from hydrorisk_gis.errors import ConfigError, DataFileError, GridMismatchError, InvalidArgumentError
from hydrorisk_gis.io.atomic import atomic_output, write_json
from hydrorisk_gis.io.rasters import (GridSpec, gtiff_profile, open_raster, read_grid_spec, require_projected_metres,
                                      require_same_grid)
from hydrorisk_gis.kernels.friction import MECHANISMS, PEAK_SLIP_RATIO, WET_GRIP_MAX_MM
from hydrorisk_gis.kernels.sums import ExactSum

log = logging.getLogger(__name__)

OPERATING_BANDS = ("heading_x", "heading_y", "curvature_1_m", "speed_kmh", "surface_code")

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


def _read_rows(path: Path, r0: int, nr: int, band: int | str = 1) -> np.ndarray:
    with open_raster(path) as src:
        b = _band_index(src, band, path) if isinstance(band, str) else band
        return src.read(b, window=Window(0, r0, src.width, nr), masked=True).astype(np.float64).filled(np.nan)


def _cell_gradient(z: np.ndarray, first: int, nr: int, grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """∂z/∂x (east) and ∂z/∂y (north) of one cell, on rows first..first+nr of the block *z*.

    Central differences where both neighbours exist, one-sided where one is missing
    (edges, nodata). The spacing and sign of each axis come from the grid's transform:
    ∂z/∂east = (∂z/∂col) / a and ∂z/∂north = (∂z/∂row) / e, so a north-up raster
    (e = −Δy < 0, rows run north to south) gives ∂z/∂north = −∂z/∂row / Δy, and a
    south-up or non-square grid is handled too (DESIGN §3 signs).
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
    s = slice(first, first + nr)
    return dz_dcol[s] / t.a, dz_drow[s] / t.e


def footprint_on(inputs: PotentialInputs) -> bool:
    """Whether grade and cross-slope come from the vehicle footprint (else from one cell)."""
    return inputs.footprint_length_m > 0 and inputs.footprint_width_m > 0


def _halo_rows(inputs: PotentialInputs, grid: GridSpec) -> int:
    """Rows to read above and below a block: half the footprint diagonal, plus one for the interpolation."""
    if not footprint_on(inputs):
        return 1
    reach_m = 0.5 * math.hypot(inputs.footprint_length_m, inputs.footprint_width_m)
    return int(math.ceil(reach_m / abs(grid.transform.e))) + 1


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


def load_block(inputs: PotentialInputs, grid: GridSpec, r0: int, nr: int) -> dict:
    """Read rows r0..r0+nr of every input; return flat arrays of the valid cells.

    The surface is read with a halo of half the footprint's diagonal so that the
    footprint plane of every cell of the block sees its whole footprint.

    Returns
    -------
    dict
        ``index`` (flat indices into the block), ``rows``, ``cols`` and per-cell
        ``heading_x``, ``heading_y``, ``curvature_1_m``, ``speed_kmh``,
        ``surface_code``, ``dz_dx``, ``dz_dy`` (the footprint plane's gradient, or
        the cell's own where the footprint has too little surface), ``mpd_mm``,
        ``wft_mm`` (W, N); ``footprint_fallback`` counts the cells that fell back.
    """
    op = {}
    with open_raster(inputs.operating, what="operating raster") as src:
        for name in OPERATING_BANDS:
            b = _band_index(src, name, inputs.operating)
            op[name] = src.read(b, window=Window(0, r0, src.width, nr), masked=True).astype(np.float64).filled(np.nan)
    halo = _halo_rows(inputs, grid)
    top, bottom = max(r0 - halo, 0), min(r0 + nr + halo, grid.height)
    z = _read_rows(inputs.surface, top, bottom - top)
    dz_dx, dz_dy = _cell_gradient(z, r0 - top, nr, grid)
    mpd = _read_rows(inputs.mpd, r0, nr)
    wft = []
    for wc in inputs.wft_classes:
        wft.append(np.zeros((nr, grid.width)) if wc.path is None else _read_rows(wc.path, r0, nr, 1))
    wft = np.stack(wft)
    valid = (np.isfinite(op["speed_kmh"]) & (op["speed_kmh"] >= 0) & np.isfinite(op["heading_x"])
             & np.isfinite(op["heading_y"]) & np.isfinite(op["curvature_1_m"]) & np.isfinite(op["surface_code"])
             & np.isfinite(dz_dx) & np.isfinite(dz_dy) & np.isfinite(mpd) & np.all(np.isfinite(wft), axis=0))
    idx = np.flatnonzero(valid)
    out = {name: op[name].ravel()[idx] for name in OPERATING_BANDS}
    gx, gy = dz_dx.ravel()[idx], dz_dy.ravel()[idx]
    fallback = 0
    if footprint_on(inputs) and idx.size:
        fx, fy = _footprint_gradient(z, idx // grid.width + (r0 - top), idx % grid.width, out["heading_x"],
                                     out["heading_y"], inputs, grid)
        fit = np.isfinite(fx) & np.isfinite(fy)
        fallback = int(idx.size - fit.sum())
        gx, gy = np.where(fit, fx, gx), np.where(fit, fy, gy)
    out.update(index=idx, rows=idx // grid.width + r0, cols=idx % grid.width, dz_dx=gx, dz_dy=gy,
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
            v_p = np.asarray(k.hydroplaning_speed(wft, model=vp_model, txd_mm=txd, **tire), dtype=float)
            v_p = np.broadcast_to(v_p, (n,))
            h_p = np.zeros((n_s, n))
            pm_centre = np.empty((n_s, n))
            hp_centre = np.empty((n_s, n))
            for j, (offset, weight) in enumerate(zip(offsets_kmh, weights)):
                speed = np.maximum(mean_speed + offset, 0.0)
                if table is not None:
                    mu_x, mu_y = (np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in table.evaluate(speed, wft))
                else:
                    # in a rain class, WFT 0 is wet pavement whose water stays in the texture: wet grip, not mu_dry
                    mu = np.asarray(k.effective_friction(speed, wft, f60=f60, mpd_mm=mpd, mu_dry=mu_dry, v_p_kmh=v_p,
                                                         surface_wet=wc.path is not None, **friction_options),
                                    dtype=float)
                    mu_x, mu_y = veh["eta_x"] * mu, veh["eta_y"] * mu
                a_y = np.asarray(k.lateral_acceleration_g(speed, cells["curvature_1_m"]), dtype=float)
                is_centre = j == centre
                for i_s, sc in enumerate(inputs.scenarios):
                    pm = np.asarray(k.performance_margin(sc.a_brk_g, a_y, mu_x=mu_x, mu_y=mu_y, tan_grade=tan_grade,
                                                         tan_cross=tan_cross), dtype=float)
                    hp = np.asarray(k.hydroplaning_potential(pm, alpha=veh["alpha"], beta=veh["beta"]), dtype=float)
                    if weight:
                        h_p[i_s] += weight * hp
                    if is_centre:
                        pm_centre[i_s], hp_centre[i_s] = pm, hp
                    if pm_nodes:
                        out["pm_nodes_g"][i_s, iv, iw, j] = pm
                if is_centre and detail:
                    out["mu_x"][iv, iw], out["mu_y"][iv, iw] = mu_x, mu_y
                    out["a_y_g"][iv, iw] = np.broadcast_to(a_y, (n,))
            out["h_p"][:, iv, iw] = np.minimum(h_p, 1.0)  # the weights sum to 1 within an ulp
            out["pm_g"][:, iv, iw] = pm_centre
            if detail:
                out["h_p_mean_speed"][:, iv, iw] = hp_centre
                out["speed_kmh"][iv, iw], out["v_p_kmh"][iv, iw] = mean_speed, v_p
    return out


# --- potential.tif ------------------------------------------------------------------------

def hp_band(scenario: str, vehicle: str, wft_class: str) -> str:
    """Band name of H_P for one scenario, vehicle class and WFT class in potential.tif."""
    return f"hp__{scenario}__{vehicle}__{wft_class}"


def mechanism_band(wft_class: str) -> str:
    """Band name of the friction mechanism (0 dry, 1 wet grip, 2 film) of a WFT class in potential.tif."""
    return f"mechanism__{wft_class}"


def _profile(grid: GridSpec, count: int, *, fast: bool = False) -> dict:
    profile = gtiff_profile(grid, count, dtype="float32", nodata=np.nan)
    if fast:  # work file with many bands: ZSTD level 1 writes ~2.5x faster than deflate at the same size
        profile.update(compress="zstd", zstd_level=1)
        # strips of STRIP_ROWS rows: the row blocks below write and read whole strips, so GDAL never
        # re-reads and recompresses a half-written 256-row tile row of a very wide grid
        profile.update(tiled=False, blockysize=STRIP_ROWS)
        profile.pop("blockxsize", None)
    return profile


#: rows per strip of potential.tif; every row block is a multiple of it
STRIP_ROWS = 16


def _rows_per_block(requested: int, values_per_row: int, budget: int) -> int:
    """Rows per block: at most *requested*, about *budget* values, a multiple of STRIP_ROWS."""
    rows = min(requested, budget // max(1, values_per_row))
    return max(STRIP_ROWS, rows // STRIP_ROWS * STRIP_ROWS)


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


def _ordered_blocks(func, starts, workers: int):
    """Yield func(r0) in order, computing up to 2·workers blocks ahead in threads."""
    if workers <= 1:
        for r0 in starts:
            yield func(r0)
        return
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending = deque()
        for r0 in starts:
            pending.append(pool.submit(func, r0))
            if len(pending) >= 2 * workers:
                yield pending.popleft().result()
        while pending:
            yield pending.popleft().result()


def potential_raster(out_path: str | Path, inputs: PotentialInputs, *, block_rows: int = 256,
                     workers: int = 1) -> dict:
    """Write ``potential.tif``: H_P per scenario × vehicle × WFT class, min PM, grade, cross-slope.

    Bands: ``hp__<scenario>__<vehicle>__<wft class>`` (WFT classes ``dry`` and each
    rain class; H_P averaged over the operating-speed spread), ``min_pm_g__<scenario>``
    (minimum PM over vehicles and WFT classes, at the mean speed),
    ``mechanism__<wft class>`` (0 dry, 1 wet grip, 2 film, DESIGN §5; the dry class is
    always 0), ``grade`` (tan θs) and ``cross_slope`` (tan θb), both from the vehicle
    footprint's plane. Metadata tag ``hydrorisk_potential`` holds the lists of
    scenarios, vehicles and WFT classes, the mechanism codes, the footprint and the
    speed spread.
    """
    from hydrorisk_gis.kernels.operating import speed_quadrature

    t0 = time.perf_counter()
    grid = check_inputs(inputs)
    vehicles = [v["name"] for v in inputs.fleet["classes"]]
    classes = [w.name for w in inputs.wft_classes]
    names = [hp_band(s.name, v, w) for s in inputs.scenarios for v in vehicles for w in classes]
    names += [f"min_pm_g__{s.name}" for s in inputs.scenarios] + [mechanism_band(w) for w in classes]
    names += ["grade", "cross_slope"]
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
    # bound the output buffer to ~2**26 values (256 MiB of float32) however wide the grid is
    block_rows = _rows_per_block(block_rows, len(names) * grid.width, 1 << 26)
    with atomic_output(out_path) as tmp:
        with rasterio.open(tmp, "w", **_profile(grid, len(names), fast=True)) as dst:
            for i, name in enumerate(names, start=1):
                dst.set_band_description(i, name)
            buffer = np.empty((len(names), min(block_rows, grid.height) * grid.width), dtype=np.float32)
            dst.update_tags(hydrorisk_potential=json.dumps(meta), hydrorisk_potential_inputs=inputs.to_json())

            def compute(r0):
                nr = min(block_rows, grid.height - r0)
                cells = load_block(inputs, grid, r0, nr)
                return r0, nr, cells, evaluate_cells(cells, inputs)

            for r0, nr, cells, res in _ordered_blocks(compute, range(0, grid.height, block_rows), workers):
                n_cells += cells["index"].size
                n_fallback += cells["footprint_fallback"]
                stack = buffer[:, : nr * grid.width]  # reused: no fresh pages per block
                stack.fill(np.nan)
                idx = cells["index"]
                n_s, n_v, n_w = len(inputs.scenarios), len(vehicles), len(classes)
                n_hp = n_s * n_v * n_w
                stack[:n_hp, idx] = res["h_p"].reshape(n_hp, -1)
                if idx.size:
                    stack[n_hp: n_hp + n_s, idx] = res["pm_g"].reshape(n_s, n_v * n_w, -1).min(axis=1)
                stack[n_hp + n_s: n_hp + n_s + n_w, idx] = res["mechanism"]
                stack[-2, idx] = res["tan_grade"]
                stack[-1, idx] = res["tan_cross"]
                dst.write(stack.reshape(len(names), nr, grid.width), window=Window(0, r0, grid.width, nr))
                log.info("potential: rows %d-%d of %d (%d pavement cells)", r0, r0 + nr, grid.height, idx.size)
    if n_fallback:
        log.warning("potential: %d of %d cells had less than half their footprint on the surface (edges, holes); "
                    "their grade and cross-slope are the cell's own gradient", n_fallback, n_cells)
    return {"cells": n_cells, "bands": len(names), "footprint_fallback_cells": n_fallback,
            "wall_s": time.perf_counter() - t0, **meta}


# --- risk.tif -----------------------------------------------------------------------------

def read_potential_inputs(potential: str | Path) -> PotentialInputs:
    """The :class:`PotentialInputs` stored in a potential.tif."""
    with open_raster(potential, what="potential raster") as src:
        text = src.tags().get("hydrorisk_potential_inputs")
    if not text:
        raise DataFileError(f"'{potential}' was not written by `hydrorisk potential` (no input record); rerun it")
    return PotentialInputs.from_json(text)


def risk_by_mechanism(h_p, p_vehicle, p_wft, mechanism) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 14 and its split into the three friction mechanisms (DESIGN §5).

    H_R = Σ_V Σ_W H_P·P(V)·P(W|S) (seed Eq. 14, ``kernels.hydroplaning_risk``, which
    checks the probabilities); part m is the same sum over the WFT classes whose
    mechanism in that cell is m (0 dry, 1 wet grip, 2 film). The mechanisms partition
    the WFT classes of each cell, so the three parts add up to H_R.

    Parameters
    ----------
    h_p : ndarray, shape (V, W, N)
    p_vehicle : ndarray, shape (V,)
    p_wft : ndarray, shape (W, N)
    mechanism : ndarray of int, shape (W, N)
        Codes 0, 1, 2 per WFT class and cell.

    Returns
    -------
    total : ndarray, shape (N,)
    parts : ndarray, shape (3, N)
        Dry, wet-grip and film parts of H_R.
    """
    from hydrorisk_gis import kernels as k

    h_p = np.asarray(h_p, dtype=float)
    mechanism = np.asarray(mechanism)
    total = np.asarray(k.hydroplaning_risk(h_p, p_vehicle, p_wft), dtype=float)
    by_class = np.einsum("vwn,v->wn", h_p, np.asarray(p_vehicle, dtype=float)) * np.asarray(p_wft, dtype=float)
    parts = np.stack([np.where(mechanism == m, by_class, 0.0).sum(axis=0) for m in range(len(MECHANISMS))])
    return total, parts


def risk_band_names(scenarios: list[str]) -> list[str]:
    """The bands of risk.tif, in order (the agreed names of issue 8)."""
    return (["hydroplaning_risk"] + [f"hydroplaning_risk_{m}" for m in MECHANISMS]
            + [f"hydroplaning_risk_{s}" for s in scenarios] + [f"hydroplaning_risk_film_{s}" for s in scenarios]
            + ["min_pm_g", "dominant_rain_class", "dominant_vehicle_class", "dominant_mechanism", "grade",
               "cross_slope"])


RANK_WORST_BY = ("film", "total")


def risk_raster(out_path: str | Path, json_path: str | Path, *, potential: str | Path, rain_classes: str | Path,
                inputs: PotentialInputs | None = None, primary: str | None = None, worst_cells: int = 5,
                block_rows: int = 256, worst_json_path: str | Path | None = None,
                rank_worst_by: str = "film") -> dict:
    """Write ``risk.tif`` (Eq. 14 per scenario, split into mechanisms) and ``risk.json``.

    Bands (:func:`risk_band_names`): ``hydroplaning_risk`` (total, primary scenario);
    ``hydroplaning_risk_dry``, ``hydroplaning_risk_wet_grip``,
    ``hydroplaning_risk_film`` (its three parts, which add up to it);
    ``hydroplaning_risk_<scenario>`` and ``hydroplaning_risk_film_<scenario>`` for
    each scenario; ``min_pm_g`` (primary); ``dominant_rain_class`` (index into the WFT
    classes, 0 = dry); ``dominant_vehicle_class`` (index into the fleet);
    ``dominant_mechanism`` (0 dry, 1 wet grip, 2 film: the largest part); ``grade``,
    ``cross_slope``. The JSON lists the classes, fleet α/β, per scenario ``mean``,
    ``max``, ``mean_dry``, ``mean_wet_grip``, ``mean_film``, ``max_film`` and, for the
    worst cells (ranked by the film part of the primary scenario, or by the total with
    ``rank_worst_by="total"``), every input of the envelope (seed Fig. 5).
    *worst_json_path* also writes the worst cells in the form the report's PE/PM figure
    reads (``{"scenario", "cells": [{"vehicle_class", "alpha", "beta",
    "required_a_brk_g", "required_a_y_g", "envelopes": [...]}]}``).
    """
    t0 = time.perf_counter()
    if rank_worst_by not in RANK_WORST_BY:
        raise InvalidArgumentError(f"rank_worst_by must be one of {RANK_WORST_BY}, got {rank_worst_by!r}")
    potential, rain_classes = Path(potential), Path(rain_classes)
    if inputs is None:
        inputs = read_potential_inputs(potential)
    grid = read_grid_spec(potential, what="potential raster")
    require_same_grid(grid, read_grid_spec(rain_classes, what="rain-class raster"), name_a=f"potential '{potential}'",
                      name_b=f"rain-class raster '{rain_classes}'")
    with open_raster(potential) as src:
        meta = json.loads(src.tags().get("hydrorisk_potential", "null") or "null")
        pnames = [d or "" for d in src.descriptions]
    if meta is None:
        raise DataFileError(f"'{potential}' has no hydrorisk_potential metadata; rerun `hydrorisk potential`")
    vehicles = [v["name"] for v in inputs.fleet["classes"]]
    if vehicles != meta["vehicles"]:
        raise GridMismatchError(f"fleet classes {vehicles} differ from those of '{potential}' ({meta['vehicles']}); "
                                "rerun `hydrorisk potential` with this fleet")
    classes = meta["wft_classes"]
    missing = [mechanism_band(c) for c in classes if mechanism_band(c) not in pnames]
    if missing:
        raise DataFileError(f"'{potential}' has no friction-mechanism band(s) {missing} (written before the "
                            "dry / wet-grip / film split); rerun `hydrorisk potential`")
    scenarios = [s["name"] for s in meta["scenarios"]]
    primary = primary or scenarios[0]
    if primary not in scenarios:
        raise ConfigError(f"primary scenario '{primary}' is not one of {scenarios}")
    with open_raster(rain_classes) as src:
        rnames = [d or "" for d in src.descriptions]
    p_bands = [f"p_{c}" for c in classes]
    missing = [b for b in p_bands if b not in rnames]
    if missing:
        raise GridMismatchError(f"rain-class raster '{rain_classes}' lacks band(s) {missing} for WFT classes {classes}; "
                                "make rain.classes and the WFT solves agree")
    p_vehicle = np.array([v["share"] for v in inputs.fleet["classes"]])
    out_names = risk_band_names(scenarios)
    band = {name: i for i, name in enumerate(out_names)}
    n_s, n_v, n_w = len(scenarios), len(vehicles), len(classes)
    # blocks of at most ~8 M H_P values (64 MB as float64) whatever the grid's width
    block_rows = _rows_per_block(block_rows, n_s * n_v * n_w * grid.width, 1 << 23)
    i_primary = scenarios.index(primary)
    best: list[dict] = []  # the worst cells so far
    # exact sums: the means in risk.json do not follow --block-rows (kernels.sums)
    stats = {s: {"sum": ExactSum(), "max": 0.0, "sum_parts": [ExactSum() for _ in MECHANISMS], "max_film": 0.0}
             for s in scenarios}
    n_cells = 0
    with atomic_output(out_path) as tmp:
        with rasterio.open(tmp, "w", **_profile(grid, len(out_names))) as dst:
            for i, name in enumerate(out_names, start=1):
                dst.set_band_description(i, name)
            dst.update_tags(dominant_rain_class=json.dumps(dict(enumerate(classes))),
                            dominant_vehicle_class=json.dumps(dict(enumerate(vehicles))),
                            dominant_mechanism=json.dumps(dict(enumerate(MECHANISMS))), primary_scenario=primary)
            with rasterio.open(potential) as psrc, rasterio.open(rain_classes) as rsrc:
                for r0 in range(0, grid.height, block_rows):
                    nr = min(block_rows, grid.height - r0)
                    win = Window(0, r0, grid.width, nr)
                    hp = np.stack([psrc.read(pnames.index(hp_band(s, v, w)) + 1, window=win)
                                   for s in scenarios for v in vehicles for w in classes]).astype(np.float64)
                    hp = hp.reshape(n_s, n_v, n_w, -1)
                    mech = np.stack([psrc.read(pnames.index(mechanism_band(w)) + 1, window=win)
                                     for w in classes]).astype(np.float64).reshape(n_w, -1)
                    pw = np.stack([rsrc.read(rnames.index(b) + 1, window=win) for b in p_bands]).astype(np.float64)
                    pw = pw.reshape(n_w, -1)
                    valid = (np.all(np.isfinite(hp.reshape(-1, hp.shape[-1])), axis=0) & np.all(np.isfinite(pw), axis=0)
                             & np.all(np.isin(mech, (0, 1, 2)), axis=0))
                    idx = np.flatnonzero(valid)
                    block = np.full((len(out_names), nr * grid.width), np.nan, dtype=np.float32)
                    if idx.size:
                        pw_v = pw[:, idx]
                        sums = pw_v.sum(axis=0)
                        if np.any(np.abs(sums - 1) > 1e-6):
                            j = int(np.argmax(np.abs(sums - 1)))
                            raise DataFileError(
                                f"'{rain_classes}': the class probabilities at row {r0 + idx[j] // grid.width}, column "
                                f"{idx[j] % grid.width} sum to {sums[j]:.6f}, not 1 — the rain-class raster does not "
                                "cover exactly the WFT classes (dry + rain classes); rerun rain-classes")
                        pw_v = pw_v / sums  # remove float32 round-off so Eq. 14's check is exact
                        mech_v = mech[:, idx].astype(np.int8)
                        parts_primary = None
                        for i_s, s in enumerate(scenarios):
                            h_r, parts = risk_by_mechanism(hp[i_s][:, :, idx], p_vehicle, pw_v, mech_v)
                            block[band[f"hydroplaning_risk_{s}"], idx] = h_r
                            block[band[f"hydroplaning_risk_film_{s}"], idx] = parts[2]
                            st = stats[s]
                            st["sum"].add(h_r)
                            st["max"] = max(st["max"], float(h_r.max()))
                            for i_m, part_sum in enumerate(st["sum_parts"]):
                                part_sum.add(parts[i_m])
                            st["max_film"] = max(st["max_film"], float(parts[2].max()))
                            if i_s == i_primary:
                                total_primary, parts_primary = h_r, parts
                        contrib = hp[i_primary][:, :, idx] * p_vehicle[:, None, None] * pw_v[None]
                        block[band["hydroplaning_risk"], idx] = total_primary
                        for m, name in enumerate(MECHANISMS):
                            block[band[f"hydroplaning_risk_{name}"], idx] = parts_primary[m]
                        dominant_mech = np.argmax(parts_primary, axis=0)
                        block[band["dominant_mechanism"], idx] = dominant_mech
                        dominant_w = np.argmax(contrib.sum(axis=0), axis=0)
                        dominant_v = np.argmax(contrib.sum(axis=1), axis=0)
                        block[band["dominant_rain_class"], idx] = dominant_w
                        block[band["dominant_vehicle_class"], idx] = dominant_v
                        for name, source in (("min_pm_g", f"min_pm_g__{primary}"), ("grade", "grade"),
                                             ("cross_slope", "cross_slope")):
                            block[band[name], idx] = psrc.read(pnames.index(source) + 1, window=win).ravel()[idx]
                        n_cells += idx.size
                        key = parts_primary[2] if rank_worst_by == "film" else total_primary
                        order = np.lexsort((-total_primary, -key))[:worst_cells]
                        best.extend({"key": float(key[j]), "row": r0 + int(idx[j] // grid.width),
                                     "col": int(idx[j] % grid.width), "total": float(total_primary[j]),
                                     "parts": [float(v) for v in parts_primary[:, j]],
                                     "dominant_mechanism": int(dominant_mech[j]),
                                     "dominant_vehicle": int(dominant_v[j]),
                                     "dominant_wft": int(dominant_w[j])} for j in order)
                        best = sorted(best, key=lambda c: (-c["key"], -c["total"], c["row"], c["col"]))[:worst_cells]
                    dst.write(block.reshape(len(out_names), nr, grid.width), window=win)
                    log.info("risk: rows %d-%d of %d", r0, r0 + nr, grid.height)
        if n_cells == 0:
            raise DataFileError("no pavement cell has both potentials and rain-class probabilities; check the inputs")
    summary = {
        "primary_scenario": primary,
        "scenarios": meta["scenarios"],
        "wft_classes": classes,
        "mechanisms": list(MECHANISMS),
        "vehicle_classes": [{"name": v["name"], "share": v["share"], "alpha": v["alpha"], "beta": v["beta"],
                             "tire_pressure_kpa": v["tire_pressure_kpa"], "tread_depth_mm": v["tread_depth_mm"],
                             "vp_model": v.get("vp_model") or meta.get("vp_model")}
                            for v in inputs.fleet["classes"]],
        "vp_model": meta.get("vp_model"),
        "wet_grip_max_mm": meta.get("wet_grip_max_mm"),
        "footprint": meta.get("footprint"),
        "speed_spread": meta.get("speed_spread"),
        "cells": n_cells,
        "hydroplaning_risk": {s: {"mean": st["sum"].value / n_cells, "max": st["max"],
                                  **{f"mean_{m}": st["sum_parts"][i].value / n_cells
                                     for i, m in enumerate(MECHANISMS)},
                                  "max_film": st["max_film"]} for s, st in stats.items()},
        "bands": out_names,
        "rank_worst_by": rank_worst_by,
        "worst_cells": worst_cell_details(best, inputs, grid, classes),
        "wall_s": time.perf_counter() - t0,
    }
    write_json(json_path, summary)
    if worst_json_path is not None:
        write_json(worst_json_path, figure_worst_cells(summary, inputs))
    return summary


def figure_worst_cells(summary: dict, inputs: PotentialInputs) -> dict:
    """The worst cells for the PE/PM figure: the dominant vehicle's envelope per WFT class."""
    primary = summary["primary_scenario"]
    a_brk = next(s["a_brk_g"] for s in summary["scenarios"] if s["name"] == primary)
    vehicles = {v["name"]: v for v in inputs.fleet["classes"]}
    cells = []
    for rank, cell in enumerate(summary["worst_cells"], start=1):
        veh = cell["dominant_vehicle_class"]
        envelopes = []
        for c in cell["classes"]:
            if c["vehicle"] != veh:
                continue
            sc = next(s for s in c["scenarios"] if s["name"] == primary)
            envelopes.append({"rain_class": c["wft_class"], "wft_mm": c["wft_mm"], "speed_kmh": c["speed_kmh"],
                              "mechanism": c["mechanism"],
                              "semi_axis_brk_g": c["mu_x"] + cell["tan_grade"],
                              "semi_axis_y_g": c["mu_y"] + cell["tan_cross"],
                              "mu_x": c["mu_x"], "mu_y": c["mu_y"], "required_a_y_g": c["a_y_g"],
                              "pm_g": sc["pm_g"], "h_p": sc["h_p"], "h_p_mean_speed": sc["h_p_mean_speed"]})
        dominant = next((e for e in envelopes if e["rain_class"] == cell["dominant_rain_class"]), envelopes[-1])
        cells.append({"rank": rank, "x": cell["x"], "y": cell["y"], "row": cell["row"], "col": cell["col"],
                      "hydroplaning_risk": cell["hydroplaning_risk"],
                      "hydroplaning_risk_film": cell["hydroplaning_risk_film"],
                      "dominant_mechanism": cell["dominant_mechanism"], "vehicle_class": veh,
                      "alpha": vehicles[veh]["alpha"], "beta": vehicles[veh]["beta"],
                      "tan_grade": cell["tan_grade"], "tan_cross": cell["tan_cross"],
                      "required_a_brk_g": a_brk, "required_a_y_g": dominant["required_a_y_g"],
                      "dominant_rain_class": cell["dominant_rain_class"], "envelopes": envelopes})
    return {"scenario": primary, "ranked_by": summary.get("rank_worst_by", "film"), "cells": cells}


def worst_cell_details(best: list[dict], inputs: PotentialInputs, grid: GridSpec,
                       classes: list[str]) -> list[dict]:
    """Envelope inputs at the worst cells (recomputed with :func:`evaluate_cells`)."""
    out = []
    for cand in best:
        row, col = cand["row"], cand["col"]
        cells = load_block(inputs, grid, row, 1)
        j = np.flatnonzero(cells["cols"] == col)
        if j.size == 0:
            continue
        one = {key: (val[..., j] if isinstance(val, np.ndarray) else val) for key, val in cells.items()}
        res = evaluate_cells(one, inputs, detail=True)
        x, y = grid.transform @ (col + 0.5, row + 0.5)
        cell = {"row": row, "col": col, "x": x, "y": y, "hydroplaning_risk": cand["total"],
                **{f"hydroplaning_risk_{m}": cand["parts"][i] for i, m in enumerate(MECHANISMS)},
                "dominant_mechanism": MECHANISMS[cand["dominant_mechanism"]],
                "speed_kmh": float(one["speed_kmh"][0]), "curvature_1_m": float(one["curvature_1_m"][0]),
                "tan_grade": float(res["tan_grade"][0]), "tan_cross": float(res["tan_cross"][0]),
                "mpd_mm": float(one["mpd_mm"][0]),
                "dominant_vehicle_class": inputs.fleet["classes"][cand["dominant_vehicle"]]["name"],
                "dominant_rain_class": classes[cand["dominant_wft"]], "classes": []}
        for iv, veh in enumerate(inputs.fleet["classes"]):
            for iw, w in enumerate(classes):
                cell["classes"].append({
                    "vehicle": veh["name"], "wft_class": w, "wft_mm": float(one["wft_mm"][iw][0]),
                    "mechanism": MECHANISMS[int(res["mechanism"][iw, 0])],
                    "speed_kmh": float(res["speed_kmh"][iv, iw, 0]), "v_p_kmh": _num(res["v_p_kmh"][iv, iw, 0]),
                    "mu_x": float(res["mu_x"][iv, iw, 0]), "mu_y": float(res["mu_y"][iv, iw, 0]),
                    "a_y_g": float(res["a_y_g"][iv, iw, 0]),
                    "scenarios": [{"name": s.name, "a_brk_g": s.a_brk_g, "pm_g": float(res["pm_g"][i_s, iv, iw, 0]),
                                   "h_p": float(res["h_p"][i_s, iv, iw, 0]),
                                   "h_p_mean_speed": float(res["h_p_mean_speed"][i_s, iv, iw, 0])}
                                  for i_s, s in enumerate(inputs.scenarios)],
                })
        out.append(cell)
    return out


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None
