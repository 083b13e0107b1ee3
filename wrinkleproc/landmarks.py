"""Facial landmark names (method.md §7) and helpers to pair photo and scan landmarks.

Names follow anthropometry; the subject's right is ``_r`` (it appears on the viewer's
left of a frontal photo).  ``landmarks.json`` holds::

    {"photo": {"name": [x, y], ...},      # pixels, origin top-left, x right, y down
     "scan":  {"name": [x, y, z], ...}}   # the scan's own coordinates

Only names present in both halves are used for alignment (:func:`pairs`).
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

#: The 13 landmarks the method recommends (paper §2.2.1, method.md §7).
RECOMMENDED: tuple[str, ...] = (
    "exocanthion_r", "exocanthion_l",      # outer eye corners
    "endocanthion_r", "endocanthion_l",    # inner eye corners
    "pronasale",                           # nose tip
    "alare_r", "alare_l",                  # nose wings
    "subnasale",
    "cheilion_r", "cheilion_l",            # mouth corners
    "labrale_superius", "labrale_inferius",
    "pogonion",                            # chin
)

#: Optional landmarks, worth placing for forehead wrinkles.
OPTIONAL: tuple[str, ...] = ("glabella", "nasion")

#: Every landmark name wrinkleproc accepts, in a stable order.
NAMES: tuple[str, ...] = RECOMMENDED + OPTIONAL

#: Left/right counterparts (``_r`` <-> ``_l``); midline landmarks map to themselves.
MIRROR: dict[str, str] = {
    n: (n[:-2] + ("_l" if n.endswith("_r") else "_r")) if n.endswith(("_r", "_l")) else n for n in NAMES
}

#: Outer eye corners: the reference distance for residuals and the units check.
EYE_PAIR: tuple[str, str] = ("exocanthion_r", "exocanthion_l")

#: Multi-PIE 68-point indices (0-based) of the names above, for the ICT head's landmark file.
MULTIPIE68: dict[str, int] = {
    "exocanthion_r": 36, "endocanthion_r": 39, "endocanthion_l": 42, "exocanthion_l": 45,
    "pronasale": 30, "alare_r": 31, "alare_l": 35, "subnasale": 33,
    "cheilion_r": 48, "cheilion_l": 54, "labrale_superius": 51, "labrale_inferius": 57,
    "pogonion": 8, "nasion": 27,
}


def pairs(landmarks_json: Mapping) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Landmarks present in both the photo and the scan half of ``landmarks_json``.

    Returns (names, photo (n, 2) float64 px, scan (n, 3) float64 scan units), in the
    order of :data:`NAMES` (unknown names are ignored).
    """
    photo = landmarks_json.get("photo", {}) or {}
    scan = landmarks_json.get("scan", {}) or {}
    names = [n for n in NAMES if n in photo and n in scan]
    p2 = np.array([photo[n][:2] for n in names], dtype=np.float64).reshape(-1, 2)
    p3 = np.array([scan[n][:3] for n in names], dtype=np.float64).reshape(-1, 3)
    return names, p2, p3


def eye_distance(points: Mapping[str, "np.ndarray | list"]) -> float | None:
    """Distance between the outer eye corners of ``points`` (name -> 2D or 3D), or None."""
    a, b = EYE_PAIR
    if a not in points or b not in points:
        return None
    return float(np.linalg.norm(np.asarray(points[a], float) - np.asarray(points[b], float)))


def eye_distance_of(names: list[str], points: np.ndarray) -> float | None:
    """:func:`eye_distance` for parallel ``names`` and (n, d) ``points``."""
    return eye_distance(dict(zip(names, np.asarray(points, float))))
