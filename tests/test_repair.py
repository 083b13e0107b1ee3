"""repair: every real and defective mesh becomes one closed solid or a specific rejection;
outside opinions from prusa-slicer and admesh; neck to flat base; groove survives."""

from __future__ import annotations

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

from wrinkleproc import layout, meshio, meshops, repair
from wrinkleproc.errors import MeshRejected

DEFECTIVE = sorted((SHARED_DATA / "defective").glob("*")) if SHARED_DATA.is_dir() else []
HEADS = sorted(p for p in (SHARED_DATA / "meshes").glob("*") if p.suffix in (".ply", ".obj")) if SHARED_DATA.is_dir() else []
REJECTION_CODES = {"large-holes", "separate-bodies", "not-closable", "no-volume", "not-manifold", "no-surface", "repair-failed"}


def prusa_info(path: Path) -> dict:
    out = subprocess.run([need_tool("prusa-slicer"), "--info", str(path)], capture_output=True, text=True, timeout=120)
    return dict(re.findall(r"^\s*(\w+)\s*=\s*(.+?)\s*$", out.stdout, flags=re.M))


def admesh_report(path: Path) -> dict:
    out = subprocess.run([need_tool("admesh"), str(path)], capture_output=True, text=True, timeout=120).stdout
    keys = {"disconnected": r"Number of facets with 0 disconnected edges", "degenerate": r"Degenerate facets\s*:\s*(\d+)",
            "backwards": r"Backwards edges\s*:\s*(\d+)"}
    res = {}
    for k, pat in keys.items():
        if k == "disconnected":
            tot = sum(int(x) for x in re.findall(r"Facets with\s+\d disconnected edge[s]?\s*:\s*(\d+)", out))
            res[k] = tot
        else:
            m = re.search(pat, out)
            res[k] = int(m.group(1)) if m else None
    res["text"] = out
    return res


@pytest.mark.slow
@pytest.mark.parametrize("path", DEFECTIVE + HEADS, ids=lambda p: p.name)
def test_repair_solid_or_specific_rejection(path, tmp_path):
    """Judged: manifold3d NoError + prusa-slicer manifold = yes with one part, or a rejection."""
    if not path.exists():
        pytest.skip("shared data absent")
    mesh = meshio.load_mesh(path)
    try:
        solid, rep = repair.repair_mesh(mesh, customer="c1", file=path.name)
    except MeshRejected as exc:
        p = exc.problems[0]
        assert p.code in REJECTION_CODES
        assert p.customer == "c1" and p.file == path.name and p.fix and p.message
        return
    assert rep.proof["status"] == "NoError" and rep.proof["volume"] > 0 and rep.proof["shells"] == 1
    assert rep.after["watertight"] and rep.after["winding_consistent"]
    assert rep.after["signed_volume"] > 0
    json.dumps(rep.to_json())  # serialisable
    stl = meshio.save_stl(solid, tmp_path / "out.stl")
    info = prusa_info(stl)
    assert info.get("manifold") == "yes", info
    assert info.get("number_of_parts") == "1", info


def test_real_heads_mostly_repaired():
    """The closed and open real heads in mm / unitless must become solids (not be rejected)."""
    for name in ("hrtf_head.ply", "nefertiti-lowres.obj", "demosthenes-low-res.obj", "flame_registered_mesh.ply"):
        p = SHARED_DATA / "meshes" / name
        if not p.exists():
            pytest.skip("shared data absent")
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
    assert adm["degenerate"] == 0, adm["text"]
    assert adm["backwards"] == 0, adm["text"]
    assert adm["disconnected"] == 0, adm["text"]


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
    assert run.returncode == 1 and "rejected:" in run.stderr and "Traceback" not in run.stderr
    assert json.loads(rep.read_text())["status"] == "rejected"
    assert not (tmp_path / "x.stl").exists()
