"""The console's HTTP server, in a process of its own: 127.0.0.1 only, a per-run token on every request,
files from the package.

The run's process keeps only :class:`ConsoleServer`, its handle on the server's process: the listening
socket (bound there, so the URL is known at once and an early browser waits in its backlog), two pipes
and the process (the ``spawn`` context: a fresh interpreter, never a fork of a process with FMUs loaded).
The server's process (:func:`serve`) answers HTTP in threads from a :class:`~.view.ConsoleView` built
from the loop's messages and the shared sample ring (:mod:`.ring`): it never takes the loop's
interpreter lock.  It dies with the run: asked to at the end (:meth:`ConsoleServer.stop`), killed with
its parent (``PR_SET_PDEATHSIG``: a crash, a ``kill -9``), or at the end of the loop's pipe; Ctrl-C
is the run's (the server ignores SIGINT and is stopped by the run's end).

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

import contextlib
import ctypes
import hmac
import json
import math
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from ..errors import SimulationError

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


#: how long the run waits, before its first step, for the server's process to be up [s]
UP_WAIT = 60.0
#: how long the server's process has to end once asked to [s]
STOP_WAIT = 5.0
_PR_SET_PDEATHSIG = 1


class ConsoleServer:
    """The run's handle on the console's server process (see the module docstring).

    Made by :meth:`Console.attach` (or by hand: a test feeding a console), it binds the port and
    connects ``console`` to the process (:meth:`Console.connect`); :meth:`start` starts the process,
    :meth:`wait_up` waits for it (before the run's first step), :meth:`stop` ends it.  The loop talks to
    it through :meth:`send` (never blocking: a server that does not keep up is dropped, the run goes on),
    :meth:`next_request` and :meth:`answer`.
    """

    def __init__(self, console: Any, host: str = "127.0.0.1", port: int = 0) -> None:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind((host, port))
            listener.listen(32)
        except OSError:
            listener.close()
            raise
        self.port = listener.getsockname()[1]
        context = multiprocessing.get_context("spawn")
        self._requests, requests_end = context.Pipe(duplex=False)  # server -> loop: "up", requests
        messages_end, self._messages = context.Pipe(duplex=False)  # loop -> server: the run's messages
        os.set_blocking(self._messages.fileno(), False)  # the loop never waits for the server
        self.process = context.Process(target=serve, args=(listener, messages_end, requests_end, os.getpid(),
                                                           host), name="cosim-console", daemon=True)
        self._child_ends: list[Any] = [listener, messages_end, requests_end]
        self.alive = True
        self.up = False
        console.connect(self)

    # -- the process ---------------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the server's process (at the run's priority, never SCHED_FIFO; SIGINT is the run's)."""
        with _normal_scheduling(), _sigint_blocked():
            self.process.start()
        for end in self._child_ends:  # the process has its copies: the port lives as long as it does
            end.close()
        self._child_ends = []

    def wait_up(self, timeout: float = UP_WAIT) -> None:
        """Wait until the server's process serves; a :class:`SimulationError` if it ends or never does."""
        if self.up or not self.alive:
            return
        try:
            if self._requests.poll(timeout):
                if json.loads(self._requests.recv_bytes())[0] == "up":
                    self.up = True
                    return
        except (EOFError, OSError, ValueError):
            pass
        self.process.join(0.5)
        code = self.process.exitcode
        self.stop()
        raise SimulationError("console: the server's process " + (
            f"ended before it served (exit code {code}; a script that runs a console must start it "
            "under `if __name__ == \"__main__\":`, as multiprocessing's spawn needs)" if code is not None
            else f"did not start in {timeout:g} s"))

    def stop(self) -> None:
        """Ask the server's process to end (its streams send the run's last state), then make sure."""
        if self.alive and self.process.exitcode is None:
            self.send(("close",))
        if self.process.pid is not None:
            self.process.join(STOP_WAIT)
            if self.process.exitcode is None:
                self.process.kill()
                self.process.join(STOP_WAIT)
        self._close()

    def _close(self) -> None:
        self.alive = False
        for end in (self._requests, self._messages, *self._child_ends):
            end.close()
        self._child_ends = []

    def _lose(self, why: str) -> None:
        """The server's process is gone or does not keep up: the run goes on without it."""
        if self.alive:
            print(f"console: the server's process {why}; the run goes on without its console",
                  file=sys.stderr, flush=True)
            self._close()  # the end of its pipe ends it, if it still runs

    # -- for the loop ----------------------------------------------------------------------------------------
    def send(self, message: tuple[Any, ...]) -> None:
        """One message to the server; never waits (the pipe full: the server is dropped)."""
        if not self.alive:
            return
        try:
            self._messages.send(message)
        except (BlockingIOError, InterruptedError):
            self._lose("does not keep up")
        except OSError as exc:
            self._lose(f"has gone ({exc.strerror or type(exc).__name__})")

    def answer(self, request: int, result: dict[str, Any]) -> None:
        self.send(("answer", request, result))

    def poll(self, timeout: float) -> bool:
        """Whether a request (or the end of the pipe) is there to read, waiting up to ``timeout`` s."""
        if not self.alive:
            return False
        try:
            return self._requests.poll(timeout)
        except OSError:
            return True  # next_request says what happened

    def next_request(self, timeout: float = 0.0) -> list[Any] | None:
        """The next request of the page: ``["request", id, kind, name, value, deadline]`` (None: none
        waits, after ``timeout`` seconds)."""
        while self.alive:
            try:
                if not self._requests.poll(timeout):
                    return None
                message = json.loads(self._requests.recv_bytes())
            except (EOFError, OSError, ValueError):
                self._lose(f"has gone (exit code {self.process.exitcode})")
                return None
            if message[0] == "request":
                return message
            self.up = True  # "up", read late
        return None


@contextlib.contextmanager
def _normal_scheduling() -> Any:
    """The calling thread at SCHED_OTHER meanwhile (a process started from it inherits its policy)."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    except (AttributeError, OSError):
        policy = None
    if policy is None or policy == os.SCHED_OTHER:
        yield
        return
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, policy, param)


@contextlib.contextmanager
def _sigint_blocked() -> Any:
    """SIGINT blocked in the calling thread meanwhile: a process started from it starts so, until it
    ignores SIGINT (a Ctrl-C meanwhile is the run's, delivered once unblocked)."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# -- the server's process ---------------------------------------------------------------------------------
class _Link:
    """The server's end of the pipe to the loop (requests, from the handler threads)."""

    def __init__(self, connection: Any) -> None:
        self.connection = connection
        self.lock = threading.Lock()

    def send(self, message: list[Any]) -> None:
        with self.lock:
            self.connection.send_bytes(json.dumps(message).encode())

    def send_request(self, rid: int, kind: str, name: str, value: Any, deadline: float) -> None:
        self.send(["request", rid, kind, name, value, deadline])


def _die_with(parent: int) -> None:
    """SIGKILL when the run's process dies (Linux); gone already: end now."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass  # elsewhere the end of the loop's pipe still ends the server
    if os.getppid() != parent:
        os._exit(0)


def serve(listener: socket.socket, messages: Any, requests: Any, parent: int, host: str) -> None:
    """The server's process: the HTTP server on ``listener`` until the run says "close" or is gone."""
    _die_with(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the run's: it stops this server itself
    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_DFL)  # (importing cosim under the run's argv recorded them)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    from .view import ConsoleView

    view = ConsoleView()
    try:
        view.apply(messages.recv())  # the run's configuration, with the token
    except (EOFError, OSError):
        return
    link = _Link(requests)
    view.link = link
    handler = type("Handler", (_Handler,), {"console": view, "server_closing": threading.Event()})
    httpd = ThreadingHTTPServer(listener.getsockname(), handler, bind_and_activate=False)
    httpd.socket.close()
    httpd.socket = listener
    httpd.server_name, httpd.server_port = host, listener.getsockname()[1]
    httpd.daemon_threads = True
    threading.Thread(target=_follow, args=(messages, view, handler.server_closing, httpd),
                     name="cosim-console-messages", daemon=True).start()
    try:
        link.send(["up"])
    except OSError:
        return
    httpd.serve_forever(poll_interval=0.1)
    httpd.server_close()  # the port stops listening here
    # out now: a stream thread may still hold a view of the shared memory, which the interpreter's
    # shutdown would then fail to unmap, noisily (the kernel unmaps it; the run's process removes it)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _follow(messages: Any, view: Any, closing: threading.Event, httpd: ThreadingHTTPServer) -> None:
    """The loop's messages into the view, until "close" or the end of the pipe (the run is gone)."""
    try:
        while True:
            message = messages.recv()
            if message[0] == "close":
                break
            view.apply(message)
    except Exception:  # noqa: BLE001 - the end of the pipe, or a broken one: the run is gone either way
        if view.state not in ("finished", "failed"):
            view.apply(("state", "failed", "the run's process has gone"))
    closing.set()
    time.sleep(2.0 / REFRESH_HZ)  # the streams send their last state
    httpd.shutdown()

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
        self.console.ready.wait(READY_WAIT)  # the run's signals known (the page asks /api/info first)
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
