"""One run: the stages of the chain in order, each writing into the run directory, the manifest last.

A stage is a callable `(scenario, run, ctx) -> dict`: it writes its files into the run directory,
may leave in-process objects in `ctx` for later stages (the analytic target, the sled run with its
exact trajectory, ...) so nothing is computed twice, and returns what it wants recorded in the
manifest's `extra`. The scenario is validated before anything is written; a stage that fails leaves
the run without a manifest (incomplete), never a manifest that lies.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

from hdtsim.core.rundir import RunDir


def _stage_target(scenario, run: RunDir, ctx: dict) -> dict[str, Any]:
    from hdtsim.targets.build import build_target_into_run

    res = build_target_into_run(scenario.target, run, scenario.seed)
    ctx["target"] = res
    return {"target_key": res.key, "target_cached": res.cached}


def _stage_simulate(scenario, run: RunDir, ctx: dict) -> dict[str, Any]:
    from hdtsim.sled.simulate import simulate_sled, write_sled_run

    res = simulate_sled(scenario.sled, scenario.instruments, ctx["target"].truth, scenario.seed)
    write_sled_run(run, res, scenario.sled)
    ctx["sled"] = res
    return {"sled_facts": res.facts, "sled_events_s": dict(res.trajectory.events)}


def _stage_scan(scenario, run: RunDir, ctx: dict) -> dict[str, Any]:
    from hdtsim.lidarsim.simulate import scan_into_run

    lr, info = scan_into_run(scenario, run, target=ctx.get("target"), sled_run=ctx.get("sled"))
    ctx["lidar"] = lr
    return {"lidar": info}


def _stage_digicam(scenario, run: RunDir, ctx: dict) -> dict[str, Any]:
    from hdtsim.render.digicam_simulate import run_digicam

    res = run_digicam(scenario, run, target=ctx.get("target"), sled_run=ctx.get("sled"))
    ctx["digicam"] = res
    return {"digicam": {"seconds": res.seconds}}


def _stage_process(scenario, run: RunDir, ctx: dict) -> dict[str, Any]:
    from hdtsim.pipeline.process import process

    res = process(run, scenario.pipeline)
    ctx["process"] = res
    return {"process": res.to_json()}


def _stage_validate(scenario, run: RunDir, ctx: dict) -> dict[str, Any]:
    from hdtsim.validation.stage import validate_and_report

    m = validate_and_report(run, scenario, timings_s=ctx.get("_timings_s"), extra=ctx.get("_extra"))
    return {"validation": {"metrics": "validation/metrics.json", "report": "validation/report.html",
                           "n_true_hazards": m["hazards"].get("n_true")}}


@dataclass(frozen=True)
class Stage:
    name: str
    fn: Callable[[Any, RunDir, dict], dict[str, Any]]
    description: str = ""
    needs: tuple[str, ...] = ()


STAGES: list[Stage] = [
    Stage("target", _stage_target, "CAD target, mesh, analytic truth, survey"),
    Stage("simulate", _stage_simulate, "sled trajectory, bench alignment, IMU, LDM, accelerometers, timing",
          ("target",)),
    Stage("scan", _stage_scan, "scanning LIDAR on Mitsuba: sensors/lidar.parquet", ("target",)),
    Stage("digicam", _stage_digicam, "digicam frames of the lights on Mitsuba: sensors/digicam/", ("target",)),
    Stage("process", _stage_process, "the detection chain on sensors/ only: products/ (trajectories, points, maps, "
          "sites)", ("simulate",)),
    Stage("validate", _stage_validate, "grading against exact truth: validation/metrics.json, report.html",
          ("simulate",)),
]


def stage_names() -> list[str]:
    return [s.name for s in STAGES]


@dataclass
class RunResult:
    run: RunDir
    timings_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    context: dict[str, Any] = field(default_factory=dict)


def run_scenario(scenario, out, stages: list[str] | None = None,
                 progress: Callable[[str], None] | None = None) -> RunResult:
    """Run the chosen stages (default: all) in chain order, plus the stages they need."""
    known = stage_names()
    if stages is not None:
        unknown = [s for s in stages if s not in known]
        if unknown:
            raise ValueError(f"unknown stages {unknown}; known: {known}")
        wanted = set(stages)
        for st in reversed(STAGES):  # close over prerequisites
            if st.name in wanted:
                wanted.update(st.needs)
    chosen = [s for s in STAGES if stages is None or s.name in wanted]
    run = RunDir(out).create()
    result = RunResult(run)
    for st in chosen:
        if progress:
            progress(f"[{st.name}] {st.description} ...")
        t0 = time.perf_counter()
        result.context["_timings_s"] = dict(result.timings_s)
        result.context["_extra"] = dict(result.extra)
        extra = st.fn(scenario, run, result.context) or {}
        dt = time.perf_counter() - t0
        result.timings_s[st.name] = dt
        result.extra.update(extra)
        if progress:
            progress(f"[{st.name}] done in {dt:.1f} s")
    run.write_manifest(config=scenario.to_dict(), seed=scenario.seed, stage="run",
                       timings_s=result.timings_s, extra={"stages_run": [s.name for s in chosen], **result.extra})
    return result
