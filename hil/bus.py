"""python-can buses from a rig configuration, and CAN traffic logs.

The bus is whatever ``can.Bus(**settings)`` makes of the configuration's
``[bus]`` table: ``virtual`` (in-process emulator), ``socketcand`` (the
loopback hub of :mod:`hil.hub`, or a real socketcand), ``socketcan`` on
``can0`` at the rig: the HIL code is the same for all of them.

:class:`TrafficLog` writes every frame sent and received to a BLF (Vector
binary logging format) or ASC file with python-can's writers, with the
direction of each frame.
"""

from __future__ import annotations

import logging
import socket
import time
from pathlib import Path
from typing import Any

import can

from cosim.errors import InputError

LOG_FORMATS = ("blf", "asc")


def socketcan_available() -> tuple[bool, str]:
    """(True, "") if this kernel can open a raw CAN socket, else (False, why not)."""
    if not hasattr(socket, "AF_CAN"):
        return False, "this Python has no socket.AF_CAN"
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return False, f"the kernel has no SocketCAN (AF_CAN socket: {exc.strerror or exc})"
    sock.close()
    return True, ""


def open_bus(settings: dict[str, Any], where: str = "rig configuration") -> can.BusABC:
    """A python-can bus from the ``[bus]`` settings (``interface``, ``channel``, ``bitrate`` ...)."""
    settings = dict(settings)
    interface = settings.pop("interface", None)
    if not interface:
        raise InputError(f"{where}: [bus] needs an 'interface' (virtual, socketcand, socketcan, ...)")
    if interface == "socketcan":
        ok, why = socketcan_available()
        if not ok:
            raise InputError(f"{where}: interface 'socketcan' is not usable here: {why}")
    if interface == "socketcand":
        # python-can warns on every TCP read that splits a frame (normal on a stream): keep errors only
        logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
    try:
        return can.Bus(interface=interface, **settings)
    except (can.CanError, OSError, ValueError, TypeError, ImportError) as exc:
        raise InputError(f"{where}: cannot open the CAN bus {interface}:{settings.get('channel')}: "
                         f"{exc}") from None


class TrafficLog:
    """Every frame in both directions, to ``path`` (.blf or .asc)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower().lstrip(".")
        if suffix not in LOG_FORMATS:
            raise InputError(f"CAN log {self.path}: the format must be one of {', '.join(LOG_FORMATS)}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer: Any = can.BLFWriter(self.path) if suffix == "blf" else can.ASCWriter(self.path)
        self.frames = 0

    def sent(self, msg: can.Message) -> None:
        msg.is_rx = False
        if not msg.timestamp:
            msg.timestamp = time.time()
        self._write(msg)

    def received(self, msg: can.Message) -> None:
        msg.is_rx = True
        self._write(msg)

    def _write(self, msg: can.Message) -> None:
        if self._writer is not None:
            msg.channel = None  # one bus: the writers' channel 1 (a virtual channel name is not a number)
            self._writer.on_message_received(msg)
            self.frames += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.stop()
            self._writer = None
