"""Colour of the figurine (issue 19): a colour per vertex of the final mesh, its writer, the
printed (gamut) preview colours.

Sources, in order of trust (``SOURCES``):

1. **scan** — the scan's own colour when the file has one: texture (OBJ + MTL + image, GLB)
   or vertex colours (PLY), read with trimesh (``visual.to_color()`` samples a texture at the
   vertices) and carried onto the final mesh by position: the final vertices are taken back
   to scan coordinates (``layout.scan_to_print`` inverted), so carved and thickened vertices
   take the colour of the scan surface they came from.
2. **photo** — the portrait projected by the alignment's camera onto the surface it sees:
   a vertex is seen when the first hit of the ray from the camera (Embree, against the
   repaired scan, or the final mesh itself: ``rays_on_final``) is the vertex's own surface;
   the weight falls to 0 at grazing angles
   (``colour.grazing_deg``) and is smoothed over the mesh so the seam to the fill is a blend.
3. **fill** — a skin tone sampled from the photo (the cheeks, between the eye corners and
   the mouth corners) for what neither covers (the back of the head).

Vertices far from any scan surface (the plinth) get ``colour.base_rgb`` ("base").

Wrinkles below the printer's limit (``inspect``: not visible) can be shaded into the
colour (order ``shade_wrinkles: true``): a darkened line of the wrinkle's printed width.

Output: ``figurine.3mf`` (``colour_format: 3mf`` in config/printers.yaml), the 3MF core
mesh with the Materials and Properties extension's ``m:colorgroup`` (one colour per vertex,
triangles' ``pid/p1/p2/p3``), its text laid out by numpy and deflated in pieces by two
threads (:func:`export_3mf`, :func:`zip_package`), read back with lxml
(:func:`read_3mf_colours`); its vertices are the STL's float32 values written with 9
significant digits (``%.9g``: they read back to the same float32), so both files have the
same geometry.
"""

from __future__ import annotations

import io
import struct
import time
import zipfile
import zlib
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import trimesh
from lxml import etree
from scipy.spatial import cKDTree
from skimage.color import deltaE_ciede2000, rgb2lab

from wrinkleproc import meshio, meshops
from wrinkleproc.camera import RAY_ROWS
from wrinkleproc.embree import intersector
from wrinkleproc.fileio import write_bytes
from wrinkleproc.render import primary_hits

SOURCES = ("scan", "photo", "fill", "base")
FORMATS = ("3mf", "ply")

NS_CORE = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
NS_MAT = "http://schemas.microsoft.com/3dmanufacturing/material/2015/02"
CONTENT_TYPES = ('<?xml version="1.0" encoding="UTF-8"?>\n'
                 '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
                 '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
                 '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
                 '</Types>')
RELS = ('<?xml version="1.0" encoding="UTF-8"?>\n'
        '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
        '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
        'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')


@dataclass
class ColourResult:
    """colors : (n, 3) uint8 sRGB per vertex of the final mesh; source : (n,) int8 index into
    SOURCES; shares : surface share per source (sums to 1); skin_rgb : the fill tone;
    photo_delta_e : median CIEDE2000 between the photo and the scan colour where both exist
    (raw and after one per-channel gain, the photo's exposure / white balance), None
    without scan colour; shaded : ids of wrinkles shaded into the colour."""

    colors: np.ndarray
    source: np.ndarray
    shares: dict
    skin_rgb: list
    scan_colour: str | None             # "texture" | "vertex" | None
    photo_delta_e: dict | None = None
    shaded: list = field(default_factory=list)
    path: Path | None = None
    format: str | None = None
    timings_s: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"format": self.format, "file": self.path.name if self.path else None,
                "scan_colour": self.scan_colour, "shares": self.shares, "skin_rgb": self.skin_rgb,
                "photo_vs_scan_delta_e": self.photo_delta_e, "shaded_wrinkles": self.shaded,
                "timings_s": self.timings_s}


# --------------------------------------------------------------------------- sources


def read_scan_colour(path: Path, mm_per_unit: float = 1.0) -> tuple[np.ndarray, np.ndarray, str] | None:
    """The scan file's own colour: (points (k, 3) mm, rgb (k, 3) float in [0, 1], kind) or
    None when the file has none (:func:`wrinkleproc.meshio.vertex_colours`).  The pipeline
    has it from validation already (``Customer.scan_colour``); this reads it again."""
    path = Path(path)
    if path.suffix.lower() == ".stl" or (path.suffix.lower() == ".ply" and not _ply_has_colour(path)):
        return None  # no colour to find: not worth loading 1M triangles again (0.4 s)
    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception:  # noqa: BLE001 - the geometry was loaded already; no colour is not an error
        return None
    got = meshio.vertex_colours(m)
    return None if got is None else (got[0] * mm_per_unit, got[1], got[2])


def customer_scan_colour(customer) -> tuple[np.ndarray, np.ndarray, str] | None:
    """A validated customer's scan colour as :func:`read_scan_colour` gives it: the one
    validation read with the scan (``Customer.scan_colour``, uint8: a textured OBJ parsed once,
    not twice), or the file read now when validation did not keep the scan."""
    if customer.mesh is None:
        return read_scan_colour(customer.scan, customer.mm_per_unit)
    if customer.scan_colour is None:
        return None
    pts, rgb, kind = customer.scan_colour
    return pts, rgb / 255.0, kind


def _ply_has_colour(path: Path) -> bool:
    """Whether a PLY file's header declares colour properties or a texture (``red`` /
    ``diffuse_red`` / ``texture_u`` / ``texcoord`` / a ``TextureFile`` comment): the header is
    text up to ``end_header`` in every PLY encoding.  Unreadable headers say yes (the full
    load decides)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(65536)
    except OSError:
        return True
    end = head.find(b"end_header")
    if end < 0:
        return True
    words = set(head[:end].lower().split())
    return bool(words & {b"red", b"diffuse_red", b"r", b"texture_u", b"texcoord", b"s", b"texturefile"})


def _by_rows(fn, X: np.ndarray, *args) -> np.ndarray:
    """``fn(X, *args)`` for a function of each row of a tall ``X`` (matrix products by 3 x 3:
    projections, frames), evaluated ``camera.RAY_ROWS`` rows at a time: each product stays on
    the calling thread (OpenBLAS wakes its thread pool past 4 * 65536 multiply-adds, which on
    a loaded 2-core machine made a 500k x 3 @ 3 x 3 take 0.12 s of wall and CPU instead of 5 ms,
    its threads spinning on after it).  The same rows as one call."""
    if len(X) <= RAY_ROWS:
        return fn(X, *args)
    return np.concatenate([fn(X[i:i + RAY_ROWS], *args) for i in range(0, len(X), RAY_ROWS)])


def _affine(X: np.ndarray, A: np.ndarray, b=0.0) -> np.ndarray:
    """X @ A.T + b for (k, 3) rows (see :func:`_by_rows`)."""
    return _by_rows(lambda x: x @ A.T + b, X)


def sample_image(image: np.ndarray, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples (k, 3) float in [0, 1] of an (h, w, 3) uint8 image at pixel centres
    ``px`` (k, 2) (x, y); and the mask of samples inside the image."""
    h, w = image.shape[:2]
    x, y = px[:, 0], px[:, 1]
    inside = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    im = image  # the four neighbours converted, not the whole image
    c = (im[y0, x0] * ((1 - fx) * (1 - fy)) + im[y0, x0 + 1] * (fx * (1 - fy))
         + im[y0 + 1, x0] * ((1 - fx) * fy) + im[y0 + 1, x0 + 1] * (fx * fy))
    return c / 255.0, inside


def skin_tone(photo: np.ndarray, names: list[str], photo_points: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Median colour of two cheek patches of the photo (half way from each outer eye corner to
    the mouth corner, radius 8 % of the eye distance); ``fallback`` (k, 3) when the
    landmarks are missing or the patches fall off the photo."""
    P = dict(zip(names, np.asarray(photo_points, float)))
    patches = []
    if all(n in P for n in ("exocanthion_r", "exocanthion_l", "cheilion_r", "cheilion_l")):
        eye = np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"])
        r = max(2, int(0.08 * eye))
        h, w = photo.shape[:2]
        for side in ("r", "l"):
            c = 0.5 * (P[f"exocanthion_{side}"] + P[f"cheilion_{side}"])
            x, y = int(round(c[0])), int(round(c[1]))
            if r <= x < w - r and r <= y < h - r:
                patches.append(photo[y - r:y + r + 1, x - r:x + r + 1].reshape(-1, 3).astype(float) / 255.0)
    pix = np.vstack(patches) if patches else np.asarray(fallback, float).reshape(-1, 3)
    if len(pix) == 0:
        return np.array([0.78, 0.62, 0.52])
    return np.median(pix, axis=0)


def vertex_adjacency(faces: np.ndarray, n: int) -> spla.LinearOperator:
    """Row-normalised vertex adjacency as an operator: the mean over the one-ring (each
    neighbour weighted by its faces in common, i.e. 2 inside the surface), itself included.

    With B the (n, m) vertex-face incidence, B B^T counts the faces two vertices share (its
    diagonal: each vertex's faces), so A = B B^T - diag(deg) + I and its row sums are
    2 deg + 1.  B^T is built as CSR straight from the face array (three entries a row, no
    sort), so the operator costs nothing to build; the assembled one-ring matrix took 0.4 s
    at 1M triangles for the same products."""
    faces = np.asarray(faces, np.int64)
    m = len(faces)
    Bt = sp.csr_matrix((np.ones(3 * m), faces.ravel(), np.arange(0, 3 * m + 1, 3)), shape=(m, n))
    B = Bt.T.tocsr()
    deg = np.bincount(faces.ravel(), minlength=n).astype(float)
    inv = 1.0 / (2.0 * deg + 1.0)
    return spla.LinearOperator((n, n), matvec=lambda x: inv * (B @ (Bt @ x) - deg * x + x), dtype=float)


def normals_and_areas(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted unit vertex normals (n, 3) and vertex areas (a third of each incident
    face's), from one pass of face cross products (meshops.face_cross)."""
    fc = meshops.face_cross(vertices, faces)
    n = len(vertices)
    fi = faces.ravel()
    vn = np.column_stack([np.bincount(fi, np.repeat(fc[:, k], 3), minlength=n) for k in range(3)])
    area = np.bincount(fi, np.repeat(np.linalg.norm(fc, axis=1) / 6.0, 3), minlength=n)
    return meshops.unit(vn), area


def within(points: np.ndarray, ref: np.ndarray, radius: float) -> np.ndarray:
    """(k,) bool: whether each point has a ``ref`` point within ``radius`` (exactly).

    On a grid of cells of edge radius / sqrt 3 (any two points in a cell are within radius):
    a point in a cell holding a ref point is near, a point 2 cells or more beyond the ref
    points' box is not, and only the others (the plinth, an inner shell: nearly all of a final
    mesh's vertices lie on the scan) are searched, in a KD tree of the ref points within 2
    cells of theirs (1M triangles: 0.45 -> 0.1 s against one search of all)."""
    points, ref = np.asarray(points, float), np.asarray(ref, float)
    near = np.zeros(len(points), bool)
    if len(ref) == 0 or len(points) == 0:
        return near
    h = radius / np.sqrt(3.0) * (1 - 1e-9) if radius > 0 else 0.0
    lo = ref.min(axis=0) - 2 * h
    shape = np.floor((ref.max(axis=0) + 2 * h - lo) / max(h, 1e-300)).astype(np.int64) + 1 if h else None
    if h == 0 or np.prod(shape.astype(float)) > 1 << 24:  # no grid (a 16 MB one at most): search all
        d, _ = cKDTree(ref).query(points, workers=-1, distance_upper_bound=2 * radius + 1e-9)
        return d <= radius

    def cells(p):
        c = (p - lo) * (1.0 / h)
        c = np.floor(c, out=c).astype(np.int64)
        u = c.view(np.uint64)  # negative indices wrap to huge: one comparison per axis
        ok = (u[:, 0] < shape[0]) & (u[:, 1] < shape[1]) & (u[:, 2] < shape[2])
        return np.where(ok, (c[:, 0] * shape[1] + c[:, 1]) * shape[2] + c[:, 2], 0), ok

    ref_cell, _ = cells(ref)
    occupied = np.zeros(int(np.prod(shape)), bool)
    occupied[ref_cell] = True
    cell, ok = cells(points)
    near[ok] = occupied[cell[ok]]
    rest = np.flatnonzero(ok & ~near)
    if len(rest):
        todo = np.zeros(shape, bool)
        todo.ravel()[cell[rest]] = True
        for axis in range(3):  # a ref point within radius is at most 2 cells away along each axis
            t = np.moveaxis(todo, axis, 0)
            src = t.copy()
            for k in (1, 2):
                t[k:] |= src[:-k]
                t[:-k] |= src[k:]
        d, _ = cKDTree(ref[todo.ravel()[ref_cell]]).query(points[rest], workers=-1,
                                                           distance_upper_bound=2 * radius + 1e-9)
        near[rest] = d <= radius
    return near


def photo_weights(points: np.ndarray, normals: np.ndarray, alignment, occluder: trimesh.Trimesh, *,
                  grazing_deg: tuple[float, float], tol_mm: float,
                  to_occluder: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pixel (k, 2) of each point in the photo and its weight in [0, 1]: 0 where the camera
    does not see it (occluded: the first hit of its ray is nearer than the point by more than
    ``tol_mm``, or outside the photo), ramping from 0 at ``grazing_deg[0]`` to 1 at
    ``grazing_deg[1]`` degrees above the surface's tangent plane.

    Rays are cast only for the points that can take the photo (inside it, facing the camera
    above ``grazing_deg[0]``: about half of a head), with Embree's own hit distance
    (:func:`wrinkleproc.render.primary_hits`, float32: ~1e-4 mm at a metre against the
    millimetre tolerance).  ``to_occluder``: a similarity (4, 4) from the points' frame to the
    occluder's when they differ (the final mesh in print coordinates: its Embree scene is the
    one the pipeline built for the inspection); the rays are mapped there and the hit
    distances back."""
    px = _by_rows(alignment.project, points)
    cam = getattr(alignment, "camera", None)
    if cam is not None:  # perspective: the ray from the camera centre through the point (no unprojection)
        o = np.broadcast_to(cam.center, points.shape)
        d = points - o
        expected = np.linalg.norm(d, axis=1)
        d = d / np.maximum(expected, 1e-12)[:, None]
    else:
        o, d = alignment.rays(px)
        d = d / np.maximum(np.linalg.norm(d, axis=1), 1e-12)[:, None]
        expected = np.einsum("ij,ij->i", points - o, d)
    cos = -np.einsum("ij,ij->i", normals, d)
    lo, hi = np.sin(np.radians(grazing_deg[0])), np.sin(np.radians(grazing_deg[1]))
    s = np.clip((cos - lo) / max(hi - lo, 1e-6), 0.0, 1.0)
    w = s * s * (3 - 2 * s)
    W, H = alignment.image_size
    w *= (px[:, 0] >= 0) & (px[:, 1] >= 0) & (px[:, 0] <= W - 1) & (px[:, 1] <= H - 1)
    cast = np.flatnonzero(w > 0)
    oc, dc = o[cast], d[cast]
    scale = 1.0
    if to_occluder is not None:
        T = np.asarray(to_occluder, float)
        scale = float(np.cbrt(np.linalg.det(T[:3, :3])))
        oc, dc = _affine(oc, T[:3, :3], T[:3, 3]), _affine(dc, T[:3, :3] / scale)
    face, t, _ = primary_hits(intersector(occluder), oc, dc)
    # seen: the first hit is the point's own surface, or the ray missed the scan (the point is
    # outside it: plinth, thickened shell)
    w[cast] *= (face < 0) | (t / scale >= expected[cast] - tol_mm)
    return px, w


def delta_e(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """CIEDE2000 between (k, 3) sRGB colours in [0, 1]."""
    return deltaE_ciede2000(rgb2lab(a.reshape(-1, 1, 3)), rgb2lab(b.reshape(-1, 1, 3))).ravel()


def apply_gamut(rgb: np.ndarray, gamut: dict | None) -> np.ndarray:
    """The colours as the printer prints them (a simple per-profile transform, printers.yaml
    ``colour_gamut``): saturation scaled about the luma, then the tone range mapped between
    the process's darkest and lightest printable colours."""
    if not gamut:
        return rgb
    c = np.asarray(rgb, float)
    luma = (c @ [0.2126, 0.7152, 0.0722])[..., None]
    c = np.clip(luma + float(gamut.get("saturation", 1.0)) * (c - luma), 0, 1)
    lo = np.asarray(gamut.get("black", [0, 0, 0]), float)
    hi = np.asarray(gamut.get("white", [1, 1, 1]), float)
    return lo + (hi - lo) * c ** float(gamut.get("gamma", 1.0))


# --------------------------------------------------------------------------- the stage


def colour_mesh(final: trimesh.Trimesh, scan_to_print, *, scan_colour=None, photo: np.ndarray | None = None,
                alignment=None, occluder: trimesh.Trimesh | None = None, settings: dict,
                wrinkles: list[dict] | None = None, rays_on_final: bool = False) -> ColourResult:
    """Colour per vertex of ``final`` (print coordinates).  ``scan_colour``: the output of
    :func:`read_scan_colour` (scan mm); ``alignment`` / ``photo``: the photo source;
    ``occluder``: the surface that hides parts from the camera (scan mm); ``wrinkles``:
    to shade, dicts with ``points3d`` (print coordinates) and ``width_mm`` (printed).
    ``rays_on_final``: the camera's rays are cast on ``final`` itself (print coordinates)
    instead of ``occluder`` (still the scan the plinth is told from): the same visibility
    within the tolerance (carving and decimation move the surface by less), and an Embree
    scene the pipeline has built already for the inspection, where the occluder's costs
    ~1 s to build at 1M triangles."""
    t0 = time.perf_counter()
    timings = {}
    V = np.asarray(final.vertices, float)
    F = np.asarray(final.faces, np.int64)
    n = len(V)
    M = np.asarray(scan_to_print, float)
    A = M[:3, :3]
    P = _affine(V - M[:3, 3], np.linalg.inv(A))      # back to scan coordinates (mm)
    R = A / np.cbrt(np.linalg.det(A))                 # rotation part (uniform scale)
    Np, area = normals_and_areas(V, F)
    N = _affine(Np, R.T)                              # normals in scan coordinates
    base_rgb = np.asarray(settings["base_rgb"], float)
    far = float(settings["far_mm"])
    colors = np.zeros((n, 3))
    source = np.full(n, SOURCES.index("fill"), np.int8)

    # distance to the scan surface (nearest scan point), scan mm: the plinth is "base"
    if scan_colour is not None:  # the 4 nearest scan points, to interpolate their colours
        k = max(1, min(4, len(scan_colour[0])))
        tree = cKDTree(scan_colour[0], balanced_tree=False)  # sliding midpoint: builds in half the time
        dist, idx = tree.query(P, k=k, workers=-1)
        dist, idx = dist.reshape(n, k), idx.reshape(n, k)
        based = dist[:, 0] > far
    else:  # only "farther than far_mm" is asked: ~200k scan vertices are dense enough (scans: 0.2-2 mm apart)
        ref_pts = np.asarray(occluder.vertices) if occluder is not None else P
        based = ~within(P, ref_pts[::max(1, len(ref_pts) // 200000)], far)
    timings["nearest"] = time.perf_counter() - t0

    t = time.perf_counter()
    photo_rgb = w = None
    # with scan colour the photo is only compared with it: a spread subsample of vertices is enough
    sub = np.arange(0, n, max(1, int(np.ceil(n / 40000)))) if scan_colour is not None else slice(None)
    if alignment is not None and photo is not None and occluder is not None:
        px, w = photo_weights(P[sub], N[sub], alignment, final if rays_on_final else occluder,
                              grazing_deg=tuple(settings["grazing_deg"]), tol_mm=float(settings["visibility_tol_mm"]),
                              to_occluder=M if rays_on_final else None)
        photo_rgb, _ = sample_image(photo, px)
    if w is not None and scan_colour is None:  # the photo colours the mesh: blend its seam
        S = vertex_adjacency(F, n)
        for _ in range(int(settings["smooth_iterations"])):  # the seam to the fill is a blend, not an edge
            w = np.minimum(w, S @ w)  # eroded first: the blend stays inside what the camera saw
        for _ in range(int(settings["smooth_iterations"])):
            w = S @ w
    timings["photo"] = time.perf_counter() - t

    fallback = photo_rgb[w > 0.9] if photo_rgb is not None else np.zeros((0, 3))
    skin = (skin_tone(photo, alignment.names, alignment.photo_points, fallback)
            if photo is not None and alignment is not None else np.array([0.78, 0.62, 0.52]))
    delta = None
    if scan_colour is not None:
        wt = 1.0 / np.maximum(dist, 1e-6)
        wt /= wt.sum(axis=1, keepdims=True)
        colors = np.einsum("ij,ijk->ik", wt, scan_colour[1][idx])
        source[:] = SOURCES.index("scan")
        if photo_rgb is not None:
            both = (w > 0.9) & ~based[sub]
            if both.sum() >= 100:
                ph, sc_rgb = photo_rgb[both], colors[sub][both]
                gain = np.median(sc_rgb, axis=0) / np.maximum(np.median(ph, axis=0), 1e-6)
                raw = delta_e(ph, sc_rgb)
                bal = delta_e(np.clip(ph * gain, 0, 1), sc_rgb)
                # the photo's shading is in its lightness: the colour alone (L* of the scan's)
                lab_p, lab_s = rgb2lab(ph.reshape(-1, 1, 3)), rgb2lab(sc_rgb.reshape(-1, 1, 3))
                lab_p[..., 0] = lab_s[..., 0]
                chroma = deltaE_ciede2000(lab_p, lab_s).ravel()
                delta = {"median_raw": float(np.median(raw)), "median_balanced": float(np.median(bal)),
                         "p90_balanced": float(np.percentile(bal, 90)), "median_chroma": float(np.median(chroma)),
                         "vertices": int(both.sum()), "gain_rgb": np.round(gain, 4).tolist()}
    elif photo_rgb is not None:
        colors = w[:, None] * photo_rgb + (1 - w[:, None]) * skin
        source[:] = np.where(w >= 0.5, SOURCES.index("photo"), SOURCES.index("fill"))
    else:
        colors[:] = skin
    colors[based] = base_rgb
    source[based] = SOURCES.index("base")

    t = time.perf_counter()
    shaded = []
    for wr in wrinkles or []:
        if shade_wrinkle(colors, V, wr, float(settings["shade_strength"])):
            shaded.append(wr["id"])
    timings["shade"] = time.perf_counter() - t

    total = max(float(area.sum()), 1e-12)
    shares = {s: round(float(area[source == i].sum()) / total, 4) for i, s in enumerate(SOURCES)}
    timings["total"] = time.perf_counter() - t0
    return ColourResult(colors=(np.clip(colors, 0, 1) * 255 + 0.5).astype(np.uint8), source=source, shares=shares,
                        skin_rgb=np.round(skin, 4).tolist(), scan_colour=scan_colour[2] if scan_colour else None,
                        photo_delta_e=delta, shaded=shaded, timings_s={k: round(v, 3) for k, v in timings.items()})


def shade_wrinkle(colors: np.ndarray, V: np.ndarray, wrinkle: dict, strength: float) -> bool:
    """Darken ``colors`` in place along a wrinkle: within half its printed width of its
    polyline, by ``strength`` at the centre line falling to 0 at the edge."""
    pts = np.asarray(wrinkle["points3d"], float)
    half = 0.5 * float(wrinkle["width_mm"])
    if len(pts) < 2 or half <= 0:
        return False
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    dense = np.column_stack([np.interp(np.arange(0, s[-1] + 1e-9, half / 4), s, pts[:, i]) for i in range(3)])
    d, _ = cKDTree(dense).query(V, distance_upper_bound=half, workers=-1)
    near = np.isfinite(d)
    if not near.any():
        return False
    colors[near] *= (1.0 - strength * (1.0 - (d[near] / half) ** 2))[:, None]
    return True


# --------------------------------------------------------------------------- writers
#
# The 3MF model is ~100 MB of XML at 1M triangles, numbers only.  It is laid out by numpy as
# fixed-width ASCII cells, NUL where a number is shorter than its cell, and the NULs dropped
# with one ``bytes.translate`` per piece (C speed, ~1 ns a byte): 1M triangles 1.4 -> 0.45 s
# against ``%``-formatting the same text (issue 19).


def _uint_table(n: int) -> tuple[np.ndarray, int]:
    """The decimal digits of 0 .. n-1 as an (n,) array of w-byte cells (numpy void ``Vw``,
    w the digits of n-1), right-aligned with NUL before them; and w."""
    w = len(str(max(n - 1, 0)))
    i = np.arange(n, dtype=np.int64)[:, None]
    p = 10 ** np.arange(w - 1, -1, -1, dtype=np.int64)
    cells = np.where((i < p) & (p > 1), 0, i // p % 10 + 48).astype(np.uint8)
    return cells.view(f"V{w}").ravel(), w


_DIGITS3 = _uint_table(1000)[0].view(np.uint8).reshape(1000, 3).copy()
_DIGITS3[:, :2] = np.maximum(_DIGITS3[:, :2], 48)            # 0 .. 999 with leading zeros: "007"
_DIGITS3 = _DIGITS3.view("V3").ravel()
_POW10 = 10.0 ** np.arange(-70, 71)                           # _POW10[70 + k] = 10^k
_FLOAT_W = 24
PIECE_ROWS = 65536  # vertices or triangles per piece of the model's text (4-5 MB), deflated on its own


def _float_templates() -> tuple[np.ndarray, np.ndarray]:
    """For each sign s, decimal exponent e in [-4, 8] and last significant digit L in [0, 8]
    of a 9-digit mantissa: the constant characters of its ``%.9g`` cell (sign, ``0.`` and
    leading zeros for e < 0, the point after digit e when digits follow it) and the mask of
    the digit places kept (trailing zeros dropped).  Cell: 6 places of sign and leading
    part, then digit j at 6 + 2 j, a point place after each digit."""
    tpl = np.zeros((2, 13, 9, _FLOAT_W), np.uint8)
    keep = np.zeros((2, 13, 9, _FLOAT_W), np.uint8)
    j = np.arange(9)
    for s in range(2):
        for e in range(-4, 9):
            for last in range(9):
                t, k = tpl[s, e + 4, last], keep[s, e + 4, last]
                t[0] = ord("-") * s
                if e < 0:
                    t[1:2 - e] = np.frombuffer(b"0." + b"0" * (-e - 1), np.uint8)
                k[6 + 2 * j[j <= max(last, e)]] = 255
                if 0 <= e < last:
                    t[7 + 2 * e] = ord(".")
    cell = f"V{_FLOAT_W}"
    return tpl.reshape(-1, _FLOAT_W).view(cell).ravel(), keep.reshape(-1, _FLOAT_W).view(cell).ravel()


_FLOAT_TPL, _FLOAT_KEEP = _float_templates()


def float_cells(x: np.ndarray) -> np.ndarray:
    """``"%.9g" % v`` for each value of ``x`` (float32 values), as (k,) cells of 24 bytes
    (``V24``) with NUL in the unused places: byte for byte Python's text once the NULs are
    dropped.  9 significant digits read back to the same float32 (float32 needs 9).

    For 1e-4 <= |v| < 1e9 (%g's positional range) the 9-digit mantissa m = rint(|v| 10^(8-e))
    is exact: |v| 10^k for a float32 and k <= 12 is exact in float64 (24 + 28 bits), so rint's
    half-to-even is the correctly rounded decimal, as Python's; its digits come from a table
    of 000 .. 999.  Zeros and the rare values outside that range (and inf / nan) are
    formatted by Python."""
    x = np.asarray(x, np.float64)
    k = len(x)
    a = np.abs(x)
    finite = np.isfinite(a) & (a > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.clip(np.floor(np.log10(np.where(finite, a, 1.0))), -60, 60).astype(np.int64)
    m = np.rint(a * _POW10[78 - e])
    e += (m >= 1e9).view(np.int8) - ((m < 1e8) & finite).view(np.int8)   # log10's floor off by one, or 9.99..95 -> 10
    regular = finite & (e >= -4) & (e <= 8)
    m = np.where(regular, np.rint(a * _POW10[78 - e]), 1e8).astype(np.int64)
    e = np.where(regular, e, 0)
    hi = m // 1000000
    mid = (m - hi * 1000000) // 1000
    digits = _DIGITS3[np.column_stack([hi, mid, m - hi * 1000000 - mid * 1000])].view(np.uint8).reshape(k, 9)
    last = 8 - np.argmax(digits[:, ::-1] != 48, axis=1)
    t = (np.signbit(x) * 13 + e + 4) * 9 + last
    cells = np.zeros((k, _FLOAT_W), np.uint8)
    cells[:, 6::2] = digits
    cells &= _FLOAT_KEEP[t].view(np.uint8).reshape(k, _FLOAT_W)
    cells |= _FLOAT_TPL[t].view(np.uint8).reshape(k, _FLOAT_W)
    for i in np.flatnonzero(~regular):
        s = ("%.9g" % x[i]).encode("ascii")
        cells[i] = 0
        cells[i, :len(s)] = np.frombuffer(s, np.uint8)
    return cells.view(f"V{_FLOAT_W}").ravel()


def _ascii_rows(parts: list) -> bytes:
    """Rows of text from columns: ``parts`` are constant bytes or (k,) arrays of fixed-width
    cells (numpy void), side by side in each row; NULs dropped."""
    k = next(len(p) for p in parts if not isinstance(p, bytes))
    dt = np.dtype([(f"f{i}", f"V{len(p)}" if isinstance(p, bytes) else p.dtype) for i, p in enumerate(parts)])
    out = np.empty(k, dt)
    for i, p in enumerate(parts):
        out[f"f{i}"] = np.void(p) if isinstance(p, bytes) else p
    return out.tobytes().translate(None, b"\0")


def _model_xml(V: np.ndarray, F: np.ndarray, uniq: np.ndarray, inv: np.ndarray) -> Iterator[bytes]:
    """The 3D model part of a 3MF package, in pieces of ``PIECE_ROWS`` elements (a few MB, see
    :func:`export_3mf`)."""
    chunk = PIECE_ROWS
    yield ('<?xml version="1.0" encoding="UTF-8"?>\n'
           f'<model xmlns="{NS_CORE}" xmlns:m="{NS_MAT}" unit="millimeter" xml:lang="en-US">\n<resources>\n'
           '<m:colorgroup id="1">\n').encode("ascii")
    yield "".join('<m:color color="#%02X%02X%02XFF"/>\n' % tuple(c) for c in uniq.tolist()).encode("ascii")
    yield (f'</m:colorgroup>\n<object id="2" type="model" pid="1" pindex="{int(inv[0]) if len(inv) else 0}">'
           '\n<mesh>\n<vertices>\n').encode("ascii")
    for i in range(0, len(V), chunk):
        v = V[i:i + chunk]
        yield _ascii_rows([b'<vertex x="', float_cells(v[:, 0]), b'" y="', float_cells(v[:, 1]),
                           b'" z="', float_cells(v[:, 2]), b'"/>\n'])
    yield b"</vertices>\n<triangles>\n"
    # the triangles' pid is the object's (pid="1"): not repeated on each of them (8 bytes a triangle)
    vi, _ = _uint_table(len(V))
    ci, _ = _uint_table(len(uniq))
    for i in range(0, len(F), chunk):
        f = F[i:i + chunk]
        p = inv[f]
        yield _ascii_rows([b'<triangle v1="', vi[f[:, 0]], b'" v2="', vi[f[:, 1]], b'" v3="', vi[f[:, 2]],
                           b'" p1="', ci[p[:, 0]], b'" p2="', ci[p[:, 1]], b'" p3="', ci[p[:, 2]], b'"/>\n'])
    yield b'</triangles>\n</mesh>\n</object>\n</resources>\n<build>\n<item objectid="2"/>\n</build>\n</model>\n'


def export_3mf(mesh: trimesh.Trimesh, colors: np.ndarray) -> bytes:
    """A 3MF package (millimetres) of ``mesh`` with one colour per vertex: the core
    ``mesh`` and a Materials extension ``m:colorgroup`` of the distinct colours, each
    triangle's ``p1/p2/p3`` naming its corners' colours in the object's ``pid`` group (3MF core spec 1.3 §4,
    Materials and Properties extension 1.2 §3).  Vertices are the mesh's values rounded to
    float32, as in the binary STL, printed with 9 significant digits (``%.9g``: they read back
    to the same float32).  The elements are numbers only, so the XML is laid out by numpy as
    text (:func:`float_cells`, :func:`_ascii_rows`; lxml element by element took 35 s for 112k
    triangles under load, ``%``-formatting 1.4 s for 1M); :func:`read_3mf_colours` parses it
    back with lxml.  The text is made in pieces while a second thread deflates the previous
    piece (zlib releases the GIL)."""
    V = np.asarray(mesh.vertices, np.float32).astype(np.float64)
    F = np.asarray(mesh.faces, np.int64)
    rgb = np.asarray(colors, np.uint8)[:, :3]
    key = (rgb[:, 0].astype(np.int32) << 16) | (rgb[:, 1].astype(np.int32) << 8) | rgb[:, 2]
    ukey, inv = np.unique(key, return_inverse=True)  # one int per colour: unique(axis=0) sorts rows, 5x slower
    uniq = np.column_stack([ukey >> 16, (ukey >> 8) & 255, ukey & 255])
    inv = inv.ravel()
    parts = [("[Content_Types].xml", [CONTENT_TYPES.encode("ascii")]), ("_rels/.rels", [RELS.encode("ascii")]),
             ("3D/3dmodel.model", _model_xml(V, F, uniq, inv))]
    return zip_package(parts)


DEFLATE_LEVEL = 1  # zlib level 1: 0.7 s a 100 MB model; level 5 5x the time for 20 % less


def zip_package(entries: list[tuple[str, Iterator[bytes]]], *, workers: int = 2) -> bytes:
    """A zip file (the container of a 3MF package: OPC, ZIP_DEFLATED entries, fixed 1980
    dates, so the same input gives the same bytes) of ``entries``: (name, pieces of its
    bytes).  Each piece is deflated on its own by ``workers`` threads (zlib releases the GIL)
    while the caller's generator makes the next ones; the pieces' raw deflate streams end in
    a sync flush (a byte-aligned empty stored block) but the last, so joined they are one
    valid deflate stream (as pigz writes them; each piece starts without the previous one's
    window: at pieces of a few MB no measurable size).  Entries and the whole file below
    4 GiB (no zip64: a 3MF of 1M triangles is 0.1 GB of XML)."""
    local, central = [], []
    offset = 0
    with ThreadPoolExecutor(max(1, workers)) as pool:
        for name, pieces in entries:
            crc, size, pending, chunks = 0, 0, [], []
            for piece in pieces:
                crc, size = zlib.crc32(piece, crc), size + len(piece)
                pending.append(pool.submit(_deflate_piece, piece, False))
                while len(pending) > workers + 1:  # bounded: the text is made no faster than it is deflated
                    chunks.append(pending.pop(0).result())
            chunks.extend(f.result() for f in pending)
            chunks.append(_deflate_piece(b"", True))
            data = b"".join(chunks)
            if max(size, offset + len(data)) >= 0xFFFFFFFF:
                raise ValueError(f"{name}: {size} bytes, more than a zip without zip64 holds")
            fields = struct.pack("<HHHHHIIIH", 20, 0, 8, 0, 0x21, crc, len(data), size, len(name))
            header = b"PK\x03\x04" + fields + b"\0\0" + name.encode("ascii")
            central.append(b"PK\x01\x02" + struct.pack("<H", 20) + fields
                           + struct.pack("<HHHHII", 0, 0, 0, 0, 0, offset) + name.encode("ascii"))
            local += [header, data]
            offset += len(header) + len(data)
    directory = b"".join(central)
    end = b"PK\x05\x06" + struct.pack("<HHHHIIH", 0, 0, len(central), len(central), len(directory), offset, 0)
    return b"".join(local) + directory + end


def _deflate_piece(data: bytes, last: bool) -> bytes:
    """One piece of a raw deflate stream (see :func:`zip_package`)."""
    c = zlib.compressobj(DEFLATE_LEVEL, zlib.DEFLATED, -15)
    return c.compress(data) + c.flush(zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH)


def read_3mf_colours(path_or_bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An independent reader of a 3MF file's first object, following the 3MF core and
    Materials specifications (lxml, not trimesh, not our writer's layout): vertices (n, 3)
    float32, triangles (m, 3) and per-vertex colours (n, 3) uint8 from the triangles'
    colour-group indices (``p1`` alone, or the object's ``pindex``, colour a whole triangle)."""
    data = path_or_bytes if isinstance(path_or_bytes, bytes) else Path(path_or_bytes).read_bytes()
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        root = etree.fromstring(z.read("3D/3dmodel.model"), etree.XMLParser(huge_tree=True))
    ns = {"c": NS_CORE, "m": NS_MAT}
    groups = {g.get("id"): np.array([[int(c.get("color")[i:i + 2], 16) for i in (1, 3, 5)]
                                     for c in g.findall("m:color", ns)], np.uint8)
              for g in root.iterfind(".//m:colorgroup", ns)}
    obj = root.find(".//c:object", ns)
    V = np.array([[v.get("x"), v.get("y"), v.get("z")] for v in obj.iterfind(".//c:vertex", ns)], np.float32)
    tris = obj.findall(".//c:triangle", ns)
    F = np.array([[t.get("v1"), t.get("v2"), t.get("v3")] for t in tris], np.int64)
    pid = obj.get("pid")
    default = obj.get("pindex", "0")
    P = np.array([[t.get("p1", default), t.get("p2", t.get("p1", default)), t.get("p3", t.get("p1", default))]
                  for t in tris], np.int64)
    g = groups[{t.get("pid", pid) for t in tris[:1]}.pop()] if tris else np.zeros((1, 3), np.uint8)
    C = np.zeros((len(V), 3), np.uint8)
    C[F.ravel()] = g[P.ravel()]
    return V, F, C


def write_colour(mesh: trimesh.Trimesh, colors: np.ndarray, out_dir: Path, fmt: str) -> Path:
    """``figurine.<fmt>`` in ``out_dir``, atomically: 3MF (colour group) or PLY (vertex colours)."""
    if fmt == "3mf":
        path = Path(out_dir) / "figurine.3mf"
        write_bytes(path, export_3mf(mesh, colors))
    elif fmt == "ply":
        path = Path(out_dir) / "figurine_colour.ply"
        m = trimesh.Trimesh(np.asarray(mesh.vertices, np.float32).astype(float), mesh.faces, process=False)
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.column_stack(
            [colors, np.full(len(colors), 255, np.uint8)]))
        write_bytes(path, trimesh.exchange.ply.export_ply(m, encoding="binary"))
    else:
        raise ValueError(f"unknown colour_format {fmt!r} (one of {', '.join(FORMATS)})")
    return path
