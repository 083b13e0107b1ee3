"""A corpus of hostile customer folders, through `wrinkleproc check` and through the nightly run.

Each case damages one thing in an otherwise valid folder (truncated or empty files, a text
file posing as a photo, NaN vertices, face indices out of range, a scan header claiming ten
million triangles, absurd numbers, unicode and spaces, symbolic links leading out or in a
loop).  Every one is rejected with its own operator-facing problem, without a traceback,
and — in the nightly run — without stopping the valid customer next to it.  No folder
changes by a byte.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import SAMPLE, small_folder, small_scan_bytes, snapshot
from wrinkleproc.validate import check_folder

REPO = Path(__file__).resolve().parents[1]
TEN_MILLION = 10_000_000


@pytest.fixture(scope="module")
def scan_bytes() -> bytes:
    return small_scan_bytes()


def _ply_ascii(vertices, faces) -> str:
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(vertices)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    return head + "".join(" ".join(map(str, v)) + "\n" for v in vertices) + "".join(
        "3 " + " ".join(map(str, f)) + "\n" for f in faces)


def _nan_ply(f: Path) -> None:
    import trimesh

    m = trimesh.load(f / "scan.ply", process=False)
    v = np.array(m.vertices)
    v[::500] = np.nan
    (f / "scan.ply").write_bytes(trimesh.exchange.ply.export_ply(trimesh.Trimesh(v, m.faces, process=False),
                                                                 encoding="binary"))


def _stl_claiming_10m(f: Path) -> None:
    (f / "scan.ply").unlink()
    # a binary STL header (80 bytes + facet count) claiming 10M facets, with only 10 facets of body
    (f / "scan.stl").write_bytes(b"\0" * 80 + struct.pack("<I", TEN_MILLION) + b"\0" * 50 * 10)


def _ply_claiming_10m_sparse(f: Path) -> None:
    head = (b"ply\nformat binary_little_endian 1.0\nelement vertex 5000000\nproperty float x\nproperty float y\n"
            b"property float z\nelement face %d\nproperty list uchar int vertex_indices\nend_header\n" % TEN_MILLION)
    with open(f / "scan.ply", "wb") as fh:
        fh.write(head)
        fh.truncate(len(head) + 5_000_000 * 12 + TEN_MILLION * 13)  # sparse: the right size, no data on disk


def _png_bomb(f: Path) -> None:
    """A PNG header claiming 100000 x 100000 pixels (10 gigapixels) and no image data."""
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    (f / "photo.jpg").unlink()
    (f / "photo.png").write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 100000, 100000, 8, 2,
                                                                                      0, 0, 0)) + chunk(b"IEND", b""))


def _edit(name, fn):
    def mutate(f: Path) -> None:
        d = json.loads((f / name).read_text())
        fn(d)
        (f / name).write_text(json.dumps(d))
    return mutate


def _set_lm(half, key, value):
    return _edit("landmarks.json", lambda d: d[half].__setitem__(key, value))


def _set_stroke(key, value):
    return _edit("strokes.json", lambda d: d["wrinkles"][0].__setitem__(key, value))


def _symlink(name, target):
    def mutate(f: Path) -> None:
        if (f / name).exists():
            (f / name).unlink()
        os.symlink(target, f / name)
    return mutate


def _all(*fns):
    def mutate(f: Path) -> None:
        for fn in fns:
            fn(f)
    return mutate


# id (the folder name), mutate(folder), expected (file, code)
CORPUS = [
    ("truncated-photo", lambda f: (f / "photo.jpg").write_bytes((SAMPLE / "photo.jpg").read_bytes()[:3000]),
     ("photo.jpg", "photo-undecodable")),
    ("zero-byte-photo", lambda f: (f / "photo.jpg").write_bytes(b""), ("photo.jpg", "empty-photo")),
    ("text-as-photo", lambda f: (f / "photo.jpg").write_text("Dear shop, please find my photo attached.\n"),
     ("photo.jpg", "photo-undecodable")),
    ("png-bomb-header", _png_bomb, ("photo.png", "photo-too-large")),
    ("truncated-scan", lambda f: (f / "scan.ply").write_bytes((f / "scan.ply").read_bytes()[:20000]),
     ("scan.ply", "scan-unreadable")),
    ("zero-byte-scan", lambda f: (f / "scan.ply").write_bytes(b""), ("scan.ply", "empty-scan")),
    ("nan-vertices", _nan_ply, ("scan.ply", "scan-nonfinite")),
    ("index-out-of-range", lambda f: (f / "scan.ply").write_text(
        _ply_ascii([[0, 0, 0], [90, 0, 0], [0, 90, 0]], [[0, 1, 2], [0, 1, 3]])), ("scan.ply", "scan-bad-index")),
    ("stl-header-10m", _stl_claiming_10m, ("scan.stl", "scan-too-large")),
    ("ply-header-10m-sparse", _ply_claiming_10m_sparse, ("scan.ply", "scan-too-large")),
    ("landmark-1e308", _set_lm("photo", "pronasale", [1e308, 1e308]), ("landmarks.json", "landmark-outside")),
    ("scan-landmark-1e308", _set_lm("scan", "exocanthion_r", [1e308, -1e308, 0]),
     ("landmarks.json", "implausible-scale")),
    ("negative-width", _set_stroke("width_mm", -1.2), ("strokes.json", "width_mm-range")),
    ("depth-1e308", _set_stroke("depth_mm", 1e308), ("strokes.json", "depth_mm-range")),
    ("height-1e308", lambda f: (f / "order.yaml").write_text("height_mm: 1.0e+308\n"), ("order.yaml", "schema")),
    ("negative-scale", lambda f: (f / "order.yaml").write_text("scale: -0.3\n"), ("order.yaml", "schema")),
    ("unicode-photo-name", lambda f: (f / "photo.jpg").rename(f / "foto de José (1).jpg"),
     ("photo.jpg", "missing-photo")),
    ("photo-with-space", lambda f: (f / "photo.jpg").rename(f / "photo .jpg"), ("photo .jpg", "misnamed-photo")),
    ("symlink-out", _symlink("photo.jpg", str(SAMPLE / "photo.jpg")), ("photo.jpg", "symlink-outside")),
    ("symlink-to-etc", _all(lambda f: (f / "scan.ply").unlink(), _symlink("scan.ply", "/etc/hostname")),
     ("scan.ply", "symlink-outside")),
    ("symlink-dangling", _symlink("strokes.json", "../../nowhere/strokes.json"), ("strokes.json", "symlink-outside")),
    ("symlink-loop", _symlink("landmarks.json", "landmarks.json"), ("landmarks.json", "symlink-loop")),
    ("ready-is-a-folder", lambda f: ((f / "READY").unlink(), (f / "READY").mkdir()), ("READY", "ready-invalid")),
]
# Folder names that are not customer ids: rejected by `check`, skipped by the workflow, listed as rejected.
BAD_NAMES = ["José García", "new folder"]


# One of each kind goes through a real nightly run next to a valid customer (a rejected customer's build, with
# its report, costs ~4 s); every case goes through the pipeline's entry point (test_process_rejects_each).
NIGHTLY = ("truncated-photo", "text-as-photo", "zero-byte-scan", "nan-vertices", "index-out-of-range",
           "ply-header-10m-sparse", "landmark-1e308", "negative-width", "height-1e308", "unicode-photo-name",
           "symlink-out", "symlink-loop")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, scan_bytes):
    root = tmp_path_factory.mktemp("hostile")
    queue = root / "queue"
    folders = {}
    for cid, mutate, expected in CORPUS:
        f = small_folder(queue / cid, scan_bytes)
        mutate(f)
        folders[cid] = (f, expected)
    for name in BAD_NAMES:
        small_folder(queue / name, scan_bytes)
    small_folder(queue / "valid-01", scan_bytes)
    return {"root": root, "queue": queue, "folders": folders, "before": snapshot(queue)}


@pytest.mark.parametrize("cid", [c[0] for c in CORPUS])
def test_process_rejects_each(corpus, cid, tmp_path):
    """The pipeline's entry point (what `wrinkleproc process` and the build job call): status rejected at the
    validate stage with the problem's line, summary.json written, no STL, the folder untouched."""
    from wrinkleproc.pipeline import process_customer

    folder, (file, code) = corpus["folders"][cid]
    before = snapshot(folder)
    s = process_customer(folder, tmp_path / "out", render_previews=False)
    assert s["status"] == "rejected" and s["failed_stage"] == "validate", s["reasons"]
    assert any(f"{cid}/{file}:" in x for x in s["reasons"]), s["reasons"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["status"] == "rejected"
    assert not (tmp_path / "out" / "figurine.stl").exists()
    assert snapshot(folder) == before


@pytest.mark.parametrize("cid", [c[0] for c in CORPUS])
def test_check_rejects_with_the_right_problem(corpus, cid):
    folder, (file, code) = corpus["folders"][cid]
    r = check_folder(folder)
    errors = [p for p in r.problems if p.severity == "error"]
    assert not r.valid
    assert any(p.file == file and p.code == code for p in errors), [(p.file, p.code, p.message) for p in errors]
    assert all(p.customer == cid and p.message and p.fix for p in errors)


def test_check_cli_over_the_whole_corpus(corpus):
    """One `wrinkleproc check` over every hostile folder: one line per problem, a verdict per folder, exit 2."""
    dirs = sorted(p for p in corpus["queue"].iterdir())
    r = subprocess.run([sys.executable, "-m", "wrinkleproc", "check", "--json", *map(str, dirs)], capture_output=True,
                       text=True, timeout=300, cwd=REPO)
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Traceback" not in r.stdout + r.stderr
    data = json.loads(r.stdout)
    by = {c["customer"]: c for c in data["customers"]}
    assert set(by) == {d.name for d in dirs}
    assert by["valid-01"]["valid"] is True
    for cid, (_, (file, code)) in corpus["folders"].items():
        assert not by[cid]["valid"]
        assert {"file": file, "code": code} in [{"file": p["file"], "code": p["code"]} for p in by[cid]["problems"]]
        assert not any(p["code"] == "internal-error" for p in by[cid]["problems"]), by[cid]
    for name in BAD_NAMES:
        assert any(p["code"] == "bad-customer-id" for p in by[name]["problems"])
    assert snapshot(corpus["queue"]) == corpus["before"]


@pytest.mark.parametrize("cid", ["stl-header-10m", "ply-header-10m-sparse"])
def test_ten_million_triangles_rejected_from_the_header(corpus, cid, monkeypatch):
    """The size limit is read from the header: the mesh loader is never called, and memory stays low."""
    import wrinkleproc.meshio as meshio

    def never(*a, **k):
        raise AssertionError("the 10M-triangle scan was loaded")

    monkeypatch.setattr(meshio, "load_mesh", never)
    folder, _ = corpus["folders"][cid]
    tracemalloc.start()
    try:
        r = check_folder(folder)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    hits = [p for p in r.problems if p.code == "scan-too-large"]
    assert hits and "10,000,000" in hits[0].message
    assert peak < 100e6, f"peak {peak / 1e6:.0f} MB"  # the photo decode is ~3 MB; 10M faces would be >= 240 MB


def test_negative_face_index_is_rejected(corpus, tmp_path, scan_bytes):
    """A face index of -1 is as damaged as one past the end."""
    f = small_folder(tmp_path / "neg-index", scan_bytes)
    (f / "scan.ply").write_text(_ply_ascii([[0, 0, 0], [90, 0, 0], [0, 90, 0]], [[0, 1, 2], [0, 1, -1]]))
    r = check_folder(f)
    assert any(p.code == "scan-bad-index" for p in r.problems), [p.line() for p in r.problems]


@pytest.mark.slow
def test_nightly_over_the_corpus(corpus):
    """The whole corpus next to one valid customer in one nightly run: the valid one is built, every hostile folder
    is listed as rejected with its reason, the run ends (exit 1: folders need an operator), nothing is changed."""
    root = corpus["root"]
    queue = root / "nightly-queue"
    for cid in (*NIGHTLY, *BAD_NAMES, "valid-01"):
        shutil.copytree(corpus["queue"] / cid, queue / cid, symlinks=True)
    before = snapshot(queue)
    results = root / "results"
    cfg = root / "config.yaml"
    # small work: the real workflow, with the carving refined less finely and the previews not anti-aliased
    cfg.write_text(f"queue: {queue}\nresults: {results}\ncarving:\n  k: 2\n  floor_mm: 0.5\nreport:\n  supersample: 1\n")
    r = subprocess.run([sys.executable, "-m", "wrinkleproc", "nightly", "--cores", "2", "--config", str(cfg),
                        "--workdir", str(root)], capture_output=True, text=True, timeout=1200)
    batch = sorted((results / "batches").iterdir())[-1]
    log = (batch / "nightly.log").read_text()
    assert r.returncode == 1, r.stdout + r.stderr + log[-3000:]
    data = json.loads((batch / "summary.json").read_text())
    rows = {c["customer"]: c for c in data["customers"]}
    assert rows["valid-01"]["status"] in ("ok", "warn"), rows["valid-01"]
    assert (results / "valid-01" / "figurine.stl").stat().st_size > 84
    for cid in NIGHTLY:
        _, (file, code) = corpus["folders"][cid]
        assert rows[cid]["status"] == "rejected", (cid, rows[cid])
        assert rows[cid]["reasons"] and any(file in x for x in rows[cid]["reasons"]), (cid, rows[cid]["reasons"])
        s = json.loads((results / cid / "summary.json").read_text())
        assert s["status"] == "rejected" and s["failed_stage"] == "validate"
        assert (results / cid / "report.html").exists()
    for name in BAD_NAMES:
        assert rows[name]["status"] == "rejected" and "not a valid customer id" in rows[name]["reasons"][0]
        assert not (results / name).exists()
    assert "Traceback" not in r.stdout + r.stderr
    assert snapshot(queue) == before
