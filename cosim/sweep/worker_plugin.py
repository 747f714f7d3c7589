"""A dask worker plugin that removes the worker's cached system extractions when it closes.

Worker processes end with ``os._exit`` (no ``atexit``), so the folders the
cached SSP systems were extracted into are removed in the plugin's teardown.
"""

from __future__ import annotations

from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from .execute import close_systems


class CloseSystems(WorkerPlugin):
    name = "cosim-close-systems"

    def teardown(self, worker: Any) -> None:
        close_systems()
