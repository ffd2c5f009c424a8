"""The preference-labelling web page: a stdlib ``http.server`` in front of a `LabelStore`.

A person sees the two segments of the oldest unanswered query animated side by side and says
which robot behaved better. Routes:

- ``GET /``: the page (``static/label.html``; ``/label.js`` and ``/label.css`` beside it);
- ``GET /api/query``: ``{"query_id", "left_id", "right_id", "left": frames, "right": frames,
  "remaining", "dt"}`` for the oldest unanswered query, or ``{"done": true, "remaining": 0}``;
- ``POST /api/answer`` with JSON ``{"query_id": int, "choice": "left"|"right"|"equal"|"skip",
  "annotator": str}``: stores the label with ``teacher="human:<annotator>"`` and answers like
  ``GET /api/query`` (the next query), plus ``"answered": query_id``.

``frames`` is one dict per step: ``robot`` ``[x, y, radius]``, ``goal`` ``[x, y]``, ``people``
``[[x, y, radius, is_static], ...]`` (real agents only; ``is_static`` 0 or 1), ``absorbing``
(bool: padding after the episode ended) and ``event`` (int, ``keys.EVENT_*``).

Errors are JSON ``{"error": message, "field": ..., "value": ..., "allowed": ...}``: 400 for bad
input, 404 for an unknown query id or path, 409 for a query that already has a label, 411 / 413 /
415 for a missing, oversized or non-JSON body, 500 (with the exception) for a server error (the JSON content type also keeps other web pages from posting
labels: a cross-origin JSON POST needs a CORS preflight, which this server never grants).
"""
from __future__ import annotations

import json
import signal
import threading
import traceback
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from navidiff import keys

STATIC_DIR = Path(__file__).resolve().parent / "static"
# path -> (file under STATIC_DIR, content type); nothing else is served from disk.
STATIC_FILES = {
    "/": ("label.html", "text/html; charset=utf-8"),
    "/index.html": ("label.html", "text/html; charset=utf-8"),
    "/label.js": ("label.js", "text/javascript; charset=utf-8"),
    "/label.css": ("label.css", "text/css; charset=utf-8"),
}
CHOICES = {"left": 0.0, "right": 1.0, "equal": 0.5, "skip": None}  # choice -> pref (0 = left better)
MAX_BODY = 64 * 1024  # bytes
MAX_ANNOTATOR = 64  # characters
DIGITS = 3  # decimals of the coordinates sent to the page (mm)


def segment_frames(seg: Any) -> list[dict[str, Any]]:
    """A segment TensorDict (H,) -> the per-step frames the page draws (see the module docstring)."""
    robot = seg[keys.ROBOT_STATE].detach().cpu().double()
    agents = seg[keys.AGENTS].detach().cpu().double()
    mask = seg[keys.AGENT_MASK].detach().cpu().bool()
    static = seg[keys.AGENT_IS_STATIC].detach().cpu().bool()
    event = seg[keys.EVENT].detach().cpu().reshape(-1).long()
    absorbing = seg["absorbing"].detach().cpu().reshape(-1).bool()
    r = lambda v: round(float(v), DIGITS)  # noqa: E731
    frames = []
    for t in range(robot.shape[0]):
        people = [
            [r(agents[t, i, 0]), r(agents[t, i, 1]), r(agents[t, i, 4]), int(static[t, i])]
            for i in range(agents.shape[1])
            if mask[t, i]
        ]
        frames.append({
            "robot": [r(robot[t, 0]), r(robot[t, 1]), r(robot[t, 4])],
            "goal": [r(robot[t, 5]), r(robot[t, 6])],
            "people": people,
            "absorbing": bool(absorbing[t]),
            "event": int(event[t]),
        })
    return frames


class BadRequest(Exception):
    """An HTTP error answered as JSON: ``status`` and the body fields."""

    def __init__(self, status: HTTPStatus, error: str, **fields: Any) -> None:
        super().__init__(error)
        self.status, self.body = status, {"error": error, **fields}


class LabelServer(ThreadingHTTPServer):
    """`ThreadingHTTPServer` holding the store; one lock makes check-then-write of answers atomic."""

    daemon_threads = True
    verbose = False  # log requests to stderr (`serve` turns it on)

    def __init__(self, address: tuple[str, int], store: Any, annotator_default: str = "anonymous",
                 dt: float = 0.25) -> None:
        super().__init__(address, LabelHandler)
        self.store, self.annotator_default, self.dt = store, annotator_default, dt
        self.lock = threading.Lock()

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    # --- store access ------------------------------------------------------------------------
    def _sql(self, sql: str, args: tuple = ()) -> list[tuple]:
        """Read-only SQL on the store's tables (see label_store.py), through its own locked connection."""
        return [tuple(r) for r in self.store._read(sql, args)]

    def remaining(self) -> int:
        """Number of queries without a label (a skip answers its query)."""
        return int(self.store.counts()["unanswered"])

    def query(self, query_id: int) -> tuple[str, str, bool] | None:
        """(left id, right id, answered) of a query, None when there is no such query."""
        if not -(2**63) <= query_id < 2**63:  # outside SQLite's integers: no such row
            return None
        rows = self._sql(
            "SELECT q.left, q.right, EXISTS (SELECT 1 FROM labels l WHERE l.query_id = q.id) "
            "FROM queries q WHERE q.id = ?", (query_id,))
        return (str(rows[0][0]), str(rows[0][1]), bool(rows[0][2])) if rows else None

    def next_payload(self) -> dict[str, Any]:
        """The JSON of ``GET /api/query``."""
        q = self.store.next_query()
        if q is None:
            return {"done": True, "remaining": 0}
        left, right = self.store.segments([q["left"], q["right"]]).unbind(0)
        return {
            "query_id": int(q["id"]),
            "left_id": str(q["left"]),
            "right_id": str(q["right"]),
            "left": segment_frames(left),
            "right": segment_frames(right),
            "remaining": self.remaining(),
            "dt": self.dt,
        }

    def answer(self, body: Any) -> dict[str, Any]:
        """Validates and stores one answer; returns the next query's payload."""
        if not isinstance(body, dict):
            raise BadRequest(HTTPStatus.BAD_REQUEST, "the body must be a JSON object",
                             field="body", value=type(body).__name__, allowed=["object"])
        qid = body.get("query_id")
        if isinstance(qid, bool) or not isinstance(qid, int):
            raise BadRequest(HTTPStatus.BAD_REQUEST, f"query_id={qid!r}: expected an integer query id",
                             field="query_id", value=qid, allowed="integer")
        choice = body.get("choice")
        if not isinstance(choice, str) or choice not in CHOICES:
            raise BadRequest(HTTPStatus.BAD_REQUEST,
                             f"choice={choice!r}: expected one of {', '.join(CHOICES)}",
                             field="choice", value=choice, allowed=list(CHOICES))
        annotator = body.get("annotator", "")
        if annotator is None:
            annotator = ""
        if not isinstance(annotator, str) or len(annotator.strip()) > MAX_ANNOTATOR \
                or any(not c.isprintable() for c in annotator):
            raise BadRequest(HTTPStatus.BAD_REQUEST,
                             f"annotator={annotator!r}: expected a printable name of at most {MAX_ANNOTATOR} characters",
                             field="annotator", value=annotator, allowed=f"string, <= {MAX_ANNOTATOR} characters")
        annotator = annotator.strip() or self.annotator_default
        with self.lock:
            q = self.query(qid)
            if q is None:
                raise BadRequest(HTTPStatus.NOT_FOUND, f"query_id={qid}: no such query",
                                 field="query_id", value=qid)
            left, right, answered = q
            if answered:
                raise BadRequest(HTTPStatus.CONFLICT, f"query_id={qid}: already answered",
                                 field="query_id", value=qid)
            self.store.add_label(left, right, CHOICES[choice], teacher=f"human:{annotator}",
                                 query_id=qid, skipped=choice == "skip")
        return {"answered": qid, **self.next_payload()}


class LabelHandler(BaseHTTPRequestHandler):
    server: LabelServer
    server_version = "navidiff-label/1"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - stdlib signature
        if self.server.verbose:
            super().log_message(format, *args)

    def _send(self, status: int, body: bytes, content_type: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def _error(self, err: BadRequest) -> None:
        self.close_connection = True  # the request body may be unread: do not reuse the connection
        self._json(err.status, err.body)

    def _internal(self, exc: Exception) -> None:
        traceback.print_exc()
        self._error(BadRequest(HTTPStatus.INTERNAL_SERVER_ERROR, f"{type(exc).__name__}: {exc}"))

    def do_GET(self) -> None:  # noqa: N802 - stdlib name
        path = self.path.split("?", 1)[0]
        try:
            if path in STATIC_FILES:
                name, ctype = STATIC_FILES[path]
                self._send(HTTPStatus.OK, (STATIC_DIR / name).read_bytes(), ctype)
            elif path == "/api/query":
                self._json(HTTPStatus.OK, self.server.next_payload())
            else:
                raise BadRequest(HTTPStatus.NOT_FOUND, f"no such path: {path}", field="path", value=path)
        except BadRequest as err:
            self._error(err)
        except Exception as exc:  # noqa: BLE001 - answer the page instead of dropping the connection
            self._internal(exc)

    do_HEAD = do_GET

    def do_POST(self) -> None:  # noqa: N802 - stdlib name
        path = self.path.split("?", 1)[0]
        try:
            if path != "/api/answer":
                raise BadRequest(HTTPStatus.NOT_FOUND, f"no such path: {path}", field="path", value=path)
            ctype = (self.headers.get("Content-Type") or "").split(";", 1)[0].strip().lower()
            if ctype != "application/json":
                raise BadRequest(HTTPStatus.UNSUPPORTED_MEDIA_TYPE, f"Content-Type={ctype!r}: expected application/json",
                                 field="Content-Type", value=ctype, allowed=["application/json"])
            try:
                length = int(self.headers.get("Content-Length", ""))
            except ValueError:
                length = -1
            if length < 0 or length > MAX_BODY:
                raise BadRequest(HTTPStatus.REQUEST_ENTITY_TOO_LARGE if length > MAX_BODY else HTTPStatus.LENGTH_REQUIRED,
                                 f"Content-Length={self.headers.get('Content-Length')!r}: expected 0..{MAX_BODY} bytes",
                                 field="Content-Length", value=self.headers.get("Content-Length"),
                                 allowed=f"0..{MAX_BODY}")
            raw = self.rfile.read(length)
            try:
                body = json.loads(raw or b"null")
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise BadRequest(HTTPStatus.BAD_REQUEST, f"the body is not JSON: {e}", field="body",
                                 value=raw[:200].decode("utf-8", "replace"), allowed=["JSON object"]) from None
            self._json(HTTPStatus.OK, self.server.answer(body))
        except BadRequest as err:
            self._error(err)
        except Exception as exc:  # noqa: BLE001 - answer the page instead of dropping the connection
            self._internal(exc)


def make_server(store: Any, host: str = "127.0.0.1", port: int = 0, annotator_default: str = "anonymous",
                dt: float = 0.25) -> LabelServer:
    """A labelling server on ``host:port`` (port 0: a free one, see ``server.server_address``).

    Binds 127.0.0.1 by default: the page has no authentication, anyone who reaches it can label.
    Run it with ``server.serve_forever()`` (e.g. in a thread) and stop it with ``shutdown()`` then
    ``server_close()``.
    """
    return LabelServer((host, port), store, annotator_default=annotator_default, dt=dt)


def serve(store: Any, host: str = "127.0.0.1", port: int = 8765, annotator_default: str = "anonymous",
          dt: float = 0.25, verbose: bool = True) -> None:
    """Serves the page until Ctrl-C (SIGINT) or SIGTERM, printing its URL.

    Both signals get a handler that raises KeyboardInterrupt, so the server stops even when the process
    started with SIGINT ignored (a parent that ignores it, or a shell's background job, passes that on).
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.default_int_handler)
    server = make_server(store, host, port, annotator_default, dt)
    server.verbose = verbose
    print(f"labelling page: {server.url}  (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped", flush=True)
    finally:
        server.server_close()
