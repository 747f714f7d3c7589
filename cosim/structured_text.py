"""TOML and JSON files read with the same bounds: a regular file, at most 16 MiB, nested at most
64 levels deep, UTF-8; every failure is one :class:`~cosim.errors.InputError` naming the file.

Python's ``tomllib`` and ``json`` recurse once per level of nesting, so ``a = [[[[...]]]]``
100 000 levels deep ends in a ``RecursionError`` (or a stack overflow with a raised limit);
the depth is counted on the text first, which costs one pass over it.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from .errors import InputError
from .file_paths import input_file, read_bounded

#: largest TOML or JSON file read (bytes)
MAX_BYTES = 16 * 1024 * 1024
#: deepest nesting of arrays and tables accepted
MAX_DEPTH = 64

_OPEN, _CLOSE = frozenset("[{"), frozenset("]}")


def nesting_depth(text: str) -> int:
    """An upper bound of the nesting of ``[``/``{`` in ``text`` (brackets inside strings count too:
    a bound, cheap and never too low)."""
    depth = deepest = 0
    for ch in text:
        if ch in _OPEN:
            depth += 1
            if depth > deepest:
                deepest = depth
        elif ch in _CLOSE and depth:
            depth -= 1
    return deepest


def read_text(path: str | Path, what: str, missing: str = "not found") -> str:
    """The UTF-8 text of a regular file of at most :data:`MAX_BYTES`."""
    checked = input_file(path, what, missing)
    data = read_bounded(checked, what, MAX_BYTES)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} {checked}: not a UTF-8 text file ({exc.reason} at byte "
                         f"{exc.start})") from None


def _depth_check(text: str, what: str, path: Path | str) -> None:
    if nesting_depth(text) > MAX_DEPTH:
        raise InputError(f"{what} {path}: nested more than {MAX_DEPTH} levels deep (refused)")


def parse_toml(text: str, what: str, path: Path | str) -> dict[str, Any]:
    _depth_check(text, what, path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{what} {path}: not valid TOML: {exc}") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise InputError(f"{what} {path}: nested too deeply") from None


def read_toml(path: str | Path, what: str, missing: str = "not found") -> dict[str, Any]:
    return parse_toml(read_text(path, what, missing), what, path)


def read_json(path: str | Path, what: str, missing: str = "not found") -> Any:
    text = read_text(path, what, missing)
    _depth_check(text, what, path)
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise InputError(f"{what} {path}: not valid JSON ({exc})") from None
