"""Openings: which boundary loop is the neck, which is a face-only scan's rim, which are
holes to close; closing them (fans, pymeshlab's hole filling, fans where it refuses).

The refusals for openings live here: a face-only scan without ``base: relief``
(``face-only``), holes over ``hole_max_mm`` besides the neck (``large-holes``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wrinkleproc import meshlab
from wrinkleproc.meshops import boundary_cycles, loops_geometry, unit_vector
from wrinkleproc.repair.result import reject, settings_with


def face_only_rim(vertices: np.ndarray, faces: np.ndarray, up: np.ndarray | None = None,
                  settings: dict | None = None) -> dict | None:
    """The open rim of a face-only scan (open behind the ears), or None.

    A scan is face-only when its widest boundary loop is ``face_rim_min_mm`` to
    ``face_rim_max_mm`` across (equal-area diameter; a neck is 90–130 mm) and the scan reaches less than
    ``face_rim_depth_ratio`` × that size behind it along the loop's normal (a head or a
    bust cut at the neck or shoulders extends 1.5–3 times its opening along it).  With
    ``up``, the rim must not face up or down (that is a neck).  Vertices in mm.
    Returns {size, diameter, centre, normal, edges, depth, loop} or None.
    """
    s = settings_with(settings)
    v = np.asarray(vertices, dtype=np.float64)
    cycles, _ = boundary_cycles(np.asarray(faces, dtype=np.int64))
    if not cycles:
        return None
    g = loops_geometry(v, cycles)
    i = face_rim_index(v, cycles, g, None if up is None else unit_vector(up), s)
    if i is None:
        return None
    return {"size": float(g["size"][i]), "diameter": float(g["diameter"][i]), "centre": g["centre"][i],
            "normal": g["normal"][i], "edges": int(g["edges"][i]),
            "depth": float(np.ptp(v @ g["normal"][i])), "loop": cycles[i]}


def face_rim_index(v: np.ndarray, cycles: list, g: dict, up: np.ndarray | None, s: dict) -> int | None:
    if not cycles:
        return None
    i = int(np.argmax(g["size"]))
    n = g["normal"][i]
    if not s["face_rim_min_mm"] <= g["size"][i] <= s["face_rim_max_mm"] or not np.any(n):
        return None
    if up is not None and abs(float(np.dot(n, up))) > 0.7:
        return None  # a loop facing up or down is a neck (or the top of the head)
    depth = float(np.ptp(v @ n))
    return i if depth <= s["face_rim_depth_ratio"] * g["size"][i] else None


def pick_neck(v: np.ndarray, loops: list[np.ndarray], g: dict, up: np.ndarray | None, s: dict,
               skip: set | None = None) -> int | None:
    """Index of the neck loop or None: the widest loop at least ``neck_min_mm`` across
    (``skip``: loops that are not candidates, e.g. a face-only rim); with ``up`` given,
    only loops facing down (normal within 60° of ±up) in the lower half of the scan count."""
    cand = [i for i in range(len(loops)) if g["size"][i] >= s["neck_min_mm"] and i not in (skip or set())]
    if up is not None:
        h = v @ up
        mid = 0.5 * (h.min() + h.max())
        cand = [i for i in cand if abs(np.dot(g["normal"][i], up)) >= 0.5 and g["centre"][i] @ up <= mid]
    if not cand:
        return None
    return max(cand, key=lambda i: g["perimeter"][i])


def fan_caps(vertices: np.ndarray, faces: np.ndarray, loops: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Close ordered boundary loops with fans around their centroids (one new vertex each),
    all at once (one array copy, not one per loop)."""
    if not loops:
        return vertices, faces
    lens = np.array([len(lp) for lp in loops])
    a = np.concatenate(loops)
    start = np.r_[0, np.cumsum(lens)[:-1]]
    nxt = np.arange(len(a)) + 1
    nxt[start + lens - 1] = start
    centres = np.add.reduceat(vertices[a], start, axis=0) / lens[:, None]
    c = len(vertices) + np.repeat(np.arange(len(loops)), lens)
    cap = np.column_stack([a[nxt], a, c])
    return np.vstack([vertices, centres]), np.vstack([faces, cap])


@dataclass
class Openings:
    """The scan's boundary loops sorted by role: ``cycles`` (simple loops, pinched ones
    split), ``g`` their :func:`~wrinkleproc.meshops.loops_geometry`, ``rim`` the index of a
    face-only scan's rim, ``neck`` the neck's, ``holes`` the others (all ≤ ``hole_max_mm``)."""

    cycles: list
    g: dict
    rim: int | None
    neck: int | None
    holes: list[int]

    @property
    def rim_loop(self) -> np.ndarray | None:
        return None if self.rim is None else self.cycles[self.rim]


def openings(v: np.ndarray, f: np.ndarray, up: np.ndarray | None, relief_back: bool, s: dict,
             customer: str, file: str) -> Openings:
    """Walk the boundary loops as simple cycles and sort them (:class:`Openings`); refuse a
    face-only scan without ``relief_back`` (``face-only``) and holes larger than
    ``hole_max_mm`` besides the neck (``large-holes``)."""
    cycles, _ = boundary_cycles(f)
    g = loops_geometry(v, cycles)
    rim = face_rim_index(v, cycles, g, up, s)
    if rim is not None and not relief_back:
        raise reject(customer, file,
                     f"the scan is a face only: it is open behind (one opening {g['size'][rim]:.0f} mm across, "
                     f"the scan {np.ptp(v @ g['normal'][rim]):.0f} mm deep behind it), so it cannot be closed "
                     "into a bust.",
                     "set `base: relief` in order.yaml to print a relief, or rescan the whole head.", "face-only")
    skip = {rim} if rim is not None else set()
    neck = pick_neck(v, cycles, g, up, s, skip)
    holes = [i for i in range(len(cycles)) if i != neck and i not in skip]
    large = [i for i in holes if g["size"][i] > s["hole_max_mm"]]
    if large:
        order = sorted(large, key=lambda i: -g["size"][i])
        sizes = ", ".join(f"{g['size'][i]:.0f}" for i in order[:5])
        raise reject(
            customer, file,
            f"scan has {len(large)} hole(s) larger than {s['hole_max_mm']:.0f} mm (across: {sizes} mm)"
            + (" besides the neck." if neck is not None else "."),
            "rescan the person, covering the areas with holes (top of the head, under the chin, behind the ears).",
            "large-holes",
        )
    return Openings(cycles, g, rim, neck, holes)


def neck_of(v: np.ndarray, op: Openings, up: np.ndarray | None) -> dict | None:
    """The neck's geometry for the flat base: diameter, size, perimeter, centre, normal,
    edges, ``up`` (given, or the neck's normal pointing into the body), rim_top/rim_bottom
    along it; None without a neck."""
    if op.neck is None:
        return None
    i, g = op.neck, op.g
    neck = {k: (g[k][i] if k in ("centre", "normal") else float(g[k][i]))
            for k in ("diameter", "size", "perimeter", "centre", "normal")}
    neck["edges"] = int(g["edges"][i])
    rim = v[op.cycles[i]]
    if up is None:
        body_dir = v.mean(axis=0) - neck["centre"]
        n = neck["normal"] if np.linalg.norm(neck["normal"]) > 0 else unit_vector(body_dir)
        up = n if np.dot(n, body_dir) >= 0 else -n
    return {**neck, "up": up, "rim_top": float((rim @ up).max()), "rim_bottom": float((rim @ up).min())}


def fill(v: np.ndarray, f: np.ndarray, op: Openings, neck: dict | None, s: dict) -> tuple[np.ndarray, np.ndarray, bool]:
    """Close the neck with a fan (cut flat later) and the holes with pymeshlab's hole
    filling; holes it refused are fan-capped.  Returns (v, f, whether fans were needed)."""
    v, f = fan_caps(v, f, [op.cycles[op.neck]] if op.neck is not None else [])
    if op.holes:
        v, f = meshlab.close_holes(v, f, int(op.g["edges"][op.holes].max()) + 1)
    limit = max(s["hole_max_mm"], neck["size"] if neck else 0.0) * 1.01
    rest, _ = boundary_cycles(f)
    gr = loops_geometry(v, rest)
    small = [lp for lp, size in zip(rest, gr["size"]) if size <= limit]
    v, f = fan_caps(v, f, small)
    return v, f, bool(small)
