"""Issue 23, sections 1 and 3: no silent wrong data, bounds on every reader.

One test per case of the issue (Hypothesis where a class has many members, few examples: CI
time); each fails on the commit before the fix.  Exit codes in {0, 1, 2}, one line, no traceback.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ssp_factory import ROOT, SSV_NS, msd_ssp

from cosim.cli import main
from cosim.errors import InputError, SimulationError

SERIAL = ("--serial", "--quiet")  # a sweep in this process, no progress bar
EXAMPLES = int(os.environ.get("HOSTILE_EXAMPLES", "4"))
FEW = settings(max_examples=EXAMPLES, deadline=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def one_line(capsys: pytest.CaptureFixture[str], argv: list[str], code: int = 2, *patterns: str) -> str:
    got = main(argv)
    err = capsys.readouterr().err.strip()
    assert got == code, err
    assert "Traceback" not in err and "please report" not in err, err
    # one error line (a sweep announces itself on the line before: "sweep: 2 run(s) of ...")
    err = "\n".join(line for line in err.splitlines() if not line.startswith("sweep: "))
    assert len(err.splitlines()) == 1, err
    for p in patterns:
        assert p in err, (p, err)
    return err


#: address space of a command run by :func:`cosim`: a runaway read (``/dev/zero``) ends in a
#: MemoryError there instead of taking the machine's memory
MEMORY_LIMIT = 4 * 1024**3


def _limit_memory() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def cosim(*argv: str, timeout: float = 120, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """``cosim ARGV`` in a fresh process, its memory bounded (a hang is a timeout, a runaway read a
    MemoryError: a failed test, not a stuck suite or machine)."""
    return subprocess.run([sys.executable, "-m", "cosim", *argv], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd or ROOT, env=dict(os.environ, COSIM_DEBUG=""),
                          preexec_fn=_limit_memory)


def ssv(path: Path, values: list[tuple[str, str, str | None]], vtype: str = "Real") -> Path:
    rows = "".join(f'<ssv:Parameter name="{n}"><ssv:{vtype} value="{v}"'
                   + (f' unit="{u}"' if u else "") + "/></ssv:Parameter>" for n, v, u in values)
    path.write_text(f'<?xml version="1.0" encoding="UTF-8"?><ssv:ParameterSet version="1.0" name="p" '
                    f"{SSV_NS}><ssv:Parameters>{rows}</ssv:Parameters></ssv:ParameterSet>", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def msd(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return msd_ssp(tmp_path_factory.mktemp("msd") / "msd.ssp", stop=0.05, step=0.01)


# -- 1. one unit conversion path ----------------------------------------------------------------------
def test_an_ssv_unit_is_converted_by_parameters_like_an_ssd_binding(msd, tmp_path, capsys):
    """spring.k = 2 N/mm through --parameters is 2000 N/m, the same bytes as --set spring.k=2000."""
    file = ssv(tmp_path / "k.ssv", [("spring.k", "2", "N/mm")])
    converted, direct = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["run", str(msd), "--parameters", str(file), "-o", str(converted), "-q", "--no-metrics"]) == 0
    assert main(["run", str(msd), "--set", "spring.k=2000", "-o", str(direct), "-q", "--no-metrics"]) == 0
    capsys.readouterr()
    assert converted.read_bytes() == direct.read_bytes()


@pytest.mark.parametrize("unit, why", [("furlong", "is not defined"), ("m", "different dimensions")])
def test_an_unknown_or_wrong_unit_in_parameters_is_refused(msd, tmp_path, capsys, unit, why):
    file = ssv(tmp_path / "k.ssv", [("spring.k", "20", unit)])
    one_line(capsys, ["run", str(msd), "--parameters", str(file), "-o", str(tmp_path / "r.csv"), "-q"], 2,
             str(file), "spring.k", repr(unit), "'N/m'", why)


def test_validate_parameters_take_the_same_conversion(tmp_path, capsys):
    from cosim.engine.component import Variable
    from cosim.identification.parameter_file import parameters_for_instance
    from cosim.validation.runner import _converted

    file = ssv(tmp_path / "rp.ssv", [("sbw_reference.Rp", "8", "mm"), ("sbw_reference.Mrack", "29.4", None)])

    class Unit:
        variables = {"Rp": Variable("Rp", 1, unit="m"), "Mrack": Variable("Mrack", 2, unit="kg")}

    values = _converted(parameters_for_instance(file, "sbw_reference"), Unit())
    assert values == {"Rp": 8e-3, "Mrack": 29.4}
    bad = ssv(tmp_path / "bad.ssv", [("sbw_reference.Rp", "8", "furlong")])
    one_line(capsys, ["validate", "carsim_aligning_torque", "--parameters", str(bad), "--no-plots", "-o",
                      str(tmp_path / "v")], 2, str(bad), "sbw_reference.Rp", "'furlong'", "'m'")


# -- 1. two sweeps on one -o, resume under a damaged file -----------------------------------------------
def test_a_sweep_takes_the_output_lock(msd, tmp_path, capsys):
    from cosim.engine.results_csv import lock_in_place

    out = tmp_path / "s.csv"
    held = lock_in_place(out)  # another sweep (or run) writing this file
    try:
        one_line(capsys, ["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)], 2,
                 "locked")
    finally:
        os.close(held)
    assert main(["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)]) == 0
    assert len(out.read_text().splitlines()) == 3


def _sweep_file(tmp_path: Path) -> tuple[Path, object]:
    from cosim.sweep.design import make_design
    from cosim.sweep.spec import parse_spec

    design = make_design([parse_spec("a.b", "1,2,3", lambda n: 1.0)])
    path = tmp_path / "s.csv"
    return path, design


DAMAGE = {
    "swapped metrics": ("run,a.b,status,m2,m1,wall_time_s\n", "0,1,ok,1.0,2.0,0.1\n"),
    "renamed metric": ("run,a.b,status,m1,mX,wall_time_s\n", "0,1,ok,1.0,2.0,0.1\n"),
    "missing metric": ("run,a.b,status,m1,wall_time_s\n", "0,1,ok,1.0,0.1\n"),
    "duplicate run": ("run,a.b,status,m1,m2,wall_time_s\n", "0,1,ok,1.0,2.0,0.1\n0,1,ok,5.0,6.0,0.1\n"),
    "metric not a number": ("run,a.b,status,m1,m2,wall_time_s\n", "0,1,ok,lots,2.0,0.1\n"),
    "run not an integer": ("run,a.b,status,m1,m2,wall_time_s\n", "0x1,1,ok,1.0,2.0,0.1\n"),
    "short row": ("run,a.b,status,m1,m2,wall_time_s\n", "0,1,ok,1.0\n1,2,ok,1.0,2.0,0.1\n"),
    "no status": ("run,a.b,status,m1,m2,wall_time_s\n", "0,1,,1.0,2.0,0.1\n"),
    "wall time": ("run,a.b,status,m1,m2,wall_time_s\n", "0,1,ok,1.0,2.0,-3\n"),
}


@FEW
@given(kind=st.sampled_from(sorted(DAMAGE)))
def test_resume_refuses_a_damaged_results_file_naming_the_line(tmp_path, kind):
    from cosim.sweep.output import resume_state

    path, design = _sweep_file(tmp_path)
    header, rows = DAMAGE[kind]
    path.write_text(header + rows)
    before = path.read_bytes()
    expected = ["run", "a.b", "status", "m1", "m2", "wall_time_s"]  # what the provenance records
    with pytest.raises(InputError, match=r"line \d+"):
        resume_state(path, design, check=lambda resuming: expected)
    assert path.read_bytes() == before


def test_resume_keeps_a_sound_file(tmp_path):
    from cosim.sweep.output import resume_state

    path, design = _sweep_file(tmp_path)
    path.write_text("run,a.b,status,m1,m2,wall_time_s\n0,1,ok,1.0,nan,0.1\n"
                    "1,2,SimulationError: x,,,0.2\n2,3,o")
    done, header = resume_state(path, design, check=lambda resuming: header_of(path))
    assert done == {0, 1} and header == ["run", "a.b", "status", "m1", "m2", "wall_time_s"]


def header_of(path: Path) -> list[str]:
    return path.read_text().splitlines()[0].split(",")


def test_a_sweep_records_its_header_in_the_provenance(msd, tmp_path, capsys):
    import json

    out = tmp_path / "s.csv"
    assert main(["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)]) == 0
    info = json.loads(out.with_name("s.csv.sweep.json").read_text())
    assert info["columns"] == header_of(out)
    # the metric columns swapped by hand: the resume is refused on line 1, the file untouched
    lines = out.read_text().splitlines()
    names = lines[0].split(",")
    i, j = 3, len(names) - 2
    names[i], names[j] = names[j], names[i]
    damaged = "\n".join([",".join(names), *lines[1:]]) + "\n"
    out.write_text(damaged)
    one_line(capsys, ["sweep", str(msd), "--vary", "spring.k=1,2,3", *SERIAL, "-o", str(out)], 2)
    one_line(capsys, ["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)], 2,
             "line 1")
    assert out.read_text() == damaged


def test_stale_temporary_files_of_a_killed_resume_are_removed(msd, tmp_path, capsys):
    out = tmp_path / "s.csv"
    assert main(["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)]) == 0
    stale = tmp_path / ".s.csv.999999.tmp"  # a resume SIGKILLed in its rewrite leaves one
    stale.write_bytes(b"x" * 1000)
    assert main(["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)]) == 0
    assert not stale.exists()


def test_a_full_disk_cuts_the_sweep_file_back_to_whole_rows(msd, tmp_path, monkeypatch):
    from cosim.sweep import output as output_module
    from cosim.sweep.output import Outcome, ResultsWriter

    path = tmp_path / "s.csv"
    writer = ResultsWriter(path, ["a.b"])
    writer.write(Outcome(0, {"a.b": 1.0}, "ok", {"m": 1.0}, 0.1))
    whole = path.read_bytes()
    real_write = os.write

    def half_then_enospc(fd, data):
        real_write(fd, bytes(data[: len(data) // 2]))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(output_module.os, "write", half_then_enospc)
    with pytest.raises(SimulationError, match="No space left on device"):
        writer.write(Outcome(1, {"a.b": 2.0}, "ok", {"m": 2.0}, 0.1))
    monkeypatch.setattr(output_module.os, "write", real_write)
    writer.close()
    assert path.read_bytes() == whole


# -- 1. replayed CAN frames ---------------------------------------------------------------------------
CASE = "rig_sbw_plant"
TRUE = {"I1": 1.45e-2, "B1": 0.152, "Tsc1": 0.14, "I2": 0.2, "B2": 0.78, "K2": 1.2, "Tsc2": 0.35}


@pytest.fixture(scope="module")
def bench_log(tmp_path_factory) -> Path:
    from hil.bench import bench_run

    path = tmp_path_factory.mktemp("logs") / "clean.blf"
    bench_run(CASE, path, duration=3.0, seed=3)
    return path


def _write_blf(path: Path, messages) -> Path:
    writer = can.BLFWriter(str(path))
    for msg in messages:
        writer.on_message_received(msg)
    writer.stop()
    return path


def _replayed(log: Path, dest: Path, lag: int = 2048, first: int = 2500, last: int = 2600) -> Path:
    """Old SW_STATE frames (valid CRCs) re-sent ``lag`` cycles later, each just before the genuine
    frame of its cycle: a lag of a whole number of counter cycles (16) gives them the same counter."""
    from hil.matrix import CanMatrix

    matrix = CanMatrix()
    frames = list(can.BLFReader(str(log)))
    state = [i for i, m in enumerate(frames) if (f := matrix.decode(m)) is not None and f.name == "SW_STATE"]
    out = []
    replay = {state[k]: frames[state[k - lag]] for k in range(first, min(last, len(state)))}
    for i, msg in enumerate(frames):
        if i in replay:
            old = replay[i]
            out.append(can.Message(timestamp=msg.timestamp, arbitration_id=old.arbitration_id,
                                   data=bytes(old.data), is_extended_id=old.is_extended_id))
        out.append(msg)
    return _write_blf(dest, out)


def test_a_replayed_window_of_can_frames_is_excluded_and_the_verdict_says_so(bench_log, tmp_path, capsys):
    from cosim.validation.case import load_case
    from cosim.validation.data import load_case_data

    log = _replayed(bench_log, tmp_path / "replayed.blf")
    data = load_case_data(load_case(CASE), log)
    sw = data.quality.messages["SW_STATE"]
    assert sw.replayed == 100 and data.quality.replayed_rows == 100
    flagged = set(np.nonzero(data.excluded)[0].tolist())
    assert set(range(2501, 2601)) <= flagged  # the answer to sync s lands in sample s
    argv = ["validate", CASE, "--data", str(log), "--no-plots", "-o", str(tmp_path / "v")]
    for name, value in TRUE.items():
        argv += ["--set", f"sbw_plant.{name}={value}"]
    assert main(argv) == 0  # the true plant passes: the replayed samples are not compared
    out = capsys.readouterr().out
    assert "100 of them with replayed frames" in out.splitlines()[-1]


# -- 1. one number grammar ----------------------------------------------------------------------------
LENIENT = ["1_0", "٣", "0_0_2", "１", "1e1_0", " 1 0", "0x10", "infinity", "inf", "1.5.2", "", "+-1"]


@FEW
@given(text=st.sampled_from(LENIENT))
def test_an_ssv_number_follows_xml_schema(msd, tmp_path, capsys, text):
    file = ssv(tmp_path / "k.ssv", [("spring.k", text, None)])
    one_line(capsys, ["run", str(msd), "--parameters", str(file), "-o", str(tmp_path / "r.csv"), "-q"], 2,
             "spring.k", "not a number")


@FEW
@given(text=st.sampled_from(["1_0", "٣", "０", "1__0"]))
def test_an_ssv_integer_follows_xml_schema(tmp_path, text):
    from cosim.ssp.ssv import read_ssv_file

    file = ssv(tmp_path / "n.ssv", [("x.n", text, None)], vtype="Integer")
    with pytest.raises(InputError, match="not an integer"):
        read_ssv_file(file)


@FEW
@given(text=st.sampled_from(["1_0", "٣", "0_0_2", "1e1_0"]))
def test_command_line_numbers_follow_one_grammar(msd, tmp_path, capsys, text):
    with pytest.raises(SystemExit) as usage:  # a usage error: argparse's one line, exit 2
        main(["run", str(msd), "--stop-time", text, "-o", str(tmp_path / "r.csv"), "-q"])
    assert usage.value.code == 2 and "invalid number value" in capsys.readouterr().err
    one_line(capsys, ["run", str(msd), "--set", f"spring.k={text}", "-o", str(tmp_path / "r.csv"), "-q"], 2,
             "spring.k")


def test_number_text_agrees_with_python_on_plain_numbers():
    from cosim.number_text import real, xsd_double

    for text in ("0", "-1.5E3", ".5", "5.", "+2e-3", "1e308", "-0"):
        assert real(text) == float(text) == xsd_double(text)
    assert xsd_double("INF") == math.inf and math.isnan(xsd_double("NaN")) and real("-inf") == -math.inf


def _case(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


CHARACTERISTIC = (ROOT / "cosim" / "cases" / "carsim_aligning_torque.toml").read_text(encoding="utf-8")


@pytest.mark.parametrize("limit, value", [("max_abs", "-1"), ("rmse", "-0.5"), ("nrmse", "-1e-9"),
                                          ("r2", "1.5")])
def test_a_limit_that_cannot_be_met_is_refused(tmp_path, capsys, limit, value):
    import re

    text = re.sub(r"\[outputs\.limits\][^\[]*", f"[outputs.limits]\n{limit} = {value}\n\n", CHARACTERISTIC,
                  count=1)
    text = text.replace('data = "../data/', f'data = "{ROOT}/cosim/data/')
    case = _case(tmp_path, text)
    one_line(capsys, ["validate", str(case), "--no-plots", "-o", str(tmp_path / "v")], 2, limit)


def test_an_mdf_nan_is_refused_like_a_csv_nan(bench_log, tmp_path, capsys):
    from asammdf import MDF, Signal
    from log_files import blf_to_mdf

    clean = blf_to_mdf(bench_log, tmp_path / "clean.mf4")
    mdf = MDF(str(clean))
    signals = []
    for g in range(len(mdf.groups)):
        name = mdf.groups[g].channel_group.acq_name
        for ch in mdf.groups[g].channels[1:]:
            sig = mdf.get(ch.name, group=g)
            samples = np.array(sig.samples, dtype=float)
            if name == "SW_STATE" and ch.name == "ENCODER_COUNTS":
                samples[1234] = np.nan
            signals.append((name, Signal(samples, sig.timestamps, name=ch.name)))
    mdf.close()
    out = MDF(version="4.10")
    for name in dict.fromkeys(n for n, _ in signals):
        out.append([s for n, s in signals if n == name], acq_name=name, comment=name)
    bad = tmp_path / "nan.mf4"
    out.save(str(bad), overwrite=True)
    out.close()
    one_line(capsys, ["validate", CASE, "--data", str(bad), "--no-plots", "-o", str(tmp_path / "v")], 2,
             "SW_STATE", "ENCODER_COUNTS", "sample 1234", "not finite")


# -- 1. infinite physical parameters ------------------------------------------------------------------
def _real_parameters() -> list[tuple[str, str, bool]]:
    import importlib

    found = []
    for folder in sorted((ROOT / "fmus").iterdir()):
        if not (folder / "fmu.py").is_file():
            continue
        module = importlib.import_module(f"fmus.{folder.name}.fmu")
        cls = getattr(module, folder.name)
        for var in cls.VARIABLES:
            if var.causality == "parameter" and var.type == "Real":
                found.append((folder.name, var.name, getattr(var, "infinite", False)))
    return found


REAL_PARAMETERS = _real_parameters()


@FEW
@given(case=st.sampled_from([p for p in REAL_PARAMETERS if not p[2]]),
       value=st.sampled_from([math.inf, -math.inf, math.nan]))
def test_every_unit_refuses_a_non_finite_physical_parameter_naming_it(case, value):
    import importlib

    unit, name, _ = case
    slave = getattr(importlib.import_module(f"fmus.{unit}.fmu"), unit)(instance_name="u")
    current = slave._values[name]
    slave._values[name] = [value] * len(current) if isinstance(current, list) else value
    with pytest.raises(ValueError, match=rf"parameter {name}(\[1\])? = .*must be a finite number"):
        slave._ensure_model()


def test_inf_stays_a_value_where_it_means_no_limit():
    import importlib

    unlimited = [p for p in REAL_PARAMETERS if p[2]]
    assert ("sbw_plant", "T_1_max", True) in unlimited and ("mrac", "T_1_limit", True) in unlimited
    for unit, name, _ in unlimited:
        slave = getattr(importlib.import_module(f"fmus.{unit}.fmu"), unit)(instance_name="u")
        slave._values[name] = math.inf
        slave._ensure_model()


@pytest.mark.parametrize("how", ["--set inf", "--set 1e400", "ssv INF", "sweep --set"])
def test_an_infinite_inertia_is_refused_on_every_way_in(tmp_path, capsys, how):
    out = str(tmp_path / "r.csv")
    base = ["sbw_circle.ssp", "--stop-time", "0.002", "-q", "--no-metrics"]
    if how == "--set inf":
        argv = ["run", *base, "--set", "sbw_plant.I1=inf", "-o", out]
    elif how == "--set 1e400":
        argv = ["run", *base, "--set", "sbw_plant.I1=1e400", "-o", out]
    elif how == "ssv INF":
        values = ssv(tmp_path / "i.ssv", [("sbw_plant.I1", "INF", "kg.m2")])
        argv = ["run", *base, "--parameters", str(values), "-o", out]
    else:
        argv = ["sweep", "sbw_circle.ssp", "--stop-time", "0.002", "--vary", "sbw_plant.B1=0.1,0.2",
                "--set", "sbw_plant.I1=inf", *SERIAL, "-o", out]
    code = main(argv)
    err = capsys.readouterr()
    text = err.err + err.out
    assert "Traceback" not in text
    assert "I1" in text and "finite" in text, text
    assert code in (1, 2)


def test_empty_output_is_refused(msd, tmp_path, capsys):
    one_line(capsys, ["run", str(msd), "-o", "", "-q"], 2, "-o ''")
    one_line(capsys, ["validate", "carsim_aligning_torque", "--no-plots", "-o", ""], 2, "-o")


# -- 3. bounded log resampling, bounded MDF reads -----------------------------------------------------
def test_a_stray_time_stamp_cannot_stretch_the_grid(bench_log, tmp_path):
    """Without sync_frame the grid runs from the first frame to the last: a frame 1e6 s after the
    rest, or sample_time = 1e-12, is refused before the grid grows (in a process of its own, its
    memory bounded: before the bound the grid took gigabytes)."""
    frames = list(can.BLFReader(str(bench_log)))[:400]
    last = frames[-1]
    stray = can.Message(timestamp=last.timestamp + 1e6, arbitration_id=last.arbitration_id,
                        data=bytes(last.data), is_extended_id=last.is_extended_id)
    log = _write_blf(tmp_path / "stray.blf", [*frames, stray])
    text = (ROOT / "cosim" / "cases" / f"{CASE}.toml").read_text(encoding="utf-8")
    uniform = text.replace('sync_frame = "RIG_CONTROL"', "")
    case = _case(tmp_path, uniform)
    proc = cosim("validate", str(case), "--data", str(log), "--no-plots", "-o", str(tmp_path / "v"))
    assert proc.returncode == 2, proc.stderr
    assert "frame #401" in proc.stderr and "more than 5000000 samples" in proc.stderr, proc.stderr
    tiny = _case(tmp_path, uniform.replace("sample_time = 1e-3", "sample_time = 1e-12"), "tiny.toml")
    short = _write_blf(tmp_path / "short.blf", frames)
    proc = cosim("validate", str(tiny), "--data", str(short), "--no-plots", "-o", str(tmp_path / "v"),
                 timeout=120)
    assert proc.returncode == 2 and "sample_time = 1e-12" in proc.stderr, proc.stderr


def test_mdf_sample_counts_are_bounded_before_reading(bench_log, tmp_path, monkeypatch):
    from log_files import blf_to_mdf

    from cosim.validation import mdf_log
    from cosim.validation.case import load_case
    from cosim.validation.data import load_case_data

    mf4 = blf_to_mdf(bench_log, tmp_path / "x.mf4")
    monkeypatch.setattr(mdf_log, "MAX_SAMPLES", 5000)
    with pytest.raises(InputError, match="more than 5000"):
        load_case_data(load_case(CASE), mf4)


@pytest.mark.parametrize("content", [b"", b"MDF     4.10    ", b"MDF     4.10    " + bytes(100),
                                     os.urandom(300)])
def test_a_broken_mdf_is_one_line_without_asammdf_tracebacks(tmp_path, content):
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(content)
    proc = cosim("validate", CASE, "--data", str(bad), "--no-plots", "-o", str(tmp_path / "v"))
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "Exception ignored" not in proc.stderr


# -- 3. special files ----------------------------------------------------------------------------------
def _special(tmp_path: Path, kind: str, suffix: str) -> Path:
    path = tmp_path / f"special{suffix}"
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    else:
        path.symlink_to({"zero": "/dev/zero", "urandom": "/dev/urandom", "null": "/dev/null"}[kind])
    return path


KINDS = ["fifo", "zero", "urandom", "folder"]


@FEW
@given(kind=st.sampled_from(KINDS), suffix=st.sampled_from([".csv", ".blf", ".asc", ".mf4"]))
def test_data_that_is_not_a_regular_file_is_refused(tmp_path_factory, kind, suffix):
    tmp = tmp_path_factory.mktemp("special")
    proc = cosim("validate", CASE, "--data", str(_special(tmp, kind, suffix)), "--no-plots", "-o",
                 str(tmp / "v"), timeout=60)
    assert proc.returncode == 2 and "regular file" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@FEW
@given(kind=st.sampled_from(KINDS), key=st.sampled_from(["dbc", "fmu", "ssp", "data"]))
def test_case_paths_that_are_not_regular_files_are_refused(tmp_path_factory, bench_log, kind, key):
    tmp = tmp_path_factory.mktemp("special")
    target = _special(tmp, kind, {"dbc": ".dbc", "fmu": ".fmu", "ssp": ".ssp", "data": ".csv"}[key])
    text = (ROOT / "cosim" / "cases" / f"{CASE}.toml").read_text(encoding="utf-8")
    if key == "dbc":
        text = text.replace('[log]', f'[log]\ndbc = "{target}"', 1)
    elif key in ("fmu", "ssp"):
        instance = '\ninstance = "sbw_plant"' if key == "ssp" else ""
        if kind == "folder" and key == "ssp":
            return  # an unpacked SSP is a folder: the system reader says what is missing in it
        text = text.replace('[unit]\nunit = "sbw_plant"', f'[unit]\n{key} = "{target}"{instance}', 1)
    else:  # the case's own data (no bench run to make it)
        lines = text.splitlines()
        start = next(i for i, line in enumerate(lines) if line.startswith("[rig_run]"))
        end = next(i for i, line in enumerate(lines) if line.startswith("[log]"))
        text = "\n".join(lines[:start] + lines[end:]) + "\n"
        text = text.replace('data = "rig_sbw_plant.blf"', f'data = "{target}"')
    case = _case(tmp, text)
    argv = ["validate", str(case), "--no-plots", "-o", str(tmp / "v")]
    if key != "data":
        argv += ["--data", str(bench_log)]
    proc = cosim(*argv, timeout=90)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "regular file" in proc.stderr or "not valid TOML" in proc.stderr or "folder" in proc.stderr, \
        proc.stderr


@pytest.mark.parametrize("kind", ["fifo", "zero", "null", "folder"])
def test_run_output_that_is_not_a_regular_file_is_refused(msd, tmp_path, kind):
    proc = cosim("run", str(msd), "-o", str(_special(tmp_path, kind, ".csv")), "-q", timeout=60)
    assert proc.returncode == 2 and "regular file" in proc.stderr, proc.stderr


@pytest.mark.parametrize("target", ["file", "/dev/null", "/proc/self"])
def test_validate_and_identify_output_folders_are_checked(tmp_path, capsys, target):
    path = tmp_path / "file" if target == "file" else Path(target)
    if target == "file":
        path.write_text("x")
    one_line(capsys, ["validate", "carsim_aligning_torque", "--no-plots", "-o", str(path)], 2, "-o")
    one_line(capsys, ["identify", CASE, "--no-validate", "-o", str(path)], 2, "-o")


@pytest.mark.parametrize("target", ["file", "/dev/null"])
def test_build_dir_must_be_a_folder(tmp_path, capsys, target):
    path = tmp_path / "file" if target == "file" else Path(target)
    if target == "file":
        path.write_text("x")
    one_line(capsys, ["build", "--standalone", "--build-dir", str(path), "sbw_circle"], 2, "--build-dir")


@pytest.mark.parametrize("text", ["x" * 6000, "a/" * 2100 + "r.csv", "x\0y.csv"])
def test_odd_path_spellings_are_bad_input(tmp_path, capsys, text):
    from cosim.file_paths import input_file, output_file

    with pytest.raises(InputError):
        output_file(text, "-o")
    with pytest.raises(InputError):
        input_file(text, "--data")
    if "\0" not in text:  # a command line cannot carry a NUL byte
        one_line(capsys, ["run", "sbw_circle.ssp", "-o", str(tmp_path / text)[:7000], "-q"], 2, "-o")


@FEW
@given(command=st.sampled_from([("run", ".ssp"), ("validate", ".toml"), ("identify", ".toml"),
                                ("inspect", ".fmu"), ("sweep", ".ssp")]))
def test_a_6000_character_path_is_bad_input_for_every_command(capsys, command):
    name, suffix = command
    extra = ["--vary", "a.b=1,2", "--serial"] if name == "sweep" else []
    one_line(capsys, [name, "x" * 6000 + suffix, *extra], 2, "too long")


@pytest.mark.parametrize("opening", ["[", "{x="])
def test_deeply_nested_toml_and_json_are_bad_input(msd, tmp_path, capsys, opening):
    closing = "]" if opening == "[" else "}"
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + opening * 100_000 + "1" + closing * 100_000 + "\n")
    one_line(capsys, ["validate", str(deep), "--no-plots", "-o", str(tmp_path / "v")], 2, "nested")
    sweep = tmp_path / "deep_sweep.toml"
    sweep.write_text(f'system = "{msd}"\n[vary]\n"spring.k" = [1, 2]\n[set]\nx = ' + opening * 5000 + "1"
                     + closing * 5000 + "\n")
    code = main(["sweep", str(sweep), *SERIAL, "-o", str(tmp_path / "s.csv")])
    assert code == 2 and "Traceback" not in capsys.readouterr().err


def test_a_deeply_nested_provenance_is_bad_input(msd, tmp_path, capsys):
    out = tmp_path / "s.csv"
    assert main(["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)]) == 0
    out.with_name("s.csv.sweep.json").write_text("[" * 100_000 + "]" * 100_000)
    one_line(capsys, ["sweep", str(msd), "--vary", "spring.k=1,2", *SERIAL, "-o", str(out)], 2,
             "settings file")


@pytest.mark.parametrize("scale", ["1e308", "-1e308", "0"])
def test_a_dbc_scale_that_overflows_is_bad_input(bench_log, tmp_path, capsys, scale):
    dbc = (ROOT / "hil" / "sbw_rig.dbc").read_text(encoding="cp1252")
    import re

    changed = re.sub(r"(SG_ ENCODER_COUNTS [^(]*\()[^,]+,", rf"\g<1>{scale},", dbc, count=1)
    assert changed != dbc
    path = tmp_path / "big.dbc"
    path.write_text(changed, encoding="cp1252")
    text = (ROOT / "cosim" / "cases" / f"{CASE}.toml").read_text(encoding="utf-8")
    case = _case(tmp_path, text.replace("[log]", f'[log]\ndbc = "{path}"', 1))
    one_line(capsys, ["validate", str(case), "--data", str(bench_log), "--no-plots", "-o",
                      str(tmp_path / "v")], 2, "ENCODER_COUNTS", "scale")


# -- 3. identify's values --------------------------------------------------------------------------------
IDENTIFY = (ROOT / "cosim" / "cases" / f"{CASE}.toml").read_text(encoding="utf-8")
BAD_IDENTIFY = {
    "starts": ('method = "output_error"', 'method = "output_error"\nstarts = 1000000000'),
    "starts float": ('method = "output_error"', 'method = "output_error"\nstarts = 1.5'),
    "starts text": ('method = "output_error"', 'method = "output_error"\nstarts = "many"'),
    "seed": ('method = "output_error"', 'method = "output_error"\nseed = -1'),
    "seed text": ('method = "output_error"', 'method = "output_error"\nseed = "x"'),
    "huge bounds": ('min = 1e-3\nmax = 0.1', 'min = -1e308\nmax = 1e308'),
    "start outside": ('min = 1e-3\nmax = 0.1', 'min = 1e-3\nmax = 0.1\nstart = 5.0'),
    "cutoff nan": ('coulomb = "Tsc1"', 'coulomb = "Tsc1"\ncutoff_hz = nan'),
    "cutoff negative": ('coulomb = "Tsc1"', 'coulomb = "Tsc1"\ncutoff_hz = -4.0'),
    "output name": ('name = "I1"', 'name = "theta_1"'),
    "nan gain": ('torque = { T_1 = 1.0,', 'torque = { T_1 = nan,'),
    "numeric name": ('inertia = "I1"', 'inertia = 3'),
}


@FEW
@given(kind=st.sampled_from(sorted(BAD_IDENTIFY)))
def test_bad_identify_values_are_one_line(tmp_path_factory, bench_log, kind):
    from cosim.identification.settings import read_settings
    from cosim.validation.case import load_case

    tmp = tmp_path_factory.mktemp("identify")
    old, new = BAD_IDENTIFY[kind]
    assert old in IDENTIFY
    case = load_case(_case(tmp, IDENTIFY.replace(old, new, 1)))
    with pytest.raises(InputError, match=r"\[identify\]"):
        read_settings(case)


def test_a_log_without_a_valid_sample_is_bad_input_for_identify(bench_log, tmp_path, capsys):
    """Every frame fails its E2E check: nothing to identify from (exit 2, one line)."""
    frames = []
    for msg in can.BLFReader(str(bench_log)):
        data = bytearray(msg.data)
        if len(data) == 8 and msg.arbitration_id != 0x100:
            data[0] ^= 0xFF  # the CRC byte of the E2E header
        frames.append(can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                  data=bytes(data), is_extended_id=msg.is_extended_id))
    log = _write_blf(tmp_path / "bad_crc.blf", frames)
    code = main(["identify", CASE, "--data", str(log), "--no-validate", "-o", str(tmp_path / "i")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "please report" not in err, err


# -- 3. the CAN hub ----------------------------------------------------------------------------------------
def test_idle_connections_do_not_keep_the_token_holder_out(monkeypatch):
    import socket
    import time

    from hil import hub as hub_module

    monkeypatch.setattr(hub_module, "AUTH_TIMEOUT", 0.5)
    hub = hub_module.LoopbackHub()
    hub.start()
    idle = []
    try:
        for _ in range(hub_module.MAX_CLIENTS + 4):  # more idle connections than client slots
            s = socket.create_connection(("127.0.0.1", hub.port), timeout=2)
            idle.append(s)
        holder = socket.create_connection(("127.0.0.1", hub.port), timeout=2)
        assert holder.recv(64) == b"< hi >"
        holder.sendall(f"< open can0#{hub.token} >".encode())
        assert holder.recv(64) == b"< ok >"
        time.sleep(1.5)  # past the deadline: the idle ones are closed
        for s in idle[-4:]:
            s.settimeout(2)
            data = b""
            while True:
                chunk = s.recv(256)
                if not chunk:
                    break
                data += chunk
            assert b"ok" not in data
        assert not hub._pending and len(hub._clients) == 1
    finally:
        for s in idle:
            s.close()
        hub.stop()


# -- 3. leftovers --------------------------------------------------------------------------------------------
def test_a_local_cluster_sweep_leaves_no_dask_scratch_space(msd, tmp_path):
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = dict(os.environ, TMPDIR=str(scratch))
    proc = subprocess.run([sys.executable, "-m", "cosim", "sweep", str(msd), "--vary", "spring.k=1,2",
                           "--workers", "1", "--quiet", "-o", str(tmp_path / "s.csv")], capture_output=True,
                          text=True, timeout=300, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr
    assert not list(scratch.iterdir()), list(scratch.iterdir())
