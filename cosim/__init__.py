"""haptic-cosim: FMI 2.0 co-simulation master, SSP systems and tools."""

__version__ = "0.1.0"
