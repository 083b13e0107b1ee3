"""A synthetic head and customer folders made by our own code (samples, tests, benchmarks).

The head is a generalised cylinder around the vertical axis, in millimetres: x is the
subject's left, y up, z forward (the face looks along +z); the eyes are at y = 0.  Facial
features (brow ridge, eye sockets, nose, lips, chin, cheekbones, ears) are smooth bumps
added to a superelliptic cross-section.  The surface is open at the neck, like a scan.
No third-party data is used.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.interpolate import PchipInterpolator

from wrinkleproc.render import first_hits

#: Landmark positions in face coordinates (x, y) before they are put on the surface.
LANDMARKS_XY: dict[str, tuple[float, float]] = {
    "exocanthion_r": (-46.0, 0.5), "exocanthion_l": (46.0, 0.5),
    "endocanthion_r": (-16.0, 0.0), "endocanthion_l": (16.0, 0.0),
    "pronasale": (0.0, -38.0), "alare_r": (-19.0, -43.0), "alare_l": (19.0, -43.0),
    "subnasale": (0.0, -49.0), "cheilion_r": (-25.0, -68.0), "cheilion_l": (25.0, -68.0),
    "labrale_superius": (0.0, -61.0), "labrale_inferius": (0.0, -76.5), "pogonion": (0.0, -104.0),
    "glabella": (0.0, 16.0), "nasion": (0.0, 6.0),
}


@dataclass
class HeadParams:
    scale: float = 1.0          # overall size
    nose: float = 1.0           # nose protrusion factor
    width: float = 1.0          # head width factor
    n_theta: int = 256          # columns around the head
    n_face_rows: int = 190      # rows from the neck to the forehead (y <= 40)
    n_dome_rows: int = 60       # rows over the cranium


def _smooth(x, xp, fp):
    """Shape-preserving C1 interpolation (no shading bands), constant beyond the ends."""

    xp = np.asarray(xp, float)
    return PchipInterpolator(xp, np.asarray(fp, float), extrapolate=False)(np.clip(x, xp[0], xp[-1]))


def _g(x, y, cx, cy, sx, sy):
    return np.exp(-0.5 * (((x - cx) / sx) ** 2 + ((y - cy) / sy) ** 2))


def _window(v, half, soft):
    return 1.0 / (1.0 + np.exp((np.abs(v) - half) / soft))


def face_relief(x: np.ndarray, y: np.ndarray, p: HeadParams) -> np.ndarray:
    """Forward (z) displacement of the face at face coordinates (x, y), mm."""
    h = np.zeros_like(x)
    for s in (-1, 1):
        h += -9.0 * _g(x, y, 32 * s, 1, 17, 11)          # eye sockets
        h += 5.0 * _g(x, y, 32 * s, 0, 10, 6.5)           # closed eyelids over the eyeballs
        h += 5.0 * _g(x, y, 48 * s, -18, 16, 12)          # cheekbones
        h += -3.0 * _g(x, y, 62 * s, 20, 10, 15)          # temples
        h += 8.5 * p.nose * _g(x, y, 18.5 * s, -43, 6, 5)  # nose wings (alae)
    h += 5.0 * np.exp(-0.5 * ((y - 15) / 6) ** 2) * _window(x, 46, 5)  # brow ridge
    # nose: ridge from the nasion down to the tip, then back to the subnasale
    ny = np.array([12.0, 6.0, -10.0, -30.0, -38.0, -44.0, -50.0, -56.0])
    nh = np.array([0.0, 3.0, 9.0, 18.0, 22.0, 17.0, 4.0, 0.0])
    nw = np.array([7.0, 7.5, 8.5, 10.0, 11.0, 12.0, 10.5, 9.0])
    ridge = _smooth(-y, -ny, nh) * p.nose
    width = _smooth(-y, -ny, nw)
    h += ridge * np.exp(-0.5 * (x / width) ** 2)
    h += 8.0 * _g(x, y, 0, -66, 30, 16)                   # muzzle over the teeth
    h += 5.0 * _g(x, y, 0, -60.5, 19, 4.5)                # upper lip
    h += 5.0 * _g(x, y, 0, -76, 17, 4.5)                  # lower lip
    h += -2.5 * np.exp(-0.5 * ((y + 68) / 1.4) ** 2) * _window(x, 23, 2.5)  # mouth line
    h += -2.0 * _g(x, y, 0, -88, 14, 3)                   # mentolabial sulcus
    h += 9.0 * _g(x, y, 0, -103, 17, 10)                  # chin
    return h


def head_mesh(p: HeadParams | None = None) -> trimesh.Trimesh:
    """The synthetic head, open at the neck, in millimetres (see module doc for axes)."""
    p = p or HeadParams()
    # rows: uniform in y from the neck to the forehead, then uniform in angle over the dome
    y_face = np.linspace(-185.0, 40.0, p.n_face_rows, endpoint=False)
    phi = np.linspace(0.0, np.pi / 2, p.n_dome_rows + 1)[:-1]
    y_dome = 40.0 + 85.0 * np.sin(phi)
    ys = np.concatenate([y_face, y_dome])
    dome = np.concatenate([np.ones_like(y_face), np.cos(phi)])
    cy = [-185, -140, -120, -100, -70, -30, 0, 28, 40]
    ax = _smooth(ys, cy, [50, 50, 56, 62, 68, 72, 74, 75.7, 76]) * p.width
    az = _smooth(ys, cy, [52, 54, 66, 84, 92, 96, 97, 95.3, 95])
    zc = _smooth(ys, cy, [-18, -15, -8, -4, -2, 0, 0, -1.7, -2])
    ax, az = ax * dome, az * dome
    th = np.linspace(0.0, 2 * np.pi, p.n_theta, endpoint=False)
    T, _ = np.meshgrid(th, ys)
    s, c = np.sin(T), np.cos(T)
    e = 2.0 / np.where(c > 0, 2.5, 2.0)  # flatter front (superellipse), round back
    X = ax[:, None] * np.sign(s) * np.abs(s) ** e
    Z = zc[:, None] + az[:, None] * np.sign(c) * np.abs(c) ** e
    Y = np.broadcast_to(ys[:, None], X.shape).copy()
    front = np.clip((c - 0.15) / 0.45, 0, 1) ** 2
    front = front * (3 - 2 * front)
    Z = Z + face_relief(X, Y, p) * front
    side = np.clip((np.abs(s) - 0.75) / 0.2, 0, 1)
    ear = 14.0 * np.exp(-0.5 * (((Y + 8) / 26) ** 2 + ((Z + 8) / 10) ** 2)) * side
    X = X + np.sign(s) * ear
    verts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    top = np.array([[0.0, 125.0, -2.0]])
    verts = np.vstack([verts, top]) * p.scale
    nr, nc = len(ys), p.n_theta
    r, q = np.meshgrid(np.arange(nr - 1), np.arange(nc), indexing="ij")
    a = r * nc + q
    b = r * nc + (q + 1) % nc
    cc = (r + 1) * nc + (q + 1) % nc
    d = (r + 1) * nc + q
    # outward orientation: rows go up, columns turn from +z towards +x
    quads = np.column_stack([a.ravel(), d.ravel(), cc.ravel(), b.ravel()])
    faces = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    last = (nr - 1) * nc + np.arange(nc)
    fan = np.column_stack([last, np.full(nc, len(verts) - 1), (np.roll(last, -1))])
    faces = np.vstack([faces, fan])
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:  # open mesh: volume sign still says which way the faces point
        mesh.invert()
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
