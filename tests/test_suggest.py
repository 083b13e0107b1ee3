"""Tests of wrinkleproc.suggest: detection on renders of carved heads, A/B fitting, regions,
and the customer-folder contract (nothing written to strokes.json without --write)."""

from __future__ import annotations

import argparse
import hashlib
import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from wrinkleproc import suggest
from wrinkleproc.errors import ProblemList
from wrinkleproc.validate import CUSTOMER_ID, check_strokes

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "queue" / "alice-frontal"
ASTRONAUT = ROOT / "tests" / "fixtures" / "suggest" / "astronaut_landmarks.json"

# Floors set from benchmarks/bench_suggest.py (forehead, carved synthetic head, raking light:
# precision 1.00, recall 0.96 there); the margin absorbs the cheaper render used here.
FOREHEAD_RECALL_FLOOR = 0.85
FOREHEAD_PRECISION_FLOOR = 0.85


def _bench():
    spec = importlib.util.spec_from_file_location("bench_suggest", ROOT / "benchmarks" / "bench_suggest.py")
    mod = importlib.util.module_from_spec(spec)
    import sys

    sys.modules.setdefault("bench_suggest", mod)
    spec.loader.exec_module(mod)
    return mod


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _schema_ok(doc: dict, size=None) -> ProblemList:
    pl = ProblemList("t")
    check_strokes(pl, doc, size, {"depth_mm": 0.4, "width_mm": 1.2, "alpha": 0.5, "A": 20, "B": 80,
                                  "bulge": "both", "profile": "paper"}, {})
    return pl


# --------------------------------------------------------------------------- A and B


def method_daf(lp: np.ndarray, L: float, A: float, B: float) -> np.ndarray:
    """D(l')/d0 written from ../shared/docs/method.md §2 (corrected, Erratum 1), independently of
    wrinkleproc: arc length l' in [-L/2, L/2] from the midpoint, eta = -L/2 + A% L, xi = -L/2 + B% L,
    cos(pi (l' - eta) / (L + 2 eta)) before eta, 1 between, cos(pi (l' - xi) / (L - 2 xi)) after xi
    (each branch only where its interval is non-empty)."""
    eta, xi = -L / 2 + A / 100 * L, -L / 2 + B / 100 * L
    D = np.ones_like(lp, dtype=float)
    lo, hi = lp < eta, lp > xi
    D[lo] = np.cos(np.pi * (lp[lo] - eta) / (L + 2 * eta))
    D[hi] = np.cos(np.pi * (lp[hi] - xi) / (L - 2 * xi))
    return D


AB_CASES = [(20, 80), (0, 30), (30, 70), (0, 100), (50, 50), (70, 100), (0, 0), (100, 100), (10, 45)]


@pytest.mark.parametrize("A,B", AB_CASES)
def test_daf_profile_is_the_method_formula(A, B):
    """suggest.daf_profile(t) (t = normalised arc length from the first point) is method.md's D(l')/d0."""
    for L in (7.0, 40.0):
        lp = np.linspace(-L / 2, L / 2, 401)
        t = (lp + L / 2) / L
        np.testing.assert_allclose(suggest.daf_profile(t, A, B), method_daf(lp, L, A, B), atol=1e-12)


@pytest.mark.parametrize("A,B", [(20, 80), (0, 30), (30, 70), (0, 100), (50, 50), (70, 100), (10, 45)])
def test_fit_ab_recovers_daf_parameters(A, B):
    """Contrast profiles made with method.md's formula (not with the code under test) give back A and B."""
    rng = np.random.default_rng(A * 7 + B)
    L = 30.0
    lp = np.linspace(-L / 2, L / 2, 120)
    prof = 0.05 * method_daf(lp, L, A, B) + rng.normal(0, 0.002, lp.shape)
    a, b, rms = suggest.fit_ab(prof)
    assert abs(a - A) <= 5 and abs(b - B) <= 5, (a, b)
    assert 0 <= a <= b <= 100
    assert rms < 0.1  # the noise is 4 % of the depth: a right-shaped model fits to about that


def test_daf_profile_matches_method_limits():
    t = np.linspace(0, 1, 201)
    d = suggest.daf_profile(t, 20, 80)
    assert d[0] == pytest.approx(0, abs=1e-12) and d[-1] == pytest.approx(0, abs=1e-12)
    assert np.all(d[(t >= 0.2) & (t <= 0.8)] == 1)
    # method.md: A = B = 0 deepest at the start fading to 0 at the end; A = B = 100 the reverse; A = 0, B = 100 constant
    assert suggest.daf_profile(t, 0, 0)[0] == 1 and suggest.daf_profile(t, 0, 0)[-1] == pytest.approx(0, abs=1e-12)
    assert np.all(np.diff(suggest.daf_profile(t, 0, 0)) <= 1e-12)
    assert suggest.daf_profile(t, 100, 100)[-1] == 1 and suggest.daf_profile(t, 100, 100)[0] == pytest.approx(0, abs=1e-12)
    assert np.all(suggest.daf_profile(t, 0, 100) == 1)
    # Erratum 1: with the default B = 80 the depth reaches 0 at the end (the misprint stops at 92 %) and never
    # changes sign for B < 50
    assert np.all(suggest.daf_profile(t, 10, 30) >= -1e-12)


# --------------------------------------------------------------------------- regions and priors


LM = {"exocanthion_r": [300, 500], "exocanthion_l": [600, 500], "alare_r": [390, 640], "alare_l": [510, 640],
      "cheilion_r": [370, 720], "cheilion_l": [530, 720], "glabella": [450, 450]}


def test_regions_follow_landmarks():
    regs = {r.key: r for r in suggest.face_regions(LM)}
    assert set(regs) == {"forehead", "periorbital-r", "periorbital-l", "nasolabial-r", "nasolabial-l"}
    assert regs["forehead"].polygon[:, 1].max() < 450  # above the glabella and the eyes
    assert regs["periorbital-r"].polygon[:, 0].max() < 300 + 0.1 * 300  # lateral of the right eye corner
    assert regs["periorbital-l"].polygon[:, 0].min() > 600 - 0.1 * 300
    nl = regs["nasolabial-r"].polygon
    assert nl[:, 0].mean() < 390 and 600 < nl[:, 1].mean() < 740
    no_nose = {k: v for k, v in LM.items() if k != "alare_l"}
    assert "nasolabial-l" not in {r.key for r in suggest.face_regions(no_nose)}


def _line_image(lines, size=(900, 1000), width_px=4.0, contrast=0.12):
    """Grey skin-coloured image with dark Gaussian lines along the given polylines."""
    import cv2

    h, w = size[1], size[0]
    mask = np.zeros((h, w), np.float32)
    for pts in lines:
        cv2.polylines(mask, [np.round(np.asarray(pts) * 4).astype(np.int32)], False, 1.0, 4, cv2.LINE_AA, shift=2)
    mask = cv2.GaussianBlur(mask, (0, 0), width_px / 2.5)
    mask /= max(mask.max(), 1e-9)
    base = np.array([210, 175, 150], np.float32)
    img = base[None, None, :] * (1 - contrast * mask[..., None])
    rng = np.random.default_rng(0)
    img += rng.normal(0, 1.5, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_orientation_prior_keeps_horizontal_and_drops_vertical_forehead_lines():
    horiz = [[350, 330], [550, 330]]
    vert = [[450, 270], [450, 400]]
    img = _line_image([horiz, vert])
    res = suggest.suggest_strokes(img, LM, config={})
    fh = [w for w in res.wrinkles if w["region"] == "forehead"]
    assert fh, "the horizontal forehead line was not found"
    for w in fh:
        p = np.asarray(w["points"])
        dx, dy = np.ptp(p[:, 0]), np.ptp(p[:, 1])
        assert dx > 4 * dy, f"{w['id']} is not horizontal: {p[[0, -1]]}"
    best = max(fh, key=lambda w: len(w["points"]))
    p = np.asarray(best["points"])
    assert np.abs(p[:, 1] - 330).max() < 3.0
    assert p[0, 0] < p[-1, 0]  # forehead strokes run from the photo's left to right
    assert _schema_ok(res.strokes_json(), (900, 1000)).errors == []


def test_crows_feet_start_at_the_eye_corner():
    cf = [[290, 498], [270, 490], [250, 482]]  # right eye corner at (300, 500), radial outward and up
    img = _line_image([cf], width_px=3.0)
    res = suggest.suggest_strokes(img, LM, config={})
    po = [w for w in res.wrinkles if w["region"] == "periorbital"]
    assert po
    p = np.asarray(po[0]["points"])
    corner = np.array(LM["exocanthion_r"], float)
    assert np.linalg.norm(p[0] - corner) < np.linalg.norm(p[-1] - corner)


def test_crows_feet_meeting_at_the_eye_corner_are_two_lines():
    """Two crow's feet fanning out of the eye corner (one up, one down: a V whose apex is the
    corner) are one skeleton piece with a corner: each is found on its own, from the corner out."""
    corner = np.array(LM["exocanthion_r"], float)
    arms = []
    for ang in (25.0, -30.0):  # degrees above the eye line, lateral (the subject's right: photo left)
        d = np.array([-np.cos(np.radians(ang)), -np.sin(np.radians(ang))])
        arms.append(corner + 4.0 * d + np.linspace(0, 60, 7)[:, None] * d)
    img = _line_image([np.vstack([arms[0][::-1], corner, arms[1]])], width_px=4.0)
    res = suggest.suggest_strokes(img, LM, config={})
    po = [np.asarray(w["points"]) for w in res.wrinkles if w["region"] == "periorbital"]
    for arm in arms:
        near = [p for p in po if np.median(np.min(np.linalg.norm(p[:, None] - arm[None], axis=2), axis=1)) < 3.0]
        assert near, f"the crow's foot at {arm[-1]} was not found: {[p[[0, -1]] for p in po]}"
        p = max(near, key=len)
        assert np.linalg.norm(p[0] - corner) < np.linalg.norm(p[-1] - corner)  # from the corner out
        assert np.linalg.norm(p[-1] - p[0]) > 35  # most of the arm, not a fragment
    assert len(po) == 2, [p[[0, -1]] for p in po]


def test_split_corners_cuts_a_v_and_keeps_an_arc():
    from wrinkleproc.suggest.lines import split_corners

    t = np.arange(0.0, 60.0)
    v = np.vstack([np.column_stack([t, 0.5 * t])[::-1], np.column_stack([t, -0.5 * t])[1:]])  # apex at the origin
    pieces = split_corners(v, 6.0, 45.0)
    assert len(pieces) == 2 and all(np.linalg.norm(q[-1] - q[0]) > 50 for q in pieces)
    apex = [q for q in pieces if np.linalg.norm(q[0]) < 2 or np.linalg.norm(q[-1]) < 2]
    assert len(apex) == 2  # cut at the apex
    r = 300.0  # an arc of radius 50 mm at 6 px/mm turns 1.5 mm / 50 mm = 2 degrees per window: kept whole
    a = np.linspace(0, 0.6, int(0.6 * r))
    arc = r * np.column_stack([np.cos(a), np.sin(a)])
    assert len(split_corners(arc, 9.0, 45.0)) == 1


def test_a_cue_limit_of_none_is_off():
    from wrinkleproc.suggest.cues import reject

    cues = {"bend": 500.0, "clutter": 50.0, "coherence": 0.1, "periodic": 9, "colour": 0.9, "step": 1e6,
            "furrow": 0.0}
    off = {k: None for k in ("max_bend_deg_per_10mm", "max_clutter", "min_coherence", "max_parallel",
                             "max_colour_off", "max_step", "min_furrow")}
    assert reject(cues, off) is None
    assert reject(cues, {**off, "max_step": 2.0}) == "step"
    assert reject(cues, {**off, "max_clutter": 1.0}) == "clutter"  # coherence off: clutter alone decides
    assert reject(cues, {**off, "max_clutter": 1.0, "min_coherence": 0.05}) is None
    assert reject({**cues, "aspect": 6.0}, {**off, "min_aspect": 10.0}) == "aspect"  # a short broad dark line
    assert reject({**cues, "aspect": 25.0}, {**off, "min_aspect": 10.0}) is None


def _cand(points, conf, width_px=4.0, fate=""):
    from wrinkleproc.suggest.candidates import Candidate
    from wrinkleproc.suggest.lines import length, resample
    from wrinkleproc.suggest.params import Estimate

    p = resample(np.asarray(points, float), 1.0)
    est = Estimate(width_px / 2.25, width_px, width_px / 4, 0.5, 20, 80, 0.1, 0.05, conf)
    return Candidate(suggest.face_regions(LM)[0], p, p, length(p), 1.0, est, None, {}, 0, fate)


def test_converging_lines_are_not_duplicates_but_parallel_traces_are():
    from wrinkleproc.suggest.merge import merge_parallel, suppress_duplicates

    a = _cand([[0, 0], [60, 0]], 0.9)
    fan = _cand([[0, 2], [60, 30]], 0.5)       # from the same point at 27 degrees: within 2 widths near it only
    shoulder = _cand([[5, 6], [55, 6]], 0.5)   # parallel, 1.5 widths beside it
    assert len(suppress_duplicates([a, fan], 2.0, 20.0)) == 2
    assert len(suppress_duplicates([a, shoulder], 2.0, 20.0)) == 1
    wall = _cand([[-10, 2], [50, 2]], 0.6)     # the groove's other wall, reaching 10 px beyond its start
    merged = merge_parallel([a, wall, fan], widths=0.75, max_angle_deg=20.0)
    assert len(merged) == 2
    assert merged[0].centre[:, 0].min() < -5  # the stronger line took over the wall's reach


def test_a_fragment_beside_a_rejected_edge_goes_with_it():
    from wrinkleproc.suggest.merge import beside_rejected

    edge = _cand([[0, 0], [200, 0]], 0.9, fate="cue:clutter")   # a long headdress edge the cues rejected
    foot = _cand([[40, 8], [90, 9]], 0.5)                       # a short line at its foot
    wrinkle = _cand([[0, 40], [200, 40]], 0.8)                  # a forehead line further down
    weak_edge = _cand([[0, 40 + 6], [200, 46]], 0.3, fate="cue:clutter")  # a weaker rejected trace beside it
    kept, dropped = beside_rejected([foot, wrinkle], [edge, weak_edge], 3.0)
    assert [c.line is wrinkle.line for c in kept] == [True]
    assert [(d.line is foot.line, by.line is edge.line) for d, by in dropped] == [(True, True)]


def test_missing_eye_corner_is_an_error():
    with pytest.raises(ValueError):
        suggest.suggest_strokes(np.zeros((100, 100, 3), np.uint8), {"exocanthion_r": [10, 10]})


def test_face_mesh_brows_bound_the_forehead_and_operator_points_win():
    from wrinkleproc.suggest.face import MESH_BROWS, MESH_POINTS

    fm = np.full((468, 2), 450.0)
    for n, i in MESH_POINTS.items():
        fm[i] = LM.get(n, [450.0, 560.0])
    for side, x in (("r", np.linspace(290, 430, 5)), ("l", np.linspace(610, 470, 5))):
        fm[list(MESH_BROWS[side])] = np.column_stack([x, np.full(5, 400.0)])  # brows' upper edges at y = 400
    fm[MESH_POINTS["exocanthion_r"]] = [310, 505]  # the operator's corner must win over the mesh's
    ol = suggest.outline_from_points(LM, fm)
    assert np.allclose(ol.get("exocanthion_r"), LM["exocanthion_r"])
    low = {r.key: r for r in suggest.face_regions(ol)}["forehead"].polygon[:, 1].max()
    assert 390 < low < 400  # just above the mesh's brows, not at the proportions' 0.24 e (y = 428)
    with_top = suggest.outline_from_points({**LM, "superciliare_r": [400, 380], "superciliare_l": [500, 380]}, fm)
    assert {r.key: r for r in suggest.face_regions(with_top)}["forehead"].polygon[:, 1].max() < 380
    assert suggest.outline_from_points(LM, None).brows == {}


def test_bend_of_an_arc_is_its_curvature():
    from wrinkleproc.suggest.cues import bend

    ppm = 4.0
    for r_mm in (10.0, 40.0):
        t = np.linspace(0, 1.5, 400)
        p = ppm * r_mm * np.column_stack([np.cos(t), np.sin(t)])
        assert bend(p, ppm) == pytest.approx(10.0 * np.degrees(1.0 / r_mm), rel=0.05)
    assert bend(np.column_stack([np.arange(200.0), np.zeros(200)]), ppm) < 1e-6


def test_an_edge_is_not_a_furrow():
    """A headdress or hairline edge above the forehead (a step in brightness) gives a dark
    line at its foot; a cue drops it (its cross-profile is no furrow), the furrow below is kept."""
    img = _line_image([[[340, 360], [560, 360]]]).astype(float)
    img[:270] *= 0.75  # darker above y = 270
    res = suggest.suggest_strokes(np.clip(img, 0, 255).astype(np.uint8), LM, config={})
    fh = [np.asarray(w["points"]) for w in res.wrinkles if w["region"] == "forehead"]
    assert any(np.abs(p[:, 1] - 360).max() < 4 for p in fh)
    assert not any(np.abs(np.median(p[:, 1]) - 270) < 15 for p in fh), [np.median(p[:, 1]) for p in fh]
    edge = [c for c in res.candidates if c.region.name == "forehead" and abs(np.median(c.line[:, 1]) + res.offset[1]
                                                                            - 270) < 15]
    assert edge and all(c.fate in ("cue:step", "cue:furrow") for c in edge), [(c.fate, c.cues) for c in edge]


# --------------------------------------------------------------------------- renders of carved heads


@pytest.fixture(scope="module")
def forehead_render():
    bench = _bench()
    return bench, bench.synthetic_case(name="test", only=("forehead",), k=2.0, width=700, height=900,
                                       eye_px=300.0)


@pytest.mark.slow
def test_forehead_lines_found_on_carved_render(forehead_render):
    bench, case = forehead_render
    res = suggest.suggest_strokes(case.image, case.landmarks, eye_distance_mm=case.eye_distance_mm)
    sc = bench.score(case, res.wrinkles)["forehead"]
    assert sc["n_true"] == 3
    assert sc["recall"] >= FOREHEAD_RECALL_FLOOR, sc
    assert sc["precision"] >= FOREHEAD_PRECISION_FLOOR, sc
    # parameters of the matched lines are in the right range (true widths 1.0-1.4 mm)
    fh = [w for w in res.wrinkles if w["region"] == "forehead"]
    assert all(0.5 <= w["width_mm"] <= 2.5 for w in fh[:3])
    assert all(0.0 <= w["confidence"] <= 1.0 for w in res.wrinkles)
    assert all(w["source"] == "suggest" and CUSTOMER_ID.match(w["id"]) for w in res.wrinkles)


# --------------------------------------------------------------------------- customer folder

RETRACE_PX = 3.0  # merge_suggestions' overlap: over half of a stroke within this distance of another retraces it


def _retraced_fraction(points, other) -> float:
    """Fraction of the polyline ``points`` (sampled every 0.25 px) lying within RETRACE_PX of the polyline
    ``other`` (exact distance to its segments)."""
    p = np.asarray(points, float)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.r_[0, np.cumsum(seg)]
    q = np.column_stack([np.interp(np.arange(0, s[-1] + 1e-9, 0.25), s, p[:, j]) for j in range(2)])
    o = np.asarray(other, float)
    a, b = o[:-1], o[1:]
    ab = b - a
    tt = np.clip(np.einsum("qsj,sj->qs", q[:, None] - a[None], ab) / np.maximum((ab ** 2).sum(1), 1e-12), 0, 1)
    d = np.linalg.norm(q[:, None] - (a[None] + tt[..., None] * ab[None]), axis=2).min(axis=1)
    return float(np.mean(d <= RETRACE_PX))




def _args(folder, **kw):
    a = argparse.Namespace(dir=str(folder), write=False, out=None, png=None, min_confidence=None, json=False,
                           config=None)
    for k, v in kw.items():
        setattr(a, k, v)
    return a


@pytest.fixture
def customer(tmp_path):
    dst = tmp_path / "alice-frontal"
    shutil.copytree(SAMPLE, dst)
    return dst


def test_suggest_writes_only_the_suggestions_file(customer, capsys):
    before = {p.name: _sha(p) for p in customer.iterdir()}
    assert suggest.run(_args(customer)) == 0
    after = {p.name: _sha(p) for p in customer.iterdir() if p.is_file()}
    assert set(after) - set(before) == {suggest.SUGGESTED}
    assert {k: v for k, v in after.items() if k in before} == before  # strokes.json, READY untouched
    assert not (customer / ".backup").exists()
    doc = json.loads((customer / suggest.SUGGESTED).read_text())
    assert _schema_ok(doc).errors == []
    regions = {w["region"] for w in doc["wrinkles"]}
    assert "forehead" in regions
    assert all(w["source"] == "suggest" and 0 <= w["confidence"] <= 1 for w in doc["wrinkles"])
    assert "strokes.json unchanged" in capsys.readouterr().out


def test_write_merges_with_backup_and_validates(customer, tmp_path, capsys):
    strokes = json.loads((customer / "strokes.json").read_text())
    keep = [w for w in strokes["wrinkles"] if not w["id"].startswith("forehead")]
    (customer / "strokes.json").write_text(json.dumps({"wrinkles": keep}))
    old = (customer / "strokes.json").read_bytes()
    png = tmp_path / "overlay.png"
    assert suggest.run(_args(customer, write=True, png=str(png))) == 0
    backups = sorted((customer / ".backup").iterdir())
    sb = [b for b in backups if b.name.startswith("strokes.json.")]
    assert len(sb) == 1 and sb[0].read_bytes() == old
    assert any(b.name.startswith("READY.") for b in backups)
    assert not (customer / "READY").exists()  # withdrawn: the operator reviews and marks ready again
    merged = json.loads((customer / "strokes.json").read_text())
    assert _schema_ok(merged, (900, 1200)).errors == []
    ids = [w["id"] for w in merged["wrinkles"]]
    assert ids[:len(keep)] == [w["id"] for w in keep]  # existing strokes kept, first, unchanged
    added = [w for w in merged["wrinkles"] if w.get("source") == "suggest"]
    assert any(w["region"] == "forehead" for w in added)
    assert all(w["confidence"] >= suggest.suggest_config(None)["accept_confidence"] for w in added)
    # the strokes retracing existing ones (nasolabial, crow's feet drawn by the operator) were not duplicated:
    # measured here with exact point-to-segment distances, independently of merge_suggestions
    suggested = json.loads((customer / suggest.SUGGESTED).read_text())["wrinkles"]
    thr = suggest.suggest_config(None)["accept_confidence"]
    retracing = [w["id"] for w in suggested if w["confidence"] >= thr
                 and max(_retraced_fraction(w["points"], k["points"]) for k in keep) > 0.5]
    assert retracing, "no confident suggestion retraces a kept stroke: the sample no longer tests the de-duplication"
    for w in added:
        worst = max(_retraced_fraction(w["points"], k["points"]) for k in keep)
        assert worst <= 0.5, f"{w['id']} retraces a kept stroke ({worst:.0%} of it within {RETRACE_PX} px)"
    assert not set(retracing) & {w["id"] for w in added}
    out = capsys.readouterr().out
    assert all(f"not added: {i}: retraces a stroke already in strokes.json" in out for i in retracing), out
    from wrinkleproc.validate import check_folder

    assert check_folder(customer).valid
    from PIL import Image

    assert Image.open(png).size[0] >= 900


def test_write_refuses_broken_strokes_json_and_writes_nothing(customer):
    (customer / "strokes.json").write_text("{not json")
    old = (customer / "strokes.json").read_bytes()
    assert suggest.run(_args(customer, write=True)) == 2
    assert (customer / "strokes.json").read_bytes() == old
    assert (customer / "READY").exists()
    assert not (customer / ".backup").exists()


def test_merge_skips_retraced_and_low_confidence():
    existing = {"wrinkles": [{"id": "a", "points": [[0, 0], [100, 0]]}]}
    sug = {"wrinkles": [
        {"id": "s-forehead-1", "points": [[1, 1], [99, 1]], "confidence": 0.9, "source": "suggest"},
        {"id": "a", "points": [[0, 50], [100, 50]], "confidence": 0.9, "source": "suggest"},
        {"id": "s-forehead-3", "points": [[0, 90], [100, 90]], "confidence": 0.2, "source": "suggest"},
    ]}
    doc, added, skipped = suggest.merge_suggestions(existing, sug, 0.5)
    assert added == ["a.2"] and len(skipped) == 2
    assert [w["id"] for w in doc["wrinkles"]] == ["a", "a.2"]


def test_missing_landmarks_is_an_operator_error(customer, capsys):
    (customer / "landmarks.json").unlink()
    assert suggest.run(_args(customer)) == 2
    err = capsys.readouterr().err
    assert "landmarks.json" in err and "Fix:" in err
    assert not (customer / suggest.SUGGESTED).exists()


# --------------------------------------------------------------------------- a real portrait


def test_astronaut_portrait(tmp_path):
    from skimage.data import astronaut

    img = astronaut()
    lm = json.loads(ASTRONAUT.read_text())["photo"]
    res = suggest.suggest_strokes(img, lm)
    assert res.wrinkles
    assert _schema_ok(res.strokes_json(), (512, 512)).errors == []
    # her smile folds are plain to see: one nasolabial suggestion per side
    sides = {w["id"].split("-")[2] for w in res.wrinkles if w["region"] == "nasolabial"}
    assert sides == {"r", "l"}
    # the fringe is excluded by the skin mask: no forehead line inside the hair
    from skimage.color import rgb2lab

    L = rgb2lab(img)[..., 0]
    for w in [w for w in res.wrinkles if w["region"] == "forehead"]:
        p = np.round(np.asarray(w["points"])).astype(int)
        assert np.median(L[p[:, 1], p[:, 0]]) > 55, w["id"]
    assert any("small in the photo" in n for n in res.notes)
    out = suggest.suggestions_png(img, res.strokes_json(), tmp_path / "a.png", regions=res.regions)
    assert out.stat().st_size > 10_000


def test_suggestions_are_drawn_on_the_photo_as_displayed(tmp_path):
    """A phone stores a portrait sideways with EXIF Orientation 6; the landmarks and strokes are
    on the upright image a browser shows, so the drawing is too: upright, a stroke where its
    points say (it was drawn across the sideways image)."""
    from PIL import Image

    shown = np.zeros((200, 100, 3), np.uint8)  # upright: 100 wide, 200 tall; red top, blue bottom
    shown[:100] = (200, 30, 30)
    shown[100:] = (30, 30, 200)
    stored = Image.fromarray(shown).transpose(Image.Transpose.ROTATE_90)  # sideways, 200 x 100
    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees clockwise to display
    path = tmp_path / "photo.jpg"
    stored.save(path, quality=95, exif=exif.tobytes())
    doc = {"wrinkles": [{"id": "forehead-1", "points": [[20.0, 50.0], [80.0, 50.0]], "depth_mm": 0.3,
                         "width_mm": 1.0, "confidence": 0.9}]}
    out = np.asarray(Image.open(suggest.suggestions_png(path, doc, tmp_path / "s.png")).convert("RGB")).astype(int)
    assert out.shape[:2] == (1000, 500)  # upright, enlarged x5 for readable lines
    assert out[30, 470, 0] > 150 and out[970, 30, 2] > 150  # red at the top, blue at the bottom
    row = out[250]  # the stroke at y = 50 (x5), drawn from x = 20 to 80
    stroke = np.flatnonzero(np.abs(row - [200, 30, 30]).sum(axis=1) > 120)
    assert len(stroke) and 90 <= stroke.min() and stroke.max() <= 410


def test_a_finer_photo_is_searched_at_the_working_resolution_and_answers_in_its_own_pixels(tmp_path):
    """alice's photo (3.9 px per mm of face) enlarged 2.5x: searched shrunk to max_px_per_mm (set
    to the original's), it finds the same lines, in the enlarged photo's pixels (within 0.5 mm of
    the original's, scaled); the drawing of a large photo is capped at PHOTO_MAX_SIDE."""
    from PIL import Image

    from wrinkleproc.folder import load_photo
    from wrinkleproc.overlay import PHOTO_MAX_SIDE

    src = ROOT / "samples" / "queue" / "alice-frontal"
    img = load_photo(src / "photo.jpg")
    lm = json.loads((src / "landmarks.json").read_text())["photo"]
    base = suggest.suggest_strokes(img, lm)
    e = np.linalg.norm(np.subtract(lm["exocanthion_l"], lm["exocanthion_r"]))
    native = e / 92.0  # px per mm at the configured eye distance
    k = 2.5
    big = np.asarray(Image.fromarray(img).resize((img.shape[1] * 5 // 2, img.shape[0] * 5 // 2), Image.BICUBIC))
    big_lm = {n: [(c + 0.5) * k - 0.5 for c in p] for n, p in lm.items()}
    res = suggest.suggest_strokes(big, big_lm, config={"suggest": {"max_px_per_mm": native * 1.001}})
    assert res.work_scale == pytest.approx(1 / k, rel=0.01)
    assert any("px per mm" in n for n in res.notes)
    assert res.mm_per_px == pytest.approx(base.mm_per_px / k, rel=1e-6)
    fore = lambda r: sorted((w for w in r.wrinkles if w["region"] == "forehead"),  # noqa: E731
                            key=lambda w: np.mean(np.asarray(w["points"])[:, 1]))
    a, b = fore(base), fore(res)
    assert len(a) == len(b) >= 2
    for wa, wb in zip(a, b):
        pa, pb = np.asarray(wa["points"]), (np.asarray(wb["points"]) + 0.5) / k - 0.5
        gap = np.min(np.linalg.norm(pb[:, None] - pa[None], axis=-1), axis=1)  # each point to the original line
        assert np.median(gap) * base.mm_per_px < 0.5, (wa["id"], np.median(gap))
        assert wb["width_mm"] == pytest.approx(wa["width_mm"], rel=0.25)
    out = suggest.suggestions_png(big, res.strokes_json(), tmp_path / "s.png", regions=res.regions)
    assert max(Image.open(out).size) == PHOTO_MAX_SIDE
