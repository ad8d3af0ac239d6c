"""`hdtsim scan` start-up: seconds from process start to the first LIDAR pulse cast (warm caches).

    HDTSIM_CACHE=DIR .venv/bin/python benchmarks/bench_scan_startup.py [SCENARIO] [--repeat 5] [--profile]

Each repeat runs `hdtsim scan SCENARIO --out TMP --overwrite` in a fresh interpreter (the target
cache, the numba cache and the Dr.Jit kernel cache warm: one untimed run first) and records the
wall time from the process's start (its kernel start time) to the entry of lidarsim.scan.simulate_scan,
the loop that casts the pulses: imports, the scenario, the cached target, the trajectory and the
Mitsuba scene are all before it. Prints the median and range, the load average, and with --profile
the largest cumulative entries of a cProfile of that start-up. Issue 16's target: <= 0.5 s.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = r"""
import sys, time, json, os
T = {}
import hdtsim.lidarsim.scan as _scan
_orig = _scan.simulate_scan
def _timed(*a, **k):
    if "first_cast" not in T:
        T["first_cast"] = time.time()
        T["cpu"] = time.process_time()
        if PROF is not None:
            PROF.disable()
    return _orig(*a, **k)
_scan.simulate_scan = _timed
import hdtsim.lidarsim.simulate as _sim
_sim.simulate_scan = _timed
PROF = None
if os.environ.get("BENCH_PROFILE"):
    import cProfile
    PROF = cProfile.Profile()
    PROF.enable()
from hdtsim.campaign.cli import main
sys.argv = ["hdtsim"] + sys.argv[1:]
try:
    main()
except SystemExit:
    pass
import psutil
start = psutil.Process().create_time()
print("BENCH_STARTUP " + json.dumps({"first_cast_s": T["first_cast"] - start, "cpu_s": T["cpu"]}), file=sys.stderr)
if PROF is not None:
    import pstats
    pstats.Stats(PROF, stream=sys.stderr).sort_stats("cumulative").print_stats(int(os.environ["BENCH_PROFILE"]))
"""


def run_once(scenario: str, out: Path, profile: int = 0) -> tuple[dict, str]:
    env = dict(os.environ)
    if profile:
        env["BENCH_PROFILE"] = str(profile)
    res = subprocess.run([sys.executable, "-c", _CHILD, "scan", scenario, "--out", str(out), "--overwrite"],
                         env=env, capture_output=True, text=True)
    line = next((ln for ln in res.stderr.splitlines() if ln.startswith("BENCH_STARTUP ")), None)
    if line is None:
        raise SystemExit(f"the scan failed:\n{res.stdout}\n{res.stderr}")
    return json.loads(line.split(" ", 1)[1]), res.stderr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="hdt1b")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--profile", type=int, default=0, metavar="N", help="print the N largest cumulative entries")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        run_once(args.scenario, out)  # warm: target cache, kernel caches
        runs = [run_once(args.scenario, out)[0] for _ in range(args.repeat)]
        times = [r["first_cast_s"] for r in runs]
        cpu = [r["cpu_s"] for r in runs]
        print(f"machine: {os.cpu_count()} cores, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        print(f"hdtsim scan {args.scenario}: process start to the first pulse cast, median {statistics.median(times):.3f} s "
              f"[{min(times):.3f}-{max(times):.3f}] wall, {statistics.median(cpu):.3f} s [{min(cpu):.3f}-{max(cpu):.3f}] "
              f"CPU (the process's, all threads) over {args.repeat} runs (target: <= 0.5 s)")
        if args.profile:
            _, err = run_once(args.scenario, out, args.profile)
            print("\n".join(ln for ln in err.splitlines() if not ln.startswith("BENCH_STARTUP ")))


if __name__ == "__main__":
    main()
