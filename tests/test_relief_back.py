"""Relief backs (issue 16; not the wrinkle gain of wrinkleproc.relief, tested in test_printprep.py): a face-only scan is refused unless `base: relief` is ordered; with it,
the customer is printed as a relief: one solid with a flat back that PrusaSlicer slices,
the wrinkles carved and measured on the STL."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import need_tool
from wrinkleproc import meshio
from wrinkleproc.pipeline import process_customer
from wrinkleproc.validate import check_folder

REPO = Path(__file__).resolve().parents[1]


def face_only_customer(tmp_path: Path, base: str | None) -> Path:
    """alice-frontal with its scan cut to the face (front of z = -15 mm: open behind the
    ears, one rim), as handheld and phone scanners deliver it."""
    folder = tmp_path / "alice-face"
    shutil.copytree(REPO / "samples" / "queue" / "alice-frontal", folder)
    m = meshio.load_mesh(folder / "scan.ply")
    keep = m.triangles_center[:, 2] > -15.0  # the synthetic head looks along +z
    face = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
    face.remove_unreferenced_vertices()
    meshio.save_ply(face, folder / "scan.ply")
    strokes = json.loads((folder / "strokes.json").read_text())
    strokes["wrinkles"] = [w for w in strokes["wrinkles"] if w["id"] in ("forehead-1", "nasolabial-l")]  # faster
    (folder / "strokes.json").write_text(json.dumps(strokes))
    (folder / "READY").write_text("")  # the manifest's scan checksum no longer holds
    (folder / "order.yaml").write_text("printer: sandstone_color\nheight_mm: 100\n" + (f"base: {base}\n" if base else ""))
    return folder


def test_check_says_face_only_and_how_to_print_it(tmp_path):
    res = check_folder(face_only_customer(tmp_path / "a", None))
    bad = [p for p in res.problems if p.code == "face-only"]
    assert not res.valid and len(bad) == 1 and bad[0].file == "scan.ply"
    assert "face-only scan" in bad[0].message and "set `base: relief` in order.yaml" in bad[0].fix
    res = check_folder(face_only_customer(tmp_path / "b", "relief"))
    assert res.valid, [p.line() for p in res.problems]
    # the whole sample head is not face-only
    assert not [p for p in check_folder(REPO / "samples" / "queue" / "alice-frontal").problems if p.code == "face-only"]


@pytest.mark.slow
@pytest.mark.debian
def test_face_only_customer_is_printed_as_a_relief(tmp_path):
    prusa = need_tool("prusa-slicer")
    out = tmp_path / "out"
    s = process_customer(face_only_customer(tmp_path, "relief"), out, render_previews=False)
    assert s["status"] in ("ok", "warn"), s["reasons"]
    assert s["printed_as"] == "relief" and any("printed as a relief" in r for r in s["reasons"])
    checks = {c["name"]: c for c in s["checks"]}
    for name in ("watertight", "manifold3d_status", "shells", "self_intersections"):
        assert checks[name]["status"] == "pass", checks[name]
    # no wall under the printer's minimum (a back meeting receding sides at an angle left 522 mm²
    # of knife edges under 2 mm before the plate); a "fragile" warning below warn_wall_mm may stay
    assert checks["min_wall_thickness"]["status"] != "fail", checks["min_wall_thickness"]
    assert checks["min_wall_thickness"]["value"] >= checks["min_wall_thickness"]["limit"]
    stl = meshio.load_mesh(out / "figurine.stl")
    # a flat back: the faces looking +y (print frame: face towards -y) at the back form one plane
    y = stl.vertices[:, 1]
    back = stl.face_normals[:, 1] > 0.9999
    assert np.allclose(stl.triangles_center[back, 1], y.max(), atol=1e-3)
    assert stl.area_faces[back].sum() > 0.6 * np.ptp(stl.vertices[:, 0]) * np.ptp(stl.vertices[:, 2])
    # the wrinkles are carved and measured on the STL (rays across each line)
    for w in s["wrinkles"]:
        assert w["measured_depth_mm"] == pytest.approx(w["printed_depth_mm"], rel=0.3), w
    gcode = tmp_path / "relief.gcode"
    run = subprocess.run([prusa, "--export-gcode", "--output", str(gcode), str(out / "figurine.stl")],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert gcode.stat().st_size > 10_000
    json.dumps(s)
