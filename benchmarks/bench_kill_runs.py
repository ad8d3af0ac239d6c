"""Kill runs at random times and look at what they leave (issue 17, "run directories that cannot lie").

    .venv/bin/python benchmarks/bench_kill_runs.py [--trials 20] [--seed 0] [--stages target,simulate,scan]
                                                   [--work DIR] [--no-recover] [--json OUT.json]

A reference run of the `small` scenario with fast stages (default target+simulate+scan) is made
uninterrupted. Then each trial starts the same command and kills it with SIGKILL after a random delay
(uniform over [0, 1.1 x the reference's wall time]): even trials into a new --out, odd trials into an
--out that already holds a complete copy of the reference (the same configuration: the command adds
its stages to it, through a hard-link copy, and must leave the old run whole if killed). What is left
at --out is classified:

  complete_identical   manifest.json, no staging marker, every file identical to the reference
                       (timings and the run's own path masked, as /tmp/cmp_runs.py does) and the
                       manifest lists exactly the files on disk
  marked_incomplete    --out absent (or without a manifest) and OUT.partial/ left: visibly incomplete
  nothing              --out absent and no OUT.partial/ (killed before the staging directory existed)
  BAD                  anything else: a complete-looking run that differs from the reference, a
                       staging directory that looks complete, ...

With recovery (default), the command is then run again, uninterrupted, into the same --out: it must
take over a stale staging directory and end complete_identical. The bar: 0 BAD.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TIMING_KEYS = re.compile(r"^(timings?_s|seconds|.*_seconds|wall_s)$")


def _scrub(o):
    if isinstance(o, dict):
        return {k: _scrub(v) for k, v in o.items() if not TIMING_KEYS.match(k)}
    if isinstance(o, list):
        return [_scrub(v) for v in o]
    return o


def _content(p: Path, root: Path) -> str:
    data = p.read_bytes()
    if p.suffix == ".json":
        try:
            data = json.dumps(_scrub(json.loads(data)), sort_keys=True).replace(str(root), "<RUN>").encode()
        except ValueError:
            pass
    elif p.suffix == ".html":
        data = re.sub(rb"<h2>Timings</h2>.*?</table>", b"<TIMINGS>", data, flags=re.S)
    return hashlib.sha256(data).hexdigest()


def tree(root: Path) -> dict[str, str]:
    """Masked content hash of every file (dot-files included: nothing hidden may be left behind)."""
    return {p.relative_to(root).as_posix(): _content(p, root)
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != "manifest.json"}


def command(out: Path, stages: str) -> list[str]:
    return [sys.executable, "-m", "hdtsim", "run", "small", "--quiet", "--stages", stages, "--out", str(out)]


def classify(out: Path, ref: dict[str, str]) -> tuple[str, str]:
    partial = out.with_name(out.name + ".partial")
    if out.is_dir() and (out / "manifest.json").is_file() and not (out / ".hdtsim-partial.json").exists():
        got = tree(out)
        if got != ref:
            diff = sorted(k for k in set(got) | set(ref) if got.get(k) != ref.get(k))
            return "BAD", f"complete-looking run differs from the reference: {diff[:5]}"
        listed = set(json.loads((out / "manifest.json").read_text())["files"])
        on_disk = {k for k in got if not Path(k).name.startswith(".")}
        if listed != on_disk:
            return "BAD", f"manifest lists {sorted(listed ^ on_disk)[:5]} wrongly"
        return "complete_identical", ""
    if partial.exists():
        if (partial / "manifest.json").exists() and not (partial / ".hdtsim-partial.json").exists() \
                and not partial.name.endswith(".partial"):
            return "BAD", "staging directory looks complete"
        return "marked_incomplete", "OUT absent or incomplete, OUT.partial left" if not out.exists() else "OUT incomplete"
    if not out.exists():
        return "nothing", ""
    return "BAD", "OUT exists without a manifest and without a staging directory"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stages", default="target,simulate,scan")
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--no-recover", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="hdtsim-kill-"))
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, HDTSIM_CACHE=os.environ.get("HDTSIM_CACHE") or str(work / "cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    rng = random.Random(args.seed)

    ref_dir = work / "reference"
    shutil.rmtree(ref_dir, ignore_errors=True)
    subprocess.run(command(ref_dir, args.stages), cwd=ROOT, env=env, check=True, timeout=900)  # warms the cache
    shutil.rmtree(ref_dir)
    t0 = time.perf_counter()
    subprocess.run(command(ref_dir, args.stages), cwd=ROOT, env=env, check=True, timeout=900)
    t_ref = time.perf_counter() - t0
    ref = tree(ref_dir)
    print(f"reference: {len(ref)} files in {t_ref:.1f} s ({args.stages})", flush=True)

    counts: dict[str, int] = {}
    trials = []
    for i in range(args.trials):
        out = work / f"trial{i:02d}"
        shutil.rmtree(out, ignore_errors=True)
        shutil.rmtree(out.with_name(out.name + ".partial"), ignore_errors=True)
        mode = "existing" if i % 2 else "new"
        if mode == "existing":
            shutil.copytree(ref_dir, out)
        delay = rng.uniform(0.0, 1.1 * t_ref)
        proc = subprocess.Popen(command(out, args.stages), cwd=ROOT, env=env, start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            proc.wait(timeout=delay)
            killed = False
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            killed = True
        state, why = classify(out, ref)
        if mode == "existing" and state != "complete_identical":
            state, why = "BAD", f"the existing complete run was lost ({state} {why})"
        rec = {"trial": i, "mode": mode, "delay_s": round(delay, 2), "killed": killed, "state": state, "why": why}
        if not args.no_recover:
            r = subprocess.run(command(out, args.stages), cwd=ROOT, env=env, capture_output=True, text=True,
                               timeout=900)
            rstate, rwhy = classify(out, ref) if r.returncode == 0 else ("BAD", r.stderr[-300:])
            if out.with_name(out.name + ".partial").exists():
                rstate, rwhy = "BAD", "staging directory left after a completed command"
            rec.update(recovered=rstate, recovered_why=rwhy)
        counts[state] = counts.get(state, 0) + 1
        trials.append(rec)
        print(json.dumps(rec), flush=True)
    recovered = sum(1 for t in trials if t.get("recovered") == "complete_identical")
    summary = {"trials": args.trials, "reference_s": round(t_ref, 1), "stages": args.stages, "counts": counts,
               "killed": sum(t["killed"] for t in trials), "recovered_identical": None if args.no_recover else recovered,
               "bad": counts.get("BAD", 0) + (0 if args.no_recover else args.trials - recovered)}
    print(json.dumps(summary, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "trials": trials}, indent=1))
    return 1 if summary["bad"] else 0


if __name__ == "__main__":
    sys.exit(main())
