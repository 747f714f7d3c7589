"""System source definitions (``systems/<name>.toml``) and the SSP files built from them.

A system source is a readable TOML file:
``name``, ``description``, ``[experiment]`` (``start_time``, ``stop_time``, ``step_size``),
``[components.<instance>]`` with ``unit`` (a folder of ``fmus/``), optional
``step_multiple`` and ``[components.<instance>.parameters]`` (the default parameter set),
``[[connections]]`` with ``from``/``to`` (``instance.variable``; a vector base name connects
element-wise), optional ``factor``/``offset`` (an SSP LinearTransformation) and
``suppress_unit_conversion``, and ``[parameter_sets.<name>]`` (overrides of the default set,
keys ``"instance.variable"``); the default set is named ``default`` unless
``default_parameter_set = "NAME"`` says otherwise.  An optional top-level ``unit_paths`` lists further folders
(relative to the TOML file) that hold unit folders, e.g. test units.

:func:`resolve_system` turns what a user types (``sbw_circle.ssp``, ``sbw_circle``, a path)
into an SSP path, building ``build/ssp/<stem>.ssp`` (and its FMUs) when missing or stale.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

from ..errors import InputError
from .fmu_build import FMUS_DIR, Bundle, build_unit, collect_bundle, discover_units, read_stamp
from .system_source import DEFAULT_SET, ComponentSource, ConnectionSource, SystemSource

REPO_ROOT = Path(__file__).resolve().parents[2]
#: bundled system sources
SYSTEMS_DIR = REPO_ROOT / "systems"
#: generated artifacts: build/fmus/<unit>.fmu, build/ssp/<system>.ssp
BUILD_DIR = REPO_ROOT / "build"

_TOP_KEYS = {"name", "description", "experiment", "components", "connections", "parameter_sets", "unit_paths",
             "default_parameter_set"}
_EXPERIMENT_KEYS = {"start_time", "stop_time", "step_size"}
_COMPONENT_KEYS = {"unit", "step_multiple", "parameters", "description"}
_CONNECTION_KEYS = {"from", "to", "factor", "offset", "suppress_unit_conversion"}
def _fail(path: Path, where: str, message: str) -> InputError:
    return InputError(f"{path}: {where}: {message}")


def _number(path: Path, where: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(path, where, f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise _fail(path, where, f"must be positive, got {value!r}")
    return float(value)


def _endpoint(path: Path, where: str, text: Any) -> tuple[str, str]:
    if not isinstance(text, str) or "." not in text:
        raise _fail(path, where, f"expected 'instance.variable', got {text!r}")
    instance, variable = text.split(".", 1)
    if not instance or not variable:
        raise _fail(path, where, f"expected 'instance.variable', got {text!r}")
    return instance, variable


def _unit_dirs(path: Path, data: dict[str, Any]) -> list[Path]:
    extra = data.get("unit_paths", [])
    if not isinstance(extra, list) or not all(isinstance(p, str) for p in extra):
        raise _fail(path, "unit_paths", "expected a list of folder names")
    return [FMUS_DIR] + [(path.parent / p).resolve() for p in extra]


def _find_unit(path: Path, where: str, unit: Any, search: list[Path]) -> Path:
    if not isinstance(unit, str) or not unit.isidentifier():
        raise _fail(path, where, f"unit must be a unit folder name, got {unit!r}")
    for folder in search:
        candidate = folder / unit
        if (candidate / "fmu.py").is_file():
            return candidate
    known = sorted({n for folder in search if folder.is_dir() for n in discover_units(folder)})
    raise _fail(path, where, f"no unit {unit!r} (no {unit}/fmu.py in {', '.join(map(str, search))}); "
                f"units: {', '.join(known) or 'none'}")


def load_system(path: Path | str) -> SystemSource:
    """Parse and check a system source TOML; errors name the file and the key."""
    path = Path(path)
    from ..structured_text import read_toml

    data = read_toml(path, "system source", "no such system source file")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise _fail(path, "top level", f"unknown key(s) {', '.join(sorted(unknown))}")
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise _fail(path, "name", "expected a non-empty string")
    system = SystemSource(name=name, path=path, description=str(data.get("description", "")))
    default_set = data.get("default_parameter_set", DEFAULT_SET)
    if not isinstance(default_set, str) or not default_set.replace("-", "_").isidentifier():
        raise _fail(path, "default_parameter_set", "expected a set name (letters, digits, _ and -)")
    system.default_set = default_set

    exp = data.get("experiment", {})
    if not isinstance(exp, dict) or set(exp) - _EXPERIMENT_KEYS:
        raise _fail(path, "[experiment]", f"expected keys among {', '.join(sorted(_EXPERIMENT_KEYS))}")
    system.start_time = _number(path, "experiment.start_time", exp.get("start_time", 0.0))
    system.stop_time = _number(path, "experiment.stop_time", exp.get("stop_time", 10.0))
    system.step_size = _number(path, "experiment.step_size", exp.get("step_size", 1e-3), positive=True)
    if system.stop_time <= system.start_time:
        raise _fail(path, "experiment.stop_time", "must be after start_time")

    search = _unit_dirs(path, data)
    components = data.get("components", {})
    if not isinstance(components, dict) or not components:
        raise _fail(path, "[components]", "a system needs at least one component")
    for inst, comp in components.items():
        where = f"components.{inst}"
        if not inst.isidentifier():
            raise _fail(path, where, "instance names are identifiers (letters, digits, _)")
        if not isinstance(comp, dict):
            raise _fail(path, where, "expected a table")
        if set(comp) - _COMPONENT_KEYS:
            raise _fail(path, where, f"unknown key(s) {', '.join(sorted(set(comp) - _COMPONENT_KEYS))}")
        if "unit" not in comp:
            raise _fail(path, where, "missing 'unit'")
        multiple = comp.get("step_multiple", 1)
        if isinstance(multiple, bool) or not isinstance(multiple, int) or multiple < 1:
            raise _fail(path, f"{where}.step_multiple", f"expected a positive integer, got {multiple!r}")
        params = comp.get("parameters", {})
        if not isinstance(params, dict):
            raise _fail(path, f"{where}.parameters", "expected a table")
        system.components[inst] = ComponentSource(
            name=inst,
            unit=comp["unit"],
            unit_dir=_find_unit(path, f"{where}.unit", comp["unit"], search),
            step_multiple=multiple,
            parameters=dict(params),
            description=str(comp.get("description", "")),
        )

    connections = data.get("connections", [])
    if not isinstance(connections, list):
        raise _fail(path, "connections", "expected [[connections]] tables")
    for i, conn in enumerate(connections, start=1):
        where = f"connections[{i}]"
        if not isinstance(conn, dict) or set(conn) - _CONNECTION_KEYS or not {"from", "to"} <= set(conn):
            raise _fail(path, where, "expected 'from', 'to' and optionally 'factor', 'offset', "
                        "'suppress_unit_conversion'")
        start = _endpoint(path, f"{where}.from", conn["from"])
        end = _endpoint(path, f"{where}.to", conn["to"])
        for inst, key in ((start[0], "from"), (end[0], "to")):
            if inst not in system.components:
                raise _fail(path, f"{where}.{key}", f"no component {inst!r}")
        factor = _number(path, f"{where}.factor", conn["factor"]) if "factor" in conn else None
        offset = _number(path, f"{where}.offset", conn["offset"]) if "offset" in conn else None
        suppress = conn.get("suppress_unit_conversion", False)
        if not isinstance(suppress, bool):
            raise _fail(path, f"{where}.suppress_unit_conversion", "expected true or false")
        system.connections.append(ConnectionSource(start, end, factor, offset, suppress, where=where))

    sets = data.get("parameter_sets", {})
    if not isinstance(sets, dict):
        raise _fail(path, "parameter_sets", "expected [parameter_sets.NAME] tables")
    for set_name, values in sets.items():
        where = f"parameter_sets.{set_name}"
        if set_name == system.default_set:
            raise _fail(path, where, f"{set_name!r} is the name of the default set (the components' "
                        "parameters); name this set differently")
        if set_name.lower() == "systemstructure":
            raise _fail(path, where, "'SystemStructure' names the default variant's SSD; name this set "
                        "differently")
        if not set_name.replace("-", "_").isidentifier():
            raise _fail(path, where, "set names are identifiers (letters, digits, _ and -)")
        if not isinstance(values, dict):
            raise _fail(path, where, "expected a table of \"instance.variable\" = value")
        overrides: dict[tuple[str, str], Any] = {}
        for key, value in values.items():
            inst, var = _endpoint(path, f"{where}.{key}", key)
            if inst not in system.components:
                raise _fail(path, f"{where}.{key}", f"no component {inst!r}")
            overrides[(inst, var)] = value
        system.parameter_sets[set_name] = overrides
    return system


def list_systems(systems_dir: Path = SYSTEMS_DIR) -> dict[str, Path]:
    """Bundled system sources by file stem."""
    if not systems_dir.is_dir():
        return {}
    return {p.stem: p for p in sorted(systems_dir.glob("*.toml"))}


def ssp_path(system: str, build_dir: Path = BUILD_DIR) -> Path:
    return build_dir / "ssp" / f"{system}.ssp"


def _writer_digest() -> str:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in ("../ssp/writer.py", "systems.py", "system_source.py", "system_fmu.py", "initial_inputs.py"):
        digest.update((here / name).read_bytes())
    return digest.hexdigest()


def _expected_stamp(source: SystemSource, bundles: dict[str, Bundle] | None = None) -> dict[str, Any]:
    if bundles is None:
        bundles = {unit: collect_bundle(d) for unit, d in sorted(source.units.items())}
    return {
        "system": source.name,
        "toml": hashlib.sha256(source.path.read_bytes()).hexdigest(),
        "fmus": {unit: bundles[unit].content_hash for unit in sorted(source.units)},
        "writer": _writer_digest(),
    }


def is_ssp_fresh(toml_path: Path, ssp: Path) -> bool:
    """An SSP is fresh when its TOML, every FMU it bundles and the writer are unchanged."""
    stamp = read_stamp(ssp)
    if not stamp:
        return False
    return stamp == _expected_stamp(load_system(toml_path))


def build_system(
    toml_path: Path | str,
    build_dir: Path | str = BUILD_DIR,
    *,
    force: bool = False,
) -> tuple[Path, bool]:
    """Build the FMUs a system needs (``build/fmus``) and its SSP (``build/ssp/<stem>.ssp``).

    Returns (SSP path, whether the SSP was (re)written).
    """
    toml_path, build_dir = Path(toml_path), Path(build_dir)
    source = load_system(toml_path)
    # each unit's files hashed once, for its FMU's check and for the SSP's stamp
    bundles = {unit: collect_bundle(d) for unit, d in sorted(source.units.items())}
    fmus = {unit: build_unit(d, build_dir / "fmus", force=force, bundle=bundles[unit])
            for unit, d in sorted(source.units.items())}
    out = ssp_path(toml_path.stem, build_dir)
    stamp = _expected_stamp(source, bundles)
    if not force and read_stamp(out) == stamp:
        return out, False
    write_system_ssp(source, fmus, out, stamp)
    return out, True


def write_system_ssp(source: SystemSource, fmus: dict[str, Path], out: Path, stamp: dict[str, Any]) -> Path:
    """Write the SSP of ``source`` whose FMUs are the system's (:mod:`cosim.export.system_fmu`): first
    with the system's parameters as their start values, to initialize the system once; then with the
    driven inputs' values at the end of that initialization as well (:mod:`cosim.export.initial_inputs`)."""
    import tempfile

    from ..ssp.writer import write_ssp  # only when (re)writing: the up-to-date check is every run's
    from .initial_inputs import initial_inputs

    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{out.stem}_", dir=out.parent) as tmp:
        first = write_ssp(source, fmus, Path(tmp) / out.name, stamp=stamp)
        inputs = initial_inputs(first)
    return write_ssp(source, fmus, out, stamp=stamp, input_starts=inputs)


def resolve_system(
    name_or_path: str | Path,
    build_dir: Path | str = BUILD_DIR,
    systems_dir: Path | str = SYSTEMS_DIR,
) -> Path:
    """What a user typed -> an SSP (archive or folder) path to run.

    * an existing ``.toml`` file: built into ``build/ssp/<stem>.ssp`` (if stale), that path;
    * any other existing path (``.ssp`` archive, SSP folder, ``.ssd``): returned unchanged;
    * a bare name (``sbw_circle.ssp``, ``sbw_circle``): the bundled ``systems/<stem>.toml``,
      built if missing or stale.
    """
    path = Path(name_or_path)
    if path.exists():
        if path.is_file() and path.suffix == ".toml":
            return build_system(path, build_dir)[0]
        return path
    stem = path.name
    for suffix in (".ssp", ".toml"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
    systems = list_systems(Path(systems_dir))
    if str(path.parent) not in ("", ".") or stem not in systems:
        from ..spelling import did_you_mean

        known = ", ".join(f"{s}.ssp" for s in systems) or "none"
        bare = str(path.parent) in ("", ".")
        hint = did_you_mean(f"{stem}.ssp", [f"{s}.ssp" for s in systems]) if bare else ""
        raise InputError(f"{name_or_path}: no such file, and not a bundled system{hint} (bundled: {known})")
    return build_system(systems[stem], build_dir)[0]
