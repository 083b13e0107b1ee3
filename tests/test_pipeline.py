"""`wrinkleproc process`: statuses, exit codes and outputs for one customer."""

from __future__ import annotations

import gc
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import snapshot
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


def test_head_frame_ignores_the_up_of_a_photo_that_was_not_upright():
    """A landscape shot whose EXIF orientation was lost (the camera's up along the eye line) or a
    photo upside down: the head stands on its neck all the same (the mouth-to-eyes direction);
    an upright photo's up is kept (the figurine laid on its side came out 75 x 117 mm, not 57 x 71)."""
    from wrinkleproc.camera import Camera

    truth = json.loads((REPO / "samples" / "truth" / "alice-frontal.json").read_text())
    cam = Camera.from_json(truth["camera"])
    upright, _ = head_frame(truth["landmarks_mm"], camera_up=cam.up)
    anatomical, _ = head_frame(truth["landmarks_mm"])
    left = np.asarray(truth["landmarks_mm"]["exocanthion_l"]) - truth["landmarks_mm"]["exocanthion_r"]
    left /= np.linalg.norm(left)
    for camera_up in (left, -left, -np.asarray(cam.up), 0.3 * np.asarray(cam.up) + left):
        up, fwd = head_frame(truth["landmarks_mm"], camera_up=camera_up)
        assert np.allclose(up, anatomical) and np.degrees(np.arccos(up @ [0, 1, 0])) < 20
        assert fwd @ [0, 0, 1] > 0.9  # the face still looks forward, not into the head
    # a head tilted 30 degrees in an upright photo: the photo's up is still the one used
    tilt = np.cos(np.radians(30)) * np.asarray(cam.up) + np.sin(np.radians(30)) * left
    up, _ = head_frame(truth["landmarks_mm"], camera_up=tilt)
    assert np.allclose(up, upright, atol=1e-9)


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


def test_a_run_frees_what_its_later_stages_do_not_use(tmp_path, monkeypatch):
    """Issue 14 (peak memory): the scan is not copied beside validation's mesh, the scan's and
    the carved solid's ray scenes and normals are dropped once their stages are done, the
    carved mesh is let go after the layout, and the cyclic collector is left as the run found
    it (frozen only during the run), also when a stage fails (here the decimation, so the run
    stops after the stages this is about)."""
    import wrinkleproc.pipeline as pipeline

    runs = []

    class Recorded(pipeline.CustomerRun):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            runs.append(self)

    def boom(*a, **k):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(pipeline, "CustomerRun", Recorded)
    monkeypatch.setattr(pipeline.decimate, "for_print", boom)
    folder = tmp_path / "alice-frontal"
    shutil.copytree(REPO / "samples" / "queue" / "alice-frontal", folder)
    s = process_customer(folder, tmp_path / "out", render_previews=False)
    assert (s["status"], s["failed_stage"]) == ("error", "decimate"), s["reasons"]
    assert gc.get_freeze_count() == 0
    run = runs[0]
    assert run.scan_mm is run.customer.mesh
    for mesh in (run.scan_mm, run.solid):
        assert not mesh._cache.cache, sorted(mesh._cache.cache)
    assert len(run.solid.faces) == s["print_prep"]["thicken"]["triangles_out"]  # the mesh itself kept
    assert run.carved is None and run.printed is not None


# --------------------------------------------------------------------------- exit codes and --printer (README "Commands")


def _process(folder, out, *extra, code: str | None = None, timeout=600):
    """`wrinkleproc process` in a fresh interpreter; ``code`` runs first (to plant a fault)."""
    argv = ["process", str(folder), "--out", str(out), "--no-report", *extra]
    prog = f"import sys\n{code or ''}\nfrom wrinkleproc.cli import main\nsys.exit(main({argv!r}))\n"
    return subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def tall_order(tmp_path_factory):
    """A small customer ordering a 220 mm figurine in sandstone (build volume 380 x 250 x 200 in any axis
    order): it fits on that printer, not on sla_resin (200 x 125 x 210)."""
    from tests.helpers import small_folder, small_scan_bytes

    root = tmp_path_factory.mktemp("tall")
    folder = small_folder(root / "tall-01", small_scan_bytes())
    (folder / "order.yaml").write_text("printer: sandstone_color\nheight_mm: 220\nbase: flat\n")
    return folder


@pytest.fixture(scope="module")
def quick_config(tmp_path_factory):
    """Coarse carving and no suggestions: the stages that decide the status, in seconds."""
    cfg = tmp_path_factory.mktemp("cfg") / "quick.yaml"
    cfg.write_text("carving:\n  k: 2\n  floor_mm: 0.5\nsuggest:\n  in_report: false\n")
    return cfg


@pytest.mark.slow
def test_process_printer_option_and_unprintable_exit_3(tall_order, quick_config, tmp_path):
    from wrinkleproc.config import load_printers

    before = snapshot(tall_order)
    q = ("--config", str(quick_config))
    ok = _process(tall_order, tmp_path / "as-ordered", *q)
    s_ok = json.loads((tmp_path / "as-ordered" / "summary.json").read_text())
    assert ok.returncode == 0 and s_ok["status"] in ("ok", "warn"), ok.stdout + ok.stderr[-2000:]
    assert s_ok["printer"] == "sandstone_color"
    # --printer overrides order.yaml: the same figurine on the SLA printer does not fit its build volume
    r = _process(tall_order, tmp_path / "sla", "--printer", "sla_resin", *q)
    assert r.returncode == EXIT_CODES["unprintable"] == 3, r.stdout + r.stderr[-2000:]
    s = json.loads((tmp_path / "sla" / "summary.json").read_text())
    assert s["status"] == "unprintable" and s["printer"] == "sla_resin"
    failed = {c["name"] for c in s["checks"] if c["status"] == "fail"}
    assert "build_volume" in failed
    assert "UNPRINTABLE" in r.stdout and any(x.startswith("build_volume:") for x in s["reasons"])
    assert "Traceback" not in r.stdout + r.stderr
    # the verdict follows the printer's own numbers: the figurine's extents exceed sla_resin's envelope
    vol = sorted(load_printers()["sla_resin"]["build_volume_mm"])
    assert any(e > v for e, v in zip(sorted(s["mesh"]["bbox_mm"]), vol)), (s["mesh"]["bbox_mm"], vol)
    assert (tmp_path / "sla" / "figurine.stl").exists()  # the operator can look at what does not fit
    bad = _process(tall_order, tmp_path / "nope", "--printer", "laser-cutter", *q)
    assert bad.returncode == 2 and "printer 'laser-cutter' is not a known printer profile" in bad.stdout
    assert snapshot(tall_order) == before


@pytest.mark.slow
def test_process_internal_error_exit_1(tmp_path, quick_config):
    """A bug (not bad input) in a stage: exit 1, status error naming the stage, no traceback on stdout (it goes
    to the log on stderr), summary.json written."""
    from tests.helpers import small_folder, small_scan_bytes

    folder = small_folder(tmp_path / "bug-01", small_scan_bytes())
    plant = ("import wrinkleproc.pipeline as pipeline\n"
             "def boom(*a, **k):\n    raise RuntimeError('simulated bug')\n"
             "pipeline.carve_mesh = boom\n")  # a bug inside the carve stage
    r = _process(folder, tmp_path / "out", "--config", str(quick_config), code=plant)
    assert r.returncode == EXIT_CODES["error"] == 1, r.stdout + r.stderr[-2000:]
    assert "ERROR" in r.stdout and "internal error in the carve stage" in r.stdout
    assert "Traceback" not in r.stdout and "simulated bug" in r.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["status"] == "error" and s["failed_stage"] == "carve"
    # a configuration that cannot be read is an internal error too, said in one line
    cfg = tmp_path / "broken.yaml"
    cfg.write_text("carving: [unclosed\n")
    r2 = _process(folder, tmp_path / "out2", "--config", str(cfg))
    assert r2.returncode == 1 and "configuration error" in r2.stderr and "Traceback" not in r2.stderr


# --------------------------------------------------------------------------- work done during a stage's child


def _stopped_inspection(*a, **k):
    import time

    from wrinkleproc.errors import InputError, Problem

    time.sleep(1.0)  # long enough for the colour and the previews' rays to start meanwhile
    raise InputError(Problem("c", "figurine.stl", "planted refusal in the inspection.", "none.", "planted"))


@pytest.mark.slow
def test_work_done_during_a_stages_child_leaves_nothing_when_the_run_stops(tmp_path, monkeypatch):
    """Suggestions (during the repair) and the colour and previews (during the inspection) are
    found ahead; a run that stops in the inspection writes none of them and reports that stage;
    an error in the colour done meanwhile is the colour stage's, and its child is stopped."""
    import wrinkleproc.pipeline as pipeline
    from tests.helpers import small_folder, small_scan_bytes

    folder = small_folder(tmp_path / "ahead-01", small_scan_bytes())
    before = snapshot(folder)
    monkeypatch.setattr(pipeline, "inspect_mesh", _stopped_inspection)  # the forked child runs it
    started = []
    real = pipeline.Previews
    monkeypatch.setattr(pipeline, "Previews", lambda *a, **k: started.append(1) or real(*a, **k))
    s = process_customer(folder, tmp_path / "out")
    assert s["status"] == "rejected" and s["failed_stage"] == "inspect", s["reasons"]
    assert "planted refusal" in s["reasons"][0]
    assert started, "the previews were not started during the inspection"
    out = tmp_path / "out"
    assert not list(out.glob("previews/*.png")) and not (out / "figurine.3mf").exists()
    assert s.get("suggestions") in (None, []) and not s.get("colour")
    assert (out / "report.html").exists() and (out / "figurine.stl").exists()

    monkeypatch.undo()

    def bad_colour(*a, **k):
        raise RuntimeError("planted colour bug")

    monkeypatch.setattr(pipeline.colour, "colour_mesh", bad_colour)
    s = process_customer(folder, tmp_path / "out2", render_previews=False)
    assert s["status"] == "error" and s["failed_stage"] == "colour", s["reasons"]
    assert "planted colour bug" in s["reasons"][0]
    assert snapshot(folder) == before


@pytest.mark.slow
def test_previews_that_fail_during_the_inspection_are_the_reports_failure(tmp_path, monkeypatch):
    """The previews started during the inspection raise: the inspection still answers (its checks
    are in the summary), the report's own handling says the report could not be completed, and no
    preview thread is left waiting (the run returns)."""
    import wrinkleproc.pipeline as pipeline
    import wrinkleproc.previews as previews
    from tests.helpers import small_folder, small_scan_bytes

    folder = small_folder(tmp_path / "pv-01", small_scan_bytes())

    def bad_section(*a, **k):
        raise MemoryError("planted")  # not the per-wrinkle ValueError the previews skip

    monkeypatch.setattr(previews, "_closeup", bad_section)
    s = process_customer(folder, tmp_path / "out")
    assert s["status"] == "error" and any("report" in r for r in s["reasons"]), s["reasons"]
    assert s["checks"] and any("report could not be completed" in w for w in s["warnings"])
    written = {p.name for p in (tmp_path / "out").glob("previews/*.png")}
    assert written <= {"suggestions.png"}, written  # the suggestions' stage ran; no preview was written
    assert pipeline.Previews is previews.Previews
