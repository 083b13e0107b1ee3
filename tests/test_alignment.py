"""Alignment of scan and photo: conventions, oracles, real heads with known cameras, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from wrinkleproc.alignment import align
from wrinkleproc.exif import exif_focal_px
from wrinkleproc.pose import perspective_fit, procrustes_fit, umeyama, weak_perspective_fit
from wrinkleproc.camera import Camera, intrinsics, orbit_camera, rotation_angle_deg
from wrinkleproc.errors import InputError
from wrinkleproc.landmarks import MIRROR, MULTIPIE68, NAMES, pairs
from wrinkleproc.projection import front_hits, project_points, resample_polyline

FIXTURES = Path(__file__).parent / "fixtures" / "alignment"
W = 640
EYE_PX = 260.0  # outer eye corners this far apart in the test renders (a portrait framing)
NOISE_PX = 1.5


def random_rotation(rng) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.random(random_state=rng).as_matrix()


# -------------------------------------------------------------------------------------- heads


def _hrtf(shared_meshes):
    m = trimesh.load(shared_meshes / "hrtf_head.ply", force="mesh", process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    doc = json.loads((FIXTURES / "hrtf_head_landmarks.json").read_text())
    names = [n for n in NAMES if n in doc["scan"]]
    return m, names, np.array([doc["scan"][n] for n in names]), (1, 0, 0), (0, 0, 1)


def _ict(shared_meshes):
    m = trimesh.load(shared_meshes / "ict_generic_neutral_mesh.obj", force="mesh", process=False)
    m.merge_vertices(merge_tex=True, merge_norm=True)
    m.apply_scale(10.0)  # cm -> mm
    lm = json.loads((shared_meshes / "ict_landmarks_multipie68.json").read_text())
    names = [n for n in NAMES if n in MULTIPIE68]
    return m, names, np.array([lm["xyz"][MULTIPIE68[n]] for n in names]) * 10.0, (0, 0, 1), (0, 1, 0)


@pytest.fixture(scope="module")
def heads(shared_meshes):
    return {"hrtf_head": _hrtf(shared_meshes), "ict_head": _ict(shared_meshes)}


def true_camera(X, front, up, yaw, f_mul):
    f = f_mul * W
    return orbit_camera(X.mean(0), f * 95.0 / EYE_PX, yaw, front=front, up=up, focal_px=f, width=W, height=W)


def strokes_on_render(cam, names, X):
    """Forehead line, crow's foot, nasolabial fold, drawn in the render relative to the landmarks (px)."""
    P = dict(zip(names, cam.project(X)))
    ed = np.linalg.norm(P["exocanthion_l"] - P["exocanthion_r"])
    mid = 0.5 * (P["endocanthion_r"] + P["endocanthion_l"])
    fore = np.array([[P["exocanthion_r"][0], mid[1] - 0.35 * ed], [mid[0], mid[1] - 0.4 * ed],
                     [P["exocanthion_l"][0], mid[1] - 0.35 * ed]])
    crow = np.array([P["exocanthion_l"] + [0.05 * ed, 0], P["exocanthion_l"] + [0.2 * ed, 0.1 * ed]])
    naso = np.array([P["alare_r"] + [-0.05 * ed, 0], P["cheilion_r"] + [-0.08 * ed, 0]])
    return {"forehead": fore, "crows_feet_l": crow, "nasolabial_r": naso}


# -------------------------------------------------------------------------------------- conventions


def test_umeyama_convention_pinned():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(13, 3)) * 40
    R = random_rotation(rng)
    Y = 2.5 * X @ R.T + [10, -4, 7]  # target = s R x + t (column vectors)
    s, Rf, t = umeyama(X, Y)
    assert np.isclose(s, 2.5) and np.allclose(Rf, R, atol=1e-10) and np.allclose(t, [10, -4, 7])
    # a mirrored target: plain V·Uᵀ would return a reflection; the fix keeps det = +1
    Ym = Y * [1, 1, -1]
    s2, R2, _ = umeyama(X, Ym)
    assert np.isclose(np.linalg.det(R2), 1.0)
    _, R3, _ = umeyama(X, Ym, allow_reflection=True)
    assert np.isclose(np.linalg.det(R3), -1.0)


def test_umeyama_and_procrustes_agree_with_skimage():
    from skimage.transform import SimilarityTransform

    rng = np.random.default_rng(4)
    X = rng.normal(size=(15, 3)) * 30
    Y = 1.7 * X @ random_rotation(rng).T + rng.normal(size=3) * 50 + rng.normal(size=(15, 3)) * 2.0
    tf = SimilarityTransform.from_estimate(X, Y)
    s, R, t = umeyama(X, Y)
    ours = np.eye(4)
    ours[:3, :3] = s * R
    ours[:3, 3] = t
    assert np.allclose(ours, tf.params, atol=1e-9)
    # the paper's Procrustes = similarity onto the photo padded with z = 0
    photo = rng.uniform(100, 500, (15, 2))
    tf2 = SimilarityTransform.from_estimate(X, np.column_stack([photo, np.zeros(15)]))
    s, R, t = procrustes_fit(photo, X)
    assert np.allclose(s * R, tf2.params[:3, :3], atol=1e-9) and np.allclose(t, tf2.params[:3, 3], atol=1e-7)


def test_weak_perspective_exact_and_against_opencv_far_camera():
    import cv2

    rng = np.random.default_rng(5)
    X = rng.normal(size=(13, 3)) * [40, 50, 20]
    R = random_rotation(rng)
    s, t = 2.4, np.array([320.0, 300.0])
    photo = s * X @ R[:2].T + t
    s_f, R_f, t_f = weak_perspective_fit(photo, X)
    assert np.isclose(s_f, s) and rotation_angle_deg(R_f, R) < 1e-6 and np.allclose(t_f, t)
    # oracle: OpenCV's PnP on a camera so far away it is (almost) orthographic
    f, dist = 2.4e5, 1e5
    cam = Camera(intrinsics(f, W, W), R, np.array([(t[0] - W / 2) / s, (t[1] - W / 2) / s, dist]), W, W)
    px = cam.project(X)
    ok, rvec, _ = cv2.solvePnP(X.reshape(-1, 1, 3), px.reshape(-1, 1, 2), cam.K, None, flags=cv2.SOLVEPNP_EPNP)
    s_w, R_w, _ = weak_perspective_fit(px, X)
    assert rotation_angle_deg(R_w, cv2.Rodrigues(rvec)[0]) < 0.05
    assert abs(s_w - f / dist) < 1e-3 * s


def test_perspective_noise_free_matches_truth_and_opencv_epnp():
    import cv2

    rng = np.random.default_rng(6)
    X = rng.normal(size=(13, 3)) * [40, 50, 25]
    cam = orbit_camera([0, 0, 0], 350, 25, 10, front=(0, 0, 1), up=(0, 1, 0), focal_px=W, width=W, height=W)
    px = cam.project(X)
    R, t = perspective_fit(px, X, cam.K)
    assert rotation_angle_deg(R, cam.R) < 1e-4 and np.allclose(t, cam.t, atol=1e-3)
    ok, rvec, tvec = cv2.solvePnP(X.reshape(-1, 1, 3), px.reshape(-1, 1, 2), cam.K, None, flags=cv2.SOLVEPNP_EPNP)
    assert rotation_angle_deg(R, cv2.Rodrigues(rvec)[0]) < 1e-3


# -------------------------------------------------------------------------------------- real heads


CASES = [(head, yaw, f) for head in ("hrtf_head", "ict_head") for yaw in (0, 20, 35) for f in (1, 3)]


@pytest.fixture(scope="module")
def real_head_runs(heads):
    """Every case: known perspective camera, landmarks projected with 1.5 px noise (three
    draws), ``auto`` alignment, strokes drawn on the render carried onto the scan.  f = W is
    the default focal (no EXIF); for f = 3W the focal is given as EXIF would give it.
    Returns {case: {"methods", "rot_deg", "rms_px", "err_mm" (pooled stroke-point errors)}}."""
    runs = {}
    for head, yaw, f_mul in CASES:
        mesh, names, X, front, up = heads[head]
        cam = true_camera(X, front, up, yaw, f_mul)
        dense = np.vstack([resample_polyline(s, 1.0) for s in strokes_on_render(cam, names, X).values()])
        o, d = cam.rays(dense)
        f_true, p_true = front_hits(mesh, o, d)
        assert (f_true >= 0).mean() > 0.95
        run = {"methods": [], "rot_deg": [], "rms_px": [], "err_mm": []}
        for seed in range(3):  # three noise draws: the statistic, not one lucky draw
            rng = np.random.default_rng(1000 * yaw + 10 * f_mul + seed)
            photo = cam.project(X) + rng.normal(0, NOISE_PX, (len(X), 2))
            res = align(photo, X, names, (W, W), focal_px=None if f_mul == 1 else f_mul * W, focal_source="exif")
            run["methods"].append(res.method)
            run["rot_deg"].append(rotation_angle_deg(res.rotation, cam.R))
            run["rms_px"].append(res.rms_px)
            f_est, p_est = project_points(mesh, res, dense)
            ok = (f_true >= 0) & (f_est >= 0)
            run["err_mm"].append(np.linalg.norm(p_est[ok] - p_true[ok], axis=1))
        run["err_mm"] = np.concatenate(run["err_mm"])
        runs[(head, yaw, f_mul)] = run
    return runs


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("head,yaw,f_mul", CASES)
def test_auto_recovers_rotation_within_2_degrees(real_head_runs, head, yaw, f_mul):
    run = real_head_runs[(head, yaw, f_mul)]
    assert set(run["methods"]) == {"perspective"}
    assert max(run["rot_deg"]) < 2.0, run["rot_deg"]
    assert max(run["rms_px"]) < 3 * NOISE_PX


@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("head", ["hrtf_head", "ict_head"])
def test_strokes_land_on_their_true_surface_points(real_head_runs, head):
    """Median 0.5 mm / p95 1.5 mm over all strokes of all yaws and focals of a head.  One
    case alone is noise-limited (per-case medians measured 0.2-0.7 mm at 1.5 px noise and
    260 px eye distance), so each case gets a looser bound."""
    cases = {k: v for k, v in real_head_runs.items() if k[0] == head}
    e = np.concatenate([v["err_mm"] for v in cases.values()])
    assert np.median(e) < 0.5, f"median {np.median(e):.2f} mm"
    assert np.percentile(e, 95) < 1.5, f"p95 {np.percentile(e, 95):.2f} mm"
    for k, v in cases.items():
        assert np.median(v["err_mm"]) < 1.0 and np.percentile(v["err_mm"], 95) < 2.0, k


@pytest.mark.shared
def test_auto_without_exif_on_a_long_lens_picks_weak_perspective(heads):
    """f = 3W but no EXIF and no focal estimate (the fallback when the landmarks do not
    determine the focal): perspective at the assumed f = W fits worse, auto says so."""
    mesh, names, X, front, up = heads["hrtf_head"]
    cam = true_camera(X, front, up, 20, 3)
    photo = cam.project(X) + np.random.default_rng(7).normal(0, NOISE_PX, (len(X), 2))
    res = align(photo, X, names, (W, W), estimate_focal_length=False)
    assert res.method == "weak_perspective" and "weak perspective fits better" in res.reason
    assert rotation_angle_deg(res.rotation, cam.R) < 4.0  # measured ~2 deg: weaker than with EXIF
    assert set(res.candidates) == {"perspective", "weak_perspective"}


@pytest.mark.shared
@pytest.mark.parametrize("yaw", [20, 35])
def test_procrustes_does_not_recover_yaw(heads, yaw):
    """The paper's Procrustes (photo padded with z = 0) flattens the face onto the image plane:
    on a turned head the recovered yaw falls far short.  Documented, not hidden."""
    mesh, names, X, front, up = heads["hrtf_head"]
    cam = true_camera(X, front, up, yaw, 3)
    photo = cam.project(X)  # noise-free: the error is the model's
    frontal = true_camera(X, front, up, 0, 3)
    pro = align(photo, X, names, (W, W), method="procrustes", check=False)
    wp = align(photo, X, names, (W, W), method="weak_perspective", check=False)
    yaw_pro = rotation_angle_deg(pro.rotation, frontal.R)
    assert rotation_angle_deg(pro.rotation, cam.R) > 0.3 * yaw  # far from the truth
    assert yaw_pro < 0.7 * yaw  # most of the turn is missing
    assert rotation_angle_deg(wp.rotation, cam.R) < 2.0  # weak perspective recovers it
    assert pro.rms_px > 3 * wp.rms_px


@pytest.mark.shared
def test_procrustes_is_fine_on_a_frontal_photo(heads):
    mesh, names, X, front, up = heads["hrtf_head"]
    cam = true_camera(X, front, up, 0, 3)
    pro = align(cam.project(X), X, names, (W, W), method="procrustes", check=False)
    assert rotation_angle_deg(pro.rotation, cam.R) < 3.0


# -------------------------------------------------------------------------------------- astronaut


@pytest.mark.shared
def test_astronaut_portrait_aligns_to_a_dev_head_and_overlay_is_written(heads, tmp_path):
    import skimage.data
    from PIL import Image

    from wrinkleproc.overlay import draw_overlay, save_overlay
    from wrinkleproc.projection import project_strokes

    mesh, names_all, X_all, *_ = heads["ict_head"]
    photo_lm = json.loads((FIXTURES / "astronaut_landmarks.json").read_text())["photo"]
    names, photo, scan = pairs({"photo": photo_lm, "scan": dict(zip(names_all, X_all.tolist()))})
    assert len(names) >= 13
    img = skimage.data.astronaut()
    # a different person (smiling, the scan is neutral): the limits are relaxed to 10% RMS and
    # 15% per landmark (her smiling mouth corners sit 11-12% away from the neutral scan's)
    res = align(photo, scan, names, (img.shape[1], img.shape[0]),
                config={"alignment": {"max_rms_pct_eye": 10.0, "max_landmark_pct_eye": 15.0}})
    assert res.rms_pct_eye < 10.0
    assert np.dot(res.view_dir, [0, 0, 1]) < -0.8  # the camera looks at the face (ICT faces +z)
    wr = [{"id": "forehead_1", "points": [[200, 75], [225, 72], [250, 75]]}]
    pr = project_strokes(mesh, res, wr)
    assert pr.fraction_lost["forehead_1"] == 0.0
    out = tmp_path / "overlay.png"
    save_overlay(out, draw_overlay(img, res, mesh, wr, pr))
    ov = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert ov.shape == img.shape
    # landmarks (green) drawn where they were placed, the scan outline (cyan) around the face
    g = np.array(photo_lm["exocanthion_r"])
    ring = ov[g[1] - 4:g[1] + 5, g[0] - 4:g[0] + 5]
    assert np.any((ring[..., 1] > 150) & (ring[..., 0] < 120) & (ring[..., 2] < 120))
    cyan = (ov[..., 0] < 60) & (ov[..., 1] > 180) & (ov[..., 2] > 220)
    assert cyan.sum() > 300
    assert np.abs(ov - img.astype(int)).sum() > 0


# -------------------------------------------------------------------------------------- bad input


def _frontal(heads):
    mesh, names, X, front, up = heads["hrtf_head"]
    cam = true_camera(X, front, up, 10, 1)
    return names, cam.project(X), X


def _codes(exc):
    return {p.code for p in exc.value.problems}


@pytest.mark.shared
def test_collinear_landmarks_rejected(heads):
    names, photo, X = _frontal(heads)
    line = photo.copy()
    line[:, 1] = 300 + 0.001 * line[:, 0]
    with pytest.raises(InputError) as ei:
        align(line, X, names, (W, W), customer="c1")
    assert "collinear-landmarks-photo" in _codes(ei) and "one line" in str(ei.value)


@pytest.mark.shared
def test_duplicated_landmarks_rejected(heads):
    names, photo, X = _frontal(heads)
    dup = photo.copy()
    i, j = names.index("cheilion_r"), names.index("cheilion_l")
    dup[j] = dup[i] + 0.5
    with pytest.raises(InputError) as ei:
        align(dup, X, names, (W, W), customer="c1")
    assert "duplicate-landmarks-photo" in _codes(ei)
    assert "cheilion_r and cheilion_l" in str(ei.value)


@pytest.mark.shared
def test_mirrored_landmark_set_rejected(heads):
    names, photo, X = _frontal(heads)
    swapped = [MIRROR[n] for n in names]  # the annotator swapped left and right in the photo
    idx = [names.index(n) for n in swapped]
    for method in ("auto", "weak_perspective", "perspective", "procrustes"):
        with pytest.raises(InputError) as ei:
            align(photo[idx], X, names, (W, W), method=method, customer="c1")
        assert _codes(ei) & {"mirrored-landmarks", "alignment-residual"}, method
        assert "c1/landmarks.json" in str(ei.value)


@pytest.mark.shared
def test_mirrored_scan_landmarks_rejected(heads):
    names, photo, X = _frontal(heads)
    idx = [names.index(MIRROR[n]) for n in names]
    with pytest.raises(InputError) as ei:
        align(photo, X[idx], names, (W, W))
    assert _codes(ei) & {"mirrored-landmarks-scan", "mirrored-landmarks", "alignment-residual"}


@pytest.mark.shared
def test_bad_landmark_named_in_rejection(heads):
    names, photo, X = _frontal(heads)
    bad = photo.copy()
    bad[names.index("pogonion")] += [0, 110]  # placed on the neck
    with pytest.raises(InputError) as ei:
        align(bad, X, names, (W, W))
    assert "alignment-residual" in _codes(ei)
    msg = ei.value.problems[-1].message
    assert "worst: pogonion" in msg


@pytest.mark.shared
def test_too_few_landmarks_rejected(heads):
    names, photo, X = _frontal(heads)
    with pytest.raises(InputError) as ei:
        align(photo[:3], X[:3], names[:3], (W, W))
    assert _codes(ei) == {"too-few-landmarks"}


@pytest.mark.shared
def test_scan_units_warning(heads):
    names, photo, X = _frontal(heads)
    res = align(photo, X / 10.0, names, (W, W))  # a scan in cm declared as mm
    (w,) = [p for p in res.warnings if p.code == "scan-units-suspect"]
    assert "cm" in w.message and w.severity == "warning"
    assert not [p for p in align(photo, X, names, (W, W)).warnings if p.code == "scan-units-suspect"]


# -------------------------------------------------------------------------------------- EXIF, files, CLI


def _jpeg_with_focal35(path, size, f35):
    from PIL import Image

    im = Image.new("RGB", size, (128, 128, 128))
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = f35  # FocalLengthIn35mmFilm
    im.save(path, format="JPEG", exif=exif)


def test_exif_focal_from_35mm_equivalent(tmp_path):
    p = tmp_path / "photo.jpg"
    _jpeg_with_focal35(p, (600, 400), 50)
    f = exif_focal_px(p)
    assert f == pytest.approx(50 * np.hypot(600, 400) / 43.27, rel=1e-6)
    q = tmp_path / "plain.png"
    from PIL import Image

    Image.new("RGB", (10, 10)).save(q)
    assert exif_focal_px(q) is None


SAMPLES = Path(__file__).resolve().parents[1] / "samples"


@pytest.mark.parametrize("cid", ["alice-frontal", "bruno-turned", "chen-close"])
def test_exif_focal_of_the_samples_is_the_true_camera_focal(cid):
    """The samples' photos carry FocalLength x FocalPlaneXResolution (unit cm), as cameras write them; the
    focal length read from them is the rendering camera's (samples/truth)."""
    truth = json.loads((SAMPLES / "truth" / f"{cid}.json").read_text())
    assert exif_focal_px(SAMPLES / "queue" / cid / "photo.jpg") == pytest.approx(truth["camera"]["K"][0][0], rel=1e-6)


def _jpeg_with_focal_plane(path, size, *, focal_mm, pitch_mm, unit, exif_size=None):
    """A JPEG whose EXIF gives the focal length in mm and the sensor's pixel density in ``unit``
    (FocalPlaneResolutionUnit 2 inch, 3 cm, 4 mm, 5 um) for pixels ``pitch_mm`` wide."""
    from fractions import Fraction

    from PIL import Image
    from PIL.TiffImagePlugin import IFDRational

    per_unit = {2: 25.4, 3: 10.0, 4: 1.0, 5: 1e-3}[unit] / pitch_mm  # pixels per unit length
    fr = Fraction(per_unit).limit_denominator(1_000_000)
    exif = Image.Exif()
    ifd = exif.get_ifd(0x8769)
    ifd[0x920A] = IFDRational(int(focal_mm * 100), 100)  # FocalLength
    ifd[0xA20E] = ifd[0xA20F] = IFDRational(fr.numerator, fr.denominator)  # FocalPlaneX/YResolution
    ifd[0xA210] = unit
    ifd[0xA002], ifd[0xA003] = exif_size or size  # ExifImageWidth/Height: the size at capture
    Image.new("RGB", size, (128, 128, 128)).save(path, format="JPEG", exif=exif)


@pytest.mark.parametrize("unit", [2, 3, 4, 5])
def test_exif_focal_from_focal_plane_resolution_in_every_unit(tmp_path, unit):
    """35 mm lens, 4 um pixels: 8750 px, whatever unit the camera states its sensor density in."""
    p = tmp_path / "photo.jpg"
    _jpeg_with_focal_plane(p, (1200, 900), focal_mm=35.0, pitch_mm=0.004, unit=unit)
    assert exif_focal_px(p) == pytest.approx(35.0 / 0.004, rel=1e-6)


def test_exif_focal_follows_a_resized_photo(tmp_path):
    """Taken at 4000 x 3000 (EXIF), delivered at 1000 x 750: the focal length in px is a quarter."""
    p = tmp_path / "photo.jpg"
    _jpeg_with_focal_plane(p, (1000, 750), focal_mm=35.0, pitch_mm=0.004, unit=4, exif_size=(4000, 3000))
    assert exif_focal_px(p) == pytest.approx(35.0 / 0.004 / 4, rel=1e-6)
    q = tmp_path / "portrait.jpg"  # the same photo delivered upright (EXIF says landscape)
    _jpeg_with_focal_plane(q, (750, 1000), focal_mm=35.0, pitch_mm=0.004, unit=4, exif_size=(4000, 3000))
    assert exif_focal_px(q) == pytest.approx(35.0 / 0.004 / 4, rel=1e-6)


def test_alignment_uses_the_exif_focal_and_says_so(tmp_path):
    """README: perspective PnP with the focal length from EXIF. A sample customer (alice's photo and
    landmarks, a low-resolution scan of the same head): alignment.json says focal_source exif with the true
    focal; the same photo without EXIF falls back to the default focal and says that instead."""
    from PIL import Image

    from tests.helpers import small_folder, small_scan_bytes
    from wrinkleproc.alignment import align_customer

    truth = json.loads((SAMPLES / "truth" / "alice-frontal.json").read_text())
    f_true = truth["camera"]["K"][0][0]
    folder = small_folder(tmp_path / "kim-01", small_scan_bytes())
    align_customer(folder, tmp_path / "exif")
    al = json.loads((tmp_path / "exif" / "alignment.json").read_text())
    assert al["focal_source"] == "exif" and al["focal_px"] == pytest.approx(f_true, rel=1e-6)
    assert al["method"] == "perspective" and "exif" in al["reason"]
    with Image.open(folder / "photo.jpg") as im:
        im.convert("RGB").save(folder / "photo.jpg", format="JPEG", quality=95)  # no EXIF
    align_customer(folder, tmp_path / "plain")
    al2 = json.loads((tmp_path / "plain" / "alignment.json").read_text())
    assert al2["focal_source"] != "exif" and "exif" not in str(al2["reason"]).lower()
    if al2["focal_source"].startswith("default"):
        assert al2["focal_px"] == pytest.approx(1200)  # the default: max(width, height)
    else:  # estimated from the landmarks (when well conditioned): nearer the truth than the default
        assert al2["focal_source"] == "estimated from the landmarks", al2["focal_source"]
        assert abs(al2["focal_px"] - f_true) < abs(1200 - f_true), (al2["focal_px"], f_true)


def _customer(tmp_path, heads, *, strokes=None, yaw=20):
    from PIL import Image

    from wrinkleproc.render import render

    mesh, names, X, front, up = heads["hrtf_head"]
    cam = true_camera(X, front, up, yaw, 1)
    d = tmp_path / "c007"
    d.mkdir()
    Image.fromarray(render(mesh, cam).image).save(d / "photo.png")
    (d / "landmarks.json").write_text(json.dumps({
        "photo": {n: p.tolist() for n, p in zip(names, cam.project(X))},
        "scan": {n: (x / 10.0).tolist() for n, x in zip(names, X)},  # the scan file is in cm
    }))
    if strokes is None:
        strokes = [{"id": k, "points": v.tolist()} for k, v in strokes_on_render(cam, names, X).items()]
    (d / "strokes.json").write_text(json.dumps({"wrinkles": strokes}))
    scan = mesh.copy()
    scan.apply_scale(0.1)
    scan.export(d / "scan.ply")
    return d


@pytest.mark.shared
def test_align_customer_writes_outputs(tmp_path, heads):
    from wrinkleproc.cli import main

    d = _customer(tmp_path, heads)
    out = tmp_path / "out"
    assert main(["align", str(d), str(out), "--scan-units", "cm"]) == 0
    al = json.loads((out / "alignment.json").read_text())
    assert al["method"] == "perspective" and al["rms_px"] < 1.0 and len(al["residuals_px"]) == 15
    s3 = json.loads((out / "strokes3d.json").read_text())
    assert s3["units"] == "mm" and [w["id"] for w in s3["wrinkles"]] == ["forehead", "crows_feet_l", "nasolabial_r"]
    for w in s3["wrinkles"]:
        assert {"id", "points3d", "depth_mm", "width_mm", "alpha", "A", "B", "bulge", "profile"} <= set(w)
        assert np.asarray(w["points3d"]).shape[1] == 3
    assert (out / "overlay.png").stat().st_size > 1000
    assert not list(out.glob(".tmp-*"))


@pytest.mark.shared
def test_align_command_takes_the_scan_units_from_order_yaml(tmp_path, heads):
    """The scan is in cm: `wrinkleproc align` without --scan-units reads order.yaml's
    scan_units as the pipeline does (it read mm: strokes 10x too small, or a folder rejected
    for landmarks under 1 mm apart); --scan-units still overrides it."""
    from wrinkleproc.cli import main

    d = _customer(tmp_path, heads)
    (d / "order.yaml").write_text("printer: mjf_pa12\nheight_mm: 120\nscan_units: cm\n")
    runs = {}
    for tag, extra in (("order", []), ("cm", ["--scan-units", "cm"]), ("mm", ["--scan-units", "mm"])):
        out = tmp_path / tag
        main(["align", str(d), str(out)] + extra)
        s3 = json.loads((out / "strokes3d.json").read_text()) if (out / "strokes3d.json").exists() else None
        runs[tag] = [np.asarray(w["points3d"]) for w in s3["wrinkles"]] if s3 else None
    assert runs["order"] is not None and runs["cm"] is not None
    for a, b in zip(runs["order"], runs["cm"]):
        assert a.shape == b.shape and np.allclose(a, b), "order.yaml's cm not applied"
    assert runs["mm"] is None or not np.allclose(runs["mm"][0].mean(0), runs["cm"][0].mean(0), atol=1.0)


@pytest.mark.shared
def test_align_customer_rejection_is_a_message_not_a_traceback(tmp_path, heads, capsys):
    from wrinkleproc.cli import main

    d = _customer(tmp_path, heads, strokes=[{"id": "on_the_wall", "points": [[5, 5], [80, 10]]}])
    out = tmp_path / "out"
    assert main(["align", str(d), str(out), "--scan-units", "cm"]) == 2  # rejected input
    err = capsys.readouterr().err
    assert "c007/strokes.json: wrinkle on_the_wall misses the scan entirely" in err and "Traceback" not in err
    assert (out / "overlay.png").exists() and not (out / "strokes3d.json").exists()


# -------------------------------------------------------------------------------------- focal, outliers, one landmark


def test_focal_estimated_when_the_landmarks_determine_it():
    """Noise-free pinhole projection of a face-sized point set from 35 cm: the focal comes back
    exactly and is well conditioned; from 20 m (no perspective left) it is not, and align
    falls back to max(width, height) as before."""
    from wrinkleproc.pose import estimate_focal

    rng = np.random.default_rng(11)
    X = rng.normal(size=(15, 3)) * [40, 50, 25]
    near = orbit_camera([0, 0, 0], 350, 20, 5, front=(0, 0, 1), up=(0, 1, 0), focal_px=900, width=W, height=W)
    est = estimate_focal(near.project(X), X, (W, W))
    assert est["well_conditioned"] and abs(est["focal_px"] / 900 - 1) < 1e-3, est
    far = orbit_camera([0, 0, 0], 20000, 20, 5, front=(0, 0, 1), up=(0, 1, 0), focal_px=900 * 57, width=W, height=W)
    photo = far.project(X) + rng.normal(0, NOISE_PX, (15, 2))
    est = estimate_focal(photo, X, (W, W))
    assert not est["well_conditioned"], est
    res = align(photo, X, [f"p{i}" for i in range(15)], (W, W), check=False)
    assert res.focal_estimate is not None and not res.focal_estimate["well_conditioned"]
    assert res.method == "weak_perspective" or res.focal_px == W


@pytest.mark.slow
@pytest.mark.shared
def test_estimated_focal_improves_stroke_placement_on_a_long_lens(heads):
    """f = 3W, no EXIF, 1.5 px noise on 13 landmarks: with the focal estimated (when well
    conditioned) the strokes land closer to the truth than with today's default focal."""
    mesh, names, X, front, up = heads["hrtf_head"]
    e_est, e_def = [], []
    for yaw in (0, 20):
        cam = true_camera(X, front, up, yaw, 3)
        dense = np.vstack([resample_polyline(s, 1.0) for s in strokes_on_render(cam, names, X).values()])
        o, d = cam.rays(dense)
        f_true, p_true = front_hits(mesh, o, d)
        for seed in range(3):
            photo = cam.project(X) + np.random.default_rng(50 + seed).normal(0, NOISE_PX, (len(X), 2))
            for est, out in ((True, e_est), (False, e_def)):
                res = align(photo, X, names, (W, W), estimate_focal_length=est)
                f_e, p_e = project_points(mesh, res, dense)
                ok = (f_true >= 0) & (f_e >= 0)
                out.append(np.linalg.norm(p_e[ok] - p_true[ok], axis=1))
    assert np.median(np.concatenate(e_est)) < np.median(np.concatenate(e_def))


@pytest.mark.shared
def test_one_landmark_far_off_is_rejected_although_the_rms_passes(heads):
    """One landmark 17 % of the eye distance off: RMS under the 6 % limit, rejected by the
    per-landmark limit (10 %), naming it."""
    names, photo, X = _frontal(heads)
    eye = np.linalg.norm(photo[names.index("exocanthion_l")] - photo[names.index("exocanthion_r")])
    bad = photo.copy()
    bad[names.index("alare_l")] += [0.17 * eye, 0]
    res = align(bad, X, names, (W, W), check=False)
    assert res.rms_pct_eye < 6.0  # today's limit alone would pass it
    with pytest.raises(InputError) as ei:
        align(bad, X, names, (W, W))
    assert _codes(ei) == {"alignment-landmark-residual"}
    assert "alare_l" in ei.value.problems[0].message


@pytest.mark.shared
def test_robust_fit_ignores_outlier_correspondences(heads):
    """Dense correspondences (random surface points) with 10 % gross outliers: the robust fit
    recovers the camera within 0.5 degrees; the plain fit does not."""
    mesh, names, X, front, up = heads["hrtf_head"]
    cam = true_camera(X, front, up, 20, 1)
    rng = np.random.default_rng(12)
    c = cam.project(X).mean(0)
    grid = c + rng.uniform(-120, 120, (600, 2))
    o, d = cam.rays(grid)
    f, S = front_hits(mesh, o, d)
    S = S[f >= 0][:400]
    P = cam.project(S) + rng.normal(0, 1.0, (len(S), 2))
    out = rng.choice(len(S), 40, replace=False)
    P[out] += rng.normal(0, 60, (40, 2))
    kw = dict(check=False, focal_px=float(W), report=(names, cam.project(X), X))
    plain = align(P, S, [f"d{i}" for i in range(len(S))], (W, W), **kw)
    robust = align(P, S, [f"d{i}" for i in range(len(S))], (W, W), robust=True, **kw)
    assert rotation_angle_deg(robust.rotation, cam.R) < 0.5
    assert rotation_angle_deg(plain.rotation, cam.R) > rotation_angle_deg(robust.rotation, cam.R)
    assert robust.dense["inliers"] <= len(S) - 35
    assert robust.names == names and robust.rms_px < 2.0
