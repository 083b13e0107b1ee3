"""The wrinkle's shape functions (method.md §2-§3), as pure vectorised numpy functions.

Notation (method.md §2): a wrinkle is a 3D polyline of length ``L``; ``lp`` (l') is the
arc-length position of a point's closest point on the line, measured from the line's
midpoint (``-L/2`` at the first drawn point); ``l`` is the distance to the line.

* :func:`depth_attenuation` -- DAF ``D(l')`` with **Erratum 1** (third denominator
  ``L - 2 xi``) and guards for empty branches (``A = 0`` or ``B = 100``).
* :func:`width_attenuation` -- WAF ``W(l')``, the same formula with ``w0``.
* :func:`cross_section` -- CSCF ``S(l) = D (u^2 - 1) exp(-alpha u^2)``, ``u = 2 l / W``;
  ``S = 0`` where ``W -> 0``; bulges on both sides, only the left or only the right
  (side convention below); ``profile="balanced"`` scales the bulge lobes so the
  cross-section integral is zero (zero crossings stay at ``+-W/2``).
* :func:`influence_radius` -- ``r(l') = W(l')/2 sqrt(-ln eps / alpha) + delta`` (§3).
* :func:`net_volume_per_length` -- exact ``integral S dl`` (**Erratum 3**).
* :func:`net_volume` -- exact ``integral integral S dl dl'`` over the whole wrinkle.

**Side convention.** ``side`` is +1 on the viewer's LEFT of the walking direction (first
to last point, surface seen from outside) and -1 on the right.  With ``C`` the closest
point, ``t`` the tangent and ``n`` the outward normal, ``sign((P - C) . (t x n))`` is
NEGATIVE on the left (surface facing +z, stroke walking +x: left is +y, ``t x n = -y``),
so ``side = -sign((P - C) . (t x n))``.  ``side`` may be fractional in ``[-1, 1]``
(the round end caps use the cosine of the angle to the side direction, so that a
one-sided bulge fades continuously around a cap instead of stepping on the line's
extension); the one-sided bulge weight is ``(1 + side)/2`` for "left" and
``(1 - side)/2`` for "right".
"""

from __future__ import annotations

import math

import numpy as np

EPS = 1e-3  # method.md §3: |S| below eps*D is negligible
BULGES = ("both", "left", "right")
PROFILES = ("paper", "balanced")


def parameter_errors(alpha: float, A: float, B: float) -> list[tuple[str, str, str]]:
    """The method's rules on a wrinkle's shape parameters, in one place: α in (0, 1)
    (method.md §2) and 0 ≤ A ≤ B ≤ 100 (**Erratum 2**: the paper's crow's-feet A = 30,
    B = 0 means A = 0, B = 30).  Returns (code, what is wrong, fix) per broken rule."""
    out = []
    if not 0.0 < alpha < 1.0:
        out.append(("alpha-range", f"alpha = {alpha:g} is outside (0, 1).",
                    "use alpha between 0 and 1 exclusive (paper default 0.5; smaller gives taller bulges)."))
    if not (0.0 <= A <= 100.0 and 0.0 <= B <= 100.0):
        out.append(("ab-range", f"A = {A:g}, B = {B:g} must be percentages in [0, 100].", "use 0 <= A <= B <= 100."))
    elif A > B:
        hint = ""
        if B == 0:
            hint = (f" (the paper's crow's-feet example A = 30, B = 0 most likely means A = 0, B = 30: "
                    f"try A = 0, B = {A:g})")
        out.append(("a-greater-than-b", f"A = {A:g} is greater than B = {B:g}; the depth would divide by zero.",
                    f"use 0 <= A <= B <= 100{hint}."))
    return out


def _attenuation(lp, L: float, v0: float, A: float, B: float) -> np.ndarray:
    lp = np.asarray(lp, dtype=np.float64)
    L = float(L)
    if L <= 0:
        return np.zeros_like(lp)
    eta = -L / 2 + A / 100.0 * L
    xi = -L / 2 + B / 100.0 * L
    x = np.clip(lp, -L / 2, L / 2)
    out = np.full_like(x, float(v0))
    d1 = L + 2 * eta  # = 2 A% L: zero only when the first branch is empty (A = 0)
    if d1 > 0:
        m = x < eta
        out[m] = v0 * np.cos(np.pi * (x[m] - eta) / d1)
    d3 = L - 2 * xi  # Erratum 1 (the paper prints L + 2 xi); zero only when B = 100
    if d3 > 0:
        m = x > xi
        out[m] = v0 * np.cos(np.pi * (x[m] - xi) / d3)
    out = np.maximum(out, 0.0)  # cos reaches exactly 0 at the ends; round-off only
    return out


def depth_attenuation(lp, L: float, d0: float, A: float = 20.0, B: float = 80.0) -> np.ndarray:
    """DAF ``D(l')`` (method.md §2 with Erratum 1).

    lp : (...) float, arc-length position from the line's midpoint (clipped to [-L/2, L/2])
    L  : line length; d0 : maximum depth; A, B : percentages, 0 <= A <= B <= 100.
    Returns (...) float, 0 at both ends unless A = 0 (start) / B = 100 (end).
    """
    return _attenuation(lp, L, d0, A, B)


def width_attenuation(lp, L: float, w0: float, A: float = 20.0, B: float = 80.0) -> np.ndarray:
    """WAF ``W(l')``: the DAF formula with ``w0`` (so D/W = d0/w0 all along)."""
    return _attenuation(lp, L, w0, A, B)


def _G(x: float, alpha: float) -> float:
    """``G(x) = integral_0^x (u^2 - 1) exp(-alpha u^2) du`` (x may be inf).  ``math.erf``: only
    scalars come here, and scipy.special's import (0.2 s) would be the validate job's costliest."""
    sa = math.sqrt(alpha)
    c = math.sqrt(math.pi) * (1.0 / (4 * alpha * sa) - 1.0 / (2 * sa))
    tail = 0.0 if math.isinf(x) else x * math.exp(-alpha * x * x) / (2 * alpha)
    return c * math.erf(sa * x) - tail


def lobe_integrals(alpha: float) -> tuple[float, float]:
    """(furrow, one_lobe) integrals over u of ``(u^2-1) exp(-alpha u^2)``: furrow over
    |u| < 1 (negative), one bulge lobe over u > 1 (positive)."""
    g1 = _G(1.0, alpha)
    ginf = _G(math.inf, alpha)
    return 2 * g1, ginf - g1


def balance_factor(alpha: float, bulge: str = "both") -> float:
    """Scale of the bulge lobes that makes the cross-section integral zero."""
    furrow, lobe = lobe_integrals(alpha)
    nlobes = 2 if bulge == "both" else 1
    return -furrow / (nlobes * lobe)


def cross_section(l, W, D, alpha: float, bulge: str = "both", profile: str = "paper", side=None) -> np.ndarray:
    """CSCF ``S(l)`` (method.md §2): height along the outward normal (negative = into skin).

    l     : (...) float, distance to the line (its sign is ignored when ``side`` is given;
            otherwise ``l > 0`` is taken as the viewer's left, see module docstring)
    W, D  : (...) float (broadcast), local width W(l') and depth D(l')
    alpha : in (0, 1); bulge : "both" | "left" | "right"; profile : "paper" | "balanced"
    side  : optional (...) float in [-1, 1], +1 = left, -1 = right (fractional in caps)
    Returns (...) float; 0 where W <= 0.
    """
    if bulge not in BULGES:
        raise ValueError(f"bulge must be one of {BULGES}, got {bulge!r}")
    if profile not in PROFILES:
        raise ValueError(f"profile must be one of {PROFILES}, got {profile!r}")
    l = np.asarray(l, dtype=np.float64)
    W = np.asarray(W, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64)
    if side is None:
        side = np.where(l >= 0, 1.0, -1.0)
    side = np.asarray(side, dtype=np.float64)
    ok = W > 0
    Wsafe = np.where(ok, W, 1.0)
    u2 = (2.0 * l / Wsafe) ** 2
    s = (u2 - 1.0) * np.exp(-alpha * u2)
    lobe = u2 > 1.0
    scale = 1.0
    if bulge == "left":
        wgt = np.clip((1.0 + side) / 2.0, 0.0, 1.0)
    elif bulge == "right":
        wgt = np.clip((1.0 - side) / 2.0, 0.0, 1.0)
    else:
        wgt = 1.0
    if profile == "balanced":
        scale = balance_factor(alpha, bulge)
    s = np.where(lobe, s * wgt * scale, s)
    return np.where(ok, D * s, 0.0)


def influence_radius(W, w0: float, alpha: float, eps: float = EPS) -> np.ndarray:
    """``r(l') = W(l')/2 sqrt(-ln eps / alpha) + delta``, ``delta = w0/2`` (method.md §3).

    W : (...) float local width (from :func:`width_attenuation`). Returns (...) float.
    """
    W = np.asarray(W, dtype=np.float64)
    return W / 2.0 * math.sqrt(-math.log(eps) / alpha) + w0 / 2.0


def net_volume_per_length(D, W, alpha: float, profile: str = "paper", bulge: str = "both") -> np.ndarray:
    """Exact ``integral S dl`` across the wrinkle (Erratum 3), (...) float.

    both/paper: ``D W sqrt(pi) (1 - 2 alpha) / (4 alpha^1.5)``; one-sided: furrow plus one
    lobe; balanced: 0.
    """
    D = np.asarray(D, dtype=np.float64)
    W = np.asarray(W, dtype=np.float64)
    if profile == "balanced":
        return np.zeros(np.broadcast(D, W).shape)
    furrow, lobe = lobe_integrals(alpha)
    nlobes = 2 if bulge == "both" else 1
    return D * (W / 2.0) * (furrow + nlobes * lobe)


def attenuation_square_integral(L: float, A: float, B: float) -> float:
    """``integral (D(l')/d0)^2 dl'`` over [-L/2, L/2] (each cosine branch contributes half its length)."""
    eta = -L / 2 + A / 100.0 * L
    xi = -L / 2 + B / 100.0 * L
    return (xi - eta) + (eta + L / 2) / 2.0 + (L / 2 - xi) / 2.0


def net_volume(L: float, d0: float, w0: float, alpha: float, A: float, B: float,
               profile: str = "paper", bulge: str = "both") -> float:
    """Exact volume change of the whole wrinkle along its length (end caps excluded),
    ``integral net_volume_per_length(D(l'), W(l')) dl'``."""
    return float(net_volume_per_length(d0, w0, alpha, profile, bulge)) * attenuation_square_integral(L, A, B)
