"""MediaPipe Face Mesh (468 points) and BlazeFace, run by ai-edge-litert (no mediapipe).

The two model files (Apache-2.0) come from the **mediapipe 0.10.21 wheel on PyPI**, the
last release that ships them inside its wheel (``docs/landmarks.md``).  They are never
committed to the repository and never downloaded from a model hub:

1. :func:`ensure_models` looks in the cache (``$WRINKLEPROC_MODEL_DIR``, default
   ``$XDG_CACHE_HOME/wrinkleproc/models`` = ``~/.cache/wrinkleproc/models``) and checks
   each file's size and sha256;
2. when a file is missing it takes the wheel from ``$WRINKLEPROC_MEDIAPIPE_WHEEL`` (a wheel
   copied by hand onto an offline machine) or runs ``pip download --no-deps
   mediapipe==0.10.21`` (the ordinary client, about 36 MB, once), extracts the two files,
   checks their sha256 and writes them atomically into the cache.  Offline once cached.
3. when neither works it raises :class:`ModelUnavailable` with what to do.

``wrinkleproc models`` does the same from the command line (run it after the install).

Pre- and post-processing follow MediaPipe's CPU graphs (``face_detection_short_range`` and
``face_landmark_front``): the detector sees the photo padded to a square, 128 x 128, RGB in
[-1, 1]; 896 SSD anchors; weighted non-maximum suppression.  The face mesh sees a 192 x 192
crop, RGB in [0, 1], centred on the face, rotated so that the eye line is horizontal, side
1.5 x the face box; it is run a second time on the crop its own first landmarks define.
Images are RGB (OpenCV decodes BGR: convert first).
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import os
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from wrinkleproc.errors import Problem, WrinkleprocError, report_problems

log = logging.getLogger(__name__)

MEDIAPIPE_VERSION = "0.10.21"

#: file name -> (path inside the wheel, size in bytes, sha256)
MODEL_FILES: dict[str, tuple[str, int, str]] = {
    "face_landmark.tflite": (
        "mediapipe/modules/face_landmark/face_landmark.tflite", 1_242_398,
        "1055cb9d4a9ca8b8c688902a3a5194311138ba256bcc94e336d8373a5f30c814"),
    "face_detection_short_range.tflite": (
        "mediapipe/modules/face_detection/face_detection_short_range.tflite", 229_714,
        "bbff11cebd1eb27a1e004cae0b0e63ec8c551cbf34a4451148b4908b8db3eca8"),
}

#: Wheels tried by ``pip download`` in turn (the model files are identical in every one).
#: The interpreter tag is fixed so that any Python can fetch them; nothing is installed.
_WHEEL_TARGETS: tuple[tuple[str, str], ...] = (
    ("3.11", "manylinux_2_28_x86_64"),
    ("3.12", "manylinux_2_28_x86_64"),
    ("3.11", "macosx_11_0_arm64"),
)

DETECTOR_SIZE = 128
MESH_SIZE = 192
N_POINTS = 468
#: BlazeFace keypoints: subject's right eye, left eye, nose tip, mouth centre, right ear, left ear
KEYPOINTS = ("eye_r", "eye_l", "nose", "mouth", "ear_r", "ear_l")
#: Face-mesh indices of the outer eye corners (subject's right, left): the re-crop's eye line
EYE_LINE = (33, 263)


class ModelUnavailable(WrinkleprocError):
    """The face landmark model files are not cached and could not be fetched."""

    status = "rejected"


def model_dir() -> Path:
    """Where the model files are cached (outside the repository)."""
    env = os.environ.get("WRINKLEPROC_MODEL_DIR")
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "wrinkleproc" / "models" / f"mediapipe-{MEDIAPIPE_VERSION}"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _good(path: Path, name: str) -> bool:
    _, size, digest = MODEL_FILES[name]
    try:
        if path.stat().st_size != size:
            return False
        return _sha256(path.read_bytes()) == digest
    except OSError:
        return False


def _extract(wheel: Path, dest: Path, names: list[str]) -> list[str]:
    """Copy ``names`` out of ``wheel`` into ``dest`` after checking their sha256; returns the
    names whose checksum did not match."""
    bad = []
    with zipfile.ZipFile(wheel) as zf:
        for name in names:
            inner, _, digest = MODEL_FILES[name]
            data = zf.read(inner)
            if _sha256(data) != digest:
                bad.append(name)
                continue
            dest.mkdir(parents=True, exist_ok=True)
            tmp = dest / f".{name}.{os.getpid()}.tmp"
            tmp.write_bytes(data)
            os.replace(tmp, dest / name)
    return bad


def _pip_download(tmp: Path, timeout_s: float) -> tuple[Path | None, str]:
    """``pip download`` the mediapipe wheel into ``tmp``; (wheel path or None, pip's last words)."""
    last = ""
    for pyver, plat in _WHEEL_TARGETS:
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:", "--quiet",
               "--disable-pip-version-check", "--python-version", pyver, "--platform", plat,
               f"mediapipe=={MEDIAPIPE_VERSION}", "-d", str(tmp)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None, f"pip download timed out after {timeout_s:.0f} s"
        except OSError as exc:
            return None, f"pip could not be run ({exc})"
        wheels = sorted(tmp.glob("mediapipe-*.whl"))
        if proc.returncode == 0 and wheels:
            return wheels[0], ""
        last = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [f"exit {proc.returncode}"]
        last = last[0]
    return None, last


def ensure_models(*, fetch: bool = True, timeout_s: float = 300.0) -> Path:
    """The cache folder holding both model files, checked; fetches them once when allowed.

    Raises :class:`ModelUnavailable` (naming the cache folder and what to do) when a file is
    missing or corrupt and cannot be fetched.
    """
    dest = model_dir()
    missing = [n for n in MODEL_FILES if not _good(dest / n, n)]
    if not missing:
        return dest
    reason = ""
    wheel_env = os.environ.get("WRINKLEPROC_MEDIAPIPE_WHEEL")
    try:
        if wheel_env:
            bad = _extract(Path(wheel_env).expanduser(), dest, missing)
            reason = f"{wheel_env}: checksum mismatch for {', '.join(bad)}" if bad else ""
        elif fetch:
            print(f"wrinkleproc: fetching the face landmark model (mediapipe {MEDIAPIPE_VERSION} wheel from PyPI, "
                  f"~36 MB, once) into {dest}", file=sys.stderr)
            with tempfile.TemporaryDirectory(prefix="wrinkleproc-mediapipe-") as tmp:
                wheel, reason = _pip_download(Path(tmp), timeout_s)
                if wheel is not None:
                    bad = _extract(wheel, dest, missing)
                    reason = f"checksum mismatch for {', '.join(bad)} in {wheel.name}" if bad else ""
        else:
            reason = "fetching is switched off"
    except (OSError, zipfile.BadZipFile, KeyError) as exc:
        reason = f"{type(exc).__name__}: {exc}"
    missing = [n for n in MODEL_FILES if not _good(dest / n, n)]
    if missing:
        raise ModelUnavailable(Problem(
            "", "", f"the face landmark model ({', '.join(missing)}) is not in {dest} and could not be fetched "
                    f"({reason or 'unknown reason'}); automatic landmarks are unavailable.",
            f"run `wrinkleproc models` on a machine that reaches PyPI, or copy the mediapipe {MEDIAPIPE_VERSION} "
            "wheel here and set WRINKLEPROC_MEDIAPIPE_WHEEL to it; meanwhile place the landmarks in the "
            "annotation page (landmarks.json)", "landmark-model-unavailable"))
    return dest


def models_available() -> bool:
    """True when both files are cached and intact (never fetches)."""
    dest = model_dir()
    return all(_good(dest / n, n) for n in MODEL_FILES)


# --------------------------------------------------------------------------------------
# results


@dataclass
class Detection:
    """One BlazeFace detection in image pixels: score in [0, 1], box (x0, y0, x1, y1), six
    keypoints (:data:`KEYPOINTS`) as (6, 2)."""

    score: float
    box: np.ndarray
    keypoints: np.ndarray


@dataclass
class Roi:
    """A square crop: centre (x, y) px, side px, angle (radians) of the crop's x axis in the image."""

    center: np.ndarray
    side: float
    angle: float

    def affine(self, size: int) -> np.ndarray:
        """(2, 3) map from crop pixels (0..size) to image pixels."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        k = self.side / size
        A = k * np.array([[c, -s], [s, c]])
        return np.column_stack([A, self.center - A @ np.array([size / 2.0, size / 2.0])])


@dataclass
class FaceLandmarks:
    """The 468 face-mesh points in image pixels (x, y) with a relative depth z (same scale,
    smaller = nearer the camera), the face-presence probability and where they came from."""

    points: np.ndarray
    presence: float
    detection: Detection | None
    roi: Roi
    passes: int = 1
    extra: dict = field(default_factory=dict)

    @property
    def xy(self) -> np.ndarray:
        return self.points[:, :2]

    @property
    def eye_distance_px(self) -> float:
        a, b = EYE_LINE
        return float(np.linalg.norm(self.points[a, :2] - self.points[b, :2]))


# --------------------------------------------------------------------------------------
# inference


def _anchors() -> np.ndarray:
    """(896, 2) BlazeFace short-range anchor centres (normalised)."""
    out = []
    for grid, per in ((16, 2), (8, 6)):
        ys, xs = np.mgrid[0:grid, 0:grid]
        c = np.column_stack([(xs.ravel() + 0.5) / grid, (ys.ravel() + 0.5) / grid])
        out.append(np.repeat(c, per, axis=0))
    return np.vstack(out)


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of box a (4,) with boxes b (n, 4)."""
    x0 = np.maximum(a[0], b[:, 0])
    y0 = np.maximum(a[1], b[:, 1])
    x1 = np.minimum(a[2], b[:, 2])
    y1 = np.minimum(a[3], b[:, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = lambda r: (r[..., 2] - r[..., 0]) * (r[..., 3] - r[..., 1])  # noqa: E731
    return inter / np.maximum(area(a) + area(b) - inter, 1e-12)


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-np.clip(x, -100.0, 100.0)))


class FaceMesh:
    """BlazeFace + Face Mesh interpreters (one thread each; load once, call many times)."""

    def __init__(self, *, fetch: bool = True, threads: int = 1):
        # local import: ai-edge-litert is only needed when automatic landmarks run
        from ai_edge_litert.interpreter import Interpreter

        folder = ensure_models(fetch=fetch)
        self._det = Interpreter(model_path=str(folder / "face_detection_short_range.tflite"), num_threads=threads)
        self._mesh = Interpreter(model_path=str(folder / "face_landmark.tflite"), num_threads=threads)
        for it in (self._det, self._mesh):
            it.allocate_tensors()
        self._det_in = self._det.get_input_details()[0]["index"]
        outs = {d["name"]: d["index"] for d in self._det.get_output_details()}
        self._det_reg, self._det_cls = outs["regressors"], outs["classificators"]
        self._mesh_in = self._mesh.get_input_details()[0]["index"]
        mouts = sorted(self._mesh.get_output_details(), key=lambda d: -int(np.prod(d["shape"])))
        self._mesh_pts, self._mesh_flag = mouts[0]["index"], mouts[1]["index"]
        self._anchors = _anchors()

    # -- detector --------------------------------------------------------------------
    def detect(self, image: np.ndarray, *, min_score: float = 0.5, iou: float = 0.3) -> list[Detection]:
        """Faces in an RGB uint8 (h, w, 3) image, best first."""
        img = _rgb(image)
        h, w = img.shape[:2]
        side = max(h, w)
        pad = np.zeros((side, side, 3), np.uint8)
        oy, ox = (side - h) // 2, (side - w) // 2
        pad[oy:oy + h, ox:ox + w] = img
        x = cv2.resize(pad, (DETECTOR_SIZE, DETECTOR_SIZE), interpolation=cv2.INTER_AREA)
        x = (x.astype(np.float32) / 127.5 - 1.0)[None]
        self._det.set_tensor(self._det_in, x)
        self._det.invoke()
        reg = self._det.get_tensor(self._det_reg)[0].astype(np.float64)
        score = _sigmoid(self._det.get_tensor(self._det_cls)[0, :, 0].astype(np.float64))
        keep = np.flatnonzero(score >= min_score)
        if len(keep) == 0:
            return []
        a = self._anchors[keep]
        r = reg[keep] / DETECTOR_SIZE
        cx, cy = r[:, 0] + a[:, 0], r[:, 1] + a[:, 1]
        bw, bh = r[:, 2], r[:, 3]
        boxes = np.column_stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2])
        kps = r[:, 4:16].reshape(-1, 6, 2) + a[:, None, :]
        s = score[keep]
        order = np.argsort(-s)
        out: list[Detection] = []
        remaining = order
        while len(remaining):
            top = remaining[0]
            ov = _iou(boxes[top], boxes[remaining])
            group = remaining[ov > iou]
            wts = s[group][:, None]
            box = (boxes[group] * wts).sum(0) / wts.sum()
            kp = (kps[group] * wts[:, :, None]).sum(0) / wts.sum()
            remaining = remaining[ov <= iou]
            # normalised padded square -> image pixels
            box_px = box * side - np.array([ox, oy, ox, oy])
            kp_px = kp * side - np.array([ox, oy])
            out.append(Detection(float(s[top]), box_px, kp_px))
        return out

    # -- face mesh -------------------------------------------------------------------
    def _run_mesh(self, img: np.ndarray, roi: Roi) -> tuple[np.ndarray, float]:
        M = roi.affine(MESH_SIZE)
        crop = _crop(img, M, roi.side / MESH_SIZE)
        self._mesh.set_tensor(self._mesh_in, (crop.astype(np.float32) / 255.0)[None])
        self._mesh.invoke()
        raw = self._mesh.get_tensor(self._mesh_pts).reshape(N_POINTS, 3).astype(np.float64)
        presence = float(_sigmoid(float(self._mesh.get_tensor(self._mesh_flag).ravel()[0])))
        pts = np.empty_like(raw)
        pts[:, :2] = raw[:, :2] @ M[:, :2].T + M[:, 2]
        pts[:, 2] = raw[:, 2] * roi.side / MESH_SIZE
        return pts, presence

    def landmarks(self, image: np.ndarray, detection: Detection | None = None, *, roi: Roi | None = None,
                  passes: int = 2) -> FaceLandmarks | None:
        """468 points of the face in ``detection`` (default: the best detection), or None
        when no face is found.  ``roi`` skips the detector (e.g. a known face box)."""
        img = _rgb(image)
        if roi is None:
            if detection is None:
                dets = self.detect(img)
                if not dets:
                    return None
                detection = dets[0]
            roi = roi_from_detection(detection)
        pts, presence = self._run_mesh(img, roi)
        n = 1
        for _ in range(max(0, passes - 1)):
            roi = roi_from_points(pts[:, :2])
            pts, presence = self._run_mesh(img, roi)
            n += 1
        return FaceLandmarks(pts, presence, detection, roi, n)


def _crop(img: np.ndarray, M: np.ndarray, k: float) -> np.ndarray:
    """The 192 x 192 crop that ``M`` (crop px -> image px, ``k`` image px per crop px) defines,
    antialiased: the face's bounding region is first shrunk by the integer factor floor(k)
    with area averaging, so the crop does not depend on the photo's resolution (a 4000 px
    portrait and a 600 px render of the same face give the same crop)."""
    h, w = img.shape[:2]
    m = int(np.floor(k))
    if m >= 2:
        corners = np.array([[0, 0], [MESH_SIZE, 0], [0, MESH_SIZE], [MESH_SIZE, MESH_SIZE]], float) @ M[:, :2].T + M[:, 2]
        x0, y0 = np.clip(np.floor(corners.min(0)).astype(int) - m, 0, [w, h])
        x1, y1 = np.clip(np.ceil(corners.max(0)).astype(int) + m, 0, [w, h])
        x0, y0 = x0 - x0 % m, y0 - y0 % m
        sub = img[y0:y1, x0:x1]
        if sub.shape[0] >= m and sub.shape[1] >= m:
            small = cv2.resize(sub, (sub.shape[1] // m, sub.shape[0] // m), interpolation=cv2.INTER_AREA)
            # image px p -> small px (p - origin + 0.5) / m - 0.5
            M2 = M.copy() / m
            M2[:, 2] = (M[:, 2] - [x0, y0] + 0.5) / m - 0.5
            return cv2.warpAffine(small, M2, (MESH_SIZE, MESH_SIZE), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                  borderMode=cv2.BORDER_REPLICATE)
    return cv2.warpAffine(img, M, (MESH_SIZE, MESH_SIZE), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def roi_from_detection(det: Detection, scale: float = 1.5) -> Roi:
    """MediaPipe's detection -> face-mesh crop: eye-line rotation, square, 1.5 x the box."""
    e = det.keypoints[1] - det.keypoints[0]
    angle = float(np.arctan2(e[1], e[0]))
    x0, y0, x1, y1 = det.box
    side = scale * max(x1 - x0, y1 - y0)
    return Roi(np.array([(x0 + x1) / 2, (y0 + y1) / 2]), float(side), angle)


def roi_from_points(xy: np.ndarray, scale: float = 1.5) -> Roi:
    """Face-mesh points -> the next crop: eye line (33 -> 263) horizontal, square, 1.5 x the
    points' extent in that rotated frame."""
    a, b = EYE_LINE
    e = xy[b] - xy[a]
    angle = float(np.arctan2(e[1], e[0]))
    c, s = np.cos(angle), np.sin(angle)
    rot = xy @ np.array([[c, -s], [s, c]])  # into the eye-aligned frame
    lo, hi = rot.min(0), rot.max(0)
    mid = (lo + hi) / 2
    center = np.array([[c, -s], [s, c]]) @ mid
    return Roi(center, float(scale * max(hi - lo)), angle)


def _rgb(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.shape[2] == 4:
        img = img[..., :3]
    if img.dtype != np.uint8:
        img = np.clip(img * (255.0 if img.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img)


_SHARED: FaceMesh | None = None


def shared(*, fetch: bool = True) -> FaceMesh:
    """One :class:`FaceMesh` per process (the interpreters load in ~50 ms; reuse them)."""
    global _SHARED
    if _SHARED is None:
        _SHARED = FaceMesh(fetch=fetch)
    return _SHARED


# --------------------------------------------------------------------------------------
# CLI: wrinkleproc models


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--check", action="store_true", help="only check the cache, never fetch (exit 2 if absent)")


def run(args: argparse.Namespace) -> int:
    if args.check:
        ok = models_available()
        print(f"{model_dir()}: {'ok' if ok else 'missing or corrupt'}")
        return 0 if ok else 2
    try:
        folder = ensure_models(fetch=True)
    except ModelUnavailable as exc:
        return report_problems(exc)  # exit 2: status rejected
    for name, (_, size, digest) in MODEL_FILES.items():
        print(f"{folder / name}: {size} bytes, sha256 {digest[:16]}... ok")
    return 0
