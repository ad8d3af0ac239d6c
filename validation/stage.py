"""The validate stage: grade the run, write validation/metrics.json, report.html and figures/*.png."""
from __future__ import annotations

import math
from typing import Any

from hdtsim.core.rundir import RunDir, package_versions, write_bytes_atomic, write_json_atomic, write_text_atomic
from hdtsim.validation.report import build_report
from hdtsim.validation.validate import validate_run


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
                        extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Grade the run; `timings_s`/`extra` are what the earlier stages recorded (else the manifest's)."""
    manifest = run.read_manifest()
    timings = dict(manifest.get("timings_s", {}))
    timings.update(timings_s or {})
    ext = dict(manifest.get("extra", {}))
    ext.update(extra or {})
    hz = getattr(scenario.pipeline, "hazards", None)
    val = validate_run(run, roughness_threshold_m=getattr(hz, "roughness_threshold_m", 0.5),
                       slope_threshold_deg=getattr(hz, "slope_threshold_deg", 15.0))
    lidar_extra = ext.get("lidar", {}) if isinstance(ext.get("lidar"), dict) else {}
    if "scans_of_target" in lidar_extra:
        val.metrics["lidar"]["scans_of_target"] = lidar_extra["scans_of_target"]
    val.metrics["timing_s"] = timings
    metrics = _clean(val.metrics)
    run.validation.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run.validation / "metrics.json", metrics)
    stages = list(manifest.get("stages", [])) or list(timings)
    rep = build_report(val, {**manifest, "config": scenario.to_dict(), "seed": scenario.seed, "timings_s": timings,
                             "stages": [s for s in stages if "." not in s] + ["validate"],
                             "versions": manifest.get("versions") or package_versions()})
    write_text_atomic(run.validation / "report.html", rep.render())
    for name, png in rep.pngs.items():
        write_bytes_atomic(run.validation / "figures" / f"{name}.png", png)
    return metrics
