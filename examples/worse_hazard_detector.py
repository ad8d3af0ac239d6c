"""A deliberately worse hazard detector, plugged into the chain to show `hdtsim regress` catching it.

It is the paper's detector with the roughness and slope thresholds multiplied by `factor` (default 3):
hemispheres that should be hazards are no longer flagged. Plug it in with
    pipeline.hazards.impl: "worse_hazard_detector:lenient_hazards"
and examples/ on PYTHONPATH (see examples/campaign_regress_worse.yaml).
"""
from __future__ import annotations

from hdtsim.pipeline.hazards import detect_hazards


def lenient_hazards(points_mrf, frame, extent, cfg, factor: float = 3.0, **_ignored):
    worse = cfg.model_copy(update={"roughness_threshold_m": cfg.roughness_threshold_m * factor,
                                   "slope_threshold_deg": min(89.0, cfg.slope_threshold_deg * factor)})
    return detect_hazards(points_mrf, frame, extent, worse)
