"""FMUs as units the master steps: loading, the two call paths, and keeping instances for sweeps.

``fmu_unit`` (any FMI 2.0 co-simulation FMU through FMPy), ``direct_unit``
(our pythonfmu FMUs called in the master's interpreter, bit-identical to the
binary), ``provenance`` (the build stamp, the build registry, which path a
unit takes), ``isolation_choice`` (which units run out of process), ``isolated_unit`` /
``unit_worker`` / ``worker_channel`` (an FMU in a worker process of its own:
the master's side, the worker, the pipe between them), ``fmu_bytecode``
(compiled FMU modules kept across runs), ``elf_check`` (a shared library
checked before it is loaded), ``unit_pool`` (instances reset between sweep
samples), ``fmu3_unit`` / ``fmu3_summary`` (FMI 3.0 FMUs: the unit, and their variables as FMI 2.0
scalars), ``start_values`` (start texts as typed values).
"""
