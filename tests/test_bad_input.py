"""Malformed and hostile input: exit code 2, one clear message naming file and element, no traceback."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from ssp_factory import (
    MASS_CONNECTORS,
    MSD_CONNECTIONS,
    ROOT,
    SPRING_CONNECTORS,
    component,
    connection,
    connector,
    fmu,
    msd_ssd,
    msd_ssp,
    ssd,
    write_ssp,
)

from cosim.cli import main

UNITS = ["engine_mass", "engine_spring"]


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(["run", *argv, "-q", "-o", str(Path(argv[0]).with_suffix(".csv"))])
    err = capsys.readouterr().err.strip()
    return code, err


def assert_bad(capsys: pytest.CaptureFixture[str], ssp: Path, *patterns: str,
               extra: tuple[str, ...] = ()) -> str:
    code, err = run_cli(capsys, str(ssp), *extra)
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert err.startswith("cosim run: error: ")
    assert "Traceback" not in err
    for p in patterns:
        assert p in err, (p, err)
    return err


def msd_with(tmp: Path, name: str, **kw) -> Path:
    return write_ssp(tmp / f"{name}.ssp", msd_ssd(stop=0.05, **kw), UNITS)


def test_not_a_zip(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "plain.ssp"
    bad.write_text("this is not an archive")
    assert_bad(capsys, bad, "plain.ssp", "not a zip archive")


def test_truncated_zip(tmp_path: Path, capsys) -> None:
    good = msd_ssp(tmp_path / "good.ssp")
    data = good.read_bytes()
    bad = tmp_path / "truncated.ssp"
    bad.write_bytes(data[: len(data) // 2])
    assert_bad(capsys, bad, "truncated.ssp", "truncated or damaged zip")


def test_corrupted_member(tmp_path: Path, capsys) -> None:
    good = tmp_path / "crc.ssp"
    with zipfile.ZipFile(good, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("SystemStructure.ssd", msd_ssd())
    data = bytearray(good.read_bytes())
    index = data.index(b"SystemStructureDescription") + 2
    data[index] ^= 0x20  # flip a bit inside the stored SSD: the CRC no longer matches
    good.write_bytes(bytes(data))
    assert_bad(capsys, good, "crc.ssp", "damaged zip archive")


def test_missing_ssd(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "nossd.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("resources/readme.txt", "no SSD here")
    assert_bad(capsys, bad, "nossd.ssp", "no SystemStructure.ssd")
    folder = tmp_path / "folder"
    folder.mkdir()
    assert_bad(capsys, folder, "folder", "no SystemStructure.ssd")


@pytest.mark.parametrize("member", ["../evil.txt", "resources/../../evil.txt", "/tmp/evil.txt"])
def test_zip_slip_member_refused(tmp_path: Path, capsys, member: str) -> None:
    bad = tmp_path / "slip.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("SystemStructure.ssd", msd_ssd())
        zf.writestr(member, "gotcha")
    assert_bad(capsys, bad, "slip.ssp", repr(member))
    assert not (tmp_path / "evil.txt").exists() and not Path("/tmp/evil.txt").exists()


def test_symlink_member_refused(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "link.ssp"
    with zipfile.ZipFile(bad, "w") as zf:
        zf.writestr("SystemStructure.ssd", msd_ssd())
        info = zipfile.ZipInfo("resources/passwd")
        info.external_attr = (stat.S_IFLNK | 0o777) << 16
        zf.writestr(info, "/etc/passwd")
    assert_bad(capsys, bad, "link.ssp", "symbolic link")


def test_xxe_entity_refused(tmp_path: Path, capsys) -> None:
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET")
    text = msd_ssd().replace('<?xml version="1.0" encoding="UTF-8"?>\n',
                             f'<?xml version="1.0"?>\n<!DOCTYPE x [<!ENTITY xxe SYSTEM "file://{secret}">]>\n')
    text = text.replace('name="msd"', 'name="&xxe;"', 1)
    bad = write_ssp(tmp_path / "xxe.ssp", text, UNITS)
    err = assert_bad(capsys, bad, "xxe.ssp", "SystemStructure.ssd", "DOCTYPE/ENTITY")
    assert "TOP-SECRET" not in err


def test_malformed_xml(tmp_path: Path, capsys) -> None:
    bad = write_ssp(tmp_path / "broken.ssp", msd_ssd()[:-60], UNITS)
    assert_bad(capsys, bad, "broken.ssp", "SystemStructure.ssd", "malformed XML")


def test_not_an_ssd_root(tmp_path: Path, capsys) -> None:
    bad = write_ssp(tmp_path / "root.ssp", "<?xml version='1.0'?><html/>", [])
    assert_bad(capsys, bad, "root.ssp", "<html>", "ssd:SystemStructureDescription")


def test_unknown_component(tmp_path: Path, capsys) -> None:
    bad = msd_with(tmp_path, "unknown_component",
                   connections=MSD_CONNECTIONS[:2] + [connection("sprong.F", "mass.F")])
    assert_bad(capsys, bad, "unknown_component.ssp", "<ssd:Connection>", "startElement 'sprong'")


def test_unknown_connector(tmp_path: Path, capsys) -> None:
    bad = msd_with(tmp_path, "unknown_connector",
                   connections=MSD_CONNECTIONS[:2] + [connection("spring.G", "mass.F")])
    assert_bad(capsys, bad, "unknown_connector.ssp", "<ssd:Connection>", "startConnector 'G'")


def test_unknown_variable(tmp_path: Path, capsys) -> None:
    text = ssd("msd", [component("mass", "engine_mass", MASS_CONNECTORS + [connector("zeta", "input")]),
                       component("spring", "engine_spring", SPRING_CONNECTORS)], MSD_CONNECTIONS)
    bad = write_ssp(tmp_path / "unknown_variable.ssp", text, UNITS)
    assert_bad(capsys, bad, "unknown_variable.ssp", '<ssd:Component name="mass">', "no variable 'zeta'")


def test_output_to_output(tmp_path: Path, capsys) -> None:
    bad = msd_with(tmp_path, "out_out", connections=[connection("mass.x", "spring.F")])
    assert_bad(capsys, bad, "out_out.ssp", "<ssd:Connection>", "spring.F", "output, not an input")


def test_input_to_input(tmp_path: Path, capsys) -> None:
    bad = msd_with(tmp_path, "in_in", connections=[connection("mass.F", "spring.x")])
    assert_bad(capsys, bad, "in_in.ssp", "<ssd:Connection>", "mass.F", "output -> input")


def test_input_connected_twice(tmp_path: Path, capsys) -> None:
    bad = msd_with(tmp_path, "twice", connections=[connection("mass.x", "spring.x"),
                                                    connection("mass.v", "spring.x")])
    assert_bad(capsys, bad, "twice.ssp", "spring.x is already connected")


def test_type_mismatch_connector(tmp_path: Path, capsys) -> None:
    conns = [c.replace('name="F" kind="input"><ssc:Real', 'name="F" kind="input"><ssc:Integer')
             for c in MASS_CONNECTORS]
    text = ssd("msd", [component("mass", "engine_mass", conns),
                       component("spring", "engine_spring", SPRING_CONNECTORS)], MSD_CONNECTIONS)
    bad = write_ssp(tmp_path / "type_connector.ssp", text, UNITS)
    assert_bad(capsys, bad, "type_connector.ssp", '<ssd:Component name="mass">', "declared Integer",
               "FMU variable is Real")


def test_type_mismatch_connection(tmp_path: Path, capsys) -> None:
    gain = [connector("u", "input"), connector("steps", "output", "Integer")]
    text = ssd("t", [component("g", "engine_gain", gain), component("mass", "engine_mass", MASS_CONNECTORS)],
               [connection("g.steps", "mass.F")])
    bad = write_ssp(tmp_path / "type_connection.ssp", text, ["engine_gain", "engine_mass"])
    assert_bad(capsys, bad, "type_connection.ssp", "<ssd:Connection>", "type mismatch", "g.steps is Integer")


def test_missing_fmu(tmp_path: Path, capsys) -> None:
    text = msd_ssd()
    bad = write_ssp(tmp_path / "missing_fmu.ssp", text, ["engine_mass"])
    assert_bad(capsys, bad, "missing_fmu.ssp", '<ssd:Component name="spring">',
               "'resources/engine_spring.fmu' is missing")


def test_component_source_outside_the_ssp(tmp_path: Path, capsys) -> None:
    text = msd_ssd().replace("resources/engine_spring.fmu", "../../engine_spring.fmu")
    bad = write_ssp(tmp_path / "outside.ssp", text, UNITS)
    assert_bad(capsys, bad, "outside.ssp", '<ssd:Component name="spring">', "outside the SSP")


def test_fmu_that_is_not_a_zip(tmp_path: Path, capsys) -> None:
    bad = write_ssp(tmp_path / "bad_fmu.ssp", msd_ssd(), ["engine_mass"],
                    {"resources/engine_spring.fmu": b"garbage"})
    assert_bad(capsys, bad, "bad_fmu.ssp", '<ssd:Component name="spring">', "not an FMU")


@pytest.mark.parametrize("where", ["factor", "step", "ssv"])
def test_unparsable_number(tmp_path: Path, capsys, where: str) -> None:
    if where == "factor":
        conns = MSD_CONNECTIONS[:2] + [connection("spring.F", "mass.F", factor=1.0).replace(
            'factor="1.0"', 'factor="1,5"')]
        bad = msd_with(tmp_path, "nan_factor", connections=conns)
        assert_bad(capsys, bad, "nan_factor.ssp", "<ssc:LinearTransformation>", "factor",
                   "'1,5' is not a number")
    elif where == "step":
        bad = write_ssp(tmp_path / "nan_step.ssp",
                        msd_ssd().replace('baseStepSize="0.01"', 'baseStepSize="fast"'), UNITS)
        assert_bad(capsys, bad, "nan_step.ssp", "<osp:FixedStepAlgorithm>", "'fast' is not a number")
    else:
        ssv = ('<?xml version="1.0"?><ssv:ParameterSet version="1.0" name="p" '
               'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"><ssv:Parameters>'
               '<ssv:Parameter name="k"><ssv:Real value="1.2.3"/></ssv:Parameter>'
               '</ssv:Parameters></ssv:ParameterSet>')
        binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/p.ssv"/>'
                   '</ssd:ParameterBindings>')
        bad = write_ssp(tmp_path / "nan_ssv.ssp", msd_ssd(spring_bindings=binding), UNITS,
                        {"resources/p.ssv": ssv})
        assert_bad(capsys, bad, "resources/p.ssv", '<ssv:Parameter name="k">', "'1.2.3' is not a number")


def test_unit_that_cannot_convert(tmp_path: Path, capsys) -> None:
    ramp = [connector("y", "output", unit="deg")]
    elements = [component("ramp", "engine_ramp", ramp), component("mass", "engine_mass", MASS_CONNECTORS)]
    text = ssd("u", elements, [connection("ramp.y", "mass.F")])
    bad = write_ssp(tmp_path / "units.ssp", text, ["engine_ramp", "engine_mass"])
    assert_bad(capsys, bad, "units.ssp", "<ssd:Connection>", "unit 'deg' does not convert to 'N'")


def test_parameter_for_unknown_variable(tmp_path: Path, capsys) -> None:
    from ssp_factory import inline_binding, parameter_set

    bad = msd_with(tmp_path, "param", spring_bindings=inline_binding(parameter_set("p", {"kk": 1.0})))
    assert_bad(capsys, bad, "param.ssp", "<ssd:ParameterBinding>", "no variable 'kk'")


def test_numbers_that_would_never_end_or_overflow(tmp_path: Path, capsys) -> None:
    """Each of these ran for ever or ended in 'unexpected ...Error, please report'."""
    ssp = msd_ssp(tmp_path / "ok.ssp", stop=0.02, step=0.01)
    assert_bad(capsys, ssp, "2.15e+11 steps of 0.01 s from 0.0 to 2147483648.0 s: more than the bound of "
               "1e+09 steps per run", extra=("--stop-time", "2147483648"))
    assert_bad(capsys, ssp, "from -2147483649.0 to 0.02 s", extra=("--start-time=-2147483649",))
    assert_bad(capsys, ssp, "step size 1e+308 must be a positive number of at most 1e+12 s",
               extra=("--step-size", "1e308"))
    assert_bad(capsys, ssp, "--output-interval 1e+308 s is longer than the run (0.02 s from 0.0 s)",
               extra=("--output-interval", "1e308"))
    for argv, message in [
        (["sweep", str(ssp), "--vary", "spring.k=1,2", "--serial", "--stop-time=-1"],
         "cosim sweep: error: stop time -1.0 must be finite"),  # was: every run failed, exit 1
        (["sweep", str(ssp), "--vary", "spring.k=1,2", "--serial", "--set", "spring.k=" + "9" * 400],
         "cosim sweep: error: --set spring.k=" + "9" * 37 + "...: " + "9" * 37 + "... is not a valid Real"),
        (["sweep", str(ssp), "--vary", "spring.k=1," + "9" * 400, "--serial"],
         "cosim sweep: error: --vary spring.k=" + "9" * 37 + "...: " + "9" * 37 + "... is not a valid Real"),
        (["plan", "--laps", "9" * 400, "--no-png", "-o", str(tmp_path / "p.csv")],
         "cosim plan: error: --laps 999999999999999... (400 digits): at least 1, at most 1e+07"),
    ]:
        code = main([*argv, "-o", str(tmp_path / "s.csv")] if argv[0] == "sweep" else argv)
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.startswith(message) and len(err.splitlines()) == 1, (argv[0], err)
    assert not (tmp_path / "s.csv").exists()


def test_a_wall_clock_limit_below_the_first_look_is_a_clear_failure(tmp_path: Path, capsys) -> None:
    """The limit passes before the run is set up: the watchdog raised its exception in the run's
    set-up, outside its error handling ('unexpected WallClockExceeded'); now it stops the run at a
    step boundary, or interrupts a step, with the run's own message."""
    long, short = msd_ssp(tmp_path / "long.ssp", stop=100.0, step=0.01), msd_ssp(tmp_path / "short.ssp")
    for _ in range(5):
        code, err = run_cli(capsys, str(long), "--max-wall-time", "1e-320")
        assert code == 1 and len(err.splitlines()) == 1, err
        assert err.startswith("cosim run: error: the run exceeded its wall-clock limit of 9.99989e-321"), err
        rows = (tmp_path / "long.csv").read_text().splitlines()
        assert rows[0] == "time,mass.x,mass.v,spring.F" and len(rows) >= 2
        # a few steps end before the watchdog's first look (50 ms) unless the machine stalls: the
        # limit races the run's end, which the exception used to escape from
        code, err = run_cli(capsys, str(short), "--max-wall-time", "1e-320")
        assert (code, err) == (0, "") or (code == 1 and err.startswith(
            "cosim run: error: the run exceeded its wall-clock limit") and len(err.splitlines()) == 1), err


def test_unsupported_element(tmp_path: Path, capsys) -> None:
    text = msd_ssd().replace("<ssd:Connections>", "<ssd:SignalDictionaryReference name='d' dictionary='x'/>"
                             "<ssd:Connections>", 1)
    text = text.replace("<ssd:Elements>",
                        "<ssd:Elements><ssd:SignalDictionaryReference name='d' dictionary='x'/>")
    bad = write_ssp(tmp_path / "unsupported.ssp", text, UNITS)
    assert_bad(capsys, bad, "unsupported.ssp", "<ssd:SignalDictionaryReference", "unsupported")


def test_bad_command_line_values(tmp_path: Path, capsys) -> None:
    ssp = msd_ssp(tmp_path / "ok.ssp", stop=0.05)
    assert_bad(capsys, ssp, "--set", extra=("--set", "springk=3"))
    assert_bad(capsys, ssp, "'abc' is not a valid Real", extra=("--set", "spring.k=abc"))
    assert_bad(capsys, ssp, "no component 'sprong'", extra=("--set", "sprong.k=3"))
    assert_bad(capsys, ssp, "no parameter set 'x'", extra=("--parameter-set", "x"))
    assert_bad(capsys, ssp, "--record 'zzz*' matches no variable", extra=("--record", "zzz*"))
    assert_bad(capsys, ssp, "step size", extra=("--step-size", "0"))


def test_missing_path(capsys) -> None:
    code, err = run_cli(capsys, "/nonexistent/dir/system.ssp")
    assert code == 2 and "/nonexistent/dir/system.ssp: no such file" in err


def test_exit_code_and_no_traceback_from_a_real_process(tmp_path: Path) -> None:
    bad = tmp_path / "plain.ssp"
    bad.write_text("nope")
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "cosim", "run", str(bad), "-o", str(tmp_path / "o.csv")],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"cosim run: error: {bad}: not a zip archive "
                                                "(an SSP is a zip file or a folder)"]
    assert fmu("engine_mass").exists()


def test_size_bounds(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    from cosim.ssp import archive

    ssp = msd_ssp(tmp_path / "big.ssp")
    monkeypatch.setattr(archive, "MAX_MEMBER_BYTES", 10_000)
    assert_bad(capsys, ssp, "big.ssp", "resources/engine_", "is too large")
    monkeypatch.setattr(archive, "MAX_MEMBER_BYTES", 1024**3)
    monkeypatch.setattr(archive, "MAX_MEMBERS", 2)
    assert_bad(capsys, ssp, "big.ssp", "too many members")


def test_zip_bomb_ratio_refused(tmp_path: Path, capsys) -> None:
    bomb = tmp_path / "bomb.ssp"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", msd_ssd())
        zf.writestr("resources/zeros.bin", b"\0" * (50 * 1024**2))
    assert_bad(capsys, bomb, "bomb.ssp", "resources/zeros.bin", "compression ratio")


def test_unwritable_results_path(tmp_path: Path, capsys) -> None:
    ssp = msd_ssp(tmp_path / "ok.ssp", stop=0.05)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(["run", str(ssp), "-q", "-o", str(blocker / "sub" / "r.csv")])
    err = capsys.readouterr().err
    assert code == 2 and "cannot write the results" in err and "Traceback" not in err
