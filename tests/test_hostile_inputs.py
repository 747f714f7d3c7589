"""Issue 12, one Hypothesis test per class of hostile input, each run against every command.

For ``run``, ``inspect``, ``plot``, ``report``, ``plan``, ``validate`` and ``sweep`` every example
asserts the exit-code promise: the code is 0, 1 or 2; stderr has no ``Traceback`` (and a failure
is one line); no file outside the example's output folder is created or changed; the temporary
folders of SSP extractions are removed.  Examples are few (CI: derandomized) and in-process.
"""

from __future__ import annotations

import csv
import os
import shutil
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ssp_factory import msd_ssp

from cosim.cli import main
from cosim.sweep.execute import close_systems

COMMANDS = ("run", "inspect", "plot", "report", "plan", "validate", "sweep")
FAST = settings(max_examples=int(os.environ.get("HOSTILE_EXAMPLES", "4")), deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

HOSTILE_NUMBERS = st.sampled_from(
    ["nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e-320", "5e-324", "0", "-0", "-1", "1e999",
     "9" * 400, "0x10", "1_000", " ", "", "abc", "1e20", "2147483648", "-2147483649"])


@pytest.fixture(scope="module")
def assets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("assets")
    ssp = msd_ssp(root / "msd.ssp", stop=0.02, step=0.01)
    results = root / "results.csv"
    results.write_text("time,mass.x,mass.v\n0,1,0\n0.01,0.99,-1\n0.02,0.98,-1\n")
    case_src = Path(__file__).resolve().parent.parent / "cosim" / "cases" / "carsim_aligning_torque.toml"
    case_text = case_src.read_text().replace('data = "../data/', f'data = "{case_src.parent.parent}/data/')
    case = root / "case.toml"
    case.write_text(case_text)
    return {"ssp": ssp, "results": results, "case": case, "case_text": case}


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    found = {}
    for p in folder.rglob("*"):
        if p.is_file():
            st_ = p.stat()
            found[str(p)] = (st_.st_size, st_.st_mtime_ns)
    return found


def check_promise(argv_for: Callable[[Path], list[str]], assets: dict[str, Path], capsys,
                  monkeypatch) -> None:
    """Run one command in a fresh work folder and check the exit-code promise."""
    work = Path(tempfile.mkdtemp(prefix="hostile_"))
    tmp = work / "tmp"
    tmp.mkdir()
    (work / "out").mkdir()
    before_assets = _snapshot(assets["ssp"].parent)
    monkeypatch.chdir(work)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    try:
        argv = argv_for(work)
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: usage errors
            code = exc.code if isinstance(exc.code, int) else 2
        captured = capsys.readouterr()
        err = captured.err
        assert code in (0, 1, 2), (argv, code, err)
        assert "Traceback" not in err and "Traceback" not in captured.out, (argv, err)
        if code != 0:
            errors = [line for line in err.splitlines() if ": error: " in line or "interrupted" in line]
            # a validation that runs and fails is a verdict, not an error: exit 1, said on stdout
            verdict = argv[0] == "validate" and code == 1 and not errors and "verdict: FAIL" in captured.out
            assert verdict or len(errors) == 1, (argv, err)
        # nothing outside the output folders: the work folder holds only out/, results/, build/, tmp/
        for p in work.rglob("*"):
            top = p.relative_to(work).parts[0]
            assert top in ("out", "results", "build", "tmp"), (argv, p)
        close_systems()  # the serial sweep's per-process system cache (closed at exit otherwise)
        leftovers = [p.name for p in tmp.iterdir() if not p.name.startswith("cosim_fmus_")]
        assert not leftovers, (argv, leftovers)
        assert _snapshot(assets["ssp"].parent) == before_assets, argv  # inputs untouched
    finally:
        # also after a failed example: a cached system would hold files of this work folder, which goes
        close_systems()
        monkeypatch.undo()
        shutil.rmtree(work, ignore_errors=True)


def base_argv(command: str, assets: dict[str, Path], work: Path, target: str | None = None) -> list[str]:
    out = work / "out"
    ssp = target or str(assets["ssp"])
    if command == "run":
        return ["run", ssp, "-q", "--no-metrics", "-o", str(out / "r.csv")]
    if command == "inspect":
        return ["inspect", ssp]
    if command == "plot":
        return ["plot", target or str(assets["results"]), "-y", "*", "-o", str(out / "p.png")]
    if command == "report":
        return ["report", ssp, "--stop-time", "0.02", "-o", str(out / "rep")]
    if command == "plan":
        contour = ["--contour", f"file: {target}"] if target else []
        return ["plan", "--ds", "0.01", "--laps", "1", "--no-png", "-o", str(out / "plan.csv"), *contour]
    if command == "validate":
        return ["validate", target or str(assets["case"]), "--no-plots", "-o", str(out / "val")]
    assert command == "sweep"
    return ["sweep", ssp, "--vary", "spring.k=1,2", "--serial", "--quiet", "--no-system-metrics",
            "-o", str(out / "s.csv")]


#: the numeric options each command takes (the class: non-finite or extreme numbers)
NUMBER_OPTIONS = {
    "run": ["--stop-time", "--step-size", "--start-time", "--output-interval", "--max-wall-time",
            "--max-step-wall-time", "--real-time"],
    "inspect": [],
    "plot": [],
    "report": ["--stop-time", "--step-size"],
    "plan": ["--ds", "--laps", "--every", "--x0", "--gamma", "--obstacle"],
    "validate": [],
    "sweep": ["--stop-time", "--step-size", "--samples", "--seed", "--max-wall-time", "--workers"],
}
#: where a command takes numbers that are not options: --set values and case/sweep file fields
CASE_FIELDS = ("input_rate", "sample_interval", "step_size", "input_max", "settle_time", "margin")


@pytest.mark.parametrize("command", COMMANDS)
@FAST
@given(data=st.data())
def test_extreme_numbers(command: str, assets, capsys, monkeypatch, data) -> None:
    value = data.draw(HOSTILE_NUMBERS)

    def argv(work: Path) -> list[str]:
        args = base_argv(command, assets, work)
        options = NUMBER_OPTIONS[command]
        if command == "validate":
            field = data.draw(st.sampled_from(CASE_FIELDS))
            text = assets["case"].read_text()
            lines = [f"{field} = {value}" if line.split("=")[0].strip() == field else line
                     for line in text.splitlines()]
            case = work / "out" / "case.toml"
            case.write_text("\n".join(lines) + "\n")
            return base_argv(command, assets, work, str(case))
        if command in ("run", "report", "sweep") and data.draw(st.booleans()):
            return [*args, "--set", f"spring.k={value}"]
        if not options:
            return args + ([f"--all={value}"] if command == "inspect" else ["--title", value])
        option = data.draw(st.sampled_from(options))
        return [*args, f"{option}={value}"]

    check_promise(argv, assets, capsys, monkeypatch)


#: member names of odd but legal or broken archive layouts
MEMBERS = st.sampled_from([
    "SystemStructure.ssd", "resources/", "resources/engine_mass.fmu", "resources/engine_mass.fmu/x",
    "resources/x", "resources/x/y", "../evil", "/abs", "C:\\win", "a\\b", "a" * 300, "dir/", "dir",
    "resources/../SystemStructure.ssd", "./SystemStructure.ssd", "\u00e9t\u00e9.ssd", "x\0y",
])


def odd_archive(path: Path, members: list[tuple[str, bytes]], assets: dict[str, Path]) -> Path:
    with zipfile.ZipFile(assets["ssp"]) as good:
        originals = {i.filename: good.read(i) for i in good.infolist()}
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members:
            body = originals.get(name, data)
            try:
                zf.writestr(name, body)
            except (ValueError, OSError):
                continue
    return path


@pytest.mark.parametrize("command", COMMANDS)
@FAST
@given(members=st.lists(st.tuples(MEMBERS, st.sampled_from([b"", b"x" * 10, b"PK\x03\x04junk", b"<a/>"])),
                        min_size=0, max_size=6))
def test_odd_archive_layouts(command: str, assets, capsys, monkeypatch, members) -> None:
    def argv(work: Path) -> list[str]:
        suffix = {"plot": ".csv", "validate": ".toml", "plan": ".csv"}.get(command, ".ssp")
        archive = odd_archive(work / "out" / f"odd{suffix}", members, assets)
        return base_argv(command, assets, work, str(archive))

    check_promise(argv, assets, capsys, monkeypatch)


ODD_TEXT = st.one_of(
    st.binary(max_size=200),
    st.text(max_size=200),
    st.sampled_from([
        "time,a\n0,nan\n", "time,a\n0,inf\n1,-inf\n", "\ufefftime,a\n0,1\n", "time,\"a,b\"\n0,1\n",
        "time,\"a\n", "time,a\n0,1,2\n", "time\n", "a,b\n1,2\n", "time,a\n" + "0,1\n" * 3 + "0,",
        "[case]\nkind = 1\n", "kind = \"characteristic\"\ndata = \"/nonexistent.csv\"\n",
        "x = [" * 500, "\x00\x01\x02", "{\"time\": 1}",
    ]).map(str.encode),
    st.sampled_from(["utf-16", "latin-1", "utf-32"]).map(lambda enc: "time,\u00e9\n0,1\n".encode(enc)),
)


@pytest.mark.parametrize("command", COMMANDS)
@FAST
@given(content=ODD_TEXT, sidecar=st.one_of(st.none(), ODD_TEXT))
def test_odd_files(command: str, assets, capsys, monkeypatch, content, sidecar) -> None:
    """Encodings, non-finite data, corrupt sidecars, unsupported extensions, as each command's file."""
    def argv(work: Path) -> list[str]:
        suffix = {"validate": ".toml", "sweep": ".toml", "plot": ".csv", "plan": ".csv"}.get(command, ".ssp")
        path = work / "out" / f"odd{suffix}"
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        if sidecar is not None:
            (work / "out" / "odd.units.json").write_bytes(sidecar if isinstance(sidecar, bytes) else
                                                           sidecar.encode())
        args = base_argv(command, assets, work, str(path))
        if command == "plot":
            args[args.index("-o") + 1] = str(work / "out" / "p.unsupported")
        if command == "report":
            args = ["report", str(assets["ssp"]), "--results", str(path), "-o", str(work / "out" / "rep")]
        return args

    check_promise(argv, assets, capsys, monkeypatch)


EXPRESSIONS = st.one_of(
    st.sampled_from(["9**9**9**9", "max(mass.x)**9**9**9", "(9**9)**(9**9)**99", "mass.x[10**20]",
                     "mass.x[1e308]", "1/0", "0/0", "mass.x % 0", "argmax(mass.x)**argmax(mass.x)**99",
                     "(" * 300 + "1" + ")" * 300, "~mass.x", "mass.x & 1", "__import__('os')",
                     "cos(s)**9**9**9; sin(s)", "floor(1e308)**floor(1e308); s", "s" + "*s" * 500]),
    st.text(alphabet="9*()+s.max[]", min_size=1, max_size=40),
)


@pytest.mark.parametrize("command", COMMANDS)
@FAST
@given(text=EXPRESSIONS)
def test_costly_expressions(command: str, assets, capsys, monkeypatch, text) -> None:
    """Expressions that parse but could cost without bound: --metric, --contour, --set of a String."""
    def argv(work: Path) -> list[str]:
        args = base_argv(command, assets, work)
        if command == "sweep":
            return [*args, "--metric", f"m={text}"]
        if command == "plan":
            return [*args, "--contour", text if ";" in text else f"{text}; sin(s)"]
        if command in ("run", "report"):
            return [*args, "--set", f"spring.k={text}"]
        if command == "validate":
            return [*args, "--set", f"sbw_reference.k={text}"]
        return [*args, f"--title={text}"] if command == "plot" else args

    check_promise(argv, assets, capsys, monkeypatch)


@pytest.mark.parametrize("text", ["mass.x % 0", "mass.x[10**20]", "mass.x"])
def test_a_metric_that_fails_every_run_is_one_error_line(assets, capsys, monkeypatch, tmp_path,
                                                          text) -> None:
    """A metric that parses but cannot give one number in any run: exit 1, every row kept with its
    reason, and one ``cosim sweep: error:`` line that says so (it printed only the summary on stdout;
    found by the random examples of test_costly_expressions)."""
    check_promise(lambda work: [*base_argv("sweep", assets, work), "--metric", f"m={text}"], assets, capsys,
                  monkeypatch)
    (tmp_path / "out").mkdir()
    code = main([*base_argv("sweep", assets, tmp_path), "--metric", f"m={text}"])
    err = capsys.readouterr().err
    assert code == 1
    [line] = [x for x in err.splitlines() if ": error: " in x]
    assert line.startswith("cosim sweep: error: every run failed (2): InputError: metric m: "), line
    with (tmp_path / "out" / "s.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and all(r["status"].startswith("InputError: metric m: ") for r in rows), rows


def test_every_command_leaves_no_temporary_folder(tmp_path: Path, assets) -> None:
    """In a separate process (where the FMU extraction cache ends with the process too)."""
    import subprocess
    import sys

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    out = tmp_path / "out"
    for argv in (["run", str(assets["ssp"]), "-q", "-o", str(out / "r.csv")],
                 ["inspect", str(assets["ssp"])], ["run", str(assets["ssp"]), "--stop-time", "nan"]):
        proc = subprocess.run([sys.executable, "-m", "cosim", *argv], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode in (0, 2) and "Traceback" not in proc.stderr, proc.stderr
        assert list(tmp.iterdir()) == [], argv


def _hang_assets(assets: dict[str, Path]) -> Path:
    """An SSP with the engine_hang unit (it has an Integer parameter, ``mode``), never hanging."""
    from test_hardening import hang_ssp

    path = assets["ssp"].parent / "hang.ssp"
    if not path.exists():
        hang_ssp(path, stop=0.02)
    return path


@pytest.mark.parametrize("command", COMMANDS)
@FAST
@given(value=st.one_of(st.integers(min_value=2**31, max_value=2**80), st.integers(max_value=-(2**31) - 1,
                                                                                min_value=-(2**80)),
                       st.sampled_from(["1e10", "2147483648.0", "1.5", "0x7fffffff", "9" * 50])))
def test_integers_beyond_the_fmu_range(command: str, assets, capsys, monkeypatch, value) -> None:
    ssp = str(_hang_assets(assets))

    def argv(work: Path) -> list[str]:
        if command in ("run", "report", "sweep", "inspect"):
            args = base_argv(command, assets, work, ssp)
            if command == "sweep":
                args[args.index("--vary") + 1] = f"h.mode={value},1"
                return args
            return [*args, "--set", f"h.mode={value}"] if command != "inspect" else args
        if command == "plan":
            return [*base_argv(command, assets, work), f"--laps={value}"]
        if command == "validate":
            return [*base_argv(command, assets, work), "--set", f"sbw_reference.n_max={value}"]
        return [*base_argv(command, assets, work), f"--title={value}"]

    check_promise(argv, assets, capsys, monkeypatch)


def _broken_fmu(path: Path, damage: str, index: int) -> Path:
    from ssp_factory import fmu

    with zipfile.ZipFile(fmu("engine_gain")) as src:
        members = [(i, src.read(i)) for i in src.infolist()]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for k, (info, data) in enumerate(members):
            name = info.filename
            if damage == "no_binary" and name.startswith("binaries/"):
                continue
            if damage == "bad_binary" and name.endswith(".so"):
                data = data[: len(data) // (2 + index % 5)]
            if damage == "no_description" and name == "modelDescription.xml":
                continue
            if damage == "bad_description" and name == "modelDescription.xml":
                data = data[: max(0, len(data) // 2 - index)]
            if damage == "drop_one" and k == index % len(members):
                continue
            dst.writestr(info, data)
    return path


@pytest.mark.parametrize("command", COMMANDS)
@FAST
@given(damage=st.sampled_from(["no_binary", "bad_binary", "no_description", "bad_description", "drop_one"]),
       index=st.integers(min_value=0, max_value=50))
def test_fmus_with_a_missing_or_broken_binary(command: str, assets, capsys, monkeypatch, damage,
                                              index) -> None:
    from ssp_factory import component, connector, ssd

    def argv(work: Path) -> list[str]:
        broken = _broken_fmu(work / "out" / "engine_gain.fmu", damage, index)
        ssp = work / "out" / "broken.ssp"
        with zipfile.ZipFile(ssp, "w") as zf:
            el = [component("g", "engine_gain", [connector("y", "output", unit="rad")])]
            zf.writestr("SystemStructure.ssd", ssd("b", el, [], 0.02, 0.01))
            zf.write(broken, "resources/engine_gain.fmu")
        if command == "inspect" and index % 2:
            return ["inspect", str(broken)]
        if command == "sweep":
            args = base_argv(command, assets, work, str(ssp))
            args[args.index("--vary") + 1] = "g.k=1,2"
            return args
        return base_argv(command, assets, work, str(ssp))

    check_promise(argv, assets, capsys, monkeypatch)


@pytest.mark.parametrize("command", COMMANDS)
@FAST
@given(address=st.one_of(st.sampled_from(["tcp://127.0.0.1:1", "nonsense", "udp://x:1", "tcp://[::1", "",
                                          "tcp://256.0.0.1:8786", "tls://127.0.0.1:1", "inproc://x"]),
                         st.text(max_size=30)))
def test_wrong_scheduler_address(command: str, assets, capsys, monkeypatch, address) -> None:
    def argv(work: Path) -> list[str]:
        monkeypatch.setattr("cosim.sweep.runner.CONNECT_TIMEOUT", 1.0)  # undone after each example
        return [*base_argv(command, assets, work), f"--scheduler={address}"]

    check_promise(argv, assets, capsys, monkeypatch)
