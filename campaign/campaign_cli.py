"""`hdtsim campaign ...` and `hdtsim regress ...` (registered on the main app in campaign/cli.py).

    hdtsim campaign FILE --out DIR [--workers N] [--scheduler ADDRESS|local]   (= hdtsim campaign run ...)
    hdtsim campaign report DIR [--html PATH]
    hdtsim campaign results DIR          rebuild DIR/results.parquet from the case directories
    hdtsim regress DIR --baseline BASELINE.parquet [--tolerances FILE] [--save-baseline]

Exit status: 0 success; 1 failed cases (campaign) or a degradation beyond tolerance (regress);
2 a bad configuration, or DIR holds another campaign (without --overwrite); 3 another campaign
process holds DIR.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperGroup

from hdtsim.core.config import ConfigError


class _CampaignGroup(TyperGroup):
    """`hdtsim campaign FILE ...` is `hdtsim campaign run FILE ...`."""

    def parse_args(self, ctx, args):
        if args and not args[0].startswith("-") and args[0] not in self.commands:
            args = ["run", *args]
        return super().parse_args(ctx, args)


campaign_app = typer.Typer(cls=_CampaignGroup, add_completion=False, no_args_is_help=True,
                           pretty_exceptions_enable=False,
                           help="Run a campaign of many cases (sweeps, Monte Carlo), report it, rebuild its table. "
                                "`hdtsim campaign FILE --out DIR` is short for `hdtsim campaign run FILE --out DIR`.")


def _fail(exc: Exception, code: int = 2) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(code)


QuietOpt = typer.Option(False, "--quiet", "-q", help="No progress bar or notes: results and errors only.")


class _Progress:
    """A progress bar over cases (rich, on stderr) with ok/failed counts; failures printed as they happen.
    No bar with --quiet or when stderr is not a terminal (failures are still printed, one line each)."""

    def __init__(self, quiet: bool, stream=None):
        stream = stream if stream is not None else sys.stderr
        self.stream = stream
        self.quiet = quiet or not bool(getattr(stream, "isatty", lambda: False)())
        self.bar = None
        self.task = None

    def __call__(self, event, row, summary) -> None:
        if self.quiet:
            if event == "failed":
                typer.echo(f"FAILED case {row['index']} [{row['case_id']}]: {row['error']}", err=True)
            return
        if event == "start":
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self.bar = Progress(TextColumn("cases"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("[green]{task.fields[ok]} ok[/] [red]{task.fields[failed]} failed[/]"),
                                TimeElapsedColumn(), TimeRemainingColumn(), console=Console(file=self.stream),
                                redirect_stdout=bool(sys.stdout.isatty()), redirect_stderr=False)
            self.bar.start()
            self.task = self.bar.add_task("cases", total=summary.n_cases, ok=0, failed=0)
            return
        if event == "failed":
            self.bar.console.print(f"[red]FAILED[/] case {row['index']} [{row['case_id']}]: {row['error']}")
        self.bar.update(self.task, advance=1, ok=summary.n_ok, failed=summary.n_failed)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


@campaign_app.command("run")
def run_cmd(file: Path = typer.Argument(..., help="Campaign file (YAML)."),
            out: Path = typer.Option(..., "--out", help="Campaign directory (created; re-run to resume)."),
            workers: Optional[int] = typer.Option(None, "--workers", "-j",
                                                  help="Worker processes (default: the core count; 0: in this process)."),
            scheduler: Optional[str] = typer.Option(None, "--scheduler",
                                                    help="Dask scheduler address (tcp://host:8786), or 'local' for a LocalCluster."),
            dry_run: bool = typer.Option(False, "--dry-run", help="List the cases and exit."),
            quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar (failures are still printed)."),
            prewarm: bool = typer.Option(True, "--prewarm/--no-prewarm",
                                         help="Build each distinct target once before dispatching the cases."),
            overwrite: bool = typer.Option(False, "--overwrite",
                                           help="Replace what DIR holds when it is another campaign (refused "
                                                "without it)."),
            threads: Optional[int] = typer.Option(None, "--threads-per-worker", min=0, max=4096,
                                                  help="numba/Dr.Jit threads of each local worker (default: the "
                                                       "cores shared out among the workers; 0: no limit).")) -> None:
    """Run (or resume) every case of a campaign; writes DIR/results.parquet."""
    from hdtsim.campaign.executor import CampaignLocked, CampaignMismatch, SharedStorageError, run_campaign
    from hdtsim.campaign.sweep import load_and_expand

    try:
        exp = load_and_expand(file)
    except ConfigError as exc:
        _fail(exc)
    if dry_run:
        for c in exp.cases:
            typer.echo(c.label())
        typer.echo(f"{len(exp.cases)} cases")
        return
    prog = _Progress(quiet)
    try:
        summary = run_campaign(exp, out, workers=workers, scheduler=scheduler, progress=prog, prewarm=prewarm,
                               overwrite=overwrite, threads="auto" if threads is None else (threads or None))
    except CampaignLocked as exc:
        _fail(exc, 3)
    except (CampaignMismatch, SharedStorageError) as exc:
        prog.close()
        _fail(exc, 2)
    finally:
        prog.close()
    typer.echo(f"{summary.n_cases} cases: {summary.n_ok} ok ({summary.n_already_done} done before), "
               f"{summary.n_failed} failed, {summary.elapsed_s:.1f} s; results in {Path(out) / 'results.parquet'}")
    if summary.n_failed:
        raise typer.Exit(1)


@campaign_app.command("report")
def report_cmd(dir: Path = typer.Argument(..., help="Campaign directory."),
               html: Optional[Path] = typer.Option(None, "--html", help="Output (default: DIR/report.html)."),
               quiet: bool = QuietOpt) -> None:
    """An HTML summary: every metric against every swept parameter (spread over repetitions)."""
    from hdtsim.campaign.campaign_report import write_report

    res = Path(dir) / "results.parquet"
    if not res.exists():
        _fail(FileNotFoundError(f"{res}: no results table (run the campaign first)"))
    path = write_report(dir, html)
    if not quiet:
        typer.echo(f"wrote {path}")


@campaign_app.command("results")
def results_cmd(dir: Path = typer.Argument(..., help="Campaign directory."), quiet: bool = QuietOpt) -> None:
    """Rebuild DIR/results.parquet from campaign.json and the case directories."""
    from hdtsim.campaign.executor import rebuild_results

    path = rebuild_results(dir)
    if not quiet:
        typer.echo(f"wrote {path}")


def regress_cmd(dir: Path = typer.Argument(..., help="Campaign directory (or a results .parquet)."),
                baseline: Path = typer.Option(..., "--baseline", help="Baseline results table (.parquet)."),
                tolerances: Optional[Path] = typer.Option(None, "--tolerances", help="Tolerances file (YAML)."),
                save_baseline: bool = typer.Option(False, "--save-baseline",
                                                   help="Write DIR's results as the baseline and exit."),
                match: str = typer.Option("params", "--match",
                                          help="Pair cases by 'params' (swept values + seed) or 'id' (case id)."),
                show: str = typer.Option("moved", "--show", help="Rows to print: 'moved', 'degraded' or 'all'."),
                quiet: bool = QuietOpt) -> None:
    """Compare a campaign's metrics with a stored baseline case by case; exit 1 on a degradation."""
    from hdtsim.campaign.regress import compare, format_table, load_tolerances, results_path, save_baseline_file

    try:
        current = results_path(dir)
        if save_baseline:
            save_baseline_file(current, baseline)
            if not quiet:
                typer.echo(f"wrote baseline {baseline}")
            return
        tol = load_tolerances(tolerances)
        rep = compare(current, baseline, tol, match=match)
    except (ConfigError, FileNotFoundError, ValueError) as exc:
        _fail(exc)
    if not quiet:
        typer.echo(format_table(rep, show=show))
    else:
        typer.echo("regress: " + ("passed" if rep.passed else "DEGRADED"))
    if not rep.passed:
        raise typer.Exit(1)
