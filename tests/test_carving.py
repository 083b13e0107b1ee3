"""Carving: measured geometry against an independent evaluation of method.md §2-§5."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from wrinkleproc.carving import Wrinkle3D, carve, carve_mesh, load_strokes3d
from wrinkleproc.errors import InputError

# ---------------------------------------------------------------------------------------
# helpers: meshes and an independent evaluation of the wrinkle (not using wrinkleproc.shape)
# ---------------------------------------------------------------------------------------


def grid(nx, ny, sx, sy):
    """Flat plane z = 0, facing +z, (nx x ny) squares split into triangles."""
    x = np.linspace(-sx / 2, sx / 2, nx + 1)
    y = np.linspace(-sy / 2, sy / 2, ny + 1)
    X, Y = np.meshgrid(x, y, indexing="ij")
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange(len(V)).reshape(nx + 1, ny + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return V, F


def expected_height(x, y, L, d0, w0, alpha, A, B, bulge):
    """Independent D(l') * S(l) for a straight wrinkle from (-L/2, 0) to (L/2, 0) on z = 0.

    Viewer at +z walking +x: left is +y.  Beyond the ends (round caps) the distance is to
    the end point and a one-sided bulge is weighted by (1 +- cos(angle to +y)) / 2."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    eta = -L / 2 + A * L / 100
    xi = -L / 2 + B * L / 100
    lp = np.clip(x, -L / 2, L / 2)
    dist = np.hypot(x - lp, y)
    f = np.ones_like(lp)
    if A > 0:  # first branch: cos(pi (l' - eta) / (L + 2 eta)), L + 2 eta = 2 (eta + L/2)
        f = np.where(lp < eta, np.cos(np.pi * (lp - eta) / (2 * (eta + L / 2))), f)
    if B < 100:  # third branch with Erratum 1: L - 2 xi = 2 (L/2 - xi)
        f = np.where(lp > xi, np.cos(np.pi * (lp - xi) / (2 * (L / 2 - xi))), f)
    f = np.maximum(f, 0.0)
    Dl, Wl = d0 * f, w0 * f
    r = Wl / 2 * math.sqrt(-math.log(1e-3) / alpha) + w0 / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        u2 = (2 * dist / Wl) ** 2
        s = (u2 - 1) * np.exp(-alpha * u2)
        c = np.where(dist > 0, y / dist, 0.0)  # cos of the angle to the viewer's left (+y)
    if bulge == "left":
        s = np.where(u2 > 1, s * (1 + c) / 2, s)
    elif bulge == "right":
        s = np.where(u2 > 1, s * (1 - c) / 2, s)
    out = np.where((Wl > 0) & (dist <= r), Dl * s, 0.0)
    return np.nan_to_num(out)


def heights_on_mesh(V, F, x, y):
    """Piecewise-linear height z(x, y) of a displaced plane (vertices moved only along z),
    by locating each sample in the mesh's own triangles (barycentric test)."""
    from scipy.spatial import cKDTree

    P = np.column_stack([np.ravel(x), np.ravel(y)])
    T = V[F][:, :, :2]
    cen = T.mean(axis=1)
    ext = np.linalg.norm(T - cen[:, None], axis=2).max(axis=1)
    small = np.quantile(ext, 0.95)
    big = np.flatnonzero(ext > small)
    tree = cKDTree(cen)
    cand = tree.query_ball_point(P, small * 1.01)
    z = np.full(len(P), np.nan)
    for i, c in enumerate(cand):
        c = np.r_[np.asarray(c, dtype=np.int64), big]
        a, b, d = T[c, 0], T[c, 1], T[c, 2]
        v0, v1, v2 = b - a, d - a, P[i] - a
        den = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
        s = (v2[:, 0] * v1[:, 1] - v2[:, 1] * v1[:, 0]) / den
        t = (v0[:, 0] * v2[:, 1] - v0[:, 1] * v2[:, 0]) / den
        ok = np.flatnonzero((s >= -1e-9) & (t >= -1e-9) & (s + t <= 1 + 1e-9))
        assert len(ok), "sample outside the mesh"
        j = ok[0]
        f = F[c[j]]
        z[i] = (1 - s[j] - t[j]) * V[f[0], 2] + s[j] * V[f[1], 2] + t[j] * V[f[2], 2]
    return z


def edge_counts(F):
    e = np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1).astype(np.int64)
    _, c = np.unique(e[:, 0] << 32 | e[:, 1], return_counts=True)
    return c


def sample_across(L, w0, alpha, n_along=37, n_across=61):
    rmax = w0 / 2 * math.sqrt(-math.log(1e-3) / alpha) + w0 / 2
    lp = np.linspace(-L / 2 - 0.8 * rmax, L / 2 + 0.8 * rmax, n_along)
    l = np.linspace(-1.1 * rmax, 1.1 * rmax, n_across)
    X, Y = np.meshgrid(lp, l, indexing="ij")
    return X.ravel(), Y.ravel()


def straight(L=16.0, **kw):
    return Wrinkle3D("w", np.array([[-L / 2, 0.0, 0.0], [0.0, 0.0, 0.0], [L / 2, 0.0, 0.0]]), **kw)


# ---------------------------------------------------------------------------------------
# 1. fine plane: heights vs independent D(l') S(l)
# ---------------------------------------------------------------------------------------

AB = [(20, 80), (0, 100), (0, 30), (50, 50)]


@pytest.fixture(scope="module")
def fine_plane():
    return grid(96, 40, 28.8, 12.0)  # 0.3 mm squares


@pytest.mark.parametrize("bulge", ["both", "left", "right"])
@pytest.mark.parametrize("A,B", AB)
@pytest.mark.parametrize("alpha", [0.3, 0.5, 0.8])
def test_fine_plane_matches_independent_profile(fine_plane, alpha, A, B, bulge):
    V, F = fine_plane
    L, d0, w0 = 16.0, 0.4, 1.2
    w = straight(L, depth_mm=d0, width_mm=w0, alpha=alpha, A=A, B=B, bulge=bulge)
    # floor 0.05 mm instead of 0.02 keeps this 36-case matrix fast; the coarse-plane test
    # below uses the default floor
    res = carve(V, F, [w], k=8, floor_mm=0.05)
    x, y = sample_across(L, w0, alpha)
    got = heights_on_mesh(res.vertices, res.faces, x, y)
    want = expected_height(x, y, L, d0, w0, alpha, A, B, bulge)
    err = got - want
    assert math.sqrt(np.mean(err**2)) <= 0.03 * d0
    assert np.abs(err).max() <= 0.06 * d0
    # the vertices themselves carry the exact profile
    vz = expected_height(res.vertices[:, 0], res.vertices[:, 1], L, d0, w0, alpha, A, B, bulge)
    assert np.abs(res.vertices[:, 2] - vz).max() <= 1e-9
    assert np.all(edge_counts(res.faces) <= 2)


def test_side_convention_left_is_plus_y_for_viewer_at_plus_z(fine_plane):
    """method.md §2 worked example: surface facing +z, stroke walking +x -> left is +y."""
    V, F = fine_plane
    res = carve(V, F, [straight(16.0, bulge="left", A=0, B=100)])
    z = heights_on_mesh(res.vertices, res.faces, np.array([0.0, 0.0]), np.array([1.2, -1.2]))
    assert z[0] > 0.05 and abs(z[1]) < 1e-9
    res = carve(V, F, [straight(16.0, bulge="right", A=0, B=100)])
    z = heights_on_mesh(res.vertices, res.faces, np.array([0.0, 0.0]), np.array([1.2, -1.2]))
    assert z[1] > 0.05 and abs(z[0]) < 1e-9


# ---------------------------------------------------------------------------------------
# 2. coarse plane: the subdivision makes the same tolerance hold
# ---------------------------------------------------------------------------------------


def _edges_vs_target(res, L, w0, alpha, A, B, k=8, floor=0.02):
    """(edge lengths, midpoint distance to the line, W(l') at the midpoint, inside mask) of
    the refined mesh, from an independent evaluation of W and r."""
    m = trimesh.Trimesh(res.vertices, res.faces, process=False)
    e = m.edges_unique
    P = res.vertices[e].mean(axis=1)
    lp = np.clip(P[:, 0], -L / 2, L / 2)
    f = np.ones_like(lp)
    eta, xi = -L / 2 + A * L / 100, -L / 2 + B * L / 100
    if A > 0:
        f = np.where(lp < eta, np.cos(np.pi * (lp - eta) / (2 * (eta + L / 2))), f)
    if B < 100:
        f = np.where(lp > xi, np.cos(np.pi * (lp - xi) / (2 * (L / 2 - xi))), f)
    Wl = w0 * np.maximum(f, 0)
    r = Wl / 2 * math.sqrt(-math.log(1e-3) / alpha) + w0 / 2
    dist = np.hypot(P[:, 0] - lp, P[:, 1])
    inside = dist < r - 0.2  # well inside (a cell straddling the border is tested by its centroid)
    return m.edges_unique_length, dist, Wl, inside


@pytest.mark.parametrize("alpha,A,B,bulge", [(0.5, 20, 80, "both"), (0.3, 0, 30, "left"), (0.8, 0, 100, "right")])
def test_coarse_plane_after_refinement(alpha, A, B, bulge):
    V, F = grid(6, 3, 30.0, 15.0)  # 5 mm squares: edges ~ 4x the wrinkle width
    L, d0, w0 = 16.0, 0.4, 1.2
    w = straight(L, depth_mm=d0, width_mm=w0, alpha=alpha, A=A, B=B, bulge=bulge)
    res = carve(V, F, [w], k=8)
    assert res.target == "graded"
    x, y = sample_across(L, w0, alpha)
    err = heights_on_mesh(res.vertices, res.faces, x, y) - expected_height(x, y, L, d0, w0, alpha, A, B, bulge)
    assert math.sqrt(np.mean(err**2)) <= 0.03 * d0
    assert np.abs(err).max() <= 0.06 * d0
    assert res.triangles_out > 50 * len(F)
    # graded target: in the core of the profile (|u| = 2l/W <= 2) every cell side and quad
    # diagonal is at most max(floor, sqrt(W w0)/k) (= W/k at full width); the fans that close
    # a cell with one hanging midpoint have edges up to sqrt(5)/2 = 1.12 x the side
    length, dist, Wl, inside = _edges_vs_target(res, L, w0, alpha, A, B)
    core = inside & (dist <= Wl) & (Wl > 0)
    # where the floor binds, refinement stops at the halving level nearest it (<= sqrt2 floor)
    ratio = length[core] / np.maximum(math.sqrt(2) * 0.02, np.sqrt(Wl[core] * w0) / 8)
    assert core.sum() > 1000
    assert np.quantile(ratio, 0.99) <= 1.12
    assert ratio.max() <= 1.5  # W varies across one cell near the narrow ends


def test_coarse_plane_width_target_is_the_methods_rule():
    """target="width": every edge inside the region <= max(sqrt2 floor, W(l')/k) (method.md §4)."""
    V, F = grid(6, 3, 30.0, 15.0)
    L, d0, w0, alpha, A, B = 16.0, 0.4, 1.2, 0.5, 20, 80
    w = straight(L, depth_mm=d0, width_mm=w0, alpha=alpha, A=A, B=B)
    res = carve(V, F, [w], k=8, floor_mm=0.05, target="width")
    x, y = sample_across(L, w0, alpha)
    err = heights_on_mesh(res.vertices, res.faces, x, y) - expected_height(x, y, L, d0, w0, alpha, A, B, "both")
    assert math.sqrt(np.mean(err**2)) <= 0.03 * d0
    length, dist, Wl, inside = _edges_vs_target(res, L, w0, alpha, A, B)
    ratio = length[inside] / np.maximum(math.sqrt(2) * 0.05, Wl[inside] / 8)
    assert np.quantile(ratio, 0.99) <= 1.12  # transition fans: up to 1.12 x the side
    assert ratio.max() <= 1.5
    # the graded default needs far fewer triangles for the same accuracy
    assert carve(V, F, [w], k=8, floor_mm=0.05).triangles_added < 0.5 * res.triangles_added


# ---------------------------------------------------------------------------------------
# 3. closed input stays closed; 4. locality
# ---------------------------------------------------------------------------------------


def manifold_check(V, F):
    import manifold3d as m3d

    mesh = m3d.Mesh(vert_properties=np.asarray(V, np.float32), tri_verts=np.asarray(F, np.uint32))
    man = m3d.Manifold(mesh)
    return man.status(), man.genus()


def sphere_wrinkle(radius=20.0, subdiv=4, **kw):
    ico = trimesh.creation.icosphere(subdivisions=subdiv, radius=radius)
    th = np.linspace(-0.5, 0.5, 25)
    pts = radius * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    return ico, Wrinkle3D("equator", pts, **kw)


def test_a_groove_deeper_than_the_surfaces_radius_is_counted_as_folded():
    """Inward displacement along the normals of a convex surface turns it over where it passes
    the centre of curvature: a 3 mm groove on a 2 mm sphere folds (and the carved surface then
    crosses itself), 1.5 mm does not; the fold count is the wrinkle's."""
    from wrinkleproc.repair import self_intersecting_faces

    counts = {}
    for depth in (3.0, 1.5):
        ico, w = sphere_wrinkle(radius=2.0, subdiv=4, depth_mm=depth, width_mm=1.0)
        out, res = carve_mesh(ico, [w])
        crossing = int(self_intersecting_faces(np.asarray(out.vertices), np.asarray(out.faces)).sum())
        counts[depth] = (res.wrinkles[0].folded_faces, crossing)
    assert counts[3.0][0] > 20 and counts[3.0][1] > 0
    assert counts[1.5] == (0, 0)


@pytest.mark.parametrize("subdiv", [1, 4])
def test_closed_input_stays_closed_manifold(subdiv):
    import manifold3d as m3d

    ico, w = sphere_wrinkle(subdiv=subdiv, depth_mm=0.5, width_mm=1.5)
    st0, g0 = manifold_check(ico.vertices, ico.faces)
    out, res = carve_mesh(ico, [w])
    st1, g1 = manifold_check(out.vertices, out.faces)
    assert st0 == m3d.Error.NoError and st1 == m3d.Error.NoError
    assert g0 == g1
    c = edge_counts(out.faces)
    assert np.all(c == 2)
    assert out.is_winding_consistent and out.is_watertight
    assert out.volume > 0
    assert res.triangles_out > len(ico.faces)
    # closed-mesh volume change equals the vertex-area quadrature to a few percent of |furrow|
    dv = out.volume - ico.volume
    assert res.wrinkles[0].deepest_mm == pytest.approx(0.5, rel=0.02)
    furrow = 0.5 * 1.5 * 20.0  # d0 * w0 * L: scale of the carved volumes
    assert abs(res.volume_change_mm3 - dv) <= 0.03 * furrow


def test_locality_plane():
    V, F = grid(60, 30, 30.0, 15.0)
    w = straight(12.0, depth_mm=0.4, width_mm=1.2)
    res = carve(V, F, [w])
    n0 = len(V)
    moved = np.linalg.norm(res.vertices[:n0] - V, axis=1) > 0
    # independent influence test: distance to the segment <= r(l')
    x, y = V[:, 0], V[:, 1]
    inside = expected_height(x, y, 12.0, 0.4, 1.2, 0.5, 20, 80, "both") != 0
    assert not np.any(moved & ~inside)
    # faces away from the region are unchanged (same vertex triples, same positions)
    far = np.hypot(np.clip(np.abs(x) - 6, 0, None), y)[F].min(axis=1) > 4.0
    out = {tuple(f) for f in res.faces.tolist()}
    assert all(tuple(f) in out for f in F[far].tolist())
    assert np.all(res.vertices[np.unique(F[far])] == V[np.unique(F[far])])


# ---------------------------------------------------------------------------------------
# crossing wrinkles
# ---------------------------------------------------------------------------------------


def test_crossing_wrinkles_no_spike_no_step():
    V, F = grid(80, 80, 24.0, 24.0)
    d0, w0 = 0.4, 1.2
    w1 = Wrinkle3D("h", np.array([[-8.0, 0, 0], [8.0, 0, 0]]), depth_mm=d0, width_mm=w0, A=0, B=100)
    w2 = Wrinkle3D("v", np.array([[0, -8.0, 0], [0, 8.0, 0]]), depth_mm=d0, width_mm=w0, A=0, B=100)
    res = carve(V, F, [w1, w2])
    z = res.vertices[:, 2]
    bulge = d0 * math.exp(-1.5) / 0.5
    assert z.min() >= -d0 - 1e-9  # no double depth at the crossing
    assert z.max() <= bulge + 1e-9
    zc = heights_on_mesh(res.vertices, res.faces, np.array([0.0]), np.array([0.0]))[0]
    assert zc == pytest.approx(-d0, abs=0.02 * d0)
    # continuity: along fine lines through the crossing no jump larger than the slope allows
    t = np.linspace(-3, 3, 3001)
    for xs, ys in ((t, 0.7 + 0 * t), (0.7 + 0 * t, t), (t, t), (t, 0.4 * t + 0.3)):
        h = heights_on_mesh(res.vertices, res.faces, xs, ys)
        step = np.abs(np.diff(h)).max() / (t[1] - t[0])
        assert step < 4 * d0 / w0 * 2  # max slope of a single profile is about 1.2 d0/(w0/2)
    assert res.wrinkles[0].deepest_mm == pytest.approx(d0)


def test_fanning_wrinkles_keep_each_furrows_depth():
    """Crow's feet fan out of one point: near it each lies in the other's bulge.  Each furrow
    keeps its full depth along its own line there (a bulge fades across a neighbour's furrow:
    carve.combine), where ``N + P`` read up to 45 % shallower; a single wrinkle's bulge is
    untouched, so the highest bulge stays the profile's."""
    V, F = grid(120, 120, 24.0, 24.0)
    d0, w0 = 0.4, 1.2
    ws = [Wrinkle3D(f"cf{i}", np.array([[-10.0, 0, 0], [10.0, 10.0 * dy, 0]]), depth_mm=d0, width_mm=w0, A=0, B=30)
          for i, dy in enumerate((-0.6, 0.6))]
    res = carve(V, F, ws)
    for w in ws:
        a, b = w.points[0, :2], w.points[1, :2]
        t = np.linspace(0.08, 0.25, 40)  # the plateau's first part: 1.8-5.6 mm from the shared start
        xy = a + np.outer(t, b - a)
        h = heights_on_mesh(res.vertices, res.faces, xy[:, 0], xy[:, 1])
        assert h.max() <= -0.97 * d0 and h.min() >= -d0 - 1e-9
    bulge = d0 * math.exp(-1.5) / 0.5
    assert res.vertices[:, 2].max() == pytest.approx(bulge, rel=0.03)


# ---------------------------------------------------------------------------------------
# input file
# ---------------------------------------------------------------------------------------


def test_load_strokes3d_defaults_units_and_errors(tmp_path):
    doc = {"units": "mm", "view_dir": [0, 0, -1], "wrinkles": [
        {"id": "a", "points3d": [[0, 0, 0], [1, 0, 0], [2, 0, 0]], "normals3d": [[0, 0, 1]] * 3},
        {"id": "b", "points3d": [[0, 0, 0], [0, 3, 0]], "depth_mm": 0.2, "bulge": "left", "A": 0, "B": 30},
    ]}
    p = tmp_path / "strokes3d.json"
    p.write_text(json.dumps(doc))
    ws = load_strokes3d(p, {"depth_mm": 0.4, "width_mm": 1.2, "alpha": 0.5, "A": 20, "B": 80,
                            "bulge": "both", "profile": "paper"})
    assert [w.id for w in ws] == ["a", "b"]
    assert ws[0].depth_mm == 0.4 and ws[0].A == 20 and ws[0].bulge == "both"
    assert ws[1].depth_mm == 0.2 and ws[1].bulge == "left"
    doc["mm_per_unit"] = 10.0  # scan in cm
    ws = load_strokes3d(doc, {})
    assert ws[1].depth == pytest.approx(0.02)
    bad = {"wrinkles": [{"id": "x", "points3d": [[0, 0, 0], [1, 0, 0]], "A": 30, "B": 0}]}
    with pytest.raises(InputError) as ei:
        load_strokes3d(bad, {})
    assert ei.value.problems[0].code == "a-greater-than-b"
    with pytest.raises(InputError):
        load_strokes3d({"wrinkles": [{"id": "x", "points3d": [[0, 0, 0]]}]}, {})
    with pytest.raises(InputError):
        load_strokes3d(tmp_path / "missing.json", {})


def test_mm_per_unit_scales_the_carving():
    V, F = grid(48, 20, 28.8, 12.0)
    w_mm = straight(16.0, depth_mm=0.4, width_mm=1.2)
    V10, pts10 = V / 10.0, w_mm.points / 10.0  # the same scene in cm
    w_cm = Wrinkle3D("w", pts10, depth_mm=0.4, width_mm=1.2, mm_per_unit=10.0)
    a = carve(V, F, [w_mm])
    b = carve(V10, F, [w_cm])
    assert len(a.faces) == len(b.faces)
    assert np.allclose(a.vertices / 10.0, b.vertices, atol=1e-9)
    assert b.wrinkles[0].deepest_mm == pytest.approx(a.wrinkles[0].deepest_mm)


def test_cli_carve_writes_ply_and_stats(tmp_path):
    import argparse

    from wrinkleproc.carving import add_arguments, run

    ico, w = sphere_wrinkle(subdiv=3)
    scan = tmp_path / "cust" / "scan.ply"
    scan.parent.mkdir()
    ico.export(scan)
    s3 = tmp_path / "cust" / "strokes3d.json"
    s3.write_text(json.dumps({"units": "mm", "wrinkles": [{"id": "w", "points3d": w.points.tolist()}]}))
    p = argparse.ArgumentParser()
    add_arguments(p)
    out = tmp_path / "cust" / "carved.ply"
    stats = tmp_path / "cust" / "carve.json"
    assert run(p.parse_args([str(scan), str(s3), str(out), "--json", str(stats)])) == 0
    m = trimesh.load(out, process=False)
    assert m.is_watertight and len(m.faces) > len(ico.faces)
    js = json.loads(stats.read_text())
    assert js["wrinkles"][0]["id"] == "w" and js["wrinkles"][0]["vertices_moved"] > 0
    bad = tmp_path / "cust" / "bad.json"
    bad.write_text("{")
    assert run(p.parse_args([str(scan), str(bad), str(out)])) == 2


# ---------------------------------------------------------------------------------------
# 5. a real head: forehead lines and a crow's foot
# ---------------------------------------------------------------------------------------


def _on_surface(mesh, pts, step=1.0):
    """Densify a 3D path and snap it onto the surface."""
    pts = np.asarray(pts, float)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.r_[0, np.cumsum(seg)]
    t = np.linspace(0, s[-1], int(s[-1] / step) + 2)
    dense = np.column_stack([np.interp(t, s, pts[:, j]) for j in range(3)])
    for _ in range(3):
        dense = trimesh.proximity.closest_point(mesh, dense)[0]
    return dense


def _front(mesh, y, z):
    """Point of the face (looking along -x) at (y, z)."""
    o = np.array([[300.0, y, z]])
    loc, _, _ = mesh.ray.intersects_location(o, np.array([[-1.0, 0, 0]]), multiple_hits=False)
    return loc[0]


@pytest.fixture(scope="module")
def carved_head(shared_meshes):
    head = trimesh.load(shared_meshes / "hrtf_head.ply", process=False)
    lines = {
        "forehead_upper": (_on_surface(head, [_front(head, y, 66) for y in (-25, 0, 25)]), 0.4, 1.2, 20, 80),
        "forehead_lower": (_on_surface(head, [_front(head, y, 56) for y in (-30, -10, 10, 30)]), 0.5, 1.5, 20, 80),
        "crows_foot_r": (_on_surface(head, [_front(head, -41, 22), _front(head, -50, 17)]), 0.3, 1.0, 0, 30),
    }
    ws = [Wrinkle3D(k, p, depth_mm=d, width_mm=w, A=a, B=b) for k, (p, d, w, a, b) in lines.items()]
    out, res = carve_mesh(head, ws)
    return head, out, res, ws


def _self_intersections(V, F):
    """Faces crossing a non-adjacent face: pymeshlab's self-intersection selection
    (compute_selection_by_self_intersections_per_face), its candidates re-tested in float64
    by wrinkleproc.repair (pymeshlab computes in float32 and flags near-coplanar neighbours in
    finely subdivided patches: printing.md, repair.py)."""
    from wrinkleproc.repair import self_intersecting_faces

    return int(self_intersecting_faces(np.asarray(V, float), np.asarray(F, np.int64)).sum())


@pytest.mark.slow
@pytest.mark.shared
def test_real_head_stays_manifold_without_self_intersections(carved_head):
    import manifold3d as m3d

    head, out, res, ws = carved_head
    st0, g0 = manifold_check(head.vertices, head.faces)
    st1, g1 = manifold_check(out.vertices, out.faces)
    assert st0 == m3d.Error.NoError and st1 == m3d.Error.NoError and g0 == g1
    assert np.all(edge_counts(out.faces) == 2)
    assert _self_intersections(out.vertices, out.faces) <= _self_intersections(head.vertices, head.faces)
    assert res.triangles_out > len(head.faces)


@pytest.mark.slow
@pytest.mark.shared
def test_real_head_groove_depth_at_deepest_section(carved_head):
    head, out, res, ws = carved_head
    for w in ws:
        p = w.points
        s = np.r_[0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
        L = s[-1]
        # deepest section: the middle of the full-depth plateau [eta, xi]
        mid = L * (w.A + w.B) / 200.0
        C = np.array([np.interp(mid, s, p[:, j]) for j in range(3)])
        C, _, tid = trimesh.proximity.closest_point(head, C[None])
        n = head.face_normals[tid[0]]
        o = C[0] + 3.0 * n
        loc, _, _ = out.ray.intersects_location(o[None], -n[None], multiple_hits=False)
        depth = np.linalg.norm(loc[0] - o) - 3.0  # the groove floor lies below the original surface
        assert depth == pytest.approx(w.depth_mm, rel=0.10), w.id
    st = {s.id: s for s in res.wrinkles}
    assert all(st[w.id].deepest_pct_of_d0 >= 90 for w in ws)
