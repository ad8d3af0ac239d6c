"""Validation metrics on constructed cases: perfect products give zero, a known offset gives it."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hdtsim.validation.shape_metrics import shape_residuals
from hdtsim.validation.trajectory_metrics import phase_masks, trajectory_errors


def test_trajectory_errors_zero_and_known_offset():
    t = np.linspace(0, 10, 101)
    p = np.column_stack([np.sin(t), np.zeros_like(t), 60 * t])
    R = Rotation.from_rotvec(np.column_stack([0.01 * t, 0.02 * np.cos(t), np.zeros_like(t)]))
    perfect = trajectory_errors(t, p, R, p, R).summary()
    assert perfect["pos_rms_m"] == 0 and perfect["att_max_mrad"] == pytest.approx(0, abs=1e-9)
    off = trajectory_errors(t, p + [0.03, -0.04, 0], R * Rotation.from_rotvec([0, 0.002, 0]), p, R)
    s = off.summary()
    assert s["pos_rms_m"] == pytest.approx(0.05) and s["pos_max_m"] == pytest.approx(0.05)
    assert s["att_rms_mrad"] == pytest.approx(2.0) and s["att_max_mrad"] == pytest.approx(2.0)
    masks = phase_masks(t, {"early": (0, 5), "late": (5, 11)})
    assert off.summary(masks["early"])["n"] + off.summary(masks["late"])["n"] == len(t)


def test_shape_residuals_on_constructed_points(small_run):
    from hdtsim.targets.io import read_target_json

    run, _ = small_run
    truth, _ = read_target_json(run.truth / "target.json")
    n, d = truth.plane.normal, truth.plane.d_m
    # points on the plane far from hemispheres, and on hemisphere domes
    rng = np.random.default_rng(0)
    base = truth.hemi_center_mrf_m.mean(0) + np.array([0.0, 20.0, 0.0])
    on_plane = base - (base @ n + d) * n + rng.normal(0, 0.5, (50, 3)) * [1, 1, 0]
    on_plane -= np.outer(on_plane @ n + d, n)
    dirs = rng.normal(size=(50, 3))
    dirs -= np.outer(dirs @ n, n) * 0  # any direction
    dirs[(dirs @ truth.hemi_normal_mrf[0]) < 0] *= -1
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    on_dome = truth.hemi_center_mrf_m[0] + truth.hemi_radius_m[0] * dirs
    res = shape_residuals(np.vstack([on_plane, on_dome]), truth).summary()
    assert res["all"]["std_m"] == pytest.approx(0, abs=1e-9) and res["all"]["n"] == 100
    assert res["near_hazard"]["n"] >= 40
    # a known offset along the normal shows up as the mean
    shifted = shape_residuals(on_plane + 0.07 * n, truth).summary()
    assert shifted["all"]["mean_m"] == pytest.approx(0.07, abs=1e-9)
    assert shape_residuals(on_plane + 5 * n, truth, max_abs_m=1.0).summary()["all"]["n"] == 0


def test_hazard_detection_on_constructed_maps(small_run):
    from hdtsim.targets.io import read_target_json
    from hdtsim.validation.hazard_metrics import detect_hazards, site_truly_safe

    run, _ = small_run
    truth, _ = read_target_json(run.truth / "target.json")
    # a grid of bins over the wall face, 0.25 m
    b = 0.25
    uu, vv = np.meshgrid(np.arange(0, truth.wall_length_m, b) + b / 2, np.arange(0, truth.wall_height_m, b) + b / 2)
    wall = np.column_stack([uu.ravel(), vv.ravel(), np.full(uu.size, 0.019)])
    centres = wall @ truth.R_mrf_wall.T + truth.t_mrf_wall_m
    proj = centres - np.outer(truth.plane.signed_distance_m(centres), truth.plane.normal)
    hz = truth.true_hazards(0.5)
    d = np.linalg.norm(proj[:, None] - truth.hemi_center_mrf_m[None, hz], axis=2)
    perfect = np.any(d <= 0.5 * truth.hemi_radius_m[hz], axis=1)
    res = detect_hazards(truth, centres, perfect, b, 0.5).summary()
    assert res["n_true"] == len(hz) == res["n_detected"] and res["missed_ids"] == []
    assert res["false_alarm_area_m2"] == 0.0
    # drop the first hazard's bins and add a 1 m^2 false alarm far from every hemisphere
    first = np.linalg.norm(proj - truth.hemi_center_mrf_m[hz[0]], axis=1) <= truth.hemi_radius_m[hz[0]]
    far = np.all(np.linalg.norm(proj[:, None] - truth.hemi_center_mrf_m[None], axis=2) > truth.hemi_radius_m + 2, axis=1)
    fa = np.zeros(len(centres), bool)
    fa[np.flatnonzero(far)[:16]] = True
    res = detect_hazards(truth, centres, (perfect & ~first) | fa, b, 0.5).summary()
    assert res["missed_ids"] == [truth.hemi_ids[hz[0]]]
    assert res["false_alarm_area_m2"] == pytest.approx(16 * b * b)
    # the site check: on a hazard unsafe, far from all safe, off the wall unsafe
    on = site_truly_safe(truth, truth.hemi_center_mrf_m[hz[0]], 3.0, 0.5)
    assert not on["truly_safe"] and on["max_height_m"] == pytest.approx(
        truth.hemi_radius_m[hz[0]] + truth.plane.signed_distance_m(truth.hemi_center_mrf_m[hz[0]]), abs=1e-9)
    free = proj[far][np.argmax(np.min(np.linalg.norm(proj[far][:, None] - truth.hemi_center_mrf_m[None], axis=2)
                                      - truth.hemi_radius_m, axis=1))]
    assert site_truly_safe(truth, free, 0.5, 0.5)["truly_safe"] or not site_truly_safe(truth, free, 0.5, 0.5)["on_wall"]
    off = truth.t_mrf_wall_m + truth.R_mrf_wall @ np.array([-5.0, 2.0, 0.0])
    assert not site_truly_safe(truth, off, 3.0, 0.5)["on_wall"]


def test_three_gradings_on_hand_built_maps():
    """Five hazards on a hand-built map, each with a known answer per grading (issue 13)."""
    from hdtsim.validation.hazard_metrics import SAFE, UNKNOWN, UNSAFE, grade_hazards_on_plane

    b = 0.25
    uu, vv = np.meshgrid(np.arange(0, 20, b) + b / 2, np.arange(0, 12, b) + b / 2)
    B = np.column_stack([uu.ravel(), vv.ravel()])
    ids = ("A", "B", "C", "D", "E", "F")
    C = np.array([[5.125, 6.125], [10.125, 6.125], [15.125, 6.125], [15.125, 2.125], [2.125, 9.125], [18.0, 10.0]])
    R = np.array([1.0, 0.5, 0.7, 0.45, 0.7, 0.3])
    H = R.copy()  # hemispheres on the plane: the apex height is the radius
    exceeds = np.zeros(len(B), bool)
    safety = np.full(len(B), SAFE)
    dist = lambda p: np.linalg.norm(B - p, axis=1)  # noqa: E731

    def flag(p, dil):
        k = np.argmin(dist(p))
        exceeds[k] = True
        safety[dist(B[k]) <= dil] = UNSAFE

    for k in np.flatnonzero(dist(C[0]) <= 0.5):  # A: flagged at its centre, dilated by the lander radius
        flag(B[k], 1.5)
    flag(C[1] + [1.25, 0.0], 1.5)  # B (at threshold): one bin 1.25 m off its apex, outside its disc
    safety[dist(C[2]) <= 1.0] = UNKNOWN  # C: never seen
    flag(C[4] + [0.0, 1.75], 2.5)  # E: 1.75 m off (outside the 1.5 m footprint), dilated by 2.5 m: covers E
    g = grade_hazards_on_plane(B, exceeds, safety, C, R, H, 0.5, 3.0, band_m=0.1, hazard_ids=ids)
    assert g.hazard_ids == ("A", "B", "C", "D", "E")  # F (0.3 m, margin -0.2 beyond the band) is not graded
    # D (0.45 m) is within the band below the threshold: at threshold, but not a true hazard
    assert g.hazard_class == ("clear", "at_threshold", "clear", "at_threshold", "clear")
    np.testing.assert_allclose(g.margin_m, [0.5, 0.0, 0.2, -0.05, 0.2], atol=1e-12)
    assert g.true_hazard.tolist() == [True, True, True, False, True]
    assert g.detected["pre_dilation"].tolist() == [True, False, False, False, False]
    assert g.detected["footprint"].tolist() == [True, True, False, False, False]
    assert g.detected["safe_map"].tolist() == [True, False, False, False, True]
    assert g.safe_map_state == ("identified", "safe_bin_in_footprint", "unknown", "safe_bin_in_footprint", "identified")
    s = g.summary()
    assert s["pre_dilation"]["n_true"] == 4 and s["pre_dilation"]["n_detected"] == 1
    assert s["footprint"]["n_detected"] == 2 and s["footprint"]["n_at_threshold_detected"] == 1
    assert s["safe_map"]["n_detected"] == 2 and s["safe_map"]["missed_ids"] == ["B", "C"]
    assert s["safe_map"]["n_clear"] == 3 and s["safe_map"]["missed_clear_ids"] == ["C"]
    assert s["safe_map"]["n_at_threshold"] == 1 and s["at_threshold_band_m"] == 0.1
    bh = g.by_hazard()
    assert bh["B"] == {"radius_m": 0.5, "height_m": 0.5, "margin_m": 0.0, "class": "at_threshold", "true_hazard": True,
                       "safe_map_state": "safe_bin_in_footprint", "pre_dilation": False, "safe_map": False,
                       "footprint": True}
    # with band 0 the at-threshold class is exactly margin 0, and D is no longer graded
    g0 = grade_hazards_on_plane(B, exceeds, safety, C, R, H, 0.5, 3.0, band_m=0.0, hazard_ids=ids)
    assert g0.hazard_ids == ("A", "B", "C", "E") and g0.hazard_class == ("clear", "at_threshold", "clear", "clear")
    # without a safety map the safe-map grading is unavailable (all False), the others unchanged
    gn = grade_hazards_on_plane(B, exceeds, None, C, R, H, 0.5, 3.0, band_m=0.1, hazard_ids=ids)
    assert not gn.detected["safe_map"].any() and gn.detected["footprint"].tolist() == g.detected["footprint"].tolist()


def test_at_threshold_band_from_the_near_hazard_residual():
    from hdtsim.validation.validate import at_threshold_band_m

    assert at_threshold_band_m({"near_hazard": {"std_m": 0.04}}, {"near_hazard": {"std_m": 0.01}}, 2.0) == 0.08
    assert at_threshold_band_m({"skipped": "x"}, {"near_hazard": {"std_m": 0.01}}, 2.0) == 0.02
    assert at_threshold_band_m(None, None, 2.0) == 0.0


def test_detection_probability_from_campaign_rows():
    from hdtsim.campaign.results import flatten
    from hdtsim.validation.hazard_metrics import detection_probability

    def row(case, point, safe, foot, status="ok"):
        m = {"hazards": {"truth_truth": {"by_hazard": {"B3.H1": {"class": "at_threshold", "margin_m": 0.0,
                                                               "pre_dilation": False, "safe_map": safe,
                                                               "footprint": foot}}}}}
        return {"case_id": case, "point": point, "status": status, **flatten(m)}

    rows = [row("a", 0, True, True), row("b", 0, False, True), row("c", 0, True, False), row("d", 0, True, True),
            row("e", 0, False, False, status="failed"), row("f", 1, False, False)]
    p = detection_probability(rows)
    h = p[0]["truth_truth"]["B3.H1"]  # an id with a dot survives the dotted column names
    assert h["n"] == 4 and h["class"] == "at_threshold" and h["margin_m"] == 0.0
    assert h["p_safe_map"] == 0.75 and h["p_footprint"] == 0.75 and h["p_pre_dilation"] == 0.0
    assert p[1]["truth_truth"]["B3.H1"]["p_safe_map"] == 0.0 and p[1]["truth_truth"]["B3.H1"]["n"] == 1


def test_footprint_on_wall_refuses_gaps_and_edges(small_run):
    from hdtsim.targets.io import read_target_json
    from hdtsim.validation.hazard_metrics import footprint_on_wall, site_truly_safe

    run, _ = small_run
    truth, _ = read_target_json(run.truth / "target.json")
    vw = truth.to_wall(np.asarray(truth.van_corners_mrf_m, float).reshape(-1, 3)).reshape(np.shape(truth.van_corners_mrf_m))
    lo, hi = np.unique(vw[..., 0].min(axis=1).round(6)), np.unique(vw[..., 0].max(axis=1).round(6))  # columns
    mid_v = truth.wall_height_m / 2
    to_mrf = lambda u: truth.t_mrf_wall_m + truth.R_mrf_wall @ np.array([u, mid_v, 0.0])  # noqa: E731
    pts = [to_mrf((lo[0] + hi[0]) / 2), to_mrf(0.2), to_mrf(truth.wall_length_m + 1.0)]
    want = [True, False, False]
    if len(lo) > 1:  # the middle of the first gap between vans
        pts.append(to_mrf((hi[0] + lo[1]) / 2))
        want.append(False)
    r = min(0.5, (hi[0] - lo[0]) / 4)
    got = footprint_on_wall(truth, np.array(pts), r)
    assert got.tolist() == want
    # the same decision as the site check's
    assert [site_truly_safe(truth, p, 2 * r, 0.5)["on_wall"] for p in pts] == want


def test_report_rows_state_no_site_and_the_gradings():
    from hdtsim.validation.report import grading_rows
    from hdtsim.validation.verdicts import judge

    g = {"n_true": 20, "n_detected": 14, "n_clear": 8, "n_clear_detected": 8, "n_at_threshold": 12,
         "n_at_threshold_detected": 6, "missed_ids": ["H01", "H02"]}
    m = {"hazards": {"n_true": 20, "truth_truth": {"n_detected": 10, "gradings": {"safe_map": g}}},
         "site": {"truth_truth": {"status": "no_site", "reason": "no safe bin in the map", "truly_safe": None,
                                  "x_m": float("nan")},
                  "flight_truth": {"status": "found", "truly_safe": True, "x_m": 1.0, "max_height_m": 0.1}}}
    assert grading_rows(m) == [["truth_truth", "safe map (paper)", "14 of 20", "8 of 8", "6 of 12", "H01, H02"]]
    sites = {v.id: v for v in judge(m, {"pipeline": {"hazards": {"roughness_threshold_m": 0.5}}}).by_section("site")}
    assert sites["site.truth_truth"].status == "warn" and "no safe bin in the map" in sites["site.truth_truth"].reason
    assert sites["site.flight_truth"].status == "pass"



def test_shared_distance_matrix_gives_the_same_detections_and_gradings(small_run):
    """validate computes one bin-to-hemisphere distance matrix per map and hands it to both
    detections and the three gradings (issue 16): the answers are those computed without it, the
    matrix really is used, and one of the wrong shape is refused."""
    from hdtsim.targets.io import read_target_json
    from hdtsim.validation.hazard_metrics import bin_hemisphere_distances_m, detect_hazards, grade_hazards

    run, _ = small_run
    truth, _ = read_target_json(run.truth / "target.json")
    b = 0.25
    uu, vv = np.meshgrid(np.arange(0, truth.wall_length_m, b) + b / 2, np.arange(0, truth.wall_height_m, b) + b / 2)
    centres = np.column_stack([uu.ravel(), vv.ravel(), np.full(uu.size, 0.019)]) @ truth.R_mrf_wall.T + truth.t_mrf_wall_m
    rng = np.random.default_rng(3)
    exceeds = rng.random(len(centres)) < 0.2
    safety = rng.integers(0, 3, len(centres))
    has = rng.random(len(centres)) < 0.9
    d = bin_hemisphere_distances_m(truth, centres)
    assert d.shape == (len(centres), len(truth.hemi_radius_m))
    # the analytic distance on the plane: the first hemisphere's own centre bin is within half a bin diagonal
    proj = centres - np.outer(truth.plane.signed_distance_m(centres), truth.plane.normal)
    c0 = truth.hemi_center_mrf_m[0] - truth.plane.signed_distance_m(truth.hemi_center_mrf_m[:1])[0] * truth.plane.normal
    np.testing.assert_allclose(d[:, 0], np.linalg.norm(proj - c0, axis=1), atol=1e-12)
    kw = dict(has_data=has, lander_diameter_m=3.0)
    a, s = detect_hazards(truth, centres, exceeds, b, 0.5, **kw), detect_hazards(truth, centres, exceeds, b, 0.5,
                                                                                 distances_m=d, **kw)
    assert a.summary() == s.summary() and np.array_equal(a.n_bins_in_footprint, s.n_bins_in_footprint)
    ga = grade_hazards(truth, centres, exceeds, safety, 0.5, 3.0, 0.05, has_data=has)
    gs = grade_hazards(truth, centres, exceeds, safety, 0.5, 3.0, 0.05, has_data=has, distances_m=d)
    assert ga.summary() == gs.summary() and ga.by_hazard() == gs.by_hazard()
    far = np.full_like(d, 1e6)  # every bin far from every hemisphere: nothing found, all exceedance false alarm
    f = detect_hazards(truth, centres, exceeds, b, 0.5, distances_m=far).summary()
    assert a.summary()["n_detected"] > 0 and f["n_detected"] == 0
    assert f["false_alarm_area_m2"] == pytest.approx(exceeds.sum() * b * b)
    assert grade_hazards(truth, centres, exceeds, safety, 0.5, 3.0, 0.05, distances_m=far).summary()[
        "pre_dilation"]["n_detected"] == 0
    with pytest.raises(ValueError, match="distances_m"):
        detect_hazards(truth, centres, exceeds, b, 0.5, distances_m=d[:, :-1])
    with pytest.raises(ValueError, match="distances_m"):
        grade_hazards(truth, centres, exceeds, safety, 0.5, 3.0, 0.05, distances_m=d[:-1])
