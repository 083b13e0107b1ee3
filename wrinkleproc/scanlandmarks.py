"""Automatic landmarks on the scan (issue 13, ``docs/landmarks.md``).

The scan is rendered with our ray caster (:mod:`wrinkleproc.render`).  *Finding the front*:
six views along the scan's axes, each tried at four roll angles (the render rotated by
90-degree steps), and, only when none shows a face, twenty diagonal views; the detector's
face score picks.  The face mesh on that view, carried back onto the surface by ray
casting, gives the face's own frame (left-right from the paired points, up from eyes to
mouth).  Then the face is rendered frontally and turned by ``autolandmarks.views_yaw_deg``
(0, -15, +15 degrees); every view's 468 points are carried back onto the surface.  The
views' agreement is each point's uncertainty (mm); a named landmark whose views disagree by
more than ``max_view_disagreement_mm`` (3 mm) makes the scan untrusted.  Geometry then
refines what it defines well (:mod:`wrinkleproc.scanrefine`: the midline points onto the face's
mirror plane, pronasale, subnasale, alare).
Public names are re-exported by :mod:`wrinkleproc.autolandmarks`.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import trimesh

from wrinkleproc.camera import Camera, look_at
from wrinkleproc.embree import intersector
from wrinkleproc.errors import Problem
from wrinkleproc.facemesh import FaceMesh, roi_from_points, shared
from wrinkleproc.photolandmarks import PHOTO_INDEX, AutoLandmarks, _no_face, auto_config, face_points
from wrinkleproc.projection import front_hits
from wrinkleproc.render import render
from wrinkleproc.scanrefine import INPUTS as REFINE_INPUTS
from wrinkleproc.scanrefine import refine_scan_points

#: left/right pairs used for the face's lateral axis
_PAIRS = (("exocanthion_r", "exocanthion_l"), ("endocanthion_r", "endocanthion_l"),
          ("alare_r", "alare_l"), ("cheilion_r", "cheilion_l"))


def _axis_views() -> list[np.ndarray]:
    return [np.array(v, float) for v in np.vstack([np.eye(3), -np.eye(3)])]


def _diagonal_views() -> list[np.ndarray]:
    out = []
    for v in np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1])).reshape(3, -1).T:
        if np.count_nonzero(v) >= 2:
            out.append(v / np.linalg.norm(v))
    return out


def _some_perpendicular(d: np.ndarray) -> np.ndarray:
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    u = a - (a @ d) * d
    return u / np.linalg.norm(u)


def _search_camera(mesh: trimesh.Trimesh, view_dir: np.ndarray, up: np.ndarray, px: int) -> Camera:
    c = mesh.bounds.mean(axis=0)
    D = float(np.linalg.norm(mesh.extents))
    dist = 2.5 * D
    f = px / 2.0 * dist / (0.55 * D)
    return look_at(c - dist * view_dir, c, up, f, px, px)


def find_front(mesh: trimesh.Trimesh, fm: FaceMesh, *, rmi=None, px: int = 128, min_score: float = 0.5,
               good_score: float = 0.9, shortlist: int = 3) -> dict:
    """Best view of the face: {"camera", "score", "views_tried"}; score 0 when no view shows a
    face.  Views along the six axes, each at four roll angles, then (only when none shows a
    face) the twenty diagonals.  A view scoring ``good_score`` (a frontal face) ends the
    search; otherwise the ``shortlist`` best views are ranked by detector score x face-mesh
    presence (a head's side can look like a face to the detector, not to the face mesh)."""
    rmi = rmi or intersector(mesh)
    cands: list[tuple[float, Camera, np.ndarray]] = []
    tried = 0
    for views in (_axis_views(), _diagonal_views()):
        for d in views:
            up0 = _some_perpendicular(d)
            cam = _search_camera(mesh, d, up0, px)
            img = render(mesh, cam, rmi=rmi, raking=0.3).image
            best_here = None
            for k in range(4):
                tried += 1
                rot = np.ascontiguousarray(np.rot90(img, k))
                dets = fm.detect(rot, min_score=min_score)
                if dets and (best_here is None or dets[0].score > best_here[0]):
                    # np.rot90 turns the image counter-clockwise: what was right is now up
                    up = [-cam.R[1], cam.R[0], cam.R[1], -cam.R[0]][k]
                    best_here = (dets[0].score, _search_camera(mesh, d, up, px), rot, dets[0])
            if best_here is not None:
                cands.append(best_here)
                if best_here[0] >= good_score:
                    return {"camera": best_here[1], "score": best_here[0], "views_tried": tried}
        if cands:
            break
    if not cands:
        return {"camera": None, "score": 0.0, "views_tried": tried}
    cands.sort(key=lambda c: -c[0])
    ranked = []
    for score, cam, img, det in cands[:shortlist]:
        lm = fm.landmarks(img, det, passes=1)
        ranked.append((score * (lm.presence if lm is not None else 0.0), score, cam))
    _, score, cam = max(ranked, key=lambda r: r[0])
    return {"camera": cam, "score": score, "views_tried": tried}


def back_project(mesh: trimesh.Trimesh, cam: Camera, pixels: np.ndarray, *, rmi=None,
                 max_grazing_deg: float = 80.0) -> np.ndarray:
    """(n, 2) pixels of a render -> (n, 3) first front-facing hits (NaN for misses and for
    grazing hits, where the surface turns more than ``max_grazing_deg`` from the ray)."""
    o, d = cam.rays(pixels)
    face, pts = front_hits(mesh, o, d, rmi=rmi)
    ok = face >= 0
    if ok.any():
        cosang = -np.einsum("ij,ij->i", mesh.face_normals[face[ok]], d[ok])
        bad = cosang < np.cos(np.radians(max_grazing_deg))
        idx = np.flatnonzero(ok)[bad]
        pts[idx] = np.nan
    return pts


def face_frame(points: dict[str, np.ndarray], toward_camera: np.ndarray | None = None) -> dict | None:
    """The face's own frame from 3D landmarks: lateral (subject's right -> left), up (mouth ->
    eyes), forward = lateral x up (out of the face for a right-handed scan), ``forward_out``
    (forward, or its opposite when the scan is mirrored: the side the camera saw), centre,
    eye distance.  None when too few landmarks are finite."""
    ok = {n: np.asarray(p, float) for n, p in points.items() if np.all(np.isfinite(p))}
    lat = [ok[b] - ok[a] for a, b in _PAIRS if a in ok and b in ok]
    eyes = [ok[n] for n in ("exocanthion_r", "exocanthion_l", "endocanthion_r", "endocanthion_l") if n in ok]
    mouth = [ok[n] for n in ("cheilion_r", "cheilion_l", "labrale_superius", "labrale_inferius") if n in ok]
    if len(lat) < 2 or not eyes or not mouth:
        return None
    L = np.sum(lat, axis=0)
    L /= np.linalg.norm(L)
    U = np.mean(eyes, axis=0) - np.mean(mouth, axis=0)
    U -= (U @ L) * L
    U /= np.linalg.norm(U)
    F = np.cross(L, U)
    mirrored = toward_camera is not None and float(F @ toward_camera) < 0
    if "exocanthion_r" in ok and "exocanthion_l" in ok:
        eye_mm = float(np.linalg.norm(ok["exocanthion_l"] - ok["exocanthion_r"]))
    else:
        eye_mm = 2.9 * float(np.linalg.norm(ok.get("endocanthion_l", 0) - ok.get("endocanthion_r", 0))) or 95.0
    return {"lateral": L, "up": U, "forward": F, "forward_out": -F if mirrored else F,
            "centre": np.mean(list(ok.values()), axis=0), "eye_mm": eye_mm, "mirrored": bool(mirrored)}


def _view_camera(frame: dict, yaw_deg: float, px: int, pitch_deg: float = 0.0) -> Camera:
    """A photo-like camera on the face: 6 eye distances away, the face filling ~70 % of the
    height, turned by ``yaw_deg`` about the face's up axis."""
    F, U, L = frame["forward_out"], frame["up"], frame["lateral"]
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    direction = np.cos(b) * (np.cos(a) * F + np.sin(a) * L) + np.sin(b) * U
    target = frame["centre"] + 0.25 * frame["eye_mm"] * U  # centre of chin..forehead
    dist = 6.0 * frame["eye_mm"]
    f = px / 2.0 * dist / (1.25 * frame["eye_mm"])
    return look_at(target + dist * direction, target, U, f, px, px)


def _named(dense: np.ndarray) -> dict[str, np.ndarray]:
    return {n: dense[i].copy() for n, i in PHOTO_INDEX.items()}


def _consensus(hits: np.ndarray, tol: float, front: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """hits (v, n, 3) per view -> (n, 3) consensus, (n,) disagreement (mm), (n,) voting views.

    Distances are measured **across the frontal view's rays** (projected into the frontal
    camera, mm at the point's depth): the final points are put on the surface along those
    rays, so a depth difference on a steep slope (the outer eye corner) that projects to the
    same place is no disagreement.  A view votes when its point lies within ``tol`` of the
    views' median; the consensus is the mean of the voters, the disagreement the largest
    distance of a voter from it, infinite when fewer than two views agree (consensus in the
    sense of Paulsen et al. 2018)."""
    v, n, _ = hits.shape
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: points no view saw
        med = np.nanmedian(hits, axis=0)

        def across(points):  # (k, n, 3) -> (k, n, 2) pixels in the frontal view
            flat = points.reshape(-1, 3)
            ok = np.all(np.isfinite(flat), axis=1)
            uv = np.full((len(flat), 2), np.nan)
            uv[ok] = front.project(flat[ok])
            return uv.reshape(points.shape[0], n, 2)

        okm = np.all(np.isfinite(med), axis=1)
        depth = np.full(n, np.nan)
        depth[okm] = front.to_camera(med[okm])[:, 2]
        mm_per_px = depth / front.focal_px
        uv = across(hits)
        d = np.linalg.norm(uv - across(med[None])[0][None], axis=-1) * mm_per_px
        w = (d <= tol).astype(float)
        cnt = w.sum(0)
        mean = np.where(cnt[:, None] > 0, (np.nan_to_num(hits) * w[..., None]).sum(0) / np.maximum(cnt, 1)[:, None],
                        med)
        okn = np.all(np.isfinite(mean), axis=1)
        uvm = np.full((n, 2), np.nan)
        uvm[okn] = front.project(mean[okn])
        dm = np.linalg.norm(uv - uvm[None], axis=-1) * mm_per_px
        spread = np.nanmax(np.where(w > 0, dm, np.nan), axis=0)
    spread = np.where((cnt >= 2) & np.isfinite(spread), spread, np.inf)
    return mean, spread, cnt


def _snap(mesh: trimesh.Trimesh, cam: Camera, pts: np.ndarray, rmi) -> np.ndarray:
    """Points near the surface -> the surface, along the frontal camera's rays."""
    ok = np.all(np.isfinite(pts), axis=1)
    out = np.full_like(pts, np.nan)
    if ok.any():
        hit = back_project(mesh, cam, cam.project(pts[ok]), rmi=rmi, max_grazing_deg=89.0)
        out[ok] = hit
    return out


def detect_scan(mesh: trimesh.Trimesh, *, fm: FaceMesh | None = None, customer: str = "", file: str = "scan",
                config: dict | None = None, rmi=None) -> AutoLandmarks:
    """Our 13 landmarks on a scan (its own coordinates, expected in mm)."""
    cfg = auto_config(config)
    fm = fm or shared()
    rmi = rmi or intersector(mesh)
    t0 = time.perf_counter()
    min_score = float(cfg["min_face_score"])
    px = int(cfg["view_px"])
    front = find_front(mesh, fm, rmi=rmi, px=int(cfg["search_px"]), min_score=min_score)
    t_front = time.perf_counter() - t0
    nan3 = np.full((468, 3), np.nan)
    if front["camera"] is None:
        return AutoLandmarks("scan", {}, {}, {}, nan3, np.full(468, np.inf), 0.0,
                             [_no_face(customer, file, "scan (rendered from 26 directions)", "scan")],
                             {"views_tried": front["views_tried"]})
    # the face's frame from the search view, rendered larger
    c0 = front["camera"]
    cam = Camera(c0.K * np.array([[px / c0.width], [px / c0.width], [1.0]]), c0.R, c0.t, px, px)
    cam.K[2, 2] = 1.0
    img = render(mesh, cam, rmi=rmi).image
    first, mean, _, _ = face_points(fm, img, jitter=False, min_score=min_score * 0.5)
    if first is None:
        return AutoLandmarks("scan", {}, {}, {}, nan3, np.full(468, np.inf), 0.0,
                             [_no_face(customer, file, "scan", "scan")], {"views_tried": front["views_tried"]})
    pts0 = back_project(mesh, cam, mean[:, :2], rmi=rmi)
    frame = face_frame(_named(pts0), -cam.view_dir)
    if frame is None:
        return AutoLandmarks("scan", {}, {}, {}, nan3, np.full(468, np.inf), 0.0,
                             [_no_face(customer, file, "scan (the face's points miss the surface)", "scan")],
                             {"views_tried": front["views_tried"]})

    # the views: frontal and turned; each one's 468 points carried back onto the surface.  A
    # second round re-aims the views with the frame of the first round's consensus, so the
    # result does not depend on which search view found the face.
    tol = float(cfg["max_view_disagreement_mm"])
    for _round in range(max(1, int(cfg["frame_rounds"]))):
        hits, presences, views = [], [], []
        for yaw in cfg["views_yaw_deg"]:
            vc = _view_camera(frame, float(yaw), px)
            im = render(mesh, vc, rmi=rmi).image
            prev = vc.project(np.where(np.isfinite(pts0), pts0, frame["centre"]))
            f_, m_, _, _ = face_points(fm, im, roi=roi_from_points(prev), jitter=True)
            presences.append(f_.presence)
            hits.append(back_project(mesh, vc, m_[:, :2], rmi=rmi, max_grazing_deg=float(cfg["max_incidence_deg"])))
            views.append({"yaw_deg": float(yaw), "presence": float(f_.presence)})
        front_cam = _view_camera(frame, 0.0, px)
        dense, spread, voters = _consensus(np.stack(hits), tol, front_cam)
        dense = _snap(mesh, front_cam, dense, rmi)
        pts = {n: dense[i] for n, i in PHOTO_INDEX.items() if np.all(np.isfinite(dense[i]))}
        unc = {n: float(spread[PHOTO_INDEX[n]]) for n in pts}
        new_frame = face_frame(pts, -front_cam.view_dir)
        if new_frame is None:
            break
        frame = new_frame
        pts0 = np.where(np.isfinite(dense), dense, pts0)
    frame = face_frame(pts, -front_cam.view_dir) or frame
    refined = refine_scan_points(mesh, pts, frame, rmi, tuple(cfg.get("refine") or ()))
    moved = {n: float(np.linalg.norm(refined[n] - pts[n])) if n in pts else None for n in refined}
    for n in refined:  # a refined point is as certain as the detected points it was found from
        unc[n] = max(unc.get(k, np.inf) for k in REFINE_INPUTS.get(n, (n,)))
    pts.update(refined)
    score = float(front["score"] * np.min(presences))
    conf = {n: float(score * max(0.0, 1.0 - unc[n] / tol)) for n in pts}
    problems: list[Problem] = []
    missing = [n for n in PHOTO_INDEX if n not in pts]
    if missing:
        problems.append(Problem(customer, file, f"automatic scan landmarks missing: {', '.join(missing)} (not on "
                                "the surface).", "place those landmarks on the scan in the annotation page",
                                "auto-landmarks-missing-scan"))
    bad = {n: u for n, u in unc.items() if not u <= tol}
    if bad:
        worst = ", ".join(n for n in PHOTO_INDEX if n in bad)
        problems.append(Problem(customer, file, f"automatic scan landmarks: no two of the "
                                f"{len(cfg['views_yaw_deg'])} rendered views agree within {tol:g} mm on "
                                f"{worst}.", "check or place those landmarks on the scan in the annotation page",
                                "auto-landmarks-views-disagree"))
    if min(presences) < float(cfg["min_presence"]):
        problems.append(Problem(customer, file, f"the detector doubts the face in a turned view of the scan "
                                f"(presence {min(presences):.2f}).", "place the landmarks on the scan in the "
                                "annotation page", "auto-landmarks-doubtful-scan"))
    info = {"front_score": front["score"], "views_tried": front["views_tried"], "views": views,
            "frame": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in frame.items()},
            "refined_mm": moved, "time_s": time.perf_counter() - t0, "front_search_s": t_front}
    return AutoLandmarks("scan", pts, unc, conf, dense, spread, score, problems, info)
