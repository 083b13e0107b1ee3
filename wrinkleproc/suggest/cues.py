"""Hair and skin texture are not wrinkles (pass 6): cues measured on each candidate line.

A furrow is one long, smooth valley with plain skin on both sides.  Hair (strands, curls,
a fringe, brows, a beard) and skin texture (pores, fine lines, scan noise) give lines
too, but not like that.  Each cue is a number per line; :func:`reject` says which cue,
if any, rules a line out (``suggest.cues`` in the configuration):

* ``bend`` — curvature of the line: total turning of its direction, degrees per 10 mm,
  measured on the line smoothed over 2 mm (pixel steps do not count).  Forehead lines
  and folds bow gently; the edges of curls and locks turn.
* ``clutter`` — the valley response around the line (a band 1-3 groove widths to each
  side), relative to the line's own contrast: a furrow lies in plain skin, hair lies
  among other lines.
* ``coherence`` — how aligned that surrounding response is (1: all parallel, 0: every
  direction): strands are parallel but dense, curls go every way; used with clutter.
* ``periodic`` — how many other dark lines of at least half the line's response run
  parallel to it within four widths (on the cross-profile): strands and skin texture
  repeat at a short spacing, wrinkles do not.
* ``colour`` — the fraction of the line's flanks whose colour is off the cheeks' (a*b*
  distance, CIE Lab): hair, brows and beard are not skin-coloured.  Inert on a grey image.
* ``step`` — the difference between the two flanks (2-4 widths to each side) of the
  relative contrast, over the line's own depth below them: a furrow has the same skin on
  both sides; the edge of a headdress, a hairline or a shadow's border is a step with a
  dark seam along it.
* ``furrow`` — the cross-profile fit's quality (:mod:`~wrinkleproc.suggest.profile`):
  one furrow across the line, or not (it also weighs the confidence).
* ``aspect`` — the line's length over its groove width: a furrow is a long valley; a
  short broad dark line is a dent, the shadow of a curl or the foot of an edge.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import map_coordinates

from wrinkleproc.suggest.lines import length, resample
from wrinkleproc.suggest.profile import CrossProfile, normals_of

CUES = ("bend", "clutter", "periodic", "colour", "step", "furrow", "aspect")


def bend(p: np.ndarray, px_per_mm: float) -> float:
    """Total absolute turning of ``p`` (degrees per 10 mm), on the line resampled every
    2 mm (so pixel zig-zags do not count); an arc of radius r mm gives 573 / r."""
    q = resample(p, 2.0 * px_per_mm)
    if len(q) < 3:
        return 0.0
    seg = np.diff(q, axis=0)
    ang = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs((np.diff(ang) + np.pi) % (2 * np.pi) - np.pi).sum()
    sl = np.linalg.norm(seg, axis=1)
    L = float(sl.sum() - 0.5 * (sl[0] + sl[-1])) / px_per_mm  # between the first and last segments' midpoints
    return float(np.degrees(turn) / max(L, 1e-9) * 10.0)


def _across(img: np.ndarray, p: np.ndarray, nrm: np.ndarray, offs: np.ndarray) -> np.ndarray:
    pts = p[:, None, :] + offs[None, :, None] * nrm[:, None, :]
    return map_coordinates(img, [pts[..., 1].ravel(), pts[..., 0].ravel()], order=1,
                           mode="nearest").reshape(len(p), len(offs))


def neighbourhood(R: np.ndarray, theta: np.ndarray, p: np.ndarray, width_px: float) -> tuple[float, float, float]:
    """(clutter, coherence, periodic) of the valley response around ``p`` (see the module doc).

    R, theta : the filter's response and line direction (no prior); width_px : the groove width."""
    W = max(float(width_px), 2.0)
    nrm = normals_of(p)
    own = float(np.median(map_coordinates(R, [p[:, 1], p[:, 0]], order=1, mode="nearest")))
    offs = np.concatenate([-np.arange(1.0 * W, 3.0 * W + 1e-9, 0.5), np.arange(1.0 * W, 3.0 * W + 1e-9, 0.5)])
    r = _across(R, p, nrm, offs)
    th = _across(np.cos(2 * theta), p, nrm, offs), _across(np.sin(2 * theta), p, nrm, offs)
    clutter = float(np.mean(r)) / max(own, 1e-9)
    tot = float(r.sum())
    # alignment of the surrounding response (doubled angles: lines have no sign)
    coherence = float(math.hypot((r * th[0]).sum(), (r * th[1]).sum()) / tot) if tot > 0 else 1.0
    # parallel dark lines: local maxima of the mean cross-profile beyond one width
    x = np.arange(-4.0 * W, 4.0 * W + 1e-9, 0.5)
    prof = _across(R, p, nrm, x).mean(axis=0)
    peak = max(float(prof[np.abs(x) <= 0.5 * W].max()), 1e-9)
    inner = (prof[1:-1] > prof[:-2]) & (prof[1:-1] >= prof[2:]) & (np.abs(x[1:-1]) > W) & \
        (prof[1:-1] >= 0.5 * peak)
    return clutter, coherence, float(inner.sum())


def colour_off(lab: np.ndarray | None, ref: dict, p: np.ndarray, width_px: float, chroma_tol: float) -> float:
    """Fraction of the flanks of ``p`` (1-2 widths to each side) whose a*b* lie more than
    ``chroma_tol`` from the skin reference; 0 without colour (``lab`` None or no ref)."""
    if lab is None or not ref:
        return 0.0
    W = max(float(width_px), 2.0)
    nrm = normals_of(p)
    offs = np.array([-2.0, -1.5, -1.0, 1.0, 1.5, 2.0]) * W
    a = _across(lab[..., 1], p, nrm, offs)
    b = _across(lab[..., 2], p, nrm, offs)
    return float(np.mean(np.hypot(a - ref["a"], b - ref["b"]) > chroma_tol))


def step(rel: np.ndarray, p: np.ndarray, width_px: float) -> float:
    """|left flank - right flank| / (mean flank - the line's floor), relative contrast; the
    flanks are 2-4 widths to each side of ``p`` (medians along the line)."""
    W = max(float(width_px), 2.0)
    nrm = normals_of(p)
    offs = np.arange(2.0 * W, 4.0 * W + 1e-9, 0.5)
    left = float(np.median(_across(rel, p, nrm, offs)))
    right = float(np.median(_across(rel, p, nrm, -offs)))
    floor = float(np.median(_across(rel, p, nrm, np.array([-0.25 * W, 0.0, 0.25 * W])).min(axis=1)))
    depth = 0.5 * (left + right) - floor
    return float(abs(left - right) / max(depth, 1e-4))


def measure(p: np.ndarray, prof: CrossProfile, R: np.ndarray, theta: np.ndarray, rel: np.ndarray, width_px: float,
            px_per_mm: float, lab: np.ndarray | None, skin_ref: dict, chroma_tol: float) -> dict:
    """Every cue of one line (crop px) as a dict (``rel``: the relative-contrast image)."""
    clutter, coherence, periodic = neighbourhood(R, theta, p, width_px)
    return {"bend": round(bend(p, px_per_mm), 2), "clutter": round(clutter, 3), "coherence": round(coherence, 3),
            "periodic": periodic, "colour": round(colour_off(lab, skin_ref, p, width_px, chroma_tol), 3),
            "step": round(step(rel, p, width_px), 3), "furrow": round(prof.quality, 3),
            "aspect": round(length(p) / max(float(width_px), 1e-9), 2)}


def reject(cues: dict, limits: dict) -> str | None:
    """The first cue that rules the line out (``limits``: the ``suggest.cues`` section, or a
    region's override; a limit of None turns its cue off), or None."""
    def over(key: str, value: float, above: bool = True) -> bool:
        lim = limits.get(key)
        return lim is not None and (value > float(lim) if above else value < float(lim))

    if over("max_bend_deg_per_10mm", cues["bend"]):
        return "bend"
    if over("max_clutter", cues["clutter"]) and (limits.get("min_coherence") is None
                                                 or cues["coherence"] < float(limits["min_coherence"])):
        return "clutter"
    if limits.get("max_parallel") is not None and cues["periodic"] >= float(limits["max_parallel"]):
        return "periodic"
    if over("max_colour_off", cues["colour"]):
        return "colour"
    if over("max_step", cues["step"]):
        return "step"
    if over("min_furrow", cues["furrow"], above=False):
        return "furrow"
    if over("min_aspect", cues.get("aspect", math.inf), above=False):
        return "aspect"
    return None
