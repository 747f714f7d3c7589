"""``cosim validate``: compare a unit (an FMU, or a component of an SSP) with data.

* :mod:`.case` reads a case file (TOML): unit, data file, column -> variable
  mappings with units and conversions, parameters, acceptance limits;
* :mod:`.data` loads the data CSV (errors name file, column and line);
* :mod:`.drive` replays time series into a unit and runs quasi-static sweeps;
* :mod:`.metrics` computes RMSE, NRMSE, max |error| (and where), R^2, verdict;
* :mod:`.runner` puts them together: :func:`validate`;
* :mod:`.report` writes the text summary and one PNG per signal;
* :mod:`.aligning_torque` makes the bundled CarSim-fit data set.
"""

from __future__ import annotations

from .case import Case, load_case
from .runner import ValidationResult, validate

__all__ = ["Case", "ValidationResult", "load_case", "validate"]
