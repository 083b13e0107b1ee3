"""The face on the photo: named points and contours that bound the regions.

:class:`FaceOutline` is what the region code reads.  It comes from either

* the operator's landmarks (:func:`outline_from_landmarks`): the outer eye corners (needed),
  nose wings, mouth corners, glabella, and the top of each brow (``superciliare_r/l``,
  optional names) when placed; or
* the 468 points of MediaPipe's face mesh (:func:`outline_from_face_mesh`, issue 13's
  automatic landmarks): the same points plus each brow's whole upper edge and the face
  oval's top arc.

or both (:func:`outline_from_points`: the operator's names win, the face mesh adds the
brows' upper edges).  The face oval's top is not the hairline (on a bald head it lies
mid-forehead, about 30 mm above the brows): the hairline comes from the photo (the skin
colour, :mod:`wrinkleproc.suggest.skin`) and hair is told from furrows line by line
(:mod:`wrinkleproc.suggest.cues`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Brow top points an operator may place (anthropometry's superciliare: the highest point
#: of the brow's upper edge), subject's right / left.
BROW_NAMES = {"r": "superciliare_r", "l": "superciliare_l"}
#: The hairline in the forehead's midline (anthropometry's trichion), optional.
HAIRLINE_NAME = "trichion"

#: MediaPipe face-mesh indices (subject's right / left; docs/landmarks.md, issue 13's
#: ``autolandmarks.PHOTO_INDEX`` for the named points).
MESH_POINTS = {"exocanthion_r": 130, "exocanthion_l": 359, "endocanthion_r": 133, "endocanthion_l": 362,
               "pronasale": 4, "alare_r": 129, "alare_l": 358, "subnasale": 2, "cheilion_r": 61,
               "cheilion_l": 291, "labrale_superius": 0, "labrale_inferius": 17, "pogonion": 199,
               "glabella": 9, "nasion": 168}
#: Upper edge of each brow, lateral to medial.
MESH_BROWS = {"r": (70, 63, 105, 66, 107), "l": (300, 293, 334, 296, 336)}
#: The face oval's top arc, subject's right temple to the left one.
MESH_FACE_TOP = (54, 103, 67, 109, 10, 338, 297, 332, 284)


def point(landmarks: dict, name: str) -> np.ndarray | None:
    """landmarks[name] as a finite (2,) float array, or None."""
    v = landmarks.get(name)
    if v is None:
        return None
    try:
        a = np.asarray(v, float).reshape(-1)[:2]
    except (TypeError, ValueError):
        return None
    return a if a.shape == (2,) and np.all(np.isfinite(a)) else None


@dataclass(frozen=True)
class FaceFrame:
    """origin (2,) between the outer eye corners; u (2,) along the eyes from the subject's
    right (photo left) to the left; v (2,) = u turned to point down the photo; e = the
    eye-corner distance in px.  Face coordinates (a, b) are in units of e."""

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    e: float

    def to_px(self, a, b) -> np.ndarray:
        """Face coordinates (arrays, units of e) -> photo px (..., 2)."""
        a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
        return self.origin + self.e * (a[..., None] * self.u + b[..., None] * self.v)

    def to_face(self, xy: np.ndarray) -> np.ndarray:
        """Photo px (..., 2) -> face coordinates (..., 2) in units of e."""
        d = np.asarray(xy, float) - self.origin
        return np.stack([d @ self.u, d @ self.v], axis=-1) / self.e


@dataclass
class FaceOutline:
    """Named points (name -> (2,) px) and contours ((k, 2) px) on the photo.

    points : at least ``exocanthion_r`` / ``exocanthion_l``; ``alare_*``, ``cheilion_*``,
        ``glabella`` when known.
    brows : side ("r" / "l") -> (k, 2) points on the brow's upper edge (one point from an
        operator, five from the face mesh); absent when unknown.
    hairline : (k, 2) px points on the hairline (an operator's trichion), or None.
    source : "operator" | "face mesh".
    """

    points: dict[str, np.ndarray]
    brows: dict[str, np.ndarray] = field(default_factory=dict)
    hairline: np.ndarray | None = None
    face_top: np.ndarray | None = None
    source: str = "operator"

    def get(self, name: str) -> np.ndarray | None:
        return self.points.get(name)

    def frame(self) -> FaceFrame:
        """The face frame; ValueError when the outer eye corners are missing or too close."""
        r, l = self.get("exocanthion_r"), self.get("exocanthion_l")
        if r is None or l is None:
            raise ValueError("exocanthion_r and exocanthion_l are needed")
        d = l - r
        e = float(np.linalg.norm(d))
        if e < 10:
            raise ValueError("the outer eye corners are less than 10 px apart")
        u = d / e
        return FaceFrame((r + l) / 2.0, u, np.array([-u[1], u[0]]), e)

    def shifted(self, off: np.ndarray) -> FaceOutline:
        """The same outline in a crop whose origin is ``off`` (px)."""
        off = np.asarray(off, float)
        return FaceOutline({n: p - off for n, p in self.points.items()},
                           {s: b - off for s, b in self.brows.items()},
                           None if self.hairline is None else self.hairline - off,
                           None if self.face_top is None else self.face_top - off, self.source)

    def scaled(self, k) -> FaceOutline:
        """The same outline on the photo resized by ``k`` ((2,) x / y: new size / old size), pixel
        centres kept (``(p + 0.5) k - 0.5``)."""
        k = np.asarray(k, float)

        def f(p):
            return None if p is None else (np.asarray(p, float) + 0.5) * k - 0.5

        return FaceOutline({n: f(p) for n, p in self.points.items()}, {s: f(b) for s, b in self.brows.items()},
                           f(self.hairline), f(self.face_top), self.source)


def outline_from_landmarks(landmarks_photo: dict) -> FaceOutline:
    """The outline from the ``photo`` half of landmarks.json (name -> [x, y]).

    Every finite point is kept; ``superciliare_r/l`` become the brows, ``trichion`` the
    hairline.  Raises nothing: :meth:`FaceOutline.frame` says what is missing.
    """
    pts = {n: p for n in landmarks_photo if (p := point(landmarks_photo, n)) is not None}
    brows = {s: pts[n][None, :] for s, n in BROW_NAMES.items() if n in pts}
    hair = pts[HAIRLINE_NAME][None, :] if HAIRLINE_NAME in pts else None
    return FaceOutline(pts, brows, hair, None, "operator")


def outline_from_face_mesh(xy: np.ndarray) -> FaceOutline:
    """The outline from MediaPipe's 468 face-mesh points ((468, 2+) px, photo frame).

    Named points by :data:`MESH_POINTS`, each brow's upper edge by :data:`MESH_BROWS`, the
    face oval's top arc (:data:`MESH_FACE_TOP`, kept for reference: on a bald head it lies
    on the forehead, so the hairline still comes from the photo).
    """
    xy = np.asarray(xy, float)
    if xy.ndim != 2 or xy.shape[0] < 468 or xy.shape[1] < 2:
        raise ValueError("the face mesh has 468 (x, y) points")
    xy = xy[:, :2]
    pts = {n: xy[i].copy() for n, i in MESH_POINTS.items()}
    brows = {s: xy[list(idx)].copy() for s, idx in MESH_BROWS.items()}
    return FaceOutline(pts, brows, None, xy[list(MESH_FACE_TOP)].copy(), "face mesh")


def outline_from_points(landmarks_photo: dict, face_mesh: np.ndarray | None = None) -> FaceOutline:
    """Named photo points (the operator's or automatic, name -> [x, y]) and, when the face
    mesh ran on this photo, its 468 points ((468, 2+) px): the named points win, the mesh
    fills in missing names and gives each brow's upper edge unless the operator placed
    ``superciliare_*`` for that side.  Without ``face_mesh``: :func:`outline_from_landmarks`."""
    op = outline_from_landmarks(landmarks_photo)
    if face_mesh is None:
        return op
    fm = np.asarray(face_mesh, float)
    if fm.ndim != 2 or fm.shape[0] < 468 or not np.all(np.isfinite(fm[:468, :2])):
        return op
    mesh = outline_from_face_mesh(fm)
    brows = {**mesh.brows, **op.brows}
    return FaceOutline({**mesh.points, **op.points}, brows, op.hairline, mesh.face_top, "operator + face mesh")


def as_outline(landmarks) -> FaceOutline:
    """A :class:`FaceOutline`, or the photo landmarks dict an outline is built from."""
    return landmarks if isinstance(landmarks, FaceOutline) else outline_from_landmarks(landmarks)
