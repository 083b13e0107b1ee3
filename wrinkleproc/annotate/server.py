"""The annotation page's HTTP side: the standard library's ``ThreadingHTTPServer`` on
127.0.0.1 only, serving the static page (``wrinkleproc/web/``) and the JSON API of one
:class:`~wrinkleproc.annotate.session.Annotator` (table in :mod:`wrinkleproc.annotate`).

What it refuses (and writes nothing for): paths with ``..``, ``//``, ``\\`` or ``%``;
methods other than GET/HEAD/POST; a ``Host`` or ``Origin`` that is not the server's own
address (DNS rebinding, other web pages); bodies that are not ``application/json``, have
no ``Content-Length``, are chunked, over :data:`MAX_BODY` (refused from the header,
before reading) or not strict JSON (NaN included).  A browser that goes away mid-answer
(a tab closed while a view renders) ends that connection quietly.
"""

from __future__ import annotations

import json
import sys
import traceback
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from wrinkleproc.annotate.session import Annotator, Refused
from wrinkleproc.errors import WrinkleprocError
from wrinkleproc.fileio import to_jsonable

MAX_BODY = 2 * 1024 * 1024
STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
          "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/app.js": ("app.js", "text/javascript; charset=utf-8"),
          "/style.css": ("style.css", "text/css; charset=utf-8")}
#: errors of a client that went away (tab closed, page reloaded mid-answer): not ours to report
GONE = (BrokenPipeError, ConnectionResetError, ConnectionAbortedError)
#: POST path -> (Annotator method, the body's keys passed to it)
POSTS = {
    "/api/save": ("save", ("files",)),
    "/api/ready": ("mark_ready", ()),
    "/api/preview": ("preview", ()),
    "/api/scan/view": ("scan_view", ("view",)),
    "/api/scan/pick": ("pick", ("view", "x", "y")),
    "/api/check": ("check_landmarks", ("landmarks", "strokes", "suggested")),
    "/api/print-preview": ("print_preview", ("strokes", "landmarks")),
    "/api/suggest": ("suggest", ("landmarks",)),
    "/api/landmarks/auto": ("place_automatically", ()),
}


def _web_file(name: str) -> bytes:
    return resources.files("wrinkleproc").joinpath("web", name).read_bytes()


def _no_constant(token: str):
    raise ValueError(f"'{token}' is not a number JSON allows")


def _status(res: Any) -> int:
    """200 unless the answer says it is not ok (then 422: the page shows its problems)."""
    ok = res.ok if hasattr(res, "ok") else (res.get("ok", True) if isinstance(res, dict) else True)
    return HTTPStatus.OK if ok else HTTPStatus.UNPROCESSABLE_ENTITY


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
        if hasattr(obj, "to_json"):
            obj = obj.to_json()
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

    def _problems(self, exc: WrinkleprocError) -> None:
        self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"ok": False, "error": str(exc),
                                                     "problems": [p.to_json() for p in exc.problems]})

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

    def _guarded(self, serve) -> None:
        """Run ``serve``; turn refusals and operator problems into answers, keep the server
        running on a bug (the page shows it), and stay silent when the browser went away."""
        try:
            try:
                serve()
            except Refused as exc:
                self._refuse(exc)
            except WrinkleprocError as exc:
                self._problems(exc)
            except GONE:
                raise
            except Exception as exc:  # noqa: BLE001 - the page shows it; the server keeps running
                traceback.print_exc()
                self._json(HTTPStatus.INTERNAL_SERVER_ERROR, {"ok": False, "error": f"internal error: "
                                                              f"{type(exc).__name__}: {exc}"})
        except GONE:
            self.close_connection = True

    # -- methods ----------------------------------------------------------------------
    def _get(self) -> None:
        ann: Annotator = self.server.annotator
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
        if path == "/api/scan/cloud":
            return self._json(HTTPStatus.OK, ann.preview_cloud())
        raise Refused(HTTPStatus.NOT_FOUND, "no such page.")

    def _post(self) -> None:
        ann: Annotator = self.server.annotator
        self._check_host()
        path = self._route()
        if path not in POSTS:
            raise Refused(HTTPStatus.NOT_FOUND, "no such API.")
        body = self._body()
        if not isinstance(body, dict):
            raise Refused(HTTPStatus.BAD_REQUEST, "the body must be a JSON object.")
        method, keys = POSTS[path]
        args = [body.get(k) for k in keys]
        if "view" in keys and not isinstance(args[0] or {}, dict):
            raise Refused(HTTPStatus.BAD_REQUEST, "view must be an object.")
        if "view" in keys:
            args[0] = args[0] or {}
        res = getattr(ann, method)(*args)
        self._json(_status(res), res)

    def do_GET(self) -> None:  # noqa: N802 (http.server naming)
        self._guarded(self._get)

    do_HEAD = do_GET

    def do_POST(self) -> None:  # noqa: N802
        self._guarded(self._post)

    def do_PUT(self) -> None:  # noqa: N802
        self._guarded(lambda: self._refuse(Refused(HTTPStatus.METHOD_NOT_ALLOWED, "only GET and POST are served.")))

    do_DELETE = do_PATCH = do_PUT


class AnnotateServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, annotator: Annotator, port: int = 0):
        self.annotator = annotator
        super().__init__(("127.0.0.1", int(port)), Handler)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/"

    def handle_error(self, request, client_address) -> None:
        """A browser that went away is not an error; anything else: one traceback."""
        if isinstance(sys.exc_info()[1], GONE):
            return
        super().handle_error(request, client_address)


def serve(customer_dir: str | Path, port: int = 0, config: dict | None = None) -> AnnotateServer:
    """A server for ``customer_dir`` bound to 127.0.0.1 (``port`` 0 = any free port);
    call ``serve_forever()`` on it (or run it in a thread, as the tests do)."""
    return AnnotateServer(Annotator(customer_dir, config), port)
