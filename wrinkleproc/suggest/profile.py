"""The groove's cross-profile (pass 5): where its centre is, under any light.

A furrow z(x) across the line, lit by a distant light l and seen by a camera, shades as
(Lambert, small slopes) ``I(x) ~ rho (l_z - l_x z'(x) - l_z z'(x)^2 / 2)``: a term linear
in the slope (a directional light: one wall dark, the other lit) and one in its square
(a frontal flash: both walls dark, the floor and the shoulders lit).  So the relative
contrast across a line is fitted, chunk by chunk, by

    y(x) = c0 + a f(x - c) + b f(x - c)^2 - d g(x - c),   b <= 0, d >= 0,

with f the slope of a valley of scale s centred at c: a Gaussian valley
(``f = u exp(-u^2/2)``, u = (x - c)/s) or a valley with shoulders (the second derivative
of a Gaussian, as the paper's cross-section with its bulges), and g = exp(-u^2/2) a dark
line on the centre: a groove the photo does not resolve (its two dark walls blur into
one line) and the groove's own shadow (occlusion).  Without the g term an unresolved
groove under flat light is fitted by one lobe of f^2, a width off its centre.  Grid
search over the shape, s and c; c0, a, b, d by weighted linear least squares.  The fitted c is the groove's centre
(the darkest line is a wall, up to half a width off under side light); the fit's R^2 says
whether the line's neighbourhood looks like one furrow at all (hair and skin texture do
not); a / b says which light it saw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import map_coordinates, median_filter

SHAPES = ("valley", "shoulders")


@dataclass(frozen=True)
class CrossProfile:
    """Per point of the line (k,): offset (px, along the line's left normal (-t_y, t_x))
    of the groove's centre; per line: the median fit R^2, the median scale s (px), the
    median |a| / (|a| + |b|) (1 = directional light, 0 = frontal), the fraction of chunks
    whose best fit was physical (b <= 0) and the normals (k, 2)."""

    offset: np.ndarray
    r2: float
    scale_px: float
    directional: float
    physical: float
    normals: np.ndarray

    @property
    def quality(self) -> float:
        """R^2 x the fraction of physical fits, in [0, 1]: one furrow across the line (1) or
        not (a shoulder beside a groove, an edge, texture: near 0)."""
        return float(np.clip(self.r2, 0.0, 1.0) * self.physical)

    def centre(self, p: np.ndarray) -> np.ndarray:
        return p + self.offset[:, None] * self.normals


def normals_of(p: np.ndarray) -> np.ndarray:
    """(k, 2) unit left normals (-t_y, t_x) of a polyline (k, 2)."""
    t = np.gradient(p, axis=0) if len(p) > 1 else np.array([[1.0, 0.0]])
    t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    return np.column_stack([-t[:, 1], t[:, 0]])


def _slope(u: np.ndarray, shape: str) -> np.ndarray:
    g = np.exp(-0.5 * u * u)
    if shape == "valley":
        return u * g                    # z' of z = -exp(-u^2/2)
    return 0.5 * u * (3.0 - u * u) * g  # z' of z = -(1 - u^2) exp(-u^2/2)


def _fit_signed(M: np.ndarray, Yw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least squares of every chunk (rows of ``Yw``, (nc, m)) on the columns of
    each design ``M`` ((K, m, 4): 1, f, f^2, -g per grid point) with the darkening terms
    signed: b (f^2) <= 0 and d (-g) >= 0.  A chunk whose fit breaks a sign is refitted
    without the offending terms (the best of the admissible subsets).  Returns residual
    (K, nc), coefficients (K, nc, 4) and physical (K, nc) bool: either darkening term
    alone, with the slope term, has its sign right (the line is darker than its flanks, as
    a furrow is).  All grid points at once (batched 4x4 solves)."""
    K, nc = M.shape[0], len(Yw)
    yy = (Yw ** 2).sum(1)[None, :]
    G = np.einsum("kmi,kmj->kij", M, M)          # (K, 4, 4)
    rhs = np.einsum("nm,kmi->kni", Yw, M)         # (K, nc, 4)
    best_r = np.full((K, nc), np.inf)
    best_c = np.zeros((K, nc, 4))
    physical = np.zeros((K, nc), bool)
    for cols in ((0, 1, 2, 3), (0, 1, 2), (0, 1, 3), (0, 1)):
        ix = np.array(cols)
        Gs = G[:, ix[:, None], ix[None, :]] + 1e-12 * np.eye(len(ix))  # (K, q, q)
        rs = rhs[:, :, ix]                                           # (K, nc, q)
        cf = np.linalg.solve(Gs, np.swapaxes(rs, 1, 2))                # (K, q, nc)
        cf = np.swapaxes(cf, 1, 2)                                   # (K, nc, q)
        res = yy - (cf * rs).sum(2)
        full = np.zeros((K, nc, 4))
        full[:, :, ix] = cf
        ok = (full[:, :, 2] <= 0) & (full[:, :, 3] >= 0)
        if len(cols) == 3:
            physical |= ok
        take = ok & (res < best_r)
        best_r = np.where(take, res, best_r)
        best_c[take] = full[take]
    return best_r, best_c, physical


def fit_cross_profile(rel: np.ndarray, p: np.ndarray, width_px: float, *, chunk_px: float | None = None,
                      max_shift: float = 0.75) -> CrossProfile:
    """Fit the furrow model (module doc) across the line ``p`` ((k, 2) px, ~1 px apart) on
    the relative-contrast image ``rel``.  ``width_px`` is the groove width guessed from the
    filter scale; centres are searched within ``max_shift`` x that width of the line."""
    k = len(p)
    nrm = normals_of(p)
    W = max(float(width_px), 3.0)
    half = max(2.0 * W, 6.0)
    x = np.arange(-half, half + 1e-9, 0.5)
    pts = p[:, None, :] + x[None, :, None] * nrm[:, None, :]
    prof = map_coordinates(rel, [pts[..., 1].ravel(), pts[..., 0].ravel()], order=1,
                           mode="nearest").reshape(k, len(x))
    step = max(int(round(chunk_px or max(8.0, W))), 1)
    n_chunks = max(1, k // step)
    edges = np.linspace(0, k, n_chunks + 1).astype(int)
    Y = np.array([prof[a:b].mean(axis=0) for a, b in zip(edges[:-1], edges[1:])])  # (nc, m)
    wgt = np.exp(-0.5 * (x / (1.25 * W)) ** 2)
    sw = np.sqrt(wgt)
    Yw = Y * sw[None, :]
    ss = ((Y - (Y * wgt).sum(1, keepdims=True) / wgt.sum()) ** 2 * wgt).sum(1)
    cs = np.arange(-max_shift * W, max_shift * W + 1e-9, 0.25)
    scales = W * np.array([0.3, 0.4, 0.5, 0.65, 0.8])
    grid = [(shape, sc, c) for shape in SHAPES for sc in scales for c in cs]  # the search order
    U = (x[None, :] - np.array([g[2] for g in grid])[:, None]) / np.array([g[1] for g in grid])[:, None]  # (K, m)
    F = np.empty_like(U)
    for shape in SHAPES:
        rows = np.array([g[0] == shape for g in grid])
        F[rows] = _slope(U[rows], shape)
    M = np.stack([np.ones_like(U), F, F * F, -np.exp(-0.5 * U * U)], axis=2) * sw[None, :, None]  # (K, m, 4)
    res, coef, phys = _fit_signed(M, Yw)
    kbest = np.argmin(res, axis=0)  # first minimum: the search order decides ties
    j = np.arange(n_chunks)
    best_r = res[kbest, j]
    best = np.column_stack([np.array([grid[i][2] for i in kbest]), np.array([grid[i][1] for i in kbest]),
                            coef[kbest, j, 1], coef[kbest, j, 2], phys[kbest, j].astype(float)])  # c, s, a, b, phys
    r2 = 1.0 - best_r / np.maximum(ss, 1e-12)
    centres = 0.5 * (edges[:-1] + edges[1:])
    off = np.interp(np.arange(k), centres, best[:, 0])
    if k >= 5:
        off = median_filter(off, size=min(k // 2 * 2 - 1, 2 * step + 1), mode="nearest")
    a, b = np.abs(best[:, 2]), np.abs(best[:, 3])
    return CrossProfile(off, float(np.median(r2)), float(np.median(best[:, 1])),
                        float(np.median(a / np.maximum(a + b, 1e-12))), float(best[:, 4].mean()), nrm)
