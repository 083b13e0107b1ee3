"""Alignment of scan and photo from landmark pairs (method.md §6-§7, paper §2.2.1).

Recovers how the scan (world coordinates, mm) sits in the photo (pixels, origin top-left,
y down) from ~13 landmark pairs, with one of three camera models:

``procrustes``
    The paper's method: photo points padded with z = 0, similarity Procrustes (centre,
    normalise, SVD of the target-first cross matrix, Umeyama's reflection fix).  The
    implied camera is orthographic along the camera z axis.  Known limitation: it cannot
    recover head yaw from a turned photo (the z = 0 padding rewards flattening the face
    onto the image plane), so ``auto`` never picks it.
``weak_perspective``
    Scaled orthographic camera ``u = s * R[:2] @ X + t``: affine camera by linear least
    squares, nearest scaled rotation (SVD), Levenberg-Marquardt refinement of
    (rotation, scale, translation).
``perspective``
    Pinhole camera (``wrinkleproc.camera.Camera``): OpenCV ``solvePnP`` with SQPNP, then
    ITERATIVE from that estimate.  The focal length comes from the photo's EXIF when
    present, otherwise ``max(width, height)`` px; it is never estimated from the landmarks.
``auto``
    Fits perspective and weak perspective.  With a known (EXIF) focal length it keeps
    perspective unless its RMS exceeds ``alignment.auto_margin_known_focal`` (1.5) x the
    weak-perspective RMS (the EXIF value is then wrong, e.g. a resized photo); without one
    it keeps perspective at the assumed focal unless its RMS exceeds ``alignment.auto_margin``
    (1.05) x the weak-perspective RMS (a long lens / far camera).  The
    reason is recorded in ``AlignmentResult.reason``.

Every result is checked: per-landmark residuals (px), RMS in px and in % of the photo's
outer-eye-corner distance (rejected above ``alignment.max_rms_pct_eye``), the face must
look towards the camera (a left/right-swapped landmark set is otherwise fitted as a view
of the back of the head), and the scan's eye distance is compared with adult sizes to
catch wrong scan units.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from wrinkleproc import folder
from wrinkleproc.camera import Camera, intrinsics
from wrinkleproc.config import load_config, section
from wrinkleproc.errors import InputError, Problem, ProblemList, WrinkleprocError, report_problems
from wrinkleproc.exif import exif_focal_px
from wrinkleproc.fileio import write_json
from wrinkleproc.jsonfiles import read_json
from wrinkleproc.landmarks import EYE_PAIR, eye_distance_of
from wrinkleproc.overlay import draw_overlay, save_overlay
from wrinkleproc.pose import estimate_focal, perspective_fit, procrustes_fit, weak_perspective_fit
from wrinkleproc.projection import ProjectionResult, project_strokes
from wrinkleproc.validate import folder_order

METHODS = ("procrustes", "weak_perspective", "perspective")

def alignment_config(config: dict | None) -> dict:
    """The ``alignment:`` section; the plausible eye distance from ``limits`` unless the
    section sets its own."""
    cfg = section(config, "alignment")
    cfg.setdefault("eye_distance_mm", section(config, "limits")["eye_distance_mm"])
    return cfg


# --------------------------------------------------------------------------------------
# result


@dataclass
class AlignmentResult:
    """How the scan sits in the photo.

    method       : "procrustes" | "weak_perspective" | "perspective"
    reason       : why this method (auto's rule, or "requested")
    camera       : Camera for perspective, None for the orthographic methods
    rotation     : (3, 3) world -> camera rotation (camera x right, y down, z into the photo)
    translation  : (3,) camera translation (orthographic methods: pixels; z unused)
    scale        : px per mm (orthographic: exact; perspective: f / mean landmark depth)
    intrinsics   : (3, 3) K for perspective, None otherwise
    residuals_px : {landmark name: reprojection error in px}
    rms_px, rms_pct_eye : RMS residual in px and in % of the photo's outer-eye distance
    warnings     : operator-facing warnings (Problem, severity "warning")
    """

    method: str
    reason: str
    camera: Camera | None
    rotation: np.ndarray
    translation: np.ndarray
    scale: float
    intrinsics: np.ndarray | None
    image_size: tuple[int, int]
    names: list[str]
    photo_points: np.ndarray
    scan_points: np.ndarray
    residuals_px: dict[str, float] = field(default_factory=dict)
    rms_px: float = float("nan")
    rms_pct_eye: float = float("nan")
    eye_distance_px: float = float("nan")
    focal_px: float | None = None
    focal_source: str | None = None
    candidates: dict[str, dict] = field(default_factory=dict)
    warnings: list[Problem] = field(default_factory=list)
    focal_estimate: dict | None = None
    dense: dict | None = None
    landmark_source: dict | None = None
    photo_face_mesh: np.ndarray | None = None  # (468, 2) px when the trusted face mesh ran on the photo (not saved)

    # -- the camera model, the same calls for every method --------------------------
    @property
    def orthographic(self) -> bool:
        return self.camera is None

    @property
    def view_dir(self) -> np.ndarray:
        """(3,) unit world direction the photo looks along (optical axis)."""
        return np.asarray(self.rotation[2], float).copy()

    @property
    def up(self) -> np.ndarray:
        """(3,) unit world direction that appears up in the photo."""
        return -np.asarray(self.rotation[1], float)

    def to_camera(self, points3d: np.ndarray) -> np.ndarray:
        """(n, 3) world -> (n, 3) camera-frame coordinates (rotation only for orthographic)."""
        pts = np.asarray(points3d, float).reshape(-1, 3)
        if self.camera is not None:
            return self.camera.to_camera(pts)
        return pts @ self.rotation.T

    def project(self, points3d: np.ndarray) -> np.ndarray:
        """(n, 3) world points (mm) -> (n, 2) pixels."""
        pts = np.asarray(points3d, float).reshape(-1, 3)
        if self.camera is not None:
            return self.camera.project(pts)
        return self.scale * (pts @ self.rotation[:2].T) + self.translation[:2]

    def rays(self, pixels: np.ndarray, near: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(n, 2) pixels -> ray origins (n, 3) and unit directions (n, 3) in world mm.

        Perspective: from the camera centre.  Orthographic: parallel to ``view_dir``,
        starting ``near`` mm in front of the landmarks' mean depth (default three times
        the landmarks' extent, so the whole face is in front of the origins).
        """
        px = np.asarray(pixels, float).reshape(-1, 2)
        if self.camera is not None:
            return self.camera.rays(px)
        if near is None:
            near = 3.0 * float(np.ptp(self.scan_points, axis=0).max() + 1.0)
        z0 = float(np.mean(self.scan_points @ self.rotation[2])) - near
        xy = (px - self.translation[:2]) / self.scale
        cam = np.column_stack([xy, np.full(len(px), z0)])
        origins = cam @ self.rotation  # R.T @ c per row
        dirs = np.broadcast_to(self.view_dir, origins.shape).copy()
        return origins, dirs

    @property
    def reprojected(self) -> np.ndarray:
        """(n, 2) scan landmarks projected into the photo."""
        return self.project(self.scan_points)

    def worst(self, k: int = 3) -> list[tuple[str, float]]:
        items = sorted(self.residuals_px.items(), key=lambda kv: -kv[1])
        return items[:k]

    def to_json(self) -> dict:
        return {
            "method": self.method,
            "reason": self.reason,
            "projection": "orthographic" if self.orthographic else "pinhole",
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "intrinsics": None if self.intrinsics is None else np.asarray(self.intrinsics).tolist(),
            "focal_px": self.focal_px,
            "focal_source": self.focal_source,
            "rotation": np.asarray(self.rotation).tolist(),
            "translation": np.asarray(self.translation).tolist(),
            "scale_px_per_mm": float(self.scale),
            "camera": None if self.camera is None else self.camera.to_json(),
            "view_dir": self.view_dir.tolist(),
            "up": self.up.tolist(),
            "residuals_px": {k: float(v) for k, v in self.residuals_px.items()},
            "rms_px": float(self.rms_px),
            "rms_pct_eye": float(self.rms_pct_eye),
            "eye_distance_px": float(self.eye_distance_px),
            "landmarks": {
                n: {"photo": p.tolist(), "scan": s.tolist(), "reprojected": r.tolist()}
                for n, p, s, r in zip(self.names, self.photo_points, self.scan_points, self.reprojected)
            },
            "candidates": self.candidates,
            "warnings": [w.to_json() for w in self.warnings],
            "focal_estimate": self.focal_estimate,
            "dense": self.dense,
            "landmark_source": self.landmark_source,
        }

    @classmethod
    def from_json(cls, d: dict) -> "AlignmentResult":
        names = list(d["landmarks"].keys())
        cam = Camera.from_json(d["camera"]) if d.get("camera") else None
        return cls(
            method=d["method"], reason=d.get("reason", ""), camera=cam,
            rotation=np.asarray(d["rotation"], float), translation=np.asarray(d["translation"], float),
            scale=float(d["scale_px_per_mm"]),
            intrinsics=None if d.get("intrinsics") is None else np.asarray(d["intrinsics"], float),
            image_size=tuple(d["image_size"]), names=names,
            photo_points=np.array([d["landmarks"][n]["photo"] for n in names], float).reshape(-1, 2),
            scan_points=np.array([d["landmarks"][n]["scan"] for n in names], float).reshape(-1, 3),
            residuals_px=dict(d.get("residuals_px", {})), rms_px=float(d.get("rms_px", "nan")),
            rms_pct_eye=float(d.get("rms_pct_eye", "nan")), eye_distance_px=float(d.get("eye_distance_px", "nan")),
            focal_px=d.get("focal_px"), focal_source=d.get("focal_source"), candidates=d.get("candidates", {}),
            focal_estimate=d.get("focal_estimate"), dense=d.get("dense"), landmark_source=d.get("landmark_source"),
        )



# --------------------------------------------------------------------------------------
# checks


def _check_inputs(names, photo, scan, image_size, cfg, customer, *, dense: bool = False) -> None:
    problems = []
    fix = "re-place the landmarks on the annotation page (each at its own feature) and save again"
    n = len(names)
    if n < int(cfg["min_landmarks"]):
        raise InputError(Problem(customer, "landmarks.json",
                                 f"only {n} landmark(s) are placed in both the photo and the scan; alignment "
                                 f"needs at least {int(cfg['min_landmarks'])} (13 recommended).",
                                 "place the 13 recommended landmarks in both the photo and the scan",
                                 "too-few-landmarks"))
    if not (np.all(np.isfinite(photo)) and np.all(np.isfinite(scan))):
        raise InputError(Problem(customer, "landmarks.json", "some landmark coordinates are not finite numbers.",
                                 fix, "landmark-not-finite"))
    for what, pts, tol, unit in () if dense else (("photo", photo, float(cfg["duplicate_px"]), "px"),
                                                  ("scan", scan, float(cfg["duplicate_mm"]), "mm")):
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
        iu = np.argwhere(np.triu(d < tol, 1))
        if len(iu):
            dup = ", ".join(f"{names[i]} and {names[j]}" for i, j in iu[:5])
            problems.append(Problem(customer, "landmarks.json",
                                    f"{what} landmarks placed on the same spot (< {tol:g} {unit} apart): {dup}.",
                                    fix, f"duplicate-landmarks-{what}"))
    for what, pts in (("photo", photo), ("scan", scan)):
        sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        if sv[0] == 0 or sv[1] / sv[0] < float(cfg["min_spread_ratio"]):
            problems.append(Problem(customer, "landmarks.json",
                                    f"the {what} landmarks lie (almost) on one line, so the head's pose cannot "
                                    f"be recovered (spread ratio {0 if sv[0] == 0 else sv[1] / sv[0]:.3f}).",
                                    fix, f"collinear-landmarks-{what}"))
    w, h = image_size
    outside = [nm for nm, (x, y) in zip(names, photo) if not (-0.5 <= x <= w - 0.5 and -0.5 <= y <= h - 0.5)]
    if outside:
        problems.append(Problem(customer, "landmarks.json",
                                f"photo landmarks outside the {w}x{h} photo: {', '.join(outside)}.",
                                fix, "landmark-outside-photo"))
    if problems:
        raise InputError(problems)


def _facing_problem(names, scan, view_dir, customer) -> Problem | None:
    """Problem when the fitted camera sees the face from behind (mirrored landmarks)."""
    idx = {n: i for i, n in enumerate(names)}
    forward = None
    if "pronasale" in idx and len(names) >= 4:
        others = np.array([scan[i] for n, i in idx.items() if n != "pronasale"])
        forward = scan[idx["pronasale"]] - others.mean(axis=0)
    anat = None
    lefts = [n for n in names if n.endswith("_l") and n[:-2] + "_r" in idx]
    if lefts:
        L = np.mean([scan[idx[n]] - scan[idx[n[:-2] + "_r"]] for n in lefts], axis=0)
        upper = [idx[n] for n in ("exocanthion_r", "exocanthion_l", "endocanthion_r", "endocanthion_l") if n in idx]
        lower = [idx[n] for n in ("cheilion_r", "cheilion_l", "labrale_superius", "labrale_inferius", "pogonion",
                                  "subnasale") if n in idx]
        if upper and lower:
            U = scan[upper].mean(axis=0) - scan[lower].mean(axis=0)
            anat = np.cross(L, U)  # out of the face for a right-handed scan with correct labels
    fix = ("check that the subject's right (_r) and left (_l) landmarks are not swapped (the subject's right "
           "eye is on the viewer's left of a photo) in both the photo and the scan")
    if forward is not None and anat is not None and np.dot(forward, anat) < 0:
        return Problem(customer, "landmarks.json",
                       "the scan landmarks are mirrored: left and right are swapped relative to the nose.",
                       fix, "mirrored-landmarks-scan")
    ref = forward if forward is not None else anat
    if ref is not None and np.dot(ref, view_dir) > 0:
        return Problem(customer, "landmarks.json",
                       "the photo and scan landmarks only fit with the camera behind the head: the landmark "
                       "set is mirrored (left and right swapped) in the photo or the scan.",
                       fix, "mirrored-landmarks")
    return None


def _units_warning(names, scan, cfg, customer) -> Problem | None:
    d = eye_distance_of(names, scan)
    if d is None or d <= 0:
        return None
    lo, hi = (float(v) for v in cfg["eye_distance_mm"])
    tol = float(cfg["units_tolerance"])
    if lo / tol <= d <= hi * tol:
        return None
    nominal = 0.5 * (lo + hi)
    factors = {u: f for u, f in folder.UNITS_MM.items() if f != 1.0}
    guess = [u for u, f in factors.items() if lo / tol <= d * f <= hi * tol]
    if d > hi * tol:
        guess = [f"1/{int(f)} of the declared unit" for u, f in factors.items() if lo / tol <= d / f <= hi * tol][:1]
    hint = f" The scan is probably in {guess[0]}." if guess else ""
    return Problem(customer, "scan",
                   f"the scan's outer eye corners are {d:.1f} mm apart in the declared units (adults: "
                   f"{lo:g}-{hi:g} mm, ~{nominal:g}); the declared scan units look wrong.{hint}",
                   f"set the scan's units in the order (scan_units: {', '.join(folder.UNITS_MM)}) and run again",
                   "scan-units-suspect", "warning")


# --------------------------------------------------------------------------------------
# the public entry point


def _residuals(res: AlignmentResult) -> None:
    r = np.linalg.norm(res.project(res.scan_points) - res.photo_points, axis=1)
    res.residuals_px = {n: float(v) for n, v in zip(res.names, r)}
    res.rms_px = float(np.sqrt(np.mean(r ** 2)))
    res.rms_pct_eye = float(100.0 * res.rms_px / res.eye_distance_px) if res.eye_distance_px > 0 else float("nan")


def _fit(method, names, photo, scan, image_size, focal_px, focal_source, eye_px) -> AlignmentResult:
    w, h = image_size
    common = dict(image_size=(int(w), int(h)), names=list(names), photo_points=photo, scan_points=scan,
                  eye_distance_px=eye_px)
    if method == "procrustes":
        s, R, t = procrustes_fit(photo, scan)
        res = AlignmentResult("procrustes", "", None, R, np.asarray(t, float), s, None, **common)
    elif method == "weak_perspective":
        s, R, t = weak_perspective_fit(photo, scan)
        res = AlignmentResult("weak_perspective", "", None, R, np.array([t[0], t[1], 0.0]), s, None, **common)
    elif method == "perspective":
        K = intrinsics(focal_px, w, h)
        R, t = perspective_fit(photo, scan, K)
        cam = Camera(K, R, t, int(w), int(h))
        depth = cam.to_camera(scan)[:, 2]
        scale = float(focal_px / np.mean(depth)) if np.all(depth > 0) else float("nan")
        res = AlignmentResult("perspective", "", cam, R, t, scale, K, focal_px=float(focal_px),
                              focal_source=focal_source, **common)
        if not np.all(depth > 0):
            res.rms_px = float("inf")
            res.rms_pct_eye = float("inf")
            return res
    else:
        raise ValueError(f"unknown alignment method {method!r}; choose auto, {', '.join(METHODS)}")
    _residuals(res)
    return res


def _fit_robust(method, names, photo, scan, image_size, focal, fsource, eye_px, cfg) -> AlignmentResult:
    """:func:`_fit` with outliers rejected: refit on the points whose residual is within
    ``robust_k`` x 1.4826 x median residual (at least ``robust_floor_pct_eye`` % of the eye
    distance), until the inlier set stops changing.  Residuals cover every point;
    ``res.dense`` records the inliers."""
    keep = np.ones(len(names), bool)
    res = None
    for _ in range(max(1, int(cfg["robust_iterations"]))):
        idx = np.flatnonzero(keep)
        res = _fit(method, [names[i] for i in idx], photo[idx], scan[idx], image_size, focal, fsource, eye_px)
        if not np.isfinite(res.rms_px):
            break
        r = np.linalg.norm(res.project(scan) - photo, axis=1)
        thr = max(float(cfg["robust_k"]) * 1.4826 * float(np.median(r[keep])),
                  float(cfg["robust_floor_pct_eye"]) * eye_px / 100.0)
        new = r <= thr
        if new.sum() < max(6, len(names) // 2) or np.array_equal(new, keep):
            break
        keep = new
    res.dense = {"points": int(len(names)), "inliers": int(keep.sum()), "rms_inliers_px": float(res.rms_px)}
    return res


def align(photo_points: np.ndarray, scan_points: np.ndarray, names: list[str], image_size: tuple[int, int], *,
          method: str | None = None, focal_px: float | None = None, focal_source: str | None = None,
          customer: str = "", config: dict | None = None, check: bool = True,
          estimate_focal_length: bool | None = None, robust: bool = False,
          report: tuple[list[str], np.ndarray, np.ndarray] | None = None,
          source: str = "landmarks.json") -> AlignmentResult:
    """Align the scan to the photo from landmark pairs.

    photo_points : (n, 2) px (origin top-left, y down); scan_points : (n, 3) mm;
    names : n landmark names; image_size : (width, height) px.
    method : "auto" (default from config ``alignment.method``), "procrustes",
        "weak_perspective" or "perspective".
    focal_px : focal length in px (from EXIF); None -> ``max(width, height)``.
    check : raise InputError when the RMS exceeds ``alignment.max_rms_pct_eye`` % of the
        photo's outer-eye distance (naming the worst landmarks), when one landmark's
        residual exceeds ``alignment.max_landmark_pct_eye`` %, or the fit sees the face
        from behind; False only reports (tests of the limitation).
    estimate_focal_length : without ``focal_px``, estimate the focal from the landmarks
        (:func:`estimate_focal`) and use it when well conditioned (default: config
        ``alignment.estimate_focal``); otherwise ``max(width, height)`` as before.
    robust : reject outlier pairs (dense automatic correspondences, :func:`_fit_robust`).
    report : (names, photo (k, 2), scan (k, 3)): the landmarks whose residuals are reported
        and checked (default: the fitted ones), e.g. the 13 named among 468 dense points.
    source : the file named in rejections ("landmarks.json" or "landmarks.auto.json").
    """
    cfg = alignment_config(config)
    method = method or cfg["method"]
    photo = np.asarray(photo_points, float).reshape(-1, 2)
    scan = np.asarray(scan_points, float).reshape(-1, 3)
    names = list(names)
    if not (len(names) == len(photo) == len(scan)):
        raise ValueError("names, photo_points and scan_points must have the same length")
    w, h = (int(v) for v in image_size)
    _check_inputs(names, photo, scan, (w, h), cfg, customer, dense=robust or report is not None)

    warnings: list[Problem] = []
    eye_px = eye_distance_of(names, photo) if report is None else eye_distance_of(list(report[0]), report[1])
    if eye_px is None or eye_px <= 0:
        # fall back to the inner eye corners (adult ratio outer/inner ~ 2.9) or the spread
        inner = eye_distance_of([n.replace("endo", "exo") for n in names], photo) if any(
            n.startswith("endocanthion") for n in names) else None
        eye_px = 2.9 * inner if inner else float(2.0 * np.sqrt(((photo - photo.mean(0)) ** 2).sum(1).mean()))
        warnings.append(Problem(customer, "landmarks.json",
                                f"outer eye corners ({', '.join(EYE_PAIR)}) are not both placed; the residual "
                                f"limit uses an estimated eye distance of {eye_px:.0f} px.",
                                "place both outer eye corners", "no-eye-distance", "warning"))
    focal_info = None
    if estimate_focal_length is None:
        estimate_focal_length = bool(cfg["estimate_focal"])
    if focal_px is None:
        focal, fsource = float(max(w, h)), "default max(width, height)"
        if estimate_focal_length and method in ("auto", "perspective"):
            focal_info = estimate_focal(photo, scan, (w, h), focal_range=tuple(cfg["focal_range"]),
                                        max_ratio=float(cfg["focal_max_ratio"]))
            if focal_info["well_conditioned"]:
                focal, fsource = float(focal_info["focal_px"]), "estimated from the landmarks"
                focal_px = focal  # auto treats it as known
    else:
        focal, fsource = float(focal_px), focal_source or "given"

    fit = (lambda *a: _fit_robust(*a, cfg)) if robust else _fit
    if method == "auto":
        cands = {m: fit(m, names, photo, scan, (w, h), focal, fsource, eye_px)
                 for m in ("perspective", "weak_perspective")}
        p, wp = cands["perspective"], cands["weak_perspective"]
        margin = float(cfg["auto_margin"])
        if not np.isfinite(p.rms_px):
            res, reason = wp, "perspective fit put landmarks behind the camera; weak perspective"
        elif focal_px is not None and p.rms_px <= float(cfg["auto_margin_known_focal"]) * wp.rms_px:
            res, reason = p, (f"focal length known ({fsource}, {focal:.0f} px): perspective, RMS {p.rms_px:.2f} px "
                              f"(weak perspective {wp.rms_px:.2f} px)")
        elif p.rms_px <= margin * wp.rms_px:
            res, reason = p, (f"perspective with assumed focal {focal:.0f} px fits as well or better (RMS "
                              f"{p.rms_px:.2f} px vs weak perspective {wp.rms_px:.2f} px)")
        else:
            res, reason = wp, (f"weak perspective fits better (RMS {wp.rms_px:.2f} px vs perspective "
                               f"{p.rms_px:.2f} px with {'assumed' if focal_px is None else 'given'} focal "
                               f"{focal:.0f} px): the photo is probably taken from far away / with a long lens")
        for m, c in cands.items():
            res.candidates[m] = {"rms_px": c.rms_px, "rms_pct_eye": c.rms_pct_eye}
        res.reason = "auto: " + reason
    else:
        res = fit(method, names, photo, scan, (w, h), focal, fsource, eye_px)
        res.reason = "requested"
        res.candidates[method] = {"rms_px": res.rms_px, "rms_pct_eye": res.rms_pct_eye}
    res.focal_estimate = focal_info
    if report is not None:
        # report (and check) the named landmarks; the camera came from all the points
        rn, rp, rs = report
        res.names, res.photo_points, res.scan_points = list(rn), np.asarray(rp, float), np.asarray(rs, float)
        _residuals(res)
    res.warnings.extend(warnings)
    uw = _units_warning(res.names, res.scan_points, cfg, customer)
    if uw:
        res.warnings.append(uw)

    if check:
        problems = []
        facing = _facing_problem(res.names, res.scan_points, res.view_dir, customer)
        if facing:
            problems.append(facing)
        limit = float(cfg["max_rms_pct_eye"])
        fix = ("check those landmarks in the photo and on the scan (same feature, subject's right = _r) "
               "and save again" if source == "landmarks.json" else
               "place the landmarks in the annotation page (landmarks.json): the automatic ones do not fit")
        if not np.isfinite(res.rms_pct_eye) or res.rms_pct_eye > limit:
            worst = ", ".join(f"{n} {v:.1f} px" for n, v in res.worst(3))
            problems.append(Problem(
                customer, source,
                f"photo and scan landmarks do not agree: RMS {res.rms_px:.1f} px = {res.rms_pct_eye:.1f}% of the "
                f"eye distance (limit {limit:g}%, {res.method}); worst: {worst}.", fix, "alignment-residual"))
        else:
            one = float(cfg["max_landmark_pct_eye"])
            off = [(n, v) for n, v in res.worst(len(res.names)) if 100.0 * v / res.eye_distance_px > one]
            if off:
                items = ", ".join(f"{n} {v:.1f} px = {100.0 * v / res.eye_distance_px:.1f}%" for n, v in off[:4])
                problems.append(Problem(
                    customer, source,
                    f"a landmark does not fit the others: {items} of the eye distance off (limit {one:g}% per "
                    f"landmark; RMS {res.rms_pct_eye:.1f}%).", fix, "alignment-landmark-residual"))
        if problems:
            raise InputError(problems)
    return res


# --------------------------------------------------------------------------------------
# files and CLI


def align_and_project(image: np.ndarray, photo_path: Path | None, scan_mm: trimesh.Trimesh, landmarks: dict | None,
                      wrinkles: list[dict], *, mm_per_unit: float = 1.0, config: dict | None = None,
                      method: str | None = None, customer: str = "",
                      out_dir: Path | None = None) -> tuple[AlignmentResult, ProjectionResult]:
    """Align the scan (in mm) to the photo from the landmark pairs and project the strokes.

    ``image`` is the photo as displayed (RGB, EXIF orientation applied), ``photo_path``
    only for its EXIF focal length; ``landmarks`` is landmarks.json's content (scan half
    in scan units: ``mm_per_unit`` converts), or None when the folder has none: the
    automatic landmarks fill in what it does not place (issue 13,
    :func:`wrinkleproc.autolandmarks.landmark_set`; both sides automatic: the dense
    alignment :func:`~wrinkleproc.autolandmarks.align_automatic`).  ``res.landmark_source``
    says where each landmark came from.  ``wrinkles`` is strokes.json's list.  With
    ``out_dir``, writes ``alignment.json``, ``overlay.png`` (also when the strokes are
    rejected: it shows why), ``strokes3d.json`` and, when the detector ran,
    ``landmarks.auto.json`` (also when its landmarks are not trusted).  Raises InputError
    for a rejected customer (too few or inconsistent landmarks, untrusted automatic
    landmarks, strokes off the scan)."""
    from wrinkleproc import autolandmarks  # local import: autolandmarks imports this module

    config = config if config is not None else load_config()
    h, w = image.shape[:2]
    focal = exif_focal_px(photo_path, (w, h)) if photo_path is not None else None
    try:
        ls = autolandmarks.landmark_set(landmarks, image, scan_mm, mm_per_unit=float(mm_per_unit), customer=customer,
                                        photo_file=photo_path.name if photo_path is not None else "photo",
                                        config=config)
    except InputError as exc:
        bad = getattr(exc, "landmark_set", None)
        if out_dir is not None and bad is not None and bad.auto_json is not None:
            write_json(Path(out_dir) / "landmarks.auto.json", bad.auto_json)
        raise
    if out_dir is not None and ls.auto_json is not None:
        write_json(Path(out_dir) / "landmarks.auto.json", ls.auto_json)
    kw = dict(focal_px=focal, focal_source="exif" if focal else None, customer=customer, config=config)
    if ls.mode == "automatic" and method in (None, "auto"):
        res = autolandmarks.align_automatic(ls.photo_auto, ls.scan_auto, (w, h), mesh=scan_mm, **kw)
        projected = autolandmarks.photo_from_scan(ls.scan_auto, res, (w, h))
        if out_dir is not None and ls.auto_json is not None and projected:
            # the photo half from the scan's landmarks through the dense alignment (nearer the
            # truth than the detector's own points); the detector's kept beside it
            ls.auto_json.update(photo=projected, photo_detected=ls.auto_json["photo"],
                                photo_source="scan landmarks through the dense alignment")
            write_json(Path(out_dir) / "landmarks.auto.json", ls.auto_json)
    else:
        res = align(ls.photo, ls.scan, ls.names, (w, h), method=method, **kw,
                    source=folder.LANDMARKS if ls.mode == "operator" else "landmarks.json / landmarks.auto.json")
    res.landmark_source = ls.to_json()
    if ls.photo_auto is not None and ls.photo_auto.trusted:
        res.photo_face_mesh = np.asarray(ls.photo_auto.dense, float)[:, :2]  # suggest bounds its regions by it
    res.warnings[:0] = ls.warnings
    if out_dir is not None:
        write_json(Path(out_dir) / "alignment.json", res.to_json())
    proj = None
    try:
        proj = project_strokes(scan_mm, res, wrinkles, customer=customer, config=config)
    finally:
        if out_dir is not None:
            save_overlay(Path(out_dir) / "overlay.png", draw_overlay(image, res, scan_mm, wrinkles, proj,
                                                                     sources=ls.source["photo"]))
    if out_dir is not None:
        write_json(Path(out_dir) / "strokes3d.json", proj.strokes3d)
    return res, proj


def align_customer(customer_dir, out_dir, *, config: dict | None = None, scan_mesh=None,
                   scan_mm_per_unit: float = 1.0, method: str | None = None) -> dict:
    """Align one customer folder and project its strokes; write the outputs.

    Reads photo.*, scan.* (unless ``scan_mesh``, already in mm, is given), landmarks.json
    (optional: automatic landmarks fill in), strokes.json from ``customer_dir``; writes
    ``alignment.json``, ``strokes3d.json``, ``overlay.png`` (and ``landmarks.auto.json``
    when the detector ran) into ``out_dir`` atomically.  Returns a summary dict.
    Raises InputError for a rejected customer.  (The pipeline, which has the folder's
    contents parsed already, calls :func:`align_and_project`.)
    """
    customer_dir, out_dir = Path(customer_dir), Path(out_dir)
    customer = folder.customer_id(customer_dir)
    inputs = folder.find_inputs(customer_dir)
    for kind in ("photo", "scan"):
        if inputs[kind] is None and not (kind == "scan" and scan_mesh is not None):
            names = folder.PHOTO_NAMES if kind == "photo" else folder.SCAN_NAMES
            raise InputError(Problem(customer, "", f"no single {kind} found (expected one of {', '.join(names)}).",
                                     f"put exactly one {kind} in the customer folder (wrinkleproc check says more)",
                                     f"missing-{kind}"))
    if scan_mesh is None:
        scan_mesh = folder.load_scan(inputs["scan"], scan_mm_per_unit)
    lm_path = customer_dir / folder.LANDMARKS
    landmarks = _read_json(lm_path, customer) if lm_path.exists() else None
    strokes = _read_json(customer_dir / folder.STROKES, customer)
    res, proj = align_and_project(
        folder.load_photo(inputs["photo"]), inputs["photo"], scan_mesh, landmarks,
        strokes.get("wrinkles", []) if isinstance(strokes, dict) else [], mm_per_unit=scan_mm_per_unit,
        config=config, method=method, customer=customer, out_dir=out_dir)
    return {
        "customer": customer,
        "method": res.method,
        "reason": res.reason,
        "rms_px": res.rms_px,
        "rms_pct_eye": res.rms_pct_eye,
        "landmarks": res.landmark_source,
        "wrinkles": len(proj.strokes3d["wrinkles"]),
        "fraction_lost": proj.fraction_lost,
        "warnings": [p.line() for p in res.warnings + proj.warnings],
        "outputs": {k: str(out_dir / k) for k in ("alignment.json", "strokes3d.json", "overlay.png")},
    }


def _read_json(path: Path, customer: str) -> Any:
    """A folder's JSON file by the validation's strict reader; InputError naming the file."""
    if not path.exists():
        raise InputError(Problem(customer, path.name, f"{path.name} is missing.",
                                 f"add {path.name} (save it from the annotation page)", "missing-file"))
    pl = ProblemList(customer)
    data = read_json(pl, path.parent, path.name, f"save {path.name} again from the annotation page")
    pl.raise_if_errors()
    return data


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("customer_dir", help="customer folder (photo.*, scan.*, landmarks.json, strokes.json)")
    parser.add_argument("out_dir", help="where alignment.json, strokes3d.json and overlay.png are written")
    parser.add_argument("--config", help="configuration file merged over config/config.yaml")
    parser.add_argument("--method", choices=("auto",) + METHODS, help="alignment method (default: config)")
    parser.add_argument("--scan-units", choices=sorted(folder.UNITS_MM), default=None,
                        help="units of the scan file (default: order.yaml's scan_units, else mm)")


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    try:
        mm = (folder.UNITS_MM[args.scan_units] if args.scan_units
              else folder.mm_per_unit(folder_order(Path(args.customer_dir))))
        summary = align_customer(args.customer_dir, args.out_dir, config=config, scan_mm_per_unit=mm,
                                 method=args.method)
    except WrinkleprocError as exc:
        return report_problems(exc)
    for line in summary["warnings"]:
        print(line, file=sys.stderr)
    print(f"{summary['customer']}: {summary['method']} RMS {summary['rms_px']:.2f} px "
          f"({summary['rms_pct_eye']:.1f}% eye distance), {summary['wrinkles']} wrinkle(s) -> {args.out_dir}")
    return 0
