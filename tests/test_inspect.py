"""inspect: thickness accuracy on constructed solids, printer limits, wrinkle visibility vs
print height, voids, build volume, profiles and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import manifold3d as m3
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from wrinkleproc import inspect, layout, meshio
from wrinkleproc.config import load_config, load_printers
from wrinkleproc.meshops import from_manifold

PRINTERS = load_printers()
REQUIRED = ("min_wall_mm", "min_engraved_width_mm", "min_engraved_depth_mm", "build_volume_mm", "max_triangles",
            "max_file_mb", "hollow", "source")


def _solid(man: m3.Manifold) -> trimesh.Trimesh:
    v, f = from_manifold(man)
    return trimesh.Trimesh(v, f, process=False)


def _fin(t: float) -> trimesh.Trimesh:
    """A 0.5 mm-class fin standing on a 10 mm block: walls of thickness t over 20 × 15 mm."""
    block = m3.Manifold.cube((30, 30, 10))
    fin = m3.Manifold.cube((20, t, 15)).translate((5, 15 - t / 2, 9))
    return _solid(block + fin)


def test_profiles_complete_and_default_printer_exists():
    for name in ("sandstone_color", "mjf_pa12", "sla_resin", "polyjet_color", "fdm_pla"):
        prof = PRINTERS[name]
        for key in REQUIRED:
            assert key in prof, (name, key)
        assert len(prof["build_volume_mm"]) == 3 and prof["min_wall_mm"] > 0
    assert load_config()["printer"] in PRINTERS


def test_fin_thickness_within_2_percent_and_sla_verdict():
    thin = inspect.inspect_mesh(_fin(0.5), PRINTERS["sla_resin"], printer="sla_resin")
    wall = thin.check("min_wall_thickness")
    assert wall.value == pytest.approx(0.5, rel=0.02)
    assert wall.status == "fail" and thin.verdict == "fail"
    thick = inspect.inspect_mesh(_fin(1.2), PRINTERS["sla_resin"], printer="sla_resin")
    assert thick.check("min_wall_thickness").value == pytest.approx(1.2, rel=0.02)
    assert thick.check("min_wall_thickness").status == "pass"


def test_shell_thickness_within_2_percent():
    """Every face of a 2 mm spherical shell reads 2 mm within 2 %, except the faces of the cut that opens it."""
    # 2 mm spherical shell opened at the bottom (so it is not a sealed void) by a cylinder of radius 4
    shell = m3.Manifold.sphere(20, 256) - m3.Manifold.sphere(18, 256) - m3.Manifold.cylinder(30, 4, 4, 64).translate((0, 0, -25))
    mesh = _solid(shell)
    rep = inspect.inspect_mesh(mesh, PRINTERS["sla_resin"], printer="sla_resin")
    t = rep.thickness
    assert len(t) == len(mesh.faces)
    c = mesh.triangles_center
    # the cut's own faces (on the cylinder wall, r_xy = 4, below the equator) look along the wall, not across it;
    # the faces around the top pole (same r_xy, z > 0) are ordinary shell faces and are checked
    cut = (np.hypot(c[:, 0], c[:, 1]) < 4.0 + 0.5) & (c[:, 2] < 0)
    spheres = ~cut
    assert spheres.sum() > 0.9 * len(t)
    assert np.all(np.isfinite(t[spheres]))
    err = np.abs(t[spheres] / 2.0 - 1.0)
    assert err.max() <= 0.02, f"{np.sum(err > 0.02)} of {len(err)} shell faces are off by more than 2 % (worst {err.max():.1%})"
    # nowhere (cut included) does the wall read thinner than it is: that would be a false thin-wall failure
    assert np.nanmin(t) >= 2.0 * 0.98
    assert rep.check("min_wall_thickness").value == pytest.approx(2.0, rel=0.02)
    assert rep.check("sealed_voids").status == "pass"


def test_sealed_void_fails():
    hollow_ball = m3.Manifold.sphere(20, 128) - m3.Manifold.sphere(15, 128)
    rep = inspect.inspect_mesh(_solid(hollow_ball), PRINTERS["sandstone_color"])
    assert rep.check("sealed_voids").status == "fail" and rep.check("sealed_voids").value == 1
    assert rep.check("shells").value == 1


def test_a_flat_sliver_is_not_a_part_but_a_small_piece_is():
    """manifold3d can split a zero-thickness pocket off a solid (a base cut's 4 triangles, 9e-24 mm³):
    that is not a part that prints; a 0.5 mm tetrahedron beside the solid is."""
    box = trimesh.creation.box((20.0, 20.0, 20.0))
    prof = load_printers()["mjf_pa12"]

    def with_tetra(height):
        t = trimesh.Trimesh([[30.0, 0, 0], [30.5, 0, 0], [30.0, 0.5, 0], [30.1, 0.1, height]],
                            [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], process=False)
        both = trimesh.util.concatenate([box, t])
        checks = {c.name: c for c in inspect.inspect_mesh(both, prof, self_intersections=False).checks}
        return checks[inspect.SHELLS], checks[inspect.SEALED_VOIDS], abs(t.volume)

    shells, voids, vol = with_tetra(1e-5)  # manifold3d keeps it (at 1e-6 its build drops it)
    assert vol < inspect.PART_MIN_MM3
    assert shells.status == "pass" and shells.value == 1 and "1 flat sliver" in shells.message
    assert voids.status == "pass" and voids.value == 0
    shells, _, vol = with_tetra(0.5)
    assert vol > 100 * inspect.PART_MIN_MM3
    assert shells.status == "fail" and shells.value == 2 and "sliver" not in shells.message


def test_tiny_thin_speck_is_ignored():
    # a 0.3 mm sliver over < 1 mm² on an otherwise thick part
    part = m3.Manifold.cube((20, 20, 20)) + m3.Manifold.cube((0.4, 0.3, 0.4)).translate((5, 5, 20))
    rep = inspect.inspect_mesh(_solid(part), PRINTERS["sla_resin"])
    assert rep.check("min_wall_thickness").status == "pass"


def test_a_spot_below_the_minimum_smaller_than_the_artefact_area_is_fragile_not_a_failure():
    """Inside a fragile wall (a 0.7 mm plate on MJF: minimum 0.5, fragile below 1.0), a dent that
    leaves 0.3 mm over about 0.5 mm² (both sides of the dent read it) is an artefact-sized spot:
    the wall warns, quoting the wall's thinnest, not the spot's; over about 5 mm² it fails."""
    prof = PRINTERS["mjf_pa12"]

    def wall(r_in, r_out):
        plate = trimesh.creation.box((12.0, 12.0, 0.7))
        v, f = trimesh.remesh.subdivide_to_size(plate.vertices, plate.faces, 0.12)
        top = v[:, 2] > 0.34
        v[top, 2] -= 0.4 * np.clip((r_out - np.hypot(v[top, 0], v[top, 1])) / (r_out - r_in), 0.0, 1.0)
        rep = inspect.inspect_mesh(trimesh.Trimesh(v, f, process=False), prof, self_intersections=False)
        return rep.check("min_wall_thickness"), float(np.nanmin(rep.thickness))

    small, thinnest = wall(0.2, 0.5)
    assert thinnest == pytest.approx(0.3, abs=0.02)  # the spot is there
    assert small.status == "warn", small.message
    assert prof["min_wall_mm"] <= small.value < 0.7 * 1.02
    big, _ = wall(0.8, 1.1)
    assert big.status == "fail", big.message
    assert big.value == pytest.approx(0.3, abs=0.02)


def test_build_volume_any_axis_order_and_open_mesh():
    bar = trimesh.creation.box((100, 370, 100))
    bar.apply_translation([0, 0, 50])
    assert inspect.inspect_mesh(bar, PRINTERS["sandstone_color"]).check("build_volume").status == "pass"
    assert inspect.inspect_mesh(bar, PRINTERS["sla_resin"]).check("build_volume").status == "fail"
    s = trimesh.creation.icosphere(3, radius=10)
    open_s = trimesh.Trimesh(s.vertices, s.faces[10:], process=False)
    rep = inspect.inspect_mesh(open_s, PRINTERS["fdm_pla"])
    assert rep.check("watertight").status == "fail" and rep.verdict == "fail"
    json.dumps(rep.to_json(), allow_nan=False)


def _grooved_sphere(R=60.0, D=1.0, W=6.0, alpha=0.5):
    """Sphere with a paper-profile groove (CSCF with constant D, W) along a front meridian."""
    s = trimesh.creation.icosphere(6, radius=R)
    th = np.linspace(np.radians(-30), np.radians(30), 400)
    line = np.column_stack([R * np.cos(th), np.zeros_like(th), R * np.sin(th)])
    d, _ = cKDTree(line).query(s.vertices)
    u = 2 * d / W
    lat = np.arcsin(np.clip(s.vertices[:, 2] / R, -1, 1))
    window = np.clip((np.radians(30) - np.abs(lat)) / np.radians(8), 0, 1) * (s.vertices[:, 0] > 0)
    S = D * (u**2 - 1) * np.exp(-alpha * u**2) * window * (u < 6)
    return trimesh.Trimesh(s.vertices + (S / R)[:, None] * s.vertices, s.faces, process=False), line


def test_grooves_side_by_side_are_measured_from_the_surface_before_carving():
    """Two parallel grooves 1.6 W apart (forehead lines): measured from the sphere before
    carving, each reads the paper profile's depth (with the neighbour's tail at its centre);
    the skin fit beside the groove (no reference) lands on the neighbour's bulge and is off
    by more than 10 % (here 1.7 x too deep; alice's forehead lines read a third shallower)."""
    R, D, W, alpha = 60.0, 1.0, 6.0, 0.5
    s = trimesh.creation.icosphere(6, radius=R)
    th = np.linspace(np.radians(-30), np.radians(30), 400)
    lines = [np.column_stack([R * np.cos(th) * np.cos(p), R * np.cos(th) * np.sin(p), R * np.sin(th)])
             for p in (-0.8 * W / R, 0.8 * W / R)]  # meridians 1.6 W apart at the equator
    lat = np.arcsin(np.clip(s.vertices[:, 2] / R, -1, 1))
    window = np.clip((np.radians(30) - np.abs(lat)) / np.radians(8), 0, 1) * (s.vertices[:, 0] > 0)
    S = np.zeros(len(s.vertices))
    for line in lines:
        u = 2 * cKDTree(line).query(s.vertices)[0] / W
        S += D * (u**2 - 1) * np.exp(-alpha * u**2) * window * (u < 6)
    carved = trimesh.Trimesh(s.vertices + (S / R)[:, None] * s.vertices, s.faces, process=False)
    for line in lines:
        ref = inspect.measure_groove(carved, line, W, reference=s)
        # the neighbour's profile at 1.6 W: D (u^2 - 1) e^(-alpha u^2), u = 3.2 (a bulge of +0.055 D)
        u = 3.2
        expect = D * (1.0 - (u**2 - 1) * np.exp(-alpha * u**2))
        assert ref["depth_mm"] == pytest.approx(expect, rel=0.03)
        assert ref["samples"] == 9
        fit = inspect.measure_groove(carved, line, W)
        assert abs(fit["depth_mm"] - ref["depth_mm"]) > 0.1 * ref["depth_mm"]


def test_a_one_sided_groove_is_as_wide_as_its_furrow():
    """A groove with a bulge on one side only (a nasolabial fold): measured from the sphere
    before carving, the flat side meets the skin at the furrow's edge (u = 1), so the width is
    W to a sample; float noise a hair below the skin there had moved that crossing out by
    samples (alice's nasolabial folds read 1.19 W, now 1.14)."""
    R, D, W, alpha = 60.0, 1.0, 6.0, 0.4
    s = trimesh.creation.icosphere(6, radius=R)
    th = np.linspace(np.radians(-30), np.radians(30), 400)
    line = np.column_stack([R * np.cos(th), np.zeros_like(th), R * np.sin(th)])
    u = 2 * cKDTree(line).query(s.vertices)[0] / W
    lat = np.arcsin(np.clip(s.vertices[:, 2] / R, -1, 1))
    window = np.clip((np.radians(30) - np.abs(lat)) / np.radians(8), 0, 1) * (s.vertices[:, 0] > 0)
    lobe = (u < 1) | (s.vertices[:, 1] > 0)  # the bulge on the +y side only
    S = D * (u**2 - 1) * np.exp(-alpha * u**2) * window * (u < 6) * lobe
    carved = trimesh.Trimesh(s.vertices + (S / R)[:, None] * s.vertices, s.faces, process=False)
    m = inspect.measure_groove(carved, line, W, reference=s)
    assert m["depth_mm"] == pytest.approx(D, rel=0.03)
    # within a sample spacing a side (0.05 W: the flat side's first sample on the skin is its crossing)
    assert W <= m["width_mm"] <= 1.06 * W
    # the carved mesh as float32 rounding leaves it (the pipeline's layout passes through manifold3d's
    # float32): the flat side a few 1e-6 mm off the skin either way reads the same width
    rng = np.random.default_rng(7)
    noisy = trimesh.Trimesh(carved.vertices + rng.uniform(-4e-6, 4e-6, carved.vertices.shape), s.faces, process=False)
    n = inspect.measure_groove(noisy, line, W, reference=s)
    assert n["width_mm"] == pytest.approx(m["width_mm"], rel=0.01)


def test_wrinkle_visibility_changes_with_print_height():
    """Judged: the same carved head at two heights; the detail verdict follows the numbers."""
    D, W = 1.0, 6.0
    carved, line = _grooved_sphere(D=D, W=W)
    prof = PRINTERS["sandstone_color"]
    verdicts = {}
    for height in (30.0, 120.0):
        out, res = layout.layout_for_print(carved, height_mm=height, base="flat", up=(0, 0, 1), forward=(1, 0, 0))
        k = res.scale
        w = [{"id": "forehead_1", "depth_mm": D * k, "width_mm": W * k,
              "points3d": layout.apply_transform(line, res.scan_to_print)}]
        rep = inspect.inspect_mesh(out, prof, wrinkles=w, self_intersections=False)
        chk = rep.check("wrinkle_detail:forehead_1")
        expect_visible = D * k >= prof["min_engraved_depth_mm"] and W * k >= prof["min_engraved_width_mm"]
        assert (chk.status == "pass") == expect_visible
        row = rep.wrinkles[0]
        # the rays see the carved furrow: D deep below the skin, W wide at skin level,
        # bottom-to-bulge relief D (1 + e^-1.5 / 0.5) at alpha = 0.5
        assert row["measured_depth_mm"] == pytest.approx(D * k, rel=0.05)
        assert row["measured_width_mm"] == pytest.approx(W * k, rel=0.05)
        assert row["measured_relief_mm"] == pytest.approx(D * k * (1 + np.exp(-1.5) / 0.5), rel=0.05)
        verdicts[height] = chk.status
    assert verdicts == {30.0: "warn", 120.0: "pass"}


def test_cli_inspect_json(tmp_path):
    stl = meshio.save_stl(_fin(0.5), tmp_path / "fin.stl")
    npy = tmp_path / "t.npy"
    cmd = [sys.executable, "-m", "wrinkleproc", "inspect", str(stl), "--printer", "sla_resin", "--json", "--thickness", str(npy)]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == 3, run.stderr  # fails the SLA wall minimum: unprintable
    data = json.loads(run.stdout)
    assert data["verdict"] == "fail"
    assert {c["name"] for c in data["checks"]} >= {"watertight", "manifold3d_status", "volume", "shells", "sealed_voids",
                                                   "self_intersections", "min_wall_thickness", "build_volume",
                                                   "triangles", "file_size", "overhang", "stability"}
    assert np.load(npy).shape == (len(_fin(0.5).faces),)
    run2 = subprocess.run(cmd[:5] + ["--printer", "sla_resin", "--scale", "3"], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1])
    assert run2.returncode == 0, run2.stdout  # 1.5 mm fin at 3x passes the 0.6 mm minimum
    assert "sla_resin: PASS" in run2.stdout or "sla_resin: WARN" in run2.stdout


def test_tipping_part_and_overhang_warn_on_fdm():
    # a mushroom on a thin stem off-centre: centre of mass outside the small base, big overhang
    stem = m3.Manifold.cube((4, 4, 20))
    cap = m3.Manifold.cube((40, 40, 6)).translate((-2, -2, 20))
    rep = inspect.inspect_mesh(_solid(stem + cap), PRINTERS["fdm_pla"], self_intersections=False)
    assert rep.check("stability").status == "warn"
    assert rep.check("overhang").status == "warn"
    assert rep.check("overhang").value >= 40 * 40 - 16 - 1e-6
    box = inspect.inspect_mesh(_solid(m3.Manifold.cube((20, 20, 20))), PRINTERS["fdm_pla"], self_intersections=False)
    assert box.check("stability").status == "pass" and box.check("overhang").status == "pass"
    assert box.verdict == "pass"


def test_real_carving_repair_layout_inspect_chain():
    """repair → carve (wrinkleproc.carving) → layout at two heights → inspect: closed solid,
    groove measured near d0·scale, detail verdict follows the numbers."""
    carving = pytest.importorskip("wrinkleproc.carving")
    from wrinkleproc import repair

    s = trimesh.creation.icosphere(4, radius=80.0)
    head = trimesh.Trimesh(s.vertices, s.faces[s.triangles_center[:, 2] > -50], process=True)  # open neck
    solid, _ = repair.repair_mesh(head, up=(0, 0, 1))
    th = np.radians(np.linspace(-20, 30, 30))
    pts = np.column_stack([80 * np.cos(th), np.zeros_like(th), 80 * np.sin(th)])
    D, W = 1.0, 4.0
    carved, _ = carving.carve_mesh(solid, [carving.Wrinkle3D("f1", pts, depth_mm=D, width_mm=W)])
    assert repair.prove(carved.vertices, carved.faces)["status"] == "NoError"
    prof = PRINTERS["sandstone_color"]
    status = {}
    for h in (40.0, 160.0):
        out, res = layout.layout_for_print(carved, height_mm=h, base="flat", up=(0, 0, 1), forward=(1, 0, 0))
        w = [{"id": "f1", "depth_mm": D * res.scale, "width_mm": W * res.scale,
              "points3d": layout.apply_transform(pts, res.scan_to_print)}]
        rep = inspect.inspect_mesh(out, prof, wrinkles=w, self_intersections=False)
        assert rep.check("manifold3d_status").status == "pass"
        assert rep.wrinkles[0]["measured_depth_mm"] == pytest.approx(D * res.scale, rel=0.15)
        status[h] = rep.check("wrinkle_detail:f1").status
        assert (status[h] == "pass") == (D * res.scale >= prof["min_engraved_depth_mm"])
    assert status == {40.0: "warn", 160.0: "pass"}


def _carved_sphere_printed():
    """A repaired sphere (proven free of self-intersections), one short wrinkle carved, laid
    out with a flat base: (printed mesh, proven mesh in print coordinates, scan_to_print, stroke)."""
    from wrinkleproc import carving, repair

    solid, rep = repair.repair_mesh(trimesh.creation.icosphere(5, radius=80.0), up=(0, 0, 1))
    assert rep.after["self_intersecting_faces"] == 0
    th = np.radians(np.linspace(-5, 15, 12))
    pts = np.column_stack([80 * np.cos(th), np.zeros_like(th), 80 * np.sin(th)])
    carved, _ = carving.carve_mesh(solid, [carving.Wrinkle3D("f1", pts, depth_mm=1.0, width_mm=4.0)])
    out, res = layout.layout_for_print(carved, height_mm=100, base="flat", up=(0, 0, 1), forward=(1, 0, 0))
    proven = (layout.apply_transform(solid.vertices, res.scan_to_print), np.asarray(solid.faces))
    return out, proven, res.scan_to_print, pts


def _spike(v, M, at, to):
    """Move the vertex nearest ``at`` (scan coordinates) to ``to``: its faces pierce the far wall."""
    v = v.copy()
    i = int(np.argmin(np.linalg.norm(v - layout.apply_transform(np.asarray(at)[None], M)[0], axis=1)))
    v[i] = layout.apply_transform(np.asarray(to, dtype=float)[None], M)[0]
    return v


@pytest.mark.slow
def test_restricted_self_intersection_test_equals_the_full_one():
    """Issue 14: after carving only the changed faces and their neighbours are tested. On a carved
    head with intersections planted inside the carved region, outside it, and both, the
    restricted test flags exactly the faces the full test flags; unplanted, it tests a minority
    of the faces and finds none (like the full test)."""
    from wrinkleproc import repair
    from wrinkleproc.proximity import changed_faces, faces_near

    out, proven, M, pts = _carved_sphere_printed()
    v, f = np.asarray(out.vertices), np.asarray(out.faces)
    tol = 8.0 * float(np.finfo(np.float32).eps) * float(np.abs(v).max())
    changed = changed_faces(v, f, *proven, tol)
    tested = faces_near(v, f, changed)
    # the restricted path is taken (under half changed, under half tested)
    assert 0 < changed.sum() < 0.5 * len(f) and tested.sum() < 0.5 * len(f), (changed.sum(), tested.sum(), len(f))
    assert not inspect.self_intersecting_faces_since(v, f, proven).any()
    assert not repair.self_intersecting_faces(v, f).any()
    inside = (pts[6], (-85.0, 0.0, 10.0))        # a carved vertex pushed through the back of the head
    outside = ((0.0, -80.0, 0.0), (0.0, 85.0, 0.0))  # a vertex far from the wrinkle, through the other side
    for plants in ([inside], [outside], [inside, outside]):
        vv = v
        for at, to in plants:
            vv = _spike(vv, M, at, to)
        full = repair.self_intersecting_faces(vv, f)
        assert full.sum() >= 4, plants  # the planted spike crosses the far wall
        np.testing.assert_array_equal(inspect.self_intersecting_faces_since(vv, f, proven), full)
    # without a proof it is the full test
    np.testing.assert_array_equal(inspect.self_intersecting_faces_since(vv, f, None), full)
    # faces proven by an earlier check (a decimation's new ones: here the carved region) are not
    # tested again; a spike elsewhere is still found exactly, by the restricted path
    verified = changed.copy()
    for plants in ([outside], [outside, ((0.0, -70.0, -30.0), (0.0, 85.0, -30.0))]):
        vv = v
        for at, to in plants:
            vv = _spike(vv, M, at, to)
        full = repair.self_intersecting_faces(vv, f)
        ok = verified & ~full  # only faces that truly cross nothing may be called verified
        assert full.sum() >= 4 and ok.sum() > 0.9 * verified.sum()
        np.testing.assert_array_equal(inspect.self_intersecting_faces_since(vv, f, proven, verified=ok), full)
        np.testing.assert_array_equal(inspect.self_intersecting_faces_since(vv, f, None, verified=ok), full)


def test_carving_leaves_faces_outside_the_influence_region_bit_identical():
    """What the restricted test relies on: carving returns every face away from the wrinkle with
    the same three vertex positions, bit for bit, and changes faces only near the stroke."""
    from wrinkleproc import carving, repair
    from wrinkleproc.meshops import faces_in
    from wrinkleproc.proximity import match_rows

    solid, _ = repair.repair_mesh(trimesh.creation.icosphere(4, radius=80.0), up=(0, 0, 1))
    th = np.radians(np.linspace(-5, 15, 12))
    pts = np.column_stack([80 * np.cos(th), np.zeros_like(th), 80 * np.sin(th)])
    W = 4.0
    carved, _ = carving.carve_mesh(solid, [carving.Wrinkle3D("f1", pts, depth_mm=1.0, width_mm=W)])
    V, F = np.asarray(carved.vertices), np.asarray(carved.faces)
    SV, SF = np.asarray(solid.vertices), np.asarray(solid.faces)
    src = match_rows(SV, V)  # each carved vertex -> its bit-identical input vertex, or -1
    whole = (src[F] >= 0).all(axis=1)
    unchanged = np.zeros(len(F), dtype=bool)
    unchanged[whole] = faces_in(src[F[whole]], SF, len(SV))
    # the influence region (3 W) plus the subdivision's closure rings (a few input edges)
    edge = float(np.linalg.norm(SV[SF[:, 0]] - SV[SF[:, 1]], axis=1).mean())
    reach = 3 * W + 3 * edge
    far = cKDTree(pts).query(SV[SF].mean(axis=1))[0] > reach
    kept = faces_in(SF[far], src[F[unchanged]], len(SV))  # every input face far from the stroke is still there
    assert far.sum() > 0.8 * len(SF) and kept.all(), (far.sum(), (~kept).sum())
    near = cKDTree(pts).query(V[F[~unchanged]].mean(axis=1))[0]  # and every changed face is near the stroke
    assert 0 < (~unchanged).sum() and near.max() < reach, near.max()


def test_thin_regions_from_the_edge_counts_equal_trimesh_adjacency():
    """The inspection joins thin faces from the edge counts it already has (only the thin faces'
    edges looked at): the same regions, numbered alike, and the same areas as from trimesh's
    face_adjacency of the whole mesh -- on a sphere with scattered thin patches and with a fin
    (a third face on an edge: non-manifold edges join nothing, as in trimesh)."""
    from wrinkleproc.inspect import thin_regions
    from wrinkleproc.meshops import edge_counts

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=30.0)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    fin = np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]])  # a third face on face 0's first edge
    vf = np.vstack([v, [[0.0, 0.0, 0.0]]])
    rng = np.random.default_rng(3)
    for verts, faces in ((v, f), (vf, fin)):
        mesh = trimesh.Trimesh(verts, faces, process=False)
        centres = mesh.triangles_center
        thickness = np.full(len(faces), 5.0)
        for c in centres[rng.choice(len(faces), 12, replace=False)]:  # patches of 2-6 mm radius
            thickness[np.linalg.norm(centres - c, axis=1) < rng.uniform(2.0, 6.0)] = 0.5
        on_edge = (faces == faces[0, 0]).any(axis=1) & (faces == faces[0, 1]).any(axis=1)
        thickness[on_edge] = 0.5  # the faces on face 0's first edge (with the fin: three) thin
        thickness[rng.choice(len(faces), 30, replace=False)] = np.nan  # unmeasured faces
        _, counts, inv = edge_counts(faces)
        want = thin_regions(mesh, thickness, 1.0)
        got = thin_regions(mesh, thickness, 1.0, edges=(counts, inv))
        assert len(want[1]) > 5
        assert np.array_equal(got[0], want[0]) and np.allclose(got[1], want[1])


def test_a_groove_pushed_through_the_wall_names_its_wrinkle():
    """A carving that pushes the skin through the wall behind it (a groove deeper than the wall
    there, as over an ear) is the stroke's to change, not repair's: the crossing check names the
    wrinkle, its carved depth and width, and says to draw it shallower or narrower; a wrinkle far
    from the crossings is not named, and crossings with no wrinkle near still say to run repair."""
    slab = trimesh.creation.box((40.0, 40.0, 2.0))
    v, f = trimesh.remesh.subdivide_to_size(slab.vertices, slab.faces, 1.0)
    v = np.array(v)
    groove = (v[:, 2] > 0.99) & (np.abs(v[:, 1]) < 1.5) & (np.abs(v[:, 0]) < 10.0)
    v[groove, 2] -= 3.0  # the top (z = 1) pushed to z = -2, through the bottom (z = -1)
    mesh = trimesh.Trimesh(v, f, process=False)
    line = np.column_stack([np.linspace(-9.0, 9.0, 10), np.zeros(10), np.full(10, 1.0)])
    far = line + [0.0, 15.0, 0.0]
    items = [{"id": "forehead-1", "depth_mm": 3.0, "width_mm": 2.0, "points3d": line, "radius_mm": 3.0},
             {"id": "forehead-2", "depth_mm": 0.4, "width_mm": 1.0, "points3d": far, "radius_mm": 1.5}]
    prof = load_printers()["sandstone_color"]
    rep = inspect.inspect_mesh(mesh, prof, wrinkles=items)
    si = next(c for c in rep.checks if c.name == inspect.SELF_INTERSECTIONS)
    assert si.status == "fail" and si.value > 0
    assert "forehead-1" in si.message and "forehead-2" not in si.message
    assert "3.00 mm deep, 2.00 mm wide" in si.message and "shallower or narrower" in si.message
    assert "run repair" not in si.message
    bare = next(c for c in inspect.inspect_mesh(mesh, prof).checks if c.name == inspect.SELF_INTERSECTIONS)
    assert bare.value == si.value and bare.message == f"{si.value} triangles intersect others: run repair"


def test_a_groove_that_folds_the_surface_says_so():
    """A groove deeper than the surface's radius of curvature (3 mm into a 2 mm sphere) turns the
    surface over; the carving counts the triangles turned over, and the crossing check names the
    wrinkle with that count and says only a shallower stroke (or less gain) helps."""
    from wrinkleproc.carving import Wrinkle3D, carve_mesh

    ico = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
    th = np.linspace(-0.5, 0.5, 25)
    w = Wrinkle3D("crowsfeet-l-1", 2.0 * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)]),
                  depth_mm=3.0, width_mm=1.0)
    out, res = carve_mesh(ico, [w])
    folds = res.wrinkles[0].folded_faces
    assert folds > 0
    items = [{"id": w.id, "depth_mm": 3.0, "width_mm": 1.0, "points3d": w.points, "radius_mm": w.reach_mm(),
              "folded_faces": folds}]
    rep = inspect.inspect_mesh(out, load_printers()["mjf_pa12"], wrinkles=items)
    si = next(c for c in rep.checks if c.name == inspect.SELF_INTERSECTIONS)
    assert si.status == "fail"
    assert f"crowsfeet-l-1 ({si.value}; carved 3.00 mm deep, 1.00 mm wide; {folds} triangles turned over)" in si.message
    assert "folds it over" in si.message and "narrower" not in si.message


def test_restricted_crossing_test_tells_contacts_by_the_whole_mesh():
    """The restricted test runs on a neighbourhood of the mesh; a contact (a face through another by
    less than 2^-20 of the mesh's size: float resolution, no printer sees it) must stay a contact
    there, not become a crossing by the neighbourhood's smaller size.  Two small tetrahedra inside
    a 100 mm box, one's apex through the other's base by 10 nm (a contact at 95 nm tolerance) and
    by 10 µm (a crossing): the restricted test around them answers as the full test."""
    from wrinkleproc import repair

    box = trimesh.creation.box((100.0, 100.0, 100.0))
    bv, bf = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 8.0)  # small faces, far away
    base = trimesh.Trimesh([[-2, -2, 0], [2, -2, 0], [0, 2, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    for through, crossing in ((1e-5, False), (1e-2, True)):
        poke = trimesh.Trimesh([[-1, -1, -1], [1, -1, -1], [0, 1, -1], [0, 0, through]],
                               [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
        mesh = trimesh.util.concatenate([trimesh.Trimesh(bv, bf, process=False), base, poke])
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        mask = np.zeros(len(f), dtype=bool)
        mask[len(bf):] = True  # the tetrahedra's faces, as if just carved
        full = repair.self_intersecting_faces(v, f)
        near, covered = repair.self_intersecting_faces_near(v, f, mask)
        assert not covered.all()  # the restricted path, not the full test
        assert bool(full.any()) == crossing and np.array_equal(near, full)
