"""The customer folder: one home for its rules (issue 15).

A folder in the queue is one customer; its name is the customer id.  This module knows
what the folder holds and how to read and write it; every stage that touches a customer
folder (``validate``, ``alignment``, ``annotate``, ``suggest``, the pipeline) goes
through it:

- the file names (:data:`PHOTO_NAMES`, :data:`SCAN_NAMES`, :data:`LANDMARKS`, ...), the
  customer-id rule (:data:`CUSTOMER_ID`) and the scan units (:data:`UNITS_MM`);
- :func:`customer_id` (``.`` and relative paths name the folder they point at);
- :func:`find_inputs`: the photo and scan present, matched case-insensitively;
- :func:`load_photo` / :func:`photo_size`: the photo **as a browser shows it**, with its
  EXIF orientation applied — landmarks and strokes are drawn on that image, so every
  bound check and every detector sees the same width and height;
- :func:`load_scan`: the scan welded by position (UV seams are not holes), in millimetres;
- :func:`backup_stamp`, :func:`backup`, :func:`write_with_backup`, :func:`withdraw_ready`:
  the only writes into a customer folder (annotation files, accepted suggestions), each
  after a backup of the version it replaces in ``.backup/``.

Nothing here validates content: that is :mod:`wrinkleproc.validate`.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from PIL import Image, ImageOps

from wrinkleproc.fileio import write_bytes, write_json
from wrinkleproc.meshio import load_mesh

#: the folder name is the customer id
CUSTOMER_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
PHOTO_NAMES = ("photo.jpg", "photo.jpeg", "photo.png")
SCAN_NAMES = ("scan.ply", "scan.obj", "scan.stl", "scan.off", "scan.glb")
LANDMARKS, STROKES, ORDER, READY = "landmarks.json", "strokes.json", "order.yaml", "READY"
#: written by ``wrinkleproc suggest``; the only machine-written file besides the backups
SUGGESTED = "strokes.suggested.json"
BACKUP_DIR, PREVIEW_DIR = ".backup", ".preview"
#: ``order.yaml: scan_units`` -> millimetres per scan unit
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4}
#: EXIF orientations that swap width and height (transposed / rotated by 90 degrees)
_EXIF_ORIENTATION = 0x0112
_SWAPS_AXES = (5, 6, 7, 8)


def customer_id(folder: str | os.PathLike) -> str:
    """The customer id of a folder path: its name, also for ``.`` or ``sub/..``."""
    p = Path(folder)
    return p.name if p.name not in ("", ".", "..") else Path(os.path.abspath(p)).name


def entries(folder: Path) -> dict[str, Path]:
    """Every entry of the folder by name (raises OSError when it cannot be listed)."""
    return {p.name: p for p in folder.iterdir()}


def present(names: tuple[str, ...], found: dict[str, Path]) -> list[str]:
    """The names among ``names`` that are in ``found`` (exact, lower-case names only)."""
    return [n for n in names if n in found]


def find_inputs(folder: Path) -> dict[str, Path | None]:
    """``{"photo": path | None, "scan": path | None}``: the one photo and the one scan of a
    folder, names matched case-insensitively (``Photo.JPG`` is found; ``check`` reports it
    as misnamed).  None when absent or ambiguous (``check`` says which)."""
    by_lower: dict[str, list[Path]] = {}
    for p in folder.iterdir():
        if p.is_file():
            by_lower.setdefault(p.name.lower(), []).append(p)
    out: dict[str, Path | None] = {}
    for kind, names in (("photo", PHOTO_NAMES), ("scan", SCAN_NAMES)):
        hits = [p for n in names for p in by_lower.get(n, [])]
        out[kind] = hits[0] if len(hits) == 1 else None
    return out


def oriented_size(im: Image.Image) -> tuple[int, int]:
    """(width, height) of an opened image as displayed, with its EXIF orientation applied."""
    w, h = im.size
    try:
        orientation = im.getexif().get(_EXIF_ORIENTATION, 1)
    except Exception:  # noqa: BLE001 - a broken EXIF block must not stop the size: ignore the tag
        orientation = 1
    return (h, w) if orientation in _SWAPS_AXES else (w, h)


def photo_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of the photo as displayed (EXIF orientation applied), from its header."""
    with Image.open(path) as im:
        return oriented_size(im)


def load_photo(path: str | os.PathLike) -> np.ndarray:
    """RGB uint8 (h, w, 3) photo with its EXIF orientation applied (as browsers show it).
    A 16-bit grey PNG (Pillow's mode ``I;16``/``I``) is brought to 8 bits first: Pillow's own
    conversion to RGB clips it, and a portrait came out white."""
    with Image.open(path) as im:
        im = ImageOps.exif_transpose(im)
        if im.mode.startswith("I"):
            grey = np.asarray(im, dtype=np.float64)
            grey = grey / 257.0 if grey.max(initial=0.0) > 255 else grey
            return np.repeat(np.clip(np.rint(grey), 0, 255).astype(np.uint8)[..., None], 3, axis=2)
        return np.asarray(im.convert("RGB"))


def load_scan(path: str | os.PathLike, mm_per_unit: float = 1.0) -> trimesh.Trimesh:
    """The scan welded by position (UV/normal seams are not holes), scaled to millimetres.
    Raises :class:`wrinkleproc.meshio.MeshFileError` for unreadable files."""
    mesh = load_mesh(path)
    if mm_per_unit != 1.0:
        mesh.vertices = np.asarray(mesh.vertices) * float(mm_per_unit)
    return mesh


def mm_per_unit(order: dict | None) -> float:
    """Millimetres per scan unit from a parsed ``order.yaml`` (mm when not given)."""
    return UNITS_MM[(order or {}).get("scan_units", "mm")]


# --------------------------------------------------------------------------- writes


def backup_stamp() -> str:
    """A timestamp unique per call, for the names of backups (sortable)."""
    return time.strftime("%Y%m%dT%H%M%S") + f"-{time.time_ns() % 1_000_000_000:09d}"


class BackupBlocked(OSError):
    """``.backup`` exists in the customer folder and is not a folder: nothing may be written."""


def backup(folder: Path, name: str, stamp: str) -> str | None:
    """Copy ``folder/name`` to ``.backup/<name>.<stamp>``; the relative path, or None when
    there was nothing to back up."""
    src = folder / name
    if not src.is_file():
        return None
    bdir = folder / BACKUP_DIR
    if bdir.exists() and not bdir.is_dir():
        raise BackupBlocked(f"'{BACKUP_DIR}' in the customer folder is not a folder")
    rel = f"{BACKUP_DIR}/{name}.{stamp}"
    write_bytes(folder / rel, src.read_bytes())
    return rel


def write_with_backup(folder: Path, name: str, doc: Any, stamp: str) -> str | None:
    """Back up ``folder/name`` (when present), then write ``doc`` as JSON atomically.
    Returns the backup's relative path (or None)."""
    rel = backup(folder, name, stamp)
    write_json(folder / name, doc)
    return rel


def withdraw_ready(folder: Path, stamp: str) -> str | None:
    """Remove READY after backing it up: its checksums no longer hold once an input file
    changed, so the operator must review and mark the folder ready again.  Returns the
    backup's relative path, or None when the folder was not ready."""
    ready = folder / READY
    if not ready.is_file():
        return None
    rel = backup(folder, READY, stamp)
    ready.unlink()
    return rel
