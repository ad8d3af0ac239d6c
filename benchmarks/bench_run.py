"""Whole-run benchmark: wall time, CPU time and peak memory of `hdtsim run hdt1b`, by stage.

    .venv/bin/python benchmarks/bench_run.py [SCENARIO] [--warm] [--repeat N] [--out DIR]

Runs every stage in-process (as `hdtsim run` does) into a run directory, sampling the process's
resident memory every 50 ms. By default the target cache is cold (a temporary HDTSIM_CACHE, so the
target stage builds the CAD). With --warm the target is built into that cache first, untimed, so
the timed run is the warm case a campaign worker sees (target cached; numba and Dr.Jit kernel caches
are the user's, warm after one run). --repeat N runs the case N times in the same process (the first
pays the imports, later ones show a worker's steady state); --out keeps the (last) run directory.
CPU time is the process's (all threads) and its finished children's (the validate stage draws its
figures in forked workers when two CPUs are idle, else in this process: validation.html.figure_workers);
on a shared machine state its load with the figures.
"""
from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import tempfile
import threading
import time
from pathlib import Path

import psutil


class RssSampler:
    def __init__(self, period_s: float = 0.05):
        self.proc = psutil.Process()
        self.period_s = period_s
        self.peak = 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, self.proc.memory_info().rss)
            time.sleep(self.period_s)

    def __enter__(self):
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self.proc.memory_info().rss)


def warm_target_cache(sc) -> float:
    """Build the scenario's target into the cache (untimed by the caller's table); returns seconds."""
    from hdtsim.targets.build import ensure_cached

    t0 = time.perf_counter()
    ensure_cached(sc.target)
    return time.perf_counter() - t0


def cpu_s() -> float:
    """CPU seconds of this process (all threads) and of its finished children (forked figure workers)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def run_case(sc, out: Path) -> tuple[float, float]:
    """All stages of one case into `out`, printing one row per stage; returns (wall, cpu) totals."""
    from hdtsim.campaign import runner
    from hdtsim.core.rundir import RunDir

    if out.exists():
        shutil.rmtree(out)
    run = RunDir(out).create()
    ctx = runner.RunContext(sc, run)
    print(f"{'stage':10s} {'wall s':>8s} {'cpu s':>8s} {'peak RSS MiB':>13s}")
    total_wall = total_cpu = 0.0
    for st in runner.STAGES:
        c0 = cpu_s()
        t0 = time.perf_counter()
        with RssSampler() as rss:
            ctx.extra.update(st.fn(ctx) or {})
        wall, cpu = time.perf_counter() - t0, cpu_s() - c0
        ctx.timings_s[st.name] = wall
        total_wall += wall
        total_cpu += cpu
        print(f"{st.name:10s} {wall:8.2f} {cpu:8.2f} {rss.peak / 2**20:13.0f}")
    run.write_manifest(config=sc.to_dict(), seed=sc.seed, stage="run", timings_s=ctx.timings_s,
                       extra={"stages_run": [s.name for s in runner.STAGES], **ctx.extra})
    print(f"{'total':10s} {total_wall:8.2f} {total_cpu:8.2f}   (peak RSS {psutil.Process().memory_info().rss / 2**20:.0f} "
          f"MiB now; target: warm hdt1b <= 8 s)")
    return total_wall, total_cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="hdt1b")
    ap.add_argument("--warm", action="store_true", help="build the target into the cache first (untimed)")
    ap.add_argument("--repeat", type=int, default=1, help="cases to run in this process")
    ap.add_argument("--out", type=Path, default=None, help="keep the last run directory here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["HDTSIM_CACHE"] = str(Path(tmp) / "cache")
        from hdtsim.campaign.scenario import load_scenario

        sc = load_scenario(args.scenario)
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, load average "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; scenario {args.scenario}"
              f"{', warm target cache' if args.warm else ', cold target cache'}")
        if args.warm:
            print(f"(target cache warmed in {warm_target_cache(sc):.1f} s, untimed)")
        for i in range(args.repeat):
            if args.repeat > 1:
                print(f"-- case {i + 1} of {args.repeat}")
            out = args.out if args.out is not None and i == args.repeat - 1 else Path(tmp) / f"run{i}"
            run_case(sc, out)


if __name__ == "__main__":
    main()
