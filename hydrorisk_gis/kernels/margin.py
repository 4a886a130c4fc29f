"""Performance margin PM: signed distance from the required acceleration to the
performance envelope (seed Eq. 5).

The performance envelope (PE) is the ellipse, in the ground plane and in units of g,
with semi-axes ``A*_brk = mu_x + tan(theta_s)`` along the braking (longitudinal)
axis and ``A*_y = mu_y + tan(theta_b)`` along the lateral axis (seed, text before
Eq. 5; DESIGN §6).  PM is the minimum Euclidean distance from the required point
``(A_brk, A_y)`` to that curve, positive when the point is inside the envelope
(spare capability) and negative outside (demand exceeds capability).

The distance is exact, not a sampled curve: the closest point on the ellipse is
found from the root of Eberly's monotone function
``F(s) = (r0·z0/(s + r0))² + (z1/(s + 1))² − 1`` to full double precision
(D. Eberly, "Distance from a Point to an Ellipse, an Ellipsoid, or a
Hyperellipsoid", Geometric Tools, 2013, robust implementation).  Two changes to the
published recipe, both exact: the root is sought in u = s + 1, which keeps full
precision for points just off the major axis, and by monotone Newton steps
(F is decreasing and convex, so Newton from the left end of the bracket cannot
overshoot; ~6 steps instead of ~60 bisections), with Eberly's bisection as the
fall-back.  The code here is an independent implementation.

Degenerate envelopes.  When a semi-axis is <= 0 there is no capability on that axis:
the envelope is clipped to the segment (or point) that remains,
``{|x| <= max(A*_brk, 0), y = 0}`` or ``{x = 0, |y| <= max(A*_y, 0)}``, and PM is
minus the distance from the required point to it (PM <= 0, hence H_P = 1).  Any
required point is then outside or on the boundary: there is no margin.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from hydrorisk_gis.errors import check_range

__all__ = ["performance_margin", "distance_to_ellipse"]

_SIGNATURE = ["float64(float64, float64, float64, float64)"]
_MAX_BISECTIONS = 1100  # > 1074 halvings needed, at worst, to exhaust a double interval
_MAX_NEWTON = 60
#: A point whose scaled minor-axis coordinate z1 = y1/e1 is at most this is taken as on
#: the major axis: 1/z1 (the start of the root search) would overflow for subnormal z1.
#: The distance is 1-Lipschitz, so this moves PM by at most y1 <= 1e-300·e1.
_AXIS_SNAP = 1e-300


def _root(d0, n0, z1, level):
    """Root u of G(u) = (n0/(u + d0))² + (z1/u)² − 1 on (z1, ∞).

    This is Eberly's F(s) in the shifted variable u = s + 1 (r0 = d0 + 1), so that a
    root near s = −1 (points just off the major axis inside the ellipse, where the
    closest point is off-axis) keeps full relative precision.  G is strictly
    decreasing and convex, so Newton's method started from the left end u = z1
    (G >= 0) climbs monotonically to the root without overshoot; it stops when a step
    no longer increases u.  Bisection on Eberly's bracket is the fall-back.
    """
    lo = z1
    hi = 1.0 if level < 0.0 else math.hypot(n0, z1)
    u = lo
    for _ in range(_MAX_NEWTON):
        inv0 = 1.0 / (u + d0)
        inv1 = 1.0 / u
        sq0 = (n0 * inv0) * (n0 * inv0)
        sq1 = (z1 * inv1) * (z1 * inv1)
        f = sq0 + sq1 - 1.0
        if f <= 0.0:
            return u
        step = u + 0.5 * f / (sq0 * inv0 + sq1 * inv1)  # u - f / f'(u)
        if not step > u:
            return u
        if step >= hi:  # cannot happen in exact arithmetic; guard against rounding
            break
        u = step
    u0 = u
    u1 = hi
    for _ in range(_MAX_BISECTIONS):
        u = 0.5 * (u0 + u1)
        if u == u0 or u == u1:
            break
        ratio0 = n0 / (u + d0)
        ratio1 = z1 / u
        f = ratio0 * ratio0 + ratio1 * ratio1 - 1.0
        if f > 0.0:
            u0 = u
        elif f < 0.0:
            u1 = u
        else:
            break
    return u


def _signed_distance_scalar(x, y, a, b):
    """Signed distance from (x, y) to the ellipse (X/a)² + (Y/b)² = 1 (+ inside)."""
    if math.isnan(x) or math.isnan(y) or math.isnan(a) or math.isnan(b):
        return math.nan
    px = abs(x)
    py = abs(y)
    if math.isinf(px) or math.isinf(py):
        return -math.inf
    if not (a > 0.0 and b > 0.0):
        # No capability on at least one axis: the envelope is a segment or a point.
        ca = a if a > 0.0 else 0.0
        cb = b if b > 0.0 else 0.0
        if cb == 0.0:
            dx = px - ca if px > ca else 0.0
            return -math.hypot(dx, py)
        dy = py - cb if py > cb else 0.0
        return -math.hypot(px, dy)
    # Order the axes so that e0 >= e1 (Eberly's convention).
    if a >= b:
        e0, e1, y0, y1 = a, b, px, py
    else:
        e0, e1, y0, y1 = b, a, py, px
    z0 = y0 / e0
    z1 = y1 / e1
    level = z0 * z0 + z1 * z1 - 1.0
    if e0 == e1:  # circle: exact closed form
        dist = abs(math.hypot(y0, y1) - e0)
    elif z1 > _AXIS_SNAP:
        if y0 > 0.0:
            if level == 0.0:
                dist = 0.0
            else:
                # d0 = r0 - 1 = (e0² - e1²)/e1², without cancellation
                d0 = (e0 - e1) * (e0 + e1) / (e1 * e1)
                n0 = (d0 + 1.0) * z0
                u = _root(d0, n0, z1, level)
                # closest point (r0·y0/(u + d0), y1/u); differences written without
                # cancellation: x0 - y0 = y0(1 - u)/(u + d0), x1 - y1 = y1(1 - u)/u
                dist = abs(1.0 - u) * math.hypot(y0 / (u + d0), y1 / u)
        else:  # on the minor axis: the minor vertex is closest
            dist = abs(y1 - e1)
    else:  # on the major axis (y1 == 0, or within _AXIS_SNAP of it)
        numer0 = e0 * y0
        denom0 = e0 * e0 - e1 * e1
        if numer0 < denom0:
            xde0 = numer0 / denom0
            x0 = e0 * xde0
            x1 = e1 * math.sqrt(max(0.0, 1.0 - xde0 * xde0))
            dist = math.hypot(x0 - y0, x1)
        else:
            dist = abs(y0 - e0)
    if level < 0.0:
        return dist
    return -dist


#: Arrays smaller than this are evaluated on one thread (thread start-up dominates).
PARALLEL_THRESHOLD = 200_000

_COMPILED = {}
_COMPILE_LOCK = threading.Lock()


def _compiled(name):
    """The compiled form *name* of the distance, built (or loaded from numba's cache) on
    first use so that importing the package does not pay for numba: ``"serial"`` and
    ``"parallel"`` ufuncs, or ``"scalar"`` (the njit function, for other compiled kernels).
    Each is built only when asked for: the parallel ufunc alone takes seconds to load."""
    if name not in _COMPILED:
        with _COMPILE_LOCK:
            if name not in _COMPILED:
                from numba import njit, vectorize

                global _root
                if not hasattr(_root, "py_func"):  # not yet an njit dispatcher
                    _root = njit(cache=True, nogil=True)(_root)
                if name == "scalar":
                    _COMPILED[name] = njit(cache=True, nogil=True)(_signed_distance_scalar)
                elif name == "serial":
                    _COMPILED[name] = vectorize(_SIGNATURE, nopython=True, cache=True)(_signed_distance_scalar)
                else:
                    _COMPILED[name] = vectorize(_SIGNATURE, target="parallel", cache=True)(_signed_distance_scalar)
    return _COMPILED[name]


def compiled_signed_distance():
    """The signed distance (x, y, semi-axis x, semi-axis y) → float of :func:`distance_to_ellipse`
    as a numba-compiled scalar function, for other compiled kernels (``kernels.spread``)."""
    return _compiled("scalar")


def _evaluate(x, y, a, b):
    size = np.broadcast_shapes(np.shape(x), np.shape(y), np.shape(a), np.shape(b))
    n = int(np.prod(size)) if size else 1
    # Inside worker threads (e.g. Dask) the caller already runs in parallel: stay serial.
    if n >= PARALLEL_THRESHOLD and threading.current_thread() is threading.main_thread():
        return _compiled("parallel")(x, y, a, b)
    return _compiled("serial")(x, y, a, b)


def distance_to_ellipse(x, y, *, semi_axis_x, semi_axis_y):
    """Signed distance from points to an axis-aligned ellipse centred at the origin.

    Parameters
    ----------
    x, y : float or array_like
        Point coordinates (any consistent unit; g for the PE).
    semi_axis_x, semi_axis_y : float or array_like, keyword-only
        Semi-axes along x and y.  Values <= 0 mean a degenerate envelope (see the
        module docstring); the result is then <= 0.

    Returns
    -------
    ndarray or float
        Distance, positive inside the ellipse, negative outside, 0 on it; NaN where
        any input is NaN.  Broadcast shape of the inputs.
    """
    out = _evaluate(np.asarray(x, dtype=float), np.asarray(y, dtype=float),
                    np.asarray(semi_axis_x, dtype=float), np.asarray(semi_axis_y, dtype=float))
    if np.ndim(out) == 0:
        return float(out)
    return out


def performance_margin(a_brk, a_y, *, mu_x, mu_y, tan_grade, tan_cross):
    """Performance margin PM (g), seed Eq. 5: exact signed distance to the PE.

    .. math::

        PM = \\min_{(A^*_{brk}, A^*_Y) \\in PE}
             \\sqrt{(A^*_{brk} - A_{brk})^2 + (A^*_Y - A_Y)^2}

    with the PE the ellipse of semi-axes ``mu_x + tan_grade`` (braking axis) and
    ``mu_y + tan_cross`` (lateral axis), seed paper "The maximum deceleration is
    mu_x + tan(theta_s), and the maximum lateral acceleration is mu_y + tan(theta_b)";
    DESIGN §6.  PM > 0 inside (spare capability), < 0 outside.  The envelope is taken
    symmetric about both axes (as drawn in seed Fig. 1), so only |A_brk| and |A_y|
    matter.  Non-positive semi-axes (no capability, e.g. mu = 0 at full hydroplaning
    on a flat road) give PM = −(distance to the remaining segment/point) <= 0, so
    that H_P = 1.  The small-angle ground-plane form of the seed is used (the
    road-plane distinction for large grades is out of the seed's scope).

    Parameters
    ----------
    a_brk : float or array_like
        Required deceleration (g); 0 for steady cornering.
    a_y : float or array_like
        Required lateral acceleration (g), e.g. :func:`lateral_acceleration_g`.
    mu_x, mu_y : float or array_like, keyword-only
        Effective friction along the braking and lateral axes (-), >= 0.
    tan_grade : float or array_like, keyword-only
        tan(theta_s), positive heading uphill (DESIGN §3).
    tan_cross : float or array_like, keyword-only
        tan(theta_b), positive when the road is properly banked (DESIGN §3).

    Returns
    -------
    ndarray or float
        PM (g), the broadcast shape of all inputs; NaN where any input is NaN.

    Raises
    ------
    InvalidArgumentError
        A friction value is negative or infinite, or a slope / demand is infinite.

    Notes
    -----
    Throughput (shared 2-core Xeon VM, numba 0.68, float64, random points inside
    and outside): 7–8 million points per CPU-second for the kernel, about 6 million
    end to end with the argument checks; ~12 million points/s wall-clock on two
    threads on a quiet machine.  See docs/model.md.
    """
    mu_x = check_range("mu_x", mu_x, lower=0.0, allow_nan=True,
                        hint="effective friction is a non-negative ratio (e.g. 0.3-0.9)")
    mu_y = check_range("mu_y", mu_y, lower=0.0, allow_nan=True,
                        hint="effective friction is a non-negative ratio (e.g. 0.3-0.9)")
    tan_grade = check_range("tan_grade", tan_grade, allow_nan=True,
                             hint="pass the grade as a finite tangent (rise/run)")
    tan_cross = check_range("tan_cross", tan_cross, allow_nan=True,
                             hint="pass the cross-slope as a finite tangent (rise/run)")
    a_brk = check_range("a_brk", a_brk, allow_nan=True,
                         hint="pass the required deceleration in g as a finite number")
    a_y = check_range("a_y", a_y, allow_nan=True,
                       hint="pass the required lateral acceleration in g as a finite number")
    semi_brk = mu_x + tan_grade
    semi_lat = mu_y + tan_cross
    out = _evaluate(a_brk, a_y, semi_brk, semi_lat)
    if np.ndim(out) == 0:
        return float(out)
    return out
