"""The suggestions drawn over the photo (report image and ``--png``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from wrinkleproc.fileio import write_bytes
from wrinkleproc.folder import load_photo
from wrinkleproc.labels import place_labels
from wrinkleproc.overlay import PHOTO_MAX_SIDE
from wrinkleproc.render import png_bytes
from wrinkleproc.suggest.regions import Region


def _conf_color(c: float) -> tuple[int, int, int]:
    """Red (low) -> yellow -> green (high) for confidence c in [0, 1]."""
    c = float(np.clip(c, 0, 1))
    return (int(255 * min(1, 2 * (1 - c))), int(255 * min(1, 2 * c)), 40)


def suggestions_png(photo_path, suggested: dict, out_png, *, regions: list | None = None,
                    existing: dict | None = None) -> Path:
    """Draw ``suggested`` (a strokes.suggested.json dict) over the photo into ``out_png``.

    Strokes are coloured by confidence (red low, green high) with their id and confidence
    beside them (over no stroke or other label); a dot marks each stroke's first point.
    ``regions`` (list of :class:`Region` or their to_json()) are outlined in light blue;
    ``existing`` strokes (strokes.json) are drawn in thin white.
    Small photos are enlarged so lines stay readable, large ones shrunk to ``PHOTO_MAX_SIDE``.  Written atomically.
    """

    # the photo as displayed (EXIF orientation applied): the landmarks and strokes are on that image
    # (a phone's sideways-stored portrait with Orientation 6 had its strokes drawn across the face)
    rgb = photo_path if isinstance(photo_path, np.ndarray) else load_photo(photo_path)
    im = Image.fromarray(np.asarray(rgb)[..., :3])
    s = 1.0
    if max(im.size) < 1000:
        s = float(math.ceil(1000 / max(im.size)))
        im = im.resize((int(im.width * s), int(im.height * s)), Image.LANCZOS)
    elif max(im.size) > PHOTO_MAX_SIDE:  # as the overlay (a 48 MP photo: a 16 MB PNG, 13 s)
        s = PHOTO_MAX_SIDE / max(im.size)
        im = im.resize((max(1, round(im.width * s)), max(1, round(im.height * s))), Image.BOX)
    draw = ImageDraw.Draw(im)
    lw = max(2, int(round(max(im.size) / 500)))
    for r in regions or []:
        poly = r.polygon if isinstance(r, Region) else np.asarray(r["polygon"], float)
        pts = [tuple(map(float, q * s)) for q in poly]
        draw.line(pts + [pts[0]], fill=(120, 190, 255), width=max(1, lw // 2))
    for wr in (existing or {}).get("wrinkles", []):
        pts = [tuple(map(float, np.asarray(q, float) * s)) for q in wr.get("points", [])]
        if len(pts) >= 2:
            draw.line(pts, fill=(255, 255, 255), width=max(1, lw // 2))
    plain = np.asarray(im).copy()  # (the regions and the existing strokes drawn: labels may cover them)
    labels = []
    for wr in suggested.get("wrinkles", []):
        pts = [tuple(map(float, np.asarray(q, float) * s)) for q in wr.get("points", [])]
        if len(pts) < 2:
            continue
        col = _conf_color(wr.get("confidence", 0.5))
        draw.line(pts, fill=col, width=lw)
        x, y = pts[0]
        draw.ellipse([x - 2 * lw, y - 2 * lw, x + 2 * lw, y + 2 * lw], outline=col, width=max(1, lw // 2))
        labels.append((f"{wr['id']} {wr.get('confidence', 0):.2f}", np.asarray(pts), col))
    if labels:  # beside each stroke, over no stroke or other label (wrinkleproc.labels)
        font = ImageFont.load_default(size=7 * lw)
        rim = max(1, lw // 2)
        boxes = [draw.textbbox((0, 0), t, font=font, stroke_width=rim) for t, _, _ in labels]
        occupied = np.any(np.asarray(im) != plain, axis=2)
        placed = place_labels([(b[2] - b[0] + 2, b[3] - b[1] + 2) for b in boxes], [p for _, p, _ in labels],
                              occupied, gap=float(lw))
        for (t, _, col), b, (x0, y0, _, _) in zip(labels, boxes, placed):
            draw.text((int(x0) + 1 - b[0], int(y0) + 1 - b[1]), t, fill=col, font=font, stroke_width=rim,
                      stroke_fill=(30, 30, 30))
    write_bytes(out_png, png_bytes(im))  # (optimize=True: 9x the time, 3.9 s for a 900x1200 photo, for 5 % smaller)
    return Path(out_png)
