"""Face regions bounded by the face's own points (pass 1).

Each region is a polygon in photo px with an orientation prior:

* ``forehead``: from just above the brows (each brow's upper edge, from the operator's
  ``superciliare_*`` point or the face mesh's brow contour; without brows, a typical
  brow height above the eye line, or above the glabella) up to a cap of one eye distance
  above the eyes (or just below an operator's ``trichion``).  Pixels not coloured like the
  cheeks then leave it (:mod:`~wrinkleproc.suggest.skin`), and lines that look like hair
  are dropped (:mod:`~wrinkleproc.suggest.cues`); prior: along the eye line.
* ``periorbital`` (crow's feet): a fan lateral of each outer eye corner; prior: radial.
* ``nasolabial``: a band from the nose wing to beyond the mouth corner; prior: along it.

All sizes are in units of the eye-corner distance ``e`` (:class:`FaceFrame`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from skimage.draw import polygon as draw_polygon

from wrinkleproc.suggest.face import FaceOutline, as_outline

#: Forehead half-width at the bottom / top edge, and the cap above the eye line (units of e).
FOREHEAD_HALF_WIDTH = (0.56, 0.52)
FOREHEAD_CAP = 1.0
#: Without brows: the forehead starts this far above the eye line, or this far above the glabella.
BROW_FALLBACK = 0.24
GLABELLA_MARGIN = 0.08
#: The forehead starts this far above a known brow's upper edge.
BROW_MARGIN = 0.02


@dataclass(frozen=True)
class Region:
    """One face region in photo pixels.

    name : forehead | periorbital | nasolabial; side : "" | "r" | "l" (subject's side)
    polygon : (k, 2) float64 photo px (x, y), closed implicitly
    kind : prior type, "axis" (fixed direction ``direction``) or "radial" (from ``center``)
    direction : (2,) unit prior direction (x, y) for "axis"; center : (2,) for "radial"
    walk : (2,) unit vector: strokes are oriented so that they advance along it
           (for "radial" the stroke walks away from ``center``)
    lateral : (2,) unit vector pointing away from the face midline (nasolabial bulge side)
    """

    name: str
    side: str
    polygon: np.ndarray
    kind: str
    direction: np.ndarray
    center: np.ndarray
    walk: np.ndarray
    lateral: np.ndarray

    @property
    def key(self) -> str:
        return self.name + (f"-{self.side}" if self.side else "")

    def shifted(self, off: np.ndarray) -> Region:
        """The same region in a crop whose origin is ``off`` (px)."""
        return replace(self, polygon=self.polygon - off, center=self.center - off)

    def scaled(self, k) -> Region:
        """The same region on the photo resized by ``k`` ((2,) new size / old size), pixel centres
        kept; its unit directions turned with the resize's stretch (none when x and y agree)."""
        k = np.asarray(k, float)

        def unit(v):
            v = np.asarray(v, float) * k
            return v / max(float(np.linalg.norm(v)), 1e-12)

        return replace(self, polygon=(self.polygon + 0.5) * k - 0.5, center=(self.center + 0.5) * k - 0.5,
                       direction=unit(self.direction), walk=unit(self.walk), lateral=unit(self.lateral))

    def to_json(self) -> dict:
        return {"name": self.name, "side": self.side, "polygon": np.round(self.polygon, 2).tolist(), "kind": self.kind}


def brow_edge(outline: FaceOutline, a: np.ndarray) -> tuple[np.ndarray, str]:
    """The forehead's lower edge b(a) (units of e, v down) at face abscissae ``a``, and
    what it came from ("brows", "glabella" or "proportions")."""
    fr = outline.frame()
    sides = {s: fr.to_face(b) for s, b in outline.brows.items() if len(b)}
    if sides:
        if len(sides) == 1:  # mirror the one brow given
            (s, q), = sides.items()
            sides["l" if s == "r" else "r"] = q * [-1.0, 1.0]
        pts = np.vstack([sides["r"], sides["l"]])
        pts = pts[np.argsort(pts[:, 0])]
        if len(sides["r"]) == 1 and len(sides["l"]) == 1:
            # one point per brow (the operator's superciliare): the brow's top spans
            # about 0.15-0.6 e from the midline; flat there, straight between the brows
            br, bl = sides["r"][0, 1], sides["l"][0, 1]
            pts = np.array([[-0.6, br], [-0.15, br], [0.15, bl], [0.6, bl]])
        b = np.interp(a, pts[:, 0], pts[:, 1]) - BROW_MARGIN
        return b, "brows"
    g = outline.get("glabella")
    b = -BROW_FALLBACK
    src = "proportions"
    if g is not None:
        bg = float(fr.to_face(g)[1]) - GLABELLA_MARGIN
        if bg < b:
            b, src = bg, "glabella"
    return np.full(np.shape(a), b), src


def face_regions(landmarks) -> list[Region]:
    """Regions from photo landmarks (name -> [x, y]) or a :class:`FaceOutline`.

    Needs exocanthion_r/l; nasolabial regions also need alare_* and cheilion_* of that side.
    The forehead's lower edge follows the brows when known (see the module doc).
    """
    outline = as_outline(landmarks)
    fr = outline.frame()
    O, u, v, e = fr.origin, fr.u, fr.v, fr.e
    regions = []
    # forehead: above the brows up to the cap (the hairline on the photo cuts it later)
    hb, ht = FOREHEAD_HALF_WIDTH
    a_low = np.linspace(-hb, hb, 15)
    b_low, _ = brow_edge(outline, a_low)
    b_top = -FOREHEAD_CAP
    if outline.hairline is not None and len(outline.hairline):
        b_top = max(b_top, float(fr.to_face(outline.hairline)[:, 1].max()) + BROW_MARGIN)
    b_top = min(b_top, float(b_low.min()) - 0.05)
    poly = np.vstack([fr.to_px(a_low, b_low), fr.to_px([ht, -ht], [b_top, b_top])])
    regions.append(Region("forehead", "", poly, "axis", u.copy(), O.copy(), u.copy(), -v))
    for side, out in (("r", -u), ("l", u)):
        c = outline.get(f"exocanthion_{side}")
        up = -v
        phi = np.radians(np.linspace(-60, 60, 13))
        dirs = np.cos(phi)[:, None] * out + np.sin(phi)[:, None] * up
        r0, r1 = 0.03 * e, 0.26 * e
        poly = np.vstack([c + r0 * dirs, (c + r1 * dirs)[::-1]])
        regions.append(Region("periorbital", side, poly, "radial", out.copy(), c.copy(), out.copy(), out.copy()))
    for side, out in (("r", -u), ("l", u)):
        al, ch = outline.get(f"alare_{side}"), outline.get(f"cheilion_{side}")
        if al is None or ch is None:
            continue
        s = al + e * (0.05 * out - 0.04 * v)
        t = ch + e * (0.07 * out + 0.09 * v)
        d = t - s
        length = float(np.linalg.norm(d))
        if length < 0.05 * e:
            continue
        d = d / length
        n = np.array([-d[1], d[0]])
        hw = 0.085 * e
        poly = np.vstack([s + n * hw, t + n * hw, t - n * hw, s - n * hw])
        regions.append(Region("nasolabial", side, poly, "axis", d, s, d, out.copy()))
    return regions


def region_masks(regions: list[Region], shape: tuple[int, int]) -> np.ndarray:
    """(h, w) int16 label image: index into ``regions`` or -1; the first region wins overlaps."""
    lab = np.full(shape, -1, np.int16)
    for i in range(len(regions) - 1, -1, -1):
        rr, cc = draw_polygon(regions[i].polygon[:, 1], regions[i].polygon[:, 0], shape)
        lab[rr, cc] = i
    return lab


def prior_weight(region: Region, xs: np.ndarray, ys: np.ndarray, theta: np.ndarray, tol_deg: float) -> np.ndarray:
    """exp(-(dtheta/tol)^2 / 2) between the line direction ``theta`` and the region's prior,
    dtheta in [0, pi/2] (lines have no sign).  xs, ys, theta : same-shape arrays."""
    if region.kind == "radial":
        ang = np.arctan2(ys - region.center[1], xs - region.center[0])
    else:
        ang = np.full(np.shape(theta), math.atan2(region.direction[1], region.direction[0]))
    d = np.abs(((theta - ang) + np.pi / 2) % np.pi - np.pi / 2)
    return np.exp(-0.5 * (d / math.radians(tol_deg)) ** 2)
