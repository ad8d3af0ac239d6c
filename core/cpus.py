"""How many CPUs this process may use now: the CPUs it may run on, its share of them as a campaign worker,
and those that every process leaves idle at the moment (shared by validation/'s forked figures, pipeline/'s
threads, render/'s frame-finishing threads and campaign/'s thread cap, issue 16)."""
from __future__ import annotations

import os
from typing import Sequence

# a campaign worker's share of the cores (set by campaign.executor.limit_threads; read here so that the
# stages need not import campaign/)
WORKER_THREADS_ENV = "HDTSIM_WORKER_THREADS"


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask: a container's or `taskset`'s share, not the
    host's core count; the machine's count where there is none)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def cpu_share() -> tuple[list[int], int]:
    """The CPUs this process may use (its affinity mask, else all of os.cpu_count()), and how many of them
    are its share: at most the worker thread cap HDTSIM_WORKER_THREADS when one is set (a campaign worker
    sharing the machine's cores with its siblings). Returns (cpu ids, share)."""
    try:
        ids = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        ids = list(range(os.cpu_count() or 1))
    share = len(ids)
    cap = os.environ.get(WORKER_THREADS_ENV, "").strip()
    if cap.isdigit() and int(cap) > 0:
        share = min(share, int(cap))
    return ids, share


def idle_cpus(interval_s: float = 0.05, cpu_ids: Sequence[int] | None = None) -> float | None:
    """CPUs left idle by every process over the next `interval_s`, counted over `cpu_ids` (the CPUs this
    process may run on; default: its affinity mask), not the whole host (this process sleeps meanwhile,
    so its own earlier work does not count, unlike the load average); None where it cannot be measured."""
    try:
        import time

        import psutil

        ids = cpu_share()[0] if cpu_ids is None else list(cpu_ids)

        def idle_total():
            per = psutil.cpu_times(percpu=True)
            sel = [per[i] for i in ids if i < len(per)] or per
            return sum(t.idle + getattr(t, "iowait", 0.0) for t in sel), sum(sum(t) for t in sel), len(sel)

        i0, t0, n = idle_total()
        time.sleep(interval_s)
        i1, t1, _ = idle_total()
        return n * (i1 - i0) / (t1 - t0) if t1 > t0 else None
    except Exception:  # no psutil or no CPU accounting here: do not guess
        return None
