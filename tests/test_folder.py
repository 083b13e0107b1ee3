"""The customer-folder rules (wrinkleproc/folder.py) and the places that must agree on them.

A phone photo is often stored sideways with an EXIF orientation tag; the operator draws
on the photo as a browser shows it.  check, align and suggest must all see that image:
the same size for the bound checks, the same alignment, the same suggested strokes as for
the same photo stored upright.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from wrinkleproc import folder
from wrinkleproc.alignment import align_customer
from wrinkleproc.suggest import suggest_customer
from wrinkleproc.validate import check_folder

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "queue" / "alice-frontal"
ORIENTATION = 0x0112


def _copy(dst: Path) -> Path:
    dst.mkdir(parents=True)
    for p in SAMPLE.iterdir():
        if p.is_file() and p.name != "READY":
            shutil.copyfile(p, dst / p.name)
    return dst


@pytest.fixture(scope="module")
def upright_and_sideways(tmp_path_factory) -> tuple[Path, Path]:
    """The sample customer twice: photo stored upright, and stored rotated by 90 degrees
    with EXIF orientation 6 ("rotate 90 CW to display"), which displays identically."""
    root = tmp_path_factory.mktemp("exif")
    up = _copy(root / "upright")
    side = _copy(root / "sideways")
    with Image.open(SAMPLE / "photo.jpg") as im:
        shown = im.convert("RGB")
        up_pixels = np.asarray(shown)
        # stored = displayed rotated 90 degrees counter-clockwise; orientation 6 rotates it back
        stored = shown.transpose(Image.Transpose.ROTATE_90)
        exif = Image.Exif()
        exif[ORIENTATION] = 6
        # lossless stand-ins: PNG keeps the pixels, so both folders show the same image exactly
        (up / "photo.jpg").unlink()
        (side / "photo.jpg").unlink()
        Image.fromarray(up_pixels).save(up / "photo.png")
        stored.save(side / "photo.png", exif=exif)
    return up, side


def test_exif_orientation_is_applied_wherever_the_photo_is_read(upright_and_sideways):
    up, side = upright_and_sideways
    with Image.open(side / "photo.png") as im:
        assert im.size == (1200, 900)  # stored sideways
    assert folder.photo_size(side / "photo.png") == folder.photo_size(up / "photo.png") == (900, 1200)
    assert np.array_equal(folder.load_photo(side / "photo.png"), folder.load_photo(up / "photo.png"))


def test_check_bounds_landmarks_and_strokes_by_the_displayed_size(upright_and_sideways):
    up, side = upright_and_sideways
    for f in (up, side):
        r = check_folder(f)
        errors = [p.line() for p in r.problems if p.severity == "error"]
        assert r.valid, errors  # a raw 1200x900 size would put y up to 1200 "outside the photo"
        assert r.customer_data.photo_size == (900, 1200)


def test_align_gives_the_same_pose_for_the_sideways_photo(upright_and_sideways, tmp_path):
    up, side = upright_and_sideways
    a = align_customer(up, tmp_path / "a")
    b = align_customer(side, tmp_path / "b")
    assert a["rms_px"] == pytest.approx(b["rms_px"], abs=1e-9)
    ja = json.loads((tmp_path / "a" / "alignment.json").read_text())
    jb = json.loads((tmp_path / "b" / "alignment.json").read_text())
    assert ja["image_size"] == jb["image_size"] == [900, 1200]
    assert np.allclose(ja["rotation"], jb["rotation"], atol=1e-9)


def test_suggest_finds_the_same_strokes_on_the_sideways_photo(upright_and_sideways, tmp_path):
    up, side = upright_and_sideways
    ra, _ = suggest_customer(up, out=tmp_path / "a.json")
    rb, _ = suggest_customer(side, out=tmp_path / "b.json")
    assert ra.wrinkles, "the sample photo has visible wrinkles: suggestions expected"
    assert [w["points"] for w in ra.wrinkles] == [w["points"] for w in rb.wrinkles]


def test_customer_id_of_dot_and_relative_paths(tmp_path, monkeypatch):
    f = _copy(tmp_path / "queue" / "zoe-07")
    monkeypatch.chdir(f)
    assert folder.customer_id(".") == "zoe-07"
    assert folder.customer_id("../zoe-07") == "zoe-07"
    assert check_folder(".").customer == "zoe-07"


@pytest.mark.slow
def test_check_and_suggest_name_the_customer_when_run_inside_its_folder(tmp_path):
    f = _copy(tmp_path / "queue" / "zoe-08")
    for cmd in (["check", "."], ["suggest", "."]):
        r = subprocess.run([sys.executable, "-m", "wrinkleproc", *cmd], cwd=f, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode in (0, 2), r.stderr
        assert "zoe-08" in r.stdout + r.stderr and "''" not in r.stdout + r.stderr


def test_backup_then_write_and_withdraw_ready(tmp_path):
    f = tmp_path / "c1"
    f.mkdir()
    (f / "strokes.json").write_text('{"wrinkles": []}')
    (f / "READY").write_text("")
    stamp = folder.backup_stamp()
    rel = folder.write_with_backup(f, "strokes.json", {"wrinkles": [1]}, stamp)
    assert rel == f".backup/strokes.json.{stamp}"
    assert (f / rel).read_text() == '{"wrinkles": []}'
    assert json.loads((f / "strokes.json").read_text()) == {"wrinkles": [1]}
    assert folder.withdraw_ready(f, stamp) == f".backup/READY.{stamp}"
    assert not (f / "READY").exists() and folder.withdraw_ready(f, stamp) is None
    (f / ".backup").rename(f / "moved")
    (f / ".backup").write_text("not a folder")
    with pytest.raises(folder.BackupBlocked):
        folder.backup(f, "strokes.json", folder.backup_stamp())


def test_a_16_bit_grey_png_loads_as_its_8_bit_greys_not_white(tmp_path):
    """Pillow opens a 16-bit grey PNG as mode I;16 and its own RGB conversion clips it to 255:
    the portrait came out white. Its greys / 257 instead; 8-bit photos as before."""
    rng = np.random.default_rng(3)
    grey8 = rng.integers(0, 256, (60, 40)).astype(np.uint8)
    Image.fromarray(grey8.astype(np.uint16) * 257).save(tmp_path / "photo.png")
    with Image.open(tmp_path / "photo.png") as im:
        assert im.mode.startswith("I")
    got = folder.load_photo(tmp_path / "photo.png")
    assert got.shape == (60, 40, 3) and got.dtype == np.uint8
    assert np.array_equal(got[..., 0], grey8) and np.array_equal(got[..., 2], grey8)
    Image.fromarray(grey8).save(tmp_path / "photo8.png")
    assert np.array_equal(folder.load_photo(tmp_path / "photo8.png")[..., 1], grey8)
