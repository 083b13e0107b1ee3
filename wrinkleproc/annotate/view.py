"""The annotation page's scan views: pure camera maths, no files, no HTTP.

A view is ``{"yaw": deg, "pitch": deg, "front": "+z", "up": "+y"}``: the camera orbits the
scan's bounding-box centre, yaw about the scan's *up* axis (positive towards the subject's
left when *front* is where the face looks), pitch raising the eye; then it is zoomed and
centred so that the scan's projected extent fills :data:`FILL` of the view.

- :func:`parse_view` checks a view sent by the page (:class:`ViewError` says what is wrong);
- :func:`view_camera` is the camera of a view, from the scan's vertices only;
- :func:`orbit` gives the page what it needs to turn the view while the mouse is dragged
  (target, distance, axes): the page draws :func:`preview_points` with the same orbit
  formula (:func:`wrinkleproc.camera.orbit_camera`) until the server's render arrives;
- :func:`pick` is the first surface point under a pixel of a view.

Pixel convention (as ``landmarks.json`` and :mod:`wrinkleproc.render`): the centre of the
top-left pixel is (0, 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from wrinkleproc.camera import Camera, orbit_camera
from wrinkleproc.render import first_hits

AXES = {"+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
        "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}
#: the scan's projected extent fills this share of the view
FILL = 0.94
#: pitch is kept inside +-this (at +-90 degrees the up axis is the view axis)
MAX_PITCH_DEG = 85.0


class ViewError(ValueError):
    """A view the page sent that cannot be rendered (the message says why)."""


@dataclass(frozen=True)
class View:
    """A scan view: yaw and pitch in degrees, front and up as axis names of :data:`AXES`."""

    yaw: float = 0.0
    pitch: float = 0.0
    front: str = "+z"
    up: str = "+y"

    @property
    def front_vec(self) -> np.ndarray:
        return np.asarray(AXES[self.front])

    @property
    def up_vec(self) -> np.ndarray:
        return np.asarray(AXES[self.up])


def parse_view(view: dict, front: str = "+z", up: str = "+y") -> View:
    """The :class:`View` of the page's ``{"yaw", "pitch", "front", "up"}`` (missing axes:
    ``front`` / ``up``).  Raises :class:`ViewError` for anything else."""
    if not isinstance(view, dict):
        raise ViewError("the view must be an object {yaw, pitch, front, up}.")
    try:
        yaw = float(view.get("yaw", 0.0))
        pitch = float(view.get("pitch", 0.0))
        f = str(view.get("front", front))
        u = str(view.get("up", up))
    except (TypeError, ValueError):
        raise ViewError(f"the view needs yaw and pitch in degrees and front/up axes among {', '.join(AXES)}.") from None
    if f not in AXES or u not in AXES:
        raise ViewError(f"the view needs yaw and pitch in degrees and front/up axes among {', '.join(AXES)}.")
    if not (math.isfinite(yaw) and math.isfinite(pitch)):
        raise ViewError("yaw and pitch must be finite numbers of degrees.")
    if abs(float(np.dot(AXES[f], AXES[u]))) > 0.5:
        raise ViewError("the front and up axes of the view must be perpendicular.")
    yaw = (yaw + 180.0) % 360.0 - 180.0
    pitch = float(np.clip(pitch, -MAX_PITCH_DEG, MAX_PITCH_DEG))
    return View(round(yaw, 3), round(pitch, 3), f, u)


def orbit(vertices: np.ndarray, width: int, height: int) -> dict:
    """Target (bounding-box centre), orbit distance and focal length of every view of a scan
    (the whole scan in front of the camera at any yaw and pitch)."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = (lo + hi) / 2.0
    radius = float(np.linalg.norm(v - centre, axis=1).max())
    focal = 2.0 * max(width, height)
    distance = radius * (1.0 + focal / (0.5 * min(width, height)))
    return {"target": centre, "distance": distance, "focal_px": focal, "radius": radius}


def view_camera(vertices: np.ndarray, view: View, width: int, height: int) -> Camera:
    """The camera of ``view`` (width x height px) for a scan with these vertices (n, 3)."""
    v = np.asarray(vertices, dtype=np.float64)
    o = orbit(v, width, height)
    cam = orbit_camera(o["target"], o["distance"], view.yaw, view.pitch, front=view.front_vec, up=view.up_vec,
                       focal_px=o["focal_px"], width=width, height=height)
    # zoom and centre on what is seen: the scan's projected extent fills FILL of the view
    uv = cam.project(v)
    lo_uv, hi_uv = uv.min(axis=0), uv.max(axis=0)
    k = FILL * min(width / max(hi_uv[0] - lo_uv[0], 1e-9), height / max(hi_uv[1] - lo_uv[1], 1e-9))
    mid = (lo_uv + hi_uv) / 2.0
    K = cam.K.copy()
    K[0, 0] *= k
    K[1, 1] *= k
    K[0, 2] = width / 2.0 - k * (mid[0] - cam.K[0, 2])
    K[1, 2] = height / 2.0 - k * (mid[1] - cam.K[1, 2])
    cam.K = K
    return cam


def pick(mesh: trimesh.Trimesh, camera: Camera, x: float, y: float, rmi=None) -> tuple[int, np.ndarray] | None:
    """(face, point (3,)) of the first surface hit under pixel (x, y), or None for a miss."""
    origins, dirs = camera.rays(np.array([[float(x), float(y)]]))
    face, pts, _ = first_hits(mesh, origins, dirs, rmi)
    if face[0] < 0:
        return None
    return int(face[0]), pts[0]


def preview_points(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, float]:
    """Points spread evenly over the surface (area-weighted), their smooth normals and the mean
    spacing between them: what the page splats while a view is being turned.  Returns
    (points (k, 3) float32, normals (k, 3) int8 = unit x 127, spacing)."""
    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int8), 0.0
    pts, face, bary = trimesh.sample.sample_surface(mesh, int(count), seed=seed, return_barycentric=True)
    vn = np.asarray(mesh.vertex_normals)[f[face]]  # (k, 3, 3): smooth shading, as the server's render
    n = np.einsum("ij,ijk->ik", bary, vn)
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    spacing = float(np.sqrt(float(mesh.area) / max(len(pts), 1)))
    return pts.astype(np.float32), np.round(n * 127.0).astype(np.int8), spacing
