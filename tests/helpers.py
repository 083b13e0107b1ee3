"""Helpers shared by several test modules (one home; test modules never import each other).

``snapshot``       the folder fingerprint every "the customer's files are untouched" assertion
                   compares (``wrinkleproc.fileio.folder_fingerprint``; tested in test_helpers.py)
``small_scan_bytes``  a low-resolution binary PLY of the sample head (~20k triangles: cheap stages)
``small_folder``   a valid, cheap customer folder built from the alice-frontal sample
``write_manifest`` a READY manifest with the sha256 of every other file
``need_tool``      the path of a Debian tool, or a skip with the reason (the test must be marked ``debian``)
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from wrinkleproc.fileio import folder_fingerprint as snapshot
from wrinkleproc.fileio import sha256_file
from wrinkleproc.synthetic import HeadParams, head_mesh

__all__ = ["REPO", "SAMPLE", "SMALL_HEAD", "snapshot", "small_scan_bytes", "small_folder", "write_manifest",
           "need_tool", "require_marker"]

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "samples" / "queue" / "alice-frontal"
#: the sample head at low resolution (19,872 triangles): every stage runs in seconds
SMALL_HEAD = HeadParams(n_theta=96, n_face_rows=80, n_dome_rows=24)


def small_scan_bytes(params: HeadParams = SMALL_HEAD) -> bytes:
    """A binary PLY of the synthetic sample head at low resolution."""
    import trimesh

    return trimesh.exchange.ply.export_ply(head_mesh(params), encoding="binary")


def small_folder(dest: Path, scan_bytes: bytes, *, strokes: int = 1, ready: bool = True) -> Path:
    """A valid, cheap customer: the sample's photo, landmarks and order, the first ``strokes`` strokes, a
    low-resolution scan of the same head, an empty READY (no checksums)."""
    dest.mkdir(parents=True)
    for name in ("photo.jpg", "landmarks.json", "order.yaml"):
        shutil.copyfile(SAMPLE / name, dest / name)
    doc = json.loads((SAMPLE / "strokes.json").read_text())
    doc["wrinkles"] = doc["wrinkles"][:strokes]
    (dest / "strokes.json").write_text(json.dumps(doc, indent=1))
    (dest / "scan.ply").write_bytes(scan_bytes)
    if ready:
        (dest / "READY").write_text("")
    return dest


def write_manifest(folder: Path) -> None:
    """READY as the annotation page's "Mark ready" writes it: the sha256 of every other file."""
    files = {p.name: sha256_file(p) for p in sorted(folder.iterdir()) if p.is_file() and p.name != "READY"}
    (folder / "READY").write_text(json.dumps({"files": files}))


#: the test being set up or run (tests/conftest.py sets it): need_tool() checks its markers
current = {"item": None}


def require_marker(item, marker: str, what: str) -> None:
    """Fail ``item`` (with the fix) unless it carries ``@pytest.mark.<marker>``."""
    if item is not None and item.get_closest_marker(marker) is None:
        pytest.fail(f"{item.nodeid} needs {what} but is not marked @pytest.mark.{marker}: add the marker "
                    f"(so that -m 'not {marker}' deselects it)", pytrace=False)


def need_tool(name: str, package: str | None = None) -> str:
    """The path of the Debian tool ``name`` (from ``package``, default the same name), or skip with
    the reason; the calling test must be marked debian."""
    require_marker(current["item"], "debian", f"the Debian tool `{name}`")
    path = shutil.which(name)
    if not path:
        pytest.skip(f"needs the Debian tool `{name}` (apt-get install {package or name}); not installed here")
    return path
