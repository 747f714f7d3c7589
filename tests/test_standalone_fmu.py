"""Standalone FMUs (``cosim build --standalone``) run where no Python is installed.

Every unit is built standalone once per test run (one folder the xdist workers share,
tests/shared_builds.py).  The C host (tests/c_host/fmi2_host.c)
then runs each FMU inside a private mount namespace (``unshare -m``, root as in CI) in which
the build's Python, its virtual environment, the repository and every system Python are
hidden (tmpfs over their folders, /dev/null over their executables and libpython files),
with ``env -i PATH=/usr/bin:/bin``; its outputs must equal fmpy's (this Python process, whose
interpreter the FMU then uses) to 1e-12.  The four SBW units also run together in one host
process, sharing the interpreter the first of them starts; the whole ``sbw_circle`` system
runs in Ecos (``ecospy``'s C++ ``ecos`` command, an independent SSP host) from standalone FMUs
with every Python hidden, writing the same CSV as Ecos with the tool-coupling FMUs; and an
fmu-manipulation-toolbox container FMU of the four runs in the C host like in fmpy.
"""

from __future__ import annotations

import glob
import io
import shlex
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from c_host_runner import HostRun, compile_host, extracted, held_inputs, host_argv, parse_rows, run_fmpy
from shared_builds import run_folder
from system_packages import ecos_executable

from cosim.export.fmu_build import build_unit, discover_units, read_stamp
from cosim.export.libpython_link import patchelf_tool
from cosim.export.standalone_runtime import (
    build_paths,
    build_runtime,
    cache_entry,
    read_cached,
    store_cached,
)
from cosim.export.system_fmu import declared_starts
from cosim.export.systems import build_system, list_systems

ROOT = Path(__file__).resolve().parents[1]
SBW_UNITS = ["driver", "sbw_reference", "mrac", "sbw_plant"]
MAX_FMU_BYTES = 25 * 1024 * 1024
STEPS = 20

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="standalone FMUs are linux64")


@pytest.fixture(scope="session")
def standalone_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every unit's standalone FMU, built once per test run (the first worker builds, the other waits
    for its lock and finds them up to date); read only: a test writes into its own tmp_path."""
    out = run_folder(tmp_path_factory, "standalone_fmus")
    return {unit: build_unit(path, out, standalone=True) for unit, path in sorted(discover_units().items())}


@pytest.fixture(scope="module")
def unzip_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One extraction of every FMU, shared by the C host and fmpy (its files are only read)."""
    return tmp_path_factory.mktemp("standalone_unzipped")


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return compile_host(tmp_path_factory.mktemp("c_host") / "fmi2_host")


def _hidden_paths() -> tuple[list[str], list[str]]:
    """(folders to cover with a tmpfs, files to cover with /dev/null): every Python here."""
    folders = {sys.prefix, sys.base_prefix, sys.exec_prefix, str(Path(sys.executable).resolve().parent),
               str(ROOT)}
    for pattern in ("/usr/lib/python*", "/usr/local/lib/python*", "/usr/share/python*", "/opt/python*",
                    "/root/.pyenv", "/usr/local/pyenv", "/opt/conda", "/root/.local/lib/python*"):
        folders.update(p for p in glob.glob(pattern) if Path(p).is_dir())
    files: set[str] = set()
    for pattern in ("/usr/bin/python*", "/usr/local/bin/python*", "/bin/python*",
                    "/usr/lib/*/libpython*", "/usr/lib/libpython*", "/usr/local/lib/libpython*"):
        files.update(p for p in glob.glob(pattern) if Path(p).is_file() and not Path(p).is_symlink())
    # a folder inside another hidden one disappears with it
    kept = sorted(f for f in folders if Path(f).is_dir() and f != "/" and f != "/tmp")
    kept = [f for f in kept if not any(f != g and f.startswith(g.rstrip("/") + "/") for g in kept)]
    files_kept = sorted(f for f in files if not any(f.startswith(g + "/") for g in kept))
    return kept, files_kept


def _run_without_python(argv: list[str]) -> subprocess.CompletedProcess[str]:
    """``argv`` with every Python hidden, in a private mount namespace and an empty environment."""
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.fail("unshare -m is not permitted here (it needs root or CAP_SYS_ADMIN, as CI runs): "
                    f"cannot hide the Python installations ({probe.stderr.strip()})")
    folders, files = _hidden_paths()
    lines = ["set -e", "mount --make-rprivate /"]
    lines += [f"mount -t tmpfs -o size=1m hc_hidden {shlex.quote(f)}" for f in folders]
    lines += [f"mount --bind /dev/null {shlex.quote(f)}" for f in files]
    # the hiding is checked, not assumed: no interpreter, no standard library, no numpy left
    lines += [f"if [ -e {shlex.quote(str(Path(f) / 'bin'))} ] || [ -e {shlex.quote(str(Path(f) / 'lib'))} ]; "
              "then echo 'still visible: " + f + "' >&2; exit 97; fi" for f in folders]
    lines += ["if python3 -c pass 2>/dev/null; then echo 'a python3 still runs' >&2; exit 97; fi"]
    lines.append("exec env -i PATH=/usr/bin:/bin " + " ".join(shlex.quote(a) for a in argv))
    return subprocess.run(["unshare", "-m", "sh", "-c", "\n".join(lines)], capture_output=True, text=True,
                          timeout=300)


def test_standalone_fmus_are_small_and_carry_no_build_path(standalone_fmus: dict[str, Path],
                                                           tmp_path: Path) -> None:
    forbidden = [p.encode() for p in build_paths()]
    assert forbidden, "no build paths to look for"
    seen: set[tuple[int, int]] = set()  # (CRC-32, size): the runtime is the same in every FMU
    for unit, fmu in standalone_fmus.items():
        assert read_stamp(fmu)["standalone"] is True
        assert fmu.stat().st_size <= MAX_FMU_BYTES, f"{unit}: {fmu.stat().st_size / 1e6:.1f} MB"
        with zipfile.ZipFile(fmu) as zf:
            names = zf.namelist()
            for required in ("binaries/linux64/libpython3.11.so.1.0", "binaries/linux64/libhc_pyinit.so",
                             "resources/python/lib/python311.zip"):
                assert required in names, f"{unit}: {required} missing"
            assert any(n.endswith("numpy/__init__.pyc") for n in names), f"{unit}: no numpy"
            stray = [n for n in names if "/tests/" in n or n.endswith(".pyi")]
            assert not stray, f"{unit}: tests/stubs bundled: {stray[:3]}"
            for info in zf.infolist():
                name = info.filename
                if (info.CRC, info.file_size) in seen:
                    continue
                seen.add((info.CRC, info.file_size))
                data = zf.read(info)  # the standard-library zip inside is stored: its bytes are plain
                hits = [p.decode() for p in forbidden if p in data]
                assert not hits, f"{unit}: {name} contains the build path(s) {hits}"
                if data[:4] == b"\x7fELF":
                    _check_runpath(data, tmp_path, f"{unit}: {name}")


def test_runtime_cache_gives_back_the_runtime_built(standalone_fmus: dict[str, Path],
                                                    standalone_runtime_cache_env: Path,
                                                    tmp_path: Path) -> None:
    """The runtime archive kept for other processes ($HAPTIC_COSIM_RUNTIME_CACHE) reads back as the
    members this process holds and its archive byte for byte, so an FMU built from it is the same file.
    (This process may have built its runtime before the variable was set, or read it from the cache.)"""
    runtime_cache = standalone_runtime_cache_env  # tests/conftest.py
    built = build_runtime()
    entry = cache_entry(runtime_cache)
    if not entry.exists():
        store_cached(entry, built)
    cached = read_cached(entry)
    assert cached is not None and cached is not built and cached.libpython_soname == built.libpython_soname
    assert cached.members == built.members
    assert cached.archive() == built.archive() == entry.read_bytes()
    damaged = tmp_path / entry.name
    damaged.write_bytes(entry.read_bytes()[:-1000])
    assert read_cached(damaged) is None  # a cut entry is built again, not used


def _check_runpath(elf: bytes, tmp: Path, what: str) -> None:
    path = tmp / "elf_probe.so"
    path.write_bytes(elf)
    out = subprocess.run([patchelf_tool() or "patchelf", "--print-rpath", str(path)], capture_output=True,
                         text=True, check=True).stdout.strip()
    path.unlink()
    for entry in filter(None, out.split(":")):
        assert entry.startswith("$ORIGIN"), f"{what}: RUNPATH entry {entry!r} is not relative to $ORIGIN"


@pytest.mark.parametrize("unit", sorted(discover_units()))
def test_standalone_unit_runs_in_c_host_without_python_like_in_fmpy(
    unit: str, standalone_fmus: dict[str, Path], host: Path, unzip_root: Path
) -> None:
    fmu = standalone_fmus[unit]
    sets, gets, step = held_inputs(fmu)
    proc = _run_without_python(host_argv(host, [HostRun(fmu, sets, gets)], unzip_root, step, STEPS))
    assert proc.returncode == 0, f"C host failed (exit {proc.returncode}):\n{proc.stderr}"
    rows = parse_rows(proc.stdout)
    expected = run_fmpy(fmu, step, STEPS, sets, gets, extracted(fmu, unzip_root))
    assert len(rows) == len(expected) == STEPS + 1
    for got, want in zip(rows, expected, strict=True):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
    # fmpy ran the FMU on this process's interpreter (one runtime per process): its package is here
    assert any(name.startswith(f"_hc_{unit}_") for name in sys.modules)


def test_four_sbw_units_share_one_interpreter_in_one_c_host(
    standalone_fmus: dict[str, Path], host: Path, unzip_root: Path
) -> None:
    runs, step = [], None
    for unit in SBW_UNITS:
        sets, gets, unit_step = held_inputs(standalone_fmus[unit])
        step = unit_step if step is None else min(step, unit_step)
        runs.append(HostRun(standalone_fmus[unit], sets, gets))
    assert step is not None
    proc = _run_without_python(host_argv(host, runs, unzip_root, step, STEPS))
    assert proc.returncode == 0, f"C host failed (exit {proc.returncode}):\n{proc.stderr}"
    rows = parse_rows(proc.stdout)
    assert len(rows) == STEPS + 1
    column = 1
    for run in runs:
        expected = run_fmpy(run.fmu, step, STEPS, run.sets, run.gets, extracted(run.fmu, unzip_root))
        got = [[row[0], *row[column:column + len(run.gets)]] for row in rows]
        for g, w in zip(got, expected, strict=True):
            assert g == pytest.approx(w, rel=1e-12, abs=1e-15), run.fmu.stem
        column += len(run.gets)
    assert column == len(rows[0])


def _ecos_binary(tmp: Path) -> Path:
    return ecos_executable(tmp)


@pytest.fixture(scope="module")
def sbw_ssps(standalone_fmus: dict[str, Path]) -> tuple[Path, Path]:
    """sbw_circle.ssp (tool-coupling FMUs) and ``cosim build --standalone sbw_circle``'s SSP."""
    from cosim.commands.build import _build_standalone_system

    ssp, _ = build_system(list_systems()["sbw_circle"])  # build/ssp/sbw_circle.ssp, shared with other tests
    out_dir = next(iter(standalone_fmus.values())).parent  # the units are up to date there
    standalone_ssp, _ = _build_standalone_system(list_systems()["sbw_circle"], out_dir, force=False)
    with zipfile.ZipFile(ssp) as plain, zipfile.ZipFile(standalone_ssp) as alone:
        assert plain.read("SystemStructure.ssd") == alone.read("SystemStructure.ssd")
        for unit in SBW_UNITS:  # the system's copy of the unit: only its start values differ
            with zipfile.ZipFile(io.BytesIO(alone.read(f"resources/{unit}.fmu"))) as inside, \
                    zipfile.ZipFile(standalone_fmus[unit]) as built:
                assert inside.namelist() == built.namelist()
                assert all(inside.read(n) == built.read(n) for n in built.namelist()
                           if n != "modelDescription.xml"), unit
                with zipfile.ZipFile(io.BytesIO(plain.read(f"resources/{unit}.fmu"))) as coupling:
                    assert declared_starts(coupling.read("modelDescription.xml")) == declared_starts(
                        inside.read("modelDescription.xml")), unit
    return ssp, standalone_ssp


def test_ecos_runs_sbw_circle_from_standalone_fmus_without_python(
    sbw_ssps: tuple[Path, Path], tmp_path: Path
) -> None:
    ecos = _ecos_binary(tmp_path)
    ssp, standalone_ssp = sbw_ssps
    standalone_ssp = Path(shutil.copyfile(standalone_ssp, tmp_path / "sbw_circle_standalone.ssp"))
    args = ["simulate", "--stopTime", "0.5", "--stepSize", "0.001"]  # FMUs step in parallel threads
    (tmp_path / "standalone").mkdir()
    (tmp_path / "coupling").mkdir()
    hidden = _run_without_python(["sh", "-c", f"cd {shlex.quote(str(tmp_path / 'standalone'))} && exec "
                                  + " ".join(shlex.quote(a) for a in [str(ecos), *args, "--path",
                                                                      str(standalone_ssp)])])
    assert hidden.returncode == 0, f"ecos failed without Python:\n{hidden.stdout[-2000:]}\n{hidden.stderr}"
    coupling = subprocess.run([str(ecos), *args, "--path", str(ssp)], capture_output=True, text=True,
                              env={"PATH": "/usr/bin:/bin"}, cwd=tmp_path / "coupling", timeout=300)
    assert coupling.returncode == 0, coupling.stderr
    got = (tmp_path / "standalone" / "sbw_circle_standalone.csv").read_text().splitlines()
    want = (tmp_path / "coupling" / "sbw_circle.csv").read_text().splitlines()
    assert len(got) == len(want) > 450  # header + one row per 1 ms step
    assert got == want
    column = [h.strip() for h in want[0].split(",")].index("sbw_plant::theta_1[REAL]")
    theta_1 = {float(row.split(",")[column]) for row in want[1:]}
    assert len(theta_1) > 100  # the road wheel moves: the system ran, not just loaded


def test_cli_build_standalone_writes_build_standalone(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from cosim.cli import main

    gain = ROOT / "tests" / "units" / "build_gain"
    assert main(["build", "--standalone", "--build-dir", str(tmp_path), str(gain)]) == 0
    fmu = tmp_path / "standalone" / "build_gain.fmu"
    assert read_stamp(fmu)["standalone"] is True and not (tmp_path / "fmus").exists()
    assert "build_gain.fmu: built in" in capsys.readouterr().out
    assert main(["build", "--standalone", "--build-dir", str(tmp_path), str(gain)]) == 0
    assert "up to date" in capsys.readouterr().out
    # the tool-coupling FMU of the same unit is another build (another hash), in build/fmus
    assert main(["build", "--build-dir", str(tmp_path), str(gain)]) == 0
    assert read_stamp(tmp_path / "fmus" / "build_gain.fmu")["hash"] != read_stamp(fmu)["hash"]
    # a system named: its SSP under build/standalone holds the standalone FMUs
    chain = ROOT / "tests" / "systems" / "build_chain.toml"
    assert main(["build", "--standalone", "--build-dir", str(tmp_path), str(chain)]) == 0
    ssp = tmp_path / "standalone" / "build_chain.ssp"
    with zipfile.ZipFile(ssp) as zf:
        inner = [n for n in zf.namelist() if n.endswith(".fmu")]
        assert inner
        for name in inner:  # the system's copy of a standalone unit: only its start values differ
            unit_fmu = tmp_path / "standalone" / (Path(name).name.split(".")[0] + ".fmu")
            assert read_stamp(unit_fmu)["standalone"] is True
            with zipfile.ZipFile(io.BytesIO(zf.read(name))) as inside, zipfile.ZipFile(unit_fmu) as built:
                assert inside.comment == built.comment and inside.namelist() == built.namelist()
                assert all(inside.read(n) == built.read(n) for n in built.namelist()
                           if n != "modelDescription.xml"), name
    assert not (tmp_path / "ssp").exists()


#: fmucontainer's command (fmu_manipulation_toolbox.cli.fmucontainer), its archives deflated at zlib level 1
#: instead of 6: it unpacks the four 21 MB FMUs and deflates their 240 MB again into the container, 15 s
#: of CPU at level 6 and 7 s at level 1; the container's members are the same, and so is what it runs
FMUCONTAINER_FAST_ZIP = """
import sys, zipfile
from fmu_manipulation_toolbox.cli.fmucontainer import fmucontainer
_open = zipfile.ZipFile.__init__
def _level_1(self, *args, **kwargs):
    _open(self, *args, **kwargs)
    if self.mode != "r" and self.compression == zipfile.ZIP_DEFLATED and self.compresslevel is None:
        self.compresslevel = 1
zipfile.ZipFile.__init__ = _level_1
sys.argv[0] = "fmucontainer"
sys.exit(fmucontainer())
"""


@pytest.mark.slow  # fmucontainer repacks 4 x 21 MB: ~7 s of CPU
def test_fmucontainer_of_the_standalone_sbw_units_runs_in_c_host_without_python(
    sbw_ssps: tuple[Path, Path], host: Path, unzip_root: Path, tmp_path: Path
) -> None:
    """fmu-manipulation-toolbox's container FMU (a C FMU that loads the four inside it) in the C
    host with every Python hidden: the four standalone FMUs share one interpreter, and the
    container's trajectory equals fmpy's run of the same container."""
    _, standalone_ssp = sbw_ssps
    shutil.copyfile(standalone_ssp, tmp_path / "sbw.ssp")
    tool = Path(sys.executable).parent / "fmucontainer"
    assert tool.exists(), "fmucontainer (fmu-manipulation-toolbox, in the test extra) is not installed"
    made = subprocess.run([sys.executable, "-c", FMUCONTAINER_FAST_ZIP, "-container", "sbw.ssp:0.001",
                           "-fmu-directory", str(tmp_path), "-auto-local"], capture_output=True, text=True,
                          cwd=tmp_path, timeout=300)
    container = tmp_path / "sbw.fmu"
    assert made.returncode == 0 and container.exists(), made.stdout + made.stderr
    with zipfile.ZipFile(container) as zf:  # the tool's own archive, deflated
        assert {info.compress_type for info in zf.infolist() if info.file_size} == {zipfile.ZIP_DEFLATED}
    watched = ["driver.tau_sw", "sbw_reference.theta_sw", "mrac.T_1", "sbw_plant.theta_1",
               "sbw_plant.theta_2"]
    proc = _run_without_python(host_argv(host, [HostRun(container, {}, watched)], unzip_root, 1e-3, 300))
    assert proc.returncode == 0, f"C host failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}"
    rows = parse_rows(proc.stdout)
    expected = run_fmpy(container, 1e-3, 300, {}, watched, extracted(container, unzip_root))
    assert len(rows) == len(expected) == 301
    for got, want in zip(rows, expected, strict=True):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
    assert abs(rows[-1][4]) > 1e-3  # the road wheel turned: the units ran and exchanged values


def test_standalone_fmus_need_no_execution_tool(standalone_fmus: dict[str, Path]) -> None:
    """``needsExecutionTool="false"`` (PyFMI refuses an FMU that needs one), read by FMPy, and the FMU
    still valid for FMPy's validator and fmutool (fmu-manipulation-toolbox)."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu
    from test_fmutool import fmutool_check

    for unit, fmu in standalone_fmus.items():
        md = read_model_description(str(fmu))
        assert md.coSimulation.needsExecutionTool is False, unit
        with zipfile.ZipFile(fmu) as zf:
            assert b'needsExecutionTool="false"' in zf.read("modelDescription.xml"), unit
        assert not validate_fmu(str(fmu)), unit
    proc = fmutool_check(standalone_fmus["mrac"])
    assert proc.returncode == 0 and "No semantic error" in proc.stdout + proc.stderr, proc.stdout
