"""Stroke labels in the images drawn over the photo (wrinkleproc.labels): beside their own
stroke, over no stroke and no other label."""

from __future__ import annotations

import cv2
import numpy as np

from wrinkleproc.labels import line_distance, place_labels


def _mask(shape, lines, thickness=4):
    m = np.zeros(shape, dtype=np.uint8)
    for q in lines:
        cv2.polylines(m, [np.round(q).astype(np.int32)], False, 255, thickness)
    return m > 0


def _gap(b, line):
    """A box's distance to a polyline: its perimeter sampled every pixel."""
    x, y = np.arange(b[0], b[2] + 1.0), np.arange(b[1], b[3] + 1.0)
    P = np.vstack([np.column_stack([x, np.full_like(x, b[1])]), np.column_stack([x, np.full_like(x, b[3])]),
                   np.column_stack([np.full_like(y, b[0]), y]), np.column_stack([np.full_like(y, b[2]), y])])
    return float(line_distance(P, line).min())


def _overlap(a, b):
    return not (a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1])


def _check(boxes, lines, occupied):
    H, W = occupied.shape
    for i, b in enumerate(boxes):
        assert 0 <= b[0] < b[2] <= W and 0 <= b[1] < b[3] <= H, f"label {i} {b} leaves the {W}x{H} image"
        assert not occupied[b[1]:b[3], b[0]:b[2]].any(), f"label {i} {b} covers a drawn line"
        own = _gap(b, lines[i])
        assert own <= 12.0, f"label {i} is {own:.1f} px from its stroke"
        for j, q in enumerate(lines):
            if j != i:
                assert 2.0 * own < _gap(b, q), f"label {i} is not clearly nearer its own line than line {j}"
                assert not _overlap(b, boxes[j]), f"labels {i} and {j} overlap: {b} {boxes[j]}"


def test_labels_of_strokes_from_one_point_go_to_their_own_strokes():
    """Crow's feet: two strokes fanning out from one eye corner (the old overlay wrote both
    ids at that corner, one over the other)."""
    corner = np.array([300.0, 300.0])
    lines = [np.array([corner, corner + [-90, -35]]), np.array([corner, corner + [-85, 45]])]
    occ = _mask((600, 600), lines)
    boxes = place_labels([(110, 18), (110, 18)], lines, occ, gap=3.0)
    _check(boxes, lines, occ)


def test_labels_of_close_parallel_lines_do_not_sit_between_them_ambiguously():
    """Forehead lines 26 px apart (a label fits between two, nearer neither): each label beside its own line, nearer it than any other."""
    x = np.linspace(100, 500, 30)
    lines = [np.column_stack([x, y0 + 8 * np.sin((x - 100) / 400 * np.pi)]) for y0 in (200.0, 226.0, 252.0)]
    occ = _mask((500, 700), lines)  # room beyond the lines' ends
    boxes = place_labels([(120, 20)] * 3, lines, occ, gap=3.0)
    _check(boxes, lines, occ)


def test_a_label_at_the_image_border_stays_inside_and_avoids_a_header():
    line = np.array([[2.0, 10.0], [2.0, 120.0]])  # along the left edge, under a header band
    occ = _mask((200, 300), [line])
    occ[:30, :] = True
    (b,) = place_labels([(80, 16)], [line], occ, gap=3.0)
    _check(np.array([b]), [line], occ)
    assert b[1] >= 30


def test_line_distance_is_the_distance_to_the_nearest_segment():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    P = np.array([[5.0, 3.0], [13.0, 5.0], [-4.0, -3.0]])
    assert np.allclose(line_distance(P, line), [3.0, 3.0, 5.0])
