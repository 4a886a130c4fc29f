"""Options and checked inputs of one water-film solve (``hydrorisk wft``).

:class:`WftOptions` carries what the user chose (intensity, solver, n, MPD, tiles);
:func:`prepare_job` checks it with the surface and returns a :class:`WftJob`, the one
object every solver module takes: the surface, the per-cell parameters and the
outputs. The two formulas the solvers share are here once: the texture depth
TXD = ETD = 0.2 + 0.8·MPD (ASTM E1845, ``kernels.operating.texture_depth_mm``) and
the film above it, ``max(0, 1000·h − TXD)`` mm (:func:`film_mm`, with
``kernels.sheetflow.film_thickness_mm``, DESIGN §4.1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hydrorisk_gis.errors import DataFileError, InvalidArgumentError
from hydrorisk_gis.io.contracts import WFT
from hydrorisk_gis.io.rasters import GridSpec, open_raster, read_grid_spec, require_projected_metres, require_same_grid
from hydrorisk_gis.io.windows import RasterOrScalar, read_window
from hydrorisk_gis.kernels import sheetflow
from hydrorisk_gis.kernels.operating import texture_depth_mm
from hydrorisk_gis.kernels.roughness import FDOT_MANNINGS_N
from hydrorisk_gis.kernels.shallow_water import DEFAULT_MAX_SIMULATED_S, DEFAULT_STEADY_TOL
from hydrorisk_gis.ops.tiling import DEFAULT_TILE_SIZE

#: The solvers of ``hydrorisk wft --solver`` (docs/wft.md).
SOLVERS = ("kinematic", "dynamic", "gallaway", "rrl", "pavdrn", "hybrid")
#: Rain duration (s) over which steady solvers report volumes (rates × duration).
REFERENCE_DURATION_S = 3600.0
#: GDAL block cache while tiling (MB): keeps the memory set by the tile size.
GDAL_CACHE_MB = 64
#: Manning's n of ``hydrorisk wft`` (s/m^(1/3)): dense-graded asphalt, FDOT 2014 (docs/model.md).
DEFAULT_MANNINGS_N = FDOT_MANNINGS_N["DGAC"]
#: Hybrid: kinematic WFT (mm) above which a cell is a hot spot.
DEFAULT_HYBRID_WFT_MM = 2.0
#: Hybrid: padding (m) of a window beyond its hot cells (≥ 1.5 m, docs/wft_dynamic.md).
DEFAULT_HYBRID_PAD_M = 3.0
#: Hybrid: most cells (padding included) of one dynamic window; larger windows are
#: split (docs/wft.md). 40 000 cells = 50 m × 50 m at 0.25 m, about a minute of
#: stepping on one core (docs/wft_dynamic.md).
DEFAULT_HYBRID_MAX_WINDOW_CELLS = 40_000
#: Ponded depth (mm) from which a filled depression is a pond: flagged (band ``ponded``)
#: and counted in the film up to this depth only (docs/wft.md "Ponds"): about the tread
#: depth of a new passenger tire (10/32 in = 7.9 mm) plus the texture, and the top of the
#: water depths Gallaway et al. (1979, FHWA-RD-79-31) tested; deeper water is not a film.
DEFAULT_PONDED_MIN_MM = 10.0
#: Bands that follow ``wft_mm`` (and the velocity) in WFT.tif: the routing's ponded depth
#: (mm) and the pond flag (1 where it exceeds ``ponded_min_mm``, else 0).
PONDED_BANDS = WFT.names[-2:]  # ("ponded_depth_mm", "ponded"), the last two bands of the contract
#: Units of the bands the solvers write.
BAND_UNITS = {"wft_mm": "mm", "velocity_x_m_s": "m/s", "velocity_y_m_s": "m/s", "water_depth_m": "m",
              "ponded_depth_mm": "mm"}


@dataclass
class WftOptions:
    """Options of :func:`hydrorisk_gis.ops.wft.compute_wft` (see ``hydrorisk wft --help``).

    ``intensity_mm_h`` rain (mm/h); ``mannings_n`` (s/m^(1/3)) and ``mpd_mm`` (mm) a
    number or a raster path; ``duration_s`` (s) the dynamic run's length (None: to
    steady state) or the steady solvers' volume basis; ``tile_size`` (cells);
    ``workers`` (threads); ``min_slope`` (m/m, None: the default or the routing's);
    ``regime`` ``"manning"`` or ``"laminar"``; ``hybrid_wft_mm`` (mm),
    ``hybrid_pad_m`` (m) and ``hybrid_max_window_cells`` for ``solver="hybrid"``;
    ``max_simulated_s`` (s) and ``steady_tol`` (relative) bound a dynamic or hybrid
    run to steady state (``kernels.shallow_water.RunLedger``); ``ponded_min_mm`` (mm)
    the depth from which a filled depression is a pond (flagged, and counted in the
    film up to that depth only).
    """

    intensity_mm_h: float
    solver: str = "kinematic"
    mannings_n: object = DEFAULT_MANNINGS_N
    mpd_mm: object = None
    duration_s: float | None = None
    tile_size: int = DEFAULT_TILE_SIZE
    workers: int = 1
    min_slope: float | None = None
    velocity: bool = False
    regime: str = "manning"
    hybrid_wft_mm: float = DEFAULT_HYBRID_WFT_MM
    hybrid_pad_m: float = DEFAULT_HYBRID_PAD_M
    hybrid_max_window_cells: int = DEFAULT_HYBRID_MAX_WINDOW_CELLS
    max_simulated_s: float = DEFAULT_MAX_SIMULATED_S
    steady_tol: float = DEFAULT_STEADY_TOL
    ponded_min_mm: float = DEFAULT_PONDED_MIN_MM

    @property
    def rain_m_s(self) -> float:
        """The intensity as a rate, i = I / 3.6e6 (m/s)."""
        return float(sheetflow.rain_rate_m_s(self.intensity_mm_h))

    @property
    def band_names(self) -> list[str]:
        """Bands of WFT.tif: ``wft_mm``, the velocity with ``velocity``, then ``ponded_depth_mm`` and ``ponded``."""
        return (["wft_mm"] + (["velocity_x_m_s", "velocity_y_m_s"] if self.velocity else [])
                + list(PONDED_BANDS))


def validate_options(options: WftOptions) -> None:
    """Raise :class:`InvalidArgumentError` for an option out of its range (before any input is read)."""
    if options.solver not in SOLVERS:
        raise InvalidArgumentError(f"--solver must be one of {', '.join(SOLVERS)}, got {options.solver!r}")
    if not (options.intensity_mm_h > 0 and math.isfinite(options.intensity_mm_h)):
        raise InvalidArgumentError(f"--intensity must be > 0 mm/h, got {options.intensity_mm_h!r}; give the rain "
                                   "intensity of the class, e.g. --intensity 50")
    if options.duration_s is not None and not options.duration_s > 0:
        raise InvalidArgumentError(f"--duration-s must be > 0 s, got {options.duration_s!r}")
    if options.min_slope is not None and not options.min_slope > 0:
        raise InvalidArgumentError(f"--min-slope must be > 0, got {options.min_slope!r}; use e.g. 0.001")
    if options.tile_size < 16:
        raise InvalidArgumentError(f"--tile-size must be >= 16 cells, got {options.tile_size}")
    if options.workers < 1:
        raise InvalidArgumentError(f"--workers must be >= 1, got {options.workers}")
    if not (math.isfinite(options.max_simulated_s) and options.max_simulated_s > 0):
        raise InvalidArgumentError(f"--max-simulated-s must be > 0 s, got {options.max_simulated_s!r}; it caps the "
                                   f"simulated time of a run to steady state (default {DEFAULT_MAX_SIMULATED_S:g})")
    if not (math.isfinite(options.ponded_min_mm) and options.ponded_min_mm >= 0):
        raise InvalidArgumentError(f"--ponded-min-mm must be >= 0 mm, got {options.ponded_min_mm!r}; it is the "
                                   f"depth of a filled depression from which it is a pond (default "
                                   f"{DEFAULT_PONDED_MIN_MM:g})")
    if not (math.isfinite(options.steady_tol) and 0 < options.steady_tol < 1):
        raise InvalidArgumentError(f"--steady-tol must be > 0 and < 1, got {options.steady_tol!r}; it is the "
                                   f"relative |outflow - rain| / rain of steady state (default {DEFAULT_STEADY_TOL:g})")


@dataclass(frozen=True)
class SurfaceInput:
    """A surface raster (and optional mask) checked for the solvers: projected metres,
    north-up, square cells of ``dx_m`` metres; the mask on the same grid."""

    path: Path
    grid: GridSpec
    dx_m: float
    nodata: float | None
    mask_path: Path | None = None

    def mask_domain(self, window=None) -> np.ndarray | bool:
        """Cells of *window* inside the mask (non-zero); True when there is no mask."""
        if self.mask_path is None:
            return True
        m = read_window(self.mask_path, window)
        return np.isfinite(m) & (m != 0)

    def read(self, window=None) -> tuple[np.ndarray, np.ndarray]:
        """(z with NaN for nodata (m), domain: finite z inside the mask) on *window* (default: all)."""
        z = read_window(self.path, window)
        return z, np.isfinite(z) & self.mask_domain(window)


def open_surface(surface_path, *, mask_path=None, what: str = "SURFACE") -> SurfaceInput:
    """Check SURFACE (a GDAL raster in a projected CRS in metres, square cells) and MASK."""
    surface_path = Path(surface_path)
    with open_raster(surface_path, what=what) as src:
        require_projected_metres(src.crs, where=f"{what} '{surface_path}'", bounds=src.bounds)
        grid = GridSpec(src.transform, src.crs, src.width, src.height)
        nodata = src.nodata
        if src.transform.b != 0 or src.transform.d != 0 or src.transform.e >= 0:
            raise DataFileError(f"{what} '{surface_path}' is not north-up (transform {tuple(src.transform)[:6]}); "
                                "warp it north-up (gdalwarp)")
        if not math.isclose(abs(src.transform.a), abs(src.transform.e), rel_tol=1e-9):
            raise DataFileError(f"{what} '{surface_path}' has non-square cells ({abs(src.transform.a)} x "
                                f"{abs(src.transform.e)} m); resample to square cells (gdalwarp -tr D D)")
    if mask_path is not None:
        mask_path = Path(mask_path)
        require_same_grid(grid, read_grid_spec(mask_path, what="--mask"), name_a=f"{what} '{surface_path}'",
                          name_b=f"--mask '{mask_path}'")
    return SurfaceInput(surface_path, grid, grid.resolution_m, nodata, mask_path)


@dataclass(frozen=True)
class WftJob:
    """One water-film solve, checked: what every solver module takes.

    Attributes
    ----------
    surface : SurfaceInput
    options : WftOptions
    mannings_n : RasterOrScalar
        Manning's n (s/m^(1/3)) on the surface grid.
    mpd_mm : RasterOrScalar or None
        Mean profile depth (mm); None: no texture (WFT = the whole depth).
    out_path : Path
        WFT.tif to write (bands ``options.band_names``).
    depth_out : Path or None
        Water depth above the bed (m) to write as well.
    routing_path : Path or None
        A ``routing.tif`` to reuse.
    scratch_dir : Path or None
        Folder for scratch files.
    """

    surface: SurfaceInput
    options: WftOptions
    mannings_n: RasterOrScalar
    mpd_mm: RasterOrScalar | None
    out_path: Path
    depth_out: Path | None = None
    routing_path: Path | None = None
    scratch_dir: Path | None = None

    @property
    def nodata(self) -> float:
        """Nodata of the outputs: the surface's, else -9999."""
        return float(self.surface.nodata) if self.surface.nodata is not None else -9999.0

    @property
    def band_names(self) -> list[str]:
        return self.options.band_names

    def texture_depth_mm(self, window, domain: np.ndarray):
        """TXD (mm) on *window*: ETD = 0.2 + 0.8·MPD (ASTM E1845); 0 without MPD; NaN outside *domain*."""
        if self.mpd_mm is None:
            return 0.0
        mpd = self.mpd_mm.read(window, domain)
        if np.ndim(mpd) == 0:
            return texture_depth_mm(mpd)
        return np.where(domain, texture_depth_mm(np.where(domain, mpd, 0.0)), np.nan)



def film_mm(depth_m: np.ndarray, txd_mm, domain: np.ndarray, *, ponded_depth_m=None,
            ponded_min_mm: float | None = None) -> np.ndarray:
    """WFT (mm) of a water depth above the bed *depth_m* (m): the film above the texture
    depth *txd_mm* (mm, :meth:`WftJob.texture_depth_mm`), ``max(0, 1000·h − TXD)``
    (``kernels.sheetflow.film_thickness_mm``); NaN outside *domain*.

    With the routing's *ponded_depth_m* d_p (m) and *ponded_min_mm* d_c, the part of a
    pond deeper than d_c is left out: ``max(0, 1000·(h − max(0, d_p − d_c)) − TXD)``,
    the kinematic rule ``h_film + min(d_p, d_c)`` written for a depth above the bed
    (docs/wft.md "Ponds")."""
    if ponded_depth_m is not None and ponded_min_mm is not None:
        excess = np.maximum(0.0, np.nan_to_num(ponded_depth_m) - ponded_min_mm / 1000.0)
        depth_m = np.where(excess > 0, np.maximum(0.0, depth_m - excess), depth_m)
    return np.where(domain, sheetflow.film_thickness_mm(depth_m, 0.0, txd_mm), np.nan)


def ponded_bands(ponded_depth_m: np.ndarray, domain: np.ndarray, ponded_min_mm: float) -> dict[str, np.ndarray]:
    """The bands ``ponded_depth_mm`` (1000·d_p, mm) and ``ponded`` (1 where 1000·d_p >
    *ponded_min_mm*, else 0) from the routing's ponded depth (m); NaN outside *domain*."""
    depth_mm = np.where(domain, 1000.0 * np.nan_to_num(ponded_depth_m), np.nan)
    with np.errstate(invalid="ignore"):
        flag = np.where(domain, (depth_mm > ponded_min_mm).astype(np.float64), np.nan)
    return {"ponded_depth_mm": depth_mm, "ponded": flag}


def prepare_job(surface_path, out_path, options: WftOptions, *, mask_path=None, routing_path=None, depth_out=None,
                scratch_dir=None) -> WftJob:
    """Check the options and the inputs of a solve; nothing is written.

    Raises
    ------
    InvalidArgumentError, DataFileError, CRSError, GridMismatchError
        For an option out of range, a surface that is not projected metres, north-up,
        square cells, a mask or parameter raster on another grid, or a parameter out
        of range.
    """
    validate_options(options)
    surface = open_surface(surface_path, mask_path=mask_path)
    grid_name = f"SURFACE '{surface.path}'"
    n_param = RasterOrScalar(options.mannings_n, name="--mannings-n", grid=surface.grid, grid_name=grid_name)
    mpd_param = None
    if options.mpd_mm is not None:
        mpd_param = RasterOrScalar(options.mpd_mm, name="--mpd-mm", grid=surface.grid, grid_name=grid_name,
                                   allow_zero=True)
    return WftJob(surface=surface, options=options, mannings_n=n_param, mpd_mm=mpd_param, out_path=Path(out_path),
                  depth_out=None if depth_out is None else Path(depth_out),
                  routing_path=None if routing_path is None else Path(routing_path),
                  scratch_dir=scratch_dir)
