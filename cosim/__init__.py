"""haptic-cosim: FMI 2.0 co-simulation master, SSP systems and tools.

Where things are (each folder's ``__init__`` says more):

* ``simulation``: the public API, :func:`cosim.simulation.simulate`;
  ``cli`` and ``commands/``: the ``cosim`` command, one module per subcommand.
* ``engine/``: running a system: the unit interface (``component``), the
  flattened system (``system``), the fixed-step master (``master``), who
  watches a run (``observers``, ``results_csv``), wall-clock limits
  (``watchdog``) and real-time pacing (``pacing``).
* ``units/``: loading FMUs as units: FMPy's binary path (``fmu_unit``; FMI 3.0
  units in ``fmu3_unit``), the direct path for our own pythonfmu FMUs (``direct_unit``, chosen by
  ``provenance``), out-of-process units (``isolated_unit``, ``unit_worker``,
  ``worker_channel``), the bytecode cache, the shared-library check, the unit
  pool of a sweep.
* ``export/``: making artifacts: FMUs from ``fmus/`` (``fmu_build``,
  ``model_description``, ``libpython_link``, ``standalone_runtime``; FMI 3.0
  units in ``fmu3_build``), SSPs
  from ``systems/*.toml`` (``systems``, ``system_source``), reproducible zips.
* ``ssp/``: reading and writing SSP 1.0 archives; ``sweep/``, ``validation/``,
  ``identification/``, ``metrics/``, ``report/``, ``tuning/``: the studies
  built on top.
* ``errors``, ``spelling``, ``si_units``: what every layer shares (exit-code
  errors, "did you mean", unit strings); ``libcosim_run``: the cross-tool
  reference run in libcosim.

Layers: ``engine`` and ``units`` never import ``export``; ``export`` builds
with ``units``' provenance stamp; nothing below ``commands/`` imports it.
"""

__version__ = "0.1.0"


def _record_early_signals() -> None:
    """The ``cosim`` command's first act: SIGTERM, SIGHUP and SIGQUIT are recorded from here on, not
    fatal, so one that arrives while Python is still importing the command (the first tens of ms)
    ends it like a later one (exit 143, see :func:`cosim.cli.main`), instead of killing it with
    the signal.  Only for the command (``cosim ...``, ``python -m cosim ...``): importing the package
    into another program changes none of its handlers."""
    import os
    import sys

    argv = getattr(sys, "orig_argv", sys.argv)
    command = os.path.basename(sys.argv[0]) == "cosim" or any(
        a == "-m" and b == "cosim" for a, b in zip(argv, argv[1:], strict=False))
    if not command:
        return
    import signal

    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        try:
            if signal.getsignal(sig) == signal.SIG_DFL:
                signal.signal(sig, record_signal)
        except (ValueError, OSError):  # not the main thread
            pass


#: signals received before :func:`cosim.cli.main` installed its handlers
EARLY_SIGNALS: list[int] = []


def record_signal(signum: int, frame: object) -> None:
    """The handler :func:`_record_early_signals` installs."""
    EARLY_SIGNALS.append(signum)


_record_early_signals()
