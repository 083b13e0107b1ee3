"""The folder fingerprint every "the customer's files are untouched" assertion relies on.

``snapshot(folder)`` (``wrinkleproc.fileio.folder_fingerprint``) must change for every change an
operator, a stage or a bug could make to a customer folder, and must not change when nothing did.
Each case below makes one change to a copy of a realistic folder and requires a different
fingerprint; the change is small on purpose (one byte, an empty file, a link's target).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests.helpers import small_folder, snapshot


@pytest.fixture
def folder(tmp_path) -> Path:
    f = small_folder(tmp_path / "fp-01", b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    (f / ".backup").mkdir()
    (f / ".backup" / "strokes.json.20240101T000000").write_text('{"wrinkles": []}')
    os.symlink("photo.jpg", f / "photo-link.jpg")
    return f


def _flip_last_byte(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[-1] ^= 0x01
    p.write_bytes(bytes(data))


def _same_size_edit(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x20  # one byte in the middle, size and (nearly) mtime unchanged
    p.write_bytes(bytes(data))
    os.utime(p, ns=(p.stat().st_atime_ns, p.stat().st_mtime_ns))


CHANGES = {
    "one byte of the photo": lambda f: _flip_last_byte(f / "photo.jpg"),
    "one byte in the middle of strokes.json, same size": lambda f: _same_size_edit(f / "strokes.json"),
    "READY deleted": lambda f: (f / "READY").unlink(),
    "an empty file added": lambda f: (f / "notes.txt").write_bytes(b""),
    "a file renamed": lambda f: (f / "order.yaml").rename(f / "order.yml"),
    "a file truncated to zero": lambda f: (f / "landmarks.json").write_bytes(b""),
    "a file inside a hidden subfolder changed": lambda f: _flip_last_byte(f / ".backup" / "strokes.json.20240101T000000"),
    "an empty subfolder added": lambda f: (f / "extra").mkdir(),
    "a symlink's target changed": lambda f: ((f / "photo-link.jpg").unlink(), os.symlink("scan.ply", f / "photo-link.jpg")),
    "a symlink replaced by the file it pointed to": lambda f: ((f / "photo-link.jpg").unlink(),
                                                               shutil.copyfile(f / "photo.jpg", f / "photo-link.jpg")),
    "a file replaced by a folder of the same name": lambda f: ((f / "READY").unlink(), (f / "READY").mkdir()),
}


@pytest.mark.parametrize("change", list(CHANGES), ids=list(CHANGES))
def test_fingerprint_sees_every_change(folder, change):
    before = snapshot(folder)
    CHANGES[change](folder)
    assert snapshot(folder) != before


def test_fingerprint_is_stable_and_content_based(folder, tmp_path):
    before = snapshot(folder)
    assert snapshot(folder) == before  # reading changes nothing
    # touching (mtime) and reading every file is not a change
    for p in folder.rglob("*"):
        if p.is_file() and not p.is_symlink():
            p.read_bytes()
            os.utime(p)
    assert snapshot(folder) == before
    # a byte-identical copy elsewhere has the same fingerprint (paths are relative)
    copy = tmp_path / "elsewhere" / "fp-01"
    shutil.copytree(folder, copy, symlinks=True)
    assert snapshot(copy) == before
    # every entry is listed: files by content, links by target, folders as folders
    assert before["photo.jpg"] != before["order.yaml"] and len(before["photo.jpg"]) == 64
    assert before["photo-link.jpg"] == "link:photo.jpg"
    assert before[".backup"] == "dir"
    assert ".backup/strokes.json.20240101T000000" in before


def test_fingerprint_does_not_follow_a_symlink_out_of_the_folder(folder, tmp_path):
    """A link leading out of the folder (or in a loop) is recorded as a link, never read through."""
    outside = tmp_path / "outside.txt"
    outside.write_text("a")
    os.symlink(outside, folder / "out-link")
    os.symlink("loop", folder / "loop")
    before = snapshot(folder)
    outside.write_text("b")  # not part of the folder
    assert snapshot(folder) == before
    assert before["loop"] == "link:loop"
