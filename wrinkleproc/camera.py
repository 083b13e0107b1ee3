"""Pinhole cameras in OpenCV's convention.

World point X (scan coordinates) goes to camera coordinates ``x_c = R @ X + t``; the
camera looks along +z_c, x_c right, y_c down; pixel ``u = K @ x_c / z_c`` with the origin
at the top-left of the photo and y down, as in ``landmarks.json``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: rows per matrix product in :meth:`Camera.rays`.  OpenBLAS computes a product of at most
#: 4 * 65536 multiply-adds on the calling thread; a render's 1.2M x 3 @ 3 x 3 wakes its
#: thread pool, which on a loaded 2-core machine took 1.5 s instead of 0.2 s (the report's
#: previews run in threads).  Each row's result is the same either way.
RAY_ROWS = 16384


@dataclass
class Camera:
    """K : (3, 3) intrinsics; R : (3, 3) rotation world->camera; t : (3,); width, height in px."""

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates."""
        return -self.R.T @ self.t

    @property
    def focal_px(self) -> float:
        return float(self.K[0, 0])

    @property
    def view_dir(self) -> np.ndarray:
        """(3,) unit world direction of the optical axis."""
        return self.R[2].copy()

    @property
    def up(self) -> np.ndarray:
        """(3,) world direction that appears up in the photo."""
        return -self.R[1]

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, float) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) world points -> (n, 2) pixels."""
        pc = self.to_camera(points)
        uvw = pc @ self.K.T
        return uvw[:, :2] / uvw[:, 2:3]

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n, 2) pixels -> ray origins (n, 3) at the camera centre and unit directions (n, 3)."""
        pixels = np.asarray(pixels, float).reshape(-1, 2)
        homog = np.column_stack([pixels, np.ones(len(pixels))])
        k_inv_t = np.linalg.inv(self.K).T
        d = np.empty((len(pixels), 3))
        for i in range(0, len(pixels), RAY_ROWS):  # see RAY_ROWS: the same products, on this thread
            d[i:i + RAY_ROWS] = homog[i:i + RAY_ROWS] @ k_inv_t @ self.R  # R.T @ K^-1 @ (u, v, 1) per row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.center, d.shape).copy(), d

    def to_json(self) -> dict:
        return {
            "K": self.K.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "width": int(self.width),
            "height": int(self.height),
        }

    @classmethod
    def from_json(cls, d: dict) -> "Camera":
        return cls(np.asarray(d["K"], float), np.asarray(d["R"], float), np.asarray(d["t"], float),
                   int(d["width"]), int(d["height"]))


def intrinsics(focal_px: float, width: int, height: int) -> np.ndarray:
    """(3, 3) K with square pixels and the principal point at the image centre."""
    return np.array([[focal_px, 0.0, width / 2.0], [0.0, focal_px, height / 2.0], [0.0, 0.0, 1.0]])


def look_at(eye, target, up, focal_px: float, width: int, height: int) -> Camera:
    """Camera at ``eye`` looking at ``target`` with world ``up`` appearing up in the image."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)  # camera x (right) = forward x up ... gives right-handed with y down
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    t = -R @ eye
    return Camera(intrinsics(focal_px, width, height), R, t, width, height)


def orbit_camera(target, distance: float, yaw_deg: float, pitch_deg: float = 0.0, *,
                 front=(0.0, 0.0, 1.0), up=(0.0, 1.0, 0.0), focal_px: float, width: int, height: int) -> Camera:
    """Camera on a sphere around ``target``: yaw turns about ``up`` (positive = towards the
    subject's left when ``front`` is the direction the face looks), pitch raises the eye."""
    front = np.asarray(front, float) / np.linalg.norm(front)
    up = np.asarray(up, float) / np.linalg.norm(up)
    side = np.cross(up, front)
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    direction = np.cos(b) * (np.cos(a) * front + np.sin(a) * side) + np.sin(b) * up
    eye = np.asarray(target, float) + distance * direction
    return look_at(eye, target, up, focal_px, width, height)


def rotation_angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle of the rotation R1 @ R2.T in degrees (geodesic distance between rotations)."""
    c = (np.trace(np.asarray(R1) @ np.asarray(R2).T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
