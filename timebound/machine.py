"""How many threads a render under a deadline can count on.

Dr.Jit runs each kernel on a pool of threads, one per core, and a kernel
ends when its slowest thread does. When another process keeps a core busy,
the thread that shares its core gets a time slice now and then, and a
kernel, or each of the filter's short kernels, waits several milliseconds
for it: a misfit no deadline of 20 ms can absorb. Measured on a 2-core
machine with a second process busy on one core, 30 renders each: with two
threads, 2 renders of the Cornell box overshot a 20 ms budget (by up to
11.3 ms) and 2 of ``env-lit.xml`` a 50 ms one (by up to 12.7 ms); with one
thread, none overshot by more than 1.1 ms.

So before a render under a deadline, :func:`adapt_threads` reads how busy
the machine's cores were since its last reading (``/proc/stat``) less this
process's own CPU time, and gives Dr.Jit the cores the others left free
(never fewer than one, never more than it had at first). The cost models
are rescaled by the change, so that the next waves are sized for it.
"""

from __future__ import annotations

import os
import time

import drjit as dr

#: Shortest time between two readings (``/proc/stat`` counts in 10 ms ticks).
MIN_INTERVAL = 0.25

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_cores: int | None = None
_last: tuple | None = None
#: Whether the last :func:`adapt_threads` changed the thread count.
_changed = False


def _reading() -> tuple | None:
    """(wall seconds, CPU seconds the machine was busy, this process's CPU
    seconds), or None where ``/proc/stat`` cannot be read."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(v) for v in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    idle = ticks[3] + ticks[4]                # idle and waiting for I/O
    return time.perf_counter(), (sum(ticks) - idle) / _TICK, time.process_time()


def others_load() -> float | None:
    """Cores' worth of CPU time other processes used since the last call
    (None until two readings at least MIN_INTERVAL apart exist)."""
    global _last
    now = _reading()
    if now is None:
        return None
    if _last is None:
        _last = now
        return None
    wall = now[0] - _last[0]
    if wall < MIN_INTERVAL:
        return None
    busy, own = now[1] - _last[1], now[2] - _last[2]
    _last = now
    return max(0.0, (busy - own) / wall)


def adapt_threads(fixed: int | None = None) -> int:
    """Set Dr.Jit's thread count for the next render: ``fixed`` if given,
    else the cores other processes leave free. Returns the count."""
    from . import planner
    global _cores, _changed
    if _cores is None:
        _cores = dr.thread_count()
    current = dr.thread_count()
    _changed = False
    wanted = fixed
    if wanted is None:
        load = others_load()
        if load is None:
            return current
        wanted = min(_cores, max(1, round(_cores - load)))
    if wanted != current:
        dr.set_thread_count(wanted)
        # A kernel's time per lane scales with the threads it runs on.
        planner.rescale(current / wanted)
        _changed = True
    return wanted


def cores_changed() -> bool:
    """Whether the free cores changed at the last :func:`adapt_threads`:
    the time of work that runs its own threads on every core (OIDN's) is
    then not known until it has run under the new load. Rendered at 1 s
    after a core turned busy, the first render of each of three scenes
    ran OIDN 1.5-1.8 times its rescaled prediction, 15-63 ms past the
    deadline; with that render filtered instead, none of the 24 ended late.
    (A load that begins less than MIN_INTERVAL after the last reading is
    seen a render later: that render still plans on the old count.)"""
    return _changed
