"""The issue's fixed sweep command on the bundled sbw_slalom system (2 worker processes)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.sweep import prepare
from cosim.sweep.execute import execute_run

I1_NOMINAL = 1.16e-2  # spec table 5.1


@pytest.fixture(scope="module")
def fixed_command_rows(tmp_path_factory) -> tuple[Path, list[dict[str, str]], str]:
    folder = tmp_path_factory.mktemp("fixed")
    cmd = [sys.executable, "-m", "cosim", "sweep", "sbw_slalom.ssp", "--vary", "sbw_plant.I1=±30%",
           "--samples", "8", "--seed", "1", "--workers", "2", "--stop-time", "2", "-o", "out.csv"]
    proc = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    with (folder / "out.csv").open() as f:
        return folder, list(csv.DictReader(f)), proc.stdout


def test_fixed_command_writes_one_row_per_run(fixed_command_rows):
    _, rows, stdout = fixed_command_rows
    assert len(rows) == 8 and sorted(int(r["run"]) for r in rows) == list(range(8))
    assert list(rows[0])[:3] == ["run", "sbw_plant.I1", "status"]
    assert all(r["status"] == "ok" for r in rows)
    values = [float(r["sbw_plant.I1"]) for r in rows]
    assert all(0.7 * I1_NOMINAL <= v <= 1.3 * I1_NOMINAL for v in values) and len(set(values)) == 8
    for key in ("sbw.e1_max_after_1s", "sbw.e2_max_after_1s", "sbw.T1_peak", "sbw.T2_peak"):
        assert key in rows[0] and all(float(r[key]) > 0 for r in rows)
    # the MRAC keeps the driver's feel within the claim for every plant (e_1 < 2 % of peak theta_sw)
    assert all(float(r["sbw.e1_max_after_1s"]) < float(r["sbw.e_limit"]) for r in rows)
    assert "8 run(s) done (8 ok, 0 failed)" in stdout


def test_fixed_command_is_reproducible_and_equals_serial_runs(fixed_command_rows):
    folder, rows, _ = fixed_command_rows
    design, settings = prepare("sbw_slalom.ssp", {"sbw_plant.I1": "±30%"}, samples=8, seed=1, stop_time=2.0)
    by_run = {int(r["run"]): r for r in rows}
    for run in design.runs:
        assert float(by_run[run.index]["sbw_plant.I1"]) == run.parameters["sbw_plant.I1"]
    for run in design.runs[:2]:
        serial = execute_run(settings, run.index, run.parameters)
        assert serial.ok, serial.status
        for key, value in serial.metrics.items():
            text = by_run[run.index][key]
            assert (text == "nan" and value != value) or float(text) == value, key
