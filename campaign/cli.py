"""The `hdtsim` command line (typer). Commands validate their whole configuration before anything
is written; a bad configuration exits with status 2 and names the field and the reason.

Every user error, a usage error included (unknown option, bad value, missing argument), is one
`error:` line on stderr and exit status 2 (`HdtsimGroup`); `-h`/`--help` and `--version` everywhere;
`--quiet` on every command (no progress, no notes: results and errors only); progress bars (rich, on
stderr) while scan, digicam and process run, only when stderr is a terminal; shell completion
(`hdtsim --install-completion`)."""
from __future__ import annotations

import json
from enum import Enum
import sys
import time
from pathlib import Path
from typing import List, Optional

import click
import typer
from typer.core import TyperGroup

from hdtsim.core.config import ConfigError

# typer >= 0.22 raises its vendored click's exceptions (typer._click), older typer click's own: catch both
_CLICKS = tuple({click, getattr(typer.core, "_click", click)})
CLICK_ERRORS: tuple[type[BaseException], ...] = tuple(c.exceptions.ClickException for c in _CLICKS)
CLICK_ABORTS: tuple[type[BaseException], ...] = tuple({click.exceptions.Abort, getattr(typer.core, "Abort", click.exceptions.Abort)})
NO_ARGS_HELP: tuple[type[BaseException], ...] = tuple(getattr(c.exceptions, "NoArgsIsHelpError", ()) for c in _CLICKS
                                                      if hasattr(c.exceptions, "NoArgsIsHelpError"))


def usage_error_line(exc) -> str:
    """A click usage or parameter error as the one `error:` line (with where to get help)."""
    msg = " ".join(exc.format_message().split())
    ctx = getattr(exc, "ctx", None)
    return f"error: {msg} (see '{ctx.command_path if ctx is not None else 'hdtsim'} -h')"


class HdtsimGroup(TyperGroup):
    """The root command: a usage error is one `error:` line and exit 2 instead of click's boxed panel."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False,
                              **extra)
        except NO_ARGS_HELP as exc:  # `hdtsim` / `hdtsim campaign` alone: the help, as click does (exit 2)
            click.echo(exc.ctx.get_help() if getattr(exc, "ctx", None) is not None else str(exc))
            if standalone_mode:
                sys.exit(2)
            raise
        except CLICK_ERRORS as exc:
            click.echo(usage_error_line(exc), err=True)
            if standalone_mode:
                sys.exit(2)
            raise
        except CLICK_ABORTS:
            click.echo("error: aborted", err=True)
            if standalone_mode:
                sys.exit(1)
            raise
        if standalone_mode:
            sys.exit(rv if isinstance(rv, int) else 0)
        return rv


class Bars:
    """Progress bars (rich, on stderr), one per stage, fed by the stages' ticks(stage, done, total);
    `hook` is None (the stages skip the calls) with --quiet or when stderr is not a terminal."""

    def __init__(self, quiet: bool = False, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = not quiet and bool(getattr(self.stream, "isatty", lambda: False)())
        self.progress = None
        self.tasks: dict[str, int] = {}

    @property
    def hook(self):
        return self if self.enabled else None

    def __call__(self, stage: str, done: int, total: int) -> None:
        if self.progress is None:
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self.progress = Progress(TextColumn("{task.description:>8s}"), BarColumn(), MofNCompleteColumn(),
                                     TextColumn("{task.fields[unit]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                                     console=Console(file=self.stream), transient=False,
                                     # stage messages printed above the bars only when stdout is the same
                                     # terminal; stdout to a file or pipe stays stdout
                                     redirect_stdout=bool(sys.stdout.isatty()), redirect_stderr=False)
            self.progress.start()
        if stage not in self.tasks:
            unit = {"scan": "frames", "digicam": "frames", "process": "steps"}.get(stage, "")
            self.tasks[stage] = self.progress.add_task(stage, total=max(total, 1), unit=unit)
        self.progress.update(self.tasks[stage], completed=done, total=max(total, 1))

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None

    def __enter__(self) -> "Bars":
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False


app = typer.Typer(cls=HdtsimGroup, add_completion=True, no_args_is_help=True, pretty_exceptions_enable=False,
                  context_settings={"help_option_names": ["-h", "--help"]},
                  help="hdtsim: synthetic targets and sensor truth for LIDAR hazard-detection sled tests.")


def _version_callback(value: bool) -> None:
    if value:
        from hdtsim import __version__

        typer.echo(f"hdtsim {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", "-V", callback=_version_callback, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """hdtsim: synthetic targets and sensor truth for LIDAR hazard-detection sled tests."""

ScenarioArg = typer.Argument("hdt1b", help="A built-in scenario name (see `hdtsim scenarios`) or a YAML path.")
SetOpt = typer.Option(None, "--set", help="Override a field: a.b.c=value (repeatable).")
SeedOpt = typer.Option(None, "--seed", help="Run seed (overrides the scenario's).")
QuietOpt = typer.Option(False, "--quiet", "-q", help="No progress bars, stage messages or notes: results and errors only.")
OverwriteOpt = typer.Option(False, "--overwrite",
                            help="Replace a run directory that holds something else (another configuration or "
                                 "seed, an incomplete run, other files) whole; without it such an --out is refused.")


def _fail(exc: Exception, code: int = 2) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(code)


def load(scenario: str, overrides: Optional[List[str]], seed: Optional[int] = None):
    from hdtsim.campaign.scenario import load_scenario

    try:
        return load_scenario(scenario, overrides or [], seed=seed)
    except ConfigError as exc:
        _fail(exc)


@app.command()
def scenarios(quiet: bool = QuietOpt) -> None:
    """List the built-in scenarios (--quiet: the names only)."""
    from hdtsim.campaign.scenario import builtin_description, builtin_names

    for name in builtin_names():
        typer.echo(name if quiet else f"{name:8s} {builtin_description(name)}")


@app.command()
def config(scenario: str = ScenarioArg, set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
           quiet: bool = QuietOpt) -> None:
    """Print the resolved scenario as YAML (--quiet: nothing, only check it: exit 0 or one error: line)."""
    if quiet:
        load(scenario, set_, seed)
        return
    typer.echo(load(scenario, set_, seed).to_yaml(), nl=False)


@app.command()
def schema(quiet: bool = QuietOpt) -> None:
    """Print the JSON Schema of a scenario file (--quiet changes nothing: the schema is the result)."""
    from hdtsim.campaign.scenario import Scenario

    typer.echo(json.dumps(Scenario.model_json_schema(), indent=2))


@app.command()
def target(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
           set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
           no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild even if a cached build exists."),
           overwrite: bool = OverwriteOpt, quiet: bool = QuietOpt) -> None:
    """Build the target: truth/target.{step,ply,json} and sensors/survey.csv."""
    sc = load(scenario, set_, seed)
    res = _run_scenario(sc, out, stages=["target"], use_cache=not no_cache, manifest_stage="target",
                        overwrite=overwrite, command=_command_line(), progress=None if quiet else _notes_only)
    tres = res.context.target
    tess = tres.document["build"]["tessellation"]
    typer.echo(f"target {tres.key} ({'cached' if tres.cached else 'built'} in {tres.seconds:.2f} s): "
               f"{len(tres.truth.hemi_ids)} hemispheres, {len(tres.truth.board_ids)} boards, "
               f"{len(tres.truth.light_ids)} lights, {tess['n_triangles']} triangles, "
               f"max deviation {tess['max_deviation_m'] * 1000:.2f} mm (tolerance {tess['tolerance_m'] * 1000:.1f} mm)")
    typer.echo(f"wrote {res.run.root}")


def _run_scenario(sc, out: Path, quiet: bool = False, **kw):
    """campaign.runner.run_scenario with progress bars (Bars: off with --quiet or without a terminal);
    a configuration that fails inside a stage, or an --out that cannot take the run, is one `error:`
    line and exit 2 (nothing is written to OUT)."""
    from hdtsim.campaign.runner import run_scenario
    from hdtsim.core.rundir import RunDirError

    with Bars(quiet) as bars:
        try:
            return run_scenario(sc, out, ticks=bars.hook, **kw)
        except (ConfigError, RunDirError) as exc:
            bars.close()
            _fail(exc)


def _command_line() -> str:
    return " ".join(["hdtsim", *sys.argv[1:]])[:300]


def _notes_only(msg: str) -> None:
    if msg.startswith("note: "):
        typer.echo(msg, err=True)


@app.command()
def run(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
        set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
        quiet: bool = QuietOpt,
        stages: Optional[str] = typer.Option(None, "--stages",
                                             help="Only these stages (comma-separated) and those they need."),
        overwrite: bool = OverwriteOpt) -> None:
    """Run every stage of the chain on a scenario (or --stages); the run is written in OUT.partial/ and
    put in place of OUT, manifest.json included, by one rename."""
    from hdtsim.campaign.runner import stage_names

    sc = load(scenario, set_, seed)
    chosen = None
    if stages is not None:
        chosen = [x.strip() for x in stages.split(",") if x.strip()]
        unknown = [x for x in chosen if x not in stage_names()]
        if unknown or not chosen:
            _fail(ConfigError([("--stages", f"unknown stages {unknown} (known: {', '.join(stage_names())})")]))
    res = _run_scenario(sc, out, stages=chosen, progress=None if quiet else typer.echo, overwrite=overwrite,
                        command=_command_line(), quiet=quiet)
    if not quiet:
        total = sum(res.timings_s.values())
        typer.echo(f"run complete in {total:.1f} s: {res.run.root} (manifest {res.run.manifest_path})")
        report = res.run.validation / "report.html"
        if report.exists():
            _print_verdict_line(res.run.validation / "metrics.json")
            typer.echo(f"report: {report}")
            typer.echo(f"metrics: {res.run.validation / 'metrics.json'}")


@app.command()
def design(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Folder for design.json and design.html."),
           set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
           optimize: bool = typer.Option(False, "--optimize", help="Also search the layout parameters of "
                                         "campaign.design_optimize's grid and write pareto.csv / pareto.png."),
           strict: bool = typer.Option(False, "--strict", help="Exit 1 when a design requirement fails."),
           quiet: bool = QuietOpt) -> None:
    """Geometric design check of a target design (no rendering, seconds): per hazard coverage and roughness
    margin, per camera frame light gaps and attitude DOP, an ideal detector's safe site, against the
    scenario's `design` requirements (docs/targets.md)."""
    from hdtsim.campaign.design import report_document, run_design
    from hdtsim.campaign.design_io import write_design

    sc = load(scenario, set_, seed)
    rep = run_design(sc)
    j, h = write_design(out, rep, report_document(rep))
    for r in ([] if quiet else rep.requirements):
        typer.echo(f"{'pass' if r.passed else 'FAIL'}  {r.name}: {r.value} (required {r.required})"
                   + (f"  [{r.detail}]" if r.detail and not r.passed else ""))
    typer.echo(f"design {'PASSES' if rep.passed else 'FAILS'} ({rep.seconds:.1f} s): {j} {h}")
    if optimize:
        from hdtsim.campaign.design_optimize import optimize_layout, write_pareto

        res = optimize_layout(sc, progress=None if quiet else typer.echo)
        for p in write_pareto(out, res):
            typer.echo(f"trade study: {p}")
    if strict and not rep.passed:
        raise typer.Exit(1)


@app.command()
def validate(run_dir: Path = typer.Argument(..., help="A run directory with products/ (see `hdtsim process`)."),
             scenario: Optional[str] = typer.Option(None, "--scenario",
                                                    help="Scenario for the thresholds (default: the run's manifest)."),
             set_: Optional[List[str]] = SetOpt, quiet: bool = QuietOpt) -> None:
    """Grade a run's products against its exact truth: validation/metrics.json, report.html, figures/;
    print the verdict (pass / warn / fail / skip per check, with the reason; --quiet: the verdict line).
    Refuses products that are not the ones the manifest records (changed, added, made from other inputs)."""
    from hdtsim.campaign.runner import validate_run_dir
    from hdtsim.campaign.scenario import Scenario
    from hdtsim.core.rundir import RunDir

    run = _existing_run_dir(run_dir, "validate")
    if not run.is_complete():
        _fail(ValueError(incomplete_run_message(run_dir)))
    manifest = _user_error(run.read_manifest)
    if scenario is not None:
        sc = load(scenario, set_)
    else:
        from hdtsim.campaign.scenario import apply_overrides
        from hdtsim.core.config import format_validation_error
        from pydantic import ValidationError

        try:
            sc = Scenario.model_validate(apply_overrides(manifest["config"], set_ or []))
        except ValidationError as exc:
            _fail(ConfigError(format_validation_error(exc), source=str(run.manifest_path)))
        except ConfigError as exc:
            _fail(exc)
    res = _user_error(validate_run_dir, RunDir(run_dir), sc, manifest, command=_command_line())
    if not quiet:
        for note in res.notes:
            typer.echo(f"note: {note}", err=True)
    from hdtsim.validation.verdicts import Judgement, format_summary

    m = res.extra["validation_metrics"]
    typer.echo(format_summary(Judgement.from_json(m.get("verdicts") or {}), m, brief=quiet))
    if not quiet:
        typer.echo(f"report:  {res.run.validation / 'report.html'}")
        typer.echo(f"metrics: {res.run.validation / 'metrics.json'}")


def _print_verdict_line(metrics_path: Path) -> None:
    """The verdict line of a graded run (its metrics.json), if it has one."""
    from hdtsim.validation.verdicts import Judgement, format_summary

    try:
        v = json.loads(metrics_path.read_text()).get("verdicts")
    except (OSError, ValueError):
        return
    if isinstance(v, dict) and v.get("rows") is not None:
        typer.echo(format_summary(Judgement.from_json(v), brief=True))


def incomplete_run_message(run_dir: Path) -> str:
    """Why `run_dir` is not a complete run, naming the missing file and the stage that makes it."""
    from hdtsim.core.rundir import producer_of

    have = [d for d in ("truth", "sensors", "products") if (run_dir / d).is_dir()]
    what = (f"it holds only {', '.join(d + '/' for d in have)}" if have else "it holds no run")
    need = [rel for rel in ("truth/target.json", "truth/trajectory.parquet") if not (run_dir / rel).is_file()]
    made = "; ".join(f"{rel} missing (written by stage {producer_of(rel)})" for rel in need)
    return (f"{run_dir / 'manifest.json'}: missing (written last by every hdtsim command that completes: "
            f"hdtsim run, target, simulate, scan, digicam, process): {what}{'; ' + made if made else ''}; "
            f"validate grades only a complete run: make it with `hdtsim run SCENARIO --out {run_dir}`")


def _user_error(fn, *args, **kw):
    """fn(*args, **kw); a damaged, stale or busy run directory or a refused plug-in is one `error:` line
    and exit 2."""
    from hdtsim.core.rundir import RunDirError
    from hdtsim.pipeline.plugins import PluginError

    try:
        return fn(*args, **kw)
    except (RunDirError, PluginError, ConfigError) as exc:
        _fail(exc)


def _existing_run_dir(run_dir: Path, stage: str):
    """The run directory a stage works on in place: it must exist, and not be a staging directory."""
    from hdtsim.core.rundir import PARTIAL_SUFFIX, RunDir, read_partial_marker

    if not run_dir.exists():
        _fail(FileNotFoundError(f"{run_dir}: no such run directory"))
    if not run_dir.is_dir():
        _fail(NotADirectoryError(f"{run_dir}: not a directory"))
    run = RunDir(run_dir)
    if run.is_staging():
        info = read_partial_marker(run_dir)
        name = run_dir.name[:-len(PARTIAL_SUFFIX)] if run_dir.name.endswith(PARTIAL_SUFFIX) else run_dir.name
        _fail(ValueError(f"{run_dir}: the staging directory of an hdtsim command that has not finished "
                         f"(pid {info.get('pid', '?')}: {info.get('command') or 'unknown command'}), an incomplete "
                         f"run: {stage} refuses it; rerun that command to complete {name}"))
    return run


@app.command()
def simulate(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
             set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
             no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild the target even if cached."),
             overwrite: bool = OverwriteOpt, quiet: bool = QuietOpt) -> None:
    """Build the target and simulate the instrumented sled: truth/trajectory.parquet, truth/alignment.json,
    sensors/{imu,ldm,accel}.parquet, sensors/{timing,alignment}.json."""
    sc = load(scenario, set_, seed)
    t0 = time.perf_counter()
    res = _run_scenario(sc, out, stages=["simulate"], use_cache=not no_cache, manifest_stage="simulate",
                        overwrite=overwrite, command=_command_line(), progress=None if quiet else _notes_only,
                        quiet=quiet)
    sled = res.context.sled_run
    f = sled.facts
    typer.echo(f"sled: peak {f['peak_speed_m_s']:.2f} m/s, {f['speed_at_window_start_m_s']:.2f} m/s at the window start, "
               f"rest at z = {f['rest_position_z_m']:.1f} m; {len(sled.imu['t_s'])} IMU, {len(sled.ldm['t_s'])} LDM, "
               f"{len(sled.qflex['t_s'])} accelerometer samples ({time.perf_counter() - t0:.2f} s)")
    typer.echo(f"wrote {res.run.root}")


class LasFrame(str, Enum):
    mrf = "mrf"
    lidar = "lidar"
    utm = "utm"


@app.command()
def scan(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
         set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
         no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild the target even if cached."),
         las: bool = typer.Option(False, "--las", help="Also write sensors/lidar.las (LAS 1.4, the whole record)."),
         las_frame: LasFrame = typer.Option(LasFrame.mrf, "--las-frame", case_sensitive=False,
                                            help="Frame of the LAS points: mrf (one cloud in the MRF, placed with the "
                                                 "exact LIDAR pose), lidar (each frame in the moving LIDAR frame) or "
                                                 "utm (the MRF cloud in the site's UTM zone)."),
         overwrite: bool = OverwriteOpt, quiet: bool = QuietOpt) -> None:
    """Scan the target with the LIDAR from the exact sled trajectory: sensors/lidar.parquet,
    truth/lidar_truth.parquet (+ lidar_returns_truth, lidar_truth_parts)."""
    sc = load(scenario, set_, seed)
    t0 = time.perf_counter()
    res = _run_scenario(sc, out, stages=["scan"], use_cache=not no_cache, manifest_stage="scan", overwrite=overwrite,
                        options={"las": las, "las_frame": las_frame.value}, command=_command_line(),
                        progress=None if quiet else _notes_only, quiet=quiet)
    run, info = res.run, res.extra["lidar"]
    typer.echo(f"lidar: {info['pulses']} pulses x {info['subrays_per_pulse']} sub-rays, {info['returns']} returns, "
               f"{info['frames']} frames, {info['scans_of_target']} scans of the target "
               f"({time.perf_counter() - t0:.2f} s)")
    typer.echo(f"wrote {run.root}")


@app.command()
def digicam(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
            set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
            no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild the target even if cached."),
            overwrite: bool = OverwriteOpt, quiet: bool = QuietOpt) -> None:
    """Build the target, simulate the sled and render the digicam: sensors/digicam/ (frames, calibration
    views, frames.parquet) and truth/digicam_truth.parquet."""
    sc = load(scenario, set_, seed)
    t0 = time.perf_counter()
    res = _run_scenario(sc, out, stages=["digicam"], use_cache=not no_cache, manifest_stage="digicam",
                        overwrite=overwrite, command=_command_line(), progress=None if quiet else _notes_only,
                        quiet=quiet)
    dres = res.context["digicam"]
    total = time.perf_counter() - t0
    fr = dres.seconds.get("digicam.frames", 0.0)
    typer.echo(f"digicam: {dres.n_frames} frames ({fr:.1f} s, {dres.n_frames / max(fr, 1e-9):.1f} frames/s), "
               f"LED frame {dres.led_frame}, up to {dres.stats['subframes_max']} motion-blur sub-frames; {total:.1f} s in all")
    typer.echo(f"wrote {res.run.root}")


def _pipeline_config(run_root: Path, scenario: Optional[str], overrides: Optional[List[str]],
                     trust_plugins: bool = False):
    """The pipeline section: from --scenario (with --set), else from RUN/manifest.json's resolved
    config (with --set pipeline.x=... applied), else the defaults. A plug-in (`impl:
    package.module:callable`) named by the run's manifest, not by the user (--scenario, --set), is
    refused unless --trust-plugins: processing someone else's run must not run code the user did not
    ask for."""
    from hdtsim.campaign.runner import manifest_pipeline_config
    from hdtsim.core.rundir import RunDir

    if scenario is not None:
        return load(scenario, overrides).pipeline, "scenario " + scenario
    try:
        return manifest_pipeline_config(RunDir(run_root), overrides, trust_plugins)
    except ConfigError as exc:
        _fail(exc)


@app.command()
def process(run_dir: Path = typer.Argument(..., help="Run directory (its sensors/ are read, never truth/)."),
            scenario: Optional[str] = typer.Option(None, "--scenario",
                                                   help="Take the pipeline section from this scenario instead of "
                                                        "RUN/manifest.json."),
            set_: Optional[List[str]] = SetOpt,
            quiet: bool = QuietOpt,
            trust_plugins: bool = typer.Option(False, "--trust-plugins",
                                               help="Import the plug-in modules (impl: package.module:callable) "
                                                    "that RUN/manifest.json names; without it they are refused.")) -> None:
    """Run the detection chain on a run's recordings: products/traj_<name>.parquet, points_<name>.parquet,
    maps_<name>.npz, site_<name>.json, attitude_frames.parquet, calibration.json, process.json.
    products/ is rewritten whole (through RUN.partial/, one rename); what needs a missing input is
    skipped and said; a damaged input is refused naming the file and the stage that writes it."""
    from hdtsim.campaign.runner import process_run_dir

    run = _existing_run_dir(run_dir, "process")
    if not run.sensors.is_dir():
        _fail(FileNotFoundError(f"{run_dir / 'sensors'}: no such directory (the recordings, written by the "
                                f"target, simulate, scan and digicam stages, or converted from a real test)"))
    cfg, source = _user_error(_pipeline_config, run_dir, scenario, set_, trust_plugins)
    with Bars(quiet) as bars:
        ticks = (lambda done, total: bars("process", done, total)) if bars.hook else None
        res = _user_error(process_run_dir, run, cfg, source,
                          progress=None if quiet else (lambda m: typer.echo(f"[process] {m}")), command=_command_line(),
                          ticks=ticks)
    pres = res.extra["process_result"]
    for note in ([] if quiet else res.notes):
        typer.echo(f"note: {note}", err=True)
    for k, why in pres.skipped.items():
        typer.echo(f"skipped {k}: {why}")
    if not quiet:
        typer.echo(f"process: {len(pres.trajectories)} trajectories ({', '.join(pres.trajectories)}), "
                   f"{len(pres.products)} products in {res.timings_s['process']:.1f} s")
        typer.echo(f"wrote {res.run.products}")


# campaigns and regression (campaign/campaign_cli.py)
from hdtsim.campaign.campaign_cli import campaign_app, regress_cmd  # noqa: E402

app.add_typer(campaign_app, name="campaign")
app.command("regress")(regress_cmd)


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean bad input (exit 2, one `error:` line), not a bug in hdtsim."""
    from hdtsim.core.schemas import SchemaError
    from hdtsim.core.yamlio import YamlError

    from hdtsim.core.rundir import RunDirError

    out: list[type[BaseException]] = [ConfigError, YamlError, SchemaError, RunDirError, FileNotFoundError,
                                      NotADirectoryError, IsADirectoryError, PermissionError, FileExistsError]
    try:
        from hdtsim.pipeline.plugins import PluginError

        out.append(PluginError)
    except Exception:  # noqa: BLE001 - the CLI must start even if a plug-in module is broken
        pass
    return tuple(out)


def crash_report(exc: BaseException) -> Path | None:
    """Save the traceback of an unexpected error (a bug) with the command line and versions under
    $HDTSIM_CACHE/crash (default ~/.cache/hdtsim/crash); returns its path (None if it cannot be written)."""
    import datetime
    import os
    import platform
    import traceback

    from hdtsim import __version__

    root = Path(os.environ.get("HDTSIM_CACHE") or Path.home() / ".cache" / "hdtsim") / "crash"
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    path = root / f"hdtsim-crash-{stamp}-{os.getpid()}.txt"
    try:
        root.mkdir(parents=True, exist_ok=True)
        path.write_text(f"hdtsim {__version__}, Python {platform.python_version()}, {platform.platform()}\n"
                        f"command: {' '.join(sys.argv)}\n\n"
                        + "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
        return path
    except OSError:
        return None


def main() -> None:
    """The `hdtsim` command: every user error is one `error:` line and exit status 2; a bug is a
    short message and exit status 70 with the traceback saved to a crash report, never printed."""
    try:
        app()
    except SystemExit:
        raise
    except KeyboardInterrupt:
        typer.echo("error: interrupted", err=True)
        sys.exit(130)
    except MemoryError:
        typer.echo("error: out of memory: reduce the scenario's sizes (pulses, sub-rays, frames, bins)", err=True)
        sys.exit(2)
    except RecursionError:
        typer.echo("error: input nested too deeply", err=True)
        sys.exit(2)
    except Exception as exc:  # noqa: BLE001 - the last line of defence: no traceback reaches a user
        if isinstance(exc, _user_errors()):
            typer.echo(f"error: {exc}", err=True)
            sys.exit(2)
        report = crash_report(exc)
        where = f"; crash report: {report}" if report else ""
        typer.echo(f"error: internal error ({type(exc).__name__}: {exc}){where}. This is a bug in hdtsim: "
                   "please report it with the crash report.", err=True)
        sys.exit(70)


if __name__ == "__main__":
    main()
