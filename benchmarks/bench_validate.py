"""The validate stage's cost, by part and by figure (issue 16): wall and CPU seconds, medians of repeats.

    .venv/bin/python benchmarks/bench_validate.py RUN [--repeat N] [--stage-only]

RUN is a finished run directory (e.g. `hdtsim run hdt1b --out RUN`); it is copied, without its
validation/, into a temporary directory and graded there (RUN is not touched). Printed, with the
machine and its load average (a shared machine: compare CPU seconds):
  - the imports the stage pays (validation.validate, validation.report; once, first);
  - validate_run (the grading: metrics only) and each figure job of the report drawn on its own, here,
    serially (wall, CPU, PNG size; the hazard maps are one job, a figure redrawn for each trajectory),
    then their sum;
  - the whole stage (validation.stage.validate_and_report: metrics.json, report.html, figures/*.png)
    with the figures drawn in forked workers (one per CPU; the stage's default where a CPU is free)
    and drawn here, one after the other (workers=1), the two modes interleaved: wall and CPU including the
    workers' (--stage-only: this alone).
It uses only the validation package's public functions, so the same file measures an older tree:
`PYTHONPATH=OTHER_TREE python benchmarks/bench_validate.py RUN` (its "before" figures, docs/metrics.md
"Speed (issue 16)").
"""
from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path


def cpu_s() -> float:
    """CPU seconds of this process and of its finished children (the forked figure workers)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def timed(fn):
    c0, t0 = cpu_s(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0, cpu_s() - c0


def copy_run(src: Path, dst: Path) -> None:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst, ignore=lambda d, names: ["validation"] if Path(d) == src else [])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="a finished run directory (not modified)")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of each measurement (median printed)")
    ap.add_argument("--stage-only", action="store_true", help="only the whole stage, forked and serial")
    args = ap.parse_args()
    if not (args.run / "manifest.json").is_file():
        raise SystemExit(f"error: {args.run}: not a finished run directory (no manifest.json)")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; run {args.run}; median of {args.repeat}")

    def _imports():
        import hdtsim.validation.report  # noqa: F401  (matplotlib, the figures)
        import hdtsim.validation.validate  # noqa: F401

    _, w, c = timed(_imports)
    print(f"{'imports (validate, report)':34s} wall {w:6.2f}  cpu {c:6.2f}")

    import hdtsim.validation.html as H
    from hdtsim.campaign.scenario import Scenario
    from hdtsim.core.rundir import RunDir
    from hdtsim.validation.report import build_report
    from hdtsim.validation.stage import _clean, validate_and_report
    from hdtsim.validation.validate import validate_run
    from hdtsim.validation.verdicts import judge

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp) / "run"
        copy_run(args.run, work)
        run = RunDir(work)
        manifest = run.read_manifest()
        sc = Scenario.model_validate(manifest["config"])
        hz = sc.pipeline.hazards

        def grade():
            return validate_run(run, roughness_threshold_m=getattr(hz, "roughness_threshold_m", 0.5),
                                slope_threshold_deg=getattr(hz, "slope_threshold_deg", 15.0))

        jobs: list = []
        if not args.stage_only:
            grade()  # first call: file cache and lazy imports, untimed
            runs = [timed(grade) for _ in range(args.repeat)]
            val = runs[-1][0]
            print(f"{'validate_run (grading)':34s} wall {statistics.median(r[1] for r in runs):6.2f}  "
                  f"cpu {statistics.median(r[2] for r in runs):6.2f}")
            val.metrics["verdicts"] = judge(_clean(val.metrics), sc.to_dict(), None).to_json()

            queue = H.HtmlReport.render_figures
            slot = getattr(H, "FigureSlot", ())  # a series of figures drawn by one job (this tree; not older ones)

            def _collect(self, workers=None):
                for p in self.parts:
                    job = p.job if slot and isinstance(p, slot) else p if isinstance(p, H.FigureJob) else None
                    if job is not None and not any(j is job for j in jobs):
                        jobs.append(job)

            H.HtmlReport.render_figures = _collect
            try:
                build_report(val, {**manifest, "config": sc.to_dict()})
            finally:
                H.HtmlReport.render_figures = queue
            draw = [getattr(j, "render", getattr(j, "png", None)) for j in jobs]
            draw[0]()  # the first figure of a process pays font and mathtext caches: untimed
            tot_w = tot_c = 0.0
            n_fig = 0
            for job, fn in zip(jobs, draw):
                r = [timed(fn) for _ in range(args.repeat)]
                w, c = statistics.median(x[1] for x in r), statistics.median(x[2] for x in r)
                tot_w, tot_c = tot_w + w, tot_c + c
                pngs = r[-1][0] if isinstance(r[-1][0], list) else [r[-1][0]]
                n_fig += len(pngs)
                name = job.name if isinstance(job, H.FigureJob) else f"{job.names[0]} .. ({len(pngs)})"
                print(f"  figure {str(name):25s} wall {w:6.2f}  cpu {c:6.2f}  {sum(map(len, pngs)) / 1e3:7.1f} kB")
            print(f"{'  figures, sum (serial)':34s} wall {tot_w:6.2f}  cpu {tot_c:6.2f}  ({n_fig} figures)")

        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        modes = (("stage, figures in forked workers", min(cpus, 13)), ("stage, figures drawn here", 1))
        res: dict[str, list] = {label: [] for label, _ in modes}
        n_w = {}
        for _ in range(args.repeat):  # the two modes interleaved: a drifting load biases neither
            for label, workers in modes:
                default = H.figure_workers
                H.figure_workers = lambda n, _w=workers: min(_w, n)
                try:
                    n_w[label] = workers
                    shutil.rmtree(work / "validation", ignore_errors=True)
                    res[label].append(timed(lambda: validate_and_report(run, sc, manifest=manifest)))
                finally:
                    H.figure_workers = default
        for label, r in res.items():
            print(f"{label + f' ({n_w[label]})':34s} wall {statistics.median(x[1] for x in r):6.2f}  "
                  f"cpu {statistics.median(x[2] for x in r):6.2f}")
        print(f"load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}; the stage's own choice now: "
              f"{H.figure_workers(13)} process(es) for 13 figures")


if __name__ == "__main__":
    main()
