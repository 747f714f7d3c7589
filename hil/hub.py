"""A loopback CAN hub speaking the socketcand protocol, for a rig in another process.

python-can's ``socketcand`` interface is a client of `socketcand
<https://github.com/linux-can/socketcand>`_, which bridges a SocketCAN
device to TCP.  This kernel has no SocketCAN, so :class:`LoopbackHub` plays
socketcand's part itself: a TCP server on 127.0.0.1 only, where every frame
one client sends (``< send ID LEN B0 .. >`` in raw mode) reaches every other
client on the same channel (``< frame ID SECONDS DATA >``), like a CAN bus.
The master then uses the unchanged python-can client
(``interface = "socketcand"``): a configuration, no special code.

One extension for fault injection: ``< senderror ID >`` from a client reaches
the others as socketcand's error frame ``< error ID SECONDS >`` (python-can
turns that into an error frame with that class in the CAN ID).
:class:`HubClientBus` sends python-can error frames that way.

Hardening (any local process can reach a loopback port):

* a per-session token: a client opens its channel as ``< open CHANNEL#TOKEN >``
  (so python-can's unchanged client works: the token rides in the channel
  name); any other first command, or a wrong token, closes the connection
  (counted in :attr:`LoopbackHub.rejected`).  :meth:`LoopbackHub.write_token`
  puts the token in a file only the user can read (mode 0600);
* every buffer is bounded: a command longer than :data:`MAX_COMMAND` bytes
  (a stream without delimiters) is dropped, a client whose socket does not
  take a frame within :data:`SEND_TIMEOUT` is disconnected, at most
  :data:`MAX_CLIENTS` clients;
* a connection that has not opened its channel with the token within
  :data:`AUTH_TIMEOUT` is closed; such connections have their own
  :data:`MAX_PENDING` slots (the oldest closed for a new one), so idle
  connections never keep the token holder out;
* malformed commands (bad hex, lengths, unknown verbs) are dropped and
  counted (:attr:`LoopbackHub.malformed`), never a dead thread or a traceback.
"""

from __future__ import annotations

import hmac
import os
import re
import secrets
import socket
import threading
import time
from pathlib import Path

import can
from can.interfaces.socketcand.socketcand import SocketCanDaemonBus

LOOPBACK = "127.0.0.1"
#: bounds of the hub (docs/reliability.md)
MAX_COMMAND = 256  # bytes between '<' and '>' (a frame command needs about 40)
MAX_CLIENTS = 16  # authenticated clients (those that opened a channel with the token)
MAX_PENDING = 16  # connections that have not sent the token yet (the oldest is closed for a new one)
AUTH_TIMEOUT = 2.0  # s for a new connection to open its channel with the token, else it is closed
SEND_TIMEOUT = 0.5  # s for a client's socket to take one frame
MAX_MALFORMED = 1000  # a client sending more malformed commands is disconnected
_HEX_ID = re.compile(r"[0-9A-Fa-f]{1,8}")
_HEX_BYTE = re.compile(r"[0-9A-Fa-f]{1,2}")


class _Client:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.channel: str | None = None
        self.raw = False
        self.lock = threading.Lock()
        self.malformed = 0
        self.deadline = time.monotonic() + AUTH_TIMEOUT  # to authenticate by

    def send(self, text: str) -> None:
        with self.lock:
            self.sock.sendall(text.encode("ascii"))


def with_token(channel: str, token: str | None) -> str:
    """The channel name a client opens: ``CHANNEL#TOKEN``."""
    return f"{channel}#{token}" if token else channel


def read_token(path: str | Path) -> str:
    """The token in a file written by :meth:`LoopbackHub.write_token`."""
    return Path(path).read_text(encoding="ascii").strip()


class LoopbackHub:
    """socketcand-compatible frame hub on 127.0.0.1 (see the module docstring)."""

    def __init__(self, port: int = 0, host: str = LOOPBACK, token: str | None = None) -> None:
        if host not in (LOOPBACK, "localhost"):
            raise ValueError("the hub serves the loopback interface only (127.0.0.1)")
        self.token = token or secrets.token_hex(16)
        self.rejected = 0  # connections refused (no or wrong token, too many clients)
        self.malformed = 0  # commands dropped (too long, bad numbers, unknown)
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((LOOPBACK, port))
        self._server.listen(8)
        self.port = self._server.getsockname()[1]
        self._clients: list[_Client] = []  # authenticated
        self._pending: list[_Client] = []  # connected, not yet authenticated
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._running = False
        self.frames = 0

    def write_token(self, path: str | Path) -> Path:
        """Write the session token to ``path``, readable by this user only (0600)."""
        path = Path(path)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.fchmod(fd, 0o600)
            os.write(fd, (self.token + "\n").encode("ascii"))
        finally:
            os.close(fd)
        return path

    def start(self) -> None:
        self._running = True
        thread = threading.Thread(target=self._accept, name="can-hub", daemon=True)
        thread.start()
        self._threads.append(thread)

    def stop(self) -> None:
        self._running = False
        try:
            self._server.close()
        except OSError:
            pass
        with self._lock:
            for client in self._clients + self._pending:
                try:
                    client.sock.close()
                except OSError:
                    pass
            self._clients.clear()
            self._pending.clear()

    def _accept(self) -> None:
        while self._running:
            try:
                sock, _ = self._server.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(SEND_TIMEOUT)
            client = _Client(sock)
            with self._lock:
                # unauthenticated connections have their own slots and a deadline: idle ones never
                # hold a slot of the token holder; the oldest makes room for a new one
                if len(self._pending) >= MAX_PENDING:
                    oldest = self._pending.pop(0)
                    self.rejected += 1
                    _shut(oldest.sock)
                self._pending.append(client)
            self._threads = [t for t in self._threads if t.is_alive()]
            thread = threading.Thread(target=self._serve, args=(client,), name="can-hub-client", daemon=True)
            thread.start()
            self._threads.append(thread)

    def _drop(self, client: _Client) -> bool:
        """Count one malformed command; True when the client sent too many and is cut off."""
        self.malformed += 1
        client.malformed += 1
        return client.malformed > MAX_MALFORMED

    def _serve(self, client: _Client) -> None:
        buffer = ""
        try:
            client.send("< hi >")
            while self._running:
                if client.channel is None and time.monotonic() > client.deadline:
                    self.rejected += 1  # no token within AUTH_TIMEOUT
                    return
                try:
                    data = client.sock.recv(4096)
                except TimeoutError:
                    continue
                if not data:
                    break
                buffer += data.decode("ascii", errors="replace")
                while True:
                    start = buffer.find("<")
                    if start < 0:
                        if buffer.strip():
                            if self._drop(client):
                                return
                        buffer = ""
                        break
                    if start > 0:
                        if buffer[:start].strip() and self._drop(client):  # bytes outside < >
                            return
                        buffer = buffer[start:]
                    end = buffer.find(">", 1)
                    if end < 0:
                        if len(buffer) > MAX_COMMAND:  # no delimiter in sight: drop, do not grow
                            buffer = ""
                            if self._drop(client):
                                return
                        break
                    words = buffer[1:end].split()
                    buffer = buffer[end + 1:]
                    if end > MAX_COMMAND:
                        if self._drop(client):
                            return
                        continue
                    if not self._command(client, words):
                        return
        except OSError:
            pass
        finally:
            with self._lock:
                if client in self._clients:
                    self._clients.remove(client)
                if client in self._pending:
                    self._pending.remove(client)
            try:
                client.sock.close()
            except OSError:
                pass

    def _command(self, client: _Client, words: list[str]) -> bool:
        """Handle one command; False when the connection must close."""
        if not words:
            return not self._drop(client)
        verb = words[0]
        if client.channel is None:  # the first command must open a channel with the token
            opening = verb == "open" and len(words) == 2
            channel, _, token = words[1].rpartition("#") if opening else ("", "", "")
            if not channel or not hmac.compare_digest(token.encode(), self.token.encode()):
                self.rejected += 1
                try:
                    client.send("< error authentication required >")
                except OSError:
                    pass
                return False
            with self._lock:
                full = len(self._clients) >= MAX_CLIENTS
                if client in self._pending:
                    self._pending.remove(client)
                if not full:
                    self._clients.append(client)
                    client.channel = channel
            if full:
                self.rejected += 1
                try:
                    client.send("< error too many clients >")
                except OSError:
                    pass
                return False
            client.send("< ok >")
            return True
        if verb == "rawmode" and len(words) == 1:
            client.raw = True
            client.send("< ok >")
        elif verb == "send" and len(words) >= 3 and _HEX_ID.fullmatch(words[1]) and words[2].isdigit():
            length = int(words[2])
            data = words[3:]
            if length > 8 or len(data) != length or not all(_HEX_BYTE.fullmatch(b) for b in data):
                return not self._drop(client)
            payload = "".join(f"{int(b, 16):02X}" for b in data)
            self._broadcast(client, f"< frame {words[1].upper()} {time.time():.6f} {payload} >")
        elif verb == "senderror" and len(words) == 2 and _HEX_ID.fullmatch(words[1]):
            self._broadcast(client, f"< error {words[1].upper()} {time.time():.6f} >")
        else:
            if self._drop(client):
                return False
            client.send("< error unknown command >")
        return True

    def _broadcast(self, sender: _Client, text: str) -> None:
        self.frames += 1
        with self._lock:
            targets = [c for c in self._clients if c is not sender and c.raw and c.channel == sender.channel]
        for target in targets:
            try:
                target.send(text)
            except OSError:  # includes a client too slow to take a frame in SEND_TIMEOUT: cut off
                with self._lock:
                    if target in self._clients:
                        self._clients.remove(target)
                try:
                    target.sock.close()
                except OSError:
                    pass


def _shut(sock: socket.socket) -> None:
    """End a connection another thread serves (its recv returns, the thread closes the socket)."""
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass


class HubClientBus(SocketCanDaemonBus):
    """python-can's socketcand client that can also put error frames on the hub."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_error_frame:
            self._tcp_send(f"< senderror {msg.arbitration_id & 0x1FFFFFFF:08X} >")
            return
        super().send(msg, timeout)
