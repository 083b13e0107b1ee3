"""Geometry refines the scan landmarks it defines well (issue 13, ``docs/landmarks.md``).

The detector (:mod:`wrinkleproc.autolandmarks`) puts MediaPipe's points onto the scan; a few
landmarks have a geometric definition that the surface itself answers better than a 2D
detector trained on photos.  Everything here works in the face's own frame (``frame`` from
:func:`wrinkleproc.autolandmarks.face_frame`: ``lateral`` subject's right -> left, ``up``,
``forward_out`` out of the face, ``eye_mm`` the outer-eye-corner distance *e*) by casting
rays along ``-forward_out``: a depth map of the face seen from the front.

midline   : first, the face's mirror plane from the surface alone (:func:`symmetry_plane`: the
            depth map mirrored onto itself); the midline landmarks (``MIDLINE``) are moved
            across the face onto it (the detector's lie 0.4-1.5 mm beside it), and the steps
            below then work on that plane;
eyes      : (with midline; off by default, docs/landmarks.md) each eye-corner pair (exocanthion, endocanthion) moved across the
            face, both corners alike, until its midpoint lies on that plane (the detector
            shifts both corners of a pair the same way; each keeps its height and depth);
canthi    : each eye corner (exo- and endocanthion) where the palpebral fissure ends: the
            fissure is the concave slit between the lids in the depth map; it is followed
            column by column from inside the eye (0.045 e inward of the detected corner)
            outwards, and the corner is the last column where the slit is still at least 0.6 of
            its strength inside the eye (a corner whose slit does not end within 0.045 e beyond
            the detected point is left as detected);
cheilion  : each mouth corner where the oral fissure ends: the canthi's search
            (:func:`refine_fissure_end`) in a window scaled to the mouth (``CHEILION_WINDOW``:
            0.06 e either way, the corner where the slit falls below 0.4 of its strength);
pronasale : the most anterior point of the nose within 0.08 e of the detected one;
subnasale : on the midline profile, the deepest point below the chord from pronasale to
            labrale superius (the columella-lip junction);
alare     : the most lateral point of each alar wing: on every row of the nose base, the
            junction of the wing with the cheek (the row's strongest concave bend lateral of
            the nose), and of those junctions the most lateral;
pogonion  : the most anterior point of the chin midline, below the mentolabial sulcus (off by
            default: the face frame's forward axis is tilted ~15 degrees up from a head's
            natural forward, which moves that point 5-9 mm up the chin; docs/landmarks.md).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.interpolate import RegularGridInterpolator
from scipy.ndimage import gaussian_filter, gaussian_filter1d
from scipy.optimize import least_squares

from wrinkleproc.projection import front_hits

#: the names :func:`refine_scan_points` knows (config ``autolandmarks.refine``); "midline" is the
#: symmetry plane step (it moves the midline landmarks, ``MIDLINE``, onto the face's mirror plane),
#: "eyes" (with "midline") centres the eye-corner pairs on that plane
REFINABLE = ("midline", "eyes", "canthi", "cheilion", "pronasale", "subnasale", "alare", "pogonion")
#: the landmarks on the face's mid-sagittal plane that the "midline" step moves onto it
MIDLINE = ("pronasale", "subnasale", "labrale_superius", "labrale_inferius", "pogonion")
#: the pairs the "eyes" step centres on that plane (their midpoint moved onto it, both points by
#: the same amount: each keeps its height, depth and the pair its width)
EYE_PAIRS = (("exocanthion_r", "exocanthion_l"), ("endocanthion_r", "endocanthion_l"))
#: each eye corner with the other corner of the same eye (the fissure runs between them)
CANTHI = {"exocanthion_r": "endocanthion_r", "endocanthion_r": "exocanthion_r",
          "exocanthion_l": "endocanthion_l", "endocanthion_l": "exocanthion_l"}
#: each mouth corner with the other (the oral fissure runs between them)
CHEILIA = {"cheilion_r": "cheilion_l", "cheilion_l": "cheilion_r"}
#: the mouth corner's window (fractions of the eye distance e) and slit test, :func:`refine_fissure_end`
CHEILION_WINDOW = dict(reach=0.06, half_up=0.06, smooth_mm=0.6, jump_mm=0.5, frac=0.4)
#: a depth jump (mm) between neighbouring rays that makes a step: an alar wing overhanging the cheek
STEP_MM = 2.0

#: which detected points a refined point was found from (its uncertainty is theirs)
INPUTS = {"pronasale": ("pronasale",), "subnasale": ("pronasale", "labrale_superius"),
          "alare_r": ("alare_r", "pronasale", "subnasale"), "alare_l": ("alare_l", "pronasale", "subnasale"),
          "pogonion": ("pogonion", "labrale_inferius"),
          **{k: (k, other) for k, other in {**CANTHI, **CHEILIA}.items()}}


def grid_hits(mesh: trimesh.Trimesh, frame: dict, centre: np.ndarray, lat: np.ndarray, up: np.ndarray,
              rmi) -> np.ndarray:
    """First front-facing hits of rays cast along -forward through ``centre + lat * L + up * U``
    (arrays of equal shape), shape ``lat.shape + (3,)``; NaN where a ray misses.  Origins start
    1.5 eye distances in front."""
    F, L, U = frame["forward_out"], frame["lateral"], frame["up"]
    pts = centre + np.multiply.outer(lat.ravel(), L) + np.multiply.outer(up.ravel(), U)
    o = pts + 1.5 * frame["eye_mm"] * F
    d = np.broadcast_to(-F, o.shape).copy()
    _, hit = front_hits(mesh, o, d, rmi=rmi)
    return hit.reshape(np.shape(lat) + (3,))


def forward_of(frame: dict, pts: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """How far in front of ``origin`` (mm, along forward_out) each point lies."""
    return (pts - origin) @ frame["forward_out"]


def _finite(points: dict, *names: str) -> bool:
    return all(n in points and np.all(np.isfinite(points[n])) for n in names)


def refine_pronasale(mesh, points: dict, frame: dict, rmi, step: float = 0.4) -> np.ndarray | None:
    e = frame["eye_mm"]
    g = np.arange(-0.08 * e, 0.08 * e + 1e-9, step)
    gx, gy = np.meshgrid(g, g)
    hit = grid_hits(mesh, frame, points["pronasale"], gx, gy, rmi)
    f = forward_of(frame, hit, points["pronasale"])
    return hit.reshape(-1, 3)[int(np.nanargmax(f))] if np.isfinite(f).any() else None


def _midline(points: dict, frame: dict) -> np.ndarray:
    """A point of the mid-sagittal plane (normal to the lateral axis): the mean of the midline
    landmarks."""
    mids = [points[n] for n in ("pronasale", "subnasale", "labrale_superius", "labrale_inferius")
            if _finite(points, n)]
    return np.mean(mids, axis=0)


def symmetry_plane(mesh, points: dict, frame: dict, rmi, step: float = 1.0,
                   max_turn_deg: float = 10.0) -> tuple[np.ndarray, np.ndarray] | None:
    """The face's mirror plane, (point, unit normal along +lateral), from the surface alone.

    A depth map of the face seen from the front (``step`` mm rays, 0.4 e either side of the
    detected midline, from below the lower lip to above the inner eye corners) is mirrored
    across a plane x = a + b y + c f of the face frame (x lateral, y up, f forward: offset,
    roll and yaw) and compared with itself; the plane minimising the robust (soft L1, 0.5 mm)
    depth difference is the face's mid-sagittal plane.  None when too little of the map is
    seen, or when the fit turns the plane more than ``max_turn_deg`` from the frame's
    lateral axis (the detector's pairs put it within a few degrees) or moves it 0.1 e or more
    from the detected midline (both bound the fit)."""
    if not _finite(points, "labrale_inferius") or not any(_finite(points, n) for n in ("endocanthion_r",
                                                                                        "endocanthion_l")):
        return None
    e = frame["eye_mm"]
    L, U = frame["lateral"], frame["up"]
    c = _midline(points, frame)
    eyes = np.mean([points[n] for n in ("endocanthion_r", "endocanthion_l") if _finite(points, n)], axis=0)
    y0, y1 = float((points["labrale_inferius"] - c) @ U) - 0.15 * e, float((eyes - c) @ U) + 0.1 * e
    xs = np.arange(-0.4 * e, 0.4 * e + 1e-9, step)
    ys = np.arange(y0, y1 + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys)
    f = forward_of(frame, grid_hits(mesh, frame, c, gx, gy, rmi), c)
    ok = np.isfinite(f)
    if ok.sum() < 0.5 * f.size:
        return None
    depth = RegularGridInterpolator((ys, xs), f, bounds_error=False, fill_value=np.nan)
    P = np.column_stack([gx[ok], gy[ok], f[ok]])  # (x, y, f) in the face frame, mm

    def mirrored(q):
        n = np.array([1.0, -q[1], -q[2]]) / np.sqrt(1.0 + q[1] ** 2 + q[2] ** 2)
        d = (P - [q[0], 0.0, 0.0]) @ n
        return P - 2.0 * d[:, None] * n

    def residual(q):
        m = mirrored(q)
        r = m[:, 2] - depth(m[:, [1, 0]])
        return np.where(np.isfinite(r), r, 0.0)

    # bounded: a mirror pushed off the map (its residuals zero there) is no better fit
    t = np.tan(np.radians(max_turn_deg))
    fit = least_squares(residual, np.zeros(3), loss="soft_l1", f_scale=0.5, x_scale=[1.0, 0.05, 0.05],
                        bounds=([-0.1 * e, -t, -t], [0.1 * e, t, t]))
    a, b, cc = fit.x
    if not fit.success or np.degrees(np.arctan(np.hypot(b, cc))) > max_turn_deg or abs(a) >= 0.1 * e - 1e-6:
        return None
    n = np.array([1.0, -b, -cc]) / np.sqrt(1.0 + b * b + cc * cc)
    normal = n[0] * L + n[1] * U + n[2] * frame["forward_out"]
    return c + a * L, normal / np.linalg.norm(normal)


def onto_plane(mesh, frame: dict, plane: tuple[np.ndarray, np.ndarray], p: np.ndarray, rmi) -> np.ndarray | None:
    """``p`` moved across the face (along the plane's normal) onto ``plane``, then onto the
    surface along the frame's forward axis; None when that ray misses."""
    q, n = plane
    moved = p - float((p - q) @ n) * n
    hit = grid_hits(mesh, frame, moved, np.zeros(1), np.zeros(1), rmi)[0]
    return hit if np.all(np.isfinite(hit)) else None


def fissure_track(bend: np.ndarray, jump_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """The slit followed across a (rows, columns) map of concave bend: in the first column its
    strongest row, then in each next column the strongest row within ``jump_rows`` of the
    previous one.  Returns (row per column, bend there)."""
    rows = np.empty(bend.shape[1], int)
    r = int(np.argmax(bend[:, 0]))
    for c in range(bend.shape[1]):
        lo = max(0, r - jump_rows)
        r = lo + int(np.argmax(bend[lo:r + jump_rows + 1, c]))
        rows[c] = r
    return rows, bend[rows, np.arange(bend.shape[1])]


def fissure_end(strength: np.ndarray, start: int, frac: float) -> int | None:
    """Index of the last column, counted from the first, whose strength is at least ``frac`` of
    the slit's strength in its first ``start`` columns; None when it never falls below (the slit
    goes on past the window) or is no slit at all."""
    ref = float(np.median(strength[:start]))
    if not ref > 0:
        return None
    weak = np.flatnonzero(strength < frac * ref)
    return int(weak[0]) - 1 if len(weak) and weak[0] > 0 else None


def refine_fissure_end(mesh, p: np.ndarray, other: np.ndarray, frame: dict, rmi, step: float = 0.25,
                       reach: float = 0.045, half_up: float = 0.055, smooth_mm: float = 0.5,
                       jump_mm: float = 0.5, frac: float = 0.6) -> np.ndarray | None:
    """Where a horizontal slit of the face (the palpebral or the oral fissure) ends near its
    detected corner ``p``, the slit running towards ``other`` (its other corner).

    A depth map (``step`` mm rays along -forward) from ``reach`` e inside the slit (towards
    ``other``) to ``reach`` e beyond ``p``, ``half_up`` e above and below it; its vertical concave
    bend (the depth's second derivative across the slit, smoothed over ``smooth_mm``) marks the
    slit.  The slit is followed outwards from inside (:func:`fissure_track`, at most ``jump_mm``
    up or down per column) and ends where its bend falls below ``frac`` of its strength over the
    first 1.5 mm (:func:`fissure_end`); the corner is put there, onto the surface along the
    forward axis.  None when the slit does not end in the window or a ray misses."""
    e = frame["eye_mm"]
    L = frame["lateral"]
    inward = 1.0 if float((other - p) @ L) > 0 else -1.0
    xs = inward * np.arange(reach * e, -reach * e - 1e-9, -step)  # from inside the slit outwards
    ys = np.arange(-half_up * e, half_up * e + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys)
    f = forward_of(frame, grid_hits(mesh, frame, p, gx, gy, rmi), p)
    seen = np.isfinite(f)
    if not seen.all(axis=0).any():
        return None
    fs = gaussian_filter(np.where(seen, f, np.nanmin(f)), smooth_mm / step)
    bend = np.gradient(np.gradient(fs, step, axis=0), step, axis=0)
    bend[~seen] = -np.inf
    bend[:2] = bend[-2:] = -np.inf  # the window's own edges
    rows, strength = fissure_track(bend, max(1, round(jump_mm / step)))
    end = fissure_end(strength, max(1, round(1.5 / step)), frac)
    if end is None:
        return None
    hit = grid_hits(mesh, frame, p, xs[end:end + 1], ys[rows[end]:rows[end] + 1], rmi)[0]
    return hit if np.all(np.isfinite(hit)) else None


def refine_canthus(mesh, points: dict, name: str, frame: dict, rmi, **kw) -> np.ndarray | None:
    """The eye corner ``name`` where the palpebral fissure (the slit between the lids, a groove
    on a closed eye) ends: :func:`refine_fissure_end` towards the other corner of that eye."""
    return refine_fissure_end(mesh, points[name], points[CANTHI[name]], frame, rmi, **kw)


def refine_cheilion(mesh, points: dict, name: str, frame: dict, rmi, **kw) -> np.ndarray | None:
    """The mouth corner ``name`` where the oral fissure (between the lips) ends:
    :func:`refine_fissure_end` towards the other corner, in a window scaled to the mouth."""
    kw = {**CHEILION_WINDOW, **kw}
    return refine_fissure_end(mesh, points[name], points[CHEILIA[name]], frame, rmi, **kw)


def refine_subnasale(mesh, points: dict, frame: dict, rmi, top: np.ndarray, step: float = 0.25):
    mid = _midline(points, frame)
    U = frame["up"]
    y0, y1 = float((points["labrale_superius"] - mid) @ U), float((top - mid) @ U)
    ys = np.arange(y0, y1, step)
    if len(ys) <= 4:
        return None
    hit = grid_hits(mesh, frame, mid, np.zeros_like(ys), ys, rmi)
    f = forward_of(frame, hit, mid)
    fa = forward_of(frame, points["labrale_superius"][None], mid)[0]
    fb = forward_of(frame, top[None], mid)[0]
    depth = fa + (fb - fa) * (ys - y0) / (y1 - y0) - f
    return hit[int(np.nanargmax(depth))] if np.isfinite(depth).any() else None


def refine_alare(mesh, points: dict, frame: dict, rmi, top: np.ndarray, bottom: np.ndarray,
                 step: float = 0.3) -> dict[str, np.ndarray]:
    """The most lateral point of each alar wing.

    Rows 0.3 mm apart from the subnasale's height to 0.08 e above the pronasale's, each a
    depth profile f(x) from 0.08 e to 0.32 e lateral of the midline (smoothed over 0.6 mm).
    Where the wing meets the cheek the profile bends concavely (f'' > 0), strongest at the
    alar-facial groove; above the wing the same junction runs up the nose's side wall, nearer
    the midline, and below it curves in to the wing's base, so the most lateral row-junction
    is the alare (rows tied within a sample: their middle one).  Only bends at least half as
    strong as the strongest count (a shallow bend in the cheek is no wing).  A wing that
    overhangs the cheek meets it in a depth jump (> ``STEP_MM`` between neighbouring rays):
    the point is then the step's top, on the wing, not its foot on the cheek."""
    e = frame["eye_mm"]
    U = frame["up"]
    mid = _midline(points, frame)
    y_top, y_bot = float((top - mid) @ U), float((bottom - mid) @ U)
    ys = np.arange(y_bot, y_top + 0.08 * e, step)
    xs = np.arange(0.08 * e, 0.32 * e + 1e-9, step)
    if len(ys) < 3:
        return {}
    out = {}
    for name, sign in (("alare_r", -1.0), ("alare_l", 1.0)):
        gx, gy = np.meshgrid(sign * xs, ys)
        hit = grid_hits(mesh, frame, mid, gx, gy, rmi)
        f = forward_of(frame, hit, mid)
        if not np.isfinite(f).all(axis=1).any():
            continue
        f = np.where(np.isfinite(f), f, np.nan)
        fs = gaussian_filter1d(np.nan_to_num(f, nan=np.nanmin(f)), 0.6 / step, axis=1)
        bend = np.gradient(np.gradient(fs, step, axis=1), step, axis=1)
        bend[~np.isfinite(f)] = np.nan
        bend[:, :2] = bend[:, -2:] = np.nan
        if not np.isfinite(bend).any():
            continue
        j = np.nanargmax(np.nan_to_num(bend, nan=-np.inf), axis=1)  # the row's junction (concave)
        strength = bend[np.arange(len(ys)), j]
        rows = np.flatnonzero(strength >= 0.5 * np.nanmax(strength))
        # the most lateral junction; rows within one sample of it tie (a wing's edge runs
        # vertically there): their middle one
        xj = xs[j[rows]]
        tied = rows[xj >= xj.max() - 1.5 * step]
        r = int(tied[len(tied) // 2])
        c = int(j[r])
        # a wing that overhangs the cheek meets it in a step the rays do not resolve: the
        # junction is then at the step's foot, on the cheek behind the wing; take the step's
        # top, on the wing (a jump of more than STEP_MM between neighbouring rays)
        lo = max(0, c - round(1.5 / step))
        jump = np.nan_to_num(f[r, lo:c] - f[r, lo + 1:c + 1], nan=0.0)
        if len(jump) and jump.max() > STEP_MM:
            c = lo + int(np.argmax(jump))
        p = hit[r, c]
        if np.all(np.isfinite(p)):
            out[name] = p
    return out


def refine_pogonion(mesh, points: dict, frame: dict, rmi, step: float = 0.25) -> np.ndarray | None:
    """The most anterior point of the chin midline: on the midline profile from labrale
    inferius down 0.5 e, below the deepest point (the mentolabial sulcus)."""
    e = frame["eye_mm"]
    U = frame["up"]
    mid = _midline(points, frame)
    y0 = float((points["labrale_inferius"] - mid) @ U)
    ys = np.arange(y0, y0 - 0.5 * e, -step)
    hit = grid_hits(mesh, frame, mid, np.zeros_like(ys), ys, rmi)
    f = forward_of(frame, hit, mid)
    ok = np.flatnonzero(np.isfinite(f))
    if len(ok) < 8:
        return None
    if not np.isfinite(f[ok[0]:ok[-1] + 1]).all():
        return None  # a hole in the profile: no safe sulcus
    f, hit, ys = f[ok[0]:ok[-1] + 1], hit[ok[0]:ok[-1] + 1], ys[ok[0]:ok[-1] + 1]
    fs = gaussian_filter1d(f, 1.0 / step)
    minima = np.flatnonzero((fs[1:-1] <= fs[:-2]) & (fs[1:-1] < fs[2:])) + 1
    if not len(minima):
        return None  # no sulcus below the lip
    s = int(minima[0])
    i = s + int(np.argmax(f[s:]))
    if i == s or i == len(f) - 1:
        return None  # the profile only falls, or still rises at the window's end
    return hit[i]


def refine_scan_points(mesh: trimesh.Trimesh, points: dict[str, np.ndarray], frame: dict, rmi,
                       names=("pronasale", "subnasale")) -> dict[str, np.ndarray]:
    """The refined points among ``names`` (see the module doc; "alare" refines both sides).
    Returns the refined points only: a step that finds nothing is skipped."""
    out: dict[str, np.ndarray] = {}
    if "midline" in names:
        plane = symmetry_plane(mesh, points, frame, rmi)
        if plane is not None:
            for n in MIDLINE:
                p = onto_plane(mesh, frame, plane, points[n], rmi) if _finite(points, n) else None
                if p is not None:
                    out[n] = p
            if "eyes" in names:
                for a, b in EYE_PAIRS:
                    if _finite(points, a, b):
                        q, n = plane
                        shift = float((0.5 * (points[a] + points[b]) - q) @ n)
                        for k in (a, b):
                            h = grid_hits(mesh, frame, points[k] - shift * n, np.zeros(1), np.zeros(1), rmi)[0]
                            if np.all(np.isfinite(h)):
                                out[k] = h
            points = {**points, **out}
    if "canthi" in names:
        found = {n: refine_canthus(mesh, points, n, frame, rmi) for n in CANTHI if _finite(points, n, CANTHI[n])}
        out.update({n: p for n, p in found.items() if p is not None})
        points = {**points, **out}
    if "cheilion" in names:
        found = {n: refine_cheilion(mesh, points, n, frame, rmi) for n in CHEILIA if _finite(points, n, CHEILIA[n])}
        out.update({n: p for n, p in found.items() if p is not None})
        points = {**points, **out}
    if "pronasale" in names and _finite(points, "pronasale"):
        p = refine_pronasale(mesh, points, frame, rmi)
        if p is not None:
            out["pronasale"] = p
    if not _finite(points, "labrale_superius", "labrale_inferius"):
        return out
    top = out.get("pronasale", points.get("pronasale"))
    if "subnasale" in names and _finite(points, "pronasale"):
        p = refine_subnasale(mesh, points, frame, rmi, top)
        if p is not None:
            out["subnasale"] = p
    sn = out.get("subnasale", points.get("subnasale"))
    if "alare" in names and _finite(points, "pronasale") and sn is not None and np.all(np.isfinite(sn)):
        out.update(refine_alare(mesh, points, frame, rmi, top, sn))
    if "pogonion" in names and _finite(points, "pogonion"):
        p = refine_pogonion(mesh, points, frame, rmi)
        if p is not None:
            out["pogonion"] = p
    return out
