"""The safe therapy robots rehab_2link_safe and rehab_3link_safe (issue 14): the acceptance table.

Each safe system runs once per module through ``cosim.simulation.simulate`` with the FMUs, for
SAFE_STOP = 11.6 s: three complete laps (they end at 11.41 s, 2-link, and 11.13 s, 3-link) and a
fourth just begun, what the goals need (their default experiment, 14 s, adds only part of a fourth
lap); the thesis systems run for two laps only, for their lap time.  The goals (issue 14):

| measure                                         | 2-link safe  | 3-link safe  |
|-------------------------------------------------|--------------|--------------|
| actual arm below a joint limit                  | never        | never        |
| clearance of every link end point (actual arm)  | >= 0.02 m    | >= 0.02 m    |
| peak |tau_q| (commanded by the controller)      | <= 100 N.m   | <= 30 N.m    |
| max |e_1| after the first lap                   | <= 0.02 m    | <= 0.01 m    |
| min W(t)                                        | >= -0.01 J   | >= -0.01 J   |
| lap time under the same push                    | <= 1.5 x thesis | <= 1.5 x thesis |

plus a property test: random patient pushes (Frenet components within +-5 N, random start and
stop times) never bring the actual arm across a joint limit or into the obstacle, and the
torque that acts stays within the actuators' limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cosim.metrics import rehab as rehab_metrics
from cosim.simulation import simulate

C = "rehab_controller."
GOALS = {"2link": {"tau": 100.0, "e1": 0.02}, "3link": {"tau": 30.0, "e1": 0.01}}
LIMITED = {"2link": (1, 2), "3link": (2, 3)}  # 1-based joints with limits pi/16 .. 2 pi


def lap_times(res) -> list[float]:
    lap = np.asarray(res[C + "lap"]).astype(int)
    starts = res.time[np.flatnonzero(np.diff(lap) > 0) + 1]
    return list(np.diff(np.concatenate(([res.time[0]], starts))))


#: three complete laps of both safe systems, and 0.2 s of a fourth
SAFE_STOP = 11.6


@pytest.fixture(scope="module")
def safe_runs():
    runs = {}
    for kind in ("2link", "3link"):
        res = simulate(f"rehab_{kind}_safe.ssp", stop_time=SAFE_STOP)
        runs[kind] = (res, rehab_metrics.compute(res, res.system))
    return runs


@pytest.fixture(scope="module")
def thesis_lap_times():
    """Lap 2 (periodic) of the thesis systems under the same push; 7.2 s covers it."""
    out = {}
    for kind in ("2link", "3link"):
        res = simulate(f"rehab_{kind}.ssp", stop_time=7.2, record=[C + "lap"])
        out[kind] = lap_times(res)[1]
    return out


def vector(res, base, n):
    return np.column_stack([np.asarray(res[f"{base}[{i}]"], float) for i in range(1, n + 1)])


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_safe_system_meets_the_acceptance_table(kind, safe_runs, thesis_lap_times):
    res, m = safe_runs[kind]
    goals = GOALS[kind]
    n = 2 if kind == "2link" else 3
    dim = n
    lap = np.asarray(res[C + "lap"]).astype(int)
    assert lap.max() >= 3  # three complete laps at least
    # never below (or above) a joint limit: the actual joint angles, wrapped as psi2 wraps them
    for j in LIMITED[kind]:
        q = np.mod(res[f"arm_plant.q[{j}]"], 2 * math.pi)
        assert q.min() >= math.pi / 16 and q.max() <= 2 * math.pi
    assert res[C + "psi2"].min() > 0.0
    assert m.values["time_below_joint_limit"] == 0.0
    assert res[C + "clearance"].min() >= 0.02
    tau = np.abs(vector(res, C + "tau_q", n)).max()
    assert tau <= goals["tau"]
    assert np.abs(vector(res, "arm_plant.tau_applied", n)).max() == pytest.approx(tau)  # never saturated
    e1 = np.linalg.norm(vector(res, C + "e_1", dim), axis=1)
    assert e1[lap >= 1].max() <= goals["e1"]
    assert res[C + "W"].min() >= -0.01
    laps = lap_times(res)
    assert max(laps[1:3]) <= 1.5 * thesis_lap_times[kind]
    # what cosim run prints: the safety line and no violation at all
    assert m.violations == []
    assert any(line.strip().startswith("[PASS] safe-system goals") for line in m.lines)
    assert m.values["lap_time"] == pytest.approx(laps[-1], rel=1e-9)


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_safe_system_keeps_the_energy_balance_and_passivity(kind, safe_runs):
    """(2.21) to 1e-4 of the energy turned over, with the speed governor's varying B_u;
    (2.22) W_d >= -V_d(0); the passivity observer W above its bound (2.46)."""
    res, m = safe_runs[kind]
    kinetic = res[C + "V_d"]
    residual = res[C + "W_d"] - (kinetic - kinetic[0]) - res[C + "D_d"]
    assert np.abs(residual).max() < 1e-4 * (res[C + "D_d"][-1] + kinetic.max())
    assert np.all(np.diff(res[C + "D_d"]) >= -1e-12)  # dissipation only grows: B_u >= 0
    assert res[C + "W_d"].min() >= -kinetic[0]
    assert m.values["W_min"] >= m.values["W_bound"]


#: the push the safe systems are designed for (their F_ref): a stronger one (the box's corners reach 8.7 N)
#: with the 3-link arm's gravity load can ask for more than its 30 N.m for a while (tracking stays within
#: mm, the torque that acts is the actuators' limit)
F_REF = 5.0


#: the Frenet components [N] a patient pushes with: multiples of 0.25 N within +-5 N (a float
#: strategy draws mostly zeros and subnormals: the earlier test pushed with tables of zeros)
COMPONENT = st.integers(-20, 20).map(lambda k: 0.25 * k)
#: a firm push: at least this component in every push segment (the first element is what Hypothesis
#: starts from and shrinks towards: a firm 3 N, not 1 N)
FIRM = st.sampled_from([3.0, 5.0, 1.0, 2.0, 4.0, 2.5, 4.5])
#: segment lengths [s] (first: a half second)
LENGTHS = [0.5, 0.05, 0.2, 0.8, 1.2, 0.35, 0.1]


@st.composite
def push_segment(draw, pause_allowed: bool = True):
    """(length, pause, force): 0.05-1.2 s of a pause or a push with at least one component >= 1 N, most
    often scaled to at most F_REF in magnitude (the design's push), else the box's up to 8.7 N."""
    length = draw(st.sampled_from(LENGTHS))
    pause = draw(st.booleans()) if pause_allowed else False
    force = draw(st.lists(COMPONENT, min_size=3, max_size=3))
    lead = draw(st.integers(0, 1))  # along u or p: a push the 2-link arm feels too
    force[lead] = draw(FIRM) * draw(st.sampled_from([1.0, -1.0]))
    factor = F_REF / math.hypot(*force)
    if factor < 1.0 and abs(force[lead]) * factor >= 1.0 and draw(st.sampled_from([True, False])):
        force = [f * factor for f in force]  # most often within the design
    return length, pause, force


def pushes():
    """A patient's push table: a push, then 1-3 more segments, each a push or a pause (3 Frenet
    components; the 2-link arm uses the first two)."""
    return st.tuples(push_segment(pause_allowed=False), st.lists(push_segment(), min_size=1, max_size=3)).map(
        lambda first_rest: [first_rest[0], *first_rest[1]])


def push_table(segments, dim: int) -> str:
    """Inline 'table' profile: the push switches (within 5 ms) at the segment boundaries."""
    rows, t = [], 0.0
    for length, pause, force in segments:
        value = [0.0] * dim if pause else list(force[:dim])
        rows.append([t] + value)
        rows.append([t + length - 0.005] + value)
        t += length
    return "; ".join(", ".join(f"{v:.4f}" for v in row) for row in rows)


def hard_reversal(segments) -> bool:
    """A tangential push against the one before it, and stronger than it: the virtual mass must brake
    within a few cm at up to 100 m/s^2 (m_d = 0.1 kg), or, at a_tangential_max, give the user back more
    energy than the generator dissipated so far (not passive).  Neither can the actual arm (30 N.m on
    the 3-link arm, most of it holding it up) follow: such pushes are outside the tracking promise
    (test_a_hard_reversal_is_outside_the_tracking_promise)."""
    pushes_u = [force[0] for _, pause, force in segments if not pause and force[0] != 0.0]
    return any(a * b < 0.0 and abs(b) > abs(a) for a, b in zip(pushes_u, pushes_u[1:], strict=False))


#: the stall of the earlier test (issue 27): a backward push at the start held the virtual mass at
#: s = 0, where the governor's 2 us sub-steps cost 500 sub-steps per macro step (20 CPU-s for 1.8 s)
STALL = [(1.2, False, [-4.0, 1.0, -2.0]), (1.2, False, [2.0, 1.0, 2.0])]
#: pause at the start, then a push mostly sideways (its tangential part round-off at s = 0)
SIDEWAYS = [(0.2, False, [0.0, 1.0, 3.75]), (0.5, True, [0.0, 0.0, 0.0]), (0.8, False, [2.5, -4.0, 1.0])]


def run_pushes(kind: str, segments):
    dim = 2 if kind == "2link" else 3
    table = push_table(segments, dim)
    stop = min(3.0, sum(s[0] for s in segments) + 0.3)
    # a generous wall-clock guard: a stalled generator is a clear failure, not a hung suite (a 3 s run
    # takes about 3 CPU-s on a quiet machine)
    res = simulate(f"rehab_{kind}_safe.ssp", stop_time=stop, quiet=True, max_wall_time=300.0,
                   set_values={"patient.profile": "table", "patient.table": table})
    return res, table


@pytest.mark.parametrize("kind", ["2link", "3link"])
@settings(max_examples=3, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@example(segments=STALL)
@example(segments=SIDEWAYS)
@given(segments=pushes())
def test_random_pushes_never_take_the_actual_arm_across_a_limit(kind, segments):
    """Patient pushes (Frenet components within +-5 N, pauses, 0.05-1.2 s segments, up to 3 s, where
    the 2-link arm comes within 0.12 m of the obstacle and 0.3 rad of a joint limit)."""
    dim = 2 if kind == "2link" else 3
    assert any(not pause and max(abs(f) for f in force[:dim]) >= 1.0 for _, pause, force in segments)
    res, table = run_pushes(kind, segments)
    for j in LIMITED[kind]:
        q = np.mod(res[f"arm_plant.q[{j}]"], 2 * math.pi)
        assert q.min() >= math.pi / 16, f"joint {j} below its limit under pushes {table}"
    assert res[C + "clearance"].min() > 0.0, f"a link end point inside the obstacle under pushes {table}"
    n = dim
    limit = GOALS[kind]["tau"]
    applied = np.abs(vector(res, "arm_plant.tau_applied", n))
    assert applied.max() <= limit + 1e-9
    # the generator is passive for every push: (2.22) W_d >= -V_d(0) = 0, also while it limits a braking
    assert res[C + "W_d"].min() >= -1e-9, f"generator not passive under {table}"
    strongest = max(math.hypot(*force[:dim]) for _, pause, force in segments if not pause)
    if hard_reversal(segments) or strongest > F_REF:
        return  # outside the design's tracking promise (see hard_reversal, F_REF)
    # the controller may ask for more than the actuators give only for an instant (an abrupt
    # release at a sharp turn): at most 10 ms in all
    commanded = np.abs(vector(res, C + "tau_q", n)).max(axis=1)
    assert np.sum(commanded > limit) * 1e-3 <= 0.01, f"commanded torque above the limit under {table}"
    assert res[C + "W"].min() >= -0.01, f"the arm gave the user energy under {table}"


@pytest.mark.xfail(strict=True, reason="known limit (issue 27): a hard reversal at speed overloads the "
                   "3-link actuators and the arm gives the user energy; see hard_reversal")
def test_a_hard_reversal_is_outside_the_tracking_promise():
    """2 N along the path for 0.33 s (1.6 m/s), then 4 N back: the limited braking would cost more energy
    than the generator has dissipated, so it brakes unlimited; the arm, at 30 N.m, cannot follow
    (commanded torque ~200 N.m for 0.27 s, W down to -0.04 J)."""
    segments = [(0.335, False, [2.0, 2.0, -1.0]), (0.4, False, [-4.0, -1.75, -0.75])]
    assert hard_reversal(segments)
    res, table = run_pushes("3link", segments)
    commanded = np.abs(vector(res, C + "tau_q", 3)).max(axis=1)
    assert np.sum(commanded > GOALS["3link"]["tau"]) * 1e-3 <= 0.01
    assert res[C + "W"].min() >= -0.01


def test_report_of_the_safe_system_draws_the_thesis_figures_and_the_comparison(safe_runs, tmp_path):
    from cosim.report import rehab as rehab_report

    res, _ = safe_runs["2link"]
    written = rehab_report.make_figures(res, res.system, tmp_path)
    names = sorted(p.name for p in written)
    assert names == sorted(["measures_along_s.png", "measures_along_run.png", "workspace.png", "e1.png",
                            "torques.png", "passivity.png", "comparison.png"])
    for path in written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
