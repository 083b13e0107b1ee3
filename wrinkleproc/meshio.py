"""Mesh files in and out: load any scan as one trimesh welded by position, save STL/PLY atomically.

A plain ``trimesh.load`` splits vertices at UV and normal seams, so a closed textured head
reads as many open bodies; :func:`load_mesh` loads without processing and merges vertices
by position only.  Writers go through :func:`wrinkleproc.fileio.write_bytes` so a killed
run never leaves a truncated STL under the final name.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from wrinkleproc.errors import Problem
from wrinkleproc.fileio import write_bytes

SUPPORTED_SUFFIXES = (".stl", ".ply", ".obj", ".off", ".glb", ".gltf", ".3mf")


class MeshFileError(ValueError):
    """A mesh file cannot be read as a triangle mesh (missing, unknown format, empty, corrupt).

    ``what`` says what is wrong in shop language, ``fix`` what the operator should do.
    """

    def __init__(self, path: str | os.PathLike, what: str, fix: str):
        self.path = Path(path)
        self.what = what
        self.fix = fix
        super().__init__(f"{self.path.name}: {what} Fix: {fix}")

    def problem(self, customer: str = "", code: str = "unreadable-scan"):
        """The same message as an operator-facing :class:`wrinkleproc.errors.Problem`."""

        return Problem(customer, self.path.name, self.what, self.fix, code)


def drop_caches(mesh: trimesh.Trimesh | None, *keys: str) -> None:
    """Free what trimesh derived from a mesh a stage no longer casts rays at or shades (its
    normals, corner coordinates, adjacency, Embree scene: ~3x the mesh's own arrays, ~150 MB
    at 1M faces), or only the cached ``keys``; the mesh itself stays, and any of them is
    recomputed if asked for again.  The pipeline calls it where a mesh's ray work ends, the
    previews for the normals' intermediates (issue 14: peak memory)."""
    if mesh is None:
        return
    if not keys:
        mesh._cache.clear()
        mesh.ray._cache.clear()  # the intersector's Embree scene (keyed to the mesh, not in its cache)
    for k in keys:
        mesh._cache.delete(k)


def load_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """Read a mesh file as one triangle mesh with vertices merged by position (see
    :func:`load_scan`, whose first half this is)."""
    return load_scan(path)[0]


def load_scan(path: str | os.PathLike, *, colour: bool = False
              ) -> tuple[trimesh.Trimesh, tuple[np.ndarray, np.ndarray, str] | None]:
    """Read a mesh file as one triangle mesh with vertices merged by position, and with
    ``colour=True`` the file's own colour (:func:`vertex_colours` of the unwelded mesh, or
    None), read in the same pass: a 1M-triangle textured OBJ takes 3.6 s to parse.

    Returns (``trimesh.Trimesh`` with (n, 3) float64 vertices and (m, 3) int64 faces, colour).
    Multi-object files (OBJ groups, scenes) are concatenated; quads are triangulated.
    Faces are kept as they are (no duplicate or degenerate removal: that is repair's job).
    Raises :class:`MeshFileError` when the file is missing, of an unknown format, empty or
    unreadable.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(path, "the mesh file does not exist.", "check the file name in the customer folder.")
    if path.suffix.lower() not in SUPPORTED_SUFFIXES:
        raise MeshFileError(
            path,
            f"'{path.suffix}' is not a mesh format wrinkleproc reads.",
            f"export the scan as one of {', '.join(SUPPORTED_SUFFIXES)}.",
        )
    if path.stat().st_size == 0:
        raise MeshFileError(path, "the mesh file is empty (0 bytes).", "copy the scan again; the transfer failed.")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise MeshFileError(
            path, f"the mesh file could not be read ({type(exc).__name__}: {exc}).", "re-export the scan from the scanner software."
        ) from exc
    if isinstance(loaded, trimesh.Scene):  # force="mesh" with no geometry gives an empty scene
        geoms = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        loaded = trimesh.util.concatenate(geoms) if geoms else trimesh.Trimesh()
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshFileError(path, "the file holds no triangles (a point cloud or an empty mesh).", "export the scan as a surface mesh, not a point cloud.")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    faces = np.asarray(loaded.faces, dtype=np.int64)
    if not np.isfinite(vertices).all():
        raise MeshFileError(path, "the mesh has vertices with NaN or infinite coordinates.", "re-export the scan from the scanner software.")
    if faces.min() < 0 or faces.max() >= len(vertices):  # numpy would wrap -1 to the last vertex
        raise MeshFileError(path, "the mesh has faces that refer to vertices that do not exist (bad indices).",
                            "re-export the scan; the file is damaged.")
    return weld(vertices, faces), (vertex_colours(loaded) if colour else None)


def vertex_colours(loaded: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, str] | None:
    """A freshly loaded (unprocessed, unwelded) mesh's own colour: (points (k, 3) in the
    file's units, rgb (k, 3) float in [0, 1], kind "texture" / "vertex"), or None when it has
    none.  Welding drops uv, so the colour is taken before, per file vertex, and matched to
    the final mesh by position later (wrinkleproc.colour)."""
    kind = getattr(loaded.visual, "kind", None)
    if kind == "texture":
        mat = loaded.visual.material
        if getattr(mat, "image", None) is None and getattr(mat, "baseColorTexture", None) is None:
            return None
        rgb = np.asarray(loaded.visual.to_color().vertex_colors)[:, :3]
    elif kind in ("vertex", "face"):
        rgb = np.asarray(loaded.visual.vertex_colors)[:, :3]
    else:
        return None
    return np.asarray(loaded.vertices, float), rgb.astype(float) / 255.0, "texture" if kind == "texture" else "vertex"


def weld(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """Merge vertices with identical positions; vertices (n, 3) float, faces (m, 3) int.

    Returns an unprocessed trimesh (no face removal), so defects stay visible to repair.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    # exact positions: the float bits of each row (fast 1-D unique, no tolerance; +0.0 folds -0.0)
    bits = np.ascontiguousarray(vertices + 0.0).view(np.dtype((np.void, 24))).reshape(-1)
    _, first, inverse = np.unique(bits, return_index=True, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    return trimesh.Trimesh(vertices[first], faces, process=False)


def save_stl(mesh: trimesh.Trimesh, path: str | os.PathLike) -> Path:
    """Write ``mesh`` as binary STL (millimetres), atomically. Returns the path."""
    path = Path(path)
    write_bytes(path, trimesh.exchange.stl.export_stl(mesh))
    return path


save_stl_binary = save_stl


def save_ply(mesh: trimesh.Trimesh, path: str | os.PathLike) -> Path:
    """Write ``mesh`` as binary PLY, atomically (keeps vertex colours if present)."""
    path = Path(path)
    write_bytes(path, trimesh.exchange.ply.export_ply(mesh, encoding="binary"))
    return path


def save_3mf(mesh: trimesh.Trimesh, path: str | os.PathLike) -> Path:
    """Write ``mesh`` as 3MF (needs lxml); raises ImportError when it is not installed."""
    path = Path(path)
    write_bytes(path, trimesh.exchange.threemf.export_3MF(mesh))
    return path


def obj_missing_files(path: str | os.PathLike, head_bytes: int = 1 << 20) -> list[tuple[str, str, str, str | None]]:
    """The material files (``mtllib``, read from the OBJ's first ``head_bytes``: exporters write them
    at the top) and their textures (``map_Kd``) an OBJ names that are not beside it: (named in, "the
    material file" | "the texture", name, a file of that name in another case or None)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(head_bytes).decode("utf-8", "replace")
    except OSError:
        return []
    here = {p.name.lower(): p.name for p in path.parent.iterdir()}
    out: list[tuple[str, str, str, str | None]] = []

    def absent(name: str, what: str, named_in: str) -> bool:
        if (path.parent / name).is_file():
            return False
        out.append((named_in, what, name, here.get(Path(name).name.lower())))
        return True

    for lib in _mtl_files(head, "mtllib"):
        if absent(lib, "the material file", path.name):
            continue
        try:
            mtl = (path.parent / lib).read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        for tex in dict.fromkeys(_mtl_files(mtl, "map_Kd")):
            absent(tex, "the texture", lib)
    return out


def _mtl_files(text: str, key: str) -> list[str]:
    """The file named on each ``key`` line (``mtllib`` of an OBJ, ``map_Kd`` of an MTL): the rest of
    the line after any ``-option value`` pairs (names may hold spaces)."""
    out = []
    for line in text.splitlines():
        words = line.strip().split()
        if len(words) < 2 or words[0].lower() != key.lower():
            continue
        rest = words[1:]
        while len(rest) > 1 and rest[0].startswith("-"):  # map_Kd -s 1 1 1 -bm 0.5 tex.png: options first
            rest = rest[1:]
            while len(rest) > 1 and not rest[0].startswith("-") and (_is_number(rest[0]) or rest[0] in _MTL_WORDS):
                rest = rest[1:]
        out.append(" ".join(rest))
    return out


#: the non-numeric values of MTL texture options (``-clamp on``, ``-imfchan l``)
_MTL_WORDS = {"on", "off", "r", "g", "b", "m", "l", "z"}


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True
