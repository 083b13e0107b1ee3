#!/usr/bin/env python3
"""Write the bundled sample customers (deterministic; our own synthetic data only).

    python samples/make_samples.py            # writes samples/queue, samples/bad, samples/truth

Each ready customer gets a synthetic head scan (millimetres, open at the neck), a photo
rendered from it with a known perspective camera (the head's own skin texture, wrinkles
darkened along the strokes), landmarks (exact 3D points; their projections with 1.5 px
noise), strokes with shop parameters, an order.yaml and a READY manifest with checksums.
The scans store colour three ways: alice-frontal as PLY with vertex colours, chen-close as
OBJ + MTL + texture PNG (centimetres), bruno-turned without colour (its colour can only come
from the photo).  Ground truth (cameras, exact landmark projections, 3D stroke points) goes to
samples/truth/<id>.json.
"""

from __future__ import annotations

import argparse
import io
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from wrinkleproc.camera import orbit_camera  # noqa: E402
from wrinkleproc.fileio import sha256_file  # noqa: E402
from wrinkleproc.render import first_hits, render  # noqa: E402
from wrinkleproc.synthetic import (  # noqa: E402
    LANDMARKS_XY, HeadParams, default_strokes, densify, head_mesh, surface_points, textured_head, vertex_colours,
)
from wrinkleproc.render import texture_colour_fn  # noqa: E402

CUSTOMERS = [
    # id, head, camera (yaw, pitch, distance, focal, w, h), scan file, scan units, scan colour, order, seed
    dict(id="alice-frontal",
         head=HeadParams(skin=(0.84, 0.64, 0.55), iris=(0.30, 0.40, 0.50), hair=(0.40, 0.29, 0.18),
                         lips=(0.76, 0.42, 0.43), seed=11),
         cam=(0.0, 3.0, 700.0, 2200.0, 900, 1200), scan="scan.ply", units="mm", colour="vertex",
         order={"printer": "sandstone_color", "height_mm": 100, "base": "flat", "reference": "SO-1001"}, seed=1),
    dict(id="bruno-turned",
         head=HeadParams(scale=1.03, nose=1.15, width=1.04, n_theta=248, n_face_rows=186, skin=(0.68, 0.48, 0.36),
                         iris=(0.30, 0.19, 0.10), hair=(0.12, 0.09, 0.07), lips=(0.60, 0.33, 0.31), seed=12),
         cam=(25.0, 2.0, 700.0, 2150.0, 900, 1200), scan="scan.ply", units="mm", colour=None,
         order={"printer": "polyjet_color", "height_mm": 180, "base": "plinth", "reference": "SO-1002"}, seed=2),
    dict(id="chen-close",
         head=HeadParams(scale=0.95, nose=0.9, width=0.97, n_theta=232, n_face_rows=176, skin=(0.80, 0.62, 0.47),
                         iris=(0.20, 0.13, 0.08), hair=(0.07, 0.06, 0.06), lips=(0.68, 0.37, 0.37), seed=13),
         cam=(-12.0, 7.0, 450.0, 1400.0, 960, 1200), scan="scan.obj", units="cm", colour="texture",
         order={"printer": "sla_resin", "scale": 0.3, "base": "flat", "scan_units": "cm",
                "notes": "scan exported in centimetres by the booth scanner"}, seed=3),
]


def camera_exif(cam, focal_mm: float = 50.0):
    """EXIF of a camera with focal length ``focal_mm`` whose sensor pitch gives ``cam``'s focal in px
    (FocalLength x FocalPlaneXResolution), as real cameras write it."""
    from fractions import Fraction

    from PIL import Image
    from PIL.TiffImagePlugin import IFDRational

    def rational(x: float) -> IFDRational:
        fr = Fraction(x).limit_denominator(10000)
        return IFDRational(fr.numerator, fr.denominator)

    exif = Image.Exif()
    exif[0x010F] = "wrinkleproc"          # Make
    exif[0x0110] = "synthetic camera"     # Model
    ifd = exif.get_ifd(0x8769)
    res_per_cm = cam.focal_px / focal_mm * 10.0
    ifd[0x920A] = rational(focal_mm)      # FocalLength (mm)
    ifd[0xA20E] = rational(res_per_cm)    # FocalPlaneXResolution
    ifd[0xA20F] = rational(res_per_cm)    # FocalPlaneYResolution
    ifd[0xA210] = 3                       # FocalPlaneResolutionUnit: cm
    ifd[0xA002] = cam.width               # ExifImageWidth
    ifd[0xA003] = cam.height              # ExifImageHeight
    return exif


def photo_from(textured, cam, strokes2d, widths_px, rng) -> bytes:
    """Render the textured head, darken skin along the wrinkle strokes (as a real photo shows
    them), add noise, JPEG with the camera's focal length in EXIF."""
    import cv2
    from PIL import Image

    r = render(textured, cam, raking=0.35, background=(214, 219, 226), supersample=2,
               colors=texture_colour_fn(textured))
    img = r.image.astype(np.float32) / 255.0
    mask = r.mask[..., None].astype(np.float32)
    lines = np.zeros(img.shape[:2], np.float32)
    for pts, w in zip(strokes2d, widths_px):
        cv2.polylines(lines, [np.round(pts * 4).astype(np.int32)], False, 1.0, max(1, int(round(w * 0.6))),
                      lineType=cv2.LINE_AA, shift=2)
    lines = cv2.GaussianBlur(lines, (0, 0), 1.8)
    img *= 1.0 - 0.22 * lines[..., None] * mask
    img += rng.normal(0, 0.012, img.shape).astype(np.float32)
    out = (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(out).save(buf, format="JPEG", quality=92, exif=camera_exif(cam))
    return buf.getvalue()


def visible(mesh, cam, pts3d, tol=0.5):
    o, d = cam.rays(cam.project(pts3d))
    face, hit, _ = first_hits(mesh, o, d)
    return (face >= 0) & (np.linalg.norm(hit - pts3d, axis=1) < tol)


def write_scan(p: HeadParams, path: Path, units: str, colour: str | None = None,
               texture_size: tuple[int, int] = (1024, 1024)) -> None:
    """The head of ``p`` in ``units``: ``colour`` None (geometry only), "vertex" (vertex colours,
    PLY) or "texture" (OBJ + MTL + PNG of ``texture_size`` beside it, seam behind the head)."""
    from trimesh.exchange.obj import export_obj

    scale = {"mm": 1.0, "cm": 0.1, "m": 0.001}[units]
    m = textured_head(p, texture_size) if colour == "texture" else head_mesh(p)
    if colour == "vertex":
        rgb = (vertex_colours(p) * 255 + 0.5).astype(np.uint8)
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.column_stack([rgb, np.full(len(rgb), 255, np.uint8)]))
    m.vertices = m.vertices * scale
    if path.suffix == ".obj":
        text, extra = export_obj(m, include_normals=False, include_texture=colour == "texture", return_texture=True,
                                 mtl_name=path.with_suffix(".mtl").name, digits=5)
        path.write_text(text)
        for name, data in extra.items():
            (path.parent / name).write_bytes(data)
    else:
        m.export(path, encoding="binary")


def make_customer(spec: dict, queue: Path, truth_dir: Path) -> None:
    rng = np.random.default_rng(spec["seed"])
    p = spec["head"]
    mesh = head_mesh(p)
    textured = textured_head(p)
    yaw, pitch, dist, f, w, h = spec["cam"]
    cam = orbit_camera(np.array([0.0, -28.0, 0.0]) * p.scale, dist, yaw, pitch, focal_px=f, width=w, height=h)
    folder = queue / spec["id"]
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)

    names = list(LANDMARKS_XY)
    lm3d = surface_points(mesh, np.array([LANDMARKS_XY[n] for n in names]), p.scale)
    vis = visible(mesh, cam, lm3d)
    names = [n for n, v in zip(names, vis) if v]
    lm3d = lm3d[vis]
    exact2d = cam.project(lm3d)
    noisy2d = exact2d + rng.normal(0, 1.5, exact2d.shape)

    strokes, strokes2d, widths_px, truth_strokes = [], [], [], []
    for s in default_strokes():
        dense = densify(np.array(s.xy), 0.5)
        p3 = surface_points(mesh, dense, p.scale)
        keep = visible(mesh, cam, p3)
        if keep.mean() < 0.95:
            continue  # the operator cannot draw what the photo does not show
        p2 = cam.project(p3)
        ctrl = densify(p2, 6.0)  # what an operator clicks: a point every ~6 px
        depth = float(np.linalg.norm(p3.mean(0) - cam.center))
        strokes.append({"id": s.id, "points": np.round(ctrl, 1).tolist(), **s.params})
        strokes2d.append(p2)
        widths_px.append(s.params.get("width_mm", 1.2) * f / depth)
        truth_strokes.append({"id": s.id, "points3d": np.round(p3, 4).tolist(), "points2d": np.round(p2, 3).tolist()})

    files = {}
    files["photo.jpg"] = photo_from(textured, cam, strokes2d, widths_px, rng)
    (folder / "photo.jpg").write_bytes(files["photo.jpg"])
    write_scan(p, folder / spec["scan"], spec["units"], spec["colour"])
    unit = {"mm": 1.0, "cm": 0.1, "m": 0.001}[spec["units"]]
    landmarks = {
        "photo": {n: np.round(xy, 2).tolist() for n, xy in zip(names, noisy2d)},
        "scan": {n: np.round(xyz * unit, 5).tolist() for n, xyz in zip(names, lm3d)},
    }
    (folder / "landmarks.json").write_text(json.dumps(landmarks, indent=2) + "\n")
    (folder / "strokes.json").write_text(json.dumps({"wrinkles": strokes}, indent=2) + "\n")
    import yaml

    (folder / "order.yaml").write_text(yaml.safe_dump(spec["order"], sort_keys=False))
    manifest = {"files": {n.name: sha256_file(n) for n in sorted(folder.iterdir())}}
    (folder / "READY").write_text(json.dumps(manifest, indent=2) + "\n")

    truth = {
        "customer": spec["id"], "camera": cam.to_json(), "yaw_deg": yaw, "pitch_deg": pitch,
        "scan_units": spec["units"], "mm_per_unit": 1.0 / unit,
        "landmarks_exact_px": {n: np.round(xy, 4).tolist() for n, xy in zip(names, exact2d)},
        "landmarks_mm": {n: np.round(xyz, 4).tolist() for n, xyz in zip(names, lm3d)},
        "strokes": truth_strokes, "triangles": int(len(mesh.faces)), "scan_colour": spec["colour"],
        "face_forward": [0, 0, 1], "up": [0, 1, 0],
    }
    truth_dir.mkdir(parents=True, exist_ok=True)
    (truth_dir / f"{spec['id']}.json").write_text(json.dumps(truth, indent=1) + "\n")
    print(f"{spec['id']}: {len(mesh.faces):,} triangles, {len(names)} landmarks, {len(strokes)} strokes")


def make_bad(bad: Path, queue: Path) -> None:
    """An invalid customer: the paper's crow's-feet A/B, a landmark off the photo, a wrong units claim."""
    src = queue / "alice-frontal"
    folder = bad / "dora-invalid"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    small = head_mesh(HeadParams(n_theta=96, n_face_rows=80, n_dome_rows=24))
    small.export(folder / "scan.ply", encoding="binary")
    shutil.copyfile(src / "photo.jpg", folder / "photo.jpg")
    lm = json.loads((src / "landmarks.json").read_text())
    lm["photo"]["pogonion"] = [455.0, 1290.0]  # below the 1200 px photo
    (folder / "landmarks.json").write_text(json.dumps(lm, indent=2) + "\n")
    st = json.loads((src / "strokes.json").read_text())
    for wr in st["wrinkles"]:
        if wr["id"].startswith("crowsfeet"):
            wr["A"], wr["B"] = 30, 0  # as printed in the paper (erratum 2)
    (folder / "strokes.json").write_text(json.dumps(st, indent=2) + "\n")
    (folder / "order.yaml").write_text("printer: sandstone_color\nheight_mm: 100\nscan_units: cm\n")
    (folder / "READY").write_text("")
    print("dora-invalid: written (invalid on purpose)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE), help="folder that receives queue/, bad/ and truth/")
    args = ap.parse_args()
    out = Path(args.out)
    for spec in CUSTOMERS:
        make_customer(spec, out / "queue", out / "truth")
    make_bad(out / "bad", out / "queue")


if __name__ == "__main__":
    main()
