"""The console's server in its own process: its sample ring, and a server that never outlives its run.

The ring (:mod:`cosim.console.ring`): a writer in another process, as fast as it can, laps a small ring
many times while this process reads it: every record read is whole and in order.  The same with the
writer overtaking the reader in the middle of a copy, on purpose.  The process: a ``cosim run
--console`` whose run ends (Stop from the page), fails (``--max-wall-time``) or is killed (SIGKILL):
each time the console's port stops listening and its server process is gone within seconds; and a
run whose server process is killed goes on to its end.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import socket
import struct
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest
from console_runs import start_console_run

from cosim.console.ring import SampleRing

WIDTH = 64  # values per record: a copy long enough for a writer to overtake it


def _record(seq: int) -> list[float]:
    return [seq + i / WIDTH for i in range(WIDTH)]


def _whole(ring: SampleRing, first: int, last: int, slots: bytes) -> list[int]:
    """The sequence numbers of the records read, each checked whole (every value its own)."""
    seqs = list(range(first, last + 1))
    for index, seq in enumerate(seqs):
        assert list(ring.record(slots, index)) == _record(seq), f"record {seq} torn"
    return seqs


def _write(name: str, capacity: int, count: int) -> None:
    ring = SampleRing.attach(name, WIDTH, capacity)
    for seq in range(1, count + 1):
        ring.write(_record(seq))
    ring.close()


def test_ring_read_by_another_process_while_written_is_never_torn() -> None:
    capacity, count = 6, 200_000
    ring = SampleRing.create(WIDTH, capacity)
    try:
        spawn = multiprocessing.get_context("spawn")
        writer = spawn.Process(target=_write, args=(ring.name, capacity, count))
        writer.start()
        seen: list[int] = []
        after = reads = overtaken = 0
        while True:
            done = not writer.is_alive()  # then one more read: the last records
            first, last, slots = ring.read_after(after)
            if first <= last:
                seen += _whole(ring, first, last, slots)
                reads += 1
                overtaken += first > after + 1  # records the writer overwrote before we got to them
            after = max(after, last)
            if done:
                break
        writer.join(30)
        assert writer.exitcode == 0
        assert seen == sorted(set(seen)) and seen[-1] == count  # in order, each once, up to the last
        assert reads > 10
        assert overtaken > 0, "the writer never lapped the reader: the test did not test torn reads"
    finally:
        ring.close()


def test_ring_drops_what_the_writer_overwrote_during_the_copy(monkeypatch: pytest.MonkeyPatch) -> None:
    ring = SampleRing.create(WIDTH, 8)
    try:
        for seq in range(1, 21):
            ring.write(_record(seq))
        copy = SampleRing._copy
        size = 8 * (1 + WIDTH)

        def overtaken(self: SampleRing, first: int, last: int) -> bytes:
            slots = bytearray(copy(self, first, last))
            for seq in (21, 22, 23):  # the writer goes on while the reader copies records 14..20:
                self.write(_record(seq))  # 21..23 overwrite the slots of 13..15 ...
            i = 15 - first  # ... and the copy met 15's slot with its old number but 23's values
            slots[i * size + 8:(i + 1) * size] = struct.pack(f"{WIDTH}d", *_record(23))
            return bytes(slots)

        monkeypatch.setattr(SampleRing, "_copy", overtaken)
        first, last, slots = ring.read_after(0)
        monkeypatch.undo()
        assert (first, last) == (17, 20)  # 14..16 dropped: the writer may have been in any of them
        assert _whole(ring, first, last, slots)
        assert ring.read_after(last)[:2] == (21, 23)
    finally:
        ring.close()


# -- the server's process ends with the run ------------------------------------------------------------------
def start_run(tmp: Path, *extra: str, stop: float = 60.0) -> tuple[subprocess.Popen[str], str]:
    return start_console_run(["sbw_circle.ssp", "--console", "--real-time", "--stop-time", str(stop),
                              "-o", str(tmp / "run.csv"), "-q", "--no-metrics", *extra])


def children(pid: int) -> list[int]:
    found = []
    for entry in os.listdir("/proc"):
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                if int(f.read().rsplit(b")", 1)[1].split()[1]) == pid:
                    found.append(int(entry))
        except (OSError, ValueError, IndexError):
            continue
    return found


def server_process(run: int, url: str) -> int:
    """The console's server process of the run (the one child listening: its info answers first)."""
    with urllib.request.urlopen(url.replace("/?token=", "/api/info?token="), timeout=60) as r:
        assert json.loads(r.read())["signals"]
    for pid in children(run):
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            if b"spawn_main" in f.read():
                return pid
    raise AssertionError("no server process among the run's children")


def gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[0] == b"Z"  # a zombie: ended, not yet reaped
    except OSError:
        return True


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def ends_soon(pid: int, port: int, within: float = 10.0) -> None:
    deadline = time.monotonic() + within
    while time.monotonic() < deadline and (listening(port) or not gone(pid)):
        time.sleep(0.1)
    assert not listening(port), f"port {port} still listening {within:g} s after the run"
    assert gone(pid), f"the server process {pid} outlived its run"


def port_of(url: str) -> int:
    return int(url.split(":")[2].split("/")[0])


def test_server_process_ends_with_the_run(tmp_path: Path) -> None:
    proc, url = start_run(tmp_path)
    try:
        server = server_process(proc.pid, url)
        request = urllib.request.Request(url.replace("/?token=", "/api/control?token="), method="POST",
                                         data=json.dumps({"action": "stop"}).encode())
        with urllib.request.urlopen(request, timeout=60) as r:
            assert json.loads(r.read())["ok"]
        assert proc.wait(120) == 0
        ends_soon(server, port_of(url), within=1.0)  # stopped by the run's end itself, not by its death
    finally:
        if proc.poll() is None:
            proc.kill()


def test_server_process_ends_with_a_failed_run(tmp_path: Path) -> None:
    proc, url = start_run(tmp_path, "--max-wall-time", "6")
    try:
        server = server_process(proc.pid, url)
        assert proc.wait(120) == 1
        assert "Traceback" not in (proc.stderr.read() if proc.stderr else "")
        ends_soon(server, port_of(url), within=1.0)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_server_process_dies_with_a_killed_run(tmp_path: Path) -> None:
    proc, url = start_run(tmp_path)
    try:
        server = server_process(proc.pid, url)
        assert listening(port_of(url))
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
        ends_soon(server, port_of(url), within=5.0)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_killed_server_leaves_the_run_going(tmp_path: Path) -> None:
    """The loop never waits for the server: its process killed, the run ends as it would have."""
    proc, url = start_run(tmp_path, stop=4.0)
    try:
        os.kill(server_process(proc.pid, url), signal.SIGKILL)
        assert proc.wait(120) == 0
        assert "the run goes on without its console" in (proc.stderr.read() if proc.stderr else "")
    finally:
        if proc.poll() is None:
            proc.kill()
    from cosim.simulation import Results

    assert Results.from_csv(tmp_path / "run.csv").time[-1] == pytest.approx(4.0)
