"""The lists the docs give are the code's: bundled systems, units, commands, and the test command.

A newcomer reads README.md, docs/getting_started.md and docs/commands/index.md first; a list there
that leaves out half of what exists (once 4 of the 8 bundled systems, `cosim identify` missing from
"In short") sends them the wrong way.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cosim.cli import COMMANDS
from cosim.export.fmu_build import discover_units
from cosim.export.systems import list_systems

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
GETTING_STARTED = (ROOT / "docs" / "getting_started.md").read_text()
COMMANDS_INDEX = (ROOT / "docs" / "commands" / "index.md").read_text()


def _test_command(text: str) -> str:
    lines = [line for line in text.splitlines() if line.startswith("python3 -m venv") and "pytest" in line]
    assert len(lines) == 1, lines
    return lines[0]


def test_the_test_command_is_one_command_everywhere() -> None:
    command = _test_command(README)
    assert _test_command(GETTING_STARTED) == command
    assert command in (ROOT / ".ci" / "run").read_text().splitlines()  # verbatim
    assert "-n auto" in command and "-m serial" in command


@pytest.mark.parametrize("page", ["README.md", "docs/getting_started.md", "docs/commands/index.md"])
def test_every_bundled_system_is_named(page: str) -> None:
    text = (ROOT / page).read_text()
    missing = [name for name in list_systems() if not re.search(rf"`{name}(\.ssp)?`", text)]
    assert not missing, f"{page} does not name the bundled systems {missing}"


def test_every_unit_is_named_in_getting_started() -> None:
    missing = [unit for unit in discover_units() if f"`{unit}`" not in GETTING_STARTED]
    assert not missing, missing


def test_every_command_is_in_the_readme_table_and_in_short() -> None:
    short = COMMANDS_INDEX.split("In short:", 1)[1].split("```", 2)[1]
    for command in COMMANDS:
        assert re.search(rf"^cosim {command}\b", short, re.M), f"'In short' leaves out cosim {command}"
        assert f"| `cosim {command}" in README, f"README's command table leaves out cosim {command}"


@pytest.mark.parametrize("text,heading", [(README, "Exit codes, for every command"),
                                          (GETTING_STARTED, "## Exit codes")])
def test_the_exit_codes_are_listed(text: str, heading: str) -> None:
    listed = text.split(heading, 1)[1].lstrip().split("\n\n", 1)[0]
    for code in ("0", "1", "2", "130"):
        assert re.search(rf"\b{code}\b", listed), code
