"""The runnable shell examples of README.md and docs/**/*.md work as the docs say.

A fenced ``sh`` block right after ``<!-- runnable -->`` (exit code 0) or
``<!-- runnable: exit N -->`` runs as one ``bash -e -o pipefail`` script in a fresh
temporary folder that looks like a clone (the repository's top-level entries linked
in), with this interpreter's ``bin`` first on PATH, and must end with that exit code
without leaving a file in the repository root.  docs/doc_examples.md describes it.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from shared_builds import run_folder

REPO = Path(__file__).resolve().parent.parent
MARKER = re.compile(r"^<!-- runnable(?::\s*exit\s+(\d+))?\s*-->\s*$")
TIMEOUT = 300
#: top-level entries that tests and the build may create in the repository themselves
ALLOWED_NEW = {"build", "results", "site", ".pytest_cache", ".ruff_cache", ".hypothesis"}


@dataclass(frozen=True)
class Example:
    file: Path
    line: int  # 1-based line of the opening fence
    exit_code: int
    script: str

    @property
    def name(self) -> str:
        return f"{self.file.relative_to(REPO)}:{self.line}"


def doc_files() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]


def parse_examples(path: Path) -> tuple[list[Example], list[str]]:
    """The runnable blocks of one Markdown file, and the markers that mark no ``sh`` block.

    A marker inside another fenced block (an example of the syntax) is text, not a marker."""
    lines = path.read_text(encoding="utf-8").splitlines()
    examples, problems = [], []
    where = path.relative_to(REPO)
    fence = ""  # the backtick run of the fenced block we are in
    i = 0
    while i < len(lines):
        text = lines[i].strip()
        ticks = re.match(r"^(`{3,})", text)
        if fence:
            if ticks and text == ticks.group(1) and len(ticks.group(1)) >= len(fence):
                fence = ""
            i += 1
            continue
        if ticks:
            fence = ticks.group(1)
            i += 1
            continue
        match = MARKER.match(text)
        if not match:
            if text.startswith("<!-- runnable"):
                problems.append(f"{where}:{i + 1}: malformed marker {text!r}")
            i += 1
            continue
        if i + 1 >= len(lines) or lines[i + 1].strip() != "```sh":
            problems.append(f"{where}:{i + 1}: marker not followed by a ```sh block")
            i += 1
            continue
        body = []
        for j in range(i + 2, len(lines)):
            if lines[j].strip() == "```":
                break
            body.append(lines[j])
        else:
            problems.append(f"{where}:{i + 2}: unclosed ```sh block")
            break
        examples.append(Example(path, i + 2, int(match.group(1) or 0), "\n".join(body) + "\n"))
        i = j + 1
    return examples, problems


def all_examples() -> list[Example]:
    return [e for path in doc_files() for e in parse_examples(path)[0]]


def test_markers_are_well_formed_and_the_readme_has_runnable_examples() -> None:
    problems = [p for path in doc_files() for p in parse_examples(path)[1]]
    assert not problems, "\n".join(problems)
    readme, _ = parse_examples(REPO / "README.md")
    assert readme, "README.md has no runnable example"



def test_parser_reads_markers_and_codes_and_skips_quoted_syntax(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("<!-- runnable -->\n```sh\ntrue\n```\n\n```sh\nnot marked\n```\n"
                    "<!-- runnable: exit 2 -->\n```sh\nexit 2\n```\n"
                    "````markdown\n<!-- runnable -->\n```sh\nquoted\n```\n````\n"
                    "<!-- runnable: exit two -->\n<!-- runnable -->\n```python\n```\n")
    global REPO
    saved, REPO = REPO, tmp_path
    try:
        examples, problems = parse_examples(page)
    finally:
        REPO = saved
    assert [(e.line, e.exit_code, e.script) for e in examples] == [(2, 0, "true\n"), (10, 2, "exit 2\n")]
    assert len(problems) == 2 and "malformed" in problems[0] and "not followed" in problems[1]


def _clone_view(folder: Path) -> None:
    """Link every top-level entry of the repository into ``folder`` (results/ stays local)."""
    (REPO / "build").mkdir(exist_ok=True)  # examples refer to build/fmus/..., which cosim fills
    for entry in REPO.iterdir():
        if entry.name in {".git", "results", "site"}:
            continue
        (folder / entry.name).symlink_to(entry, target_is_directory=entry.is_dir())


def example_params() -> list[Any]:
    """Each example a test; one that drives the rig (``--rig``: a real-time loop) runs in the serial part."""
    return [pytest.param(e, id=e.name, marks=[pytest.mark.serial] if "--rig" in e.script else [])
            for e in all_examples()]


def _real_time_priority() -> None:
    """In the child of a rig example: SCHED_FIFO where permitted (root, as CI runs), as a rig PC runs its
    loop (docs/hil.md).  The rig examples run 1 kHz against the emulated rig, whose watchdog (50 ms)
    rightly trips when the host stalls the loop; on a machine that other jobs load (a second copy of the
    suite beside this one) a normal-priority loop stalled for 100 ms and the example ended with
    RIG_FAULT, exit 1.  Where it is not permitted the example runs as it is."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
    except (PermissionError, OSError, AttributeError):
        pass


@pytest.fixture(scope="session")
def bytecode_folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(Python's bytecode, the FMUs' bytecode cache) for every example of this test run.

    As on a user's machine, where Python keeps the bytecode it compiles: with ``PYTHONDONTWRITEBYTECODE``
    (this machine's environment sets it) or a venv installed without bytecode (``uv pip install``, as
    .ci/run does), every ``cosim`` of every example compiled cosim, numpy, scipy, matplotlib ... from
    source again.  Both caches are keyed on the sources (Python's on their path and mtime, the FMUs' on
    their content) and written atomically, so the xdist workers share them; they live under this test
    run's temporary folder, never in the repository or the user's home."""
    folder = run_folder(tmp_path_factory, "doc_examples_bytecode")
    return folder / "pycache", folder / "fmu_bytecode"


def example_env(bytecode: tuple[Path, Path]) -> dict[str, str]:
    """The environment of an example: a shell after ``. .venv/bin/activate`` that keeps its bytecode."""
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    env.pop("PYTHONPATH", None)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(bytecode[0])
    env["HAPTIC_COSIM_BYTECODE_CACHE"] = str(bytecode[1])
    return env


@pytest.mark.parametrize("example", example_params())
def test_doc_example(example: Example, tmp_path: Path, bytecode_folders: tuple[Path, Path]) -> None:
    before = {p.name for p in REPO.iterdir()}
    _clone_view(tmp_path)
    env = example_env(bytecode_folders)
    try:
        proc = subprocess.run(["bash", "-e", "-o", "pipefail", "-c", example.script], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT, stdin=subprocess.DEVNULL,
                              preexec_fn=_real_time_priority if "--rig" in example.script else None)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{example.name}: still running after {TIMEOUT} s:\n{example.script}")
    output = (f"--- script\n{example.script}--- stdout\n{proc.stdout[-3000:]}\n"
              f"--- stderr\n{proc.stderr[-3000:]}")
    assert proc.returncode == example.exit_code, (
        f"{example.name}: exit code {proc.returncode}, the docs say {example.exit_code}\n{output}")
    assert "Traceback (most recent call last)" not in proc.stderr, f"{example.name}: a traceback\n{output}"
    stray = {p.name for p in REPO.iterdir()} - before - ALLOWED_NEW
    assert not stray, f"{example.name}: left {sorted(stray)} in the repository root"
