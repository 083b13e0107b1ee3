"""Shape functions (method.md §2-§3) against closed forms and numerical integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from wrinkleproc.shape import (
    attenuation_square_integral,
    cross_section,
    depth_attenuation,
    influence_radius,
    net_volume,
    net_volume_per_length,
    width_attenuation,
)


def test_cross_section_landmarks():
    D, W, a = 0.4, 1.2, 0.5
    assert cross_section(0.0, W, D, a) == pytest.approx(-D)
    assert cross_section(W / 2, W, D, a) == pytest.approx(0.0, abs=1e-15)
    assert cross_section(-W / 2, W, D, a) == pytest.approx(0.0, abs=1e-15)
    # bulge peak at u^2 = 1 + 1/alpha, height D e^{-(1+alpha)} / alpha (0.446 D at 0.5)
    l_peak = W / 2 * math.sqrt(1 + 1 / a)
    assert cross_section(l_peak, W, D, a) == pytest.approx(D * math.exp(-1.5) / 0.5)
    assert cross_section(l_peak, W, D, a) / D == pytest.approx(0.446, abs=1e-3)
    l = np.linspace(0, 3 * W, 3001)
    assert cross_section(l, W, D, a).max() == pytest.approx(D * math.exp(-1.5) / 0.5, rel=1e-5)
    assert cross_section(W / 2 * math.sqrt(5.0), W, D, 0.25) / D == pytest.approx(1.15, abs=0.01)


def test_w_to_zero_gives_zero_not_nan():
    s = cross_section(np.array([0.0, 0.1, 1.0]), np.zeros(3), np.zeros(3), 0.5)
    assert np.all(s == 0) and np.all(np.isfinite(s))


@pytest.mark.parametrize("A,B", [(20, 80), (0, 100), (0, 30), (50, 50), (0, 0), (100, 100), (30, 70)])
def test_depth_attenuation_ends_plateau_and_c1(A, B):
    L, d0 = 40.0, 0.4
    eta, xi = -L / 2 + A * L / 100, -L / 2 + B * L / 100
    lp = np.linspace(-L / 2, L / 2, 40001)
    D = depth_attenuation(lp, L, d0, A, B)
    assert np.all(np.isfinite(D)) and D.min() >= 0 and D.max() <= d0 + 1e-15
    # 0 at an end unless that end's branch is empty (A = 0: start; B = 100: end)
    assert D[0] == pytest.approx(d0 if A == 0 else 0.0, abs=1e-12)
    assert D[-1] == pytest.approx(d0 if B == 100 else 0.0, abs=1e-12)
    plateau = (lp >= eta) & (lp <= xi)
    assert np.all(D[plateau] == d0)
    # C1: no jump in the finite-difference slope anywhere (Erratum 1: the paper's L + 2 xi jumps)
    slope = np.diff(D) / np.diff(lp)
    assert np.abs(np.diff(slope)).max() < 1e-3
    assert np.allclose(width_attenuation(lp, L, 1.2, A, B), D / d0 * 1.2, rtol=1e-12, atol=1e-15)


def test_erratum1_default_reaches_zero_at_the_end():
    L = 50.0
    # the paper's printed L + 2 xi would leave 92% depth at the end for B = 80
    xi = -L / 2 + 0.8 * L
    paper = math.cos(math.pi * (L / 2 - xi) / (L + 2 * xi))
    assert paper == pytest.approx(0.92, abs=0.01)
    assert depth_attenuation(L / 2, L, 1.0, 20, 80) == pytest.approx(0.0, abs=1e-12)


def test_limiting_cases():
    L = 10.0
    lp = np.linspace(-5, 5, 101)
    d = depth_attenuation(lp, L, 1.0, 0, 0)  # deepest at the start, fading to 0 at the end
    assert d[0] == 1.0 and d[-1] == pytest.approx(0, abs=1e-12) and np.all(np.diff(d) <= 1e-15)
    d = depth_attenuation(lp, L, 1.0, 100, 100)  # growing to deepest at the end
    assert d[0] == pytest.approx(0, abs=1e-12) and d[-1] == 1.0 and np.all(np.diff(d) >= -1e-15)
    assert np.all(depth_attenuation(lp, L, 1.0, 0, 100) == 1.0)


@pytest.mark.parametrize("alpha", [0.25, 0.3, 0.5, 0.8])
@pytest.mark.parametrize("bulge", ["both", "left", "right"])
@pytest.mark.parametrize("profile", ["paper", "balanced"])
def test_net_volume_per_length_matches_numerical_integral(alpha, bulge, profile):
    D, W = 0.7, 1.3
    f = lambda l: float(cross_section(l, W, D, alpha, bulge, profile))  # noqa: E731  (l > 0 = left)
    num = quad(f, -60, 60, points=[-W / 2, W / 2], limit=500)[0]
    assert net_volume_per_length(D, W, alpha, profile, bulge) == pytest.approx(num, abs=1e-9)
    if profile == "paper" and bulge == "both":
        closed = D * W * math.sqrt(math.pi) * (1 - 2 * alpha) / (4 * alpha**1.5)  # Erratum 3
        assert num == pytest.approx(closed, abs=1e-9)


def test_erratum3_numbers_and_balanced_zero_crossings():
    assert net_volume_per_length(1.0, 1.0, 0.25) == pytest.approx(1.77, abs=0.01)
    assert net_volume_per_length(1.0, 1.0, 0.5) == pytest.approx(0.0, abs=1e-12)
    assert net_volume_per_length(1.0, 1.0, 0.8) < 0
    for a in (0.3, 0.8):
        W = 1.2
        assert cross_section(W / 2, W, 0.4, a, profile="balanced") == pytest.approx(0.0, abs=1e-15)
        assert cross_section(0.0, W, 0.4, a, profile="balanced") == pytest.approx(-0.4)
        # furrow unchanged, lobes scaled
        l = np.linspace(-0.59, 0.59, 11)
        assert np.allclose(cross_section(l, W, 0.4, a, profile="balanced"), cross_section(l, W, 0.4, a))


def test_one_sided_bulge_side_argument():
    W, D = 1.2, 0.4
    l = np.array([1.0, 1.0])
    side = np.array([1.0, -1.0])  # +1 = viewer's left
    left = cross_section(l, W, D, 0.5, "left", side=side)
    right = cross_section(l, W, D, 0.5, "right", side=side)
    assert left[0] > 0 and left[1] == 0 and right[1] > 0 and right[0] == 0
    # the furrow is on both sides whatever the bulge
    assert cross_section(0.2, W, D, 0.5, "left", side=-1.0) == cross_section(0.2, W, D, 0.5)


def test_influence_radius():
    w0 = 1.2
    assert influence_radius(w0, w0, 0.5) == pytest.approx(2.36 * w0, abs=0.01)
    # |S| at the border below eps * D, and the border without delta would still be ~1.3 %
    for a in (0.3, 0.5, 0.8):
        r = influence_radius(w0, w0, a)
        # (u^2 - 1) lifts the border value a little above eps at small alpha (1.4e-3 at 0.3)
        assert abs(cross_section(r, w0, 1.0, a)) < (1e-3 if a >= 0.5 else 1.5e-3)
    r_no_delta = influence_radius(w0, w0, 0.5) - w0 / 2
    assert abs(cross_section(r_no_delta, w0, 1.0, 0.5)) == pytest.approx(0.013, abs=0.002)
    assert influence_radius(0.0, w0, 0.5) == pytest.approx(w0 / 2)


@settings(max_examples=60, deadline=None)
@given(L=st.floats(1, 200), A=st.floats(0, 100), B=st.floats(0, 100))
def test_attenuation_square_integral_numerical(L, A, B):
    A, B = min(A, B), max(A, B)
    lp = np.linspace(-L / 2, L / 2, 20001)
    f = depth_attenuation(lp, L, 1.0, A, B)
    assert np.all(np.isfinite(f)) and f.min() >= 0
    num = np.trapezoid(f**2, lp)
    assert attenuation_square_integral(L, A, B) == pytest.approx(num, rel=1e-3, abs=1e-3 * L)


def test_net_volume_whole_wrinkle():
    L, d0, w0, a = 30.0, 0.4, 1.2, 0.3
    lp = np.linspace(-L / 2, L / 2, 20001)
    D = depth_attenuation(lp, L, d0, 20, 80)
    W = width_attenuation(lp, L, w0, 20, 80)
    num = np.trapezoid(net_volume_per_length(D, W, a), lp)
    assert net_volume(L, d0, w0, a, 20, 80) == pytest.approx(num, rel=1e-4)
