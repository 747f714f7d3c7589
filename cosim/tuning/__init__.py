"""Offline tuning procedures (not run-time code): ``python -m cosim.tuning.sbw_gains``."""
