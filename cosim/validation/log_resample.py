"""Zero-order-hold resampling of logged frames onto one time base, with a frame-quality account.

A measured log is a stream of *frames* (a CAN frame decoded with the DBC, or
one sample row of an MDF4 channel group), each with a time stamp, the signals
it carries and, where the frame has them, an E2E alive counter and CRC
verdict.  :class:`ZohResampler` turns the stream into rows on one time base:

* **time base**: with ``sync_frame`` (the rig's SYNC, ``RIG_CONTROL``) one row
  per sync frame, at the instant it was logged: the rig advances one cycle per
  sync, so the row's time is ``index * sample_time`` (the rig's time, immune
  to logging jitter); without, a uniform grid ``t0 + k*sample_time`` from the
  first frame, row time ``k*sample_time``;
* **value**: every signal holds the value of the *latest valid frame* logged
  at or before the row's instant (zero-order hold; file order decides between
  equal time stamps);
* **quality**, per message the case uses, per row: *missing* (no new valid
  frame since the previous row, for a message due every row: the value is
  stale), *late* (a new frame arrived but its alive counter is not the one
  due in this row: a delayed or out-of-order frame; the counter due is the
  row index plus the offset most frames of the last 16 rows had, so a delay
  of up to 8 rows is caught whole, and after a counter restart the new offset
  takes over within 9 rows), *E2E CRC failed* and
  *E2E counter failed* (a repeated counter: stuck or replayed); a frame
  failing E2E is discarded, so its row is also missing; *replayed*: a second
  valid frame of the message in the same cycle whose alive counter repeats the
  first's (AUTOSAR E2E's repetition check) and whose data differ: old frames
  with valid CRCs re-sent beside the genuine ones, which the counter alone
  cannot tell apart when the replay is a whole number of counter cycles old;
  neither frame can be trusted, the row is excluded and the account says how
  many rows were.  A row flagged for any message whose signals the case maps
  is *excluded*: replayed (inputs held at the latest valid value, as the rig
  held them) but left out of the metrics.

Memory: the resampler keeps one value per mapped signal per row (8 bytes
each, ``array('d')``) and a flag byte per row, for at most :data:`MAX_ROWS`
rows (a frame whose time stamp would stretch the grid beyond is refused
before a row is added); the frames themselves are
never stored, so a log of 1e7 frames streams through in bounded memory
(proportional to the rows of the signals used, not to the log).
"""

from __future__ import annotations

import math
from array import array
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

COUNTER_MODULUS = 16
#: most rows (samples) a log resamples to: 5e6 rows are 83 minutes at 1 ms; the grid's size is checked
#: against it before a row is added (a frame 1e6 s after the rest, a tiny sample_time)
MAX_ROWS = 5_000_000
OFFSET_WINDOW = 16  # rows over which the usual counter-minus-row offset is the majority


@dataclass
class MessageQuality:
    """What one message of the log did, over the rows."""

    name: str
    period_rows: int  # the message is due every this many rows
    frames: int = 0
    missing: int = 0  # rows without a fresh valid frame when one was due
    late: int = 0  # rows whose fresh frame carried a counter other than the one due
    crc_failed: int = 0
    counter_failed: int = 0  # repeated alive counter (stuck / replayed frame)
    #: frames with a valid CRC in a row that already had a valid frame of the message with the same
    #: counter, carrying other data: two senders, a replayed window
    replayed: int = 0
    replay_rows: int = 0  # rows excluded for them
    first: dict[str, str] = field(default_factory=dict)  # kind -> where it first happened

    def note(self, kind: str, where: str) -> None:
        self.first.setdefault(kind, where)

    def problems(self) -> int:
        return self.missing + self.late + self.crc_failed + self.counter_failed + self.replayed


@dataclass
class LogQuality:
    """The quality account of a resampled log (what the validation report prints)."""

    source: str
    rows: int
    excluded: np.ndarray  # bool per row
    messages: dict[str, MessageQuality]
    frames_total: int = 0
    unknown_frames: int = 0  # frames with an ID the DBC does not know
    unused_frames: int = 0  # known frames whose signals the case does not use
    error_frames: int = 0
    notes: list[str] = field(default_factory=list)
    replayed_rows: int = 0  # rows excluded because a replayed (conflicting) frame was seen in them

    @property
    def excluded_count(self) -> int:
        return int(np.count_nonzero(self.excluded))

    def lines(self) -> list[str]:
        out = [f"log: {self.source}: {self.frames_total} frames -> {self.rows} samples "
               f"(zero-order hold of the latest valid frame); {self.excluded_count} samples excluded"]
        if self.replayed_rows:
            out.append(f"  replayed frames: {self.replayed_rows} samples excluded (two valid frames of one "
                       "message in one cycle with the same alive counter and other "
                       "data: a replayed window or a second sender)")
        if self.unknown_frames or self.error_frames:
            out.append(f"  {self.unknown_frames} frames with IDs outside the DBC, "
                       f"{self.error_frames} error frames (ignored)")
        for m in self.messages.values():
            text = (f"  {m.name}: {m.frames} frames, {m.missing} missing, {m.late} late, "
                    f"E2E: {m.crc_failed} CRC failed, {m.counter_failed} counter failed")
            if m.replayed:
                text += f", {m.replayed} replayed"
            if m.first:
                text += " (first: " + "; ".join(f"{k} at {w}" for k, w in m.first.items()) + ")"
            out.append(text)
        out += [f"  {n}" for n in self.notes]
        return out


class ZohResampler:
    """Rows of the latest valid values of ``signals`` (``{column: (message, signal)}``)."""

    def __init__(self, source: str, signals: dict[str, tuple[str, str]], periods: dict[str, int],
                 sample_time: float, sync_frame: str | None = None) -> None:
        if not (math.isfinite(sample_time) and sample_time > 0):
            raise InputError(f"{source}: sample_time = {sample_time!r} must be a finite number > 0")
        self.source = source
        self.sample_time = float(sample_time)
        self.sync_frame = sync_frame
        self.columns = list(signals)
        self.by_message: dict[str, list[tuple[int, str]]] = {}
        for i, (message, signal) in enumerate(signals.values()):
            self.by_message.setdefault(message, []).append((i, signal))
        self.latest = [0.0] * len(self.columns)
        self.values = [array("d") for _ in self.columns]
        self.flags = bytearray()
        self.positions = array("q")  # frame number / line of each row's closing frame
        self.quality = {m: MessageQuality(m, max(1, periods.get(m, 1))) for m in self.by_message}
        self._fresh = dict.fromkeys(self.by_message, False)
        self._accepted: dict[str, tuple | None] = dict.fromkeys(self.by_message)  # latest valid frame's data
        self._conflict = dict.fromkeys(self.by_message, False)  # a replayed frame in the current row
        self.replayed_rows = 0
        self._counter: dict[str, int | None] = dict.fromkeys(self.by_message)  # latest valid frame's
        self._rows_since = dict.fromkeys(self.by_message, 0)
        # per message: the last OFFSET_WINDOW (counter - row) offsets and how often each occurs
        self._offsets: dict[str, deque[int]] = {m: deque() for m in self.by_message}
        self._offset_counts = {m: [0] * COUNTER_MODULUS for m in self.by_message}
        self._last_time = -math.inf
        self._t0: float | None = None
        self._next_row = 0
        self.frames = 0

    # -- feeding --------------------------------------------------------------
    def frame(self, timestamp: float, message: str | None, signals: dict | None, position: int,
              where: str, crc_ok: bool | None = None, counter: int | None = None) -> None:
        """One frame in log order; ``message`` None for a frame the case does not use."""
        if timestamp < self._last_time:
            raise InputError(f"{self.source}: {where}{f' ({message})' if message else ''}: time stamp "
                             f"{timestamp:.6f} s is earlier than the frame before it "
                             f"({self._last_time:.6f} s): time stamps must not decrease")
        if not math.isfinite(timestamp):
            raise InputError(f"{self.source}: {where}{f' ({message})' if message else ''}: time stamp "
                             f"{timestamp} is not finite")
        self._last_time = timestamp
        self.frames += 1
        if self.sync_frame is None:
            if self._t0 is None:
                self._t0 = timestamp
            h, t0 = self.sample_time, self._t0
            if (timestamp - t0) / h >= MAX_ROWS:
                raise InputError(f"{self.source}: {where}{f' ({message})' if message else ''}: time stamp "
                                 f"{timestamp:.6f} s is {timestamp - t0:.6g} s after the first frame: at "
                                 f"sample_time = {h:g} s the grid would have more than {MAX_ROWS} samples "
                                 "(a stray time stamp? else raise sample_time or give sync_frame)")
            # rows at grid instants before this frame (a frame at an instant, or up to 1/1000 of a
            # sample after it: time stamp rounding, counts in it)
            while t0 + self._next_row * h < timestamp - 1e-3 * h:
                self._row(position)
        uses = self.by_message.get(message) if message is not None else None
        if uses is not None and signals is not None:
            q = self.quality[message]
            q.frames += 1
            if crc_ok is False:
                q.crc_failed += 1
                q.note("CRC failed", f"{where} (t = {timestamp:.6f} s)")
            else:
                data = tuple(float(signals[signal]) for _, signal in uses)
                previous = self._counter[message]
                # AUTOSAR E2E: a counter delta of 0 is a repetition. Two frames of one message in one
                # cycle with the same counter and other data are two senders: a window of old frames
                # (valid CRCs) replayed a whole number of counter cycles later, beside the genuine
                # ones. Which is genuine cannot be told, so the row is excluded. (A replay at any
                # other offset is out of sequence: the late check below flags its rows.)
                conflict = (self._fresh[message] and counter is not None and counter == previous
                            and data != self._accepted[message])
                if conflict:
                    q.replayed += 1
                    q.note("replayed", f"{where} (t = {timestamp:.6f} s)")
                    self._conflict[message] = True
                if counter is not None and counter == previous:
                    q.counter_failed += 1
                    q.note("counter repeated", f"{where} (t = {timestamp:.6f} s)")
                elif not conflict:
                    latest = self.latest
                    for (i, _), value in zip(uses, data, strict=True):
                        latest[i] = value
                    self._counter[message] = counter
                    self._accepted[message] = data
                    self._fresh[message] = True
        if self.sync_frame is not None and message == self.sync_frame:
            self._row(position)

    def finish(self, position: int) -> None:
        if self.sync_frame is None and self._t0 is not None:
            h = self.sample_time
            while self._t0 + self._next_row * h <= self._last_time + 1e-3 * h:
                self._row(position)

    # -- rows -------------------------------------------------------------------
    def _row(self, position: int) -> None:
        k = self._next_row
        if k >= MAX_ROWS:
            raise InputError(f"{self.source}: more than {MAX_ROWS} {self.sync_frame} (sync) frames: the log "
                             "is too long to resample (cut it)")
        self._next_row += 1
        where = f"sample {k} (t = {k * self.sample_time:.6g} s)"
        flagged = 0
        replayed = 0
        for message, q in self.quality.items():
            if self._conflict[message]:
                self._conflict[message] = False
                q.replay_rows += 1
                replayed = flagged = 1
            if not self._fresh[message]:
                self._rows_since[message] += 1
                if self._rows_since[message] >= q.period_rows:
                    q.missing += 1
                    q.note("missing", where)
                    flagged = 1
                continue
            self._fresh[message] = False
            counter = self._counter[message]
            if counter is not None and q.period_rows == 1:
                offset = (counter - k) % COUNTER_MODULUS
                window, counts = self._offsets[message], self._offset_counts[message]
                if window:
                    usual = max(range(COUNTER_MODULUS), key=counts.__getitem__)
                    if offset != usual:
                        q.late += 1
                        q.note("late", f"{where}: counter {counter}, due {(k + usual) % COUNTER_MODULUS}")
                        flagged = 1
                window.append(offset)
                counts[offset] += 1
                if len(window) > OFFSET_WINDOW:
                    counts[window.popleft()] -= 1
            self._rows_since[message] = 0
        for values, value in zip(self.values, self.latest, strict=True):
            values.append(value)
        self.flags.append(flagged)
        self.replayed_rows += replayed
        self.positions.append(position)

    # -- result -------------------------------------------------------------------
    def result(self) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray,
                              dict[str, MessageQuality]]:
        """(time, {column: values}, excluded mask, position of each row, quality per message)."""
        rows = self._next_row
        if rows == 0:
            what = f"no {self.sync_frame} (sync) frame" if self.sync_frame else "no frames"
            raise InputError(f"{self.source}: {what} in the log: nothing to resample")
        time = np.arange(rows, dtype=float) * self.sample_time
        columns = {c: np.frombuffer(v, dtype=float).copy() for c, v in zip(self.columns, self.values,
                                                                          strict=True)}
        excluded = np.frombuffer(bytes(self.flags), dtype=np.uint8).astype(bool)
        return time, columns, excluded, np.frombuffer(self.positions, dtype=np.int64).copy(), self.quality
