"""One customer folder being annotated: what the page's API does, without HTTP.

:class:`Annotator` holds the folder (resolved once; every write stays inside it), its
inputs (:func:`wrinkleproc.folder.find_inputs`), the scan (loaded once) and the order.
Its operations:

- reading: :meth:`~Annotator.state`, :meth:`~Annotator.scan_view`,
  :meth:`~Annotator.preview_cloud`, :meth:`~Annotator.pick` (camera maths in
  :mod:`wrinkleproc.annotate.view`);
- live checks (:mod:`wrinkleproc.annotate.live`): :meth:`~Annotator.check_landmarks`
  (alignment residuals, strokes on the scan), :meth:`~Annotator.print_preview`;
- helpers that run a stage for the page: :meth:`~Annotator.suggest`
  (:func:`wrinkleproc.suggest.suggest_strokes`), :meth:`~Annotator.place_automatically`
  (:func:`wrinkleproc.autolandmarks.place_automatically`), :meth:`~Annotator.preview`
  (:func:`wrinkleproc.alignment.align_customer` into ``.preview/``);
- writing: :meth:`~Annotator.save` (validated by the code of ``wrinkleproc check``; nothing
  written on an error; backups and READY withdrawal by :mod:`wrinkleproc.folder`) and
  :meth:`~Annotator.mark_ready` (full ``check_folder``, the landmarks' alignment and the
  strokes' projection, then READY with checksums).

An operator-facing refusal is :class:`Refused` (HTTP status + reason); a problem with the
folder's content is a :class:`~wrinkleproc.errors.Problem`.
"""

from __future__ import annotations

import base64
import io
import json
import threading
import time
from dataclasses import dataclass, field
from http import HTTPStatus
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from wrinkleproc import folder as folder_rules
from wrinkleproc.alignment import align_customer
from wrinkleproc.embree import intersector
from wrinkleproc.exif import exif_focal_px
from wrinkleproc.annotate import live
from wrinkleproc.annotate import view as views
from wrinkleproc.config import load_config, load_printers, section
from wrinkleproc.errors import InputError, Problem, ProblemList, WrinkleprocError
from wrinkleproc.fileio import sha256_file, write_json
from wrinkleproc.landmarks import NAMES, OPTIONAL, RECOMMENDED, eye_distance
from wrinkleproc.layout import head_frame
from wrinkleproc.meshio import MeshFileError
from wrinkleproc.render import render
from wrinkleproc.jsonfiles import read_json
from wrinkleproc.validate import (
    check_folder,
    check_landmarks,
    check_photo,
    check_scale,
    check_strokes,
    folder_order,
)

LANDMARKS, STROKES, READY = folder_rules.LANDMARKS, folder_rules.STROKES, folder_rules.READY
#: Files the page may write (besides READY, written by "Mark ready" only).
EDITABLE = (LANDMARKS, STROKES)
SUGGESTED, BACKUP_DIR, PREVIEW_DIR = folder_rules.SUGGESTED, folder_rules.BACKUP_DIR, folder_rules.PREVIEW_DIR
#: points the page splats while a scan view is being turned
PREVIEW_POINTS = 60000


def annotate_config(config: dict | None) -> dict:
    """The ``annotate:`` section (defaults, presets included, from config/config.yaml)."""
    return section(config, "annotate")


class Refused(Exception):
    """A request the server will not serve: HTTP status and an operator-readable reason."""

    def __init__(self, status: int, message: str, problems: list[Problem] | None = None):
        super().__init__(message)
        self.status = int(status)
        self.message = message
        self.problems = problems or []


@dataclass
class SaveResult:
    """Outcome of :meth:`Annotator.save`: ``written`` file names, ``backups`` made,
    ``problems`` (errors mean nothing was written; warnings were written anyway, e.g. a
    landmark the nightly alignment will reject) and whether READY was withdrawn."""

    written: list[str] = field(default_factory=list)
    backups: list[str] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    ready_withdrawn: bool = False
    alignment: dict | None = None

    @property
    def ok(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    def to_json(self) -> dict:
        return {"ok": self.ok, "written": self.written, "backups": self.backups,
                "ready_withdrawn": self.ready_withdrawn, "problems": [p.to_json() for p in self.problems],
                "alignment": self.alignment}


def _as_warning(p: Problem, lead: str) -> Problem:
    return Problem(p.customer, p.file, f"{lead}{p.message}", p.fix, p.code, "warning")


class Annotator:
    """One customer folder being annotated (see the module docstring).

    folder : the customer folder; config : the whole configuration (default: config/config.yaml).
    """

    def __init__(self, folder: str | Path, config: dict | None = None):
        folder = Path(folder)
        if not folder.is_dir():
            raise InputError(Problem(folder_rules.customer_id(folder), "", "the customer folder does not exist or is "
                                     "not a folder.", "check the path given to wrinkleproc annotate.", "no-folder"))
        self.folder = folder.resolve()
        self.customer = self.folder.name
        self.config = config if config is not None else load_config()
        self.cfg = annotate_config(self.config)
        self.limits = section(self.config, "limits")
        self._lock = threading.RLock()
        self._heavy = threading.Lock()  # one detector / suggestion run at a time
        self._mesh = None
        self._mesh_mm = None
        self._rmi = None
        self._views: dict[views.View, dict] = {}
        self._cloud: dict | None = None
        self._scale: dict[tuple, live.PrintTarget] = {}
        self.photo_path, self.scan_path = self._inputs()
        pl = ProblemList(self.customer)
        self.photo_size = check_photo(pl, self.photo_path, self.limits)
        if self.photo_size is None:
            raise InputError(pl.errors)
        self.order, self.mm_per_unit = self._order()
        self.focal_px = exif_focal_px(self.photo_path, self.photo_size)

    # -- the folder -------------------------------------------------------------------
    def _entry(self, name: str) -> Path:
        """``folder/name`` for a plain file name, refusing anything that leaves the folder."""
        if not name or "/" in name or "\\" in name or name in (".", "..") or "\x00" in name:
            raise Refused(HTTPStatus.BAD_REQUEST, f"'{name}' is not a file name of the customer folder.")
        path = self.folder / name
        if path.is_symlink() or (path.exists() and path.resolve().parent != self.folder):
            raise Refused(HTTPStatus.FORBIDDEN, f"'{name}' is a link out of the customer folder; it is not touched.")
        return path

    def _inputs(self) -> tuple[Path, Path]:
        found = folder_rules.find_inputs(self.folder)
        for kind, names in (("photo", folder_rules.PHOTO_NAMES), ("scan", folder_rules.SCAN_NAMES)):
            path = found[kind]
            if path is None:
                present = [p.name for p in self.folder.iterdir() if p.name.lower() in names]
                what = f"{len(present)} {kind} files ({', '.join(present)})" if present else f"no {kind}"
                raise InputError(Problem(self.customer, names[0], f"the folder holds {what}; one of "
                                         f"{', '.join(names)} is needed.",
                                         f"put exactly one {kind} in the folder, then run wrinkleproc check.",
                                         f"{kind}-missing"))
            if path.is_symlink() and self.folder not in path.resolve().parents:
                raise InputError(Problem(self.customer, path.name, "is a symbolic link out of the customer folder.",
                                         "copy the real file into the folder.", "symlink-outside"))
        return found["photo"], found["scan"]

    def _order(self) -> tuple[dict, float]:
        order = folder_order(self.folder)
        return order, folder_rules.mm_per_unit(order)

    def _read_json(self, name: str) -> tuple[Any, Problem | None]:
        path = self.folder / name
        if not path.is_file():
            return None, None
        pl = ProblemList(self.customer)
        data = read_json(pl, self.folder, name, f"the page starts empty; saving replaces {name} (a backup is kept).")
        return data, (pl.errors[0] if pl.errors else None)

    def state(self) -> dict:
        """Everything the page needs to start: folder, photo, saved files, suggestions, presets."""
        problems = []
        out: dict[str, Any] = {}
        for key, name in (("landmarks", LANDMARKS), ("strokes", STROKES), ("suggested", SUGGESTED)):
            data, prob = self._read_json(name)
            out[key] = data
            if prob:
                problems.append(prob.to_json())
        return {
            "customer": self.customer,
            "folder": str(self.folder),
            "photo": {"name": self.photo_path.name, "width": self.photo_size[0], "height": self.photo_size[1]},
            "scan": {"name": self.scan_path.name, "units": self.order.get("scan_units", "mm"),
                     "mm_per_unit": self.mm_per_unit},
            "landmarks": out["landmarks"], "strokes": out["strokes"], "suggested": out["suggested"],
            "saved": {n: (self.folder / n).is_file() for n in EDITABLE},
            "ready": (self.folder / READY).exists(),
            "names": list(NAMES), "recommended": list(RECOMMENDED), "optional": list(OPTIONAL),
            "min_shared": int(self.limits["min_shared_landmarks"]),
            "defaults": section(self.config, "wrinkle_defaults"),
            "presets": self.cfg["presets"],
            "views": {"front": self.cfg["front"], "up": self.cfg["up"], "turned_yaw_deg": self.cfg["turned_yaw_deg"],
                      "width": int(self.cfg["view_width"]), "height": int(self.cfg["view_height"]),
                      "drag_deg_per_px": float(self.cfg["drag_deg_per_px"])},
            "check_delay_ms": int(self.cfg["check_delay_ms"]),
            "preview_available": True,
            "problems": problems,
        }

    # -- the scan ---------------------------------------------------------------------
    def mesh(self):
        """The scan in its own units (as landmarks.json stores scan points), with an intersector."""
        with self._lock:
            if self._mesh is None:
                try:
                    self._mesh = folder_rules.load_scan(self.scan_path)
                except MeshFileError as exc:
                    raise InputError(Problem(self.customer, self.scan_path.name, exc.what or "cannot be read.",
                                             exc.fix or "re-export the scan.", "scan-unreadable")) from None
                self._rmi = intersector(self._mesh)
            return self._mesh

    def mesh_mm(self):
        """The scan in millimetres (what the nightly stages see)."""
        with self._lock:
            if self._mesh_mm is None:
                m = self.mesh().copy()
                if self.mm_per_unit != 1.0:
                    m.apply_scale(self.mm_per_unit)
                self._mesh_mm = m
            return self._mesh_mm

    def view(self, params: dict) -> views.View:
        try:
            return views.parse_view(params, self.cfg["front"], self.cfg["up"])
        except views.ViewError as exc:
            raise Refused(HTTPStatus.BAD_REQUEST, str(exc)) from None

    def view_camera(self, params: dict):
        """Camera of a scan view ``{"yaw", "pitch", "front", "up"}`` (see :mod:`~wrinkleproc.annotate.view`)."""
        return views.view_camera(self.mesh().vertices, self.view(params), int(self.cfg["view_width"]),
                                 int(self.cfg["view_height"]))

    def scan_view(self, params: dict) -> dict:
        """A shaded render of the scan: ``{"view", "camera", "orbit", "png" (base64)}``."""
        v = self.view(params)
        with self._lock:
            if v in self._views:
                return self._views[v]
        mesh = self.mesh()
        w, h = int(self.cfg["view_width"]), int(self.cfg["view_height"])
        cam = views.view_camera(mesh.vertices, v, w, h)
        r = render(mesh, cam, rmi=self._rmi, raking=0.4)
        buf = io.BytesIO()
        Image.fromarray(r.image).save(buf, format="PNG", compress_level=1)
        o = views.orbit(mesh.vertices, w, h)
        out = {"view": {"yaw": v.yaw, "pitch": v.pitch, "front": v.front, "up": v.up}, "camera": cam.to_json(),
               "orbit": {"target": o["target"].tolist(), "distance": o["distance"], "front": v.front_vec.tolist(),
                         "up": v.up_vec.tolist()},
               "png": base64.b64encode(buf.getvalue()).decode("ascii")}
        with self._lock:
            if len(self._views) > 64:
                self._views.clear()
            self._views[v] = out
        return out

    def preview_cloud(self) -> dict:
        """Surface points and normals the page draws while a view is turned (base64
        float32 xyz in scan units, int8 normals x 127), and their spacing."""
        with self._lock:
            if self._cloud is None:
                pts, nrm, spacing = views.preview_points(self.mesh(), PREVIEW_POINTS)
                self._cloud = {"count": len(pts), "spacing": spacing,
                               "points": base64.b64encode(pts.astype("<f4").tobytes()).decode("ascii"),
                               "normals": base64.b64encode(nrm.tobytes()).decode("ascii")}
            return self._cloud

    def pick(self, params: dict, x: float, y: float) -> dict:
        """The first surface point under pixel (x, y) of a view (pixel centres at integers),
        in scan units; ``{"hit": false}`` when the ray misses the scan."""
        try:
            px = np.array([float(x), float(y)])
        except (TypeError, ValueError):
            raise Refused(HTTPStatus.BAD_REQUEST, "x and y must be numbers (pixels of the view).") from None
        if not np.isfinite(px).all():
            raise Refused(HTTPStatus.BAD_REQUEST, "x and y must be finite numbers.")
        cam = self.view_camera(params)
        got = views.pick(self.mesh(), cam, px[0], px[1], self._rmi)
        if got is None:
            return {"hit": False}
        face, point = got
        return {"hit": True, "point": [float(c) for c in point], "face": face}

    # -- live checks ------------------------------------------------------------------
    def alignment_check(self, landmarks: dict) -> live.AlignmentCheck:
        return live.check_alignment(landmarks, self.photo_size, mm_per_unit=self.mm_per_unit, focal_px=self.focal_px,
                                    config=self.config, customer=self.customer)

    def check_landmarks(self, landmarks: Any, strokes: Any = None, suggested: Any = None) -> dict:
        """The nightly alignment of the page's landmarks (residual per landmark, limits) and,
        when it ran, where the nightly projection puts each stroke and each suggestion."""
        if not isinstance(landmarks, dict):
            raise Refused(HTTPStatus.BAD_REQUEST, "landmarks must be {\"photo\": {...}, \"scan\": {...}}.")
        for what, v in (("strokes", strokes), ("suggested", suggested)):
            if v is not None and not isinstance(v, list):
                raise Refused(HTTPStatus.BAD_REQUEST, f"{what} must be a list of strokes.json wrinkles.")
        chk = self.alignment_check(landmarks)
        out = chk.to_json()
        for key, items in (("strokes", strokes), ("suggested", suggested)):
            out[key] = None
            if items and chk.result is not None:
                out[key] = live.check_projection(self.mesh_mm(), chk.result, items, config=self.config,
                                                 customer=self.customer)
        return out

    def _print_target(self, landmarks: dict | None) -> live.PrintTarget:
        """The order's printer and scale, the head's up from the scan landmarks when the
        eyes and mouth are placed (as the pipeline's head frame), else the view's up axis."""
        scan = {n: np.asarray(v, float) * self.mm_per_unit for n, v in ((landmarks or {}).get("scan") or {}).items()
                if live._point(v, 3) is not None}
        frame = head_frame(scan)
        up = frame[0] if frame else np.asarray(views.AXES[self.cfg["up"]])
        key = tuple(np.round(up, 2))
        with self._lock:
            if key not in self._scale:
                try:
                    self._scale[key] = live.print_target(self.mesh_mm(), self.order, self.config, load_printers(), up)
                except KeyError as exc:
                    raise InputError(Problem(self.customer, folder_rules.ORDER, f"printer {exc} is not a known "
                                             "printer profile.", "correct printer in order.yaml.",
                                             "unknown-printer")) from None
            return self._scale[key]

    def print_preview(self, strokes: Any, landmarks: dict | None = None) -> dict:
        """Each stroke as printed for the order (``live.print_preview``)."""
        if not isinstance(strokes, list):
            raise Refused(HTTPStatus.BAD_REQUEST, "strokes must be the list of strokes.json's wrinkles.")
        target = self._print_target(landmarks if isinstance(landmarks, dict) else None)
        return {"target": target.to_json(),
                "strokes": live.print_preview(strokes, target, section(self.config, "wrinkle_defaults")),
                "note": "the nightly run also keeps each groove under 30 % of the wall beneath it"}

    # -- stages run for the page --------------------------------------------------------
    def _photo_rgb(self) -> np.ndarray:
        return folder_rules.load_photo(self.photo_path)

    def suggest(self, landmarks: Any) -> dict:
        """Suggested strokes (:func:`wrinkleproc.suggest.suggest_strokes`) from the page's
        photo landmarks; the scan's eye distance sets the mm scale when it is plausible."""
        # local import: scikit-image's filters load in seconds; only the Suggest button needs them
        from wrinkleproc.suggest import suggest_strokes

        lm = landmarks if isinstance(landmarks, dict) else {}
        photo = {n: v for n, v in (lm.get("photo") or {}).items() if live._point(v, 2) is not None}
        need = ("exocanthion_r", "exocanthion_l")
        if not all(n in photo for n in need):
            return {"ok": False, "wrinkles": [], "problems": [Problem(
                self.customer, LANDMARKS, "suggestions need the outer eye corners on the photo.",
                "place exocanthion_r and exocanthion_l on the photo (or press Place automatically), then Suggest.",
                "suggest-needs-landmarks").to_json()]}
        eye = eye_distance({n: v for n, v in (lm.get("scan") or {}).items() if live._point(v, 3) is not None})
        lo, hi = self.limits["eye_distance_mm"]
        eye_mm = eye * self.mm_per_unit if eye and lo <= eye * self.mm_per_unit <= hi else None
        with self._heavy:
            try:
                res = suggest_strokes(self._photo_rgb(), photo, config=self.config, eye_distance_mm=eye_mm)
            except ValueError as exc:
                return {"ok": False, "wrinkles": [], "problems": [Problem(
                    self.customer, LANDMARKS, f"no suggestions: {exc}.", "check the photo landmarks, then Suggest.",
                    "suggest-failed").to_json()]}
        return {"ok": True, "wrinkles": res.strokes_json()["wrinkles"], "notes": res.notes,
                "seconds": round(res.seconds, 2), "problems": []}

    def place_automatically(self) -> dict:
        """Both halves found by the face landmark detector (scan in the scan's units), with
        a confidence per name (:func:`wrinkleproc.autolandmarks.place_automatically`)."""
        # local import: the TensorFlow Lite runtime loads only when the operator asks for it
        from wrinkleproc.autolandmarks import place_automatically

        with self._heavy:
            t0 = time.perf_counter()
            got = place_automatically(self._photo_rgb(), self.mesh(), mm_per_unit=self.mm_per_unit,
                                      config=self.config)
        got["seconds"] = round(time.perf_counter() - t0, 2)
        got["ok"] = bool(got["photo"] or got["scan"])
        return got

    # -- validation and writes --------------------------------------------------------
    def validate(self, files: dict) -> ProblemList:
        """Problems of the given annotation documents, by the same code as ``wrinkleproc check``."""
        pl = ProblemList(self.customer)
        if LANDMARKS in files:
            lm = check_landmarks(pl, files[LANDMARKS], self.photo_size, int(self.limits["min_shared_landmarks"]))
            if lm is not None:
                check_scale(pl, lm, self.mesh(), self.mm_per_unit, "scan_units" in self.order, self.limits)
        if STROKES in files:
            check_strokes(pl, files[STROKES], self.photo_size, section(self.config, "wrinkle_defaults"), self.limits)
        return pl

    def _backup(self, name: str, stamp: str) -> str | None:
        self._entry(name)  # refuses a link out of the folder
        self._entry(BACKUP_DIR)
        try:
            return folder_rules.backup(self.folder, name, stamp)
        except folder_rules.BackupBlocked as exc:
            raise Refused(HTTPStatus.CONFLICT, f"{exc}.") from None

    def save(self, files: Any) -> SaveResult:
        """Validate then write ``landmarks.json`` / ``strokes.json`` atomically, each after a
        backup of the version it replaces.  Nothing is written when any problem is an error.
        Landmarks the nightly alignment would reject are saved with a warning.  A save
        withdraws an existing READY (its checksums no longer hold)."""
        if not isinstance(files, dict) or not files:
            raise Refused(HTTPStatus.BAD_REQUEST, "the body must be {\"files\": {\"landmarks.json\": ..., "
                          "\"strokes.json\": ...}}.")
        unknown = [n for n in files if n not in EDITABLE]
        if unknown:
            raise Refused(HTTPStatus.FORBIDDEN, f"the page may only save {' and '.join(EDITABLE)}, "
                          f"not {', '.join(map(str, unknown))}.")
        with self._lock:
            for name in files:
                self._entry(name)  # refuses a symlink before anything is validated or written
            pl = self.validate(files)
            result = SaveResult(problems=pl.problems)
            if not result.ok:
                return result
            if LANDMARKS in files:
                chk = self.alignment_check(files[LANDMARKS])
                result.alignment = chk.to_json()
                result.problems += [_as_warning(p, "saved, but the nightly run will reject this: ")
                                    for p in chk.problems]
            stamp = folder_rules.backup_stamp()
            for name in files:
                b = self._backup(name, stamp)
                if b:
                    result.backups.append(b)
                write_json(self._entry(name), files[name])
                result.written.append(name)
            self._entry(READY)
            b = folder_rules.withdraw_ready(self.folder, stamp)
            if b:
                result.backups.append(b)
                result.ready_withdrawn = True
            return result

    def mark_ready(self) -> dict:
        """Full ``check_folder``, the nightly alignment of the saved landmarks and the
        projection of the saved strokes; when all pass, write READY = {"files": {name: sha256}} for the photo, scan, order.yaml and
        annotation files, then check again."""
        with self._lock:
            ready = self._entry(READY)
            result = check_folder(self.folder, self.config)
            errors = [p for p in result.problems if p.severity == "error" and p.file != READY]
            if not errors and (self.folder / LANDMARKS).is_file():
                errors = self._nightly_problems()
            if errors:
                return {"ok": False, "problems": [p.to_json() for p in errors]
                        + [p.to_json() for p in result.problems if p.severity != "error" and p.file != READY]}
            names = [self.photo_path.name, self.scan_path.name, LANDMARKS, STROKES]
            if (self.folder / folder_rules.ORDER).is_file():
                names.append(folder_rules.ORDER)
            names = [n for n in names if (self.folder / n).is_file()]
            manifest = {"files": {n: sha256_file(self._entry(n)) for n in sorted(names)},
                        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "by": "wrinkleproc annotate"}
            if ready.is_file():
                self._backup(READY, folder_rules.backup_stamp())
            write_json(ready, manifest)
            after = check_folder(self.folder, self.config)
            return {"ok": after.valid and after.ready, "manifest": manifest,
                    "problems": [p.to_json() for p in after.problems]}

    def _nightly_problems(self) -> list[Problem]:
        """What the nightly alignment and projection would reject in the saved files (the
        operator's landmark pairs; without enough of them the detector decides nightly)."""
        lm, _ = self._read_json(LANDMARKS)
        st, _ = self._read_json(STROKES)
        chk = self.alignment_check(lm or {})
        problems = [p for p in chk.problems if p.severity == "error"]
        wrinkles = (st or {}).get("wrinkles") if isinstance(st, dict) else None
        if not problems and chk.result is not None and wrinkles:
            for w, r in zip(wrinkles, live.check_projection(self.mesh_mm(), chk.result, wrinkles, config=self.config,
                                                            customer=self.customer)):
                if r["status"] == "off":
                    problems.append(Problem(self.customer, STROKES, r["problem"], "redraw that wrinkle on the face, "
                                            "delete it, or check the landmarks (alignment)", "stroke-off-scan"))
        return problems

    def preview(self) -> dict:
        """Align the saved landmarks and project the saved strokes (``.preview/``)."""
        mesh_mm = self.mesh_mm()
        out = self._entry(PREVIEW_DIR)
        try:
            summary = align_customer(self.folder, out, config=self.config, scan_mesh=mesh_mm,
                                     scan_mm_per_unit=self.mm_per_unit)
        except WrinkleprocError as exc:
            return {"ok": False, "problems": [p.to_json() for p in exc.problems],
                    "overlay": (out / "overlay.png").is_file(), **self._preview_files(out)}
        return {"ok": True, "summary": summary, "overlay": True, "problems": [], **self._preview_files(out)}

    def _preview_files(self, out: Path) -> dict:
        res: dict[str, Any] = {"alignment": None, "strokes3d": None}
        for key, name in (("alignment", "alignment.json"), ("strokes3d", "strokes3d.json")):
            p = out / name
            if p.is_file():
                try:
                    res[key] = json.loads(p.read_text())
                except (OSError, ValueError):
                    pass
        s3 = res["strokes3d"]
        if s3 and self.mm_per_unit != 1.0:  # the page draws on views of the scan in its own units
            for w in s3.get("wrinkles", []):
                w["points3d"] = (np.asarray(w["points3d"], float) / self.mm_per_unit).tolist()
        return res

    def overlay_png(self) -> bytes:
        p = self.folder / PREVIEW_DIR / "overlay.png"
        if not p.is_file() or p.is_symlink():
            raise Refused(HTTPStatus.NOT_FOUND, "no preview yet: press Preview first.")
        return p.read_bytes()
