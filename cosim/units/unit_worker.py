"""The process an out-of-process unit runs in: a copy of the master (``fork``) or a new interpreter
(``python -m cosim.units.unit_worker FD``), see :func:`cosim.units.isolated_unit.start_method`.

:class:`cosim.units.isolated_unit.IsolatedUnit` starts one per FMU instance and speaks to it over
the socket ``FD`` (:mod:`cosim.units.worker_channel`).  The worker loads the FMU with the loaders
the master uses in-process (:class:`~cosim.units.fmu_unit.FmuUnit` through the binary, or
:class:`~cosim.units.direct_unit.DirectFmuUnit`, as the master chose) and answers each request
with the unit's result or its error, so a run gives the same numbers and the same messages; what
it adds is that the unit's crash, ``_exit``, hang or runaway memory ends this process, not the
master.

Before it reads its first request the worker

* ignores SIGINT, SIGTERM, SIGHUP and SIGQUIT: a terminal's Ctrl-C reaches the whole process group,
  and the master decides how a run ends (it closes the worker);
* asks the kernel to kill it when the master dies (``PR_SET_PDEATHSIG``), so a hung unit does not
  outlive a master ended by SIGKILL, and leaves when the pipe closes;
* limits its address space (``RLIMIT_AS``, ``HAPTIC_COSIM_UNIT_MEMORY`` MiB, set by the master from
  ``--unit-memory-limit``) and writes no core file.

Requests are JSON lists ``[op, *args]``; the answer is ``["ok", result]`` or ``["error", kind,
message]``.  ``write`` (the master's per-step input transfer) is not answered: an error it raises is
the answer to the next request.

Test hook: ``HAPTIC_COSIM_WORKER_FAULT=INSTANCE:KIND:TIME`` (only tests and
``benchmarks/isolate.py`` set it) makes the worker of ``INSTANCE`` fail at its first step at or
after ``TIME`` before the unit steps: ``abort``, ``segv``, ``exit`` (``os._exit(3)``), ``hang`` or
``memory``; it injects a crash into any unit, our own FMUs included.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import sys
from typing import Any

from .worker_channel import Channel, ChannelClosed, ChannelError

_PR_SET_PDEATHSIG = 1


def _detach_from_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(sig, signal.SIG_IGN)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the worker still leaves when the pipe closes
        pass
    master = os.environ.get("HAPTIC_COSIM_MASTER_PID", "")
    if master.isdigit() and os.getppid() != int(master):
        os._exit(1)  # the master died before the request above: nobody will kill this process


def _limit_resources(memory_mib: int | None) -> None:
    import resource

    try:
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    except (ValueError, OSError):
        pass
    if memory_mib:
        limit = memory_mib * 1024 * 1024
        _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard != resource.RLIM_INFINITY:
            limit = min(limit, hard)
        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


def _injected_fault(name: str) -> tuple[str, float] | None:
    spec = os.environ.get("HAPTIC_COSIM_WORKER_FAULT", "")
    for item in spec.split(","):
        parts = item.rsplit(":", 2)
        if len(parts) == 3 and parts[0] == name:
            try:
                return parts[1], float(parts[2])
            except ValueError:
                return None
    return None


def _fail_as(kind: str) -> None:
    if kind == "abort":
        os.abort()
    elif kind == "segv":
        ctypes.string_at(0)
    elif kind == "exit":
        os._exit(3)
    elif kind == "hang":
        import time

        time.sleep(3600.0)
    elif kind == "memory":
        hoard = []
        while True:
            hoard.append(bytearray(64 * 1024 * 1024))


def _memory_cause(exc: BaseException) -> bool:
    seen = 0
    cause: BaseException | None = exc
    while cause is not None and seen < 20:
        if isinstance(cause, MemoryError):
            return True
        cause = cause.__cause__ or cause.__context__
        seen += 1
    return False


class _Worker:
    """One unit and the prepared accessors the master asked for, by number."""

    def __init__(self, memory_mib: int | None) -> None:
        self.unit: Any = None
        self.name = "?"
        self.memory_mib = memory_mib
        self.readers: dict[int, Any] = {}
        self.writers: dict[int, Any] = {}
        self.fused: dict[int, Any] = {}
        self.pending: BaseException | None = None  # what a write raised: the next answer
        self.fault: tuple[str, float] | None = None

    # -- requests -------------------------------------------------------------------
    def open(self, name: str, path: str, direct: bool, logging: bool) -> None:
        from .fmu_unit import FmuFile, FmuUnit

        self.name = name
        self.fault = _injected_fault(name)
        fmu = FmuFile(path)
        if fmu.fmi_version == "3.0":
            from .fmu3_unit import Fmu3Unit

            self.unit = Fmu3Unit(name, fmu, logging=logging)
        elif direct:
            from .direct_unit import DirectFmuUnit

            self.unit = DirectFmuUnit(name, fmu, logging=logging)
        else:
            self.unit = FmuUnit(name, fmu, logging=logging)

    def setup(self, start: float, stop: float | None, will_reset: bool) -> None:
        self.unit.will_reset = will_reset
        self.unit.setup(start, stop)

    def step(self, t: float, h: float) -> None:
        self._maybe_fail(t)
        self.unit.step(t, h)

    def _maybe_fail(self, t: float) -> None:
        if self.fault is not None and t >= self.fault[1] - 1e-12:
            _fail_as(self.fault[0])

    def fuse(self, key: int, inputs: list[str], outputs: list[str]) -> None:
        make = getattr(self.unit, "fused_step", None)
        call = make(inputs, outputs) if make is not None else None
        if call is None:  # the separate calls the master makes in-process, in its order
            write = self.unit.writer(inputs) if inputs else None
            read = self.unit.reader(outputs) if outputs else None
            last: list[Any] = [None]
            step = self.unit.step

            def call(values: list[Any], t: float, h: float) -> list[Any]:
                if write is not None and values != last[0]:
                    write(values)
                    last[0] = values
                step(t, h)
                return read() if read is not None else []

        self.fused[key] = call

    def advance(self, key: int, values: list[Any], t: float, h: float) -> list[Any]:
        self._maybe_fail(t)
        return self.fused[key](values, t, h)

    def handle(self, op: str, args: list[Any]) -> Any:
        unit = self.unit
        if op == "advance":
            return self.advance(*args)
        if op == "read":
            return self.readers[args[0]]()
        if op == "step":
            return self.step(*args)
        if op == "open":
            return self.open(*args)
        if op == "setup":
            return self.setup(*args)
        if op == "enter":
            return unit.enter_initialization()
        if op == "exit":
            return unit.exit_initialization()
        if op == "terminate":
            return unit.terminate()
        if op == "reset":
            self.pending = None
            return unit.reset()
        if op == "get":
            return unit.get(args[0])
        if op == "set":
            return unit.set(dict(zip(args[0], args[1], strict=True)))
        if op == "reader":
            self.readers[args[0]] = unit.reader(args[1])
            return None
        if op == "writer":
            self.writers[args[0]] = unit.writer(args[1])
            return None
        if op == "fuse":
            return self.fuse(*args)
        raise ValueError(f"unknown request {op!r}")

    def error(self, exc: BaseException) -> list[Any]:
        from ..errors import InputError, SimulationError

        kind = "InputError" if isinstance(exc, InputError) else "SimulationError"
        if isinstance(exc, InputError | SimulationError):
            text = str(exc)
        else:
            text = f"unit {self.name!r}: {type(exc).__name__}: {exc}"
        if self.memory_mib and (_memory_cause(exc) or "MemoryError" in text):
            text += (f" (out of memory in its own process, whose limit is {self.memory_mib} MiB: "
                     "--unit-memory-limit)")
        return ["error", kind, text]


def serve(sock: socket.socket, memory_mib: int | None) -> None:
    channel = Channel(sock)
    worker = _Worker(memory_mib)
    while True:
        try:
            request = channel.receive()
        except (ChannelClosed, ChannelError):
            return
        op, args = request[0], request[1:]
        if op == "close":
            return
        if op == "write":
            if worker.pending is None:
                try:
                    worker.writers[args[0]](args[1])
                except BaseException as exc:  # noqa: BLE001 - unit code: the next answer says it
                    worker.pending = exc
            continue
        if worker.pending is not None and op != "reset":
            answer = worker.error(worker.pending)
            worker.pending = None
        else:
            try:
                answer = ["ok", worker.handle(op, args)]
            except BaseException as exc:  # noqa: BLE001 - whatever the unit raises is its answer
                answer = worker.error(exc)
        try:
            channel.send(answer)
        except ChannelClosed:
            return
        except (TypeError, ValueError) as exc:  # a result JSON cannot carry
            channel.send(worker.error(exc))


def run_worker(sock: socket.socket, memory_mib: int | None) -> int:
    """The worker on the pipe ``sock``: detached from signals, limited, serving until the pipe closes."""
    _detach_from_signals()
    _limit_resources(memory_mib)
    try:
        serve(sock, memory_mib)
    finally:
        sock.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    memory = os.environ.get("HAPTIC_COSIM_UNIT_MEMORY")
    memory_mib = int(memory) if memory and memory.isdigit() else None
    return run_worker(socket.socket(fileno=int(args[0])), memory_mib)


if __name__ == "__main__":
    # os._exit: nothing of the unit's (atexit hooks, threads it started) runs after the master is done
    code = 1
    try:
        code = main()
    except BaseException:  # noqa: BLE001 - the master reports a worker that ends this way
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
