"""The newcomer's second hour (issue 27, section 2): each case hit on a fresh clone, one test each.

Output folders that cannot be written, a closed pipe, a stop time that is no whole number of steps,
a zero-length run, the claim blocks' verdicts and the thesis's known results, the help texts,
``--version``, ``--record``, Ctrl-C, output wording, API wording.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from growing_files import wait_for_rows
from ssp_factory import ROOT, msd_ssp

from cosim.cli import main
from cosim.errors import InputError


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err.strip()


def unwritable(tmp_path: Path, kind: str) -> Path:
    """A folder path that cannot be written: below a file, or in a read-only folder (for root, who
    writes through permissions, /sys: mkdir there is refused to root too)."""
    if kind == "file":
        blocker = tmp_path / "taken"
        blocker.write_text("a file, not a folder\n")
        return blocker
    if os.geteuid() == 0:
        return Path("/sys/cosim_cannot_write_here")
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    return folder / "out"


def _never(*args: object, **kwargs: object) -> None:
    raise AssertionError("the command did its work before it checked its output folder")


@pytest.mark.parametrize("kind", ["file", "read-only"])
@pytest.mark.parametrize("command", ["report", "plan", "validate", "sweep plot"])
def test_unwritable_output_is_bad_input_before_any_work(command: str, kind: str, tmp_path: Path, capsys,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    import cosim.simulation
    import cosim.validation.runner
    import fmus.rehab_common.planner

    monkeypatch.setattr(cosim.simulation, "simulate", _never)
    monkeypatch.setattr(cosim.simulation, "open_system", _never)
    monkeypatch.setattr(fmus.rehab_common.planner, "plan", _never)
    monkeypatch.setattr(cosim.validation.runner, "validate", _never)
    target = unwritable(tmp_path, kind)
    argv = {
        "report": ["report", "sbw_circle.ssp", "-o", str(target)],
        "plan": ["plan", "-o", str(target / "table.csv")],
        "validate": ["validate", "carsim_aligning_torque", "-o", str(target)],
        "sweep plot": ["sweep", "plot", str(tmp_path / "sweep.csv"), "--x", "a.b", "--metric", "m",
                       "-o", str(target / "figure.png")],
    }[command]
    code, _, err = cli(capsys, *argv)
    assert code == 2, err
    assert "cannot write" in err and str(target) in err and "unexpected" not in err
    assert len(err.splitlines()) == 1


@pytest.mark.parametrize("reader", ["true", "head -1"])
def test_a_closed_pipe_ends_quietly(tmp_path: Path, reader: str) -> None:
    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.1)
    proc = subprocess.run(["bash", "-o", "pipefail", "-c",
                           f"{sys.executable} -m cosim inspect {ssp} --all | {reader} >/dev/null"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.stderr == ""  # no "unexpected BrokenPipeError", no "Exception ignored"
    assert proc.returncode in (0, 141)  # 141 = 128 + SIGPIPE: what a shell reports for cat or grep


def test_stop_time_that_is_no_whole_number_of_steps_is_refused(tmp_path: Path, capsys) -> None:
    """Chosen, on the command line: an error naming both values (a fixed-step master has no shorter last
    step; the run used to end at 0.9 s without a word)."""
    ssp = msd_ssp(tmp_path / "m.ssp", stop=1.0, step=0.01)
    out = tmp_path / "o.csv"
    code, _, err = cli(capsys, "run", str(ssp), "--step-size", "0.3", "--stop-time", "1", "-o", str(out),
                       "-q")
    assert code == 2 and "0.3" in err and "1.0" in err and "0.9" in err and "1.2" in err, err
    assert not out.exists()
    code, _, err = cli(capsys, "report", str(ssp), "--step-size", "0.3", "--stop-time", "1", "-o",
                       str(tmp_path / "figures"))
    assert code == 2 and "not a whole number of steps" in err, err
    from cosim.simulation import simulate

    # the Python API runs the whole steps up to the stop time (a computed stop time stays usable)
    assert simulate(ssp, stop_time=1.0, step_size=0.3).time[-1] == pytest.approx(0.9)
    assert simulate(ssp, stop_time=1.2, step_size=0.3).time[-1] == pytest.approx(1.2)


def test_stop_time_zero_is_refused_and_keeps_the_results(tmp_path: Path, capsys) -> None:
    ssp = msd_ssp(tmp_path / "m.ssp", stop=1.0, step=0.01)
    out = tmp_path / "o.csv"
    out.write_text("time,x\n0,1\n")
    code, _, err = cli(capsys, "run", str(ssp), "--stop-time", "0", "-o", str(out), "-q")
    assert code == 2 and "stop time" in err and "after the start time" in err, err
    assert out.read_text() == "time,x\n0,1\n"


def test_version(capsys) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    from importlib.metadata import version

    assert capsys.readouterr().out.strip() == f"cosim {version('haptic-cosim')}"


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    from cosim.cli import make_parser

    parser = make_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


@pytest.mark.parametrize("command", sorted(_subcommands()))
def test_every_option_has_help_and_the_help_reads_well(command: str, monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "100")
    parser = _subcommands()[command]
    missing = [a.option_strings for a in parser._actions
               if a.option_strings and a.help is None and a.dest != "help"]
    assert not missing, f"cosim {command}: options without help: {missing}"
    text = parser.format_help()
    assert "%%" not in text and "%(" not in text
    assert max(len(line) for line in text.splitlines()) <= 110, "a line the formatter did not wrap"


def test_record_help_says_what_is_recorded(tmp_path: Path) -> None:
    from cosim.simulation import simulate

    help_text = " ".join(_subcommands()["run"].format_help().split())
    assert "outputs, inputs and parameters" in help_text and "records every output" in help_text
    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.05)
    default = simulate(ssp).names
    everything = simulate(ssp, record=["spring.*"]).names
    assert set(everything) > {n for n in default if n.startswith("spring.")}  # its input and parameters too


def test_ctrl_c_says_how_far_and_where_the_results_are(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "long.ssp", stop=200.0, step=0.001)
    out = tmp_path / "long.csv"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(ssp), "-o", str(out), "-q"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for_rows(out, 200)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    line = err.strip()
    assert line.startswith("cosim run: interrupted (SIGINT) at t=") and " s of 200 s" in line, line
    assert f"the results so far are in {out}" in line and len(line.splitlines()) == 1


def test_mistyped_bundled_system_gets_did_you_mean(capsys) -> None:
    code, _, err = cli(capsys, "run", "sbw_cirlce.ssp")
    assert code == 2 and "did you mean `sbw_circle.ssp`" in err, err


@pytest.mark.parametrize("kwargs,api_words,cli_words", [
    ({"set_values": {"mass.nope": 1.0}}, "set_values/parameter mass.nope", "--set"),
    ({"output_interval": 0.0}, "output_interval 0.0", "--output-interval"),
    ({"record": ["zzz*"]}, "record 'zzz*'", "--record"),
])
def test_api_errors_use_the_api_words(tmp_path: Path, kwargs: dict, api_words: str, cli_words: str) -> None:
    from cosim.simulation import simulate

    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.05)
    with pytest.raises(InputError) as raised:
        simulate(ssp, **kwargs)
    assert str(raised.value).startswith(api_words) and cli_words not in str(raised.value)


def test_cli_errors_keep_the_option_words(tmp_path: Path, capsys) -> None:
    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.05)
    code, _, err = cli(capsys, "run", str(ssp), "-q", "--record", "zzz*")
    assert code == 2 and "--record 'zzz*' matches no variable" in err


def test_verdict_line_ends_a_claim_block() -> None:
    from cosim.metrics import verdict_line

    assert verdict_line(["SBW claims", "  [not judged] x"]) is None
    assert verdict_line(["  [PASS] a", "  [PASS] b"]) == "  verdict: PASS (2 claims)"
    assert verdict_line(["  [PASS] a", "  [FAIL (2 interval(s))] b"]).startswith("  verdict: FAIL (1 of 2")
    known = "  [FAIL (3 interval(s))] psi2 (known: the thesis's own result: q_1 dips)"
    assert verdict_line(["  [PASS] a", known]).startswith("  verdict: as in the thesis (1 of 2")
    assert "1 more the thesis's known result" in verdict_line(["  [FAIL] new", known])


def test_rehab_claims_mark_the_thesis_result_and_say_no_nan() -> None:
    """rehab_2link (the README's headline figure): the first psi2 < 0 interval begins at 2.43 s; the
    run ends in its first lap, so nothing after lap 1 is measured (it said "nan m")."""
    from cosim import metrics
    from cosim.simulation import open_system, simulate

    system, owned = open_system("rehab_2link.ssp")
    try:
        res = simulate(system, stop_time=2.6)
        evaluation = metrics.evaluate(system, res)
    finally:
        if owned:
            system.close()
    lines = evaluation.lines
    text = "\n".join(lines)
    assert "nan" not in text and "issue 14" not in text
    failed = [line for line in lines if line.strip().startswith("[FAIL")]
    assert failed and all("known: the thesis's own result" in line for line in failed), failed
    assert all("known: the thesis's own result" in v for v in evaluation.violations)
    assert lines[0].startswith("rehab claims (thesis ch. 3)")
    assert lines[-1].startswith("  verdict: as in the thesis")


def test_sbw_claims_in_the_rehab_format(tmp_path: Path) -> None:
    from cosim import metrics
    from cosim.simulation import open_system, simulate

    system, owned = open_system("sbw_circle.ssp")
    try:
        evaluation = metrics.evaluate(system, simulate(system, stop_time=1.5))
    finally:
        if owned:
            system.close()
    claims = evaluation.lines[1:-1]
    assert claims and all(line.startswith(("  [PASS] ", "  [FAIL] ", "  [not judged] ")) for line in claims)
    assert evaluation.lines[-1] == f"  verdict: PASS ({sum('[PASS]' in c for c in claims)} claims)"


def test_readme_names_the_thesis_known_result() -> None:
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert "known: the thesis's own result" in readme and "verdict:" in readme


def test_no_internal_ticket_names_in_output_text() -> None:
    """Printed text (f-strings and messages in cosim/) names no ticket: a user has no issue tracker."""
    import re

    offenders = []
    for path in sorted((ROOT / "cosim").rglob("*.py")):
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            code = line.split("#", 1)[0]
            if re.search(r"""["'][^"']*\bissue \d+""", code) and '"""' not in code:
                offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not offenders, "\n".join(offenders)

