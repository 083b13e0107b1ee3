"""layout: face forward, base on z = 0, centred, scaled, base none/flat/plinth, hollowing."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from wrinkleproc import inspect, layout, repair
from wrinkleproc.config import load_printers
from wrinkleproc.meshops import argsort_ints, union_ints, unique_ints


def _head_with_nose(up=(0.0, 1.0, 0.0), forward=(1.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """An ellipsoid 'head' (taller along ``up``) with a nose bump towards ``forward``."""
    s = trimesh.creation.icosphere(4, radius=1.0)
    up, fw = np.asarray(up, float), np.asarray(forward, float)
    side = np.cross(fw, up)  # right-handed: side x forward = up
    basis = np.vstack([side, fw, up])  # local x, y=forward, z=up -> scan
    local = s.vertices * [70.0, 80.0, 110.0]
    nose = np.exp(-((local[:, 0] / 15) ** 2 + (local[:, 2] / 20) ** 2)) * (local[:, 1] > 0) * 25.0
    local[:, 1] += nose
    return trimesh.Trimesh(local @ basis, s.faces, process=False)


def test_face_forward_up_z_scaled_and_centred():
    head = _head_with_nose(up=(0, 1, 0), forward=(1, 0, 0))
    out, res = layout.layout_for_print(head, height_mm=80.0, base="flat", up=(0, 1, 0), forward=(1, 0, 0))
    lo, hi = out.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-6)
    assert hi[2] - lo[2] == pytest.approx(80.0, rel=1e-5)
    assert np.allclose(0.5 * (lo[:2] + hi[:2]), 0.0, atol=1e-4)
    # the nose (furthest point forward in the scan) ends at the most negative y
    nose_scan = head.vertices[np.argmax(head.vertices[:, 0])]
    nose_print = layout.apply_transform(nose_scan[None], res.scan_to_print)[0]
    assert nose_print[1] == pytest.approx(lo[1], abs=1e-3)
    assert np.allclose(res.forward, [1, 0, 0]) and np.allclose(res.up, [0, 1, 0])
    # flat base: faces at z = 0 face straight down and cover a real footprint
    base = out.triangles_center[:, 2] < 1e-6
    assert np.allclose(out.face_normals[base], [0, 0, -1], atol=1e-6)
    assert out.area_faces[base].sum() > 100.0
    assert repair.prove(out.vertices, out.faces) == {**repair.prove(out.vertices, out.faces), "status": "NoError", "shells": 1}


def test_scan_to_print_maps_every_vertex_with_base_none():
    head = _head_with_nose()
    out, res = layout.layout_for_print(head, scale=0.5, base="none", up=(0, 1, 0), forward=(1, 0, 0))
    assert res.scale == 0.5
    mapped = layout.apply_transform(head.vertices, res.scan_to_print)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(out.vertices).query(mapped)
    assert d.max() < 1e-3  # float32 inside manifold3d
    m = np.asarray(res.scan_to_print)
    assert np.allclose(m[:3, :3] @ m[:3, :3].T, 0.25 * np.eye(3))  # rotation times uniform scale
    assert np.linalg.det(m[:3, :3]) > 0  # no mirror image


def test_up_inferred_from_flat_neck_base():
    s = trimesh.creation.icosphere(4, radius=80.0)
    open_head = trimesh.Trimesh(s.vertices, s.faces[s.triangles_center[:, 1] > -50], process=True)  # neck along -y
    solid, rep = repair.repair_mesh(open_head)
    out, res = layout.layout_for_print(solid, height_mm=50.0, base="flat")
    assert np.allclose(res.up, [0, 1, 0], atol=1e-6)
    assert "cut" not in " ".join(res.notes)  # repair's neck base is already flat: no second cut


def test_plinth_is_one_solid_under_the_figurine():
    head = _head_with_nose(up=(0, 0, 1), forward=(0, -1, 0))
    out, res = layout.layout_for_print(head, height_mm=100.0, base="plinth", up=(0, 0, 1), forward=(0, -1, 0))
    proof = repair.prove(out.vertices, out.faces)
    assert proof["status"] == "NoError" and proof["shells"] == 1
    assert out.bounds[1, 2] - out.bounds[0, 2] == pytest.approx(100.0, rel=1e-4)
    low = out.vertices[out.vertices[:, 2] < 1e-6]
    # the plinth is wider than the head's cut footprint and round
    assert np.ptp(low[:, 0]) == pytest.approx(np.ptp(low[:, 1]), rel=0.02)


def test_hollow_walls_and_escape_holes():
    prof = load_printers()["sandstone_color"]
    head = _head_with_nose(up=(0, 0, 1), forward=(0, -1, 0))
    solid, _ = layout.layout_for_print(head, height_mm=80.0, base="flat", up=(0, 0, 1), forward=(0, -1, 0))
    out, res = layout.layout_for_print(head, height_mm=80.0, base="flat", hollow=True, profile=prof,
                                       up=(0, 0, 1), forward=(0, -1, 0))
    assert res.hollow["escape_holes"] == prof["hollow"]["escape_holes"]
    assert res.volume_mm3 < 0.6 * solid.volume
    rep = inspect.inspect_mesh(out, prof, printer="sandstone_color", self_intersections=False)
    assert rep.check("shells").status == "pass"
    assert rep.check("sealed_voids").status == "pass"  # the cavity is open through the base
    t = rep.thickness[np.isfinite(rep.thickness)]
    # walls at the profile's hollow wall: the bulk of the skin measures >= the wall
    assert np.percentile(t, 10) >= 0.9 * prof["hollow"]["wall_mm"]


def test_hollow_refused_when_profile_forbids():
    prof = load_printers()["polyjet_color"]
    out, res = layout.layout_for_print(_head_with_nose(), height_mm=60.0, hollow=True, profile=prof, up=(0, 1, 0))
    assert res.hollow["removed_mm3"] == 0.0 and "not hollowed" in res.hollow["note"]


@pytest.mark.parametrize("kwargs", [{"scale": -1.0}, {"height_mm": 0.0}, {"base": "pedestal"}])
def test_bad_parameters(kwargs):
    with pytest.raises(layout.LayoutError):
        layout.layout_for_print(_head_with_nose(), up=(0, 1, 0), **kwargs)


def test_layout_settings_from_config():
    from wrinkleproc.config import load_config

    cfg = load_config(overrides={"print": {"plinth_height_mm": 10.0}})
    s = layout.layout_settings(cfg)
    assert s["plinth_height_mm"] == 10.0 and s["height_mm"] == cfg["print"]["height_mm"]
    out, res = layout.layout_for_print(_head_with_nose(up=(0, 0, 1), forward=(0, -1, 0)), base="plinth",
                                       up=(0, 0, 1), forward=(0, -1, 0), settings=s)
    assert res.height_mm == pytest.approx(cfg["print"]["height_mm"], rel=1e-4)
    assert "plinth 10.0 mm" in " ".join(res.notes)


def test_hollow_with_plinth_keeps_escape_holes_open():
    prof = load_printers()["sandstone_color"]
    head = _head_with_nose(up=(0, 0, 1), forward=(0, -1, 0))
    out, res = layout.layout_for_print(head, height_mm=80.0, base="plinth", hollow=True, profile=prof,
                                       up=(0, 0, 1), forward=(0, -1, 0))
    rep = inspect.inspect_mesh(out, prof, self_intersections=False)
    assert res.hollow["removed_mm3"] > 0
    assert rep.check("sealed_voids").status == "pass" and rep.check("shells").status == "pass"


def test_already_flat_solid_skips_manifold3d_with_the_same_result(monkeypatch):
    """A closed solid that stands flat (no cut, no plinth, no hollowing) is laid out without a
    manifold3d round trip: the same triangles, the float32 positions manifold3d would have stored
    (the same set of vertex rows), the same volume; an open one still goes to manifold3d and is
    refused with its reason."""
    solid = trimesh.creation.cylinder(radius=30.0, height=80.0, sections=96)
    fast, res = layout.layout_for_print(solid, height_mm=60.0, base="flat", up=(0, 0, 1), forward=(0, -1, 0))
    calls = []
    real = layout._manifold_layout
    monkeypatch.setattr(layout, "_manifold_layout", lambda *a, **k: calls.append(1) or real(*a, **k))
    monkeypatch.setattr(layout, "closed_oriented", lambda f: False)  # force the manifold3d path
    slow, res_slow = layout.layout_for_print(solid, height_mm=60.0, base="flat", up=(0, 0, 1), forward=(0, -1, 0))
    assert calls and res.notes == res_slow.notes == []
    assert len(fast.faces) == len(slow.faces)
    rows = lambda m: np.unique(np.asarray(m.vertices), axis=0)  # noqa: E731 - manifold3d may reorder vertices
    assert np.array_equal(rows(fast), rows(slow))
    assert res.volume_mm3 == pytest.approx(res_slow.volume_mm3, rel=1e-6)
    assert res.scan_to_print == res_slow.scan_to_print
    monkeypatch.undo()
    open_solid = trimesh.Trimesh(solid.vertices, solid.faces[1:], process=False)
    with pytest.raises(layout.LayoutError, match="closed, outward-oriented"):
        layout.layout_for_print(open_solid, height_mm=60.0, base="flat", up=(0, 0, 1), forward=(0, -1, 0))


def test_closed_oriented_is_every_edge_twice_once_each_way():
    from wrinkleproc.meshops import closed_oriented

    F = np.asarray(trimesh.creation.icosphere(3).faces)
    assert closed_oriented(F)
    assert not closed_oriented(F[1:])                                  # a hole
    assert not closed_oriented(np.vstack([F[:1, ::-1], F[1:]]))        # one face flipped
    assert not closed_oriented(np.vstack([F, F[:1]]))                  # a face twice
    assert closed_oriented(np.vstack([F, F + F.max() + 1]))


def test_unique_ints_is_np_unique_by_one_sort():
    """The stages' distinct indices (numpy's hash-based np.unique is far slower on them): the same
    sorted values and dtype as np.unique, for face corners in order and shuffled, wide keys with
    negatives, 2-D input, one value, none."""
    rng = np.random.default_rng(3)
    F = np.asarray(trimesh.creation.icosphere(4).faces)
    for a in (F, rng.permutation(F.ravel()), rng.integers(-2**40, 2**40, 5000), np.array([[3, 3], [1, 2]]),
              np.array([5, 5, 5], dtype=np.int32), np.array([7]), np.zeros(0, dtype=np.int64)):
        got, want = unique_ints(a), np.unique(a)
        assert got.dtype == want.dtype and np.array_equal(got, want)
    assert np.array_equal(union_ints(F[:10], F[5:20]), np.union1d(F[:10], F[5:20]))


def test_argsort_ints_is_the_stable_argsort():
    """The crossing test's and the thin regions' groupings rely on the stable order (ties by
    position): the same permutation as np.argsort(kind="stable") for face corners (many ties),
    shuffled, small dtypes, and the cases that cannot be packed (negatives, values too wide for
    the positions' bits, 64-bit hashes), which take the stable argsort itself."""
    rng = np.random.default_rng(5)
    F = np.asarray(trimesh.creation.icosphere(4).faces)
    cases = (F.ravel(), rng.permutation(F.ravel()), F.ravel().astype(np.int32), F.ravel().astype(np.uint16),
             rng.integers(0, 3, 10_000), rng.integers(-5, 5, 1000), rng.integers(0, 2**62, 1000),
             rng.integers(0, 2**63, 1000, dtype=np.uint64), np.array([4, 4]), np.array([7]), np.zeros(0, dtype=np.int64))
    for a in cases:
        got, want = argsort_ints(a), np.argsort(a, kind="stable")
        assert np.array_equal(got, want), a.dtype
