"""Independent steps of the chain on threads (issue 16): how many threads, and running a list of
zero-argument jobs on them with each job's result, exception and seconds kept in the list's order.

Only what releases the GIL gains: the hazard maps' kernels are numba `nogil` and their remaining
numpy / LAPACK calls release it too. The count is the CPUs this process may use that are idle now
(`hdtsim.core.cpus`, the measurement validation/'s forked figures use), at most one per job and at
most the process's compute-thread cap: `numba.get_num_threads()`, which a campaign worker's
`--threads-per-worker` (campaign.executor.limit_threads) sets, and the worker's share of the cores
(`core.cpus.cpu_share`: numba's count is per thread, so a cap set on another thread of a Dask worker
does not reach the thread that runs the case), so each of two workers on two cores stays on its core. Fewer than two: the jobs run here, one after the other, as before. A job's result
does not depend on the thread that runs it (no shared state; the same operations on the same data),
so the products are the same either way.
"""
from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from hdtsim.core.cpus import cpu_share, idle_cpus


def thread_cap() -> int:
    """The compute threads this process may use: numba's thread count (a campaign worker's cap)."""
    import numba

    return max(1, int(numba.get_num_threads()))


def thread_workers(n_jobs: int) -> int:
    """Threads for `n_jobs` independent jobs: min(jobs, the CPU share (the usable CPUs, at most a campaign
    worker's share), the thread cap, idle CPUs rounded); 1 (run here) where that is under 2. Idle CPUs
    are measured only when the others allow 2 or more."""
    ids, share = cpu_share()  # the affinity mask, at most a campaign worker's share (HDTSIM_WORKER_THREADS)
    n = min(int(n_jobs), share, thread_cap())
    if n < 2:
        return 1
    idle = idle_cpus(cpu_ids=ids)
    if idle is not None:
        n = min(n, int(idle + 0.5))
    return n if n >= 2 else 1


@dataclass
class Outcome:
    value: Any = None
    error: BaseException | None = None
    seconds: float = 0.0  # wall seconds of the job itself

    def get(self) -> Any:
        """The job's value, or its exception raised here."""
        if self.error is not None:
            raise self.error
        return self.value


def timed(fn: Callable[[], Any]) -> Outcome:
    t0 = time.perf_counter()
    try:
        return Outcome(fn(), None, time.perf_counter() - t0)
    except Exception as exc:  # handed back in order: the caller raises it where the serial loop would
        return Outcome(None, exc, time.perf_counter() - t0)


def run_jobs(jobs: Sequence[Callable[[], Any]], workers: int) -> list[Outcome]:
    """Each job's Outcome, in the jobs' order; on `workers` threads (1: here, in order)."""
    if workers < 2 or len(jobs) < 2:
        return [timed(fn) for fn in jobs]
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="hdtsim-pipeline") as pool:
        return list(pool.map(timed, jobs))
