"""One groove, one suggestion (pass 6): duplicates and the groove's centre.

Under a directional light a furrow shows a shadowed wall and a lit wall; under a flat
(frontal) light both walls are dark and the floor between them is not, so the filter can
trace one groove twice.  These passes keep one line per groove, on its centre.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter
from scipy.spatial import cKDTree

from wrinkleproc.suggest.candidates import Candidate
from wrinkleproc.suggest.lines import sample


def suppress_duplicates(cands: list[Candidate], widths: float) -> list[Candidate]:
    """Drop lines lying along a more confident one.

    A line is dropped when over half of its points are within ``max(3, widths * 3 * sigma)``
    px of a kept line (sigma: the larger best scale of the two).  Returns the kept
    candidates, most confident first.
    """
    kept: list[Candidate] = []
    trees = []
    for c in sorted(cands, key=lambda c: -c.estimate.confidence):
        dup = False
        for k, tree in zip(kept, trees):
            rad = max(3.0, widths * 3.0 * max(c.estimate.sigma_px, k.estimate.sigma_px))
            d, _ = tree.query(c.centre, distance_upper_bound=rad)
            if np.mean(np.isfinite(d)) > 0.5:
                dup = True
                break
        if not dup:
            kept.append(c)
            trees.append(cKDTree(c.centre))
    return kept


def center_on_pair(R: np.ndarray, Rbright: np.ndarray, p: np.ndarray, max_px: float, ratio: float = 0.3,
                   asym: float = 1.5) -> np.ndarray:
    """Move the points of a dark line ``p`` (k, 2 xy, ~1 px apart) halfway towards the
    strongest parallel bright line within ``max_px`` across it.

    Under a directional (raking) light a furrow shows a shadowed wall (dark) next to a lit
    wall (bright); the furrow's centre lies between them.  Where no bright response of at
    least ``ratio`` x the dark response is found, or when the bright responses on both
    sides are alike (within ``asym``: a dark line on flat light, whose filter side lobes are
    symmetric), the point stays.  The shifts are median-
    filtered along the line so the centre line stays smooth.
    """

    if len(p) < 3:
        return p
    t = np.gradient(p, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    nrm = np.column_stack([-t[:, 1], t[:, 0]])
    offs = np.arange(-max_px, max_px + 0.25, 0.5)
    pts = p[:, None, :] + offs[None, :, None] * nrm[:, None, :]  # (k, m, 2)
    vb = sample(Rbright, pts.reshape(-1, 2)).reshape(len(p), len(offs))
    vd = sample(R, p)
    vb = np.where(np.abs(offs)[None, :] >= 1.0, vb, 0.0)
    j = np.argmax(vb, axis=1)
    peak = vb[np.arange(len(p)), j]
    # the other side's peak: a symmetric dark line (no lit wall) has equal side lobes
    other = np.where((np.sign(offs)[None, :] * np.sign(offs[j])[:, None]) < 0, vb, 0.0).max(axis=1)
    ok = (peak >= ratio * vd) & (peak >= asym * other)
    shift = np.where(ok, 0.5 * offs[j], 0.0)
    # a consistent side along the line: the median side wins
    side = np.sign(np.median(shift[ok])) if ok.any() else 0.0
    shift = np.where(np.sign(shift) == side, shift, 0.0)
    shift = median_filter(shift, size=min(len(p) // 2 * 2 - 1, 21), mode="nearest")
    return p + shift[:, None] * nrm

