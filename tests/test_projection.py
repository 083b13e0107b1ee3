"""Stroke projection onto the scan: resampling, front-facing hits, clipping, output format."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from wrinkleproc.alignment import AlignmentResult
from wrinkleproc.camera import look_at
from wrinkleproc.errors import InputError
from wrinkleproc.projection import (
    PARAMS,
    front_hits,
    project_points,
    project_strokes,
    resample_by_arclength,
    resample_polyline,
)

W = H = 400
S = 4.0  # px per mm
R_SPHERE = 40.0


def ortho_alignment(scale=S, size=(W, H)) -> AlignmentResult:
    """Orthographic camera looking along world +z, x right, y down, world origin at the centre."""
    pts = np.array([[0, 0, -R_SPHERE], [10, 0, -30], [0, 10, -30], [-10, -10, -30]], float)
    t = np.array([size[0] / 2, size[1] / 2, 0.0])
    res = AlignmentResult("weak_perspective", "test", None, np.eye(3), t, scale, None, size, ["a", "b", "c", "d"],
                          pts[:, :2] * scale + t[:2], pts)
    return res


def sphere(radius=R_SPHERE, center=(0, 0, 0)):
    m = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    m.apply_translation(center)
    return m


def test_resample_polyline_keeps_vertices_and_max_step():
    pts = np.array([[0, 0], [10.5, 0], [10.5, 3.2], [10.5, 3.2], [0, 20]], float)
    d = resample_polyline(pts, 1.0)
    steps = np.linalg.norm(np.diff(d, axis=0), axis=1)
    assert steps.max() <= 1.0 + 1e-9 and steps.min() > 0
    for p in pts:
        assert np.min(np.linalg.norm(d - p, axis=1)) < 1e-12
    assert np.allclose(d[0], pts[0]) and np.allclose(d[-1], pts[-1])


def test_resample_by_arclength_even_spacing():
    t = np.linspace(0, np.pi, 50)
    arc = np.column_stack([10 * np.cos(t), 10 * np.sin(t), np.zeros_like(t)])
    r = resample_by_arclength(arc, 0.3)
    steps = np.linalg.norm(np.diff(r, axis=0), axis=1)
    assert steps.max() <= 0.3 + 1e-9
    assert np.ptp(steps) < 0.02 * steps.mean()  # even along the (polygonal) arc
    assert np.allclose(r[0], arc[0]) and np.allclose(r[-1], arc[-1])


def test_orthographic_rays_land_on_the_near_side_of_a_sphere():
    m = sphere()
    al = ortho_alignment()
    rng = np.random.default_rng(0)
    xy_mm = rng.uniform(-25, 25, (200, 2))
    px = xy_mm * S + [W / 2, H / 2]
    face, pts = project_points(m, al, px)
    assert np.all(face >= 0)
    z_true = -np.sqrt(R_SPHERE ** 2 - (xy_mm ** 2).sum(1))  # camera looks along +z: near side is z < 0
    assert np.allclose(pts[:, :2], xy_mm, atol=1e-6)
    # icosphere facets lie inside the true sphere by at most the sagitta of a facet
    assert np.all(np.abs(pts[:, 2] - z_true) < 0.15)


def test_back_facing_first_hit_is_skipped():
    m = sphere()
    # a flipped plane in front of the sphere: its normal points away from the camera
    plane = trimesh.Trimesh([[-60, -60, -70], [60, -60, -70], [60, 60, -70], [-60, 60, -70]], [[0, 1, 2], [0, 2, 3]])
    if np.dot(plane.face_normals[0], [0, 0, 1]) < 0:
        plane.invert()
    both = trimesh.util.concatenate([plane, m])
    o = np.array([[0.0, 0.0, -200.0], [50.0, 50.0, -200.0]])
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    face, pts = front_hits(both, o, d)
    assert face[0] >= 2 and abs(pts[0, 2] + R_SPHERE) < 0.2  # the sphere, behind the plane
    assert face[1] == -1  # only the back-facing plane there


def test_strokes3d_format_defaults_and_spacing():
    m = sphere()
    al = ortho_alignment()
    cfg = {"wrinkle_defaults": {"depth_mm": 0.3, "width_mm": 1.0, "alpha": 0.5, "A": 20, "B": 80, "bulge": "both",
                                "profile": "paper"}}
    strokes = [{"id": "f1", "points": [[150, 200], [200, 190], [250, 200]], "width_mm": 0.8},
               {"id": "f2", "points": [[180, 240], [220, 245]], "bulge": "left"}]
    res = project_strokes(m, al, strokes, config=cfg)
    doc = res.strokes3d
    assert doc["units"] == "mm" and len(doc["wrinkles"]) == 2
    for wr, src in zip(doc["wrinkles"], strokes):
        assert wr["id"] == src["id"]
        for k in PARAMS:
            assert k in wr and wr[k] is not None
        p = np.asarray(wr["points3d"])
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        assert steps.max() <= wr["width_mm"] / 4 + 1e-9
        assert np.allclose(np.linalg.norm(p, axis=1), R_SPHERE, atol=0.15)  # on the surface
        # drawing order: the first 3D point projects onto the first stroke point
        assert np.linalg.norm(al.project(p[:1])[0] - src["points"][0]) < 0.5
        assert np.linalg.norm(al.project(p[-1:])[0] - src["points"][-1]) < 0.5
        assert wr["fraction_lost"] == 0.0
    assert doc["wrinkles"][0]["width_mm"] == 0.8 and doc["wrinkles"][1]["width_mm"] == 1.0
    assert doc["wrinkles"][1]["bulge"] == "left" and doc["wrinkles"][0]["bulge"] == "both"
    # the 3D length of a stroke along the sphere: compare with the great-circle-ish analytic arc
    assert res.length_mm["f2"] > 40 / S


def test_partly_off_scan_is_clipped_with_warning():
    m = sphere()
    al = ortho_alignment()
    # from the centre (200,200) to the right, 30% beyond the sphere's rim at x = 200 + 40*S = 360
    x_end = 200 + (160 / 0.7)
    res = project_strokes(m, al, [{"id": "clip", "points": [[200, 200], [x_end, 200]]}])
    lost = res.fraction_lost["clip"]
    assert abs(lost - 0.3) < 0.02
    assert any(w.code == "stroke-clipped" and "clip" in w.message for w in res.warnings)
    p = np.asarray(res.strokes3d["wrinkles"][0]["points3d"])
    assert p[:, 0].max() <= R_SPHERE + 1e-6


def test_more_than_half_lost_is_rejected():
    m = sphere()
    al = ortho_alignment()
    with pytest.raises(InputError) as ei:
        project_strokes(m, al, [{"id": "ok", "points": [[190, 200], [210, 200]]},
                                {"id": "mostly_off", "points": [[340, 200], [398, 200]]}])
    codes = {p.code for p in ei.value.problems}
    assert codes == {"stroke-off-scan"}
    assert len(ei.value.problems) == 1 and "wrinkle mostly_off loses" in ei.value.problems[0].message


def test_stroke_entirely_off_the_face_is_rejected():
    m = sphere()
    al = ortho_alignment()
    with pytest.raises(InputError) as ei:
        project_strokes(m, al, [{"id": "background", "points": [[5, 5], [60, 20]]}], customer="c042")
    (prob,) = ei.value.problems
    assert prob.code == "stroke-off-scan" and prob.customer == "c042" and "misses the scan entirely" in prob.message


def test_silhouette_crossing_keeps_the_longest_run():
    # a small sphere in front of a big one: a stroke starting on the small one, continuing on the big one
    big = sphere(40, (0, 0, 0))
    small = sphere(8, (0, 0, -60))
    m = trimesh.util.concatenate([big, small])
    al = ortho_alignment()
    # from the small sphere's centre (px 200) to the right: 8 mm on the small one, then 22 mm on the big one
    res = project_strokes(m, al, [{"id": "x", "points": [[200, 200], [200 + 30 * S, 200]]}])
    p = np.asarray(res.strokes3d["wrinkles"][0]["points3d"])
    assert np.allclose(np.linalg.norm(p, axis=1), 40, atol=0.2)  # only the part on the big sphere kept
    assert abs(res.fraction_lost["x"] - 8 / 30) < 0.03


def test_perspective_rays_through_the_camera_centre():
    m = sphere()
    cam = look_at([0, 0, -300], [0, 0, 0], [0, -1, 0], 800, W, H)
    al = AlignmentResult("perspective", "test", cam, cam.R, cam.t, 800 / 300, cam.K, (W, H), ["a"],
                         np.zeros((1, 2)), np.zeros((1, 3)))
    px = np.array([[200.0, 200.0], [250.0, 170.0], [150.0, 260.0]])
    face, pts = project_points(m, al, px)
    assert np.all(face >= 0)
    assert np.allclose(cam.project(pts), px, atol=1e-4)  # the hit reprojects onto its pixel
    assert np.all(pts[:, 2] < 0)  # near side
