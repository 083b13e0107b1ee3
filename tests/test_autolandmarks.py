"""Automatic landmarks: model files (fetch, checksum, cache), photo and scan detection on real
faces and heads with independent truth, dense alignment, and what happens on bad input."""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from wrinkleproc import facemesh
from wrinkleproc.facemesh import MODEL_FILES, ModelUnavailable, ensure_models
from wrinkleproc.landmarks import RECOMMENDED

FIXTURES = Path(__file__).parent / "fixtures" / "alignment"


# -------------------------------------------------------------------------------------- model files


def _wheel(path: Path, contents: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in contents.items():
            zf.writestr(MODEL_FILES[name][0], data)
    return path


def test_corrupt_wheel_is_refused_with_a_clear_message(tmp_path, monkeypatch):
    monkeypatch.setenv("WRINKLEPROC_MODEL_DIR", str(tmp_path / "cache"))
    wheel = _wheel(tmp_path / "mediapipe-0.10.21-fake.whl", {n: b"not a model" for n in MODEL_FILES})
    monkeypatch.setenv("WRINKLEPROC_MEDIAPIPE_WHEEL", str(wheel))
    with pytest.raises(ModelUnavailable) as ei:
        ensure_models()
    p = ei.value.problems[0]
    assert p.code == "landmark-model-unavailable"
    assert "checksum mismatch" in p.message and str(tmp_path / "cache") in p.message
    assert "wrinkleproc models" in p.fix and "landmarks.json" in p.fix
    assert not any((tmp_path / "cache").glob("*.tflite"))  # nothing unverified is cached


def test_no_fetch_and_empty_cache_says_what_to_do(tmp_path, monkeypatch):
    monkeypatch.setenv("WRINKLEPROC_MODEL_DIR", str(tmp_path))
    monkeypatch.delenv("WRINKLEPROC_MEDIAPIPE_WHEEL", raising=False)
    assert not facemesh.models_available()
    with pytest.raises(ModelUnavailable) as ei:
        ensure_models(fetch=False)
    assert "fetching is switched off" in ei.value.problems[0].message


@pytest.fixture(scope="session")
def model_dir() -> Path:
    try:
        return ensure_models()
    except ModelUnavailable as exc:
        pytest.skip(f"needs the face landmark model: {exc.problems[0].message}")


def test_offline_install_from_a_copied_wheel_and_corruption_detected(model_dir, tmp_path, monkeypatch):
    """An offline machine: the wheel copied by hand; the files are verified and cached; a
    cached file that changes is detected and replaced."""
    data = {n: (model_dir / n).read_bytes() for n in MODEL_FILES}
    wheel = _wheel(tmp_path / "mediapipe.whl", data)
    cache = tmp_path / "cache"
    monkeypatch.setenv("WRINKLEPROC_MODEL_DIR", str(cache))
    monkeypatch.setenv("WRINKLEPROC_MEDIAPIPE_WHEEL", str(wheel))
    assert ensure_models(fetch=False) == cache
    for n, (_, size, digest) in MODEL_FILES.items():
        b = (cache / n).read_bytes()
        assert len(b) == size and hashlib.sha256(b).hexdigest() == digest
    bad = bytearray((cache / "face_landmark.tflite").read_bytes())
    bad[1000] ^= 0xFF
    (cache / "face_landmark.tflite").write_bytes(bytes(bad))
    assert not facemesh.models_available()
    ensure_models(fetch=False)
    assert facemesh.models_available()


def test_models_command(model_dir, capsys):
    from wrinkleproc.cli import main

    assert main(["models", "--check"]) == 0
    assert "ok" in capsys.readouterr().out


# -------------------------------------------------------------------------------------- photo


@pytest.fixture(scope="module")
def fm(model_dir):
    return facemesh.shared()


def _astronaut_truth():
    doc = json.loads((FIXTURES / "astronaut_landmarks.json").read_text())
    return {n: np.array(v, float) for n, v in doc["photo"].items()}


def test_photo_landmarks_on_a_real_photo(fm):
    """skimage's astronaut (a real portrait, 512 px): every name near the hand-placed point.
    The hand points were placed on a 10 px grid of a 4x crop of a 66 px eye distance, and she
    smiles (mouth corners), so the bound is loose; the median is the meaningful number."""
    import skimage.data

    from wrinkleproc.autolandmarks import detect_photo

    img = skimage.data.astronaut()
    res = detect_photo(img, fm=fm)
    assert res.trusted and res.score > 0.8
    hand = _astronaut_truth()
    eye = np.linalg.norm(hand["exocanthion_l"] - hand["exocanthion_r"])
    err = {n: 100 * np.linalg.norm(res.points[n] - hand[n]) / eye for n in res.points}
    assert len(err) == 13
    assert np.median(list(err.values())) < 5.0, err
    assert max(v for n, v in err.items() if n != "pogonion") < 12.0, err
    # the subject's right (_r) is on the viewer's left
    assert res.points["exocanthion_r"][0] < res.points["exocanthion_l"][0]
    assert all(0 < c <= 1 for c in res.confidence.values())


def test_the_face_mesh_not_the_detectors_top_score_picks_the_face(fm, monkeypatch):
    """A detector's best box can be no face (a bust's curls scored 0.75 over its face's 0.64):
    with a decoy box over the astronaut's background scored above her face, the photo's
    landmarks are still hers, trusted, from the face's box."""
    import skimage.data

    from wrinkleproc.autolandmarks import detect_photo
    from wrinkleproc.facemesh import Detection

    img = skimage.data.astronaut()
    real = fm.detect(img)
    assert real, "no face on the astronaut"
    decoy = Detection(min(1.0, real[0].score + 0.05), np.array([300.0, 330.0, 480.0, 510.0]),
                      np.array([[350, 380], [430, 380], [390, 420], [390, 460], [320, 390], [460, 390]], float))
    monkeypatch.setattr(fm, "detect", lambda image, **kw: [decoy, *real])
    res = detect_photo(img, fm=fm)
    assert not res.problems, res.problems
    assert res.trusted and res.info["presence"] > 0.9
    assert res.info["detector_score"] == pytest.approx(real[0].score)
    hand = _astronaut_truth()
    eye = np.linalg.norm(hand["exocanthion_l"] - hand["exocanthion_r"])
    assert np.median([100 * np.linalg.norm(res.points[n] - hand[n]) / eye for n in res.points]) < 5.0


def test_an_upside_down_photo_is_read_turned_and_answered_in_its_own_pixels(fm):
    """A photo upside down (its EXIF orientation lost): the face mesh reads no face that way up
    (unstable), so the photo is tried turned; the points come back in the photo's own pixels,
    where the upright photo's points land when turned the same way."""
    from PIL import Image

    from wrinkleproc.autolandmarks import detect_photo
    from wrinkleproc.folder import load_photo

    img = load_photo(Path(__file__).resolve().parents[1] / "samples" / "queue" / "alice-frontal" / "photo.jpg")
    h, w = img.shape[:2]
    upright = detect_photo(img, fm=fm)
    flipped = detect_photo(np.asarray(Image.fromarray(img).transpose(Image.Transpose.ROTATE_180)), fm=fm)
    assert upright.trusted and "turned_deg" not in upright.info
    assert flipped.trusted, flipped.problems
    assert flipped.info["turned_deg"] == 180
    for n, p in upright.points.items():
        assert np.linalg.norm(flipped.points[n] - [w - 1 - p[0], h - 1 - p[1]]) < 1.0, n
    cx, cy = flipped.info["roi"]["center"]
    assert abs(cx - (w - 1 - upright.info["roi"]["center"][0])) < 1.0


def test_photo_landmarks_follow_a_rotated_photo(fm):
    """Rotated 20 degrees (a tilted head): the points rotate with the photo, within 3 % of
    the eye distance (the crop is turned upright from the detector's eye keypoints)."""
    import cv2
    import skimage.data

    from wrinkleproc.autolandmarks import detect_photo

    img = skimage.data.astronaut()
    h, w = img.shape[:2]
    M = cv2.getRotationMatrix2D((w / 2, h / 2), 20, 1.0)
    rot = cv2.warpAffine(img, M, (w, h), borderMode=cv2.BORDER_REPLICATE)
    a = detect_photo(img, fm=fm)
    b = detect_photo(rot, fm=fm)
    eye = np.linalg.norm(a.points["exocanthion_l"] - a.points["exocanthion_r"])
    moved = {n: np.array(a.points[n]) @ M[:, :2].T + M[:, 2] for n in a.points}
    err = [100 * np.linalg.norm(b.points[n] - moved[n]) / eye for n in a.points]
    assert np.median(err) < 3.0 and max(err) < 8.0, err


def test_photo_without_a_face_is_a_problem_not_an_exception(fm):
    from wrinkleproc.autolandmarks import detect_photo

    rng = np.random.default_rng(0)
    noise = (rng.random((480, 640, 3)) * 255).astype(np.uint8)
    res = detect_photo(noise, fm=fm, customer="eve", file="photo.jpg")
    assert not res.trusted and not res.points
    p = res.problems[0]
    assert p.code == "auto-landmarks-no-face-photo" and p.customer == "eve" and "annotation page" in p.fix


# -------------------------------------------------------------------------------------- real heads


def _ict(shared_meshes):
    from wrinkleproc.landmarks import MULTIPIE68

    m = trimesh.load(shared_meshes / "ict_generic_neutral_mesh.obj", force="mesh", process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    m.apply_scale(10.0)
    lm = json.loads((shared_meshes / "ict_landmarks_multipie68.json").read_text())
    # Multi-PIE 31/35 (nostril base) and 8 (menton) are other points than alare / pogonion
    names = [n for n in MULTIPIE68 if n not in ("alare_r", "alare_l", "pogonion", "nasion")]
    return m, {n: np.array(lm["xyz"][MULTIPIE68[n]]) * 10.0 for n in names}, (0, 0, 1), (0, 1, 0)


def _hrtf(shared_meshes):
    m = trimesh.load(shared_meshes / "hrtf_head.ply", force="mesh", process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    doc = json.loads((FIXTURES / "hrtf_head_landmarks.json").read_text())
    from wrinkleproc.landmarks import RECOMMENDED

    return m, {n: np.array(doc["scan"][n]) for n in RECOMMENDED}, (1, 0, 0), (0, 0, 1)


@pytest.fixture(scope="module")
def ict(shared_meshes):
    return _ict(shared_meshes)


@pytest.fixture(scope="module")
def ict_scan(ict, fm):
    from wrinkleproc.autolandmarks import detect_scan

    return detect_scan(ict[0], fm=fm)


@pytest.mark.shared
@pytest.mark.slow
def test_scan_landmarks_on_the_ict_head_against_its_multipie_vertices(ict, ict_scan):
    """The ICT mean head's own Multi-PIE landmark vertices are the truth (independent of us).
    Issue 13 asks 2 mm mean for the eyes, mouth and pronasale, 3 mm for subnasale; measured
    (docs/landmarks.md): endocanthion 1.3 (where the lid slit ends; the detector's 1.0-1.6),
    cheilion 0.6-0.8 (where the lip slit ends; the detector's 1.0-1.5), labrale 0.6-2.5, pronasale 0.2, subnasale 0.1 (on the mirror plane; 0.4-0.8
    before), exocanthion 5.0-5.1 mm: its Multi-PIE vertices lie under the lid, 4.7-5.0 mm behind
    the surface seen from the front (the nearest point of that surface 1.8 mm from them), and
    the slit's end on the lid margins is 5 mm from them (the detector's own points 3.4-4.3)."""
    mesh, truth, *_ = ict
    res = ict_scan
    assert res.trusted, [p.line() for p in res.problems]
    err = {n: float(np.linalg.norm(res.points[n] - truth[n])) for n in truth if n in res.points}
    assert len(err) == len(truth)
    core = [err[n] for n in ("endocanthion_r", "endocanthion_l", "cheilion_r", "cheilion_l", "pronasale",
                             "labrale_superius", "labrale_inferius")]
    assert np.mean(core) < 2.0, err
    assert err["subnasale"] < 3.0 and err["pronasale"] < 1.5, err
    assert np.mean([err["exocanthion_r"], err["exocanthion_l"]]) < 5.5, err
    # the mouth corners where the lip slit ends (scanrefine "cheilion"): measured 0.83 / 0.59 mm
    # (the detector's own 1.03 / 1.48)
    assert max(err["cheilion_r"], err["cheilion_l"]) < 1.2, err
    # the midline points on the face's mirror plane (scanrefine "midline"): across the face
    # (x) within 0.3 mm of the Multi-PIE vertices (measured 0.0-0.1; the detector's own 0.4-0.6)
    for n in ("subnasale", "labrale_superius", "labrale_inferius"):
        assert abs(res.points[n][0] - truth[n][0]) < 0.3, (n, res.points[n][0] - truth[n][0])
    # every point lies on the surface
    _, dist, _ = trimesh.proximity.closest_point(mesh, np.array(list(res.points.values())))
    assert dist.max() < 0.05


@pytest.mark.shared
@pytest.mark.slow
def test_scan_landmarks_do_not_depend_on_how_the_scan_is_oriented(ict, ict_scan, fm):
    """A scanner may write any axes: the ICT head turned by an arbitrary rotation (no axis
    looks at the face) gives the same landmarks, turned (the front search tries diagonal
    views); the 13 points agree within 2 mm mean."""
    from scipy.spatial.transform import Rotation

    from wrinkleproc.autolandmarks import detect_scan

    mesh = ict[0].copy()
    R = Rotation.from_euler("xyz", [35, -50, 120], degrees=True).as_matrix()
    mesh.vertices = mesh.vertices @ R.T
    res = detect_scan(mesh, fm=fm)
    assert res.points, [p.line() for p in res.problems]
    d = [np.linalg.norm(res.points[n] - ict_scan.points[n] @ R.T) for n in ict_scan.points]
    assert np.mean(d) < 2.0, d


@pytest.mark.shared
@pytest.mark.slow
def test_scan_landmarks_on_a_real_head_scan(shared_meshes, fm):
    """hrtf_head.ply (a real person's scan, closed eyes; hand-placed truth on a render): the
    nose, lips and chin within 3 mm, the alae within 3 mm across the picture.  (The eye corners and mouth corners differ from the hand
    points by 4-9 mm in a consistent direction: docs/landmarks.md.)"""
    from wrinkleproc.autolandmarks import detect_scan

    mesh, truth, *_ = _hrtf(shared_meshes)
    res = detect_scan(mesh, fm=fm, customer="hrtf")
    err = {n: float(np.linalg.norm(res.points[n] - truth[n])) for n in truth if n in res.points}
    for n in ("pronasale", "subnasale", "labrale_superius", "labrale_inferius", "pogonion"):
        assert err[n] < 3.0, (n, err)
    # hrtf's alar wings overhang the cheek in a 7-12 mm step; a hand point (the first hit of a
    # picked pixel) on that silhouette lands on the wing or on the cheek behind it by chance
    # (the left on the wing, the right on the cheek), so the alae are compared across the
    # fixture camera's rays: within 3 mm in the picture's plane
    doc = json.loads((FIXTURES / "hrtf_head_landmarks.json").read_text())
    from wrinkleproc.camera import orbit_camera

    cam = orbit_camera(mesh.bounds.mean(axis=0), 600.0, 0, front=(1, 0, 0), up=(0, 0, 1), focal_px=1600,
                       width=640, height=640)
    for n in ("alare_r", "alare_l"):
        px = cam.project(res.points[n][None])[0]
        depth = cam.to_camera(res.points[n][None])[0, 2]
        assert np.linalg.norm(px - doc["render_px"][n]) * depth / cam.focal_px < 3.0, (n, px, doc["render_px"][n])
    for p in res.problems:
        assert p.customer == "hrtf" and "annotation page" in p.fix


def test_geometry_refines_nose_points_on_a_head_with_analytic_truth():
    """Scan refinement (wrinkleproc.scanrefine) alone, no detector: the synthetic head's nose
    points are defined by its geometry (alare = the lateral end of the alar lobe in its
    crease, pronasale the tip, subnasale the columella-lip junction).  Started from points
    where the detector puts them on such a head (alare 3-4 mm lateral and higher, the tip and
    subnasale a few mm off), in an arbitrary orientation, each refined point lands within
    the issue's limit (2 mm pronasale, 3 mm alare and subnasale) and nearer than it started."""
    from scipy.spatial.transform import Rotation

    from wrinkleproc import synthetic
    from wrinkleproc.autolandmarks import face_frame
    from wrinkleproc.embree import intersector
    from wrinkleproc.scanrefine import refine_scan_points

    mesh = synthetic.head_mesh()
    names = [n for n in synthetic.LANDMARKS_XY if n in RECOMMENDED]
    truth = dict(zip(names, synthetic.surface_points(mesh, [synthetic.LANDMARKS_XY[n] for n in names])))
    R = Rotation.from_euler("xyz", [20, -70, 35], degrees=True).as_matrix()
    mesh.vertices = mesh.vertices @ R.T
    truth = {n: p @ R.T for n, p in truth.items()}
    offset = {"alare_r": [-3.5, 3.8, 0.0], "alare_l": [3.0, 4.0, 0.0], "pronasale": [1.5, -2.0, 0.0],
              "subnasale": [1.0, 3.0, 0.0]}
    start = {n: p + np.asarray(offset.get(n, [0.0, 0.0, 0.0])) @ R.T for n, p in truth.items()}
    frame = face_frame(start, np.array([0.0, 0.0, 1.0]) @ R.T)
    refined = refine_scan_points(mesh, start, frame, intersector(mesh), ("pronasale", "subnasale", "alare"))
    limit = {"pronasale": 2.0, "subnasale": 3.0, "alare_r": 3.0, "alare_l": 3.0}
    for n, lim in limit.items():
        err, before = np.linalg.norm(refined[n] - truth[n]), np.linalg.norm(start[n] - truth[n])
        assert err < lim and err < before, (n, err, before)


def test_midline_points_move_onto_the_faces_mirror_plane():
    """The "midline" refinement alone, no detector: the synthetic head is mirror-symmetric
    about x = 0.  Its midline landmarks started 1-2 mm beside that plane (where the detector
    puts them on the samples: 0.9-1.5 mm to the subject's left), with a face frame turned 3
    degrees off (yaw and roll) and the head in an arbitrary orientation, the plane is found
    within 1 degree and 0.3 mm and every midline point lands within 0.3 mm of it (it
    started over 1 mm away); eye corners shifted 1.3-1.5 mm alike ("eyes") end within 0.3 mm
    of their truth across the face; the points stay on the surface."""
    from scipy.spatial.transform import Rotation

    from wrinkleproc import synthetic
    from wrinkleproc.autolandmarks import face_frame
    from wrinkleproc.embree import intersector
    from wrinkleproc.scanrefine import MIDLINE, refine_scan_points, symmetry_plane

    mesh = synthetic.head_mesh()
    names = [n for n in synthetic.LANDMARKS_XY if n in RECOMMENDED]
    truth = dict(zip(names, synthetic.surface_points(mesh, [synthetic.LANDMARKS_XY[n] for n in names])))
    R = Rotation.from_euler("xyz", [20, -70, 35], degrees=True).as_matrix()
    mesh.vertices = mesh.vertices @ R.T
    shift = {"pronasale": 1.2, "subnasale": 1.5, "labrale_superius": 1.8, "labrale_inferius": -1.4, "pogonion": 2.0,
             "exocanthion_r": 1.5, "exocanthion_l": 1.5, "endocanthion_r": 1.3, "endocanthion_l": 1.3}
    start = {n: (p + [shift.get(n, 0.0), 0.0, 0.0]) @ R.T for n, p in truth.items()}
    rmi = intersector(mesh)
    frame = face_frame(start, np.array([0.0, 0.0, 1.0]) @ R.T)
    turn = Rotation.from_rotvec(np.radians(3.0) * (frame["up"] + frame["forward_out"]) / np.sqrt(2)).as_matrix()
    frame = {**frame, "lateral": turn @ frame["lateral"], "up": turn @ frame["up"],
             "forward_out": turn @ frame["forward_out"]}
    x_axis = np.array([1.0, 0.0, 0.0]) @ R.T
    q, n = symmetry_plane(mesh, start, frame, rmi)
    assert np.degrees(np.arccos(abs(n @ x_axis))) < 1.0, n @ x_axis
    assert abs(q @ x_axis) < 0.3, q @ x_axis  # the plane x = 0 (rotated)
    refined = refine_scan_points(mesh, start, frame, rmi, ("midline", "eyes"))
    for name in MIDLINE:
        assert abs(start[name] @ x_axis) > 1.0
        assert abs(refined[name] @ x_axis) < 0.3, (name, refined[name] @ x_axis)
    # "eyes": both corners of a pair shifted alike (as the detector's are on the samples) are
    # centred on the plane; each keeps its own height and depth
    for name in ("exocanthion_r", "exocanthion_l", "endocanthion_r", "endocanthion_l"):
        before = (start[name] - truth[name] @ R.T) @ x_axis
        after = (refined.get(name, start[name]) - truth[name] @ R.T) @ x_axis
        assert abs(before) > 1.0 and abs(after) < 0.3, (name, before, after)
    _, dist, _ = trimesh.proximity.closest_point(mesh, np.array([refined[k] for k in refined]))
    assert dist.max() < 0.05


def test_views_vote_and_disagreement_is_flagged():
    """Consensus of three views: one view off by 8 mm is outvoted (the two others agree);
    three views 8 mm apart do not agree and give an infinite disagreement."""
    from wrinkleproc.autolandmarks import _consensus
    from wrinkleproc.camera import look_at

    cam = look_at([0, 0, 600], [0, 0, 0], [0, 1, 0], 1000.0, 400, 400)
    p = np.array([[0.0, 0.0, 0.0], [10.0, 5.0, 0.0]])
    agree = np.stack([p, p + [0.5, 0, 0], p + [8.0, 0, 0]])
    mean, spread, voters = _consensus(agree, 3.0, cam)
    assert np.allclose(voters, 2) and np.all(spread < 0.6) and np.allclose(mean, p + [0.25, 0, 0])
    apart = np.stack([p, p + [8.0, 0, 0], p + [0, 8.0, 0]])
    _, spread, voters = _consensus(apart, 3.0, cam)
    assert np.all(np.isinf(spread))
    # a depth difference along the frontal ray is no disagreement
    deep = np.stack([p, p + [0, 0, 6.0], p + [0, 0, -6.0]])
    _, spread, _ = _consensus(deep, 3.0, cam)
    assert np.all(spread < 0.2)


def test_scan_without_a_face_is_a_problem_not_an_exception(fm):
    from wrinkleproc.autolandmarks import detect_scan

    res = detect_scan(trimesh.creation.icosphere(4, radius=90.0), fm=fm, customer="eve", file="scan.ply")
    assert not res.trusted and not res.points
    assert res.problems[0].code == "auto-landmarks-no-face-scan"
    assert res.info["views_tried"] >= 4 * 6


# -------------------------------------------------------------------------------------- dense alignment


def _true_camera(X, front, up, yaw, f_mul, W=640, eye_px=260.0):
    from wrinkleproc.camera import orbit_camera

    f = f_mul * W
    return orbit_camera(X.mean(0), f * 95.0 / eye_px, yaw, front=front, up=up, focal_px=f, width=W, height=W)


@pytest.mark.shared
@pytest.mark.slow
def test_strokes_land_without_landmarks_json(shared_meshes, fm):
    """Issue 13 acceptance 2 on real heads: both sides automatic, the photo a render of the
    head from a known camera (yaw 0 / 25 degrees, focal known as EXIF or not), strokes drawn
    on the photo.  The pooled median of the stroke points' distance from where the true
    camera puts them is under 0.5 mm (docs/landmarks.md: the bench's 24 cases pooled 0.31 mm),
    each case under 1.5 mm (the bench's worst 0.74 mm, hrtf turned 25 degrees without EXIF).  Without EXIF the
    long lens's focal is found within 20 % (the synthesis passes over-relaxed in the focal:
    measured 11-15 % short; 25-30 % short with plain passes)."""
    from wrinkleproc.autolandmarks import align_automatic, detect_photo, detect_scan
    from wrinkleproc.projection import front_hits, project_points, resample_polyline
    from wrinkleproc.render import render

    errs, cases, focals = [], {}, []
    for head in (_hrtf(shared_meshes), _ict(shared_meshes)):
        mesh, truth, front, up = head
        X = np.array(list(truth.values()))
        scan = detect_scan(mesh, fm=fm)
        for yaw, f_mul, exif in ((0, 1, False), (25, 1, True), (25, 3, False)):
            cam = _true_camera(X, front, up, yaw, f_mul)
            img = render(mesh, cam, supersample=2).image
            photo = detect_photo(img, fm=fm)
            P = dict(zip(truth, cam.project(X)))
            ed = np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"])
            mid = 0.5 * (P["endocanthion_r"] + P["endocanthion_l"])
            strokes = [np.array([[P["exocanthion_r"][0], mid[1] - 0.35 * ed], [mid[0], mid[1] - 0.4 * ed],
                                 [P["exocanthion_l"][0], mid[1] - 0.35 * ed]]),
                       np.array([P["cheilion_r"] + [-0.1 * ed, -0.25 * ed], P["cheilion_r"] + [-0.08 * ed, 0]])]
            px = np.vstack([resample_polyline(s, 1.0) for s in strokes])
            o, d = cam.rays(px)
            ft, pt = front_hits(mesh, o, d)
            res = align_automatic(photo, scan, (640, 640), focal_px=cam.focal_px if exif else None,
                                  focal_source="exif", check=False, mesh=mesh, fm=fm)
            fe, pe = project_points(mesh, res, px)
            ok = (ft >= 0) & (fe >= 0)
            assert ok.mean() > 0.9
            e = np.linalg.norm(pe[ok] - pt[ok], axis=1)
            cases[(len(cases), yaw, f_mul, exif)] = float(np.median(e))
            errs.append(e)
            if f_mul == 3 and not exif:  # a long lens without EXIF: the relaxed passes find its focal
                focals.append(res.focal_px / cam.focal_px)
    assert np.median(np.concatenate(errs)) < 0.5, cases
    assert max(cases.values()) < 1.5, cases
    assert all(0.8 < r < 1.2 for r in focals), focals


@pytest.mark.shared
@pytest.mark.slow
def test_pairs_rendered_through_the_true_camera_carry_little_bias_of_their_own(ict, fm):
    """Analysis by synthesis converges where the re-detected render's pairs agree with the
    photo's; rendered through the *true* camera they should fit it.  On the ICT head turned
    15 degrees on a long lens and 25 degrees on a wide one, the pairs' mean residual under the
    true camera is under 0.8 px with the configured synthesis render (448 px: measured 0.37 /
    0.17 px); the former 224 px window gives 1.33 / 1.29 px (the cases whose strokes were
    0.7-0.8 mm off; docs/landmarks.md) and fails this."""
    from wrinkleproc.autolandmarks import detect_photo, synthesis_pairs
    from wrinkleproc.config import section
    from wrinkleproc.embree import intersector
    from wrinkleproc.render import render

    mesh, truth, front, up = ict
    X = np.array(list(truth.values()))
    rmi = intersector(mesh)
    px = int(section(None, "autolandmarks")["synthesis_px"])
    for yaw, f_mul in ((15, 3), (25, 1)):
        cam = _true_camera(X, front, up, yaw, f_mul)
        photo = detect_photo(render(mesh, cam, supersample=2).image, fm=fm)
        idx, P, S, _ = synthesis_pairs(mesh, photo, cam, fm=fm, rmi=rmi, px=px)
        assert len(idx) > 300
        bias = np.linalg.norm((cam.project(S) - P).mean(axis=0))
        assert bias < 0.8, (yaw, f_mul, px, bias)


# -------------------------------------------------------------------------------------- the folder contract


def _folder(tmp_path, mesh, image, *, landmarks=None, strokes=None, name="zoe-auto") -> Path:
    from PIL import Image

    d = tmp_path / name
    d.mkdir()
    mesh.export(d / "scan.ply", encoding="binary")
    Image.fromarray(image).save(d / "photo.png")
    (d / "strokes.json").write_text(json.dumps({"wrinkles": strokes or []}))
    if landmarks is not None:
        (d / "landmarks.json").write_text(json.dumps(landmarks))
    return d


def test_landmarks_json_is_optional_for_the_folder_check(tmp_path):
    """A folder without landmarks.json is valid; the check says the landmarks will be automatic."""
    import shutil

    from wrinkleproc.validate import check_folder

    src = Path(__file__).resolve().parents[1] / "samples" / "queue" / "alice-frontal"
    d = tmp_path / "alice-frontal"
    shutil.copytree(src, d)
    (d / "landmarks.json").unlink()
    (d / "READY").unlink()
    res = check_folder(d)
    assert res.valid, [p.line() for p in res.problems]
    assert "landmarks-automatic" in {p.code for p in res.problems}


def test_without_landmarks_and_without_the_model_the_customer_is_rejected_clearly(tmp_path, monkeypatch):
    """No PyPI and no cached model: a customer without landmarks.json is rejected with a
    reason naming landmarks.json and saying to place the landmarks in the page."""
    from wrinkleproc.alignment import align_customer
    from wrinkleproc.errors import InputError

    monkeypatch.setenv("WRINKLEPROC_MODEL_DIR", str(tmp_path / "empty-cache"))
    monkeypatch.setenv("WRINKLEPROC_MEDIAPIPE_WHEEL", str(_wheel(tmp_path / "bad.whl",
                                                                 {n: b"x" for n in MODEL_FILES})))
    monkeypatch.setattr(facemesh, "_SHARED", None)
    img = np.full((400, 300, 3), 128, np.uint8)
    d = _folder(tmp_path, trimesh.creation.icosphere(3, radius=90.0), img,
                strokes=[{"id": "a", "points": [[10, 10], [50, 50]]}])
    with pytest.raises(InputError) as ei:
        align_customer(d, tmp_path / "out")
    p = ei.value.problems[0]
    assert p.code == "landmark-model-unavailable" and p.file == "landmarks.json" and p.customer == "zoe-auto"
    assert "landmarks.json is absent" in p.message and "annotation page" in p.fix


def test_untrusted_automatic_landmarks_reject_and_say_why(tmp_path, fm):
    """A photo without a face and no landmarks.json: rejected, the reason says to place the
    landmarks in the page, and landmarks.auto.json records what was (not) found."""
    from wrinkleproc.alignment import align_customer
    from wrinkleproc.errors import InputError

    rng = np.random.default_rng(3)
    img = (rng.random((400, 300, 3)) * 255).astype(np.uint8)
    d = _folder(tmp_path, trimesh.creation.icosphere(3, radius=90.0), img,
                strokes=[{"id": "a", "points": [[10, 10], [50, 50]]}])
    with pytest.raises(InputError) as ei:
        align_customer(d, tmp_path / "out")
    codes = {p.code for p in ei.value.problems}
    assert {"auto-landmarks-no-face-photo", "auto-landmarks-no-face-scan"} <= codes
    assert all("annotation page" in p.fix for p in ei.value.problems)
    doc = json.loads((tmp_path / "out" / "landmarks.auto.json").read_text())
    assert doc["trusted"] is False and doc["photo"] == {} and doc["problems"]


@pytest.mark.shared
@pytest.mark.slow
def test_customer_without_landmarks_json_end_to_end(tmp_path, ict, fm):
    """The ICT head as the scan, its render from a turned camera as the photo, a forehead
    stroke, no landmarks.json: aligned from the automatic landmarks; landmarks.auto.json has
    every name on both sides with a confidence, its photo half from the scan through the dense
    alignment (nearer the truth than the detector's own points); the alignment records the sources; the
    overlay shows the automatic landmarks (orange); the stroke lands where the true camera
    puts it (median < 1 mm).  Then a landmarks.json that places three photo names overrides
    just those."""
    from PIL import Image

    from wrinkleproc.alignment import align_customer
    from wrinkleproc.render import render

    mesh, truth, front, up = ict
    X = np.array(list(truth.values()))
    cam = _true_camera(X, front, up, 20, 1.5)
    img = render(mesh, cam, supersample=2).image
    P = dict(zip(truth, cam.project(X)))
    ed = np.linalg.norm(P["endocanthion_l"] - P["endocanthion_r"]) * 2.9
    mid = 0.5 * (P["endocanthion_r"] + P["endocanthion_l"])
    stroke = np.array([[mid[0] - 0.3 * ed, mid[1] - 0.38 * ed], [mid[0], mid[1] - 0.42 * ed],
                       [mid[0] + 0.3 * ed, mid[1] - 0.38 * ed]])
    d = _folder(tmp_path, mesh, img, strokes=[{"id": "forehead-1", "points": stroke.tolist()}])
    out = tmp_path / "out"
    info = align_customer(d, out)
    assert info["landmarks"]["mode"] == "automatic"
    auto = json.loads((out / "landmarks.auto.json").read_text())
    assert set(auto["photo"]) == set(auto["scan"]) == set(RECOMMENDED_NAMES)
    assert set(auto["confidence"]["scan"]) == set(RECOMMENDED_NAMES) and auto["trusted"]
    # the photo half is the scan's landmarks through the dense alignment, within 2 % of the eye
    # distance of the truth (median over names) and no further than the detector's own points
    assert auto["photo_source"].startswith("scan") and set(auto["photo_detected"]) == set(RECOMMENDED_NAMES)
    eye = np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"])
    err = {k: np.median([np.linalg.norm(np.asarray(auto[k][n]) - P[n]) for n in truth]) * 100 / eye
           for k in ("photo", "photo_detected")}
    assert err["photo"] < 2.0 and err["photo"] <= err["photo_detected"], err
    aj = json.loads((out / "alignment.json").read_text())
    assert aj["landmark_source"]["mode"] == "automatic" and aj["dense"]["inliers"] > 100
    assert set(aj["landmark_source"]["source"]["photo"].values()) == {"auto"}
    ov = np.asarray(Image.open(out / "overlay.png").convert("RGB")).astype(int)
    orange = (ov[..., 0] > 230) & (np.abs(ov[..., 1] - 140) < 30) & (ov[..., 2] < 40)
    assert orange.sum() > 50
    s3 = json.loads((out / "strokes3d.json").read_text())["wrinkles"][0]["points3d"]
    from wrinkleproc.projection import front_hits, resample_polyline

    o, dd = cam.rays(resample_polyline(stroke, 1.0))
    ft, pt = front_hits(mesh, o, dd)
    pt = pt[ft >= 0]
    e = np.linalg.norm(np.asarray(s3)[:, None, :] - pt[None], axis=-1).min(1)
    assert np.median(e) < 1.0, np.median(e)

    # the operator overrides three photo names; the rest stays automatic
    over = {n: (np.asarray(auto["photo"][n]) + [1.0, 0.0]).tolist() for n in ("pronasale", "cheilion_r", "cheilion_l")}
    (d / "landmarks.json").write_text(json.dumps({"photo": over, "scan": {}}))
    info = align_customer(d, tmp_path / "out2")
    src = json.loads((tmp_path / "out2" / "alignment.json").read_text())["landmark_source"]
    assert src["mode"] == "mixed"
    assert {n for n, v in src["source"]["photo"].items() if v == "operator"} == set(over)
    assert set(src["source"]["scan"].values()) == {"auto"}


@pytest.mark.shared
@pytest.mark.slow
def test_place_automatically_fills_both_views_in_the_scans_units(ict, fm):
    """The annotation page's "Place automatically" on a scan in cm (the ICT head as shipped):
    the scan half comes back in cm, the photo half from the scan through the dense alignment,
    within 2 % of the eye distance of the truth (median over names)."""
    from wrinkleproc.autolandmarks import place_automatically
    from wrinkleproc.render import render

    mesh, truth, front, up = ict
    X = np.array(list(truth.values()))
    cam = _true_camera(X, front, up, 15, 2)
    img = render(mesh, cam, supersample=2).image
    cm = mesh.copy()
    cm.apply_scale(0.1)
    got = place_automatically(img, cm, mm_per_unit=10.0)
    assert got["photo_source"].startswith("scan") and not got["problems"], got["problems"]
    scan_err = [np.linalg.norm(np.asarray(got["scan"][n]) * 10.0 - truth[n]) for n in truth]
    assert np.median(scan_err) < 2.0, scan_err
    P = dict(zip(truth, cam.project(X)))
    eye = np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"])
    assert np.median([np.linalg.norm(np.asarray(got["photo"][n]) - P[n]) for n in truth]) * 100 / eye < 2.0


RECOMMENDED_NAMES = ("exocanthion_r", "exocanthion_l", "endocanthion_r", "endocanthion_l", "pronasale", "alare_r",
                     "alare_l", "subnasale", "cheilion_r", "cheilion_l", "labrale_superius", "labrale_inferius",
                     "pogonion")


def test_enough_operator_landmarks_are_used_alone_when_the_detector_fails(tmp_path, fm):
    """landmarks.json with 10 of the 13 names (say the far side was hidden) and a detector
    that finds no face: processed with the operator's 10, as before issue 13, with a warning."""
    import shutil

    from wrinkleproc.alignment import align_customer

    src = Path(__file__).resolve().parents[1] / "samples" / "queue" / "alice-frontal"
    d = tmp_path / "alice-frontal"
    shutil.copytree(src, d)
    lm = json.loads((d / "landmarks.json").read_text())
    for half in ("photo", "scan"):
        for n in ("alare_l", "cheilion_l", "exocanthion_l"):
            lm[half].pop(n)
    (d / "landmarks.json").write_text(json.dumps(lm))
    from PIL import Image

    rng = np.random.default_rng(5)
    noise = (rng.random((1200, 900, 3)) * 255).astype(np.uint8)  # the detector finds no face here
    (d / "photo.jpg").unlink()
    Image.fromarray(noise).save(d / "photo.png")
    info = align_customer(d, tmp_path / "out")
    assert info["landmarks"]["mode"] == "operator"
    assert any("no face found on the photo" in w and "used alone" in w for w in info["warnings"])
    assert (tmp_path / "out" / "landmarks.auto.json").exists()


def _offset_on_surface(rmi, truth: dict, offset: dict, R: np.ndarray) -> dict:
    """The truth points of the synthetic head rotated by R, those in ``offset`` moved by it (head
    axes, mm: x lateral, y up) and put back on the surface along the head's view axis (+z)."""
    pts = {n: p @ R.T for n, p in truth.items()}
    for n, d in offset.items():
        o = (truth[n] + d + [0.0, 0.0, 50.0]) @ R.T
        pts[n] = rmi.intersects_location([o], [np.array([0.0, 0.0, -1.0]) @ R.T], multiple_hits=False)[0][0]
    return pts


def test_eye_corners_move_to_where_the_fissure_ends():
    """The "canthi" refinement alone, no detector: the synthetic head's eye corners are where
    its lid margins meet (the samples' truth).  Started where the detector puts them on such a
    head (2 mm below, 0.3-2 mm across: measured on the three samples), with the head in an
    arbitrary orientation, each corner lands within issue 13's 2 mm of its truth (the outer
    ones within 1 mm; measured 0.5-0.8 outer, 0.9-1.6 inner) and at least 0.5 mm nearer than it
    started; without the step they stay 2.3-2.6 mm away.  On a sphere (no slit) nothing moves."""
    from scipy.spatial.transform import Rotation

    from wrinkleproc import synthetic
    from wrinkleproc.autolandmarks import face_frame
    from wrinkleproc.embree import intersector
    from wrinkleproc.scanrefine import CANTHI, refine_scan_points

    mesh = synthetic.head_mesh()
    names = [n for n in synthetic.LANDMARKS_XY if n in RECOMMENDED]
    truth = dict(zip(names, synthetic.surface_points(mesh, [synthetic.LANDMARKS_XY[n] for n in names])))
    R = Rotation.from_euler("xyz", [20, -70, 35], degrees=True).as_matrix()
    mesh.vertices = mesh.vertices @ R.T
    # x lateral (subject's right -> left), y up: the detector's offsets on the samples
    offset = {"exocanthion_r": [0.3, -2.1, 0.0], "exocanthion_l": [1.6, -2.0, 0.0],
              "endocanthion_r": [0.5, -1.9, 0.0], "endocanthion_l": [2.0, -1.6, 0.0]}
    rmi = intersector(mesh)
    start = _offset_on_surface(rmi, truth, offset, R)
    frame = face_frame(start, np.array([0.0, 0.0, 1.0]) @ R.T)
    refined = refine_scan_points(mesh, start, frame, rmi, ("canthi",))
    for n in CANTHI:
        before = np.linalg.norm(start[n] - truth[n] @ R.T)
        err = np.linalg.norm(refined.get(n, start[n]) - truth[n] @ R.T)
        assert before > 1.9, (n, before)
        assert err < (1.0 if n.startswith("exo") else 2.0) and err < before - 0.5, (n, err, before)
    _, dist, _ = trimesh.proximity.closest_point(mesh, np.array([refined[k] for k in refined]))
    assert dist.max() < 0.05
    # a sphere the size of a head: no slit between lids, so no corner moves
    ball = trimesh.creation.icosphere(subdivisions=5, radius=90.0)
    pts = {"exocanthion_r": [-45.0, 0.0, 75.0], "endocanthion_r": [-16.0, 0.0, 88.0],
           "endocanthion_l": [16.0, 0.0, 88.0], "exocanthion_l": [45.0, 0.0, 75.0]}
    pts = {n: np.asarray(p, float) * 90.0 / np.linalg.norm(p) for n, p in pts.items()}
    ball_frame = {"lateral": np.array([1.0, 0, 0]), "up": np.array([0, 1.0, 0]), "forward_out": np.array([0, 0, 1.0]),
                  "eye_mm": 90.0}
    assert refine_scan_points(ball, pts, ball_frame, intersector(ball), ("canthi",)) == {}


def test_mouth_corners_move_to_where_the_lip_slit_ends():
    """The "cheilion" step on the synthetic head in an arbitrary orientation: mouth corners
    started 2.5 mm inside the mouth or 2 mm beyond its corner (and 1 mm off its line; 2.2-4.0 mm
    from the truth on the surface) end within 1.2 mm of where the oral fissure ends (the truth),
    at least 1 mm nearer than they started (measured 0.24-0.29 from inside, 0.86-1.06 from
    beyond: the synthetic slit fades 0.5-0.9 mm past its corner); on a ball (no mouth) nothing
    moves."""
    from scipy.spatial.transform import Rotation

    from wrinkleproc import synthetic
    from wrinkleproc.autolandmarks import face_frame
    from wrinkleproc.embree import intersector
    from wrinkleproc.scanrefine import CHEILIA, refine_scan_points

    mesh = synthetic.head_mesh()
    names = [n for n in synthetic.LANDMARKS_XY if n in RECOMMENDED]
    truth = dict(zip(names, synthetic.surface_points(mesh, [synthetic.LANDMARKS_XY[n] for n in names])))
    R = Rotation.from_euler("xyz", [-25, 50, 15], degrees=True).as_matrix()
    mesh.vertices = mesh.vertices @ R.T
    rmi = intersector(mesh)
    start = {n: p @ R.T for n, p in truth.items()}
    for offset in ({"cheilion_r": [2.5, 1.0, 0.0], "cheilion_l": [-2.5, -1.0, 0.0]},
                   {"cheilion_r": [-2.0, -1.0, 0.0], "cheilion_l": [2.0, 1.0, 0.0]}):
        pts = _offset_on_surface(rmi, truth, offset, R)
        frame = face_frame(pts, np.array([0.0, 0.0, 1.0]) @ R.T)
        refined = refine_scan_points(mesh, pts, frame, rmi, ("cheilion",))
        for n in CHEILIA:
            before = np.linalg.norm(pts[n] - start[n])
            err = np.linalg.norm(refined.get(n, pts[n]) - start[n])
            assert before > 2.0 and err < 1.2 and err < before - 1.0, (offset, n, err, before)
    ball = trimesh.creation.icosphere(subdivisions=5, radius=90.0)
    pts = {"cheilion_r": np.array([-25.0, -50.0, 70.0]), "cheilion_l": np.array([25.0, -50.0, 70.0])}
    pts = {n: p * 90.0 / np.linalg.norm(p) for n, p in pts.items()}
    ball_frame = {"lateral": np.array([1.0, 0, 0]), "up": np.array([0, 1.0, 0]), "forward_out": np.array([0, 0, 1.0]),
                  "eye_mm": 90.0}
    assert refine_scan_points(ball, pts, ball_frame, intersector(ball), ("cheilion",)) == {}


def test_fissure_track_follows_the_slit_and_ends_where_it_fades():
    """The two pure steps of the "canthi" refinement on a made-up bend map: a slit that drifts
    one row per column is followed (not the stronger groove 6 rows away), and its end is the
    last column at 0.6 of its starting strength; a slit that never fades gives no end."""
    from wrinkleproc.scanrefine import fissure_end, fissure_track

    bend = np.zeros((20, 12))
    rows = 5 + np.arange(12) // 3           # the slit drifts down slowly
    strength = np.r_[np.full(7, 1.0), 0.7, 0.5, 0.3, 0.2, 0.1]
    bend[rows, np.arange(12)] = strength
    bend[rows[0] + 6:, 4:] = 2.0            # another groove further off, stronger
    found, s = fissure_track(bend, 1)
    assert np.array_equal(found, rows) and np.allclose(s, strength)
    assert fissure_end(s, 4, 0.6) == 7
    assert fissure_end(np.ones(12), 4, 0.6) is None
    assert fissure_end(-np.ones(12), 4, 0.6) is None   # convex everywhere: no slit
