"""The chain's array-level composition (no file I/O): each stage is called through the plug-in
registry with its config section, so a user's implementation replaces the default by name."""
from __future__ import annotations

import numpy as np

from hdtsim.pipeline.config import PipelineConfig
from hdtsim.pipeline.hazards import HazardMaps, MapFrame
from hdtsim.pipeline.plugins import call_stage
from hdtsim.pipeline.site import SiteResult


def map_extent(frame: MapFrame, survey_points_m: np.ndarray, margin_m: float) -> tuple[float, float, float, float]:
    uvh = frame.to_map(survey_points_m)
    return (float(uvh[:, 0].min() - margin_m), float(uvh[:, 0].max() + margin_m),
            float(uvh[:, 1].min() - margin_m), float(uvh[:, 1].max() + margin_m))


def hazards_and_site(points_mrf: np.ndarray, frame: MapFrame, extent, cfg: PipelineConfig) -> tuple[HazardMaps, SiteResult]:
    maps = call_stage("hazards", cfg.hazards, points_mrf, frame, extent)
    site = call_stage("site", cfg.site, maps)
    return maps, site
