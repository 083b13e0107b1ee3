"""``suggest_strokes``: the passes in order, from a photo and its face outline to strokes.

regions (face points) -> skin and hairline -> valley filter -> candidate lines per region
-> hair / texture cues -> one line per groove -> parameters -> strokes.json wrinkles.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from skimage.color import rgb2lab

from wrinkleproc.config import section
from wrinkleproc.suggest.candidates import Candidate, noise_floor, trace_region
from wrinkleproc.suggest.cues import measure, reject
from wrinkleproc.suggest.face import FaceOutline, as_outline
from wrinkleproc.suggest.lines import resample
from wrinkleproc.suggest.merge import beside_rejected, merge_parallel, suppress_duplicates
from wrinkleproc.suggest.params import best_sigma, estimate
from wrinkleproc.suggest.profile import fit_cross_profile
from wrinkleproc.suggest.regions import Region, face_regions, prior_weight, region_masks
from wrinkleproc.suggest.skin import skin_mask
from wrinkleproc.suggest.valley import to_gray, valley_response


@dataclass
class SuggestResult:
    """wrinkles : list of strokes.json wrinkle dicts (+ confidence, source, region, label)
    regions : the regions used; mm_per_px : scale used; notes : what was skipped and why;
    seconds : wall time; stats : per-region noise floors and what the cues dropped."""

    wrinkles: list[dict]
    regions: list[Region]
    mm_per_px: float
    eye_distance_mm: float
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    stats: dict = field(default_factory=dict)
    candidates: list = field(default_factory=list, repr=False)  # every traced line (crop px) with its fate
    offset: tuple = (0.0, 0.0)  # photo px of the crop's origin (in the searched image)
    work_scale: float = 1.0  # searched image px per photo px (< 1: the photo was shrunk, ``max_px_per_mm``)

    def strokes_json(self) -> dict:
        """The strokes.suggested.json document (strokes.json format)."""
        return {"wrinkles": [dict(w) for w in self.wrinkles]}

    def to_json(self) -> dict:
        return {"wrinkles": self.wrinkles, "regions": [r.to_json() for r in self.regions],
                "mm_per_px": self.mm_per_px, "eye_distance_mm": self.eye_distance_mm, "notes": self.notes,
                "seconds": round(self.seconds, 3), "stats": self.stats}


def suggest_config(config: dict | None) -> dict:
    """The ``suggest`` section (defaults from config/config.yaml); ``config`` is the whole
    configuration or only its suggest section."""
    if isinstance(config, dict) and "suggest" not in config and any(k in config for k in ("widths_mm", "regions",
                                                                                          "high", "method")):
        config = {"suggest": config}
    return section(config, "suggest")


def _crop_box(regions: list[Region], shape: tuple[int, int], margin: int) -> tuple[int, int, int, int]:
    h, w = shape
    allp = np.vstack([r.polygon for r in regions])
    x0 = int(max(0, math.floor(allp[:, 0].min()) - margin))
    x1 = int(min(w, math.ceil(allp[:, 0].max()) + margin + 1))
    y0 = int(max(0, math.floor(allp[:, 1].min()) - margin))
    y1 = int(min(h, math.ceil(allp[:, 1].max()) + margin + 1))
    return x0, x1, y0, y1


def to_wrinkle(c: Candidate, region: Region, n: int, off: np.ndarray, shape: tuple[int, int], mm_per_px: float,
               rc: dict, step_px: float) -> dict:
    """One strokes.json wrinkle from a candidate (crop px + ``off`` = photo px)."""
    h, w = shape
    est = c.estimate
    pts = resample(c.centre, step_px) + off
    pts[:, 0] = np.clip(pts[:, 0], 0, w)
    pts[:, 1] = np.clip(pts[:, 1], 0, h)
    bulge = rc.get("bulge", "both")
    if bulge == "lateral":
        # side of the lateral direction seen walking from the first to the last point
        d = pts[-1] - pts[0]
        right = np.array([-d[1], d[0]])  # viewer's right of the walking direction (y down)
        bulge = "right" if right @ region.lateral > 0 else "left"
    side_name = {"r": "subject's right", "l": "subject's left"}.get(region.side, "")
    return {
        "id": f"s-{region.key}-{n}",
        "points": np.round(pts, 1).tolist(),
        "depth_mm": round(float(np.clip(est.depth_mm, 0.05, 3.0)), 3),
        "width_mm": round(float(np.clip(est.width_mm, 0.3, 8.0)), 3),
        "alpha": float(rc.get("alpha", 0.5)),
        "A": float(est.A), "B": float(est.B),
        "bulge": bulge,
        "profile": "paper",
        "label": f"suggested {region.name}" + (f" ({side_name})" if side_name else "")
                 + f", {c.length_px * mm_per_px:.0f} mm, fit rms {est.rms:.2f}",
        "region": region.name,
        "confidence": round(est.confidence, 3),
        "source": "suggest",
    }


def suggest_strokes(photo_rgb: np.ndarray, landmarks_photo, *, config: dict | None = None,
                    eye_distance_mm: float | None = None) -> SuggestResult:
    """Suggest wrinkle strokes on a photo.

    photo_rgb : (h, w, 3) uint8; landmarks_photo : name -> [x, y] photo px (the ``photo``
    half of landmarks.json) or a :class:`~wrinkleproc.suggest.face.FaceOutline` (e.g. from
    the face mesh); config : the configuration (its ``suggest`` section is used) or the
    section itself; eye_distance_mm : the subject's outer eye corner distance (from the
    scan) to convert px to mm, else ``suggest.eye_distance_mm``.
    A photo with more than ``suggest.max_px_per_mm`` pixels per mm of face is searched shrunk
    to that (area averaging); the strokes and regions come back in the photo's pixels.
    Raises ValueError when the landmarks cannot define the face frame.
    """
    t0 = time.perf_counter()
    cfg = suggest_config(config)
    img = np.asarray(photo_rgb)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError("photo_rgb must be (h, w, 3)")
    h, w = img.shape[:2]
    outline: FaceOutline = as_outline(landmarks_photo)
    eye_mm = float(eye_distance_mm or cfg["eye_distance_mm"])
    # the filters' cost grows with the cube of the face's pixels per mm (area x scale): a 48 MP
    # phone portrait of alice (24 px/mm) took 118 s and 4.9 GB; its narrowest filter width (0.6 mm)
    # is resolved from 3.9 px/mm, and the real-head benchmark finds as well at 6 as at 4 px/mm
    e = outline.frame().e
    f = float(cfg["max_px_per_mm"]) * eye_mm / e
    if f >= 1.0:
        return _suggest(img, outline, cfg, eye_mm, t0)
    nw, nh = max(1, int(round(w * f))), max(1, int(round(h * f)))
    k = np.array([nw / w, nh / h])
    small = cv2.resize(np.ascontiguousarray(img[..., :3]), (nw, nh), interpolation=cv2.INTER_AREA)
    res = _suggest(small, outline.scaled(k), cfg, eye_mm, t0)
    back = 1.0 / k
    for wr in res.wrinkles:
        pts = (np.asarray(wr["points"], float) + 0.5) * back - 0.5
        wr["points"] = np.round(np.clip(pts, 0, [w, h]), 1).tolist()
    res.regions = [r.scaled(back) for r in res.regions]
    res.mm_per_px = eye_mm / e  # of the photo's pixels, as the strokes now are
    res.notes.append(f"searched at {float(cfg['max_px_per_mm']):g} px per mm of face (the photo has "
                     f"{float(cfg['max_px_per_mm']) / f:.1f}): finer pixels resolve no narrower wrinkle.")
    res.work_scale = float(k.mean())
    res.seconds = time.perf_counter() - t0
    return res


def _suggest(img: np.ndarray, outline: FaceOutline, cfg: dict, eye_mm: float, t0: float) -> SuggestResult:
    """:func:`suggest_strokes` on the photo as it is searched (pixels are this image's)."""
    h, w = img.shape[:2]
    e = outline.frame().e
    mm_per_px = eye_mm / e
    px_per_mm = 1.0 / mm_per_px
    regions = face_regions(outline)
    notes = []
    have = {r.key for r in regions}
    for side in ("r", "l"):
        if f"nasolabial-{side}" not in have:
            notes.append(f"nasolabial-{side}: skipped (needs alare_{side} and cheilion_{side}).")
    sig = [max(0.7, float(wd) * px_per_mm * float(cfg["sigma_per_width"])) for wd in cfg["widths_mm"]]
    x0, x1, y0, y1 = _crop_box(regions, (h, w), int(math.ceil(4 * max(sig) + 3)))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return SuggestResult([], regions, mm_per_px, eye_mm, notes + ["the face regions lie outside the photo."],
                             time.perf_counter() - t0)
    off = np.array([x0, y0], float)
    crop = img[y0:y1, x0:x1]
    maps = valley_response(to_gray(crop), sig, beta=float(cfg["beta"]),
                           flatten_px=float(cfg["flatten_mm"]) * px_per_mm, method=str(cfg["method"]))
    local = [r.shifted(off) for r in regions]
    lab = region_masks(local, maps.R.shape)
    stats: dict = {}
    lab_img = rgb2lab(crop[..., :3])
    skin_ref: dict = {}
    if cfg["skin_mask"]:
        skin, skin_ref = skin_mask(crop, outline.shifted(off), e, chroma_tol=float(cfg["skin_chroma_tol"]),
                                   dark_tol=float(cfg["skin_dark_tol"]), lab=lab_img)
        stats["skin_reference_lab"] = skin_ref
        masked = [i for i, r in enumerate(regions) if r.name in set(cfg["skin_mask_regions"])]
        lab = np.where(np.isin(lab, masked) & ~skin, -1, lab).astype(np.int16)
    # the narrowest width the filter resolves at this scale (its smallest sigma is 0.7 px)
    stats["resolved_width_mm"] = round(max(min(float(wd) for wd in cfg["widths_mm"]),
                                           0.7 / float(cfg["sigma_per_width"]) * mm_per_px), 2)
    if px_per_mm < 2.0:
        notes.append(f"the face is small in the photo ({px_per_mm:.2f} px per mm): wrinkles narrower than "
                     f"{0.7 / float(cfg['sigma_per_width']) * mm_per_px:.1f} mm are not resolved and "
                     "widths are upper bounds.")
    ys, xs = np.mgrid[0:maps.R.shape[0], 0:maps.R.shape[1]].astype(float)
    wrinkles: list[dict] = []
    all_cands: list[Candidate] = []
    dropped: dict[str, int] = {}
    has_colour = bool(np.ptp(lab_img[..., 1]) > 2.0 or np.ptp(lab_img[..., 2]) > 2.0)
    restricted: dict[float, object] = {}  # the maps over a region's own scales (both eyes share them)
    for ri, (r, rl) in enumerate(zip(regions, local)):
        rc = cfg["regions"].get(r.name, {})
        inside = lab == ri
        if inside.sum() < 20:
            notes.append(f"{r.key}: region lies outside the photo.")
            continue
        # the region's own widths: narrow lines (crow's feet) are not searched at the
        # scales of broad shading, which would also raise the region's noise floor
        m = maps
        if rc.get("max_width_mm"):
            top = float(rc["max_width_mm"]) * px_per_mm * float(cfg["sigma_per_width"])
            m = restricted[top] if top in restricted else restricted.setdefault(top, maps.upto(top))
        Rr = np.where(inside, m.R * prior_weight(rl, xs, ys, m.theta, float(rc.get("tol_deg", 30.0))), 0.0)
        noise = noise_floor(m.R, inside, cfg)
        stats[r.key] = noise.to_json()
        cands = trace_region(Rr, inside, rl, noise, px_per_mm=px_per_mm, rc=rc, cfg=cfg)
        min_len = float(rc.get("min_length_mm", 8.0)) * px_per_mm
        done, rejected = [], []
        for c in cands:
            sigma_px = best_sigma(m, c.line)
            prof = fit_cross_profile(m.rel, c.line, float(cfg["width_per_sigma"]) * sigma_px)
            est = estimate(m, c.line, mm_per_px=mm_per_px, length_px=c.length_px, min_len_px=min_len,
                           orient=c.orient, noise_median=noise.median, high=noise.high, cfg=cfg,
                           furrow=prof.quality)
            centre = prof.centre(c.line) if cfg["center_pairs"] else c.line
            cue = measure(centre, prof, m.R, m.theta, m.rel, est.width_px, px_per_mm,
                          lab_img if has_colour else None, skin_ref, float(cfg["skin_chroma_tol"]))
            why = reject(cue, {**cfg["cues"], **rc.get("cues", {})})
            c = replace(c, centre=centre, estimate=est, profile=prof, cues=cue, fate=f"cue:{why}" if why else "")
            all_cands.append(c)
            if why:
                dropped[why] = dropped.get(why, 0) + 1
                rejected.append(c)
            else:
                done.append(c)
        # one groove, one line: traces of its two walls (flat light) or of a wall and a
        # shoulder (side light) now run on its centre
        merged = merge_parallel(done, widths=float(cfg["merge_widths"]), max_angle_deg=float(cfg["parallel_deg"]))
        kept = suppress_duplicates(merged, float(cfg["duplicate_widths"]), float(cfg["parallel_deg"]))
        # a fragment along a rejected lock or headdress edge is part of it
        beside = []
        if rc.get("beside_widths"):
            # only structures the texture cues rejected (a lock, a crown's rim); a furrow
            # dropped by a marginal step or fit must not take its own pieces with it
            textured = [c for c in rejected if c.fate[4:] in set(rc.get("beside_cues", ()))]
            kept, beside = beside_rejected(kept, textured, float(rc["beside_widths"]), float(cfg["parallel_deg"]))
        for c in done:  # a line that took over another's ends is a new record with the same ``line``
            c.fate = "kept" if any(c.line is k.line for k in kept) else \
                "merged" if not any(c.line is g.line for g in merged) else "duplicate"
            for b, by in beside:
                if c.line is b.line:
                    c.fate = f"beside:{by.fate[4:]}"
                    dropped["beside"] = dropped.get("beside", 0) + 1
        for n, c in enumerate(kept, start=1):
            wrinkles.append(to_wrinkle(c, r, n, off, (h, w), mm_per_px, rc, float(cfg["step_px"])))
    wrinkles.sort(key=lambda d: (-d["confidence"]))
    stats.setdefault("skin_reference_lab", {})
    stats["dropped_by_cue"] = dropped
    return SuggestResult(wrinkles, regions, mm_per_px, eye_mm, notes, time.perf_counter() - t0, stats, all_cands,
                         (float(x0), float(y0)))
