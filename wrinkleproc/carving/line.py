"""One wrinkle's polyline on the scan with its shape functions: attenuation, influence
radius, the local refinement target and closest-point queries (method.md §2-§4).

All lengths in scan units; :class:`WrinkleLine` is built once per wrinkle and only read
afterwards.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from wrinkleproc import shape
from wrinkleproc.carving.strokes import Wrinkle3D
from wrinkleproc.proximity import in_box

TARGETS = ("graded", "width", "error")
DEFAULT_TARGET = "graded"
FLOOR_LEVEL = math.sqrt(2.0)  # where the floor binds, edges end in [floor/sqrt2, floor*sqrt2]
U_CORE = 2.0  # graded target: h = sqrt(W w0)/k for |u| = 2l/W <= U_CORE, growing outside


def grading(alpha: float, profile: str, bulge: str, u_core: float = U_CORE):
    """Growth factor G(u) >= 1 of the graded target (tabulated: u (n,), G (n,)).

    The linear-interpolation error of S over a segment of length h is about
    h^2/8 |S''| = h^2/8 * 4D/W^2 * |f''(u)| (f(u) = (u^2 - 1) exp(-alpha u^2), lobes scaled
    by the balanced factor).  With g(u) = max_{v >= u} |f''(v)| (an envelope, so a
    segment whose nearest point is at u is covered over its whole length),
    G(u) = 1 for u <= u_core (the profile's core, edges sqrt(W w0)/k = W/k at full width)
    and max(1, sqrt(g(0) / g(u))) beyond: edges there may grow as long as their error
    stays below the largest error of the core (g(0) = max |f''|, 2 (1 + alpha) at the
    centre for the paper profile).  G is 1 up to u_core, then about 2 (alpha = 0.5: 2.1 at
    u = 2, 3.0 at 3, 7.4 at 4) and unbounded where S vanishes."""
    u = np.linspace(0.0, 24.0, 4801)
    ex = np.exp(-alpha * u * u)
    fpp = np.abs(2.0 * ex * ((1 + alpha) - (5 * alpha + 2 * alpha**2) * u * u + 2 * alpha**2 * u**4))
    scale = shape.balance_factor(alpha, bulge) if profile == "balanced" else 1.0
    fpp = np.where(u > 1.0, fpp * max(1.0, scale), fpp)
    g = np.maximum.accumulate(fpp[::-1])[::-1]
    g = np.maximum(g, 1e-300)
    gc = float(g[0])
    G = np.where(u <= u_core, 1.0, np.sqrt(gc / g))
    return u, np.maximum(G, 1.0)


class WrinkleLine:
    """A wrinkle's polyline with its attenuation, radius and closest-point queries (scan units)."""

    def __init__(self, w: Wrinkle3D):
        self.w = w
        p = np.asarray(w.points, dtype=np.float64)
        self.a = p[:-1]
        self.d = p[1:] - p[:-1]
        self.seglen = np.linalg.norm(self.d, axis=1)
        self.dir = self.d / self.seglen[:, None]
        self.cum = np.r_[0.0, np.cumsum(self.seglen)]
        self.L = float(self.cum[-1])
        self.d0, self.w0 = w.depth, w.width
        self.r_max = float(shape.influence_radius(self.w0, self.w0, w.alpha))
        self.r_min = self.w0 / 2.0
        spacing = max(self.r_min / 2.0, self.L / 20000.0)
        nseg = np.maximum(np.ceil(self.seglen / spacing).astype(np.int64), 1)
        sid = np.repeat(np.arange(len(self.seglen)), nseg)
        start = np.repeat(np.cumsum(nseg) - nseg, nseg)
        frac = (np.arange(len(sid)) - start) / nseg[sid]
        samples = self.a[sid] + frac[:, None] * self.d[sid]
        self.samples = np.vstack([samples, p[-1:]])
        self.sample_seg = np.r_[sid, len(self.seglen) - 1]
        self.tree = cKDTree(self.samples)
        self.lo = p.min(axis=0)
        self.hi = p.max(axis=0)
        self.grade_u, self.grade_G = grading(w.alpha, w.profile, w.bulge)

    def W(self, lp):
        return shape.width_attenuation(lp, self.L, self.w0, self.w.A, self.w.B)

    def D(self, lp):
        return shape.depth_attenuation(lp, self.L, self.d0, self.w.A, self.w.B)

    def r(self, lp):
        return shape.influence_radius(self.W(lp), self.w0, self.w.alpha)

    def target(self, lp, l, k: float, floor: float, mode: str = DEFAULT_TARGET):
        """Local target edge length h at arc position ``lp`` and distance ``l`` (arrays);
        inf outside the influence region.  See docs/carving.md "Refinement target"."""
        W = self.W(lp)
        inside = l <= shape.influence_radius(W, self.w0, self.w.alpha)
        floor = FLOOR_LEVEL * floor  # stop at the halving level nearest the floor (docs)
        if mode == "width":
            h = np.maximum(floor, W / k)
        elif mode == "error":
            h = np.maximum(floor, np.sqrt(W * self.w0) / k)
        else:  # graded
            ok = W > 0
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.where(ok, 2.0 * l / np.where(ok, W, 1.0), np.inf)
            G = np.interp(np.minimum(u, self.grade_u[-1]), self.grade_u, self.grade_G)
            G[u >= self.grade_u[-1]] = np.inf
            with np.errstate(invalid="ignore"):
                h = np.where(ok, np.maximum(floor, np.sqrt(W * self.w0) / k * G), np.inf)
        return np.where(inside, h, np.inf)

    def segment_target(self, M: np.ndarray, e: np.ndarray, k: float, floor: float, mode: str = DEFAULT_TARGET):
        """Target h for segments with midpoints M (n, 3) and lengths e (n,): the minimum of
        :meth:`target` at the segment's nearest possible distance ``max(0, l(M) - e/2)`` and
        at l'(M) - e/2, l'(M), l'(M) + e/2 (conservative over the segment); inf if the
        segment cannot reach the region."""
        h = np.full(len(M), np.inf)
        if len(M) == 0:
            return h
        near = np.flatnonzero(self.near_box(M, self.r_max + e.max() / 2))
        if len(near) == 0:
            return h
        en = e[near]
        # the nearest sample's segment and its neighbours (nn=1): the distance found is within
        # half the samples' spacing of the exact one on any line; the same outputs as nn=2 on the samples
        dist, lp, *_ = self.project(M[near], self.r_max + en.max() / 2, nn=1)
        ok = np.isfinite(dist)
        near, dist, lp, en = near[ok], dist[ok], lp[ok], en[ok]
        l_eff = np.maximum(0.0, dist - en / 2)
        hh = np.minimum.reduce([self.target(lp + s * en / 2, l_eff, k, floor, mode) for s in (-1.0, 0.0, 1.0)])
        h[near] = hh
        return h

    def near_box(self, P: np.ndarray, margin: float) -> np.ndarray:
        """Mask of points inside the line's bounding box grown by ``margin``."""
        return in_box(P, self.lo - margin, self.hi + margin)

    def project(self, P: np.ndarray, upper: float, nn: int = 2):
        """Closest points on the line for points within ``upper`` (others: dist = inf).

        P : (N, 3). Returns dist (N,), lp (N,), C (N, 3), seg (N,) int, t (N,) in [0, 1].
        ``nn``: nearest line samples whose segments (and their neighbours) are searched;
        1 is enough for the refinement targets, the displacement uses 2.
        """
        N = len(P)
        dist = np.full(N, np.inf)
        lp = np.zeros(N)
        C = np.zeros((N, 3))
        seg = np.zeros(N, np.int64)
        tt = np.zeros(N)
        if N == 0:
            return dist, lp, C, seg, tt
        k = min(nn, len(self.samples))
        dd, ii = self.tree.query(P, k=k, distance_upper_bound=upper + self.r_min)
        dd = dd.reshape(N, k)
        ii = ii.reshape(N, k)
        near = np.flatnonzero(np.isfinite(dd[:, 0]))
        if len(near) == 0:
            return dist, lp, C, seg, tt
        Pn = P[near]
        ii = ii[near]
        ii = np.where(ii >= len(self.samples), ii[:, :1], ii)
        s0 = self.sample_seg[ii]  # (n, k)
        nseg = len(self.seglen)
        cand = np.concatenate([s0 - 1, s0, s0 + 1], axis=1).clip(0, nseg - 1)  # (n, 3k)
        best_d2 = np.full(len(near), np.inf)
        best_s = np.zeros(len(near), np.int64)
        best_t = np.zeros(len(near))
        inv = 1.0 / self.seglen**2
        px, py, pz = Pn[:, 0], Pn[:, 1], Pn[:, 2]
        for j in range(cand.shape[1]):
            s_ = cand[:, j]
            a = self.a[s_]
            d = self.d[s_]
            rx, ry, rz = px - a[:, 0], py - a[:, 1], pz - a[:, 2]
            t = np.clip((rx * d[:, 0] + ry * d[:, 1] + rz * d[:, 2]) * inv[s_], 0.0, 1.0)
            ex, ey, ez = rx - t * d[:, 0], ry - t * d[:, 1], rz - t * d[:, 2]
            d2 = ex * ex + ey * ey + ez * ez
            b = d2 < best_d2
            best_d2[b] = d2[b]
            best_s[b] = s_[b]
            best_t[b] = t[b]
        dist[near] = np.sqrt(best_d2)
        C[near] = self.a[best_s] + best_t[:, None] * self.d[best_s]
        seg[near] = best_s
        tt[near] = best_t
        lp[near] = self.cum[best_s] + best_t * self.seglen[best_s] - self.L / 2.0
        dist[dist > upper] = np.inf
        return dist, lp, C, seg, tt

    def height(self, P: np.ndarray, N: np.ndarray, *, with_depth: bool = False):
        """Displacement S_i at points P (M,3) with unit normals N (M,3).

        Returns (S (M,), inside (M,) bool) -- S = 0 outside the influence region; with
        ``with_depth`` also the full depth D(l') there (M,) (0 outside), the furrow's depth
        at its centre line at the same arc position."""
        S = np.zeros(len(P))
        inside = np.zeros(len(P), bool)
        D = np.zeros(len(P))
        box = np.flatnonzero(self.near_box(P, self.r_max))
        if len(box) == 0:
            return (S, inside, D) if with_depth else (S, inside)
        dist = np.full(len(P), np.inf)
        lp = np.zeros(len(P))
        C = np.zeros((len(P), 3))
        seg = np.zeros(len(P), np.int64)
        t = np.zeros(len(P))
        dist[box], lp[box], C[box], seg[box], t[box] = self.project(P[box], self.r_max)
        inside = np.isfinite(dist)
        inside[inside] = dist[inside] <= self.r(lp[inside])
        if not inside.any():
            return (S, inside, D) if with_depth else (S, inside)
        ix = np.flatnonzero(inside)
        v = P[ix] - C[ix]
        n = N[ix]
        b = np.cross(self.dir[seg[ix]], n)  # t x n ; negative component = viewer's left
        proj = np.einsum("ij,ij->i", v, b)
        side = -np.sign(proj)
        cap = ((seg[ix] == 0) & (t[ix] <= 0.0)) | ((seg[ix] == len(self.seglen) - 1) & (t[ix] >= 1.0))
        if cap.any():
            vt = v[cap] - np.einsum("ij,ij->i", v[cap], n[cap])[:, None] * n[cap]
            nv = np.linalg.norm(vt, axis=1)
            bn = np.linalg.norm(b[cap], axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = np.where((nv > 0) & (bn > 0), -proj[cap] / (nv * bn), 0.0)
            side[cap] = np.clip(frac, -1.0, 1.0)
        w = self.w
        D[ix] = self.D(lp[ix])
        S[ix] = shape.cross_section(dist[ix], self.W(lp[ix]), D[ix], w.alpha, w.bulge, w.profile, side)
        return (S, inside, D) if with_depth else (S, inside)
