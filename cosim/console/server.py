"""The console's HTTP server: 127.0.0.1 only, a per-run token on every request, files from the package.

Routes (each needs ``?token=...`` or the ``X-Console-Token`` header; 403 without it):

``GET /``, ``GET /static/<file>``
    the page and its script and style (``static/``: nothing from the internet);
``GET /api/info``
    signals, their units, the tunable parameters (unit, bounds, start value), the run's time axis;
    answered once the run's units are initialized (503 after ``READY_WAIT`` s: the page asks again);
``GET /api/stream``
    server-sent events, 25 a second: new samples of the plotted signals and the run state (time,
    real-time factor, overruns, pause) in each; the rig's safety state and latched faults, the fault
    columns, the tunable parameters' current values and the changes so far when they change;
``POST /api/set`` ``{"name": "mrac.k_1", "value": 6}``
    a parameter change: checked (tunable, finite, within its bounds) and applied before the next
    macro step; the answer is the change as the events sidecar records it, or 400 with the reason;
``POST /api/control`` ``{"action": "pause" | "resume" | "stop"}``.
"""

from __future__ import annotations

import hmac
import json
import math
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

STATIC = Path(__file__).with_name("static")
#: server-sent events per second
REFRESH_HZ = 25.0
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".png": "image/png"}
MAX_BODY = 4096
#: how long ``/api/info`` waits for the run to finish initializing before answering 503 [s]
READY_WAIT = 10.0


def _finite(value: Any) -> Any:
    """JSON has no inf/NaN: those become None (lists and dicts walked)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


def _json(data: Any) -> bytes:
    return json.dumps(_finite(data), allow_nan=False, default=str).encode()


_ENCODE = json.JSONEncoder(allow_nan=True, default=str, separators=(",", ":")).encode


def _stream_json(data: Any) -> bytes:
    """:func:`_json` for the stream's numbers, in C: encoded with NaN/Infinity, which then become null
    (the stream holds numbers and names of ours, never the text "NaN" or "Infinity")."""
    text = _ENCODE(data)
    if "NaN" in text or "Infinity" in text:
        text = text.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")
    return text.encode()


class ConsoleServer:
    def __init__(self, console: Any, host: str = "127.0.0.1", port: int = 0) -> None:
        self.console = console
        handler = type("Handler", (_Handler,), {"console": console, "server_closing": threading.Event()})
        self._closing = handler.server_closing
        self.httpd = ThreadingHTTPServer((host, port), handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.1},
                                        name="cosim-console", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._closing.set()
        time.sleep(2.0 / REFRESH_HZ)  # the streams send their last state
        self.httpd.shutdown()
        self.httpd.server_close()


class _Handler(BaseHTTPRequestHandler):
    console: Any
    server_closing: threading.Event
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        pass  # the run's terminal is not the server's log

    # -- access ----------------------------------------------------------------------------------------
    def _authorised(self, query: dict[str, list[str]]) -> bool:
        given = self.headers.get("X-Console-Token") or (query.get("token") or [""])[0]
        return hmac.compare_digest(given.encode(), self.console.token.encode())

    def _send(self, status: int, body: bytes, content_type: str = "application/json") -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _refuse(self) -> None:
        self._send(HTTPStatus.FORBIDDEN, _json({"ok": False, "error": "missing or wrong console token"}))

    # -- routes ----------------------------------------------------------------------------------------
    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        url = urlsplit(self.path)
        query = parse_qs(url.query)
        if not self._authorised(query):
            self._refuse()
            return
        if url.path in ("/", "/index.html"):
            self._file("console.html")
        elif url.path.startswith("/static/"):
            self._file(url.path[len("/static/"):])
        elif url.path == "/api/info":
            if self.console.ready.wait(READY_WAIT):
                self._send(HTTPStatus.OK, _json(self.console.info()))
            else:  # the page asks again
                self._send(HTTPStatus.SERVICE_UNAVAILABLE, _json({"ok": False, "error": "the run is still "
                                                                  "initializing its units"}))
        elif url.path == "/api/state":
            self._send(HTTPStatus.OK, _json(self.console.snapshot(0)[1]))
        elif url.path == "/api/stream":
            self._stream()
        else:
            self._send(HTTPStatus.NOT_FOUND, _json({"ok": False, "error": f"no such page {url.path}"}))

    def do_POST(self) -> None:  # noqa: N802
        url = urlsplit(self.path)
        if not self._authorised(parse_qs(url.query)):
            self._refuse()
            return
        length = int(self.headers.get("Content-Length") or 0)
        if not 0 < length <= MAX_BODY:
            self._send(HTTPStatus.BAD_REQUEST, _json({"ok": False, "error": "a JSON body is needed"}))
            return
        try:
            body = json.loads(self.rfile.read(length))
            if not isinstance(body, dict):
                raise ValueError("not an object")
        except ValueError:
            self._send(HTTPStatus.BAD_REQUEST, _json({"ok": False, "error": "the body is not a JSON object"}))
            return
        if url.path == "/api/set":
            name, value = body.get("name"), body.get("value")
            if not isinstance(name, str) or "." not in name:
                result = {"ok": False, "error": "name a parameter as INSTANCE.VARIABLE"}
            elif name not in {p["name"] for p in self.console.params}:
                result = {"ok": False, "error": f"{name} is not a tunable parameter of this run"}
            else:
                result = self.console.submit("set", name, value)
        elif url.path == "/api/control":
            action = body.get("action")
            if action not in ("pause", "resume", "stop"):
                result = {"ok": False, "error": f"unknown action {action!r} (pause, resume, stop)"}
            else:
                result = self.console.submit(action)
        else:
            self._send(HTTPStatus.NOT_FOUND, _json({"ok": False, "error": f"no such action {url.path}"}))
            return
        self._send(HTTPStatus.OK if result.get("ok") else HTTPStatus.BAD_REQUEST, _json(result))

    def _file(self, name: str) -> None:
        path = (STATIC / name).resolve()
        if STATIC.resolve() not in path.parents or not path.is_file() or path.suffix not in _TYPES:
            self._send(HTTPStatus.NOT_FOUND, _json({"ok": False, "error": f"no such file {name}"}))
            return
        body = path.read_bytes()
        if name == "console.html":  # the token goes into the page's requests
            body = body.replace(b"{{TOKEN}}", self.console.token.encode())
        self._send(HTTPStatus.OK, body, _TYPES[path.suffix])

    def _stream(self) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        after = 0
        period = 1.0 / REFRESH_HZ
        sent: dict[str, Any] = {}
        sent_events = -1
        due = time.monotonic()
        try:
            while True:
                ends = self.server_closing.is_set()
                after, data = self.console.snapshot(after)
                for key in ("params", "safety", "faults"):
                    if key in sent and data[key] == sent[key]:
                        del data[key]  # unchanged since the last message
                    else:
                        sent[key] = data[key]
                if data["events_total"] == sent_events:
                    del data["events"]  # no new change
                else:
                    sent_events = data["events_total"]
                self.wfile.write(b"data: " + _stream_json(data) + b"\n\n")
                self.wfile.flush()
                if ends:
                    return
                # REFRESH_HZ messages a second whatever each one took; behind by more than one: no burst
                due = max(due + period, time.monotonic())
                self.server_closing.wait(due - time.monotonic())
        except (BrokenPipeError, ConnectionResetError, OSError):
            return
