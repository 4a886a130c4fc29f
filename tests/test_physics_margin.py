"""Performance margin, seed Eq. 5: exact signed distance to the PE ellipse."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from hydrorisk_gis import hydroplaning_potential, performance_margin
from hydrorisk_gis.errors import InvalidArgumentError
from hydrorisk_gis.kernels.margin import PARALLEL_THRESHOLD, distance_to_ellipse


def brute_force_signed_distance(x, y, a, b, samples=200_001):
    """Dense sampling of the ellipse (X, Y) = (a cos t, b sin t), then a bounded 1-D
    refinement of t around the best sample; sign from the implicit equation."""
    t = np.linspace(0.0, 2.0 * np.pi, samples)
    d = np.hypot(a * np.cos(t) - x, b * np.sin(t) - y)
    k = int(np.argmin(d))
    step = t[1] - t[0]

    def dist2(tt):  # squared distance: smooth at the minimum, unlike the distance
        return (a * math.cos(tt) - x) ** 2 + (b * math.sin(tt) - y) ** 2

    res = minimize_scalar(dist2, bounds=(t[k] - 2 * step, t[k] + 2 * step), method="bounded",
                          options={"xatol": 1e-15, "maxiter": 1000})
    best = min(math.sqrt(res.fun), d[k])
    inside = (x / a) ** 2 + (y / b) ** 2 < 1.0
    return best if inside else -best


def _random_cases(rng, n):
    """Random ellipses (some very flat) and points, half inside and half outside."""
    cases = []
    for k in range(n):
        a, b = rng.uniform(0.05, 1.2, 2)
        if k % 4 == 1:
            b = a * rng.choice([1e-2, 1e-3, 1e-4])  # very flat envelopes
        if k % 4 == 2:
            a = b * rng.choice([1e-2, 1e-3])
        theta = rng.uniform(0, 2 * np.pi)
        r = rng.uniform(0.0, 1.0) if k % 2 == 0 else rng.uniform(1.0, 3.0)
        cases.append((r * a * math.cos(theta), r * b * math.sin(theta), a, b))
    return cases


def test_against_brute_force_inside_and_outside():
    rng = np.random.default_rng(20240611)
    cases = _random_cases(rng, 160)
    x, y, a, b = (np.array(c) for c in zip(*cases))
    pm = performance_margin(x, y, mu_x=a, mu_y=b, tan_grade=0.0, tan_cross=0.0)
    ref = np.array([brute_force_signed_distance(*c) for c in cases])
    inside = ref > 0
    assert inside.sum() == len(cases) // 2
    np.testing.assert_allclose(pm, ref, rtol=0, atol=1e-9)


def test_points_near_the_envelope_and_far_away():
    rng = np.random.default_rng(7)
    a, b = 0.7, 0.45
    theta = rng.uniform(0, 2 * np.pi, 40)
    scale = np.concatenate([1 + rng.uniform(-1e-6, 1e-6, 20), rng.uniform(3, 50, 20)])
    x, y = scale * a * np.cos(theta), scale * b * np.sin(theta)
    pm = distance_to_ellipse(x, y, semi_axis_x=a, semi_axis_y=b)
    ref = np.array([brute_force_signed_distance(xi, yi, a, b) for xi, yi in zip(x, y)])
    np.testing.assert_allclose(pm, ref, rtol=0, atol=1e-9)


def test_grade_and_cross_slope_enter_the_semi_axes():
    # semi-axes 0.5 + 0.1 = 0.6 (braking) and 0.4 - 0.1 = 0.3 (lateral)
    pm = performance_margin(0.0, 0.2, mu_x=0.5, mu_y=0.4, tan_grade=0.1, tan_cross=-0.1)
    assert pm == pytest.approx(0.1, abs=1e-15)  # minor vertex is the closest point
    pm = performance_margin(0.7, 0.0, mu_x=0.5, mu_y=0.4, tan_grade=0.1, tan_cross=-0.1)
    assert pm == pytest.approx(-0.1, abs=1e-15)


def test_on_axes_analytic():
    a, b = 0.8, 0.5  # a > b: x is the major axis
    # on the minor axis, inside and outside: the vertex (0, b) is closest
    assert distance_to_ellipse(0.0, 0.2, semi_axis_x=a, semi_axis_y=b) == pytest.approx(0.3)
    assert distance_to_ellipse(0.0, -0.9, semi_axis_x=a, semi_axis_y=b) == pytest.approx(-0.4)
    # on the major axis outside, and inside beyond the evolute cusp x_c = a - b²/a
    assert distance_to_ellipse(1.1, 0.0, semi_axis_x=a, semi_axis_y=b) == pytest.approx(-0.3)
    x_c = a - b * b / a
    assert distance_to_ellipse(x_c + 0.05, 0.0, semi_axis_x=a, semi_axis_y=b) == pytest.approx(
        a - (x_c + 0.05))
    # inside, between centre and cusp: closest point off-axis, d = b*sqrt(1 - x²/(a²-b²))
    x = 0.3
    expected = b * math.sqrt(1 - x * x / (a * a - b * b))
    assert distance_to_ellipse(x, 0.0, semi_axis_x=a, semi_axis_y=b) == pytest.approx(expected, abs=1e-14)
    assert distance_to_ellipse(-x, 0.0, semi_axis_x=a, semi_axis_y=b) == pytest.approx(expected, abs=1e-14)
    # same with the axes swapped (lateral semi-axis larger)
    assert distance_to_ellipse(0.0, x, semi_axis_x=b, semi_axis_y=a) == pytest.approx(expected, abs=1e-14)


@pytest.mark.parametrize("tiny", [1e-6, 1e-10, 1e-14])
def test_just_off_the_axes_is_continuous(tiny):
    # the distance function is 1-Lipschitz: moving the point by `tiny` off an axis
    # changes PM by at most `tiny` (a cancellation near s = -1 once broke this by 1e-4)
    a, b = 0.8, 0.5
    for x in (0.1, 0.3, 0.6, 0.9):
        on = distance_to_ellipse(x, 0.0, semi_axis_x=a, semi_axis_y=b)
        assert abs(distance_to_ellipse(x, tiny, semi_axis_x=a, semi_axis_y=b) - on) <= tiny + 1e-15
    for y in (0.1, 0.45, 0.7):
        on = distance_to_ellipse(0.0, y, semi_axis_x=a, semi_axis_y=b)
        assert abs(distance_to_ellipse(tiny, y, semi_axis_x=a, semi_axis_y=b) - on) <= tiny + 1e-15


def test_centre_and_circle():
    assert performance_margin(0.0, 0.0, mu_x=0.6, mu_y=0.4, tan_grade=0, tan_cross=0) == pytest.approx(0.4)
    assert performance_margin(0.0, 0.0, mu_x=0.3, mu_y=0.9, tan_grade=0, tan_cross=0) == pytest.approx(0.3)
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-2, 2, (2, 500))
    pm = distance_to_ellipse(x, y, semi_axis_x=0.75, semi_axis_y=0.75)
    np.testing.assert_allclose(pm, 0.75 - np.hypot(x, y), atol=1e-15)


def test_symmetry():
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-1, 1, (2, 1000))
    base = distance_to_ellipse(x, y, semi_axis_x=0.6, semi_axis_y=0.35)
    for sx, sy in [(-1, 1), (1, -1), (-1, -1)]:
        np.testing.assert_array_equal(
            distance_to_ellipse(sx * x, sy * y, semi_axis_x=0.6, semi_axis_y=0.35), base)


@pytest.mark.parametrize("mu_x,tan_grade,mu_y,tan_cross,point,expected", [
    # no braking capability: envelope is the segment x = 0, |y| <= 0.5
    (0.0, 0.0, 0.5, 0.0, (0.0, 0.3), 0.0),
    (0.0, 0.0, 0.5, 0.0, (0.2, 0.7), -math.hypot(0.2, 0.2)),
    # adverse cross-slope larger than friction: no lateral capability
    (0.4, 0.0, 0.05, -0.1, (0.1, 0.2), -0.2),
    (0.4, 0.0, 0.05, -0.1, (0.6, 0.0), -0.2),
    # both gone: the envelope is the origin
    (0.0, -0.1, 0.0, 0.0, (0.3, 0.4), -0.5),
])
def test_degenerate_envelopes(mu_x, tan_grade, mu_y, tan_cross, point, expected):
    pm = performance_margin(*point, mu_x=mu_x, mu_y=mu_y, tan_grade=tan_grade, tan_cross=tan_cross)
    assert pm <= 0.0
    assert pm == pytest.approx(expected, abs=1e-15)
    assert hydroplaning_potential(pm) == 1.0


def test_broadcast_vehicle_wft_cells():
    mu = np.array([[0.8, 0.5, 0.3], [0.7, 0.4, 0.1]])[:, :, None]  # (V=2, W=3, 1)
    a_y = np.linspace(0.0, 0.4, 5)  # 5 cells
    pm = performance_margin(0.0, a_y, mu_x=mu, mu_y=mu, tan_grade=0.0, tan_cross=-0.02)
    assert pm.shape == (2, 3, 5)
    # lateral axis is the minor one: its vertex is closest, PM = (mu - 0.02) - a_y
    np.testing.assert_allclose(pm, (mu - 0.02) - a_y, atol=1e-15)


def test_nan_passes_through_and_errors():
    pm = performance_margin(np.array([0.1, np.nan]), 0.1, mu_x=0.5, mu_y=0.5,
                            tan_grade=0.0, tan_cross=0.0)
    assert np.isnan(pm[1]) and pm[0] > 0
    with pytest.raises(InvalidArgumentError, match="mu_x"):
        performance_margin(0.0, 0.1, mu_x=-0.1, mu_y=0.5, tan_grade=0.0, tan_cross=0.0)
    with pytest.raises(InvalidArgumentError, match="a_y"):
        performance_margin(0.0, np.inf, mu_x=0.1, mu_y=0.5, tan_grade=0.0, tan_cross=0.0)


def test_parallel_serial_and_threaded_paths_agree():
    rng = np.random.default_rng(11)
    n = PARALLEL_THRESHOLD + 1000
    x, y = rng.uniform(-1, 1, (2, n))
    a, b = rng.uniform(0.05, 1, (2, n))
    main = distance_to_ellipse(x, y, semi_axis_x=a, semi_axis_y=b)
    out = {}
    worker = threading.Thread(target=lambda: out.setdefault(
        "r", distance_to_ellipse(x, y, semi_axis_x=a, semi_axis_y=b)))
    worker.start()
    worker.join()
    np.testing.assert_array_equal(main, out["r"])
    small = distance_to_ellipse(x[:100], y[:100], semi_axis_x=a[:100], semi_axis_y=b[:100])
    np.testing.assert_array_equal(small, main[:100])


def test_near_axis_points_against_brute_force():
    rng = np.random.default_rng(99)
    cases = []
    for k in range(30):
        a, b = rng.uniform(0.1, 1.0, 2)
        tiny = [1e-8, 1e-11, 1e-13][k % 3]
        if k % 2:
            cases.append((rng.uniform(-1.3, 1.3) * a, tiny, a, b))
        else:
            cases.append((tiny, rng.uniform(-1.3, 1.3) * b, a, b))
    x, y, a, b = (np.array(c) for c in zip(*cases))
    pm = distance_to_ellipse(x, y, semi_axis_x=a, semi_axis_y=b)
    ref = np.array([brute_force_signed_distance(*c) for c in cases])
    np.testing.assert_allclose(pm, ref, rtol=0, atol=1e-9)
