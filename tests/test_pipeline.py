"""`wrinkleproc process`: statuses, exit codes and outputs for one customer."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.test_validate import snapshot
from wrinkleproc.pipeline import EXIT_CODES, carving_floor_mm, head_frame, process_customer

REPO = Path(__file__).resolve().parents[1]


def test_head_frame_from_sample_landmarks():
    from wrinkleproc.camera import Camera

    for cid in ("alice-frontal", "bruno-turned", "chen-close"):
        truth = json.loads((REPO / "samples" / "truth" / f"{cid}.json").read_text())
        cam = Camera.from_json(truth["camera"])
        up, fwd = head_frame(truth["landmarks_mm"], camera_up=cam.up)
        # the synthetic head: y up, face looking along +z; the cameras are pitched <= 7 degrees
        assert np.degrees(np.arccos(up @ [0, 1, 0])) <= truth["pitch_deg"] + 1.5
        assert np.degrees(np.arccos(fwd @ [0, 0, 1])) <= truth["pitch_deg"] + 1.5, cid
        assert abs(up @ fwd) < 1e-9
    # without a camera the mouth-to-eyes direction leans back with the face's profile, but stays near up
    up, _ = head_frame(truth["landmarks_mm"])
    assert np.degrees(np.arccos(up @ [0, 1, 0])) < 20


def test_carving_floor_follows_print_scale():
    import trimesh

    solid = trimesh.creation.box((100, 250, 100))
    up = np.array([0.0, 1.0, 0.0])
    # 100 mm figurine of a 250 mm head: scale 0.4; 0.1 mm layers -> 0.125 mm on the face
    f = carving_floor_mm(solid, up, {"height_mm": 100}, {"layer_mm": 0.1}, 0.02)
    assert f == pytest.approx(0.125)
    assert carving_floor_mm(solid, up, {"scale": 1.0}, {"layer_mm": 0.025}, 0.02) == pytest.approx(0.02)


def test_rejected_customer_exit_code_report_and_untouched(tmp_path):
    src = REPO / "samples" / "bad" / "dora-invalid"
    folder = tmp_path / "dora-invalid"
    shutil.copytree(src, folder)
    before = snapshot(folder)
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "wrinkleproc", "process", str(folder), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == EXIT_CODES["rejected"] == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    assert "REJECTED" in r.stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "rejected"
    assert any("A = 30 is greater than B = 0" in x for x in s["reasons"])
    assert not (out / "figurine.stl").exists()
    html = (out / "report.html").read_text()
    assert "Rejected" in html and "A = 30 is greater than B = 0" in html
    assert (out / "report.pdf").read_bytes()[:5] == b"%PDF-"
    assert snapshot(folder) == before


def test_internal_error_is_status_error_not_a_crash(tmp_path, monkeypatch):
    import wrinkleproc.pipeline as pipeline

    def boom(*a, **k):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(pipeline, "carve_mesh", boom)  # a bug inside the carve stage
    folder = tmp_path / "alice-frontal"
    shutil.copytree(REPO / "samples" / "queue" / "alice-frontal", folder)
    s = process_customer(folder, tmp_path / "out", render_previews=False)
    assert s["status"] == "error"
    assert s["failed_stage"] == "carve"
    assert "simulated bug" in s["reasons"][0] and "log" in s["reasons"][0]
    written = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert written["status"] == "error"
    assert (tmp_path / "out" / "alignment.json").exists()
