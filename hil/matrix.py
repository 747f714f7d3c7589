"""The rig's CAN matrix: ``sbw_rig.dbc`` read with cantools, plus AUTOSAR E2E.

Every frame of the matrix starts with an AUTOSAR E2E *profile 2* header: the
CRC-8 (CRC8H2F, polynomial 0x2F, as cantools' ``compute_profile2_crc``) over
bytes 1.. of the payload plus a data ID in byte 0, and a 4-bit alive counter
in the low nibble of byte 1.  Profile 2 picks the data ID from a list of 16 by
the counter value; a DBC file cannot carry that list (it is an ARXML
property), so :data:`E2E_DATA_ID_BASE` holds it here: frame ``F`` with counter
``c`` uses data ID ``E2E_DATA_ID_BASE[F] + c``.  Distinct bases per frame mean
a frame with a valid CRC for another ID (a masquerading frame) fails.

Signal scaling follows the hardware table (spec sbw.md section 6): encoders
72,000 counts per turn (absolute count since power-up, int32), ``tau_sw`` at
0.1 N.m, ``tau_road`` at 1 N.m.  The torque *commands* use finer steps
(0.001 N.m for ``T_1``, 0.01 N.m for ``T_2``): a 0.1 N.m command step would
be a third of the feedback motor's peak torque in the thesis runs.  cantools
encodes out-of-range values with ``strict=False`` without clamping (and a raw
value beyond the field width wraps), so :mod:`hil.safety` limits every
command before it reaches :meth:`CanMatrix.encode`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

DBC_PATH = Path(__file__).with_name("sbw_rig.dbc")

#: BEI H25 incremental encoders (both axes)
COUNTS_PER_TURN = 72_000
RAD_PER_COUNT = 2.0 * math.pi / COUNTS_PER_TURN

#: Methode 2000 torque sensors: (range, resolution) in N.m
TAU_SW_SENSOR = (5.0, 0.1)
TAU_ROAD_SENSOR = (70.0, 1.0)

#: motor limits (NSK Megatorque feedback motor, EPS drive motor), N.m
T1_LIMIT = 5.0
T2_LIMIT = 70.0

#: first AUTOSAR E2E profile 2 data ID of each frame (the counter is added)
E2E_DATA_ID_BASE = {
    "RIG_STATUS": 0x10,
    "RIG_CONTROL": 0x20,
    "FB_MOTOR_CMD": 0x30,
    "DRIVE_MOTOR_CMD": 0x40,
    "SW_STATE": 0x50,
    "RACK_STATE": 0x60,
}

#: frames the master sends / the rig sends
MASTER_FRAMES = ("RIG_CONTROL", "FB_MOTOR_CMD", "DRIVE_MOTOR_CMD")
RIG_FRAMES = ("RIG_STATUS", "SW_STATE", "RACK_STATE")

COUNTER_MODULUS = 16


def e2e_data_id(frame: str, counter: int) -> int:
    """Profile 2 data ID of ``frame`` for alive counter value ``counter``."""
    return (E2E_DATA_ID_BASE[frame] + (counter % COUNTER_MODULUS)) & 0xFF


def _crc8h2f_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8H2F = _crc8h2f_table()


def crc8h2f(data: bytes | bytearray) -> int:
    """AUTOSAR CRC8H2F (polynomial 0x2F, init 0xFF, final XOR 0xFF), table driven.

    The same CRC as ``crccheck.crc.Crc8Autosar`` that cantools' profile 2
    helper uses (a test checks they agree), at a fraction of the cost: the
    HIL loop computes several per millisecond.
    """
    crc = 0xFF
    table = _CRC8H2F
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


def e2e_crc(frame: str, payload: bytes | bytearray) -> int:
    """The profile 2 CRC of ``payload`` (byte 0 ignored: it holds the CRC).

    Equal to ``cantools.autosar.end_to_end.compute_profile2_crc(payload,
    e2e_data_id(frame, counter))``: CRC8H2F over bytes 1.. and the data ID.
    """
    counter = payload[1] & 0x0F
    data = bytearray(payload[1:])
    data.append(e2e_data_id(frame, counter))
    return crc8h2f(data)


def e2e_crc_cantools(frame: str, payload: bytes | bytearray) -> int:
    """The same CRC computed by cantools (the reference implementation)."""
    counter = payload[1] & 0x0F
    crc = compute_profile2_crc(bytes(payload), e2e_data_id(frame, counter))
    assert crc is not None  # payload has at least 2 bytes
    return crc


@dataclass(frozen=True)
class Frame:
    """A decoded frame of the matrix with its E2E check."""

    name: str
    signals: dict[str, Any]
    counter: int
    crc_ok: bool
    timestamp: float = 0.0


@dataclass(frozen=True)
class BusLoad:
    """Bus load of the matrix at a bitrate (classic CAN, 11-bit IDs)."""

    bitrate: float
    cycle_time: float
    bits_per_second_nominal: float
    bits_per_second_worst: float
    per_frame: tuple[tuple[str, int, float, int, int], ...]  # name, dlc, period s, bits nominal, worst

    @property
    def nominal(self) -> float:
        return self.bits_per_second_nominal / self.bitrate

    @property
    def worst_case(self) -> float:
        return self.bits_per_second_worst / self.bitrate

    def lines(self) -> list[str]:
        out = [f"CAN bus load at {self.bitrate / 1e3:.0f} kbit/s, "
               f"control cycle {self.cycle_time * 1e3:g} ms:"]
        for name, dlc, period, nominal, worst in self.per_frame:
            out.append(f"  {name:<16} dlc {dlc}  every {period * 1e3:g} ms  {nominal}..{worst} bits")
        verdict = "fits classic CAN" if self.worst_case < 0.7 else "too high for classic CAN: use CAN FD"
        out.append(
            f"  total {self.nominal * 100:.1f} % nominal, {self.worst_case * 100:.1f} % with worst-case "
            f"bit stuffing ({verdict})"
        )
        return out


def frame_bits(dlc: int, worst_case_stuffing: bool) -> int:
    """Bits one classic CAN data frame with an 11-bit ID occupies on the bus.

    44 + 8*dlc frame bits plus 3 bits interframe space; the stuff bits (one
    per 4 equal bits after the first 5, over the 34 + 8*dlc bits from SOF to
    the end of the CRC) at most ``(34 + 8*dlc - 1) // 4``.
    """
    bits = 47 + 8 * dlc
    if worst_case_stuffing:
        bits += (34 + 8 * dlc - 1) // 4
    return bits


class CanMatrix:
    """Encode and decode the frames of ``sbw_rig.dbc`` with E2E protection."""

    def __init__(self, dbc_path: str | Path = DBC_PATH) -> None:
        self.path = Path(dbc_path)
        self.db = cantools.database.load_file(str(self.path))
        self._by_name = {m.name: m for m in self.db.messages}
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._signal_names = {m.name: [s.name for s in m.signals] for m in self.db.messages}
        missing = [n for n in (*MASTER_FRAMES, *RIG_FRAMES) if n not in self._by_name]
        if missing:
            raise ValueError(f"{self.path}: the CAN matrix lacks the frames {', '.join(missing)}")

    def signal_scale(self, frame: str, signal: str) -> float:
        """The resolution of a signal (its DBC scale: one raw step in physical units)."""
        return float(self._by_name[frame].get_signal_by_name(signal).scale)

    def frame_id(self, name: str) -> int:
        return self._by_name[name].frame_id

    def name_of(self, frame_id: int) -> str | None:
        message = self._by_id.get(frame_id)
        return message.name if message else None

    def cycle_time(self, name: str) -> float | None:
        """The frame's cycle time in seconds (DBC ``GenMsgCycleTime``), if any."""
        ms = self._by_name[name].cycle_time
        return ms / 1e3 if ms else None

    def encode_payload(self, name: str, signals: dict[str, Any], counter: int) -> bytearray:
        """Payload of frame ``name`` with ``COUNTER`` = ``counter`` and a valid CRC."""
        message = self._by_name[name]
        data = dict.fromkeys(self._signal_names[name], 0)
        data.update(signals)
        data["COUNTER"] = counter % COUNTER_MODULUS
        data["CRC"] = 0
        payload = bytearray(message.encode(data, scaling=True, padding=False, strict=False))
        payload[0] = e2e_crc(name, payload)
        return payload

    def encode(self, name: str, signals: dict[str, Any], counter: int) -> can.Message:
        """A python-can message of frame ``name`` (see :meth:`encode_payload`)."""
        payload = self.encode_payload(name, signals, counter)
        return can.Message(
            arbitration_id=self._by_name[name].frame_id, data=payload, is_extended_id=False, is_rx=False
        )

    def decode(self, msg: can.Message) -> Frame | None:
        """The frame in ``msg``; ``None`` for an ID outside the matrix or an error frame."""
        if msg.is_error_frame or msg.is_extended_id:
            return None
        message = self._by_id.get(msg.arbitration_id)
        if message is None:
            return None
        payload = bytes(msg.data)
        if len(payload) != message.length:
            return Frame(message.name, {}, -1, False, msg.timestamp)
        signals = message.decode(payload, decode_choices=False, scaling=True)
        crc_ok = payload[0] == e2e_crc(message.name, payload)
        return Frame(message.name, signals, int(signals["COUNTER"]), crc_ok, msg.timestamp)

    def bus_load(self, bitrate: float, cycle_time: float) -> BusLoad:
        """Bus load with every 1-ms frame of the DBC sent once per ``cycle_time``.

        Frames whose DBC cycle time is a multiple of 1 ms keep that multiple
        of the control cycle (RIG_STATUS: every 10 cycles).
        """
        rows = []
        nominal = worst = 0.0
        for message in sorted(self.db.messages, key=lambda m: m.frame_id):
            multiple = (message.cycle_time or 1) / 1.0
            period = cycle_time * multiple
            n_bits, w_bits = frame_bits(message.length, False), frame_bits(message.length, True)
            rows.append((message.name, message.length, period, n_bits, w_bits))
            nominal += n_bits / period
            worst += w_bits / period
        return BusLoad(bitrate, cycle_time, nominal, worst, tuple(rows))


def counts_to_rad(counts: int) -> float:
    return counts * RAD_PER_COUNT


def rad_to_counts(angle: float) -> int:
    """The encoder reading of ``angle``: nearest count (error at most half a count)."""
    return int(round(angle / RAD_PER_COUNT))


def quantise_sensor(value: float, sensor: tuple[float, float]) -> float:
    """A torque sensor's reading: saturated at its range, rounded to its resolution (the rig's model:
    :func:`fmus.sbw_sensors.model.quantise_sensor`)."""
    from fmus.sbw_sensors.model import quantise_sensor as model

    return model(value, sensor)


def main() -> None:  # pragma: no cover - print the bus load table
    import argparse

    parser = argparse.ArgumentParser(description="print the CAN bus load of the rig matrix")
    parser.add_argument("--bitrate", type=float, default=1e6)
    parser.add_argument("--cycle", type=float, default=1e-3, help="control cycle in s")
    args = parser.parse_args()
    print("\n".join(CanMatrix().bus_load(args.bitrate, args.cycle).lines()))


if __name__ == "__main__":  # pragma: no cover
    main()
