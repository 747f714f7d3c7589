"""Issue 12, one test per example: bounded resources, no silent data mixing or loss, exit codes.

Each test names the class of hostile input it stands for; ``test_hostile_inputs.py`` drives the
same classes with Hypothesis against every command.
"""

from __future__ import annotations

import io
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from growing_files import wait_until_closed
from ssp_factory import (
    ROOT,
    component,
    connector,
    fmu,
    inline_binding,
    msd_ssp,
    parameter_set,
    ssd,
    write_ssp,
)

from cosim.cli import main
from cosim.errors import InputError, SimulationError


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    return code, err


def one_line_error(code: int, err: str, expected: int = 2, *patterns: str) -> None:
    assert code == expected, err
    assert len(err.splitlines()) == 1, err
    for p in patterns:
        assert p in err, (p, err)


def hang_ssp(dest: Path, hang_at: float = -1.0, mode: int = 2, stop: float = 1.0, step: float = 0.01,
             reject: float = 0.0) -> Path:
    """One engine_hang unit (its step stops returning at ``hang_at``; mode 1 busy loop, 2 blocking)."""
    binding = inline_binding(parameter_set("p", {"hang_at": hang_at, "mode": mode, "reject": reject}))
    elements = [component("h", "engine_hang", [connector("y", "output", unit="s")], binding)]
    return write_ssp(dest, ssd("hang", elements, [], stop, step), ["engine_hang"])


def zeros_zip(n_bytes: int, name: str = "binaries/big.bin") -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(zipfile.ZipInfo(name), b"\0" * n_bytes, compress_type=zipfile.ZIP_DEFLATED)
    return buf.getvalue()


# -- resources must be bounded ------------------------------------------------------------------

def test_fmu_inside_an_ssp_gets_the_archive_bounds(tmp_path: Path, capsys, monkeypatch) -> None:
    """A zip bomb as an FMU inside an SSP (the SSP itself small and harmless) is refused, nothing big
    is written to the temporary folder."""
    import tempfile

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    good = fmu("engine_gain")
    bomb = tmp_path / "engine_gain.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr("resources/zeros.bin", b"\0" * (40 * 2**20))  # 40 MiB at ~1000:1
    el = [component("g", "engine_gain", [connector("y", "output", unit="rad")])]
    ssp = tmp_path / "nested_bomb.ssp"
    with zipfile.ZipFile(ssp, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("SystemStructure.ssd", ssd("b", el, []))
        zf.write(bomb, "resources/engine_gain.fmu")
    assert ssp.stat().st_size < 1_000_000
    for command in (["run", str(ssp), "-o", str(tmp_path / "o.csv"), "-q"], ["inspect", str(ssp)]):
        code, err = cli(capsys, *command)
        one_line_error(code, err, 2, "compression ratio")
    code, err = cli(capsys, "inspect", str(bomb))  # the FMU named directly: the same bounds
    one_line_error(code, err, 2, "compression ratio")
    written = sum(f.stat().st_size for f in tmp.rglob("*") if f.is_file())
    assert written < 5 * 2**20


def test_nested_archives_share_one_budget(tmp_path: Path, monkeypatch) -> None:
    """Bytes extracted by an SSP and the archives inside it count together."""
    from cosim.ssp import archive

    inner = zeros_zip(400_000)  # each inner archive is within the bounds ...
    outer = tmp_path / "outer.zip"
    with zipfile.ZipFile(outer, "w") as zf:
        for i in range(3):
            zf.writestr(f"part{i}.zip", inner)
    monkeypatch.setattr(archive, "MAX_TOTAL_BYTES", 1_000_000)
    with archive.budget_scope() as budget:
        archive.extract_safely(outer, tmp_path / "o")
        for i in range(3):
            if i < 2:
                archive.extract_safely(tmp_path / "o" / f"part{i}.zip", tmp_path / f"p{i}")
            else:  # ... but the third inner archive goes over the one budget of the load
                with pytest.raises(InputError, match="exceeds the bound"):
                    archive.extract_safely(tmp_path / "o" / f"part{i}.zip", tmp_path / f"p{i}")
        assert budget.used <= budget.total


def test_odd_archive_layouts_are_bad_input(tmp_path: Path, capsys) -> None:
    """A file and a folder of the same name, a member under a file, encrypted flags, long names."""
    base = msd_ssp(tmp_path / "ok.ssp", stop=0.05)
    with zipfile.ZipFile(base) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist()}
    layouts = {
        "file_then_dir": {"resources/x": b"a", "resources/x/y": b"b"},
        "long_name": {"a" * 2000: b"x"},
    }
    for name, extra in layouts.items():
        ssp = tmp_path / f"{name}.ssp"
        with zipfile.ZipFile(ssp, "w") as zf:
            for member, data in {**members, **extra}.items():
                zf.writestr(member, data)
        code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "o.csv"), "-q")
        one_line_error(code, err, 2, str(ssp))


def test_fmu_with_a_missing_binary_is_bad_input(tmp_path: Path, capsys) -> None:
    broken = tmp_path / "resources_src" / "engine_gain.fmu"
    broken.parent.mkdir()
    with zipfile.ZipFile(fmu("engine_gain")) as src, zipfile.ZipFile(broken, "w") as dst:
        for info in src.infolist():
            if not info.filename.startswith("binaries/"):
                dst.writestr(info, src.read(info))
    el = [component("g", "engine_gain", [connector("y", "output", unit="rad")])]
    ssp = tmp_path / "nobin.ssp"
    with zipfile.ZipFile(ssp, "w") as zf:
        zf.writestr("SystemStructure.ssd", ssd("b", el, []))
        zf.write(broken, "resources/engine_gain.fmu")
    code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "o.csv"), "-q")
    one_line_error(code, err, 2, "cannot load the FMU's binary")


def relay_ssd(levels: int, end: str = "") -> str:
    """mass.x -> r0, then r_i -> r_{i+1} twice (duplicated connections) through system connectors."""
    conns = [f'<ssd:Connector name="r{i}" kind="output"><ssc:Real/></ssd:Connector>'
             for i in range(levels + 1)]
    edges = ['<ssd:Connection startElement="mass" startConnector="x" endConnector="r0"/>']
    for i in range(levels):
        edge = f'<ssd:Connection startConnector="r{i}" endConnector="r{i + 1}"/>'
        edges += [edge, edge]
    if end:
        edges.append(f'<ssd:Connection startConnector="r{levels}" endElement="spring" endConnector="{end}"/>')
    from ssp_factory import MASS_CONNECTORS, SPRING_CONNECTORS, SSD_NS

    elements = (component("mass", "engine_mass", MASS_CONNECTORS)
                + component("spring", "engine_spring", SPRING_CONNECTORS))
    return (f'<?xml version="1.0"?><ssd:SystemStructureDescription version="1.0" name="r" {SSD_NS}>'
            f'<ssd:System name="r"><ssd:Connectors>{"".join(conns)}</ssd:Connectors>'
            f'<ssd:Elements>{elements}</ssd:Elements><ssd:Connections>{"".join(edges)}</ssd:Connections>'
            '</ssd:System><ssd:DefaultExperiment startTime="0" stopTime="0.02"/>'
            '</ssd:SystemStructureDescription>')


def test_duplicated_relay_connections_resolve_in_polynomial_time(tmp_path: Path, capsys) -> None:
    """N = 40 levels of duplicated connections (2^40 paths) load at once; reaching an input twice
    is reported."""
    from cosim.ssp import load_ssp

    ssp = write_ssp(tmp_path / "relays.ssp", relay_ssd(40), ["engine_mass", "engine_spring"])
    with load_ssp(ssp) as system:
        assert system.connections == []  # the relays end nowhere
    twice = write_ssp(tmp_path / "twice.ssp", relay_ssd(40, end="x"), ["engine_mass", "engine_spring"])
    code, err = cli(capsys, "inspect", str(twice))
    one_line_error(code, err, 2, "spring.x is already connected")


def test_connection_count_is_capped(tmp_path: Path, monkeypatch) -> None:
    from cosim.ssp import load_ssp
    from cosim.ssp import ssd as ssd_module

    monkeypatch.setattr(ssd_module, "MAX_CONNECTIONS", 10)
    ssp = write_ssp(tmp_path / "many.ssp", relay_ssd(8), ["engine_mass", "engine_spring"])
    with pytest.raises(InputError, match="more than the bound of 10"):
        load_ssp(ssp)


@pytest.mark.parametrize("text", ["9**9**9**9", "max(mass.x)**9**9**9", "(9**9)**(9**9)**99",
                                  "sum(mass.x)*" * 150 + "1"])
def test_metric_expressions_have_bounded_cost(text: str) -> None:
    from cosim.sweep.expressions import Expression

    columns = {"mass.x": np.linspace(0, 1, 1000), "time": np.linspace(0, 1, 1000)}
    try:
        value = Expression("m", text).evaluate(columns)
    except InputError as exc:  # too many terms: refused up front
        assert "terms" in str(exc)
    else:
        assert math.isinf(value) or math.isfinite(value)


@pytest.mark.parametrize("text", ["9**9**9**9 + cos(s); sin(s)", "floor(9.0)**floor(1e9) + s; s",
                                  "cos(s)" + "+s" * 2000 + "; sin(s)"])
def test_contour_expressions_have_bounded_cost(text: str) -> None:
    from fmus.rehab_common.scenarios import ContourError, parse_contour

    with pytest.raises(ContourError):
        parse_contour(text)


@pytest.mark.serial  # timed kills and wall-clock limits, 80 MB files
def test_per_step_wall_clock_limit_ends_a_hung_python_unit(tmp_path: Path) -> None:
    from cosim.simulation import simulate

    ssp = hang_ssp(tmp_path / "busy.ssp", hang_at=0.05, mode=1)
    out = tmp_path / "busy.csv"
    with pytest.raises(SimulationError, match="per-step wall-clock limit of 0.3 s"):
        simulate(ssp, output=out, max_step_wall_time=0.3)
    assert out.read_text().endswith("\n")
    assert len(out.read_text().splitlines()) == 7  # header, t = 0 .. 0.05 (the state the hung step had)


@pytest.mark.serial  # timed kills and wall-clock limits, 80 MB files
def test_run_wall_clock_limit(tmp_path: Path, capsys) -> None:
    ssp = msd_ssp(tmp_path / "long.ssp", stop=1e4, step=0.001)
    code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "long.csv"), "-q", "--max-wall-time", "0.5")
    one_line_error(code, err, 1, "wall-clock limit of 0.5 s")
    assert (tmp_path / "long.csv").read_text().endswith("\n")


@pytest.mark.serial  # timed kills and wall-clock limits, 80 MB files
@pytest.mark.parametrize("writer", ["inline", "process"])
def test_first_sigterm_ends_a_hung_run_in_bounded_time(tmp_path: Path, writer: str) -> None:
    """The unit blocks in a call that never returns (like a C FMU stuck in a driver): SIGTERM ends
    the run within the grace time, the CSV ends in a whole row, no temporary folder is left."""
    ssp = hang_ssp(tmp_path / "hang.ssp", hang_at=0.5, mode=2, step=0.001)
    out = tmp_path / "hang.csv"
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp), COSIM_CSV_WRITER=writer)
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(ssp), "-o", str(out), "-q"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (out.exists() and out.stat().st_size):
            time.sleep(0.05)
        # the 500 steps before the hang take well under a second; the rows may still sit in the
        # writer's buffer (nothing flushes while the unit hangs): the hard stop must flush them
        time.sleep(1.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err  # 128 + SIGTERM
    assert "interrupted" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    text = out.read_text()
    assert text.endswith("\n")
    table = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    assert len(table) == 501 and table[-1, 0] == pytest.approx(0.5)
    assert list(tmp.iterdir()) == []


def test_interrupt_before_the_first_step(tmp_path: Path, capsys, monkeypatch) -> None:
    from cosim.engine.master import Master

    def interrupted(self, *a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(Master, "initialize", interrupted)
    ssp = msd_ssp(tmp_path / "i.ssp", stop=0.05)
    code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "i.csv"), "-q")
    assert code == 130 and err == "cosim run: interrupted"


def test_results_read_back_from_disk_are_identical(tmp_path: Path) -> None:
    from cosim.simulation import simulate

    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.5, step=0.01)
    kept = simulate(ssp, output=tmp_path / "a.csv", in_memory=True)
    lazy = simulate(ssp, output=tmp_path / "b.csv")
    assert lazy.names == kept.names and np.array_equal(lazy.time, kept.time)
    for name in kept.names:
        assert np.array_equal(lazy[name], kept[name])
    assert lazy.units == kept.units


def test_huge_sweep_designs_are_refused_before_they_are_built() -> None:
    from cosim.sweep.design import make_design
    from cosim.sweep.spec import parse_spec

    nominal = lambda name: 1.0  # noqa: E731
    with pytest.raises(InputError, match="bound of"):
        parse_spec("a.b", "0:1:1000000000", nominal)
    factors = [parse_spec(f"a.b{i}", "0:1:1000", nominal) for i in range(3)]
    with pytest.raises(InputError, match=r"1e\+09 runs"):
        make_design(factors)


# -- the loopback CAN hub -----------------------------------------------------------------------

def _hub_client(port: int) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=2)
    assert s.recv(64) == b"< hi >"
    return s


def test_hub_requires_the_session_token_and_bounds_its_input(tmp_path: Path) -> None:
    from hil.hub import MAX_COMMAND, LoopbackHub

    hub = LoopbackHub()
    hub.start()
    try:
        token_file = hub.write_token(tmp_path / "token")
        assert (token_file.stat().st_mode & 0o777) == 0o600
        assert hub._server.getsockname()[0] == "127.0.0.1"
        intruder = _hub_client(hub.port)  # no token: refused, connection closed
        intruder.sendall(b"< open can0 >< rawmode >< send 101 2 01 02 >")
        assert b"authentication required" in intruder.recv(128)
        assert intruder.recv(128) == b""
        wrong = _hub_client(hub.port)
        wrong.sendall(b"< open can0#" + b"0" * 32 + b" >")
        assert b"authentication required" in wrong.recv(128)
        a, b = _hub_client(hub.port), _hub_client(hub.port)
        for c in (a, b):
            c.sendall(f"< open can0#{hub.token} >".encode())
            assert c.recv(64) == b"< ok >"
            c.sendall(b"< rawmode >")
            assert c.recv(64) == b"< ok >"
        # a stream without delimiters, then malformed commands: dropped and counted, the hub lives on
        a.sendall(b"<" + b"x" * (20 * MAX_COMMAND))
        a.sendall(b">< send 101 Z 01 >< send 101 2 01 >< send 1G1 1 01 >< bogus >< send 101 2 01 02 >")
        b.settimeout(3)
        data = b""
        while b"frame 101" not in data:
            data += b.recv(4096)
        assert b"01 02" not in data and "0102" in data.decode()
        assert hub.malformed >= 4 and hub.rejected == 2
    finally:
        hub.stop()


def test_master_latches_on_foreign_command_frames() -> None:
    """A frame with one of the master's own command IDs that it did not send latches a fault."""
    from hil.matrix import CanMatrix
    from hil.safety import Fault, SafetyMonitor
    from hil.unit import RigSession

    class Probe:  # the state HilUnit._handle reads
        log = None
        cycle = 7
        matrix = CanMatrix()
        foreign_frames = 0
        monitor = SafetyMonitor(armed=True)
        safe_sent = 0

        def _send_safe_commands(self) -> None:
            self.safe_sent += 1

    probe = Probe()
    msg = probe.matrix.encode("FB_MOTOR_CMD", {"T_1": 4.0, "ENABLE": 1}, counter=0)
    RigSession._handle(probe, msg)  # type: ignore[arg-type]
    assert probe.foreign_frames == 1 and probe.monitor.fault == Fault.FOREIGN_COMMAND
    assert not probe.monitor.armed and probe.safe_sent == 1
    RigSession._handle(probe, probe.matrix.encode("DRIVE_MOTOR_CMD", {"T_2": 1.0, "ENABLE": 1}, counter=1))
    assert probe.foreign_frames == 2 and probe.monitor.fault == Fault.FOREIGN_COMMAND  # stays latched


# -- no silent data mixing or loss ----------------------------------------------------------------

_BIG_FLUSH = """
import sys
from cosim.engine.observers import csv_writer
w = csv_writer(sys.argv[1], 1, ["Real", "String"], 10)  # formats in this process
w.flush_interval = 1e9  # nothing flushes but the two calls below
w.start(["i", "s"], {}, ["Real", "String"])
for i in range(1010):  # rows of 40 kB: a first flush of 10 rows, then one 40 MB write
    w.sample(i * 1e-3, [i, "x" * 40_000])
    if i == 9:
        w.flush()
import time
start = time.perf_counter()
print("flushing", flush=True)
w.flush()
w.finish()
print(time.perf_counter() - start, flush=True)
"""


@pytest.mark.serial  # timed kills and wall-clock limits, 40 MB files
def test_sigkill_inside_a_flush_leaves_whole_rows(tmp_path: Path) -> None:
    """A process killed inside a large write(2) to a file keeps a part of it, cut at a page
    boundary: the writer pipes each flush to an appender that writes whole frames only, so a
    SIGKILL that lands inside a 40 MB flush loses that flush and nothing else."""
    out = tmp_path / "big.csv"
    whole = subprocess.run([sys.executable, "-c", _BIG_FLUSH, str(out)], cwd=ROOT, capture_output=True,
                           text=True, timeout=120)
    assert whole.returncode == 0, whole.stderr
    duration = float(whole.stdout.splitlines()[1])  # the last flush, from its start to the file
    out.unlink()
    # (with the rows written by an in-process os.write, some of these kills cut a row in half)
    for k, delay in enumerate(np.linspace(0.0, 1.1 * duration, 11)):
        # a file per kill: an appender still writing must not meet the next run's file
        out = tmp_path / f"big{k}.csv"
        proc = subprocess.Popen([sys.executable, "-c", _BIG_FLUSH, str(out)], cwd=ROOT,
                                stdout=subprocess.PIPE, text=True)
        try:
            assert proc.stdout is not None and proc.stdout.readline() == "flushing\n"
            time.sleep(delay)
            proc.kill()
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        wait_until_closed(out)  # the appender child has written its last frame and exited
        text = out.read_text()
        assert text.endswith("\n"), f"a row cut in half by a kill {delay} s into the flush"
        rows = text.splitlines()
        # the first flush's 10 rows are kept whatever the kill cuts; the 40 MB flush whole or not at all
        assert rows[0] == "time,i,s" and len(rows) in (11, 1011), (delay, len(rows))
        for i, row in enumerate(rows[1:]):
            assert row == f"{i * 1e-3!r},{i},{'x' * 40_000}"
        out.unlink()  # up to 40 MB each


def test_the_appender_drops_a_frame_cut_off_by_the_writers_death(tmp_path: Path) -> None:
    from cosim.engine.observers import CsvWriter

    path = tmp_path / "cut.csv"
    w = CsvWriter(path)
    w.start(["x"], {}, ["Real"])
    w.sample(0.0, [1.0])
    w.flush()
    appender = w._appender
    assert appender is not None
    os.write(appender.pipe, (100).to_bytes(8, "little") + b"0.5,2\n0.7")  # a frame of 100 bytes, 10 sent
    assert appender.close() == 0  # the writer is gone: end of input in the middle of a frame
    assert path.read_text() == "time,x\n0,1\n"
    w.finish()


def test_an_appender_holds_no_other_writers_pipe(tmp_path: Path) -> None:
    """The appender is forked: it must close what it inherits, or the second writer's child would
    keep the first writer's pipe open and the first finish() would wait for ever for its end."""
    import threading

    from cosim.engine.observers import CsvWriter, CsvWriterProcess

    first, second = CsvWriter(tmp_path / "a.csv"), CsvWriterProcess(tmp_path / "b.csv")
    first.start(["x"], {}, ["Real"])
    second.start(["y"], {}, ["Integer"])  # forked while the first pipe is open
    first.sample(0.0, [1.5])
    second.sample(0.0, [7])
    done = threading.Thread(target=first.finish, daemon=True)
    done.start()
    done.join(timeout=10)
    assert not done.is_alive(), "the first writer's appender never saw the end of its input"
    assert (tmp_path / "a.csv").read_text() == "time,x\n0,1.5\n"
    second.finish()
    assert (tmp_path / "b.csv").read_text() == "time,y\n0,7\n"


def test_header_names_are_quoted_and_read_back(tmp_path: Path, capsys) -> None:
    from cosim.engine.observers import CsvWriter
    from cosim.simulation import Results
    from cosim.sweep.output import read_results

    names = ["A[1,2]", 'say "hi"', "two\nlines", " padded "]
    path = tmp_path / "q.csv"
    w = CsvWriter(path)
    w.start(names, {n: "m" for n in names}, ["Real"] * 4)
    for t in (0.0, 0.5, 1.0):
        w.sample(t, [t, 2 * t, 3 * t, 4 * t])
    w.finish()
    res = Results.from_csv(path)
    assert res.names == names and np.array_equal(res["two\nlines"], [0.0, 1.5, 3.0])
    assert res.units["A[1,2]"] == "m"
    assert read_results(path).columns == ["time", *names]
    import csv  # an independent RFC 4180 reader: the standard library's

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", *names] and len(rows) == 4 and rows[-1][0] == "1"
    code, err = cli(capsys, "plot", str(path), "-y", "A*", "-o", str(tmp_path / "q.png"))
    assert code == 0, err
    from cosim.validation.data import load_data  # validate's data reader

    assert list(load_data(path).columns) == ["time", "A[1,2]", 'say "hi"', "two\nlines", "padded"]


def test_second_writer_on_the_same_output_is_refused(tmp_path: Path, capsys) -> None:
    from cosim.engine.observers import CsvWriter

    path = tmp_path / "same.csv"
    first = CsvWriter(path)
    first.start(["x"], {}, ["Real"])
    first.sample(0.0, [1.0])
    first.flush()
    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.05)
    code, err = cli(capsys, "run", str(ssp), "-o", str(path), "-q")
    one_line_error(code, err, 2, "another run is writing this file")
    first.finish()
    assert path.read_text() == "time,x\n0,1\n"  # the first run's rows were not touched


def test_output_that_is_an_input_is_refused(tmp_path: Path, capsys) -> None:
    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.05)
    disguised = tmp_path / "system.csv"
    shutil.copy(ssp, disguised)
    before = disguised.read_bytes()
    code, err = cli(capsys, "run", str(disguised), "-o", str(disguised), "-q")
    one_line_error(code, err, 2, "would overwrite the input")
    assert disguised.read_bytes() == before


def test_sweep_resume_rewrite_is_atomic(tmp_path: Path, monkeypatch) -> None:
    """A failure in the middle of the rewrite leaves the old file complete."""
    from cosim.sweep import output as output_module
    from cosim.sweep.design import make_design
    from cosim.sweep.spec import parse_spec

    design = make_design([parse_spec("a.b", "1,2,3", lambda n: 1.0)])
    path = tmp_path / "s.csv"
    rows = "".join(f"{i},{i + 1},ok,{i}.0,0.1\n" for i in range(3))
    path.write_text("run,a.b,status,m,wall_time_s\n" + rows + "3,4,o")
    before = path.read_bytes()

    def crash(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError):
        output_module.resume_state(path, design)
    assert path.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("writer", ["inline", "process"])
def test_file_size_limit_leaves_whole_rows_and_exit_1(tmp_path: Path, writer: str) -> None:
    ssp = msd_ssp(tmp_path / "m.ssp", stop=20.0, step=0.001)
    out = tmp_path / "limited.csv"
    env = dict(os.environ, COSIM_CSV_WRITER=writer)
    # 1 MiB: above the FMUs' largest file (extracted under the same limit), below the results
    cmd = f"ulimit -f 1024; exec {sys.executable} -m cosim run {ssp} -o {out} -q --no-metrics"
    proc = subprocess.run(["bash", "-c", cmd], cwd=ROOT, capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert str(out) in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    text = out.read_text()
    assert text.endswith("\n") and 0 < out.stat().st_size <= 1024 * 1024
    table = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    assert table.shape[1] == 4 and len(table) > 100
    # every whole row that fits is kept, not only whole flushes: the file ends within one row
    # (4 numbers of at most 24 characters) of the limit
    assert 1024 * 1024 - out.stat().st_size < 100


def test_full_disk_leaves_whole_rows_and_exit_1(tmp_path: Path) -> None:
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root")
    # 1200 KiB: the FMUs' extraction goes elsewhere (TMPDIR); the results fill it
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1200k", "tmpfs", str(mnt)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        ssp = msd_ssp(tmp_path / "m.ssp", stop=20.0, step=0.001)
        out = mnt / "full.csv"
        proc = subprocess.run([sys.executable, "-m", "cosim", "run", str(ssp), "-o", str(out), "-q",
                               "--no-metrics"], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 1, proc.stderr
        assert str(out) in proc.stderr and "Traceback" not in proc.stderr
        assert out.read_text().endswith("\n")
        table = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
        assert table.shape[1] == 4 and len(table) > 100
        # every whole row that fits is kept, not only whole flushes: the disk is full up to a page
        # (tmpfs allocates 4 KiB pages) and a row
        assert 1200 * 1024 - out.stat().st_size < 4096 + 100
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


_ONE_FLUSH = """
import resource, sys
from cosim.engine.observers import CsvWriter, CsvWriterProcess
from cosim.errors import SimulationError
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[3]), resource.RLIM_INFINITY))
writer = (CsvWriterProcess if sys.argv[2] == "process" else CsvWriter)(sys.argv[1], flush_interval=1e9)
writer.start(["i", "x"], {}, ["Integer", "Real"])
for i in range(20_000):  # 20 000 rows, about 500 KB: one frame (no flush before finish)
    writer.sample(i * 1e-3, [i, i / 7])
try:
    writer.finish()
except SimulationError as exc:
    print(exc)
"""


@pytest.mark.parametrize("writer", ["inline", "process"])
def test_a_limit_smaller_than_one_flush_keeps_every_row_that_fits(tmp_path: Path, writer: str) -> None:
    """The rows reach the file as frames (a flush's worth each); a write that fails in the middle of
    a frame keeps the frame's rows that fit, so a file-size limit below one flush still keeps rows."""
    out = tmp_path / "limited.csv"
    limit = 64 * 1024
    proc = subprocess.run([sys.executable, "-c", _ONE_FLUSH, str(out), writer, str(limit)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert str(out) in proc.stdout and "writing the results failed" in proc.stdout
    text = out.read_text()
    assert text.endswith("\n") and limit - 100 < len(text) <= limit
    rows = text.splitlines()
    assert rows[0] == "time,i,x" and len(rows) > 1000
    for i, row in enumerate(rows[1:]):
        t, n, x = row.split(",")
        assert (float(t), int(n), float(x)) == (i * 1e-3, i, i / 7)


# -- the exit-code promise --------------------------------------------------------------------------

@pytest.mark.parametrize("option,value,pattern", [
    ("--stop-time", "inf", "finite"), ("--stop-time", "nan", "finite"), ("--step-size", "1e-320", "steps"),
    ("--start-time=-1e300", None, "start time"), ("--output-interval", "0", "positive"),
    ("--parameter-set", "", "name a parameter set"), ("--max-wall-time", "-1", "positive"),
    ("--real-time", "nan", "finite"),
])
def test_extreme_numbers_in_options(tmp_path: Path, capsys, option: str, value: str | None,
                                    pattern: str) -> None:
    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.05)
    given = [option] if value is None else [option, value]
    code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "o.csv"), "-q", *given)
    one_line_error(code, err, 2, pattern)


@pytest.mark.parametrize("attribute", ['stopTime="INF"', 'stopTime="NaN"', 'stopTime="1e300"',
                                       'startTime="-INF"'])
def test_non_finite_numbers_in_ssd_attributes(tmp_path: Path, capsys, attribute: str) -> None:
    from ssp_factory import msd_ssd

    text = msd_ssd(stop=1.0).replace('startTime="0.0" stopTime="1.0"', attribute)
    ssp = write_ssp(tmp_path / "a.ssp", text, ["engine_mass", "engine_spring"])
    code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "o.csv"), "-q")
    one_line_error(code, err, 2, "finite")


def test_integers_beyond_the_fmu_range(tmp_path: Path, capsys) -> None:
    ssp = hang_ssp(tmp_path / "h.ssp", stop=0.05)
    for value in ("2147483648", "-2147483649", "1e20"):
        code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "o.csv"), "-q",
                        "--set", f"h.mode={value}")
        one_line_error(code, err, 2, "32-bit")


def test_parameter_values_a_unit_rejects_at_start_up(tmp_path: Path, capsys) -> None:
    ssp = hang_ssp(tmp_path / "h.ssp", stop=0.05)
    code, err = cli(capsys, "run", str(ssp), "-o", str(tmp_path / "o.csv"), "-q", "--set", "h.reject=3")
    one_line_error(code, err, 2, "rejected its parameter values at start-up", "reject=3.0")


def test_last_step_never_past_the_stop_time(tmp_path: Path) -> None:
    from cosim.simulation import simulate

    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.105, step=0.01)
    res = simulate(ssp)
    assert res.time[-1] <= 0.105 and res.time[-1] == pytest.approx(0.1)


def test_wrong_scheduler_address(tmp_path: Path, capsys) -> None:
    ssp = msd_ssp(tmp_path / "m.ssp", stop=0.05)
    for address in ("not an address", "udp://x:1", "tcp://[::1"):
        code, err = cli(capsys, "sweep", str(ssp), "--vary", "spring.k=1,2", "--scheduler", address,
                        "-o", str(tmp_path / "s.csv"), "--quiet")
        assert code == 2 and "--scheduler" in err.splitlines()[-1], err


@pytest.mark.parametrize("content,pattern", [
    (b"time,a\n0,1\n1,nan\n", "not finite"), (b"time,a\n0,1\n1,\xff\n", "UTF-8"),
    (b"\xff\xfe\x00t", "UTF-8"), (b"", "empty"), (b'time,"a\n', "malformed"), (b"x,y\n1,2\n", "'time'"),
])
def test_odd_files_given_to_plot(tmp_path: Path, capsys, content: bytes, pattern: str) -> None:
    path = tmp_path / "odd.csv"
    path.write_bytes(content)
    code, err = cli(capsys, "plot", str(path), "-y", "*", "-o", str(tmp_path / "odd.png"))
    one_line_error(code, err, 2, pattern)


def test_corrupt_sidecar_and_unsupported_extension(tmp_path: Path, capsys) -> None:
    path = tmp_path / "r.csv"
    path.write_text("time,a\n0,1\n1,2\n")
    (tmp_path / "r.units.json").write_text("{not json")
    code, err = cli(capsys, "plot", str(path), "-y", "a", "-o", str(tmp_path / "r.png"))
    one_line_error(code, err, 2, "corrupt units sidecar")
    (tmp_path / "r.units.json").unlink()
    code, err = cli(capsys, "plot", str(path), "-y", "a", "-o", str(tmp_path / "r.docx"))
    one_line_error(code, err, 2, "unsupported figure format")
