"""Camera solvers for the alignment (pure functions on arrays; method.md §6-§7, paper §2.2.1).

The three models of :mod:`wrinkleproc.alignment` — Procrustes similarity (``umeyama``,
``procrustes_fit``), weak perspective and perspective PnP — and the focal length estimated
from the landmarks when they determine it (``estimate_focal``, a profile likelihood over the
PnP residual).  No files, no configuration: :mod:`wrinkleproc.alignment` chooses and checks.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from wrinkleproc.camera import intrinsics

# the three solvers (pure functions on arrays)


def umeyama(source: np.ndarray, target: np.ndarray, *, allow_reflection: bool = False):
    """Similarity transform ``target ≈ s * R @ source + t`` by Procrustes analysis.

    source, target : (n, d) corresponding points.  Centre both, normalise by their
    Frobenius norms, SVD of the target-first cross matrix ``M = T0ᵀ S0 = U Σ Vᵀ``,
    ``R = U D Vᵀ`` with ``D = diag(1, ..., 1, sign det(U Vᵀ))`` (Umeyama's fix; D = I when
    ``allow_reflection``), ``s = tr(Σ D) |T0| / |S0|``, ``t = mean(T) - s R mean(S)``.
    Returns (s float, R (d, d), t (d,)).  Column-vector convention: ``R @ x``; for row
    vectors ``target ≈ s * source @ R.T + t``.
    """
    S = np.asarray(source, float)
    T = np.asarray(target, float)
    ms, mt = S.mean(axis=0), T.mean(axis=0)
    S0, T0 = S - ms, T - mt
    ns, nt = np.linalg.norm(S0), np.linalg.norm(T0)
    if ns == 0 or nt == 0:
        raise ValueError("degenerate point set (all points equal)")
    M = (T0 / nt).T @ (S0 / ns)
    U, sig, Vt = np.linalg.svd(M)
    D = np.ones(len(sig))
    if not allow_reflection and np.linalg.det(U @ Vt) < 0:
        D[-1] = -1.0
    R = (U * D) @ Vt
    s = float((sig * D).sum() * nt / ns)
    t = mt - s * R @ ms
    return s, R, t


def procrustes_fit(photo: np.ndarray, scan: np.ndarray):
    """The paper's alignment: photo (n, 2) padded with z = 0, similarity Procrustes.

    Returns (s, R (3, 3), t (3,)) with ``[u, v, 0] ≈ s R X + t``: an orthographic camera
    along the camera z axis (``R[2]`` in world), x right and y down like the photo.
    """
    target = np.column_stack([np.asarray(photo, float), np.zeros(len(photo))])
    return umeyama(scan, target)


def _rotvec_to_matrix(rv: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(rv).as_matrix()


def _matrix_to_rotvec(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_rotvec()


def weak_perspective_fit(photo: np.ndarray, scan: np.ndarray, *, refine: bool = True):
    """Scaled orthographic camera ``u ≈ s R[:2] X + t`` (photo (n, 2) px, scan (n, 3) mm).

    1. affine camera ``u ≈ A X + b`` by linear least squares (A: (2, 3));
    2. nearest scaled rotation: ``A = U Σ Vᵀ`` -> rows ``U Vᵀ``, s = mean(Σ), third row
       their cross product;
    3. Levenberg-Marquardt refinement of (rotation vector, log s, t).
    Returns (s, R (3, 3), t (2,)).
    """

    P = np.asarray(photo, float)
    X = np.asarray(scan, float)
    mp, mx = P.mean(axis=0), X.mean(axis=0)
    P0, X0 = P - mp, X - mx
    At, *_ = np.linalg.lstsq(X0, P0, rcond=None)  # X0 @ At ≈ P0, At: (3, 2)
    A = At.T
    U, sig, Vt = np.linalg.svd(A, full_matrices=False)  # U (2,2), Vt (2,3)
    R2 = U @ Vt
    R = np.vstack([R2, np.cross(R2[0], R2[1])])
    s = float(sig.mean())
    t = mp - s * R2 @ mx
    if not refine or len(P) < 4:
        return s, R, t

    def residuals(q):
        Rq = _rotvec_to_matrix(q[:3])
        return (np.exp(q[3]) * X @ Rq[:2].T + q[4:6] - P).ravel()

    q0 = np.concatenate([_matrix_to_rotvec(R), [np.log(max(s, 1e-12))], t])
    sol = least_squares(residuals, q0, method="lm", x_scale="jac")
    R = _rotvec_to_matrix(sol.x[:3])
    return float(np.exp(sol.x[3])), R, sol.x[4:6].copy()


def perspective_fit(photo: np.ndarray, scan: np.ndarray, K: np.ndarray):
    """Pinhole pose by OpenCV: SOLVEPNP_SQPNP, then SOLVEPNP_ITERATIVE from that guess.

    photo (n, 2) px, scan (n, 3) mm, K (3, 3).  Returns (R (3, 3), t (3,)).
    """

    obj = np.ascontiguousarray(scan, dtype=np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(photo, dtype=np.float64).reshape(-1, 1, 2)
    K = np.asarray(K, np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        raise ValueError("solvePnP (SQPNP) found no pose")
    ok2, rvec2, tvec2 = cv2.solvePnP(obj, img, K, None, rvec.copy(), tvec.copy(), useExtrinsicGuess=True,
                                     flags=cv2.SOLVEPNP_ITERATIVE)
    if ok2 and np.all(np.isfinite(rvec2)) and np.all(np.isfinite(tvec2)):
        rvec, tvec = rvec2, tvec2
    R, _ = cv2.Rodrigues(rvec)
    return R, tvec.reshape(3)


def _pnp_ssr(photo: np.ndarray, scan: np.ndarray, focal: float, w: int, h: int) -> float:
    try:
        R, t = perspective_fit(photo, scan, intrinsics(focal, w, h))
    except (ValueError, Exception):  # noqa: BLE001 - OpenCV raises cv2.error on degenerate input
        return float("inf")
    pc = scan @ R.T + t
    if not np.all(pc[:, 2] > 0):
        return float("inf")
    uv = pc[:, :2] / pc[:, 2:3] * focal + np.array([w / 2.0, h / 2.0])
    return float(((uv - photo) ** 2).sum())


def estimate_focal(photo: np.ndarray, scan: np.ndarray, image_size: tuple[int, int], *,
                   focal_range=(0.25, 8.0), max_ratio: float = 3.0) -> dict:
    """Focal length (px) from landmark pairs, and whether the landmarks determine it.

    The pinhole pose is fitted (:func:`perspective_fit`) for focal lengths on a log grid over
    ``focal_range`` x max(width, height), then refined (bounded Brent on log f) around the
    best.  The noise level comes from the best fit, sigma^2 = SSR_min / (2n - 7); the
    focal's 1-sigma interval is where SSR(f) <= SSR_min + sigma^2 (profile likelihood).
    ``well_conditioned`` when that interval lies inside the range and hi / lo <= ``max_ratio``:
    the landmarks' depth differences are large enough against the noise for the perspective
    to show.  Returns {"focal_px", "lo_px", "hi_px", "ratio", "well_conditioned", "n",
    "rms_px", "reason"}.
    """
    from scipy.optimize import minimize_scalar

    P = np.asarray(photo, float)
    X = np.asarray(scan, float)
    w, h = (int(v) for v in image_size)
    n = len(P)
    base = float(max(w, h))
    out = {"focal_px": None, "lo_px": None, "hi_px": None, "ratio": None, "well_conditioned": False, "n": n,
           "rms_px": None, "reason": ""}
    if n < 6:
        out["reason"] = f"{n} landmarks: at least 6 are needed to estimate the focal length"
        return out
    lf = np.linspace(np.log(focal_range[0]), np.log(focal_range[1]), 36) + np.log(base)
    ssr = np.array([_pnp_ssr(P, X, float(np.exp(v)), w, h) for v in lf])
    if not np.isfinite(ssr).any():
        out["reason"] = "no focal length gives a pose with every landmark in front of the camera"
        return out
    i = int(np.nanargmin(ssr))
    a, b = lf[max(i - 1, 0)], lf[min(i + 1, len(lf) - 1)]
    sol = minimize_scalar(lambda v: _pnp_ssr(P, X, float(np.exp(v)), w, h), bounds=(a, b), method="bounded",
                          options={"xatol": 1e-4})
    lbest, smin = (float(sol.x), float(sol.fun)) if sol.fun <= ssr[i] else (float(lf[i]), float(ssr[i]))
    sigma2 = max(smin / max(2 * n - 7, 1), 1e-12)
    level = smin + sigma2
    grid = np.sort(np.append(lf, lbest))
    vals = np.array([smin if g == lbest else ssr[list(lf).index(g)] for g in grid])
    j = int(np.flatnonzero(grid == lbest)[0])

    def cross(step):
        k = j
        while 0 <= k + step < len(grid):
            if not vals[k + step] <= level:
                # interpolate in log f between k and k + step
                v0, v1 = vals[k], vals[k + step]
                t = 1.0 if not np.isfinite(v1) else (level - v0) / max(v1 - v0, 1e-300)
                return grid[k] + t * (grid[k + step] - grid[k]), True
            k += step
        return grid[k], False

    lo, lo_ok = cross(-1)
    hi, hi_ok = cross(+1)
    ratio = float(np.exp(hi - lo))
    out.update(focal_px=float(np.exp(lbest)), lo_px=float(np.exp(lo)), hi_px=float(np.exp(hi)), ratio=ratio,
               rms_px=float(np.sqrt(smin / n)))
    if not (lo_ok and hi_ok):
        out["reason"] = (f"the fit is as good up to the end of the searched focal range "
                         f"({np.exp(lo):.0f}-{np.exp(hi):.0f} px): the photo shows too little perspective")
    elif ratio > max_ratio:
        out["reason"] = (f"the landmarks allow focal lengths from {np.exp(lo):.0f} to {np.exp(hi):.0f} px "
                         f"(ratio {ratio:.2f} > {max_ratio:g})")
    else:
        out["well_conditioned"] = True
        out["reason"] = (f"estimated from {n} landmarks: {np.exp(lbest):.0f} px "
                         f"(1-sigma {np.exp(lo):.0f}-{np.exp(hi):.0f} px)")
    return out


# --------------------------------------------------------------------------------------
# EXIF focal length
