"""Automatic landmarks on the photo and on the scan (issue 13, ``docs/landmarks.md``): the
contract and the public names.

``landmarks.json`` is optional: :func:`landmark_set` merges the operator's names with the
automatic ones (operator names win, per side and per name); :func:`place_automatically` gives
both halves for the annotation page.  The work is done by, in the order data flows:

:mod:`wrinkleproc.photolandmarks`
    the photo: MediaPipe's 468 points, five crops averaged (:func:`detect_photo`);
:mod:`wrinkleproc.scanlandmarks`
    the scan: rendered views, the points carried onto the surface, the views' consensus
    (:func:`detect_scan`), refined by :mod:`wrinkleproc.scanrefine`;
:mod:`wrinkleproc.densealign`
    both sides automatic: alignment from the dense correspondences (:func:`align_automatic`)
    and the photo's named points from the scan's (:func:`photo_from_scan`).

Their public names are importable from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from wrinkleproc.config import section
from wrinkleproc.densealign import (  # noqa: F401  (public names)
    FACE_OVAL,
    align_automatic,
    dense_pairs,
    photo_from_scan,
    synthesis_pairs,
)
from wrinkleproc.embree import intersector
from wrinkleproc.errors import InputError, Problem
from wrinkleproc.facemesh import ModelUnavailable, shared
from wrinkleproc.photolandmarks import (  # noqa: F401  (public names)
    PHOTO_INDEX,
    AutoLandmarks,
    auto_config,
    detect_photo,
    face_points,
    plain,
)
from wrinkleproc.scanlandmarks import (  # noqa: F401  (public names)
    _consensus,
    back_project,
    detect_scan,
    face_frame,
    find_front,
)
from wrinkleproc.scanrefine import refine_scan_points  # noqa: F401  (public name)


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
