"""Whole-run benchmark: wall time, CPU time and peak memory of `hdtsim run hdt1b`, by stage.

    .venv/bin/python benchmarks/bench_run.py [SCENARIO]

Runs every stage in-process (as `hdtsim run` does) into a temporary run directory with a cold target
cache, sampling the process's resident memory every 50 ms.
"""
from __future__ import annotations

import os
import platform
import sys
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


def main() -> None:
    scenario = sys.argv[1] if len(sys.argv) > 1 else "hdt1b"
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["HDTSIM_CACHE"] = str(Path(tmp) / "cache")
        from hdtsim.campaign import runner
        from hdtsim.campaign.scenario import load_scenario
        from hdtsim.core.rundir import RunDir

        sc = load_scenario(scenario)
        run = RunDir(Path(tmp) / "run").create()
        ctx = runner.RunContext(sc, run)
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores; scenario {scenario}")
        print(f"{'stage':10s} {'wall s':>8s} {'cpu s':>8s} {'peak RSS MiB':>13s}")
        total_wall = total_cpu = 0.0
        for st in runner.STAGES:
            c0 = time.process_time()
            t0 = time.perf_counter()
            with RssSampler() as rss:
                ctx.extra.update(st.fn(ctx) or {})
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            ctx.timings_s[st.name] = wall
            total_wall += wall
            total_cpu += cpu
            print(f"{st.name:10s} {wall:8.1f} {cpu:8.1f} {rss.peak / 2**20:13.0f}")
        print(f"{'total':10s} {total_wall:8.1f} {total_cpu:8.1f}   (budget: 5 minutes for hdt1b)")


if __name__ == "__main__":
    main()
