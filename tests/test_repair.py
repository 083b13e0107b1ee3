"""repair: every real and defective mesh becomes one closed solid or a specific rejection;
outside opinions from prusa-slicer and admesh; neck to flat base; groove survives."""

from __future__ import annotations

import importlib
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import SHARED_DATA, need_tool
from scipy.spatial import cKDTree

import meshfuzz
from wrinkleproc import layout, meshio, meshlab, meshops, repair
from wrinkleproc.budget import Budget
from wrinkleproc.config import section
from wrinkleproc.errors import EXIT_CODES, MeshRejected

DEFECTIVE = sorted((SHARED_DATA / "defective").glob("*")) if SHARED_DATA.is_dir() else []
HEADS = sorted(p for p in (SHARED_DATA / "meshes").glob("*") if p.suffix in (".ply", ".obj")) if SHARED_DATA.is_dir() else []

#: the pinned outcome of every shared mesh as stored (no unit conversion): "repaired" or the
#: refusal code.  A change of outcome fails the test: decide, then update the pin and
#: docs/printing.md ("Results on the shared meshes").
EXPECTED = {
    "admesh_block.stl": "repaired", "admesh_block_exact-bad.stl": "repaired",
    "admesh_block_fill-holes-bad.stl": "repaired", "admesh_block_nearby-bad.stl": "repaired",
    "admesh_block_normal-directions-bad.stl": "repaired", "admesh_block_remove-unconnected-bad.stl": "separate-bodies",
    "admesh_conveyor_basic.stl": "repaired", "admesh_conveyor_fill-holes-bad.stl": "repaired",
    "admesh_conveyor_nearby-bad.stl": "repaired", "admesh_conveyor_raw.stl": "repaired",
    "admesh_conveyor_remove-unconnected-bad.stl": "repaired",
    "manifold_openscad-nonmanifold-crash.obj": "not-closable", "manifold_self_intersectA.obj": "repaired",
    "oded_falconstatue_boundary.obj": "repaired", "oded_human_neutral.obj": "repaired",
    "oded_plane_holes.obj": "repaired", "pymeshfix_planar_mesh.ply": "large-holes",
    "thingi10k_88566.stl": "separate-bodies", "trimesh_box.STL": "repaired", "trimesh_bunny.ply": "not-closable",
    "trimesh_chair_model.obj": "lost-surface", "trimesh_joined_tetrahedra.obj": "lost-surface",
    "trimesh_multibody.stl": "separate-bodies", "trimesh_not_convex.obj": "separate-bodies",
    "trimesh_rabbit.obj": "separate-bodies", "trimesh_shared.STL": "separate-bodies", "trimesh_soup.stl": "no-volume",
    "trimesh_teapot.stl": "large-holes", "trimesh_two_objects.obj": "repaired",
    "demosthenes-low-res.obj": "repaired", "flame_registered_mesh.ply": "repaired", "hrtf_head.ply": "repaired",
    "ict_generic_neutral_mesh.obj": "repaired", "matrixdefo_face.ply": "repaired", "max-planck.obj": "repaired",
    "nefertiti-lowres.obj": "repaired",
}
ADMESH_ZERO = ("degenerate", "edges_fixed", "facets_removed", "facets_added", "facets_reversed", "backwards",
               "normals_fixed", "disconnected")


def prusa_info(path: Path) -> dict:
    out = subprocess.run([need_tool("prusa-slicer"), "--info", str(path)], capture_output=True, text=True, timeout=120)
    return dict(re.findall(r"^\s*(\w+)\s*=\s*(.+?)\s*$", out.stdout, flags=re.M))


def admesh_report(path: Path) -> dict:
    """admesh's verdict on an STL: what it had to fix (each should be 0 for a print-ready
    solid), parts, and the text.  ``Backwards edges`` alone says nothing: it is 0 for an
    inside-out sphere, which admesh fixes by reversing every facet (``Facets reversed``)."""
    out = subprocess.run([need_tool("admesh"), str(path)], capture_output=True, text=True, timeout=120).stdout
    names = {"degenerate": "Degenerate facets", "edges_fixed": "Edges fixed", "facets_removed": "Facets removed",
             "facets_added": "Facets added", "facets_reversed": "Facets reversed", "backwards": "Backwards edges",
             "normals_fixed": "Normals fixed", "parts": "Number of parts"}
    res = {}
    for k, label in names.items():
        m = re.search(rf"^{label}\s*:\s*(\d+)", out, flags=re.M)
        res[k] = int(m.group(1)) if m else None
    # "Facets with N disconnected edge(s) : original final": the original column
    res["disconnected"] = sum(int(x) for x in re.findall(r"^Facets with\s+\d disconnected edges?\s*:\s*(\d+)", out,
                                                         flags=re.M))
    res["text"] = out
    return res


def _kept_independently(mesh: trimesh.Trimesh, solid: trimesh.Trimesh, n: int = 400) -> float:
    """Share of n area-weighted points of the input within 1 % of its diagonal of the
    result's surface (exact closest points, trimesh) or inside it: a second opinion on
    repair's own comparison."""
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=1)
    tol = 0.01 * float(np.linalg.norm(np.ptp(pts, axis=0)))
    _, dist, _ = trimesh.proximity.closest_point(solid, pts)
    kept = dist <= tol
    if (~kept).any():
        kept[~kept] = solid.contains(pts[~kept])
    return float(kept.mean())


@pytest.mark.slow
@pytest.mark.shared
@pytest.mark.debian
@pytest.mark.parametrize("path", DEFECTIVE + HEADS, ids=lambda p: p.name)
def test_repair_outcome_is_pinned(path, tmp_path):
    """Every shared mesh ends as pinned: a solid (manifold3d NoError, prusa-slicer manifold =
    yes with one part, keeping the input's surface), or the pinned refusal with a reason."""
    expected = EXPECTED[path.name]
    mesh = meshio.load_mesh(path)
    try:
        solid, rep = repair.repair_mesh(mesh, customer="c1", file=path.name)
    except MeshRejected as exc:
        p = exc.problems[0]
        assert p.code == expected, f"{path.name}: refused ({p.code}: {p.message}) but pinned as {expected}"
        assert p.customer == "c1" and p.file == path.name and p.fix and len(p.message) > 20
        return
    assert expected == "repaired", f"{path.name}: repaired but pinned as refused ({expected})"
    assert rep.proof["status"] == "NoError" and rep.proof["volume"] > 0 and rep.proof["shells"] == 1
    assert rep.after["watertight"] and rep.after["winding_consistent"]
    assert rep.after["signed_volume"] > 0
    assert rep.kept["area"] >= section(None, "print.repair")["min_area_kept"]
    json.dumps(rep.to_json())  # serialisable
    keep_side = [(rep.neck["up"], rep.neck["base_offset"])] if rep.neck else []
    if not keep_side:  # the flat base cuts on purpose: the second opinion only where nothing was cut
        assert _kept_independently(mesh, solid) >= 0.85, path.name
    stl = meshio.save_stl(solid, tmp_path / "out.stl")
    info = prusa_info(stl)
    assert info.get("manifold") == "yes", info
    assert info.get("number_of_parts") == "1", info


@pytest.mark.shared
def test_pins_cover_every_shared_mesh(shared_data):
    assert {p.name for p in DEFECTIVE + HEADS} == set(EXPECTED)


@pytest.mark.slow
@pytest.mark.shared
def test_real_heads_mostly_repaired(shared_meshes):
    """The closed and open real heads in mm / unitless must become solids (not be rejected)."""
    for name in ("hrtf_head.ply", "nefertiti-lowres.obj", "demosthenes-low-res.obj", "flame_registered_mesh.ply"):
        p = shared_meshes / name
        solid, rep = repair.repair_mesh(meshio.load_mesh(p), file=name)
        assert rep.proof["shells"] == 1


def _open_head(radius: float = 80.0, cut: float = -50.0) -> trimesh.Trimesh:
    """A sphere cut open below z = cut: an open 'neck' rim of ~120 mm, head up = +z."""
    s = trimesh.creation.icosphere(4, radius=radius)
    keep = s.triangles_center[:, 2] > cut
    return trimesh.Trimesh(s.vertices, s.faces[keep], process=True)


@pytest.mark.parametrize("up", [None, (0.0, 0.0, 1.0)])
def test_neck_becomes_flat_base(up):
    head = _open_head()
    rim_top = max(head.vertices[lp][:, 2].max() for lp in meshops.boundary_loops(head.faces))
    solid, rep = repair.repair_mesh(head, up=up)
    assert rep.neck is not None
    zmin = solid.vertices[:, 2].min()
    base = solid.triangles_center[:, 2] < zmin + 1e-6
    # the base is one exact plane perpendicular to up, just above the rim
    assert np.allclose(solid.face_normals[base], [0, 0, -1], atol=1e-6)
    assert solid.area_faces[base].sum() > 0.5 * np.pi * 50**2
    assert zmin > rim_top
    assert zmin - rep.neck["rim_top"] <= 1.0 + 1e-4  # manifold3d stores float32
    assert repair.prove(solid.vertices, solid.faces)["status"] == "NoError"


def test_directed_edge_counts_from_the_undirected_ones_are_the_sorted_ones():
    """The directed edges counted from :func:`meshops.edge_counts` (a direction bit, no second
    sort) give every directed edge the same count, and the same directed edges the same id, as
    counting them on their own -- on faces flipped here and there, duplicated (some reversed)
    and on an extra shell, so counts of 0, 1, 2 and more each way all occur."""
    rng = np.random.default_rng(7)
    s = trimesh.creation.icosphere(3)
    v, f = meshfuzz.flip_faces(s.vertices, s.faces, rng, 1.0)
    v, f = meshfuzz.duplicate_faces(v, f, rng, 0.5)
    f = np.vstack([f, f[:5, ::-1], f[:3]])
    alone, alone_inv = meshops.directed_edge_counts(f)
    fast, fast_inv = meshops.directed_edge_counts(f, meshops.edge_counts(f))
    assert np.array_equal(alone[alone_inv], fast[fast_inv]) and len(alone) == len(fast)
    assert len(np.unique(alone_inv * len(fast) + fast_inv)) == len(alone)  # the same directed edges share an id
    assert set(np.unique(alone)) >= {1, 2, 3}
    clean = trimesh.creation.icosphere(2).faces
    assert (meshops.directed_edge_counts(clean, meshops.edge_counts(clean))[0] == 1).all()


def test_inside_out_is_turned_outward():
    s = trimesh.creation.icosphere(3, radius=30.0)
    flipped = trimesh.Trimesh(s.vertices, s.faces[:, ::-1], process=False)
    assert flipped.volume < 0
    solid, rep = repair.repair_mesh(flipped)
    assert rep.shells_flipped == 1
    assert rep.proof["volume"] == pytest.approx(s.volume, rel=1e-3)


def test_large_holes_besides_neck_reject_in_shop_language():
    s = trimesh.creation.icosphere(4, radius=80.0)
    c = s.triangles_center
    keep = (c[:, 2] > -50) & ~((c[:, 0] > 70) & (np.abs(c[:, 2]) < 20))  # neck + a 40 mm hole in the face
    head = trimesh.Trimesh(s.vertices, s.faces[keep], process=True)
    with pytest.raises(MeshRejected) as exc:
        repair.repair_mesh(head, customer="c7", file="scan.ply")
    p = exc.value.problems[0]
    assert p.code == "large-holes"
    assert "1 hole(s) larger than" in p.message and "besides the neck" in p.message and "rescan" in p.fix


def test_small_holes_are_closed():
    s = trimesh.creation.icosphere(4, radius=80.0)
    c = s.triangles_center
    keep = ~((c[:, 0] > 77) & (np.abs(c[:, 2]) < 5))  # a ~10 mm hole
    solid, rep = repair.repair_mesh(trimesh.Trimesh(s.vertices, s.faces[keep], process=True))
    assert rep.before["boundary_loops"] == 1 and rep.holes_closed == 1 and rep.neck is None
    assert rep.proof["volume"] == pytest.approx(s.volume, rel=0.01)


def _grooved_sphere(R=60.0, D=1.0, W=6.0, alpha=0.5):
    """Sphere with a paper-profile groove (CSCF, constant D and W) along a front meridian.

    Returns (mesh, polyline (k, 3) on the undeformed surface)."""
    s = trimesh.creation.icosphere(6, radius=R)
    th = np.linspace(np.radians(-30), np.radians(30), 400)
    line = np.column_stack([R * np.cos(th), np.zeros_like(th), R * np.sin(th)])
    d, _ = cKDTree(line).query(s.vertices)
    side = np.sign(s.vertices[:, 1])
    u = 2 * d / W
    lat = np.arcsin(np.clip(s.vertices[:, 2] / R, -1, 1))
    window = np.clip((np.radians(30) - np.abs(lat)) / np.radians(8), 0, 1) * (s.vertices[:, 0] > 0)
    S = D * (u**2 - 1) * np.exp(-alpha * u**2) * window * (u < 6)
    v = s.vertices + (S / R)[:, None] * s.vertices
    del side
    return trimesh.Trimesh(v, s.faces, process=False), line


def test_repair_and_layout_after_carving_keep_the_groove():
    """Repair of a carved closed solid (and layout) leaves the furrow where it was."""
    R, D = 60.0, 1.0
    carved, line = _grooved_sphere(R=R, D=D)
    solid, rep = repair.repair_mesh(carved)
    mid = line[len(line) // 2]
    # furrow bottom: nearest output vertex to the groove midpoint sits at R - D
    r = np.linalg.norm(solid.vertices, axis=1)
    near = np.linalg.norm(solid.vertices - mid, axis=1) < 2.5
    assert r[near].min() == pytest.approx(R - D, abs=0.05)
    out, res = layout.layout_for_print(solid, height_mm=60.0, base="none", up=(0, 0, 1), forward=(1, 0, 0))
    mid_p = layout.apply_transform(mid[None], res.scan_to_print)[0]
    centre_p = layout.apply_transform(np.zeros((1, 3)), res.scan_to_print)[0]
    rp = np.linalg.norm(out.vertices - centre_p, axis=1)
    near_p = np.linalg.norm(out.vertices - mid_p, axis=1) < 2.5 * res.scale
    assert rp[near_p].min() == pytest.approx((R - D) * res.scale, abs=0.05 * res.scale)


@pytest.mark.slow
@pytest.mark.shared
@pytest.mark.debian
def test_repaired_head_slices_and_admesh_is_clean(shared_meshes, tmp_path):
    """Judged: the repaired head's STL slices with prusa-slicer; admesh finds nothing to fix."""
    prusa = need_tool("prusa-slicer")
    need_tool("admesh")
    head = meshio.load_mesh(shared_meshes / "demosthenes-low-res.obj")  # open at the bottom: gets a neck base
    head = trimesh.Trimesh(head.vertices * 100.0, head.faces, process=False)  # unitless -> ~27 cm
    solid, rep = repair.repair_mesh(head, file="demosthenes")
    out, res = layout.layout_for_print(solid, height_mm=60.0, base="flat")
    stl = meshio.save_stl(out, tmp_path / "head.stl")
    gcode = tmp_path / "head.gcode"
    run = subprocess.run([prusa, "--export-gcode", "--output", str(gcode), str(stl)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert gcode.stat().st_size > 10_000 and "G1" in gcode.read_text(errors="ignore")[:200_000]
    adm = admesh_report(stl)
    for key in ADMESH_ZERO:  # admesh had nothing to fix
        assert adm[key] == 0, (key, adm["text"])
    assert adm["parts"] == 1, adm["text"]


@pytest.mark.debian
def test_admesh_report_sees_an_inside_out_sphere(tmp_path):
    """The admesh check itself: an inside-out sphere has 0 backwards edges but 320 facets
    reversed, and a sphere with a missing facet needs facets added — both must show."""
    need_tool("admesh")
    s = trimesh.creation.icosphere(2, radius=30.0)
    inside_out = meshio.save_stl(trimesh.Trimesh(s.vertices, s.faces[:, ::-1], process=False), tmp_path / "inv.stl")
    adm = admesh_report(inside_out)
    assert adm["backwards"] == 0 and adm["facets_reversed"] == len(s.faces)
    holed = meshio.save_stl(trimesh.Trimesh(s.vertices, s.faces[1:], process=False), tmp_path / "holed.stl")
    adm = admesh_report(holed)
    assert adm["facets_added"] >= 1 and adm["disconnected"] >= 1
    good = admesh_report(meshio.save_stl(s, tmp_path / "ok.stl"))
    assert all(good[k] == 0 for k in ADMESH_ZERO) and good["parts"] == 1


@pytest.mark.slow
@pytest.mark.shared
def test_cli_repair_writes_stl_and_report(shared_defective, tmp_path):
    out = tmp_path / "o.stl"
    rep = tmp_path / "r.json"
    cmd = [sys.executable, "-m", "wrinkleproc", "repair", str(shared_defective / "admesh_block_fill-holes-bad.stl"), str(out), "--json", str(rep)]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == 0, run.stderr
    data = json.loads(rep.read_text())
    assert data["status"] == "ok" and data["holes_closed"] == 1 and data["proof"]["status"] == "NoError"
    assert meshio.load_mesh(out).is_watertight
    bad = [sys.executable, "-m", "wrinkleproc", "repair", str(shared_defective / "trimesh_soup.stl"), str(tmp_path / "x.stl"), "--json", str(rep)]
    run = subprocess.run(bad, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert run.returncode == EXIT_CODES["rejected"] == 2 and "rejected:" in run.stderr and "Traceback" not in run.stderr
    assert json.loads(rep.read_text())["status"] == "rejected"
    assert not (tmp_path / "x.stl").exists()


# --------------------------------------------------------------------------- never less than given (issue 16)


def _hrtf_face(shared_meshes: Path, scale: float = 1.0) -> trimesh.Trimesh:
    """The real hrtf head cut to a face-only scan (front of x = 10 mm, above the neck): one
    open rim ≈ 200 mm across, ≈ 23k triangles (hrtf: nose along +x, up +z)."""
    head = meshio.load_mesh(shared_meshes / "hrtf_head.ply")
    c = head.triangles_center
    keep = (c[:, 0] > 10.0) & (c[:, 2] > -70.0)
    face = trimesh.Trimesh(np.asarray(head.vertices) * scale, np.asarray(head.faces)[keep], process=False)
    face.remove_unreferenced_vertices()
    return face


@pytest.mark.slow
@pytest.mark.shared
def test_metre_face_scan_is_never_returned_as_a_fragment(shared_meshes, tmp_path):
    """Issue 16: a face scan in metres with a ragged surface (5 % of its triangles dropped,
    as in a real handheld scan) came back 'ok' as a handful of triangles.  Now the result
    keeps the surface (measured independently) or the scan is refused with a reason, and
    the CLI refuses the size without --units."""
    face = _hrtf_face(shared_meshes, 0.001)
    v, f = meshfuzz.mutate(face, [("drop_faces", 0.67)], 633185861)  # the seed that gave 6 triangles
    ragged = trimesh.Trimesh(v, f, process=False)
    try:
        solid, rep = repair.repair_mesh(ragged, customer="c1", file="scan.ply")
    except MeshRejected as exc:
        assert exc.problems[0].fix
    else:
        assert _kept_independently(ragged, solid) >= 0.9
        assert np.ptp(solid.vertices, axis=0) == pytest.approx(np.ptp(ragged.vertices, axis=0), rel=0.05)
    path = meshio.save_ply(ragged, tmp_path / "scan.ply")
    cli = [sys.executable, "-m", "wrinkleproc", "repair", str(path), str(tmp_path / "out.stl")]
    run = subprocess.run(cli, capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and "most likely in m" in run.stderr and "--units m" in run.stderr, run.stderr
    run = subprocess.run(cli + ["--units", "m"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and "face only" in run.stderr and "base: relief" in run.stderr, run.stderr
    assert not (tmp_path / "out.stl").exists() and "Traceback" not in run.stderr


def test_a_fragment_is_refused_not_returned(monkeypatch):
    """The comparison is the last step: a repair step that loses most of the scan (planted:
    the solid replaced by a small piece of it) is refused with lost-surface."""
    s = trimesh.creation.icosphere(4, radius=80.0)
    open_head = trimesh.Trimesh(s.vertices, s.faces[s.triangles_center[:, 2] > -50], process=True)
    real = repair.stage._repair  # the passes, before the comparison with the input

    def planted(v, f, *args):
        solid, rep, cuts = real(v, f, *args)
        piece = trimesh.creation.icosphere(1, radius=10.0)  # 80 triangles where the head was
        return trimesh.Trimesh(piece.vertices + [0, 0, 60], piece.faces, process=False), rep, cuts

    monkeypatch.setattr(repair.stage, "_repair", planted)
    with pytest.raises(MeshRejected) as exc:
        repair.repair_mesh(open_head, customer="c2", file="scan.ply")
    p = exc.value.problems[0]
    assert p.code == "lost-surface" and "fragment" in p.message and "% of the scan's surface" in p.message


def test_pymeshlab_refusal_becomes_a_refusal(monkeypatch):
    def refuse(*a, **k):
        raise meshlab.MeshLabError("meshing_close_holes", "Mesh has some not 2-manifold edges")

    monkeypatch.setattr(meshlab, "close_holes", refuse)
    s = trimesh.creation.icosphere(4, radius=80.0)
    holed = trimesh.Trimesh(s.vertices, s.faces[~((s.triangles_center[:, 0] > 77) & (np.abs(s.triangles_center[:, 2]) < 5))],
                            process=True)
    with pytest.raises(MeshRejected) as exc:
        repair.repair_mesh(holed, customer="c3", file="scan.ply")
    p = exc.value.problems[0]
    assert p.code == "repair-failed" and "meshing_close_holes" in p.message and p.fix


def test_nonmanifold_faces_reaching_close_holes_give_a_repair_or_refusal():
    """Issue 22: holes plus non-manifold structure reached pymeshlab's meshing_close_holes
    ("filter requires edge manifoldness") as a traceback.  The synthetic head with holes
    punched and single faces dropped (two holes touching at a vertex: the case the fuzzer
    found), and with a few hundred extra faces on existing edges."""
    head = meshfuzz.small_head()
    cases = [([("drop_faces", 0.5465), ("punch_holes", 0.9498)], 648162436),
             ([("punch_holes", 0.3), ("nonmanifold_faces", 0.6)], 11),
             ([("nonmanifold_faces", 0.6), ("drop_faces", 0.3), ("punch_holes", 0.2)], 12)]
    for plan, seed in cases:
        v, f = meshfuzz.mutate(head, plan, seed)
        assert (meshops.edge_counts(f)[1] > 2).any() or plan[0][0] == "drop_faces"
        try:
            solid, rep = repair.repair_mesh(trimesh.Trimesh(v, f, process=False), customer="c4", file="scan.ply")
        except MeshRejected as exc:
            assert exc.problems[0].fix
        else:
            assert rep.proof["status"] == "NoError" and rep.proof["shells"] == 1
            assert rep.kept["area"] >= section(None, "print.repair")["min_area_kept"]


def test_boundary_cycles_split_holes_touching_at_a_vertex():
    # two triangles sharing only vertex 0: one boundary walk through 0 twice -> two cycles
    cycles, unwalkable = meshops.boundary_cycles(np.array([[0, 1, 2], [0, 3, 4]]))
    assert sorted(sorted(c.tolist()) for c in cycles) == [[0, 1, 2], [0, 3, 4]] and not unwalkable
    s = trimesh.creation.icosphere(4, radius=1.0)
    rng = np.random.default_rng(0)
    f = s.faces[rng.random(len(s.faces)) > 0.3]
    cycles, unwalkable = meshops.boundary_cycles(f)
    _, counts, inv = meshops.edge_counts(f)
    bd = meshops.edges_of(f)[counts[inv] == 1]
    keys = set(meshops.edge_key(bd[:, 0], bd[:, 1], directed=True).tolist())
    walked = [meshops.edge_key(c, np.roll(c, -1), directed=True) for c in cycles]
    assert all(len(np.unique(c)) == len(c) for c in cycles)  # simple
    assert sorted(np.concatenate(walked).tolist()) == sorted(keys)  # every boundary edge once


def test_self_intersections_found_with_far_away_debris():
    """Far-away faces made pymeshlab's grid quadratic; the split test still finds a real
    crossing (two spheres pushed into each other) and nothing on a clean sphere."""
    a = trimesh.creation.icosphere(3, radius=20.0)
    b = trimesh.creation.icosphere(3, radius=20.0)
    v = np.vstack([a.vertices, b.vertices + [25.0, 0.37, 0.11], a.vertices[:3] + 1e7])
    f = np.vstack([a.faces, b.faces + len(a.vertices), np.array([[0, 1, 2]]) + 2 * len(a.vertices)])
    bad = repair.self_intersecting_faces(v, f)
    c = v[f].mean(axis=1)
    assert bad.any() and (np.abs(c[bad, 0] - 12.5) < 8).all()  # only around the seam
    clean = np.vstack([a.vertices, a.vertices[:3] + 1e7])
    assert not repair.self_intersecting_faces(clean, np.vstack([a.faces, np.array([[0, 1, 2]]) + len(a.vertices)])).any()


def test_edges_through_many_layers_find_every_crossing_a_brute_force_test_finds(monkeypatch):
    """Rays that meet too many surfaces (16 and more: stacked layers, an edge in a flat base)
    hand their faces to the bounding-sphere search: a tall blade through 24 stacked plates
    (its long edges each cross 48 plate faces' planes), and far from it a clean sphere the
    search must not need.  The crossings found are those of a test of every pair of faces."""
    plates = [trimesh.creation.box((30.0, 30.0, 0.4), trimesh.transformations.translation_matrix((0, 0, 1.5 * i)))
              for i in range(24)]
    # off the plates' diagonals: no plate edge touches the blade, only the blade's own edges (each
    # through 48 faces) see those crossings
    blade = trimesh.creation.box((0.5, 8.0, 40.0), trimesh.transformations.translation_matrix((8.0, -4.0, 17.0)))
    ball = trimesh.creation.icosphere(2, radius=6.0)
    ball.apply_translation((200.0, 0.0, 0.0))
    parts = plates + [blade, ball]
    v = np.vstack([p.vertices for p in parts])
    f = np.vstack([p.faces + off for p, off in zip(parts, np.cumsum([0] + [len(p.vertices) for p in parts[:-1]]))])
    diag = importlib.import_module("wrinkleproc.repair.diagnose")
    asked = []
    near_pairs = diag._near_pairs
    monkeypatch.setattr(diag, "_near_pairs", lambda v_, f_, A, c: asked.append(A) or near_pairs(v_, f_, A, c))
    got = repair.self_intersecting_faces(v, f)
    assert asked and len(asked[0]) < len(f) // 2  # the search ran, for the blade's and plates' faces only
    a, b = np.triu_indices(len(f), 1)
    ha, hb = diag._crossing_pairs(v, f, a, b, diag.contact_tolerance(v, f))
    want = np.zeros(len(f), dtype=bool)
    want[ha] = want[hb] = True
    assert want.sum() > 48 and np.array_equal(got, want)
    ball_faces = np.arange(len(f) - len(ball.faces), len(f))
    assert not got[ball_faces].any()


def _tube(n_around: int, n_rows: int, r: float = 20.0, h: float = 60.0) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube: a wall of n_around x n_rows quads, each cap a fan of long slivers from one
    rim vertex (as a cut's cap is triangulated: faces as long as the section is wide)."""
    ang = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    v = np.column_stack([np.tile(r * np.cos(ang), n_rows + 1), np.tile(r * np.sin(ang), n_rows + 1),
                         np.repeat(np.linspace(0.0, h, n_rows + 1), n_around)])
    i = np.arange(n_around)
    j = (i + 1) % n_around
    k = np.repeat(np.arange(n_rows), n_around) * n_around
    a, b, c, d = k + np.tile(i, n_rows), k + np.tile(j, n_rows), k + n_around + np.tile(j, n_rows), k + n_around + np.tile(i, n_rows)
    fan = np.column_stack([np.zeros(n_around - 2, dtype=np.int64), np.arange(1, n_around - 1), np.arange(2, n_around)])
    top = n_rows * n_around + fan
    return v, np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d]), fan[:, [0, 2, 1]], top])


def test_a_flat_base_at_float_resolution_is_tested_not_reported(monkeypatch):
    """A cut base whose corners lie off the plane by float32 steps (1e-6 mm: a real head at
    4.2M triangles, laid out in print millimetres) sends the rays along its long cap edges
    from neighbour to neighbour until they give up; the bounding spheres of those caps' faces
    hold the whole base (10^5 faces each at 4.2M), so the search ran out of its budget and
    reported ~1,000 cap faces as crossing: that customer was unprintable.  The cap's faces lie
    in one plane: only the faces reaching its slab can cross them.  Here a tube of 24,608
    faces with the budget cut to 2M pair tests (the 4.2M head's ratio), and a box planted
    through the cap: exactly the crossings of a test of every pair that involves the cap or
    the box, and none reported unverified (before: 304 faces against 24)."""
    v, f = _tube(300, 40)
    base = v[:, 2] == 0.0
    v[base, 2] += np.random.default_rng(1).uniform(-1e-6, 1e-6, base.sum())
    box = trimesh.creation.box((2.0, 2.0, 2.0), trimesh.transformations.translation_matrix((5.0, 3.0, 0.2)))
    v, f = np.vstack([v, box.vertices]), np.vstack([f, box.faces + len(v)])
    diag = importlib.import_module("wrinkleproc.repair.diagnose")
    monkeypatch.setattr(diag, "_BOX_TESTS", 2_000_000)
    asked = []
    near_pairs = diag._near_pairs
    monkeypatch.setattr(diag, "_near_pairs", lambda v_, f_, A, c: asked.append(A) or near_pairs(v_, f_, A, c))
    got = repair.self_intersecting_faces(v, f)
    assert asked and len(asked[0]) > 200  # the cap's edges went to the search
    ask = np.concatenate([np.flatnonzero((v[f][:, :, 2] < 1e-5).all(axis=1)), np.arange(len(f) - len(box.faces), len(f))])
    low = np.flatnonzero(v[f][:, :, 2].min(axis=1) < 3.0)  # every face that reaches the cap or the box
    ha, hb = diag._crossing_pairs(v, f, np.repeat(ask, len(low)), np.tile(low, len(ask)), diag.contact_tolerance(v, f))
    want = np.zeros(len(f), dtype=bool)
    want[ha] = want[hb] = True
    assert 12 <= want.sum() < 100 and np.array_equal(got, want)


@pytest.mark.shared
def test_mesh_that_used_to_hang_repairs_within_its_budget(shared_meshes):
    """The hang (issue 16): a real head with a few stray faces 10⁴ head sizes away and a
    few hundred stray triangles on its edges (non-manifold) took 272 s before (pymeshlab's
    self-intersection grid degenerates, then every cut-and-refill round paid it again).
    Now it repairs within the stage budget, keeping the head."""
    head = meshio.load_mesh(shared_meshes / "hrtf_head.ply")
    v, f = np.asarray(head.vertices), np.asarray(head.faces)
    rng = np.random.default_rng(7)
    idx = rng.choice(len(f), 40, replace=False)
    used, inv = np.unique(f[idx], return_inverse=True)
    v2 = np.vstack([v, v[used] + [3e6, 0, 0]])
    f2 = np.vstack([f, inv.reshape(-1, 3) + len(v)])
    e = f[rng.choice(len(f), 300)][:, :2]
    f2 = np.vstack([f2, np.column_stack([e, rng.integers(len(v), size=300)])])
    solid, rep = Budget("repair", 60.0, "c5", "scan.ply").run(
        repair.repair_mesh, trimesh.Trimesh(v2, f2, process=False), customer="c5", file="scan.ply")
    assert rep.proof["shells"] == 1 and rep.kept["area"] >= 0.9
    assert solid.volume == pytest.approx(head.volume, rel=0.01)


def test_size_problem_names_the_units():
    s = trimesh.creation.icosphere(2, radius=0.11)  # a 0.22 m head
    p = repair.size_problem(s.vertices, s.faces, None)
    assert p.severity == "error" and "most likely in m" in p.message and "--units m" in p.fix
    assert repair.size_problem(s.vertices, s.faces, "m") is None
    assert repair.size_problem(s.vertices * 1000, s.faces, None) is None
    box = trimesh.creation.box((4, 4, 4))  # no unit makes it a head: a warning, repaired as given
    assert repair.size_problem(box.vertices, box.faces, None).severity == "warning"


# --------------------------------------------------------------------------- reliefs (issue 16)


@pytest.mark.shared
def test_face_only_scan_is_refused_without_relief_and_closed_with_it(shared_meshes):
    face = _hrtf_face(shared_meshes)
    rim = repair.face_only_rim(face.vertices, face.faces)
    assert rim is not None and 150 < rim["size"] < 260
    with pytest.raises(MeshRejected) as exc:
        repair.repair_mesh(face, customer="c6", file="scan.ply", up=(0, 0, 1))
    p = exc.value.problems[0]
    assert p.code == "face-only" and "set `base: relief` in order.yaml" in p.fix and "rescan the whole head" in p.fix
    solid, rep = repair.repair_mesh(face, customer="c6", file="scan.ply", up=(0, 0, 1), forward=(1, 0, 0), relief_back=True)
    assert rep.proof["shells"] == 1 and rep.proof["status"] == "NoError" and rep.kept["area"] >= 0.9
    # a flat back perpendicular to forward, with the relief's outline, at the back of the solid
    x = solid.vertices[:, 0]
    back = solid.face_normals[:, 0] < -0.9999
    assert solid.area_faces[back].sum() > 0.5 * np.ptp(solid.vertices[:, 1]) * np.ptp(solid.vertices[:, 2])
    assert np.allclose(solid.triangles_center[back, 0], x.min(), atol=1e-3)
    assert rep.relief_back["plate_mm"] > 0 and rep.relief_back["depth_mm"] == pytest.approx(np.ptp(x), rel=1e-3)
    # the whole face is kept: nose tip and rim (the back lies behind the widest section)
    assert x.max() == pytest.approx(face.vertices[:, 0].max(), abs=1e-3)
    # the hrtf head is not face-only
    head = meshio.load_mesh(shared_meshes / "hrtf_head.ply")
    assert repair.face_only_rim(head.vertices, head.faces) is None


@pytest.mark.parametrize("depth, crossing", [(1e-5, False), (1e-2, True)])
def test_contacts_at_float_resolution_are_not_crossings_wherever_the_origin(depth, crossing):
    """A pleat as a decimation leaves: a triangle through another at a grazing angle, passing
    ``depth`` mm to either side of its plane, beside a 100 mm sphere.  10 nm is a contact (the
    STL's float32 steps are 8 nm there), 10 µm a crossing; and the answer is the same with
    stray unused vertices moving the float32 scene's origin."""
    s = trimesh.creation.icosphere(3, radius=50.0)
    t1 = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    t2 = [[0.1, 0.3, -depth], [0.7, 0.3, depth], [0.3, 0.6, -depth]]  # its edge 0-1 pierces t1 at (0.4, 0.3)
    v = np.vstack([s.vertices, np.array(t1) + [0, 0, 60.0], np.array(t2) + [0, 0, 60.0]])
    n = len(s.vertices)
    f = np.vstack([s.faces, [[n, n + 1, n + 2], [n + 3, n + 4, n + 5]]])
    bad = repair.self_intersecting_faces(v, f)
    assert np.flatnonzero(bad).tolist() == ([len(f) - 2, len(f) - 1] if crossing else [])
    stray = np.random.default_rng(3).uniform(-500, 2000, (len(v) // 2, 3))
    assert np.array_equal(repair.self_intersecting_faces(np.vstack([v, stray]), f), bad)


def test_faces_near_holds_every_face_that_crosses_a_masked_one_and_none_far_from_them():
    """proximity.faces_near (the neighbourhood the restricted self-intersection test searches):
    on a soup of triangles of every size (a few 20x the rest, like a plinth's), the masked faces
    in one corner, every face a test of every pair finds crossing a masked face is in it, and no
    face whose box misses the masked faces' box is (the box prefilter)."""
    from wrinkleproc.proximity import boxes_meet, faces_near

    rng = np.random.default_rng(3)
    n = 3000
    c = rng.uniform(0.0, 60.0, (n, 3))
    size = np.where(rng.random(n) < 0.01, 25.0, 3.0)[:, None, None]
    v = (c[:, None, :] + rng.normal(size=(n, 3, 3)) * size).reshape(-1, 3)
    f = np.arange(3 * n).reshape(n, 3)
    mask = (c < 20.0).all(axis=1)
    got = faces_near(v, f, mask)
    diag = importlib.import_module("wrinkleproc.repair.diagnose")
    a = np.repeat(np.flatnonzero(mask), n)
    b = np.tile(np.arange(n), int(mask.sum()))
    ha, hb = diag._crossing_pairs(v, f, a, b)
    cross = np.zeros(n, dtype=bool)
    cross[hb] = True
    assert (cross & ~mask).sum() > 20 and not cross[~got].any()
    assert got[mask].all()
    meet = boxes_meet(v, f, v[f[mask].ravel()])
    assert (~meet).sum() > n // 4 and not got[~meet].any()
    # the prefilter itself, against the boxes computed plainly
    lo, hi = v[f[mask].ravel()].min(axis=0), v[f[mask].ravel()].max(axis=0)
    tri = v[f]
    np.testing.assert_array_equal(meet, ((tri.min(axis=1) <= hi) & (tri.max(axis=1) >= lo)).all(axis=1))


def test_changed_faces_of_a_few_faces_match_those_of_the_whole_mesh():
    """proximity.changed_faces asked about a few faces of a large mesh (a decimation's unverified
    faces) matches only their vertices, against the reference in their box: the same answer as
    for the whole mesh, face for face; a moved vertex's faces, a re-triangulated pair and a
    renumbered mesh are found (by geometry, not by index)."""
    from wrinkleproc.proximity import changed_faces

    ref = trimesh.creation.icosphere(4, radius=40.0)
    R, RF = np.asarray(ref.vertices), np.asarray(ref.faces)
    rng = np.random.default_rng(5)
    perm = rng.permutation(len(R))  # the same surface, vertices renumbered
    inv = np.argsort(perm)
    V, F = R[perm].copy(), inv[RF]
    V[inv[7]] += [0.0, 0.0, 0.5]  # one vertex moved
    e = meshops.edges_of(F)  # one edge flipped: its two faces re-triangulated
    a, b = e[30]
    two = np.flatnonzero(((F == a) | (F == b)).sum(axis=1) == 2)
    c = [int(np.setdiff1d(F[t], [a, b])[0]) for t in two]
    F = F.copy()
    F[two[0]], F[two[1]] = [c[0], c[1], b], [c[1], c[0], a]
    tol = 1e-9
    whole = changed_faces(V, F, R, RF, tol)
    moved = np.flatnonzero((F == inv[7]).any(axis=1))
    assert whole[moved].all() and whole[two].all() and whole.sum() == len(moved) + len(two)
    for sub in (np.r_[moved, two, rng.choice(len(F), 40, replace=False)], rng.choice(len(F), 60, replace=False)):
        assert 2 * len(np.unique(F[sub])) < len(V)  # the few-faces path
        np.testing.assert_array_equal(changed_faces(V, F[sub], R, RF, tol), whole[sub])


def test_coincident_faces_are_both_found_crossing_past_2_21_vertices():
    """Two faces at the same corner positions (a duplicate with its own vertices, or the shared face of
    two joined solids) pierced by a third: a ray meets only one of the pair, the other is added by its
    corner positions.  Past 2^21 vertices those are hashed (exact keys were 24-byte rows there, 10 s of
    a 4.2M-face test): both faces are still found, and the piercing one."""
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    # two of its edges pierce the pair's interior, and no edge of the pair meets it: a ray along either
    # meets only one of the pair (without the pair's corner positions the other is not found)
    pierce = np.array([[0.25, 0.25, -0.5], [0.25, 0.25, 0.5], [0.3, 0.32, 0.5]])
    spare = np.random.default_rng(3).uniform(-1.0, 2.0, (2**21 + 1000, 3))  # unused vertices
    v = np.vstack([tri, tri, pierce, spare])
    f = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    assert repair.self_intersecting_faces(v, f).tolist() == [True, True, True]
    small = repair.self_intersecting_faces(v[:9], f)  # the same without the spare vertices
    assert small.tolist() == [True, True, True]


def test_face_keys_past_2_21_vertices_are_exact():
    """faces_in / faces_in_each_other beyond 2^21 vertices (the vertices the sets use numbered anew, so a key
    stays one int64): the same answers as sets of sorted index triples, whatever the corner order; a row
    with a negative index matches nothing."""
    rng = np.random.default_rng(5)
    n = 2**21 + 77
    a = np.sort(rng.choice(n, (4000, 3)), axis=1)
    a = a[(a[:, 0] < a[:, 1]) & (a[:, 1] < a[:, 2])]
    b = np.vstack([a[rng.permutation(len(a))[:2500]][:, [2, 0, 1]], rng.integers(0, n, (1500, 3))])
    b[:3, 1] = -1
    sa = {tuple(sorted(r)) for r in a.tolist()}
    sb = {tuple(sorted(r)) for r in b.tolist()}
    valid_b = {t for t in sb if min(t) >= 0}
    in_b, in_a = meshops.faces_in_each_other(a, b, n)
    assert in_b.tolist() == [tuple(sorted(r)) in sb for r in a.tolist()]
    assert in_a.tolist() == [tuple(sorted(r)) in sa for r in b.tolist()]
    assert meshops.faces_in(a, b, n).tolist() == [tuple(sorted(r)) in valid_b for r in a.tolist()]
    assert in_b.sum() >= 2500 - 3 and not in_a[:3].any()
