"""Running a system: the unit interface, the flattened system, the master, and who watches a run.

``component`` (what the master sees of a unit), ``system`` (components,
connections, parameter sets), ``master`` (initialization, Gauss-Seidel and
Jacobi stepping), ``observers`` and ``results_csv`` (the results file, the
recorder, progress), ``watchdog`` (wall-clock limits, a bounded end after a
signal), ``pacing`` (``--real-time`` and hardware units).
"""
