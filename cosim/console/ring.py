"""The sampled rows of a console run in shared memory: written by the run loop only, read by the server.

A :class:`SampleRing` is a ``multiprocessing.shared_memory`` block: a header of float64 fields, then
``capacity`` slots of fixed-size float64 records, each slot led by the record's sequence number (1, 2,
...).  The loop's :meth:`~SampleRing.write` packs a record into the next slot (one ``struct.pack_into``)
and then publishes the new head, the number of records written: no lock, no system call, nothing the
reader can hold up.

The reader (:meth:`~SampleRing.read_after`) never blocks the writer either, so a slot it copies may be
overwritten while it copies: it reads the head, copies the slots it wants, reads the head again, and
keeps only the records the writer cannot have touched meanwhile.  With the head at ``h`` after the
copy, the writer has begun at most record ``h + 1``, which overwrites the slot of record
``h + 1 - capacity``: every record after that one is whole.  A ring of ``capacity`` slots therefore
returns at most ``capacity - 1`` records (:attr:`~SampleRing.maxlen`).  Each kept record's own
sequence number is checked too.  This relies on the stores of one process becoming visible to another
in program order, as x86-64 guarantees (TSO).

Header fields (float64, exact integers up to 2**53): ``HEAD`` (records written, by the loop),
``WALL_START`` and ``SIM_START`` (the run's first sample: ``time.monotonic()``, the same clock in every
process on Linux, and simulated time; by the loop) and ``REQUESTS`` (requests the server has posted to
the loop: written by the server only; the loop compares it with the count it has seen, once per macro
step, instead of polling a pipe).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from multiprocessing import shared_memory

HEADER_FIELDS = 8
HEAD, WALL_START, SIM_START, REQUESTS = 0, 1, 2, 3
_HEADER_BYTES = 8 * HEADER_FIELDS
_D = struct.Struct("d")
#: how often a read starts again when the writer overtook it during the copy
_RETRIES = 3


def _as_float(value: object) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


class SampleRing:
    """A lock-free ring of float64 records in shared memory (see the module docstring)."""

    def __init__(self, memory: shared_memory.SharedMemory, width: int, capacity: int, owner: bool) -> None:
        if width < 1 or capacity < 2:
            raise ValueError(f"a ring needs records of 1 value or more and 2 slots or more (got {width}, "
                             f"{capacity})")
        self.memory = memory
        self.width = width
        self.capacity = capacity
        self.owner = owner
        self._buf = memory.buf
        #: the header as float64s (an item read is one load: what the loop does every macro step)
        self.fields = self._buf[:_HEADER_BYTES].cast("d")
        self._slot_bytes = 8 * (1 + width)
        self._record = struct.Struct(f"{1 + width}d")
        self._head = int(self.header(HEAD))

    @classmethod
    def create(cls, width: int, capacity: int) -> SampleRing:
        size = _HEADER_BYTES + capacity * 8 * (1 + width)
        return cls(shared_memory.SharedMemory(create=True, size=size), width, capacity, owner=True)

    @classmethod
    def attach(cls, name: str, width: int, capacity: int) -> SampleRing:
        return cls(shared_memory.SharedMemory(name=name), width, capacity, owner=False)

    @property
    def name(self) -> str:
        return self.memory.name

    @property
    def maxlen(self) -> int:
        """The most records a read returns (one slot is the writer's)."""
        return self.capacity - 1

    # -- header -------------------------------------------------------------------------------------------
    def header(self, field: int) -> float:
        return self.fields[field]

    def set_header(self, field: int, value: float) -> None:
        self.fields[field] = value

    # -- the writer (the run loop) --------------------------------------------------------------------------
    def write(self, values: Sequence[object]) -> int:
        """Append one record of ``width`` numbers; its sequence number."""
        seq = self._head + 1
        offset = _HEADER_BYTES + ((seq - 1) % self.capacity) * self._slot_bytes
        try:
            self._record.pack_into(self._buf, offset, seq, *values)
        except struct.error:  # a value that is not a number (a String column): NaN in its place
            self._record.pack_into(self._buf, offset, seq, *map(_as_float, values))
        self.fields[HEAD] = seq  # published after the record is whole
        self._head = seq
        return seq

    # -- the reader (the server) --------------------------------------------------------------------------
    def _copy(self, first: int, last: int) -> bytes:
        """The slots of records ``first..last`` in order (one or two slices of the buffer)."""
        a = (first - 1) % self.capacity
        b = (last - 1) % self.capacity
        start = _HEADER_BYTES + a * self._slot_bytes
        if a <= b:
            return bytes(self._buf[start:_HEADER_BYTES + (b + 1) * self._slot_bytes])
        end = _HEADER_BYTES + self.capacity * self._slot_bytes
        wrapped = _HEADER_BYTES + (b + 1) * self._slot_bytes
        return bytes(self._buf[start:end]) + bytes(self._buf[_HEADER_BYTES:wrapped])

    def read_after(self, after: int) -> tuple[int, int, bytes]:
        """``(first, last, slots)``: the whole records numbered ``first..last`` (none: ``first > last``),
        every one after ``after`` that is still in the ring, as raw slots (the sequence number, then the
        record); ``last`` is the head (pass it as the next ``after``)."""
        for _ in range(_RETRIES):
            head = int(self.header(HEAD))
            first = max(after + 1, head - self.capacity + 2, 1)
            if first > head:
                return head + 1, head, b""
            slots = self._copy(first, head)
            again = int(self.header(HEAD))
            whole = max(first, again - self.capacity + 2)  # records before it may be half overwritten
            if whole > head:
                continue  # the writer went round the whole ring meanwhile: once more
            slots = slots[(whole - first) * self._slot_bytes:]
            if all(_D.unpack_from(slots, i * self._slot_bytes)[0] == seq
                   for i, seq in enumerate(range(whole, head + 1))):
                return whole, head, slots
        return head + 1, head, b""

    def record(self, slots: bytes, index: int) -> tuple[float, ...]:
        """Record ``index`` of ``slots`` (from :meth:`read_after`), without its sequence number."""
        return self._record.unpack_from(slots, index * self._slot_bytes)[1:]

    def latest(self) -> tuple[int, tuple[float, ...] | None]:
        """The head and the newest whole record (None: nothing written yet)."""
        first, last, slots = self.read_after(max(0, int(self.header(HEAD)) - 1))
        if first > last:
            return last, None
        return last, self.record(slots, last - first)

    def close(self) -> None:
        """Unmap (and, for the ring's creator, remove) the shared memory."""
        if self._buf is not None:
            self.fields.release()
        self._buf = None  # type: ignore[assignment]
        try:
            self.memory.close()
        except BufferError:  # a view of the buffer is still alive somewhere: the OS unmaps it at exit
            pass
        if self.owner:
            self.owner = False
            try:
                self.memory.unlink()
            except FileNotFoundError:
                pass
