"""The public Python API of hdtsim (docs/api.md): scenarios, stages and their tables.

    import hdtsim

    sc = hdtsim.scenario("small", overrides=["lidar.waveform.timing=peak"], seed=3)
    run = hdtsim.scan(sc, "runs/small-scan")       # target + LIDAR only
    returns = run.table("sensors/lidar.parquet")    # a pyarrow.Table
    run = hdtsim.run(sc, "runs/small")             # every stage, manifest last
    run.metrics["hazards"]["n_true"]

Every function takes a validated `Scenario` (or a built-in name / YAML path, validated here) and a
run directory, runs through the same runner as the command line (`campaign.runner`), and returns a
`Run`: the directory, the stage timings and the stages' in-memory results. Tables come back as Arrow
tables (`Run.table`), or as a dict of numpy arrays (`Run.arrays`); pandas is optional
(`Run.table(...).to_pandas()`, `pip install hdtsim[pandas]`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Sequence

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np
    import pyarrow as pa

    from hdtsim.campaign.scenario import Scenario
    from hdtsim.core.rundir import RunDir
    from hdtsim.pipeline.config import PipelineConfig
    from hdtsim.pipeline.process import ProcessResult

STAGES: tuple[str, ...] = ("target", "simulate", "scan", "digicam", "process", "validate")



def scenario(name_or_path: "str | Path" = "hdt1b", overrides: Iterable[str] = (),
             seed: int | None = None) -> "Scenario":
    """A validated scenario: a built-in name (`hdtsim scenarios`) or a YAML file, with dotted
    `a.b.c=value` overrides (as `--set`) and an optional run seed. Raises core.config.ConfigError
    naming the field and the reason."""
    from hdtsim.campaign.scenario import load_scenario

    return load_scenario(name_or_path, list(overrides), seed=seed)


def _scenario(sc: "Scenario | str | Path") -> "Scenario":
    from hdtsim.campaign.scenario import Scenario

    return sc if isinstance(sc, Scenario) else scenario(sc)


@dataclass
class Run:
    """A run directory and what the runner returned for it."""

    path: Path
    timings_s: dict[str, float] = field(default_factory=dict)
    results: dict[str, Any] = field(default_factory=dict)

    @property
    def dir(self) -> "RunDir":
        from hdtsim.core.rundir import RunDir

        return RunDir(self.path)

    @property
    def manifest(self) -> dict[str, Any]:
        return self.dir.read_manifest()

    @property
    def metrics(self) -> dict[str, Any]:
        """validation/metrics.json (after the validate stage)."""
        p = self.path / "validation" / "metrics.json"
        if not p.exists():
            raise FileNotFoundError(f"{p}: no metrics (run the validate stage)")
        return json.loads(p.read_text())

    def files(self, pattern: str = "**/*.parquet") -> list[str]:
        """The run's files matching a glob, relative to the run directory."""
        return sorted(str(p.relative_to(self.path)) for p in self.path.glob(pattern) if p.is_file())

    def table(self, name: str) -> "pa.Table":
        """A Parquet table of the run as a pyarrow.Table, by its path in the run directory
        ("sensors/lidar.parquet", "products/traj_flight.parquet"; the suffix may be left out).
        Column units are in the schema metadata (`hdtsim.units`)."""
        import pyarrow.parquet as pq

        p = self.path / name
        if not p.exists() and p.suffix != ".parquet":
            p = p.with_name(p.name + ".parquet")
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such table in the run (have: {', '.join(self.files())})")
        return pq.read_table(p)

    def arrays(self, name: str) -> "dict[str, np.ndarray]":
        """A Parquet table of the run as a dict of numpy arrays (list columns stay Python lists)."""
        t = self.table(name)
        return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def run(sc: "Scenario | str | Path", out: "str | Path", stages: Sequence[str] | None = None,
        progress: Callable[[str], None] | None = None, use_cache: bool = True, overwrite: bool = False) -> Run:
    """Run the chosen stages (default: all, see STAGES) and those they need into `out`, through its
    staging directory (the manifest last, then one rename). The same runner as `hdtsim run`: `out`
    may hold a run of the same configuration (the stages are added), or anything with `overwrite`."""
    from hdtsim.campaign.runner import run_scenario

    res = run_scenario(_scenario(sc), out, stages=list(stages) if stages is not None else None,
                       progress=progress, use_cache=use_cache, overwrite=overwrite, command="hdtsim.api.run")
    return Run(Path(res.run.root), dict(res.timings_s), dict(res.context.results) if res.context else {})


def target(sc: "Scenario | str | Path", out: "str | Path") -> Run:
    """The target alone: truth/target.{step,ply,json}, sensors/survey.csv."""
    return run(sc, out, ["target"])


def simulate(sc: "Scenario | str | Path", out: "str | Path") -> Run:
    """Target and sled: trajectory, alignment, IMU, LDM, accelerometers, timing."""
    return run(sc, out, ["simulate"])


def scan(sc: "Scenario | str | Path", out: "str | Path") -> Run:
    """Target and the scanning LIDAR over the sled's exact motion: sensors/lidar.parquet and truth."""
    return run(sc, out, ["scan"])


def digicam(sc: "Scenario | str | Path", out: "str | Path") -> Run:
    """Target and the digicam: sensors/digicam/ and truth/digicam_truth.parquet."""
    return run(sc, out, ["digicam"])


def process(run_dir: "str | Path | Run", pipeline: "PipelineConfig | None" = None,
            trust_plugins: bool = False) -> "ProcessResult":
    """The detection chain on a run's sensors/ (never truth/): products/ rewritten whole through the
    staging directory, the manifest updated (as `hdtsim process`). The pipeline configuration is the
    given one, else the run's manifest's, else the defaults."""
    from hdtsim.campaign.runner import manifest_pipeline_config, process_run_dir
    from hdtsim.core.rundir import RunDir

    rd = RunDir(run_dir.path if isinstance(run_dir, Run) else Path(run_dir))
    source = "the caller"
    if pipeline is None:
        pipeline, source = manifest_pipeline_config(rd, trust_plugins=trust_plugins)
    res = process_run_dir(rd, pipeline, source, command="hdtsim.api.process")
    return res.extra["process_result"]


def validate(run_dir: "str | Path | Run", sc: "Scenario | str | Path | None" = None) -> dict[str, Any]:
    """Grade a processed run against its truth: validation/metrics.json and report.html; returns the
    metrics. The scenario (for the thresholds) defaults to the run's manifest."""
    from hdtsim.campaign.runner import validate_run_dir
    from hdtsim.campaign.scenario import Scenario
    from hdtsim.core.rundir import RunDir

    rd = RunDir(run_dir.path if isinstance(run_dir, Run) else Path(run_dir))
    if not rd.is_complete():
        raise FileNotFoundError(f"{rd.manifest_path}: no manifest (not a complete run directory)")
    manifest = rd.read_manifest()
    scen = _scenario(sc) if sc is not None else Scenario.model_validate(manifest["config"])
    return validate_run_dir(rd, scen, manifest, command="hdtsim.api.validate").extra["validation_metrics"]


def read_table(path: "str | Path") -> "pa.Table":
    """Any hdtsim Parquet table as a pyarrow.Table (units in the schema metadata)."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(path))
