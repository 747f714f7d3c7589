"""rehab_controller's serialized FMU state is small: the planned path table travels as its recipe.

The table (megabytes of samples) is determined by the unit's parameters, so a state pickles it
as (recipe, content digest): restored in the same process it is the live table, in another
process it is re-planned (or read from the planner's disk cache) and checked against the digest.
Either way the restored FMU continues bit-identically.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim.export.fmu_build import build_unit
from fmus.rehab_common import path_table
from fmus.rehab_common.path_table import PathTable

ROOT = Path(__file__).resolve().parents[1]
MAX_STATE_BYTES = 100_000
WATCHED = ("s", "v_d[1]", "v_d[2]", "tau_q[1]", "tau_q[2]", "W", "W_d", "D_d")
DT = 1e-3


def _table(shift: float = 0.0) -> PathTable:
    s = np.arange(700) * 0.01
    r = np.column_stack([np.cos(s) + shift, np.sin(s)])
    dr = np.column_stack([-np.sin(s), np.cos(s)])
    return PathTable.from_samples(0.01, r, dr, np.ones((700, 4)), period=2 * np.pi)


def test_table_pickles_as_recipe_and_is_rebuilt_and_checked() -> None:
    plain = pickle.dumps(_table())
    table = _table().with_recipe(_table, 0.0)
    blob = pickle.dumps(table)
    assert len(blob) < 1000 < len(plain)
    assert pickle.loads(blob) is table  # alive in this process: the same object
    digest = table.digest()
    del table
    assert digest not in path_table._LIVE_TABLES
    rebuilt = pickle.loads(blob)  # rebuilt from the recipe
    assert rebuilt.digest() == digest and np.array_equal(rebuilt.r, _table().r)
    # a recipe that now gives another table (here: one that never gave this one) is refused
    stale = pickle.dumps(_table().with_recipe(_table, 0.5))
    path_table._LIVE_TABLES.clear()
    with pytest.raises(ValueError, match="cannot be rebuilt"):
        pickle.loads(stale)


@pytest.fixture(scope="module")
def controller_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_unit(ROOT / "fmus" / "rehab_controller", tmp_path_factory.mktemp("fmus"))


def _slave(fmu: Path, where: str, name: str) -> tuple[FMU2Slave, dict[str, int]]:
    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    return slave, {v.name: v.valueReference for v in md.modelVariables}


def _advance(slave: FMU2Slave, vr: dict[str, int], start: float, steps: int = 50) -> list[float]:
    for k in range(steps):
        slave.doStep(start + k * DT, DT)
    return list(slave.getReal([vr[n] for n in WATCHED]))


def test_serialized_state_is_small_and_continues_bit_identically(
    controller_fmu: Path, tmp_path: Path
) -> None:
    where = extract(str(controller_fmu))
    slave, vr = _slave(controller_fmu, where, "ctl")
    try:
        slave.setReal([vr["q[1]"], vr["q[2]"], vr["F_meas[1]"], vr["F_meas[2]"]], [0.2, 1.3, 1.0, 2.0])
        t = 100 * DT
        _advance(slave, vr, 0.0, 100)
        blob = bytes(slave.serializeFMUstate(slave.getFMUstate()))
        assert len(blob) < MAX_STATE_BYTES, f"serialized state {len(blob)} bytes"
        first = _advance(slave, vr, t)
        assert first[0] > 0.0 and first[6] > 0.0  # it moved: the state is not trivial

        # another instance in this process, restored from the bytes: continues exactly
        other, _ = _slave(controller_fmu, where, "ctl2")
        try:
            other.setFMUstate(other.deSerializeFMUstate(blob))
            assert _advance(other, vr, t) == first
        finally:
            other.terminate()
            other.freeInstance()

        # a fresh process with an empty planner cache: the table is re-planned, the run identical
        (tmp_path / "state.bin").write_bytes(blob)
        script = textwrap.dedent(f"""
            import json, sys
            sys.path.insert(0, {str(ROOT / "tests")!r})
            from test_rehab_controller_state import _advance, _slave
            from pathlib import Path
            slave, vr = _slave(Path({str(controller_fmu)!r}), {str(where)!r}, "fresh")
            slave.setFMUstate(slave.deSerializeFMUstate(Path({str(tmp_path / "state.bin")!r}).read_bytes()))
            print(json.dumps(_advance(slave, vr, {t!r})))
            slave.terminate()
            slave.freeInstance()
        """)
        env = {**os.environ, "HAPTIC_COSIM_CACHE": str(tmp_path / "empty_cache")}
        proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env,
                              timeout=300, cwd=ROOT)
        assert proc.returncode == 0, proc.stderr
        assert json.loads(proc.stdout.splitlines()[-1]) == first
        assert any((tmp_path / "empty_cache").rglob("*.npz")), "the fresh process did not re-plan the table"
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(where, ignore_errors=True)
