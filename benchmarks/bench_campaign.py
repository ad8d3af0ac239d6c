"""Campaign benchmark: cases per minute with 1 and 2 workers (and their ratio), the per-case overhead of
the executor and of Dask, and the memory of a worker over many cases.

    .venv/bin/python benchmarks/bench_campaign.py [--cases 8] [--trivial 40]     # build + trivial
    .venv/bin/python benchmarks/bench_campaign.py --workload hdt1b --cases 6     # real cases, 1 and 2 workers
    .venv/bin/python benchmarks/bench_campaign.py --workload hdt1b --cases 4 --threads-per-worker 1
    .venv/bin/python benchmarks/bench_campaign.py --workload hdt1b --cases 2 --stage-cores  # cores by stage
    .venv/bin/python benchmarks/bench_campaign.py --workload rss --cases 50 [--stages target,simulate,scan]

Workloads:
  build:   N cases of the `small` scenario, target stage only, each a distinct hemisphere radius, so every
           case builds its own CAD target (OCC + tessellation + STEP; --no-prewarm): throughput and scaling.
  trivial: M Monte Carlo repetitions of one cached target (survey draws only, ~50 ms each): the framework's
           cost per case, local pool vs Dask LocalCluster, both with 2 workers.
  hdt1b:   N Monte Carlo repetitions of the whole hdt1b case (every stage, keep: metrics) with 1 and 2
           local workers, 2 local workers without the thread limit (--unlimited) and 2 Dask workers (--dask): steady-state throughput, its ratio, and
           per case the work (CPU seconds of the worker), the worker's idle gap between cases and the
           client's CPU (what the campaign process serialises).
  rss:     N repetitions of `small` (--stages, default all) in ONE worker: the worker's RSS after each case
           (no collection forced) and its peak, with the growth per case fitted over the second half.
Every result carries the load average before and after (the machine is shared: 2 cores here); figures
in docs/campaigns.md. Worker-side figures come from DIR/events.jsonl (executor.run_case: t_start, t_end,
cpu_s, rss_mb, peak_rss_mb).
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def _campaign(tmp: Path, name: str, axes: list[dict], reps: int = 1, base: str = "small",
              stages: list[str] | None = ("target",), keep: str = "all") -> Path:
    import yaml

    p = tmp / f"campaign_{name}.yaml"
    doc = {"name": name, "base": base, "seed": 1, "repetitions": reps, "keep": keep, "sweep": {"axes": axes}}
    if stages is not None:
        doc["stages"] = list(stages)
    p.write_text(yaml.safe_dump(doc))
    return p


def _events(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines() if x.strip()]


def _median(v: list[float]) -> float:
    v = sorted(v)
    return float("nan") if not v else (v[len(v) // 2] if len(v) % 2 else 0.5 * (v[len(v) // 2 - 1] + v[len(v) // 2]))


def _worker_figures(out: Path) -> dict:
    """From events.jsonl: per case the worker's CPU seconds, its time in run_case outside the run itself,
    and the idle gap of each worker between the end of one case and the start of its next (the
    executor's dispatch and result collection, as the worker sees it)."""
    ev = [e for e in _events(out) if e.get("t_start") is not None and not e.get("skipped")]
    by_pid: dict = {}
    for e in ev:
        by_pid.setdefault(e["pid"], []).append(e)
    gaps = []
    for lst in by_pid.values():
        lst.sort(key=lambda e: e["t_start"])
        gaps += [b["t_start"] - a["t_end"] for a, b in zip(lst, lst[1:])]
    wall = _median([e["t_end"] - e["t_start"] for e in ev])
    return {"workers_seen": len(by_pid), "median_case_cpu_s": _median([e["cpu_s"] for e in ev]),
            # steady-state throughput from the workers' own case times (first-to-last finish is biased
            # for a few cases on 2 workers, which finish in pairs)
            "cases_per_hour_from_case_wall": len(by_pid) * 3600 / wall if wall == wall and wall > 0 else float("nan"),
            "median_case_wall_s": _median([e["t_end"] - e["t_start"] for e in ev]),
            "median_run_case_extra_s": _median([e["t_end"] - e["t_start"] - (e["elapsed_s"] or 0) for e in ev]),
            "median_idle_gap_s": _median(gaps), "max_idle_gap_s": max(gaps) if gaps else float("nan"),
            "max_peak_rss_mb": max((e["peak_rss_mb"] for e in ev if e.get("peak_rss_mb") is not None),
                                   default=float("nan"))}


def _timed(file: Path, out: Path, **kw) -> dict:
    from hdtsim.campaign.executor import peak_rss_mb, run_campaign
    from hdtsim.campaign.sweep import load_and_expand

    exp = load_and_expand(file)
    stamps: list[float] = []
    load0 = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    s = run_campaign(exp, out, progress=lambda e, r, s: stamps.append(time.perf_counter()) if e in ("ok", "failed")
                     else None, **kw)
    wall, client_cpu = time.perf_counter() - t0, time.process_time() - c0
    assert s.n_failed == 0, [r["error"] for r in s.failed]
    n = s.n_cases
    steady = (n - 1) / (stamps[-1] - stamps[0]) * 60 if n > 1 and stamps[-1] > stamps[0] else float("nan")
    work = sum(r["elapsed_s"] or 0.0 for r in s.rows)
    return {"cases": n, "wall_s": wall, "cases_per_min": n / wall * 60, "steady_cases_per_min": steady,
            "first_case_after_s": stamps[0] - t0, "mean_case_s": work / n,
            "client_cpu_s": client_cpu, "client_cpu_per_case_s": client_cpu / n,
            "load_before": load0, "load_after": os.getloadavg()[0], "client_peak_rss_mb": peak_rss_mb(),
            **_worker_figures(out)}


def _stages_in_worker(task: dict) -> list[dict]:
    """In a campaign worker (spawned, initialised as the local pool does): one untimed hdt1b case (imports,
    caches), then `task["repeat"]` timed ones, each stage's wall and CPU seconds (all threads of this
    process; the worker forks nothing: validation.html.figure_workers draws here in a pool worker), from
    run_scenario's stage messages."""
    from hdtsim.campaign import executor as ex
    from hdtsim.campaign.runner import run_scenario
    from hdtsim.campaign.scenario import Scenario

    if task["threads"]:
        ex.limit_threads(task["threads"])  # Dr.Jit's too (run_case does this before a rendering case)
    sc = Scenario.model_validate(task["config"])
    out = []
    for k in range(task["repeat"] + 1):
        marks: list[tuple[str, float, float]] = []

        def say(msg: str) -> None:
            if msg.startswith("[") and msg.endswith("..."):
                marks.append((msg[1:msg.index("]")], time.perf_counter(), time.process_time()))

        run_scenario(sc, Path(task["root"]) / f"case{k}", overwrite=True, progress=say)
        marks.append(("end", time.perf_counter(), time.process_time()))
        if k:
            out.append({a[0]: {"wall_s": b[1] - a[1], "cpu_s": b[2] - a[2]} for a, b in zip(marks, marks[1:])})
    return out


def _stage_cores(tmp: Path, threads: int | None, repeat: int) -> dict:
    """Per stage of a warm hdt1b case in one campaign worker with `threads` compute threads (None: not
    limited): median wall, CPU and cores (CPU / wall)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from hdtsim.campaign.executor import init_local_worker, prewarm_target
    from hdtsim.campaign.scenario import Scenario

    sc = Scenario.model_validate(_load_scenario("hdt1b"))
    prewarm_target(sc.to_dict()["target"])
    load0 = os.getloadavg()[0]
    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=init_local_worker,
                             initargs=(os.getpid(), threads)) as pool:
        runs = pool.submit(_stages_in_worker, {"config": sc.to_dict(), "root": str(tmp / f"stages_t{threads}"),
                                               "threads": threads, "repeat": repeat}).result()
    res: dict = {}
    for st in runs[0]:
        w, c = _median([r[st]["wall_s"] for r in runs]), _median([r[st]["cpu_s"] for r in runs])
        res[st] = {"wall_s": round(w, 3), "cpu_s": round(c, 3), "cores": round(c / w, 2) if w > 0 else None}
    w = _median([sum(v["wall_s"] for v in r.values()) for r in runs])
    c = _median([sum(v["cpu_s"] for v in r.values()) for r in runs])
    res["case"] = {"wall_s": round(w, 3), "cpu_s": round(c, 3), "cores": round(c / w, 2)}
    return {"threads": threads, "repeat": repeat, "load_before": load0, "load_after": os.getloadavg()[0],
            "stages": res}


def _load_scenario(name: str) -> dict:
    from hdtsim.campaign.scenario import load_scenario

    return load_scenario(name).to_dict()


def _hdt1b(tmp: Path, n: int, dask: bool, unlimited: bool, threads="auto") -> dict:
    """N Monte Carlo hdt1b cases at 1 and 2 local workers (and 2 Dask workers), target prebuilt.
    `threads`: each worker's compute threads at both worker counts ('auto': the executor's default, no
    limit for one worker and the cores shared out for two; an int: that many for both, the scaling of
    the worker count alone)."""
    from hdtsim.campaign.executor import prewarm_target
    from hdtsim.campaign.sweep import load_and_expand

    file = _campaign(tmp, "hdt1b", [], reps=n, base="hdt1b", stages=None, keep="metrics")
    prewarm_target(load_and_expand(file).cases[0].config["target"])
    res: dict = {"threads_per_worker": threads}
    for w in (1, 2):
        res[f"hdt1b_local_w{w}"] = _timed(file, tmp / f"hdt1b_w{w}", workers=w, threads=threads)
    if unlimited:  # 2 workers, each with numba's and Dr.Jit's default thread pools (one thread per core)
        res["hdt1b_local_w2_threads_unlimited"] = _timed(file, tmp / "hdt1b_w2_unlim", workers=2, threads=None)
    if dask:
        res["hdt1b_dask_w2"] = _timed(file, tmp / "hdt1b_dask_w2", workers=2, scheduler="local")
    a, b = res["hdt1b_local_w1"], res["hdt1b_local_w2"]
    res["hdt1b_steady_speedup_2_over_1"] = b["steady_cases_per_min"] / a["steady_cases_per_min"]
    res["hdt1b_case_wall_speedup_2_over_1"] = b["cases_per_hour_from_case_wall"] / a["cases_per_hour_from_case_wall"]
    res["hdt1b_wall_speedup_2_over_1"] = b["cases_per_min"] / a["cases_per_min"]
    res["hdt1b_cases_per_hour"] = {k: v["steady_cases_per_min"] * 60 for k, v in res.items() if isinstance(v, dict)}
    return res


def _rss(tmp: Path, n: int, stages: list[str] | None) -> dict:
    """N small cases in one worker: RSS after each case, peak, and the growth per case (second half)."""
    import numpy as np

    from hdtsim.campaign.executor import prewarm_target
    from hdtsim.campaign.sweep import load_and_expand

    file = _campaign(tmp, "rss", [], reps=n, stages=stages, keep="metrics")
    prewarm_target(load_and_expand(file).cases[0].config["target"])
    out = tmp / "rss_w1"
    t = _timed(file, out, workers=1)
    ev = sorted((e for e in _events(out) if e.get("rss_mb") is not None), key=lambda e: e["t_start"])
    rss = np.array([e["rss_mb"] for e in ev])
    half = len(rss) // 2
    slope = float(np.polyfit(np.arange(half, len(rss)), rss[half:], 1)[0]) if len(rss) - half >= 2 else float("nan")
    return {"rss": {**t, "stages": stages or "all", "rss_after_case_mb": [round(float(x), 1) for x in rss],
                    "peak_rss_mb": [round(e["peak_rss_mb"], 1) for e in ev],
                    "growth_mb_per_case_second_half": slope,
                    "rss_last_minus_case2_mb": float(rss[-1] - rss[min(1, len(rss) - 1)])}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=8, help="cases of the build workload")
    ap.add_argument("--trivial", type=int, default=40, help="cases of the trivial workload")
    ap.add_argument("--workload", choices=["build+trivial", "hdt1b", "rss"], default="build+trivial")
    ap.add_argument("--dask", action="store_true", help="hdt1b: also 2 Dask LocalCluster workers")
    ap.add_argument("--unlimited", action="store_true",
                    help="hdt1b: also 2 local workers without the per-worker thread limit")
    ap.add_argument("--stages", default=None, help="rss: comma-separated stages (default: every stage)")
    ap.add_argument("--threads-per-worker", type=int, default=None,
                    help="hdt1b: each worker's numba/Dr.Jit threads at 1 AND 2 workers (default: the executor's "
                         "'auto': no limit for one worker, the cores shared out for two)")
    ap.add_argument("--stage-cores", action="store_true",
                    help="hdt1b: instead, each stage's wall/CPU/cores in one campaign worker, threads not "
                         "limited and limited to 1 (--cases warm cases each)")
    args = ap.parse_args()
    res: dict = {"cpu_count": os.cpu_count(), "workload": args.workload}
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_TMP")) as td:
        tmp = Path(td)
        if args.workload == "hdt1b" and args.stage_cores:
            res["stage_cores"] = [_stage_cores(tmp, t, args.cases) for t in (None, 1)]
            print(json.dumps(res, indent=2))
            return
        if args.workload == "hdt1b":
            threads = "auto" if args.threads_per_worker is None else (args.threads_per_worker or None)
            res.update(_hdt1b(tmp, args.cases, args.dask, args.unlimited, threads))
            print(json.dumps(res, indent=2))
            return
        if args.workload == "rss":
            res.update(_rss(tmp, args.cases, args.stages.split(",") if args.stages else None))
            print(json.dumps(res, indent=2))
            return
        if args.cases > 0:  # --cases 0: the trivial workload only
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
        # load-insensitive: CPU seconds per case in the worker (the case itself plus run_case's own work)
        # and in the client (scheduling, result collection, results.parquet snapshots, events.jsonl)
        for k in ("trivial_local_w2", "trivial_dask_w2"):
            res[f"{k}_per_case_cpu_worker_s"] = res[k]["median_case_cpu_s"]
            res[f"{k}_per_case_cpu_client_s"] = res[k]["client_cpu_per_case_s"]
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
