"""haptic-cosim: FMI 2.0 co-simulation master, SSP systems and tools.

Where things are (each folder's ``__init__`` says more):

* ``simulation``: the public API, :func:`cosim.simulation.simulate`;
  ``cli`` and ``commands/``: the ``cosim`` command, one module per subcommand.
* ``engine/``: running a system: the unit interface (``component``), the
  flattened system (``system``), the fixed-step master (``master``), who
  watches a run (``observers``, ``results_csv``), wall-clock limits
  (``watchdog``) and real-time pacing (``pacing``).
* ``units/``: loading FMUs as units: FMPy's binary path (``fmu_unit``), the
  direct path for our own pythonfmu FMUs (``direct_unit``, chosen by
  ``provenance``), the bytecode cache, the shared-library check, the unit pool
  of a sweep.
* ``export/``: making artifacts: FMUs from ``fmus/`` (``fmu_build``,
  ``model_description``, ``libpython_link``, ``standalone_runtime``), SSPs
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
