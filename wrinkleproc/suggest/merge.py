"""One groove, one suggestion (pass 7).

Under a directional light a furrow shows a shadowed wall and a lit wall; under a flat
(frontal) light both walls are dark and the floor between them is not, so the filter can
trace one groove twice (and a shoulder beside it).  Once each line sits on its groove's
centre (:mod:`~wrinkleproc.suggest.profile`), traces of one groove run on top of each
other: they are merged into one line.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial import cKDTree

from wrinkleproc.suggest.candidates import Candidate
from wrinkleproc.suggest.lines import length


def tangents(p: np.ndarray) -> np.ndarray:
    """(k, 2) unit tangents of a polyline (k, 2)."""
    t = np.gradient(p, axis=0) if len(p) > 1 else np.array([[1.0, 0.0]])
    return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)


def parallel(c: np.ndarray, k: np.ndarray, j: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """(len(c),) bool: the tangent of ``c`` at each point is within ``max_angle_deg`` of
    the tangent of ``k`` at its nearest point ``j`` (lines have no sign).  Two traces of
    one groove run side by side; lines that only meet (crow's feet fanning out of the eye
    corner) cross at an angle."""
    return np.abs(np.einsum("ij,ij->i", tangents(c), tangents(k)[j])) >= np.cos(np.radians(max_angle_deg))


def merge_parallel(cands: list[Candidate], *, widths: float = 1.0, min_px: float = 3.0,
                   max_angle_deg: float = 20.0) -> list[Candidate]:
    """One groove, one line: a weaker line whose centre runs within ``widths`` x the groove
    width (the larger of the two, at least ``min_px``) of a stronger one, and parallel to
    it (within ``max_angle_deg``), over more than half its length is the same groove (its
    other wall, its shoulder): it is merged into
    the stronger line, which takes over any part of it reaching beyond its ends.
    Candidates need an estimate (its ``width_px``).  Returns the kept lines, most
    confident first."""
    kept: list[Candidate] = []
    for c in sorted(cands, key=lambda c: -c.estimate.confidence):
        for i, k in enumerate(kept):
            rad = max(min_px, widths * max(c.estimate.width_px, k.estimate.width_px))
            d, j = cKDTree(k.centre).query(c.centre)
            near = (d <= rad) & parallel(c.centre, k.centre, j, max_angle_deg)
            if near.mean() > 0.5:
                kept[i] = _extend(k, c, j, near)
                break
        else:
            kept.append(c)
    return kept


def _extend(k: Candidate, c: Candidate, j: np.ndarray, near: np.ndarray) -> Candidate:
    """``k`` with the points of ``c`` beyond its ends appended (j: index of the nearest
    point of k for each point of c, near: within the merge radius)."""
    last = len(k.centre) - 1
    before = np.flatnonzero(~near & (j == 0))
    after = np.flatnonzero(~near & (j == last))
    # points of c beyond an end of k, in k's drawing order
    head = c.centre[before] if len(before) else np.zeros((0, 2))
    tail = c.centre[after] if len(after) else np.zeros((0, 2))
    if len(head) > 1 and np.linalg.norm(head[0] - k.centre[0]) < np.linalg.norm(head[-1] - k.centre[0]):
        head = head[::-1]
    if len(tail) > 1 and np.linalg.norm(tail[0] - k.centre[-1]) > np.linalg.norm(tail[-1] - k.centre[-1]):
        tail = tail[::-1]
    if not len(head) and not len(tail):
        return k
    centre = np.vstack([head, k.centre, tail])
    return replace(k, centre=centre, length_px=length(centre), merged=k.merged + 1)


def suppress_duplicates(cands: list[Candidate], widths: float, max_angle_deg: float = 20.0) -> list[Candidate]:
    """Drop lines lying along a more confident one: a shoulder of a groove under a
    directional light, a second trace beside it.  A line is dropped when over half of its
    points are within ``max(3, widths * 3 * sigma)`` px of a kept line (sigma: the larger
    best scale of the two) and parallel to it there (within ``max_angle_deg``: lines that
    only converge, as crow's feet at the eye corner, are not duplicates).  Returns the kept
    candidates, most confident first."""
    kept: list[Candidate] = []
    trees = []
    for c in sorted(cands, key=lambda c: -c.estimate.confidence):
        dup = False
        for k, tree in zip(kept, trees):
            rad = max(3.0, widths * 3.0 * max(c.estimate.sigma_px, k.estimate.sigma_px))
            d, j = tree.query(c.centre, distance_upper_bound=rad)
            near = np.isfinite(d) & parallel(c.centre, k.centre, np.minimum(j, len(k.centre) - 1), max_angle_deg)
            if np.mean(near) > 0.5:
                dup = True
                break
        if not dup:
            kept.append(c)
            trees.append(cKDTree(c.centre))
    return kept


def beside_rejected(kept: list[Candidate], rejected: list[Candidate], widths: float,
                    max_angle_deg: float = 20.0) -> tuple[list[Candidate], list[tuple[Candidate, Candidate]]]:
    """Hair and headdress are extended: the cues reject the bulk of a lock or of a crown's
    edge, and a short fragment along its border can pass them on its own.  A line that
    runs beside (within ``widths`` x the wider groove width, at least 3 px, and parallel,
    over more than half its length) a rejected line that is longer and more confident than
    it is part of that structure and is dropped too.  A wrinkle's own shoulder or second
    trace is weaker than the wrinkle, so it never takes the wrinkle down.

    Returns (the kept lines, [(dropped line, the rejected line beside it)])."""
    out, dropped = [], []
    strong = [(r, cKDTree(r.centre)) for r in rejected if r.estimate is not None]
    for c in kept:
        by = None
        for r, tree in strong:
            if r.estimate.confidence <= c.estimate.confidence or r.length_px <= c.length_px:
                continue
            rad = max(3.0, widths * max(c.estimate.width_px, r.estimate.width_px))
            d, j = tree.query(c.centre, distance_upper_bound=rad)
            near = np.isfinite(d) & parallel(c.centre, r.centre, np.minimum(j, len(r.centre) - 1), max_angle_deg)
            if near.mean() > 0.5:
                by = r
                break
        if by is None:
            out.append(c)
        else:
            dropped.append((c, by))
    return out, dropped
