"""Print preparation (issue 12): relief gain, thin-wall thickening, triangle budget.

Measured geometry against analytic expectations: gained grooves measured on the mesh,
wall thickness by rays, manifold3d proofs, unchanged faces compared bit for bit, the
deviation of the decimation against pymeshlab's Hausdorff distance."""

from __future__ import annotations

import manifold3d as m3
import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from wrinkleproc import boxunion, decimate, embree, inspect, layout, meshio, meshops, proximity, relief, repair, thicken
from wrinkleproc.carving import Wrinkle3D, carve_mesh
from wrinkleproc.config import load_printers
from wrinkleproc.meshlab import hausdorff
from wrinkleproc.meshops import (cut_by_plane, faces_in, from_manifold, from_manifold64, prove, signed_volumes, submesh,
                                 to_manifold64)
from wrinkleproc.proximity import point_triangle_distance

PRINTERS = load_printers()
SAND = PRINTERS["sandstone_color"]
FACE_D = np.array([0.5, 0.4, 0.3, 0.35, 0.35, 0.8])
FACE_W = np.array([1.4, 1.2, 1.0, 0.9, 0.9, 2.4])


def _solid(man: m3.Manifold) -> trimesh.Trimesh:
    v, f = from_manifold(man)
    return trimesh.Trimesh(v, f, process=False)


# --------------------------------------------------------------------------- relief gain


def test_lift_rule_reaches_the_minimum_keeps_order_and_clearance():
    s, dmin, wmin, margin = 0.43, 0.5, 0.5, 0.15
    p = relief.plan_gains(FACE_D, FACE_W, s, dmin, wmin, max_gain=5.0, margin=margin)
    printed = s * p["gain"] * FACE_D
    width = s * p["width_gain"] * FACE_W
    T = dmin * (1 + margin)
    assert (p["gain"] >= 1).all() and (p["gain"] <= 5.0 + 1e-12).all()
    assert printed.min() == pytest.approx(T, rel=1e-9)          # the shallowest lands on the target
    assert (printed >= T - 1e-12).all()
    # deeper on the face stays deeper on the print, by the face difference times s
    i, j = np.argmin(FACE_D), np.argmax(FACE_D)
    assert printed[j] - printed[i] == pytest.approx(s * (FACE_D[j] - FACE_D[i]), rel=1e-9)
    order = np.argsort(FACE_D, kind="stable")
    assert (np.diff(printed[order]) >= -1e-12).all()
    assert (width >= wmin * (1 + margin) - 1e-12).all() and (width >= 1.5 * printed - 1e-12).all()


def test_random_depths_keep_their_order():
    rng = np.random.default_rng(3)
    for _ in range(200):
        d = rng.uniform(0.05, 1.2, rng.integers(1, 12))
        w = d * rng.uniform(1.5, 5, len(d))
        s = rng.uniform(0.1, 1.0)
        p = relief.plan_gains(d, w, s, 0.5, 0.5, max_gain=float(rng.uniform(3, 5)))
        printed = s * p["gain"] * d
        o = np.argsort(d)
        strictly = np.diff(d[o]) > 1e-9
        assert (np.diff(printed[o])[strictly] > 0).all()


def test_cap_reports_the_size_at_which_it_would_show():
    w = Wrinkle3D("faint", np.array([[0.0, 0, 0], [20, 0, 0]]), depth_mm=0.1, width_mm=0.8)
    res = relief.plan_relief([w], 0.4, SAND, {"max_gain": 4.0}, print_height_mm=100.0)
    g = res.wrinkles[0]
    assert g.gain == pytest.approx(4.0) and g.limited_by == "max_gain" and not g.shows
    assert g.printed_depth_mm == pytest.approx(0.4 * 4.0 * 0.1)
    # at the reported size the capped groove reaches the minimum exactly
    assert g.shows_at_scale * 4.0 * 0.1 == pytest.approx(SAND["min_engraved_depth_mm"])
    assert g.shows_at_height_mm == pytest.approx(100.0 * g.shows_at_scale / 0.4)


def test_a_gain_that_folds_the_surface_is_given_back():
    """A 1 mm groove on a 2 mm sphere carves cleanly; gained x3 (3 mm, deeper than the sphere is
    round) it turns the surface over.  relief.unfold carves again with the gain given back -- half,
    then all -- until nothing folds, marks the wrinkle ``fold`` and lists what it gave back; on a
    20 mm sphere the same gain folds nothing and the plan is carved once, as planned."""
    th = np.linspace(-0.5, 0.5, 25)
    prof = {**SAND, "min_engraved_depth_mm": 3.0 / 1.15, "min_engraved_width_mm": 0.1}
    for radius, folds in ((2.0, True), (20.0, False)):
        ico = trimesh.creation.icosphere(subdivisions=4, radius=radius)
        w = Wrinkle3D("equator", radius * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)]),
                      depth_mm=1.0, width_mm=1.0)
        plan = relief.plan_relief([w], 1.0, prof, {"max_gain": 5.0})
        assert plan.wrinkles[0].gain == pytest.approx(3.0)
        calls = []

        def carve(ws):
            calls.append([x.depth_mm for x in ws])
            return carve_mesh(ico, ws)

        res, mesh, cres, given_back = relief.unfold(plan, [w], carve)
        assert cres.wrinkles[0].folded_faces == 0
        if folds:
            assert calls[0] == [pytest.approx(3.0)] and len(calls) >= 2
            assert given_back[0][:3] == ("equator", pytest.approx(3.0), plan.wrinkles[0].width_gain)
            assert given_back[0][3] > 0
            g = res.wrinkles[0]
            assert g.limited_by == "fold" and 1.0 <= g.gain < 3.0
            assert calls[-1] == [pytest.approx(g.carved_depth_mm)]
            assert int(inspect.self_intersecting_faces_since(mesh.vertices, mesh.faces, None).sum()) == 0
        else:
            assert len(calls) == 1 and given_back == [] and res is plan


def test_modes_off_and_fixed():
    ws = [Wrinkle3D(f"w{i}", np.array([[0.0, 0, 0], [20, 0, 0]]), depth_mm=d, width_mm=w)
          for i, (d, w) in enumerate(zip(FACE_D, FACE_W))]
    off = relief.plan_relief(ws, 0.43, SAND, {"mode": "off"})
    assert all(g.gain == 1 and g.width_gain == 1 for g in off.wrinkles) and not off.changed
    assert [w.depth_mm for w in off.apply(ws)] == list(FACE_D)
    fixed = relief.plan_relief(ws, 0.43, SAND, relief.relief_settings({}, 2.5))
    assert all(g.gain == pytest.approx(2.5) and g.width_gain >= 2.5 for g in fixed.wrinkles)
    assert relief.parse_mode(False) == "off" and relief.parse_mode("auto") == "auto"
    with pytest.raises(ValueError):
        relief.parse_mode(0.5)


def test_wall_limit_on_a_thin_slab():
    """A 3 mm slab: the carved depth may not exceed 30 % of it anywhere along the line."""
    slab = _solid(m3.Manifold.cube((60, 40, 3), center=True))
    slab = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(slab.vertices, slab.faces, 1.0), process=False)
    w = Wrinkle3D("w", np.array([[-20.0, 0, 1.5], [20, 0, 1.5]]), depth_mm=0.3, width_mm=1.0, A=20, B=80)
    allow, thin = relief.wall_limits(slab, [w], 0.3)
    assert thin[0] == pytest.approx(3.0, rel=1e-6)
    assert allow[0] == pytest.approx(0.9, rel=1e-6)   # 0.3 x 3 mm where the DAF is 1
    res = relief.plan_relief([w], 0.2, SAND, {}, mesh=slab)   # would need a gain of ~9.6
    g = res.wrinkles[0]
    assert g.limited_by in ("wall", "max_gain") and g.carved_depth_mm <= 0.9 + 1e-9


def test_gained_groove_measured_within_10_percent_of_target():
    """Gain -> carve the gained wrinkle -> scale to print -> measure the groove by rays."""
    R, s = 60.0, 0.4
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=R)
    th = np.radians(np.linspace(-12, 12, 40))
    pts = np.column_stack([R * np.sin(th), np.zeros_like(th), R * np.cos(th)])
    w = Wrinkle3D("forehead", pts, depth_mm=0.3, width_mm=1.0)
    res = relief.plan_relief([w], s, SAND, {}, mesh=sphere)
    g = res.wrinkles[0]
    assert g.gain > 3 and g.shows
    carved, _ = carve_mesh(sphere, res.apply([w]))
    printed = trimesh.Trimesh(np.asarray(carved.vertices) * s, carved.faces, process=False)
    m = inspect.measure_groove(printed, pts * s, g.printed_width_mm)
    assert m["depth_mm"] == pytest.approx(g.printed_depth_mm, rel=0.10)
    assert m["width_mm"] == pytest.approx(g.printed_width_mm, rel=0.10)
    assert m["depth_mm"] >= SAND["min_engraved_depth_mm"]


# --------------------------------------------------------------------------- thickening

PROFILE_2MM = {"min_wall_mm": 2.0, "warn_wall_mm": 2.0}


def _fin_part(t=0.5):
    block = m3.Manifold.cube((30, 30, 10))
    fin = m3.Manifold.cube((20, t, 15)).translate((5, 15 - t / 2, 9))
    return _solid(block + fin)


def test_thin_fin_thickened_to_target_rest_unchanged():
    part = _fin_part(0.5)
    v0, f0 = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, 2.0)  # faces far from the fin exist
    part = trimesh.Trimesh(v0, f0, process=False)
    v, f, res = thicken.thicken(v0, f0, scale=1.0, profile=PROFILE_2MM, settings={"margin": 0.15, "pitch_frac": 0.2})
    assert res.changed and res.thin_area_mm2 > 500 and res.thinnest_mm == pytest.approx(0.5, rel=0.02)
    proof = prove(v, f)
    assert proof["status"] == "NoError" and proof["shells"] == 1
    out = trimesh.Trimesh(v, f, process=False)
    rep = inspect.inspect_mesh(out, PROFILE_2MM | {"build_volume_mm": [500, 500, 500]}, self_intersections=False)
    assert rep.check("min_wall_thickness").status == "pass", rep.check("min_wall_thickness").message
    # the fin grew to ~2.3 mm: added volume ~ (2.3 - 0.5) x 20 x 14 (above the block) plus rounded rims
    assert 1.8 * 20 * 14 * 0.95 < res.added_volume_mm3 < 1.8 * 20 * 14 * 1.5
    # away from the fin the surface is exactly where it was (manifold3d may merge coplanar
    # triangles of the flat block, so compare surfaces, not triangles)
    far = np.abs(part.triangles[:, :, 1] - 15).min(axis=1) > 5
    _, dist, _ = trimesh.proximity.closest_point(out, part.triangles_center[far])
    assert dist.max() < 1e-9
    assert res.kept_faces[far].mean() > 0.95


def test_thicken_leaves_thick_solids_and_off_mode_alone():
    cube = _solid(m3.Manifold.cube((20, 20, 20)))
    v0, f0 = np.asarray(cube.vertices), np.asarray(cube.faces)
    v, f, res = thicken.thicken(v0, f0, scale=1.0, profile=PROFILE_2MM)
    assert not res.changed and v is not None and np.array_equal(f, f0)
    part = _fin_part(0.5)
    v, f, res = thicken.thicken(np.asarray(part.vertices), np.asarray(part.faces), scale=1.0, profile=PROFILE_2MM,
                                settings={"mode": "off"})
    assert not res.changed and len(f) == len(part.faces)


def test_thickening_stays_above_the_base():
    """A thin fin standing on the build plate: the slab must not reach below z = 0."""
    fin = _solid(m3.Manifold.cube((8, 0.6, 6)) + m3.Manifold.cube((8, 8, 2)).translate((0, -3.7, 0)))
    v, _, res = thicken.thicken(np.asarray(fin.vertices), np.asarray(fin.faces), scale=1.0, profile=PROFILE_2MM,
                                up=np.array([0.0, 0, 1]), settings={"pitch_frac": 0.25})
    assert res.changed and v[:, 2].min() >= -1e-9


def test_cut_by_plane_is_manifold3d_trim_and_touches_only_the_faces_across():
    """The local plane cut (thickening's patches, the base cut) against manifold3d's
    trim_by_plane of the whole solid: same volume, one closed shell; faces on the kept side
    kept with their indices, faces on the other side gone; a box of six cuts too."""
    solid = m3.Manifold.sphere(10, 48) + m3.Manifold.sphere(6, 40).translate((12, 0, 0))
    v, f = from_manifold64(solid)
    for normal, offset in [((0, 0, 1), 2.0), ((1, 0.3, 0.2), 1.0), ((1, 0, 0), 11.0), ((0, -1, 0), -25.0)]:
        vc, fc, _ = cut_by_plane(v, f, normal, offset)
        n = np.asarray(normal, float) / np.linalg.norm(normal)
        above = (v[f] @ n > offset).all(axis=1)
        assert faces_in(f[above], fc, len(vc)).all() and not faces_in(f[(v[f] @ n < offset).all(axis=1)], fc, len(vc)).any()
        assert np.array_equal(vc[: len(v)], v)
        pv, pf = submesh(vc, fc, slice(None))
        proof = prove(pv, pf)
        ref = solid.trim_by_plane(normal, offset).volume() if offset > -20 else solid.volume()
        assert proof["status"] == "NoError" and proof["shells"] == 1
        assert signed_volumes(pv, pf)[0] == pytest.approx(ref, rel=1e-9)
    vc, fc = v, f
    for normal, offset in [((1, 0, 0), -3), ((-1, 0, 0), -14), ((0, 1, 0), -4), ((0, -1, 0), -5), ((0, 0, 1), -3), ((0, 0, -1), -7)]:
        vc, fc, _ = cut_by_plane(vc, fc, normal, offset)
    pv, pf = submesh(vc, fc, slice(None))
    box = solid ^ m3.Manifold.cube((17, 9, 10)).translate((-3, -4, -3))
    assert prove(pv, pf)["shells"] == 1 and signed_volumes(pv, pf)[0] == pytest.approx(box.volume(), rel=1e-9)


def test_box_patch_is_the_solid_inside_the_box():
    """The union's patch (six plane cuts of a strip, the faces no cut needs dropped first) is
    the solid inside the box: one closed shell with manifold3d's volume of solid ∩ box, the
    input's faces strictly inside the box kept as they are."""
    solid = m3.Manifold.sphere(10, 96) + m3.Manifold.sphere(6, 64).translate((12, 0, 0))
    v, f = from_manifold64(solid)
    lo, hi = np.array([4.0, -3.1, -2.7]), np.array([15.3, 4.9, 4.1])
    assert boxunion._never_cut(v, f, lo, hi, [0, 1, 2]).mean() > 0.25  # the shortcut is exercised
    vc, fc, _, used = boxunion.box_patch(v, f, lo, hi)
    pv, pf = submesh(vc, fc, slice(None))
    proof = prove(pv, pf)
    box = solid ^ m3.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))
    assert proof["status"] == "NoError" and proof["shells"] == 1
    assert signed_volumes(pv, pf)[0] == pytest.approx(box.volume(), rel=1e-9)
    inner = np.all((v[f] > lo) & (v[f] < hi), axis=(1, 2))
    g = np.where(fc < len(used), used[np.minimum(fc, len(used) - 1)], -1)  # patch faces in input vertices
    assert inner.any() and faces_in(f[inner], g, len(v)).all()


def test_box_patch_with_a_vertex_on_a_box_plane():
    """A vertex a hair beyond a box plane (an icosphere's at x = -5 - 9e-16): cut_by_plane moves
    the plane off it, outwards, so the faces around it reach the cut; the strip must hold them
    (it raised, its section not closed, before).  One closed shell with the volume of solid ∩ box."""
    s = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    for lo, hi in (([-5.0, -5, -5], [5.0, 5, 5]), ([0.0, 0, 0], [10.0, 10, 10])):
        lo, hi = np.array(lo), np.array(hi)
        vc, fc, _, _ = boxunion.box_patch(v, f, lo, hi)
        pv, pf = submesh(vc, fc, slice(None))
        box = to_manifold64(v, f) ^ m3.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))
        assert prove(pv, pf)["shells"] == 1 and signed_volumes(pv, pf)[0] == pytest.approx(box.volume(), rel=1e-9)
    across = np.flatnonzero((v[f][:, :, 0] > 0.1).any(axis=1) & (v[f][:, :, 0] < -0.1).any(axis=1))
    with pytest.raises(ValueError, match="not closed loops"):  # open at the plane: a clear error, no garbage
        cut_by_plane(v, np.delete(f, across[0], axis=0), np.array([1.0, 0, 0]), 0.0)


def test_local_union_is_the_whole_solid_union(monkeypatch):
    """Each slab is united with a patch of the solid around it and spliced in: the result
    is the one the whole-solid union gives (same volume added, same faces kept, one
    closed shell), and the faces away from the slab keep their vertices bit for bit."""
    part = _fin_part(0.5)
    v0, f0 = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, 2.0)
    st = {"passes": 1, "pitch_frac": 0.25}
    v, f, local = thicken.thicken(v0, f0, scale=1.0, profile=PROFILE_2MM, settings=st)
    monkeypatch.setattr(thicken, "unite_locally", lambda *a, **k: None)
    vw, fw, whole = thicken.thicken(v0, f0, scale=1.0, profile=PROFILE_2MM, settings=st)
    assert local.changed and whole.changed
    assert local.added_volume_mm3 == pytest.approx(whole.added_volume_mm3, rel=1e-9)
    assert signed_volumes(v, f)[0] - signed_volumes(v0, f0)[0] == pytest.approx(local.added_volume_mm3, rel=1e-9)
    assert np.array_equal(local.kept_faces, whole.kept_faces)
    for vv, ff in ((v, f), (vw, fw)):
        proof = prove(vv, ff)
        assert proof["status"] == "NoError" and proof["shells"] == 1
    far = np.abs(v0[f0][:, :, 1] - 15).min(axis=1) > 5
    kept = np.unique(f0[far])
    assert len(np.unique(np.vstack([np.unique(v, axis=0), v0[kept]]), axis=0)) == len(np.unique(v, axis=0))


def _rays_through(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n rays (not a multiple of 16): half from inside the mesh's box, half from outside
    aimed at it; some miss."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    o = np.vstack([rng.uniform(lo, hi, (n // 2, 3)), rng.uniform(lo - 20, hi + 20, (n - n // 2, 3))])
    d = rng.normal(size=(n, 3))
    d[n // 2:] = rng.uniform(lo, hi, (n - n // 2, 3)) - o[n // 2:] + rng.normal(scale=5.0, size=(n - n // 2, 3))
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_embree_scene_hits_what_embreex_hits():
    """The scene handed to Embree as arrays (ctypes, packets of 16 on two threads) finds the
    face embreex's own scene finds, ray for ray, hits and misses."""
    part = _fin_part(0.5)
    v, f = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, 0.8)
    mesh = trimesh.Trimesh(v, f, process=False)
    o, d = _rays_through(mesh, 20_011, 3)
    fast, ref = embree.Scene(v, f), embree.Scene(v, f, embreex=True)
    assert fast._lib is not None  # this platform has the library: the ctypes path is the one tested
    hit = fast.first_hit(o, d)
    assert np.array_equal(hit, ref.first_hit(o, d))
    assert 0.1 < (hit < 0).mean() < 0.9 and len(np.unique(hit[hit >= 0])) > 1000
    assert len(fast.first_hit(o[:0], d[:0])) == 0 and np.array_equal(fast.first_hit(o[:5], d[:5]), hit[:5])
    # cut off at a distance per ray (the self-intersection test's edge rays): the same face and
    # distance as embreex's run(dists=..., output=1); a miss keeps its far end
    far = np.random.default_rng(4).uniform(0.1, 20.0, len(o)).astype(np.float32)
    prim, tfar = fast.cast(o, d, far)
    ref_prim, ref_tfar = ref.cast(o, d, far)
    assert np.array_equal(prim, ref_prim) and np.array_equal(tfar, ref_tfar)
    assert 0.1 < (prim >= 0).mean() < (hit >= 0).mean() and np.array_equal(tfar[prim < 0], far[prim < 0])


def test_intersector_answers_what_trimeshs_embree_intersector_answers():
    """Every ray query the pipeline makes (first hits, every hit with locations, Embree's own
    distance and barycentrics for the previews) gives what trimesh's embreex intersector
    gives, ray for ray, over more rays than one packet buffer holds; the intersector is the
    mesh's own (``mesh.ray``, one scene for every caller) and dropping the mesh's caches
    frees its scene."""
    part = _fin_part(0.5)
    v, f = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, 0.8)
    mesh = trimesh.Trimesh(v, f, process=False)
    o, d = _rays_through(mesh, embree._CHUNK_RAYS + 4_321, 5)
    ref, ours = RayMeshIntersector(mesh), embree.intersector(mesh)
    assert ours is mesh.ray and embree.intersector(mesh) is ours and isinstance(ours._scene.scene, embree.Scene)
    first = ours.intersects_first(o, d)
    assert np.array_equal(first, ref.intersects_first(o, d)) and 0.1 < (first < 0).mean() < 0.9
    got, want = ours.intersects_id(o, d, multiple_hits=True, return_locations=True), \
        ref.intersects_id(o, d, multiple_hits=True, return_locations=True)
    assert len(got[0]) > len(o) // 2 and all(np.array_equal(a, b) for a, b in zip(got, want))
    a, b = ours._scene.run(o.astype(np.float32), d.astype(np.float32), output=1), \
        ref._scene.run(o.astype(np.float32), d.astype(np.float32), output=1)
    hit = np.asarray(b["primID"]) >= 0
    assert np.array_equal(a["primID"], b["primID"])
    for key in ("tfar", "u", "v"):
        assert np.array_equal(a[key][hit], np.asarray(b[key])[hit]), key
    meshio.drop_caches(mesh)
    assert "_scene" not in ours._cache.cache


def test_rays_on_one_thread_or_two_answer_the_same(monkeypatch):
    """Scene.cast_uv casts its first rays on the calling thread and the rest on one thread or two
    as their cost says (benchmarks/bench_rays.py): forced either way, over the probe, several
    packet buffers and a last partial packet, every face, distance and (u, v) is the same, and
    the same as every ray cast alone in a batch of its own."""
    part = _fin_part(0.5)
    v, f = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, 0.8)
    scene = embree.Scene(np.asarray(v, dtype=np.float32), f)
    n = 2 * embree._CHUNK_RAYS + embree._PROBE_RAYS + 7
    o, d = _rays_through(trimesh.Trimesh(v, f, process=False), n, 11)
    o, d = o.astype(np.float32), d.astype(np.float32)
    far = np.random.default_rng(2).uniform(0.5, 30.0, n).astype(np.float32)
    answers = []
    for us in (float("inf"), 0.0):  # never two threads; always
        monkeypatch.setattr(embree, "_TWO_THREADS_US", us)
        answers.append(scene.cast_uv(o, d, far))
    assert all(np.array_equal(a, b) for a, b in zip(*answers))
    prim = answers[0][0]
    assert len(prim) == n and 0.1 < (prim >= 0).mean() < 0.9
    some = np.random.default_rng(3).choice(n, 50, replace=False)
    alone = [scene.cast_uv(o[i:i + 1], d[i:i + 1], far[i:i + 1]) for i in some]
    for k in range(4):
        assert np.array_equal(np.concatenate([a[k] for a in alone]), answers[1][k][some]), k


@pytest.mark.shared
def test_thickening_rays_are_the_inspections(shared_meshes):
    """The thickness rays (``inspect.thickness_rays``: Embree's face, then the plane
    intersection) read what trimesh's ``intersects_location`` reads, face for face, bit for
    bit: in the inspection's shared scene (``inspect.face_thickness``) and in thickening's
    scene built from the arrays."""
    from wrinkleproc.embree import intersector

    def reference(tm, faces=None):  # the rule through trimesh's own ray query
        idx = np.arange(len(tm.faces)) if faces is None else faces
        normals, centres = tm.face_normals, tm.triangles_center
        origins = centres[idx] - normals[idx] * (1e-4 * tm.scale)
        locs, ray, tri = intersector(tm).intersects_location(origins, -normals[idx], multiple_hits=False)
        out = np.full(len(tm.faces), np.nan)
        src = idx[ray]
        ok = np.einsum("ij,ij->i", normals[tri], -normals[src]) >= 0.3
        out[src[ok]] = np.linalg.norm(locs[ok] - centres[src[ok]], axis=1)
        return out

    for mesh in (_fin_part(0.5), meshio.load_mesh(shared_meshes / "hrtf_head.ply")):
        v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
        normals, _ = meshops.face_normals_areas(v, f)
        tm = trimesh.Trimesh(v, f, face_normals=normals, process=False)
        ref = reference(tm)
        np.testing.assert_array_equal(inspect.face_thickness(tm), ref)
        rs = inspect.ray_scene(v, f, normals, v[f].mean(axis=1))
        np.testing.assert_array_equal(inspect.thickness_rays(rs), ref)
        some = np.arange(0, len(f), 7)
        np.testing.assert_array_equal(inspect.thickness_rays(rs, some), reference(tm, some))
        np.testing.assert_array_equal(inspect.face_thickness(tm, faces=some), reference(tm, some))
        assert np.isfinite(ref).mean() > 0.5


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("name,units,up,profiles", [
    ("hrtf_head.ply", 1.0, (0, 0, 1), None),                            # every profile
    ("nefertiti-lowres.obj", 1.0, (0, 1, 0), ("sandstone_color",)),     # the default order's, 2 mm walls:
    ("max-planck.obj", 250.0, (0, 1, 0), ("sandstone_color",))])        # the thickest walls asked for
def test_real_heads_at_100mm_on_every_profile(shared_meshes, name, units, up, profiles):
    """Acceptance 2: no thin-wall failure after thickening where it can fix it, surface
    outside the thickened regions bit-identical, one solid.  One head on every profile; the
    others on the default order's profile (sandstone, the thickest minimum wall: the others'
    thin spots are a subset of its) to keep the suite's time."""
    mesh = meshio.load_mesh(shared_meshes / name)
    mesh.vertices = np.asarray(mesh.vertices) * units
    solid, _ = repair.repair_mesh(mesh, customer="t", file=name)
    up = np.asarray(up, float)
    cut, _ = layout.cut_flat_base(solid, base="flat", up=up)
    for pname, prof in PRINTERS.items():
        if profiles is not None and pname not in profiles:
            continue
        s = layout.print_scale(cut, height_mm=100.0, base="flat", up=up)
        v, f, res = thicken.thicken(np.asarray(cut.vertices), np.asarray(cut.faces), scale=s, profile=prof, up=up)
        proof = prove(v, f)
        assert proof["status"] == "NoError" and proof["shells"] == 1, (pname, proof)
        out, lay = layout.layout_for_print(trimesh.Trimesh(v, f, process=False), height_mm=100.0, profile=prof, up=up)
        assert lay.scale == pytest.approx(s, rel=0.01)
        wall = inspect.inspect_mesh(out, prof, self_intersections=False).check("min_wall_thickness")
        assert wall.status != "fail", (name, pname, wall.message, res.notes)
        kept = res.kept_faces
        assert faces_in(np.asarray(cut.faces)[kept], np.asarray(cut.faces), len(cut.vertices)).all()
        vv = np.unique(v, axis=0)
        orig = np.asarray(cut.vertices)[np.unique(np.asarray(cut.faces)[kept])]
        assert len(np.unique(np.vstack([vv, orig]), axis=0)) == len(vv)  # every kept vertex bit-exact in the output


@pytest.mark.shared
@pytest.mark.slow
def test_thickening_a_coarse_bust_leaves_no_wall_below_the_minimum(shared_meshes):
    """Demosthenes (16.7k triangles) at 100 mm, its base cut as the pipeline had it: the thickening
    left 0.0-0.5 mm² of wall under the minimum on sandstone, SLA and PolyJet (faces a whole-solid
    boolean re-triangulated from old vertices were never measured again; on sandstone all 8 passes
    chased the slabs' own rims, 16k -> 106k triangles), and the wall check failed the print."""
    mesh = meshio.load_mesh(shared_meshes / "demosthenes-low-res.obj")
    mesh.vertices = np.asarray(mesh.vertices) * 162.794373  # tests/fixtures/suggest: units to mm
    up = np.array([0.03980773, 0.98311828, -0.17858832])  # the up the pipeline found for it
    solid, _ = repair.repair_mesh(mesh, customer="t", file="demosthenes", up=up)
    for pname in ("sandstone_color", "sla_resin"):
        prof = PRINTERS[pname]
        thick, res = thicken.for_order(solid, {"height_mm": 100.0, "base": "flat"}, prof, {}, up)
        assert res.changed and not any("passes" in n for n in res.notes), res.notes
        out, _ = layout.layout_for_print(thick, height_mm=100.0, base="flat", profile=prof, up=up)
        wall = inspect.inspect_mesh(out, prof, self_intersections=False).check("min_wall_thickness")
        assert wall.status != "fail", (pname, wall.message)


# --------------------------------------------------------------------------- decimation


def test_triangle_limit_is_the_binding_one():
    assert decimate.triangle_limit({"max_triangles": 1_000_000, "max_file_mb": 64}) == 1_000_000
    assert decimate.triangle_limit({"max_triangles": 2_000_000, "max_file_mb": 10}) == (10_000_000 - 84) // 50


def test_decimation_meets_budget_protects_wrinkles_and_measures_deviation():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=40.0)   # 20,480 faces
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    line = np.array([[-10.0, 0, 38.7], [10.0, 0, 38.7]])
    prot = proximity.faces_near_lines(v, f, [(line, 3.0)])
    prof = {"max_triangles": 15_000, "max_file_mb": 64, "layer_mm": 0.2}
    v1, f1, res = decimate.decimate(v, f, prof, protect=prot)
    assert res.changed and res.triangles_out <= res.budget == int(15_000 * 0.95)
    proof = prove(v1, f1)
    assert proof["status"] == "NoError" and proof["shells"] == 1
    # its last check ran the exact crossing test around its new faces: the faces it calls verified
    # (the inspection skips them) cross nothing by the full test, and they include every new face
    full = repair.self_intersecting_faces(v1, f1)
    assert res.self_intersecting_faces == 0 == int(full.sum())
    assert res.verified.shape == (len(f1),) and not full[res.verified].any()
    old_keys = {tuple(sorted(map(tuple, t))) for t in v[f]}
    is_new = np.array([tuple(sorted(map(tuple, t))) not in old_keys for t in v1[f1]])
    assert is_new.sum() > 1000 and res.verified[is_new].all()
    assert "verified" not in res.to_json() and "mesh" not in res.to_json() and "edges" not in res.to_json()
    # the edge counts it hands the inspection are the result's
    assert all(np.array_equal(a, b) for a, b in zip(res.edges, meshops.edge_counts(f1)))
    # protected faces are in the output with the same vertices
    key = {tuple(sorted(map(tuple, t))) for t in v1[f1]}
    assert all(tuple(sorted(map(tuple, t))) in key for t in v[f[prot]])
    # the deviation: within the bound, and pymeshlab's Hausdorff distance agrees
    assert res.hausdorff_mm <= res.resolution_mm == 0.2  # measured, and enforced where meshopt overshoots
    ref = max(hausdorff(v, f, v1, f1)["max"], hausdorff(v1, f1, v, f)["max"])
    assert res.hausdorff_mm == pytest.approx(ref, rel=0.15, abs=1e-4)


def test_decimation_holds_the_measured_deviation_where_the_simplifier_overshoots():
    """meshopt's error is a quadric estimate: on a wavy sphere given 0.09 mm it moves the surface
    more than the 0.1 mm layer.  The measured deviation is held below the layer height (vertices
    kept where it is exceeded): checked by pymeshlab's Hausdorff distance."""
    v, f = _wavy_sphere()
    v1, f1, res = decimate.decimate(v, f, {"max_triangles": int(len(f) * 0.6), "max_file_mb": 64, "layer_mm": 0.1},
                                    settings={"deviation_frac": 0.9})
    assert res.changed and res.triangles_out <= res.limit  # the limit met (the budget aims 5 % below it)
    assert any("moved the surface more than the layer height" in n for n in res.notes)
    assert res.hausdorff_mm <= res.resolution_mm == 0.1
    # pymeshlab samples face interiors densely (ours: removed vertices and new face centroids): its
    # figure is higher, within a quarter of ours and below the printer's resolution (the layer, 0.1 mm;
    # the bound is half of it for that reason)
    ref = max(hausdorff(v, f, v1, f1)["max"], hausdorff(v1, f1, v, f)["max"])
    assert res.hausdorff_mm <= ref <= 1.25 * res.hausdorff_mm
    assert prove(v1, f1)["status"] == "NoError"
    # after several rounds, the faces called verified (the inspection skips them: those proven in any
    # round that are still there) cross nothing by the full test, and they are most of the mesh
    full = repair.self_intersecting_faces(v1, f1)
    assert not full[res.verified].any() and res.verified.mean() > 0.5


def test_surface_distance_is_exact_with_faces_far_larger_than_the_rest():
    """The deviation's point-to-surface distance: the maximum equals brute force, with a
    plinth-like pair of huge triangles among small ones (they are searched apart)."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    v = np.vstack([sphere.vertices, [[-200, -200, -12], [200, -200, -12], [200, 200, -12], [-200, 200, -12]]])
    n = len(sphere.vertices)
    f = np.vstack([sphere.faces, [[n, n + 1, n + 2], [n, n + 2, n + 3]]])
    P = np.random.default_rng(5).uniform(-30, 30, (400, 3))
    got, exact = decimate._surface_distance(P, v, f)
    pi, fi = np.repeat(np.arange(len(P)), len(f)), np.tile(np.arange(len(f)), len(P))
    brute = point_triangle_distance(P[pi], v[f[fi, 0]], v[f[fi, 1]], v[f[fi, 2]]).reshape(len(P), len(f)).min(axis=1)
    assert exact and got.max() == pytest.approx(brute.max(), rel=1e-12)
    assert (got >= brute - 1e-9).all()  # the others are upper bounds


def test_surface_distance_is_exact_wherever_it_reads_above_the_threshold():
    """Past its refinement limit the distance is an upper bound (the nearest centroids' faces);
    the points it is asked about (``above``: the layer height, where decimation locks them) are
    refined regardless: every value above the threshold is the exact distance, and more than
    the limit's worth of points needed it.  Before, a 4.2M head's tile read 17k vertices over
    the layer height from such bounds, was locked whole and the decimation stopped at 1.16M
    triangles (limit 1M)."""
    rng = np.random.default_rng(3)
    # a large square (two faces, as a decimation leaves) beside a patch of small faces: points just
    # above the square near the patch have the patch's centroids nearest, so their first bound is
    # the way to the patch (1-15 mm), the exact distance their height (< 0.15 mm)
    patch = trimesh.creation.box((10.0, 100.0, 1.0)).subdivide().subdivide().subdivide()
    pv, pf = np.asarray(patch.vertices), np.asarray(patch.faces)
    pv = pv[:, [0, 1, 2]] + [105.0, 50.0, -0.5]
    v = np.vstack([[[0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0]], pv])
    f = np.vstack([[[0, 1, 2], [0, 2, 3]], pf + 4])
    P = np.column_stack([rng.uniform(85, 99, 1500), rng.uniform(1, 99, 1500),
                         np.r_[rng.uniform(0.01, 0.15, 1200), rng.uniform(0.25, 0.5, 300)]])  # some truly above
    pi, fi = np.repeat(np.arange(len(P)), len(f)), np.tile(np.arange(len(f)), len(P))
    brute = point_triangle_distance(P[pi], v[f[fi, 0]], v[f[fi, 1]], v[f[fi, 2]]).reshape(len(P), len(f)).min(axis=1)
    loose, _ = decimate._surface_distance(P, v, f, k=1, limit=256)
    thr = 0.2
    assert ((loose > thr + 1e-9) & (brute <= thr)).sum() > 256  # bounds alone would flag them
    got, _ = decimate._surface_distance(P, v, f, k=1, limit=256, above=thr)
    high = got > thr
    assert high.sum() == (brute > thr).sum() == 300 and np.allclose(got[high], brute[high], rtol=1e-12, atol=1e-12)
    assert (got >= brute - 1e-9).all() and not ((got > thr) & (brute <= thr)).any()


def test_closure_faults_name_the_edges_a_closed_mesh_cannot_have():
    """The decimation's check of the assembled mesh (tiles are checked one by one; two tiles
    could each join the same two vertices of their common locked border, an edge then used by
    four faces: a 4.2M head brought to 1M had six such edges, reported as not watertight)."""
    a = trimesh.creation.box((2.0, 2.0, 2.0))
    v, f = np.asarray(a.vertices), np.asarray(a.faces)
    assert len(decimate._closure_faults(f)) == 0
    # a second box sharing one edge of the first (its two vertices reused): the edge has four faces
    b = trimesh.creation.box((2.0, 2.0, 2.0), trimesh.transformations.translation_matrix((2.0, 2.0, 0.0)))
    vb = np.asarray(b.vertices)
    remap = np.arange(len(vb)) + len(v)
    edge = [i for i, p in enumerate(v) if p[0] == 1.0 and p[1] == 1.0]  # the corner edge x = y = 1
    for i in edge:
        remap[int(np.flatnonzero((np.abs(vb - v[i]) < 1e-9).all(axis=1))[0])] = i
    glued = np.vstack([f, remap[np.asarray(b.faces)]])
    assert sorted(decimate._closure_faults(glued).tolist()) == sorted(edge)
    # an open mesh: the rim of the missing face
    assert sorted(decimate._closure_faults(f[1:]).tolist()) == sorted(set(f[0].tolist()))
    # closed but one face turned over: its three edges are used twice the same way
    flipped = f.copy()
    flipped[3] = flipped[3, ::-1]
    assert sorted(decimate._closure_faults(flipped).tolist()) == sorted(set(f[3].tolist()))
    # the edge counts given by the caller (the decimation shares them with the crossing test)
    assert sorted(decimate._closure_faults(glued, meshops.edge_counts(glued)).tolist()) == sorted(edge)


def test_decimation_not_needed_or_off():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    for st in ({}, {"mode": "off"}):
        _, f1, res = decimate.decimate(v, f, {"max_triangles": 1_000_000, "layer_mm": 0.1}, settings=st)
        assert not res.changed and len(f1) == len(f)


# --------------------------------------------------------------------------- in the pipeline


def _customer(tmp_path, name, **order):
    """A copy of a sample customer with extra order.yaml keys (READY re-marked)."""
    import shutil

    import yaml

    from tests.conftest import REPO

    folder = tmp_path / name
    shutil.copytree(REPO / "samples" / "queue" / name, folder)
    o = yaml.safe_load((folder / "order.yaml").read_text()) or {}
    o.update(order)
    (folder / "order.yaml").write_text(yaml.safe_dump(o))
    (folder / "READY").write_text("")
    return folder


@pytest.mark.slow
def test_pipeline_print_prep_on_and_off(tmp_path):
    """alice-frontal (sandstone, 100 mm): relief on by default deepens every wrinkle to show or
    to the cap (with the size at which it shows); off reproduces the old verdict."""
    from wrinkleproc.pipeline import process_customer

    on = process_customer(_customer(tmp_path, "alice-frontal"), tmp_path / "on", render_previews=False)
    off = process_customer(_customer(tmp_path / "o", "alice-frontal", relief="off", thicken="off"), tmp_path / "off",
                           render_previews=False)
    assert off["status"] == "warn" and not any(w["visible"] for w in off["wrinkles"])
    assert all(w["gain"] == 1 for w in off["wrinkles"])
    assert on["status"] in ("ok", "warn") and on["print_prep"]["changed"].startswith("Changed for printing: wrinkles")
    prof = PRINTERS[on["printer"]]
    for w in on["wrinkles"]:
        assert w["gain"] >= 1 and w["printed_depth_mm"] == pytest.approx(w["printed_depth_before_gain_mm"] * w["gain"])
        if w["visible"]:
            assert w["printed_depth_mm"] >= prof["min_engraved_depth_mm"]
        else:  # only a wrinkle held at the cap may stay invisible, and it says when it would show
            assert w["gain_limited_by"] == "max_gain" and w["shows_at_height_mm"] > 100
    # measured on the STL from the surface before carving, on each wrinkle's plateau: the forehead
    # lines, a few millimetres apart, read their own depth (a fit of the skin beside each, pulled
    # down by its neighbours, read 0.42 of 0.62 mm), the crow's feet (deepest at the eye: A = 0,
    # B = 30) theirs (0.9 of it in the middle of the line), like the isolated nasolabial folds
    for w in on["wrinkles"]:
        assert w["measured_depth_mm"] == pytest.approx(w["printed_depth_mm"], rel=0.05), w["id"]
    assert sum(w["visible"] for w in on["wrinkles"]) > sum(w["visible"] for w in off["wrinkles"])
    assert on["print_prep"]["relief"]["rule"] and on["print_prep"]["decimate"]["mode"] == "auto"


def _wavy_sphere() -> tuple[np.ndarray, np.ndarray]:
    """A sphere with a long wave on it: meshopt's quadric estimate reads it short of the distance."""
    s = trimesh.creation.icosphere(subdivisions=6, radius=40.0)
    v0 = np.asarray(s.vertices)
    return v0 * (1 + 0.06 * np.sin(v0[:, :1] * 0.7) * np.cos(v0[:, 1:2] * 0.9)), np.asarray(s.faces)


def test_decimation_meets_the_limit_when_the_simplifiers_bound_holds_it_above():
    """The printer's triangle limit is hard: at the default bound (half the layer height) meshopt
    stops the wavy sphere at 51,412 triangles against a limit of 49,152 while the measured deviation
    is 0.089 mm, under the 0.1 mm layer.  The bound is raised (0.9 x the layer) and the vertices
    where the measured deviation then exceeds the layer are locked: the limit met, the deviation
    below the layer height, the surface proven."""
    v, f = _wavy_sphere()
    v1, f1, res = decimate.decimate(v, f, {"max_triangles": int(len(f) * 0.6), "max_file_mb": 64, "layer_mm": 0.1})
    assert res.changed and res.triangles_out == len(f1) <= res.limit == 49152
    assert any("bound raised to 0.090 mm" in n for n in res.notes), res.notes
    assert res.max_deviation_mm == pytest.approx(0.09)
    assert res.hausdorff_mm <= res.resolution_mm == 0.1
    ref = max(hausdorff(v, f, v1, f1)["max"], hausdorff(v1, f1, v, f)["max"])
    assert res.hausdorff_mm <= ref <= 1.25 * res.hausdorff_mm
    assert prove(v1, f1)["status"] == "NoError"
    assert not repair.self_intersecting_faces(v1, f1)[res.verified].any()
