"""One run: the runner owns it. It builds the target (with its scene model) and the sled's motion
once, hands these objects to the stages, and writes the manifest last.

A stage is a callable `(ctx) -> dict`: it writes its files into `ctx.run`, reads what it needs from
the context (`ctx.target`, `ctx.motion`, `ctx.sled_run`, ...: each built on first use, once per run)
and returns what it wants recorded in the manifest's `extra`. No stage goes back to the scenario to
rebuild what the runner already holds. The scenario is validated before anything is written.

A run is written through its staging directory (core.rundir.StagedRun: `OUT.partial/`, locked, put in
place of OUT by one rename once the manifest is in it), so OUT is always either absent or complete; a
stage that fails, or a killed process, leaves OUT as it was. OUT may already hold a run only of the
same configuration (the scenario less its `pipeline:` section, and the seed): the new stages are added
to a hard-link copy of it; anything else is refused unless `overwrite` (replace it whole). Each
stage's inputs (path -> sha256) and outputs are recorded in the manifest (`stage_io`); a recorded
stage whose inputs are no longer the run's files is dropped with its outputs at the commit, so no
product of other inputs stays in a run.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from hdtsim.core.rundir import RunDir, RunDirError, StagedRun, producer_of, stale_records


class RunContext:
    """What the runner holds for one run. Every piece is computed on first use and kept:
    - target: targets.build.TargetBuildResult (analytic truth, document, mesh, scene model);
    - sled_run: sled.simulate.SledRun, set by the simulate stage;
    - motion: sled.simulate.ExactMotion (the sled run's, else built from the same seed stream);
    - led_t_s: the LED activation time (the sled run's timing, else the same rule);
    - results: what each stage returned in memory (lidar, digicam, process)."""

    def __init__(self, scenario, run: RunDir, use_cache: bool = True, previous: dict[str, Any] | None = None,
                 options: dict[str, Any] | None = None, ticks: Callable[[str, int, int], None] | None = None):
        self.scenario = scenario
        self.ticks = ticks  # ticks(stage, done, total): the stages' progress (a progress bar's hook)
        self.run = run
        self.use_cache = use_cache
        self.previous = previous or {}  # the manifest of the run being added to ({} for a new run)
        self.options = dict(options or {})  # per-command options of the stages (scan: las)
        self.sled_run = None
        self.results: dict[str, Any] = {}
        self.timings_s: dict[str, float] = {}
        self.extra: dict[str, Any] = {}
        self._target = None
        self._motion = None

    def stage_ticks(self, stage: str) -> Callable[[int, int], None] | None:
        """The (done, total) hook a stage's loop calls, labelled with the stage; None without ticks."""
        if self.ticks is None:
            return None
        return lambda done, total: self.ticks(stage, done, total)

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
                             ctx.scenario.seed, ticks=ctx.stage_ticks("scan"))
    ctx.results["lidar"] = lr
    if ctx.options.get("las"):
        from hdtsim import __version__
        from hdtsim.lidarsim.io import write_las
        from hdtsim.sled.earth import Site

        sc = ctx.scenario
        tc = sc.instruments.timing  # the values of sensors/timing.json (written by the simulate stage)
        timing = ctx.sled_run.timing if ctx.sled_run is not None else {"gps_week": tc.gps_week,
                                                                        "release_gps_s": tc.release_gps_s}
        from hdtsim.lidarsim.io import read_waveforms

        rec = lr.record
        waves = read_waveforms(ctx.run.root) if sc.lidar.write_waveforms else None  # -> echo widths
        info["las"] = write_las(ctx.run.sensors / "lidar.las", rec.returns, rec.returns_truth,
                                lr.geometry.bundle.part_kind, timing, las_frame=ctx.options.get("las_frame", "mrf"),
                                pose_fn=lr.pose_fn, site=Site.from_config(sc.sled.site), waveforms=waves,
                                software=f"hdtsim {__version__}")
    return {"lidar": info}


def _stage_digicam(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.render.digicam import light_table
    from hdtsim.render.digicam_simulate import run_digicam

    sc, tres, m = ctx.scenario, ctx.target, ctx.motion
    res = run_digicam(sc.digicam, ctx.run, tres.scene, tres.truth, light_table(tres.truth, sc.target),
                      m.trajectory, m.alignment, ctx.led_t_s, sc.seed, ticks=ctx.stage_ticks("digicam"))
    ctx.results["digicam"] = res
    return {"digicam": {"seconds": res.seconds, "n_frames": res.n_frames, "led_frame": res.led_frame, **res.stats}}


def _stage_process(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.pipeline.process import process

    res = process(ctx.run, ctx.scenario.pipeline, ticks=ctx.stage_ticks("process"))
    ctx.results["process"] = res
    return {"process": res.to_json()}


def _stage_validate(ctx: RunContext) -> dict[str, Any]:
    from hdtsim.validation.stage import validate_and_report

    m = validate_and_report(ctx.run, ctx.scenario, timings_s=dict(ctx.timings_s), extra=dict(ctx.extra),
                            manifest=ctx.previous)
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


# What each stage reads of the run (patterns relative to it), recorded with their hashes in the manifest.
# The sensor stages take what they need in memory from the runner; these are the files that hold it.
# `process` and `validate` read their inputs from disk: their record is of exactly the files in scope.
# Their tables live with their code (pipeline.process.INPUTS, validation.stage.INPUTS) and are imported
# only for their own stage: a scan or a digicam run imports neither the chain nor matplotlib.
_MODEL_FILES = ("truth/target.json", "truth/target.ply")
_MOTION_FILES = ("truth/trajectory.parquet", "truth/alignment.json")
_SENSOR_STAGE_INPUTS: dict[str, tuple[tuple[str, ...], bool]] = {
    "target": ((), False), "simulate": (("truth/target.json",), False), "scan": (_MODEL_FILES + _MOTION_FILES, False),
    "digicam": (_MODEL_FILES + _MOTION_FILES + ("sensors/timing.json",), False)}


def _stage_inputs_of(stage: str) -> tuple[tuple[str, ...], bool]:
    """(patterns, exact) of one stage's inputs."""
    if stage in _SENSOR_STAGE_INPUTS:
        return _SENSOR_STAGE_INPUTS[stage]
    if stage == "process":
        from hdtsim.pipeline.process import INPUTS as PROCESS_INPUTS

        return PROCESS_INPUTS, True
    if stage == "validate":
        from hdtsim.validation.stage import INPUTS as VALIDATE_INPUTS

        return VALIDATE_INPUTS, True
    raise KeyError(stage)


# manifest `extra` keys each stage writes (dropped with a stale stage)
STAGE_EXTRA = {"target": ("target_key", "target_cached"), "simulate": ("sled_facts", "sled_events_s"),
               "scan": ("lidar",), "digicam": ("digicam",), "process": ("process",), "validate": ("validation",)}


def stage_record(run: RunDir, stage: str) -> dict[str, Any]:
    """{inputs: {path: sha256}} of a stage (and its `scope` where its patterns are exact): its inputs as
    they are now, hashed before it runs."""
    patterns, exact = _stage_inputs_of(stage)
    rec: dict[str, Any] = {"inputs": run.hashes_matching(patterns) if patterns else {}}
    if exact:
        rec["scope"] = list(patterns)
    return rec


def run_recorded(run: RunDir, stage: str, fn: Callable[[], Any]) -> tuple[Any, float, dict[str, Any]]:
    """fn() run as `stage` on `run`: (its result, its seconds, its stage_io entry: the inputs hashed
    before it ran and the files it created or replaced, by inode, size and mtime)."""
    before = file_ids(run)
    rec = stage_record(run, stage)
    t0 = time.perf_counter()
    result = fn()
    dt = time.perf_counter() - t0
    after = file_ids(run)
    return result, dt, {**rec, "outputs": sorted(rel for rel, key in after.items() if before.get(rel) != key)}


def file_ids(run: RunDir) -> dict[str, tuple[int, int, int]]:
    """(inode, size, mtime) of every file: a file an atomic write replaced has a new inode."""
    from hdtsim.core.rundir import _walk_files

    return {rel: (st.st_ino, st.st_size, st.st_mtime_ns) for rel, _p, st in _walk_files(run.root)}


def invalidate_stale(run: RunDir, previous: dict[str, Any], ran: dict[str, Any]) -> tuple[list[str], list[str]]:
    """Drop the recorded stages of `previous` (not run now) whose inputs are no longer the run's files:
    their outputs are removed (unless a stage of `ran` wrote them), until none is stale. Returns the
    dropped stages and one note per stage."""
    records = {k: v for k, v in (previous.get("stage_io") or {}).items() if k not in ran}
    fresh = {rel for io in ran.values() for rel in io.get("outputs", [])}
    dropped, notes = [], []
    while records:
        stale = stale_records(records, run.file_hashes())
        if not stale:
            break
        for stage, why in stale.items():
            removed = []
            for rel in records.pop(stage).get("outputs", []):
                p = run.root / rel
                if rel not in fresh and (p.is_file() or p.is_symlink()):
                    p.unlink()
                    removed.append(rel)
                    _remove_empty_parents(p.parent, run.root)
            dropped.append(stage)
            notes.append(f"stage {stage} is out of date ({why}): removed its {len(removed)} files; rerun it "
                         f"(hdtsim {stage} ...)")
    return dropped, notes


def _remove_empty_parents(folder: Path, root: Path) -> None:
    """Remove `folder` and its parents while empty, below the run's top-level folders."""
    while folder != root and folder.parent != root:
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent


def _jsonable(obj: Any) -> Any:
    from hdtsim.core.rundir import to_jsonable

    return json.loads(json.dumps(to_jsonable(obj), allow_nan=True))


def first_difference(a: Any, b: Any, path: str = "") -> str | None:
    """The dotted path of the first difference between two JSON documents (None if equal)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if k not in a or k not in b:
                return f"{path}{k}"
            d = first_difference(a[k], b[k], f"{path}{k}.")
            if d is not None:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path}length" if path else "length"
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}{i}.")
            if d is not None:
                return d
        return None
    same = a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)
    return None if same and type(a) is type(b) else path.rstrip(".") or "<root>"


def _lookup(doc: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if isinstance(doc, dict) and part in doc:
            doc = doc[part]
        elif isinstance(doc, list) and part.isdigit() and int(part) < len(doc):
            doc = doc[int(part)]
        else:
            return "(absent)"
    return doc


def _short(v: Any) -> str:
    t = json.dumps(v, allow_nan=True) if not isinstance(v, str) or v != "(absent)" else v
    return t if len(t) <= 60 else t[:57] + "..."


def existing_run(out: Path | str, config: dict[str, Any], seed: int, overwrite: bool) -> tuple[bool, dict[str, Any]]:
    """What a command that writes `config` + `seed` into `out` may do with what is there: returns
    (add_to_it, its manifest). A new or empty directory, or `overwrite`: (False, {}). A complete run of
    the same configuration (the scenario less `pipeline:`, which `process` may change, and the seed):
    (True, manifest). Anything else is refused (RunDirError), naming the first difference."""
    out = Path(out)
    if not os.path.lexists(out):
        return False, {}
    if not out.is_dir():
        raise RunDirError(f"{out}: exists and is not a directory")
    if overwrite:
        return False, {}
    with os.scandir(out) as it:
        if not any(True for _ in it):
            return False, {}
    run = RunDir(out)
    hint = "pass --overwrite to replace it whole, or choose another --out"
    if not run.manifest_path.is_file():
        raise RunDirError(f"{out}: is not empty and holds no manifest.json (not a complete hdtsim run); {hint}")
    try:
        previous = run.read_manifest()
    except RunDirError as exc:
        raise RunDirError(f"{exc}; or {hint}") from None
    if previous["seed"] != int(seed):
        raise RunDirError(f"{out}: holds a run of seed {previous['seed']}, not {seed}; {hint}")
    theirs = {k: v for k, v in previous["config"].items() if k not in ("pipeline", "seed")}
    mine = {k: v for k, v in _jsonable(config).items() if k not in ("pipeline", "seed")}
    diff = first_difference(theirs, mine)
    if diff is not None:
        raise RunDirError(f"{out}: holds a run of another configuration ({diff}: {_short(_lookup(theirs, diff))} "
                          f"there, {_short(_lookup(mine, diff))} here); {hint}")
    return True, previous


@dataclass
class RunResult:
    run: RunDir
    timings_s: dict[str, float] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    context: RunContext | None = None
    notes: list[str] = field(default_factory=list)


def run_scenario(scenario, out, stages: list[str] | None = None,
                 progress: Callable[[str], None] | None = None, use_cache: bool = True,
                 manifest_stage: str = "run", overwrite: bool = False, options: dict[str, Any] | None = None,
                 command: str | None = None, ticks: Callable[[str, int, int], None] | None = None) -> RunResult:
    """Run the chosen stages (default: all) in chain order, plus the stages they need, into `out`
    through its staging directory; the manifest (stage `manifest_stage`) last, then one rename.
    `out` may hold a run of the same configuration (the stages are added to it) or, with `overwrite`,
    anything (replaced whole); otherwise RunDirError."""
    from hdtsim.campaign.resources import check

    chosen = chosen_stages(stages)
    names = [s.name for s in chosen]
    check(scenario, names)  # refuse what the machine cannot hold, before writing
    config = scenario.to_dict()
    add, previous = existing_run(out, config, scenario.seed, overwrite)
    notes: list[str] = []
    say = progress or (lambda msg: None)
    with StagedRun(out, command=command or f"hdtsim {manifest_stage} ({', '.join(names)})", clone=add,
                   drop=lambda rel: producer_of(rel, previous) in names) as staged:
        if staged.took_over is not None:
            notes.append(f"took over {staged.staging.name}, left by an unfinished command "
                         f"(pid {staged.took_over.get('pid')}, no longer running)")
            say("note: " + notes[-1])
        run = staged.run.create()
        ctx = RunContext(scenario, run, use_cache, previous=previous, options=options, ticks=ticks)
        stage_io: dict[str, Any] = {}
        for st in chosen:
            say(f"[{st.name}] {st.description} ...")
            extra, dt, stage_io[st.name] = run_recorded(run, st.name, lambda: st.fn(ctx) or {})
            ctx.timings_s[st.name] = dt
            ctx.extra.update(extra)
            say(f"[{st.name}] done in {dt:.1f} s")
        dropped, stale_notes = invalidate_stale(run, previous, stage_io)
        for n in stale_notes:
            notes.append(n)
            say("note: " + n)
        if add and previous.get("config", {}).get("pipeline") is not None and "process" not in names:
            config = {**config, "pipeline": previous["config"]["pipeline"]}  # what made the products there
        prev = _without(previous, dropped)
        run.write_manifest(config=config, seed=scenario.seed, stage=manifest_stage, timings_s=ctx.timings_s,
                           extra={"stages_run": names, **ctx.extra}, previous=prev, stage_io=stage_io,
                           dropped=dropped)
        staged.commit()
    final = RunDir(staged.final)
    ctx.run = final
    return RunResult(final, ctx.timings_s, ctx.extra, ctx, notes)


def _without(manifest: dict[str, Any], dropped: list[str]) -> dict[str, Any]:
    """The manifest less the `extra` entries of the dropped stages."""
    if not dropped:
        return manifest
    gone = {k for s in dropped for k in STAGE_EXTRA.get(s, ())}
    return {**manifest, "extra": {k: v for k, v in (manifest.get("extra") or {}).items() if k not in gone}}


def manifest_pipeline_config(run: RunDir, overrides: list[str] | None = None, trust_plugins: bool = False):
    """(PipelineConfig, source) for processing `run` again: its manifest's resolved pipeline section
    (the defaults without a manifest) with `pipeline.x=...` overrides applied. A bad value raises
    ConfigError naming the dotted field; a plug-in (`impl: package.module:callable`) that only the
    manifest names, not an override, raises PluginError unless `trust_plugins` (processing someone
    else's run must not run code the user did not ask for). `hdtsim process` and hdtsim.api.process."""
    from pydantic import ValidationError

    from hdtsim.campaign.scenario import apply_overrides
    from hdtsim.core.config import ConfigError, format_validation_error
    from hdtsim.pipeline.config import PipelineConfig
    from hdtsim.pipeline.plugins import check_trusted

    manifest = run.read_manifest() if run.is_complete() else {}
    raw = {"pipeline": dict((manifest.get("config") or {}).get("pipeline") or {})}
    source = str(run.manifest_path) if manifest else "defaults (no manifest.json)"
    overrides = list(overrides or [])
    bad = [o for o in overrides if not o.strip().startswith("pipeline.")]
    if bad:
        raise ConfigError([(b, "without --scenario only pipeline.* fields can be overridden") for b in bad],
                          source="--set")
    raw = apply_overrides(raw, overrides)
    try:
        cfg = PipelineConfig.model_validate(raw["pipeline"])
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, prefix="pipeline"), source=source) from None
    if not trust_plugins:
        check_trusted(cfg, [o.split("=", 1)[0].strip() for o in overrides], source=str(run.manifest_path))
    return cfg, source


def process_run_dir(run: RunDir, cfg, source: str, progress: Callable[[str], None] | None = None,
                    command: str | None = None, ticks: Callable[[int, int], None] | None = None) -> RunResult:
    """`hdtsim process RUN`: the chain on RUN's recordings as they are, through the staging directory
    (products/ rewritten whole). A complete run's recorded sensors must be the files recorded (a changed
    one is refused); a recorded one that is missing is skipped with what needs it. The manifest is
    updated only for a complete run: a directory without one (a real test's recordings, an incomplete
    run) gets products/ but is never made to look complete."""
    from hdtsim.core.rundir import check_recorded, match_path
    from hdtsim.pipeline.process import INPUTS, process

    manifest = run.read_manifest() if run.is_complete() else {}
    notes = [f"{rel} is missing (manifest.json records it; written by stage {producer_of(rel, manifest)}): what "
             "needs it is skipped" for rel in (check_recorded(run, manifest, INPUTS, "process") if manifest else [])]
    with StagedRun(run.root, command=command or "hdtsim process", clone=True,
                   drop=lambda rel: rel == "products" or match_path(rel, "products/**")) as staged:
        work = staged.run
        res, total, io = run_recorded(work, "process", lambda: process(work, cfg, progress=progress, ticks=ticks))
        timings = {"process": total, **{f"process.{k}": v for k, v in res.timings_s.items()}}
        extra = {"process": {**res.to_json(), "pipeline_config_source": source}}
        if manifest:
            stage_io = {"process": io}
            dropped, stale_notes = invalidate_stale(work, manifest, stage_io)
            notes += stale_notes
            config = {**manifest["config"], "pipeline": cfg.model_dump(mode="json")}
            work.write_manifest(config=config, seed=manifest["seed"], stage="process", timings_s=timings, extra=extra,
                                previous=_without(manifest, dropped), stage_io=stage_io, dropped=dropped)
        else:
            notes.append(f"{run.root} has no manifest.json (not a complete hdtsim run): products/ written, "
                         "no manifest")
        staged.commit()
    final = RunDir(staged.final)
    return RunResult(final, timings, {"process_result": res, **extra}, None, notes)


def validate_run_dir(run: RunDir, scenario, manifest: dict[str, Any], command: str | None = None) -> RunResult:
    """`hdtsim validate RUN`: check that the files graded are the run's (validation.stage.check_inputs),
    grade them in the staging directory (validation/ rewritten whole), record the stage, one rename."""
    from hdtsim.core.rundir import match_path
    from hdtsim.validation.stage import check_inputs, validate_and_report

    check_inputs(run, manifest)
    with StagedRun(run.root, command=command or "hdtsim validate", clone=True,
                   drop=lambda rel: rel == "validation" or match_path(rel, "validation/**")) as staged:
        work = staged.run
        m, dt, io = run_recorded(work, "validate", lambda: validate_and_report(work, scenario, manifest=manifest))
        stage_io = {"validate": io}
        extra = {"validation": {"metrics": "validation/metrics.json", "report": "validation/report.html",
                                "n_true_hazards": m["hazards"].get("n_true")}}
        work.write_manifest(config=manifest["config"], seed=manifest["seed"], stage="validate",
                            timings_s={"validate": dt}, extra=extra, previous=manifest, stage_io=stage_io)
        staged.commit()
    return RunResult(RunDir(staged.final), {"validate": dt}, {"validation_metrics": m, **extra}, None, [])
