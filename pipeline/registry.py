"""The table of the chain's built-in stage implementations: stage kind -> {registered name:
"package.module:callable"}. A plain table that imports nothing, so the config can check a registered
name without importing any stage, and no stage imports the plug-in machinery (pipeline/plugins.py
imports the callable named here only when the chain runs).

To add a built-in implementation, write its function in a stage module and add its import path here.
"""
from __future__ import annotations

from types import MappingProxyType
from typing import Mapping

STAGE_KINDS = ("centroids", "attitude", "navigation", "motion_correction", "hazards", "site")

BUILTIN: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "centroids": MappingProxyType({"paper": "hdtsim.pipeline.centroids:extract_centroids"}),
    "attitude": MappingProxyType({"paper": "hdtsim.pipeline.attitude:estimate_attitudes"}),
    "navigation": MappingProxyType({"paper": "hdtsim.pipeline.navigation:navigate"}),
    "motion_correction": MappingProxyType({"paper": "hdtsim.pipeline.motion_correction:motion_correct"}),
    "hazards": MappingProxyType({"paper": "hdtsim.pipeline.hazards:detect_hazards"}),
    "site": MappingProxyType({"paper": "hdtsim.pipeline.site:select_site"}),
})
