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
"""

from __future__ import annotations

import socket
import threading
import time

import can
from can.interfaces.socketcand.socketcand import SocketCanDaemonBus

LOOPBACK = "127.0.0.1"


class _Client:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.channel: str | None = None
        self.raw = False
        self.lock = threading.Lock()

    def send(self, text: str) -> None:
        with self.lock:
            self.sock.sendall(text.encode("ascii"))


class LoopbackHub:
    """socketcand-compatible frame hub on 127.0.0.1 (see the module docstring)."""

    def __init__(self, port: int = 0, host: str = LOOPBACK) -> None:
        if host not in (LOOPBACK, "localhost"):
            raise ValueError("the hub serves the loopback interface only (127.0.0.1)")
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((LOOPBACK, port))
        self._server.listen(8)
        self.port = self._server.getsockname()[1]
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._running = False
        self.frames = 0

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
            for client in self._clients:
                try:
                    client.sock.close()
                except OSError:
                    pass
            self._clients.clear()

    def _accept(self) -> None:
        while self._running:
            try:
                sock, _ = self._server.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock)
            with self._lock:
                self._clients.append(client)
            thread = threading.Thread(target=self._serve, args=(client,), name="can-hub-client", daemon=True)
            thread.start()
            self._threads.append(thread)

    def _serve(self, client: _Client) -> None:
        buffer = ""
        try:
            client.send("< hi >")
            while self._running:
                data = client.sock.recv(4096)
                if not data:
                    break
                buffer += data.decode("ascii", errors="replace")
                while True:
                    start = buffer.find("<")
                    end = buffer.find(">", start + 1)
                    if start < 0 or end < 0:
                        buffer = buffer[start:] if start >= 0 else ""
                        break
                    self._command(client, buffer[start + 1:end].split())
                    buffer = buffer[end + 1:]
        except OSError:
            pass
        finally:
            with self._lock:
                if client in self._clients:
                    self._clients.remove(client)
            try:
                client.sock.close()
            except OSError:
                pass

    def _command(self, client: _Client, words: list[str]) -> None:
        if not words:
            return
        verb = words[0]
        if verb == "open" and len(words) == 2:
            client.channel = words[1]
            client.send("< ok >")
        elif verb == "rawmode":
            client.raw = True
            client.send("< ok >")
        elif verb == "send" and len(words) >= 3:
            can_id, length = words[1], int(words[2], 16)
            payload = "".join(f"{int(b, 16):02X}" for b in words[3:3 + length])
            self._broadcast(client, f"< frame {can_id} {time.time():.6f} {payload} >")
        elif verb == "senderror" and len(words) == 2:
            self._broadcast(client, f"< error {words[1]} {time.time():.6f} >")
        else:
            client.send("< error unknown command >")

    def _broadcast(self, sender: _Client, text: str) -> None:
        self.frames += 1
        with self._lock:
            targets = [c for c in self._clients if c is not sender and c.raw and c.channel == sender.channel]
        for target in targets:
            try:
                target.send(text)
            except OSError:
                pass


class HubClientBus(SocketCanDaemonBus):
    """python-can's socketcand client that can also put error frames on the hub."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_error_frame:
            self._tcp_send(f"< senderror {msg.arbitration_id & 0x1FFFFFFF:08X} >")
            return
        super().send(msg, timeout)
