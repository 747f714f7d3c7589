"""``cosim build [UNIT_OR_SYSTEM ...] [--force] [--standalone] [--fmi 2|3] [--build-dir DIR]``: FMUs and SSPs.

Without names: every unit of ``fmus/`` into ``build/fmus/<unit>.fmu`` and every
``systems/*.toml`` into ``build/ssp/<system>.ssp``.  ``--standalone`` builds the units into
``build/standalone/<unit>.fmu`` instead, each carrying its own CPython runtime and numpy so that
it runs in a host with no Python installed (:mod:`cosim.export.standalone_runtime`), and a system named
on the command line into ``build/standalone/<system>.ssp``, holding those FMUs (without names,
``--standalone`` builds the units only: an SSP of standalone FMUs is ~90 times larger).
A name is a unit of ``fmus/``, a bundled system (``sbw_circle`` or ``sbw_circle.ssp``), a unit
folder (with an ``fmu.py``) or a system ``.toml`` file.  Only what changed is rebuilt
(``--force`` rebuilds everything named).

``--fmi 3`` builds the units (those named, or all) as FMI 3.0 co-simulation FMUs into
``build/fmus3/<unit>.fmu`` (with ``--standalone``: ``build/standalone3/<unit>.fmu``), from the same
models, through the FMI 3.0 shell on PythonFMU3 (:mod:`cosim.export.fmu3_build`); systems are FMI 2.0
only for now.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "build",
        help="build the FMUs of fmus/ and the SSP systems of systems/",
        description="Build units (fmus/<unit>) into build/fmus/<unit>.fmu with pythonfmu, completing the "
        "model description (units, dependencies, default experiment), and system sources "
        "(systems/<name>.toml) into build/ssp/<name>.ssp. Rebuilds only what changed.",
    )
    parser.add_argument("names", nargs="*", metavar="UNIT_OR_SYSTEM",
                        help="unit or system names, unit folders or system .toml files (default: all)")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    parser.add_argument("--standalone", action="store_true",
                        help="into build/standalone/<unit>.fmu (and build/standalone/<system>.ssp for the "
                        "systems named): each FMU carries libpython, the standard library and numpy, and "
                        "runs where no Python is installed (linux64)")
    parser.add_argument("--fmi", choices=("2", "3"), default="2",
                        help="FMI version of the unit FMUs (default 2); 3: FMI 3.0 co-simulation FMUs "
                        "(arrays for vectors) into build/fmus3/<unit>.fmu (--standalone: build/standalone3), "
                        "units only")
    parser.add_argument("--build-dir", default=None, help="output root (default: <repo>/build)")
    parser.set_defaults(func=run)


def _classify(names: list[str]) -> tuple[list[Path], list[Path]]:
    from ..errors import InputError
    from ..export.fmu_build import discover_units, is_unit_dir
    from ..export.systems import list_systems

    units, systems = discover_units(), list_systems()
    if not names:
        return list(units.values()), list(systems.values())
    unit_dirs: list[Path] = []
    system_files: list[Path] = []
    for name in names:
        path = Path(name)
        stem = name[:-4] if name.endswith(".ssp") else name
        if path.is_file() and path.suffix == ".toml":
            system_files.append(path)
        elif path.is_dir() and is_unit_dir(path):
            unit_dirs.append(path)
        elif name in units:
            unit_dirs.append(units[name])
        elif stem in systems:
            system_files.append(systems[stem])
        else:
            raise InputError(
                f"{name}: not a unit ({', '.join(units) or 'none'}), a bundled system "
                f"({', '.join(systems) or 'none'}), a unit folder or a system .toml file"
            )
    return unit_dirs, system_files


def run(args: argparse.Namespace) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            return _build(args)
        finally:
            for w in caught:
                print(f"cosim build: warning: {w.message}", file=sys.stderr)


def _build(args: argparse.Namespace) -> int:
    if getattr(args, "fmi", "2") == "3":
        return _build_fmi3(args)
    from ..export.systems import BUILD_DIR
    from ..file_paths import output_folder, writing

    build_dir = output_folder(args.build_dir, "--build-dir") if args.build_dir is not None else BUILD_DIR
    with writing("the build"):
        return _build_into(args, build_dir)


def _build_into(args: argparse.Namespace, build_dir: Path) -> int:
    from ..export.fmu_build import build_unit, collect_bundle, fmu_path, read_stamp
    from ..export.systems import build_system

    standalone = bool(getattr(args, "standalone", False))
    unit_dirs, system_files = _classify(list(args.names))
    if standalone and not args.names:
        system_files = []
    out_dir = build_dir / ("standalone" if standalone else "fmus")
    for unit_dir in unit_dirs:
        started = time.perf_counter()
        dest = fmu_path(unit_dir.name, out_dir)
        stamp = read_stamp(dest)
        current = collect_bundle(unit_dir, standalone=standalone).content_hash
        fresh = not args.force and bool(stamp) and stamp.get("hash") == current
        build_unit(unit_dir, out_dir, force=args.force, standalone=standalone)
        state = "up to date" if fresh else f"built in {time.perf_counter() - started:.2f} s"
        size = f", {dest.stat().st_size / 1e6:.1f} MB" if standalone else ""
        print(f"{_show(dest)}: {state}{size}")
    for toml in system_files:
        started = time.perf_counter()
        if standalone:
            ssp, rebuilt = _build_standalone_system(toml, out_dir, force=args.force)
        else:
            ssp, rebuilt = build_system(toml, build_dir, force=args.force)
        state = f"built in {time.perf_counter() - started:.2f} s" if rebuilt else "up to date"
        print(f"{_show(ssp)}: {state}")
    return 0


def _build_fmi3(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..export.fmu3_build import build_unit3, fmu3_path, is_up_to_date3
    from ..export.systems import BUILD_DIR

    standalone = bool(getattr(args, "standalone", False))
    unit_dirs, system_files = _classify(list(args.names))
    if args.names and system_files:
        raise InputError(f"--fmi 3 builds units only; {', '.join(str(s) for s in system_files)} "
                         "is a system")
    from ..file_paths import output_folder

    root = output_folder(args.build_dir, "--build-dir") if args.build_dir is not None else BUILD_DIR
    out_dir = root / ("standalone3" if standalone else "fmus3")
    for unit_dir in unit_dirs:
        started = time.perf_counter()
        fresh = not args.force and is_up_to_date3(unit_dir, out_dir, standalone=standalone)
        build_unit3(unit_dir, out_dir, force=args.force, standalone=standalone)
        state = "up to date" if fresh else f"built in {time.perf_counter() - started:.2f} s"
        print(f"{_show(fmu3_path(unit_dir.name, out_dir))}: {state}")
    return 0


def _build_standalone_system(toml: Path, out_dir: Path, *, force: bool) -> tuple[Path, bool]:
    """``out_dir/<system>.ssp`` holding the standalone FMUs of the system's units."""
    import hashlib

    from ..export.fmu_build import build_unit, read_stamp
    from ..export.systems import _writer_digest, load_system, write_system_ssp

    source = load_system(toml)
    fmus = {unit: build_unit(d, out_dir, force=force, standalone=True)
            for unit, d in sorted(source.units.items())}
    stamp = {
        "system": source.name,
        "standalone": True,
        "toml": hashlib.sha256(source.path.read_bytes()).hexdigest(),
        "fmus": {unit: (read_stamp(path) or {}).get("hash") for unit, path in fmus.items()},
        "writer": _writer_digest(),
    }
    out = out_dir / f"{toml.stem}.ssp"
    if not force and read_stamp(out) == stamp:
        return out, False
    write_system_ssp(source, fmus, out, stamp)
    return out, True


def _show(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)
