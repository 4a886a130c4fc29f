"""Tiled local-inertial shallow-water solver for surfaces larger than memory (DESIGN §4.2).

:func:`run_local_inertial_tiled` runs the scheme of
:mod:`hydrorisk_gis.kernels.shallow_water` (Bates, Horritt & Fewtrell 2010; de Almeida
et al. 2012) tile by tile, with the model state kept in raw scratch files
(:class:`~hydrorisk_gis.ops.tiling.ScratchArray`), so that the memory is set by the
tile size and not by the surface. Its answer is the untiled solver's
(``run_local_inertial(..., dt_update_steps=K)``) **bit for bit** (tested).

Why it is exact
---------------
An explicit scheme has a finite domain of dependence. In one step of this scheme the
new depth of a cell depends on the limiter factors of its neighbours, which depend
on the unlimited discharges of *their* faces, which depend on the depths beside
those faces and on the old discharges of the faces next to them (the de Almeida
θ-weighting): two cells per step. Counting it out (and checked by perturbing a
state, ``tests/test_wft_dynamic_tiled.py``): when a window of the grid is stepped
on its own, the values within 2·s cells of a cut edge are wrong after s steps and
everything farther in is exact. So a tile read with a halo of H ≥ 2K + 1 cells
can take K steps with no exchange: its interior and the ring of one cell around
it (needed for the wave speed, below) are exact after the K steps.

The algorithm ("super-steps" of K steps)
----------------------------------------
The state (depth, face discharges) lives in two sets of scratch files, A and B. A
super-step reads every tile of A with its halo, advances it K steps with the
numba kernel (``shallow_water.step_serial``: the solver's own step compiled without
the GIL, bit-identical to the parallel kernel), and writes the tile's interior and the
faces it owns into B; then A and B swap. Tiles of a super-step are independent and
run in parallel on Dask's threaded scheduler (``workers`` threads).

The time step must be the same in every tile: it is fixed for each block of K
steps, from the global maximum of |q|/h_f + √(g·h_f) over the faces of the state at
the start of the block (a max-reduction over the tiles, exact whatever the tiling),
see :func:`~hydrorisk_gis.kernels.shallow_water.block_time_steps`. The untiled
solver takes the same steps with ``dt_update_steps=K``. The CFL speed thus lags by
up to K steps; at α = 0.4 and K = 8 on pavement films (speeds change over hundreds
of steps) this costs no stability (tested: mass balance, steady state).

Mass balance and steady state: each tile returns, per step, the |discharge| of
each outfall face it owns (a face belongs to the tile of the cell on its east /
south side, the grid's last face row and column to the last tiles); the driver adds
them per step and books them, step by step, in the untiled solver's
:class:`~hydrorisk_gis.kernels.shallow_water.RunLedger` (the same steady-state test
and the same result builder). A steady
state found inside a block ends the run at the end of the block (as the untiled
solver does with ``dt_update_steps``). Every sum (rain, outflow per step, storage)
is exact (:mod:`hydrorisk_gis.kernels.sums`: the correctly rounded sum of the
values, whatever their partition), in the untiled solver too, so the outflow rate
of each step, hence the steady-state test, the step count and the volumes, are the
same floats whatever the tiles and workers, and the fields bit for bit.

Cost: a tile of T cells with halo H does (T + 2H)² / T² of the work (1.14× at
T = 512, K = 8), plus one read and one write of the state per K steps. Memory: ≈ 11
float64 arrays of (T + 2H)² per worker (buffers reused by every tile and exchange);
scratch on disk ≈ 65 bytes per cell.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.kernels import shallow_water as sw
from hydrorisk_gis.kernels.sums import ExactSum, fsum
from hydrorisk_gis.ops.tiling import Scratch, Tile, TileGrid, map_tiles
from hydrorisk_gis.ops.wft.progress import SolverProgress

log = logging.getLogger(__name__)

__all__ = ["DEFAULT_STEPS_PER_EXCHANGE", "TiledLocalInertialResult", "ArraySource", "RasterSource", "min_halo",
           "run_local_inertial_tiled"]

#: steps between two exchanges of tile halos (K): halo 2K + 1 = 17 cells, so a
#: 512-cell tile does 1.14× the work of its interior
DEFAULT_STEPS_PER_EXCHANGE = 8


def min_halo(steps_per_exchange: int) -> int:
    """Smallest halo (cells) for ``steps_per_exchange`` exact steps: 2K + 1.

    The scheme's domain of dependence grows by two cells per step (see the module
    docstring); one more cell is needed for the wave speed of the tile's faces.
    """
    return 2 * int(steps_per_exchange) + 1


@dataclass
class TiledLocalInertialResult(sw.LocalInertialResult):
    """:class:`~hydrorisk_gis.kernels.shallow_water.LocalInertialResult` of a tiled run.

    The arrays (``depth_m`` …) are None unless the run assembled them
    (``assemble=True``, the default for array input); with raster input the tiles
    go to ``write_tile`` instead.

    Attributes (besides those of ``LocalInertialResult``)
    ----------------------------------------------------
    tile_size, halo, steps_per_exchange : int
        Tile edge, halo width and K (cells, cells, steps).
    tiles : int
        Number of tiles.
    workers : int
        Dask threads.
    exchanges : int
        Super-steps (blocks of ≤ K steps).
    tiles_stepped : int
        Tiles advanced at each exchange: those with a domain cell in the tile or in the
        one-cell ring around it (the others own only faces between dry cells outside
        the domain, whose state stays zero: they are not stepped).
    """

    tile_size: int = 0
    halo: int = 0
    steps_per_exchange: int = 0
    tiles: int = 0
    workers: int = 1
    exchanges: int = 0
    tiles_stepped: int = 0


# --------------------------------------------------------------------------- sources
class ArraySource:
    """Inputs of a tiled run given as in-memory arrays (the arguments of
    :func:`~hydrorisk_gis.kernels.shallow_water.run_local_inertial`)."""

    def __init__(self, z_m, *, mask=None, mannings_n, rain_m_s, initial_depth_m=None):
        z = np.asarray(z_m, dtype=np.float64)
        if z.ndim != 2 or min(z.shape) < 1:
            raise InvalidArgumentError(f"z_m must be a 2-D array of elevations, got shape {z.shape}")
        self.shape = z.shape
        self.z = z
        self.mask = None
        if mask is not None:
            m = np.asarray(mask)
            if m.shape != z.shape:
                raise InvalidArgumentError(
                    f"mask has shape {m.shape} but z_m has shape {z.shape}; pass a mask on the same grid")
            self.mask = m.astype(bool)
        self.fields = {}
        for name, value in (("mannings_n", mannings_n), ("rain_m_s", rain_m_s), ("initial_depth_m", initial_depth_m)):
            if value is None:
                self.fields[name] = None
                continue
            arr = np.asarray(value, dtype=np.float64)
            if arr.ndim != 0 and arr.shape != z.shape:
                raise InvalidArgumentError(f"{name} has shape {arr.shape} but z_m has shape {z.shape}; pass a "
                                           "scalar or an array on the same grid")
            self.fields[name] = float(arr) if arr.ndim == 0 else arr

    def scalar(self, name):
        """The value of a field given as a number, else None."""
        v = self.fields[name]
        return v if isinstance(v, float) else None

    def read(self, tile: Tile):
        """(z with NaN outside, domain, n, rain, initial depth) on *tile*."""
        win = (slice(tile.r0, tile.r1), slice(tile.c0, tile.c1))
        z = self.z[win]
        domain = np.isfinite(z)
        if self.mask is not None:
            domain &= self.mask[win]
        out = [z, domain]
        for name in ("mannings_n", "rain_m_s", "initial_depth_m"):
            v = self.fields[name]
            out.append(v if v is None or isinstance(v, float) else v[win])
        return tuple(out)


class RasterSource:
    """Inputs of a tiled run read by window from rasters (``hydrorisk wft``).

    Parameters
    ----------
    surface : hydrorisk_gis.ops.wft.options.SurfaceInput
        The checked surface (and mask).
    mannings_n : hydrorisk_gis.io.windows.RasterOrScalar
        Manning's n, a number or a raster on the surface grid.
    rain_m_s : float
        Rain intensity (m/s).
    """

    def __init__(self, surface, *, mannings_n, rain_m_s: float):
        self.surface = surface
        self.shape = surface.grid.shape
        self.n_param = mannings_n
        self.rain = float(rain_m_s)

    def scalar(self, name):
        if name == "mannings_n":
            return self.n_param.value if self.n_param.path is None else None
        if name == "rain_m_s":
            return self.rain
        return None

    def read(self, tile: Tile):
        """(z with NaN for nodata, domain, n, rain, initial depth = None) on *tile*."""
        z, domain = self.surface.read(tile.window)
        return z, domain, self.n_param.read(tile.window, domain), self.rain, None


def _check_tile_field(name, values, active, tile, *, low, low_open, hint):
    """Raise for a non-finite or out-of-range value of a field inside the domain."""
    if values is None:
        return
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 0:
        inside = v.reshape(1) if active.any() else v.reshape(1)[:0]  # a tile without a domain cell checks nothing
        bad = ~np.isfinite(inside) | ((inside <= low) if low_open else (inside < low))
        if bad.any():
            op = ">" if low_open else ">="
            raise InvalidArgumentError(f"{name} must be a finite number {op} {low}, got {float(v)!r}; {hint}")
        return
    finite = np.isfinite(v)
    bad = active & ~finite
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InvalidArgumentError(f"{name} is not finite at row {tile.r0 + r}, column {tile.c0 + c} inside the "
                                   "domain; fill it or mask that cell out")
    vv = np.where(finite, v, low + 1.0)
    bad = active & ((vv <= low) if low_open else (vv < low))
    if bad.any():
        r, c = np.argwhere(bad)[0]
        op = ">" if low_open else ">="
        raise InvalidArgumentError(f"{name} must be {op} {low}, got {v[r, c]!r} at row {tile.r0 + r}, column "
                                   f"{tile.c0 + c}; {hint}")


# --------------------------------------------------------------------------- driver
def run_local_inertial_tiled(
    surface,
    *,
    dx_m,
    rain_m_s=None,
    mannings_n=None,
    mask=None,
    tile_size: int,
    workers: int = 1,
    steps_per_exchange: int = DEFAULT_STEPS_PER_EXCHANGE,
    halo: int | None = None,
    duration_s=None,
    theta=0.8,
    cfl=0.4,
    steady_tol=sw.DEFAULT_STEADY_TOL,
    max_simulated_s=sw.DEFAULT_MAX_SIMULATED_S,
    initial_depth_m=None,
    scratch_dir=None,
    write_tile: Callable[[Tile, dict], None] | None = None,
    assemble: bool | None = None,
    progress: Callable[[float, int, float], None] | None = None,
) -> TiledLocalInertialResult:
    """Local-inertial shallow water with rain on the grid, tile by tile (module docstring).

    Same scheme and answer as
    ``run_local_inertial(z_m, ..., dt_update_steps=steps_per_exchange)`` (bit for bit
    in the fields and the volumes), with memory set by
    ``tile_size``.

    Parameters
    ----------
    surface : (nrows, ncols) array_like, ArraySource or RasterSource
        Bed elevation (m), north-up, NaN outside; or a source of tiles. With an array,
        ``rain_m_s``, ``mannings_n``, ``mask`` and ``initial_depth_m`` are as in
        ``run_local_inertial``; a source carries them itself.
    dx_m : float
        Cell size (m).
    rain_m_s, mannings_n : float or array_like
        Rain (m/s, ≥ 0) and Manning's n (s/m^(1/3), > 0) for array input.
    mask : array_like of bool, optional
        Domain cells for array input (default: the finite cells).
    tile_size : int
        Tile edge (cells); memory per worker ≈ 80 bytes × (tile_size + 2·halo)².
    workers : int
        Dask threads (tiles stepped in parallel).
    steps_per_exchange : int
        K: steps per super-step (Δt fixed over each), ≥ 1.
    halo : int, optional
        Halo width (cells), ≥ 2K + 1 (the default).
    duration_s, theta, cfl, steady_tol, max_simulated_s, initial_depth_m
        As in :func:`~hydrorisk_gis.kernels.shallow_water.run_local_inertial`.
    scratch_dir : path-like, optional
        Folder for the scratch files (≈ 65 bytes per cell; default ``$TMPDIR``).
    write_tile : callable(tile, bands), optional
        Called once per tile at the end (from worker threads) with the bands
        ``depth_m``, ``velocity_x_m_s``, ``velocity_y_m_s``, ``max_depth_m`` (NaN
        outside) and ``domain`` (bool) of the tile's window.
    assemble : bool, optional
        Also return the whole arrays (default: True for array input).
    progress : callable, optional
        ``progress(simulated_s, steps, outflow_over_rain)`` after every super-step;
        default: a :class:`~hydrorisk_gis.ops.wft.progress.SolverProgress` log line
        about every 10 s of wall time.

    Returns
    -------
    TiledLocalInertialResult

    Raises
    ------
    InvalidArgumentError
        For the inputs ``run_local_inertial`` rejects, ``halo`` < 2K + 1, K < 1,
        ``workers`` < 1 or ``tile_size`` < 1.
    """
    if isinstance(surface, (ArraySource, RasterSource)):
        source = surface
    else:
        source = ArraySource(surface, mask=mask, mannings_n=mannings_n, rain_m_s=rain_m_s,
                             initial_depth_m=initial_depth_m)
    if assemble is None:
        assemble = isinstance(source, ArraySource)
    k = _whole("steps_per_exchange", steps_per_exchange, "e.g. 8")
    halo = min_halo(k) if halo is None else _whole("halo", halo, f"at least {min_halo(k)}")
    if halo < min_halo(k):
        raise InvalidArgumentError(f"halo must be >= 2 * steps_per_exchange + 1 = {min_halo(k)} cells for exact "
                                   f"tiles, got {halo}; raise it or lower steps_per_exchange")
    return _run_tiled(source, dx_m=dx_m, tile_size=tile_size, workers=workers, steps=k, halo=halo,
                      duration_s=duration_s, theta=theta, cfl=cfl, steady_tol=steady_tol,
                      max_simulated_s=max_simulated_s, scratch_dir=scratch_dir, write_tile=write_tile,
                      assemble=assemble, progress=progress)


def _whole(name, value, hint) -> int:
    try:
        v = int(value)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{name} must be a whole number >= 1, got {value!r}; {hint}") from None
    if v < 1 or v != value:
        raise InvalidArgumentError(f"{name} must be a whole number >= 1, got {value!r}; {hint}")
    return v


@dataclass
class _Inputs:
    """What pass 0 (:func:`_load_inputs`) learnt of the inputs: active cells, rain on
    the domain (m³/s), initial storage (m³) and the largest initial depth (m)."""

    cells: int
    rain_rate_m3_s: float
    initial_storage_m3: float
    initial_depth_max_m: float


@dataclass
class _ScratchState:
    """The model on disk: static fields (``z``, ``active``; ``n2`` and ``rain`` when
    they vary per cell), the running maximum depth, and the two states A and B (``h``,
    ``qx``, ``qy``) that super-steps read from and write to in turn."""

    static: dict
    h_max: object
    states: list

    @classmethod
    def create(cls, scratch: Scratch, shape, *, n_per_cell: bool, rain_per_cell: bool) -> "_ScratchState":
        height, width = shape

        def raw(name, sub_shape, dtype):
            return scratch.create(name, dtype, 0, shape=sub_shape)

        static = {"z": raw("z", (height, width), np.float64), "active": raw("active", (height, width), np.bool_)}
        if n_per_cell:
            static["n2"] = raw("n2", (height, width), np.float64)
        if rain_per_cell:
            static["rain"] = raw("rain", (height, width), np.float64)
        h_max = raw("h_max", (height, width), np.float64)
        states = [{"h": raw(f"h{s}", (height, width), np.float64),
                   "qx": raw(f"qx{s}", (height, width + 1), np.float64),
                   "qy": raw(f"qy{s}", (height + 1, width), np.float64)} for s in "AB"]
        return cls(static, h_max, states)


def _load_inputs(source, tiles, state: _ScratchState, *, area: float, workers: int) -> _Inputs:
    """Pass 0: every tile's inputs checked and written into scratch (state A, the
    maximum depth), and the sums for the mass balance."""
    static, h_max_arr, first = state.static, state.h_max, state.states[0]

    def load(t: Tile):
        z, domain, n, rain, h0 = source.read(t)
        active = domain & np.isfinite(z)
        _check_tile_field("mannings_n", n, active, t, low=0.0, low_open=True, hint="dense asphalt is about 0.015")
        _check_tile_field("rain_m_s", rain, active, t, low=0.0, low_open=False,
                          hint="give the rain intensity in m/s (mm/h / 3.6e6)")
        _check_tile_field("initial_depth_m", h0, active, t, low=0.0, low_open=False, hint="give depths in m")
        static["z"].write(t.r0, t.c0, np.where(active, z, 0.0))
        static["active"].write(t.r0, t.c0, active)
        if "n2" in static:
            nn = np.where(active, n, 0.0)
            static["n2"].write(t.r0, t.c0, nn * nn)
        rain_field = np.where(active, rain, 0.0)
        if "rain" in static:
            static["rain"].write(t.r0, t.c0, rain_field)
        h = np.where(active, 0.0 if h0 is None else h0, 0.0)
        first["h"].write(t.r0, t.c0, h)
        h_max_arr.write(t.r0, t.c0, h)
        return int(np.count_nonzero(active)), ExactSum().add(rain_field), ExactSum().add(h), float(h.max())

    loaded = map_tiles(load, tiles, workers=workers)
    cells = sum(x[0] for x in loaded)
    if cells == 0:
        raise InvalidArgumentError("the domain has no cells: z_m is all NaN or the mask is all False")
    rain_rate = ExactSum()
    initial_storage = ExactSum()
    for x in loaded:
        rain_rate += x[1]
        initial_storage += x[2]
    # exact sums (kernels.sums): the untiled solver's floats, whatever the tiles
    return _Inputs(cells, rain_rate.value * area, initial_storage.value * area, max(x[3] for x in loaded))


class _TileStepper:
    """Advances one tile (with its halo) by a block of time steps, reading one state
    and writing the other; each worker thread reuses one set of buffers sized for the
    largest tile array (C-contiguous views of flat arrays: no allocation churn)."""

    def __init__(self, state: _ScratchState, *, shape, tile_size: int, halo: int, dx: float, theta: float,
                 n_scalar, rain_scalar):
        self.state = state
        self.height, self.width = shape
        self.halo = halo
        self.dx = dx
        self.theta = theta
        self.n2_scalar = None if n_scalar is None else np.full((1, 1), n_scalar * n_scalar)
        self.rain_1x1 = None if rain_scalar is None else np.full((1, 1), rain_scalar)
        max_rows, max_cols = min(self.height, tile_size + 2 * halo), min(self.width, tile_size + 2 * halo)
        self.max_len = (max_rows + 1) * (max_cols + 1)
        self.pools: dict[int, dict] = {}
        self.pools_lock = threading.Lock()

    def buffers(self, shape) -> dict:
        """This thread's buffers, viewed at the shapes of a tile array of *shape*."""
        nr, nc = shape
        ident = threading.get_ident()
        with self.pools_lock:
            pool = self.pools.get(ident)
            if pool is None:
                pool = self.pools[ident] = {name: np.empty(self.max_len, np.bool_ if name == "active" else np.float64)
                                            for name in ("z", "active", "n2", "rain", "h", "h_new", "h_max", "qx",
                                                         "qx_new", "qy", "qy_new")}
        out = {}
        for name, flat in pool.items():
            rows, cols = (nr, nc + 1) if name.startswith("qx") else (nr + 1, nc) if name.startswith("qy") \
                else (nr, nc)
            out[name] = flat[:rows * cols].reshape(rows, cols)
        out["band_speed"] = np.zeros((1, 2))
        out["row_outflow"] = np.zeros(nr)
        return out

    def advance(self, t: Tile, src: dict, dst: dict, dts) -> tuple[np.ndarray, float, float]:
        """Step tile *t* by the time steps *dts* (s) from state *src* into *dst*.

        Returns the |discharge| (m²/s) through each outfall face the tile owns after
        each step (a ``(len(dts), faces)`` array, added exactly over the tiles by the
        driver), and the largest |u| and h_f of its interior and ring (for the next
        block's Δt)."""
        static, h_max_arr, halo, height, width = self.state.static, self.state.h_max, self.halo, self.height, self.width
        dx = self.dx
        r0, r1 = max(0, t.r0 - halo), min(height, t.r1 + halo)
        c0, c1 = max(0, t.c0 - halo), min(width, t.c1 + halo)
        ir0, ir1, ic0, ic1 = t.r0 - r0, t.r1 - r0, t.c0 - c0, t.c1 - c0
        b = self.buffers((r1 - r0, c1 - c0))
        z = static["z"].read(r0, r1, c0, c1, out=b["z"])
        active = static["active"].read(r0, r1, c0, c1, out=b["active"])
        if self.n2_scalar is None:
            n2, s_n = static["n2"].read(r0, r1, c0, c1, out=b["n2"]), 1
        else:
            n2, s_n = self.n2_scalar, 0
        if self.rain_1x1 is None:
            rain, s_rain = static["rain"].read(r0, r1, c0, c1, out=b["rain"]), 1
        else:
            rain, s_rain = self.rain_1x1, 0
        h = src["h"].read(r0, r1, c0, c1, out=b["h"])
        qx = src["qx"].read(r0, r1, c0, c1 + 1, out=b["qx"])
        qy = src["qy"].read(r0, r1 + 1, c0, c1, out=b["qy"])
        h_max = b["h_max"]  # only the interior's is kept
        h_max[...] = 0.0
        h_max_arr.read(t.r0, t.r1, t.c0, t.c1, out=h_max[ir0:ir1, ic0:ic1])
        h_new, qx_new, qy_new = b["h_new"], b["qx_new"], b["qy_new"]
        band_speed, row_outflow = b["band_speed"], b["row_outflow"]
        ix, iy = sw.outfall_faces(active, ir0, ir1, ic0, ic1, t.r1 == height, t.c1 == width)
        last_row, last_col = int(t.r1 == height), int(t.c1 == width)
        flows = np.empty((len(dts), ix.size + iy.size))
        for s, dt in enumerate(dts):
            sw.step_serial(z, h, h_new, h_max, active, n2, s_n, rain, s_rain, qx, qy, qx_new, qy_new,
                           dt, dx, self.theta, sw.H_DRY_M, band_speed, row_outflow)
            h, h_new = h_new, h
            qx, qx_new = qx_new, qx
            qy, qy_new = qy_new, qy
            sw.outfall_discharges(qx, ix, qy, iy, flows[s])
        u, hf = sw.state_speed(z, h, active, qx, qy, window=(ir0, ir1, ic0, ic1))
        dst["h"].write(t.r0, t.c0, h[ir0:ir1, ic0:ic1])
        dst["qx"].write(t.r0, t.c0, qx[ir0:ir1, ic0:ic1 + last_col])
        dst["qy"].write(t.r0, t.c0, qy[ir0:ir1 + last_row, ic0:ic1])
        h_max_arr.write(t.r0, t.c0, h_max[ir0:ir1, ic0:ic1])
        return flows, u, hf


def _super_steps(stepper: _TileStepper, tiles, ledger: "sw.RunLedger", *, t_end: float, steps: int, cfl: float,
                 dx: float, initial_depth_max_m: float, workers: int, progress) -> tuple[int, int]:
    """Run super-steps of *steps* steps each until *t_end* (s) or steady state, booking
    every step in *ledger*; returns (index of the state that holds the result, number of
    exchanges)."""
    states = stepper.state.states
    speed = sw.initial_wave_speed(initial_depth_max_m)
    current = 0
    exchanges = 0
    while ledger.t < t_end * (1.0 - 1e-12) and not ledger.steady:
        dts = sw.block_time_steps(ledger.t, speed, steps=steps, t_end=t_end, cfl=cfl, dx=dx)
        src, dst = states[current], states[1 - current]
        results = map_tiles(lambda t, src=src, dst=dst, dts=dts: stepper.advance(t, src, dst, dts), tiles,
                            workers=workers)
        current = 1 - current
        exchanges += 1
        # per step, the exact sum of every outfall face's |q| (kernels.sums.fsum): the
        # untiled solver's outflow rate, whatever the tiles; the maxima are exact anyway
        flows = np.concatenate([r[0] for r in results], axis=1)
        u_max = max(r[1] for r in results)
        hf_max = max(r[2] for r in results)
        speed = sw.wave_speed(u_max, hf_max)
        for s, dt in enumerate(dts):  # the untiled solver's bookkeeping, step by step
            ledger.book(dt, fsum(flows[s]) * dx)
        progress(ledger.t, ledger.steps, ledger.outflow_over_rain)
    return current, exchanges


def _finish_tiles(state: _ScratchState, final: dict, tiles, shape, *, write_tile, assemble: bool, area: float,
                  workers: int) -> tuple[float, dict]:
    """Final pass: the fields of every tile (the untiled solver's arithmetic per cell)
    to *write_tile* and, with *assemble*, into whole arrays; returns (storage m³, arrays)."""
    static, h_max_arr = state.static, state.h_max
    arrays = None
    if assemble:
        arrays = {name: np.full(shape, np.nan) for name in ("depth_m", "velocity_x_m_s", "velocity_y_m_s",
                                                             "max_depth_m")}

    def finish(t: Tile):
        h = final["h"].read(t.r0, t.r1, t.c0, t.c1)
        qx = final["qx"].read(t.r0, t.r1, t.c0, t.c1 + 1)
        qy = final["qy"].read(t.r0, t.r1 + 1, t.c0, t.c1)
        active = static["active"].read(t.r0, t.r1, t.c0, t.c1)
        h_max = h_max_arr.read(t.r0, t.r1, t.c0, t.c1)
        stored = ExactSum().add(h)
        ux, uy = sw.cell_velocities(h, qx, qy)
        outside = ~active
        for arr in (h, ux, uy, h_max):
            arr[outside] = np.nan
        bands = {"depth_m": h, "velocity_x_m_s": ux, "velocity_y_m_s": uy, "max_depth_m": h_max, "domain": active}
        if write_tile is not None:
            write_tile(t, bands)
        if arrays is not None:
            for name, arr in arrays.items():
                arr[t.r0:t.r1, t.c0:t.c1] = bands[name]
        return stored

    storage = ExactSum()
    for part in map_tiles(finish, tiles, workers=workers):
        storage += part
    return storage.value * area, arrays or {}


def _run_tiled(source, *, dx_m, tile_size, workers, steps, halo, duration_s, theta, cfl, steady_tol,
               max_simulated_s, scratch_dir, write_tile, assemble, progress) -> TiledLocalInertialResult:
    """The tiled run in its steps: check, load the inputs into scratch, super-steps to
    the end, the fields by tile, the result (module docstring)."""
    wall_start = time.perf_counter()
    dx, theta, cfl, steady_tol, max_simulated_s, duration_s = sw.checked_run_parameters(
        dx_m=dx_m, theta=theta, cfl=cfl, steady_tol=steady_tol, max_simulated_s=max_simulated_s,
        duration_s=duration_s)
    workers = _whole("workers", workers, "give the number of threads")
    grid = TileGrid(source.shape[0], source.shape[1], _whole("tile_size", tile_size, "e.g. 512"))
    tiles = grid.tiles()
    area = dx * dx
    n_scalar = source.scalar("mannings_n")
    rain_scalar = source.scalar("rain_m_s")
    if progress is None:
        progress = SolverProgress("dynamic (tiled)", duration_s=duration_s, max_simulated_s=max_simulated_s,
                                  steady_tol=steady_tol)
    with Scratch(source.shape, directory=scratch_dir) as scratch:
        state = _ScratchState.create(scratch, source.shape, n_per_cell=n_scalar is None,
                                     rain_per_cell=rain_scalar is None)
        inputs = _load_inputs(source, tiles, state, area=area, workers=workers)
        if inputs.rain_rate_m3_s <= 0.0 and duration_s is None:
            raise InvalidArgumentError(
                "rain_m_s is zero everywhere, so there is no steady state to run to; give duration_s")
        stepper = _TileStepper(state, shape=source.shape, tile_size=grid.tile_size, halo=halo, dx=dx, theta=theta,
                               n_scalar=n_scalar, rain_scalar=rain_scalar)
        # a tile with no domain cell in it or in the ring of cells around it (off the road
        # footprint) owns only faces between two cells outside the domain: its depths and
        # discharges stay zero (the state files start at zero), it has no outfall face and
        # its speeds are zero, so it is not stepped (the same bits as stepping it)
        active_arr = state.static["active"]
        touched = map_tiles(lambda t: bool(active_arr.read(t.r0 - 1, t.r1 + 1, t.c0 - 1, t.c1 + 1,
                                                           outside=False).any()), tiles, workers=workers)
        stepped = [t for t, on in zip(tiles, touched) if on]
        ledger = sw.RunLedger(inputs.rain_rate_m3_s, steady_tol=steady_tol, to_steady=duration_s is None)
        log.info("dynamic (tiled): %d cells, %d tiles of %d (%d off the domain, not stepped), halo %d, %d steps per "
                 "exchange, %d workers", inputs.cells, grid.n_tiles, grid.tile_size, grid.n_tiles - len(stepped), halo,
                 steps, workers)
        loop_start = time.perf_counter()
        current, exchanges = _super_steps(stepper, stepped, ledger,
                                          t_end=duration_s if duration_s is not None else max_simulated_s,
                                          steps=steps, cfl=cfl, dx=dx, initial_depth_max_m=inputs.initial_depth_max_m,
                                          workers=workers, progress=progress)
        stepping_wall = time.perf_counter() - loop_start
        storage, arrays = _finish_tiles(state, state.states[current], tiles, source.shape, write_tile=write_tile,
                                        assemble=assemble, area=area, workers=workers)

    res = ledger.result(depth_m=arrays.get("depth_m"), velocity_x_m_s=arrays.get("velocity_x_m_s"),
                        velocity_y_m_s=arrays.get("velocity_y_m_s"), max_depth_m=arrays.get("max_depth_m"),
                        storage_m3=storage, initial_storage_m3=inputs.initial_storage_m3, cells=inputs.cells,
                        wall_s=time.perf_counter() - wall_start, stepping_wall_s=stepping_wall,
                        result_type=TiledLocalInertialResult, tile_size=grid.tile_size, halo=halo,
                        steps_per_exchange=steps, tiles=grid.n_tiles, workers=workers, exchanges=exchanges,
                        tiles_stepped=len(stepped))
    log.info("dynamic (tiled): %d cells, %d tiles, %d steps in %d exchanges, %.1f s simulated, outflow/rain %.4f, "
             "mass error %.2e, %.1f s wall", inputs.cells, grid.n_tiles, res.steps, exchanges, res.simulated_s,
             ledger.outflow_over_rain, res.mass_balance_error, res.wall_s)
    return res
