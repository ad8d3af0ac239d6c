"""How many CPUs this process may use now: the CPUs it may run on and those that every process leaves
idle at the moment (shared by validation/'s forked figures and pipeline/'s threads, issue 16)."""
from __future__ import annotations

import os


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask; the machine's count where there is none)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def idle_cpus(interval_s: float = 0.05) -> float | None:
    """CPUs left idle by every process over the next `interval_s` (this one sleeps meanwhile, so its
    own earlier work does not count, unlike the load average); None where it cannot be measured."""
    try:
        import time

        import psutil

        def idle_total():
            t = psutil.cpu_times()
            idle = t.idle + getattr(t, "iowait", 0.0)
            return idle, sum(t)

        i0, t0 = idle_total()
        time.sleep(interval_s)
        i1, t1 = idle_total()
        n = psutil.cpu_count() or 1
        return n * (i1 - i0) / (t1 - t0) if t1 > t0 else None
    except Exception:  # no psutil or no CPU accounting here: do not guess
        return None
