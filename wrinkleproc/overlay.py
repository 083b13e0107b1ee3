"""Alignment overlay for the report, drawn with OpenCV.

On the photo: the scan's outline reprojected with the fitted camera (cyan), the given
photo landmarks (green circles), the scan landmarks reprojected (red crosses), the
residual vectors from given to reprojected (yellow), and the strokes (magenta where they
landed on the scan, grey where they were clipped), each labelled with its wrinkle id beside
it, over no line, marker or other label (:mod:`wrinkleproc.labels`).
A header line gives the method, the RMS and the number of wrinkles.
"""

from __future__ import annotations

import cv2
import numpy as np

from wrinkleproc.embree import intersector
from wrinkleproc.labels import place_labels
from wrinkleproc.render import first_hits, save_png

GREEN, RED, YELLOW, CYAN, MAGENTA, GREY = (40, 200, 40), (230, 30, 30), (255, 220, 0), (0, 220, 255), \
    (230, 0, 200), (150, 150, 150)
ORANGE = (255, 140, 0)  # automatic landmarks
_RIM = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]


def scan_outline(mesh, alignment, *, max_side: int = 360) -> list[np.ndarray]:
    """Outline of the scan in the photo: contours (k, 2) px of the ray-cast silhouette.

    The silhouette is cast on a grid of at most ``max_side`` px on the long side and
    scaled back to photo pixels.
    """

    w, h = alignment.image_size
    f = min(1.0, max_side / max(w, h))
    gw, gh = max(2, int(round(w * f))), max(2, int(round(h * f)))
    ys, xs = np.mgrid[0:gh, 0:gw]
    px = np.column_stack([(xs.ravel() + 0.5) / f - 0.5, (ys.ravel() + 0.5) / f - 0.5])
    near = None
    if alignment.orthographic:
        near = float(np.mean(alignment.scan_points @ alignment.view_dir) - mesh.bounds.mean(0) @ alignment.view_dir
                     + np.linalg.norm(mesh.extents) + 1.0)
    origins, dirs = alignment.rays(px, near=near) if near is not None else alignment.rays(px)
    face, _, _ = first_hits(mesh, origins, dirs, intersector(mesh))
    mask = (face >= 0).reshape(gh, gw).astype(np.uint8) * 255
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    return [(c.reshape(-1, 2).astype(float) + 0.5) / f - 0.5 for c in contours if len(c) >= 3]


#: the long side (px) of the report's drawings over the photo (overlay.png, suggestions.png)
PHOTO_MAX_SIDE = 1600


def draw_overlay(image: np.ndarray, alignment, mesh=None, wrinkles: list[dict] | None = None, projection=None,
                 *, max_side: int = PHOTO_MAX_SIDE, sources: dict | None = None) -> np.ndarray:
    """(h, w, 3) uint8 RGB photo -> (h', w', 3) uint8 overlay, downscaled to ``max_side``.

    ``sources`` ({landmark name: "operator" | "auto"}): automatic photo landmarks are drawn
    as orange diamonds, the operator's as green circles; the header counts the automatic ones."""

    img = np.ascontiguousarray(image[..., :3]).astype(np.uint8)
    h, w = img.shape[:2]
    f = min(1.0, max_side / max(w, h))
    if f < 1.0:
        img = cv2.resize(img, (int(round(w * f)), int(round(h * f))), interpolation=cv2.INTER_AREA)
    img = np.ascontiguousarray(img)
    plain = img.copy()  # the photo before anything is drawn: the labels keep off what is drawn over it
    th = max(1, int(round(max(img.shape[:2]) / 400)))
    sh = 4  # sub-pixel bits for cv2 drawing

    def P(pts):
        return np.round((np.asarray(pts, float).reshape(-1, 2) * f) * (1 << sh)).astype(np.int32)

    if mesh is not None:
        try:
            for c in scan_outline(mesh, alignment):
                cv2.polylines(img, [P(c)], True, CYAN, th, cv2.LINE_AA, sh)
        except Exception:  # noqa: BLE001 - the outline is a visual aid, never a reason to fail
            pass
    given = alignment.photo_points
    rep = alignment.reprojected
    eye = alignment.eye_distance_px * f if np.isfinite(alignment.eye_distance_px) else 100.0
    r = int(np.clip(0.035 * eye, 2, 6 * th))
    for g, q in zip(given, rep):
        cv2.line(img, tuple(P(g)[0]), tuple(P(q)[0]), YELLOW, th, cv2.LINE_AA, sh)
    sources = sources or {}
    for name, g in zip(alignment.names, given):
        c = P(g)[0]
        if sources.get(name) == "auto":
            d = r << sh
            pts = np.array([[c[0], c[1] - d], [c[0] + d, c[1]], [c[0], c[1] + d], [c[0] - d, c[1]]], np.int32)
            cv2.polylines(img, [pts], True, ORANGE, th, cv2.LINE_AA, sh)
        else:
            cv2.circle(img, tuple(c), r << sh, GREEN, th, cv2.LINE_AA, sh)
    for q in rep:
        x, y = P(q)[0]
        d = r << sh
        cv2.line(img, (x - d, y - d), (x + d, y + d), RED, th, cv2.LINE_AA, sh)
        cv2.line(img, (x - d, y + d), (x + d, y - d), RED, th, cv2.LINE_AA, sh)
    kept = getattr(projection, "kept2d", {}) if projection is not None else {}
    text = (f"{alignment.method}  RMS {alignment.rms_px:.1f} px = {alignment.rms_pct_eye:.1f}% eye dist"
            f"  landmarks {len(given)}"
            + (f" ({sum(v == 'auto' for v in sources.values())} auto)" if sources else "")
            + f"  wrinkles {len(wrinkles or [])}")
    scale = 0.4 * th
    (tw, tht), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    while tw + 8 > img.shape[1] and scale > 0.05:  # shrink the header to the photo's width (the text's
        scale *= 0.97 * (img.shape[1] - 8) / (tw + 8)  # width is not proportional to its scale: until it fits)
        (tw, tht), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    header = (min(img.shape[1] - 1, tw + 8), tht + base + 6)
    ids, lines = [], []
    for i, wr in enumerate(wrinkles or []):
        pts = np.asarray(wr.get("points", []), float)
        if pts.ndim != 2 or len(pts) < 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            continue
        wid = str(wr.get("id", f"wrinkle_{i + 1}"))
        cv2.polylines(img, [P(pts)], False, GREY, th, cv2.LINE_AA, sh)
        k = kept.get(wid)
        if k is not None and len(k) >= 2:
            cv2.polylines(img, [P(k)], False, MAGENTA, th + 1, cv2.LINE_AA, sh)
        ids.append(wid)
        lines.append(pts * f)
    _draw_labels(img, drawn_over=plain, ids=ids, lines=lines, scale=0.35 * th, header=header)
    cv2.rectangle(img, (0, 0), header, (0, 0, 0), -1)
    cv2.putText(img, text, (4, tht + 3), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def _draw_labels(img: np.ndarray, *, drawn_over: np.ndarray, ids: list[str], lines: list[np.ndarray],
                 scale: float, header: tuple[int, int]) -> None:
    """Each stroke's id beside its stroke (:func:`labels.place_labels`), off every line and
    marker drawn over the photo (``drawn_over``: the photo before) and the header, in
    magenta with a dark rim so that it reads over skin and hair."""
    if not ids:
        return
    occupied = np.any(img != drawn_over, axis=2)
    occupied[:header[1] + 1, :header[0] + 1] = True
    sizes, bases = [], []
    for wid in ids:
        (tw, tht), base = cv2.getTextSize(wid, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        sizes.append((tw + 4, tht + base + 4))
        bases.append(base)
    for wid, (x0, y0, x1, y1), base in zip(ids, place_labels(sizes, lines, occupied, gap=3.0), bases):
        x, y = int(x0) + 2, int(y1) - 2 - base
        for dx, dy in _RIM:  # the rim: the text shifted by a pixel each way (a thicker Hershey text advances wider)
            cv2.putText(img, wid, (x + dx, y + dy), cv2.FONT_HERSHEY_SIMPLEX, scale, (30, 20, 40), 1, cv2.LINE_AA)
        cv2.putText(img, wid, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, MAGENTA, 1, cv2.LINE_AA)


def save_overlay(path, image: np.ndarray) -> None:
    """Write the overlay atomically as PNG."""

    save_png(path, image)
