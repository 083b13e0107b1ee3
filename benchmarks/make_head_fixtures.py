#!/usr/bin/env python3
"""Make tests/fixtures/suggest/real_heads.json: landmarks, brows and the face mesh's top of
the real heads in ../shared/data/meshes, for benchmarks/bench_suggest_heads.py.

    python benchmarks/make_head_fixtures.py [--png DIR]

How the points were placed (run once; the JSON is committed so the benchmark does not
need the face model): each head is rendered frontally (640 x 640, our ray caster), the
MediaPipe Face Mesh (``wrinkleproc.facemesh``, issue 13's automatic landmarks, cached
model files) runs on the render, and its points are carried onto the surface by ray
casting.  Stored per head, in the mesh's own units (``mm_per_unit`` converts):

* ``landmarks``: our 13 names plus glabella (468-index 9) and nasion (168), with the
  indices of ``autolandmarks.PHOTO_INDEX``;
* ``brow_r`` / ``brow_l``: the upper edge of each brow, lateral to medial (70, 63, 105, 66,
  107 / 300, 293, 334, 296, 336), and ``brow_lower_*`` (46, 53, 52, 65, 55 / 276, 283, 282,
  295, 285);
* ``face_top``: the face oval's upper arc from the subject's right temple to the left
  (54, 103, 67, 109, 10, 338, 297, 332, 284): on a head with hair it lies at the hairline,
  on a bald head on the upper forehead;
* ``face_oval``: MediaPipe's whole face-oval ring (36 points from the forehead's top
  round the subject's left): the benchmark's skin region.

``--png`` writes each render with the points drawn, to check them by eye (they were).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image, ImageDraw

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wrinkleproc.camera import look_at
from wrinkleproc.projection import front_hits
from wrinkleproc.render import render

SHARED = ROOT.parent / "shared" / "data" / "meshes"
if not SHARED.exists():
    SHARED = Path("/work/shared/data/meshes")
OUT = ROOT / "tests" / "fixtures" / "suggest" / "real_heads.json"

INDEX = {"exocanthion_r": 130, "exocanthion_l": 359, "endocanthion_r": 133, "endocanthion_l": 362,
         "pronasale": 4, "alare_r": 129, "alare_l": 358, "subnasale": 2, "cheilion_r": 61, "cheilion_l": 291,
         "labrale_superius": 0, "labrale_inferius": 17, "pogonion": 199, "glabella": 9, "nasion": 168}
CONTOURS = {"brow_r": (70, 63, 105, 66, 107), "brow_l": (300, 293, 334, 296, 336),
            "brow_lower_r": (46, 53, 52, 65, 55), "brow_lower_l": (276, 283, 282, 295, 285),
            "face_top": (54, 103, 67, 109, 10, 338, 297, 332, 284),
            "face_oval": (10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377,
                          152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109)}

#: name -> (file, mm per unit or None (unknown: the outer eye corners are set 92 mm apart),
#: forward, up, fraction of the height from the top that holds the head, what it is)
HEADS = {
    "hrtf": ("hrtf_head.ply", 1.0, (1, 0, 0), (0, 0, 1), 0.6, "real person, bald-ish, mm"),
    "demosthenes": ("demosthenes-low-res.obj", None, (0, 0, 1), (0, 1, 0), 0.45,
                    "marble bust, curls over a low forehead, moustache and beard, units unknown"),
    "nefertiti": ("nefertiti-lowres.obj", 1.0, (0, 0, 1), (0, 1, 0), 0.45,
                  "painted limestone bust, crown down to the brows, mm"),
    "max-planck": ("max-planck.obj", None, (0, 0, 1), (0, 1, 0), 0.6,
                   "bronze-like bust, bald, moustache, normalised units"),
    "flame": ("flame_registered_mesh.ply", 1000.0, (0, 0, 1), (0, 1, 0), 0.6,
              "FLAME registration of a real person, bald, smiling, m"),
    "ict": ("ict_generic_neutral_mesh.obj", 10.0, (0, 0, 1), (0, 1, 0), 0.6,
            "ICT morphable-model mean head, bald, cm"),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--png", default=None, help="write the annotated renders here")
    ap.add_argument("--facemesh-from", default=None,
                    help="a checkout whose wrinkleproc/facemesh.py to use (until issue 13 is on main)")
    args = ap.parse_args(argv)
    if args.facemesh_from:
        import importlib.util

        spec = importlib.util.spec_from_file_location(
            "wrinkleproc.facemesh", Path(args.facemesh_from) / "wrinkleproc" / "facemesh.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["wrinkleproc.facemesh"] = mod
        spec.loader.exec_module(mod)
    from wrinkleproc.facemesh import (
        FaceMesh,  # local import: the face model is only needed here (issue 13)
    )

    fm = FaceMesh(fetch=False)
    out = {"description": __doc__.split("\n\n")[1].replace("\n", " "), "heads": {}}
    for name, (fn, mm_per_unit, fwd, up, head_frac, what) in HEADS.items():
        mesh = trimesh.load(str(SHARED / fn), force="mesh", process=False)
        mesh.merge_vertices()
        fwd, up = np.asarray(fwd, float), np.asarray(up, float)
        h = mesh.vertices @ up
        sel = h > h.max() - head_frac * np.ptp(h)
        centre = mesh.vertices[sel].mean(0)
        ext = float(np.ptp(mesh.vertices[sel], axis=0).max())
        cam = look_at(centre + fwd * ext * 6, centre, up, 640 * 6 / 1.2, 640, 640)
        img = render(mesh, cam, raking=0.3).image
        lm = fm.landmarks(img)
        if lm is None:
            print(f"{name}: no face found", file=sys.stderr)
            return 1
        xy = lm.xy
        o, d = cam.rays(xy)
        _, pts = front_hits(mesh, o, d)
        need = list(INDEX.values()) + [i for k, c in CONTOURS.items() if k != "face_oval" for i in c]
        if not np.all(np.isfinite(pts[need])):
            print(f"{name}: a point missed the surface", file=sys.stderr)
            return 1
        eye = float(np.linalg.norm(pts[INDEX["exocanthion_l"]] - pts[INDEX["exocanthion_r"]]))
        head = {"mesh": f"meshes/{fn}", "what": what, "forward": fwd.tolist(), "up": up.tolist(),
                "mm_per_unit": mm_per_unit if mm_per_unit else round(92.0 / eye, 6),
                "mm_per_unit_source": "file units" if mm_per_unit else "outer eye corners set 92 mm apart",
                "face_presence": round(float(lm.presence), 4),
                "landmarks": {n: np.round(pts[i], 6).tolist() for n, i in INDEX.items()}}
        for c, idx in CONTOURS.items():
            q = pts[list(idx)]
            head[c] = np.round(q[np.all(np.isfinite(q), axis=1)], 6).tolist()  # silhouette points may miss
        out["heads"][name] = head
        print(f"{name}: presence {lm.presence:.3f}, eye distance {eye * head['mm_per_unit']:.1f} mm")
        if args.png:
            im = Image.fromarray(img)
            dr = ImageDraw.Draw(im)
            for i in INDEX.values():
                x, y = xy[i]
                dr.ellipse([x - 3, y - 3, x + 3, y + 3], outline=(255, 0, 0))
            for c, idx in CONTOURS.items():
                dr.line([tuple(xy[i]) for i in idx], fill=(0, 160, 0) if "brow" in c else (255, 0, 255), width=2)
            Path(args.png).mkdir(parents=True, exist_ok=True)
            im.save(Path(args.png) / f"{name}.png")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
