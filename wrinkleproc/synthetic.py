"""A synthetic head and its skin colour, made by our own code (samples, tests, benchmarks).

The head is a generalised cylinder around the vertical axis, in millimetres: x is the
subject's left, y up, z forward (the face looks along +z); the eyes are at y = 0.  Facial
features are smooth height fields added to a superelliptic cross-section: open eyes (the
globe in a palpebral fissure between lids, lid margins, the upper-lid crease, the medial
canthus), brows, a nose with a defined tip, alar lobes in their alar creases and nostrils,
a philtrum, lips with a vermilion border, a mouth fissure ending at the corners, a chin and
a jaw line above the neck.  The surface is open at the neck, like a scan.

The mesh is a grid over (u, v) in [0, 1]^2: u goes once around the head starting at the
back (the texture seam is behind the head), v from the neck to the crown; columns and rows
are denser on the face, so the eyes, nose and mouth get about 1 mm triangles within the
usual 110-130k.  The same (u, v) are the texture coordinates of :func:`textured_head`, whose
albedo image (:func:`albedo`) is painted by evaluating the colour fields at every texel's
point on the surface: skin with subtle variation and redness, brows, lash lines, iris,
pupil and sclera, lips, nostrils and hair.  No third-party data is used; everything is
deterministic (the same parameters give the same bytes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from PIL import Image
from scipy.interpolate import PchipInterpolator

from wrinkleproc.render import first_hits

#: Landmark positions in face coordinates (x, y) before they are put on the surface.
LANDMARKS_XY: dict[str, tuple[float, float]] = {
    "exocanthion_r": (-45.5, 0.0), "exocanthion_l": (45.5, 0.0),
    "endocanthion_r": (-16.0, -2.0), "endocanthion_l": (16.0, -2.0),
    "pronasale": (0.0, -38.0), "alare_r": (-17.7, -44.0), "alare_l": (17.7, -44.0),
    "subnasale": (0.0, -50.5), "cheilion_r": (-25.5, -72.5), "cheilion_l": (25.5, -72.5),
    "labrale_superius": (0.0, -65.0), "labrale_inferius": (0.0, -81.9), "pogonion": (0.0, -107.0),
    "glabella": (0.0, 16.0), "nasion": (0.0, 8.0),
}

# the eye: fissure from the inner (endocanthion) to the outer corner (exocanthion), lateral u
_EYE_IN, _EYE_OUT = (16.0, -2.0), (45.5, 0.0)
_EYE_UP, _EYE_LOW = 5.2, 4.4          # fissure half-heights above / below the canthal line, mm
_GLOBE = (30.5, -0.5, 12.5)            # globe centre (u, y) and radius, mm
_IRIS_R, _PUPIL_R = 5.9, 2.1
# the mouth: fissure (stomion) from corner to corner, vermilion heights at the midline
_MOUTH_U, _MOUTH_Y = 25.5, -72.5
_UPPER_LIP, _LOWER_LIP = 7.6, 9.5
# the ala: lobe centre (u, y) and semi-axes, mm
_ALA = (12.8, -44.2, 4.9, 5.4)


@dataclass
class HeadParams:
    scale: float = 1.0          # overall size
    nose: float = 1.0           # nose protrusion factor
    width: float = 1.0          # head width factor
    n_theta: int = 240          # columns around the head
    n_face_rows: int = 180      # rows over the face (neck to forehead, dense)
    n_dome_rows: int = 46       # rows over the cranium
    n_neck_rows: int = 20       # rows over the neck (coarse)
    skin: tuple = (0.80, 0.60, 0.50)   # base skin albedo (sRGB, 0..1)
    iris: tuple = (0.36, 0.24, 0.14)   # iris colour
    hair: tuple = (0.20, 0.14, 0.10)   # hair and brow colour
    lips: tuple = (0.70, 0.38, 0.38)   # vermilion colour
    seed: int = 0               # skin variation pattern


def _smooth(x, xp, fp):
    """Shape-preserving C1 interpolation (no shading bands), constant beyond the ends."""

    xp = np.asarray(xp, float)
    return PchipInterpolator(xp, np.asarray(fp, float), extrapolate=False)(np.clip(x, xp[0], xp[-1]))


def _g(x, y, cx, cy, sx, sy):
    return np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))


def _window(v, half, soft):
    return 1.0 / (1.0 + np.exp((np.abs(v) - half) / soft))


def _step(v, soft):
    """Smooth 0 -> 1 step at v = 0 of half-width ``soft``."""
    return 0.5 * (1.0 + np.tanh(np.asarray(v) / soft))


def _eye(u, y):
    """Fields of the eye at lateral distance u (>= 0 towards the ear) and height y.

    Returns t (0 at the inner, 1 at the outer corner), the canthal line y, the upper and
    lower lid margins and ``inside``, the signed distance (mm) into the palpebral fissure
    (positive inside)."""
    (u0, y0), (u1, y1) = _EYE_IN, _EYE_OUT
    t = (u - u0) / (u1 - u0)
    tc = np.clip(t, 0.0, 1.0)
    line = y0 + (y1 - y0) * tc
    up = line + _EYE_UP * np.sin(np.pi * tc ** 0.82) ** 0.8       # highest medial of centre
    low = line - _EYE_LOW * np.sin(np.pi * tc ** 1.15) ** 1.05    # lowest lateral of centre
    along = np.minimum(t, 1.0 - t) * (u1 - u0)                    # mm to the nearer corner
    inside = np.minimum(np.minimum(up - y, y - low), 0.45 * along)
    return t, line, up, low, inside


def _mouth(x, y):
    """Fields of the mouth: the fissure (stomion) y, the upper and lower vermilion borders,
    and the vermilion interior weight (1 on the lips)."""
    a = np.clip(np.abs(x) / _MOUTH_U, 0.0, 1.0)
    st = _MOUTH_Y + 0.9 * (1.0 - a ** 2)
    bow = 0.75 * np.exp(-0.5 * ((np.abs(x) - 5.0) / 2.6) ** 2) - 0.55 * np.exp(-0.5 * (x / 1.7) ** 2)
    top = st + (_UPPER_LIP * (1.0 - a ** 2.2) ** 0.55 + bow * (1.0 - a))
    bottom = st - _LOWER_LIP * (1.0 - a ** 2.0) ** 0.62
    lip = _step(top - y, 0.35) * _step(y - bottom, 0.45) * _step(_MOUTH_U + 0.5 - np.abs(x), 0.6)
    return st, top, bottom, lip


def _ala(u, y):
    cu, cy, au, ay = _ALA
    return np.sqrt(((u - cu) / au) ** 2 + ((y - cy) / ay) ** 2), np.arctan2(y - cy, u - cu)


def face_relief(x: np.ndarray, y: np.ndarray, p: HeadParams) -> np.ndarray:
    """Forward (z) displacement of the face at face coordinates (x, y), mm."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    h = np.zeros_like(x)
    u = np.abs(x)
    # ---- eyes: socket, globe, cornea, lids, margins, creases, canthi
    t, line, up, low, inside = _eye(u, y)
    gu, gy, gr = _GLOBE
    r2 = ((u - gu) ** 2 + (y - gy) ** 2) / gr ** 2
    h += -9.5 * _g(u, y, 31, 1, 17, 11)                                   # orbit
    globe = 6.6 * np.clip(1.0 - r2, 0.0, 1.0) ** 1.6                      # smooth at its rim
    globe += 0.9 * np.clip(1.0 - ((u - gu) ** 2 + (y - gy - 0.3) ** 2) / 6.3 ** 2, 0, 1) ** 1.5  # cornea
    h += globe
    open_ = _step(inside, 0.35)                                           # 1 in the fissure
    lids = 1.6 * np.exp(-0.5 * (np.clip(-inside, 0, None) / 5.0) ** 2) * _g(u, y, 31, 1, 18, 12)
    h += lids * (1.0 - open_)
    ext = np.clip((u - 13.5) / 35.0, 0.0, 1.0)                            # crease spans a bit wider
    crease_y = line + 0.6 + (_EYE_UP + 3.6) * np.sin(np.pi * ext ** 0.85) ** 0.75
    cw = _window(u - 30.0, 17.0, 1.6)
    h += (-0.9 * np.exp(-0.5 * ((y - crease_y) / 0.8) ** 2)
          + 0.3 * np.exp(-0.5 * ((y - crease_y - 2.4) / 1.8) ** 2)) * cw    # upper-lid crease and fold
    h += (-0.25 * np.exp(-0.5 * ((y - (low - 5.0)) / 1.8) ** 2)
          + 0.25 * np.exp(-0.5 * ((y - (low - 1.8)) / 1.3) ** 2)) * _window(u - 31.0, 13.0, 2.0)  # lower lid
    h += -1.2 * _g(u, y, _EYE_IN[0] + 0.8, _EYE_IN[1], 1.4, 1.1)            # medial canthus
    # ---- brows, temples, cheeks
    h += 5.0 * np.exp(-0.5 * ((y - 15) / 6) ** 2) * _window(x, 46, 5)       # brow ridge
    brow_y = 13.0 + 4.0 * np.sin(np.pi * np.clip((u - 10) / 42, 0, 1)) ** 1.3
    h += 0.5 * np.exp(-0.5 * ((y - brow_y) / 2.5) ** 2) * _window(u - 31, 21, 2)   # eyebrows
    h += 5.0 * _g(u, y, 48, -18, 16, 12)                                  # cheekbones
    h += -3.0 * _g(u, y, 62, 20, 10, 15)                                  # temples
    # ---- nose: dorsum and tip, alar lobes in their creases, nostrils
    ny = np.array([16.0, 8.0, -10.0, -30.0, -38.0, -44.0, -50.0, -56.0])
    nh = np.array([0.0, 2.0, 8.5, 18.0, 22.0, 16.5, 3.5, 0.0])
    nw = np.array([7.0, 6.5, 7.0, 8.5, 9.5, 10.5, 9.5, 9.0])
    ridge = _smooth(-y, -ny, nh) * p.nose
    width = _smooth(-y, -ny, nw)
    h += ridge * np.exp(-0.5 * (x / width) ** 2)
    h += 1.6 * p.nose * _g(x, y, 0, -38.5, 6.0, 3.8)                        # tip lobule
    rho, ang = _ala(u, y)
    h += 3.6 * p.nose * np.clip(1.0 - rho ** 2, 0, None) ** 1.5             # alar lobe
    side = _step(np.sin(ang) + 0.55, 0.25) * _step(np.cos(ang) + 0.2, 0.2)  # above and lateral of the lobe
    h += -1.8 * p.nose * np.exp(-0.5 * ((rho - 1.02) / 0.12) ** 2) * side   # alar crease
    h += -3.2 * p.nose * _g(u, y, 6.3, -47.6, 2.6, 1.6)                     # nostrils
    # ---- mouth: muzzle, philtrum, lips, fissure, corners
    st, top, bottom, lip = _mouth(x, y)
    h += 10.0 * _g(x, y, 0, -70, 30, 17)                                  # muzzle over the teeth
    phil = _window(y + 58.0, 6.5, 1.0)
    h += (0.5 * np.exp(-0.5 * ((u - 4.5) / 2.0) ** 2) - 0.35 * np.exp(-0.5 * (x / 2.2) ** 2)) * phil
    a = np.clip(u / _MOUTH_U, 0, 1)
    upper = np.clip((y - st) / np.maximum(top - st, 0.5), 0, 1)
    lower = np.clip((st - y) / np.maximum(st - bottom, 0.5), 0, 1)
    h += 3.4 * np.sin(np.pi * upper ** 0.75) ** 0.7 * lip * (y > st) * (1 - a ** 3)
    h += 4.2 * np.sin(np.pi * lower ** 0.8) ** 0.7 * lip * (y <= st) * (1 - a ** 3)
    h += 0.35 * np.exp(-0.5 * ((y - top) / 0.45) ** 2) * _window(x, _MOUTH_U - 2, 1.5)  # white roll
    h += -2.4 * np.exp(-0.5 * ((y - st) / 0.6) ** 2) * _window(x, _MOUTH_U, 0.8)      # mouth fissure
    h += -1.3 * _g(u, y, _MOUTH_U + 0.8, _MOUTH_Y, 1.6, 1.6)               # corners
    h += 1.5 * _g(u, y, _MOUTH_U + 6, _MOUTH_Y + 1, 5, 6)                 # modiolus
    # ---- chin and jaw
    h += -2.2 * _g(x, y, 0, -92, 15, 3)                                   # mentolabial sulcus
    chin_sy = np.where(y > -107, 9.0, 6.0)
    h += 9.5 * np.exp(-0.5 * ((x / 17.0) ** 2 + ((y + 107) / chin_sy) ** 2))  # chin, short below
    return h


def _rows(p: HeadParams) -> tuple[np.ndarray, np.ndarray]:
    """Row heights y and dome factors: coarse over the neck, dense over the face, then a
    quarter ellipse over the cranium (denser over the forehead)."""
    y_neck = np.linspace(-185.0, -125.0, p.n_neck_rows, endpoint=False)
    y_face = np.linspace(-125.0, 40.0, p.n_face_rows, endpoint=False)
    q = np.linspace(0.0, 1.0, p.n_dome_rows + 1)[:-1]
    phi = np.pi / 2 * q ** 1.25
    ys = np.concatenate([y_neck, y_face, 40.0 + 85.0 * np.sin(phi)])
    dome = np.concatenate([np.ones(len(y_neck) + len(y_face)), np.cos(phi)])
    return ys, dome


def _outline(y, p: HeadParams):
    """Semi-axes (ax, az) and forward offset zc of the cross-section at height y."""
    cy = [-185, -142, -130, -118, -104, -70, -30, 0, 28, 40]
    ax = _smooth(y, cy, [50, 50, 53, 58, 62, 68, 72, 74, 75.7, 76]) * p.width
    az = _smooth(y, cy, [52, 54, 60, 73, 84, 92, 96, 97, 95.3, 95])
    zc = _smooth(y, cy, [-18, -15, -11, -6, -4, -2, 0, 0, -1.7, -2])
    return ax, az, zc


def _surface(th, ys, dome, p: HeadParams):
    """Points (X, Y, Z) of the head at angles ``th`` (0 = front, towards +x) and rows
    (ys, dome) broadcast together; also the face coordinates (x before the ears, y)."""
    ax, az, zc = _outline(ys, p)
    ax, az = ax * dome, az * dome
    s, c = np.sin(th), np.cos(th)
    e = 2.0 / np.where(c > 0, 2.5, 2.0)  # flatter front (superellipse), round back
    X = ax * np.sign(s) * np.abs(s) ** e
    Z = zc + az * np.sign(c) * np.abs(c) ** e
    Y = np.broadcast_to(ys, X.shape).copy()
    front = np.clip((c - 0.15) / 0.45, 0, 1) ** 2
    front = front * (3 - 2 * front)
    Z = Z + face_relief(X, Y, p) * front
    side = np.clip((np.abs(s) - 0.75) / 0.2, 0, 1)
    ear = 14.0 * np.exp(-0.5 * (((Y + 8) / 26) ** 2 + ((Z + 8) / 10) ** 2)) * side
    return X + np.sign(s) * ear, Y, Z, X


def _columns(p: HeadParams, n: int) -> np.ndarray:
    """Angles of ``n + 1`` columns from the back (-pi) around to the back (+pi): equal steps
    of a weighted arc length of the eye-level cross-section, four times denser on the face."""
    th = np.linspace(-np.pi, np.pi, 4097)
    X, _, Z, _ = _surface(th, np.zeros_like(th), np.ones_like(th), p)
    seg = np.hypot(np.diff(X), np.diff(Z))
    mid = 0.5 * (th[1:] + th[:-1])
    weight = 1.0 + 3.0 * np.exp(-0.5 * (mid / 0.75) ** 4)
    s = np.concatenate([[0.0], np.cumsum(seg * weight)])
    return np.interp(np.linspace(0.0, s[-1], n + 1), s, th)


def _grid(p: HeadParams):
    ys, dome = _rows(p)
    th = _columns(p, p.n_theta)
    T = np.broadcast_to(th[None, :], (len(ys), len(th)))
    X, Y, Z, _ = _surface(T, ys[:, None], dome[:, None], p)
    return ys, dome, th, np.stack([X, Y, Z], axis=-1)


def _faces(nr: int, nc: int, top: int) -> np.ndarray:
    """Faces of an (nr, nc + 1) vertex grid (the last column repeats the first) and a fan to
    the crown vertex ``top``; outward for rows going up and columns turning towards +x."""
    w = nc + 1
    r, q = np.meshgrid(np.arange(nr - 1), np.arange(nc), indexing="ij")
    a, b = r * w + q, r * w + q + 1
    c, d = (r + 1) * w + q + 1, (r + 1) * w + q
    quads = np.column_stack([a.ravel(), d.ravel(), c.ravel(), b.ravel()])
    faces = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    last = (nr - 1) * w + np.arange(nc)
    fan = np.column_stack([last, np.full(nc, top), last + 1])
    return np.vstack([faces, fan])


def _split_head(p: HeadParams):
    """The head with the seam column duplicated: vertices (mm), faces, uv, columns."""
    ys, dome, th, P = _grid(p)
    nr, w = P.shape[:2]
    top = np.array([[0.0, 125.0, -2.0]])
    verts = np.vstack([P.reshape(-1, 3), top]) * p.scale
    faces = _faces(nr, w - 1, nr * w)
    uu, vv = np.meshgrid(np.arange(w) / (w - 1), np.arange(nr) / nr, indexing="xy")
    uv = np.vstack([np.column_stack([uu.ravel(), vv.ravel()]), [[0.5, 1.0]]])
    return verts, faces, uv


def head_mesh(p: HeadParams | None = None) -> trimesh.Trimesh:
    """The synthetic head, open at the neck, in millimetres (see module doc for axes)."""
    p = p or HeadParams()
    verts, faces, _ = _split_head(p)
    w = p.n_theta + 1
    # weld the seam: the last column is the first
    idx = np.arange(len(verts))
    col = idx[:-1] % w
    idx[:-1] = np.where(col == w - 1, idx[:-1] - (w - 1), idx[:-1])
    keep = np.ones(len(verts), bool)
    keep[:-1] = col != w - 1
    new = np.cumsum(keep) - 1
    mesh = trimesh.Trimesh(verts[keep], new[idx[faces]], process=False)
    if mesh.volume < 0:  # open mesh: volume sign still says which way the faces point
        mesh.invert()
    return mesh


# --------------------------------------------------------------------------- colour


def _noise(P: np.ndarray, seed: int, scales=(40.0, 14.0, 5.0, 1.6), amps=(1.0, 0.6, 0.35, 0.2)) -> np.ndarray:
    """Smooth deterministic noise in about [-1, 1] at 3D points: sums of plane waves of
    seeded directions and phases, a few per scale (mm)."""
    rng = np.random.default_rng(seed)
    out = np.zeros(P.shape[:-1])
    total = 0.0
    for sc, am in zip(scales, amps):
        for _ in range(5):
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            out += am * np.sin(P @ d * (2 * np.pi / sc) + rng.uniform(0, 2 * np.pi))
            total += am
    return out * (2.0 / total)


def _mix(a, b, w):
    w = np.asarray(w)[..., None]
    return a * (1 - w) + np.asarray(b, float) * w


def skin_colour(X, Y, Z, xf, th, p: HeadParams) -> np.ndarray:
    """Albedo (sRGB in [0, 1], (..., 3)) of the head at surface points (X, Y, Z) with face
    coordinate xf (x before the ears) and angle th (0 = front)."""
    P = np.stack([X, Y, Z], axis=-1) / p.scale
    x, y = xf / p.scale, Y / p.scale
    u = np.abs(x)
    face = np.clip((np.cos(th) - 0.15) / 0.45, 0, 1)
    n1 = _noise(P, p.seed)
    n2 = _noise(P, p.seed + 101, scales=(3.0, 1.1, 0.6), amps=(1.0, 0.7, 0.5))
    base = np.asarray(p.skin, float)
    col = np.broadcast_to(base, P.shape).copy()
    col *= (1.0 + 0.035 * n1 + 0.02 * n2)[..., None]
    red = (0.55 * _g(u, y, 44, -24, 13, 10) + 0.45 * _g(x, y, 0, -36, 9, 7)
           + 0.25 * _g(x, y, 0, 45, 35, 18) + 0.2 * _g(x, y, 0, -105, 14, 8)) * face
    col = _mix(col, base * [1.02, 0.82, 0.80], np.clip(red, 0, 1) * 0.6)
    col = _mix(col, base * [0.88, 0.82, 0.84], 0.35 * _g(u, y, 29, -7, 10, 3.2) * face)   # under the eyes
    # brows: a tapering band of hair strokes
    bu = np.clip((u - 12.0) / 40.0, 0, 1)
    brow_y = 13.0 + 4.0 * np.sin(np.pi * bu) ** 1.3
    thick = 3.6 * (1 - bu) + 1.4
    strands = 0.7 + 0.3 * np.sin(2 * np.pi * (u * 0.9 + (y - brow_y) * 0.9 * (1.2 - bu)) + 2.5 * n2)
    brow = _step(thick - np.abs(y - brow_y), 0.7) * _step(u - 12.5, 0.8) * _step(52 - u, 1.2) * face
    col = _mix(col, p.hair, np.clip(brow * strands * 0.85, 0, 1))
    # eyes: sclera, iris, pupil; lash lines at the margins
    t, line, up, low, inside = _eye(u, y)
    gu, gy, _ = _GLOBE
    open_ = _step(inside, 0.25) * face
    r = np.hypot(u - gu, y - gy - 0.3)
    sclera = np.broadcast_to(np.array([0.90, 0.87, 0.83]), P.shape)
    eye_col = _mix(sclera, [0.80, 0.62, 0.60], 0.3 * _step(np.abs(u - gu) - 9, 2))  # pinker towards the corners
    iris = _step(_IRIS_R - r, 0.25)
    ring = np.clip(0.65 + 0.35 * (r / _IRIS_R) ** 2 + 0.1 * n2, 0.4, 1.1)
    eye_col = _mix(eye_col, np.asarray(p.iris) * ring[..., None] * (1.1 - 0.25 * _step(r - _IRIS_R + 0.8, 0.4))[..., None],
                   iris)
    eye_col = _mix(eye_col, [0.03, 0.03, 0.04], _step(_PUPIL_R - r, 0.2))
    col = _mix(col, eye_col, open_)
    lash = np.exp(-0.5 * ((y - up - 0.25) / 0.55) ** 2) * _step(t - 0.05, 0.05) * _step(1.02 - t, 0.05)
    lash_low = 0.45 * np.exp(-0.5 * ((y - low + 0.2) / 0.35) ** 2) * _step(t - 0.25, 0.1) * _step(1.0 - t, 0.05)
    col = _mix(col, [0.10, 0.07, 0.06], np.clip((lash * 0.9 + lash_low) * face, 0, 1))
    # lips, mouth fissure, nostrils
    st, top, bottom, lip = _mouth(x, y)
    col = _mix(col, np.asarray(p.lips) * (1 + 0.04 * n2[..., None]), lip * face * 0.9)
    col = _mix(col, [0.30, 0.13, 0.12], np.exp(-0.5 * ((y - st) / 0.5) ** 2) * _window(x, _MOUTH_U - 0.5, 0.8) * face)
    col = _mix(col, [0.22, 0.11, 0.09], 0.85 * _g(u, y, 6.3, -47.6, 2.0, 1.2) * face)
    # hair: over the cranium and the back of the head, down to the nape
    a = np.abs(np.angle(np.exp(1j * th)))  # 0 front .. pi back
    hairline = _smooth(a, [0.0, 0.55, 0.95, 1.25, 1.6, 2.2, np.pi], [80.0, 74.0, 45.0, 30.0, 28.0, -60.0, -80.0])
    hairline = hairline + 2.5 * n1
    hair_w = _step(y - hairline, 1.8)
    strands = 0.82 + 0.18 * np.sin(2 * np.pi * (0.9 * X / p.scale + 0.25 * Y / p.scale) / 1.3 + 3 * n1 + 2 * n2)
    col = _mix(col, np.asarray(p.hair) * (strands * (1 + 0.15 * n2))[..., None], hair_w)
    return np.clip(col, 0.0, 1.0)


def vertex_colours(p: HeadParams | None = None) -> np.ndarray:
    """(n, 3) float albedo at the vertices of :func:`head_mesh` (same order)."""
    p = p or HeadParams()
    ys, dome, th, P = _grid(p)
    T = np.broadcast_to(th[None, :], P.shape[:2])
    _, _, _, xf = _surface(T, ys[:, None], dome[:, None], p)
    S = P * p.scale
    c = skin_colour(S[..., 0], S[..., 1], S[..., 2], xf * p.scale, T, p)[:, :-1].reshape(-1, 3)
    crown = skin_colour(*(np.array([[0.0, 125.0, -2.0]]) * p.scale).T, np.zeros(1), np.full(1, np.pi), p)
    return np.vstack([c, crown])


def albedo(p: HeadParams | None = None, size: tuple[int, int] = (1024, 1024)) -> np.ndarray:
    """(h, w, 3) uint8 texture over (u, v) in trimesh's convention: texel column j is at
    u = j / (w - 1), row i at v = 1 - i / (h - 1) (row 0 is the crown)."""
    p = p or HeadParams()
    w, h = size
    ys, dome = _rows(p)
    nr = len(ys)
    th_cols = _columns(p, p.n_theta)
    # fractional row -> (y, dome): piecewise linear between rows, as the triangles are
    rows_y = np.concatenate([ys, [125.0]])
    rows_d = np.concatenate([dome, [0.0]])
    v = 1.0 - np.arange(h) / (h - 1)
    fr = v * nr
    y = np.interp(fr, np.arange(nr + 1), rows_y)
    d = np.interp(fr, np.arange(nr + 1), rows_d)
    fc = np.arange(w) / (w - 1) * p.n_theta
    th = np.interp(fc, np.arange(p.n_theta + 1), th_cols)
    T = np.broadcast_to(th[None, :], (h, w))
    X, Y, Z, xf = _surface(T, y[:, None], d[:, None], p)
    col = skin_colour(X * p.scale, Y * p.scale, Z * p.scale, xf * p.scale, T, p)
    return (col * 255 + 0.5).astype(np.uint8)


def textured_head(p: HeadParams | None = None, size: tuple[int, int] = (1024, 1024)) -> trimesh.Trimesh:
    """The head split at the texture seam (behind the head) with uv and the albedo image
    (``mesh.visual``: trimesh TextureVisuals).  Welded by position it is :func:`head_mesh`."""
    p = p or HeadParams()
    verts, faces, uv = _split_head(p)
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if trimesh.Trimesh(verts, faces, process=False).volume < 0:
        mesh.invert()
    material = trimesh.visual.material.SimpleMaterial(image=Image.fromarray(albedo(p, size)),
                                                       diffuse=[255, 255, 255, 255], name="scan_texture")
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, material=material)
    return mesh


def surface_points(mesh: trimesh.Trimesh, xy: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Points of the face at face coordinates (x, y): first hit of a ray along -z."""

    xy = np.asarray(xy, float).reshape(-1, 2) * scale
    origins = np.column_stack([xy, np.full(len(xy), 400.0 * scale)])
    dirs = np.tile([0.0, 0.0, -1.0], (len(xy), 1))
    face, pts, _ = first_hits(mesh, origins, dirs)
    if (face < 0).any():
        raise ValueError("a face point missed the synthetic head")
    return pts


@dataclass
class StrokeSpec:
    id: str
    xy: list                   # control points in face coordinates, drawing order
    params: dict = field(default_factory=dict)


def default_strokes() -> list[StrokeSpec]:
    """Forehead lines, crow's feet and one-sided nasolabial folds with shop parameters."""
    def line(x0, x1, y0, bow, n=9):
        x = np.linspace(x0, x1, n)
        return np.column_stack([x, y0 + bow * (1 - (x / max(abs(x0), abs(x1))) ** 2)]).tolist()

    fh = {"alpha": 0.5, "bulge": "both", "profile": "paper"}
    cf = {"depth_mm": 0.35, "width_mm": 0.9, "alpha": 0.5, "A": 0, "B": 30, "bulge": "both"}
    nl = {"depth_mm": 0.8, "width_mm": 2.4, "alpha": 0.4, "A": 10, "B": 70, "profile": "paper"}
    return [
        StrokeSpec("forehead-1", line(-38, 38, 50, 3), {**fh, "depth_mm": 0.5, "width_mm": 1.4, "A": 20, "B": 80}),
        StrokeSpec("forehead-2", line(-32, 32, 62, 2.5), {**fh, "depth_mm": 0.4, "width_mm": 1.2, "A": 25, "B": 75}),
        StrokeSpec("forehead-3", line(-24, 24, 39, 2), {**fh, "depth_mm": 0.3, "width_mm": 1.0, "A": 30, "B": 70}),
        # crow's feet start at the eye end (full depth there: A = 0, B = 30) and fan outward
        StrokeSpec("crowsfeet-l-1", [[51, 3], [56, 4.5], [61, 6], [65, 7.5]], cf),
        StrokeSpec("crowsfeet-l-2", [[51, -2], [56, -4.5], [60, -7], [63, -9.5]], cf),
        StrokeSpec("crowsfeet-r-1", [[-51, 3], [-56, 4.5], [-61, 6], [-65, 7.5]], cf),
        StrokeSpec("crowsfeet-r-2", [[-51, -2], [-56, -4.5], [-60, -7], [-63, -9.5]], cf),
        # nasolabial folds walk down from the nose wing; the cheek (lateral) side bulges:
        # on the subject's right (photo left) that is the walker's right, and vice versa
        StrokeSpec("nasolabial-r", [[-23, -42], [-27, -50], [-30, -58], [-31.5, -66], [-31, -73]],
                   {**nl, "bulge": "right"}),
        StrokeSpec("nasolabial-l", [[23, -42], [27, -50], [30, -58], [31.5, -66], [31, -73]],
                   {**nl, "bulge": "left"}),
    ]


def densify(xy: np.ndarray, step: float = 1.0) -> np.ndarray:
    """Polyline resampled at about ``step`` (same units) by arc length."""
    xy = np.asarray(xy, float)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s[-1] / step)) + 1)
    t = np.linspace(0, s[-1], n)
    return np.column_stack([np.interp(t, s, xy[:, i]) for i in range(xy.shape[1])])
