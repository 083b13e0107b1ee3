"""Headless previews by ray casting (trimesh + embreex), no GPU or display needed.

One primary ray per pixel through a :class:`~wrinkleproc.camera.Camera` (:func:`cast`);
shading (:func:`shade`, as often as needed on one cast: views that differ only in light or
colour cast their rays once) uses smooth (barycentric-interpolated) vertex normals, an
ambient term, a key light and an optional low raking light so shallow grooves show.  ``render`` also returns the hit face
and depth per pixel, which the annotation page uses to map clicks to the surface.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import trimesh
from PIL import Image

from wrinkleproc.camera import Camera
from wrinkleproc.embree import Intersector, intersector
from wrinkleproc.fileio import write_bytes


@dataclass
class Render:
    """image : (h, w, 3) uint8; face : (h, w) int64 hit face or -1; depth : (h, w) float
    distance along the ray (inf where nothing was hit); points : (h, w, 3) hit positions."""

    image: np.ndarray
    face: np.ndarray
    depth: np.ndarray
    points: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        return self.face >= 0


def first_hits(mesh: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray, rmi=None):
    """First hit per ray. Returns (face (n,) int64 with -1 for a miss, points (n, 3), t (n,))."""
    rmi = rmi or intersector(mesh)
    n = len(origins)
    face = np.full(n, -1, dtype=np.int64)
    pts = np.full((n, 3), np.nan)
    if n == 0:
        return face, pts, np.full(n, np.inf)
    tri, ray, loc = rmi.intersects_id(origins, directions, multiple_hits=False, return_locations=True)
    face[ray] = tri
    pts[ray] = loc
    t = np.full(n, np.inf)
    t[ray] = np.einsum("ij,ij->i", loc - origins[ray], directions[ray])
    return face, pts, t


def primary_hits(rmi: Intersector, origins: np.ndarray, directions: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hit per ray straight from Embree, for images: (face (n,) int64, -1 for a miss;
    t (n,), inf for a miss; barycentric coordinates (n, 3), zero for a miss).  Embree's own
    distance and (u, v) in float32 instead of trimesh's float64 plane intersection and
    barycentric solve (a third of a preview's time); measurements use :func:`first_hits`.
    ``directions`` unit length."""
    res = rmi._scene.run(origins, directions, output=1)  # embree.ScaledScene: scaled, float32
    face = res["primID"].astype(np.int64)
    hit = face >= 0
    t = np.where(hit, res["tfar"].astype(np.float64) / rmi._scene.scale, np.inf)
    u, v = res["u"].astype(np.float64), res["v"].astype(np.float64)
    bary = np.where(hit[:, None], np.column_stack([1.0 - u - v, u, v]), 0.0)
    return face, t, bary


def smooth_normals_at(mesh: trimesh.Trimesh, face: np.ndarray, points: np.ndarray, bary: np.ndarray | None = None
                      ) -> np.ndarray:
    """(n, 3) interpolated vertex normals at ``points`` lying on faces ``face`` (all >= 0);
    ``bary``: their barycentric coordinates when already known (:class:`Hits`)."""
    if bary is None:
        bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face], points)
    vn = mesh.vertex_normals[mesh.faces[face]]  # (n, 3, 3)
    n = np.einsum("ij,ijk->ik", bary, vn)
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    return n


@dataclass
class Hits:
    """One ray cast of a mesh through a camera (:func:`cast`), shaded by :func:`shade` as
    often as needed: views that differ only in light or colour cast their rays once.

    face, points, t : per ray (supersampled grid, row-major) as :func:`first_hits`;
    hit : face >= 0; dirs : (n, 3) ray directions; bary, normals : (k, 3) barycentric
    coordinates and smooth normals (turned towards the viewer) at the k hits.
    pixel, weight : (n,) the pixel (row-major index) each ray shades and its share of it,
    for an adaptive cast (:func:`cast` with ``adaptive``); None for a full grid."""

    mesh: trimesh.Trimesh
    camera: Camera
    supersample: int
    face: np.ndarray
    points: np.ndarray
    t: np.ndarray
    dirs: np.ndarray
    hit: np.ndarray
    bary: np.ndarray
    normals: np.ndarray
    pixel: np.ndarray | None = None
    weight: np.ndarray | None = None
    centre: tuple | None = None  # adaptive: (face, t, points) of the pixel-centre rays, for the Render


#: adaptive supersampling: a pixel gets its s x s rays when its centre ray differs from a
#: 4-neighbour's -- hit / miss, another depth by more than EDGE_DEPTH_PX pixel footprints,
#: normals more than EDGE_NORMAL_DEG apart (silhouettes, occlusions, creases, groove walls)
EDGE_DEPTH_PX = 3.0
EDGE_NORMAL_DEG = 20.0


def _rays_hits(mesh: trimesh.Trimesh, camera: Camera, px: np.ndarray, rmi) -> tuple:
    """Primary rays through pixel positions ``px`` (k, 2): origins, dirs, face, t, hit,
    points, bary and viewer-facing smooth normals at the hits."""
    origins, dirs = camera.rays(px)
    face, t, bary_all = primary_hits(rmi, origins, dirs)
    hit = face >= 0
    pts = np.full((len(face), 3), np.nan)
    pts[hit] = origins[hit] + t[hit, None] * dirs[hit]
    bary = bary_all[hit]
    n = np.zeros((0, 3))
    if hit.any():
        n = smooth_normals_at(mesh, face[hit], pts[hit], bary)
        # face the viewer: flip normals seen from behind (open scans, inside views)
        flip = np.einsum("ij,ij->i", n, dirs[hit]) > 0
        n[flip] *= -1
    return origins, dirs, face, t, hit, pts, bary, n


def edge_pixels(hit: np.ndarray, t: np.ndarray, normals: np.ndarray, focal_px: float) -> np.ndarray:
    """(h, w) bool: pixels whose centre ray differs from a 4-neighbour's (see EDGE_DEPTH_PX,
    EDGE_NORMAL_DEG); ``hit``, ``t`` (h, w), ``normals`` (h, w, 3) (zero at misses)."""
    edge = np.zeros(hit.shape, dtype=bool)
    cos = np.cos(np.radians(EDGE_NORMAL_DEG))
    tt = np.where(hit, t, 0.0)
    for a, b in (((slice(None), slice(1, None)), (slice(None), slice(None, -1))),
                 ((slice(1, None), slice(None)), (slice(None, -1), slice(None)))):
        both = hit[a] & hit[b]
        foot = EDGE_DEPTH_PX * np.maximum(tt[a], tt[b]) / focal_px  # a pixel's width at that depth, times 3
        d = (hit[a] != hit[b]) | (both & (np.abs(tt[a] - tt[b]) > foot)) \
            | (both & (np.einsum("ijk,ijk->ij", normals[a], normals[b]) < cos))
        edge[a] |= d
        edge[b] |= d
    return edge


def cast(mesh: trimesh.Trimesh, camera: Camera, *, rmi=None, supersample: int = 1, adaptive: bool = False) -> Hits:
    """Cast one primary ray per (sub)pixel of ``camera`` at ``mesh``: the geometry half of
    :func:`render`.

    adaptive (with supersample s > 1): one ray through each pixel centre, then s x s rays
    only in the pixels :func:`edge_pixels` finds (silhouettes, occlusions, creases, groove
    walls), where the full grid's anti-aliasing shows; elsewhere the surface's shading is
    smooth across a pixel and the centre ray stands for the s x s mean.  The report's large
    previews: about 30 % of the full grid's rays (issue 14)."""
    s = int(max(1, supersample))
    w, h = camera.width, camera.height
    rmi = rmi or intersector(mesh)
    if not adaptive or s == 1:
        ys, xs = np.mgrid[0:h * s, 0:w * s]
        px = np.column_stack([(xs.ravel() + 0.5) / s - 0.5, (ys.ravel() + 0.5) / s - 0.5])
        _, dirs, face, t, hit, pts, bary, n = _rays_hits(mesh, camera, px, rmi)
        return Hits(mesh, camera, s, face, pts, t, dirs, hit, bary, n)
    ys, xs = np.mgrid[0:h, 0:w]
    _, dirs, face, t, hit, pts, bary, n = _rays_hits(mesh, camera, np.column_stack([xs.ravel(), ys.ravel()]), rmi)
    normals = np.zeros((h * w, 3))
    normals[hit] = n
    edge = edge_pixels(hit.reshape(h, w), t.reshape(h, w), normals.reshape(h, w, 3),
                       float(camera.K[0, 0])).ravel()
    ep = np.flatnonzero(edge)
    if len(ep):
        off = (np.arange(s) + 0.5) / s - 0.5
        oy, ox = np.meshgrid(off, off, indexing="ij")
        sub = np.column_stack([(xs.ravel()[ep, None] + ox.ravel()).ravel(), (ys.ravel()[ep, None] + oy.ravel()).ravel()])
        _, d2, f2, t2, h2, p2, b2, n2 = _rays_hits(mesh, camera, sub, rmi)
        keep = ~edge  # centre rays of smooth pixels, then every sub-ray of the edge pixels
        pixel = np.concatenate([np.flatnonzero(keep), np.repeat(ep, s * s)])
        weight = np.concatenate([np.ones(int(keep.sum())), np.full(len(ep) * s * s, 1.0 / (s * s))])
        kh = keep[hit]  # of the centre rays' hits, those of kept pixels (bary and n are per hit)
        return Hits(mesh, camera, s, np.concatenate([face[keep], f2]), np.concatenate([pts[keep], p2]),
                    np.concatenate([t[keep], t2]), np.concatenate([dirs[keep], d2]), np.concatenate([hit[keep], h2]),
                    np.concatenate([bary[kh], b2]), np.concatenate([n[kh], n2]), pixel, weight, (face, t, pts))
    return Hits(mesh, camera, 1, face, pts, t, dirs, hit, bary, n)


def render(mesh: trimesh.Trimesh, camera: Camera, *, raking: float = 0.6, key=None, rake=None,
           colors: np.ndarray | None = None, background=(255, 255, 255), rmi=None,
           supersample: int = 1, flat: bool = False) -> Render:
    """Render ``mesh`` seen by ``camera`` (:func:`cast`, then :func:`shade`).

    key, rake : (3,) world directions *towards* the lights; default: key from the camera's
        upper left, rake grazing from the camera's side at 75 degrees from the view axis.
    colors : optional (n_faces, 3) float RGB in [0, 1] per face (e.g. a heat map), or a function
        ``colors(face, points, bary) -> (k, 3)`` giving the colour at hit points (textures, vertex
        colours: :func:`vertex_colour_fn`); grey otherwise.
    supersample : render at s x s rays per pixel and average (anti-aliasing).
    flat : no lighting: the colours as they are (an albedo photo, to check colour projection).
    """
    return shade(cast(mesh, camera, rmi=rmi, supersample=supersample), raking=raking, key=key, rake=rake,
                 colors=colors, background=background, flat=flat)


def shade(hits: Hits, *, raking: float = 0.6, key=None, rake=None, colors: np.ndarray | None = None,
          background=(255, 255, 255), flat: bool = False) -> Render:
    """The image of a :func:`cast` under the lights and colours of :func:`render`."""
    camera, s, face, pts, t, hit = hits.camera, hits.supersample, hits.face, hits.points, hits.t, hits.hit
    w, h = camera.width, camera.height
    to_cam = -camera.view_dir
    right, up = camera.R[0], -camera.R[1]
    if key is None:
        key = to_cam * 0.8 + up * 0.45 - right * 0.35
    if rake is None:
        rake = to_cam * np.cos(np.radians(75)) + (up * 0.7 - right * 0.7) * np.sin(np.radians(75))
    key = np.asarray(key, float) / np.linalg.norm(key)
    rake = np.asarray(rake, float) / np.linalg.norm(rake)
    img = np.empty((len(face), 3))
    img[:] = np.asarray(background, float) / 255.0
    if hit.any():
        n = hits.normals
        lam = 0.18 + 0.62 * np.clip(n @ key, 0, None) + raking * 0.55 * np.clip(n @ rake, 0, None) ** 1.5
        half = (key + to_cam) / np.linalg.norm(key + to_cam)
        spec = 0.12 * np.clip(n @ half, 0, None) ** 40
        if colors is None:
            base = np.full((hit.sum(), 3), (0.86, 0.80, 0.74))
        elif callable(colors):
            base = np.asarray(colors(face[hit], pts[hit], hits.bary), float)
        else:
            base = np.asarray(colors)[face[hit]]
        img[hit] = np.clip(base, 0, 1) if flat else np.clip(base * lam[:, None] + spec[:, None], 0, 1)
    if hits.pixel is not None:  # adaptive: each pixel the weighted sum of its rays (weights sum to 1)
        img = np.column_stack([np.bincount(hits.pixel, img[:, c] * hits.weight, minlength=h * w) for c in range(3)])
        face, t, pts = hits.centre
        return Render((img * 255 + 0.5).astype(np.uint8).reshape(h, w, 3), face.reshape(h, w),
                      t.reshape(h, w), pts.reshape(h, w, 3))
    img = img.reshape(h * s, w * s, 3)
    if s > 1:  # the mean of each s x s block, as s² strided sums (a mean over two axes is 7x slower)
        acc = img[0::s, 0::s].copy()
        for i in range(s):
            for j in range(s):
                if i or j:
                    acc += img[i::s, j::s]
        img = acc / (s * s)
        face = face.reshape(h * s, w * s)[s // 2::s, s // 2::s]
        t = t.reshape(h * s, w * s)[s // 2::s, s // 2::s]
        pts = pts.reshape(h * s, w * s, 3)[s // 2::s, s // 2::s]
    return Render((img * 255 + 0.5).astype(np.uint8).reshape(h, w, 3), face.reshape(h, w),
                  t.reshape(h, w), pts.reshape(h, w, 3))


def vertex_colour_fn(mesh: trimesh.Trimesh, vertex_colors: np.ndarray):
    """A ``colors`` function for :func:`render`: (n_vertices, 3) float colours in [0, 1]
    interpolated barycentrically at the hit points."""
    vc = np.asarray(vertex_colors, float)[:, :3]

    def colour(face: np.ndarray, points: np.ndarray, bary: np.ndarray | None = None) -> np.ndarray:
        if bary is None:
            bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face], points)
        return np.einsum("ij,ijk->ik", bary, vc[mesh.faces[face]])

    return colour


def texture_colour_fn(mesh: trimesh.Trimesh):
    """A ``colors`` function for :func:`render` from a textured mesh (trimesh
    ``TextureVisuals`` with per-vertex uv and an image): uv interpolated at the hit points,
    the image sampled bilinearly (trimesh's ``uv_to_interpolated_color``)."""
    uv = np.asarray(mesh.visual.uv, float)
    image = mesh.visual.material.image

    def colour(face: np.ndarray, points: np.ndarray, bary: np.ndarray | None = None) -> np.ndarray:
        if bary is None:
            bary = trimesh.triangles.points_to_barycentric(mesh.triangles[face], points)
        at = np.einsum("ij,ijk->ik", bary, uv[mesh.faces[face]])
        return trimesh.visual.color.uv_to_interpolated_color(at, image)[:, :3] / 255.0

    return colour


#: zlib level of every PNG the pipeline writes (previews, overlay, suggestions, section plots;
#: the PDF embeds the same bytes).  Measured on a sample customer's 30 PNGs: level 6 4.05 s of
#: encoding for 3.7 MB, level 3 1.51 s for 4.1 MB, level 1 1.30 s for 4.4 MB (PIL, loaded machine)
PNG_COMPRESS_LEVEL = 3


def png_bytes(image) -> bytes:
    """PNG bytes of an (h, w, 3) uint8 RGB array or a PIL image, at :data:`PNG_COMPRESS_LEVEL`."""
    buf = io.BytesIO()
    (image if isinstance(image, Image.Image) else Image.fromarray(image)).save(
        buf, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
    return buf.getvalue()


def save_png(path, image: np.ndarray) -> None:
    """Write an (h, w, 3) uint8 RGB image atomically as PNG."""
    write_bytes(path, png_bytes(image))
