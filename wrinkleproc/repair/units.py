"""Is the scan's size a head's in the given units (``wrinkleproc repair --units``)?"""

from __future__ import annotations

import numpy as np

from wrinkleproc.errors import Problem
from wrinkleproc.folder import UNITS_MM  # the one home of the scan units
from wrinkleproc.meshops import unique_ints


#: a head (or a face) is this tall, in mm; the size check allows 0.8x-1.2x of it
HEAD_SIZE_MM = (150.0, 300.0)




def robust_extent(p: np.ndarray) -> float:
    """Largest extent of the central part of a point set (median ± twice the largest
    interquartile range, clipped to the points): the body, without stray far points."""
    q1, med, q3 = np.quantile(p, [0.25, 0.5, 0.75], axis=0)
    half = 2.0 * float((q3 - q1).max())
    lo = np.maximum(med - half, p.min(axis=0))
    hi = np.minimum(med + half, p.max(axis=0))
    return float((hi - lo).max())


def size_problem(vertices: np.ndarray, faces: np.ndarray, units: str | None, *, customer: str = "",
                 file: str = "scan") -> Problem | None:
    """Is the scan's size plausible for a head in the given units (None: assumed mm)?

    A head is 150–300 mm tall (largest extent of the body, stray far points left out;
    0.8–1.2× allowed).  Returns None when plausible; an error Problem when no units were
    given and other units make it plausible (the fix names them: a 0.2 m face read as mm
    is 0.2 mm); otherwise a warning Problem (given units, or no units fit: not a head)."""
    v = np.asarray(vertices, dtype=np.float64)[unique_ints(faces)]
    if len(v) < 3 or not np.isfinite(v).all():
        return None
    k = UNITS_MM[units or "mm"]
    ext = robust_extent(v)
    lo, hi = HEAD_SIZE_MM
    if 0.8 * lo <= ext * k <= 1.2 * hi:
        return None
    fits = [u for u, f in UNITS_MM.items() if 0.8 * lo <= ext * f <= 1.2 * hi]
    what = (f"the scan is {ext:.3g} units across: in {units or 'mm'} that is {ext * k:.4g} mm, not the "
            f"{lo:.0f}-{hi:.0f} mm of a head")
    if units is None and fits:
        return Problem(customer, file, what + f"; it is most likely in {fits[0]}.",
                       f"give the units: `--units {fits[0]}` (in a customer folder: `scan_units: {fits[0]}` in order.yaml).",
                       "implausible-scale")
    return Problem(customer, file, what + ".", "check the scan's units (`--units mm|cm|m`); repaired as given.",
                   "implausible-scale", severity="warning")
