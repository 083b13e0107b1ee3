"""The customer-folder contract: each malformed folder reports its exact problem and is left untouched."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPO, SAMPLE, small_scan_bytes, snapshot, write_manifest
from wrinkleproc.config import load_config
from wrinkleproc.validate import check_folder


@pytest.fixture(scope="session")
def small_scan(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("scan") / "scan.ply"
    path.write_bytes(small_scan_bytes())
    return path


@pytest.fixture
def folder(tmp_path, small_scan) -> Path:
    """A valid customer folder (sample photo, landmarks, strokes, order; a low-resolution scan of the same head)."""
    f = tmp_path / "cust-01"
    f.mkdir()
    for name in ("photo.jpg", "landmarks.json", "strokes.json", "order.yaml"):
        shutil.copyfile(SAMPLE / name, f / name)
    shutil.copyfile(small_scan, f / "scan.ply")
    write_manifest(f)
    return f




def edit_json(path: Path, fn) -> None:
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def test_valid_folder_passes(folder):
    r = check_folder(folder)
    assert r.valid, [p.line() for p in r.problems]
    assert r.ready
    c = r.customer_data
    assert c.photo_size == (900, 1200)
    assert all({"alpha", "A", "B", "bulge", "profile", "depth_mm", "width_mm"} <= set(w) for w in c.wrinkles)


def _set(path_key, value):
    def fn(d):
        obj = d
        for k in path_key[:-1]:
            obj = obj[k]
        obj[path_key[-1]] = value
    return fn


# Each case: (name, mutate(folder), expected file, expected code, a phrase the message or fix must contain)
def _m(fn):
    return fn


CASES = [
    ("missing photo", lambda f: (f / "photo.jpg").unlink(), "photo.jpg", "missing-photo", "photo is missing"),
    ("two photos", lambda f: shutil.copyfile(f / "photo.jpg", f / "photo.png"), "photo.jpg, photo.png",
     "duplicate-photo", "exactly one"),
    ("misnamed photo", lambda f: (f / "photo.jpg").rename(f / "Photo.JPG"), "Photo.JPG", "misnamed-photo",
     "rename it"),
    ("an iPhone's HEIC photo", lambda f: (f / "photo.jpg").rename(f / "photo.heic"), "photo.heic",
     "unsupported-photo-format", "export the photo as one of photo.jpg"),
    ("a LiDAR app's USDZ scan", lambda f: (f / "scan.ply").rename(f / "scan.usdz"), "scan.usdz",
     "unsupported-scan-format", "a renamed file is still the old format"),
    ("photo is a text file", lambda f: (f / "photo.jpg").write_text("this is not a photo\n"), "photo.jpg",
     "photo-undecodable", "not an image"),
    ("truncated photo", lambda f: (f / "photo.jpg").write_bytes((f / "photo.jpg").read_bytes()[:5000]), "photo.jpg",
     "photo-undecodable", "truncated"),
    ("zero-byte photo", lambda f: (f / "photo.jpg").write_bytes(b""), "photo.jpg", "empty-photo", "0 bytes"),
    ("missing scan", lambda f: (f / "scan.ply").unlink(), "scan.ply", "missing-scan", "scan is missing"),
    ("two scans", lambda f: shutil.copyfile(f / "scan.ply", f / "scan.stl"), "scan.ply, scan.stl", "duplicate-scan",
     "exactly one"),
    ("zero-byte scan", lambda f: (f / "scan.ply").write_bytes(b""), "scan.ply", "empty-scan", "0 bytes"),
    ("garbage scan", lambda f: (f / "scan.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\ngarbage"),
     "scan.ply", "scan-unreadable", "re-export"),
    ("point cloud", lambda f: (f / "scan.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "end_header\n0 0 0\n1 0 0\n0 1 0\n"), "scan.ply", "scan-no-faces", "point cloud"),
    ("NaN vertices", lambda f: (f / "scan.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\nnan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
     "scan.ply", "scan-nonfinite", "NaN"),
    ("landmarks syntax", lambda f: (f / "landmarks.json").write_text('{"photo": {\n  "a": [1, 2],\n  "b": [3 4]}}'),
     "landmarks.json", "invalid-json", "line 3, column"),
    ("landmarks NaN literal", lambda f: (f / "landmarks.json").write_text(
        (f / "landmarks.json").read_text().replace("[", "[NaN, ", 1)), "landmarks.json", "invalid-json", "NaN"),
    ("landmarks duplicate key", lambda f: (f / "landmarks.json").write_text(
        '{"photo": {"pronasale": [1, 2], "pronasale": [3, 4]}, "scan": {}}'), "landmarks.json", "invalid-json",
     "appears twice"),
    ("scan landmark with 2 coordinates", lambda f: edit_json(f / "landmarks.json", _set(["scan", "pronasale"], [1, 2])),
     "landmarks.json", "schema", "scan.pronasale"),
    ("too few landmarks", lambda f: edit_json(f / "landmarks.json", lambda d: d.update(
        scan={k: v for k, v in list(d["scan"].items())[:5]})), "landmarks.json", "too-few-landmarks",
     "only 5 landmark names"),
    ("landmark outside photo", lambda f: edit_json(f / "landmarks.json", _set(["photo", "pogonion"], [450, 1500])),
     "landmarks.json", "landmark-outside", "photo.pogonion"),
    ("duplicate landmark position", lambda f: edit_json(f / "landmarks.json", lambda d: d["photo"].update(
        nasion=d["photo"]["glabella"])), "landmarks.json", "duplicate-landmark", "same position"),
    ("mirrored landmarks", lambda f: edit_json(f / "landmarks.json", lambda d: d.update(photo={
        (k[:-2] + {"_r": "_l", "_l": "_r"}[k[-2:]] if k[-2:] in ("_r", "_l") else k): v
        for k, v in d["photo"].items()})), "landmarks.json", "mirrored-landmarks", "swapped"),
    ("stroke with one point", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][0].update(
        points=[[400, 300]])), "strokes.json", "schema", "at least 2 points"),
    ("stroke outside photo", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][0]["points"].append(
        [2000, 300])), "strokes.json", "stroke-outside", "outside the 900x1200 photo"),
    ("alpha out of range", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][0].update(alpha=1.2)),
     "strokes.json", "alpha-range", "outside (0, 1)"),
    ("A greater than B (paper's crow's feet)", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][3].update(
        A=30, B=0)), "strokes.json", "a-greater-than-b", "A = 0, B = 30"),
    ("negative depth", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][0].update(depth_mm=-0.2)),
     "strokes.json", "depth_mm-range", "greater than 0"),
    ("implausible width", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][0].update(width_mm=80)),
     "strokes.json", "width_mm-range", "implausibly large"),
    ("duplicate wrinkle id", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][1].update(
        id=d["wrinkles"][0]["id"])), "strokes.json", "duplicate-id", "share the id"),
    ("unknown stroke key", lambda f: edit_json(f / "strokes.json", lambda d: d["wrinkles"][0].update(depht_mm=1)),
     "strokes.json", "schema", "depht_mm"),
    ("checksum mismatch", lambda f: (f / "strokes.json").write_text((f / "strokes.json").read_text() + " "),
     "strokes.json", "checksum-mismatch", "changed"),
    ("manifest lists a missing file", lambda f: edit_json(f / "READY", lambda d: d["files"].update(
        {"extra.txt": "0" * 64})), "READY", "manifest-missing-file", "extra.txt"),
    ("scan claimed in metres", lambda f: (f / "order.yaml").write_text("scan_units: m\n"), "order.yaml",
     "implausible-scale", "scan_units: mm"),
    ("order.yaml syntax", lambda f: (f / "order.yaml").write_text("printer: sla_resin\nheight_mm: [100\n"),
     "order.yaml", "invalid-yaml", "line 3"),
    ("height and scale", lambda f: (f / "order.yaml").write_text("height_mm: 100\nscale: 0.25\n"), "order.yaml",
     "schema", "both height_mm and scale"),
    ("bad base value", lambda f: (f / "order.yaml").write_text("base: pedestal\n"), "order.yaml", "schema",
     "pedestal"),
    # "landmarks missing" is no longer a defect (issue 13): landmarks.json is optional, the check warns
    # `landmarks-automatic` (tests/test_autolandmarks.py::test_landmarks_json_is_optional_for_the_folder_check)
    ("symlink outside", lambda f: ((f / "photo.jpg").unlink(), os.symlink(SAMPLE / "photo.jpg", f / "photo.jpg")),
     "photo.jpg", "symlink-outside", "outside the customer folder"),
]


@pytest.mark.parametrize("name,mutate,file,code,phrase", CASES, ids=[c[0] for c in CASES])
def test_malformed_folder(folder, name, mutate, file, code, phrase):
    mutate(folder)
    if code not in ("checksum-mismatch", "manifest-missing-file") and (folder / "READY").exists():
        write_manifest(folder)  # isolate the defect under test from the checksum check
    before = snapshot(folder)
    r = check_folder(folder)
    after = snapshot(folder)
    assert after == before, "check_folder changed the customer's files"
    assert not r.valid
    errors = [p for p in r.problems if p.severity == "error"]
    hits = [p for p in errors if p.code == code and p.file == file]
    assert hits, f"expected {code} on {file}, got {[(p.code, p.file, p.message) for p in errors]}"
    text = " ".join(p.message + " " + p.fix for p in hits)
    assert phrase in text, text
    assert all(p.customer == "cust-01" for p in errors)
    assert all(p.fix for p in errors)


def test_scan_in_cm_without_units_suggests_cm(folder):
    import trimesh

    m = trimesh.load(folder / "scan.ply", process=False)
    m.vertices *= 0.1
    m.export(folder / "scan.ply", encoding="binary")
    edit_json(folder / "landmarks.json", lambda d: d.update(scan={k: [c * 0.1 for c in v] for k, v in d["scan"].items()}))
    write_manifest(folder)
    r = check_folder(folder)
    hits = [p for p in r.problems if p.code == "implausible-scale"]
    assert hits and "scan_units: cm" in hits[0].fix
    (folder / "order.yaml").write_text("scan_units: cm\n")
    write_manifest(folder)
    r = check_folder(folder)
    assert r.valid, [p.line() for p in r.problems]
    assert r.customer_data.mm_per_unit == 10.0


def test_size_limits_from_config(folder):
    cfg = load_config(overrides={"limits": {"max_megapixels": 0.5, "max_triangles": 1000}})
    r = check_folder(folder, cfg)
    codes = {(p.code, p.file) for p in r.problems}
    assert ("photo-too-large", "photo.jpg") in codes
    assert ("scan-too-large", "scan.ply") in codes


def test_bad_customer_id(tmp_path, folder):
    bad = tmp_path / "bad name!"
    shutil.copytree(folder, bad)
    r = check_folder(bad)
    assert any(p.code == "bad-customer-id" for p in r.problems)


def test_waiting_folder_is_valid_but_not_ready(folder):
    (folder / "READY").unlink()
    r = check_folder(folder)
    assert r.valid and not r.ready
    assert any(p.code == "waiting" and p.severity == "warning" for p in r.problems)


def test_unknown_printer(folder):
    from wrinkleproc.config import DEFAULT_PRINTERS

    if not DEFAULT_PRINTERS.exists():
        pytest.skip("config/printers.yaml not present yet")
    (folder / "order.yaml").write_text("printer: laser-cutter\n")
    write_manifest(folder)
    r = check_folder(folder)
    hits = [p for p in r.problems if p.code == "unknown-printer"]
    assert hits and "laser-cutter" in hits[0].message


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "wrinkleproc", "check", *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, timeout=120)


def test_cli_samples_pass():
    queue = sorted((REPO / "samples" / "queue").iterdir())
    assert len(queue) >= 3
    r = _cli(*queue)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count(": OK [ready]") == len(queue)


def test_cli_bad_sample_rejected_with_json():
    bad = sorted((REPO / "samples" / "bad").iterdir())
    r = _cli("--json", *bad)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    data = json.loads(r.stdout)
    assert data["valid"] is False
    codes = {p["code"] for c in data["customers"] for p in c["problems"]}
    assert {"a-greater-than-b", "landmark-outside", "implausible-scale"} <= codes


def test_cli_mixed_exit_code_and_lines(folder):
    bad = folder.parent / "cust-02"
    shutil.copytree(folder, bad)
    (bad / "scan.ply").write_bytes(b"")
    r = _cli(folder, bad)
    assert r.returncode == 2
    assert "cust-01: OK" in r.stdout
    assert "cust-02/scan.ply: is empty (0 bytes). Fix: copy the scan again" in r.stdout
    assert "Traceback" not in r.stdout + r.stderr


def test_an_obj_whose_texture_is_not_in_the_folder_warns_and_says_which(folder):
    """A textured OBJ needs its MTL and the MTL's texture beside it; without them the scan's colour
    is silently lost. The check names the missing file (a case slip: the file to rename); the
    folder stays valid (it prints, coloured from the photo)."""
    import trimesh

    mesh = trimesh.load(folder / "scan.ply", process=False)
    (folder / "scan.ply").unlink()
    (folder / "scan.obj").write_text("mtllib scan.mtl\nusemtl skin\n" + trimesh.exchange.obj.export_obj(
        mesh, include_normals=False, include_color=False, include_texture=False, header=None))
    (folder / "scan.mtl").write_text("newmtl skin\nKd 1 1 1\nmap_Kd -s 1 1 1 head texture.png\n")

    def texture_warnings():
        write_manifest(folder)
        r = check_folder(folder)
        assert r.valid, [p.line() for p in r.problems if p.severity == "error"]
        return [p for p in r.problems if p.code == "missing-texture"]

    (w,) = texture_warnings()
    assert w.severity == "warning" and w.file == "scan.obj" and "head texture.png" in w.message
    assert "copy head texture.png" in w.fix
    (folder / "Head Texture.PNG").write_bytes(b"\x89PNG\r\n\x1a\n")
    (w,) = texture_warnings()
    assert "rename Head Texture.PNG to head texture.png" in w.fix
    (folder / "Head Texture.PNG").rename(folder / "head texture.png")
    assert texture_warnings() == []
    (folder / "scan.mtl").unlink()
    (w,) = texture_warnings()
    assert "the material file scan.mtl" in w.message


def test_a_scan_in_inches_is_named_and_accepted_with_scan_units_inch(folder):
    """A scan exported in inches (some US scanner software): the check says so and which order
    field fixes it, and that field is accepted (it was not a value scan_units allowed)."""
    import trimesh

    mesh = trimesh.load(folder / "scan.ply", process=False)
    mesh.apply_scale(1 / 25.4)
    mesh.export(folder / "scan.ply")
    edit_json(folder / "landmarks.json",
              lambda d: d.update(scan={n: [c / 25.4 for c in p] for n, p in d["scan"].items()}))
    write_manifest(folder)
    (bad,) = [p for p in check_folder(folder).problems if p.code == "implausible-scale"]
    assert "set `scan_units: inch` in order.yaml" in bad.fix
    with open(folder / "order.yaml", "a") as fh:
        fh.write("\nscan_units: inch\n")
    write_manifest(folder)
    r = check_folder(folder)
    assert r.valid, [p.line() for p in r.problems if p.severity == "error"]
    assert r.customer_data.mm_per_unit == pytest.approx(25.4)
