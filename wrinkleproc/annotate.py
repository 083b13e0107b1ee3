"""The operator's annotation page (``wrinkleproc annotate CUSTOMER_DIR``).

A local web page, served by the standard library's ``ThreadingHTTPServer`` on 127.0.0.1
only, for one customer folder: place the landmarks on the photo and on rendered views of
the scan, draw the wrinkle strokes, choose their parameters, save ``landmarks.json`` and
``strokes.json`` and mark the folder ``READY``.  The page itself is static (``web/``,
plain JavaScript, no network); this module is its JSON API:

==========================  ====================================================================
``GET  /``                   the page (``/app.js``, ``/style.css``)
``GET  /api/state``          folder, photo size, saved landmarks/strokes, suggestions, presets
``GET  /api/photo``          the photo's bytes
``POST /api/scan/view``      ``{"view": {...}}`` -> PNG (base64) of the scan and its camera
``POST /api/scan/pick``      ``{"view": {...}, "x", "y"}`` -> the 3D surface point under a pixel
``POST /api/save``           ``{"files": {"landmarks.json": ..., "strokes.json": ...}}``
``POST /api/ready``          full ``check_folder``; on success writes ``READY`` with checksums
``POST /api/preview``        alignment + stroke projection (``alignment.align_customer``)
``GET  /api/preview/overlay.png``  the preview's overlay image
==========================  ====================================================================

Writes happen only inside the customer folder, atomically (:mod:`wrinkleproc.fileio`):
the two annotation files, ``READY``, ``.backup/<name>.<timestamp>`` (the version a save
replaced) and ``.preview/`` (alignment preview outputs).  Save validates with the same
functions as ``wrinkleproc check`` (:func:`~wrinkleproc.validate.check_landmarks`,
:func:`~wrinkleproc.validate.check_scale`, :func:`~wrinkleproc.validate.check_strokes`)
and writes nothing when any error is found.

Pixel convention (as ``landmarks.json`` and :mod:`wrinkleproc.render`): the centre of
the top-left pixel is (0, 0); the page converts its clicks accordingly.
"""

from __future__ import annotations

import base64
import io
import json
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
from PIL import Image

from wrinkleproc import folder as folder_rules
from wrinkleproc.alignment import align_customer
from wrinkleproc.camera import orbit_camera
from wrinkleproc.config import load_config, section
from wrinkleproc.errors import InputError, Problem, ProblemList, WrinkleprocError
from wrinkleproc.fileio import sha256_file, to_jsonable, write_json
from wrinkleproc.landmarks import NAMES, OPTIONAL, RECOMMENDED
from wrinkleproc.meshio import MeshFileError, load_mesh
from wrinkleproc.render import first_hits, intersector, render
from wrinkleproc.validate import (
    LANDMARKS,
    STROKES,
    check_folder,
    check_landmarks,
    check_order,
    check_photo,
    check_scale,
    check_strokes,
    read_json,
)

MAX_BODY = 2 * 1024 * 1024
#: Files the page may write (besides READY, written by "Mark ready" only).
EDITABLE = (folder_rules.LANDMARKS, folder_rules.STROKES)
SUGGESTED, BACKUP_DIR, PREVIEW_DIR = folder_rules.SUGGESTED, folder_rules.BACKUP_DIR, folder_rules.PREVIEW_DIR
STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
          "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/app.js": ("app.js", "text/javascript; charset=utf-8"),
          "/style.css": ("style.css", "text/css; charset=utf-8")}
AXES = {"+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
        "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}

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


# --------------------------------------------------------------------------------------
# the customer folder


@dataclass
class SaveResult:
    """Outcome of :meth:`Annotator.save`: ``written`` file names, ``backups`` made,
    ``problems`` (errors mean nothing was written) and whether READY was withdrawn."""

    written: list[str] = field(default_factory=list)
    backups: list[str] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    ready_withdrawn: bool = False

    @property
    def ok(self) -> bool:
        return not any(p.severity == "error" for p in self.problems)

    def to_json(self) -> dict:
        return {"ok": self.ok, "written": self.written, "backups": self.backups,
                "ready_withdrawn": self.ready_withdrawn, "problems": [p.to_json() for p in self.problems]}


class Annotator:
    """One customer folder being annotated: validation, safe writes, scan views and picks.

    folder : the customer folder (resolved once; every write stays inside it).
    """

    def __init__(self, folder: str | Path, config: dict | None = None):
        folder = Path(folder)
        if not folder.is_dir():
            raise InputError(Problem(folder.name, "", "the customer folder does not exist or is not a folder.",
                                     "check the path given to wrinkleproc annotate.", "no-folder"))
        self.folder = folder.resolve()
        self.customer = self.folder.name
        self.config = config if config is not None else load_config()
        self.cfg = annotate_config(self.config)
        self._lock = threading.RLock()
        self._mesh = None
        self._rmi = None
        self._views: dict[str, dict] = {}
        self.photo_path, self.scan_path = self._inputs()
        pl = ProblemList(self.customer)

        self.photo_size = check_photo(pl, self.photo_path, self.config.get("limits", {}))
        if self.photo_size is None:
            raise InputError(pl.errors)
        self.order, self.mm_per_unit = self._order()

    # -- inputs ---------------------------------------------------------------------
    def _entry(self, name: str) -> Path:
        """``folder/name`` for a plain file name, refusing anything that leaves the folder."""
        if not name or "/" in name or "\\" in name or name in (".", "..") or "\x00" in name:
            raise Refused(HTTPStatus.BAD_REQUEST, f"'{name}' is not a file name of the customer folder.")
        path = self.folder / name
        if path.is_symlink() or (path.exists() and path.resolve().parent != self.folder):
            raise Refused(HTTPStatus.FORBIDDEN, f"'{name}' is a link out of the customer folder; it is not touched.")
        return path

    def _inputs(self) -> tuple[Path, Path]:
        found = {}
        for kind, names in (("photo", folder_rules.PHOTO_NAMES), ("scan", folder_rules.SCAN_NAMES)):
            present = [n for n in names if (self.folder / n).is_file()]
            if len(present) != 1:
                what = "no" if not present else f"{len(present)}"
                raise InputError(Problem(self.customer, names[0], f"the folder holds {what} {kind} file(s) "
                                         f"({', '.join(present) or 'none of ' + ', '.join(names)}).",
                                         f"put exactly one {kind} in the folder, then run wrinkleproc check.",
                                         f"{kind}-missing"))
            path = self.folder / present[0]
            if path.is_symlink() and self.folder not in path.resolve().parents:
                raise InputError(Problem(self.customer, present[0], "is a symbolic link out of the customer folder.",
                                         "copy the real file into the folder.", "symlink-outside"))
            found[kind] = path
        return found["photo"], found["scan"]

    def _order(self) -> tuple[dict, float]:
        if not (self.folder / folder_rules.ORDER).is_file():
            return {}, 1.0
        got = check_order(ProblemList(self.customer), self.folder, None)
        order = got[0] if got else {}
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
        for key, name in (("landmarks", "landmarks.json"), ("strokes", "strokes.json"), ("suggested", SUGGESTED)):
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
            "ready": (self.folder / "READY").exists(),
            "names": list(NAMES), "recommended": list(RECOMMENDED), "optional": list(OPTIONAL),
            "min_shared": int(self.config.get("limits", {}).get("min_shared_landmarks", 6)),
            "defaults": self.config.get("wrinkle_defaults", {}),
            "presets": self.cfg["presets"],
            "views": {"front": self.cfg["front"], "up": self.cfg["up"], "turned_yaw_deg": self.cfg["turned_yaw_deg"]},
            "preview_available": True,
            "problems": problems,
        }

    # -- scan views -------------------------------------------------------------------
    def mesh(self):
        """The scan in its own units (as landmarks.json stores scan points), with an intersector."""
        with self._lock:
            if self._mesh is None:

                try:
                    self._mesh = load_mesh(self.scan_path)
                except MeshFileError as exc:
                    raise InputError(Problem(self.customer, self.scan_path.name, exc.what or "cannot be read.",
                                             exc.fix or "re-export the scan.", "scan-unreadable")) from None
                self._rmi = intersector(self._mesh)
            return self._mesh

    def view_camera(self, view: dict):
        """Camera of a scan view ``{"yaw": deg, "pitch": deg, "front": "+z", "up": "+y"}``
        looking at the scan's bounding-box centre, the whole scan in frame."""

        try:
            yaw = float(view.get("yaw", 0.0))
            pitch = float(view.get("pitch", 0.0))
            front = AXES[str(view.get("front", self.cfg["front"]))]
            up = AXES[str(view.get("up", self.cfg["up"]))]
        except (KeyError, TypeError, ValueError, AttributeError):
            raise Refused(HTTPStatus.BAD_REQUEST, "the view needs yaw and pitch in degrees and front/up axes "
                          f"among {', '.join(AXES)}.") from None
        if abs(float(np.dot(front, up))) > 0.5 or not (np.isfinite(yaw) and np.isfinite(pitch)):
            raise Refused(HTTPStatus.BAD_REQUEST, "the front and up axes of the view must be perpendicular.")
        mesh = self.mesh()
        v = np.asarray(mesh.vertices)
        lo, hi = v.min(axis=0), v.max(axis=0)
        centre = (lo + hi) / 2.0
        radius = float(np.linalg.norm(v - centre, axis=1).max())
        w, h = int(self.cfg["view_width"]), int(self.cfg["view_height"])
        focal = 2.0 * max(w, h)
        distance = radius * (1.0 + focal / (0.5 * min(w, h)))
        cam = orbit_camera(centre, distance, yaw, pitch, front=front, up=up, focal_px=focal, width=w, height=h)
        # zoom and centre on what is seen: the scan's projected extent fills 94% of the view
        uv = cam.project(v)
        lo_uv, hi_uv = uv.min(axis=0), uv.max(axis=0)
        k = 0.94 * min(w / max(hi_uv[0] - lo_uv[0], 1e-9), h / max(hi_uv[1] - lo_uv[1], 1e-9))
        mid = (lo_uv + hi_uv) / 2.0
        K = cam.K.copy()
        K[0, 0] *= k
        K[1, 1] *= k
        K[0, 2] = w / 2.0 - k * (mid[0] - cam.K[0, 2])
        K[1, 2] = h / 2.0 - k * (mid[1] - cam.K[1, 2])
        cam.K = K
        return cam

    def scan_view(self, view: dict) -> dict:
        """``{"camera": Camera.to_json(), "png": base64}`` of a shaded render of the scan."""

        cam = self.view_camera(view)
        key = json.dumps(cam.to_json(), sort_keys=True)
        with self._lock:
            if key in self._views:
                return self._views[key]
        r = render(self.mesh(), cam, rmi=self._rmi, raking=0.4)
        buf = io.BytesIO()
        Image.fromarray(r.image).save(buf, format="PNG")
        out = {"camera": cam.to_json(), "png": base64.b64encode(buf.getvalue()).decode("ascii")}
        with self._lock:
            self._views[key] = out
        return out

    def pick(self, view: dict, x: float, y: float) -> dict:
        """The first surface point under pixel (x, y) of a view (pixel centres at integers),
        in scan units; ``{"hit": false}`` when the ray misses the scan."""

        try:
            px = np.array([[float(x), float(y)]])
        except (TypeError, ValueError):
            raise Refused(HTTPStatus.BAD_REQUEST, "x and y must be numbers (pixels of the view).") from None
        if not np.isfinite(px).all():
            raise Refused(HTTPStatus.BAD_REQUEST, "x and y must be finite numbers.")
        cam = self.view_camera(view)
        origins, dirs = cam.rays(px)
        face, pts, _ = first_hits(self.mesh(), origins, dirs, self._rmi)
        if face[0] < 0:
            return {"hit": False}
        return {"hit": True, "point": [float(c) for c in pts[0]], "face": int(face[0])}

    # -- validation and writes --------------------------------------------------------
    def validate(self, files: dict) -> ProblemList:
        """Problems of the given annotation documents, by the same code as ``wrinkleproc check``."""

        pl = ProblemList(self.customer)
        limits = self.config.get("limits", {})
        if LANDMARKS in files:
            lm = check_landmarks(pl, files[LANDMARKS], self.photo_size, int(limits.get("min_shared_landmarks", 6)))
            if lm is not None:
                check_scale(pl, lm, self.mesh(), self.mm_per_unit, "scan_units" in self.order, limits)
        if STROKES in files:
            check_strokes(pl, files[STROKES], self.photo_size, self.config.get("wrinkle_defaults", {}), limits)
        return pl

    def _backup(self, name: str, stamp: str) -> str | None:
        self._entry(name)  # refuses a link out of the folder
        self._entry(BACKUP_DIR)
        try:
            return folder_rules.backup(self.folder, name, stamp)
        except folder_rules.BackupBlocked as exc:
            raise Refused(HTTPStatus.CONFLICT, f"{exc}.") from None

    def save(self, files: dict) -> SaveResult:
        """Validate then write ``landmarks.json`` / ``strokes.json`` atomically, each after a
        backup of the version it replaces.  Nothing is written when any problem is an error.
        A save withdraws an existing READY (its checksums no longer hold)."""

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
            stamp = folder_rules.backup_stamp()
            for name in files:
                b = self._backup(name, stamp)
                if b:
                    result.backups.append(b)
                write_json(self._entry(name), files[name])
                result.written.append(name)
            self._entry(folder_rules.READY)
            b = folder_rules.withdraw_ready(self.folder, stamp)
            if b:
                result.backups.append(b)
                result.ready_withdrawn = True
            return result

    def mark_ready(self) -> dict:
        """Full ``check_folder``; when it passes, write READY = {"files": {name: sha256}}
        for the photo, scan, order.yaml and annotation files, then check again."""

        with self._lock:
            ready = self._entry("READY")
            result = check_folder(self.folder, self.config)
            errors = [p for p in result.problems if p.severity == "error" and p.file != "READY"]
            if errors:
                return {"ok": False, "problems": [p.to_json() for p in result.problems]}
            names = [self.photo_path.name, self.scan_path.name, "landmarks.json", "strokes.json"]
            if (self.folder / "order.yaml").is_file():
                names.append("order.yaml")
            manifest = {"files": {n: sha256_file(self._entry(n)) for n in sorted(names)},
                        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "by": "wrinkleproc annotate"}
            if ready.is_file():
                self._backup("READY", folder_rules.backup_stamp())
            write_json(ready, manifest)
            after = check_folder(self.folder, self.config)
            return {"ok": after.valid and after.ready, "manifest": manifest,
                    "problems": [p.to_json() for p in after.problems]}

    def preview(self) -> dict:
        """Align the saved landmarks and project the saved strokes (``.preview/``)."""
        mesh_mm = self.mesh().copy()
        if self.mm_per_unit != 1.0:
            mesh_mm.apply_scale(self.mm_per_unit)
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




# --------------------------------------------------------------------------------------
# HTTP


def _web_file(name: str) -> bytes:
    return resources.files("wrinkleproc").joinpath("web", name).read_bytes()


class Handler(BaseHTTPRequestHandler):
    """JSON API and static page.  ``server.annotator`` is the :class:`Annotator`."""

    server_version = "wrinkleproc-annotate"
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt, *args):  # quiet: one line per refused request only
        if getattr(self, "_refused", False) or not getattr(self, "command", None):
            what = f"{self.command or ''} {getattr(self, 'path', '')}"[:120]
            sys.stderr.write(f"annotate: refused {what}: {(fmt % args)[:200]}\n")

    # -- plumbing ---------------------------------------------------------------------
    def _send(self, status: int, body: bytes, ctype: str, extra: dict | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", "default-src 'self'; img-src 'self' data: blob:; "
                         "connect-src 'self'; frame-ancestors 'none'")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(to_jsonable(obj), allow_nan=False).encode("utf-8"),
                   "application/json; charset=utf-8")

    def _refuse(self, exc: Refused) -> None:
        self._refused = True
        self.log_message("%s", exc.message)
        # the body may be unread: never parse it as the next request on this connection
        self.close_connection = True
        self._send(exc.status, json.dumps({"ok": False, "error": exc.message,
                                           "problems": [p.to_json() for p in exc.problems]}).encode("utf-8"),
                   "application/json; charset=utf-8", {"Connection": "close"})

    def _check_host(self) -> None:
        """DNS-rebinding guard: only the address we serve on may be in Host (and Origin)."""
        port = self.server.server_address[1]
        allowed = {f"127.0.0.1:{port}", f"localhost:{port}"}
        if self.headers.get("Host", "") not in allowed:
            raise Refused(HTTPStatus.FORBIDDEN, "wrong Host header: open the page at the address the server printed.")
        origin = self.headers.get("Origin")
        if origin is not None and urlsplit(origin).netloc not in allowed:
            raise Refused(HTTPStatus.FORBIDDEN, "requests from other web pages are refused.")

    def _body(self) -> Any:
        ctype = self.headers.get("Content-Type", "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise Refused(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "the body must be sent as application/json.")
        if self.headers.get("Transfer-Encoding"):
            raise Refused(HTTPStatus.LENGTH_REQUIRED, "chunked bodies are refused; send Content-Length.")
        length = self.headers.get("Content-Length")
        try:
            n = int(length)
        except (TypeError, ValueError):
            raise Refused(HTTPStatus.LENGTH_REQUIRED, "Content-Length is required.") from None
        if n < 0:
            raise Refused(HTTPStatus.BAD_REQUEST, "Content-Length is negative.")
        if n > MAX_BODY:
            raise Refused(HTTPStatus.REQUEST_ENTITY_TOO_LARGE,
                          f"the body is {n} bytes, over the {MAX_BODY} byte limit.")
        raw = self.rfile.read(n)
        try:
            return json.loads(raw.decode("utf-8"), parse_constant=_no_constant)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise Refused(HTTPStatus.BAD_REQUEST, f"the body is not valid JSON ({exc}).") from None

    def _route(self) -> str:
        path = urlsplit(self.path).path
        if ".." in path or "//" in path or "\\" in path or "%" in path:
            raise Refused(HTTPStatus.NOT_FOUND, "no such page.")
        return path

    # -- methods ----------------------------------------------------------------------
    def do_GET(self) -> None:  # noqa: N802 (http.server naming)
        ann: Annotator = self.server.annotator
        try:
            self._check_host()
            path = self._route()
            if path in STATIC:
                name, ctype = STATIC[path]
                return self._send(HTTPStatus.OK, _web_file(name), ctype)
            if path == "/favicon.ico":
                return self._send(HTTPStatus.NO_CONTENT, b"", "image/x-icon")
            if path == "/api/state":
                return self._json(HTTPStatus.OK, ann.state())
            if path == "/api/photo":
                ctype = "image/png" if ann.photo_path.suffix.lower() == ".png" else "image/jpeg"
                return self._send(HTTPStatus.OK, ann._entry(ann.photo_path.name).read_bytes(), ctype)
            if path == "/api/preview/overlay.png":
                return self._send(HTTPStatus.OK, ann.overlay_png(), "image/png")
            raise Refused(HTTPStatus.NOT_FOUND, "no such page.")
        except Refused as exc:
            self._refuse(exc)
        except WrinkleprocError as exc:
            self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"ok": False, "error": str(exc),
                                                         "problems": [p.to_json() for p in exc.problems]})

    do_HEAD = do_GET

    def do_POST(self) -> None:  # noqa: N802
        ann: Annotator = self.server.annotator
        try:
            self._check_host()
            path = self._route()
            if path not in ("/api/save", "/api/ready", "/api/preview", "/api/scan/view", "/api/scan/pick"):
                raise Refused(HTTPStatus.NOT_FOUND, "no such API.")
            body = self._body()
            if not isinstance(body, dict):
                raise Refused(HTTPStatus.BAD_REQUEST, "the body must be a JSON object.")
            if path == "/api/save":
                res = ann.save(body.get("files"))
                return self._json(HTTPStatus.OK if res.ok else HTTPStatus.UNPROCESSABLE_ENTITY, res.to_json())
            if path == "/api/ready":
                res = ann.mark_ready()
                return self._json(HTTPStatus.OK if res["ok"] else HTTPStatus.UNPROCESSABLE_ENTITY, res)
            if path == "/api/preview":
                res = ann.preview()
                return self._json(HTTPStatus.OK if res["ok"] else HTTPStatus.UNPROCESSABLE_ENTITY, res)
            view = body.get("view") or {}
            if not isinstance(view, dict):
                raise Refused(HTTPStatus.BAD_REQUEST, "view must be an object.")
            if path == "/api/scan/view":
                return self._json(HTTPStatus.OK, ann.scan_view(view))
            return self._json(HTTPStatus.OK, ann.pick(view, body.get("x"), body.get("y")))
        except Refused as exc:
            self._refuse(exc)
        except WrinkleprocError as exc:
            self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"ok": False, "error": str(exc),
                                                         "problems": [p.to_json() for p in exc.problems]})
        except Exception as exc:  # noqa: BLE001 - the page shows it; the server keeps running
            traceback.print_exc()
            self._json(HTTPStatus.INTERNAL_SERVER_ERROR, {"ok": False, "error": f"internal error: "
                                                          f"{type(exc).__name__}: {exc}"})

    def do_PUT(self) -> None:  # noqa: N802
        self._refuse(Refused(HTTPStatus.METHOD_NOT_ALLOWED, "only GET and POST are served."))

    do_DELETE = do_PATCH = do_PUT


def _no_constant(token: str):
    raise ValueError(f"'{token}' is not a number JSON allows")


class AnnotateServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, annotator: Annotator, port: int = 0):
        self.annotator = annotator
        super().__init__(("127.0.0.1", int(port)), Handler)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/"


def serve(customer_dir: str | Path, port: int = 0, config: dict | None = None) -> AnnotateServer:
    """A server for ``customer_dir`` bound to 127.0.0.1 (``port`` 0 = any free port);
    call ``serve_forever()`` on it (or run it in a thread, as the tests do)."""
    return AnnotateServer(Annotator(customer_dir, config), port)


# --------------------------------------------------------------------------------------
# CLI


def add_arguments(parser) -> None:
    parser.add_argument("customer_dir", metavar="CUSTOMER_DIR", help="the customer folder to annotate")
    parser.add_argument("--port", type=int, default=None, help="port on 127.0.0.1 (default: config annotate.port; "
                        "0 = any free port)")
    parser.add_argument("--config", help="configuration file (default: config/config.yaml)")


def run(args) -> int:
    config = load_config(args.config)
    port = args.port if args.port is not None else int(annotate_config(config)["port"])
    try:
        server = serve(args.customer_dir, port, config)
    except WrinkleprocError as exc:
        for line in exc.reasons:
            print(line, file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"annotate: cannot listen on 127.0.0.1:{port} ({exc.strerror}); try --port 0 for any free port.",
              file=sys.stderr)
        return 2
    print(f"Annotating {server.annotator.customer}: open {server.url} (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0
