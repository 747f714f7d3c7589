"""MDF4 (ASAM MDF: Vector CANape, ETAS INCA) measurement files as validation data, with asammdf.

A case maps columns named ``GROUP.CHANNEL`` (the channel group's acquisition
name, e.g. the CAN message a logger decoded: ``SW_STATE.ENCODER_COUNTS``) or
just ``CHANNEL`` when the name is unique in the file.  Each channel group is
a stream of samples with its own time stamps; the samples of the groups the
case uses are merged in time order (equal time stamps in group order) and go
through the same zero-order-hold resampler as a CAN log
(:mod:`.log_resample`), so the same data logged as BLF, ASC or MDF4 give the
same samples.  A group with a ``COUNTER`` channel has its alive counter
checked; CRCs are not in decoded signals and cannot be checked.  asammdf
reads MDF 4 and MDF 3 files; the named channels are read whole (an MDF file
is indexed by channel, not a frame stream), so the groups' sample counts are
bounded (:data:`MAX_SAMPLES`) before any is read, and the samples reach the
resampler in chunks.  A sample that is NaN or infinite is refused, naming
group, channel, sample and time, as a CSV's is.
"""

from __future__ import annotations

import gc
import heapq
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..file_paths import input_file
from .log_resample import LogQuality, ZohResampler

#: most samples read from the channel groups a case uses, together (checked on the groups' sample
#: counts before any channel is read: 1e7 samples of a few channels are a few hundred MB at most)
MAX_SAMPLES = 10_000_000
#: samples turned into frames at a time (the resampler is fed chunk by chunk)
CHUNK = 65536


def _ignore_unraisable(_: Any) -> None:
    return None


def _open(path: Path) -> Any:
    try:
        from asammdf import MDF
    except ImportError:
        raise InputError(f"{path}: reading MDF4 needs asammdf (pip install 'haptic-cosim[logs]')") from None
    input_file(path, "MDF file", "MDF file not found")
    # a file asammdf cannot read leaves a half-made MDF4 object whose __del__ raises (an
    # "Exception ignored in MDF4.__del__" traceback after our one line): it is collected here, quietly
    hook = sys.unraisablehook
    sys.unraisablehook = _ignore_unraisable
    try:
        try:
            return MDF(str(path))
        except Exception as exc:  # noqa: BLE001 - asammdf raises many kinds on a broken file
            error = f"{path}: not a readable MDF file: {' '.join(str(exc).split())[:300]}"
        gc.collect()
    finally:
        sys.unraisablehook = hook
    raise InputError(error)


def _sample_count(mdf: Any, g: int) -> int:
    cg = mdf.groups[g].channel_group
    return int(getattr(cg, "cycles_nr", 0) or 0)


def _finite(path: Path, label: str, name: str, values: np.ndarray, timestamps: np.ndarray | None) -> None:
    bad = np.nonzero(~np.isfinite(values))[0]
    if bad.size:
        i = int(bad[0])
        at = f" (t = {timestamps[i]:.6f} s)" if timestamps is not None and i < timestamps.size else ""
        raise InputError(f"{path}: channel group {label}, {name}: sample {i}{at} is {values[i]} (not finite)")


def _group_names(mdf: Any) -> dict[str, int]:
    names: dict[str, int] = {}
    for index, group in enumerate(mdf.groups):
        cg = group.channel_group
        for label in (getattr(cg, "acq_name", None), getattr(cg, "comment", None)):
            if label and label not in names:
                names[str(label)] = index
    return names


def _locate(mdf: Any, path: Path, column: str, groups: dict[str, int]) -> tuple[int, str]:
    group_name, dot, channel = column.partition(".")
    if dot and group_name in groups:
        g = groups[group_name]
        if any(gi == g for gi, _ in mdf.channels_db.get(channel, ())):
            return g, channel
        raise InputError(f"{path}: channel group {group_name!r} has no channel {channel!r} "
                         f"(column {column!r})")
    hits = mdf.channels_db.get(column, ())
    if len(hits) == 1:
        return hits[0][0], column
    if len(hits) > 1:
        raise InputError(f"{path}: channel {column!r} is in {len(hits)} groups: name it GROUP.{column}")
    raise InputError(f"{path}: no channel {column!r} in the MDF file (groups: "
                     f"{', '.join(sorted(groups)) or 'unnamed'})")


def read_mdf(path: Path, columns: list[str], sample_time: float | None, sync_frame: str | None,
             e2e: bool = True) -> tuple[dict, LogQuality, np.ndarray]:
    mdf = _open(path)
    try:
        groups = _group_names(mdf)
        located = {c: _locate(mdf, path, c, groups) for c in columns}
        group_label = {g: next((n for n, i in groups.items() if i == g), f"group {g}")
                       for g, _ in located.values()}
        if sync_frame is not None:
            if sync_frame not in groups:
                raise InputError(f"{path}: sync_frame {sync_frame!r} is not a channel group of the MDF file "
                                 f"(groups: {', '.join(sorted(groups))})")
            group_label[groups[sync_frame]] = sync_frame
        total = sum(_sample_count(mdf, g) for g in group_label)
        if total > MAX_SAMPLES:
            counts = ", ".join(f"{label} {_sample_count(mdf, g)}" for g, label in sorted(group_label.items()))
            raise InputError(f"{path}: the channel groups the case uses hold {total} samples ({counts}), "
                             f"more than {MAX_SAMPLES}: cut the measurement, or resample it first")
        streams = []
        for order, (g, label) in enumerate(sorted(group_label.items())):
            wanted = sorted({ch for gg, ch in located.values() if gg == g})
            counter = None
            if e2e and any(gi == g for gi, _ in mdf.channels_db.get("COUNTER", ())):
                counter = np.asarray(mdf.get("COUNTER", group=g).samples, dtype=np.int64)
            signals = {}
            timestamps = None
            for ch in wanted or [mdf.groups[g].channels[0].name]:
                sig = mdf.get(ch, group=g)
                try:
                    samples = np.asarray(sig.samples, dtype=float)
                except (TypeError, ValueError):
                    raise InputError(f"{path}: channel group {label}, channel {ch}: not numeric samples "
                                     f"({sig.samples.dtype})") from None
                timestamps = np.asarray(sig.timestamps, dtype=float)
                if ch in wanted:
                    _finite(path, label, f"channel {ch}", samples, timestamps)
                signals[ch] = samples
            assert timestamps is not None
            _finite(path, label, "time stamp", timestamps, None)
            if np.any(np.diff(timestamps) < 0):
                i = int(np.nonzero(np.diff(timestamps) < 0)[0][0]) + 1
                raise InputError(f"{path}: channel group {label}: sample {i} at t = {timestamps[i]:.6f} s is "
                                 f"earlier than sample {i - 1} ({timestamps[i - 1]:.6f} s)")
            streams.append((order, label, timestamps, {ch: v for ch, v in signals.items() if ch in wanted},
                            counter))
    finally:
        mdf.close()
    if sample_time is None:
        sync = next((s for s in streams if s[1] == sync_frame), streams[0])
        steps = np.diff(sync[2])
        if steps.size == 0:
            raise InputError(f"{path}: give [log] sample_time (one sample only)")
        sample_time = float(np.median(steps))
    signals_map = {c: (group_label[g], ch) for c, (g, ch) in located.items()}
    resampler = ZohResampler(str(path), signals_map, {}, sample_time, sync_frame)

    def events(order: int, label: str, ts: np.ndarray, sig: dict, counter: np.ndarray | None):
        names = list(sig)
        for start in range(0, ts.size, CHUNK):  # Python floats for one chunk at a time, not the whole file
            stop = start + CHUNK
            cols = [sig[n][start:stop].tolist() for n in names]
            counts = counter[start:stop].tolist() if counter is not None else None
            for j, t in enumerate(ts[start:stop].tolist()):
                yield t, order, start + j, label, {n: c[j] for n, c in zip(names, cols, strict=True)}, \
                    (counts[j] if counts is not None else None)

    position = 0
    for position, (t, _, i, label, values, counter) in enumerate(
            heapq.merge(*(events(*s) for s in streams), key=lambda e: (e[0], e[1])), start=1):
        resampler.frame(t, label, values, position, f"{label} sample {i}", None, counter)
    resampler.finish(position)
    time, values_by_column, excluded, positions, quality = resampler.result()
    account = LogQuality(str(path), len(time), excluded, quality, resampler.frames)
    account.replayed_rows = resampler.replayed_rows
    base = f"one sample per {sync_frame} sample" if sync_frame else "uniform"
    account.notes.append(f"time base: {base}, sample time {sample_time:g} s; E2E CRCs not checkable in "
                         "decoded MDF channels")
    return {"time": time, **values_by_column}, account, positions
