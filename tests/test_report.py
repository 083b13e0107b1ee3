"""The report reads the run; its thin-wall heat map colours by the printer's own minimum wall."""

from __future__ import annotations

import io
import re
import struct
import zlib
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from PIL import Image

from wrinkleproc.config import ConfigError, load_config
from wrinkleproc.inspect import MIN_WALL, Check, InspectionReport
from wrinkleproc.previews import SectionPlot, write_previews

RED = np.array([0.85, 0.10, 0.10]) * 255


def _run(thickness_mm: float, min_wall_mm: float):
    ball = trimesh.creation.icosphere(subdivisions=3, radius=20.0)
    ball.apply_translation([0.0, 0.0, 20.0])
    insp = InspectionReport("p", [Check(MIN_WALL, "fail", thickness_mm, min_wall_mm, "")], "fail",
                            np.full(len(ball.faces), thickness_mm))
    lay = SimpleNamespace(scan_to_print=np.eye(4).tolist(), scale=1.0)
    return SimpleNamespace(printed=ball, layout=lay, solid=ball, inspection=insp, wrinkles3d=[])


def _red_share(path) -> float:
    px = np.asarray(Image.open(path).convert("RGB"), float)
    lit = (px.sum(axis=2) > 60) & (px.min(axis=2) < 235)  # the lit part, not the white background
    # shaded red: red channel dominates, green and blue low relative to it
    red = (px[..., 0] > 2.5 * px[..., 1]) & (px[..., 0] > 2.5 * px[..., 2]) & lit
    return float(red.sum() / max(lit.sum(), 1))


@pytest.mark.parametrize("min_wall,expect_red", [(2.0, True), (1.0, False)])
def test_heat_map_uses_the_profiles_minimum_wall(tmp_path, min_wall, expect_red):
    """Walls of 1.5 mm are below sandstone's 2.0 mm minimum (red) but above a 1.0 mm one.
    The map used a 1.0 mm fallback for every printer (it looked up a check name that does
    not exist), so sandstone's thin walls were never red."""
    out = write_previews(tmp_path, _run(1.5, min_wall))
    share = _red_share(tmp_path / out.images["thickness_front"])
    assert (share > 0.5) == expect_red, share


def test_previews_of_a_carved_wrinkle_measure_its_depth(tmp_path):
    """The close-up and cross-section of a wrinkle are drawn, and the section measured on
    the carved mesh finds the carved depth (the report's own number in summary.json)."""
    from wrinkleproc.carving import Wrinkle3D, carve_mesh

    ball = trimesh.creation.icosphere(subdivisions=5, radius=40.0)
    ang = np.linspace(-0.35, 0.35, 12)
    line = np.column_stack([40.0 * np.sin(ang), np.zeros_like(ang), 40.0 * np.cos(ang)])
    w = Wrinkle3D("f1", line, depth_mm=0.8, width_mm=2.5, A=0, B=100)
    carved, _ = carve_mesh(ball, [w], k=8)
    lay = SimpleNamespace(scan_to_print=np.eye(4).tolist(), scale=1.0)
    run = SimpleNamespace(printed=carved, layout=lay, solid=ball, inspection=None, wrinkles3d=[w])
    out = write_previews(tmp_path, run)
    for key in ("closeup_f1", "section_f1", "front_after", "front_before"):
        assert (tmp_path / out.images[key]).stat().st_size > 1000, key
    assert out.sections["f1"]["measured_depth_mm"] == pytest.approx(0.8, rel=0.1)


def _speckle(path) -> int:
    """Lit pixels that stand out from their 3 x 3 neighbourhood's median by more than 25 grey
    levels: isolated bright or dark triangles, not edges of the shading."""
    from scipy.ndimage import median_filter

    g = np.asarray(Image.open(path).convert("L"), float)
    lit = (g > 20) & (g < 250)
    return int(((np.abs(g - median_filter(g, 3)) > 25) & lit).sum())


@pytest.mark.shared
def test_a_simplified_surface_previews_without_speckle(tmp_path, shared_meshes):
    """meshopt's simplification leaves slivers (a corner near 180 degrees).  Shaded with
    trimesh's angle-weighted vertex normals a sliver sets its vertices' normals, and the 1M head's
    decimated previews showed a speckle of bright and dark triangles under the raking light (131
    such pixels here against 52 for the surface before simplification); the previews shade with
    area-weighted normals, which a sliver barely moves."""
    import meshoptimizer

    from wrinkleproc.meshio import weld

    head = trimesh.load(shared_meshes / "hrtf_head.ply", force="mesh", process=False)
    head = weld(np.asarray(head.vertices), np.asarray(head.faces))
    v, f = trimesh.remesh.subdivide(head.vertices, head.faces)  # 263k faces, then a third of them
    idx = np.ascontiguousarray(f.astype(np.uint32).ravel())
    dest = np.zeros_like(idx)
    n = meshoptimizer.simplify(dest, idx, np.ascontiguousarray(v, dtype=np.float32),
                               target_index_count=len(idx) // 3, target_error=0.002)
    counts = {}
    for tag, faces in (("dense", f), ("simplified", dest[:n].reshape(-1, 3).astype(np.int64))):
        mesh = trimesh.Trimesh(v, faces, process=False)
        lay = SimpleNamespace(scan_to_print=np.eye(4).tolist(), scale=1.0)
        run = SimpleNamespace(printed=mesh, layout=lay, solid=mesh, inspection=None, wrinkles3d=[])
        (tmp_path / tag).mkdir()
        out = write_previews(tmp_path / tag, run)
        counts[tag] = _speckle(tmp_path / tag / out.images["front_after"])
    assert len(faces) < 0.4 * len(f)
    assert counts["simplified"] <= 1.3 * counts["dense"] + 10, counts


def test_report_supersample_sets_the_large_previews_anti_aliasing(tmp_path):
    """``report.supersample`` (config): 2 by default (4 rays a pixel: intermediate greys along the
    silhouette); 1 gives one ray a pixel (only background and lit pixels at the edge), same image size;
    out of range is refused by the schema, naming the key."""
    def edge_greys(config) -> tuple[tuple[int, int], int]:
        run = _run(3.0, 2.0)
        run.config = config
        out = write_previews(tmp_path, run)
        img = Image.open(tmp_path / out.images["front_after"]).convert("L")
        px = np.asarray(img, int)
        return img.size, int(((px > 20) & (px < 235)).sum())

    size2, n2 = edge_greys(load_config())
    size1, n1 = edge_greys(load_config(overrides={"report": {"supersample": 1}}))
    assert size1 == size2 == (480, 620)
    assert n2 > n1, (n2, n1)  # blended edge pixels exist only when supersampled
    with pytest.raises(ConfigError, match="report.supersample"):
        load_config(overrides={"report": {"supersample": 0}})


def _png_from_stream(width: int, height: int, stream: bytes) -> bytes:
    """A PNG file around a PDF image stream (8-bit RGB, PNG predictors): PIL decodes it."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", stream) + chunk(b"IEND", b"")


def test_pdf_embeds_the_preview_pngs_as_they_are(tmp_path):
    """The PDF's image is the preview PNG's own zlib stream, declared with the PNG predictors,
    so it decodes to exactly the PNG's pixels (nothing re-encoded, nothing lost); a PNG with
    alpha (the matplotlib plots) still makes it into the PDF."""
    from wrinkleproc.report import render_pdf

    rng = np.random.default_rng(3)
    rgb = (rng.random((37, 53, 3)) * 255).astype(np.uint8)  # noise: a lossy re-encode would change it
    (tmp_path / "previews").mkdir()
    Image.fromarray(rgb).save(tmp_path / "previews/front_after.png")
    Image.fromarray(np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])).save(tmp_path / "previews/front_before.png")
    summary = {"customer": "c1", "status": "ok", "printer": "p", "timings_s": {}, "versions": {}}
    pdf = render_pdf(summary, {"front_after": "previews/front_after.png", "front_before": "previews/front_before.png"},
                     tmp_path)
    assert pdf[:5] == b"%PDF-"
    images = re.findall(rb"<<((?:[^<>]|<<[^<>]*>>)*/Subtype /Image(?:[^<>]|<<[^<>]*>>)*)>>\s*stream\r?\n", pdf)
    assert len(images) >= 2  # the RGB one, the RGBA one (and its soft mask)
    exact = [d for d in images if b"/Predictor 15" in d]
    assert len(exact) == 1 and b"/Width 53" in exact[0] and b"/Columns 53" in exact[0]
    start = pdf.index(exact[0]) + len(exact[0])
    start = pdf.index(b"stream", start) + len(b"stream")
    start += 2 if pdf[start:start + 2] == b"\r\n" else 1
    n = int(re.search(rb"/Length (\d+)", exact[0]).group(1))
    decoded = Image.open(io.BytesIO(_png_from_stream(53, 37, pdf[start:start + n])))
    assert np.array_equal(np.asarray(decoded.convert("RGB")), rgb)


def test_adaptive_supersampling_matches_the_full_grid_with_a_third_of_the_rays():
    """report.adaptive: s x s rays only in pixels whose centre ray meets an edge (render.cast).  On the sample
    head seen three-quarter (silhouette, ear, nose, lips, eyes), the image is the full 2 x 2 grid's to within 2
    grey levels at the 99.9th percentile (one ray a pixel is more than ten times as far off there: the edges
    are where it differs), and it casts at most 40 % of the rays."""
    from tests.helpers import SMALL_HEAD
    from wrinkleproc.embree import intersector
    from wrinkleproc.previews import _view
    from wrinkleproc.render import cast, shade
    from wrinkleproc.synthetic import head_mesh

    head = head_mesh(SMALL_HEAD)
    cam = _view(head, 35.0, 480, 620)
    rmi = intersector(head)
    full_hits, ada_hits = (cast(head, cam, rmi=rmi, supersample=2, adaptive=a) for a in (False, True))
    full, ada = (shade(h, raking=0.9).image.astype(int) for h in (full_hits, ada_hits))
    centre = shade(cast(head, cam, rmi=rmi, supersample=1), raking=0.9).image.astype(int)
    diff = np.abs(ada - full).max(axis=2)
    assert np.percentile(diff, 99.9) <= 2, np.percentile(diff, 99.9)
    assert len(ada_hits.face) <= 0.4 * len(full_hits.face), (len(ada_hits.face), len(full_hits.face))

    # one ray a pixel (what the adaptive cast does away from edges) is far off the full grid at the edges
    off = np.abs(centre - full).max(axis=2)
    assert np.percentile(off, 99.9) > 10 * max(1.0, np.percentile(diff, 99.9)), (np.percentile(off, 99.9),
                                                                                np.percentile(diff, 99.9))


def test_section_plots_on_one_figure_do_not_carry_over(tmp_path):
    """The report draws every cross-section on one reused figure (previews.SectionPlot): a plot
    drawn after others (a different scale, a face curve and then none, measured points missing)
    is pixel for pixel the plot drawn first on a fresh figure, and each curve's data is its own."""
    x = np.linspace(-3.0, 3.0, 121)
    plain = {"offsets_mm": x, "analytic_mm": -0.3 * np.exp(-x**2), "measured_mm": -0.3 * np.exp(-x**2) + 0.01,
             "face_mm": None}
    gained = {"offsets_mm": 2 * x, "analytic_mm": -2.0 * np.exp(-x**2), "measured_mm": np.where(x > 0, np.nan, -1.0),
              "face_mm": -0.5 * np.exp(-x**2)}
    first = SectionPlot()
    first.draw(plain, "w: section", tmp_path / "first.png")
    first.close()
    plot = SectionPlot()
    for i, d in enumerate((gained, plain, gained, plain)):
        plot.draw(d, "w: section", tmp_path / f"{i}.png")
        assert plot.face.get_visible() == (d["face_mm"] is not None)
        assert np.array_equal(plot.carved.get_ydata(), d["analytic_mm"])
    plot.close()
    a = np.asarray(Image.open(tmp_path / "first.png"))
    assert np.array_equal(a, np.asarray(Image.open(tmp_path / "3.png")))
    assert np.array_equal(a, np.asarray(Image.open(tmp_path / "1.png")))
    assert not np.array_equal(a, np.asarray(Image.open(tmp_path / "2.png")))  # a different plot differs


@pytest.mark.debian
def test_no_two_words_of_the_pdf_overlap(tmp_path):
    """The printability table's cells wrap in their columns: a wrinkle check's value and limit
    ("depth 0.345, width 0.552") ran into the next column. pdftotext's word boxes (poppler):
    no two words on a line overlap, and the long values are all there."""
    import subprocess

    from conftest import need_tool
    from wrinkleproc.report import render_pdf

    tool = need_tool("pdftotext", "poppler-utils")
    checks = [{"name": f"wrinkle_detail:crowsfeet-l-{i}", "status": "pass",
               "value": {"depth_mm": 0.3451234, "width_mm": 0.5521234}, "limit": {"depth_mm": 0.3, "width_mm": 0.3},
               "message": f"wrinkle crowsfeet-l-{i} shows (measured 0.33 mm deep, 0.50 mm wide)"} for i in range(4)]
    checks.append({"name": "min_wall_thickness", "status": "warn", "value": 2.3612, "limit": 3.0,
                   "message": "9.0 mm² of wall below 3.0 mm (thinnest 2.36 mm): fragile"})
    summary = {"customer": "c1", "status": "warn", "printer": "sandstone_color", "verdict": "warn",
               "checks": checks, "timings_s": {}, "versions": {}}
    (tmp_path / "r.pdf").write_bytes(render_pdf(summary, {}, tmp_path))
    subprocess.run([tool, "-bbox", str(tmp_path / "r.pdf"), str(tmp_path / "r.html")], check=True)
    words = [(float(a), float(b), float(c), float(d), w) for a, b, c, d, w in re.findall(
        r'<word xMin="([\d.]+)" yMin="([\d.]+)" xMax="([\d.]+)" yMax="([\d.]+)">([^<]*)</word>',
        (tmp_path / "r.html").read_text())]
    assert sum(w == "0.552," or w == "0.552" for *_, w in words) == 4  # every value, whole
    clash = [(p[4], q[4]) for i, p in enumerate(words) for q in words[i + 1:]
             if abs(p[1] - q[1]) < 1.0 and p[0] < q[2] - 0.5 and q[0] < p[2] - 0.5]
    assert not clash, clash[:5]


@pytest.mark.debian
def test_pdf_prints_what_the_summary_says_beyond_latin_1(tmp_path):
    """The PDF's text font has the summary's symbols: the colour sentence's "ΔE00" came out
    " E00" in the base-14 Helvetica (no Δ). pdftotext reads the words back."""
    import subprocess

    from conftest import need_tool
    from wrinkleproc.report import render_pdf

    tool = need_tool("pdftotext", "poppler-utils")
    colour = {"file": "figurine.3mf", "shares": {"scan": 0.7, "photo": 0.3}, "scan_colour": "vertex",
              "photo_vs_scan_delta_e": {"median_balanced": 8.0, "median_raw": 16.1}}
    summary = {"customer": "c1", "status": "ok", "printer": "sandstone_color", "colour": colour,
               "reasons": ["wall ≥ 2 mm → fine"], "timings_s": {}, "versions": {}}
    (tmp_path / "r.pdf").write_bytes(render_pdf(summary, {}, tmp_path))
    text = subprocess.run([tool, str(tmp_path / "r.pdf"), "-"], capture_output=True, text=True, check=True).stdout
    text = " ".join(text.split())
    assert "median \u0394E00 of 8.0" in text  # Greek capital delta (Helvetica's missing glyph read back as U+2206)
    assert "wall \u2265 2 mm \u2192 fine" in text
    fonts = subprocess.run([need_tool("pdffonts", "poppler-utils"), str(tmp_path / "r.pdf")], capture_output=True,
                           text=True, check=True).stdout
    assert re.search(r"DejaVuSans\s+TrueType\s+\S+\s+yes", fonts), fonts  # the text's face, embedded
