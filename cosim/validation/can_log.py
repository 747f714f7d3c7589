"""BLF and ASC CAN logs as validation data: streamed with python-can, decoded with a DBC (cantools).

A case maps log columns named ``MESSAGE.SIGNAL`` (``SW_STATE.ENCODER_COUNTS``,
``FB_MOTOR_CMD.T_1``) and gets a :class:`~cosim.validation.data.DataSet` with
one row per sample of the time base (:mod:`.log_resample`: zero-order hold of
the latest valid frame) plus the ``time`` column and the frame-quality account.

The log is read frame by frame (``can.BLFReader`` decompresses one container
at a time, ``can.ASCReader`` reads line by line): it is never held in memory.
Frames of the rig's matrix carry an AUTOSAR E2E profile 2 header; where the
DBC message has ``CRC`` and ``COUNTER`` signals and :mod:`hil.matrix` knows
its data IDs, the CRC is checked, and the alive counter always.

Bad logs are :class:`~cosim.errors.InputError` naming the file, the frame
(number, message, time stamp) or line, and what is wrong: a truncated BLF
(fewer objects than its header counts, or a broken container), an ASC line
that is neither a frame nor a header or comment, a frame whose length differs
from the DBC's (a DBC for another matrix), a DBC that does not load (a signal
that does not fit its message), decreasing time stamps, a log without any
frame of the messages the case uses.
"""

from __future__ import annotations

import math
import re
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

from ..errors import InputError
from ..file_paths import input_file, read_bounded
from .log_resample import LogQuality, ZohResampler

CAN_SUFFIXES = (".blf", ".asc")
DEFAULT_DBC = Path(__file__).resolve().parent.parent.parent / "hil" / "sbw_rig.dbc"

_ASC_OK = re.compile(
    r"^(//.*|date\s.*|base\s.*|(no\s+)?internal\s+events\s+logged.*|begin\s+triggerblock.*|"
    r"end\s+triggerblock.*|\d+\.\d+\s+start\s+of\s+measurement.*|"
    r"\d+\.\d+\s+(\d+\s+)?(statistic|status|chipstat|j1939|sv:).*)$", re.IGNORECASE)


def load_dbc(path: Path) -> Any:
    import cantools

    path = input_file(path, "DBC", "DBC file not found")
    try:
        text = read_bounded(path, "DBC", MAX_DBC_BYTES).decode("cp1252", errors="replace")  # cantools'
        db = cantools.database.load_string(text, database_format="dbc", strict=True)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - cantools raises many kinds (parse errors, signal checks)
        raise InputError(f"{path}: the DBC does not load: {exc}") from None
    check_dbc_numbers(db, path)
    return db


#: largest DBC file read (bytes)
MAX_DBC_BYTES = 16 * 1024 * 1024
#: largest magnitude a decoded signal may reach (scale x the largest raw value + offset): far beyond any
#: physical value, and far enough from the double range that arithmetic on it stays finite
MAX_DBC_MAGNITUDE = 1e300


def check_dbc_numbers(db: Any, path: Path) -> None:
    """Every signal's scale, offset and limits finite, the scale non-zero and every decoded value
    finite: a scale of 1e308 turns a raw value into infinity."""
    for message in db.messages:
        for sig in message.signals:
            conv = getattr(sig, "conversion", None)
            scale = float(getattr(conv, "scale", getattr(sig, "scale", 1)))
            offset = float(getattr(conv, "offset", getattr(sig, "offset", 0)))
            where = f"{path}: message {message.name}, signal {sig.name}"
            for name, value in (("scale", scale), ("offset", offset), ("minimum", sig.minimum),
                                ("maximum", sig.maximum)):
                if value is not None and not math.isfinite(float(value)):
                    raise InputError(f"{where}: {name} {value!r} is not finite")
            if scale == 0:
                raise InputError(f"{where}: scale 0 (every raw value would decode to the offset)")
            reach = abs(scale) * 2.0 ** max(1, int(sig.length)) + abs(offset)
            if not reach <= MAX_DBC_MAGNITUDE:
                raise InputError(f"{where}: scale {scale!r} and offset {offset!r} take a {sig.length}-bit "
                                 f"raw value beyond {MAX_DBC_MAGNITUDE:g} (refused)")


class _AscLines:
    """The lines of an ASC file for ``can.ASCReader``, numbered and checked one by one."""

    def __init__(self, path: Path) -> None:
        from can.io.asc import ASC_MESSAGE_REGEX

        self.path = path
        self.file: TextIO = open(path, encoding="utf-8", errors="replace")  # noqa: SIM115
        self.line_no = 0
        self.line = ""
        self._frame = ASC_MESSAGE_REGEX

    def __iter__(self) -> _AscLines:
        return self

    def __next__(self) -> str:
        raw = self.file.readline()
        if not raw:
            raise StopIteration
        self.line_no += 1
        self.line = raw
        text = raw.strip()
        if text and not self._frame.match(text) and not _ASC_OK.match(text):
            raise InputError(f"{self.path}: line {self.line_no}: neither a CAN frame nor an ASC header "
                             f"or comment line: {text[:60]!r}")
        return raw

    def close(self) -> None:
        self.file.close()

    def read(self, *args: Any) -> str:  # pragma: no cover - the reader only iterates
        return self.file.read(*args)


def _frames(path: Path) -> Iterator[tuple[Any, int, str]]:
    """(message, position, where) for every frame of the log, in file order."""
    import can

    suffix = path.suffix.lower()
    input_file(path, "CAN log", "CAN log not found")
    if suffix == ".asc":
        lines = _AscLines(path)
        reader = can.ASCReader(lines)  # type: ignore[arg-type]
        try:
            iterator = iter(reader)
            while True:
                try:
                    msg = next(iterator)
                except StopIteration:
                    return
                except InputError:
                    raise
                except (ValueError, IndexError, TypeError) as exc:
                    raise InputError(f"{path}: line {lines.line_no}: not a valid CAN frame "
                                     f"({exc}): {lines.line.strip()[:60]!r}") from None
                yield msg, lines.line_no, f"line {lines.line_no}"
        finally:
            lines.close()
        return
    try:
        reader = can.BLFReader(str(path))
    except (struct.error, can.io.blf.BLFParseError, OSError) as exc:
        raise InputError(f"{path}: not a readable BLF file (header: {exc or 'too short'})") from None
    expected = reader.object_count
    count = 0
    last_ts = None
    try:
        for msg in reader:
            count += 1
            last_ts = msg.timestamp
            yield msg, count, f"frame #{count}"
    except (struct.error, zlib.error, can.io.blf.BLFParseError, ValueError) as exc:
        after = f" after frame #{count} (t = {last_ts:.6f} s)" if last_ts is not None else ""
        raise InputError(f"{path}: corrupt or truncated BLF{after}: {exc or type(exc).__name__}") from None
    finally:
        reader.stop()
    size = path.stat().st_size
    if expected and count < expected:
        after = f" after frame #{count} (t = {last_ts:.6f} s)" if last_ts is not None else ""
        raise InputError(f"{path}: truncated BLF: the header counts {expected} objects, the file holds "
                         f"{count} frames{after}; {size} bytes, the header says {reader.file_size}")


def read_can_log(path: Path, columns: list[str], dbc_path: Path | None, sample_time: float | None,
                 sync_frame: str | None, e2e: bool = True) -> tuple[dict, LogQuality, Any]:
    """Stream ``path`` into ZOH rows of ``columns`` (``MESSAGE.SIGNAL``).

    Returns ``(columns incl. 'time', quality, row positions)``.
    """
    dbc_path = dbc_path or DEFAULT_DBC
    db = load_dbc(dbc_path)
    by_name = {m.name: m for m in db.messages}
    signals: dict[str, tuple[str, str]] = {}
    for column in columns:
        message, dot, signal = column.partition(".")
        if not dot or message not in by_name:
            raise InputError(f"{path}: column {column!r}: expected MESSAGE.SIGNAL with a message of "
                             f"{dbc_path.name} ({', '.join(sorted(by_name))})")
        names = [s.name for s in by_name[message].signals]
        if signal not in names:
            raise InputError(f"{path}: column {column!r}: message {message} of {dbc_path.name} has no "
                             f"signal {signal!r} (signals: {', '.join(names)})")
        signals[column] = (message, signal)
    if sync_frame is not None and sync_frame not in by_name:
        raise InputError(f"{path}: sync_frame {sync_frame!r} is not a message of {dbc_path.name}")
    used = {m for m, _ in signals.values()}
    cycle = {m.name: (m.cycle_time or 0) / 1e3 for m in db.messages}
    if sample_time is None:
        base = cycle.get(sync_frame or "", 0.0) or min((cycle[m] for m in used if cycle[m]), default=0.0)
        if not base:
            raise InputError(f"{path}: give [log] sample_time: the DBC has no cycle time "
                             f"(GenMsgCycleTime) for {sync_frame or ', '.join(sorted(used))}")
        sample_time = base
    periods = {m: max(1, round(cycle[m] / sample_time)) if cycle[m] else 1 for m in used}
    resampler = ZohResampler(str(path), signals, periods, sample_time, sync_frame)
    e2e_ids: dict[str, Any] = {}
    if e2e:
        try:
            from hil.matrix import E2E_DATA_ID_BASE, e2e_crc
        except ImportError:  # pragma: no cover - hil is part of this package
            E2E_DATA_ID_BASE, e2e_crc = {}, None
        for name in used | ({sync_frame} if sync_frame else set()):
            message_signals = {s.name for s in by_name[name].signals}
            if name in E2E_DATA_ID_BASE and {"CRC", "COUNTER"} <= message_signals:
                e2e_ids[name] = e2e_crc
    relevant = {name: by_name[name] for name in used | ({sync_frame} if sync_frame else set())}
    # per frame ID: None (a message the case does not use) or what decoding it needs
    plan: dict[tuple[int, bool], tuple | None] = {}
    for m in db.messages:
        key = (m.frame_id, bool(m.is_extended_frame))
        if m.name in relevant:
            plan[key] = (m.name, m, m.length, e2e_ids.get(m.name), "COUNTER" in {s.name for s in m.signals})
        else:
            plan[key] = None
    unknown = unused = errors = 0
    unknown_ids: set[int] = set()
    position = 0
    feed = resampler.frame
    absent = ()
    for msg, position, where in _frames(path):
        if msg.is_error_frame:
            errors += 1
            feed(msg.timestamp, None, None, position, where)
            continue
        entry = plan.get((msg.arbitration_id, bool(msg.is_extended_id)), absent)
        if entry is None or entry is absent:
            if entry is None:
                unused += 1
            else:
                unknown += 1
                if len(unknown_ids) < 8:
                    unknown_ids.add(msg.arbitration_id)
            feed(msg.timestamp, None, None, position, where)
            continue
        name, message, length, check, has_counter = entry
        payload = bytes(msg.data)
        if len(payload) != length:
            raise InputError(f"{path}: {where} (t = {msg.timestamp:.6f} s): {name} (ID "
                             f"0x{message.frame_id:X}) has {len(payload)} data bytes, {dbc_path.name} "
                             f"declares {length}: the DBC does not match this log")
        try:
            values = message.decode(payload, decode_choices=False, scaling=True)
        except Exception as exc:  # noqa: BLE001 - cantools decode errors of several kinds
            raise InputError(f"{path}: {where}: {name} does not decode with {dbc_path.name}: {exc}") from None
        crc_ok = (payload[0] == check(name, payload)) if check is not None else None
        counter = int(values["COUNTER"]) if has_counter else None
        feed(msg.timestamp, name, values, position, where, crc_ok, counter)
    resampler.finish(position)
    if resampler.frames == 0:
        raise InputError(f"{path}: the log holds no CAN frames")
    missing = sorted(m for m in used if resampler.quality[m].frames == 0)
    if missing:
        detail = (f"; IDs seen outside the DBC: {', '.join(f'0x{i:X}' for i in sorted(unknown_ids))}"
                  if unknown else "")
        raise InputError(f"{path}: no frame of {', '.join(missing)} (ID "
                         f"{', '.join(f'0x{by_name[m].frame_id:X}' for m in missing)}) in "
                         f"{resampler.frames} frames: not a log of {dbc_path.name}'s matrix{detail}")
    time, values_by_column, excluded, positions, quality = resampler.result()
    account = LogQuality(str(path), len(time), excluded, quality, resampler.frames, unknown, unused, errors)
    account.replayed_rows = resampler.replayed_rows
    base = f"one sample per {sync_frame} (sync) frame" if sync_frame else "uniform"
    account.notes.append(f"time base: {base}, sample time {sample_time:g} s; DBC {dbc_path}")
    return {"time": time, **values_by_column}, account, positions
