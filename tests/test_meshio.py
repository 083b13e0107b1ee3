"""meshio: loading welds by position (UV seams), clear errors, atomic binary STL / PLY."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from wrinkleproc import meshio


@pytest.mark.shared
def test_load_welds_uv_seams(shared_defective):
    path = shared_defective / "trimesh_rabbit.obj"
    plain = trimesh.load(str(path), force="mesh")
    mesh = meshio.load_mesh(path)
    assert not plain.is_watertight  # the trap: default loading splits vertices at UV seams
    assert mesh.is_watertight
    assert len(mesh.vertices) < len(plain.vertices)
    assert mesh.faces.dtype == np.int64 and mesh.vertices.dtype == np.float64


@pytest.mark.shared
def test_load_keeps_defects_for_repair(shared_defective):
    # duplicate faces stay: cleaning is repair's job, and its report counts them
    mesh = meshio.load_mesh(shared_defective / "trimesh_joined_tetrahedra.obj")
    key = np.sort(mesh.faces, axis=1)
    assert len(np.unique(key, axis=0)) < len(key)


@pytest.mark.parametrize("name,content", [("missing.stl", None), ("scan.xyz", b"1 2 3\n"), ("empty.stl", b""),
                                          ("garbage.ply", b"ply\nformat nonsense\n")])
def test_load_errors_are_value_errors(tmp_path, name, content):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(meshio.MeshFileError) as exc:
        meshio.load_mesh(path)
    assert isinstance(exc.value, ValueError)
    assert exc.value.fix and exc.value.what
    p = exc.value.problem("c3")
    assert p.customer == "c3" and p.file == name and p.code == "unreadable-scan"


def test_save_stl_binary_atomic_roundtrip(tmp_path):
    mesh = trimesh.creation.icosphere(2, radius=10.0)
    out = meshio.save_stl(mesh, tmp_path / "a.stl")
    data = out.read_bytes()
    assert len(data) == 84 + 50 * len(mesh.faces)  # binary STL layout
    assert int.from_bytes(data[80:84], "little") == len(mesh.faces)
    back = meshio.load_mesh(out)
    assert back.is_watertight
    assert abs(back.volume - mesh.volume) < 1e-3 * mesh.volume
    assert [p.name for p in tmp_path.iterdir()] == ["a.stl"]  # no temporary left behind


def test_save_ply_roundtrip(tmp_path):
    mesh = trimesh.creation.box((3, 4, 5))
    back = meshio.load_mesh(meshio.save_ply(mesh, tmp_path / "b.ply"))
    assert np.allclose(sorted(back.extents), [3, 4, 5])
    assert back.is_watertight


def test_save_3mf_roundtrip(tmp_path):
    mesh = trimesh.creation.box((10, 20, 30))
    out = meshio.save_3mf(mesh, tmp_path / "c.3mf")
    back = meshio.load_mesh(out)
    assert back.is_watertight and np.allclose(sorted(back.extents), [10, 20, 30])
