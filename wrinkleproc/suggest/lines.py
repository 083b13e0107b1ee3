"""Line tracing (pass 3): skeleton pieces, linking, end tracking, resampling.

Polylines are (k, 2) float64 arrays of photo px (x, y), about 1 px apart unless said.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import convolve, map_coordinates

_NB = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def skeleton_paths(skel: np.ndarray) -> list[np.ndarray]:
    """Split a skeleton at its junctions and trace the 8-connected pieces.

    skel : (h, w) bool.  Returns a list of (k, 2) int arrays of (row, col), k >= 2.
    (Loops over skeleton pixels only, a few thousand at most.)
    """

    sk = skel.astype(np.uint8)
    nb = convolve(sk, np.ones((3, 3), np.uint8), mode="constant") - 1
    sk = sk.astype(bool) & ~((nb >= 3) & sk.astype(bool))  # drop junction pixels
    h, w = sk.shape
    seen = np.zeros_like(sk)
    nbc = convolve(sk.astype(np.uint8), np.ones((3, 3), np.uint8), mode="constant") - 1
    paths = []
    starts = list(zip(*np.nonzero(sk & (nbc <= 1))))  # ends (and isolated points)
    rest = list(zip(*np.nonzero(sk)))
    for r0, c0 in starts + rest:  # ends first; loops are picked up from any pixel
        if seen[r0, c0]:
            continue
        path = [(r0, c0)]
        seen[r0, c0] = True
        r, c = r0, c0
        while True:
            nxt = None
            for dr, dc in _NB:
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and sk[rr, cc] and not seen[rr, cc]:
                    if nxt is None or (dr == 0 or dc == 0):  # prefer 4-neighbours
                        nxt = (rr, cc)
            if nxt is None:
                break
            seen[nxt] = True
            path.append(nxt)
            r, c = nxt
        if len(path) >= 2:
            paths.append(np.array(path, dtype=np.int64))
    return paths


def length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def end_dir(p: np.ndarray, at_end: bool, k: int = 6) -> np.ndarray:
    """Unit direction pointing out of the polyline at its end (at_end) or start."""
    q = p[-min(len(p), k):] if at_end else p[:min(len(p), k)][::-1]
    d = q[-1] - q[0]
    n = np.linalg.norm(d)
    return d / n if n > 0 else np.zeros(2)


def link_paths(paths: list[np.ndarray], gap_px: float, angle_deg: float) -> list[np.ndarray]:
    """Greedily join polylines ((k, 2) float xy) whose ends are within ``gap_px`` and whose
    end directions and connecting segment agree within ``angle_deg``."""
    paths = [p.astype(float) for p in paths]
    cos_t = math.cos(math.radians(angle_deg))
    changed = True
    while changed and len(paths) > 1:
        changed = False
        best = None
        for i in range(len(paths)):
            for j in range(len(paths)):
                if i == j:
                    continue
                for ei in (True, False):
                    for sj in (True, False):
                        a = paths[i][-1] if ei else paths[i][0]
                        b = paths[j][0] if sj else paths[j][-1]
                        gap = float(np.linalg.norm(b - a))
                        if gap > gap_px:
                            continue
                        da = end_dir(paths[i], ei)
                        db = -end_dir(paths[j], not sj)  # direction entering j at b
                        if da @ db < cos_t:
                            continue
                        if gap > 1.5:
                            g = (b - a) / gap
                            if g @ da < cos_t or g @ db < cos_t:
                                continue
                        if best is None or gap < best[0]:
                            best = (gap, i, j, ei, sj)
        if best is not None:
            _, i, j, ei, sj = best
            pi = paths[i] if ei else paths[i][::-1]
            pj = paths[j] if sj else paths[j][::-1]
            merged = np.vstack([pi, pj])
            paths = [p for k, p in enumerate(paths) if k not in (i, j)] + [merged]
            changed = True
    return paths


def sample(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return map_coordinates(img, [xy[:, 1], xy[:, 0]], order=1, mode="nearest")


def track_end(R: np.ndarray, p: np.ndarray, at_end: bool, floor: float, max_px: float, allowed: np.ndarray,
              max_turn_deg: float = 180.0) -> np.ndarray:
    """Extend polyline ``p`` (k, 2 xy) from one end, 1 px per step, following the response
    maximum within +-1.5 px across, while it stays above ``floor`` inside ``allowed`` and
    its direction stays within ``max_turn_deg`` of the end's (a wrinkle does not turn a
    corner: beyond one lies another line, e.g. the next crow's foot from the eye corner)."""
    d = end_dir(p, at_end, 10)
    if not np.any(d):
        return p
    d0 = d.copy()
    cos_turn = math.cos(math.radians(min(max_turn_deg, 180.0)))
    pos = (p[-1] if at_end else p[0]).astype(float)
    new = []
    h, w = R.shape
    offs = np.linspace(-1.5, 1.5, 7)
    for _ in range(int(max_px)):
        n = np.array([-d[1], d[0]])
        cand = pos + d + offs[:, None] * n
        vals = sample(R, cand)
        k = int(np.argmax(vals - 0.02 * np.abs(offs) * vals.max()))
        nxt = cand[k]
        xi, yi = int(round(nxt[0])), int(round(nxt[1]))
        if not (0 <= xi < w and 0 <= yi < h) or not allowed[yi, xi] or vals[k] < floor:
            break
        step = nxt - pos
        d = 0.7 * d + 0.3 * step / max(np.linalg.norm(step), 1e-9)
        d /= np.linalg.norm(d)
        if d @ d0 < cos_turn:
            break
        pos = nxt
        new.append(nxt)
    if not new:
        return p
    new = np.array(new)
    return np.vstack([p, new]) if at_end else np.vstack([new[::-1], p])


def split_corners(p: np.ndarray, window_px: float, max_turn_deg: float) -> list[np.ndarray]:
    """Split a polyline (k, 2, about 1 px apart) where it turns a corner: where the
    direction over ``window_px`` before a point and over ``window_px`` after it differ by
    more than ``max_turn_deg``, at the sharpest point of each such run.  A wrinkle bows
    gently; two lines meeting at an angle (crow's feet at the eye corner, a furrow and the
    edge of a lock) trace as one skeleton piece with a corner.  Returns the pieces (a list
    holding ``p`` itself when it has no corner)."""
    n = len(p)
    w = max(2, int(round(window_px)))
    if n < 2 * w + 1:
        return [p]
    i = np.arange(w, n - w)
    a = p[i] - p[i - w]
    b = p[i + w] - p[i]
    cos = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
    over = cos < math.cos(math.radians(max_turn_deg))
    if not over.any():
        return [p]
    # runs of corner points; cut at the sharpest of each
    edges = np.flatnonzero(np.diff(np.concatenate([[0], over.astype(np.int8), [0]])))
    cuts = [int(i[s + np.argmin(cos[s:e])]) for s, e in zip(edges[::2], edges[1::2])]
    bounds = [0] + cuts + [n - 1]
    return [p[s:e + 1] for s, e in zip(bounds[:-1], bounds[1:]) if e - s >= 1]


def resample(p: np.ndarray, step: float) -> np.ndarray:
    """Polyline (k, 2) resampled at about ``step`` by arc length (both ends kept)."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return p[:1].copy()
    n = max(2, int(math.ceil(s[-1] / step)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])


def smooth(p: np.ndarray, passes: int = 3) -> np.ndarray:
    """Light [1 2 1] smoothing of a polyline's interior points (ends fixed)."""
    q = p.astype(float).copy()
    for _ in range(passes):
        if len(q) < 3:
            break
        q[1:-1] = 0.25 * q[:-2] + 0.5 * q[1:-1] + 0.25 * q[2:]
    return q

