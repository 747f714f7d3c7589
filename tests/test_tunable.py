"""Tunable parameters of the plain models: ``retune`` keeps the states and the new values act.

For each model: retuning to the values it has changes nothing (bit for bit: the states are carried
over whole), retuning to other values changes the trajectory from that step on and only from then,
and a refused value raises ``ValueError`` with the model unchanged.
"""

from __future__ import annotations

import math

import pytest

from fmus.mrac.model import Mrac
from fmus.sbw_reference.model import SbwReference


def mrac_run(steps: int, change_at: int | None = None, **gains: float) -> list[tuple[float, float]]:
    model = Mrac()
    out = []
    h = 1e-3
    for k in range(steps):
        t = k * h
        if k == change_at:
            model = model.retune(gains)
        inputs = {"theta_sw": 0.2 * math.sin(3 * t), "dtheta_sw": 0.6 * math.cos(3 * t),
                  "ddtheta_sw": -1.8 * math.sin(3 * t), "theta_1": 0.18 * math.sin(3 * t),
                  "dtheta_1": 0.5 * math.cos(3 * t), "theta_2": 0.17 * math.sin(3 * t),
                  "dtheta_2": 0.5 * math.cos(3 * t), "tau_sw_meas": 0.5, "tau_road_meas": -0.3}
        model.step(t, h, inputs)
        o = model.outputs(t + h, inputs)
        out.append((o["T_1"], o["T_2"]))
    return out


def test_mrac_retune_same_values_is_bit_identical() -> None:
    assert mrac_run(400) == mrac_run(400, change_at=200, k_1=3.0, Gamma_1=[26.9, 3.07, 0.12, 0.156, 0.000422])


def test_mrac_retune_changes_the_trajectory_from_the_change_on() -> None:
    base, tuned = mrac_run(400), mrac_run(400, change_at=200, k_1=6.0, mu_1=100.0)
    assert base[:200] == tuned[:200]
    assert abs(tuned[200][0] - base[200][0]) > 1e-6


@pytest.mark.parametrize("gains, message", [({"k_1": 0.0}, "k_1 must be > 0"),
                                            ({"Gamma_1": [-1.0] * 5}, "Gamma_1 must be >= 0"),
                                            ({"T_1_limit": 3.0}, "not tunable")])
def test_mrac_retune_refuses_bad_values(gains: dict, message: str) -> None:
    model = Mrac()
    with pytest.raises(ValueError, match=message):
        model.retune(gains)
    assert model.gains.k_1 == 3.0 and model.gains.T_1_limit == 5.0


def reference_run(steps: int, change_at: int | None = None, **params: float) -> list[float]:
    model = SbwReference({"input_hold": "interpolate"})
    out = []
    h = 1e-3
    for k in range(steps):
        t = k * h
        if k == change_at:
            model = model.retune(params)
        inputs = {"tau_sw": 0.9 * (1 - math.exp(-3 * t)), "dtau_sw": 2.7 * math.exp(-3 * t)}
        model.step(t, h, inputs)
        out.append(model.outputs(t + h, inputs)["theta_sw"])
    return out


def test_reference_retune_keeps_states_and_acts() -> None:
    base = reference_run(300)
    assert reference_run(300, change_at=150, boost_scale=1.0) == base
    tuned = reference_run(300, change_at=150, boost_scale=0.5)
    assert tuned[:150] == base[:150] and abs(tuned[-1] - base[-1]) > 1e-6
    with pytest.raises(ValueError, match="not tunable"):
        SbwReference().retune({"Rp": 0.01})


def test_rehab_controller_retunes_through_the_fmu(tmp_path) -> None:
    """The shell's retune path on a vector (B) and scalars: the same values change nothing, bit for bit;
    a new k_s changes the torques from its step on, not before."""
    import json

    import numpy as np

    from cosim.simulation import simulate

    def run(events: list[dict]) -> dict:
        scenario = tmp_path / f"s{len(list(tmp_path.iterdir()))}.json"
        scenario.write_text(json.dumps({"defaults": {"model": "rehab_controller", "action": "override"},
                                        "events": events, "end": 1.0}))
        from cosim.engine.changes import ChangePlan
        from cosim.engine.scenario import load_scenario

        res = simulate("rehab_2link.ssp", stop_time=0.6, changes=ChangePlan(load_scenario(scenario)),
                       record=["rehab_controller.tau*"])
        return {n: res[n] for n in res.names} | {"time": res.time}

    plain = run([])
    same = run([{"time": 0.3, "variable": "k_s", "value": 99.0},
                {"time": 0.3, "variable": "B[2]", "value": 1000.0},
                {"time": 0.3, "variable": "lambda", "value": 1.0}])
    tuned = run([{"time": 0.3, "variable": "k_s", "value": 30.0}])
    names = [n for n in plain if n.startswith("rehab_controller.tau")]
    assert names
    for n in names:
        np.testing.assert_array_equal(same[n], plain[n], err_msg=n)
    t = plain["time"]
    early = t <= 0.3
    assert all(np.array_equal(tuned[n][early], plain[n][early]) for n in names)
    assert max(np.max(np.abs(tuned[n][~early] - plain[n][~early])) for n in names) > 1e-9
