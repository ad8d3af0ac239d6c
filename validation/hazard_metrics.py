"""Same-hazards test: detected hazards against the hazards the analytic target really has.

A true hazard is a hemisphere with radius >= the roughness threshold (the paper's criterion).
It is *detected* when at least one map bin whose centre lies within its footprint (the disc of
radius R around its centre, projected on the target plane) exceeds a threshold, before the
lander-size dilation. Roughness and slope are properties of the lander's footprint (a disc of radius
D/2 around the bin, the paper's ref. [2]), so a bin is rightly flagged when its footprint reaches a
hemisphere: exceeding bins farther than R + D/2 + one bin from every hemisphere (of any radius) are
false alarms; their area is reported (without a lander diameter: R + one bin, the old, stricter
definition, which counts the footprint's own reach as false alarm).

Three gradings (docs/metrics.md, "Same hazards"), per hazard:
  - `pre_dilation`: a bin whose centre lies within the hazard's disc (radius R) exceeds a threshold
    before the lander-size dilation (the definition above; hdtsim's original grading);
  - `safe_map`: the paper's Fig. 14 grading -- no *safe* bin lies within the hazard's disc (and at
    least one bin there is unsafe: a hazard covered only by unknown bins is `unknown`, not identified);
  - `footprint`: an exceeding bin whose lander disc (radius D/2 around its centre) contains the
    hazard's apex -- the detector said "a lander here would meet it".
Each hazard carries its true height h (the apex above the target plane), its margin h - threshold,
and its class: `at_threshold` when |margin| <= the measurement band (validate.py: k times the run's
near-hazard residual std), else `clear` (above the threshold by more than the band). A hemisphere
below the threshold but within the band is graded too (class `at_threshold`, `true_hazard` false:
listed for its margin, never counted in n_true).

The site check runs on the analytic model: within the lander's footprint disc (radius D/2 on the
target plane) the true surface is the plane plus the hemisphere caps; a site is truly safe when the
highest cap point inside the disc is below the roughness threshold above the plane (a hemisphere of
radius = threshold is a true hazard, so its apex in the footprint makes the site unsafe; the plane's
own slope is zero in its frame) and the disc lies on the wall, on one column of vans (not across a
gap between vans, a 1 m wide hole as deep as the vans).
"""
from __future__ import annotations

import re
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


GRADINGS = ("pre_dilation", "safe_map", "footprint")
SAFE, UNSAFE, UNKNOWN = 0, 1, 2  # the safety map's codes (products/maps_<name>.npz, docs/pipeline.md)


@dataclass(frozen=True)
class HazardGrading:
    """Per hazard (H,): the three gradings and the hazard's own class. Coordinates are on the target
    plane; `height_m` is the true apex height above it."""

    hazard_ids: tuple[str, ...]
    radius_m: np.ndarray
    height_m: np.ndarray
    margin_m: np.ndarray  # height - roughness threshold
    hazard_class: tuple[str, ...]  # "clear" | "at_threshold"
    true_hazard: np.ndarray  # (H,) bool: radius >= threshold (the paper's criterion)
    detected: dict[str, np.ndarray]  # grading -> (H,) bool
    safe_map_state: tuple[str, ...]  # "identified" | "safe_bin_in_footprint" | "unknown"
    n_bins_in_footprint: np.ndarray
    band_m: float

    def summary(self) -> dict:
        out: dict = {"at_threshold_band_m": float(self.band_m)}
        cls = np.array(self.hazard_class)
        true = np.asarray(self.true_hazard, bool)
        for g in GRADINGS:
            d = np.asarray(self.detected[g], bool)
            out[g] = {"n_true": int(true.sum()), "n_detected": int((d & true).sum()),
                      "n_clear": int((cls == "clear").sum()), "n_clear_detected": int((d & (cls == "clear")).sum()),
                      "n_at_threshold": int((true & (cls == "at_threshold")).sum()),
                      "n_at_threshold_detected": int((d & true & (cls == "at_threshold")).sum()),
                      "missed_ids": [h for h, dd, t in zip(self.hazard_ids, d, true) if t and not dd],
                      "missed_clear_ids": [h for h, dd, c in zip(self.hazard_ids, d, cls) if c == "clear" and not dd]}
        return out

    def by_hazard(self) -> dict[str, dict]:
        """{id: {...}}: a dict (not a list) so a campaign's results table has a column per hazard."""
        return {h: {"radius_m": float(self.radius_m[i]), "height_m": float(self.height_m[i]),
                    "margin_m": float(self.margin_m[i]), "class": self.hazard_class[i],
                    "true_hazard": bool(self.true_hazard[i]), "safe_map_state": self.safe_map_state[i],
                    **{g: bool(self.detected[g][i]) for g in GRADINGS}}
                for i, h in enumerate(self.hazard_ids)}


def grade_hazards_on_plane(bin_uv_m: np.ndarray, exceeds: np.ndarray, safety: np.ndarray | None,
                           hazard_uv_m: np.ndarray, radius_m: np.ndarray, height_m: np.ndarray,
                           roughness_threshold_m: float, lander_diameter_m: float, band_m: float,
                           hazard_ids: tuple[str, ...] | None = None, has_data: np.ndarray | None = None,
                           distances_m: np.ndarray | None = None) -> HazardGrading:
    """The three gradings on the target plane. bin_uv_m (N, 2) bin centres, exceeds (N,) the detector's
    pre-dilation decision, safety (N,) 0 safe / 1 unsafe / 2 unknown (None: the safe-map grading is
    not available and reads all False); hazard_uv_m (H, 2) the hazards' axes (apex) on the plane.
    Hazards graded: every hemisphere with radius >= threshold or |height - threshold| <= band.
    `distances_m` (N, H): the bin-to-axis distances on the plane when the caller has them (else
    computed from bin_uv_m and hazard_uv_m)."""
    B = np.asarray(bin_uv_m, float).reshape(-1, 2)
    ex = np.asarray(exceeds, bool).ravel()
    C = np.asarray(hazard_uv_m, float).reshape(-1, 2)
    R = np.asarray(radius_m, float).ravel()
    h = np.asarray(height_m, float).ravel()
    margin = h - roughness_threshold_m
    true = R >= roughness_threshold_m - 1e-12
    sel = true | (np.abs(margin) <= band_m + 1e-12)
    ids = tuple(hazard_ids) if hazard_ids is not None else tuple(f"H{i}" for i in range(len(R)))
    idx = np.flatnonzero(sel)
    C, R, h, margin, true = C[idx], R[idx], h[idx], margin[idx], true[idx]
    ids = tuple(ids[i] for i in idx)
    has = np.ones(len(B), bool) if has_data is None else np.asarray(has_data, bool).ravel()
    if distances_m is not None:
        d = np.asarray(distances_m, float)
        if d.shape != (len(B), len(sel)):
            raise ValueError(f"distances_m: shape {d.shape}, expected {(len(B), len(sel))} (bins, hazards)")
        d = d[:, idx]
    else:
        d = np.linalg.norm(B[:, None, :] - C[None, :, :], axis=2) if len(C) else np.zeros((len(B), 0))  # (N, H)
    inside = d <= R[None, :] + 1e-9
    pre = np.any(ex[:, None] & inside, axis=0)
    foot = np.any(ex[:, None] & (d <= lander_diameter_m / 2.0 + 1e-9), axis=0)
    if safety is None:
        safe_map = np.zeros(len(C), bool)
        state = tuple("unknown" for _ in range(len(C)))
    else:
        sf = np.asarray(safety).ravel()
        any_safe = np.any((sf == SAFE)[:, None] & inside, axis=0)
        any_unsafe = np.any((sf == UNSAFE)[:, None] & inside, axis=0)
        safe_map = ~any_safe & any_unsafe
        state = tuple("identified" if ok else ("safe_bin_in_footprint" if s else "unknown")
                      for ok, s in zip(safe_map, any_safe))
    cls = tuple("at_threshold" if abs(m) <= band_m + 1e-12 else "clear" for m in margin)
    return HazardGrading(ids, R, h, margin, cls, true, {"pre_dilation": pre, "safe_map": safe_map, "footprint": foot},
                         state, np.sum(has[:, None] & inside, axis=0).astype(int), float(band_m))


def plane_uv(truth: TargetTruth, p_mrf: np.ndarray) -> np.ndarray:
    """(u, v) of points on the target plane, in a fixed orthonormal basis of the plane."""
    n = truth.plane.normal
    a = np.array([0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(a, n)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    q = _project(truth, p_mrf)
    return np.column_stack([q @ e1, q @ e2])


def grade_hazards(truth: TargetTruth, bin_centres_mrf_m: np.ndarray, exceeds: np.ndarray, safety: np.ndarray | None,
                  roughness_threshold_m: float, lander_diameter_m: float, band_m: float,
                  has_data: np.ndarray | None = None, distances_m: np.ndarray | None = None) -> HazardGrading:
    """The three gradings of a run's maps against the analytic target's hemispheres; `distances_m`:
    bin_hemisphere_distances_m(truth, bin_centres_mrf_m) when the caller has it (detect_hazards's)."""
    C = truth.hemi_center_mrf_m
    if not len(truth.hemi_radius_m):
        C = np.zeros((0, 3))
    height = truth.hemisphere_height_m() if len(C) else np.zeros(0)
    return grade_hazards_on_plane(plane_uv(truth, bin_centres_mrf_m), exceeds, safety,
                                  plane_uv(truth, C) if len(C) else np.zeros((0, 2)), truth.hemi_radius_m, height,
                                  roughness_threshold_m, lander_diameter_m, band_m, tuple(truth.hemi_ids), has_data,
                                  distances_m)


def bin_hemisphere_distances_m(truth: TargetTruth, bin_centres_mrf_m: np.ndarray) -> np.ndarray:
    """(N, H) distances on the target plane from each bin centre to each hemisphere's axis (all
    hemispheres of `truth`): what detect_hazards compares with the radii. Computed once per map and
    passed to each detect_hazards call on that map (`distances_m`)."""
    centres = np.asarray(bin_centres_mrf_m, float).reshape(-1, 3)
    if not len(truth.hemi_radius_m):
        return np.zeros((len(centres), 0))
    c_plane = _project(truth, truth.hemi_center_mrf_m)
    b_plane = _project(truth, centres)
    return np.linalg.norm(b_plane[:, None, :] - c_plane[None, :, :], axis=2)


def detect_hazards(truth: TargetTruth, bin_centres_mrf_m: np.ndarray, exceeds: np.ndarray, bin_size_m: float,
                   roughness_threshold_m: float, has_data: np.ndarray | None = None,
                   lander_diameter_m: float = 0.0, distances_m: np.ndarray | None = None) -> HazardDetection:
    """Grade an exceedance map (bins given by their centres in the MRF) against the true hazards;
    `distances_m`: bin_hemisphere_distances_m(truth, bin_centres_mrf_m) when the caller has it."""
    centres = np.asarray(bin_centres_mrf_m, float).reshape(-1, 3)
    exceeds = np.asarray(exceeds, bool).ravel()
    has_data = np.ones(len(centres), bool) if has_data is None else np.asarray(has_data, bool).ravel()
    idx = truth.true_hazards(roughness_threshold_m)
    d = bin_hemisphere_distances_m(truth, centres) if distances_m is None else distances_m
    if d.shape != (len(centres), len(truth.hemi_radius_m)):
        raise ValueError(f"distances_m: shape {d.shape}, expected {(len(centres), len(truth.hemi_radius_m))} "
                         "(bins, hemispheres)")
    inside = d <= truth.hemi_radius_m[None, :]
    detected = np.any(exceeds[:, None] & inside[:, idx], axis=0).astype(bool)  # per hazard, not per bin
    n_bins = np.sum(has_data[:, None] & inside[:, idx], axis=0).astype(int)
    reach = truth.hemi_radius_m[None, :] + lander_diameter_m / 2.0 + bin_size_m
    near_any = np.any(d <= reach, axis=1) if d.shape[1] else np.zeros(len(centres), bool)
    fa_area = float(np.sum(exceeds & ~near_any) * bin_size_m**2)
    return HazardDetection(tuple(truth.hemi_ids[i] for i in idx), truth.hemi_radius_m[idx], detected, n_bins, fa_area)


def footprint_on_wall(truth: TargetTruth, p_mrf: np.ndarray, radius_m: float) -> np.ndarray:
    """(N,) bool: the disc of `radius_m` around each point lies on the wall face and on one column of
    vans (not across a 1 m gap between vans, not over the wall's edge)."""
    w = truth.to_wall(np.atleast_2d(np.asarray(p_mrf, float)))
    r = float(radius_m)
    ok = (r <= w[:, 0]) & (w[:, 0] <= truth.wall_length_m - r) & (r <= w[:, 1]) & (w[:, 1] <= truth.wall_height_m - r)
    vans = getattr(truth, "van_corners_mrf_m", None)
    if vans is not None and len(vans):
        vw = truth.to_wall(np.asarray(vans, float).reshape(-1, 3)).reshape(np.shape(vans))
        u_lo, u_hi = vw[..., 0].min(axis=1), vw[..., 0].max(axis=1)
        ok &= np.any((u_lo[None, :] <= w[:, :1] - r + 1e-9) & (w[:, :1] + r <= u_hi[None, :] + 1e-9), axis=1)
    return ok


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
    on_wall = bool(footprint_on_wall(truth, site_mrf_m, r)[0])  # on the face, not across a gap
    return {"max_height_m": h, "on_wall": on_wall, "truly_safe": bool(on_wall and h < roughness_threshold_m)}


_BY_HAZARD_KEY = re.compile(r"^hazards\.([^.]+)\.by_hazard\.(.+)\.(pre_dilation|safe_map|footprint|class|margin_m|true_hazard)$")


def detection_probability(rows: list[dict]) -> dict:
    """Per sweep point, trajectory and hazard: the fraction of ok cases that detected it under each
    grading, from a campaign's results rows (the flattened `hazards.<traj>.by_hazard.<id>.*` columns of
    metrics.json). Returns {point: {traj: {id: {"n", "class", "margin_m", "p_pre_dilation",
    "p_safe_map", "p_footprint"}}}}; `class` is the class in most cases, `margin_m` the mean margin."""
    acc: dict = {}
    for row in rows:
        if row.get("status", "ok") != "ok":
            continue
        point = row.get("point", 0)
        for key, val in row.items():
            m = _BY_HAZARD_KEY.match(str(key))
            if m is None or val is None:
                continue
            traj, hid, fld = m.groups()
            e = acc.setdefault(point, {}).setdefault(traj, {}).setdefault(hid, {"cases": set(), "vals": {}})
            e["cases"].add(row.get("case_id", id(row)))
            e["vals"].setdefault(fld, []).append(val)
    out: dict = {}
    for point, trajs in acc.items():
        for traj, hz in trajs.items():
            for hid, e in hz.items():
                v = e["vals"]
                classes = v.get("class", [])
                rec = {"n": len(e["cases"]),
                       "class": max(set(classes), key=classes.count) if classes else None,
                       "margin_m": float(np.mean(v["margin_m"])) if v.get("margin_m") else float("nan")}
                for g in GRADINGS:
                    d = [bool(x) for x in v.get(g, [])]
                    rec[f"p_{g}"] = float(np.mean(d)) if d else float("nan")
                out.setdefault(point, {}).setdefault(traj, {})[hid] = rec
    return out
