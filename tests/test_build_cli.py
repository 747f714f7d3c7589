"""`cosim build`: names, paths, up-to-date detection, exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest

from cosim.cli import main

HERE = Path(__file__).parent
GAIN = HERE / "units" / "build_gain"
CHAIN = HERE / "systems" / "build_chain.toml"


def test_build_then_nothing_to_do(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["build", "--build-dir", str(tmp_path), str(GAIN), str(CHAIN)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{tmp_path / 'fmus' / 'build_gain.fmu'}: built in ")
    assert lines[1].startswith(f"{tmp_path / 'ssp' / 'build_chain.ssp'}: built in ")
    assert (tmp_path / "fmus" / "build_integrator.fmu").is_file(), "a system builds the FMUs it needs"

    assert main(["build", "--build-dir", str(tmp_path), str(GAIN), str(CHAIN)]) == 0
    assert capsys.readouterr().out.splitlines() == [
        f"{tmp_path / 'fmus' / 'build_gain.fmu'}: up to date",
        f"{tmp_path / 'ssp' / 'build_chain.ssp'}: up to date",
    ]
    assert main(["build", "--build-dir", str(tmp_path), "--force", str(CHAIN)]) == 0
    assert "built in" in capsys.readouterr().out


def test_unknown_name_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["build", "--build-dir", str(tmp_path), "no_such_thing"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cosim build: error: no_such_thing: not a unit (")
    assert "Traceback" not in err


def test_broken_unit_is_exit_2_without_traceback(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    unit = tmp_path / "broken_unit"
    unit.mkdir()
    (unit / "fmu.py").write_text("from fmus.shell import ShellSlave\n")
    assert main(["build", "--build-dir", str(tmp_path / "out"), str(unit)]) == 2
    assert "absolute import of 'fmus.shell'" in capsys.readouterr().err
