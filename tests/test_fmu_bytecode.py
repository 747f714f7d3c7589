"""The direct path's bytecode cache: FMU modules compiled once, found again by their content."""

from __future__ import annotations

import importlib
import shutil
import sys
from pathlib import Path

import pytest

from cosim.units import fmu_bytecode
from cosim.units.fmu_bytecode import CachedSourceLoader, entry_key

SOURCE = (b"import math\n\n\ndef where():\n    return __file__, where.__code__.co_filename\n\n\n"
          b"VALUE = math.pi\n")


def _extracted(folder: Path, package: str) -> Path:
    """A fake FMU resources folder holding package/__init__.py and package/model.py."""
    (folder / package).mkdir(parents=True)
    (folder / package / "__init__.py").write_text("")
    (folder / package / "model.py").write_bytes(SOURCE)
    return folder


def _import_fresh(resources: Path, package: str):
    for name in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
        del sys.modules[name]
    fmu_bytecode.install(str(resources))
    sys.path.insert(0, str(resources))
    try:
        importlib.invalidate_caches()
        return importlib.import_module(f"{package}.model")
    finally:
        sys.path.remove(str(resources))
        for name in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
            del sys.modules[name]


def test_second_extraction_runs_the_cached_code_under_its_own_path(tmp_path, startup_cache,
                                                                   monkeypatch) -> None:
    first = _import_fresh(_extracted(tmp_path / "run1" / "resources", "_hc_cache_a"), "_hc_cache_a")
    entry = startup_cache / f"{entry_key(SOURCE)}.code"
    assert entry.is_file(), "the compiled module is kept by the content of its source"
    compiled = []
    original = CachedSourceLoader.source_to_code
    monkeypatch.setattr(CachedSourceLoader, "source_to_code",
                        lambda self, data, path: compiled.append(path) or original(self, data, path))
    second_dir = _extracted(tmp_path / "run2" / "resources", "_hc_cache_a")
    second = _import_fresh(second_dir, "_hc_cache_a")
    assert not compiled, "an unchanged source is not compiled again"
    assert second.VALUE == first.VALUE
    file, code_file = second.where()
    assert file == code_file == str(second_dir / "_hc_cache_a" / "model.py"), "tracebacks name this copy"


def test_changed_or_damaged_sources_and_entries_are_compiled(tmp_path, startup_cache, monkeypatch) -> None:
    _import_fresh(_extracted(tmp_path / "a" / "resources", "_hc_cache_b"), "_hc_cache_b")
    entry = startup_cache / f"{entry_key(SOURCE)}.code"
    entry.write_bytes(entry.read_bytes()[:40] + b"damaged")
    compiled = []
    original = CachedSourceLoader.source_to_code
    monkeypatch.setattr(CachedSourceLoader, "source_to_code",
                        lambda self, data, path: compiled.append(path) or original(self, data, path))
    module = _import_fresh(_extracted(tmp_path / "b" / "resources", "_hc_cache_b"), "_hc_cache_b")
    assert len(compiled) == 1 and module.VALUE > 3.14, "a damaged entry is compiled again"
    changed = _extracted(tmp_path / "c" / "resources", "_hc_cache_b")
    (changed / "_hc_cache_b" / "model.py").write_bytes(SOURCE.replace(b"math.pi", b"math.e"))
    assert _import_fresh(changed, "_hc_cache_b").VALUE == pytest.approx(2.718281828)
    assert len(compiled) == 2, "another source is another entry"


def test_nothing_written_when_python_writes_no_bytecode(tmp_path, startup_cache, monkeypatch) -> None:
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    module = _import_fresh(_extracted(tmp_path / "r" / "resources", "_hc_cache_c"), "_hc_cache_c")
    assert module.VALUE > 3.14
    assert not startup_cache.exists() or not list(startup_cache.iterdir())


def test_other_folders_keep_the_standard_loader(tmp_path, startup_cache) -> None:
    fmu_bytecode.install(str(tmp_path / "registered"))
    with pytest.raises(ImportError):
        fmu_bytecode._finder_for(str(tmp_path / "elsewhere"))
    shutil.rmtree(tmp_path / "registered", ignore_errors=True)


def test_import_scan_is_kept_by_content_and_bad_imports_still_fail(tmp_path, startup_cache) -> None:
    from cosim.export import fmu_build

    unit = tmp_path / "fmus" / "unit_x"
    unit.mkdir(parents=True)
    source = unit / "model.py"
    source.write_text("from ..shell import ShellSlave\nfrom ..sbw_common import tables\n")
    parts = ["fmus", "unit_x"]
    first = fmu_build._relative_import_targets(source, parts)
    fmu_build._IMPORT_TARGETS.clear()  # as a new process
    assert [p.name for p in startup_cache.iterdir() if p.name.startswith("imports-")], "the scan is kept"
    assert fmu_build._relative_import_targets(source, parts) == first == {"shell", "sbw_common"}
    source.write_text("from cosim.engine.master import Master\n")  # another content: scanned, refused
    fmu_build._IMPORT_TARGETS.clear()
    with pytest.raises(fmu_build.BuildError, match="absolute import"):
        fmu_build._relative_import_targets(source, parts)
