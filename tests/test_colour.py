"""Colour figurines (issue 19): colour sources, occlusion, shading, gamut, the 3MF writer.

Small synthetic heads (about 20k triangles) so every test runs in seconds; the scan files
are written by samples/make_samples.py's writer (OBJ + MTL + PNG, PLY vertex colours).
"""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tests.conftest import need_tool
from tests.helpers import small_folder
from wrinkleproc import colour, meshio
from wrinkleproc.camera import orbit_camera
from wrinkleproc.config import load_config, section
from wrinkleproc.render import render, texture_colour_fn
from wrinkleproc.synthetic import HeadParams, head_mesh, surface_points, textured_head, vertex_colours
from wrinkleproc.validate import load_customer

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "samples"))
import make_samples  # noqa: E402  (the samples' scan writer)

SMALL = HeadParams(n_theta=120, n_face_rows=80, n_dome_rows=20, skin=(0.80, 0.60, 0.48), seed=5)
SETTINGS = section(load_config(), "colour")


def _alignment(cam, names=(), points=((0.0, 0.0),)):
    """The alignment's camera interface colour_mesh uses (project, rays, image size, landmarks)."""
    return types.SimpleNamespace(camera=cam, project=cam.project, rays=cam.rays, image_size=(cam.width, cam.height),
                                 names=list(names), photo_points=np.asarray(points, float)[:len(names)])


@pytest.fixture(scope="module")
def head():
    return head_mesh(SMALL)


@pytest.fixture(scope="module")
def photo():
    """Photos of the textured head from a known camera: lit (as the samples' photos) and
    flat (the albedo itself: what projecting back must give)."""
    cam = orbit_camera(np.array([0.0, -28.0, 0.0]), 700.0, 0.0, 3.0, focal_px=1100.0, width=450, height=600)
    tex = textured_head(SMALL, size=(384, 384))
    lit = render(tex, cam, raking=0.35, colors=texture_colour_fn(tex)).image
    return cam, lit, render(tex, cam, colors=texture_colour_fn(tex), flat=True).image


def test_scan_colour_read_from_ply_vertex_colours_and_obj_texture(tmp_path, head):
    ply, obj = tmp_path / "scan.ply", tmp_path / "scan.obj"
    make_samples.write_scan(SMALL, ply, "mm", "vertex")
    make_samples.write_scan(SMALL, obj, "cm", "texture", texture_size=(384, 384))
    assert (tmp_path / "scan.mtl").exists() and (tmp_path / "scan_texture.png").exists()
    _, rgb, kind = colour.read_scan_colour(ply, 1.0)
    assert kind == "vertex"
    truth = vertex_colours(SMALL)
    assert np.abs(rgb - truth).max() <= 1 / 255 + 1e-9
    pts_t, rgb_t, kind_t = colour.read_scan_colour(obj, 10.0)
    assert kind_t == "texture"
    assert np.allclose(np.ptp(pts_t, axis=0), np.ptp(head.vertices, axis=0), atol=0.01)  # cm read back in mm
    # the texture sampled at the (unwelded) vertices is the albedo there
    _, i = trimesh.proximity.ProximityQuery(head).vertex(pts_t)
    de = colour.delta_e(rgb_t, truth[i])
    assert np.median(de) < 2.0, np.median(de)
    plain = tmp_path / "plain.ply"
    make_samples.write_scan(SMALL, plain, "mm", None)
    assert colour.read_scan_colour(plain) is None
    # validation's single load gives the same colour (file units) and the same welded mesh
    for path, scale in ((ply, 1.0), (obj, 10.0)):
        mesh, got = meshio.load_scan(path, colour=True)
        pts, rgb, kind = colour.read_scan_colour(path, scale)
        assert got[2] == kind and np.allclose(got[0] * scale, pts) and np.array_equal(got[1], rgb)
        assert np.array_equal(mesh.faces, meshio.load_mesh(path).faces)
    assert meshio.load_scan(plain, colour=True)[1] is None


def test_photo_projected_back_agrees_with_the_texture_and_occlusion_holds(tmp_path, head, photo):
    cam, image, flat = photo
    make_samples.write_scan(SMALL, tmp_path / "scan.ply", "mm", "vertex")
    sc = colour.read_scan_colour(tmp_path / "scan.ply")
    res = colour.colour_mesh(head, np.eye(4), scan_colour=sc, photo=flat, alignment=_alignment(cam),
                             occluder=head, settings=SETTINGS)
    assert res.shares["scan"] == pytest.approx(1.0)
    de = res.photo_delta_e
    assert de["vertices"] > 1000
    assert de["median_raw"] < 1.0, de             # the albedo photo projected back is the albedo (0.25 measured)
    lit = colour.colour_mesh(head, np.eye(4), scan_colour=sc, photo=image, alignment=_alignment(cam),
                             occluder=head, settings=SETTINGS).photo_delta_e
    assert lit["median_balanced"] < lit["median_raw"]  # the lit photo: its exposure balanced, shading remains
    # without scan colour: the camera's side from the photo, the back of the head filled
    res2 = colour.colour_mesh(head, np.eye(4), photo=image, alignment=_alignment(cam), occluder=head,
                              settings=SETTINGS)
    src = np.asarray(colour.SOURCES)[res2.source]
    facing = (head.vertex_normals @ -cam.view_dir) > 0.5
    behind = (head.vertex_normals @ -cam.view_dir) < -0.2
    assert (src[facing] == "photo").mean() > 0.9
    assert (src[behind] == "fill").all()
    assert 0.1 < res2.shares["photo"] < 0.6 and res2.shares["scan"] == 0
    # occlusion: a ball between the camera and the face hides a patch of it from the photo
    ball = trimesh.creation.icosphere(subdivisions=3, radius=15.0)
    ball.apply_translation(cam.center + 0.55 * (np.array([0.0, -38.0, 95.0]) - cam.center))
    both = trimesh.util.concatenate([head, ball])
    px, w = colour.photo_weights(np.asarray(head.vertices), head.vertex_normals, _alignment(cam), both,
                                 grazing_deg=(10, 35), tol_mm=1.5)
    shadow = np.linalg.norm(px - cam.project(ball.centroid[None])[0], axis=1) < 10
    assert (shadow & facing).sum() > 20 and (w[shadow & facing] == 0).all()


def test_far_vertices_are_base_and_carved_vertices_keep_their_surface_colour(head):
    """Final vertices map back to the scan through scan_to_print; a vertex carved 0.5 mm below
    the surface takes the colour there, a plinth far below takes the base colour."""
    rgb = vertex_colours(SMALL)
    sc = (np.asarray(head.vertices), rgb, "vertex")
    M = np.diag([0.4, 0.4, 0.4, 1.0])
    M[:3, 3] = [10.0, -5.0, 80.0]
    V = np.asarray(head.vertices) - 0.5 * head.vertex_normals       # carved inward by 0.5 mm
    final = trimesh.Trimesh(V @ M[:3, :3].T + M[:3, 3], head.faces, process=False)
    plinth = trimesh.creation.box((60, 60, 10))
    plinth.apply_translation(np.array([0.0, -230.0, 0.0]) * 0.4 + M[:3, 3])
    both = trimesh.util.concatenate([final, plinth])
    res = colour.colour_mesh(both, M, scan_colour=sc, settings=SETTINGS)
    n = len(V)
    de = colour.delta_e(res.colors[:n] / 255.0, rgb)
    assert np.median(de) < 1.0 and np.percentile(de, 95) < 6.0
    assert (np.asarray(colour.SOURCES)[res.source[n:]] == "base").all()
    assert res.shares["base"] > 0 and abs(sum(res.shares.values()) - 1) < 1e-3


def test_shaded_wrinkle_is_a_dark_line_of_its_width():
    V = np.column_stack([np.random.default_rng(0).uniform(-10, 10, (20000, 2)), np.zeros(20000)])
    C = np.full((len(V), 3), 0.8)
    line = {"id": "w", "points3d": [[-8, 0, 0], [8, 0, 0]], "width_mm": 1.0}
    assert colour.shade_wrinkle(C, V, line, 0.4)
    d = np.abs(V[:, 1])
    inside = (np.abs(V[:, 0]) < 7.5) & (d < 0.45)
    assert (C[inside, 0] < 0.8).all() and (C[d > 0.5, 0] == 0.8).all()
    assert C[inside & (d < 0.05), 0].max() < 0.8 * (1 - 0.4 * 0.95)


def test_gamut_dulls_and_bounds_the_colours():
    rng = np.random.default_rng(1)
    rgb = rng.uniform(0, 1, (500, 3))
    g = {"saturation": 0.8, "gamma": 1.1, "black": [0.16, 0.15, 0.15], "white": [0.9, 0.89, 0.86]}
    out = colour.apply_gamut(rgb, g)
    assert (out >= np.array(g["black"]) - 1e-9).all() and (out <= np.array(g["white"]) + 1e-9).all()
    spread = lambda c: np.ptp(c, axis=1).mean()  # noqa: E731 - saturation proxy
    assert spread(out) < spread(rgb)
    assert np.array_equal(colour.apply_gamut(rgb, None), rgb)


@pytest.mark.debian
def test_3mf_has_the_stl_vertices_and_the_colours_in_trimesh_prusaslicer_and_a_spec_reader(tmp_path):
    exe = need_tool("prusa-slicer")
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=23.456789)
    mesh.apply_translation([101.1, 52.3, 30.7])
    rng = np.random.default_rng(2)
    rgb = rng.integers(0, 256, (len(mesh.vertices), 3), dtype=np.uint8)
    path = colour.write_colour(mesh, rgb, tmp_path, "3mf")
    stl = tmp_path / "figurine.stl"
    stl.write_bytes(trimesh.exchange.stl.export_stl(mesh))
    stl_v = np.asarray(trimesh.load(stl, process=False).vertices, np.float32)
    # our spec reader (lxml over the 3MF core + Materials XML)
    V, F, C = colour.read_3mf_colours(path)
    assert np.array_equal(V, np.asarray(mesh.vertices, np.float32)) and np.array_equal(F, mesh.faces)
    assert np.array_equal(C, rgb)
    # the STL's triangles are the 3MF's, float for float
    assert np.array_equal(V[F].reshape(-1, 3), stl_v)
    # trimesh reads the geometry
    tm = trimesh.load(path, force="mesh", process=False)
    assert len(tm.faces) == len(F)
    assert np.array_equal(np.sort(np.asarray(tm.vertices, np.float32), axis=0), np.sort(V, axis=0))
    # PrusaSlicer reads it as the same solid
    info = subprocess.run([exe, "--info", str(path)], capture_output=True, text=True, timeout=120).stdout
    assert "manifold = yes" in info and f"number_of_facets = {len(F)}" in info, info
    vol = float(info.split("volume = ")[1].split()[0])
    assert vol == pytest.approx(mesh.volume, rel=1e-4)


def test_ply_colour_format_round_trips(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    rgb = np.random.default_rng(3).integers(0, 256, (len(mesh.vertices), 3), dtype=np.uint8)
    p = colour.write_colour(mesh, rgb, tmp_path, "ply")
    back = trimesh.load(p, process=False)
    assert np.array_equal(np.asarray(back.visual.vertex_colors)[:, :3], rgb)
    with pytest.raises(ValueError, match="colour_format"):
        colour.write_colour(mesh, rgb, tmp_path, "vrml")


@pytest.mark.parametrize("loaded", ["at validation", "from the file"])
def test_colour_stage_shades_the_invisible_wrinkle_and_writes_the_3mf(tmp_path, head, photo, loaded):
    """stage_colour on a run's parts: a colour profile gets figurine.3mf; with shade_wrinkles the
    wrinkle the inspection found invisible is darkened along its line, the visible one is not.
    The scan's colour comes from validation's load (Customer.scan_colour) or, for a customer not
    loaded by validation, from the file."""
    from wrinkleproc.carving import Wrinkle3D
    from wrinkleproc.pipeline import stage_colour

    cam, image, _ = photo
    make_samples.write_scan(SMALL, tmp_path / "scan.ply", "mm", "vertex")
    M = np.eye(4)
    customer = types.SimpleNamespace(scan=tmp_path / "scan.ply", mm_per_unit=1.0, mesh=None, scan_colour=None)
    if loaded == "at validation":
        customer = load_customer(small_folder(tmp_path / "cust", (tmp_path / "scan.ply").read_bytes()))
        assert customer.scan_colour is not None and customer.scan_colour[1].dtype == np.uint8
        customer.scan.unlink()  # the stage must not need the file again
    pts = {i: colour_line(head, y) for i, y in (("fine", 24.0), ("deep", 34.0))}
    wr = [Wrinkle3D(id=i, points=p, depth_mm=0.3, width_mm=4.0) for i, p in pts.items()]
    run = types.SimpleNamespace(
        profile={"colour_format": "3mf"}, customer=customer,
        layout=types.SimpleNamespace(scale=1.0, scan_to_print=M.tolist()), order=types.SimpleNamespace(shade_wrinkles=True),
        inspection=types.SimpleNamespace(wrinkles=[{"id": "fine", "visible": False}, {"id": "deep", "visible": True}]),
        wrinkles3d=wr, printed=head, photo=image, alignment=_alignment(cam), solid_repaired=head, solid=head,
        config=load_config(), out_dir=tmp_path, colour=None)
    stage_colour(run)
    assert run.colour.shaded == ["fine"] and (tmp_path / "figurine.3mf").exists()
    V, _, C = colour.read_3mf_colours(tmp_path / "figurine.3mf")
    truth = (vertex_colours(SMALL) * 255 + 0.5).astype(int)
    for i, p in pts.items():
        near = np.linalg.norm(np.asarray(head.vertices)[:, None] - p[None], axis=2).min(axis=1) < 1.0
        darker = (C[near].astype(int).sum(1) < truth[near].sum(1) - 20).mean()
        assert (darker > 0.8) if i == "fine" else (darker < 0.05), (i, darker)


def colour_line(mesh, y: float) -> np.ndarray:
    """Points on the forehead at height y (face coordinates), x from -20 to 20 mm, 0.25 mm apart."""
    return surface_points(mesh, np.column_stack([np.linspace(-20, 20, 161), np.full(161, y)]))


def test_vertex_adjacency_is_the_one_ring_mean_weighted_by_shared_faces():
    """Two triangles (0, 1, 2), (0, 2, 3): vertex 0 shares the diagonal 0-2 with both faces, so its mean
    is (x0 + x1 + 2 x2 + x3) / 5; vertex 1 (one face) (x1 + x0 + x2) / 3."""
    x = np.array([1.0, 10.0, 100.0, 1000.0])
    got = colour.vertex_adjacency(np.array([[0, 1, 2], [0, 2, 3]]), 4) @ x
    want = [(1 + 10 + 200 + 1000) / 5, (10 + 1 + 100) / 3, (100 + 2 * 1 + 10 + 1000) / 5, (1000 + 1 + 100) / 3]
    assert np.allclose(got, want, rtol=1e-12), (got, want)


def test_float_cells_are_pythons_9_digit_text_and_read_back_to_the_float32():
    """The 3MF writer's vectorised number text is byte for byte ``"%.9g" % v``: random float32
    values over the printing range and far beyond, exact ties of the 10th digit (round half to
    even), powers of ten, the ends of %g's positional range, zeros of both signs, inf / nan."""
    rng = np.random.default_rng(4)
    v = np.concatenate([rng.uniform(-300, 300, 20000), 10.0 ** rng.uniform(-12, 12, 20000) * rng.choice([-1, 1], 20000),
                        [0.0, -0.0, 1048575.875, 1048575.625, -2097151.25, 1e-4, 9.9999997e-5, 1e9, 999999999.0, 1.0,
                         10.0, 0.1, 99999999.5, 3.4e38, 1.4e-45, np.inf, -np.inf, np.nan]]).astype(np.float32)
    cells = colour.float_cells(v.astype(np.float64))
    text = [c.tobytes().replace(b"\0", b"").decode() for c in cells]
    assert text == ["%.9g" % x for x in v.astype(np.float64)]
    finite = np.isfinite(v)
    assert np.array_equal(np.array(text, dtype=np.float64).astype(np.float32)[finite], v[finite])


def test_within_is_the_exact_nearest_distance_test():
    """colour.within (grid cells, then a KD search of the undecided) says what a full KD search
    says: points on and near a surface, beyond its box, and at the radius's edge, several radii."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(6)
    ref = np.asarray(head_mesh(SMALL).vertices)[::3]
    pts = np.vstack([ref[rng.integers(0, len(ref), 4000)] + rng.normal(0, 3, (4000, 3)),
                     rng.uniform(-150, 150, (3000, 3)), ref[:50] + [0.0, 0.0, 6.0]])
    for radius in (0.0, 0.5, 6.0, 40.0):
        d, _ = cKDTree(ref).query(pts)
        got = colour.within(pts, ref, radius)
        assert np.array_equal(got, d <= radius), radius
        assert 0 < got.mean() < 1 or radius == 0.0


@pytest.mark.debian
def test_3mf_deflated_in_many_pieces_reads_back_in_prusaslicer_trimesh_and_zipfile(tmp_path, monkeypatch):
    """The model's text deflated piece by piece (here 300 elements a piece: 9 vertex and 18
    triangle pieces) is one deflate stream every reader takes: zipfile (CRC checked), our spec
    reader, trimesh, PrusaSlicer (miniz)."""
    import zipfile

    exe = need_tool("prusa-slicer")
    monkeypatch.setattr(colour, "PIECE_ROWS", 300)
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=31.5)
    rgb = np.random.default_rng(7).integers(0, 256, (len(mesh.vertices), 3), dtype=np.uint8)
    path = colour.write_colour(mesh, rgb, tmp_path, "3mf")
    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None
        assert [i.filename for i in z.infolist()] == ["[Content_Types].xml", "_rels/.rels", "3D/3dmodel.model"]
        text = z.read("3D/3dmodel.model")
    assert text.count(b"<triangle ") == len(mesh.faces)
    V, F, C = colour.read_3mf_colours(path)
    assert np.array_equal(V, np.asarray(mesh.vertices, np.float32)) and np.array_equal(F, mesh.faces)
    assert np.array_equal(C, rgb)
    assert len(trimesh.load(path, force="mesh", process=False).faces) == len(F)
    info = subprocess.run([exe, "--info", str(path)], capture_output=True, text=True, timeout=120).stdout
    assert "manifold = yes" in info and f"number_of_facets = {len(F)}" in info, info


def test_rays_on_the_final_mesh_in_print_coordinates_see_what_rays_on_the_scan_see(head, photo):
    """rays_on_final: the visibility rays cast on the final mesh (print coordinates, scaled and
    moved) give the colours the scan's rays give; a ball hiding part of the face hides the
    same vertices in either frame."""
    cam, image, _ = photo
    M = np.diag([0.4, 0.4, 0.4, 1.0])
    M[:3, 3] = [10.0, -5.0, 80.0]
    final = head.copy()
    final.apply_transform(M)
    a = colour.colour_mesh(final, M, photo=image, alignment=_alignment(cam), occluder=head, settings=SETTINGS)
    b = colour.colour_mesh(final, M, photo=image, alignment=_alignment(cam), occluder=head, settings=SETTINGS,
                           rays_on_final=True)
    assert 0.1 < a.shares["photo"] < 0.6
    assert np.array_equal(a.source, b.source) and np.abs(a.colors.astype(int) - b.colors).max() <= 1
    ball = trimesh.creation.icosphere(subdivisions=3, radius=15.0)
    ball.apply_translation(cam.center + 0.55 * (np.array([0.0, -38.0, 95.0]) - cam.center))
    both = trimesh.util.concatenate([head, ball])
    both_print = both.copy()
    both_print.apply_transform(M)
    args = (np.asarray(head.vertices), head.vertex_normals, _alignment(cam))
    _, w = colour.photo_weights(*args, both, grazing_deg=(10, 35), tol_mm=1.5)
    _, w2 = colour.photo_weights(*args, both_print, grazing_deg=(10, 35), tol_mm=1.5, to_occluder=M)
    _, w0 = colour.photo_weights(*args, head, grazing_deg=(10, 35), tol_mm=1.5)
    hidden = (w0 > 0) & (w == 0)
    assert hidden.sum() > 20 and np.array_equal(w2 == 0, w == 0) and np.allclose(w, w2)


def test_colours_do_not_depend_on_the_row_chunks_of_the_products(head, photo, monkeypatch):
    """The stage's 3 x 3 products and projections run camera.RAY_ROWS rows at a time (OpenBLAS
    stays on the calling thread): chunks of 1,000 rows give the colours of one product."""
    cam, image, _ = photo
    M = np.diag([0.4, 0.4, 0.4, 1.0])
    M[:3, 3] = [10.0, -5.0, 80.0]
    final = head.copy()
    final.apply_transform(M)
    run = lambda: colour.colour_mesh(final, M, photo=image, alignment=_alignment(cam), occluder=head,  # noqa: E731
                                     settings=SETTINGS, rays_on_final=True)
    monkeypatch.setattr(colour, "RAY_ROWS", 10 ** 9)
    whole = run()
    monkeypatch.setattr(colour, "RAY_ROWS", 1000)
    chunked = run()
    assert len(head.vertices) > 5000 and whole.shares["photo"] > 0.1
    assert np.array_equal(whole.colors, chunked.colors) and np.array_equal(whole.source, chunked.source)
