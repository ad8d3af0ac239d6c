"""The validate stage: grade the run, write validation/metrics.json, report.html and figures/*.png.

`check_inputs` is what `hdtsim validate` does before grading a run it did not just make: every file
the grading reads must be the one the manifest records (a product changed, added or removed by hand,
or made from other sensors than the run's, is refused, naming the file and the stage that writes it),
and the required truth must be there."""
from __future__ import annotations

import math
from typing import Any

from hdtsim.core.rundir import (RunDir, RunDirError, check_recorded, package_versions, producer_of, stale_records,
                                write_bytes_atomic, write_json_atomic, write_text_atomic)


_TRAJ = ("truth_truth", "flight", "flight_truth", "lidar_aided", "lidar_trn")
# what validate_run reads (relative to the run); the manifest records them as the stage's inputs
INPUTS: tuple[str, ...] = (
    "truth/target.json", "truth/target_surveyed.json", "truth/trajectory.parquet", "truth/alignment.json", "truth/sled.json",
    "sensors/lidar.parquet",
    *(f"products/{kind}_{name}.{ext}" for name in _TRAJ
      for kind, ext in (("traj", "parquet"), ("points", "parquet"), ("maps", "npz"), ("site", "json"))),
    "products/registration_lidar_aided.parquet", "products/registration_lidar_trn.parquet",
)
REQUIRED = ("truth/target.json", "truth/trajectory.parquet")


def check_inputs(run: RunDir, manifest: dict[str, Any]) -> None:
    """Refuse (RunDirError naming the file and its producer) to grade files that are not the run's:
    changed or missing since the manifest recorded them, products the manifest does not record, a
    process record whose inputs are no longer the run's sensors, required truth absent."""
    for rel in REQUIRED:
        if not (run.root / rel).is_file():
            raise RunDirError(f"{run.root / rel}: missing (written by stage {producer_of(rel, manifest)}): validate "
                              "cannot grade without it; rerun that stage into the run")
    check_recorded(run, manifest, INPUTS, "validate", missing_ok=False)
    files = manifest.get("files") or {}
    present = run.hashes_matching(INPUTS)
    for rel in sorted(present):
        if rel.startswith("products/") and rel not in files:
            raise RunDirError(f"{run.root / rel}: not recorded in manifest.json (not made by stage process of this "
                              "run): validate refuses to grade it; rerun hdtsim process on the run")
    process = (manifest.get("stage_io") or {}).get("process")
    if isinstance(process, dict):
        why = stale_records({"process": process}, run.file_hashes()).get("process")
        if why:
            raise RunDirError(f"{run.root / 'products'}: made by stage process from other inputs ({why}): "
                              "validate refuses stale products; rerun hdtsim process on the run")


def _clean(obj: Any) -> Any:
    """NaN/inf become null so metrics.json is strict JSON."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def validate_and_report(run: RunDir, scenario, timings_s: dict[str, float] | None = None,
                        extra: dict[str, Any] | None = None, manifest: dict[str, Any] | None = None) -> dict[str, Any]:
    """Grade the run; `timings_s`/`extra` are what the earlier stages recorded (else the manifest's);
    `manifest`: the run's (default: read from the run; a staging directory has none yet)."""
    manifest = run.read_manifest() if manifest is None else manifest
    timings = dict(manifest.get("timings_s", {}))
    timings.update(timings_s or {})
    ext = dict(manifest.get("extra", {}))
    ext.update(extra or {})
    hz = getattr(scenario.pipeline, "hazards", None)
    from hdtsim.validation.html import FigurePool, figure_workers
    from hdtsim.validation.report import maps_series_job  # matplotlib: imported only when grading
    from hdtsim.validation.validate import read_run_maps

    maps = read_run_maps(run)
    # where CPUs are idle, forked workers draw the figures while this process grades: the hazard maps'
    # from the start (they need only the maps), the others as the report queues them; else (one worker:
    # a campaign worker, a busy machine) every figure is drawn here, after the grading
    with FigurePool(figure_workers(5 + 2 * len(maps))) as pool:
        pool.submit(maps_series_job(maps))
        return _grade_and_report(run, scenario, manifest, timings, ext, hz, maps, pool)


def _grade_and_report(run: RunDir, scenario, manifest, timings, ext, hz, maps, pool) -> dict[str, Any]:
    from hdtsim.validation.report import build_report
    from hdtsim.validation.validate import validate_run

    val = validate_run(run, roughness_threshold_m=getattr(hz, "roughness_threshold_m", 0.5),
                       slope_threshold_deg=getattr(hz, "slope_threshold_deg", 15.0), maps=maps)
    lidar_extra = ext.get("lidar", {}) if isinstance(ext.get("lidar"), dict) else {}
    if "scans_of_target" in lidar_extra:
        val.metrics["lidar"]["scans_of_target"] = lidar_extra["scans_of_target"]
    val.metrics["timing_s"] = timings
    metrics = _clean(val.metrics)
    from hdtsim.validation.verdicts import judge  # the marks, from the metrics as written (NaN as null)

    spec = getattr(getattr(scenario, "validation", None), "verdicts", None)
    metrics["verdicts"] = judge(metrics, scenario.to_dict(), spec).to_json()
    val.metrics["verdicts"] = metrics["verdicts"]
    run.validation.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run.validation / "metrics.json", metrics)
    # the stages recorded in the run directory (stage_io: one entry per stage whatever command ran it;
    # the manifest's "stages" are the commands, e.g. ["run"] after `hdtsim run`), else those timed
    recorded = manifest.get("stage_io")
    stages = list(recorded) if isinstance(recorded, dict) and recorded else list(timings)
    stages = [s for s in stages if "." not in s and s != "validate"]
    rep = build_report(val, {**manifest, "config": scenario.to_dict(), "seed": scenario.seed, "timings_s": timings,
                             "stages": stages + ["validate"],
                             "versions": manifest.get("versions") or package_versions()}, pool=pool)
    write_text_atomic(run.validation / "report.html", rep.render())
    for name, png in rep.pngs.items():
        write_bytes_atomic(run.validation / "figures" / f"{name}.png", png)
    return metrics
