"""The `hdtsim` command line (typer). Commands validate their whole configuration before anything
is written; a bad configuration exits with status 2 and names the field and the reason."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import List, Optional

import typer

from hdtsim.core.config import ConfigError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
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
def scenarios() -> None:
    """List the built-in scenarios."""
    from hdtsim.campaign.scenario import builtin_description, builtin_names

    for name in builtin_names():
        typer.echo(f"{name:8s} {builtin_description(name)}")


@app.command()
def config(scenario: str = ScenarioArg, set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt) -> None:
    """Print the resolved scenario as YAML."""
    typer.echo(load(scenario, set_, seed).to_yaml(), nl=False)


@app.command()
def schema() -> None:
    """Print the JSON Schema of a scenario file."""
    from hdtsim.campaign.scenario import Scenario

    typer.echo(json.dumps(Scenario.model_json_schema(), indent=2))


@app.command()
def target(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
           set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
           no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild even if a cached build exists.")) -> None:
    """Build the target: truth/target.{step,ply,json} and sensors/survey.csv."""
    from hdtsim.core.rundir import RunDir
    from hdtsim.targets.build import build_target_into_run

    sc = load(scenario, set_, seed)
    run = RunDir(out)
    t0 = time.perf_counter()
    res = build_target_into_run(sc.target, run, sc.seed, use_cache=not no_cache)
    tess = res.document["build"]["tessellation"]
    run.write_manifest(config=sc.to_dict(), seed=sc.seed, stage="target",
                       timings_s={"target": time.perf_counter() - t0},
                       extra={"target_key": res.key, "target_cached": res.cached})
    typer.echo(f"target {res.key} ({'cached' if res.cached else 'built'} in {res.seconds:.2f} s): "
               f"{len(res.truth.hemi_ids)} hemispheres, {len(res.truth.board_ids)} boards, "
               f"{len(res.truth.light_ids)} lights, {tess['n_triangles']} triangles, "
               f"max deviation {tess['max_deviation_m'] * 1000:.2f} mm (tolerance {tess['tolerance_m'] * 1000:.1f} mm)")
    typer.echo(f"wrote {run.root}")


@app.command()
def run(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
        set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
        quiet: bool = typer.Option(False, "--quiet", help="No progress output.")) -> None:
    """Run every stage of the chain on a scenario; manifest.json is written last."""
    from hdtsim.campaign.runner import run_scenario

    sc = load(scenario, set_, seed)
    res = run_scenario(sc, out, progress=None if quiet else typer.echo)
    if not quiet:
        total = sum(res.timings_s.values())
        typer.echo(f"run complete in {total:.1f} s: {res.run.root} (manifest {res.run.manifest_path})")
        report = res.run.validation / "report.html"
        if report.exists():
            typer.echo(f"report: {report}")
            typer.echo(f"metrics: {res.run.validation / 'metrics.json'}")


@app.command()
def validate(run_dir: Path = typer.Argument(..., help="A run directory with products/ (see `hdtsim process`)."),
             scenario: Optional[str] = typer.Option(None, "--scenario",
                                                    help="Scenario for the thresholds (default: the run's manifest)."),
             set_: Optional[List[str]] = SetOpt) -> None:
    """Grade a run's products against its exact truth: validation/metrics.json, report.html, figures/."""
    from hdtsim.campaign.scenario import Scenario
    from hdtsim.core.rundir import RunDir
    from hdtsim.validation.stage import validate_and_report

    run = RunDir(run_dir)
    if not run.is_complete():
        _fail(ValueError(f"{run_dir}: no manifest.json (not a complete run directory)"))
    if scenario is not None:
        sc = load(scenario, set_)
    else:
        from hdtsim.campaign.scenario import apply_overrides
        from hdtsim.core.config import format_validation_error
        from pydantic import ValidationError

        try:
            sc = Scenario.model_validate(apply_overrides(run.read_manifest()["config"], set_ or []))
        except ValidationError as exc:
            _fail(ConfigError(format_validation_error(exc), source=str(run.manifest_path)))
        except ConfigError as exc:
            _fail(exc)
    t0 = time.perf_counter()
    m = validate_and_report(run, sc)
    run.write_manifest(config=sc.to_dict(), seed=sc.seed, stage="validate",
                       timings_s={"validate": time.perf_counter() - t0})
    n = m["hazards"].get("n_true")
    found = {k: v.get("n_detected") for k, v in m["hazards"].items() if isinstance(v, dict) and "n_detected" in v}
    typer.echo(f"hazards: {n} true; detected {found}")
    typer.echo(f"report: {run.validation / 'report.html'}")


@app.command()
def simulate(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
             set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
             no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild the target even if cached.")) -> None:
    """Build the target and simulate the instrumented sled: truth/trajectory.parquet, truth/alignment.json,
    sensors/{imu,ldm,accel}.parquet, sensors/{timing,alignment}.json."""
    from hdtsim.core.rundir import RunDir
    from hdtsim.sled.simulate import simulate_sled, write_sled_run
    from hdtsim.targets.build import build_target_into_run
    from hdtsim.targets.truth import build_truth

    sc = load(scenario, set_, seed)
    t0 = time.perf_counter()
    # compute the sled run first (from the analytic target model): a profile that cannot fit the
    # track fails before anything is written
    try:
        res = simulate_sled(sc.sled, sc.instruments, build_truth(sc.target), sc.seed)
    except ConfigError as exc:
        _fail(exc)
    t_sled = time.perf_counter() - t0
    run = RunDir(out)
    t1 = time.perf_counter()
    tres = build_target_into_run(sc.target, run, sc.seed, use_cache=not no_cache)
    t_target = time.perf_counter() - t1
    t2 = time.perf_counter()
    write_sled_run(run, res, sc.sled)
    t_write = time.perf_counter() - t2
    run.write_manifest(config=sc.to_dict(), seed=sc.seed, stage="simulate",
                       timings_s={"target": t_target, "sled": t_sled, "sled_write": t_write,
                                  **{f"sled.{k}": v for k, v in res.seconds.items()}},
                       extra={"target_key": tres.key, "target_cached": tres.cached, "sled_facts": res.facts,
                              "sled_events_s": dict(res.trajectory.events)})
    f = res.facts
    typer.echo(f"sled: peak {f['peak_speed_m_s']:.2f} m/s, {f['speed_at_window_start_m_s']:.2f} m/s at the window start, "
               f"rest at z = {f['rest_position_z_m']:.1f} m; {len(res.imu['t_s'])} IMU, {len(res.ldm['t_s'])} LDM, "
               f"{len(res.qflex['t_s'])} accelerometer samples ({t_sled:.2f} s)")
    typer.echo(f"wrote {run.root}")


@app.command()
def scan(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
         set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
         no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild the target even if cached."),
         las: bool = typer.Option(False, "--las", help="Also write sensors/lidar.las (whole run, LIDAR frame).")) -> None:
    """Scan the target with the LIDAR from the exact sled trajectory: sensors/lidar.parquet,
    truth/lidar_truth.parquet (+ lidar_returns_truth, lidar_truth_parts)."""
    from hdtsim.campaign.runner import run_scenario

    sc = load(scenario, set_, seed)
    t0 = time.perf_counter()
    res = run_scenario(sc, out, stages=["scan"], use_cache=not no_cache, manifest_stage="scan")
    run, info = res.run, res.extra["lidar"]
    if las:
        from hdtsim.lidarsim.io import write_las

        write_las(run.sensors / "lidar.las", res.context["lidar"].record.returns)
        run.write_manifest(config=sc.to_dict(), seed=sc.seed, stage="scan", timings_s=res.timings_s,
                           extra={"stages_run": ["target", "scan"], **res.extra})
    typer.echo(f"lidar: {info['pulses']} pulses x {info['subrays_per_pulse']} sub-rays, {info['returns']} returns, "
               f"{info['frames']} frames, {info['scans_of_target']} scans of the target "
               f"({time.perf_counter() - t0:.2f} s)")
    typer.echo(f"wrote {run.root}")


@app.command()
def digicam(scenario: str = ScenarioArg, out: Path = typer.Option(..., "--out", help="Run directory."),
            set_: Optional[List[str]] = SetOpt, seed: Optional[int] = SeedOpt,
            no_cache: bool = typer.Option(False, "--no-cache", help="Rebuild the target even if cached.")) -> None:
    """Build the target, simulate the sled and render the digicam: sensors/digicam/ (frames, calibration
    views, frames.parquet) and truth/digicam_truth.parquet."""
    from hdtsim.campaign.runner import run_scenario

    sc = load(scenario, set_, seed)
    t0 = time.perf_counter()
    res = run_scenario(sc, out, stages=["digicam"], use_cache=not no_cache, manifest_stage="digicam")
    dres = res.context["digicam"]
    total = time.perf_counter() - t0
    fr = dres.seconds.get("digicam.frames", 0.0)
    typer.echo(f"digicam: {dres.n_frames} frames ({fr:.1f} s, {dres.n_frames / max(fr, 1e-9):.1f} frames/s), "
               f"LED frame {dres.led_frame}, up to {dres.stats['subframes_max']} motion-blur sub-frames; {total:.1f} s in all")
    typer.echo(f"wrote {res.run.root}")


def _pipeline_config(run_root: Path, scenario: Optional[str], overrides: Optional[List[str]]):
    """The pipeline section: from --scenario (with --set), else from RUN/manifest.json's resolved
    config (with --set pipeline.x=... applied), else the defaults."""
    from hdtsim.campaign.scenario import apply_overrides
    from hdtsim.core.config import format_validation_error
    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline.config import PipelineConfig
    from pydantic import ValidationError

    if scenario is not None:
        return load(scenario, overrides).pipeline, "scenario " + scenario
    manifest = RunDir(run_root).read_manifest()
    raw = {"pipeline": dict(manifest.get("config", {}).get("pipeline") or {})}
    source = f"{run_root}/manifest.json" if manifest else "defaults (no manifest.json)"
    bad = [o for o in overrides or [] if not o.strip().startswith("pipeline.")]
    if bad:
        _fail(ConfigError([(b, "without --scenario only pipeline.* fields can be overridden") for b in bad],
                          source="--set"))
    try:
        raw = apply_overrides(raw, overrides or [])
        return PipelineConfig.model_validate(raw["pipeline"]), source
    except ConfigError as exc:
        _fail(exc)
    except ValidationError as exc:
        _fail(ConfigError(format_validation_error(exc, prefix="pipeline"), source=source))


@app.command()
def process(run_dir: Path = typer.Argument(..., help="Run directory (its sensors/ are read, never truth/)."),
            scenario: Optional[str] = typer.Option(None, "--scenario",
                                                   help="Take the pipeline section from this scenario instead of "
                                                        "RUN/manifest.json."),
            set_: Optional[List[str]] = SetOpt,
            quiet: bool = typer.Option(False, "--quiet", help="No progress output.")) -> None:
    """Run the detection chain on a run's recordings: products/traj_<name>.parquet, points_<name>.parquet,
    maps_<name>.npz, site_<name>.json, attitude_frames.parquet, calibration.json, process.json."""
    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline.process import process as run_process

    if not (run_dir / "sensors").is_dir():
        _fail(FileNotFoundError(f"{run_dir}: no sensors/ directory"))
    cfg, source = _pipeline_config(run_dir, scenario, set_)
    run = RunDir(run_dir)
    t0 = time.perf_counter()
    res = run_process(run, cfg, progress=None if quiet else (lambda m: typer.echo(f"[process] {m}")))
    total = time.perf_counter() - t0
    manifest = run.read_manifest()
    config = dict(manifest.get("config") or {})
    config["pipeline"] = cfg.model_dump(mode="json")
    run.write_manifest(config=config, seed=int(manifest.get("seed", 0)), stage="process",
                       timings_s={"process": total, **{f"process.{k}": v for k, v in res.timings_s.items()}},
                       extra={"process": {**res.to_json(), "pipeline_config_source": source}})
    if not quiet:
        for k, why in res.skipped.items():
            typer.echo(f"skipped {k}: {why}")
        typer.echo(f"process: {len(res.trajectories)} trajectories ({', '.join(res.trajectories)}), "
                   f"{len(res.products)} products in {total:.1f} s")
        typer.echo(f"wrote {run.products}")


# campaigns and regression (campaign/campaign_cli.py)
from hdtsim.campaign.campaign_cli import campaign_app, regress_cmd  # noqa: E402

app.add_typer(campaign_app, name="campaign")
app.command("regress")(regress_cmd)


def _user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean bad input (exit 2, one `error:` line), not a bug in hdtsim."""
    from hdtsim.core.schemas import SchemaError
    from hdtsim.core.yamlio import YamlError

    out: list[type[BaseException]] = [ConfigError, YamlError, SchemaError, FileNotFoundError, NotADirectoryError,
                                      IsADirectoryError, PermissionError, FileExistsError]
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
