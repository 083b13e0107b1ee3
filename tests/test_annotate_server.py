"""The annotation server's API: what it refuses, how it saves, and "Mark ready"."""

from __future__ import annotations

import base64
import http.client
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from wrinkleproc.annotate import MAX_BODY, serve
from wrinkleproc.camera import Camera, orbit_camera
from wrinkleproc.config import load_config
from wrinkleproc.fileio import sha256_file
from wrinkleproc.validate import check_folder

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "queue" / "alice-frontal"


@pytest.fixture()
def customer(tmp_path):
    dest = tmp_path / "queue" / "alice-frontal"
    shutil.copytree(SAMPLE, dest)
    for name in ("landmarks.json", "strokes.json", "READY"):
        (dest / name).unlink()
    return dest


def small_views() -> dict:
    """The configuration with small scan renders: the camera maths do not depend on the size."""
    config = load_config()
    config["annotate"] = dict(config["annotate"], view_width=200, view_height=250)
    return config


@pytest.fixture()
def server(customer):
    srv = serve(customer, 0, small_views())
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def request(srv, method, path, body=None, *, ctype="application/json", headers=None):
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=60)
    h = {"Host": f"127.0.0.1:{srv.server_address[1]}"}
    if body is not None:
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
        h["Content-Type"] = ctype
        h["Content-Length"] = str(len(data))
    else:
        data = None
    h.update(headers or {})
    conn.request(method, path, body=data, headers=h)
    r = conn.getresponse()
    raw = r.read()
    conn.close()
    try:
        payload = json.loads(raw)
    except ValueError:
        payload = raw
    return r.status, payload, dict(r.getheaders())


def raw_request(srv, text: bytes) -> int:
    with socket.create_connection(("127.0.0.1", srv.server_address[1]), timeout=30) as s:
        s.sendall(text)
        first = s.recv(4096).split(b"\r\n", 1)[0]
    return int(first.split()[1])


def sample_docs():
    return (json.loads((SAMPLE / "landmarks.json").read_text()), json.loads((SAMPLE / "strokes.json").read_text()))


def listing(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ----------------------------------------------------------------------------- refused


def test_binds_localhost_and_serves_the_page(server):
    assert server.server_address[0] == "127.0.0.1"
    status, body, headers = request(server, "GET", "/")
    assert status == 200 and b"<canvas id=\"photo\"" in body
    assert "default-src 'self'" in headers["Content-Security-Policy"]
    for path in ("/app.js", "/style.css"):
        assert request(server, "GET", path)[0] == 200
    status, state, _ = request(server, "GET", "/api/state")
    assert status == 200 and state["photo"] == {"name": "photo.jpg", "width": 900, "height": 1200}
    assert state["landmarks"] is None and state["strokes"] is None and state["ready"] is False


@pytest.mark.parametrize("path", ["/../order.yaml", "/%2e%2e/%2e%2e/etc/passwd", "/api/../annotate.py",
                                  "/web/app.js", "/order.yaml", "/scan.ply", "/api/file/landmarks.json",
                                  "//etc/passwd", "/.backup"])
def test_unknown_and_traversal_paths_are_not_served(server, path):
    assert request(server, "GET", path)[0] == 404


def test_foreign_host_and_origin_are_refused(server, customer):
    lm, st = sample_docs()
    assert request(server, "GET", "/api/state", headers={"Host": "evil.example:80"})[0] == 403
    status, body, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": lm}},
                              headers={"Origin": "http://evil.example"})
    assert status == 403 and not (customer / "landmarks.json").exists()


def test_bad_bodies_are_refused(server, customer):
    lm, _ = sample_docs()
    good = json.dumps({"files": {"landmarks.json": lm}}).encode()
    before = listing(customer)
    assert request(server, "POST", "/api/save", good, ctype="text/plain")[0] == 415
    assert request(server, "POST", "/api/save", good, ctype="application/x-www-form-urlencoded")[0] == 415
    assert request(server, "POST", "/api/save", b"{not json", ctype="application/json")[0] == 400
    assert request(server, "POST", "/api/save", b'{"files": NaN}', ctype="application/json")[0] == 400
    assert request(server, "POST", "/api/save", [1, 2])[0] == 400
    port = server.server_address[1]
    head = f"POST /api/save HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
    assert raw_request(server, (head + "\r\n").encode()) == 411  # no Content-Length
    assert raw_request(server, (head + "Transfer-Encoding: chunked\r\n\r\n").encode()) == 411
    # refused from the header alone: the body is never read
    assert raw_request(server, (head + f"Content-Length: {MAX_BODY + 1}\r\n\r\n").encode()) == 413
    big = json.dumps({"files": {"landmarks.json": {"photo": {}, "scan": {}, "pad": "x" * (MAX_BODY + 10)}}}).encode()
    assert raw_request(server, (head + f"Content-Length: {len(big)}\r\n\r\n").encode() + big[:65536]) == 413
    assert request(server, "PUT", "/api/save", good)[0] == 405
    assert request(server, "DELETE", "/api/state")[0] == 405
    assert listing(customer) == before


@pytest.mark.parametrize("name", ["order.yaml", "READY", "photo.jpg", "../landmarks.json", "/tmp/x.json",
                                  ".backup/landmarks.json", "strokes.suggested.json", "landmarks.json/"])
def test_only_the_annotation_files_may_be_saved(server, customer, name):
    lm, _ = sample_docs()
    before = listing(customer)
    status, body, _ = request(server, "POST", "/api/save", {"files": {name: lm, "landmarks.json": lm}})
    assert status == 403 and "may only save" in body["error"]
    assert listing(customer) == before
    assert not (customer.parent / "landmarks.json").exists()


def test_symlinks_out_of_the_folder_are_not_written_through(server, customer, tmp_path):
    lm, _ = sample_docs()
    outside = tmp_path / "outside.json"
    outside.write_text("{}")
    (customer / "landmarks.json").symlink_to(outside)
    status, body, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": lm}})
    assert status == 403 and "link" in body["error"]
    assert outside.read_text() == "{}" and (customer / "landmarks.json").is_symlink()
    # a backup folder linked elsewhere is refused as well, before anything is replaced
    (customer / "landmarks.json").unlink()
    (customer / "landmarks.json").write_text(json.dumps(lm))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (customer / ".backup").symlink_to(elsewhere)
    status, body, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": lm}})
    assert status == 403
    assert list(elsewhere.iterdir()) == []


# ----------------------------------------------------------------------------- save


def test_invalid_save_writes_nothing_and_returns_the_problems(server, customer):
    lm, st = sample_docs()
    few = {"photo": dict(list(lm["photo"].items())[:3]), "scan": dict(list(lm["scan"].items())[:3])}
    status, body, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": few, "strokes.json": st}})
    assert status == 422 and not body["ok"] and body["written"] == []
    assert any(p["code"] == "too-few-landmarks" and p["file"] == "landmarks.json" for p in body["problems"])
    # valid landmarks with an invalid stroke (A > B, the paper's crow's-feet typo): neither file is written
    bad = json.loads(json.dumps(st))
    bad["wrinkles"][3].update(A=30, B=0)
    status, body, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": lm, "strokes.json": bad}})
    assert status == 422
    p = [p for p in body["problems"] if p["code"] == "a-greater-than-b"]
    assert p and "A = 0, B = 30" in p[0]["fix"]
    # a scan in the wrong units (same check as `wrinkleproc check`)
    cm = {"photo": lm["photo"], "scan": {k: (np.asarray(v) / 10).tolist() for k, v in lm["scan"].items()}}
    status, body, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": cm}})
    assert status == 422 and any(p["code"] == "implausible-scale" for p in body["problems"])
    assert not (customer / "landmarks.json").exists() and not (customer / "strokes.json").exists()
    assert not (customer / ".backup").exists()


def test_save_writes_and_keeps_the_previous_version(server, customer):
    lm, st = sample_docs()
    status, body, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": lm, "strokes.json": st}})
    assert status == 200 and body["ok"] and sorted(body["written"]) == ["landmarks.json", "strokes.json"]
    assert body["backups"] == []
    assert json.loads((customer / "landmarks.json").read_text()) == lm
    first = (customer / "strokes.json").read_bytes()
    st2 = json.loads(json.dumps(st))
    st2["wrinkles"] = st2["wrinkles"][:2]
    status, body, _ = request(server, "POST", "/api/save", {"files": {"strokes.json": st2}})
    assert status == 200 and body["written"] == ["strokes.json"] and len(body["backups"]) == 1
    backup = customer / body["backups"][0]
    assert backup.parent.name == ".backup" and backup.read_bytes() == first
    assert len(json.loads((customer / "strokes.json").read_text())["wrinkles"]) == 2
    assert not [p for p in customer.iterdir() if p.name.startswith(".tmp-")]
    status, state, _ = request(server, "GET", "/api/state")
    assert state["landmarks"] == lm and state["strokes"] == st2


def test_mark_ready_writes_checksums_that_check_accepts(server, customer):
    lm, st = sample_docs()
    status, body, _ = request(server, "POST", "/api/ready", {})
    assert status == 422 and not body["ok"] and not (customer / "READY").exists()
    codes = {p["code"] for p in body["problems"]}
    assert "missing-strokes" in codes and "landmarks-automatic" in codes  # landmarks.json is optional (issue 13)
    assert request(server, "POST", "/api/save", {"files": {"landmarks.json": lm, "strokes.json": st}})[0] == 200
    status, body, _ = request(server, "POST", "/api/ready", {})
    assert status == 200 and body["ok"], body
    manifest = json.loads((customer / "READY").read_text())
    assert set(manifest["files"]) == {"photo.jpg", "scan.ply", "order.yaml", "landmarks.json", "strokes.json"}
    for name, digest in manifest["files"].items():
        assert sha256_file(customer / name) == digest
    result = check_folder(customer)
    assert result.valid and result.ready, [p.line() for p in result.problems]
    proc = subprocess.run([sys.executable, "-m", "wrinkleproc", "check", str(customer)], capture_output=True,
                          text=True, cwd=REPO)
    assert proc.returncode == 0 and "[ready]" in proc.stdout, proc.stdout
    # a later save withdraws READY (its checksums would no longer match) and keeps it as a backup
    status, body, _ = request(server, "POST", "/api/save", {"files": {"strokes.json": st}})
    assert status == 200 and body["ready_withdrawn"]
    assert not (customer / "READY").exists() and any(b.startswith(".backup/READY.") for b in body["backups"])
    assert check_folder(customer).valid and not check_folder(customer).ready


# ----------------------------------------------------------------------------- scan views


def test_pick_lands_on_the_scan_surface(server, customer):
    import trimesh

    from wrinkleproc.camera import Camera

    view = {"yaw": 20, "pitch": 5, "front": "+z", "up": "+y"}
    status, body, _ = request(server, "POST", "/api/scan/view", {"view": view})
    assert status == 200
    cam = Camera.from_json(body["camera"])
    mesh = trimesh.load(customer / "scan.ply", force="mesh", process=False)
    tip = json.loads((SAMPLE / "landmarks.json").read_text())["scan"]["pronasale"]
    px = cam.project(np.array([tip]))[0]
    status, hit, _ = request(server, "POST", "/api/scan/pick", {"view": view, "x": px[0], "y": px[1]})
    assert status == 200 and hit["hit"]
    assert np.linalg.norm(np.subtract(hit["point"], tip)) < 0.2  # the nose tip is visible from here
    assert np.linalg.norm(cam.project(np.array([hit["point"]]))[0] - px) < 1e-3
    assert trimesh.proximity.closest_point(mesh, np.array([hit["point"]]))[1][0] < 1e-6
    status, miss, _ = request(server, "POST", "/api/scan/pick", {"view": view, "x": 1, "y": 1})
    assert status == 200 and miss == {"hit": False}
    assert request(server, "POST", "/api/scan/pick", {"view": {"front": "+z", "up": "+z"}, "x": 1, "y": 1})[0] == 400
    assert request(server, "POST", "/api/scan/pick", {"view": {"front": "up"}, "x": 1, "y": 1})[0] == 400
    assert request(server, "POST", "/api/scan/pick", {"view": view, "x": "a", "y": 1})[0] == 400


def test_cli_prints_its_address(customer):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "wrinkleproc", "annotate", str(customer), "--port", "0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO, env=env)
    try:
        line = proc.stdout.readline()
        assert "http://127.0.0.1:" in line, line + proc.stderr.read()
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        conn.request("GET", "/api/state")
        r = conn.getresponse()
        assert r.status == 200 and json.loads(r.read())["customer"] == "alice-frontal"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_cli_rejects_a_folder_without_photo(tmp_path):
    empty = tmp_path / "nobody"
    empty.mkdir()
    proc = subprocess.run([sys.executable, "-m", "wrinkleproc", "annotate", str(empty), "--port", "0"],
                          capture_output=True, text=True, cwd=REPO, timeout=60)
    assert proc.returncode == 2 and "nobody/photo.jpg" in proc.stderr and "Traceback" not in proc.stderr


def test_preview_without_landmarks_shows_the_problem(server, customer):
    status, body, _ = request(server, "POST", "/api/preview", {})
    assert status == 422 and not body["ok"]
    # landmarks.json is optional (issue 13): the missing strokes are the problem shown
    assert body["problems"] and body["problems"][0]["file"] == "strokes.json"
    assert "Traceback" not in json.dumps(body)


def test_scan_in_centimetres(tmp_path):
    """chen-close's scan is in cm (order.yaml): picks and saves stay in the scan's own units."""
    src = REPO / "samples" / "queue" / "chen-close"
    dest = tmp_path / "chen-close"
    shutil.copytree(src, dest)
    (dest / "READY").unlink()
    srv = serve(dest, 0, small_views())
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        lm = json.loads((src / "landmarks.json").read_text())
        st = json.loads((src / "strokes.json").read_text())
        status, state, _ = request(srv, "GET", "/api/state")
        assert state["scan"] == {"name": "scan.obj", "units": "cm", "mm_per_unit": 10.0}
        from wrinkleproc.camera import Camera

        view = {"yaw": 0, "pitch": 0, "front": "+z", "up": "+y"}
        cam = Camera.from_json(request(srv, "POST", "/api/scan/view", {"view": view})[1]["camera"])
        px = cam.project(np.array([lm["scan"]["pronasale"]]))[0]
        hit = request(srv, "POST", "/api/scan/pick", {"view": view, "x": px[0], "y": px[1]})[1]
        assert np.linalg.norm(np.subtract(hit["point"], lm["scan"]["pronasale"])) < 0.02  # cm
        assert request(srv, "POST", "/api/save", {"files": {"landmarks.json": lm, "strokes.json": st}})[0] == 200
        status, body, _ = request(srv, "POST", "/api/ready", {})
        assert status == 200 and body["ok"]
        assert check_folder(dest).valid
    finally:
        srv.shutdown()
        srv.server_close()


# ----------------------------------------------------------------------------- live checks (issue 18)


def _moved(lm: dict, name: str, by_eye: float) -> dict:
    """landmarks.json with one photo point moved by ``by_eye`` x the outer-eye distance."""
    out = json.loads(json.dumps(lm))
    eye = np.linalg.norm(np.subtract(lm["photo"]["exocanthion_l"], lm["photo"]["exocanthion_r"]))
    out["photo"][name] = (np.asarray(lm["photo"][name]) + [by_eye * eye, 0.0]).tolist()
    return out


def test_live_check_flags_the_landmark_that_is_off(server, customer):
    lm, st = sample_docs()
    limit = load_config()["alignment"]["max_landmark_pct_eye"]
    few = {"photo": dict(list(lm["photo"].items())[:5]), "scan": dict(list(lm["scan"].items())[:5])}
    status, body, _ = request(server, "POST", "/api/check", {"landmarks": few})
    assert status == 200 and not body["ran"] and body["min_pairs"] == 6  # nothing computed below 6 pairs
    status, good, _ = request(server, "POST", "/api/check", {"landmarks": lm})
    assert status == 200 and good["ran"] and good["ok"] and good["off"] == []
    assert set(good["residuals"]) == set(lm["photo"]) & set(lm["scan"])
    assert max(r["pct"] for r in good["residuals"].values()) < limit
    # the sample's photo points carry 1.5 px of noise: the residuals are of that size
    assert 0.2 < good["rms_px"] < 3.0
    # pronasale dragged by a quarter of the eye distance: flagged, the others stay under the limit
    bad = _moved(lm, "pronasale", 0.25)
    status, body, _ = request(server, "POST", "/api/check", {"landmarks": bad})
    assert status == 422 and body["ran"] and not body["ok"]
    assert body["off"] == ["pronasale"] and body["residuals"]["pronasale"]["pct"] > limit
    assert all(r["pct"] < limit for n, r in body["residuals"].items() if n != "pronasale")
    assert any(p["code"] == "alignment-landmark-residual" and "pronasale" in p["message"] for p in body["problems"])
    # Save writes it with a warning; Mark ready refuses with the same reason and writes no READY
    status, saved, _ = request(server, "POST", "/api/save", {"files": {"landmarks.json": bad, "strokes.json": st}})
    assert status == 200 and saved["written"] == ["landmarks.json", "strokes.json"]
    warn = [p for p in saved["problems"] if p["code"] == "alignment-landmark-residual"]
    assert warn and warn[0]["severity"] == "warning" and "nightly run will reject" in warn[0]["message"]
    status, ready, _ = request(server, "POST", "/api/ready", {})
    assert status == 422 and not (customer / "READY").exists()
    assert any(p["code"] == "alignment-landmark-residual" and "pronasale" in p["message"] for p in ready["problems"])
    assert request(server, "POST", "/api/save", {"files": {"landmarks.json": lm}})[0] == 200
    assert request(server, "POST", "/api/ready", {})[0] == 200 and (customer / "READY").is_file()
    # an eye corner dragged onto the other eye spoils the whole fit (and the photo's eye distance):
    # measured against the fit of the others, it alone is off, by about one eye distance
    onto = json.loads(json.dumps(lm))
    onto["photo"]["exocanthion_r"] = (np.asarray(lm["photo"]["exocanthion_l"]) - [10.0, 0.0]).tolist()
    status, body, _ = request(server, "POST", "/api/check", {"landmarks": onto})
    assert status == 422 and body["excluded"] == ["exocanthion_r"] and body["off"] == ["exocanthion_r"]
    assert 80 < body["residuals"]["exocanthion_r"]["pct"] < 120 and body["rest_rms_pct_eye"] < limit
    assert all(r["pct"] < limit for n, r in body["residuals"].items() if n != "exocanthion_r")


def test_live_check_finds_strokes_off_the_scan(server, customer):
    lm, st = sample_docs()
    strokes = st["wrinkles"][:3]
    off = dict(strokes[0], id="in-the-air", points=[[20, 30], [120, 40]])  # the photo's top-left corner: no head
    twin = dict(strokes[1])  # a duplicated id still gets its own answer
    status, body, _ = request(server, "POST", "/api/check", {"landmarks": lm, "strokes": strokes + [off, twin],
                                                           "suggested": [off]})
    assert status == 200, body
    assert [r["status"] for r in body["strokes"]] == ["ok", "ok", "ok", "off", "ok"]
    assert body["strokes"][0]["lost"] < 0.02 and "in-the-air" in body["strokes"][3]["problem"]
    assert body["suggested"][0]["status"] == "off"
    # Mark ready refuses a saved stroke the nightly projection would reject
    assert request(server, "POST", "/api/save", {"files": {"landmarks.json": lm,
                                                           "strokes.json": {"wrinkles": strokes + [off]}}})[0] == 200
    status, ready, _ = request(server, "POST", "/api/ready", {})
    assert status == 422 and not (customer / "READY").exists()
    assert [p["code"] for p in ready["problems"]] == ["stroke-off-scan"]


def test_print_preview_follows_the_relief_rule(tmp_path):
    """Order: MJF PA12 (0.2 mm minimum depth and width) at scale 0.5.  The relief rule
    (docs/printing.md): every wrinkle lifted by the same printed amount so that the
    shallowest one that can reach T = 0.2 x 1.15 within the x5 cap lands on T; one that
    cannot is capped and does not show until the print is 0.2 / (5 d s) times larger."""
    dest = tmp_path / "alice-frontal"
    shutil.copytree(SAMPLE, dest)
    (dest / "order.yaml").write_text("printer: mjf_pa12\nscale: 0.5\nbase: flat\n")
    srv = serve(dest, 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        lm, st = sample_docs()
        pts = st["wrinkles"][0]["points"]
        strokes = [{"id": "deep", "points": pts, "depth_mm": 0.6, "width_mm": 1.2},
                   {"id": "shallow", "points": pts, "depth_mm": 0.3, "width_mm": 1.2},
                   {"id": "faint", "points": pts, "depth_mm": 0.02, "width_mm": 1.2},
                   {"id": "broken", "points": pts, "depth_mm": -1}]
        status, body, _ = request(srv, "POST", "/api/print-preview", {"strokes": strokes, "landmarks": lm})
        assert status == 200, body
        t = body["target"]
        assert t["printer"] == "mjf_pa12" and t["scale"] == 0.5 and t["min_depth_mm"] == 0.2
        deep, shallow, faint, broken = body["strokes"]
        T = 0.2 * 1.15
        lift = T - 0.5 * 0.3
        assert shallow["printed_depth_mm"] == pytest.approx(T)
        assert deep["printed_depth_mm"] == pytest.approx(0.5 * 0.6 + lift)
        assert deep["gain"] == pytest.approx(1 + lift / 0.3) and deep["shows"] and shallow["shows"]
        assert faint["gain"] == pytest.approx(5.0) and faint["printed_depth_mm"] == pytest.approx(5 * 0.5 * 0.02)
        assert not faint["shows"] and faint["limited_by"] == "max_gain"
        assert faint["shows_at_height_mm"] == pytest.approx(t["height_mm"] * 0.2 / (5 * 0.02 * 0.5))
        assert broken is None
    finally:
        srv.shutdown()
        srv.server_close()


def test_suggest_needs_the_eye_corners(server):
    status, body, _ = request(server, "POST", "/api/suggest", {"landmarks": {"photo": {}, "scan": {}}})
    assert status == 422 and body["problems"][0]["code"] == "suggest-needs-landmarks"
    assert "Place automatically" in body["problems"][0]["fix"]


def test_view_camera_orbits_and_fills_the_view(server, customer):
    """The view's camera is camera.orbit_camera about the bounding-box centre (the page turns
    views with the same formula), zoomed so the scan fills 94 % of the view."""
    import trimesh

    mesh = trimesh.load(customer / "scan.ply", force="mesh", process=False)
    v = np.asarray(mesh.vertices)
    for yaw, pitch in [(0, 0), (-40, 20), (170, -60)]:
        status, body, _ = request(server, "POST", "/api/scan/view", {"view": {"yaw": yaw, "pitch": pitch}})
        assert status == 200 and body["view"]["yaw"] == yaw and body["view"]["pitch"] == pitch
        cam = Camera.from_json(body["camera"])
        o = body["orbit"]
        assert np.allclose(o["target"], (v.min(0) + v.max(0)) / 2)
        ref = orbit_camera(o["target"], o["distance"], yaw, pitch, front=o["front"], up=o["up"], focal_px=1.0,
                           width=cam.width, height=cam.height)
        assert np.allclose(cam.R, ref.R, atol=1e-9) and np.allclose(cam.t, ref.t, atol=1e-6)
        uv = cam.project(v)
        fill = max(np.ptp(uv[:, 0]) / cam.width, np.ptp(uv[:, 1]) / cam.height)
        assert fill == pytest.approx(0.94, abs=1e-6)
        assert uv.min() >= 0 and uv[:, 0].max() <= cam.width and uv[:, 1].max() <= cam.height
    status, cloud, _ = request(server, "GET", "/api/scan/cloud")
    pts = np.frombuffer(base64.b64decode(cloud["points"]), "<f4").reshape(-1, 3)
    assert status == 200 and len(pts) == cloud["count"] > 10000
    # the points lie on the surface
    d = trimesh.proximity.closest_point(mesh, pts[:: max(1, len(pts) // 300)])[1]
    assert d.max() < 1e-3 * np.ptp(v, axis=0).max()
    assert request(server, "POST", "/api/scan/view", {"view": {"yaw": "left"}})[0] == 400


def test_a_browser_that_goes_away_leaves_no_traceback(customer, capfd):
    """Closing a tab while a view renders used to print BrokenPipe tracebacks in the terminal."""
    config = load_config()
    config["annotate"] = dict(config["annotate"], view_width=64, view_height=80)
    srv = serve(customer, 0, config)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        port = srv.server_address[1]
        for k in range(9):
            body = json.dumps({"view": {"yaw": 3 * k + 1}}).encode()
            s = socket.create_connection(("127.0.0.1", port), timeout=30)
            s.sendall(f"POST /api/scan/view HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                      f"Content-Length: {len(body)}\r\n\r\n".encode() + body)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")  # RST on close
            s.close()
        deadline = time.time() + 120
        while len(srv.annotator._views) < 9 and time.time() < deadline:
            time.sleep(0.1)
        assert len(srv.annotator._views) == 9
        time.sleep(0.5)
        assert request(srv, "GET", "/api/state")[0] == 200  # still serving
    finally:
        srv.shutdown()
        srv.server_close()
    err = capfd.readouterr().err
    assert "Traceback" not in err and "BrokenPipe" not in err and "ConnectionReset" not in err, err
