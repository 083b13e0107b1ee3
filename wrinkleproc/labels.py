"""Where the stroke labels go in the images drawn over the photo (``overlay.png`` and the
suggestions' image): beside their own stroke, over no stroke, marker or other label.

Each label is a text box of a known size that belongs to one polyline.  The candidates are
boxes just off the line, on either side of it at the middle, the quarters and the ends, and
beyond each end along the line; the chosen one covers the fewest pixels of what is already
drawn (an occupancy mask, summed-area table per label) and of the labels placed before it;
a box about as near another stroke as its own (it would be read as that stroke's) costs as
much as covering a third of its area; the earlier candidate wins a tie (above the middle first).  A greedy placement, as map
labelling does it for a few dozen labels; every label is placed, the worst case over
something when nothing free is near its line.
"""

from __future__ import annotations

import numpy as np

#: arc positions tried along a line, in order of preference (the middle first)
_ALONG = (0.5, 0.25, 0.75, 0.0, 1.0)


def _summed(mask: np.ndarray) -> np.ndarray:
    """Summed-area table (h + 1, w + 1) of a bool mask: a box's count in four lookups."""
    S = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), dtype=np.int64)
    np.cumsum(np.cumsum(mask, axis=0, dtype=np.int64), axis=1, out=S[1:, 1:])
    return S


def _box_counts(S: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Mask pixels inside each integer box (k, 4) x0, y0, x1, y1 (x1, y1 exclusive)."""
    h, w = S.shape[0] - 1, S.shape[1] - 1
    x0, x1 = np.clip(boxes[:, 0], 0, w), np.clip(boxes[:, 2], 0, w)
    y0, y1 = np.clip(boxes[:, 1], 0, h), np.clip(boxes[:, 3], 0, h)
    return S[y1, x1] - S[y0, x1] - S[y1, x0] + S[y0, x0]


def _points_along(line: np.ndarray, fracs) -> tuple[np.ndarray, np.ndarray]:
    """Points (k, 2) at arc-length fractions of a polyline and the unit tangents there."""
    seg = np.diff(line, axis=0)
    ln = np.linalg.norm(seg, axis=1)
    cum = np.r_[0.0, np.cumsum(ln)]
    if cum[-1] <= 0:
        return np.repeat(line[:1], len(fracs), axis=0), np.tile([1.0, 0.0], (len(fracs), 1))
    s = np.asarray(fracs, dtype=np.float64) * cum[-1]
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = np.where(ln[i] > 0, (s - cum[i]) / np.where(ln[i] > 0, ln[i], 1.0), 0.0)
    P = line[i] + t[:, None] * seg[i]
    T = seg[i] / np.where(ln[i] > 0, ln[i], 1.0)[:, None]
    T[ln[i] <= 0] = (1.0, 0.0)
    return P, T


def line_distance(P: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance (k,) from points P (k, 2) to a polyline (n, 2)."""
    line = np.asarray(line, dtype=np.float64).reshape(-1, 2)
    if len(line) == 1:
        return np.linalg.norm(P - line[0], axis=1)
    a, d = line[:-1], np.diff(line, axis=0)
    dd = np.maximum((d * d).sum(axis=1), 1e-300)
    r = P[:, None, :] - a[None]  # (k, n - 1, 2)
    t = np.clip((r * d[None]).sum(axis=2) / dd[None], 0.0, 1.0)
    return np.sqrt(((r - t[..., None] * d[None]) ** 2).sum(axis=2).min(axis=1))


def box_distance(boxes: np.ndarray, line: np.ndarray, per_side: int = 8) -> np.ndarray:
    """Distance (k,) from boxes (k, 4) x0, y0, x1, y1 to a polyline, by ``per_side`` points on
    each side of each box (a label's gap to a line, not its centre's)."""
    b = np.asarray(boxes, dtype=np.float64)
    t = (np.arange(per_side) + 0.5) / per_side
    x = b[:, [0]] + t * (b[:, [2]] - b[:, [0]])
    y = b[:, [1]] + t * (b[:, [3]] - b[:, [1]])
    P = np.concatenate([np.stack([x, np.repeat(b[:, [1]], per_side, 1)], -1),
                        np.stack([x, np.repeat(b[:, [3]], per_side, 1)], -1),
                        np.stack([np.repeat(b[:, [0]], per_side, 1), y], -1),
                        np.stack([np.repeat(b[:, [2]], per_side, 1), y], -1)], axis=1)  # (k, 4 per_side, 2)
    return line_distance(P.reshape(-1, 2), line).reshape(len(b), -1).min(axis=1)


#: a box whose gap to another stroke is under this times (plus a pixel) its gap to its own is read
#: as that stroke's label ...
_AMBIGUOUS = 2.0

#: ... and costs as much as covering this share of its area
_AMBIGUOUS_COST = 1.0 / 3.0


def candidates(line: np.ndarray, size: tuple[float, float], gap: float) -> np.ndarray:
    """Candidate boxes (k, 4) float x0, y0, x1, y1 for a label of ``size`` (w, h) px beside
    ``line`` (n, 2) px: off either side of it at each of :data:`_ALONG` (the side towards the
    top of the image first), then beyond each end along the line, ``gap`` px clear of it."""
    w, h = float(size[0]), float(size[1])
    line = np.asarray(line, dtype=np.float64).reshape(-1, 2)
    P, T = _points_along(line, _ALONG)
    N = np.column_stack([T[:, 1], -T[:, 0]])
    N[N[:, 1] > 0] *= -1.0  # the first side is the upper one (image y grows downwards)
    half = 0.5 * (w * np.abs(N[:, 0]) + h * np.abs(N[:, 1]))  # the box's half extent along the normal
    centres = [P + N * (gap + half)[:, None], P - N * (gap + half)[:, None]]
    centres = np.stack(centres, axis=1).reshape(-1, 2)  # per point: upper side, lower side
    ends, tangents = _points_along(line, (0.0, 1.0))
    out = np.array([-tangents[0], tangents[1]])
    reach = 0.5 * (w * np.abs(out[:, 0]) + h * np.abs(out[:, 1]))
    centres = np.vstack([centres, ends + out * (gap + reach)[:, None]])
    return np.column_stack([centres[:, 0] - w / 2, centres[:, 1] - h / 2, centres[:, 0] + w / 2, centres[:, 1] + h / 2])


def place_labels(sizes, lines, occupied: np.ndarray, *, gap: float = 3.0) -> np.ndarray:
    """Boxes (k, 4) int x0, y0, x1, y1 (x1, y1 exclusive) for labels of ``sizes`` [(w, h) px],
    label i beside polyline ``lines[i]`` ((n, 2) px), in an image whose ``occupied`` (h, w)
    bool mask marks what no label should cover (the strokes as drawn, markers, a header).

    Greedy, in the given order: each label takes the candidate (:func:`candidates`, shifted
    into the image) covering the fewest occupied pixels (outside the image: occupied), plus a third of
    its area when its gap to another line is under twice its gap to its own (:data:`_AMBIGUOUS`); a
    placed label occupies its box grown by ``gap`` for the labels after it."""
    occ = np.asarray(occupied, dtype=bool).copy()
    H, W = occ.shape
    out = np.zeros((len(sizes), 4), dtype=np.int64)
    g = int(np.ceil(gap))
    for i, (size, line) in enumerate(zip(sizes, lines)):
        boxes = np.round(candidates(line, size, gap)).astype(np.int64)
        for lo, hi, n in ((0, 2, W), (1, 3, H)):  # shifted into the image where they stick out of it
            shift = np.maximum(0, -boxes[:, lo]) - np.maximum(0, boxes[:, hi] - n)
            boxes[:, [lo, hi]] += shift[:, None]
        S = _summed(occ)
        area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
        inside = ((np.clip(boxes[:, 2], 0, W) - np.clip(boxes[:, 0], 0, W))
                  * (np.clip(boxes[:, 3], 0, H) - np.clip(boxes[:, 1], 0, H)))
        cost = (_box_counts(S, boxes) + (area - inside)).astype(np.float64)  # off the image counts as covered
        if len(lines) > 1:
            own = box_distance(boxes, line)
            other = np.min([box_distance(boxes, q) for j, q in enumerate(lines) if j != i], axis=0)
            cost += np.where(other < _AMBIGUOUS * own + 1.0, _AMBIGUOUS_COST * area, 0.0)
        b = boxes[int(np.argmin(cost))]  # argmin: the first of the equally good, in preference order
        out[i] = b
        occ[max(0, b[1] - g):max(0, b[3] + g), max(0, b[0] - g):max(0, b[2] + g)] = True
    return out
