"""Automatic landmarks on the photo and on the scan (issue 13, ``docs/landmarks.md``).

Photo
    MediaPipe Face Mesh (:mod:`wrinkleproc.facemesh`) gives 468 points; our names are read
    from :data:`PHOTO_INDEX`.  The face-mesh crop is run five times (the crop the model's own
    points define, and four crops shifted / scaled by a few per cent); the mean is the result
    and the spread of the five runs is each point's uncertainty (px).

Scan
    The scan is rendered with our ray caster (:mod:`wrinkleproc.render`).  *Finding the
    front*: six views along the scan's axes, each tried at four roll angles (the render
    rotated by 90-degree steps), and, only when none shows a face, twenty diagonal views;
    the detector's face score picks.  The face mesh on that view, carried back onto the
    surface by ray casting, gives the face's own frame (left-right from the paired points,
    up from eyes to mouth).  Then the face is rendered frontally and turned by
    ``autolandmarks.views_yaw_deg`` (0, -15, +15 degrees); every view's 468 points are
    carried back onto the surface.  The views' agreement is each point's uncertainty (mm);
    a named landmark whose views disagree by more than ``max_view_disagreement_mm`` (3 mm)
    makes the scan untrusted.  Geometry then refines what it defines well
    (:mod:`wrinkleproc.scanrefine`: pronasale, subnasale, alare).

Results are :class:`AutoLandmarks` (one per side); :func:`place_automatically` returns both
halves in the ``landmarks.json`` schema for the annotation page.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import trimesh

from wrinkleproc.alignment import AlignmentResult, align
from wrinkleproc.camera import Camera, look_at
from wrinkleproc.config import section
from wrinkleproc.errors import InputError, Problem
from wrinkleproc.facemesh import FaceLandmarks, FaceMesh, ModelUnavailable, Roi, roi_from_points, shared
from wrinkleproc.landmarks import RECOMMENDED
from wrinkleproc.projection import front_hits
from wrinkleproc.render import intersector, render
from wrinkleproc.scanrefine import INPUTS as REFINE_INPUTS
from wrinkleproc.scanrefine import refine_scan_points  # noqa: F401  (public: wrinkleproc.autolandmarks.refine_scan_points)

#: Our names among MediaPipe's 468 (subject's right / left), checked on real faces
#: (docs/landmarks.md "Which index is which").
PHOTO_INDEX: dict[str, int] = {
    "exocanthion_r": 130, "exocanthion_l": 359,
    "endocanthion_r": 133, "endocanthion_l": 362,
    "pronasale": 4,
    "alare_r": 129, "alare_l": 358,
    "subnasale": 2,
    "cheilion_r": 61, "cheilion_l": 291,
    "labrale_superius": 0, "labrale_inferius": 17,
    "pogonion": 199,
}
assert tuple(PHOTO_INDEX) == RECOMMENDED

#: left/right pairs used for the face's lateral axis
_PAIRS = (("exocanthion_r", "exocanthion_l"), ("endocanthion_r", "endocanthion_l"),
          ("alare_r", "alare_l"), ("cheilion_r", "cheilion_l"))

def auto_config(config: dict | None) -> dict:
    """The ``autolandmarks:`` section (defaults in config/config.yaml)."""
    return section(config, "autolandmarks")


@dataclass
class AutoLandmarks:
    """Automatic landmarks of one side.

    side        : "photo" (px) or "scan" (mm, the mesh's coordinates)
    points      : {name: (2,) or (3,)} for the names found
    uncertainty : {name: spread of the estimate, px (photo) or mm (scan)}
    confidence  : {name: 0..1}, 1 - uncertainty / limit, times the face score
    dense       : (468, d) all face-mesh points (NaN where not on the scan)
    dense_uncertainty : (468,)
    score       : detector x face-presence score of the face used
    problems    : why the result is not to be trusted (empty = trusted)
    info        : how it was found (views, frame, timings)
    """

    side: str
    points: dict[str, np.ndarray]
    uncertainty: dict[str, float]
    confidence: dict[str, float]
    dense: np.ndarray
    dense_uncertainty: np.ndarray
    score: float
    problems: list[Problem] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def trusted(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    def half(self, decimals: int = 3) -> dict[str, list[float]]:
        """This side as the landmarks.json half ``{name: [x, y(, z)]}``."""
        return {n: [round(float(v), decimals) for v in p] for n, p in self.points.items()}

    def to_json(self) -> dict:
        return plain({
            "side": self.side, "score": float(self.score), "trusted": self.trusted,
            "points": self.half(), "uncertainty": {n: float(v) for n, v in self.uncertainty.items()},
            "confidence": {n: float(v) for n, v in self.confidence.items()},
            "problems": [p.to_json() for p in self.problems], "info": self.info,
        })


def plain(obj):
    """``obj`` as plain JSON: numpy values as Python numbers and lists, inf / NaN as None."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    return obj


def _no_face(customer: str, file: str, what: str, side: str) -> Problem:
    return Problem(customer, file, f"no face found on the {what} by the automatic landmark detector.",
                   f"place the landmarks on the {side} in the annotation page (landmarks.json)",
                   f"auto-landmarks-no-face-{side}")


# --------------------------------------------------------------------------------------
# photo


def _jitter_rois(roi: Roi) -> list[Roi]:
    d = 0.04 * roi.side
    c, s = np.cos(roi.angle), np.sin(roi.angle)
    ax, ay = np.array([c, s]), np.array([-s, c])
    return [Roi(roi.center + d * ax, roi.side, roi.angle), Roi(roi.center - d * ay, roi.side, roi.angle),
            Roi(roi.center, roi.side * 0.93, roi.angle), Roi(roi.center, roi.side * 1.07, roi.angle)]


def face_points(fm: FaceMesh, image: np.ndarray, *, roi: Roi | None = None, jitter: bool = True,
                min_score: float = 0.5) -> tuple[FaceLandmarks | None, np.ndarray, np.ndarray, float]:
    """Face mesh with test-time jitter: (first result, mean points (468, 3), spread (468,) px,
    detector score).  (None, ..) when no face is found."""
    det_score = 1.0
    if roi is None:
        dets = fm.detect(image, min_score=min_score)
        if not dets:
            return None, np.full((468, 3), np.nan), np.full(468, np.nan), 0.0
        first = fm.landmarks(image, dets[0])
        det_score = dets[0].score
    else:
        first = fm.landmarks(image, roi=roi)
    runs = [first.points]
    if jitter:
        base = roi_from_points(first.xy)
        runs += [fm.landmarks(image, roi=r, passes=1).points for r in _jitter_rois(base)]
    P = np.stack(runs)
    mean = P.mean(0)
    spread = np.sqrt(((P[:, :, :2] - mean[None, :, :2]) ** 2).sum(-1).mean(0))
    return first, mean, spread, det_score


def detect_photo(image: np.ndarray, *, fm: FaceMesh | None = None, customer: str = "",
                 file: str = "photo", config: dict | None = None) -> AutoLandmarks:
    """Our 13 landmarks on an RGB photo (pixels, origin top-left, y down)."""
    cfg = auto_config(config)
    fm = fm or shared()
    first, mean, spread, det = face_points(fm, image, min_score=float(cfg["min_face_score"]))
    if first is None:
        return AutoLandmarks("photo", {}, {}, {}, mean[:, :2], spread, 0.0, [_no_face(customer, file, "photo", "photo")])
    score = det * first.presence
    eye = float(np.linalg.norm(mean[263, :2] - mean[33, :2]))
    limit = float(cfg["photo_max_uncertainty_pct_eye"]) * eye / 100.0
    pts = {n: mean[i, :2].copy() for n, i in PHOTO_INDEX.items()}
    unc = {n: float(spread[i]) for n, i in PHOTO_INDEX.items()}
    conf = {n: float(score * max(0.0, 1.0 - unc[n] / limit)) for n in pts}
    problems = []
    if first.presence < float(cfg["min_presence"]):
        problems.append(Problem(customer, file, f"the automatic landmark detector doubts the face on the photo "
                                f"(presence {first.presence:.2f}).", "place the landmarks on the photo in the "
                                "annotation page (landmarks.json)", "auto-landmarks-doubtful-photo"))
    shaky = [n for n in pts if unc[n] > limit]
    if shaky:
        problems.append(Problem(customer, file, f"automatic photo landmarks are unstable: {', '.join(shaky)} move by "
                                f"more than {cfg['photo_max_uncertainty_pct_eye']:g}% of the eye distance between "
                                "crops.", "place those landmarks on the photo in the annotation page",
                                "auto-landmarks-unstable-photo"))
    info = {"detector_score": det, "presence": first.presence, "eye_distance_px": eye,
            "roi": {"center": first.roi.center.tolist(), "side": first.roi.side, "angle_deg": float(np.degrees(first.roi.angle))}}
    return AutoLandmarks("photo", pts, unc, conf, mean[:, :2], spread, score, problems, info)


# --------------------------------------------------------------------------------------
# scan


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
                                f"{len(cfg['views_yaw_deg'])} rendered views agree within {tol:g} mm on {worst}.", "check or place those landmarks on the scan in the "
                                "annotation page", "auto-landmarks-views-disagree"))
    if min(presences) < float(cfg["min_presence"]):
        problems.append(Problem(customer, file, f"the detector doubts the face in a turned view of the scan "
                                f"(presence {min(presences):.2f}).", "place the landmarks on the scan in the "
                                "annotation page", "auto-landmarks-doubtful-scan"))
    info = {"front_score": front["score"], "views_tried": front["views_tried"], "views": views,
            "frame": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in frame.items()},
            "refined_mm": moved, "time_s": time.perf_counter() - t0, "front_search_s": t_front}
    return AutoLandmarks("scan", pts, unc, conf, dense, spread, score, problems, info)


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
        for _ in range(int(cfg["synthesis_iterations"])):
            if res.camera is None:
                break  # weak perspective: no pinhole to render through
            idx, P, S, _pres = synthesis_pairs(mesh, photo, res.camera, fm=fm, rmi=rmi)
            if len(idx) < 20:
                break
            res = align(P, S, [f"mp{i:03d}" for i in idx], image_size, check=False, **kw)
            steps.append({"pairs": int(len(idx)), "rms_px": float(res.dense["rms_inliers_px"]),
                          "focal_px": res.focal_px, "method": res.method})
        if check:
            res = align(P, S, [f"mp{i:03d}" for i in idx], image_size, check=True, **kw)
    res.dense["steps"] = steps
    return res


def photo_from_scan(scan: AutoLandmarks, res: AlignmentResult, image_size: tuple[int, int]) -> dict[str, list[float]]:
    """The named landmarks on the photo as the scan's (several views' consensus, refined by
    the geometry) seen through the dense alignment's camera: ``{name: [x, y]}`` px, the ones
    inside the image.  On renders with known cameras these lie nearer the truth than the
    photo detector's own 13 points (ICT head: 1.2-1.7 % of the eye distance against 1.6-2.4 %;
    turned 20 degrees the samples 1.5-2.5 % against 3.7-4.5 %; docs/landmarks.md): the camera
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
                    rmi=None, px: int = 224) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Correspondences seen from the photo's own viewpoint (analysis by synthesis): the scan is
    rendered through ``camera`` (the current alignment) over the photo's face crop, the face
    mesh runs on that render, and its points are carried onto the surface.  The detector's
    view-dependent errors are then the same on both sides and cancel.  Returns (index (k,),
    photo (k, 2), scan (k, 3), presence); face-oval points are left out."""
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


def place_automatically(image: np.ndarray, mesh: trimesh.Trimesh, *, mm_per_unit: float = 1.0,
                        config: dict | None = None) -> dict:
    """Both halves for the annotation page's "Place automatically": ``{"photo": {...},
    "photo_source", "photo_detected": {...}, "scan": {...} (in the scan's own units),
    "confidence": {"photo": {...}, "scan": {...}}, "problems": [...]}``.  When both sides are
    trusted the photo half is :func:`photo_from_scan` after the dense alignment (focal
    estimated), else the photo detector's points (``photo_detected`` always).  ``mesh`` in the
    scan's own units; ``mm_per_unit`` converts."""
    m = mesh
    if mm_per_unit != 1.0:
        m = mesh.copy()
        m.apply_scale(mm_per_unit)
    fm = shared()
    photo = detect_photo(image, fm=fm, config=config)
    scan = detect_scan(m, fm=fm, config=config)
    photo_half, source = photo.half(2), "photo detector"
    if photo.trusted and scan.trusted:
        # both found: the photo's points from the scan's through the dense alignment (nearer
        # the truth than the photo detector's own; the focal estimated, the page has no EXIF)
        rmi = intersector(m)
        res = align_automatic(photo, scan, (image.shape[1], image.shape[0]), check=False, config=config, mesh=m,
                              fm=fm, rmi=rmi)
        projected = photo_from_scan(scan, res, (image.shape[1], image.shape[0]))
        if len(projected) == len(photo_half):
            photo_half, source = projected, "scan through the dense alignment"
    return {
        "photo": photo_half,
        "photo_source": source,
        "photo_detected": photo.half(2),
        "scan": {n: [round(float(v) / mm_per_unit, 5) for v in p] for n, p in scan.points.items()},
        "confidence": {"photo": photo.confidence, "scan": scan.confidence},
        "problems": [p.to_json() for p in photo.problems + scan.problems],
    }


# --------------------------------------------------------------------------------------
# the contract: landmarks.json optional, its names override the automatic ones


@dataclass
class LandmarkSet:
    """The landmarks a customer is aligned with, and where each came from.

    names, photo (n, 2) px, scan (n, 3) mm : the pairs used for alignment and reported
    source  : {"photo": {name: "operator" | "auto"}, "scan": {...}}
    mode    : "operator" (landmarks.json complete: no detector run), "automatic" (no
              landmarks.json: both sides automatic, aligned from the dense correspondences)
              or "mixed" (landmarks.json overrides some names, per side and per name)
    photo_auto, scan_auto : the detector's results when it ran
    auto_json : the ``landmarks.auto.json`` document (None when the detector did not run)
    """

    names: list[str]
    photo: np.ndarray
    scan: np.ndarray
    source: dict
    mode: str
    photo_auto: AutoLandmarks | None = None
    scan_auto: AutoLandmarks | None = None
    auto_json: dict | None = None
    warnings: list[Problem] = field(default_factory=list)

    def to_json(self) -> dict:
        n_auto = {s: sum(v == "auto" for v in self.source[s].values()) for s in ("photo", "scan")}
        return {"mode": self.mode, "source": self.source, "auto": n_auto}


def landmark_set(operator: dict | None, image: np.ndarray, mesh_mm: trimesh.Trimesh, *, mm_per_unit: float = 1.0,
                 customer: str = "", photo_file: str = "photo", scan_file: str = "scan",
                 config: dict | None = None, rmi=None) -> LandmarkSet:
    """Merge the operator's ``landmarks.json`` (or None) with automatic landmarks.

    Operator names win, per side and per name.  When the operator placed all 13 names on
    both sides the detector does not run.  Automatic names are used only when their side
    is trusted; otherwise :class:`~wrinkleproc.errors.InputError` with the detector's
    reasons (each says to place the landmarks in the annotation page).  Raises the same
    for a model that cannot be fetched.  Scan points are returned in mm.
    """
    op = operator or {}
    op_photo = {n: np.asarray(v, float)[:2] for n, v in (op.get("photo") or {}).items()}
    op_scan = {n: np.asarray(v, float)[:3] * mm_per_unit for n, v in (op.get("scan") or {}).items()}
    names_all = list(PHOTO_INDEX) + [n for n in op_photo if n in op_scan and n not in PHOTO_INDEX]
    op_names = [n for n in names_all if n in op_photo and n in op_scan]
    min_shared = int(section(config, "limits")["min_shared_landmarks"])

    def operator_only(warn: list[Problem], auto_json=None, pa=None, sa=None) -> LandmarkSet:
        src = {s: {n: "operator" for n in op_names} for s in ("photo", "scan")}
        return LandmarkSet(op_names, np.array([op_photo[n] for n in op_names]).reshape(-1, 2),
                           np.array([op_scan[n] for n in op_names]).reshape(-1, 3), src, "operator", pa, sa,
                           auto_json, warn)

    if all(n in op_photo and n in op_scan for n in PHOTO_INDEX):
        return operator_only([])
    try:
        fm = shared()
    except ModelUnavailable as exc:
        p = exc.problems[0]
        if len(op_names) >= min_shared:  # the operator's landmarks suffice, as before issue 13
            return operator_only([Problem(customer, "landmarks.json", f"{p.message} The {len(op_names)} landmarks "
                                          "of landmarks.json are used alone.", p.fix, p.code, "warning")])
        why = "landmarks.json is absent" if not op else "landmarks.json does not place all 13 landmarks on both sides"
        raise InputError(Problem(customer, "landmarks.json", f"{why} and {p.message}", p.fix, p.code)) from None
    need_photo = any(n not in op_photo for n in PHOTO_INDEX)
    need_scan = any(n not in op_scan for n in PHOTO_INDEX)
    pa = detect_photo(image, fm=fm, customer=customer, file=photo_file, config=config) if need_photo else None
    sa = detect_scan(mesh_mm, fm=fm, customer=customer, file=scan_file, config=config, rmi=rmi) if need_scan else None
    problems = []
    for a in (pa, sa):
        if a is not None and not a.trusted:
            problems += [p for p in a.problems if p.severity == "error"]
    photo, scan, src = {}, {}, {"photo": {}, "scan": {}}
    for n in names_all:
        if n in op_photo:
            photo[n], src["photo"][n] = op_photo[n], "operator"
        elif pa is not None and n in pa.points:
            photo[n], src["photo"][n] = pa.points[n], "auto"
        if n in op_scan:
            scan[n], src["scan"][n] = op_scan[n], "operator"
        elif sa is not None and n in sa.points:
            scan[n], src["scan"][n] = sa.points[n], "auto"
    names = [n for n in names_all if n in photo and n in scan]
    src = {s: {n: src[s][n] for n in names} for s in src}
    mode = "automatic" if not op_photo and not op_scan else "mixed"
    auto_json = plain({
        "photo": pa.half(2) if pa is not None else {},
        "scan": ({n: [round(float(v) / mm_per_unit, 5) for v in p] for n, p in sa.points.items()}
                 if sa is not None else {}),
        "confidence": {"photo": pa.confidence if pa else {}, "scan": sa.confidence if sa else {}},
        "uncertainty": {"photo_px": pa.uncertainty if pa else {}, "scan_mm": sa.uncertainty if sa else {}},
        "used": src, "mode": mode, "trusted": not problems,
        "problems": [p.to_json() for p in (pa.problems if pa else []) + (sa.problems if sa else [])],
        "detector": {"photo": pa.info if pa else None, "scan": sa.info if sa else None},
    })
    ls = LandmarkSet(names, np.array([photo[n] for n in names]).reshape(-1, 2),
                     np.array([scan[n] for n in names]).reshape(-1, 3), src, mode, pa, sa, auto_json)
    if problems and len(op_names) >= min_shared:
        # the operator's landmarks suffice on their own: use them, say why the rest is not automatic
        return operator_only([Problem(p.customer, p.file, p.message + f" The {len(op_names)} landmarks of "
                                      "landmarks.json are used alone.", p.fix, p.code, "warning") for p in problems],
                             auto_json, pa, sa)
    if problems:
        err = InputError(problems)
        err.landmark_set = ls  # the caller still writes landmarks.auto.json: it shows why
        raise err
    return ls
