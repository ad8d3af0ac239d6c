"""Campaign benchmark: cases per minute with 1 and 2 workers (and their ratio), and the per-case
overhead of the Dask path against the local process pool.

    .venv/bin/python benchmarks/bench_campaign.py [--cases 8] [--trivial 40]

Two workloads on the `small` scenario, target stage only (what runs on any machine):
  build:   N cases, each a distinct hemisphere radius, so every case builds its own CAD target
           (OCC + tessellation + STEP, a few seconds of CPU each; --no-prewarm): throughput and scaling.
  trivial: M Monte Carlo repetitions of one cached target (survey draws only, ~50 ms each): the framework's cost per
           case, local pool vs Dask LocalCluster, both with 2 workers.
Each run uses a fresh target cache (build) or a pre-built one (trivial); figures in docs/campaigns.md.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def _campaign(tmp: Path, name: str, axes: list[dict], reps: int = 1) -> Path:
    import yaml

    p = tmp / f"campaign_{name}.yaml"
    p.write_text(yaml.safe_dump({"name": name, "base": "small", "seed": 1, "repetitions": reps,
                                 "stages": ["target"], "sweep": {"axes": axes}}))
    return p


def _timed(file: Path, out: Path, **kw) -> dict:
    from hdtsim.campaign.executor import run_campaign
    from hdtsim.campaign.sweep import load_and_expand

    exp = load_and_expand(file)
    stamps: list[float] = []
    t0 = time.perf_counter()
    s = run_campaign(exp, out, progress=lambda e, r, s: stamps.append(time.perf_counter()) if e in ("ok", "failed")
                     else None, **kw)
    wall = time.perf_counter() - t0
    assert s.n_failed == 0, [r["error"] for r in s.failed]
    n = s.n_cases
    steady = (n - 1) / (stamps[-1] - stamps[0]) * 60 if n > 1 and stamps[-1] > stamps[0] else float("nan")
    work = sum(r["elapsed_s"] or 0.0 for r in s.rows)
    return {"cases": n, "wall_s": wall, "cases_per_min": n / wall * 60, "steady_cases_per_min": steady,
            "first_case_after_s": stamps[0] - t0, "mean_case_s": work / n}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=8, help="cases of the build workload")
    ap.add_argument("--trivial", type=int, default=40, help="cases of the trivial workload")
    args = ap.parse_args()
    res: dict = {"cpu_count": os.cpu_count()}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        radii = [round(0.6 + 0.02 * i, 3) for i in range(args.cases)]
        build = _campaign(tmp, "build", [{"path": "target.hemispheres.0.radius_m", "values": radii}])
        for w in (1, 2):
            os.environ["HDTSIM_CACHE"] = str(tmp / f"cache_build_w{w}")  # every target built afresh
            res[f"build_w{w}"] = _timed(build, tmp / f"build_w{w}", workers=w, prewarm=False)
        res["build_speedup_2_over_1"] = res["build_w2"]["cases_per_min"] / res["build_w1"]["cases_per_min"]

        os.environ["HDTSIM_CACHE"] = str(tmp / "cache_trivial")
        trivial = _campaign(tmp, "trivial", [], reps=args.trivial)  # one target, M seeds
        from hdtsim.campaign.executor import prewarm_target
        from hdtsim.campaign.sweep import load_and_expand

        prewarm_target(load_and_expand(trivial).cases[0].config["target"])
        for w in (1, 2):
            res[f"trivial_local_w{w}"] = _timed(trivial, tmp / f"trivial_local_w{w}", workers=w)
        res["trivial_dask_w2"] = _timed(trivial, tmp / "trivial_dask_w2", workers=2, scheduler="local")
        loc, dsk = res["trivial_local_w2"], res["trivial_dask_w2"]
        res["dask_startup_extra_s"] = dsk["first_case_after_s"] - loc["first_case_after_s"]
        # per case, in steady state, 2 workers: time per case of each path, and the difference
        res["local_per_case_s"] = 60 / loc["steady_cases_per_min"] * 2
        res["dask_per_case_s"] = 60 / dsk["steady_cases_per_min"] * 2
        res["dask_overhead_per_case_s"] = res["dask_per_case_s"] - res["local_per_case_s"]
        res["dask_overhead_per_case_wall_s"] = (dsk["wall_s"] - loc["wall_s"]) / args.trivial
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
