"""The paced loop's real-time priority (``cosim run --real-time``, ``--rt-priority``; issue 25).

The policy is checked where it matters, in the loop's own thread while it steps (a unit that notes
``os.sched_getscheduler(0)`` at every step), and after the run; what a process forked from the loop
inherits; and the run without permission.  Nothing here asserts a timing: a loaded machine only
makes the paced runs late, not their policy other.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from python_units import Mass, SpringDamper, python_system

from cosim.engine import loop_priority as priority_module
from cosim.engine.loop_priority import loop_priority
from cosim.errors import InputError
from cosim.simulation import simulate

RESET = getattr(os, "SCHED_RESET_ON_FORK", 0)


def _policy() -> int:
    return os.sched_getscheduler(0) & ~RESET


def _permitted() -> bool:
    """Whether this process may ask for SCHED_FIFO (root or CAP_SYS_NICE: CI runs as root)."""
    try:
        with loop_priority(1) as line:
            return "not permitted" not in line
    except OSError:
        return False


needs_permission = pytest.mark.skipif(not _permitted(), reason="SCHED_FIFO not permitted here (needs root or "
                                      "CAP_SYS_NICE; CI runs as root)")


class _PolicyNoter(SpringDamper):
    """A spring that notes the stepping thread's scheduling policy and priority at every step."""

    seen: list[tuple[int, int]] = []

    def advance(self, time: float, step_size: float) -> None:
        _PolicyNoter.seen.append((_policy(), os.sched_getparam(0).sched_priority))


def _system(stop: float = 0.05):
    return python_system(
        "msd", {"mass": lambda: Mass("mass"), "spring": lambda: _PolicyNoter("spring")},
        [("mass.x", "spring.x"), ("mass.v", "spring.v"), ("spring.F", "mass.F")], stop=stop, step=0.001,
        parameters={"mass.m": 1.0, "mass.x0": 0.1},
    )


@needs_permission
def test_a_paced_run_steps_at_sched_fifo_and_gives_the_policy_back() -> None:
    before = (_policy(), os.sched_getparam(0).sched_priority)
    _PolicyNoter.seen = []
    res = simulate(_system(), real_time=1.0)
    assert len(_PolicyNoter.seen) == 50
    assert set(_PolicyNoter.seen) == {(os.SCHED_FIFO, 80)}, "every paced step at SCHED_FIFO 80"
    assert res.stats.scheduling == "SCHED_FIFO priority 80: the loop's thread"
    assert (_policy(), os.sched_getparam(0).sched_priority) == before, "normal priority again after the run"

    _PolicyNoter.seen = []
    res = simulate(_system(), real_time=4.0, rt_priority=30)
    assert set(_PolicyNoter.seen) == {(os.SCHED_FIFO, 30)}
    assert (_policy(), os.sched_getparam(0).sched_priority) == before


@needs_permission
def test_an_unpaced_run_or_priority_0_keeps_the_normal_policy() -> None:
    before = (_policy(), os.sched_getparam(0).sched_priority)
    for kwargs in ({}, {"real_time": 2.0, "rt_priority": 0}):
        _PolicyNoter.seen = []
        res = simulate(_system(), **kwargs)
        assert set(_PolicyNoter.seen) == {before}, kwargs
        assert res.stats.scheduling == ""


@needs_permission
def test_a_process_forked_from_the_loop_does_not_inherit_the_priority() -> None:
    # the run's helpers (the results appender, a unit's worker, the console's server, a browser) must not
    # run at the loop's priority: SCHED_RESET_ON_FORK gives a child the normal policy
    with loop_priority(80) as line:
        assert "the loop's thread" in line
        assert _policy() == os.SCHED_FIFO
        pid = os.fork()
        if pid == 0:  # the child: exit code 0 when it runs at SCHED_OTHER
            os._exit(0 if os.sched_getscheduler(0) & ~RESET == os.SCHED_OTHER else 1)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0
        child = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                               capture_output=True, text=True, check=True)
        assert int(child.stdout) == os.SCHED_OTHER
    assert _policy() == os.SCHED_OTHER


def test_without_permission_the_run_goes_on_and_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(priority_module.os, "sched_setscheduler", refuse)
    _PolicyNoter.seen = []
    res = simulate(_system(), real_time=4.0)
    assert len(_PolicyNoter.seen) == 50  # the whole run, at the policy it had
    assert res.stats.scheduling.startswith("SCHED_FIFO priority 80: not permitted (Operation not permitted)")
    assert "--rt-priority 0" in res.stats.scheduling


@pytest.mark.parametrize("bad", [-1, 100, 2.5, True])
def test_a_priority_outside_0_to_99_is_refused_before_the_run(bad: object) -> None:
    _PolicyNoter.seen = []
    with pytest.raises(InputError, match="rt_priority"):
        simulate(_system(), real_time=1.0, rt_priority=bad)  # type: ignore[arg-type]
    assert _PolicyNoter.seen == []


def test_cli_refuses_a_priority_outside_0_to_99() -> None:
    out = subprocess.run([sys.executable, "-m", "cosim", "run", "sbw_circle.ssp", "--real-time",
                          "--rt-priority", "120"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "--rt-priority 120: 0 (normal priority) or a SCHED_FIFO priority from 1 to 99" in out.stderr


class _HeapNoter(SpringDamper):
    """A spring that notes how many objects the collector has frozen at every step."""

    frozen: list[int] = []

    def advance(self, time: float, step_size: float) -> None:
        import gc

        _HeapNoter.frozen.append(gc.get_freeze_count())


def test_a_paced_run_keeps_the_loaded_heap_out_of_the_collector_and_gives_it_back() -> None:
    """A full collection of the loaded heap (numpy, scipy, the units) takes a whole 1 kHz period at
    a moment the loop cannot choose: a paced run freezes the heap it starts with, and unfreezes it."""
    import gc

    def system():
        return python_system(
            "msd", {"mass": lambda: Mass("mass"), "spring": lambda: _HeapNoter("spring")},
            [("mass.x", "spring.x"), ("mass.v", "spring.v"), ("spring.F", "mass.F")], stop=0.02, step=0.001,
            parameters={"mass.m": 1.0, "mass.x0": 0.1})

    assert gc.get_freeze_count() == 0
    _HeapNoter.frozen = []
    simulate(system(), real_time=4.0, rt_priority=0)
    assert len(_HeapNoter.frozen) == 20 and min(_HeapNoter.frozen) > 1000  # this process's whole heap
    assert gc.get_freeze_count() == 0 and gc.isenabled()
    _HeapNoter.frozen = []
    simulate(system())  # unpaced: as fast as it can, nothing to protect
    assert _HeapNoter.frozen == [0] * 20
