"""The annotation server's API: what it refuses, how it saves, and "Mark ready"."""

from __future__ import annotations

import http.client
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from wrinkleproc.annotate import MAX_BODY, serve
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


@pytest.fixture()
def server(customer):
    srv = serve(customer, 0)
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
    srv = serve(dest, 0)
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
