"""validation/truth_model.py: the truth model's error (as surveyed minus as built) against closed forms
on models built from one design: radius errors only -> apex height error = -dR; bows only -> each
board's offset = -bow and no tilt; tolerances and survey zero -> every error zero; and the section of
a built run (truth files written, as-built grading present)."""
from __future__ import annotations

import numpy as np
import pytest

from hdtsim.campaign.scenario import load_scenario
from hdtsim.core.seeds import stream
from hdtsim.targets.as_built import draw_as_built
from hdtsim.targets.survey import survey_target
from hdtsim.targets.surveyed import surveyed_truth
from hdtsim.targets.truth import build_truth
from hdtsim.validation.truth_model import truth_model_error

BOARD = {"board_position_sigma_m": 0, "board_standoff_sigma_m": 0, "board_tilt_sigma_deg": 0,
         "board_rotation_sigma_deg": 0, "board_bow_sigma_m": 0}
HEMI = {"radius_sigma_m": 0, "radius_sigma_rel": 0, "mount_position_sigma_m": 0, "mount_normal_sigma_m": 0}


def _models(as_built: dict, survey_sigma: float = 0.0):
    sets = [f"target.as_built.{k}={v}" for k, v in as_built.items()] + [f"target.survey.point_sigma_m={survey_sigma}"]
    cfg = load_scenario("small", sets).target
    art = draw_as_built(cfg)
    built = build_truth(cfg, art)
    model = surveyed_truth(cfg, survey_target(built, cfg.survey, stream(2, "targets.survey")), art.layout)
    return art, built, model


def test_radius_errors_only():
    art, built, model = _models({**BOARD, "mount_position_sigma_m": 0, "mount_normal_sigma_m": 0})
    e = truth_model_error(model, built, {b.id: b.bow_m for b in art.boards})
    per = e["hemispheres"]["per_hemisphere"]
    dR = art.layout.radius_m - art.hemi_radius_m
    np.testing.assert_allclose([p["apex_height_error_m"] for p in per], dR, atol=1e-9)
    np.testing.assert_allclose([p["apex_position_error_m"] for p in per], np.abs(dR), atol=1e-9)
    assert e["hemispheres"]["radius_error_m"]["max_abs"] == pytest.approx(np.abs(dR).max())
    assert e["boards"]["offset_m"]["max_abs"] < 1e-9 and e["boards"]["tilt_rad"]["max_abs"] < 1e-6


def test_bows_only():
    art, built, model = _models({**HEMI, **{k: v for k, v in BOARD.items() if k != "board_bow_sigma_m"}})
    bows = {b.id: b.bow_m for b in art.boards}
    e = truth_model_error(model, built, bows)
    for p in e["boards"]["per_board"]:
        assert p["offset_m"] == pytest.approx(-bows[p["id"]], abs=1e-9)
        assert p["tilt_rad"] < 1e-6
    assert max(abs(b) for b in bows.values()) > 1e-3  # the test can fail


def test_zero_everything_is_zero():
    art, built, model = _models({**BOARD, **HEMI})
    e = truth_model_error(model, built, {b.id: b.bow_m for b in art.boards})
    for key in ("apex_height_error_m", "apex_position_error_m", "radius_error_m", "height_above_plane_error_m"):
        assert e["hemispheres"][key]["max_abs"] < 1e-9, key
    assert e["boards"]["offset_m"]["max_abs"] < 1e-9
    assert e["target_plane"]["tilt_deg"] < 1e-6


def test_built_run_writes_both_models(small_run):
    """The small build: truth/target_surveyed.json is the as-surveyed model of survey.csv (its hemisphere
    rows are the model's), target.json the as-built wall with its `as_built` record."""
    from hdtsim.core.survey import read_survey_csv
    from hdtsim.targets.io import read_target_json

    run, res = small_run
    built, doc = read_target_json(run.truth / "target.json")
    model, mdoc = read_target_json(run.truth / "target_surveyed.json")
    assert doc["model"] == "as_built" and mdoc["model"] == "as_surveyed"
    survey = read_survey_csv(run.sensors / "survey.csv").select("hemisphere")
    np.testing.assert_allclose(survey.xyz_m, model.hemi_center_mrf_m, atol=1e-6)
    np.testing.assert_allclose(survey.radius_m, model.hemi_radius_m, atol=1e-6)
    # nominal radii in the model, as-built ones rendered (the scene model is the as-built one)
    nominal = np.array([h["radius_nominal_m"] for h in doc["as_built"]["hemispheres"]])
    np.testing.assert_allclose(model.hemi_radius_m, nominal)
    scene_r = {p.name: p.sphere_radius_m for p in res.scene.parts if p.kind == "hemisphere"}
    np.testing.assert_allclose([scene_r[f"hemisphere_{h}"] for h in built.hemi_ids], built.hemi_radius_m)
    assert np.abs(built.hemi_radius_m - nominal).max() > 1e-4
    e = truth_model_error(model, built, {b["id"]: b["bow_m"] for b in doc["as_built"]["boards"]})
    assert 1e-4 < e["hemispheres"]["apex_height_error_m"]["std"] < 0.02


def test_section_reuses_the_maps_it_is_given(small_run, tmp_path):
    """truth_model_section grades the maps validate_run has already read (issue 16: read once): given
    them it answers as when it reads products/maps_*.npz itself; given other maps, it grades those."""
    from hdtsim.core.rundir import RunDir
    from hdtsim.targets.io import read_target_json
    from hdtsim.validation.truth_model import map_bin_centres_mrf_m, read_maps, truth_model_section

    src, _ = small_run
    built, doc = read_target_json(src.truth / "target.json")
    model, _ = read_target_json(src.truth / "target_surveyed.json")
    run = RunDir(tmp_path / "run").create()
    b = 0.25
    u = np.arange(0, built.wall_length_m, b) + b / 2
    v = np.arange(0, built.wall_height_m, b) + b / 2
    maps = {"u_centres_m": u, "v_centres_m": v, "frame_origin_m": built.t_mrf_wall_m,
            "frame_e_u": built.R_mrf_wall[:, 0], "frame_e_v": built.R_mrf_wall[:, 1], "bin_m": np.float64(b),
            "lander_diameter_m": np.float64(3.0), "count": np.ones((len(v), len(u)), int)}
    c = map_bin_centres_mrf_m(maps)
    d = np.linalg.norm(c[:, None] - built.hemi_center_mrf_m[None], axis=2)
    near = np.any(d <= 0.5 * built.hemi_radius_m, axis=1).reshape(len(v), len(u))
    maps.update(roughness_m=np.where(near, 0.8, 0.0), slope_deg=np.zeros_like(near, float))
    np.savez(run.products / "maps_truth_truth.npz", **maps)
    args = (model, built, doc, {}, 0.5, 15.0, 1.5)
    own = truth_model_section(run, *args)["as_built"]["hazards"]
    given = truth_model_section(run, *args, maps={"truth_truth": read_maps(run.products / "maps_truth_truth.npz")})
    assert given["as_built"]["hazards"] == own
    n_true = int((built.hemi_radius_m >= 0.5).sum())
    assert own["truth_truth"]["n_true"] == n_true == own["truth_truth"]["n_detected"] > 0
    blank = {**maps, "roughness_m": np.zeros_like(maps["roughness_m"])}
    none = truth_model_section(run, *args, maps={"truth_truth": blank})["as_built"]["hazards"]
    assert none["truth_truth"]["n_detected"] == 0
    assert truth_model_section(run, *args, maps={})["as_built"]["hazards"] == {}
