"""Skin and hair on the photo (pass 1b): the cheeks' colour and where the forehead stops.

:func:`skin_mask` keeps pixels coloured like the cheeks (CIE Lab).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_closing, binary_opening, gaussian_filter
from skimage.color import rgb2lab

from wrinkleproc.suggest.face import FaceOutline


def cheek_discs(outline: FaceOutline, shape: tuple[int, int], e: float) -> np.ndarray:
    """(h, w) bool: discs (radius 0.06 e) halfway between each outer eye corner and nose
    wing (the outline in the image's pixel frame): plain skin to take references from."""
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w]
    sel = np.zeros((h, w), bool)
    for side in ("r", "l"):
        ex, al = outline.get(f"exocanthion_{side}"), outline.get(f"alare_{side}")
        if ex is None or al is None:
            continue
        c = 0.5 * (ex + al)
        sel |= (xs - c[0]) ** 2 + (ys - c[1]) ** 2 <= (0.06 * e) ** 2
    return sel


def skin_mask(photo_rgb: np.ndarray, outline: FaceOutline, e: float, *, chroma_tol: float = 14.0,
              dark_tol: float = 22.0, lab: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """(h, w) bool: pixels whose colour is like the cheeks' (CIE Lab).

    The skin reference is the median Lab colour of :func:`cheek_discs` (outline in the
    image's pixel frame).  A pixel is skin when its a*b* distance to the reference is
    below ``chroma_tol`` and it is not darker than the reference L* by more than
    ``dark_tol`` (hair, brows, background), both on colours smoothed over 0.01 e (~1 mm).
    Applied where hair meets skin (``suggest.skin_mask_regions``, the forehead): eye
    sockets and folds are too shaded for a lightness test.  Returns (mask, {"L", "a", "b"}
    reference); an all-True mask when no cheek can be sampled.  ``lab``: the photo already
    converted to CIE Lab.
    """
    h, w = photo_rgb.shape[:2]
    lab = rgb2lab(photo_rgb[..., :3]) if lab is None else lab
    sel = cheek_discs(outline, (h, w), e)
    if sel.sum() < 5:
        return np.ones((h, w), bool), {}
    ref = np.median(lab[sel], axis=0)
    # colours and lightness over ~1 mm (lighter noise; hair regions are much larger)
    sm = [gaussian_filter(lab[..., i], 0.01 * e, mode="nearest") for i in range(3)]
    chroma = np.hypot(sm[1] - ref[1], sm[2] - ref[2])
    mask = (chroma < chroma_tol) & (sm[0] > ref[0] - dark_tol)
    mask = binary_closing(binary_opening(mask, iterations=1), iterations=2)
    return mask, {"L": float(ref[0]), "a": float(ref[1]), "b": float(ref[2])}
