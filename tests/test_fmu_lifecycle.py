"""Life cycle of our pythonfmu FMUs in one process: several FMUs of a bundled system, several
instances of each, instantiated and freed over and over in one shared interpreter, then a
normal interpreter exit.

Two memory-safety bugs of pythonfmu 0.7 made ``cosim run`` abort now and then at exit
(glibc: ``free(): corrupted unsorted chunks``); the build works around both:

* ``fmi2Instantiate`` Py_DECREFs the entry module's dict (a borrowed reference) once per
  instance.  The entry script must give back exactly one reference nobody owns per
  instance; a reference held by a container is returned when the container is freed, and
  the dict is then freed while its module still uses it.
* the binary's ELF destructor ``onLibraryUnload`` resets a ``std::shared_ptr`` that the C++
  static destructors already destroyed (valgrind: invalid read in
  ``finalizePythonInterpreter``); the build drops it from ``.fini_array``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import pythonfmu

from cosim.export.fmu_build import build_unit, discover_units
from cosim.export.libpython_link import drop_unload_hook

# two units of sbw_circle (the other two behave the same; each build costs ~1.5 s)
UNITS = ("driver", "sbw_plant")
ROUNDS = 3
INSTANCES = 2
GLIBC_ABORTS = ("corrupted", "double free", "free(): invalid", "malloc(): ", "Segmentation fault",
                "Fatal Python error", "Aborted")

# Runs in a fresh interpreter: ROUNDS x (INSTANCES instances of every FMU: instantiate, set up,
# initialise, step, terminate, free).  Then, like the interpreter does at exit to a module that
# is still alive, it clears each entry module's dict and prints the dict's reference count
# next to that of a plain module's dict handled the same way: equal when every reference
# pythonfmu took away was given back, lower (0, -1, ...: the dict was freed while its module
# still pointed at it) when not.
_SCRIPT = r"""
import ctypes, sys, types
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

rounds, instances, paths = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3:]
fmus = [(read_model_description(p), extract(p)) for p in paths]
for r in range(rounds):
    slaves = []
    for md, unzip in fmus:
        for i in range(instances):
            s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, instanceName=f"{md.modelName}_{r}_{i}",
                          modelIdentifier=md.coSimulation.modelIdentifier)
            s.instantiate()
            s.setupExperiment(startTime=0.0)
            s.enterInitializationMode()
            s.exitInitializationMode()
            for k in range(5):
                s.doStep(k * 1e-3, 1e-3)
            slaves.append(s)
    for s in slaves:
        s.terminate()
        s.freeInstance()

def refcount(obj):
    return ctypes.c_ssize_t.from_address(id(obj)).value

control = types.ModuleType("control")
exec("x = 1", control.__dict__)
d = control.__dict__
d.clear()
print("control", refcount(d))
del d
modules = [(n, m) for n, m in sys.modules.items() if n.startswith("hc_")]
for name, module in modules:
    d = module.__dict__
    d.clear()
    print(name, refcount(d))
    del d
sys.stdout.flush()
"""


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    out = tmp_path_factory.mktemp("lifecycle_fmus")
    units = discover_units()
    return [build_unit(units[u], out) for u in UNITS]


def test_many_instances_of_several_fmus_free_and_exit_cleanly(fmus: list[Path], tmp_path: Path) -> None:
    env = {"PATH": "/usr/bin:/bin", "MALLOC_CHECK_": "3", "PYTHONFAULTHANDLER": "1"}
    result = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(ROUNDS), str(INSTANCES), *map(str, fmus)],
        capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert not [a for a in GLIBC_ABORTS if a in result.stderr], result.stderr[-2000:]
    counts = dict(line.split() for line in result.stdout.splitlines())
    control = counts.pop("control")
    assert len(counts) == len(UNITS), result.stdout
    # after ROUNDS * INSTANCES fmi2Instantiate calls per FMU, each entry module's dict has
    # exactly the references a plain module's dict has
    assert all(value == control for value in counts.values()), result.stdout


def test_fmu_binaries_have_no_exit_hook_on_destroyed_state(fmus: list[Path]) -> None:
    import zipfile

    raw = Path(pythonfmu.__file__).parent / "resources/binaries/linux64/libpythonfmu-export.so"
    # pythonfmu's own binary has the hook (so the check below can fail) ...
    assert drop_unload_hook(raw.read_bytes())[1] == "removed"
    for fmu in fmus:
        with zipfile.ZipFile(fmu) as archive:
            binaries = [n for n in archive.namelist()
                        if n.startswith("binaries/linux64/") and not n.endswith("libhc_pyinit.so")]
            assert binaries, fmu
            for name in binaries:
                # ... and the built FMUs' binaries do not
                assert drop_unload_hook(archive.read(name))[1] == "absent", f"{fmu.name}: {name}"
