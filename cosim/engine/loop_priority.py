"""Real-time priority for the paced loop's thread (``cosim run --real-time``, ``--rt-priority``).

A 1 kHz loop at normal priority shares its cores with whatever else runs (a browser showing the
live console, a build): the kernel's fair scheduler lets such work delay the loop's wake-up by up
to a period, so the loop's period error grows with the machine's other work (docs/console.md,
measured).  A rig loop runs at a real-time priority for that reason (as a rig config's
``sched_fifo = true`` does).  :func:`loop_priority` asks for ``SCHED_FIFO`` for the calling thread
only (Linux applies the policy per thread), with ``SCHED_RESET_ON_FORK`` so that no process started
from the run (the results appender, the console's server, a unit's worker, a browser) inherits it,
and gives the previous policy back when the run ends.  Not permitted (no root, no ``CAP_SYS_NICE``,
no ``RLIMIT_RTPRIO``) is reported in one line, never fatal: the run goes on at normal priority.

The kernel's real-time throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % of each second by
default) keeps a run that cannot keep up from taking a whole core forever; the pacer sleeps until
shortly before each deadline, so a loop that keeps up leaves the core idle between steps.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

#: the default SCHED_FIFO priority of a paced loop (the rig configs' ``sched_fifo``: 80, below the
#: kernel's own watchdog threads at 99)
DEFAULT_PRIORITY = 80


#: what a valid priority is, for the messages of every caller (the API's and the command line's)
PRIORITY_RANGE = "0 (normal priority) or a SCHED_FIFO priority from 1 to 99"


def check_priority(priority: int) -> int:
    """``priority`` if it is 0 (normal priority) or a SCHED_FIFO priority 1..99, else ValueError."""
    if not isinstance(priority, int) or isinstance(priority, bool) or not 0 <= priority <= 99:
        raise ValueError(f"real-time priority {priority!r}: {PRIORITY_RANGE}")
    return priority


@contextmanager
def loop_priority(priority: int) -> Iterator[str]:
    """The calling thread at SCHED_FIFO ``priority`` inside the block; yields one line saying what
    happened ("" for priority 0: nothing asked)."""
    check_priority(priority)
    if priority == 0:
        yield ""
        return
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
        policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        yield (f"SCHED_FIFO priority {priority}: not permitted ({reason}); the loop runs at normal "
               "priority, where other work on the machine can delay its steps (root or CAP_SYS_NICE "
               "gives it; --rt-priority 0 does not ask)")
        return
    try:
        yield f"SCHED_FIFO priority {priority}: the loop's thread"
    finally:
        try:
            os.sched_setscheduler(0, before[0], os.sched_param(before[1]))
        except (PermissionError, OSError):
            pass
