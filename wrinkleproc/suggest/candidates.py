"""Candidate lines of one region (pass 3): threshold, skeleton, link, track, filter.

:func:`trace_region` turns the region's prior-weighted response into candidate lines:
a hysteresis threshold (noise-adaptive: raised to the region's median + k robust sigma),
``skeletonize``, skeleton pieces split at junctions and at corners and traced, collinear
pieces linked across small gaps, each end tracked along the valley while the response holds
and the direction does not turn a corner (faded ends matter for A and B), cut again at any
corner, and lines that are short, crooked or off the prior dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from skimage.filters import apply_hysteresis_threshold
from skimage.morphology import skeletonize

from wrinkleproc.suggest.lines import (
    length,
    link_paths,
    resample,
    sample,
    skeleton_paths,
    smooth,
    split_corners,
    track_end,
)
from wrinkleproc.suggest.params import Estimate
from wrinkleproc.suggest.profile import CrossProfile
from wrinkleproc.suggest.regions import Region, prior_weight


@dataclass(frozen=True)
class Noise:
    """A region's response statistics: median, robust sigma, the thresholds used."""

    median: float
    sigma: float
    high: float
    low: float

    def to_json(self) -> dict:
        return {"noise_median": self.median, "noise_sigma": self.sigma, "high": self.high, "low": self.low}


@dataclass
class Candidate:
    """One traced line of a region (crop px).

    line : (k, 2) the dark line, ~1 px apart, in drawing order (see the region's ``walk``);
    centre : (k, 2) the line reported (the groove's centre, :mod:`~wrinkleproc.suggest.merge`);
    length_px : arc length; orient : mean agreement with the orientation prior (0..1);
    estimate : the parameters (:mod:`~wrinkleproc.suggest.params`), set after tracing;
    profile : the cross-profile fit (:mod:`~wrinkleproc.suggest.profile`);
    cues : the hair / texture cue values (:mod:`~wrinkleproc.suggest.cues`);
    merged : how many other traces of the same groove were merged into this one;
    fate : what became of it: "kept", "merged", "duplicate" or "cue:<name>" (rejected).
    """

    region: Region
    line: np.ndarray
    centre: np.ndarray
    length_px: float
    orient: float
    estimate: Estimate | None = None
    profile: CrossProfile | None = None
    cues: dict = field(default_factory=dict)
    merged: int = 0
    fate: str = ""


def noise_floor(R: np.ndarray, inside: np.ndarray, cfg: dict) -> Noise:
    """Thresholds for a region: ``high``/``low`` raised to median + k x 1.4826 MAD."""
    vals = R[inside]
    med = float(np.median(vals))
    mad = 1.4826 * float(np.median(np.abs(vals - med)))
    hi = max(float(cfg["high"]), med + float(cfg["noise_k_high"]) * mad)
    lo = min(hi, max(float(cfg["low"]), med + float(cfg["noise_k_low"]) * mad))
    return Noise(med, mad, hi, lo)


def orient_line(region: Region, p: np.ndarray) -> np.ndarray:
    """``p`` in the region's drawing order: radial lines walk away from the centre, the
    others along ``walk``."""
    if region.kind == "radial":
        if np.linalg.norm(p[0] - region.center) > np.linalg.norm(p[-1] - region.center):
            return p[::-1]
        return p
    return p[::-1] if (p[-1] - p[0]) @ region.walk < 0 else p


def line_orientation(region: Region, p: np.ndarray, tol_deg: float) -> float:
    """Mean prior weight of the segments of ``p``."""
    seg = np.diff(p, axis=0)
    ang = np.arctan2(seg[:, 1], seg[:, 0])
    mid = 0.5 * (p[1:] + p[:-1])
    return float(np.mean(prior_weight(region, mid[:, 0], mid[:, 1], ang, tol_deg)))


def trace_region(Rr: np.ndarray, inside: np.ndarray, region: Region, noise: Noise, *, px_per_mm: float,
                 rc: dict, cfg: dict) -> list[Candidate]:
    """Candidate lines in one region (``region`` in crop px).

    Rr : (h, w) the response times the prior, zero outside the region; inside : (h, w)
    bool region mask; rc : the region's config (``tol_deg``, ``min_length_mm``, ``min_orient``:
    the least mean agreement with the orientation prior, default 0.35; ``corner_deg``: the
    region's own corner angle, default ``suggest.corner_deg``).
    """
    mask = apply_hysteresis_threshold(Rr, noise.low, noise.high)
    if not mask.any():
        return []
    corner_px = float(cfg["corner_mm"]) * px_per_mm
    corner_deg = float(rc.get("corner_deg", cfg["corner_deg"]))
    paths = [p[:, ::-1].astype(float) for p in skeleton_paths(skeletonize(mask))]  # (row, col) -> (x, y)
    # two lines meeting at an angle are one skeleton piece with a corner: cut it there
    paths = [q for p in paths if length(p) >= 3.0
             for q in split_corners(smooth(resample(p, 1.0), 2), corner_px, corner_deg)]
    paths = [p for p in paths if length(p) >= 3.0]
    paths = link_paths(paths, float(cfg["gap_mm"]) * px_per_mm, float(cfg["link_angle_deg"]))
    min_len = float(rc.get("min_length_mm", 8.0)) * px_per_mm
    tol = float(rc.get("tol_deg", 30.0))
    out = []
    for p0 in paths:
        if length(p0) < 0.5 * min_len:
            continue
        p0 = smooth(resample(p0, 1.0), 2)
        core = sample(Rr, p0)
        floor = max(noise.low * 0.5, float(cfg["track_low"]) * float(np.median(core)))
        for at_end in (True, False):
            p0 = track_end(Rr, p0, at_end, floor, max_px=0.6 * length(p0) + 10, allowed=inside,
                           max_turn_deg=float(cfg["track_turn_deg"]))
        for p in split_corners(smooth(resample(p0, 1.0), 3), corner_px, corner_deg):
            L = length(p)
            if L < min_len:
                continue
            chord = float(np.linalg.norm(p[-1] - p[0]))
            if L / max(chord, 1e-9) > float(cfg["max_tortuosity"]):
                continue
            orient = line_orientation(region, p, tol)
            if orient < float(rc.get("min_orient", 0.35)):
                continue
            p = orient_line(region, p)
            out.append(Candidate(region, p, p, L, orient))
    return out
