"""The FMI 3.0 shell (:mod:`.shell`): bundled only into the FMI 3.0 FMUs (``cosim build --fmi 3``)."""
