"""What the surveyor measures with a total station: monuments, track markers, board corners,
hemisphere centres and radii, lights and the LDM range centre, each with Gaussian errors drawn
from the run's `targets.survey` stream."""
from __future__ import annotations

import numpy as np

from hdtsim.core.survey import SURVEY_COLUMNS, SURVEY_KINDS, Survey  # noqa: F401  (re-exported)
from hdtsim.targets.config import SurveyConfig
from hdtsim.targets.truth import TargetTruth


def survey_target(truth: TargetTruth, cfg: SurveyConfig, rng: np.random.Generator) -> Survey:
    kinds, ids, pts, radii = [], [], [], []

    def add(kind: str, names, xyz, r=None):
        xyz = np.asarray(xyz, float).reshape(-1, 3)
        kinds.extend([kind] * len(xyz))
        ids.extend(names)
        pts.append(xyz)
        radii.append(np.full(len(xyz), np.nan) if r is None else np.asarray(r, float))

    add("monument", [f"M{i}" for i in range(len(truth.monument_mrf_m))], truth.monument_mrf_m)
    add("track_marker", [f"T{i}" for i in range(len(truth.track_marker_mrf_m))], truth.track_marker_mrf_m)
    add("board_corner", [f"{b}:{k}" for b in truth.board_ids for k in range(4)],
        truth.board_corners_mrf_m.reshape(-1, 3))
    add("hemisphere", list(truth.hemi_ids), truth.hemi_center_mrf_m, truth.hemi_radius_m)
    add("light", list(truth.light_ids), truth.light_position_mrf_m)
    add("ldm_range_centre", ["LDM"], truth.ldm_range_centre_mrf_m)

    xyz = np.concatenate(pts)
    radius = np.concatenate(radii)
    kind = np.asarray(kinds, dtype=object)
    # M0 defines the MRF origin: it is exact by construction, every other point carries survey error
    noise = rng.normal(0.0, cfg.point_sigma_m, xyz.shape)
    noise[0] = 0.0
    r_noise = rng.normal(0.0, cfg.radius_sigma_m, radius.shape)
    sigma = np.full(len(xyz), cfg.point_sigma_m)
    sigma[0] = 0.0
    return Survey(kind, np.asarray(ids, dtype=object), xyz + noise,
                  np.where(np.isnan(radius), np.nan, radius + r_noise), sigma)
