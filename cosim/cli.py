"""``cosim`` command line: one module per subcommand in ``cosim/commands``.

Each command module has ``register(subparsers)`` that adds its parser and sets
``func`` to a callable taking the parsed arguments and returning an exit code.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import signal
import sys

from .errors import CosimError, Interrupted
from .file_paths import MAX_NAME_BYTES, MAX_PATH_BYTES

#: subcommand modules, in the order ``cosim --help`` lists them
COMMANDS = ("build", "run", "inspect", "plot", "report", "plan", "validate", "identify", "sweep")


class OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line (``cosim run: error: ...``, exit 2), like every other bad input."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")

#: importable module -> the distributions of its group (the rig: python-can, cantools; sweeps: dask).
#: They are main dependencies; this is for an environment that lacks them (``pip install --no-deps``,
#: a worker set up by hand): a clear "install it" line, exit 2, instead of a traceback.
OPTIONAL_MODULES = {
    "can": ("python-can", "cantools"),
    "cantools": ("python-can", "cantools"),
    "dask": ("dask", "distributed"),
    "distributed": ("dask", "distributed"),
}


def install_line(module: str) -> str | None:
    """The exact pip command that installs what ``module`` belongs to (None: not an optional one)."""
    group = OPTIONAL_MODULES.get(module.split(".")[0])
    if group is None:
        return None
    specs = {name: name for name in group}
    try:
        from importlib.metadata import PackageNotFoundError, requires

        for requirement in requires("haptic-cosim") or []:
            name = requirement.split(";")[0].strip()
            base = name.split(">")[0].split("=")[0].split("<")[0].split("[")[0].strip()
            if base in specs and "extra ==" not in requirement:
                specs[base] = name
    except PackageNotFoundError:
        pass
    return f"{sys.executable} -m pip install " + " ".join(f"'{spec}'" for spec in specs.values())


def _version() -> str:
    """The installed distribution's version (pyproject.toml's)."""
    from importlib import metadata

    try:
        return metadata.version("haptic-cosim")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def make_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``cosim`` parser with every subcommand, or (``only``, one of :data:`COMMANDS`) with just
    that one: what ``cosim run ...`` parses with, so that a run imports and builds no other
    command's module and options (start-up cost; the chosen command's parser is the same)."""
    parser = OneLineParser(
        prog="cosim",
        description="FMI 2.0 co-simulation of SSP systems (steer-by-wire, rehabilitation robot)",
    )
    parser.add_argument("--version", action="version", version=f"cosim {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS if only is None else (only,):
        try:
            module = importlib.import_module(f".commands.{name}", __package__)
        except ModuleNotFoundError as exc:
            if exc.name and exc.name.endswith(f"commands.{name}"):
                if only is not None:  # the whole parser says which commands there are
                    return make_parser()
                continue  # command not part of this installation
            raise
        module.register(sub)
    _strict_number_types(parser)
    return parser


#: the signals a terminal or a process manager ends a command with, besides SIGINT: each ends it as
#: SIGTERM does (whole rows, temporary folders removed, one line), exit 143 (128 + SIGTERM)
TERMINATING = ("SIGTERM", "SIGHUP", "SIGQUIT")
#: exit code of a command ended by SIGINT (Ctrl-C: 128 + 2) and by one of :data:`TERMINATING`
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


def interrupted_exit(exc: BaseException) -> tuple[int, str]:
    """(exit code, the signal's name or "") of a command ended by the KeyboardInterrupt ``exc``
    (raised with the signal's name by the handlers here and in :mod:`cosim.simulation`)."""
    name = str(exc.args[0]) if exc.args else ""
    return (EXIT_TERMINATED if name in TERMINATING else EXIT_INTERRUPTED), name


def _number(text: str) -> float:
    from .number_text import real

    return real(text)


def _whole_number(text: str) -> int:
    from .number_text import xsd_integer

    return xsd_integer(text)


_number.__name__ = "number"  # argparse names the type in its message: "invalid number value: '1_0'"
_whole_number.__name__ = "integer"


def _strict_number_types(parser: argparse.ArgumentParser) -> None:
    """Every ``type=float``/``type=int`` option parsed by :mod:`cosim.number_text`'s grammar
    (``float("1_0")`` is 10, ``int("٣")`` is 3: neither is a number on this command line)."""
    for action in parser._actions:
        if action.type is float:
            action.type = _number
        elif action.type is int:
            action.type = _whole_number
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _strict_number_types(child)


def _terminate(signum: int, frame: object) -> None:
    """SIGTERM/SIGHUP/SIGQUIT before a run installs its own handler (loading, planning): end like
    Ctrl-C, so the temporary folders are removed and the exit is one line."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def _install_process_handlers() -> dict[int, object]:
    """Handlers for the command's duration; returns the previous ones (restored at the end)."""
    from . import record_signal

    previous: dict[int, object] = {}
    try:
        for name in TERMINATING:
            sig = getattr(signal, name)
            current = signal.getsignal(sig)
            if current in (signal.SIG_DFL, None) or current is record_signal:
                # restored at the end: in the command's own process the recorder, so that a signal
                # during the interpreter's exit (the temporary folders' removal) is not fatal either
                signal.signal(sig, _terminate)
                previous[sig] = current if current is not None else signal.SIG_DFL
        # a file-size limit (ulimit -f) makes write() fail with EFBIG instead of killing the process,
        # so the results file is cut back to a whole row and the run exits 1 naming it
        previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    except (ValueError, AttributeError, OSError):  # not the main thread / not POSIX
        pass
    return previous


def main(argv: list[str] | None = None) -> int:
    previous: dict[int, object] = {}
    try:
        previous = _install_process_handlers()
        code = _main(argv)
        sys.stdout.flush()  # here, not at the interpreter's exit: a closed pipe is seen below
        return code
    except KeyboardInterrupt as exc:  # between the handlers' installation and _main's own handling
        return _interrupted("cosim", exc)
    except BrokenPipeError:
        return _reader_went_away()
    finally:
        for sig, handler in previous.items():
            try:
                signal.signal(sig, handler)  # type: ignore[arg-type]
            except (ValueError, OSError, TypeError):
                pass


#: the Python API's argument names that open its error messages -> the command line's options
_API_TO_CLI = {
    "set_values/parameter ": "--set/parameter ", "output_interval ": "--output-interval ",
    "record ": "--record ", "parameter_set ": "--parameter-set ", "max_wall_time ": "--max-wall-time ",
    "max_step_wall_time ": "--max-step-wall-time ",
}


def _cli_wording(message: str) -> str:
    """An API error (``output_interval 0.0 must be ...``) as the command line's (``--output-interval``)."""
    for api, cli in _API_TO_CLI.items():
        if message.startswith(api):
            return cli + message[len(api):]
    return message


def _reader_went_away() -> int:
    """``cosim inspect X | head -3``: the reader closed the pipe.  Quiet, as ``cat`` or ``grep``:
    no message, exit 141 (128 + SIGPIPE, what a shell reports for a tool the closed pipe ended)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's own flush at exit finds no pipe
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # no real stdout (a test's capture)
        pass
    return 141


def _check_numbers(args: argparse.Namespace) -> None:
    """No command takes a NaN or an infinity (argparse's float() accepts 'nan' and 'inf')."""
    import math

    from .errors import InputError

    for name, value in vars(args).items():
        values = value if isinstance(value, list | tuple) else [value]
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise InputError(f"--{name.replace('_', '-')} {v!r}: must be a finite number")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:2000] if text else type(exc).__name__


def _limit_blas_threads() -> None:
    """One BLAS thread unless the user chose otherwise (``OPENBLAS_NUM_THREADS`` etc. set).

    The units' numpy work is on vectors and 2x2..6x6 matrices, which OpenBLAS computes on one
    thread anyway; its thread pool only costs start-up (about 0.1 s of wall time to start its
    threads on a loaded 2-core machine, when numpy is first imported) and competes with the
    sweep workers for the cores.  Set before numpy is imported, so a no-op in a process that
    already imported it (a test, a notebook)."""
    if "numpy" in sys.modules:
        return
    names = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    if not any(os.environ.get(name) for name in names):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"


def _interrupted(command: str, exc: BaseException) -> int:
    code, name = interrupted_exit(exc)
    if isinstance(exc, Interrupted):  # how far the run got, and where its results so far are
        print(f"{command}: interrupted {exc}", file=sys.stderr)
    else:
        print(f"{command}: interrupted" + (f" ({name})" if name else ""), file=sys.stderr)
    return code


def _raise_early_signal() -> None:
    """A signal :func:`cosim._record_early_signals` recorded before the handlers were installed."""
    from . import EARLY_SIGNALS

    if EARLY_SIGNALS:
        raise KeyboardInterrupt(signal.Signals(EARLY_SIGNALS[0]).name)


def _main(argv: list[str] | None) -> int:
    try:
        _raise_early_signal()
        _limit_blas_threads()
        words = sys.argv[1:] if argv is None else argv
        parser = make_parser(words[0] if words and words[0] in COMMANDS else None)
        args = parser.parse_args(argv)
    except KeyboardInterrupt as exc:
        return _interrupted("cosim", exc)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        _check_numbers(args)
        return int(args.func(args) or 0)
    except CosimError as exc:
        print(f"cosim {args.command}: error: {_cli_wording(_one_line(exc))}", file=sys.stderr)
        return exc.exit_code
    except ModuleNotFoundError as exc:
        line = install_line(exc.name or "")
        if line is None:
            raise
        print(f"cosim {args.command}: error: this needs the Python package providing '{exc.name}', which is "
              f"not installed in {sys.prefix}; install it with: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        return _interrupted(f"cosim {args.command}", exc)
    except BrokenPipeError:
        raise  # the reader of our output went away: main() ends quietly
    except MemoryError:
        print(f"cosim {args.command}: error: out of memory", file=sys.stderr)
        return 1
    except OSError as exc:
        if exc.errno != errno.ENAMETOOLONG:  # a path no file can have: bad input wherever it is met
            return _unexpected(args, exc)
        name = str(exc.filename or "")
        shown = name if len(name) <= 200 else name[:100] + f"...({len(name)} characters)"
        print(f"cosim {args.command}: error: {shown}: the path is too long for this system "
              f"(at most {MAX_PATH_BYTES} bytes, {MAX_NAME_BYTES} per name)", file=sys.stderr)
        return 2
    except ValueError as exc:
        if "embedded null" not in str(exc):  # os functions refuse a NUL byte in a path this way
            return _unexpected(args, exc)
        print(f"cosim {args.command}: error: a path holds a NUL byte ({_one_line(exc)})", file=sys.stderr)
        return 2
    except Exception as exc:  # the exit-code promise: one line, no traceback (COSIM_DEBUG=1 shows it)
        return _unexpected(args, exc)


def _unexpected(args: argparse.Namespace, exc: Exception) -> int:
    if os.environ.get("COSIM_DEBUG"):
        raise exc
    print(f"cosim {args.command}: error: unexpected {type(exc).__name__}: {_one_line(exc)} "
          "(please report; COSIM_DEBUG=1 shows the traceback)", file=sys.stderr)
    return 1
