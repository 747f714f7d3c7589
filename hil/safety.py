"""The rig's safety layer, as the HIL loop imports it.

The layer is written once, in :mod:`fmus.sbw_common.safety` (pure functions and the latching
:class:`SafetyMonitor`, standard library only), so that the ``sbw_sensors`` FMU of the ``*_rig``
systems (the ``sbw_bus`` instance) runs the same checks as ``cosim run --rig``: it is packed into
that FMU like the other ``sbw_common`` modules.  This module re-exports it for ``hil/`` (as
:mod:`hil.velocity` does the encoder velocity); see that module for the policy.
"""

from __future__ import annotations

from fmus.sbw_common.safety import *  # noqa: F403 - the safety layer's public names
from fmus.sbw_common.safety import __all__  # noqa: F401
