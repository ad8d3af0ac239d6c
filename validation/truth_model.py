"""The truth model's own error (issue 13): the as-surveyed model (truth/target_surveyed.json, the
paper's ground-truth CAD model, which the grading uses) minus the as-built wall (truth/target.json,
what was rendered), which only a simulation knows; and the same-shape and same-hazards grading
repeated against the as-built wall.

Per hemisphere (apex = centre + R axis):
  apex_height_error_m    (apex_s - apex_b) . n_s: the model's apex height error along its own axis
  apex_position_error_m  |apex_s - apex_b|
  radius_error_m         R_s - R_b
  height_above_plane_error_m  the difference of TargetTruth.hemisphere_height_m (each model's own
                         fitted target plane): what decides the hazard class
Per board (front face; the as-built face is bowed, the surveyed one is the plane of its corners):
  offset_m     (c_s - p_b) . n_s: the surveyed plane's offset from the as-built face's centre point
               (on the bow), along the surveyed normal (+: the model stands in front of the board)
  tilt_rad     the angle between the surveyed plane's normal and the as-built corner plane's
  bow_m        the as-built bow (the surveyed corners cannot see it)
"""
from __future__ import annotations

from typing import Any

import numpy as np

from hdtsim.targets.truth import TargetTruth


def _stats(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, float)
    if not len(x):
        return {"mean": float("nan"), "std": float("nan"), "max_abs": float("nan"), "n": 0}
    return {"mean": float(x.mean()), "std": float(x.std()), "max_abs": float(np.abs(x).max()), "n": int(len(x))}


def _plane_normal(corners: np.ndarray) -> np.ndarray:
    """(B, 3) unit normals of the least-squares planes of (B, 4, 3) corners, oriented as (c1-c0) x (c3-c0)."""
    c = corners - corners.mean(axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(c)
    n = vt[:, 2, :]
    ref = np.cross(corners[:, 1] - corners[:, 0], corners[:, 3] - corners[:, 0])
    return n * np.sign(np.einsum("ij,ij->i", n, ref))[:, None]


def truth_model_error(surveyed: TargetTruth, built: TargetTruth, bows_m: dict[str, float] | None = None,
                      roughness_threshold_m: float = 0.5) -> dict[str, Any]:
    """as surveyed minus as built, per hemisphere and per board, with summaries (metres, radians)."""
    out: dict[str, Any] = {"definition": "as surveyed (truth/target_surveyed.json) minus as built (truth/target.json)"}
    idx_b = {h: i for i, h in enumerate(built.hemi_ids)}
    common = [i for i, h in enumerate(surveyed.hemi_ids) if h in idx_b]
    js = np.array(common, int)
    jb = np.array([idx_b[surveyed.hemi_ids[i]] for i in common], int)
    if len(js):
        apex_s = surveyed.hemi_center_mrf_m[js] + surveyed.hemi_radius_m[js, None] * surveyed.hemi_normal_mrf[js]
        apex_b = built.hemi_center_mrf_m[jb] + built.hemi_radius_m[jb, None] * built.hemi_normal_mrf[jb]
        d = apex_s - apex_b
        dh = np.einsum("ij,ij->i", d, surveyed.hemi_normal_mrf[js])
        dpos = np.linalg.norm(d, axis=1)
        dr = surveyed.hemi_radius_m[js] - built.hemi_radius_m[jb]
        dplane = surveyed.hemisphere_height_m()[js] - built.hemisphere_height_m()[jb]
    else:
        dh = dpos = dr = dplane = np.zeros(0)
    haz = surveyed.hemi_radius_m[js] >= roughness_threshold_m - 1e-12 if len(js) else np.zeros(0, bool)
    out["hemispheres"] = {
        "apex_height_error_m": _stats(dh), "apex_position_error_m": _stats(dpos), "radius_error_m": _stats(dr),
        "height_above_plane_error_m": _stats(dplane),
        "hazards_apex_height_error_m": _stats(dh[haz]),
        "per_hemisphere": [
            {"id": surveyed.hemi_ids[i], "radius_surveyed_m": float(surveyed.hemi_radius_m[i]),
             "radius_built_m": float(built.hemi_radius_m[j]), "apex_height_error_m": float(a),
             "apex_position_error_m": float(p), "height_above_plane_error_m": float(q)}
            for i, j, a, p, q in zip(js, jb, dh, dpos, dplane)],
    }
    bows = bows_m or {}
    idx_bb = {b: i for i, b in enumerate(built.board_ids)}
    ks = np.array([i for i, b in enumerate(surveyed.board_ids) if b in idx_bb], int)
    kb = np.array([idx_bb[surveyed.board_ids[i]] for i in ks], int)
    if len(ks):
        cs, cb = surveyed.board_corners_mrf_m[ks], built.board_corners_mrf_m[kb]
        ns, nb = _plane_normal(cs), _plane_normal(cb)
        bow = np.array([bows.get(built.board_ids[k], 0.0) for k in kb])
        p_b = cb.mean(axis=1) + bow[:, None] * nb  # the as-built face's centre point (on its bow)
        offset = np.einsum("ij,ij->i", cs.mean(axis=1) - p_b, ns)
        tilt = np.arccos(np.clip(np.einsum("ij,ij->i", ns, nb), -1.0, 1.0))
    else:
        offset = tilt = bow = np.zeros(0)
    out["boards"] = {
        "offset_m": _stats(offset), "tilt_rad": _stats(tilt), "bow_m": _stats(bow),
        "per_board": [{"id": surveyed.board_ids[i], "offset_m": float(o), "tilt_rad": float(t), "bow_m": float(w)}
                      for i, o, t, w in zip(ks, offset, tilt, bow)],
    }
    pn = float(np.degrees(np.arccos(np.clip(abs(surveyed.plane.normal @ built.plane.normal), 0, 1))))
    out["target_plane"] = {"tilt_deg": pn,
                           "offset_m": float(surveyed.plane.d_m - built.plane.d_m)
                           if surveyed.plane.normal @ built.plane.normal > 0 else float("nan")}
    return out


def bows_from_document(doc: dict[str, Any]) -> dict[str, float]:
    """Board bows of target.json's `as_built` section (empty for a target built before it existed)."""
    return {b["id"]: float(b["bow_m"]) for b in (doc.get("as_built") or {}).get("boards", [])}


def read_maps(path) -> dict[str, np.ndarray]:
    """Every array of a products/maps_<name>.npz (read whole, the file closed)."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def map_bin_centres_mrf_m(maps: dict[str, np.ndarray]) -> np.ndarray:
    """(N, 3) MRF centres of a map's bins, in the map's raveled (v, u) order."""
    U, V = np.meshgrid(maps["u_centres_m"], maps["v_centres_m"])
    centres = maps["frame_origin_m"] + U[..., None] * maps["frame_e_u"] + V[..., None] * maps["frame_e_v"]
    return centres.reshape(-1, 3)


def map_exceeds(maps: dict[str, np.ndarray], roughness_threshold_m: float, slope_threshold_deg: float) -> np.ndarray:
    """(N,) raveled: the detector's own decision when it gives one (a plugged-in detector is graded on
    what it flagged), else its roughness/slope maps at the grading thresholds (>=)."""
    if "exceeds" in maps:
        return maps["exceeds"].astype(bool).ravel()
    return ((np.nan_to_num(maps["roughness_m"], nan=0.0) >= roughness_threshold_m)
            | (np.nan_to_num(maps["slope_deg"], nan=0.0) >= slope_threshold_deg)).ravel()


def truth_model_section(run, surveyed: TargetTruth, built: TargetTruth, built_doc: dict[str, Any],
                        wall_points: dict[str, np.ndarray], roughness_threshold_m: float, slope_threshold_deg: float,
                        shape_gate_m: float, maps: dict[str, dict[str, np.ndarray]] | None = None) -> dict[str, Any]:
    """metrics.json's `truth_model`: the truth model's error, and the same-shape (`wall_points`: each
    trajectory's motion-corrected samples on the wall, MRF) and same-hazards (products/maps_*.npz;
    `maps`: those the caller has read, by trajectory name, else read here) gradings against the
    as-built wall beside those against the as-surveyed model in `shape`/`hazards`."""
    from hdtsim.validation.hazard_metrics import detect_hazards
    from hdtsim.validation.shape_metrics import shape_residuals

    sec = truth_model_error(surveyed, built, bows_from_document(built_doc), roughness_threshold_m)
    sec["graded_against"] = "as_surveyed (shape, hazards, site); as_built below"
    shape, hazards = {}, {}
    for name, pts in wall_points.items():
        shape[name] = shape_residuals(pts, built, max_abs_m=shape_gate_m).summary()
    for name in ("truth_truth", "flight", "flight_truth"):
        if maps is not None:
            if name not in maps:
                continue
            mz = maps[name]
        else:
            mp = run.products / f"maps_{name}.npz"
            if not mp.exists():
                continue
            mz = read_maps(mp)
        det = detect_hazards(built, map_bin_centres_mrf_m(mz), map_exceeds(mz, roughness_threshold_m, slope_threshold_deg),
                             float(mz["bin_m"]), roughness_threshold_m, has_data=(mz["count"] > 0).ravel(),
                             lander_diameter_m=float(mz["lander_diameter_m"]))
        s = det.summary()
        s["per_hazard"] = [{"id": h, "radius_m": float(r), "detected": bool(d)}
                           for h, r, d in zip(det.hazard_ids, det.radius_m, det.detected)]
        hazards[name] = s
    sec["as_built"] = {"shape": shape, "hazards": hazards,
                       "note": "as-built true hazards: as-built radius >= the threshold, so an at-threshold "
                               "hemisphere formed a little small is no hazard of the wall that was scanned"}
    return sec
