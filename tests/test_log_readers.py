"""CAN (BLF/ASC) and MDF4 logs as validation data: resampling, frame quality, hostile logs."""

from __future__ import annotations

import shutil
import tracemalloc
from pathlib import Path

import can
import numpy as np
import pytest
from log_files import blf_to_asc, blf_to_mdf

from cosim.cli import main
from cosim.errors import InputError
from cosim.validation.case import load_case
from cosim.validation.data import load_case_data
from hil.bench import bench_run
from hil.matrix import CanMatrix

CASE = "rig_sbw_plant"


@pytest.fixture(scope="module")
def short_log(tmp_path_factory) -> Path:
    """2 s of the bundled bench run (the true plant of the example)."""
    path = tmp_path_factory.mktemp("logs") / "short.blf"
    bench_run("rig_sbw_plant", path, duration=2.0, seed=3)
    return path


def _one_line_error(capsys, argv: list[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_blf_asc_mdf4_give_the_same_samples(short_log, tmp_path):
    case = load_case(CASE)
    asc = blf_to_asc(short_log, tmp_path / "short.asc")
    mf4 = blf_to_mdf(short_log, tmp_path / "short.mf4")
    blf_data = load_case_data(case, short_log)
    assert len(blf_data.columns["time"]) == 2000
    # the time base is the rig's: one sample per RIG_CONTROL, 1 ms apart
    assert np.array_equal(blf_data.columns["time"], np.arange(2000) * 1e-3)
    # sample 0 has no state frame yet (the rig answers the first sync): the only excluded sample
    assert blf_data.excluded.tolist() == [True] + [False] * 1999
    for other in (asc, mf4):
        data = load_case_data(case, other)
        for name, values in blf_data.columns.items():
            assert np.array_equal(values, data.columns[name]), (other.suffix, name)
        assert np.array_equal(data.excluded, blf_data.excluded)


def test_zoh_takes_the_answer_to_the_previous_sync(short_log):
    """Sample k holds the command of sync k and the state the rig reported after sync k-1."""
    case = load_case(CASE)
    data = load_case_data(case, short_log)
    matrix = CanMatrix()
    state, commands = [], []
    for msg in can.BLFReader(str(short_log)):
        frame = matrix.decode(msg)
        if frame is None:
            continue
        if frame.name == "SW_STATE":
            state.append(frame.signals["ENCODER_COUNTS"])
        elif frame.name == "FB_MOTOR_CMD":
            commands.append(frame.signals["T_1"])
    assert np.array_equal(data.columns["FB_MOTOR_CMD.T_1"], commands)
    assert np.array_equal(data.columns["SW_STATE.ENCODER_COUNTS"][1:], state[:-1])


def test_bad_frames_are_counted_and_excluded(tmp_path):
    faults = [
        {"kind": "drop", "start": 301, "duration": 5, "frames": "SW_STATE"},
        {"kind": "bad_crc", "start": 501, "duration": 3, "frames": "RACK_STATE"},
        {"kind": "stuck_counter", "start": 701, "duration": 4, "frames": "SW_STATE"},
        {"kind": "delay", "start": 901, "duration": 6, "frames": "RACK_STATE", "delay_cycles": 3},
    ]
    log = tmp_path / "faults.blf"
    bench_run("rig_sbw_plant", log, duration=1.2, seed=4, faults=faults)
    data = load_case_data(load_case(CASE), log)
    sw, rack = data.quality.messages["SW_STATE"], data.quality.messages["RACK_STATE"]
    assert sw.missing == 1 + 5 + 4  # sample 0, the dropped frames, the frames repeating a counter
    assert sw.counter_failed == 4 and sw.crc_failed == 0
    # the emulator's counter resumes from the stuck value: out of sequence until the new offset
    # is the usual one (at most 9 rows)
    assert 1 <= sw.late <= 9
    assert rack.crc_failed == 3
    assert rack.late == 6  # each delayed frame arrives 3 cycles late, counter behind the one due
    assert rack.missing == 1 + 3 + 3  # sample 0, the rejected CRC frames, the first delayed cycles
    flagged = set(np.nonzero(data.excluded)[0].tolist())
    # the answer to sync s lands in sample s (sample 0 is sync 1)
    assert {0, *range(301, 306), *range(501, 504), *range(701, 705), *range(901, 910)} <= flagged
    assert len(flagged) == data.quality.excluded_count


def test_validate_reports_the_excluded_samples_in_the_verdict(short_log, capsys, tmp_path):
    true = {"I1": 1.45e-2, "B1": 0.152, "Tsc1": 0.14, "I2": 0.2, "B2": 0.78, "K2": 1.2, "Tsc2": 0.35}
    argv = ["validate", CASE, "--data", str(short_log), "--no-plots", "-o", str(tmp_path)]
    for name, value in true.items():
        argv += ["--set", f"sbw_plant.{name}={value}"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "verdict: PASS (1 of 2000 samples excluded)" in out
    assert "SW_STATE: 2000 frames, 1 missing, 0 late, E2E: 0 CRC failed, 0 counter failed" in out


# -- hostile logs ------------------------------------------------------------------
def test_truncated_blf(short_log, tmp_path, capsys):
    cut = tmp_path / "cut.blf"
    data = short_log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(cut), "--no-plots", "-o", str(tmp_path)])
    assert str(cut) in err and "truncated" in err and "frame #" in err


def test_asc_with_garbage_line(short_log, tmp_path, capsys):
    asc = blf_to_asc(short_log, tmp_path / "ok.asc")
    lines = asc.read_text().splitlines(keepends=True)
    lines.insert(40, "   1.234 garbage !! not a frame\n")
    bad = tmp_path / "garbage.asc"
    bad.write_text("".join(lines))
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(bad), "--no-plots", "-o", str(tmp_path)])
    assert str(bad) in err and "line 41" in err and "garbage" in err
    hexbad = tmp_path / "hex.asc"
    lines[40] = "   0.001210 1  201             Rx   d 8 ZZ 00 00 00 00 00 00 00\n"
    hexbad.write_text("".join(lines))
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(hexbad), "--no-plots",
                                   "-o", str(tmp_path)])
    assert "line 41" in err


def _case_with_dbc(tmp_path: Path, dbc_text: str) -> Path:
    dbc = tmp_path / "wrong.dbc"
    dbc.write_text(dbc_text)
    case_text = (Path(load_case(CASE).path).read_text()
                 .replace('sync_frame = "RIG_CONTROL"', f'dbc = "{dbc}"\nsync_frame = "RIG_CONTROL"'))
    case = tmp_path / "case.toml"
    case.write_text(case_text)
    return case


def test_dbc_with_wrong_signal_sizes(short_log, tmp_path, capsys):
    original = (Path(__file__).parent.parent / "hil" / "sbw_rig.dbc").read_text()
    # a signal that does not fit its message
    case = _case_with_dbc(tmp_path, original.replace("SG_ TAU_SW : 48|16@1-", "SG_ TAU_SW : 48|32@1-"))
    err = _one_line_error(capsys, ["validate", str(case), "--data", str(short_log), "--no-plots",
                                   "-o", str(tmp_path)])
    assert "wrong.dbc" in err and "TAU_SW" in err
    # a message of another size than the frames on the bus
    case = _case_with_dbc(tmp_path, original.replace("BO_ 513 SW_STATE: 8 RIG", "BO_ 513 SW_STATE: 6 RIG")
                          .replace("SG_ TAU_SW : 48|16@1-", "SG_ TAU_SW : 32|8@1-")
                          .replace("SG_ ENCODER_COUNTS : 16|32@1-", "SG_ ENCODER_COUNTS : 16|16@1-"))
    err = _one_line_error(capsys, ["validate", str(case), "--data", str(short_log), "--no-plots",
                                   "-o", str(tmp_path)])
    assert "frame #" in err and "SW_STATE" in err and "8 data bytes" in err and "declares 6" in err


def test_mdf4_without_the_named_channel(short_log, tmp_path, capsys):
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    t = np.arange(10) * 1e-3
    mdf.append([Signal(np.zeros(10), t, name="T_1")], acq_name="FB_MOTOR_CMD", comment="FB_MOTOR_CMD")
    path = tmp_path / "partial.mf4"
    mdf.save(str(path), overwrite=True)
    mdf.close()
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(path), "--no-plots", "-o", str(tmp_path)])
    assert str(path) in err and "SW_STATE.ENCODER_COUNTS" in err and "no channel" in err


def _write_blf(path: Path, frames) -> Path:
    writer = can.BLFWriter(str(path))
    for timestamp, arbitration_id, data in frames:
        writer.on_message_received(can.Message(timestamp=timestamp, arbitration_id=arbitration_id,
                                               data=data, is_extended_id=False))
    writer.stop()
    return path


def test_unknown_ids_only(tmp_path, capsys):
    log = _write_blf(tmp_path / "foreign.blf",
                     ((1.7e9 + k * 1e-3, 0x7A0 + k % 3, bytes(8)) for k in range(500)))
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(log), "--no-plots", "-o", str(tmp_path)])
    assert "0x7A0" in err and "no frame of" in err


def test_non_monotone_timestamps(short_log, tmp_path, capsys):
    frames = [(m.timestamp - (0.5 if k == 1000 else 0.0), m.arbitration_id, bytes(m.data))
              for k, m in enumerate(can.BLFReader(str(short_log)))]
    log = _write_blf(tmp_path / "backwards.blf", frames)
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(log), "--no-plots", "-o", str(tmp_path)])
    assert "frame #1001" in err and "earlier than the frame before it" in err


def test_long_log_streams_in_bounded_memory(tmp_path):
    """50,000 frames (all but 500 of IDs outside the DBC): memory follows the samples, not the frames.

    (50,000 rather than 200,000: the read runs under tracemalloc, about 12x slower; the streaming
    reader's peak does not grow with the frames (measured 0.7 MB at 200,000, 1.0 MB at 50,000), so the
    bound is 4 MB instead of 8: the log read as python-can messages (13 MB at 50,000 frames) fails it.)"""
    matrix = CanMatrix()
    sync = matrix.encode("RIG_CONTROL", {"ARMED": 1, "ROAD_LOAD": 0.0}, 0)

    def frames():
        for k in range(50_000):
            if k % 100 == 0:
                yield 1.7e9 + k * 1e-5, sync.arbitration_id, bytes(sync.data)
            else:
                yield 1.7e9 + k * 1e-5, 0x600, bytes(8)

    log = _write_blf(tmp_path / "long.blf", frames())
    case = load_case(CASE)
    case.inputs = [s for s in case.inputs if s.column.startswith("RIG_CONTROL")]
    case.outputs = []
    tracemalloc.start()
    data = load_case_data(case, log)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(data.columns["time"]) == 500
    assert data.quality.frames_total == 50_000 and data.quality.unknown_frames == 49_500
    # the whole log as python-can messages: 13 MB; streaming: about 1 MB
    assert peak < 4e6, peak


def test_missing_log(tmp_path, capsys):
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(tmp_path / "none.blf"), "--no-plots",
                                   "-o", str(tmp_path)])
    assert "not found" in err
    empty = tmp_path / "empty.blf"
    shutil.copy(Path(__file__), empty)
    err = _one_line_error(capsys, ["validate", CASE, "--data", str(empty), "--no-plots", "-o", str(tmp_path)])
    assert "BLF" in err


def test_bad_log_settings(tmp_path):
    case = load_case(CASE)
    case.log.sync_frame = "NO_SUCH_FRAME"
    log = _write_blf(tmp_path / "x.blf", [(1.7e9, 0x100, bytes(5))])
    with pytest.raises(InputError, match="sync_frame 'NO_SUCH_FRAME'"):
        load_case_data(case, log)


def test_uniform_time_base_without_a_sync_frame(short_log):
    """Without sync_frame: a 1 ms grid from the first frame; a frame at a grid instant counts in it."""
    case = load_case(CASE)
    synced = load_case_data(case, short_log)
    case.log.sync_frame = None
    uniform = load_case_data(case, short_log)
    assert len(uniform.columns["time"]) == 2000
    # the grid instants are the first frame's (FB_MOTOR_CMD) time stamps: the same T_1 samples,
    # but the frames logged later in the cycle (T_2, the sync) land one sample later
    assert np.array_equal(uniform.columns["FB_MOTOR_CMD.T_1"], synced.columns["FB_MOTOR_CMD.T_1"])
    t2 = "DRIVE_MOTOR_CMD.T_2"
    assert np.array_equal(uniform.columns[t2][1:], synced.columns[t2][:-1])
