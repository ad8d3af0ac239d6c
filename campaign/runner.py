"""One run: the runner owns it. It builds the target (with its scene model) and the sled's motion
once, hands these objects to the stages, and writes the manifest last.

A stage is a callable `(ctx) -> dict`: it writes its files into `ctx.run`, reads what it needs from
the context (`ctx.target`, `ctx.motion`, `ctx.sled_run`, ...: each built on first use, once per run)
and returns what it wants recorded in the manifest's `extra`. No stage goes back to the scenario to
rebuild what the runner already holds. The scenario is validated before anything is written; a stage
that fails leaves the run without a manifest (incomplete), never a manifest that lies.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

from hdtsim.core.rundir import RunDir


class RunContext:
    """What the runner holds for one run. Every piece is computed on first use and kept:
    - target: targets.build.TargetBuildResult (analytic truth, document, mesh, scene model);
    - sled_run: sled.simulate.SledRun, set by the simulate stage;
    - motion: sled.simulate.ExactMotion (the sled run's, else built from the same seed stream);
    - led_t_s: the LED activation time (the sled run's timing, else the same rule);
    - results: what each stage returned in memory (lidar, digicam, process)."""

    def __init__(self, scenario, run: RunDir, use_cache: bool = True):
        self.scenario = scenario
        self.run = run
        self.use_cache = use_cache
        self.sled_run = None
        self.results: dict[str, Any] = {}
        self.timings_s: dict[str, float] = {}
        self.extra: dict[str, Any] = {}
        self._target = None
        self._motion = None

    def __getitem__(self, name: str) -> Any:
        """ctx["lidar"], ctx["digicam"], ctx["process"], ctx["validate"]: a stage's in-memory result;
        ctx["target"], ctx["sled"], ctx["motion"]: what the runner holds."""
        if name == "sled":
            return self.sled_run
        if name in ("target", "motion"):
            return getattr(self, name)
        return self.results[name]

    @property
    def target(self):
        if self._target is None:
            from hdtsim.targets.build import build_target_into_run

            sc = self.scenario
            self._target = build_target_into_run(sc.target, self.run, sc.seed, use_cache=self.use_cache)
        return self._target

    @property
    def motion(self):
        if self._motion is None:
            from hdtsim.sled.simulate import ExactMotion, exact_motion

            if self.sled_run is not None:
                self._motion = ExactMotion(self.sled_run.trajectory, self.sled_run.exact)
            else:
                self._motion = exact_motion(self.scenario.sled, self.target.truth, self.scenario.seed)
        return self._motion

    @property
    def led_t_s(self) -> float:
        if self.sled_run is not None:
            return float(self.sled_run.timing["led_activation_t_s"])
        from hdtsim.sled.simulate import led_activation_time_s

        return float(led_activation_time_s(self.scenario.instruments.timing, self.motion.trajectory))


def _stage_target(ctx: RunContext) -> dict[str, Any]:
    res = ctx.target
    return {"target_key": res.key, "target_cached": res.cached}


def _stage_simulate(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.sled.simulate import simulate_sled, write_sled_run

    sc = ctx.scenario
    res = simulate_sled(sc.sled, sc.instruments, ctx.target.truth, sc.seed)
    write_sled_run(ctx.run, res, sc.sled)
    ctx.sled_run = res
    ctx._motion = None
    return {"sled_facts": res.facts, "sled_events_s": dict(res.trajectory.events)}


def _stage_scan(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.lidarsim.simulate import scan_into_run

    m = ctx.motion
    lr, info = scan_into_run(ctx.scenario.lidar, ctx.run, ctx.target.scene, m.trajectory, m.alignment,
                             ctx.scenario.seed)
    ctx.results["lidar"] = lr
    return {"lidar": info}


def _stage_digicam(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.render.digicam import light_table
    from hdtsim.render.digicam_simulate import run_digicam

    sc, tres, m = ctx.scenario, ctx.target, ctx.motion
    res = run_digicam(sc.digicam, ctx.run, tres.scene, tres.truth, light_table(tres.truth, sc.target),
                      m.trajectory, m.alignment, ctx.led_t_s, sc.seed)
    ctx.results["digicam"] = res
    return {"digicam": {"seconds": res.seconds, "n_frames": res.n_frames, "led_frame": res.led_frame, **res.stats}}


def _stage_process(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.pipeline.process import process

    res = process(ctx.run, ctx.scenario.pipeline)
    ctx.results["process"] = res
    return {"process": res.to_json()}


def _stage_validate(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.validation.stage import validate_and_report

    m = validate_and_report(ctx.run, ctx.scenario, timings_s=dict(ctx.timings_s), extra=dict(ctx.extra))
    ctx.results["validate"] = m
    return {"validation": {"metrics": "validation/metrics.json", "report": "validation/report.html",
                           "n_true_hazards": m["hazards"].get("n_true")}}


@dataclass(frozen=True)
class Stage:
    name: str
    fn: Callable[[RunContext], dict[str, Any]]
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


def chosen_stages(stages: list[str] | None) -> list[Stage]:
    """The stages to run, in chain order: the chosen ones (default: all) and the stages they need."""
    known = stage_names()
    if stages is None:
        return list(STAGES)
    unknown = [s for s in stages if s not in known]
    if unknown:
        raise ValueError(f"unknown stages {unknown}; known: {known}")
    wanted = set(stages)
    for st in reversed(STAGES):  # close over prerequisites
        if st.name in wanted:
            wanted.update(st.needs)
    return [s for s in STAGES if s.name in wanted]


@dataclass
class RunResult:
    run: RunDir
    timings_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    context: RunContext | None = None


def run_scenario(scenario, out, stages: list[str] | None = None,
                 progress: Callable[[str], None] | None = None, use_cache: bool = True,
                 manifest_stage: str = "run") -> RunResult:
    """Run the chosen stages (default: all) in chain order, plus the stages they need; the manifest
    (stage `manifest_stage`) last."""
    from hdtsim.campaign.resources import check

    chosen = chosen_stages(stages)
    check(scenario, [s.name for s in chosen])  # refuse what the machine cannot hold, before writing
    run = RunDir(out).create()
    ctx = RunContext(scenario, run, use_cache)
    for st in chosen:
        if progress:
            progress(f"[{st.name}] {st.description} ...")
        t0 = time.perf_counter()
        extra = st.fn(ctx) or {}
        dt = time.perf_counter() - t0
        ctx.timings_s[st.name] = dt
        ctx.extra.update(extra)
        if progress:
            progress(f"[{st.name}] done in {dt:.1f} s")
    run.write_manifest(config=scenario.to_dict(), seed=scenario.seed, stage=manifest_stage,
                       timings_s=ctx.timings_s, extra={"stages_run": [s.name for s in chosen], **ctx.extra})
    return RunResult(run, ctx.timings_s, ctx.extra, ctx)
