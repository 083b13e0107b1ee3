"""Suggested wrinkle strokes from the photo (``wrinkleproc suggest``), method.md §9.

The paper lets the wrinkle lines come from a detector instead of the operator's hand.
This stage proposes strokes with classical, offline filters; the operator accepts, edits
or discards them (annotation page layer, or ``--write``).

Pipeline (pure functions on arrays; files and CLI at the end of the module):

1. **Face frame and regions** from the photo landmarks: origin between the outer eye
   corners, unit ``e`` = their distance in px, ``u`` along the eyes, ``v`` perpendicular
   (down in the photo).  Regions: ``forehead`` (above the brows), ``periorbital`` (a
   fan lateral of each outer eye corner: crow's feet) and ``nasolabial`` (a band from each
   nose wing to beyond the mouth corner).  Each carries an orientation prior: forehead
   along ``u``; crow's feet radial from the eye corner; nasolabial along alare->cheilion.
2. **Valley filter.**  Grey level divided by its local mean (so contrast is relative and
   shading cancels), then the Hessian (scikit-image ``hessian_matrix``) at scales that
   match real wrinkle widths (``suggest.widths_mm`` converted with the eye distance).  A
   dark line has a large positive eigenvalue ``l1`` across it and a small ``l2`` along
   it; the response is the hybrid ``sigma^2 * l1 * exp(-(l2/l1)^2 / 2 beta^2)`` (Sato's
   magnitude, Frangi's blob suppression), maximised over scales, times the orientation
   prior ``exp(-(dtheta/tol)^2 / 2)``.  ``method: sato|frangi`` use scikit-image's own
   filters for the magnitude instead (orientation still from the Hessian).
3. **Lines.**  Hysteresis threshold (noise-adaptive per region), ``skeletonize``, split
   the skeleton at junctions, trace 8-connected paths, link collinear pieces across small
   gaps, track each end along the valley while the response holds (recovers faded ends),
   drop short, crooked or off-prior lines, smooth and resample at ``step_px``.
4. **Parameters from the response along each line.**  Width from the best scale
   (``width_mm = width_per_sigma * sigma* * mm_per_px``), depth from the relative contrast
   (``depth_mm = depth_gain * contrast * width_mm``, calibrated on raking-light renders:
   an estimate of scale only), A and B by a least-squares fit of the depth-attenuation
   function (method.md §2, corrected) to the contrast profile.  Confidence in [0, 1]
   combines the response above the noise floor, the length and the orientation fit.

Output: the ``strokes.json`` format plus ``confidence``, ``source: "suggest"``, ``region``
(and a ``label``).  Stroke direction conventions: forehead from the photo's left to right,
crow's feet from the eye corner outward, nasolabial from the nose wing down.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw
from scipy.ndimage import binary_closing, binary_opening, convolve, gaussian_filter, map_coordinates, median_filter
from scipy.spatial import cKDTree
from skimage.color import rgb2lab
from skimage.draw import polygon as draw_polygon
from skimage.feature import hessian_matrix
from skimage.filters import apply_hysteresis_threshold, frangi, sato
from skimage.morphology import skeletonize

from wrinkleproc import folder as folder_rules
from wrinkleproc.config import load_config, section
from wrinkleproc.errors import InputError, Problem, ProblemList, WrinkleprocError
from wrinkleproc.fileio import write_bytes, write_json
from wrinkleproc.landmarks import eye_distance
from wrinkleproc.synthetic import densify
from wrinkleproc.validate import check_order, check_strokes, read_json

__all__ = [
    "Region", "SuggestResult", "face_regions", "valley_response", "suggest_strokes", "daf_profile", "fit_ab",
    "suggestions_png", "suggest_customer", "merge_suggestions", "add_arguments", "run",
]

SUGGESTED, STROKES, BACKUP_DIR = folder_rules.SUGGESTED, folder_rules.STROKES, folder_rules.BACKUP_DIR

#: Defaults of the ``suggest:`` section of config/config.yaml (the file wins).
# --------------------------------------------------------------------------- regions


@dataclass
class Region:
    """One face region in photo pixels.

    name : forehead | periorbital | nasolabial; side : "" | "r" | "l" (subject's side)
    polygon : (k, 2) float64 photo px (x, y), closed implicitly
    kind : prior type, "axis" (fixed direction ``direction``) or "radial" (from ``center``)
    direction : (2,) unit prior direction (x, y) for "axis"; center : (2,) for "radial"
    walk : (2,) unit vector: strokes are oriented so that they advance along it
           (for "radial" the stroke walks away from ``center``)
    lateral : (2,) unit vector pointing away from the face midline (nasolabial bulge side)
    """

    name: str
    side: str
    polygon: np.ndarray
    kind: str
    direction: np.ndarray
    center: np.ndarray
    walk: np.ndarray
    lateral: np.ndarray

    @property
    def key(self) -> str:
        return self.name + (f"-{self.side}" if self.side else "")

    def to_json(self) -> dict:
        return {"name": self.name, "side": self.side, "polygon": np.round(self.polygon, 2).tolist(), "kind": self.kind}


def _pt(landmarks: dict, name: str) -> np.ndarray | None:
    v = landmarks.get(name)
    if v is None:
        return None
    a = np.asarray(v, float).reshape(-1)[:2]
    return a if np.all(np.isfinite(a)) else None


def face_frame(landmarks: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(origin (2,), u (2,), v (2,), e) from the outer eye corners: u from the subject's
    right eye (photo left) to the left eye, v = u turned to point down the photo, e = px."""
    r, l = _pt(landmarks, "exocanthion_r"), _pt(landmarks, "exocanthion_l")
    if r is None or l is None:
        raise ValueError("exocanthion_r and exocanthion_l are needed")
    d = l - r
    e = float(np.linalg.norm(d))
    if e < 10:
        raise ValueError("the outer eye corners are less than 10 px apart")
    u = d / e
    v = np.array([-u[1], u[0]])
    return (r + l) / 2.0, u, v, e


def face_regions(landmarks: dict) -> list[Region]:
    """Regions derived from photo landmarks (name -> [x, y]); see the module doc.

    Needs exocanthion_r/l; nasolabial regions also need alare_* and cheilion_* of that side.
    The forehead's lower edge sits above the brows (and above the glabella when given).
    """
    O, u, v, e = face_frame(landmarks)

    def P(a, b):  # face coordinates (units of e) -> photo px; (k,) arrays
        a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
        return O + e * (a[..., None] * u + b[..., None] * v)

    regions = []
    # forehead: above the brows up to a typical hairline
    b_low = -0.36
    g = _pt(landmarks, "glabella")
    if g is not None:
        b_low = min(b_low, float((g - O) @ v) / e - 0.16)
    b_top = -1.0
    poly = np.vstack([P(-0.56, b_low), P(0.56, b_low), P(0.52, b_top), P(-0.52, b_top)])
    regions.append(Region("forehead", "", poly, "axis", u.copy(), O.copy(), u.copy(), -v))
    for side, out in (("r", -u), ("l", u)):
        c = _pt(landmarks, f"exocanthion_{side}")
        up = -v
        phi = np.radians(np.linspace(-60, 60, 13))
        dirs = np.cos(phi)[:, None] * out + np.sin(phi)[:, None] * up
        r0, r1 = 0.03 * e, 0.26 * e
        poly = np.vstack([c + r0 * dirs, (c + r1 * dirs)[::-1]])
        regions.append(Region("periorbital", side, poly, "radial", out.copy(), c.copy(), out.copy(), out.copy()))
    for side, out in (("r", -u), ("l", u)):
        al, ch = _pt(landmarks, f"alare_{side}"), _pt(landmarks, f"cheilion_{side}")
        if al is None or ch is None:
            continue
        s = al + e * (0.05 * out - 0.04 * v)
        t = ch + e * (0.07 * out + 0.09 * v)
        d = t - s
        length = float(np.linalg.norm(d))
        if length < 0.05 * e:
            continue
        d = d / length
        n = np.array([-d[1], d[0]])
        hw = 0.085 * e
        poly = np.vstack([s + n * hw, t + n * hw, t - n * hw, s - n * hw])
        regions.append(Region("nasolabial", side, poly, "axis", d, s, d, out.copy()))
    return regions


def region_masks(regions: list[Region], shape: tuple[int, int]) -> np.ndarray:
    """(h, w) int16 label image: index into ``regions`` or -1; the first region wins overlaps."""

    lab = np.full(shape, -1, np.int16)
    for i in range(len(regions) - 1, -1, -1):
        rr, cc = draw_polygon(regions[i].polygon[:, 1], regions[i].polygon[:, 0], shape)
        lab[rr, cc] = i
    return lab


# --------------------------------------------------------------------------- filter


def to_gray(photo_rgb: np.ndarray) -> np.ndarray:
    """(h, w, 3) uint8 (or (h, w)) -> (h, w) float64 luminance in [0, 1]."""
    img = np.asarray(photo_rgb)
    if img.ndim == 2:
        g = img.astype(np.float64)
    else:
        g = img[..., :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    return g / 255.0 if np.asarray(photo_rgb).dtype == np.uint8 else g


def valley_response(gray: np.ndarray, sigmas: list[float], *, beta: float = 0.5, flatten_px: float = 20.0,
                    method: str = "hessian") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Multi-scale dark-line response.

    gray : (h, w) float64.  Returns (R (h, w) best response >= 0 in relative-contrast
    units, theta (h, w) line direction angle in radians (x right, y down), best scale index
    (h, w) int, Rs (n_scales, h, w) response per scale, Rbright (h, w) the same filter's
    bright-line response, max over scales).
    """

    mean = gaussian_filter(gray, flatten_px, mode="nearest")
    rel = gray / np.maximum(mean, 1e-3)
    n = len(sigmas)
    Rs = np.zeros((n,) + gray.shape)
    Rb = np.zeros((n,) + gray.shape)
    thetas = np.zeros((n,) + gray.shape)
    for i, s in enumerate(sigmas):
        Hrr, Hrc, Hcc = hessian_matrix(rel, sigma=float(s), mode="nearest", order="rc",
                                       use_gaussian_derivatives=False)
        Hrr, Hrc, Hcc = (h * s * s for h in (Hrr, Hrc, Hcc))
        tr2 = 0.5 * (Hrr + Hcc)
        disc = np.sqrt(0.25 * (Hrr - Hcc) ** 2 + Hrc ** 2)
        l1, l2 = tr2 + disc, tr2 - disc  # l1 >= l2
        # max-curvature direction in (x, y): 0.5 atan2(2 Hxy, Hxx - Hyy); the line is perpendicular
        psi = 0.5 * np.arctan2(2 * Hrc, Hcc - Hrr)
        thetas[i] = psi + np.pi / 2
        pos = l1 > 0
        ratio = np.where(pos, l2 / np.where(pos, l1, 1.0), 0.0)
        Rs[i] = np.where(pos, l1 * np.exp(-(ratio ** 2) / (2 * beta * beta)), 0.0)
        neg = l2 < 0
        ratio_b = np.where(neg, l1 / np.where(neg, l2, -1.0), 0.0)
        Rb[i] = np.where(neg, -l2 * np.exp(-(ratio_b ** 2) / (2 * beta * beta)), 0.0)
    if method in ("sato", "frangi"):

        for i, s in enumerate(sigmas):
            if method == "sato":
                Rs[i] = sato(rel, sigmas=[float(s)], black_ridges=True, mode="reflect")
            else:
                Rs[i] = frangi(rel, sigmas=[float(s)], black_ridges=True, beta=beta, mode="reflect") * Rs[i].max()
    elif method != "hessian":
        raise ValueError(f"unknown suggest method {method!r} (hessian, sato, frangi)")
    best = np.argmax(Rs, axis=0)
    R = np.take_along_axis(Rs, best[None], 0)[0]
    theta = np.take_along_axis(thetas, best[None], 0)[0]
    return R, theta, best, Rs, Rb.max(axis=0)


def prior_weight(region: Region, xs: np.ndarray, ys: np.ndarray, theta: np.ndarray, tol_deg: float) -> np.ndarray:
    """exp(-(dtheta/tol)^2 / 2) between the line direction ``theta`` and the region's prior,
    dtheta in [0, pi/2] (lines have no sign).  xs, ys, theta : same-shape arrays."""
    if region.kind == "radial":
        ang = np.arctan2(ys - region.center[1], xs - region.center[0])
    else:
        ang = np.full(np.shape(theta), math.atan2(region.direction[1], region.direction[0]))
    d = np.abs(((theta - ang) + np.pi / 2) % np.pi - np.pi / 2)
    return np.exp(-0.5 * (d / math.radians(tol_deg)) ** 2)


def skin_mask(photo_rgb: np.ndarray, landmarks_local: dict, e: float, *, chroma_tol: float = 14.0,
              dark_tol: float = 22.0) -> tuple[np.ndarray, dict]:
    """(h, w) bool: pixels whose colour is like the cheeks' (CIE Lab).

    The skin reference is the median Lab colour of discs (radius 0.06 e) halfway between
    each outer eye corner and nose wing (landmarks in the same pixel frame as the image).
    A pixel is skin when its a*b* distance to the reference is below ``chroma_tol`` and
    it is not darker than the reference L* by more than ``dark_tol`` (hair, brows,
    background), both on colours smoothed over 0.01 e (~1 mm).  Applied where hair meets
    skin (``suggest.skin_mask_regions``, the forehead): eye sockets and folds are too
    shaded for a lightness test.  Returns (mask, {"L", "a", "b"} reference); an all-True mask when no
    cheek can be sampled.
    """

    h, w = photo_rgb.shape[:2]
    lab = rgb2lab(photo_rgb[..., :3])
    ys, xs = np.mgrid[0:h, 0:w]
    sel = np.zeros((h, w), bool)
    for side in ("r", "l"):
        ex, al = _pt(landmarks_local, f"exocanthion_{side}"), _pt(landmarks_local, f"alare_{side}")
        if ex is None or al is None:
            continue
        c = 0.5 * (ex + al)
        sel |= (xs - c[0]) ** 2 + (ys - c[1]) ** 2 <= (0.06 * e) ** 2
    if sel.sum() < 5:
        return np.ones((h, w), bool), {}
    ref = np.median(lab[sel], axis=0)
    # colours and lightness over ~1 mm (lighter noise; hair regions are much larger)

    sm = [gaussian_filter(lab[..., i], 0.01 * e, mode="nearest") for i in range(3)]
    chroma = np.hypot(sm[1] - ref[1], sm[2] - ref[2])
    mask = (chroma < chroma_tol) & (sm[0] > ref[0] - dark_tol)
    mask = binary_closing(binary_opening(mask, iterations=1), iterations=2)
    return mask, {"L": float(ref[0]), "a": float(ref[1]), "b": float(ref[2])}


# --------------------------------------------------------------------------- lines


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


def _length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def _end_dir(p: np.ndarray, at_end: bool, k: int = 6) -> np.ndarray:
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
                        da = _end_dir(paths[i], ei)
                        db = -_end_dir(paths[j], not sj)  # direction entering j at b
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


def _sample(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    return map_coordinates(img, [xy[:, 1], xy[:, 0]], order=1, mode="nearest")


def track_end(R: np.ndarray, p: np.ndarray, at_end: bool, floor: float, max_px: float, allowed: np.ndarray) -> np.ndarray:
    """Extend polyline ``p`` (k, 2 xy) from one end, 1 px per step, following the response
    maximum within +-1.5 px across, while it stays above ``floor`` inside ``allowed``."""
    d = _end_dir(p, at_end, 10)
    if not np.any(d):
        return p
    pos = (p[-1] if at_end else p[0]).astype(float)
    new = []
    h, w = R.shape
    offs = np.linspace(-1.5, 1.5, 7)
    for _ in range(int(max_px)):
        n = np.array([-d[1], d[0]])
        cand = pos + d + offs[:, None] * n
        vals = _sample(R, cand)
        k = int(np.argmax(vals - 0.02 * np.abs(offs) * vals.max()))
        nxt = cand[k]
        xi, yi = int(round(nxt[0])), int(round(nxt[1]))
        if not (0 <= xi < w and 0 <= yi < h) or not allowed[yi, xi] or vals[k] < floor:
            break
        step = nxt - pos
        d = 0.7 * d + 0.3 * step / max(np.linalg.norm(step), 1e-9)
        d /= np.linalg.norm(d)
        pos = nxt
        new.append(nxt)
    if not new:
        return p
    new = np.array(new)
    return np.vstack([p, new]) if at_end else np.vstack([new[::-1], p])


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


def suppress_duplicates(cands: list[tuple], widths: float) -> list[tuple]:
    """Drop lines lying along a more confident one.

    cands : tuples (confidence, polyline (k, 2) px sampled ~1 px, ..., sigma_px last).  A
    line is dropped when over half of its points are within ``max(3, widths * 3 * sigma)``
    px of a kept line.  Returns the kept tuples, most confident first.
    """

    kept: list[tuple] = []
    trees = []
    for c in sorted(cands, key=lambda t: -t[0]):
        p = c[1]
        dup = False
        for k, tree in zip(kept, trees):
            rad = max(3.0, widths * 3.0 * max(c[-1], k[-1]))
            d, _ = tree.query(p, distance_upper_bound=rad)
            if np.mean(np.isfinite(d)) > 0.5:
                dup = True
                break
        if not dup:
            kept.append(c)
            trees.append(cKDTree(p))
    return kept


def center_on_pair(R: np.ndarray, Rbright: np.ndarray, p: np.ndarray, max_px: float, ratio: float = 0.3,
                   asym: float = 1.5) -> np.ndarray:
    """Move the points of a dark line ``p`` (k, 2 xy, ~1 px apart) halfway towards the
    strongest parallel bright line within ``max_px`` across it.

    Under a directional (raking) light a furrow shows a shadowed wall (dark) next to a lit
    wall (bright); the furrow's centre lies between them.  Where no bright response of at
    least ``ratio`` x the dark response is found, or when the bright responses on both
    sides are alike (within ``asym``: a dark line on flat light, whose filter side lobes are
    symmetric), the point stays.  The shifts are median-
    filtered along the line so the centre line stays smooth.
    """

    if len(p) < 3:
        return p
    t = np.gradient(p, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    nrm = np.column_stack([-t[:, 1], t[:, 0]])
    offs = np.arange(-max_px, max_px + 0.25, 0.5)
    pts = p[:, None, :] + offs[None, :, None] * nrm[:, None, :]  # (k, m, 2)
    vb = _sample(Rbright, pts.reshape(-1, 2)).reshape(len(p), len(offs))
    vd = _sample(R, p)
    vb = np.where(np.abs(offs)[None, :] >= 1.0, vb, 0.0)
    j = np.argmax(vb, axis=1)
    peak = vb[np.arange(len(p)), j]
    # the other side's peak: a symmetric dark line (no lit wall) has equal side lobes
    other = np.where((np.sign(offs)[None, :] * np.sign(offs[j])[:, None]) < 0, vb, 0.0).max(axis=1)
    ok = (peak >= ratio * vd) & (peak >= asym * other)
    shift = np.where(ok, 0.5 * offs[j], 0.0)
    # a consistent side along the line: the median side wins
    side = np.sign(np.median(shift[ok])) if ok.any() else 0.0
    shift = np.where(np.sign(shift) == side, shift, 0.0)
    shift = median_filter(shift, size=min(len(p) // 2 * 2 - 1, 21), mode="nearest")
    return p + shift[:, None] * nrm


# --------------------------------------------------------------------------- A and B


def daf_profile(t: np.ndarray, A: float, B: float) -> np.ndarray:
    """Depth attenuation D(l')/d0 (method.md §2, corrected) at normalised arc length
    t in [0, 1] (0 = first point).  A, B in percent, 0 <= A <= B <= 100."""
    t = np.asarray(t, float)
    a, b = A / 100.0, B / 100.0
    out = np.ones_like(t)
    lo = t < a
    if a > 0:
        out[lo] = np.cos(0.5 * np.pi * (t[lo] - a) / a)
    hi = t > b
    if b < 1:
        out[hi] = np.cos(0.5 * np.pi * (t[hi] - b) / (1 - b))
    return out


_AB_GRID = None


def fit_ab(profile: np.ndarray, step: float = 2.5) -> tuple[float, float, float]:
    """Least-squares fit of ``d0 * daf_profile(t, A, B)`` to a contrast profile sampled
    uniformly along a line (first sample = first point).  Returns (A, B, relative rms)."""
    global _AB_GRID
    y = np.asarray(profile, float)
    n = len(y)
    if n < 4 or not np.any(y > 0):
        return 20.0, 80.0, 1.0
    t = np.linspace(0.0, 1.0, n)
    vals = np.arange(0.0, 100.0 + 1e-9, step)
    A, B = np.meshgrid(vals, vals, indexing="ij")
    ok = A <= B
    A, B = A[ok], B[ok]
    a, b = A[:, None] / 100.0, B[:, None] / 100.0
    T = t[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        f_lo = np.where(a > 0, np.cos(0.5 * np.pi * (T - a) / np.where(a > 0, a, 1.0)), 1.0)
        f_hi = np.where(b < 1, np.cos(0.5 * np.pi * (T - b) / np.where(b < 1, 1 - b, 1.0)), 1.0)
    F = np.where(T < a, f_lo, np.where(T > b, f_hi, 1.0))  # (m, n)
    ff = np.einsum("ij,ij->i", F, F)
    fy = F @ y
    res = float(y @ y) - fy ** 2 / ff
    k = int(np.argmin(res))
    rms = math.sqrt(max(res[k], 0.0) / n) / max(float(np.abs(y).mean()), 1e-12)
    return float(A[k]), float(B[k]), rms


# --------------------------------------------------------------------------- main API


@dataclass
class SuggestResult:
    """wrinkles : list of strokes.json wrinkle dicts (+ confidence, source, region, label)
    regions : the regions used; mm_per_px : scale used; notes : what was skipped and why;
    seconds : wall time."""

    wrinkles: list[dict]
    regions: list[Region]
    mm_per_px: float
    eye_distance_mm: float
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    stats: dict = field(default_factory=dict)

    def strokes_json(self) -> dict:
        """The strokes.suggested.json document (strokes.json format)."""
        return {"wrinkles": [dict(w) for w in self.wrinkles]}

    def to_json(self) -> dict:
        return {"wrinkles": self.wrinkles, "regions": [r.to_json() for r in self.regions],
                "mm_per_px": self.mm_per_px, "eye_distance_mm": self.eye_distance_mm, "notes": self.notes,
                "seconds": round(self.seconds, 3), "stats": self.stats}


def suggest_config(config: dict | None) -> dict:
    """The ``suggest`` section (defaults from config/config.yaml); ``config`` is the whole
    configuration or only its suggest section."""
    if isinstance(config, dict) and "suggest" not in config and any(k in config for k in ("widths_mm", "regions",
                                                                                          "high", "method")):
        config = {"suggest": config}
    return section(config, "suggest")


def suggest_strokes(photo_rgb: np.ndarray, landmarks_photo: dict, *, config: dict | None = None,
                    eye_distance_mm: float | None = None) -> SuggestResult:
    """Suggest wrinkle strokes on a photo.

    photo_rgb : (h, w, 3) uint8; landmarks_photo : name -> [x, y] photo px (the ``photo``
    half of landmarks.json); config : the configuration (its ``suggest`` section is used)
    or the section itself; eye_distance_mm : the subject's outer eye corner distance (from
    the scan) to convert px to mm, else ``suggest.eye_distance_mm``.
    Raises ValueError when the landmarks cannot define the face frame.
    """

    t0 = time.perf_counter()
    cfg = suggest_config(config)
    img = np.asarray(photo_rgb)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError("photo_rgb must be (h, w, 3)")
    h, w = img.shape[:2]
    O, u, v, e = face_frame(landmarks_photo)
    eye_mm = float(eye_distance_mm or cfg["eye_distance_mm"])
    mm_per_px = eye_mm / e
    px_per_mm = 1.0 / mm_per_px
    regions = face_regions(landmarks_photo)
    notes = []
    have = {r.key for r in regions}
    for side in ("r", "l"):
        if f"nasolabial-{side}" not in have:
            notes.append(f"nasolabial-{side}: skipped (needs alare_{side} and cheilion_{side}).")
    # work on the bounding box of the regions only
    allp = np.vstack([r.polygon for r in regions])
    sig = [max(0.7, float(wd) * px_per_mm * float(cfg["sigma_per_width"])) for wd in cfg["widths_mm"]]
    margin = int(math.ceil(4 * max(sig) + 3))
    x0 = int(max(0, math.floor(allp[:, 0].min()) - margin))
    x1 = int(min(w, math.ceil(allp[:, 0].max()) + margin + 1))
    y0 = int(max(0, math.floor(allp[:, 1].min()) - margin))
    y1 = int(min(h, math.ceil(allp[:, 1].max()) + margin + 1))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return SuggestResult([], regions, mm_per_px, eye_mm, notes + ["the face regions lie outside the photo."],
                             time.perf_counter() - t0)
    off = np.array([x0, y0], float)
    gray = to_gray(img[y0:y1, x0:x1])
    R, theta, best, Rs, Rbright = valley_response(gray, sig, beta=float(cfg["beta"]),
                                         flatten_px=float(cfg["flatten_mm"]) * px_per_mm, method=str(cfg["method"]))
    for r in regions:
        r_local = Region(r.name, r.side, r.polygon - off, r.kind, r.direction, r.center - off, r.walk, r.lateral)
        r.__dict__["_local"] = r_local
    lab = region_masks([r.__dict__["_local"] for r in regions], R.shape)
    skin_ref = {}
    if cfg["skin_mask"]:
        local_lm = {n: (np.asarray(v, float)[:2] - off).tolist() for n, v in landmarks_photo.items()
                    if _pt(landmarks_photo, n) is not None}
        skin, skin_ref = skin_mask(img[y0:y1, x0:x1], local_lm, e, chroma_tol=float(cfg["skin_chroma_tol"]),
                                   dark_tol=float(cfg["skin_dark_tol"]))
        masked = [i for i, r in enumerate(regions) if r.name in set(cfg["skin_mask_regions"])]
        lab = np.where(np.isin(lab, masked) & ~skin, -1, lab).astype(np.int16)
    if px_per_mm < 2.0:
        notes.append(f"the face is small in the photo ({px_per_mm:.2f} px per mm): wrinkles narrower than "
                     f"{0.7 / float(cfg['sigma_per_width']) * mm_per_px:.1f} mm are not resolved and "
                     "widths are upper bounds.")
    ys, xs = np.mgrid[0:R.shape[0], 0:R.shape[1]].astype(float)
    wrinkles: list[dict] = []
    stats = {}
    counters: dict[str, int] = {}
    for ri, r in enumerate(regions):
        rl = r.__dict__.pop("_local")
        rc = cfg["regions"].get(r.name, {})
        inside = lab == ri
        if inside.sum() < 20:
            notes.append(f"{r.key}: region lies outside the photo.")
            continue
        Wp = prior_weight(rl, xs, ys, theta, float(rc.get("tol_deg", 30.0)))
        Rr = np.where(inside, R * Wp, 0.0)
        vals = R[inside]
        med = float(np.median(vals))
        mad = 1.4826 * float(np.median(np.abs(vals - med)))
        hi = max(float(cfg["high"]), med + float(cfg["noise_k_high"]) * mad)
        lo = min(hi, max(float(cfg["low"]), med + float(cfg["noise_k_low"]) * mad))
        stats[r.key] = {"noise_median": med, "noise_sigma": mad, "high": hi, "low": lo}
        mask = apply_hysteresis_threshold(Rr, lo, hi)
        if not mask.any():
            continue
        skel = skeletonize(mask)
        paths = [p[:, ::-1].astype(float) for p in skeleton_paths(skel)]  # (row, col) -> (x, y)
        paths = [p for p in paths if _length(p) >= 3.0]
        paths = link_paths(paths, float(cfg["gap_mm"]) * px_per_mm, float(cfg["link_angle_deg"]))
        min_len = float(rc.get("min_length_mm", 8.0)) * px_per_mm
        cands = []
        for p in paths:
            if _length(p) < 0.5 * min_len:
                continue
            p = smooth(resample(p, 1.0), 2)
            core = _sample(Rr, p)
            floor = max(lo * 0.5, float(cfg["track_low"]) * float(np.median(core)))
            allowed = inside
            for at_end in (True, False):
                p = track_end(Rr, p, at_end, floor, max_px=0.6 * _length(p) + 10, allowed=allowed)
            p = smooth(resample(p, 1.0), 3)
            L = _length(p)
            if L < min_len:
                continue
            chord = float(np.linalg.norm(p[-1] - p[0]))
            tort = L / max(chord, 1e-9)
            if tort > float(cfg["max_tortuosity"]):
                continue
            # orientation agreement of the whole line with the prior
            seg = np.diff(p, axis=0)
            ang = np.arctan2(seg[:, 1], seg[:, 0])
            mid = 0.5 * (p[1:] + p[:-1])
            wprior = prior_weight(rl, mid[:, 0], mid[:, 1], ang, float(rc.get("tol_deg", 30.0)))
            orient = float(np.mean(wprior))
            if orient < 0.35:
                continue
            # orientation of the stroke (drawing order convention per region)
            if r.kind == "radial":
                if np.linalg.norm(p[0] - rl.center) > np.linalg.norm(p[-1] - rl.center):
                    p = p[::-1]
            elif (p[-1] - p[0]) @ r.walk < 0:
                p = p[::-1]
            p_out = center_on_pair(R, Rbright, p, max_px=4.0 * max(sig)) if cfg["center_pairs"] else p
            prof_R = _sample(R, p)  # parameters from the dark line itself
            k_best = np.clip(np.round(_sample(best.astype(float), p)).astype(int), 0, len(sig) - 1)
            # sub-scale interpolation of the best scale (parabola in log sigma)
            lsig = np.log(np.asarray(sig))
            s_est = np.exp(lsig[k_best])
            if len(sig) >= 3:
                kk = np.clip(k_best, 1, len(sig) - 2)
                ym = np.array([_sample(Rs[i], p) for i in range(len(sig))])  # (n, k)
                idx = np.arange(len(p))
                a_, b_, c_ = ym[kk - 1, idx], ym[kk, idx], ym[kk + 1, idx]
                den = a_ - 2 * b_ + c_
                dlt = np.where(den < 0, 0.5 * (a_ - c_) / np.where(den < 0, den, -1.0), 0.0)
                dlt = np.clip(dlt, -1, 1)
                step_l = (lsig[-1] - lsig[0]) / (len(sig) - 1)
                inner = (k_best >= 1) & (k_best <= len(sig) - 2)
                s_est = np.where(inner, np.exp(lsig[kk] + dlt * step_l), s_est)
            strong = prof_R >= np.quantile(prof_R, 0.3)
            sigma_px = float(np.median(s_est[strong]))
            width_mm = float(cfg["width_per_sigma"]) * sigma_px * mm_per_px
            contrast = float(np.quantile(prof_R, 0.8))
            depth_mm = float(cfg["depth_gain"]) * contrast * width_mm
            A, B, rms = fit_ab(np.convolve(prof_R, np.ones(5) / 5, mode="same"))
            # confidence: response above the noise floor, length, orientation
            snr = (contrast - med) / max(hi - med, 1e-9)
            c_resp = 1.0 - math.exp(-max(snr, 0.0) / 1.5)
            c_len = 1.0 - math.exp(-L / (2.0 * min_len))
            conf = float(np.clip(c_resp * (0.5 + 0.5 * c_len) * (0.4 + 0.6 * orient), 0.0, 1.0))
            cands.append((conf, p_out, L, A, B, rms, depth_mm, width_mm, sigma_px))
        # parallel duplicates (a groove under raking light shows a dark wall and a dark
        # bulge flank): keep the more confident line
        cands = suppress_duplicates(cands, float(cfg["duplicate_widths"]))
        for conf, p, L, A, B, rms, depth_mm, width_mm, sigma_px in cands:
            pts = resample(p, float(cfg["step_px"])) + off
            pts[:, 0] = np.clip(pts[:, 0], 0, w)
            pts[:, 1] = np.clip(pts[:, 1], 0, h)
            n = counters.get(r.key, 0) + 1
            counters[r.key] = n
            bulge = rc.get("bulge", "both")
            if bulge == "lateral":
                # side of the lateral direction seen walking from the first to the last point
                d = pts[-1] - pts[0]
                right = np.array([-d[1], d[0]])  # viewer's right of the walking direction (y down)
                bulge = "right" if right @ r.lateral > 0 else "left"
            side_name = {"r": "subject's right", "l": "subject's left"}.get(r.side, "")
            wrinkles.append({
                "id": f"s-{r.key}-{n}",
                "points": np.round(pts, 1).tolist(),
                "depth_mm": round(float(np.clip(depth_mm, 0.05, 3.0)), 3),
                "width_mm": round(float(np.clip(width_mm, 0.3, 8.0)), 3),
                "alpha": float(rc.get("alpha", 0.5)),
                "A": float(A), "B": float(B),
                "bulge": bulge,
                "profile": "paper",
                "label": f"suggested {r.name}" + (f" ({side_name})" if side_name else "")
                         + f", {L * mm_per_px:.0f} mm, fit rms {rms:.2f}",
                "region": r.name,
                "confidence": round(conf, 3),
                "source": "suggest",
            })
    wrinkles.sort(key=lambda d: (-d["confidence"]))
    stats["skin_reference_lab"] = skin_ref
    return SuggestResult(wrinkles, regions, mm_per_px, eye_mm, notes, time.perf_counter() - t0, stats)


# --------------------------------------------------------------------------- report image


def _conf_color(c: float) -> tuple[int, int, int]:
    """Red (low) -> yellow -> green (high) for confidence c in [0, 1]."""
    c = float(np.clip(c, 0, 1))
    return (int(255 * min(1, 2 * (1 - c))), int(255 * min(1, 2 * c)), 40)


def suggestions_png(photo_path, suggested: dict, out_png, *, regions: list | None = None,
                    existing: dict | None = None) -> Path:
    """Draw ``suggested`` (a strokes.suggested.json dict) over the photo into ``out_png``.

    Strokes are coloured by confidence (red low, green high) with their id; a dot marks
    each stroke's first point.  ``regions`` (list of :class:`Region` or their to_json())
    are outlined in light blue; ``existing`` strokes (strokes.json) are drawn in thin white.
    Small photos are enlarged so lines stay readable.  Written atomically.
    """

    im = Image.open(photo_path).convert("RGB") if not isinstance(photo_path, np.ndarray) \
        else Image.fromarray(np.asarray(photo_path)[..., :3])
    s = 1.0
    if max(im.size) < 1000:
        s = float(math.ceil(1000 / max(im.size)))
        im = im.resize((int(im.width * s), int(im.height * s)), Image.LANCZOS)
    draw = ImageDraw.Draw(im)
    lw = max(2, int(round(max(im.size) / 500)))
    for r in regions or []:
        poly = r.polygon if isinstance(r, Region) else np.asarray(r["polygon"], float)
        pts = [tuple(map(float, q * s)) for q in poly]
        draw.line(pts + [pts[0]], fill=(120, 190, 255), width=max(1, lw // 2))
    for wr in (existing or {}).get("wrinkles", []):
        pts = [tuple(map(float, np.asarray(q, float) * s)) for q in wr.get("points", [])]
        if len(pts) >= 2:
            draw.line(pts, fill=(255, 255, 255), width=max(1, lw // 2))
    for wr in suggested.get("wrinkles", []):
        pts = [tuple(map(float, np.asarray(q, float) * s)) for q in wr.get("points", [])]
        if len(pts) < 2:
            continue
        col = _conf_color(wr.get("confidence", 0.5))
        draw.line(pts, fill=col, width=lw)
        x, y = pts[0]
        draw.ellipse([x - 2 * lw, y - 2 * lw, x + 2 * lw, y + 2 * lw], outline=col, width=max(1, lw // 2))
        draw.text((x + 3 * lw, y - 6 * lw), f"{wr['id']} {wr.get('confidence', 0):.2f}", fill=col)
    buf = io.BytesIO()
    im.save(buf, format="PNG", optimize=True)
    write_bytes(out_png, buf.getvalue())
    return Path(out_png)


# --------------------------------------------------------------------------- customer folder


def _photo_path(folder: Path, pl: ProblemList) -> Path | None:
    photo = folder_rules.find_inputs(folder)["photo"]
    if photo is None:
        pl.error(folder_rules.PHOTO_NAMES[0], "there is no single photo in the folder.",
                 "run `wrinkleproc check` on the folder and fix what it reports.", "photo")
    return photo


def _scan_eye_mm(landmarks: dict, folder: Path, limits: dict) -> float | None:
    """The subject's outer eye corner distance in mm from the scan half of landmarks.json
    (scan units from order.yaml), or None when absent or implausible."""
    d = eye_distance(landmarks.get("scan", {}) or {})
    if not d:
        return None
    order = {}
    if (folder / folder_rules.ORDER).is_file():
        got = check_order(ProblemList(folder_rules.customer_id(folder)), folder, None)
        order = got[0] if got else {}
    d_mm = d * folder_rules.mm_per_unit(order)
    lo, hi = limits.get("eye_distance_mm", [85.0, 100.0])
    return d_mm if 0.8 * lo <= d_mm <= 1.2 * hi else None


def suggest_customer(folder: str | Path, config: dict | None = None, *, out: str | Path | None = None,
                     png: str | Path | None = None) -> tuple[SuggestResult, Path]:
    """Run :func:`suggest_strokes` on a customer folder and write the suggestions.

    Reads the photo and landmarks.json (photo half; the scan half's eye distance sets the
    mm scale when present).  Writes ``out`` (default ``<folder>/strokes.suggested.json``),
    the only file written into the folder, and the overlay ``png`` when given.
    Raises InputError (customer, file, what, fix) on unusable input.
    """

    config = config or load_config()
    folder = Path(folder)
    cid = folder_rules.customer_id(folder)
    pl = ProblemList(cid)
    if not folder.is_dir():
        raise InputError(Problem(cid, "", "the customer folder does not exist.", "check the path.", "no-folder"))
    photo = _photo_path(folder, pl)
    lm = None
    if not (folder / "landmarks.json").is_file():
        pl.error("landmarks.json", "is missing: suggestions need at least the outer eye corners.",
                 "place the landmarks in the annotation page (wrinkleproc annotate).", "missing-landmarks")
    else:
        lm = read_json(pl, folder, "landmarks.json", "fix the JSON or place the landmarks again (wrinkleproc annotate).")
    pl.raise_if_errors()
    photo_lm = (lm or {}).get("photo") if isinstance(lm, dict) else None
    if not isinstance(photo_lm, dict):
        raise InputError(Problem(cid, "landmarks.json", "has no 'photo' landmarks.",
                                 "place the landmarks on the photo (wrinkleproc annotate).", "schema"))
    missing = [n for n in ("exocanthion_r", "exocanthion_l") if _pt(photo_lm, n) is None]
    if missing:
        raise InputError(Problem(cid, "landmarks.json", f"photo landmark(s) {', '.join(missing)} missing or "
                                 "not [x, y] numbers: the face regions are built from the outer eye corners.",
                                 "place both outer eye corners on the photo (wrinkleproc annotate).",
                                 "missing-landmark"))
    try:
        rgb = folder_rules.load_photo(photo)  # as displayed (EXIF orientation): the landmarks are on that image
    except Exception as exc:  # noqa: BLE001 - any decoder failure is the file's fault
        raise InputError(Problem(cid, photo.name, f"cannot be decoded as an image ({exc}).",
                                 "export the photo again as JPEG or PNG.", "photo-unreadable")) from None
    eye_mm = _scan_eye_mm(lm, folder, config.get("limits", {}))
    try:
        res = suggest_strokes(rgb, photo_lm, config=config, eye_distance_mm=eye_mm)
    except ValueError as exc:
        raise InputError(Problem(cid, "landmarks.json", f"the photo landmarks cannot define the face ({exc}).",
                                 "check the outer eye corners on the photo (wrinkleproc annotate).",
                                 "bad-landmarks")) from None
    if eye_mm is None:
        res.notes.append(f"mm scale from the typical eye distance {res.eye_distance_mm:g} mm (no plausible scan "
                         "landmarks): depths and widths are rougher.")
    out = Path(out) if out else folder / SUGGESTED
    doc = res.strokes_json()
    if doc["wrinkles"]:
        write_json(out, doc)
    elif out.is_file():
        out.unlink()  # the strokes format needs >= 1 stroke; stale suggestions must not outlive this run
    if png:
        existing = None
        if (folder / STROKES).is_file():
            try:
                existing = json.loads((folder / STROKES).read_text(encoding="utf-8"))
            except (OSError, ValueError):
                existing = None
        suggestions_png(photo, doc, png, regions=res.regions, existing=existing)
    return res, out


def merge_suggestions(existing: dict | None, suggested: dict, min_confidence: float, *,
                      overlap_px: float = 3.0) -> tuple[dict, list[str], list[str]]:
    """strokes.json content with accepted suggestions appended.

    Keeps every existing stroke unchanged; appends suggestions with confidence >=
    ``min_confidence`` that do not retrace an existing stroke (over half of their points
    within ``overlap_px`` of it); ids made unique.  Returns (document, added ids, skipped
    ids with reasons).
    """

    base = [dict(w) for w in ((existing or {}).get("wrinkles") or [])]
    ids = {w.get("id") for w in base}
    trees = [cKDTree(densify(np.asarray(w["points"], float), 0.5)) for w in base
             if isinstance(w.get("points"), list) and len(w["points"]) >= 2]
    added, skipped = [], []
    for s in suggested.get("wrinkles", []):
        if float(s.get("confidence", 0.0)) < min_confidence:
            skipped.append(f"{s['id']}: confidence {s.get('confidence', 0):.2f} < {min_confidence:g}")
            continue
        pts = densify(np.asarray(s["points"], float), 0.5)
        if any(np.mean(np.isfinite(t.query(pts, distance_upper_bound=overlap_px)[0])) > 0.5 for t in trees):
            skipped.append(f"{s['id']}: retraces a stroke already in strokes.json")
            continue
        wid, n = s["id"], 2
        while wid in ids:
            wid, n = f"{s['id']}.{n}", n + 1
        w = dict(s)
        w["id"] = wid
        ids.add(wid)
        base.append(w)
        trees.append(cKDTree(pts))
        added.append(wid)
    return {"wrinkles": base}, added, skipped


def write_accepted(folder: str | Path, suggested: dict, config: dict, min_confidence: float) -> dict:
    """``--write``: merge accepted suggestions into strokes.json, validated by
    :func:`wrinkleproc.validate.check_strokes`, after a backup in ``.backup/``.

    A READY marker is withdrawn (backed up, then removed), as the annotation page does on
    save: its checksums no longer hold and the operator must review and mark ready again.
    Returns a summary dict; raises InputError (nothing written) when the merge is invalid.
    """

    folder = Path(folder)
    cid = folder_rules.customer_id(folder)
    pl = ProblemList(cid)
    existing = None
    if (folder / STROKES).is_file():
        existing = read_json(pl, folder, STROKES, "fix strokes.json (or move it away) before merging suggestions.")
        pl.raise_if_errors()
    merged, added, skipped = merge_suggestions(existing, suggested, min_confidence)
    summary = {"added": added, "skipped": skipped, "backups": [], "ready_withdrawn": False, "written": []}
    if not added:
        return summary
    photo = _photo_path(folder, pl)
    pl.raise_if_errors()
    if check_strokes(pl, merged, folder_rules.photo_size(photo), section(config, "wrinkle_defaults"),
                     section(config, "limits")) is None:
        raise InputError(pl.errors or [Problem(cid, STROKES, "the merged strokes are invalid.",
                                               "edit the suggestions in the annotation page.", "merge-invalid")])
    stamp = folder_rules.backup_stamp()
    try:
        rel = folder_rules.write_with_backup(folder, STROKES, merged, stamp)
        ready = folder_rules.withdraw_ready(folder, stamp)
    except folder_rules.BackupBlocked:
        raise InputError(Problem(cid, BACKUP_DIR, "is not a folder, so no backup can be kept.",
                                 f"move '{BACKUP_DIR}' out of the customer folder.", "backup-blocked")) from None
    summary["backups"] += [r for r in (rel, ready) if r]
    summary["written"].append(STROKES)
    summary["ready_withdrawn"] = ready is not None
    return summary


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="CUSTOMER_DIR", help="customer folder (photo + landmarks.json)")
    parser.add_argument("--write", action="store_true",
                        help="also merge accepted suggestions into strokes.json (backup in .backup/, READY withdrawn)")
    parser.add_argument("--out", default=None, help="where to write the suggestions (default CUSTOMER_DIR/"
                        f"{SUGGESTED})")
    parser.add_argument("--png", default=None, help="also draw the suggestions over the photo into this PNG")
    parser.add_argument("--min-confidence", type=float, default=None,
                        help="--write accepts suggestions at least this confident (config suggest.accept_confidence)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--config", default=None, help="configuration file (default config/config.yaml)")


def run(args) -> int:
    try:
        config = load_config(args.config)
        cfg = suggest_config(config)
        res, out = suggest_customer(args.dir, config, out=args.out, png=args.png)
        summary = None
        if args.write:
            thr = float(args.min_confidence if args.min_confidence is not None else cfg["accept_confidence"])
            summary = write_accepted(args.dir, res.strokes_json(), config, thr)
    except WrinkleprocError as exc:
        for line in exc.reasons:
            print(line, file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"suggest": res.to_json(), "out": str(out), "write": summary}, indent=2))
        return 0
    cid = folder_rules.customer_id(args.dir)
    print(f"{cid}: {len(res.wrinkles)} suggested stroke(s) in {res.seconds:.1f} s"
          + (f" -> {out}" if res.wrinkles else " (nothing written)"))
    for w in res.wrinkles:
        print(f"  {w['id']:<22} conf {w['confidence']:.2f}  depth {w['depth_mm']:.2f} mm  width {w['width_mm']:.2f} mm"
              f"  A {w['A']:g}  B {w['B']:g}  {w['bulge']}")
    for n in res.notes:
        print(f"  note: {n}")
    if summary is not None:
        print(f"{cid}/{STROKES}: added {len(summary['added'])} suggestion(s)"
              + (f" ({', '.join(summary['added'])})" if summary["added"] else "")
              + (f"; backup {', '.join(summary['backups'])}" if summary["backups"] else ""))
        for sk in summary["skipped"]:
            print(f"  not added: {sk}")
        if summary["ready_withdrawn"]:
            print(f"{cid}/READY: withdrawn (strokes.json changed); review the strokes and mark the folder ready again.")
    elif res.wrinkles:
        print(f"  strokes.json unchanged; review the suggestions (wrinkleproc annotate) or rerun with --write.")
    return 0
