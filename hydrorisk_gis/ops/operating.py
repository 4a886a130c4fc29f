"""Per-cell operating conditions from road centrelines on the surface grid.

For every cell of the surface grid that lies on a travel lane this module gives the
travel direction, lane, signed curvature, speed, surface code, station and the road
section (segment) it belongs to; it also builds the pavement footprint (lanes and
paved shoulders) and the per-lane sections written to ``segments.gpkg``.

Conventions (``../shared/DESIGN.md`` §3, ``docs/architecture.md``):

- Lateral offset ``d`` (m) of a point from the centreline is positive to the LEFT of
  the digitised direction (unit tangent t̂, left normal n̂ = (−t_y, t_x)).
- ``direction`` = +1 for traffic along the digitised direction, −1 against it.
  Right-hand traffic puts the +1 lanes of a two-way road to the right of the
  centreline (d < 0), left-hand traffic to the left.  A one-way road's lanes are
  centred on its centreline.
- ``lane_index`` = 1 for the outermost lane of its direction (the lane next to the
  right-hand shoulder in right-hand traffic, the left-hand one in left-hand
  traffic), increasing toward the centre line / median.
- Curvature κ (1/m) is signed, > 0 for a LEFT turn in the travel direction.  The
  centreline curvature κ_c is estimated from the digitised polyline (see
  :func:`centreline_samples`); a lane whose centre is at offset d_lane follows the
  parallel curve of curvature κ_c / (1 − κ_c·d_lane) (differential geometry of
  offset curves), and its travel-direction curvature is
  ``direction · κ_c / (1 − κ_c·d_lane)``.  |κ_c| below the tangent threshold is
  written as exactly 0 (a tangent).
- ``station_m`` is the distance along the centreline in the digitised direction
  from the start of the line part (the same for both directions), plus the
  part's ``station_start_m`` (the route station of its first vertex, when the
  network maps one; sections still start at each part's first vertex).
- Sections start at station 0 and are ``segment_length_m`` long; the remainder at
  the end of a line part forms its own section when it is at least half a section
  long and is merged into the previous section otherwise.

Cells are assigned to the nearest centreline whose footprint contains them (nearest
sample of a KD-tree over centrelines resampled every ``sample_spacing_m``, then the
exact projection on that sample's tangent; flat caps at line ends).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from hydrorisk_gis.errors import ConfigError, GridMismatchError, InvalidArgumentError, check_positive
from hydrorisk_gis.io.contracts import OPERATING

log = logging.getLogger(__name__)

#: Band names of ``operating.tif`` in file order: its contract (``io.contracts.OPERATING``), the one definition.
OPERATING_BANDS = OPERATING.names

#: Default integer codes of surface-type strings (upper-case) written to the
#: ``surface_code`` band.  DGAC dense-graded asphalt concrete, OGAC open-graded
#: asphalt concrete (friction course), PCC Portland-cement concrete (the three FDOT
#: pavement types of DESIGN §7.2), SMA stone-matrix asphalt, CHIPSEAL surface
#: treatment.  A surface type not listed gets the next free code from 101 upward
#: (sorted by name); every code used is recorded in ``operating.json``.
DEFAULT_SURFACE_CODES: dict[str, int] = {"UNKNOWN": 0, "DGAC": 1, "OGAC": 2, "PCC": 3, "SMA": 4, "CHIPSEAL": 5}

#: float32 holds every integer up to 2**24 exactly; segment ids must stay below.
MAX_SEGMENT_ID = 2 ** 24


@dataclass
class OperatingResult:
    """Outputs of :func:`operating_conditions`.

    Attributes
    ----------
    bands : dict of str -> ndarray (H, W) float32
        The ``operating.tif`` bands (:data:`OPERATING_BANDS`), NaN outside travel lanes.
    pavement_mask : ndarray (H, W) uint8
        1 on travel lanes and paved shoulders, 0 elsewhere.
    segments : geopandas.GeoDataFrame
        One row per section of each lane and direction that has at least one cell.
    summary : dict
        Counts and parameters (JSON-serialisable), written to ``operating.json``.
    """

    bands: dict | None
    pavement_mask: "np.ndarray | CellSet"
    segments: object
    summary: dict = field(default_factory=dict)
    #: tiled run (``tile_size``) without a ``tile_sink``: the travel-lane cells (rows, cols) and their band
    #: values (name -> float32 array) instead of grid-sized ``bands``; ``pavement_mask`` is a :class:`CellSet`.
    #: With a ``tile_sink`` the tiles went there: ``bands``, ``cells`` and ``pavement_mask`` are None
    cells: tuple | None = None


@dataclass
class CellSet:
    """Cells of a grid as sorted flat indices (row * width + column): a mask without a grid-sized array."""

    flat: np.ndarray
    width: int

    @classmethod
    def of(cls, rows, cols, width: int) -> "CellSet":
        return cls(np.unique(np.asarray(rows, np.int64) * width + np.asarray(cols, np.int64)), int(width))

    def lookup(self, rows, cols) -> np.ndarray:
        """bool array: whether each (row, col) is in the set."""
        f = np.asarray(rows, np.int64) * self.width + np.asarray(cols, np.int64)
        i = np.searchsorted(self.flat, f)
        out = np.zeros(f.shape, dtype=bool)
        ok = i < self.flat.size
        out[ok] = self.flat[i[ok]] == f[ok]
        return out

    def sum(self) -> int:
        return int(self.flat.size)

    def in_tile(self, r0: int, c0: int, nr: int, nc: int):
        """(rows, cols, ones) of the set's cells in the window, relative to (r0, c0), row-major."""
        lo = np.arange(r0, r0 + nr, dtype=np.int64) * self.width + c0
        a, b = np.searchsorted(self.flat, lo), np.searchsorted(self.flat, lo + nc)
        picked = np.concatenate([self.flat[i:j] for i, j in zip(a, b)] or [np.zeros(0, np.int64)])
        return picked // self.width - r0, picked % self.width - c0, np.ones(picked.size, np.uint16)

    def any(self) -> bool:
        return self.flat.size > 0


class BurntCells:
    """Cells that *geometries* burn on *grid* (GDAL's rule, ``all_touched`` as given, counts added where
    geometries overlap), rasterised one tile at a time on request: a mask whose memory is one tile.

    :meth:`in_tile` of a window gives its burnt cells; windows that meet no geometry cost an STRtree query.
    Each window is rasterised with one cell of pad each side, so a cell burns the same whatever the tiling.
    """

    def __init__(self, geometries, grid, *, all_touched: bool = True, tile_size: int = 256):
        import shapely

        self.geoms = [g for g in geometries if g is not None and not g.is_empty]
        self.grid, self.all_touched, self.tile_size = grid, bool(all_touched), int(tile_size)
        self.tree = shapely.STRtree(self.geoms) if self.geoms else None

    def tile_range(self):
        """(first row, row end, first column, column end) of the tiles that may hold burnt cells."""
        import shapely

        if self.tree is None:
            return 0, 0, 0, 0
        t, ts, grid = self.grid.transform, self.tile_size, self.grid
        w, s, e, n = shapely.total_bounds(self.geoms)
        ra = max(0, int(math.floor((t.f - n) / -t.e)) // ts * ts)
        rb = min(grid.height, int(math.ceil((t.f - s) / -t.e)))
        ca = max(0, int(math.floor((w - t.c) / t.a)) // ts * ts)
        cb = min(grid.width, int(math.ceil((e - t.c) / t.a)))
        return ra, rb, ca, cb

    def in_tile(self, r0: int, c0: int, nr: int, nc: int):
        """(rows, cols, counts) of the burnt cells of the window, rows and columns relative to (r0, c0),
        row-major."""
        import shapely
        from rasterio.enums import MergeAlg
        from rasterio.features import rasterize
        from rasterio.transform import Affine

        empty = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.uint16)
        if self.tree is None:
            return empty
        t = self.grid.transform
        box = shapely.box(t.c + c0 * t.a, t.f + (r0 + nr) * t.e, t.c + (c0 + nc) * t.a, t.f + r0 * t.e)
        hit = self.tree.query(box, predicate="intersects")
        if hit.size == 0:
            return empty
        # one cell of pad each side: GDAL's all-touched rule differs at a window's own edge
        burnt = rasterize(((self.geoms[i], 1) for i in sorted(hit)), out_shape=(nr + 2, nc + 2),
                          transform=t * Affine.translation(c0 - 1, r0 - 1), fill=0, all_touched=self.all_touched,
                          dtype="uint16", merge_alg=MergeAlg.add)[1:-1, 1:-1]
        rr, cc = np.nonzero(burnt)
        return rr.astype(np.int64), cc.astype(np.int64), burnt[rr, cc]

    def tiles(self):
        """(r0, c0, rows, cols, counts) of every tile with burnt cells, row-major; rows and cols of the grid."""
        ra, rb, ca, cb = self.tile_range()
        for r0 in range(ra, rb, self.tile_size):
            nr = min(self.tile_size, self.grid.height - r0)
            for c0 in range(ca, cb, self.tile_size):
                nc = min(self.tile_size, self.grid.width - c0)
                rr, cc, counts = self.in_tile(r0, c0, nr, nc)
                if rr.size:
                    yield r0, c0, rr + r0, cc + c0, counts

    def any(self) -> bool:
        """Whether any cell burns (stops at the first tile that has one)."""
        return next(iter(self.tiles()), None) is not None


def candidate_cells(geometries, grid, *, tile_size: int = 256, all_touched: bool = True):
    """(rows, cols, burn counts) of the cells the *geometries* burn, rasterised tile by tile, row-major.

    Only the tiles of *tile_size* cells that meet a geometry are rasterised (GDAL's rule,
    ``all_touched`` as given, counts added where geometries overlap; :class:`BurntCells`), so
    memory follows the geometries, not the grid.
    """
    parts = [(rr, cc, n) for _, _, rr, cc, n in
             BurntCells(geometries, grid, all_touched=all_touched, tile_size=tile_size).tiles()]
    if not parts:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.uint16)
    rows, cols, counts = (np.concatenate(a) for a in zip(*parts))
    order = np.lexsort((cols, rows))
    return rows[order].astype(np.int64), cols[order].astype(np.int64), counts[order]


# --------------------------------------------------------------------------- geometry


#: A digitised segment more than this many times longer than its neighbour is taken
#: as straight up to half the neighbour's length from their shared vertex (a tangent
#: meeting a curve), not as a chord of the curve (see :func:`centreline_samples`).
LONG_SEGMENT_RATIO = 4.0


def _tangent_meets_chord(long_side, turn, la, lb, seg_len, *, side):
    """At which vertices a long segment is a tangent (True) rather than a chord of the curve.

    A long segment meeting a short one is a chord of the same curve when the
    deflection at their vertex spread over both halves, κ_chord = 2|Δ|/(ℓa + ℓb), is
    consistent with the curvature at the short segment's far vertex; it is a tangent
    when the far vertex turns as sharply as the deflection concentrated on the short
    segment, κ_tangent = 2|Δ|/ℓ_short.  The geometric mean of the two separates them.
    *side* = +1: the long segment is before the vertex (short one after); −1: after.
    Without a far vertex (the short segment ends the line, e.g. a feature split just
    past a vertex) the chord hypothesis is kept: the deflection over a short end
    segment is small, so on a true tangent the smeared curvature stays small.
    """
    n_vertices = turn.size
    v = np.arange(n_vertices)
    far = v + side
    valid = (far >= 0) & (far < n_vertices)
    far_c = np.clip(far, 0, n_vertices - 1)
    short = np.where(side > 0, lb, la)
    other = seg_len[np.clip(v + 1 + side if side > 0 else v - 1, 0, seg_len.size - 1)]
    k_chord = 2.0 * np.abs(turn) / (la + lb)
    k_tangent = 2.0 * np.abs(turn) / short
    k_far = 2.0 * np.abs(turn[far_c]) / (short + other)
    chord = valid & (turn != 0) & (np.sign(turn[far_c]) == np.sign(turn)) & (k_far < np.sqrt(k_chord * k_tangent))
    return long_side & valid & ~chord


def _heading_knots(xy):
    """Stations (m) and headings (rad) of the knots the heading is interpolated between."""
    seg = np.diff(xy, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    vertex_station = np.r_[0.0, np.cumsum(seg_len)]
    heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    half_start = 0.5 * seg_len.copy()
    half_end = 0.5 * seg_len.copy()
    if seg_len.size > 1:
        la, lb = seg_len[:-1], seg_len[1:]  # the two segments at each interior vertex
        turn = np.diff(heading)  # deflection at each interior vertex (rad)
        flat_end = _tangent_meets_chord(la > LONG_SEGMENT_RATIO * lb, turn, la, lb, seg_len, side=+1)
        flat_start = _tangent_meets_chord(lb > LONG_SEGMENT_RATIO * la, turn, la, lb, seg_len, side=-1)
        half_end[:-1] = np.where(flat_end, 0.5 * lb, 0.5 * la)
        half_start[1:] = np.where(flat_start, 0.5 * la, 0.5 * lb)
        if flat_end[0]:
            half_start[0] = 0.0
        if flat_start[-1]:
            half_end[-1] = 0.0
    knot_station = np.column_stack([vertex_station[:-1] + half_start, vertex_station[1:] - half_end]).ravel()
    knot_heading = np.repeat(heading, 2)
    keep = np.r_[True, np.diff(knot_station) > 1e-9]
    # a first / last segment shorter than its neighbour is often a piece of a chord cut where the feature
    # was split: its heading is the whole chord's, not the tangent at its own midpoint, so extrapolate
    # from the other segments instead (exact on a circle either way); keep two segments at least
    used = seg_len.size
    if used >= 3 and seg_len[0] < seg_len[1] * (1.0 - 1e-6):
        keep[:2] = False
        used -= 1
    if used >= 3 and seg_len[-1] < seg_len[-2] * (1.0 - 1e-6):
        keep[-2:] = False
    return knot_station[keep], knot_heading[keep], vertex_station


def centreline_samples(coords, *, spacing_m: float = 1.0, window_m: float = 30.0) -> dict:
    """Resample a polyline and estimate its heading and signed curvature.

    Method (heading differentiation):

    1. The heading of a chord of a circle is the circle's tangent direction at the
       chord's midpoint, whatever the chord length.  So each digitised segment's
       heading (atan2, unwrapped) is a knot at its midpoint station, and the heading
       θ(s) is interpolated linearly between knots (extrapolated linearly beyond the
       end knots with the least-squares slope of the knots within half a window)
       onto samples every ≤ ``spacing_m``.  A circle digitised with any
       vertex spacing then gives θ linear in s, i.e. κ = ±1/R exactly.
    2. A first or last segment shorter than its neighbour is taken as a piece of a
       chord cut where a feature was split; its heading is not used (θ is
       extrapolated linearly from the other knots, which is exact on a circle).
    3. A segment more than :data:`LONG_SEGMENT_RATIO` times longer than its
       neighbour may be a tangent meeting a curve rather than a chord of it: it is
       taken as a tangent unless the curvature at the short neighbour's far vertex
       matches the chord hypothesis (:func:`_tangent_meets_chord`); a tangent's
       heading is held up to half the neighbour's length from their shared vertex
       (two knots), so the turn is not smeared over the tangent.
    4. θ(s) is smoothed with a quadratic Savitzky–Golay filter over ``window_m``
       (Savitzky & Golay 1964, Anal. Chem. 36(8):1627) and κ = dθ/ds is the same
       filter's first derivative (digitising noise is averaged over the window;
       transitions are smoothed over ±window/2).

    Sample positions stay on the digitised polyline.  Limitation: very noisy
    densely digitised lines (GPS traces) need a longer window.

    Parameters
    ----------
    coords : array_like (N, 2+)
        Vertices in a projected CRS (m); N ≥ 2.
    spacing_m : float
        Largest distance between samples (m).
    window_m : float
        Length of the smoothing window (m); shortened to the line's length.

    Returns
    -------
    dict with ndarrays ``station_m``, ``x``, ``y``, ``heading_rad`` (counter-clockwise
    from east, unwrapped) and ``curvature_1_m`` (> 0 turning left along the digitised
    direction), and the float ``length_m``.
    """
    from scipy.signal import savgol_filter

    check_positive("spacing_m", spacing_m)
    check_positive("window_m", window_m)
    xy = np.asarray(coords, dtype=float)[:, :2]
    if xy.shape[0] >= 2:
        step = np.hypot(*np.diff(xy, axis=0).T)
        xy = xy[np.r_[True, step > 1e-9]]
    if xy.shape[0] < 2:
        raise InvalidArgumentError("a centreline needs at least two distinct vertices")
    knot_station, knot_heading, vertex_station = _heading_knots(xy)
    length_m = float(vertex_station[-1])
    n = max(2, int(math.ceil(length_m / spacing_m - 1e-9)) + 1)
    station = np.linspace(0.0, length_m, n)
    x = np.interp(station, vertex_station, xy[:, 0])
    y = np.interp(station, vertex_station, xy[:, 1])
    theta = np.interp(station, knot_station, knot_heading)
    if knot_station.size >= 2:
        # beyond the end knots: from the end knot with the least-squares slope of the knots
        # within half a window of it (exact on a circle, steadier than two knots on noisy lines)
        for end, pair in ((0, [0, 1]), (-1, [-1, -2])):
            near = np.abs(knot_station - knot_station[end]) <= 0.5 * window_m
            near[pair] = True
            slope = np.polyfit(knot_station[near], knot_heading[near], 1)[0]
            beyond = station < knot_station[0] if end == 0 else station > knot_station[-1]
            theta[beyond] = knot_heading[end] + slope * (station[beyond] - knot_station[end])

    ds = length_m / (n - 1)
    window = min(int(round(window_m / ds)), n)
    if window % 2 == 0:
        window -= 1
    if window >= 3:
        order = min(2, window - 1)
        heading = savgol_filter(theta, window, order, deriv=0, mode="interp")
        curvature = savgol_filter(theta, window, order, deriv=1, delta=ds, mode="interp")
    else:
        heading = theta.copy()
        curvature = np.full(n, (theta[-1] - theta[0]) / length_m)
    return {"station_m": station, "x": x, "y": y, "heading_rad": heading, "curvature_1_m": curvature,
            "length_m": length_m}


def section_bounds(length_m: float, segment_length_m: float) -> np.ndarray:
    """Station bounds (m) of the sections of a line part of *length_m*.

    Sections start at 0 every *segment_length_m*; a remainder of at least half a
    section is its own last section, a shorter one is merged into the previous.
    Returns the n + 1 increasing bounds from 0 to *length_m*.
    """
    check_positive("segment_length_m", segment_length_m)
    full = int(math.floor(length_m / segment_length_m + 1e-9))
    remainder = length_m - full * segment_length_m
    count = full + 1 if (remainder >= 0.5 * segment_length_m or full == 0) else full
    if remainder <= 1e-9 * max(1.0, length_m) and full > 0:
        count = full
    bounds = np.arange(count + 1, dtype=float) * segment_length_m
    bounds[-1] = length_m
    return bounds


def surface_code_table(surface_types, overrides: dict | None = None) -> dict[str, int]:
    """Codes for every surface type present: the defaults, *overrides*, then 101+.

    Parameters
    ----------
    surface_types : iterable of str
        Surface-type strings found in the network (upper-case).
    overrides : dict, optional
        TYPE -> integer code, replacing or extending :data:`DEFAULT_SURFACE_CODES`.
    """
    table = dict(DEFAULT_SURFACE_CODES)
    for key, value in (overrides or {}).items():
        try:
            code = int(value)
        except (TypeError, ValueError):
            raise ConfigError(f"surface code of '{key}' must be an integer, got {value!r}") from None
        if code < 0 or code >= 2 ** 24:
            raise ConfigError(f"surface code of '{key}' must be in 0 … 16777215, got {code}")
        table[str(key).strip().upper()] = code
    unknown = sorted(set(surface_types) - set(table))
    next_code = max(100, max(table.values())) + 1
    for name in unknown:
        table[name] = next_code
        next_code += 1
    if unknown:
        log.warning("surface type(s) %s have no code; assigned %s (set surface codes in the config to fix them)",
                    ", ".join(unknown), ", ".join(f"{n}={table[n]}" for n in unknown))
    return table


# --------------------------------------------------------------------------- layout


def _lane_layout(roads, traffic: str) -> dict:
    """Per line part: lateral extents and the two lane groups (right / left of d = split).

    Group R holds cells with d < split, counted from its outer edge ``outer_r``
    inward (+d); group L holds d ≥ split, from ``outer_l`` inward (−d).
    """
    nf = roads["lanes_forward"].to_numpy(int)
    nb = roads["lanes_backward"].to_numpy(int)
    w = roads["lane_width_m"].to_numpy(float)
    if "shared_lane" in roads.columns:  # one lane for both directions: each keeps to its half
        w = np.where(roads["shared_lane"].to_numpy(bool), 0.5 * w, w)
    sh = roads["shoulder_width_m"].to_numpy(float)
    n = nf.size
    right = traffic == "right"
    two_way = (nf > 0) & (nb > 0)
    forward_only = (nf > 0) & (nb == 0)
    lanes_total = nf + nb
    half = 0.5 * lanes_total * w

    n_r = np.zeros(n, int)
    n_l = np.zeros(n, int)
    dir_r = np.zeros(n, int)
    dir_l = np.zeros(n, int)
    lane_lo = -half.copy()
    lane_hi = half.copy()
    split = np.zeros(n)
    # two-way roads: the centreline separates the directions
    n_r[two_way] = np.where(right, nf, nb)[two_way]
    n_l[two_way] = np.where(right, nb, nf)[two_way]
    dir_r[two_way] = 1 if right else -1
    dir_l[two_way] = -1 if right else 1
    lane_lo[two_way] = -n_r[two_way] * w[two_way]
    lane_hi[two_way] = n_l[two_way] * w[two_way]
    # one-way roads: lanes centred on the centreline, counted from the traffic-side edge
    one_way = ~two_way
    # the outer edge is on the right of the travel direction in right-hand traffic:
    # forward travel -> right of digitised (group R); backward -> left of digitised (group L)
    use_r = one_way & (forward_only == right)
    use_l = one_way & ~use_r
    n_r[use_r] = lanes_total[use_r]
    n_l[use_l] = lanes_total[use_l]
    dir_r[use_r] = np.where(forward_only, 1, -1)[use_r]
    dir_l[use_l] = np.where(forward_only, 1, -1)[use_l]
    split[use_r] = np.inf
    split[use_l] = -np.inf
    return {
        "n_r": n_r, "n_l": n_l, "dir_r": dir_r, "dir_l": dir_l, "outer_r": lane_lo, "outer_l": lane_hi,
        "lane_lo": lane_lo, "lane_hi": lane_hi, "pave_lo": lane_lo - sh, "pave_hi": lane_hi + sh,
        "split": split, "lane_width": w, "lanes_total": lanes_total,
    }


# --------------------------------------------------------------------------- main


def _cell_centres(grid, rows, cols):
    t = grid.transform
    x = t.c + (cols + 0.5) * t.a
    y = t.f + (rows + 0.5) * t.e
    return x, y


def operating_conditions(roads, grid, *, traffic: str = "right", segment_length_m: float = 10.0,
                         tangent_curvature_1_m: float = 1e-4, sample_spacing_m: float = 1.0,
                         curvature_window_m: float = 30.0, directional_split: float = 0.5,
                         surface_codes: dict | None = None, chunk_cells: int = 2_000_000,
                         network_name: str = "network", surface_name: str = "surface",
                         pavement_mask: "np.ndarray | CellSet | BurntCells | None" = None,
                         surface_valid=None, tile_size: int | None = None, tile_sink=None) -> OperatingResult:
    """Rasterise road centrelines into per-cell operating conditions.

    Parameters
    ----------
    roads : geopandas.GeoDataFrame
        Canonical line parts (:func:`hydrorisk_gis.io.network.read_network`), in the
        grid's CRS.
    grid : GridSpec
        Surface grid (north-up, projected, metres).
    traffic : {"right", "left"}
        Right- or left-hand traffic.
    segment_length_m : float
        Section length along the centreline (m).
    tangent_curvature_1_m : float
        |κ_c| below this (1/m) is set to 0 (tangent); DESIGN §3 uses the same
        threshold to choose the adverse cross-slope on tangents.
    sample_spacing_m, curvature_window_m : float
        Resampling step and curvature smoothing window (m), see :func:`centreline_samples`.
    directional_split : float
        Share of a two-way road's AADT travelling in the +1 direction (0.5 = even).
        ``lane_aadt`` = AADT · share of the direction / lanes of that direction
        (one-way roads: AADT / lanes), i.e. traffic spread evenly over the lanes.
    surface_codes : dict, optional
        Overrides of :data:`DEFAULT_SURFACE_CODES`.
    chunk_cells : int
        Cells per KD-tree query block (memory ~ 200 bytes per cell).
    network_name, surface_name : str
        Names used in error messages.
    pavement_mask : ndarray (H, W) of bool/uint8, optional
        The pavement footprint (e.g. rasterised pavement polygons).  When given it is
        the output ``pavement_mask`` and travel-lane cells outside it are left out;
        otherwise the footprint is the lanes plus paved shoulders of the centrelines.
        A :class:`CellSet` or :class:`BurntCells` (e.g. the polygons' cells, burnt tile by
        tile) may stand for the array.
    surface_valid : ndarray (H, W) of bool, optional
        Cells where the surface has a height.  Network parts off the grid or over cells
        without a height are reported (count, length, extent: one warning and
        ``summary["outside_surface"]``) and their sections flagged ``outside_surface``
        in the segments (with ``surface_fraction``, the share of the section's lane
        path over valid cells); default: the whole grid is valid. A callable
        ``(x, y) -> bool array`` (points in the grid CRS) may stand for the array.
    tile_size : int, optional
        Tiled run: the tiles of *tile_size* cells are visited in row-major order over the
        whole grid; each tile's candidate cells are burnt, evaluated and handed on, and no
        array of grid size or of all the cells is made (memory is one tile; a cell's values
        do not depend on the tiling). Without *tile_sink* the result has ``cells`` instead of
        ``bands`` and a :class:`CellSet` pavement mask. Default: whole-grid arrays.
    tile_sink : callable, optional
        With *tile_size*: called for every tile of the grid, in row-major order, as
        ``tile_sink(r0, c0, nr, nc, (pave_rows, pave_cols), (rows, cols, values))`` (grid rows
        and columns; *values* name -> float32 of :data:`OPERATING_BANDS`, None when the tile
        has no candidate cell); the result then has neither ``bands`` nor ``cells`` and its
        ``pavement_mask`` is None.

    Returns
    -------
    OperatingResult

    Raises
    ------
    GridMismatchError
        The network and the grid do not overlap, or no cell falls on a travel lane.
    """
    import geopandas as gpd
    import shapely
    from rasterio.enums import MergeAlg
    from rasterio.features import rasterize
    from scipy.spatial import cKDTree

    started = time.perf_counter()
    if traffic not in ("right", "left"):
        raise InvalidArgumentError(f"traffic must be 'right' or 'left', got {traffic!r}")
    check_positive("segment_length_m", segment_length_m)
    check_positive("tangent_curvature_1_m", tangent_curvature_1_m, allow_zero=True)
    if not 0.0 <= directional_split <= 1.0:
        raise InvalidArgumentError(f"directional_split must be in [0, 1], got {directional_split}")
    t = grid.transform
    if t.b != 0 or t.d != 0 or t.e >= 0:
        raise GridMismatchError(f"{surface_name} grid is rotated or not north-up ({t}); warp it north-up first")

    # ---- overlap
    gw, gs, ge, gn = grid.bounds
    nw, ns, ne, nn = (float(v) for v in roads.total_bounds)
    crs_text = grid.crs.to_string() if grid.crs is not None else "the working CRS"
    if nw > ge or ne < gw or ns > gn or nn < gs:
        raise GridMismatchError(
            f"{network_name} and {surface_name} do not overlap in {crs_text}: network bounds "
            f"({nw:.1f}, {ns:.1f}, {ne:.1f}, {nn:.1f}), surface bounds ({gw:.1f}, {gs:.1f}, {ge:.1f}, {gn:.1f}) "
            "(west, south, east, north); check the CRS of both files or pass the surface of this network"
        )

    # ---- centreline samples
    layout = _lane_layout(roads, traffic)
    n_parts = len(roads)
    geoms = roads.geometry.to_numpy()
    parts_samples = []
    for i, geom in enumerate(geoms):
        s = centreline_samples(shapely.get_coordinates(geom), spacing_m=sample_spacing_m, window_m=curvature_window_m)
        s["piece"] = np.full(s["station_m"].size, i, dtype=np.int64)
        parts_samples.append(s)
    length = np.array([s["length_m"] for s in parts_samples])
    sample_x = np.concatenate([s["x"] for s in parts_samples])
    sample_y = np.concatenate([s["y"] for s in parts_samples])
    sample_s = np.concatenate([s["station_m"] for s in parts_samples])
    sample_h = np.concatenate([s["heading_rad"] for s in parts_samples])
    sample_k = np.concatenate([s["curvature_1_m"] for s in parts_samples])
    sample_k = np.where(np.abs(sample_k) < tangent_curvature_1_m, 0.0, sample_k)
    sample_piece = np.concatenate([s["piece"] for s in parts_samples])
    n_samples = sample_x.size

    # ---- candidate cells: flat-capped buffers of the widest side, one cell of margin
    reach = np.maximum(np.abs(layout["pave_lo"]), np.abs(layout["pave_hi"]))
    margin = grid.resolution_m + 0.5 * sample_spacing_m
    buffers = shapely.buffer(geoms, reach + margin, cap_style="flat", join_style="round")

    # ---- sections and per-part values (everything a cell's values need besides its nearest sample)
    section_counts = np.array([section_bounds(L, segment_length_m).size - 1 for L in length], dtype=np.int64)
    slots_per_part = layout["n_r"] + layout["n_l"]
    part_offset = np.r_[0, np.cumsum(slots_per_part * section_counts)[:-1]]
    total_ids = int((slots_per_part * section_counts).sum())
    if total_ids >= MAX_SEGMENT_ID:
        raise InvalidArgumentError(
            f"{total_ids} sections exceed the {MAX_SEGMENT_ID} a float32 band can number exactly; "
            "increase --segment-length-m or split the network into regions"
        )
    station_start = (roads["station_start_m"].to_numpy(float) if "station_start_m" in roads.columns
                     else np.zeros(n_parts))
    codes = surface_code_table(set(roads["surface_type"]), surface_codes)
    part_code = np.array([codes[s] for s in roads["surface_type"]], dtype=float)
    speed = roads["speed_kmh"].to_numpy(float)

    tree = cKDTree(np.column_stack([sample_x, sample_y]))
    sample_tx, sample_ty = np.cos(sample_h), np.sin(sample_h)
    pave_lo, pave_hi = layout["pave_lo"], layout["pave_hi"]

    def evaluate(px, py, idx):
        dx = px - sample_x[idx]
        dy = py - sample_y[idx]
        tx, ty = sample_tx[idx], sample_ty[idx]
        along = dx * tx + dy * ty
        offset = dy * tx - dx * ty
        piece = sample_piece[idx]
        station = sample_s[idx] + along
        inside = ((station >= -1e-6) & (station <= length[piece] + 1e-6)
                  & (offset >= pave_lo[piece]) & (offset <= pave_hi[piece]))
        return inside, dx * dx + dy * dy, along, offset, station

    k_fallback = int(min(64, n_samples))
    fallback_bound = float(reach.max() + 2.0 * sample_spacing_m)

    def containing_sample(rows, cols, shared):
        """Per candidate cell: the nearest sample of the nearest centreline whose footprint holds it (-1: none),
        and the cell's along-sample, offset and station (m). Each cell's answer is its own (any batching)."""
        n_cells = rows.size
        cell_sample = np.full(n_cells, -1, dtype=np.int64)
        cell_along = np.zeros(n_cells)
        cell_offset = np.zeros(n_cells)
        cell_station = np.zeros(n_cells)
        for start in range(0, n_cells, chunk_cells):
            sl = slice(start, min(start + chunk_cells, n_cells))
            px, py = _cell_centres(grid, rows[sl], cols[sl])
            _, idx = tree.query(np.column_stack([px, py]), k=1, workers=-1)
            inside, _, along, offset, station = evaluate(px, py, idx)
            block_sample = np.where(inside, idx, -1)
            block_along, block_offset, block_station = along, offset, station
            # the nearest centreline does not contain these cells, and another one may: where buffers overlap,
            # or where the cell lies outside the nearest line's own buffer (beyond its end, or farther out
            # than its widest side) so that some other buffer made it a candidate
            nearest = sample_piece[idx]
            outside_own = ((station < -1e-6) | (station > length[nearest] + 1e-6)
                           | (np.abs(offset) > reach[nearest] + 0.5 * margin))
            redo = np.flatnonzero(~inside & (shared[sl] | outside_own))
            for sub in range(0, redo.size if k_fallback > 1 else 0, 50_000):
                r = redo[sub:sub + 50_000]
                qx, qy = px[r], py[r]
                dist, idx_k = tree.query(np.column_stack([qx, qy]), k=k_fallback,
                                         distance_upper_bound=fallback_bound, workers=-1)
                valid = np.isfinite(dist)
                idx_k = np.where(valid, idx_k, 0)
                ins, d2, al, of, st = evaluate(qx[:, None], qy[:, None], idx_k)
                # judge each centreline by its own nearest sample only (the first of its samples in the
                # distance-sorted neighbours), as for the nearest centreline
                parts_k = np.where(valid, sample_piece[idx_k], -1)
                order = np.argsort(parts_k, axis=1, kind="stable")
                sorted_parts = np.take_along_axis(parts_k, order, axis=1)
                first_sorted = np.ones_like(sorted_parts, dtype=bool)
                first_sorted[:, 1:] = sorted_parts[:, 1:] != sorted_parts[:, :-1]
                first = np.zeros_like(first_sorted)
                np.put_along_axis(first, order, first_sorted, axis=1)
                ins &= valid & first
                best = np.argmin(np.where(ins, d2, np.inf), axis=1)
                pick = np.arange(r.size)
                found = ins[pick, best]
                block_sample[r] = np.where(found, idx_k[pick, best], -1)
                block_along[r] = al[pick, best]
                block_offset[r] = of[pick, best]
                block_station[r] = st[pick, best]
            cell_sample[sl] = block_sample
            cell_along[sl] = block_along
            cell_offset[sl] = block_offset
            cell_station[sl] = block_station
        return cell_sample, cell_along, cell_offset, cell_station

    # running totals over the batches of cells (the whole grid, or tile by tile)
    max_lanes = int(max(layout["n_r"].max(initial=0), layout["n_l"].max(initial=0)))
    totals = {"candidates": 0, "paved": 0, "given": 0, "lanes": 0}
    lane_key_counts = np.zeros(2 * (max_lanes + 1), dtype=np.int64)
    piece_cells = np.zeros(n_parts, dtype=np.int64)
    cells_per_segment = np.zeros(total_ids + 1, dtype=np.int64)

    def lane_cells(rows, cols, shared, in_given):
        """(paved rows, cols), (lane rows, cols, values) of a batch of candidate cells; *in_given*
        (rows, cols) -> bool is the given pavement mask (None: the lanes and shoulders are the pavement)."""
        totals["candidates"] += int(rows.size)
        sample, along, offset, station = containing_sample(rows, cols, shared)
        paved = sample >= 0
        rows, cols = rows[paved], cols[paved]
        idx = sample[paved]
        along, offset, station = along[paved], offset[paved], station[paved]
        piece = sample_piece[idx]
        totals["paved"] += int(rows.size)
        pave = (rows, cols)
        in_lane = (offset >= layout["lane_lo"][piece]) & (offset <= layout["lane_hi"][piece])
        if in_given is not None:
            in_lane &= in_given(rows, cols)
        rows, cols, idx, along, offset, station, piece = (a[in_lane] for a in (rows, cols, idx, along, offset,
                                                                                 station, piece))
        station = np.clip(station, 0.0, length[piece])

        # linear interpolation of heading and curvature between the nearest sample and its neighbour
        step = np.where(along >= 0, 1, -1)
        neighbour = np.clip(idx + step, 0, n_samples - 1)
        same = sample_piece[neighbour] == piece
        gap = np.abs(sample_s[neighbour] - sample_s[idx])
        frac = np.where(same & (gap > 0), np.clip(np.abs(along) / np.where(gap > 0, gap, 1.0), 0.0, 1.0), 0.0)
        heading = sample_h[idx] + frac * (sample_h[neighbour] - sample_h[idx])
        kappa_c = sample_k[idx] + frac * (sample_k[neighbour] - sample_k[idx])
        kappa_c = np.where(np.abs(kappa_c) < tangent_curvature_1_m, 0.0, kappa_c)

        # lane group, index, direction and lane-centre offset
        w = layout["lane_width"][piece]
        group_r = offset < layout["split"][piece]
        n_group = np.where(group_r, layout["n_r"][piece], layout["n_l"][piece])
        depth = np.where(group_r, offset - layout["outer_r"][piece], layout["outer_l"][piece] - offset)
        lane = np.clip(np.floor(depth / w).astype(np.int64) + 1, 1, n_group)
        direction = np.where(group_r, layout["dir_r"][piece], layout["dir_l"][piece])
        lane_centre = np.where(group_r, layout["outer_r"][piece] + (lane - 0.5) * w,
                               layout["outer_l"][piece] - (lane - 0.5) * w)
        kappa_lane = direction * _lane_curvature(kappa_c, lane_centre)

        # segment ids: 1 + offset of the part + slot * sections + section
        slot = np.where(group_r, lane - 1, layout["n_r"][piece] + lane - 1)
        section = np.minimum(np.floor(station / segment_length_m).astype(np.int64), section_counts[piece] - 1)
        segment_id = 1 + part_offset[piece] + slot * section_counts[piece] + section

        totals["lanes"] += int(rows.size)
        lane_key_counts[:] += np.bincount((direction > 0).astype(np.int64) * (max_lanes + 1) + lane,
                                          minlength=lane_key_counts.size)
        piece_cells[:] += np.bincount(piece, minlength=n_parts)
        cells_per_segment[:] += np.bincount(segment_id, minlength=total_ids + 1)
        values = {
            "heading_x": direction * np.cos(heading), "heading_y": direction * np.sin(heading),
            "curvature_1_m": kappa_lane, "speed_kmh": speed[piece], "lane_index": lane, "direction": direction,
            "segment_id": segment_id, "surface_code": part_code[piece], "station_m": station_start[piece] + station,
        }
        return pave, (rows, cols, values)

    given_mask = pavement_mask
    if isinstance(given_mask, BurntCells) and not tile_size:
        given_mask = CellSet.of(*candidate_cells(given_mask.geoms, grid, tile_size=given_mask.tile_size,
                                                 all_touched=given_mask.all_touched)[:2], grid.width)
    elif given_mask is not None and not isinstance(given_mask, (CellSet, BurntCells)):
        given_mask = np.asarray(pavement_mask).astype(bool)
        if given_mask.shape != grid.shape:
            raise GridMismatchError(f"pavement mask has shape {given_mask.shape}, the grid {grid.shape}")
    bands = cells = None
    if tile_size:
        # tile by tile in row-major order over the whole grid: memory is one tile's cells
        ts = int(tile_size)
        burner = BurntCells(buffers, grid, all_touched=True, tile_size=ts)
        collected = [] if tile_sink is None else None
        for r0 in range(0, grid.height, ts):
            nr = min(ts, grid.height - r0)
            for c0 in range(0, grid.width, ts):
                nc = min(ts, grid.width - c0)
                rr, cc, burns = burner.in_tile(r0, c0, nr, nc)
                in_given = None
                if given_mask is not None:
                    gr, gc = _given_in_tile(given_mask, r0, c0, nr, nc)
                    totals["given"] += int(gr.size)
                    local = np.zeros((nr, nc), dtype=bool)
                    local[gr, gc] = True
                    in_given = lambda r, c, local=local, r0=r0, c0=c0: local[r - r0, c - c0]  # noqa: E731
                if rr.size:
                    pave, lane = lane_cells(rr + r0, cc + c0, burns >= 2, in_given)
                else:
                    pave, lane = (rr, cc), (rr, cc, None)
                if given_mask is not None:
                    pave = (gr + r0, gc + c0)
                if lane[2] is not None:
                    lane = (lane[0], lane[1], {name: np.asarray(lane[2][name]).astype(np.float32)
                                               for name in OPERATING_BANDS})
                if tile_sink is not None:
                    tile_sink(r0, c0, nr, nc, pave, lane)
                elif pave[0].size or lane[0].size:
                    collected.append((pave, lane))
        if tile_sink is None:
            pr = np.concatenate([p[0] for p, _ in collected] or [np.zeros(0, np.int64)])
            pc = np.concatenate([p[1] for p, _ in collected] or [np.zeros(0, np.int64)])
            pavement_mask = CellSet.of(pr, pc, grid.width)
            with_lanes = [lane for _, lane in collected if lane[2] is not None]
            cells = (np.concatenate([lane[0] for lane in with_lanes] or [np.zeros(0, np.int64)]),
                     np.concatenate([lane[1] for lane in with_lanes] or [np.zeros(0, np.int64)]),
                     {name: np.concatenate([lane[2][name] for lane in with_lanes] or [np.zeros(0, np.float32)])
                      for name in OPERATING_BANDS})
        else:
            pavement_mask = None
    else:
        candidates = rasterize(((g, 1) for g in buffers if not g.is_empty), out_shape=grid.shape, transform=t,
                               fill=0, all_touched=True, dtype="uint16", merge_alg=MergeAlg.add)
        rows, cols = np.nonzero(candidates)
        shared = candidates[rows, cols] >= 2
        del candidates
        if isinstance(given_mask, CellSet):
            in_given = given_mask.lookup
            totals["given"] = given_mask.sum()
        elif given_mask is not None:
            in_given = lambda r, c: given_mask[r, c]  # noqa: E731
            totals["given"] = int(np.count_nonzero(given_mask))
        else:
            in_given = None
        (p_rows, p_cols), (rows, cols, values) = lane_cells(rows.astype(np.int64), cols.astype(np.int64), shared,
                                                            in_given)
        if given_mask is None:
            pavement_mask = np.zeros(grid.shape, dtype=np.uint8)
            pavement_mask[p_rows, p_cols] = 1
        elif isinstance(given_mask, CellSet):
            pavement_mask = given_mask
        else:
            pavement_mask = given_mask.astype(np.uint8)
        bands = {name: np.full(grid.shape, np.nan, dtype=np.float32) for name in OPERATING_BANDS}
        for name in OPERATING_BANDS:
            bands[name][rows, cols] = values[name]
    n_candidates, n_lane_cells = totals["candidates"], totals["lanes"]
    n_pavement = totals["given"] if given_mask is not None else totals["paved"]
    log.info("operating: %d line parts, %d centreline samples, %d candidate cells of %d", n_parts, n_samples,
             n_candidates, grid.width * grid.height)
    if n_lane_cells == 0:
        raise GridMismatchError(
            f"no cell of {surface_name} falls on a travel lane of {network_name} (their bounds overlap in {crs_text} "
            "but the lanes miss the grid); check that the surface covers the roads"
        )

    # ---- network parts outside the surface (off the grid, or over cells without a height)
    if callable(surface_valid):
        on_valid = surface_valid
    else:
        if surface_valid is None:
            valid = np.ones(grid.shape, dtype=bool)
        else:
            valid = np.asarray(surface_valid, dtype=bool)
            if valid.shape != grid.shape:
                raise GridMismatchError(f"surface validity mask has shape {valid.shape}, the grid {grid.shape}")
        on_valid = _on_valid(grid, valid)
    outside = _outside_report(parts_samples, on_valid, length)

    # ---- segments
    segments = _segments_table(roads, parts_samples, layout, section_counts, part_offset, cells_per_segment,
                               segment_length_m=segment_length_m, tangent_curvature_1_m=tangent_curvature_1_m,
                               directional_split=directional_split, codes=codes, station_start=station_start,
                               on_valid=on_valid)
    outside["sections_flagged"] = int(np.count_nonzero(segments["outside_surface"]))
    if outside["line_parts"]:
        log.warning(
            "operating: %d of %d line part(s) of %s leave the surface of %s (%.3f km of %.3f km of centreline, off the "
            "grid or over cells without a height), within (%.1f, %.1f, %.1f, %.1f) (west, south, east, north) in %s; "
            "their %d section(s) are flagged outside_surface in the segments", outside["line_parts"], n_parts,
            network_name, surface_name, outside["length_km"], float(length.sum()) / 1000.0, *outside["bounds"],
            crs_text, outside["sections_flagged"])
    segments = gpd.GeoDataFrame(segments, geometry="geometry", crs=grid.crs)
    road_ids = roads["road_id"].to_numpy(object)
    distinct_lanes = {(road_ids[p], d, k) for p, d, k in
                      zip(segments["part_index"], segments["direction"], segments["lane_index"])}
    segments = segments.drop(columns="part_index")

    lane_keys = [(1 if key // (max_lanes + 1) else -1, key % (max_lanes + 1))
                 for key in np.flatnonzero(lane_key_counts)]
    lane_counts = lane_key_counts[lane_key_counts > 0]
    parts_with_cells = np.flatnonzero(piece_cells)
    summary = {
        "roads": int(roads["road_id"].nunique()),
        "line_parts": int(n_parts),
        "line_parts_on_grid": int(parts_with_cells.size),
        "lanes": len(distinct_lanes),
        "lane_parts": int(slots_per_part[parts_with_cells].sum()),
        "segments": int(len(segments)),
        "network_length_km": float(length.sum() / 1000.0),
        "centreline_samples": int(n_samples),
        "cells": {
            "grid": int(grid.width * grid.height),
            "candidates": int(n_candidates),
            "pavement": int(n_pavement),
            "travel_lanes": int(n_lane_cells),
            "shoulders": int(n_pavement - n_lane_cells),
        },
        "cells_per_lane": [
            {"direction": int(d), "lane_index": int(k), "cells": int(c)}
            for (d, k), c in zip(lane_keys, lane_counts)
        ],
        "surface_codes": {k: int(v) for k, v in sorted(codes.items(), key=lambda kv: kv[1])},
        "parameters": {
            "traffic": traffic, "segment_length_m": segment_length_m, "tangent_curvature_1_m": tangent_curvature_1_m,
            "sample_spacing_m": sample_spacing_m, "curvature_window_m": curvature_window_m,
            "directional_split": directional_split,
        },
        "grid": {"crs": crs_text, "shape": list(grid.shape), "resolution_m": grid.resolution_m,
                 "bounds": [gw, gs, ge, gn]},
        "network_bounds": [nw, ns, ne, nn],
        "outside_surface": outside,
        "pavement_mask": "given (pavement polygons)" if given_mask is not None else "lanes + shoulders",
        "time_s": round(time.perf_counter() - started, 3),
    }
    log.info("operating: %d lane cells, %d shoulder cells, %d segments in %.1f s", n_lane_cells,
             summary["cells"]["shoulders"], len(segments), summary["time_s"])
    return OperatingResult(bands=bands, pavement_mask=pavement_mask, segments=segments, summary=summary, cells=cells)


def _given_in_tile(given, r0, c0, nr, nc):
    """(rows, cols) relative to (r0, c0) of the cells of a given pavement mask in a window: an array
    (H, W), a :class:`CellSet` or a :class:`BurntCells`."""
    if isinstance(given, np.ndarray):
        rr, cc = np.nonzero(given[r0:r0 + nr, c0:c0 + nc])
        return rr.astype(np.int64), cc.astype(np.int64)
    rr, cc, _ = given.in_tile(r0, c0, nr, nc)
    return rr, cc


def _lane_curvature(kappa_c, offset_m):
    """Curvature of the parallel curve at signed offset *offset_m* (left +) of a curve κ_c.

    κ_lane = κ_c / (1 − κ_c·d); the denominator is bounded below by 0.1 where an
    offset reaches the centre of curvature (a lane cannot turn tighter than that).
    """
    return kappa_c / np.maximum(1.0 - kappa_c * offset_m, 0.1)


def _on_valid(grid, valid):
    """Function (x, y) -> bool array: the point lies on the grid over a valid cell."""
    t = grid.transform

    def on_valid(x, y):
        col = np.floor((np.asarray(x) - t.c) / t.a).astype(np.int64)
        row = np.floor((np.asarray(y) - t.f) / t.e).astype(np.int64)
        inside = (row >= 0) & (row < grid.height) & (col >= 0) & (col < grid.width)
        out = np.zeros(inside.shape, dtype=bool)
        out[inside] = valid[row[inside], col[inside]]
        return out

    return on_valid


def _outside_report(parts_samples, on_valid, length) -> dict:
    """Line parts whose centreline samples leave the valid surface: count, length, extent."""
    parts = 0
    outside_m = 0.0
    xs, ys = [], []
    for p, s in enumerate(parts_samples):
        ok = on_valid(s["x"], s["y"])
        if ok.all():
            continue
        parts += 1
        step = length[p] / max(s["x"].size - 1, 1)
        outside_m += float((~ok).sum()) * step
        xs.append(s["x"][~ok])
        ys.append(s["y"][~ok])
    bounds = ([float(np.min(np.concatenate(xs))), float(np.min(np.concatenate(ys))), float(np.max(np.concatenate(xs))),
               float(np.max(np.concatenate(ys)))] if xs else None)
    return {"line_parts": parts, "length_km": outside_m / 1000.0, "bounds": bounds}


def _segments_table(roads, parts_samples, layout, section_counts, part_offset, cells_per_segment, *,
                    segment_length_m, tangent_curvature_1_m, directional_split, codes, station_start,
                    on_valid=None) -> dict:
    """Attributes and lane-centre LineStrings of every section that has cells or leaves the surface.

    A section without cells is written only when its part has cells elsewhere and the
    section leaves the surface (``outside_surface``); ``surface_fraction`` is the share
    of the section's lane-path samples over valid surface cells.
    """
    import shapely

    columns = {k: [] for k in ("segment_id", "road_id", "part", "part_index", "lane_index", "direction", "station_from_m",
                               "station_to_m", "length_m", "speed_kmh", "curvature_1_m", "aadt", "lane_aadt",
                               "surface_type", "surface_code", "lane_width_m", "shared_lane", "n_cells",
                               "surface_fraction", "outside_surface")}
    shared_lane = (roads["shared_lane"].to_numpy(bool) if "shared_lane" in roads.columns
                   else np.zeros(len(roads), dtype=bool))
    geometries = []
    road_id = roads["road_id"].to_numpy(object)
    part_no = roads["part"].to_numpy(int)
    speed = roads["speed_kmh"].to_numpy(float)
    aadt = roads["aadt"].to_numpy(float)
    surface = roads["surface_type"].to_numpy(object)
    two_way = (layout["n_r"] > 0) & (layout["n_l"] > 0)
    for p, samples in enumerate(parts_samples):
        n_sec = int(section_counts[p])
        slots = int(layout["n_r"][p] + layout["n_l"][p])
        first = int(part_offset[p]) + 1
        counts = cells_per_segment[first:first + slots * n_sec].reshape(slots, n_sec)
        if not counts.any():
            continue
        bounds = section_bounds(samples["length_m"], segment_length_m)
        stations = np.union1d(samples["station_m"], bounds)
        x = np.interp(stations, samples["station_m"], samples["x"])
        y = np.interp(stations, samples["station_m"], samples["y"])
        h = np.interp(stations, samples["station_m"], samples["heading_rad"])
        k = np.interp(stations, samples["station_m"], samples["curvature_1_m"])
        k = np.where(np.abs(k) < tangent_curvature_1_m, 0.0, k)
        nx, ny = -np.sin(h), np.cos(h)
        lo = np.searchsorted(stations, bounds[:-1] - 1e-9, side="left")
        hi = np.searchsorted(stations, bounds[1:] + 1e-9, side="right")
        w = layout["lane_width"][p]
        for s in range(slots):
            if s < layout["n_r"][p]:
                lane, direction = s + 1, int(layout["dir_r"][p])
                d_lane = layout["outer_r"][p] + (lane - 0.5) * w
                n_dir = int(layout["n_r"][p])
            else:
                lane, direction = s - int(layout["n_r"][p]) + 1, int(layout["dir_l"][p])
                d_lane = layout["outer_l"][p] - (lane - 0.5) * w
                n_dir = int(layout["n_l"][p])
            lx, ly = x + d_lane * nx, y + d_lane * ny
            # share of each section's lane path (by length, judged at the midpoints of its pieces) over valid cells
            step_len = np.hypot(np.diff(lx), np.diff(ly))
            ok = (on_valid(0.5 * (lx[1:] + lx[:-1]), 0.5 * (ly[1:] + ly[:-1])) if on_valid is not None
                  else np.ones(step_len.size, dtype=bool))
            on_len = np.r_[0.0, np.cumsum(step_len * ok)]
            all_len = np.r_[0.0, np.cumsum(step_len)]
            last = np.maximum(hi - 1, lo)
            span = all_len[last] - all_len[lo]
            fraction = np.where(span > 0, (on_len[last] - on_len[lo]) / np.where(span > 0, span, 1.0), 1.0)
            fraction = np.clip(np.round(fraction, 12), 0.0, 1.0)
            kappa_lane = direction * _lane_curvature(k, d_lane)
            share = (directional_split if direction > 0 else 1.0 - directional_split) if two_way[p] else 1.0
            for j in np.flatnonzero((counts[s] > 0) | (fraction < 1.0)):
                a, b = lo[j], hi[j]
                coords = np.column_stack([lx[a:b], ly[a:b]])
                if direction < 0:
                    coords = coords[::-1]
                line = shapely.linestrings(coords)
                geometries.append(line)
                columns["segment_id"].append(first + s * n_sec + int(j))
                columns["road_id"].append(str(road_id[p]))
                columns["part"].append(int(part_no[p]))
                columns["part_index"].append(p)
                columns["lane_index"].append(int(lane))
                columns["direction"].append(direction)
                columns["station_from_m"].append(float(station_start[p] + bounds[j]))
                columns["station_to_m"].append(float(station_start[p] + bounds[j + 1]))
                columns["length_m"].append(float(line.length))
                columns["speed_kmh"].append(float(speed[p]))
                columns["curvature_1_m"].append(float(np.mean(kappa_lane[a:b])))
                columns["aadt"].append(float(aadt[p]))
                columns["lane_aadt"].append(float(aadt[p] * share / n_dir))
                columns["surface_type"].append(str(surface[p]))
                columns["surface_code"].append(int(codes[surface[p]]))
                columns["lane_width_m"].append(float(w))
                columns["shared_lane"].append(bool(shared_lane[p]))
                columns["n_cells"].append(int(counts[s, j]))
                columns["surface_fraction"].append(float(fraction[j]))
                columns["outside_surface"].append(bool(fraction[j] < 1.0))
    columns["geometry"] = geometries
    return columns
