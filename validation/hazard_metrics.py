"""Same-hazards test: detected hazards against the hazards the analytic target really has.

A true hazard is a hemisphere with radius >= the roughness threshold (the paper's criterion).
It is *detected* when at least one map bin whose centre lies within its footprint (the disc of
radius R around its centre, projected on the target plane) exceeds a threshold, before the
lander-size dilation. Roughness and slope are properties of the lander's footprint (a disc of radius
D/2 around the bin, the paper's ref. [2]), so a bin is rightly flagged when its footprint reaches a
hemisphere: exceeding bins farther than R + D/2 + one bin from every hemisphere (of any radius) are
false alarms; their area is reported (without a lander diameter: R + one bin, the old, stricter
definition, which counts the footprint's own reach as false alarm).

The site check runs on the analytic model: within the lander's footprint disc (radius D/2 on the
target plane) the true surface is the plane plus the hemisphere caps; a site is truly safe when the
highest cap point inside the disc is below the roughness threshold above the plane (a hemisphere of
radius = threshold is a true hazard, so its apex in the footprint makes the site unsafe; the plane's
own slope is zero in its frame) and the disc lies on the wall, on one column of vans (not across a
gap between vans, a 1 m wide hole as deep as the vans).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdtsim.targets.truth import TargetTruth


def _project(truth: TargetTruth, p_mrf: np.ndarray) -> np.ndarray:
    """Points projected onto the target plane (MRF)."""
    p = np.atleast_2d(np.asarray(p_mrf, float))
    return p - np.outer(truth.plane.signed_distance_m(p), truth.plane.normal)


@dataclass(frozen=True)
class HazardDetection:
    hazard_ids: tuple[str, ...]
    radius_m: np.ndarray
    detected: np.ndarray  # (H,) bool
    n_bins_in_footprint: np.ndarray  # (H,) bins with data inside the footprint
    false_alarm_area_m2: float

    def summary(self) -> dict:
        missed = [h for h, d in zip(self.hazard_ids, self.detected) if not d]
        by_r: dict[str, dict[str, int]] = {}
        for r, d in zip(self.radius_m, self.detected):
            k = f"{r:.2f}"
            by_r.setdefault(k, {"n_true": 0, "n_detected": 0})
            by_r[k]["n_true"] += 1
            by_r[k]["n_detected"] += int(d)
        return {"n_true": int(len(self.hazard_ids)), "n_detected": int(self.detected.sum()),
                "missed_ids": missed, "false_alarm_area_m2": float(self.false_alarm_area_m2),
                "by_radius_m": by_r}


def detect_hazards(truth: TargetTruth, bin_centres_mrf_m: np.ndarray, exceeds: np.ndarray, bin_size_m: float,
                   roughness_threshold_m: float, has_data: np.ndarray | None = None,
                   lander_diameter_m: float = 0.0) -> HazardDetection:
    """Grade an exceedance map (bins given by their centres in the MRF) against the true hazards."""
    centres = np.asarray(bin_centres_mrf_m, float).reshape(-1, 3)
    exceeds = np.asarray(exceeds, bool).ravel()
    has_data = np.ones(len(centres), bool) if has_data is None else np.asarray(has_data, bool).ravel()
    idx = truth.true_hazards(roughness_threshold_m)
    c_plane = _project(truth, truth.hemi_center_mrf_m) if len(truth.hemi_radius_m) else np.zeros((0, 3))
    b_plane = _project(truth, centres)
    d = np.linalg.norm(b_plane[:, None, :] - c_plane[None, :, :], axis=2) if len(c_plane) else np.zeros((len(centres), 0))
    inside = d <= truth.hemi_radius_m[None, :]
    detected = np.array([bool(np.any(exceeds & inside[:, i])) for i in idx], bool)  # per hazard, not per bin
    n_bins = np.array([int(np.sum(has_data & inside[:, i])) for i in idx], int)
    reach = truth.hemi_radius_m[None, :] + lander_diameter_m / 2.0 + bin_size_m
    near_any = np.any(d <= reach, axis=1) if d.shape[1] else np.zeros(len(centres), bool)
    fa_area = float(np.sum(exceeds & ~near_any) * bin_size_m**2)
    return HazardDetection(tuple(truth.hemi_ids[i] for i in idx), truth.hemi_radius_m[idx], detected, n_bins, fa_area)


def max_cap_height_in_disc_m(truth: TargetTruth, site_mrf_m: np.ndarray, radius_m: float) -> float:
    """Highest point of the analytic surface above the target plane within a disc on the plane."""
    s = _project(truth, site_mrf_m)[0]
    if not len(truth.hemi_radius_m):
        return 0.0
    c = _project(truth, truth.hemi_center_mrf_m)
    base = truth.plane.signed_distance_m(truth.hemi_center_mrf_m)  # centre offset from the plane
    delta = np.linalg.norm(c - s, axis=1)
    R = truth.hemi_radius_m
    gap = np.maximum(delta - radius_m, 0.0)  # nearest in-disc distance to each hemisphere axis
    h = np.where(gap < R, np.sqrt(np.maximum(R**2 - gap**2, 0.0)), 0.0) + np.where(gap < R, base, 0.0)
    return float(max(h.max(), 0.0))


def site_truly_safe(truth: TargetTruth, site_mrf_m: np.ndarray, lander_diameter_m: float,
                    roughness_threshold_m: float) -> dict:
    """Is the selected site safe on the analytic model (and on the wall)?"""
    r = lander_diameter_m / 2
    h = max_cap_height_in_disc_m(truth, site_mrf_m, r)
    w = truth.to_wall(np.atleast_2d(site_mrf_m))[0]
    on_wall = bool(r <= w[0] <= truth.wall_length_m - r and r <= w[1] <= truth.wall_height_m - r)
    vans = getattr(truth, "van_corners_mrf_m", None)
    if vans is not None and len(vans):
        vw = truth.to_wall(np.asarray(vans, float).reshape(-1, 3)).reshape(np.shape(vans))
        u_lo, u_hi = vw[..., 0].min(axis=1), vw[..., 0].max(axis=1)
        on_wall &= bool(np.any((u_lo <= w[0] - r + 1e-9) & (w[0] + r <= u_hi + 1e-9)))  # not across a gap
    return {"max_height_m": h, "on_wall": on_wall, "truly_safe": bool(on_wall and h < roughness_threshold_m)}
