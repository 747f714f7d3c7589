"""Issue 23, section 2: a unit cannot take the master down or load code from elsewhere.

* a ``modelIdentifier`` is a plain file name (a C identifier, FMI 2.0): a path is refused before any
  library is loaded;
* the direct path (an FMU's Python in the master's interpreter) is taken only for FMUs whose bytes
  this checkout's build recorded, not for any FMU with a build stamp in its zip comment; and no
  exception from unit code (``SystemExit`` and other ``BaseException`` subclasses included) ends
  the master: it is a failed run naming the unit;
* ``cosim run --isolate`` runs FMUs in worker processes: an abort, a segfault, ``_exit``, a hang or
  runaway memory is a failed run (exit 1) naming the unit and the signal, with the rows so far kept
  and no temporary folder left; the results are byte-identical to in-process runs; FMUs this
  checkout did not build run isolated by default;
* broken pythonfmu binaries (no ``slavemodule.txt``, a truncated ``libhc_pyinit.so``) are refused,
  not a crash;
* a signal that arrives while the command is still importing ends it like a later one (143).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ssp_factory import ROOT, component, connector, fmu, inline_binding, parameter_set, ssd

from cosim.engine.observers import units_path
from cosim.errors import InputError
from cosim.units.fmu_unit import FmuFile
from cosim.units.provenance import STAMP_PREFIX, choose_direct

SYSTEMS = ("sbw_circle", "sbw_slalom", "rehab_2link", "rehab_3link")


# -- helpers ------------------------------------------------------------------------------------------
def rewrite(src: Path, dest: Path, *, comment: bytes | None = None, edit: dict | None = None,
            drop: str | None = None) -> Path:
    """A copy of the FMU ``src``: members edited (name suffix -> bytes -> bytes) or dropped, comment kept
    unless given."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if drop is not None and info.filename.endswith(drop):
                continue
            data = zin.read(info)
            for suffix, change in (edit or {}).items():
                if info.filename.endswith(suffix):
                    data = change(data)
            zout.writestr(info, data)
        zout.comment = zin.comment if comment is None else comment
    return dest


def crash_ssp(dest: Path, mode: int, fail_at: float = 0.5, fmu_file: Path | None = None) -> Path:
    """One engine_crash unit ``c`` (its step fails at ``fail_at`` as ``mode`` says), 0.01 s steps to 1 s."""
    binding = inline_binding(parameter_set("p", {"fail_at": fail_at, "mode": mode}))
    elements = [component("c", "engine_crash", [connector("y", "output", unit="s")], binding)]
    with zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd("crash", elements, [], 1.0, 0.01))
        zf.write(fmu_file or fmu("engine_crash"), "resources/engine_crash.fmu")
    return dest


def third_party(src: Path, dest: Path) -> Path:
    """The same FMU with another zip comment: the same code, but not bytes this checkout built."""
    return rewrite(src, dest, comment=b"packed by another tool")


def cosim(tmp_path: Path, *argv: str, env: dict | None = None, timeout: float = 300) -> tuple[int, str]:
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    proc = subprocess.run([sys.executable, "-m", "cosim", *argv], cwd=tmp_path, capture_output=True,
                          text=True, timeout=timeout, env=dict(os.environ, TMPDIR=str(tmp), **(env or {})))
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.returncode, proc.stderr.strip()


def rows_until(csv: Path, t_last: float) -> None:
    """The results end in a whole row, at ``t_last`` (the last step before the failure)."""
    text = csv.read_text()
    assert text.endswith("\n")
    table = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    assert table[-1, 0] == pytest.approx(t_last)


# -- modelIdentifier ------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.text(min_size=1, max_size=40))
def test_a_model_identifier_is_a_c_identifier(text: str) -> None:
    from cosim.units.fmu_unit import check_model_identifier

    valid = re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", text) is not None
    if valid:
        assert check_model_identifier(text, Path("x.fmu")) == text
    else:
        with pytest.raises(InputError, match="x.fmu: modelIdentifier"):
            check_model_identifier(text, Path("x.fmu"))


@pytest.mark.parametrize("kind", ["traversal", "absolute", "subfolder"])
def test_a_model_identifier_naming_a_path_is_refused_before_loading(tmp_path: Path, kind: str) -> None:
    """A working library waits at the place the identifier names (as an attacker would leave one):
    on the base commit the master loads it; now the FMU is refused (exit 2) before any dlopen."""
    src = fmu("engine_gain")
    planted = tmp_path / "planted"
    planted.mkdir()
    with zipfile.ZipFile(src) as zf:
        (planted / "evil.so").write_bytes(zf.read("binaries/linux64/engine_gain.so"))
    identifier = {"traversal": "../" * 12 + str(planted / "evil").lstrip("/"),
                  "absolute": str(planted / "evil"), "subfolder": "sub/engine_gain"}[kind]
    bad = rewrite(src, tmp_path / "bad.fmu", comment=b"", edit={
        "modelDescription.xml": lambda b: b.replace(b'modelIdentifier="engine_gain"',
                                                    f'modelIdentifier="{identifier}"'.encode())})
    with pytest.raises(InputError, match=r"bad\.fmu: modelIdentifier .* not a valid C identifier"):
        FmuFile(bad)
    ssp = tmp_path / "bad.ssp"
    with zipfile.ZipFile(ssp, "w") as zf:
        elements = [component("g", "engine_gain", [connector("y", "output")])]
        zf.writestr("SystemStructure.ssd", ssd("g", elements, [], 0.1, 0.01))
        zf.write(bad, "resources/engine_gain.fmu")
    code, err = cosim(tmp_path, "run", str(ssp), "-o", str(tmp_path / "g.csv"), "-q", "--isolate", "none")
    assert code == 2 and len(err.splitlines()) == 1 and "modelIdentifier" in err, err


# -- the direct path and exceptions from unit code ---------------------------------------------------
def test_the_direct_path_needs_the_bytes_this_checkout_built(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    from cosim.export.fmu_build import build_unit

    registry = tmp_path / "registry"
    monkeypatch.setenv("HAPTIC_COSIM_BUILD_REGISTRY", str(registry))
    built = build_unit(ROOT / "tests" / "units" / "engine_gain", tmp_path / "fmus")
    # the same stamp (zip comment) on other content: on the base commit this ran in the master
    forged = rewrite(built, tmp_path / "forged.fmu", edit={"fmu.py": lambda b: b + b"\n# changed\n"})
    assert zipfile.ZipFile(forged).comment.startswith(STAMP_PREFIX)
    assert not choose_direct(FmuFile(forged), "auto")
    assert choose_direct(FmuFile(forged), "python")  # the user may still insist
    assert choose_direct(FmuFile(built), "auto")
    assert len(list(registry.iterdir())) == 1
    # the very bytes, but a registry that never saw them (another checkout's build)
    monkeypatch.setenv("HAPTIC_COSIM_BUILD_REGISTRY", str(tmp_path / "other_registry"))
    assert not choose_direct(FmuFile(built), "auto")


@pytest.mark.parametrize("mode, shown", [(4, "SystemExit: 0"), (5, "UnitGaveUp: the unit gave up")],
                         ids=["SystemExit", "BaseException"])
def test_an_exception_of_any_kind_from_unit_code_is_a_failed_run(tmp_path: Path, mode: int,
                                                                 shown: str) -> None:
    """In the master's own interpreter (the direct path); on the base commit SystemExit(0) ended
    ``cosim run`` with exit 0 and no results."""
    ssp = crash_ssp(tmp_path / "c.ssp", mode)
    out = tmp_path / "c.csv"
    code, err = cosim(tmp_path, "run", str(ssp), "-o", str(out), "-q")
    assert code == 1 and len(err.splitlines()) == 1, err
    assert "unit 'c'" in err and shown in err and "t=0.5" in err
    rows_until(out, 0.5)
    assert list((tmp_path / "tmp").iterdir()) == []


# -- out-of-process units ------------------------------------------------------------------------------
FAILURES = {
    "abort": (1, [], "was killed by SIGABRT (signal 6) during fmi2DoStep(t=0.5"),
    "segfault": (2, [], "was killed by SIGSEGV (signal 11) during fmi2DoStep(t=0.5"),
    "_exit": (3, [], "exited with status 3 during fmi2DoStep(t=0.5"),
    "memory": (6, ["--unit-memory-limit", "1024"], "MemoryError"),
    "hang": (7, ["--max-step-wall-time", "1"], "unit 'c' did not answer, its worker process was killed"),
}


@pytest.mark.parametrize("start", ["fork", "spawn"])
@pytest.mark.parametrize("failure", list(FAILURES))
def test_an_isolated_unit_that_dies_is_a_failed_run_naming_it(tmp_path: Path, failure: str,
                                                                start: str) -> None:
    """Each way a unit can end its process, in a worker forked from the master and in a new one."""
    mode, options, shown = FAILURES[failure]
    ssp = crash_ssp(tmp_path / "c.ssp", mode)
    out = tmp_path / "c.csv"
    code, err = cosim(tmp_path, "run", str(ssp), "--isolate", "-o", str(out), "-q", *options,
                      env={"HAPTIC_COSIM_WORKER_START": start})
    assert code == 1 and len(err.splitlines()) == 1, err
    assert "unit 'c'" in err and shown in err, err
    rows_until(out, 0.5)
    assert list((tmp_path / "tmp").iterdir()) == []  # the worker's and the master's temporary folders
    assert {p.name for p in tmp_path.iterdir()} == {"c.csv", units_path(out).name, "c.ssp", "tmp"}  # no core


def test_an_fmu_this_checkout_did_not_build_runs_isolated_by_default(tmp_path: Path) -> None:
    """On the base commit this segfault ended ``cosim run`` itself (-11), with no message."""
    foreign = third_party(fmu("engine_crash"), tmp_path / "engine_crash.fmu")
    ssp = crash_ssp(tmp_path / "c.ssp", 2, fmu_file=foreign)
    out = tmp_path / "c.csv"
    code, err = cosim(tmp_path, "run", str(ssp), "-o", str(out), "-q")
    assert code == 1 and "unit 'c'" in err and "SIGSEGV" in err, err
    rows_until(out, 0.5)
    assert list((tmp_path / "tmp").iterdir()) == []


@pytest.mark.parametrize("system", SYSTEMS)
def test_isolated_runs_are_byte_identical_to_in_process_runs(tmp_path: Path, system: str) -> None:
    """The master in this process (``simulate``, what ``cosim run`` calls; ``--isolate`` is its
    ``isolate``): every FMU in a worker process, one of them, none."""
    from cosim.export.systems import resolve_system
    from cosim.simulation import simulate

    ssp = resolve_system(f"{system}.ssp")
    csv = {}
    for how, isolate in (("in", "none"), ("all", "all"),
                         ("one", "driver" if system.startswith("sbw") else "patient")):
        out = tmp_path / f"{how}.csv"
        simulate(ssp, stop_time=0.2, output=out, isolate=isolate)
        csv[how] = out.read_bytes()
    assert csv["in"].count(b"\n") > 100
    assert csv["all"] == csv["in"] and csv["one"] == csv["in"]


def test_which_instances_are_isolated(tmp_path: Path) -> None:
    """``auto`` (the default) isolates what this checkout did not build: none of a bundled system's,
    the third-party copy of a unit in a hand-made SSP; a replaced instance never."""
    from cosim.export.systems import resolve_system
    from cosim.ssp import load_ssp
    from cosim.units.isolation_choice import isolated_instances

    with load_ssp(resolve_system("sbw_circle.ssp")) as system:
        assert isolated_instances(system, None) == set() == isolated_instances(system, "none")
        assert isolated_instances(system, "all") == {"driver", "sbw_reference", "mrac", "sbw_plant"}
        assert isolated_instances(system, "all", replaced=["sbw_plant"]) == {"driver", "sbw_reference",
                                                                             "mrac"}
        assert isolated_instances(system, "mrac, driver") == {"mrac", "driver"}
        with pytest.raises(InputError, match="no FMU here"):
            isolated_instances(system, "sbw_plant", replaced=["sbw_plant"])
    foreign = crash_ssp(tmp_path / "f.ssp", 0, fmu_file=third_party(fmu("engine_crash"), tmp_path / "x.fmu"))
    ours = crash_ssp(tmp_path / "o.ssp", 0)
    with load_ssp(foreign) as system:
        assert isolated_instances(system, "auto") == {"c"}
    with load_ssp(ours) as system:
        assert isolated_instances(system, "auto") == set()


def test_isolate_names_unknown_instances(tmp_path: Path) -> None:
    code, err = cosim(tmp_path, "run", "sbw_circle.ssp", "--isolate", "mrca", "--stop-time", "0.01", "-q")
    assert code == 2 and "no component 'mrca'" in err and "did you mean" in err.lower(), err


# -- broken pythonfmu binaries --------------------------------------------------------------------------
@pytest.mark.parametrize("damage, shown", [("no_slavemodule", "slavemodule.txt"),
                                           ("truncated_pyinit", "libhc_pyinit.so: truncated")])
def test_a_broken_pythonfmu_binary_is_refused_not_a_crash(tmp_path: Path, damage: str, shown: str) -> None:
    """Loaded through its binary in this very process: on the base commit SIGSEGV / SIGBUS."""
    src = fmu("engine_gain")
    if damage == "no_slavemodule":
        bad = rewrite(src, tmp_path / "bad.fmu", drop="slavemodule.txt")
    else:
        bad = rewrite(src, tmp_path / "bad.fmu", edit={"libhc_pyinit.so": lambda b: b[:6000]})
    script = ("import sys\nfrom cosim.units.fmu_unit import FmuFile, FmuUnit\n"
              "from cosim.errors import InputError\n"
              "try:\n    FmuUnit('g', FmuFile(sys.argv[1])).setup(0.0, 1.0)\n"
              "except InputError as exc:\n    print(exc)\n    sys.exit(2)\n")
    proc = subprocess.run([sys.executable, "-c", script, str(bad)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert shown in proc.stdout and "bad.fmu" in proc.stdout


# -- the pipe -----------------------------------------------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=False), st.integers(-2**31, 2**31 - 1), st.booleans(),
                          st.text(max_size=20)), max_size=30))
def test_values_cross_the_pipe_bit_for_bit(values: list) -> None:
    from cosim.units.worker_channel import Channel

    a, b = socket.socketpair()
    try:
        Channel(a).send(["ok", values])
        back = Channel(b).receive()[1]
    finally:
        a.close()
        b.close()
    assert [type(v) for v in back] == [type(v) for v in values]
    for x, y in zip(values, back, strict=True):
        if isinstance(x, float):
            assert struct.pack("<d", x) == struct.pack("<d", y)  # -0.0 and inf too
        else:
            assert x == y
    a, b = socket.socketpair()
    try:
        Channel(a).send([float("nan")])
        assert math.isnan(Channel(b).receive()[0])
    finally:
        a.close()
        b.close()


def test_a_frame_longer_than_the_bound_is_refused_unread() -> None:
    from cosim.units.worker_channel import MAX_FRAME, Channel, ChannelError

    a, b = socket.socketpair()
    try:
        a.sendall(struct.pack(">I", MAX_FRAME + 1))
        with pytest.raises(ChannelError, match="longer than the bound"):
            Channel(b).receive()
    finally:
        a.close()
        b.close()


# -- signals while the command starts ---------------------------------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT])
def test_a_signal_during_the_imports_ends_the_command_like_a_later_one(tmp_path: Path, sig: int) -> None:
    """The signal arrives right after the package's first line ran, before ``cosim.cli`` is imported
    (on the base commit its default action ended the process: -15, -1, -3).  The child starts with the
    signal's default action, as from a terminal: a suite started under ``nohup`` passes SIGHUP on
    ignored, and an ignored signal is rightly ignored (the run then ends 0)."""
    script = (f"import os, signal, sys\nsignal.signal({int(sig)}, signal.SIG_DFL)\n"
              f"sys.argv = ['cosim', 'run', 'sbw_circle.ssp', '-q']\nimport cosim\n"
              f"os.kill(os.getpid(), {int(sig)})\nfrom cosim.cli import main\nsys.exit(main())\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert proc.returncode == 143, (proc.returncode, proc.stderr)
    assert proc.stderr.strip() == f"cosim: interrupted ({signal.Signals(sig).name})"
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_the_worker_leaves_with_its_master(tmp_path: Path, start: str) -> None:
    """A master killed with SIGKILL (no clean-up at all) takes its hung workers with it."""
    ssp = crash_ssp(tmp_path / "c.ssp", 7, fail_at=0.1)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(ssp), "--isolate", "-o",
                             str(tmp_path / "c.csv"), "-q"], cwd=tmp_path,
                            env=dict(os.environ, TMPDIR=str(tmp), HAPTIC_COSIM_WORKER_START=start),
                            stderr=subprocess.PIPE)
    try:
        workers: list[int] = []
        for _ in range(600):
            workers = _children(proc.pid)
            if workers:
                break
            time.sleep(0.1)
        assert workers
        time.sleep(2.0)  # the unit hangs from t = 0.1 s on
        workers = _children(proc.pid)  # the worker, and the results' appender
        proc.kill()
        proc.wait(timeout=30)
        for _ in range(100):
            if not any(_alive(pid) for pid in workers):
                break
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers)
    finally:
        if proc.poll() is None:
            proc.kill()
        shutil.rmtree(tmp, ignore_errors=True)


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid == pid and b"cosim" in cmdline:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
