"""`hdtsim scan` start-up: seconds from process start to the first LIDAR pulse cast (warm caches).

    HDTSIM_CACHE=DIR .venv/bin/python benchmarks/bench_scan_startup.py [SCENARIO] [--repeat 5] [--profile N] [--phases]

Each repeat runs `hdtsim scan SCENARIO --out TMP --overwrite` in a fresh interpreter (the target
cache, the numba cache and the Dr.Jit kernel cache warm: one untimed run first) and records the
wall time from the process's start (its kernel start time) to the entry of lidarsim.scan.simulate_scan,
the loop that casts the pulses: imports, the scenario, the cached target, the trajectory and the
Mitsuba scene are all before it. Prints the median and range, the load average, and with --profile
the largest cumulative entries of a cProfile of that start-up. With --phases, the process CPU
seconds of each phase up to the first cast, median over the repeats: the interpreter and numpy, the
CLI's imports, the scan command's module imports, the scenario (its validation and the sled.trajectory
import of the track check), the cached target, the exact trajectory, the Mitsuba scene (Mitsuba's
import and variant set-up included). Issue 16's target: <= 0.5 s.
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


_PHASES = r"""
import sys, time, json
T = [("interpreter", time.process_time())]
def mark(n): T.append((n, time.process_time()))
import numpy; mark("numpy")
from hdtsim.campaign import cli; mark("import cli")
import hdtsim.campaign.scenario as S, hdtsim.campaign.runner as R, hdtsim.lidarsim.simulate as L
mark("import scan modules")
def wrap_fn(mod, name, label):
    f = getattr(mod, name)
    def g(*a, **k):
        mark("(" + label + ")"); r = f(*a, **k); mark(label); return r
    setattr(mod, name, g)
def wrap_prop(cls, name, label):
    f = getattr(cls, name).fget
    def g(self):
        if getattr(self, "_" + name) is None:
            if name == "motion":
                self.target
            mark("(" + label + ")"); r = f(self); mark(label); return r
        return f(self)
    setattr(cls, name, property(g))
wrap_fn(S, "load_scenario", "scenario")
wrap_prop(R.RunContext, "target", "target (cached)")
wrap_prop(R.RunContext, "motion", "trajectory")
wrap_fn(L, "scene_geometry", "scene (Mitsuba)")
_ss = L.simulate_scan
def ss(*a, **k):
    if T[-1][0] != "first cast":
        mark("pulse schedule, set-up")
        T.append(("first cast", time.process_time()))
        print("BENCH_PHASES " + json.dumps(T), file=sys.stderr, flush=True)
    return _ss(*a, **k)
L.simulate_scan = ss
sys.argv = ["hdtsim"] + sys.argv[1:]
try:
    cli.main()
except SystemExit:
    pass
"""


def phases_once(scenario: str, out: Path) -> dict[str, float]:
    """CPU seconds per phase of one `hdtsim scan` start-up (the gaps between phases, "(...)", are
    added to the phase that follows)."""
    res = subprocess.run([sys.executable, "-c", _PHASES, "scan", scenario, "--out", str(out), "--overwrite", "--quiet"],
                         capture_output=True, text=True)
    line = next((ln for ln in res.stderr.splitlines() if ln.startswith("BENCH_PHASES ")), None)
    if line is None:
        raise SystemExit(f"the scan failed:\n{res.stdout}\n{res.stderr}")
    marks = json.loads(line.split(" ", 1)[1])
    out_d: dict[str, float] = {"interpreter": marks[0][1]}
    prev, pending = marks[0][1], 0.0
    for name, c in marks[1:]:
        if name.startswith("("):
            pending += c - prev
        elif name != "first cast":
            out_d[name] = out_d.get(name, 0.0) + pending + c - prev
            pending = 0.0
        prev = c
    out_d["total to the first cast"] = marks[-1][1]
    return out_d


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
    ap.add_argument("--phases", action="store_true", help="CPU seconds per start-up phase (median of --repeat)")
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
        if args.phases:
            runs_p = [phases_once(args.scenario, out) for _ in range(args.repeat)]
            print(f"CPU seconds per phase, median of {args.repeat} (load {os.getloadavg()[0]:.2f}):")
            for k in runs_p[0]:
                vals = [r.get(k, 0.0) for r in runs_p]
                print(f"  {k:26s} {statistics.median(vals):6.3f}  [{min(vals):.3f}-{max(vals):.3f}]")
        if args.profile:
            _, err = run_once(args.scenario, out, args.profile)
            print("\n".join(ln for ln in err.splitlines() if not ln.startswith("BENCH_STARTUP ")))


if __name__ == "__main__":
    main()
