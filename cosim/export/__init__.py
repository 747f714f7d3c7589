"""Making artifacts: FMUs from ``fmus/``, SSP archives from ``systems/*.toml``, reproducibly.

``fmu_build`` (staging and packing with pythonfmu), ``model_description``
(units, dependencies and the default experiment added to pythonfmu's XML),
``libpython_link`` (a binary any FMI host can load), ``standalone_runtime``
(the CPython an FMU may carry), ``systems`` and ``system_source`` (system
sources and their SSPs), ``deterministic_zip`` (byte-identical rebuilds).
The artifacts themselves go to ``build/``, which git ignores.
"""
