"""The CAN matrix: DBC scaling from the hardware table, AUTOSAR E2E, bus load."""

from __future__ import annotations

import math

import can
import pytest
from cantools.autosar.end_to_end import check_profile2_crc

from hil.matrix import (
    COUNTS_PER_TURN,
    MASTER_FRAMES,
    RIG_FRAMES,
    TAU_ROAD_SENSOR,
    TAU_SW_SENSOR,
    CanMatrix,
    e2e_data_id,
    frame_bits,
    quantise_sensor,
    rad_to_counts,
)


@pytest.fixture(scope="module")
def matrix() -> CanMatrix:
    return CanMatrix()


def test_state_frame_round_trip_with_hardware_scaling(matrix: CanMatrix) -> None:
    msg = matrix.encode("SW_STATE", {"ENCODER_COUNTS": -123_456, "TAU_SW": -0.9, "MOTOR_ENABLED": 1,
                                     "SENSOR_FAULT": 0}, counter=17)
    frame = matrix.decode(msg)
    assert frame is not None and frame.crc_ok and frame.counter == 1
    assert frame.signals["ENCODER_COUNTS"] == -123_456
    assert frame.signals["TAU_SW"] == pytest.approx(-0.9)
    rack = matrix.decode(matrix.encode("RACK_STATE", {"ENCODER_COUNTS": 5, "TAU_ROAD": -23.0}, 3))
    assert rack is not None and rack.signals["TAU_ROAD"] == -23.0


def test_crc_is_cantools_profile2_with_counter_dependent_data_id(matrix: CanMatrix) -> None:
    for name in (*MASTER_FRAMES, *RIG_FRAMES):
        for counter in range(16):
            payload = matrix.encode_payload(name, {}, counter)
            assert check_profile2_crc(bytes(payload), e2e_data_id(name, counter))
    ids = {e2e_data_id(n, c) for n in (*MASTER_FRAMES, *RIG_FRAMES) for c in range(16)}
    assert len(ids) == 16 * 6  # no two frames share a data ID


def test_crc_detects_every_single_bit_flip(matrix: CanMatrix) -> None:
    payload = matrix.encode_payload("FB_MOTOR_CMD", {"T_1": 1.234, "ENABLE": 1}, 5)
    for byte in range(len(payload)):
        for bit in range(8):
            bad = bytearray(payload)
            bad[byte] ^= 1 << bit
            frame = matrix.decode(can.Message(arbitration_id=0x101, data=bad, is_extended_id=False))
            assert frame is not None and not frame.crc_ok


def test_masquerading_frame_fails_the_crc(matrix: CanMatrix) -> None:
    payload = matrix.encode_payload("SW_STATE", {"ENCODER_COUNTS": 7}, 2)
    frame = matrix.decode(can.Message(arbitration_id=matrix.frame_id("RACK_STATE"), data=payload,
                                      is_extended_id=False))
    assert frame is not None and not frame.crc_ok


def test_unknown_and_error_frames_decode_to_none(matrix: CanMatrix) -> None:
    assert matrix.decode(can.Message(arbitration_id=0x7FF, data=b"\0" * 8, is_extended_id=False)) is None
    assert matrix.decode(can.Message(arbitration_id=0x40, is_error_frame=True, data=b"\0" * 8)) is None


def test_short_frame_fails(matrix: CanMatrix) -> None:
    frame = matrix.decode(can.Message(arbitration_id=0x201, data=b"\0\1", is_extended_id=False))
    assert frame is not None and not frame.crc_ok


def test_cantools_does_not_clamp_which_is_why_safety_must(matrix: CanMatrix) -> None:
    frame = matrix.decode(matrix.encode("FB_MOTOR_CMD", {"T_1": 20.0, "ENABLE": 1}, 0))
    assert frame is not None and frame.signals["T_1"] == pytest.approx(20.0)


def test_quantisation_of_encoders_and_torque_sensors() -> None:
    q = 2 * math.pi / COUNTS_PER_TURN
    assert rad_to_counts(2 * math.pi) == COUNTS_PER_TURN
    assert rad_to_counts(0.49 * q) == 0 and rad_to_counts(0.51 * q) == 1
    assert rad_to_counts(-1.0) == -round(1.0 / q)
    assert quantise_sensor(0.94, TAU_SW_SENSOR) == pytest.approx(0.9)
    assert quantise_sensor(-7.0, TAU_SW_SENSOR) == -5.0
    assert quantise_sensor(22.4, TAU_ROAD_SENSOR) == 22.0
    assert quantise_sensor(99.0, TAU_ROAD_SENSOR) == 70.0


def test_bus_load_by_hand(matrix: CanMatrix) -> None:
    # 8-byte frame: 44 + 64 frame bits + 3 IFS = 111, worst-case stuffing (34+64-1)//4 = 24
    assert frame_bits(8, False) == 111 and frame_bits(8, True) == 135
    load = matrix.bus_load(1e6, 1e-3)
    # per ms: RIG_CONTROL (5 B) 87, two 4-byte commands 79, two 8-byte states 111, status 79 / 10
    assert load.bits_per_second_nominal == pytest.approx((87 + 2 * 79 + 2 * 111 + 7.9) * 1e3)
    assert 0.4 < load.nominal < load.worst_case < 0.6  # fits 1 Mbit/s classic CAN with margin
    assert matrix.bus_load(5e5, 1e-3).worst_case > 1.0  # 500 kbit/s does not
    assert any("fits classic CAN" in line for line in load.lines())
