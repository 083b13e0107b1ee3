"""Automatic landmarks on the photo (issue 13, ``docs/landmarks.md``): MediaPipe Face Mesh
(:mod:`wrinkleproc.facemesh`) gives 468 points; our names are read from :data:`PHOTO_INDEX`.
The face-mesh crop is run five times (the crop the model's own points define, and four crops
shifted / scaled by a few per cent); the mean is the result and the spread of the five runs
is each point's uncertainty (px).  Also the result type both sides share,
:class:`AutoLandmarks`.  Public names are re-exported by :mod:`wrinkleproc.autolandmarks`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from wrinkleproc.config import section
from wrinkleproc.errors import Problem
from wrinkleproc.facemesh import FaceLandmarks, FaceMesh, Roi, roi_from_points, shared
from wrinkleproc.landmarks import RECOMMENDED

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

#: the detector's best boxes the face mesh is run on; the one it finds a face in wins (score x presence)
FACES_TRIED = 3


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





def _jitter_rois(roi: Roi) -> list[Roi]:
    d = 0.04 * roi.side
    c, s = np.cos(roi.angle), np.sin(roi.angle)
    ax, ay = np.array([c, s]), np.array([-s, c])
    return [Roi(roi.center + d * ax, roi.side, roi.angle), Roi(roi.center - d * ay, roi.side, roi.angle),
            Roi(roi.center, roi.side * 0.93, roi.angle), Roi(roi.center, roi.side * 1.07, roi.angle)]


def face_points(fm: FaceMesh, image: np.ndarray, *, roi: Roi | None = None, jitter: bool = True,
                min_score: float = 0.5) -> tuple[FaceLandmarks | None, np.ndarray, np.ndarray, float]:
    """Face mesh with test-time jitter: (first result, mean points (468, 3), spread (468,) px,
    detector score).  Without ``roi``, on the one of the detector's best :data:`FACES_TRIED` boxes
    with the highest score x face-mesh presence.  (None, ..) when no face is found."""
    det_score = 1.0
    if roi is None:
        dets = fm.detect(image, min_score=min_score)
        if not dets:
            return None, np.full((468, 3), np.nan), np.full(468, np.nan), 0.0
        # the detector's best box is not always the face: on a bust photographed from a little
        # above (Demosthenes), its curls scored 0.75 and the face 0.64, and the face mesh found no
        # face in the curls' crop (presence 0.01; 1.00 in the face's): the mesh's presence decides
        found = [(d, fm.landmarks(image, d)) for d in dets[:FACES_TRIED]]
        det, first = max(found, key=lambda t: t[0].score * t[1].presence)
        det_score = det.score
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
    """Our 13 landmarks on an RGB photo (pixels, origin top-left, y down).  When the photo as it
    is gives no trusted face, it is tried turned by 180, 90 and 270 degrees (a photo whose EXIF
    orientation was lost: the face mesh reads a face turned 90 degrees, not one upside down), and
    the first trusted result is carried back to the photo's pixels (``info["turned_deg"]``)."""
    cfg = auto_config(config)
    fm = fm or shared()
    upright = _detect_photo(image, fm, customer, file, cfg)
    if upright.trusted:
        return upright
    for k in (2, 1, 3):
        turned = _detect_photo(np.ascontiguousarray(np.rot90(image, k)), fm, customer, file, cfg)
        if turned.trusted:
            return _turned_back(turned, k, image.shape[1], image.shape[0])
    return upright


def _unturn(xy: np.ndarray, k: int, w: int, h: int) -> np.ndarray:
    """Pixels (..., 2) of ``np.rot90(photo, k)`` -> the photo's own (w x h) pixels."""
    x, y = xy[..., 0], xy[..., 1]
    out = {1: (w - 1 - y, x), 2: (w - 1 - x, h - 1 - y), 3: (y, h - 1 - x)}[k]
    return np.stack(out, axis=-1)


def _turned_back(res: AutoLandmarks, k: int, w: int, h: int) -> AutoLandmarks:
    """A result found on the photo turned by ``k`` x 90 degrees (np.rot90) in the photo's own pixels."""
    roi = dict(res.info["roi"], center=_unturn(np.asarray(res.info["roi"]["center"], float), k, w, h).tolist(),
               angle_deg=float((res.info["roi"]["angle_deg"] + 90.0 * k + 180.0) % 360.0 - 180.0))
    return replace(res, points={n: _unturn(p, k, w, h) for n, p in res.points.items()},
                   dense=_unturn(res.dense, k, w, h), info={**res.info, "roi": roi, "turned_deg": 90 * k})


def _detect_photo(image: np.ndarray, fm: FaceMesh, customer: str, file: str, cfg: dict) -> AutoLandmarks:
    """:func:`detect_photo` on the photo as it is."""
    first, mean, spread, det = face_points(fm, image, min_score=float(cfg["min_face_score"]))
    if first is None:
        return AutoLandmarks("photo", {}, {}, {}, mean[:, :2], spread, 0.0,
                             [_no_face(customer, file, "photo", "photo")])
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
            "roi": {"center": first.roi.center.tolist(), "side": first.roi.side,
                    "angle_deg": float(np.degrees(first.roi.angle))}}
    return AutoLandmarks("photo", pts, unc, conf, mean[:, :2], spread, score, problems, info)
