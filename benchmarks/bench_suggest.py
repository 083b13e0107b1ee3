#!/usr/bin/env python3
"""Benchmark of ``wrinkleproc suggest`` on renders of heads with known carved wrinkles.

    python benchmarks/bench_suggest.py [--quick] [--k 2] [--save DIR]

For each case: known wrinkles (the shop's default forehead lines, crow's feet and
nasolabial folds, mapped into the head's face frame, with per-case depths, widths, A
and B) are projected onto the head, carved with :mod:`wrinkleproc.carving`, and the head
is rendered with a raking light from a known camera.  The true 2D lines are the carved
centre lines projected by that camera (visible samples only).  ``suggest_strokes`` runs
on the render with the projected landmarks.  Reported per region:

* precision: fraction of suggested line samples (0.5 px apart) within 3 px of a true line;
* recall: fraction of true line samples within 3 px of a suggested line;
* |A| and |B| errors (percent of L) of the suggestion covering most of each true line,
  and the median ratio true/estimated of width and depth (calibration of
  ``suggest.width_per_sigma`` and ``suggest.depth_gain``).

Heads: the synthetic head (our own) and ``hrtf_head.ply`` from ../shared/data/meshes
(real scan, mm, faces +x, up +z; hand-placed landmarks in
tests/fixtures/alignment/hrtf_head_landmarks.json).  Skipped when the data is absent.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from wrinkleproc import suggest  # noqa: E402
from wrinkleproc.camera import orbit_camera  # noqa: E402
from wrinkleproc.render import first_hits, render  # noqa: E402
from wrinkleproc.synthetic import LANDMARKS_XY, default_strokes, densify, head_mesh  # noqa: E402

SHARED = ROOT.parent / "shared" / "data" / "meshes"
if not SHARED.exists():
    SHARED = Path("/work/shared/data/meshes")
HRTF_LANDMARKS = ROOT / "tests" / "fixtures" / "alignment" / "hrtf_head_landmarks.json"
TOL_PX = 3.0


@dataclass
class Case:
    """A rendered benchmark case: image (h, w, 3) uint8, landmarks photo px, truth lines
    (id -> dict(points2d (k, 2), region, A, B, depth_mm, width_mm)), camera."""

    name: str
    image: np.ndarray
    landmarks: dict
    truth: dict
    eye_distance_mm: float
    camera: object
    seconds_carve: float = 0.0


def region_of(stroke_id: str) -> str:
    return {"forehead": "forehead", "crowsfeet": "periorbital", "nasolabial": "nasolabial"}[stroke_id.split("-")[0]]


class FaceFrame:
    """Maps the synthetic face coordinates (x = subject's left, y = up, mm; eyes at y = 0.5)
    onto a head: origin between the outer eye corners, scaled by the eye distance / 92."""

    def __init__(self, exo_r, exo_l, up, forward):
        exo_r, exo_l = np.asarray(exo_r, float), np.asarray(exo_l, float)
        ex = exo_l - exo_r
        self.eye = float(np.linalg.norm(ex))
        ex /= self.eye
        fwd = np.asarray(forward, float)
        ey = np.asarray(up, float) - (np.asarray(up, float) @ ex) * ex
        ey /= np.linalg.norm(ey)
        ez = np.cross(ex, ey)
        if ez @ fwd < 0:
            raise ValueError("frame handedness: subject's left x up must point forward")
        self.ex, self.ey, self.ez = ex, ey, ez
        self.s = self.eye / 92.0
        self.origin = 0.5 * (exo_r + exo_l) - 0.5 * self.s * ey

    def on_surface(self, mesh, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        p = self.origin + self.s * (xy[:, :1] * self.ex + xy[:, 1:] * self.ey) + 300.0 * self.ez
        face, pts, _ = first_hits(mesh, p, np.tile(-self.ez, (len(p), 1)))
        if (face < 0).any():
            raise ValueError("a wrinkle point missed the head")
        return pts


def _visible(mesh, cam, pts3d, tol=0.3):
    o, d = cam.rays(cam.project(pts3d))
    face, hit, _ = first_hits(mesh, o, d)
    return (face >= 0) & (np.linalg.norm(hit - pts3d, axis=1) < tol)


def build_case(name: str, mesh, frame: FaceFrame, landmarks3d: dict, params: dict | None = None, *,
               only: tuple[str, ...] | None = None, yaw: float = 0.0, pitch: float = 3.0, k: float = 2.0,
               width: int = 900, height: int = 1200, eye_px: float = 330.0) -> Case:
    """Carve the default strokes (``params``: id prefix -> parameter overrides; ``only``:
    id prefixes to keep) into ``mesh`` (mm), render with a raking light and return the case."""
    from wrinkleproc import carving

    specs = [s for s in default_strokes() if not only or s.id.split("-")[0] in only]
    wr = []
    for s in specs:
        p = dict(s.params)
        for pref, over in (params or {}).items():
            if s.id.startswith(pref):
                p.update(over)
        p["width_mm"] = p.get("width_mm", 1.2) * 1.0
        p3 = frame.on_surface(mesh, densify(np.array(s.xy), 0.5))
        wr.append({"id": s.id, "points3d": p3.tolist(), **p})
    t0 = time.perf_counter()
    wrinkles = carving.load_strokes3d({"units": "mm", "wrinkles": wr}, {})
    carved, _ = carving.carve_mesh(mesh, wrinkles, k=k)
    t_carve = time.perf_counter() - t0
    dist = 700.0
    focal = eye_px * dist / frame.eye
    target = frame.origin - 28.0 * frame.s * frame.ey
    cam = orbit_camera(target, dist, yaw, pitch, front=frame.ez, up=frame.ey, focal_px=focal, width=width,
                       height=height)
    img = render(carved, cam, raking=0.6, supersample=1).image
    names = list(landmarks3d)
    P = np.array([landmarks3d[n] for n in names], float)
    lm_vis = _visible(carved, cam, P, tol=1.0)
    lm = {n: xy.tolist() for n, xy, v in zip(names, cam.project(P), lm_vis) if v}
    truth = {}
    for w in wr:
        p3 = np.asarray(w["points3d"])
        vis = _visible(mesh, cam, p3, tol=0.5)  # centre line on the uncarved surface
        if vis.mean() < 0.9:
            continue
        truth[w["id"]] = {"points2d": cam.project(p3[vis]), "region": region_of(w["id"]),
                          **{key: w[key] for key in ("A", "B", "depth_mm", "width_mm")}}
    return Case(name, img, lm, truth, frame.eye, cam, t_carve)


def synthetic_case(**kw) -> Case:
    from wrinkleproc.synthetic import surface_points

    mesh = head_mesh()
    lm = dict(zip(LANDMARKS_XY, surface_points(mesh, np.array(list(LANDMARKS_XY.values())))))
    frame = FaceFrame(lm["exocanthion_r"], lm["exocanthion_l"], up=(0, 1, 0), forward=(0, 0, 1))
    return build_case(kw.pop("name", "synthetic"), mesh, frame, lm, **kw)


def hrtf_case(**kw) -> Case | None:
    import trimesh

    path = SHARED / "hrtf_head.ply"
    if not path.exists() or not HRTF_LANDMARKS.exists():
        return None
    mesh = trimesh.load(str(path), force="mesh", process=False)
    mesh.merge_vertices()
    lm = {n: np.asarray(v, float) for n, v in json.loads(HRTF_LANDMARKS.read_text())["scan"].items()}
    frame = FaceFrame(lm["exocanthion_r"], lm["exocanthion_l"], up=(0, 0, 1), forward=(1, 0, 0))
    return build_case(kw.pop("name", "hrtf"), mesh, frame, lm, **kw)


# --------------------------------------------------------------------------- scoring


def _dense(points: np.ndarray, step: float = 0.5) -> np.ndarray:
    points = np.asarray(points, float)
    return densify(points, step) if len(points) >= 2 else points


def score(case: Case, wrinkles: list[dict], tol: float = TOL_PX) -> dict:
    """Per region: precision, recall, A/B errors and width/depth ratios (see module doc)."""
    from scipy.spatial import cKDTree

    truth_d = {k: _dense(v["points2d"]) for k, v in case.truth.items()}
    all_truth = np.vstack(list(truth_d.values()))
    tt = cKDTree(all_truth)
    sug_d = [(w, _dense(np.asarray(w["points"], float))) for w in wrinkles]
    out = {}
    for region in ("forehead", "periorbital", "nasolabial"):
        t_ids = [k for k, v in case.truth.items() if v["region"] == region]
        s_reg = [(w, d) for w, d in sug_d if w["region"] == region]
        if not t_ids:
            continue
        if s_reg:
            s_all = np.vstack([d for _, d in s_reg])
            near = tt.query(s_all, distance_upper_bound=tol)[0]
            prec = float(np.isfinite(near).mean())
            st = cKDTree(s_all)
        else:
            prec, st = float("nan"), None
        hits, total = 0, 0
        dA, dB, rw, rd = [], [], [], []
        for tid in t_ids:
            td = truth_d[tid]
            total += len(td)
            if st is None:
                continue
            hits += int(np.isfinite(st.query(td, distance_upper_bound=tol)[0]).sum())
            # the suggestion covering most of this line
            best, cover = None, 0
            for w, d in s_reg:
                c = int(np.isfinite(cKDTree(d).query(td, distance_upper_bound=tol)[0]).sum())
                if c > cover:
                    best, cover = w, c
            if best is not None and cover >= 0.5 * len(td):
                t = case.truth[tid]
                dA.append(abs(best["A"] - t["A"]))
                dB.append(abs(best["B"] - t["B"]))
                rw.append(t["width_mm"] / best["width_mm"])
                rd.append(t["depth_mm"] / best["depth_mm"])
        out[region] = {"precision": prec, "recall": hits / max(total, 1), "n_true": len(t_ids),
                       "n_suggested": len(s_reg), "n_matched": len(dA),
                       "A_err": float(np.median(dA)) if dA else float("nan"),
                       "B_err": float(np.median(dB)) if dB else float("nan"),
                       "width_ratio": float(np.median(rw)) if rw else float("nan"),
                       "depth_ratio": float(np.median(rd)) if rd else float("nan")}
    return out


CASES = [
    # name, builder, kwargs
    ("synthetic-frontal", synthetic_case, {}),
    ("synthetic-yaw15", synthetic_case, {"yaw": 15.0}),
    ("synthetic-deep", synthetic_case, {"params": {
        "forehead-1": {"depth_mm": 0.8, "width_mm": 2.0, "A": 5, "B": 60},
        "forehead-2": {"depth_mm": 0.25, "width_mm": 0.9, "A": 40, "B": 95},
        "forehead-3": {"depth_mm": 0.6, "width_mm": 1.6, "A": 0, "B": 50}}}),
    ("hrtf-frontal", hrtf_case, {"params": {
        "forehead-1": {"A": 10, "B": 60}, "forehead-2": {"A": 35, "B": 90}, "forehead-3": {"A": 20, "B": 80}}}),
    ("hrtf-yaw-10", hrtf_case, {"yaw": -10.0}),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="first and fourth case only")
    ap.add_argument("--k", type=float, default=2.0, help="carving refinement (W/k edges), 2 is enough for renders")
    ap.add_argument("--save", default=None, help="write each case's render and overlay PNG here")
    args = ap.parse_args(argv)
    cases = [CASES[0], CASES[3]] if args.quick else CASES
    rows = []
    per_photo = []  # (case, suggest seconds): one entry per photo, whatever its number of regions
    for name, builder, kw in cases:
        case = builder(name=name, k=args.k, **kw)
        if case is None:
            print(f"{name}: skipped (../shared/data not found)")
            continue
        res = suggest.suggest_strokes(case.image, case.landmarks, eye_distance_mm=case.eye_distance_mm)
        sc = score(case, res.wrinkles)
        per_photo.append((name, res.seconds))
        if args.save:
            from wrinkleproc.render import save_png

            out = Path(args.save)
            out.mkdir(parents=True, exist_ok=True)
            save_png(out / f"{name}.png", case.image)
            truth = {"wrinkles": [{"id": k, "points": v["points2d"].tolist()} for k, v in case.truth.items()]}
            suggest.suggestions_png(case.image, res.strokes_json(), out / f"{name}-suggest.png",
                                    regions=res.regions, existing=truth)
        for region, m in sc.items():
            rows.append((name, region, m, res.seconds, case.seconds_carve))
    hdr = (f"{'case':<18} {'region':<12} {'prec':>5} {'rec':>5} {'true':>4} {'sugg':>4} {'match':>5} "
           f"{'|dA|':>5} {'|dB|':>5} {'w t/e':>6} {'d t/e':>6} {'s':>5} {'carve':>6}")
    print(hdr)
    print("-" * len(hdr))
    for name, region, m, secs, tc in rows:
        print(f"{name:<18} {region:<12} {m['precision']:5.2f} {m['recall']:5.2f} {m['n_true']:4d} "
              f"{m['n_suggested']:4d} {m['n_matched']:5d} {m['A_err']:5.1f} {m['B_err']:5.1f} "
              f"{m['width_ratio']:6.2f} {m['depth_ratio']:6.2f} {secs:5.2f} {tc:6.1f}")
    print("-" * len(hdr))
    for region in ("forehead", "periorbital", "nasolabial"):
        ms = [m for _, r, m, _, _ in rows if r == region]
        if not ms:
            continue
        med = lambda key: float(np.nanmedian([m[key] for m in ms]))  # noqa: E731
        print(f"{'median':<18} {region:<12} {med('precision'):5.2f} {med('recall'):5.2f} {'':>4} {'':>4} {'':>5} "
              f"{med('A_err'):5.1f} {med('B_err'):5.1f} {med('width_ratio'):6.2f} {med('depth_ratio'):6.2f}")
    if per_photo:
        secs = [s for _, s in per_photo]
        print(f"suggest time per photo: median {np.median(secs):.2f} s over {len(secs)} photos "
              f"(min {min(secs):.2f}, max {max(secs):.2f}; 900x1200 renders)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
