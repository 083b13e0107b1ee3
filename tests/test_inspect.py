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
    # 2 mm spherical shell opened at the bottom (so it is not a sealed void)
    shell = m3.Manifold.sphere(20, 256) - m3.Manifold.sphere(18, 256) - m3.Manifold.cylinder(30, 4, 4, 64).translate((0, 0, -25))
    rep = inspect.inspect_mesh(_solid(shell), PRINTERS["sla_resin"], printer="sla_resin")
    t = rep.thickness[np.isfinite(rep.thickness)]
    assert len(rep.thickness) == len(_solid(shell).faces)
    assert np.median(t) == pytest.approx(2.0, rel=0.02)
    assert rep.check("sealed_voids").status == "pass"


def test_sealed_void_fails():
    hollow_ball = m3.Manifold.sphere(20, 128) - m3.Manifold.sphere(15, 128)
    rep = inspect.inspect_mesh(_solid(hollow_ball), PRINTERS["sandstone_color"])
    assert rep.check("sealed_voids").status == "fail" and rep.check("sealed_voids").value == 1
    assert rep.check("shells").value == 1


def test_tiny_thin_speck_is_ignored():
    # a 0.3 mm sliver over < 1 mm² on an otherwise thick part
    part = m3.Manifold.cube((20, 20, 20)) + m3.Manifold.cube((0.4, 0.3, 0.4)).translate((5, 5, 20))
    rep = inspect.inspect_mesh(_solid(part), PRINTERS["sla_resin"])
    assert rep.check("min_wall_thickness").status == "pass"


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
