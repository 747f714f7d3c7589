"""The pipe between the master and an out-of-process unit: length-prefixed JSON frames on a socket.

Each frame is a 4-byte big-endian length and that many bytes of UTF-8 JSON.  JSON, not pickle:
what a worker sends back is data only, so a unit whose process misbehaves cannot run code in the
master by what it writes.  Python's JSON writes every float with ``repr`` and reads it back to the
same double (``-0.0``, ``inf`` and ``nan`` included), and keeps ints and bools apart from floats,
so values cross the pipe bit for bit.  A frame longer than :data:`MAX_FRAME` is refused before it
is read (a worker cannot make the master allocate without bound).
"""

from __future__ import annotations

import json
import socket
import struct
from typing import Any

#: the longest frame either side reads [bytes]
MAX_FRAME = 64 * 1024 * 1024
_HEADER = struct.Struct(">I")


class ChannelClosed(Exception):  # noqa: N818 - the name says what happened
    """The other end closed the pipe (or died) before a whole frame arrived."""


class ChannelError(Exception):
    """The other end sent something that is no frame of this protocol."""


def _plain(value: Any) -> Any:
    """numpy scalars as the Python numbers JSON writes (anything else: a TypeError, as json's)."""
    item = getattr(value, "item", None)
    if item is not None:
        return item()
    raise TypeError(f"{type(value).__name__} cannot cross the pipe to an out-of-process unit")


def encode(message: Any) -> bytes:
    body = json.dumps(message, default=_plain, separators=(",", ":")).encode()
    if len(body) > MAX_FRAME:
        raise ChannelError(f"a message of {len(body)} bytes is longer than the bound of {MAX_FRAME}")
    return _HEADER.pack(len(body)) + body


class Channel:
    """One end of the pipe: :meth:`send` a JSON-able message, :meth:`receive` the next one.

    ``poll``: seconds :meth:`receive` waits in one system call before it returns to Python and
    waits again (None: block).  The master polls, so that an exception another thread raises in
    it (the watchdog's :class:`~cosim.engine.watchdog.WallClockExceeded`) and a signal handler's
    exception land while it waits for a unit that hangs.
    """

    def __init__(self, sock: socket.socket, poll: float | None = None) -> None:
        self.sock = sock
        self.sock.settimeout(poll)
        self._buffer = bytearray()

    def send(self, message: Any) -> None:
        try:
            self.sock.sendall(encode(message))
        except (BrokenPipeError, ConnectionResetError) as exc:
            raise ChannelClosed(str(exc)) from None

    def _fill(self, size: int) -> None:
        while len(self._buffer) < size:
            try:
                chunk = self.sock.recv(max(65536, size - len(self._buffer)))
            except TimeoutError:
                continue  # back in Python between waits: see the class docstring
            except ConnectionResetError as exc:
                raise ChannelClosed(str(exc)) from None
            if not chunk:
                raise ChannelClosed("end of file")
            self._buffer += chunk

    def receive(self) -> Any:
        self._fill(_HEADER.size)
        (size,) = _HEADER.unpack_from(self._buffer)
        if size > MAX_FRAME:
            raise ChannelError(f"a frame of {size} bytes is longer than the bound of {MAX_FRAME}")
        self._fill(_HEADER.size + size)
        body = bytes(self._buffer[_HEADER.size:_HEADER.size + size])
        del self._buffer[:_HEADER.size + size]
        try:
            return json.loads(body)
        except (ValueError, UnicodeDecodeError, RecursionError) as exc:
            raise ChannelError(f"not a JSON frame ({exc})") from None

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
