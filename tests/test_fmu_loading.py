"""Loading an FMU for a run: the model-description summary kept across runs, the binaries
extracted only when the binary loader needs them (start-up cost, docs/performance.md)."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
from ssp_factory import fmu

from cosim.errors import InputError
from cosim.units import fmu_unit
from cosim.units.fmu_unit import FmuFile, FmuUnit, _summary


def _copy(tmp_path: Path, unit: str, name: str) -> Path:
    """A copy of a built test unit under a new name (a new file: its own extraction)."""
    target = tmp_path / name
    target.write_bytes(fmu(unit).read_bytes())
    return target


def test_summary_from_the_cache_equals_the_parsed_one(tmp_path, startup_cache, monkeypatch) -> None:
    first = FmuFile(_copy(tmp_path, "engine_mass", "a.fmu"))
    entries = sorted(startup_cache.glob("md-*"))
    assert len(entries) == 1, "the summary is kept by the model description's content"
    parsed = []
    original = FmuFile._parse
    monkeypatch.setattr(FmuFile, "_parse", lambda self: parsed.append(self.path) or original(self))
    second = FmuFile(_copy(tmp_path, "engine_mass", "b.fmu"))
    assert not parsed, "an unchanged model description is not parsed again"
    assert second.variables == first.variables
    assert second.output_dependencies == first.output_dependencies
    assert second.unit_definitions == first.unit_definitions
    assert second.model_identifier == first.model_identifier
    # FMPy's model description is still there for whoever asks (inspect, the binary loader)
    assert second.model_description.guid == first.model_description.guid
    assert parsed == [second.path]
    assert _summary(second.model_description)["variables"] == list(second.variables.values())


def test_a_damaged_cache_entry_is_read_again(tmp_path, startup_cache) -> None:
    first = FmuFile(_copy(tmp_path, "engine_mass", "a.fmu"))
    (entry,) = startup_cache.glob("md-*")
    entry.write_bytes(entry.read_bytes()[:-5] + b"xxxxx")
    second = FmuFile(_copy(tmp_path, "engine_mass", "b.fmu"))
    assert second.variables == first.variables


def test_a_bad_model_description_is_refused_with_or_without_the_cache(tmp_path, startup_cache) -> None:
    good = fmu("engine_gain")
    bad = tmp_path / "bad.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "modelDescription.xml":
                data = data.replace(b'fmiVersion="2.0"', b'fmiVersion="3.0"')
            dst.writestr(info, data)
    messages = []
    for _ in range(2):
        with pytest.raises(InputError, match="bad.fmu") as info:
            FmuFile(bad)
        messages.append(str(info.value))
    assert messages[0] == messages[1]
    assert not list(startup_cache.glob("md-*")), "what cannot be read is not kept"


def test_binaries_are_extracted_only_for_the_binary_loader(tmp_path) -> None:
    path = _copy(tmp_path, "engine_gain", "gain.fmu")
    file = FmuFile(path)
    binaries = Path(file.unzip_dir) / "binaries"
    assert (Path(file.unzip_dir) / "resources").is_dir()
    assert not binaries.exists(), "the direct path does not need the binaries"
    path.unlink()  # the named file may vanish (an SSP's extraction folder) before they are needed
    unit = FmuUnit("g", file)
    try:
        assert any(binaries.rglob(f"{file.model_identifier}.so"))
    finally:
        unit.close()
    assert file.unzip_dir not in fmu_unit._PARTIAL


def test_a_bad_binary_member_is_refused_before_anything_is_written(tmp_path) -> None:
    """The deferred members are checked with the others at the first extraction."""
    good = fmu("engine_gain")
    bad = tmp_path / "escape.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, src.read(info))
        dst.writestr("binaries/../../outside.so", b"x")
    with pytest.raises(InputError, match="outside the archive folder"):
        FmuFile(bad)
