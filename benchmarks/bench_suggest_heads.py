#!/usr/bin/env python3
"""``wrinkleproc suggest`` on the real heads of ../shared/data, carved with known strokes,
under three lights and at three resolutions (issue 20).

    python benchmarks/bench_suggest_heads.py [--quick] [--heads a,b] [--k 3] [--save DIR]

Heads (``tests/fixtures/suggest/real_heads.json``, made by ``make_head_fixtures.py``):
hrtf (real person), demosthenes (marble: curls over a low forehead, moustache, beard),
nefertiti (crown down to the brows), max-planck (bald bust, moustache), flame (real person,
bald, smiling), ict (model mean head).  Unknown units: outer eye corners 92 mm apart.

Per head, known strokes are placed **on the skin** of that head and carved with
:mod:`wrinkleproc.carving` (our own pipeline):

* forehead lines between the brows' top (+6 mm) and the hair (-5 mm; Nefertiti's crown
  -4 mm) or 50 mm above the brows: 3, 2 or 1 lines as the band
  allows, 1.0 / 0.8 / 0.7 mm deep and 2.5 / 2.2 / 2.0 mm wide, each shortened until none of
  it lies on hair;
* crow's feet (0.5 mm deep, 1.5 mm wide, A = 0, B = 30) at the shop's default face
  positions scaled by the eye distance, and nasolabial folds (1.2 mm deep, 3 mm wide, the
  cheek side bulging) drawn as an operator would, from beside the nose wing down past the
  mouth corner, bowed towards the cheek; a stroke with any sample on hair is left out
  (said in the output).

Each carved head is rendered (grey shaded geometry, no albedo: there is no colour cue,
so the skin-colour mask is inert on these images) frontally at 2, 4 and 6 px/mm on the
face with three lights (:func:`light`): ``flash`` (on the camera axis: flat, grooves show
only by their walls turning away), ``side`` (70 degrees from the side, horizontal, with a
weak fill from the camera as a reflector gives: without any fill the far half of the face
is black and nothing can be seen there) and ``key`` (an ordinary key light from the upper
left, no fill).  ``suggest_strokes`` runs on
the render with the operator's landmarks (the fixture's points projected, including one
point on the top of each brow, ``superciliare_r/l``), or with ``--outline mesh`` with what
the face mesh gives (the same named points, each brow's upper edge as five points).

Scoring per region, on line samples 0.5 px apart, tolerance max(3 px, 1 mm):

* recall: true samples with a suggestion within the tolerance;
* precision: suggested samples within the tolerance of a true line, over suggested samples
  not lying on a **native furrow** of the uncarved head (a groove the statue or the person
  already has: surface more than 0.25 mm below its 3 mm Gaussian-smoothed self, or 0.5 mm
  below its 6 mm smoothed self, dilated by the tolerance).  Those samples are neither right nor wrong, unless they lie on hair;
* **hair**: the head's hair from the geometry: high-frequency relief (RMS of the surface
  about its 3 mm smoothed self > 0.35 mm over 6 mm) outside the face mesh's face oval;
  Nefertiti's crown (smooth) counts as hair above the face oval's top arc.  Demosthenes'
  moustache and beard are not resolved by its low-resolution mesh (no relief to tell them
  from skin) and are not counted.  A suggestion with more than 20 % of its samples on
  hair counts as on hair.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.ndimage import binary_dilation
from scipy.spatial import cKDTree
from skimage.measure import points_in_poly

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wrinkleproc import carving, suggest
from wrinkleproc.camera import orbit_camera
from wrinkleproc.embree import intersector
from wrinkleproc.render import first_hits, render
from wrinkleproc.synthetic import default_strokes, densify

SHARED = ROOT.parent / "shared" / "data"
if not SHARED.exists():
    SHARED = Path("/work/shared/data")
FIXTURE = ROOT / "tests" / "fixtures" / "suggest" / "real_heads.json"
RESOLUTIONS = (2.0, 4.0, 6.0)
REGIONS = ("forehead", "periorbital", "nasolabial")

#: heads whose headdress starts at the face mesh's top arc (Nefertiti's crown: smooth, so
#: its relief does not mark it)
HEADDRESS_AT_FACE_TOP = {"nefertiti"}


def light(name: str, cam) -> dict:
    """render() light arguments for a light named ``flash``, ``side`` or ``key``."""
    to_cam = -cam.view_dir
    right, up = cam.R[0], -cam.R[1]
    if name == "flash":
        return {"key": to_cam, "raking": 0.0}
    if name == "side":
        a = math.radians(70)
        return {"key": to_cam * math.cos(a) - right * math.sin(a), "rake": to_cam, "raking": 0.5}
    if name == "key":
        return {"key": to_cam * 0.8 + up * 0.45 - right * 0.35, "raking": 0.0}
    raise ValueError(name)


LIGHTS = ("flash", "side", "key")


# --------------------------------------------------------------------------- heads


@dataclass
class Head:
    """A real head in mm with its face frame (origin between the outer eye corners, ex to
    the subject's left, ey up, ez out of the face), fixture points (mm) and per-vertex
    hair / native-furrow flags of the uncarved surface."""

    name: str
    mesh: trimesh.Trimesh
    landmarks: dict
    contours: dict
    origin: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    ez: np.ndarray
    eye_mm: float
    hair: np.ndarray = field(default=None)
    furrow: np.ndarray = field(default=None)
    what: str = ""

    def local(self, p: np.ndarray) -> np.ndarray:
        """(n, 3) mm -> (n, 2) face-frame (x to the subject's left, y up), mm."""
        d = np.asarray(p, float) - self.origin
        return np.column_stack([d @ self.ex, d @ self.ey])

    def on_surface(self, xy: np.ndarray) -> np.ndarray:
        """Face-frame (x, y) mm -> surface points: first front hit along -ez."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        o = self.origin + xy[:, :1] * self.ex + xy[:, 1:] * self.ey + 400.0 * self.ez
        face, pts, _ = first_hits(self.mesh, o, np.tile(-self.ez, (len(o), 1)))
        if (face < 0).any():
            raise ValueError(f"{self.name}: a stroke point missed the head")
        return pts


def _smoothed(v: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian-weighted mean of the vertices within 3 sigma (Euclidean), (n, 3)."""
    tree = cKDTree(v)
    out = np.empty_like(v)
    for s in range(0, len(v), 4096):
        q = v[s:s + 4096]
        d, idx = tree.query(q, k=96, distance_upper_bound=3 * sigma)
        ok = np.isfinite(d)
        w = np.where(ok, np.exp(-0.5 * (np.where(ok, d, 0) / sigma) ** 2), 0.0)
        out[s:s + 4096] = np.einsum("nk,nkj->nj", w, v[np.where(ok, idx, 0)]) / w.sum(1, keepdims=True)
    return out


def _inside(poly2d: np.ndarray, pts2d: np.ndarray) -> np.ndarray:
    return points_in_poly(pts2d, poly2d)


def load_head(name: str, spec: dict) -> Head:
    mesh = trimesh.load(str(SHARED / spec["mesh"]), force="mesh", process=False)
    mesh.merge_vertices()
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices) * spec["mm_per_unit"], mesh.faces, process=False)
    s = spec["mm_per_unit"]
    lm = {n: np.asarray(p, float) * s for n, p in spec["landmarks"].items()}
    cont = {k: np.asarray(spec[k], float) * s for k in ("brow_r", "brow_l", "brow_lower_r", "brow_lower_l",
                                                        "face_top", "face_oval")}
    ex = lm["exocanthion_l"] - lm["exocanthion_r"]
    eye = float(np.linalg.norm(ex))
    ex /= eye
    eyes = 0.5 * (lm["exocanthion_l"] + lm["exocanthion_r"])
    up = eyes - 0.5 * (lm["cheilion_l"] + lm["cheilion_r"])
    ey = up - (up @ ex) * ex
    ey /= np.linalg.norm(ey)
    ez = np.cross(ex, ey)
    if ez @ np.asarray(spec["forward"], float) < 0:
        raise ValueError(f"{name}: face frame handedness")
    head = Head(name, mesh, lm, cont, eyes, ex, ey, ez, eye, what=spec.get("what", ""))
    v = np.asarray(mesh.vertices)
    n = mesh.vertex_normals
    hgt = np.einsum("ij,ij->i", v - _smoothed(v, 3.0), n)  # < 0: below the smoothed surface
    broad = np.einsum("ij,ij->i", v - _smoothed(v, 6.0), n)  # broad folds (a nasolabial fold)
    head.furrow = (hgt < -0.25) | (broad < -0.5)
    rms = np.sqrt(np.maximum(_smoothed(np.column_stack([hgt ** 2] * 3), 6.0)[:, 0], 0))
    xy = head.local(v)
    inside_oval = _inside(head.local(cont["face_oval"]), xy) & ((v - eyes) @ ez > -0.6 * eye)
    hair = (rms > 0.35) & ~inside_oval
    if name in HEADDRESS_AT_FACE_TOP:
        top = head.local(cont["face_top"])
        y_top = np.interp(xy[:, 0], top[:, 0], top[:, 1], left=top[0, 1], right=top[-1, 1])
        hair |= xy[:, 1] > y_top
    head.hair = hair
    return head


def head_strokes(head: Head) -> tuple[list[dict], list[str]]:
    """Known strokes on this head's skin: (wrinkle dicts with points3d (mm), notes)."""
    notes = []
    tree = cKDTree(head.mesh.vertices)

    def hair_frac(p3):
        return float(head.hair[tree.query(p3)[1]].mean())

    brow = np.vstack([head.local(head.contours["brow_r"]), head.local(head.contours["brow_l"])])
    y0 = float(brow[:, 1].max()) + 6.0
    y1 = y0 + 44.0
    if head.name in HEADDRESS_AT_FACE_TOP:
        top = head.local(head.contours["face_top"])
        y1 = min(y1, float(top[np.abs(top[:, 0]) < 25, 1].min()) - 4.0)
    # below the hair: the lowest hair vertex in the middle of the forehead
    xy = head.local(head.mesh.vertices)
    mid = head.hair & (np.abs(xy[:, 0]) < 0.3 * head.eye_mm) & (xy[:, 1] > y0) & \
        ((head.mesh.vertices - head.origin) @ head.ez > -0.3 * head.eye_mm)
    if mid.any():
        y1 = min(y1, float(xy[mid, 1].min()) - 5.0)
    n_lines = 3 if y1 - y0 >= 24 else 2 if y1 - y0 >= 10 else 1
    ys = [0.5 * (y0 + y1)] if n_lines == 1 else np.linspace(y0, y1, n_lines)
    params = [(1.0, 2.5, 10, 80), (0.8, 2.2, 25, 75), (0.7, 2.0, 20, 90)]
    out = []
    for i, y in enumerate(ys):
        half = 0.40 * head.eye_mm - 3.0 * i
        for _ in range(12):
            x = np.linspace(-half, half, 9)
            xy = np.column_stack([x, y + 2.0 * (1 - (x / half) ** 2)])
            p3 = head.on_surface(densify(xy, 0.5))
            if hair_frac(p3) == 0.0:
                break
            half *= 0.88
        else:
            notes.append(f"forehead-{i + 1}: no hair-free line at {y:.0f} mm")
            continue
        d, w, A, B = params[i]
        out.append({"id": f"forehead-{i + 1}", "points3d": p3, "depth_mm": d, "width_mm": w, "A": A, "B": B,
                    "alpha": 0.5, "bulge": "both", "profile": "paper"})
    s = head.eye_mm / 92.0
    for spec in default_strokes():
        if not spec.id.startswith("crowsfeet"):
            continue
        xy = np.asarray(spec.xy, float) * s
        xy[:, 1] -= 0.5 * s  # default strokes: eyes at y = 0.5
        p3 = head.on_surface(densify(xy, 0.5))
        if hair_frac(p3) > 0:
            notes.append(f"{spec.id}: left out ({hair_frac(p3):.0%} on hair)")
            continue
        out.append({"id": spec.id, "points3d": p3, **{**spec.params, "depth_mm": 0.5, "width_mm": 1.5, "A": 0,
                                                      "B": 30}})
    for side, sgn in (("r", -1.0), ("l", 1.0)):
        # as an operator draws it: from beside the nose wing down past the mouth corner,
        # bowed towards the cheek
        al = head.local(head.landmarks[f"alare_{side}"][None])[0]
        ch = head.local(head.landmarks[f"cheilion_{side}"][None])[0]
        a = al + [sgn * 4.0 * s, 1.0 * s]
        b = ch + [sgn * 5.0 * s, -6.0 * s]
        t = np.linspace(0, 1, 9)[:, None]
        d = b - a
        n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        n *= np.sign(n[0] * sgn)
        xy = a + t * d + (4.0 * s * 4 * t * (1 - t)) * n
        p3 = head.on_surface(densify(xy, 0.5))
        if hair_frac(p3) > 0:
            notes.append(f"nasolabial-{side}: left out ({hair_frac(p3):.0%} on hair)")
            continue
        out.append({"id": f"nasolabial-{side}", "points3d": p3, "depth_mm": 1.2, "width_mm": 3.0, "alpha": 0.4,
                    "A": 10, "B": 70, "profile": "paper", "bulge": "right" if side == "r" else "left"})
    return out, notes


def carve_head(head: Head, strokes: list[dict], k: float, cache: Path | None = None) -> trimesh.Trimesh:
    """The head carved with ``strokes``; ``cache``: a folder keeping carved meshes between runs
    (keyed by the strokes, k and the vertex count)."""
    wr = [{**s, "points3d": np.round(np.asarray(s["points3d"]), 6).tolist()} for s in strokes]
    key = hashlib.sha256(json.dumps([wr, k, len(head.mesh.vertices)]).encode()).hexdigest()[:16]
    f = cache / f"{head.name}-{key}.npz" if cache else None
    if f is not None and f.exists():
        z = np.load(f)
        return trimesh.Trimesh(z["v"], z["f"], process=False)
    wrinkles = carving.load_strokes3d({"units": "mm", "wrinkles": wr}, {})
    carved, _ = carving.carve_mesh(head.mesh, wrinkles, k=k)
    if f is not None:
        f.parent.mkdir(parents=True, exist_ok=True)
        np.savez(f, v=carved.vertices, f=carved.faces)
    return carved


# --------------------------------------------------------------------------- cases


@dataclass
class Case:
    name: str
    image: np.ndarray
    landmarks: dict
    truth: dict
    hair: np.ndarray       # (h, w) bool
    neutral: np.ndarray    # (h, w) bool, native furrows (dilated)
    px_per_mm: float
    eye_distance_mm: float
    outline: object = None  # the face mesh's outline (FaceOutline) of this render


def _region(stroke_id: str) -> str:
    return {"forehead": "forehead", "crowsfeet": "periorbital", "nasolabial": "nasolabial"}[stroke_id.split("-")[0]]


def _visible(rmi, mesh, cam, p3, tol):
    o, d = cam.rays(cam.project(p3))
    face, hit, _ = first_hits(mesh, o, d, rmi)
    return (face >= 0) & (np.linalg.norm(hit - p3, axis=1) < tol)


def operator_landmarks(head: Head) -> dict:
    """What an operator places: the 15 named points and the top of each brow."""
    pts = dict(head.landmarks)
    for side in ("r", "l"):
        b = head.contours[f"brow_{side}"]
        pts[f"superciliare_{side}"] = b[int(np.argmax(head.local(b)[:, 1]))]
    return pts


def make_case(head: Head, carved: trimesh.Trimesh, strokes: list[dict], px_per_mm: float, light_name: str,
              *, yaw: float = 0.0, pitch: float = 3.0) -> Case:
    e = head.eye_mm
    eye_px = px_per_mm * e
    dist = 700.0
    width, height = int(round(2.1 * eye_px)), int(round(2.6 * eye_px))
    target = head.origin - 0.15 * e * head.ey
    cam = orbit_camera(target, dist, yaw, pitch, front=head.ez, up=head.ey, focal_px=eye_px * dist / e,
                       width=width, height=height)
    rmi = intersector(carved)
    ren = render(carved, cam, rmi=rmi, **light(light_name, cam))
    lm3 = operator_landmarks(head)
    names = list(lm3)
    P = np.array([lm3[n] for n in names])
    lm = {n: xy.tolist() for n, xy in zip(names, cam.project(P))}  # frontal: the operator sees them all
    rmi0 = intersector(head.mesh)
    truth = {}
    for s in strokes:
        p3 = np.asarray(s["points3d"])
        v = _visible(rmi0, head.mesh, cam, p3, tol=0.5)
        if v.mean() < 0.9:
            continue
        truth[s["id"]] = {"points2d": cam.project(p3[v]), "region": _region(s["id"]),
                          **{k: s[k] for k in ("A", "B", "depth_mm", "width_mm")}}
    hit = ren.face >= 0
    d, idx = cKDTree(head.mesh.vertices).query(ren.points[hit], k=4)
    w = 1.0 / np.maximum(d, 1e-6)
    w /= w.sum(1, keepdims=True)
    hair = np.zeros(ren.face.shape, bool)
    hair[hit] = (w * head.hair[idx]).sum(1) > 0.5
    furrow = np.zeros(ren.face.shape, bool)
    furrow[hit] = (w * head.furrow[idx]).sum(1) > 0.5
    tol = tolerance(px_per_mm)
    neutral = binary_dilation(furrow, iterations=int(math.ceil(tol)))
    name = f"{head.name}-{light_name}-{px_per_mm:g}"
    # what the face mesh gives on this render: the named points, each brow's upper edge
    # (5 points) and the face oval's top arc (fixture points found by the face mesh)
    mesh_outline = suggest.FaceOutline({n: np.asarray(v, float) for n, v in lm.items() if not n.startswith("superc")},
                                       {s: cam.project(head.contours[f"brow_{s}"]) for s in ("r", "l")}, None,
                                       cam.project(head.contours["face_top"]), "face mesh")
    return Case(name, ren.image, lm, truth, hair, neutral, px_per_mm, e, mesh_outline)


def tolerance(px_per_mm: float) -> float:
    return max(3.0, 1.0 * px_per_mm)


# --------------------------------------------------------------------------- scoring


def _dense(points) -> np.ndarray:
    points = np.asarray(points, float)
    return densify(points, 0.5) if len(points) >= 2 else points


def _on(mask: np.ndarray, pts: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    xi = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
    yi = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
    return mask[yi, xi]


def score(case: Case, wrinkles: list[dict]) -> dict:
    """Per region: precision, recall, suggestions on hair (see the module doc)."""
    tol = tolerance(case.px_per_mm)
    truth = {k: _dense(v["points2d"]) for k, v in case.truth.items()}
    all_t = cKDTree(np.vstack(list(truth.values()))) if truth else None
    out = {}
    for region in REGIONS:
        t_ids = [k for k, v in case.truth.items() if v["region"] == region]
        sug = [(w, _dense(w["points"])) for w in wrinkles if w["region"] == region]
        on_hair = sum(1 for _, d in sug if _on(case.hair, d).mean() > 0.2)
        good = counted = 0
        for _, d in sug:
            near = np.isfinite(all_t.query(d, distance_upper_bound=tol)[0]) if all_t else np.zeros(len(d), bool)
            hair = _on(case.hair, d)
            neutral = _on(case.neutral, d) & ~hair & ~near
            good += int(near.sum())
            counted += int((~neutral).sum())
        prec = good / counted if counted else float("nan")
        hits = total = 0
        if sug:
            st = cKDTree(np.vstack([d for _, d in sug]))
        for tid in t_ids:
            total += len(truth[tid])
            if sug:
                hits += int(np.isfinite(st.query(truth[tid], distance_upper_bound=tol)[0]).sum())
        out[region] = {"precision": prec, "recall": hits / total if total else float("nan"), "n_true": len(t_ids),
                       "n_suggested": len(sug), "on_hair": on_hair}
    return out


# --------------------------------------------------------------------------- main


def _fmt(x: float) -> str:
    return "  -  " if not np.isfinite(x) else f"{x:5.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="hrtf and demosthenes, key light, 4 px/mm only")
    ap.add_argument("--heads", default=None, help="comma-separated head names (default: all)")
    ap.add_argument("--lights", default=None, help="comma-separated lights (flash, side, key)")
    ap.add_argument("--res", default=None, help="comma-separated px/mm (default 2,4,6)")
    ap.add_argument("--k", type=float, default=3.0, help="carving refinement (W/k edges)")
    ap.add_argument("--save", default=None, help="write each case's render and overlay PNG here")
    ap.add_argument("--cache", default=None, help="keep carved heads in this folder between runs")
    ap.add_argument("--outline", choices=("operator", "mesh"), default="operator",
                    help="regions from the operator's points (with one point on each brow) or the face mesh's "
                         "points and brow contours")
    args = ap.parse_args(argv)
    if not FIXTURE.exists() or not (SHARED / "meshes").exists():
        print("skipped: ../shared/data or the head fixture not found")
        return 0
    spec = json.loads(FIXTURE.read_text())["heads"]
    heads = args.heads.split(",") if args.heads else list(spec)
    lights = args.lights.split(",") if args.lights else list(LIGHTS)
    res = [float(r) for r in args.res.split(",")] if args.res else list(RESOLUTIONS)
    if args.quick:
        heads, lights, res = [h for h in ("hrtf", "demosthenes") if h in spec], ["key"], [4.0]
    rows = []
    for hname in heads:
        t0 = time.perf_counter()
        head = load_head(hname, spec[hname])
        strokes, notes = head_strokes(head)
        carved = carve_head(head, strokes, args.k, Path(args.cache) if args.cache else None)
        print(f"{hname}: {len(strokes)} strokes ({', '.join(s['id'] for s in strokes)}) carved in "
              f"{time.perf_counter() - t0:.0f} s" + "".join(f"; {n}" for n in notes), flush=True)
        for ppm in res:
            for li in lights:
                case = make_case(head, carved, strokes, ppm, li)
                pts = case.landmarks if args.outline == "operator" else case.outline
                r = suggest.suggest_strokes(case.image, pts, eye_distance_mm=case.eye_distance_mm)
                sc = score(case, r.wrinkles)
                rows.append((hname, li, ppm, sc, r.seconds))
                print(f"  {case.name}: " + ", ".join(f"{k} {m['precision']:.2f}/{m['recall']:.2f}/{m['on_hair']}"
                                                     for k, m in sc.items()), flush=True)
                if args.save:
                    out = Path(args.save)
                    out.mkdir(parents=True, exist_ok=True)
                    img = case.image.copy()
                    img[case.hair] = (0.6 * img[case.hair] + [90, 40, 40]).astype(np.uint8)
                    truth = {"wrinkles": [{"id": k, "points": v["points2d"].tolist()} for k, v in case.truth.items()]}
                    suggest.suggestions_png(img, r.strokes_json(), out / f"{case.name}.png", regions=r.regions,
                                            existing=truth)
    hdr = (f"{'head':<12} {'light':<6} {'px/mm':>5} | " + " | ".join(f"{r[:10]:<10} P     R   n/h" for r in REGIONS))
    print(hdr)
    print("-" * len(hdr))
    for hname, li, ppm, sc, secs in rows:
        cells = []
        for region in REGIONS:
            m = sc.get(region)
            cells.append(f"{'':<10} {_fmt(m['precision'])} {_fmt(m['recall'])} {m['n_suggested']:2d}/{m['on_hair']}"
                         if m else f"{'':<10} {'':>17}")
        print(f"{hname:<12} {li:<6} {ppm:5g} | " + " | ".join(cells) + f"   {secs:.1f} s")
    print("-" * len(hdr))
    print("median over cases, per light and resolution (P / R; forehead, crow's feet, nasolabial):")
    groups = [("all", lambda r: True)] + [(f"light {li}", lambda r, li=li: r[1] == li) for li in lights] + \
             [(f"{ppm:g} px/mm", lambda r, ppm=ppm: r[2] == ppm) for ppm in res]
    for label, sel in groups:
        sub = [r for r in rows if sel(r)]
        cells = []
        for region in REGIONS:
            p = [r[3][region]["precision"] for r in sub if region in r[3] and r[3][region]["n_true"]]
            rc = [r[3][region]["recall"] for r in sub if region in r[3] and r[3][region]["n_true"]]
            p = float(np.nanmedian(p)) if p and np.isfinite(p).any() else float("nan")
            rc = float(np.nanmedian(rc)) if rc and np.isfinite(rc).any() else float("nan")
            cells.append(f"{region[:10]:<10} {_fmt(p)} {_fmt(rc)}")
        print(f"  {label:<14} " + " | ".join(cells))
    hair = sum(r[3][reg]["on_hair"] for r in rows for reg in REGIONS if reg in r[3])
    print(f"suggestions on hair: {hair} in {len(rows)} cases")
    print(f"suggest time per photo: median {np.median([r[4] for r in rows]):.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
