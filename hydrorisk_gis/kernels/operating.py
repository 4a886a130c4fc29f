"""Operating-condition helpers: lateral demand, grade and cross-slope, texture depth.

Sign conventions are those of DESIGN §3 (after SAE J670 as used in the seed):

* t̂ is the unit travel direction (east, north components); κ = 1/R is signed,
  κ > 0 for a left turn in the travel direction.
* n̂ is the unit normal toward the centre of the turn: the left normal of t̂,
  (−t_y, t_x), for κ > 0, and the right normal, (t_y, −t_x), for κ < 0.
* Grade: tan θs = ∇z · t̂, positive heading uphill.
* Cross-slope: tan θb = −∇z · n̂, positive when the lower side of the road is
  closer to the centre of the turn (properly banked).  On a tangent (|κ| below a
  threshold) there is no turn centre and the adverse case is used:
  tan θb = −|∇z · n̂|.

The vehicle's grade and cross-slope come from the least-squares plane over its
footprint (:func:`footprint_slopes`, DESIGN §5 "Operating geometry"), and its speed
is a normal distribution around the mapped speed (:func:`speed_quadrature`).
"""

from __future__ import annotations

import numpy as np

from hydrorisk_gis.kernels import units
from hydrorisk_gis.errors import check_range

__all__ = ["lateral_acceleration_g", "grade_and_cross_slope", "texture_depth_mm", "footprint_offsets_m",
           "footprint_slopes", "speed_quadrature"]


def lateral_acceleration_g(speed_kmh, curvature_1_m):
    """Required lateral (centripetal) acceleration A_y = V²·|κ| / g, in g.

    Parameters
    ----------
    speed_kmh : float or array_like
        Speed (km/h), >= 0.
    curvature_1_m : float or array_like
        Signed curvature κ = 1/R (1/m); only |κ| matters.

    Returns
    -------
    ndarray or float
        A_y (g), with g = 9.80665 m/s².
    """
    speed = check_range("speed_kmh", speed_kmh, lower=0.0, allow_nan=True,
                         hint="speed in km/h")
    kappa = check_range("curvature_1_m", curvature_1_m, allow_nan=True,
                         hint="signed curvature 1/R in 1/m (0 on a tangent)")
    v_m_s = units.kmh_to_m_s(speed)
    a_y = v_m_s * v_m_s * np.abs(kappa) / units.STANDARD_GRAVITY_M_S2
    if np.ndim(a_y) == 0:
        return float(a_y)
    return a_y


def grade_and_cross_slope(dz_dx, dz_dy, heading_x, heading_y, curvature_1_m, *,
                          tangent_curvature_1_m=1e-4):
    """Grade tan θs and cross-slope tan θb from the surface gradient (DESIGN §3).

    Parameters
    ----------
    dz_dx, dz_dy : float or array_like
        Surface gradient (m/m): ∂z/∂easting and ∂z/∂northing.  On a north-up raster
        the row index grows southward, so ∂z/∂northing = −∂z/∂row / cell size.
    heading_x, heading_y : float or array_like
        Travel direction (east, north components); normalised here, so any
        non-zero length works.  A zero vector is an error; NaN gives NaN.
    curvature_1_m : float or array_like
        Signed curvature (1/m), > 0 for a left turn in the travel direction.
    tangent_curvature_1_m : float, keyword-only
        |κ| below this (1/m) is a tangent (default 1e-4, R > 10 km): adverse
        cross-slope −|∇z · n̂|.

    Returns
    -------
    tan_grade, tan_cross : ndarray or float
        tan θs (positive uphill) and tan θb (positive when properly banked).
    """
    gx = check_range("dz_dx", dz_dx, allow_nan=True, hint="surface gradient in m/m")
    gy = check_range("dz_dy", dz_dy, allow_nan=True, hint="surface gradient in m/m")
    hx = check_range("heading_x", heading_x, allow_nan=True,
                      hint="travel direction east component")
    hy = check_range("heading_y", heading_y, allow_nan=True,
                      hint="travel direction north component")
    kappa = check_range("curvature_1_m", curvature_1_m, allow_nan=True,
                         hint="signed curvature 1/R in 1/m, > 0 for a left turn")
    threshold = check_range("tangent_curvature_1_m", tangent_curvature_1_m, lower=0.0,
                             hint="curvature (1/m) below which the road is a tangent")
    length = np.hypot(hx, hy)
    if np.any(length == 0):
        hx_b, hy_b = np.broadcast_arrays(hx, hy)
        idx = np.argwhere(np.broadcast_to(length, hx_b.shape) == 0)[0] if length.ndim else ()
        where = f" at index {tuple(int(i) for i in idx)}" if length.ndim else ""
        from hydrorisk_gis.errors import InvalidArgumentError

        raise InvalidArgumentError(
            f"heading_x, heading_y is the zero vector{where}; give the unit travel "
            f"direction (or NaN outside the road)")
    tx = hx / length
    ty = hy / length
    tan_grade = gx * tx + gy * ty
    # ∇z · (left normal) with left normal = (−t_y, t_x)
    slope_left = -gx * ty + gy * tx
    with np.errstate(invalid="ignore"):
        on_tangent = np.abs(kappa) < threshold
        turn_sign = np.where(kappa > 0, 1.0, -1.0)  # n̂ = turn_sign · left normal
    tan_cross = np.where(on_tangent, -np.abs(slope_left), -turn_sign * slope_left)
    tan_cross = np.where(np.isnan(kappa), np.nan, tan_cross)
    tan_grade = tan_grade + 0.0 * kappa  # broadcast to the common shape
    if np.ndim(tan_grade) == 0 and np.ndim(tan_cross) == 0:
        return float(tan_grade), float(tan_cross)
    grade_b, cross_b = np.broadcast_arrays(tan_grade, tan_cross)
    return np.array(grade_b), np.array(cross_b)


def texture_depth_mm(mpd_mm):
    """Estimated texture depth ETD = 0.2 + 0.8 · MPD (mm), ASTM E1845.

    Used as the texture depth TXD that a water film must exceed (DESIGN §4).

    Parameters
    ----------
    mpd_mm : float or array_like
        Mean profile depth (mm, ISO 13473-1 / ASTM E1845), >= 0.
    """
    mpd = check_range("mpd_mm", mpd_mm, lower=0.0, allow_nan=True,
                       hint="mean profile depth in mm, e.g. 0.5-1.5")
    etd = 0.2 + 0.8 * mpd
    if np.ndim(etd) == 0:
        return float(etd)
    return etd


def footprint_offsets_m(length_m, width_m, *, spacing_m):
    """Sample offsets of a vehicle footprint: along (s) and across (u) the heading, in m.

    A rectangle of *length_m* (wheelbase, along t̂) by *width_m* (track, across) is
    sampled on a regular lattice that includes its edges, with spacing as close to
    *spacing_m* as fits (at least two samples per side when the side is > 0; one, at
    0, when it is 0). The offsets are exactly antisymmetric about 0, so on a full
    lattice Σs = Σu = Σs·u = 0 and the least-squares slopes reduce to
    Σs·z / Σs² and Σu·z / Σu².

    Returns
    -------
    s_m, u_m : ndarray
        1-D offsets along and across (m).
    """
    length = float(check_range("length_m", length_m, lower=0.0, hint="footprint length (wheelbase) in m"))
    width = float(check_range("width_m", width_m, lower=0.0, hint="footprint width (track) in m"))
    spacing = float(check_range("spacing_m", spacing_m, lower=0.0, lower_inclusive=False,
                                 hint="sample spacing in m, about one cell"))

    def side(extent):
        if extent == 0:
            return np.zeros(1)
        n = max(2, int(np.ceil(extent / spacing - 1e-9)) + 1)
        return (np.arange(n) - (n - 1) / 2.0) * (extent / (n - 1))  # half-integers: exactly antisymmetric

    return side(length), side(width)


#: Sample offsets of :func:`footprint_slopes` are rounded to 1 / this of a cell (a power of two).
_OFFSET_SCALE = float(2 ** 32)


def footprint_slopes(z_m, row, col, heading_x, heading_y, *, length_m, width_m, dx_m, dy_m,
                     spacing_m=None, min_valid_fraction=0.5):
    """Slopes of the least-squares plane z = c + a·s + b·u over a vehicle footprint.

    DESIGN §5 "Operating geometry": the grade and cross-slope a vehicle feels come from
    its footprint (wheelbase × track), not from the gradient of one fine cell, whose
    rut walls are as steep as the crown. For each footprint centre the surface is
    sampled by bilinear interpolation (``scipy.ndimage.map_coordinates``, order 1) on
    the lattice of :func:`footprint_offsets_m`, oriented along the heading t̂ (s along
    t̂, u along the left normal (−t_y, t_x)), and the plane is fitted by least squares
    over the samples that have data (ordinary linear regression on (s, u); with every
    sample present a = Σs·z/Σs², b = Σu·z/Σu²).

    Parameters
    ----------
    z_m : ndarray, shape (rows, cols)
        Surface heights (m); NaN where there is no surface. Index (i, j) is the centre
        of cell (i, j).
    row, col : array_like, shape (N,)
        Fractional row and column of each footprint centre in *z_m*'s index frame. Integer
        values (cell centres, as the potential stage gives) make the result independent of
        where *z_m*'s window starts, to the bit (each sample's offset is rounded to 2⁻³² of
        a cell, so the row + offset sum is exact).
    heading_x, heading_y : array_like, shape (N,)
        Travel direction (east, north components), normalised here.
    length_m, width_m : float, keyword-only
        Footprint length along t̂ (wheelbase) and width across (track), m, >= 0.
    dx_m, dy_m : float, keyword-only
        Signed easting change per column and northing change per row of *z_m* (the
        transform's ``a`` and ``e``; ``e < 0`` on a north-up raster).
    spacing_m : float, optional, keyword-only
        Sample spacing (m); default the smaller cell size.
    min_valid_fraction : float, keyword-only
        Footprints with a smaller fraction of samples on the surface (edges of the
        raster, holes) give NaN. Default 0.5.

    Returns
    -------
    slope_along, slope_left : ndarray, shape (N,)
        ∂z/∂s (= ∇z·t̂, positive uphill) and ∂z/∂u (= ∇z·n̂_left) of the fitted
        plane (m/m); NaN where the fit is not possible. Give them to
        :func:`grade_and_cross_slope` as the gradient a·t̂ + b·n̂_left to get the
        DESIGN §3 signs.
    valid_fraction : ndarray, shape (N,)
        Fraction of the footprint's samples that had data.
    """
    from scipy.ndimage import map_coordinates

    z = np.asarray(z_m, dtype=float)
    if z.ndim != 2:
        from hydrorisk_gis.errors import InvalidArgumentError

        raise InvalidArgumentError(f"z_m must be a 2-D array (rows, cols), got shape {z.shape}")
    row = np.asarray(row, dtype=float).ravel()
    col = np.asarray(col, dtype=float).ravel()
    hx = np.asarray(heading_x, dtype=float).ravel()
    hy = np.asarray(heading_y, dtype=float).ravel()
    dx = float(check_range("dx_m", dx_m, hint="easting per column (transform.a)"))
    dy = float(check_range("dy_m", dy_m, hint="northing per row (transform.e)"))
    if dx == 0 or dy == 0:
        from hydrorisk_gis.errors import InvalidArgumentError

        raise InvalidArgumentError(f"dx_m and dy_m must be non-zero cell sizes, got {dx} and {dy}")
    spacing = min(abs(dx), abs(dy)) if spacing_m is None else spacing_m
    s_off, u_off = footprint_offsets_m(length_m, width_m, spacing_m=spacing)
    frac_min = float(check_range("min_valid_fraction", min_valid_fraction, lower=0.0, upper=1.0,
                                  hint="fraction of footprint samples that must have data"))
    length = np.hypot(hx, hy)
    with np.errstate(invalid="ignore", divide="ignore"):
        tx, ty = hx / length, hy / length
    n = row.size
    acc = {key: np.zeros(n) for key in ("n", "s", "u", "ss", "uu", "su", "z", "sz", "uz")}
    for s in s_off:
        for u in u_off:
            east = s * tx - u * ty
            north = s * ty + u * tx
            # the sample's offset from its cell in cells, rounded to 2**-32 of a cell (6e-11 m at 0.25 m): then
            # row + offset is exact for any row below 2**20, so the bilinear weights are the same bits whatever
            # window z is (a tile's halo read): a cell's slopes do not depend on the tiling
            d_row = np.round((north / dy) * _OFFSET_SCALE) / _OFFSET_SCALE
            d_col = np.round((east / dx) * _OFFSET_SCALE) / _OFFSET_SCALE
            zk = map_coordinates(z, [row + d_row, col + d_col], order=1, mode="constant", cval=np.nan,
                                 prefilter=False)
            ok = np.isfinite(zk)
            zk = np.where(ok, zk, 0.0)
            w = ok.astype(float)
            acc["n"] += w
            acc["s"] += w * s
            acc["u"] += w * u
            acc["ss"] += w * (s * s)
            acc["uu"] += w * (u * u)
            acc["su"] += w * (s * u)
            acc["z"] += zk
            acc["sz"] += s * zk
            acc["uz"] += u * zk
    total = s_off.size * u_off.size
    cnt = acc["n"]
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(cnt > 0, 1.0 / np.maximum(cnt, 1.0), np.nan)
        sss = acc["ss"] - acc["s"] * acc["s"] * inv
        suu = acc["uu"] - acc["u"] * acc["u"] * inv
        ssu = acc["su"] - acc["s"] * acc["u"] * inv
        ssz = acc["sz"] - acc["s"] * acc["z"] * inv
        suz = acc["uz"] - acc["u"] * acc["z"] * inv
        full_ss = float(np.sum(s_off ** 2)) * u_off.size
        full_uu = float(np.sum(u_off ** 2)) * s_off.size
        if s_off.size > 1 and u_off.size > 1:
            det = sss * suu - ssu * ssu
            ok = (cnt >= frac_min * total) & (det > 1e-6 * full_ss * full_uu)
            a = np.where(ok, (suu * ssz - ssu * suz) / det, np.nan)
            b = np.where(ok, (sss * suz - ssu * ssz) / det, np.nan)
        else:
            # a line of samples: only its own direction's slope is defined; the other is 0-width
            along = s_off.size > 1
            var = sss if along else suu
            ok = (cnt >= frac_min * total) & (var > 1e-6 * (full_ss if along else full_uu))
            slope = np.where(ok, (ssz if along else suz) / var, np.nan)
            a, b = (slope, np.full(n, np.nan)) if along else (np.full(n, np.nan), slope)
    bad_heading = ~(np.isfinite(length) & (length > 0))
    a = np.where(bad_heading, np.nan, a)
    b = np.where(bad_heading, np.nan, b)
    return a, b, cnt / total


def speed_quadrature(sd_kmh, *, nodes=7):
    """Speed offsets and weights that integrate over a normal operating-speed spread.

    The mapped (posted or operating) speed is the mean of a normal distribution of
    free-flow speeds with standard deviation *sd_kmh* (FHWA, "Speed Concepts:
    Informational Guide", FHWA-SA-10-001, 2009, Ch. 5: operating speeds are found to
    be normally distributed). E[f(V)] ≈ Σ_j w_j f(V + sd·x_j) with the probabilists'
    Gauss–Hermite rule (nodes x_j, weights w_j of ∫ f(x) exp(−x²/2) dx, normalised by
    √(2π)): exact for polynomials up to degree 2·nodes − 1, so the mean and the
    variance of the speed are reproduced exactly for nodes >= 2.

    Parameters
    ----------
    sd_kmh : float
        Standard deviation of the speed (km/h), >= 0; 0 switches the spread off.
    nodes : int, keyword-only
        Number of quadrature nodes (1–15); default 7. H_P(V) has kinks (it saturates
        at 1 once the margin is gone, e.g. at V_p), where Gauss–Hermite converges
        slowly: against a fine-grid integral on hard cases 5 nodes leave errors up to
        7e-3 in H_P, 7 nodes 2.4e-3, 15 nodes 3e-4; in H_R 7 nodes stay near 1e-4
        (tests/test_risk_speed_spread.py, docs/model.md §7.2).

    Returns
    -------
    offsets_kmh, weights : ndarray
        Speed offsets from the mean (km/h) and their probabilities (sum 1). With
        ``sd_kmh == 0`` or ``nodes == 1``: ``[0.0]`` and ``[1.0]``.
    """
    sd = float(check_range("sd_kmh", sd_kmh, lower=0.0, upper=100.0,
                            hint="standard deviation of the operating speed in km/h, e.g. 8; 0 = off"))
    if int(nodes) != nodes or not 1 <= nodes <= 15:
        from hydrorisk_gis.errors import InvalidArgumentError

        raise InvalidArgumentError(f"nodes must be an integer in 1-15, got {nodes!r}; 5 is usually enough")
    if sd == 0 or nodes == 1:
        return np.zeros(1), np.ones(1)
    x, w = np.polynomial.hermite_e.hermegauss(int(nodes))
    w = w / w.sum()  # the weights sum to √(2π); normalising removes the last ulp as well
    x = np.where(np.abs(x) < 1e-12, 0.0, x)  # the centre node of an odd rule is exactly the mean
    return sd * x, w
