"""Alignment from the dense one-to-one correspondences of the automatic landmarks (issue 13,
``docs/landmarks.md`` "Dense alignment"): all face-mesh points found on the photo and on the
scan, outliers rejected, then analysis by synthesis (the scan rendered through the current
camera, the face mesh re-run on the render); and the photo's named landmarks from the scan's
through the fitted camera.  Public names are re-exported by :mod:`wrinkleproc.autolandmarks`.
"""

from __future__ import annotations

import numpy as np
import trimesh

from wrinkleproc.alignment import AlignmentResult, align, alignment_config
from wrinkleproc.camera import Camera
from wrinkleproc.embree import intersector
from wrinkleproc.facemesh import FaceMesh, roi_from_points, shared
from wrinkleproc.photolandmarks import PHOTO_INDEX, AutoLandmarks, auto_config, face_points
from wrinkleproc.render import render
from wrinkleproc.scanlandmarks import back_project


def dense_pairs(photo: AutoLandmarks, scan: AutoLandmarks, max_uncertainty_mm: float | None = None):
    """The face-mesh points found on both sides: (index (k,), photo (k, 2) px, scan (k, 3) mm).
    Scan points whose views disagree by more than ``max_uncertainty_mm`` are left out."""
    ok = np.all(np.isfinite(photo.dense), axis=1) & np.all(np.isfinite(scan.dense), axis=1)
    if max_uncertainty_mm is not None:
        ok &= scan.dense_uncertainty <= max_uncertainty_mm
    idx = np.flatnonzero(ok)
    return idx, photo.dense[idx], scan.dense[idx]


def align_automatic(photo: AutoLandmarks, scan: AutoLandmarks, image_size: tuple[int, int], *,
                    focal_px: float | None = None, focal_source: str | None = None, customer: str = "",
                    config: dict | None = None, check: bool = True, mesh: trimesh.Trimesh | None = None,
                    fm: FaceMesh | None = None, rmi=None) -> AlignmentResult:
    """Alignment from the dense one-to-one correspondences (all face-mesh points found on the
    photo and on the scan), outliers rejected, focal estimated when the photo has none; the
    residuals are reported and checked on the 13 named landmarks.  Returns an
    :class:`~wrinkleproc.alignment.AlignmentResult` (``dense`` says how many points were used)."""
    cfg = auto_config(config)
    idx, P, S = dense_pairs(photo, scan, float(cfg["max_view_disagreement_mm"]))
    keep = ~np.isin(idx, FACE_OVAL)
    idx, P, S = idx[keep], P[keep], S[keep]
    names = [n for n in PHOTO_INDEX if n in photo.points and n in scan.points]
    report = (names, np.array([photo.points[n] for n in names]), np.array([scan.points[n] for n in names]))
    kw = dict(focal_px=focal_px, focal_source=focal_source, customer=customer, config=config, robust=True,
              report=report, source="landmarks.auto.json")
    # before the synthesis passes the pairs carry view-dependent detector errors that bias a
    # focal estimate (measured: 2x too long on a close camera), so the first pass keeps the default
    res = align(P, S, [f"mp{i:03d}" for i in idx], image_size, check=False if mesh is not None else check,
                estimate_focal_length=False if mesh is not None else None,
                method="perspective" if mesh is not None else None, **kw)
    steps = [{"pairs": int(len(idx)), "rms_px": float(res.dense["rms_inliers_px"]), "focal_px": res.focal_px,
              "method": res.method}]
    if mesh is not None:
        rmi = rmi or intersector(mesh)
        render_cam, f_render = res.camera, res.focal_px
        n_pass = int(cfg["synthesis_iterations"])
        omega = float(cfg["synthesis_focal_relaxation"])
        for k in range(n_pass):
            if render_cam is None:
                break  # weak perspective: no pinhole to render through
            idx, P, S, _pres = synthesis_pairs(mesh, photo, render_cam, fm=fm, rmi=rmi, px=int(cfg["synthesis_px"]))
            if len(idx) < 20:
                break
            res = align(P, S, [f"mp{i:03d}" for i in idx], image_size, check=False, **kw)
            steps.append({"pairs": int(len(idx)), "rms_px": float(res.dense["rms_inliers_px"]),
                          "focal_px": res.focal_px, "method": res.method, "render_focal_px": f_render})
            f_prev, render_cam, f_render = f_render, res.camera, res.focal_px
            if focal_px is None and res.camera is not None and omega != 1.0 and k < n_pass - 1:
                # the focal estimated on a render follows the render's own focal: each pass moves
                # it only part of the way to the photo's (measured 20-45 % of the gap), so the
                # next render is made with the step over-relaxed (in log focal, at most 2x per
                # pass, within the searched range) and the pose refitted for that focal
                f_next = float(f_prev * np.clip((res.focal_px / f_prev) ** omega, 0.5, 2.0))
                lo, hi = (float(v) * max(image_size) for v in alignment_config(config)["focal_range"])
                f_next = float(np.clip(f_next, lo, hi))
                moved = align(P, S, [f"mp{i:03d}" for i in idx], image_size, check=False,
                              **{**kw, "focal_px": f_next, "focal_source": "relaxed"}, method="perspective")
                if moved.camera is not None:
                    render_cam, f_render = moved.camera, f_next
        if check:
            res = align(P, S, [f"mp{i:03d}" for i in idx], image_size, check=True, **kw)
    res.dense["steps"] = steps
    return res


def photo_from_scan(scan: AutoLandmarks, res: AlignmentResult, image_size: tuple[int, int]) -> dict[str, list[float]]:
    """The named landmarks on the photo as the scan's (several views' consensus, refined by
    the geometry) seen through the dense alignment's camera: ``{name: [x, y]}`` px, the ones
    inside the image.  On renders with known cameras these lie nearer the truth than the
    photo detector's own 13 points (ICT head: 1.2-1.7 % of the eye distance against 1.6-2.4 %;
    turned 20 degrees the samples 1.3-2.5 % against 3.7-4.5 %; docs/landmarks.md): the camera
    comes from ~400 correspondences, each name from several views and the surface."""
    w, h = (int(v) for v in image_size)
    names = [n for n in PHOTO_INDEX if n in scan.points]
    if not names:
        return {}
    uv = res.project(np.array([scan.points[n] for n in names]))
    return {n: [round(float(x), 2), round(float(y), 2)] for n, (x, y) in zip(names, uv)
            if np.isfinite(x) and np.isfinite(y) and 0 <= x <= w and 0 <= y <= h}


#: MediaPipe's face-oval contour: silhouette points that slide over the surface with the view
FACE_OVAL = (10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377, 152, 148,
             176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109)


def _window_camera(cam: Camera, center: np.ndarray, side: float, px: int) -> tuple[Camera, float, np.ndarray]:
    """The photo camera restricted to a square window (centre, side in photo px) rendered at
    ``px`` x ``px``: (camera, scale, window origin)."""
    s = px / side
    x0 = np.asarray(center, float) - side / 2.0
    K = cam.K.copy()
    K[0, 0] *= s
    K[1, 1] *= s
    K[0, 2] = (K[0, 2] - x0[0]) * s
    K[1, 2] = (K[1, 2] - x0[1]) * s
    return Camera(K, cam.R, cam.t, px, px), s, x0


def synthesis_pairs(mesh: trimesh.Trimesh, photo: AutoLandmarks, camera: Camera, *, fm: FaceMesh | None = None,
                    rmi=None, px: int = 448) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Correspondences seen from the photo's own viewpoint (analysis by synthesis): the scan is
    rendered through ``camera`` (the current alignment) over the photo's face crop, the face
    mesh runs on that render, and its points are carried onto the surface.  The detector's
    view-dependent errors are then the same on both sides and cancel.  Returns (index (k,),
    photo (k, 2), scan (k, 3), presence); face-oval points are left out.

    ``px``: the render's side over 1.15 x the photo's face crop (config
    ``autolandmarks.synthesis_px``).  Rendered through the true camera, the pairs of a 224 px
    window still carry a bias of their own (median 0.8 px on the real heads, up to 1.5 px: the
    face mesh reads the coarse render a little differently from the photo); at 448 px 0.4 px
    (384 px: 1.0; 224 px supersampled: 0.7).  docs/landmarks.md, "Dense alignment"."""
    fm = fm or shared()
    roi = photo.info["roi"]
    side = 1.15 * float(roi["side"])
    wcam, s, x0 = _window_camera(camera, np.asarray(roi["center"], float), side, px)
    img = render(mesh, wcam, rmi=rmi).image
    xy = (photo.dense - x0) * s
    first, mean, _, _ = face_points(fm, img, roi=roi_from_points(xy), jitter=True)
    X = back_project(mesh, wcam, mean[:, :2], rmi=rmi)
    ok = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(photo.dense), axis=1)
    ok[list(FACE_OVAL)] = False
    idx = np.flatnonzero(ok)
    return idx, photo.dense[idx], X[idx], float(first.presence)
