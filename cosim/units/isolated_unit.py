"""Out-of-process units: an FMU instance in a worker process of its own, as libcosim's proxy-fmu.

In-process, an FMU's native code runs in the master's process: an ``abort()``, a segmentation
fault, an ``_exit()`` or an allocation without bound in a unit ends (or starves) the master, its
results file and every other unit.  :class:`IsolatedUnit` is the master's side of a unit that
runs in a worker (:mod:`cosim.units.unit_worker`, started with the same interpreter; a small RPC
over a socket pair, :mod:`cosim.units.worker_channel`): the same :class:`~cosim.engine.component.Unit`
interface, the same loader in the worker, the same values bit for bit (floats cross the pipe as
``repr`` text) and the same error messages, and a worker that dies is a failed run naming the
unit, how it ended (the signal, or its exit status) and the call it was in
(:class:`~cosim.errors.SimulationError`: exit 1, the rows so far kept).

A unit that hangs is ended by the run's wall-clock limits (``--max-wall-time``,
``--max-step-wall-time``): the master waits for a worker in slices of 50 ms, so the watchdog's
exception lands in it, and the worker is killed when the unit is closed.  Each worker's temporary
files live in a folder of its own inside this process's extraction root, removed when the unit is
closed (also after a crash, and by a hard stop with the rest).

Which instances run out of process is the run's *isolation* (``cosim run --isolate``,
:func:`cosim.units.isolation_choice.isolated_instances`): ``auto`` (the default) isolates every FMU this
checkout did not build (:func:`cosim.units.provenance.built_by_this_project`), ``all``, ``none``, or
instance names.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import weakref
from collections.abc import Sequence
from itertools import count
from pathlib import Path
from typing import Any

from ..engine.component import Reader, Writer
from ..errors import InputError, SimulationError
from .fmu_unit import FmuFile, FmuUnit, FmuValueAccess, extraction_root
from .worker_channel import Channel, ChannelClosed, ChannelError

#: seconds the master waits for a worker in one system call (see :class:`~.worker_channel.Channel`)
POLL = 0.05
#: default address-space limit of a worker [MiB] (``--unit-memory-limit``): a unit allocating without
#: bound fails with a MemoryError inside its worker long before the machine runs short
DEFAULT_MEMORY_MIB = 4096
#: seconds a worker gets to leave after ``close`` before it is killed
CLOSE_GRACE = 2.0

_PACKAGE_ROOT = str(Path(__file__).resolve().parents[2])


#: the master's ends of the live workers' pipes: a worker forked later closes its copies of them
_MASTER_ENDS: weakref.WeakSet[socket.socket] = weakref.WeakSet()


def start_method() -> str:
    """How a worker starts: ``fork`` (a copy of this process: the FMU loaders, numpy and FMPy are
    imported already, so a worker is ready in milliseconds) when this process runs one thread, else
    ``spawn`` (a new interpreter: forking a process whose other threads may hold locks can deadlock
    the copy); ``HAPTIC_COSIM_WORKER_START`` chooses either."""
    chosen = os.environ.get("HAPTIC_COSIM_WORKER_START", "")
    if chosen in ("fork", "spawn"):
        return chosen
    return "fork" if hasattr(os, "fork") and threading.active_count() == 1 else "spawn"


def _start_worker(child: socket.socket, parent: socket.socket, tmp: str, memory_mib: int) -> Any:
    if start_method() == "fork":
        return _ForkedWorker(child, parent, tmp, memory_mib)
    env = dict(os.environ, TMPDIR=tmp, HAPTIC_COSIM_UNIT_MEMORY=str(memory_mib),
               HAPTIC_COSIM_MASTER_PID=str(os.getpid()))
    env["PYTHONPATH"] = os.pathsep.join([_PACKAGE_ROOT] + [p for p in env.get("PYTHONPATH", "").split(
        os.pathsep) if p])
    return subprocess.Popen([sys.executable, "-m", "cosim.units.unit_worker", str(child.fileno())],
                            pass_fds=(child.fileno(),), stdin=subprocess.DEVNULL, env=env, cwd=tmp)


class _ForkedWorker:
    """A worker forked from this process, with the few calls of ``subprocess.Popen`` the unit makes."""

    def __init__(self, child: socket.socket, parent: socket.socket, tmp: str, memory_mib: int) -> None:
        for stream in (sys.stdout, sys.stderr):
            try:  # what is buffered now must not be written twice (by the copy too)
                stream.flush()
            except (OSError, ValueError, AttributeError):
                pass
        master = os.getpid()
        pid = os.fork()
        if pid == 0:  # the worker: never returns
            code = 1
            try:
                parent.close()
                for end in list(_MASTER_ENDS):
                    end.close()
                os.environ["TMPDIR"] = tempfile.tempdir = tmp
                from . import fmu_unit

                # its own extractions, in its own folder: the master's (shared by the copy) stay the
                # master's, and two workers of one FMU never write the same binaries at once
                fmu_unit._EXTRACTED.clear()
                fmu_unit._PARTIAL.clear()
                fmu_unit._EXTRACT_ROOT.clear()
                os.environ["HAPTIC_COSIM_UNIT_MEMORY"] = str(memory_mib)
                os.environ["HAPTIC_COSIM_MASTER_PID"] = str(master)
                os.chdir(tmp)
                from .unit_worker import run_worker

                code = run_worker(child, memory_mib or None)
            except BaseException:  # noqa: BLE001 - the master reports how the worker ended
                code = 1
            finally:
                os._exit(code)
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                done, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:
                done, status = self.pid, 0
            if done:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        pause = 0.0005
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"worker {self.pid}", timeout or 0.0)
            time.sleep(pause)
            pause = min(pause * 2, 0.05)
        assert self.returncode is not None
        return self.returncode

    def kill(self) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _exit_description(code: int | None) -> str:
    if code is None:
        return "stopped answering (still running)"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"was killed by {name} (signal {-code})"
    return f"exited with status {code}"


class IsolatedUnit(FmuValueAccess):
    """One FMU instance in a worker process (see the module docstring).

    ``fmu``: the master's :class:`~cosim.units.fmu_unit.FmuFile` of the FMU (its variables, read
    here; the worker loads the archive itself), ``direct``: the worker calls the FMU's Python
    directly (:class:`~cosim.units.direct_unit.DirectFmuUnit`) instead of its binary, as the master
    would have in-process; ``memory_mib``: the worker's address-space limit (0: none).
    """

    can_reset = True

    def __init__(self, name: str, fmu: FmuFile, direct: bool, memory_mib: int = DEFAULT_MEMORY_MIB,
                 logging: bool = True) -> None:
        self.name = name
        self.fmu_file = fmu
        self._variables = fmu.variables
        self.direct = direct
        self.memory_mib = memory_mib
        self.will_reset = False
        self.time = 0.0
        self._keys = count()
        self._dead: str | None = None
        self._closed = False
        self._opened = False  # the answer to "open" was read
        self._tmp = tempfile.mkdtemp(prefix=f"worker_{name[:40]}_", dir=extraction_root())
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self._proc = _start_worker(child, parent, self._tmp, int(memory_mib or 0))
        except OSError as exc:
            parent.close()
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise SimulationError(f"unit {name!r}: cannot start its worker process ({exc})") from None
        finally:
            child.close()
        self._channel = Channel(parent, poll=POLL)
        _MASTER_ENDS.add(parent)
        # answered at the first request that waits, so that every unit's worker starts at once
        self._channel.send(["open", name, str(fmu.path), bool(direct), bool(logging)])

    # -- the pipe ---------------------------------------------------------------------
    def _died(self, call: str) -> SimulationError:
        """The error for a worker that is gone (its status collected; it is killed if it still runs)."""
        if self._dead is None:
            try:
                code = self._proc.wait(timeout=CLOSE_GRACE)
            except subprocess.TimeoutExpired:
                code = None
                self._proc.kill()
                self._proc.wait()
            self._dead = (f"unit {self.name!r}: its worker process (pid {self._proc.pid}) "
                          f"{_exit_description(code)} during {call} at t={self.time:.9g}")
        return SimulationError(self._dead)

    def _send(self, message: list[Any], call: str) -> None:
        if self._dead is not None or self._closed:
            raise SimulationError(self._dead or f"unit {self.name!r}: {call} after close")
        try:
            self._channel.send(message)
        except ChannelClosed:
            raise self._died(call) from None

    def _answer(self, call: str) -> Any:
        try:
            if not self._opened:
                self._opened = True
                self._check(self._channel.receive(), "loading the FMU")
            return self._check(self._channel.receive(), call)
        except (InputError, SimulationError):
            raise  # the unit's own error, as it would have raised in-process
        except ChannelClosed:
            raise self._died(call) from None
        except ChannelError as exc:
            self._kill()
            raise SimulationError(f"unit {self.name!r}: its worker process broke the protocol during {call} "
                                  f"({exc}); it was killed") from None
        except BaseException as exc:
            # interrupted while waiting (a wall-clock limit, a second signal): the worker may be in the
            # middle of the call, so it cannot answer another; it is ended now
            self._kill()
            if isinstance(exc, Exception):  # the watchdog's WallClockExceeded: the run names the unit
                error = SimulationError(f"unit {self.name!r} did not answer during {call}; its worker "
                                        "process was killed")
                error.while_expired = f"; unit {self.name!r} did not answer, its worker process was killed"
                raise error from None
            raise

    def _check(self, answer: Any, call: str) -> Any:
        if not isinstance(answer, list) or not answer or answer[0] not in ("ok", "error"):
            raise ChannelError(f"unexpected answer {str(answer)[:80]!r}")
        if answer[0] == "ok":
            return answer[1] if len(answer) > 1 else None
        kind, text = (answer[1], str(answer[2])) if len(answer) > 2 else ("SimulationError", str(answer))
        raise (InputError if kind == "InputError" else SimulationError)(text)

    def _request(self, call: str, *message: Any) -> Any:
        self._send(list(message), call)
        return self._answer(call)

    def _kill(self) -> None:
        if self._proc.poll() is None:
            try:
                self._proc.kill()
            except OSError:
                pass
        try:
            self._proc.wait(timeout=CLOSE_GRACE)
        except subprocess.TimeoutExpired:
            pass
        if self._dead is None:
            self._dead = f"unit {self.name!r}: its worker process was ended"

    # -- life cycle -------------------------------------------------------------------
    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time
        self._request("fmi2SetupExperiment", "setup", float(start_time),
                      None if stop_time is None else float(stop_time), bool(self.will_reset))

    def enter_initialization(self) -> None:
        self._request("fmi2EnterInitializationMode", "enter")

    def exit_initialization(self) -> None:
        self._request("fmi2ExitInitializationMode", "exit")

    def step(self, time: float, step_size: float) -> None:
        self.time = time
        self._request(f"fmi2DoStep(t={time:.9g}, h={step_size:.9g})", "step", time, step_size)
        self.time = time + step_size

    def terminate(self) -> None:
        if self._dead is None and not self._closed:
            self._request("fmi2Terminate", "terminate")

    def reset(self) -> None:
        self.time = 0.0
        self._request("fmi2Reset", "reset")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._proc.poll() is None:
            try:
                self._channel.send(["close"])
            except (ChannelClosed, OSError):
                pass
            try:
                self._proc.wait(timeout=CLOSE_GRACE)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._channel.close()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __del__(self) -> None:
        try:
            if not self._closed and self._proc.poll() is None:
                self._proc.kill()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    # -- values -----------------------------------------------------------------------
    def get(self, names: Sequence[str]) -> list[Any]:
        names = list(names)
        self._lookup(names)
        return list(self._request(FmuUnit.call_label("fmi2Get", names), "get", names))

    def set(self, values: dict[str, Any]) -> None:
        names = list(values)
        variables = self._lookup(names)
        try:
            cast = [var.cast(values[n]) for var, n in zip(variables, names, strict=True)]
        except (TypeError, ValueError) as exc:
            raise InputError(f"unit {self.name!r}: bad value for {names}: {exc}") from None
        self._request(FmuUnit.call_label("fmi2Set", names), "set", names, cast)

    def reader(self, names: Sequence[str]) -> Reader:
        names = list(names)
        vtype = self._one_type(names, "reader")
        key = next(self._keys)
        self._request(FmuUnit.call_label(f"fmi2Get{vtype}", names), "reader", key, names)
        label = FmuUnit.call_label(f"fmi2Get{vtype}", names)
        request = self._request

        def read() -> list[Any]:
            return request(label, "read", key)

        return read

    def writer(self, names: Sequence[str]) -> Writer:
        names = list(names)
        vtype = self._one_type(names, "writer")
        key = next(self._keys)
        label = FmuUnit.call_label(f"fmi2Set{vtype}", names)
        self._request(label, "writer", key, names)
        send = self._send

        def write(values: Sequence[Any]) -> None:
            send(["write", key, list(values)], label)  # answered with the next request's answer

        return write

    def fused_step(self, inputs: Sequence[str], outputs: Sequence[str]) -> Any:
        """One round trip per macro step: the worker sets ``inputs`` (unless unchanged), steps and
        returns ``outputs``, with the calls the master makes in-process (the unit's own fused step
        on the direct path, else writer, ``fmi2DoStep`` and reader)."""
        inputs, outputs = list(inputs), list(outputs)
        self._lookup(inputs + outputs)
        key = next(self._keys)
        self._request("preparing the step", "fuse", key, inputs, outputs)
        unit = self

        def advance(values: Sequence[Any], t: float, h: float) -> list[Any]:
            unit.time = t
            call = f"fmi2DoStep(t={t:.9g}, h={h:.9g})"
            result = unit._request(call, "advance", key, list(values), t, h)
            unit.time = t + h
            return result

        return advance

    def _one_type(self, names: list[str], what: str) -> str:
        types = {("Integer" if v.type == "Enumeration" else v.type) for v in self._lookup(names)}
        if len(types) != 1:
            raise ValueError(f"{what}(): all names must have one type")
        return types.pop()


def make_isolated_unit(component: Any, loader: str, memory_mib: int | None) -> IsolatedUnit:
    """The out-of-process unit of ``component`` (an FMU component of a system), on the path ``loader``
    chooses (:func:`cosim.units.provenance.choose_direct`), as the in-process unit would be."""
    from .provenance import choose_direct

    if component.fmu is None:
        component.fmu = FmuFile(component.source)
    direct = choose_direct(component.fmu, loader)
    return IsolatedUnit(component.name, component.fmu, direct,
                        DEFAULT_MEMORY_MIB if memory_mib is None else memory_mib)
