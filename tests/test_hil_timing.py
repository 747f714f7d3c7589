"""Velocity estimation from counts and the real-time loop clock."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from hil.matrix import RAD_PER_COUNT, rad_to_counts
from hil.realtime import RealTimeClock
from hil.velocity import EncoderVelocity


def test_velocity_of_a_constant_speed_within_quantisation() -> None:
    h, speed = 1e-3, 1.3  # rad/s
    est = EncoderVelocity(h, cutoff_hz=50.0)
    for k in range(400):
        est.update(rad_to_counts(speed * k * h))
    # one count per cycle is 0.087 rad/s; the 50 Hz filter averages over ~3 cycles
    assert est.velocity == pytest.approx(speed, abs=0.3 * RAD_PER_COUNT / h)
    assert est.angle == pytest.approx(speed * 399 * h, abs=RAD_PER_COUNT / 2)


def test_stated_delay_matches_a_sine_response() -> None:
    h, w = 1e-3, 2 * math.pi * 5.0  # 5 Hz, well below the cutoff
    est = EncoderVelocity(h, cutoff_hz=100.0, rad_per_count=1e-9)  # quantisation negligible
    t = np.arange(4000) * h
    v = np.array([est.update(round(math.sin(w * tk) / 1e-9))[1] for tk in t])
    late = t > 1.0
    # the estimate equals the true velocity `delay` seconds back (first order in w*delay)
    delayed = w * np.cos(w * (t - est.delay))
    assert np.max(np.abs(v[late] - delayed[late])) < 0.01 * w
    assert np.max(np.abs(v[late] - w * np.cos(w * t[late]))) > 0.04 * w  # and not zero delay
    assert est.delay == pytest.approx(0.5e-3 + 1 / (2 * math.pi * 100.0))


def test_lost_frame_uses_elapsed_cycles() -> None:
    est = EncoderVelocity(1e-3, cutoff_hz=1e6)  # practically no filtering
    est.update(0)
    est.update(200, cycles=2)
    assert est.velocity == pytest.approx(100 * RAD_PER_COUNT / 1e-3, rel=1e-3)


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def idle(self, timeout: float) -> None:
        self.now += timeout if timeout > 0 else 1e-6


def test_absolute_deadlines_do_not_drift() -> None:
    fake = FakeClock()
    clock = RealTimeClock(1e-3, clock=fake)
    clock.start()
    for k in range(1, 1001):
        fake.now += 0.4e-3  # work
        assert clock.wait(fake.idle) == 0
        assert fake.now == pytest.approx(k * 1e-3, abs=2e-6)
    stats = clock.stats()
    assert stats.overruns == 0 and stats.median == pytest.approx(1e-3, abs=2e-6)


def test_overrun_skips_missed_deadlines_without_catch_up() -> None:
    fake = FakeClock()
    clock = RealTimeClock(1e-3, clock=fake)
    clock.start()
    clock.wait(fake.idle)  # at 1 ms
    fake.now += 3.5e-3  # a long cycle: deadlines at 2, 3, 4 ms missed
    assert clock.wait(fake.idle) == 2
    assert clock.overruns == 1 and clock.skipped == 2
    wake = []
    for _ in range(3):
        clock.wait(fake.idle)
        wake.append(fake.now)
    # next cycles run at 5, 6, 7 ms: one period apart, no burst
    assert np.allclose(np.diff([4.5e-3, *wake]), [0.5e-3, 1e-3, 1e-3], atol=2e-6)


# the 1 kHz clock on the wall clock, in the parallel part: what it asserts (every deadline met or
# skipped, none early, 0.3 s at least) holds under any load; the period figures are a benchmark's
def test_real_clock_at_1khz() -> None:
    clock = RealTimeClock(1e-3)
    clock.start()
    for _ in range(300):
        clock.wait()
    stats = clock.stats()
    # properties that hold under any load (the median period is a figure of
    # benchmarks/timing_figures.py: on a loaded machine a cycle may be late, by any amount):
    # every deadline is met or skipped, never run twice, and no cycle starts before its deadline
    assert stats.cycles == 300 and clock.index == 1 + 300 + clock.skipped
    assert min(clock._lateness) >= 0.0
    assert clock._wakes[-1] - clock._wakes[0] >= 0.3 - 1e-9
    assert any("p99" in line for line in stats.lines())


def test_realtime_scheduling_reports_instead_of_failing() -> None:
    # in a child process: SCHED_FIFO / mlockall must not stay on the test runner
    code = ("import os; from hil.realtime import try_realtime_scheduling, restore_scheduling; "
            "lines = try_realtime_scheduling(sched_fifo=True, priority=10, lock_memory=True); "
            "print(lines); restore_scheduling(); print(os.sched_getscheduler(0) == os.SCHED_OTHER)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines, restored = out.stdout.strip().splitlines()
    assert "SCHED_FIFO" in lines and "mlockall" in lines
    assert restored == "True"
