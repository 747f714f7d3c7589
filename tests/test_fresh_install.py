"""A newcomer's set-up: ``pip install -e .`` alone, in a fresh virtual environment.

The README's main set-up must install everything its examples use: a rig run
(``cosim run --rig``: python-can, cantools) and a sweep (``cosim sweep``:
dask.distributed) work right after it.  And where one of those packages is missing
after all (an environment set up by hand), the command exits 2 with the exact pip
line and no traceback, and a failed sweep leaves no ``<out>.sweep.json`` behind.

The sources are copied to a temporary folder (a clone's view: its own ``build/``,
so the FMUs of the repository's own environment are left alone).  The fresh
environment is made by ``python -m venv`` (with pip, as the README's set-up makes it)
and the clone installed into it by ``uv pip install -e CLONE``: the same requirement
set from the same ``pyproject.toml`` as ``pip install -e .``, in a fraction of the
time (a fresh venv and the whole ``[test]`` install on the loaded 2-core machine:
pip 195 s with a warm cache, uv 34 s; the two install the same 110 packages at the
same versions, ``pip list --format=freeze`` compared).  What is proved is unchanged:
the main dependencies alone (no extra) make the rig and a sweep work on a fresh
environment.  uv's cache is reused, so no wheel is downloaded twice.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_doc_examples import _real_time_priority

REPO = Path(__file__).resolve().parent.parent
IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "results", "site", "*.egg-info", "__pycache__",
                                ".pytest_cache", ".ruff_cache", ".hypothesis", "*.fmu", "*.ssp")

# serial: the first test drives the emulated rig's 1 kHz loop, whose 50 ms watchdog rightly trips when
# the other xdist worker takes the core (it did once in CI: RIG_FAULT at t = 0.001 s, the master's slow
# first step, since run before the rig arms: docs/hil.md; a stall later in the run trips it still); the
# second uninstalls packages from the same fresh environment, so the two stay together, in file order
pytestmark = [pytest.mark.slow, pytest.mark.serial]


def _run(args: list[str], cwd: Path, timeout: float = 600, preexec_fn=None) -> subprocess.CompletedProcess:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL, preexec_fn=preexec_fn)


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("fresh")
    clone = root / "clone"
    shutil.copytree(REPO, clone, ignore=IGNORE, symlinks=True)
    venv = root / "venv"
    base = getattr(sys, "_base_executable", sys.executable)
    made = _run([base, "-m", "venv", str(venv)], root)
    assert made.returncode == 0, made.stderr
    uv = Path(sys.executable).parent / "uv"
    assert uv.is_file(), "uv is missing (pip install -e '.[test]')"
    python = venv / "bin" / "python"
    # --compile-bytecode: as pip does by default (and the README's test set-up); without, every process
    # of the fresh environment compiles numpy, scipy, ... again (this machine sets PYTHONDONTWRITEBYTECODE)
    install = _run([str(uv), "pip", "install", "-q", "--compile-bytecode", "--python", str(python), "-e",
                    str(clone)], root, timeout=900)
    assert install.returncode == 0, install.stderr[-3000:]
    work = root / "work"
    work.mkdir()
    return venv / "bin", work


def test_the_rig_and_a_sweep_work_after_the_main_set_up(fresh: tuple[Path, Path]) -> None:
    bin_dir, work = fresh
    # SCHED_FIFO where permitted, as the doc examples' rig runs (test_doc_examples._real_time_priority):
    # the emulated rig's 50 ms watchdog rightly trips when the loop is stalled, and on a machine that
    # other jobs load a normal-priority loop was (RIG_FAULT at t = 0.186 s, under nice 10)
    rig = _run([str(bin_dir / "cosim"), "run", "sbw_circle.ssp", "--rig", "emulated", "--stop-time", "0.3",
                "--quiet", "--no-metrics", "-o", "results/rig.csv"], work, preexec_fn=_real_time_priority)
    assert rig.returncode == 0, rig.stderr[-3000:]
    rows = (work / "results" / "rig.csv").read_text().splitlines()
    assert len(rows) == 1 + 301  # header, t = 0 and the 300 steps of 1 ms
    assert (work / "results" / "rig.blf").stat().st_size > 0  # the CAN log of a real bus exchange
    sweep = _run([str(bin_dir / "cosim"), "sweep", "sbw_slalom.ssp", "--vary", "sbw_plant.I1=1e-2,1.3e-2",
                  "--workers", "1", "--stop-time", "0.2", "--quiet", "-o", "results/sweep.csv"], work)
    assert sweep.returncode == 0, sweep.stderr[-3000:]
    lines = (work / "results" / "sweep.csv").read_text().splitlines()
    assert len(lines) == 3 and all(",ok," in line for line in lines[1:]), lines


def test_a_missing_package_is_an_install_line_not_a_traceback(fresh: tuple[Path, Path]) -> None:
    bin_dir, work = fresh
    removed = _run([str(Path(sys.executable).parent / "uv"), "pip", "uninstall", "-q", "--python",
                    str(bin_dir / "python"), "distributed", "python-can"], work)
    assert removed.returncode == 0, removed.stderr
    sweep = _run([str(bin_dir / "cosim"), "sweep", "sbw_slalom.ssp", "--vary", "sbw_plant.I1=1e-2,1.3e-2",
                  "--workers", "1", "--stop-time", "0.2", "--quiet", "-o", "results/no_dask.csv"], work)
    assert sweep.returncode == 2, sweep.stderr[-3000:]
    assert "Traceback" not in sweep.stderr
    last = sweep.stderr.strip().splitlines()[-1]
    assert "'distributed'" in last and f"{bin_dir}/python" in last and " -m pip install 'dask>=" in last, last
    assert not (work / "results" / "no_dask.csv").exists()
    assert not (work / "results" / "no_dask.csv.sweep.json").exists()  # nothing left behind
    rig = _run([str(bin_dir / "cosim"), "run", "sbw_circle.ssp", "--rig", "emulated", "--stop-time", "0.1",
                "-o", "results/no_can.csv"], work)
    assert rig.returncode == 2, rig.stderr[-3000:]
    assert "Traceback" not in rig.stderr
    assert "-m pip install 'python-can>=" in rig.stderr.strip().splitlines()[-1], rig.stderr
